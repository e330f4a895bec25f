"""``design stage-on-avis --controller floor-ff``: seed 000 eq. (10) with weak integrators (17)
and the actuator pole (29-30), its transmissibility figures, drift, export and bad input."""

import json

import numpy as np
import pytest

from avis_design.controllers.floor_feedforward import floor_transmissibility, weak_integrator_drift_rms
from avis_design.designs import design


@pytest.fixture(scope="module")
def ff_design(stage_rig):
    return design(stage_rig, "floor-ff")


def test_reduction_follows_the_weak_integrator_residual(stage_rig, ff_design):
    """The feedforward's extra reduction over 10-100 Hz is ~ omega / (2 w_wi) (the residual of
    eq. 17 above the corner) and scales as 1 / corner; drift grows as corner^-1.5."""
    fig = ff_design.figures
    assert ff_design.closed_loop.stable
    assert fig["weak_integrator_hz"] == 0.03
    f_mid = np.sqrt(10.0 * 100.0)  # the band's log-centre: the median of a 1/f residual
    expect = 2 * np.pi * f_mid / (2 * 2 * np.pi * 0.03)
    for pair, red in fig["feedforward_reduction_10_100_hz"].items():
        assert 0.8 * expect < red < 1.4 * expect, pair
    other = design(stage_rig, "floor-ff", weak_integrator_hz=0.1).figures
    for pair, red in fig["feedforward_reduction_10_100_hz"].items():
        assert red / other["feedforward_reduction_10_100_hz"][pair] == pytest.approx(0.1 / 0.03, rel=0.05)
    for ax, d in fig["position_drift_from_floor_sensor_noise"].items():
        assert d / other["position_drift_from_floor_sensor_noise"][ax] == pytest.approx((0.1 / 0.03) ** 1.5, rel=1e-9)
    # printed transmissibility: skyhook + ff below skyhook alone above the corner, passive peak at the z mode
    tr = ff_design.controller.figures["transmissibility"]
    f = np.array(ff_design.controller.figures["transmissibility_f_hz"])
    for pair in tr["passive"]:
        assert np.all(np.array(tr["skyhook+ff"][pair])[f >= 5] < 0.1 * np.array(tr["skyhook"][pair])[f >= 5])
    assert tr["passive"]["z0->z1"][list(f).index(24.0)] > 10.0  # the vertical suspension mode (24.0 Hz)
    # the printed points are the transmissibility at those frequencies (python-control sorts the
    # grid it evaluates; the design asks for points, band and plot grid in one unsorted call)
    direct = floor_transmissibility(stage_rig.derive("kane"), f, weak_integrator_hz=0.03)
    for case, by_pair in tr.items():
        for (a, b), mag in direct[case].items():
            np.testing.assert_allclose(by_pair[f"{a}->{b}"], mag, rtol=1e-12)


def test_transmissibility_keeps_the_callers_frequency_order(stage_kane):
    f = np.array([24.0, 2.0, 100.0, 5.0, 24.0])
    shuffled = floor_transmissibility(stage_kane, f, weak_integrator_hz=0.1)
    order = np.argsort(f, kind="stable")
    ordered = floor_transmissibility(stage_kane, f[order], weak_integrator_hz=0.1)
    for case in shuffled:
        for pair, mag in shuffled[case].items():
            np.testing.assert_array_equal(mag[order], ordered[case][pair])


def test_voltage_outputs_invert_the_actuator_pole(stage_rig):
    """With voice coils (eq. 29) the outputs are voltages; eq. (30) restores the force design's
    cancellation, within the weak-integrator residual."""
    force = design(stage_rig, "floor-ff")
    volt = design(stage_rig, "floor-ff", actuator_pole_hz=200.0, actuator_k_m=2.5)
    assert volt.controller.output_names == ["V_F_x", "V_F_z", "V_M"]
    assert volt.controller.figures["actuator_pole_hz"] == [200.0] * 3
    for pair, red in force.figures["feedforward_reduction_10_100_hz"].items():
        assert volt.figures["feedforward_reduction_10_100_hz"][pair] == pytest.approx(red, rel=0.02)


def test_drift_closed_form_and_bad_input(stage_rig):
    v, x = weak_integrator_drift_rms([1e-6, 7e-6], 0.1)
    w = 2 * np.pi * 0.1
    np.testing.assert_allclose(x, np.array([1e-6, 7e-6]) / np.sqrt(8 * w**3))
    np.testing.assert_allclose(v, np.array([1e-6, 7e-6]) / np.sqrt(4 * w))
    with pytest.raises(ValueError, match="weak_integrator_hz"):
        weak_integrator_drift_rms(1e-6, 0.0)
    with pytest.raises(ValueError, match="densities"):
        weak_integrator_drift_rms(-1e-6, 0.1)
    with pytest.raises(ValueError, match="actuator_pole_hz"):
        design(stage_rig, "floor-ff", actuator_pole_hz=-5.0)
    with pytest.raises(ValueError, match="weak_integrator_hz"):
        design(stage_rig, "floor-ff", weak_integrator_hz=0.0)


def test_cli_exports_a_verified_file(tmp_path):
    from click.testing import CliRunner

    from avis_design.cli import main

    runner = CliRunner()
    res = runner.invoke(main, ["design", "stage-on-avis", "--controller", "floor-ff", "-O", "weak_integrator_hz=0.05",
                               "-o", str(tmp_path)], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    path = tmp_path / "stage-on-avis_floor_ff.json"
    assert (tmp_path / "stage-on-avis_floor_ff_design.png").stat().st_size > 10_000  # the transmissibility panels
    doc = json.loads(path.read_text())
    assert doc["checks"]["passed"]
    assert doc["metadata"]["figures"]["weak_integrator_hz"] == 0.05
    res = runner.invoke(main, ["verify", str(path)], catch_exceptions=False)
    assert res.exit_code == 0 and "result: PASS" in res.output
