"""H-infinity design for ``two-path`` and ``two-path-symmetric`` (seed 003): f_3, f_4 from MEASUREMENTS.

Goal: reduce the receiver motion due to the primary force w_1 -- the receiver mount
motions xi_m1_g2, xi_m2_g2 -- with the path control forces f_3, f_4, measuring the rig's
``MEASUREMENTS`` (xi_m1_g1, xi_m2_g1, xi_m2_g2: mount-point displacements, m).

Damping.  The model's real-stiffness matrices are undamped (D = 0; the seed's damping is
hysteretic, K + i H).  An undamped plant makes the H-infinity problem singular (modes and
u -> z zeros on the imaginary axis), and the exported controller is checked on exactly
that undamped plant (``tests/test_all_designs.py``).  We therefore do NOT rely on any
plant damping and design with an **alpha shift** instead: the design plant is the
undamped rig with ``A + alpha I`` (all its modes moved right by ``alpha`` 1/s, the "small
damping" taken away rather than added), and the exported controller is the synthesised
one shifted back, ``A_K - alpha I``.  The plant/controller loop matrix is then the design
loop's minus ``alpha I``: every closed-loop pole of the *undamped* rig has Re < -alpha
(in the design model, i.e. including the delay model below), whatever the real damping.
The performance is evaluated on the seed's structurally damped model (K + i H, frequency
domain) and compared with the passive rig.

Generalized plant (design model, signal scaling in brackets):

* rig outputs scaled by k_b = k_b1 + k_b2 (N/m; a unit output is the static receiver
  motion per N, so the weights are dimensionless) and the state balanced
  (``scipy.linalg.matrix_balance``) -- both only for numerical conditioning, undone in
  the exported controller;
* the computation delay + ZOH of the target (1.5 samples at ``fs_hz``) as a first-order
  Pade element on each control force;
* w: w_1 (N per unit) and sensor noise ``noise`` (static-compliance units, i.e.
  ``noise / k_b`` m per unit) on every measurement;
* z: xi_m1_g2, xi_m2_g2 weighted 1/``bound`` and f_3, f_4 weighted
  ``makeweight(0.1, 2 pi f_roll, 100)`` (N per N of w_1; rises 1000x above ``f_roll``
  = 100 Hz, so the controller rolls off: its fastest pole is the delay model's,
  fs / (1.5 pi) = 8.5 kHz at 40 kHz, reported as ``controller_fastest_pole_hz``).

Sample rate: ``fs_hz`` = 40 kHz (``min_sample_rate_hz``).  The controller observes the
undamped stack modes (1.1-1.6 kHz, controller poles there with zeta ~ 0.5-2.5 %): at
10 kHz the sampled-data loop (ZOH, Tustin, 1-sample delay) is unstable (max|z| ~ 1.0004),
at 20 kHz it is stable but the Tustin controller deviates 5.5 % from the continuous one
at 1 kHz (export verification tolerance 5 %); at 40 kHz both pass.

``u = K y``: displacements (m) -> forces (N).  ``gamma`` is the recomputed closed-loop
norm of the design problem (:func:`hinf_plant` with the synthesised controller,
:func:`design_controller` recovers it from the exported one).
"""

from __future__ import annotations

import control
import numpy as np
import scipy.linalg as sla

from avis_design.closed_loop import close_loop, pole_summary
from avis_design.controller import Controller, Signal
from avis_design.designs.base import DesignResult, register
from avis_design.rigs import Rig
from avis_design.synthesis import hinfsyn, makeweight
from avis_design.synthesis.plants import generalized_plant

PERFORMANCE = ("xi_m1_g2", "xi_m2_g2")
ACTUATORS = ("f_3", "f_4")
BAND_HZ = (50.0, 400.0)  # the four source/receiver modes (85-310 Hz); stack modes are > 1 kHz


def _measurements():
    from derivations import two_path as d

    return tuple(d.MEASUREMENTS)


def _kb(model) -> float:
    return float(model.values["k_b1"] + model.values["k_b2"])


def hinf_plant(rig: Rig, *, alpha: float = 30.0, bound: float = 1.0, noise: float = 0.1, f_roll_hz: float = 100.0,
               fs_hz: float = 40_000.0, model=None):
    """The design generalized plant (module docstring): alpha-shifted, scaled, with delay model."""
    if not (alpha > 0 and bound > 0 and noise > 0 and f_roll_hz > 0 and fs_hz > 0):
        raise ValueError("alpha, bound, noise, f_roll_hz and fs_hz must be positive")
    model = model or rig.derive("kane")
    kb = _kb(model)
    meas = list(_measurements())
    outs = list(dict.fromkeys([*PERFORMANCE, *meas]))
    ss = model.to_statespace(outputs=outs, floor=None)
    _, T = sla.matrix_balance(ss.A, permute=False, separate=False)
    Ti = np.linalg.inv(T)
    n = ss.nstates
    rig_ss = control.ss(Ti @ ss.A @ T + alpha * np.eye(n), Ti @ ss.B, kb * (ss.C @ T), kb * ss.D,
                        inputs=["w_1", "d_f_3", "d_f_4"], outputs=outs)
    num, den = control.pade(1.5 / fs_hz, 1)
    pd = control.tf2ss(control.tf(num, den))
    delay = control.append(pd, pd)
    delay = control.ss(delay.A + alpha * np.eye(delay.nstates), delay.B, delay.C, delay.D,
                       inputs=list(ACTUATORS), outputs=["d_f_3", "d_f_4"])
    full = control.interconnect([delay, rig_ss], inplist=["w_1", *ACTUATORS], outlist=outs,
                                inputs=["w_1", *ACTUATORS], outputs=outs)
    full = control.ss(full.A, full.B, full.C, full.D, inputs=["w_1", *ACTUATORS], outputs=outs)
    return generalized_plant(full, controls=list(ACTUATORS), measurements=meas,
                             performance={p: 1.0 / bound for p in PERFORMANCE},
                             control_weights={u: makeweight(0.1, 2 * np.pi * f_roll_hz, 100.0) for u in ACTUATORS},
                             disturbances={"w_1": 1.0}, noise={y: noise for y in meas})


def design_controller(ctrl_sys: control.StateSpace, alpha: float, kb: float) -> control.StateSpace:
    """The synthesised (design-coordinates) controller from the exported one."""
    return control.ss(np.asarray(ctrl_sys.A) + alpha * np.eye(ctrl_sys.nstates), np.asarray(ctrl_sys.B) / kb,
                      ctrl_sys.C, np.asarray(ctrl_sys.D) / kb)


def receiver_response(model, K: control.StateSpace | None, f_hz: np.ndarray) -> dict:
    """|xi_*_g2 / w_1| * k_b (dimensionless) on the structurally damped model K + i H,
    passive (K None) or with the continuous controller ``K`` (inputs MEASUREMENTS)."""
    from derivations import two_path as d

    num = model.numeric()
    Kc = d.complex_stiffness(model)
    meas = list(_measurements())
    outs = list(dict.fromkeys([*PERFORMANCE, *meas]))
    ss = model.to_statespace(outputs=outs, floor=None)
    Cq = np.asarray(ss.C)[:, :model.n]  # displacement outputs: C = [Cq, 0]
    B = np.asarray(num.B, dtype=float)  # inputs w_1, f_3, f_4
    iz = [outs.index(p) for p in PERFORMANCE]
    iy = [outs.index(y) for y in meas]
    Kf = control.frequency_response(K, 2 * np.pi * f_hz).complex if K is not None else None
    kb = _kb(model)
    out = np.zeros((len(PERFORMANCE), f_hz.size))
    for j, f in enumerate(f_hz):
        w = 2 * np.pi * f
        G = Cq @ np.linalg.solve(-w * w * num.M + Kc, B)
        zw, zu, yw, yu = G[iz, :1], G[iz, 1:], G[iy, :1], G[iy, 1:]
        if K is None:
            z = zw
        else:
            Kj = Kf[:, :, j] if Kf.ndim == 3 else Kf
            u = np.linalg.solve(np.eye(len(ACTUATORS)) - Kj @ yu, Kj @ yw)
            z = zw + zu @ u
        out[:, j] = np.abs(z[:, 0]) * kb
    return {p: out[i] for i, p in enumerate(PERFORMANCE)}


def two_path_hinf(rig: Rig, *, alpha: float = 30.0, bound: float = 1.0, noise: float = 0.1,
                  f_roll_hz: float = 100.0, fs_hz: float = 40_000.0, gamma_tol: float = 0.1) -> DesignResult:
    """H-infinity receiver-motion controller (module docstring); exported for ``fs_hz``."""
    model = rig.derive("kane")
    kb = _kb(model)
    meas = list(_measurements())
    gp = hinf_plant(rig, alpha=alpha, bound=bound, noise=noise, f_roll_hz=f_roll_hz, fs_hz=fs_hz, model=model)
    res = hinfsyn(gp.P, gp.nmeas, gp.ncon, gamma_tol=gamma_tol)
    K = res.K
    sys = control.ss(np.asarray(K.A) - alpha * np.eye(K.nstates), kb * np.asarray(K.B), K.C, kb * np.asarray(K.D),
                     inputs=meas, outputs=list(ACTUATORS), name="hinf")
    ins = tuple(Signal(y, "m", f"vertical motion at mount attachment {y}") for y in meas)
    outs = tuple(Signal(u, "N", f"stack control force {u}") for u in ACTUATORS)
    ctrl = Controller(sys, "hinf", rig.id, ins, outs, {"gamma": res.gamma})
    plant = model.to_statespace(outputs=meas, floor=None)
    cl = pole_summary(close_loop(plant, [ctrl]))
    f_hz = np.linspace(BAND_HZ[0], BAND_HZ[1], 1401)
    passive, active = receiver_response(model, None, f_hz), receiver_response(model, sys, f_hz)
    p_peak = {p: float(passive[p].max()) for p in PERFORMANCE}
    a_peak = {p: float(active[p].max()) for p in PERFORMANCE}
    kp = np.asarray(sys.poles())
    figures = {"gamma": res.gamma, "gamma_bounds": tuple(res.gamma_opt_bounds), "alpha_shift_1_per_s": alpha,
               "bound": bound, "noise": noise, "f_roll_hz": f_roll_hz, "min_sample_rate_hz": float(fs_hz),
               "generalized_plant_states": gp.P.nstates, "controller_states": sys.nstates,
               "controller_fastest_pole_hz": float(np.abs(kp).max() / (2 * np.pi)),
               "controller_max_pole_real": float(kp.real.max()),
               "band_hz": BAND_HZ, "damping_model": "design: undamped rig, alpha-shifted; evaluation: K + iH",
               "passive_peak_receiver_response": p_peak, "active_peak_receiver_response": a_peak,
               "peak_reduction_ratio": {p: p_peak[p] / a_peak[p] for p in PERFORMANCE},
               "undamped_closed_loop_margin_1_per_s": float(cl.stability_margin)}
    ctrl = Controller(sys, "hinf", rig.id, ins, outs, {**ctrl.figures, **figures})
    return DesignResult(rig.id, ctrl, pole_summary(plant), cl, figures)


for _rig_id in ("two-path", "two-path-symmetric"):
    register(_rig_id, "hinf")(two_path_hinf)
