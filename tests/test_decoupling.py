"""Static (seed 002 eq. 67) and modal (seed 001) decoupling, PID per axis, double loop."""

import math

import control
import numpy as np
import pytest
import sympy as sp

from avis_design.closed_loop import close_loop, pole_summary
from avis_design.controllers import decoupling as dc
from avis_design.margins import classical_margins
from avis_design.mechanics.model import MechanicalModel


M = np.diag([2.0, 1.0])
K = np.array([[300.0, -100.0], [-100.0, 200.0]])
D = np.array([[2.0, -0.5], [-0.5, 1.0]])
B = np.array([[1.0, 0.0, 1.0], [0.0, 1.0, -1.0]])  # 3 actuators on 2 coordinates


def two_dof() -> MechanicalModel:
    Z = sp.zeros(2, 0)
    m = MechanicalModel("two-dof", "test", sp.Matrix(M), sp.Matrix(D), sp.Matrix(K), sp.Matrix(B), Z, Z,
                        ("q1", "q2"), ("m", "m"), ("F1", "F2", "F3"), ("N", "N", "N"), (), (), ())
    return m.with_values({}, rig="two-dof")


def test_static_decoupling_eq67():
    dec = dc.static_decoupling(M, D, K, B, compensate_damping=True)
    assert B @ dec.T_out == pytest.approx(M)                          # B B* M = M (M* = M, B B* = I)
    Kcl = np.linalg.solve(M, K - B @ dec.Kc)
    Dcl = np.linalg.solve(M, D - B @ dec.Dc)
    assert Kcl == pytest.approx(np.diag(np.diag(Kcl)))                 # stiffness decoupled (K* = K - K')
    assert Dcl == pytest.approx(np.diag(np.diag(Dcl)))
    assert np.diag(Kcl) == pytest.approx([150.0, 200.0]) and dec.wn2 == pytest.approx([150.0, 200.0])
    assert dec.residual_coupling == pytest.approx(0.0, abs=1e-12)
    # the seed's version keeps the damping: residual coupling = |(M^-1 D)_12| / max diag
    keep = dc.static_decoupling(M, D, K, B)
    assert keep.residual_coupling == pytest.approx(0.5 / 1.0)
    with pytest.raises(ValueError, match="cannot drive every coordinate"):
        dc.static_decoupling(M, D, K, np.array([[1.0, 1.0], [1.0, 1.0]]))


def test_modal_decoupling():
    dec = dc.modal_decoupling(M, D, K, B)
    w2, _ = np.linalg.eig(np.linalg.solve(M, K))
    assert dec.wn2 == pytest.approx(np.sort(w2.real))
    Tin_inv = np.linalg.inv(dec.T_in)                                   # = Phi
    assert Tin_inv.T @ M @ Tin_inv == pytest.approx(np.eye(2))          # mass-normalised
    assert Tin_inv.T @ K @ Tin_inv == pytest.approx(np.diag(dec.wn2))
    assert Tin_inv.T @ B @ dec.T_out == pytest.approx(np.eye(2))        # modal input matrix = I


@pytest.mark.parametrize("terms,fc,pm,den", [("PID", 5.0, 45.0, [1.0, 0.5, 150.0]), ("PD", 5.0, 40.0, [1.0, 0.5, 150.0]),
                                             ("PI", 1.0, 60.0, [1.0, 1.0])])
def test_tune_pid_places_crossover_and_phase_margin(terms, fc, pm, den):
    plant = control.tf([1.0], den)
    pid = dc.tune_pid(plant, fc, pm, terms=terms)
    m = classical_margins(plant * pid.tf())
    assert m.phase_margin_deg == pytest.approx(pm, abs=1e-6)
    assert m.wgc == pytest.approx(2 * math.pi * fc, rel=1e-6)
    assert np.max(control.feedback(plant * pid.tf(), 1).poles().real) < 0


def test_tune_pid_refuses_unreachable_phase():
    with pytest.raises(ValueError, match="negative PI gains"):
        dc.tune_pid(control.tf([1.0], [1.0, 0.0, 0.0]), 1.0, 30.0, terms="PI")  # double integrator


def test_double_loop_axis():
    plant = control.tf([1.0], [1.0, 0.5, 150.0])
    loop = dc.AxisLoop(outer_fc_hz=8.0, outer_pm_deg=45.0, inner="acceleration", inner_fc_hz=40.0, inner_terms="I")
    C_out, C_in, fig = dc.axis_controller(plant, loop)
    s = control.tf("s")
    inner = control.feedback(C_in * plant, s**2)
    m = classical_margins(inner * C_out)
    assert m.phase_margin_deg == pytest.approx(45.0, abs=1e-6)
    assert fig["inner"]["loop_gain_at_fc"] == pytest.approx(1.0)
    m_in = classical_margins(C_in * plant * s**2)  # I-control of the acceleration: ~90 deg
    assert m_in.phase_margin_deg > 80


def test_folded_controller_equals_per_axis_loops():
    model = two_dof()
    num = model.numeric()
    dec = dc.static_decoupling(num.M, num.D, num.K, num.B, axes=model.coordinates, compensate_damping=True)
    loop = dc.AxisLoop(outer_fc_hz=6.0, outer_pm_deg=45.0, inner="acceleration", inner_fc_hz=30.0, inner_terms="I")
    with pytest.raises(ValueError, match="velocity sensors"):
        dc.decoupled_controller(model, dec, loop, position_sensors=["q1", "q2"], acceleration_sensors=["q1_ddot", "q2_ddot"])
    C = dc.decoupled_controller(model, dec, loop, position_sensors=["q1", "q2"],
                                velocity_sensors=["q1_dot", "q2_dot"], acceleration_sensors=["q1_ddot", "q2_ddot"])
    assert C.input_names == ["q1", "q2", "q1_dot", "q2_dot", "q1_ddot", "q2_ddot"]
    assert C.output_names == ["F1", "F2", "F3"]
    plant = model.to_statespace(outputs=C.input_names, floor=None)
    cl = close_loop(plant, [C])
    ps = pole_summary(cl)
    assert ps.stable and ps.verdict == "stable" and ps.warnings == ()
    assert C.sys.nstates == 6  # per axis: one C_in integrator, the outer PID's integrator and filter
    # independent: the poles of the two SISO axis loops (plant 1/(s^2 + c s + wn2))
    s = control.tf("s")
    expected = []
    for i in range(2):
        C_out, C_in, _ = dc.axis_controller(dec.axis_plant(i), loop)
        # minimal: C_in (C_out + s^2) once; the unsimplified C_in C_out + C_in s^2 keeps a pole at 0
        Ltot = control.minreal(dec.axis_plant(i) * (C_in * C_out + C_in * s**2), verbose=False)
        expected += list(control.feedback(Ltot, 1).poles())
    got = np.sort_complex(np.round(ps.poles, 6))
    for p in expected:
        assert np.min(np.abs(ps.poles - p)) < 1e-5 * max(1.0, abs(p))
    assert len(got) >= len(expected)


def test_duplicated_inner_integrator_is_marginal_not_rounding_dependent():
    """The realisation v = -(C_in C_out) eta - C_in eta'' (two copies of C_in = ki/s) has, per
    axis, a conserved quantity (integral of the measured acceleration minus ki q'): a pole at
    exactly 0 that rounding puts at +-1e-14 (or +-2e-13 with another BLAS).  The verdict is
    "marginal" either way; decoupled_controller now shares C_in and has no such pole."""
    model = two_dof()
    num = model.numeric()
    dec = dc.static_decoupling(num.M, num.D, num.K, num.B, axes=model.coordinates, compensate_damping=True)
    loop = dc.AxisLoop(outer_fc_hz=6.0, outer_pm_deg=45.0, inner="acceleration", inner_fc_hz=30.0, inner_terms="I")
    names = ["q1", "q2", "q1_ddot", "q2_ddot"]
    V = None
    for i in range(2):
        C_out, C_in, _ = dc.axis_controller(dec.axis_plant(i), loop)
        pos, acc = np.zeros((1, 4)), np.zeros((1, 4))
        pos[0, i], acc[0, 2 + i] = 1.0, 1.0
        part = control.parallel(control.ss(-1.0 * C_in * C_out) * control.ss([], [], [], pos),
                                control.ss(-1.0 * C_in) * control.ss([], [], [], acc))
        ei = np.zeros((2, 1))
        ei[i] = 1
        part = control.ss([], [], [], ei) * part
        V = part if V is None else control.parallel(V, part)
    F = control.ss([], [], [], dec.T_out) * V
    F = control.parallel(F, control.ss([], [], [], np.hstack([dec.Kc, np.zeros((3, 2))])))
    from avis_design.controller import Controller, Signal
    sys = control.ss(F.A, F.B, F.C, F.D, inputs=names, outputs=["F1", "F2", "F3"])
    C = Controller(sys, "dup", "two-dof", tuple(Signal(n, "m") for n in names), tuple(Signal(f, "N") for f in ("F1", "F2", "F3")))
    ps = pole_summary(close_loop(model.to_statespace(outputs=names, floor=None), [C]))
    on_axis = np.abs(ps.poles.real) <= ps.tolerance
    assert ps.verdict == "marginal" and not ps.stable and int(on_axis.sum()) == 2
    assert np.max(np.abs(ps.poles[on_axis])) < 1e-9 and np.all(ps.poles[~on_axis].real < -1.0)
    assert any("marginal" in w for w in ps.warnings) and "verdict: marginal" in ps.table()


def test_modal_velocity_feedback_on_tcn25():
    from avis_design import rigs
    model = rigs.load("tcn25").derive("kane")
    num = model.numeric()
    dec = dc.modal_decoupling(num.M, num.D, num.K, num.B)
    assert dec.residual_coupling < 0.1  # near-proportional damping
    zeta = 0.7
    # skyhook gain per mode: closed-loop modal damping (c_i + kp)/(2 w_i) = zeta
    loops = [dc.AxisLoop(inner="velocity", inner_gain=float(2 * zeta * math.sqrt(w2) - c))
             for w2, c in zip(dec.wn2, dec.c)]
    geos = [s.name for s in model.sensors]
    C = dc.decoupled_controller(model, dec, loops, velocity_sensors=geos)
    assert C.sys.nstates == 0 and C.output_names == list(model.inputs)
    cl = close_loop(model.to_statespace(outputs=geos, floor=None), [C])
    ps = pole_summary(cl)
    assert ps.stable and np.min(ps.damping) == pytest.approx(zeta, abs=0.05)  # residual coupling ~5 %



