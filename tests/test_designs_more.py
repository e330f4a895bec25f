"""Registered designs: cubic-hexapod hinf, two-path / two-path-symmetric hinf (and pid).

Each: gamma recomputed independently from the generalized plant and the exported
controller, closed loop stable, improvement vs passive with real numbers, sampled-data
loop stable at the design's rate, exportable."""

import control
import numpy as np
import pytest

from avis_design import export, rigs
from avis_design.closed_loop import close_loop, pole_summary
from avis_design.designs import available, design
from avis_design.discrete_check import sampled_data_check
from avis_design.synthesis import hinf_norm, lft_lower
from derivations import two_path_paths as paths


def _exportable(res, model, out_dir, fs):
    C = res.controller
    assert set(C.input_names) <= set(model.output_names())
    assert set(C.output_names) <= set(model.inputs)
    p = export.write(C, out_dir, fs_hz=fs, formats=("json",), force=True)
    back = export.read_json(p["json"])
    assert list(back.input_names) == C.input_names and list(back.output_names) == C.output_names


def test_registered():
    assert "hinf" in available("cubic-hexapod")
    assert "hinf" in available("two-path") and "hinf" in available("two-path-symmetric")


# -- cubic-hexapod -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def hexapod():
    rig = rigs.load("cubic-hexapod")
    return rig, rig.derive("kane"), design(rig, "hinf")


def test_hexapod_hinf_gamma_verified(hexapod):
    from derivations.designs.cubic_hexapod_hinf import hinf_plant
    from derivations import cubic_hexapod as ch

    rig, model, res = hexapod
    C = res.controller
    assert C.input_names == list(ch.MEASUREMENTS) and C.output_names == list(model.inputs)
    gp = hinf_plant(rig)
    assert list(gp.y) == C.input_names and list(gp.u) == C.output_names
    g, _ = hinf_norm(lft_lower(gp.P, C.sys, gp.nmeas, gp.ncon))
    assert g == pytest.approx(res.figures["gamma"], rel=1e-4)
    assert g < 0.6  # ~0.53: |T| and weighted compliance below bound = 2 with margin
    g_passive, _ = hinf_norm(lft_lower(gp.P, control.ss([], [], [], np.zeros((6, 6))), gp.nmeas, gp.ncon))
    assert g < 0.15 * g_passive


def test_hexapod_hinf_closed_loop_and_peaks(hexapod):
    rig, model, res = hexapod
    assert res.closed_loop.stable
    cl = pole_summary(close_loop(model.to_statespace(outputs=res.controller.input_names, floor=None),
                                 [res.controller]))
    assert cl.stable and cl.stability_margin > 0
    passive, active = res.figures["passive_peaks"], res.figures["active_peaks"]
    for axis in model.coordinates:
        assert passive[axis]["transmissibility"] > 7.5  # lightly damped legs: ~7.9-11
        assert active[axis]["transmissibility"] < 1.0  # ~0.65-1.0
        assert active[axis]["transmissibility"] < 0.1 * passive[axis]["transmissibility"]  # ratio ~11-12
        assert active[axis]["compliance_normalised"] < 0.15 * passive[axis]["compliance_normalised"]
    # roll-off: no controller pole far above the loop bandwidth (effort weight crossover ~555 Hz)
    assert res.figures["controller_fastest_pole_hz"] < 1.2 * res.figures["effort_rolloff_hz"]


def test_hexapod_hinf_sampled_and_export(hexapod, tmp_path):
    rig, model, res = hexapod
    fs = max(10_000.0, float(res.figures.get("min_sample_rate_hz", 0.0)))
    assert fs == 10_000.0
    assert sampled_data_check(rig.derive(), [res.controller], fs).stable
    _exportable(res, model, tmp_path, fs)


# -- two-path ------------------------------------------------------------------------------------
TWO_PATH = ("two-path", "two-path-symmetric")


@pytest.fixture(scope="module")
def two_path_results():
    out = {}
    for rid in TWO_PATH:
        rig = rigs.load(rid)
        out[rid] = (rig, rig.derive("kane"), design(rig, "hinf"))
    return out


@pytest.mark.parametrize("rid", TWO_PATH)
def test_two_path_hinf_gamma_verified(two_path_results, rid):
    from derivations.designs.two_path_hinf import design_controller, hinf_plant

    rig, model, res = two_path_results[rid]
    f = res.figures
    gp = hinf_plant(rig, alpha=f["alpha_shift_1_per_s"], bound=f["bound"], noise=f["noise"],
                    f_roll_hz=f["f_roll_hz"], fs_hz=f["min_sample_rate_hz"])
    kb = model.values["k_b1"] + model.values["k_b2"]
    Kd = design_controller(res.controller.sys, f["alpha_shift_1_per_s"], kb)
    g, _ = hinf_norm(lft_lower(gp.P, Kd, gp.nmeas, gp.ncon))
    assert g == pytest.approx(f["gamma"], rel=1e-4)
    lo, hi = f["gamma_bounds"]
    assert lo <= g <= hi * 1.1 and 2.0 < g < 3.5


@pytest.mark.parametrize("rid", TWO_PATH)
def test_two_path_hinf_closed_loop(two_path_results, rid):
    rig, model, res = two_path_results[rid]
    meas = res.controller.input_names
    from derivations import two_path as d

    assert meas == list(d.MEASUREMENTS) and res.controller.output_names == ["f_3", "f_4"]
    # the undamped real-stiffness rig (what the export check uses): stable with margin
    cl = pole_summary(close_loop(model.to_statespace(outputs=meas, floor=None), [res.controller]))
    assert res.closed_loop.stable and cl.stable and cl.stability_margin > 10.0  # ~37-45 1/s
    # and the viscous equivalent of the structural damping (eq. 6 at 200 Hz)
    visc = paths.viscous_model(rig, 200.0)
    assert pole_summary(close_loop(visc.to_statespace(outputs=meas, floor=None), [res.controller])).stable
    # the controller itself is stable and has no pole above the delay model's (fs / (1.5 pi) = 8.5 kHz)
    assert res.figures["controller_max_pole_real"] < 0
    fs = res.figures["min_sample_rate_hz"]
    assert res.figures["controller_fastest_pole_hz"] <= 1.001 * fs / (1.5 * np.pi)


@pytest.mark.parametrize("rid,min_ratio", [("two-path", 2.2), ("two-path-symmetric", 2.5)])
def test_two_path_hinf_receiver_reduction(two_path_results, rid, min_ratio):
    rig, model, res = two_path_results[rid]
    f = res.figures
    kb = model.values["k_b1"] + model.values["k_b2"]
    lo, hi = f["band_hz"]
    grid = np.linspace(lo, hi, 1401)
    for p in ("xi_m1_g2", "xi_m2_g2"):
        # passive peak, independently from the seed's complex-stiffness FRF (paths.frf)
        passive = float(np.abs(paths.frf(rig, grid, output=p)).max()) * kb
        assert passive == pytest.approx(f["passive_peak_receiver_response"][p], rel=1e-6)
        assert passive > 3.5  # ~3.6-4.5 (static value 0.5-0.6)
        assert f["peak_reduction_ratio"][p] > min_ratio  # 2.34/2.32 and 4.10/2.61
        assert f["active_peak_receiver_response"][p] < 2.0


@pytest.mark.parametrize("rid", TWO_PATH)
def test_two_path_hinf_sampled_and_export(two_path_results, rid, tmp_path):
    rig, model, res = two_path_results[rid]
    fs = max(10_000.0, float(res.figures.get("min_sample_rate_hz", 0.0)))
    assert fs == 40_000.0
    chk = sampled_data_check(rig.derive(), [res.controller], fs)
    assert chk.stable, chk.line()
    _exportable(res, model, tmp_path, fs)


def test_cubic_hexapod_pid_modal_velocity_feedback():
    """Modal-decoupled leg-velocity feedback at zeta = 0.5: stable, and the ~10x resonant
    transmissibility peaks of the passive hexapod drop to about 1.2."""
    from avis_design import designs, rigs

    res = designs.design(rigs.load("cubic-hexapod"), "pid", zeta=0.5)
    assert res.closed_loop.stable
    passive, active = res.figures["passive_peak_transmissibility"], res.figures["active_peak_transmissibility"]
    for axis in passive:
        assert passive[axis] > 7 and active[axis] < 1.3, axis
    with pytest.raises(ValueError, match="zeta"):
        designs.design(rigs.load("cubic-hexapod"), "pid", zeta=3.0)
