"""The relative-margin verdict of :class:`avis_design.closed_loop.PoleSummary`: a closed loop
stable by less than MARGIN_RTOL of the passive reference's slowest rate is reported
"marginal" (verdict line, warning, HTML), without changing the rounding verdict."""

from pathlib import Path

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from avis_design import closed_loop as clm
from avis_design import designs, rigs
from avis_design.closed_loop import MARGIN_RTOL, passive_scale, pole_summary
from avis_design.designs.base import DesignResult

GRANITE = Path(__file__).parent / "data" / "stranger" / "granite_table.toml"


def _modes(*poles) -> control.StateSpace:
    """A block-diagonal system with the given poles (complex ones with their conjugates)."""
    blocks = []
    for p in poles:
        p = complex(p)
        if p.imag == 0:
            blocks.append(np.array([[p.real]]))
        else:
            blocks.append(np.array([[p.real, p.imag], [-p.imag, p.real]]))
    from scipy.linalg import block_diag

    A = block_diag(*blocks)
    n = A.shape[0]
    return control.ss(A, np.ones((n, 1)), np.ones((1, n)), 0)


def _passive(w=9.36, zeta=0.1):
    """A damped mode of natural frequency w (|p| = w exactly) and a rigid-body pole at 0."""
    p = -zeta * w + 1j * w * np.sqrt(1 - zeta ** 2)
    return pole_summary(_modes(p, 0.0))


def test_scale_is_the_slowest_passive_rate_off_the_origin():
    ps = _passive(9.36)
    assert ps.verdict == "marginal"  # the rigid-body pole at 0 is on the boundary ...
    assert passive_scale(ps) == pytest.approx(9.36, rel=1e-12)  # ... and not the scale


def test_granite_like_slow_pole_is_marginal_and_reported():
    """The stranger granite table's passive slowest rate is 9.36 1/s; a closed-loop pole at
    -9e-5 1/s is 9.6e-6 of it: stable by rounding, marginal by the relative margin; at the
    design's -7.06e-3 1/s it is 7.5e-4: clear."""
    ref = _passive(9.36)
    slow = pole_summary(_modes(-9e-5, -10.5 + 15.8j, -19.0), passive=ref)
    assert slow.verdict == "stable" and slow.stable  # rounding cannot flip it ...
    assert slow.margin_verdict == "marginal"  # ... but it is tiny relative to the plant
    assert slow.relative_margin == pytest.approx(9e-5 / 9.36, rel=1e-9)
    assert any("relative margin marginal" in w for w in slow.warnings)
    assert "relative margin marginal" in slow.verdict_line()
    clear = pole_summary(_modes(-7.06e-3, -10.5 + 15.8j), passive=ref)
    assert clear.margin_verdict == "clear" and not any("relative margin" in w for w in clear.warnings)
    assert "marginal" not in clear.verdict_line()
    # with_reference (what DesignResult applies) gives the same verdict as passive=
    again = pole_summary(_modes(-9e-5, -10.5 + 15.8j, -19.0)).with_reference(ref)
    assert again.margin_verdict == "marginal" and again.relative_margin == slow.relative_margin


def test_no_reference_no_relative_verdict_and_unstable_loops_get_none():
    ps = pole_summary(_modes(-9e-5, -3.0))
    assert ps.margin_verdict == "" and np.isnan(ps.relative_margin)
    assert "of the slowest passive rate" not in ps.verdict_line()
    bad = pole_summary(_modes(+1e-3, -3.0), passive=_passive())
    assert bad.verdict == "unstable" and bad.margin_verdict == ""


def test_discrete_loop_judged_on_s_equals_log_z_over_dt():
    dt = 1e-3
    ref = pole_summary(control.c2d(_modes(-0.5 + 9.0j), dt))
    slow = pole_summary(control.c2d(_modes(-2e-5, -0.5 + 9.0j), dt), passive=ref)
    assert slow.scale == pytest.approx(abs(-0.5 + 9.0j), rel=1e-6)
    assert slow.margin_verdict == "marginal"
    assert slow.relative_margin == pytest.approx(2e-5 / abs(-0.5 + 9.0j), rel=1e-5)


@settings(max_examples=40, deadline=None)
@given(st.floats(1e-2, 1e4), st.floats(-7.0, -1.0).filter(lambda e: abs(e - np.log10(MARGIN_RTOL)) > 0.05))
def test_relative_margin_rule(scale, log_rel):
    """Any plant scale: the verdict is marginal exactly when margin / scale < MARGIN_RTOL
    (away from the threshold, where rounding of the ratio could flip it)."""
    rel = 10.0 ** log_rel
    ref = pole_summary(_modes(-0.05 * scale + 1j * scale * np.sqrt(1 - 0.05 ** 2)))
    ps = pole_summary(_modes(-rel * scale, -2 * scale), passive=ref)
    assert ps.scale == pytest.approx(scale, rel=1e-9)
    assert ps.relative_margin == pytest.approx(rel, rel=1e-6)
    assert ps.margin_verdict == ("marginal" if rel < MARGIN_RTOL else "clear")


def test_design_report_line_carries_the_relative_verdict():
    """DesignResult applies the open loop as the reference; its report says "marginal"."""
    from avis_design.controller import Controller, Signal

    ctrl = Controller(control.ss([], [], [], [[0.0]]), "null", "test", (Signal("y", "m"),), (Signal("u", "N"),))
    ol = _passive(9.36)
    res = DesignResult("test", ctrl, ol, pole_summary(_modes(-9e-5, -3.0 + 9.0j)))
    assert res.closed_loop.margin_verdict == "marginal"
    text = res.report()
    assert "closed loop: stable (margin 9e-05 1/s, 9.6e-06 of the slowest passive rate 9.36 1/s); " \
           "relative margin marginal (< 0.0001)" in text


def test_granite_hinf_design_relative_margin_against_the_plant():
    """The generic hinf design on the granite table (controller unchanged): the relative
    margin is the closed loop's -max Re p over the plant's slowest |p|, both recomputed here
    with numpy from the plant and the closed loop; a decoupled slow pole at -9e-5 1/s added
    to the very closed loop makes the verdict marginal."""
    rig = rigs.load(GRANITE)
    res = designs.design(rig, "hinf")
    model = rig.derive("kane")
    plant = model.to_statespace(outputs=res.controller.input_names, floor=None)
    cl = clm.close_loop(plant, [res.controller])
    p_plant = np.linalg.eigvals(np.asarray(plant.A))
    p_cl = np.linalg.eigvals(np.asarray(cl.A))
    scale = float(np.min(np.abs(p_plant)))
    margin = float(-np.max(p_cl.real))
    ps = res.closed_loop
    assert ps.scale == pytest.approx(scale, rel=1e-8)
    assert ps.relative_margin == pytest.approx(margin / scale, rel=1e-6)
    assert ps.margin_verdict == ("marginal" if margin / scale < MARGIN_RTOL else "clear")
    slowed = control.append(cl, control.ss([[-9e-5]], [[1.0]], [[1.0]], [[0.0]]))
    marg = pole_summary(slowed, passive=res.open_loop)
    assert marg.stable and marg.margin_verdict == "marginal"
    assert marg.relative_margin == pytest.approx(9e-5 / scale, rel=1e-6)
