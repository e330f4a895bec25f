"""Skyhook, PID and feedforward on stage-on-avis, checked in closed loop."""

import control
import numpy as np
import pytest
import sympy as sp

from avis_design import designs
from derivations.designs import stage_on_avis as stage_designs
from avis_design.closed_loop import close_loop, pole_summary
from avis_design.controller import Controller, Signal
from avis_design.controllers import pid_for_crossover, skyhook, stage_feedforward
from avis_design.controllers.skyhook import skyhook_damping_matrix
from derivations import stage_on_avis as d


def test_skyhook_damping_matrix_gives_modal_damping():
    M = np.diag([2.0, 3.0])
    K = np.array([[300.0, -100.0], [-100.0, 200.0]])
    C = skyhook_damping_matrix(M, K, 0.3)
    w2, phi = np.linalg.eig(np.linalg.solve(M, K))
    import scipy.linalg

    w2, phi = scipy.linalg.eigh(K, M)
    modal = phi.T @ C @ phi
    np.testing.assert_allclose(np.diag(modal), 2 * 0.3 * np.sqrt(w2), rtol=1e-12)
    np.testing.assert_allclose(modal - np.diag(np.diag(modal)), 0, atol=1e-10)


@pytest.mark.parametrize("sensor", ["velocity", "acceleration"])
def test_skyhook_gives_critical_damping_on_suspension_modes(stage_rig, sensor):
    result = stage_designs.stage_skyhook(stage_rig, zeta=1.0, sensor=sensor)
    assert result.closed_loop.stable
    assert result.figures["closed_loop_min_suspension_damping"] > 0.9
    assert result.open_loop.damping.min() < 0.02  # passive: lightly damped


def test_skyhook_lower_zeta_is_reproduced(stage_rig):
    """zeta = 0.3 skyhook (velocity) gives closed-loop suspension damping near 0.3, from the poles."""
    model = stage_rig.derive()
    plant = model.to_statespace(outputs=["x1_dot", "z1_dot", "theta_dot"], floor=None)
    sky = skyhook(model, axes=("x1", "z1", "theta"), actuators=("F_x", "F_z", "M"), zeta=0.3, sensor="velocity")
    cl = pole_summary(close_loop(plant, [sky]))
    sel = (cl.frequencies_hz > 15) & (cl.frequencies_hz < 40)
    assert np.all(np.abs(cl.damping[sel] - 0.3) < 0.05)


def test_skyhook_bad_input(stage_kane):
    with pytest.raises(ValueError, match="zeta"):
        skyhook(stage_kane, zeta=-1)
    with pytest.raises(ValueError, match="sensor"):
        skyhook(stage_kane, sensor="laser")


def test_stage_pid_crossover_and_margins(stage_rig):
    result = stage_designs.stage_pid(stage_rig, fc_hz=120.0)
    f = result.figures
    assert f["crossover_hz"] == pytest.approx(120.0, rel=1e-3)
    assert 35 < f["phase_margin_deg"] < 65
    assert f["modulus_margin"] > 0.5
    assert result.closed_loop.stable


def test_pid_crossover_on_a_mass_line():
    """Textbook: mass line 1/(m s^2) with the fc/3, 3fc, fc/10 rule -> |L(j wc)| = 1, PM ~ 48 deg."""
    m = 0.15
    plant = control.tf([1], [m, 0, 0])
    pid = pid_for_crossover(plant, 50.0, input_signal=Signal("e", "m"), output_signal=Signal("F", "N"))
    L = plant * pid.sys
    mag = abs(complex(np.squeeze(L(2j * np.pi * 50.0))))
    assert mag == pytest.approx(1.0, rel=1e-9)
    # phase of the lead-lag at wc: atan(3) - atan(1/3) = 53.1 deg, integrator costs atan(0.1) = 5.7 deg
    assert pid.figures["phase_margin_deg"] == pytest.approx(np.degrees(np.arctan(3) - np.arctan(1 / 3) - np.arctan(0.1)), abs=0.5)


def test_pid_bad_input():
    with pytest.raises(ValueError, match="SISO"):
        pid_for_crossover(control.ss(np.eye(2) * -1, np.eye(2), np.eye(2), 0), 10, input_signal=Signal("e", "m"),
                          output_signal=Signal("F", "N"))
    with pytest.raises(ValueError, match="positive"):
        pid_for_crossover(control.tf([1], [1, 0, 0]), -5, input_signal=Signal("e", "m"), output_signal=Signal("F", "N"))


def test_feedforward_reproduces_seed_eqs_11_and_14(stage_kane):
    """F = B^-1 (M, D, K) e_a: stage row = eq. (11), AVIS rows = eq. (14)."""
    ff = stage_feedforward(stage_kane)
    r, rd, rdd = sp.symbols("r rdot rddot")
    F = (ff.G2 * rdd + ff.G1 * rd + ff.G0 * r).applyfunc(sp.expand)
    eq11 = d.m_a * rdd + d.d_a * rd + d.k_a * r
    eq14 = [d.m_a * rdd, 0, d.h_a * d.m_a * rdd - d.m_a * d.g * r]
    assert sp.simplify(F[3] - eq11) == 0
    for i in range(3):
        assert sp.simplify(F[i] - eq14[i]) == 0, i


def test_feedforward_needs_square_B(stage_kane):
    import dataclasses

    with pytest.raises(ValueError, match="square B"):
        stage_feedforward(dataclasses.replace(stage_kane, B=stage_kane.B[:, :3], inputs=stage_kane.inputs[:3],
                                              input_units=stage_kane.input_units[:3]))


def test_controller_validates_signal_counts():
    with pytest.raises(ValueError, match="2 inputs but 1"):
        Controller(control.ss([], [], [], np.zeros((1, 2))), "k", "r", (Signal("a", "m"),), (Signal("u", "N"),))
    with pytest.raises(ValueError, match="NaN"):
        Controller(control.ss([], [], [], [[np.nan]]), "k", "r", (Signal("a", "m"),), (Signal("u", "N"),))


def test_unknown_design(stage_rig):
    with pytest.raises(ValueError, match="no 'lqg' design"):
        designs.design(stage_rig, "lqg")
