"""The simultaneous input/output disk margin of a design (:mod:`avis_design.design_margins`)
and its row in the HTML report: the reported value is a direct call of
:func:`avis_design.margins.disk_margin_io` on the plant the controller sees, and for a SISO
loop it is bracketed by an exact mu of the 2 x 2 ``M`` computed here without mussv."""

import dataclasses
import re

import control
import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from avis_design import designs, report, rigs
from avis_design.design_margins import design_margins, rig_io_disk_margin, rig_io_plant
from avis_design.margins import disk_margin_io, disk_margins_loop_at_a_time, rig_loop_transfer
from avis_design.validate import InputError
from test_report import _Page  # the report page parser (tables by class)


@pytest.fixture(scope="module")
def stage_pid():
    """stage-on-avis pid: one PID on the tracking error e_delta_x = -delta_x driving F_a."""
    rig = rigs.load("stage-on-avis")
    res = designs.design(rig, "pid")
    assert res.controller.input_names == ["e_delta_x"]
    return rig, rig.derive("kane"), res


def _siso_mu_alpha(p: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Per frequency, 1 / mu of M = (I + Lb)^-1 - I/2 with Lb = [[0, -k], [-p, 0]] (sigma = 0)
    for diagonal complex Delta: for two complex scalar blocks mu = min_d sigma_max(D M D^-1),
    D = diag(d, 1), exact (Doyle 1982); a bounded scalar search in log d."""
    out = np.empty(p.size)
    for i, (pi, ki) in enumerate(zip(p, k)):
        Lb = np.array([[0.0, -ki], [-pi, 0.0]])
        M = np.linalg.inv(np.eye(2) + Lb) - 0.5 * np.eye(2)

        def smax(x):
            d = np.exp(x)
            return np.linalg.norm(np.array([[M[0, 0], M[0, 1] * d], [M[1, 0] / d, M[1, 1]]]), 2)

        r = minimize_scalar(smax, bounds=(-30, 30), method="bounded", options={"xatol": 1e-10})
        out[i] = 1.0 / min(r.fun, smax(0.0))
    return out


def test_io_margin_is_a_direct_call_and_brackets_the_exact_mu(stage_pid):
    rig, model, res = stage_pid
    ctrl = res.controller
    dm = design_margins(model, ctrl)
    # the plant the controller sees, built here: e_delta_x = -delta_x
    P = -1.0 * model.to_statespace(outputs=["delta_x"], inputs=["F_a"], floor=None)
    direct = disk_margin_io(P, ctrl.sys)
    assert dm.io.alpha == pytest.approx(direct.alpha, rel=1e-6)
    assert dm.io.alpha_upper == pytest.approx(direct.alpha_upper, rel=1e-6)
    assert dm.io.phase_margin_deg == pytest.approx(2 * np.degrees(np.arctan(direct.alpha / 2)), rel=1e-6)
    # exact mu of the 2 x 2 M on a dense grid and at the certificate's frequency
    w = np.unique(np.r_[np.logspace(-1, 4, 1500), dm.io.critical_frequency])
    p = np.asarray(control.frequency_response(P, w).complex).ravel()
    k = np.asarray(control.frequency_response(ctrl.sys, w).complex).ravel()
    alpha_grid = float(np.min(_siso_mu_alpha(p, k)))
    assert dm.io.alpha <= alpha_grid * (1 + 1e-6)  # guaranteed: below the exact margin
    assert alpha_grid <= dm.io.alpha_upper * (1 + 1e-6)  # the destabilising size is above it
    assert dm.io.alpha_upper / dm.io.alpha < 1.02
    # perturbing inputs and outputs at once can only lower the loop-at-a-time margin
    (lat,) = disk_margins_loop_at_a_time(rig_loop_transfer(model, ctrl))
    assert dm.io.alpha <= lat.alpha * (1 + 1e-9)
    assert dm.lines()[-1].startswith("  inputs and outputs at once (1 actuators, 1 measurements): disk margin "
                                     f"{dm.io.alpha:.3f}")


def test_io_plant_is_the_wired_loop():
    """-K P of rig_io_plant is rig_loop_transfer's L (the wiring rule of close_loop) on a MIMO
    design (stage-on-avis skyhook: three accelerations, three actuators)."""
    rig = rigs.load("stage-on-avis")
    res = designs.design(rig, "skyhook")
    model = rig.derive("kane")
    P = rig_io_plant(model, res.controller)
    assert list(P.output_labels) == res.controller.input_names and list(P.input_labels) == res.controller.output_names
    w = np.logspace(0, 3, 40)
    mine = np.asarray(control.frequency_response(-1.0 * res.controller.sys * P, w).complex)
    L = np.asarray(control.frequency_response(rig_loop_transfer(model, res.controller), w).complex)
    assert np.max(np.abs(mine - L)) <= 1e-9 * np.max(np.abs(L))


def test_report_row_matches_a_direct_call(stage_pid, tmp_path):
    rig, model, res = stage_pid
    html_path = report.report_command("stage-on-avis", "pid", tmp_path, echo=lambda s: None)
    text = html_path.read_text(encoding="utf-8")
    rows = _table(text, "disk-margins")
    io = [r for r in rows if r[0] == "inputs and outputs at once: disk margin"]
    assert len(io) == 1
    _, channels, alpha, upper, g0, g1, phase = io[0]
    assert channels == "F_a, e_delta_x"
    P = -1.0 * model.to_statespace(outputs=["delta_x"], inputs=["F_a"], floor=None)
    direct = disk_margin_io(P, res.controller.sys)
    assert float(alpha) == pytest.approx(direct.alpha, rel=2e-6)  # 6 significant digits in the page
    assert float(upper) == pytest.approx(direct.alpha_upper, rel=2e-6)
    assert float(g0) == pytest.approx(direct.gain_interval[0], rel=2e-6)
    assert float(g1) == pytest.approx(direct.gain_interval[1], rel=2e-6)
    assert float(phase) == pytest.approx(direct.phase_margin_deg, rel=2e-6)
    lat = [r for r in rows if r[0] == "loop at a time"]
    assert [r[1] for r in lat] == ["F_a"]
    assert re.search(r"relative margin <b class=\"(ok|bad)\">(clear|marginal)</b>", text)


def test_not_available_is_said_not_hidden(stage_pid):
    rig, model, res = stage_pid
    # a feedforward controller reads the floor: no loop through the plant
    ff = designs.design(rig, "floor-ff").controller
    assert design_margins(model, ff) is None and rig_io_plant(model, ff) is None
    assert rig_io_disk_margin(model, ff) is None
    # a discrete controller on the continuous model: the loop margins fail to wire, the
    # input/output margin says why
    kd = dataclasses.replace(res.controller, sys=control.c2d(res.controller.sys, 1e-4))
    with pytest.raises(ValueError):
        design_margins(model, kd)
    off = design_margins(model, res.controller, io=False)
    assert off.io is None and "io=False" in off.io_note and "not available" in off.io_line()
    rows = report.disk_margin_rows(off)
    assert rows[-1][0].startswith("inputs and outputs at once: not available") and np.isnan(rows[-1][2])


def test_bad_inputs_name_the_argument(stage_pid):
    rig, model, res = stage_pid
    with pytest.raises(InputError, match="model"):
        rig_io_plant("stage", res.controller)
    with pytest.raises(InputError, match="controller"):
        rig_io_plant(model, object())


def _table(html: str, cls: str) -> list[list[str]]:
    p = _Page()
    p.feed(html)
    return p.tables[cls][1:]
