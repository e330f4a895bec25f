"""Floor feedforward (seed 000 eq. 10) with weak integrators (eq. 17) and actuator pole (eqs. 29-30).

The floor enters eq. (1) as the force K0 x0 + D0 x0'.  Measuring the floor acceleration
a0 = x0'' and applying B_act F = -(K0/s^2 + D0/s) a0 (eq. 10) cancels it exactly.  The
pure integrators drift, so eq. (17) replaces each 1/s by a weak integrator
1/(s + w_wi): the floor velocity and position are estimated as

    v0_hat = a0 / (s + w_wi),   x0_hat = a0 / (s + w_wi)^2,

and F = -G (D0 v0_hat + K0 x0_hat) with G the exact left inverse of the actuator columns
of B (the floor force must lie in their range, checked).  The residual floor force is
K0 x0 (2 s w + w^2)/(s + w)^2 + D0 x0 s w/(s + w): the cancellation ratio is ~ 2 w_wi / w
above the corner, exact as w_wi -> 0.

Voltage-driven voice coils (eq. 29): F = k_m w_a/(s + w_a) V.  With ``actuator`` given the
controller outputs voltages V = k_m^-1 (s/w_a + 1) F (eq. 30: (A s + I), A = diag(1/w_a)),
still proper because the weak integrators supply two poles.

:func:`floor_transmissibility` closes skyhook (+ optionally this feedforward) around the
model and returns |payload acceleration / floor acceleration| per axis (= the displacement
transmissibility), passive vs skyhook vs skyhook + floor feedforward.  numpy, python-control.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import control
import numpy as np

from avis_design.closed_loop import close_loop
from avis_design.controller import Controller, Signal
from avis_design.controllers.skyhook import skyhook
from avis_design.frequency import response
from avis_design.mechanics.model import MechanicalModel


@dataclass(frozen=True)
class ActuatorModel:
    """Voltage-driven actuators F_i = k_m,i w_a,i / (s + w_a,i) V_i (seed 000 eq. 29).

    ``k_m`` in N/V (N m/V for a moment), ``pole_hz`` = w_a / (2 pi); scalars or one per actuator.
    """

    k_m: float | Sequence[float]
    pole_hz: float | Sequence[float]

    def arrays(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        k = np.broadcast_to(np.asarray(self.k_m, dtype=float), (n,)).copy()
        p = np.broadcast_to(np.asarray(self.pole_hz, dtype=float), (n,)).copy()
        if not (np.all(np.isfinite(k)) and np.all(k != 0)):
            raise ValueError(f"actuator constants k_m must be finite and non-zero, got {k}")
        if not (np.all(np.isfinite(p)) and np.all(p > 0)):
            raise ValueError(f"actuator poles must be finite and positive (Hz), got {p}")
        return k, 2 * np.pi * p

    def statespace(self, names: Sequence[str]) -> control.StateSpace:
        """V -> F of the actuators (inputs ``V_<F>``, outputs ``<F>``)."""
        k, w = self.arrays(len(names))
        return control.ss(-np.diag(w), np.diag(w), np.diag(k), np.zeros((len(names),) * 2),
                          inputs=[voltage_name(n) for n in names], outputs=list(names), name="actuators")


def voltage_name(force: str) -> str:
    return f"V_{force}"


def floor_force_gains(model: MechanicalModel, actuators: Sequence[str], **overrides) -> tuple[np.ndarray, np.ndarray]:
    """(G_D0, G_K0): actuator forces F = -(G_D0 x0' + G_K0 x0) that cancel the floor force exactly."""
    num = model.numeric(**overrides)
    act = [model.inputs.index(a) for a in actuators]
    B = num.B[:, act]
    G = np.linalg.pinv(B)
    for name, mat in (("K0", num.K0), ("D0", num.D0)):
        resid = B @ (G @ mat) - mat
        if np.max(np.abs(resid)) > 1e-9 * max(1.0, np.max(np.abs(mat))):
            raise ValueError(f"floor feedforward: the floor force {name} x0 is not in the range of actuators "
                             f"{list(actuators)}; choose actuators that act on every suspended coordinate")
    return G @ num.D0, G @ num.K0


def floor_feedforward(
    model: MechanicalModel,
    *,
    weak_integrator_hz: float = 0.1,
    actuators: Sequence[str] = ("F_x", "F_z", "M"),
    actuator: ActuatorModel | None = None,
    **overrides: float,
) -> Controller:
    """Floor-acceleration feedforward, eq. (10) with weak integrators (eq. 17).

    Inputs: the floor accelerations ``<x0>_ddot`` (m/s^2, rad/s^2, in ``model.floor_inputs``
    order).  Outputs: the forces ``actuators`` (N, N m) or, with ``actuator``, the voltages
    ``V_<actuator>`` (V) including the inverse actuator pole (eq. 30).  ``overrides`` are
    parameter values of the model the feedforward is computed from.
    """
    wwi_hz = float(weak_integrator_hz)
    if not np.isfinite(wwi_hz) or wwi_hz <= 0:
        raise ValueError(f"weak_integrator_hz must be a finite positive corner (Hz), got {weak_integrator_hz!r} "
                         "(0 is a pure integrator, which drifts: eq. 17)")
    actuators = tuple(actuators)
    unknown = [a for a in actuators if a not in model.inputs]
    if unknown or not actuators:
        raise ValueError(f"unknown actuators {unknown or actuators}; the model has {list(model.inputs)}")
    GD, GK = floor_force_gains(model, actuators, **overrides)
    nf, na = len(model.floor_inputs), len(actuators)
    w = 2 * np.pi * wwi_hz
    I, Z = np.eye(nf), np.zeros((nf, nf))
    # states: [v_hat (nf), x_hat (nf)];  v_hat' = -w v_hat + a0,  x_hat' = -w x_hat + v_hat
    A = np.block([[-w * I, Z], [I, -w * I]])
    B = np.vstack([I, Z])
    C = -np.hstack([GD, GK])  # F = -(GD v_hat + GK x_hat)
    D = np.zeros((na, nf))
    if actuator is not None:
        k_m, w_a = actuator.arrays(na)
        # s F = C (A xi + B a0);  V = k_m^-1 (F + s F / w_a)
        Kinv = np.diag(1 / k_m)
        Ainv = np.diag(1 / w_a)
        C, D = Kinv @ (C + Ainv @ C @ A), Kinv @ (Ainv @ C @ B)
        out_names = [voltage_name(a) for a in actuators]
        out_units = ["V"] * na
    else:
        out_names = list(actuators)
        out_units = [model.input_units[model.inputs.index(a)] for a in actuators]
    in_names = [f"{f}_ddot" for f in model.floor_inputs]
    in_units = [f"{u}/s^2" for u in model.floor_units]
    sys = control.ss(A, B, C, D, inputs=in_names, outputs=out_names, name="floor_ff")
    figures = {"weak_integrator_hz": wwi_hz, "actuators": list(actuators),
               "D0_gain": GD.tolist(), "K0_gain": GK.tolist()}
    if actuator is not None:
        k_m, w_a = actuator.arrays(na)
        figures.update({"actuator_k_m": k_m.tolist(), "actuator_pole_hz": (w_a / (2 * np.pi)).tolist()})
    return Controller(
        sys=sys, kind="floor_ff", rig=model.rig,
        inputs=tuple(Signal(n, u, "floor acceleration (accelerometer)") for n, u in zip(in_names, in_units)),
        outputs=tuple(Signal(n, u) for n, u in zip(out_names, out_units)),
        figures=figures,
    )


def weak_integrator_drift_rms(density: float | Sequence[float], weak_integrator_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """RMS of the weakly integrated white sensor noise (eq. 17): ``(velocity, position)`` errors
    of v0_hat = n / (s + w) and x0_hat = n / (s + w)^2 for a one-sided noise density ``density``
    (m/s^2/sqrt(Hz) or rad/s^2/sqrt(Hz)), w = 2 pi ``weak_integrator_hz``.  Closed form:
    var(v0_hat) = N^2 / (4 w), var(x0_hat) = N^2 / (8 w^3).  The payload follows x0_hat
    quasi-statically through the feedforward, so this is the drift the corner costs."""
    w = 2 * np.pi * float(weak_integrator_hz)
    if not np.isfinite(w) or w <= 0:
        raise ValueError(f"weak_integrator_hz must be a finite positive corner (Hz), got {weak_integrator_hz!r}")
    N = np.asarray(density, dtype=float)
    if np.any(~np.isfinite(N)) or np.any(N < 0):
        raise ValueError(f"noise densities must be finite and >= 0, got {density!r}")
    return N / np.sqrt(4 * w), N / np.sqrt(8 * w**3)


def floor_plant(model: MechanicalModel, outputs: Sequence[str], *, actuator: ActuatorModel | None = None,
                actuators: Sequence[str] = ("F_x", "F_z", "M"), **overrides) -> control.StateSpace:
    """Plant with the floor entering as acceleration (inputs ``floor_<x0>_ddot``), the measured
    floor accelerations as extra outputs ``<x0>_ddot``, and, with ``actuator``, extra voltage
    inputs ``V_<F>`` acting through the actuator pole on the same forces."""
    P = model.to_statespace(outputs=list(outputs), floor="acceleration", **overrides)
    nf = len(model.floor_inputs)
    nu = len(model.inputs)
    A, B, C, D = (np.asarray(m, dtype=float) for m in (P.A, P.B, P.C, P.D))
    # measured floor acceleration = the floor input (a perfect accelerometer)
    C = np.vstack([C, np.zeros((nf, A.shape[0]))])
    D = np.vstack([D, np.hstack([np.zeros((nf, nu)), np.eye(nf)])])
    in_names = list(model.inputs) + [f"floor_{f}_ddot" for f in model.floor_inputs]
    out_names = list(outputs) + [f"{f}_ddot" for f in model.floor_inputs]
    states = list(P.state_labels)
    if actuator is not None:
        k_m, w_a = actuator.arrays(len(actuators))
        n0 = A.shape[0]
        na = len(actuators)
        Bf = B[:, [model.inputs.index(a) for a in actuators]]
        Df = D[:, [model.inputs.index(a) for a in actuators]]
        A = np.block([[A, Bf * k_m], [np.zeros((na, n0)), -np.diag(w_a)]])
        B = np.block([[B, np.zeros((n0, na))], [np.zeros((na, B.shape[1])), np.diag(w_a)]])
        C = np.hstack([C, Df * k_m])
        D = np.hstack([D, np.zeros((D.shape[0], na))])
        in_names += [voltage_name(a) for a in actuators]
        states += [f"{a}_actuator" for a in actuators]
    return control.ss(A, B, C, D, inputs=in_names, outputs=out_names, states=states, name=P.name)


def floor_transmissibility(
    model: MechanicalModel,
    f_hz: np.ndarray,
    *,
    weak_integrator_hz: float | None = 0.1,
    zeta: float = 1.0,
    skyhook_weak_integrator_hz: float = 0.5,
    actuator: ActuatorModel | None = None,
    invert_actuator: bool = True,
    pairs: Sequence[tuple[str, str]] = (("x0", "x1"), ("z0", "z1"), ("theta0", "theta")),
    **plant_overrides: float,
) -> dict:
    """|a_payload / a_floor| over ``f_hz`` for ``pairs`` (floor coordinate, payload coordinate).

    Returns ``{"passive": {pair: mag}, "skyhook": {...}, "skyhook+ff": {...}}`` (the last
    missing when ``weak_integrator_hz`` is None).  Skyhook (accelerometers, ``zeta``) acts
    with ideal force actuators; with ``actuator`` the floor feedforward drives voltages
    through the actuator pole (eq. 29), compensated when ``invert_actuator`` (eq. 30).
    ``plant_overrides`` perturb the plant only (controllers use the nominal values).
    """
    f_hz = np.asarray(f_hz, dtype=float)
    if f_hz.ndim != 1 or f_hz.size == 0 or np.any(f_hz <= 0) or not np.all(np.isfinite(f_hz)):
        raise ValueError("f_hz must be a non-empty 1-D array of positive frequencies (Hz)")
    outs = [f"{c}_ddot" for c in model.coordinates]
    P = floor_plant(model, outs, actuator=actuator, **plant_overrides)
    sky = skyhook(model, axes=("x1", "z1", "theta"), actuators=("F_x", "F_z", "M"), zeta=zeta,
                  sensor="acceleration", weak_integrator_hz=skyhook_weak_integrator_hz)
    floor_in = [f"floor_{f}_ddot" for f in model.floor_inputs]
    w = 2 * np.pi * f_hz

    def mags(sys):
        resp = response(sys, w)  # in the order of f_hz (python-control sorts its grid)
        ins, outs_ = list(sys.input_labels), list(sys.output_labels)
        return {(a, b): np.abs(resp[outs_.index(f"{b}_ddot"), ins.index(f"floor_{a}_ddot")]) for a, b in pairs}

    result = {"passive": mags(P), "skyhook": mags(close_loop(P, [sky], exogenous=floor_in))}
    if weak_integrator_hz is not None:
        ff = floor_feedforward(model, weak_integrator_hz=weak_integrator_hz,
                               actuator=actuator if (actuator is not None and invert_actuator) else None)
        if actuator is not None and not invert_actuator:
            # same force gains, the voltage is the force divided by the static actuator constant
            k_m, _ = actuator.arrays(ff.sys.noutputs)
            s = ff.sys
            ff = Controller(control.ss(s.A, s.B, np.diag(1 / k_m) @ s.C, np.diag(1 / k_m) @ s.D,
                                       inputs=list(s.input_labels),
                                       outputs=[voltage_name(o) for o in s.output_labels]),
                            ff.kind, ff.rig, ff.inputs,
                            tuple(Signal(voltage_name(o.name), "V") for o in ff.outputs), ff.figures)
        result["skyhook+ff"] = mags(close_loop(P, [sky, ff], exogenous=floor_in))
    return result
