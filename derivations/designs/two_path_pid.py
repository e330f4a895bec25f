"""Decoupled per-path PID for ``two-path`` and ``two-path-symmetric`` (seed 003): f_3, f_4.

Why the first PID failed, and which sensors this one uses
---------------------------------------------------------
In the seed's model the stack force f_i acts on the stack mass only (eq. 1,
F = {0, 0, f_3, f_4, 0, 0}); it reaches source and receiver through the stack (k_m1 /
k_m2) and the rubber mount (k_m3 / k_m4).  The output collocated with f_i is therefore
``B_i^T q_dot`` = the *absolute* stack-mass velocity (eps_g3_dot / eps_g4_dot), not the
relative velocity across the stack: feeding back eps_g3_dot - xi_m1_g1_dot (or the
receiver motion) is non-collocated and destabilises the low modes (measured: with
stiffness compensation 0.7 and 100 N s/m on the relative velocity the undamped loop has
poles at Re = +35 1/s).  The sensors are built here from the model's state space as
design-side output rows (:func:`design_rows`, our code):

* ``v_i = B_i^T q_dot`` (m/s): the collocated velocity of path i;
* ``e_i = (C_stack - C_source) q`` (m): the stack compression, stack-mass motion minus
  the source attachment motion (the rig's sensor row xi_m1_g1 / xi_m2_g1) -- the
  deflection of the stack spring.

Each row is then expressed exactly (least squares, residual checked ~0) in rig outputs the
exported controller reads: eps_g3, eps_g4, xi_m1_g1, xi_m2_g1, eps_g3_dot, eps_g4_dot.

Control law (one loop per path, no cross terms: decoupled per path)
-------------------------------------------------------------------
``f_i = kp_i e_i - kd_i v_i`` -- the double loop of seed 002 on each path: an inner
collocated velocity loop (the D term, on a measured velocity, so it needs no derivative
filter and the controller is static) and an outer loop on the stack compression (the P
term, a *stiffness compensation* as K* of seed 002 eq. (67): ``kp_i = g k_stack_i``
removes the fraction ``g`` of the stack stiffness seen by the stack mass, so the path
transmits less of the source motion to the receiver).  No integral term: the loop
regulates no set point; a positive integrator on e would be a negative static stiffness,
a negative one makes the stack rigid at low frequency.

Tuning: ``kp_i = g k_stack_i`` (default g = 0.5) and ``kd_i = 2 zeta m_i w_i`` with
``w_i^2 = ((1 - g) k_stack_i + k_mount_i) / m_i``, the stack mass between the
compensated stack and the mount (ends held), default zeta = 0.6.  The gain margin of each
loop is ~1/g (g/kp -> 1 cancels the whole stack), so g trades isolation for margin:
g = 0.5, zeta = 0.6 gives loop-at-a-time disk margins ~0.65, a multiloop (simultaneous)
disk margin ~0.55 and gain margins 2.0 on the undamped model, and lowers the receiver
response peaks in 50-400 Hz 7-12x.

Checks (independent of the tuning): closed loop of the undamped real-stiffness model
(:func:`~avis_design.closed_loop.close_loop`), margins broken at f_3, f_4
(:func:`avis_design.margins.rig_loop_margins`), the cost of the path coupling
(``interaction_margin_ratio``: simultaneous over smallest loop-at-a-time disk margin, 1 =
no interaction), the sampled-data loop (:mod:`avis_design.discrete_check`, the lowest of
10/20/40 kHz that is stable becomes ``min_sample_rate_hz``), and the performance on the
structurally damped model K + iH (:func:`response`): receiver mount motions
|xi_m1_g2 / w_1|, |xi_m2_g2 / w_1| times k_b = k_b1 + k_b2 (dimensionless, 1 = static
receiver motion per N) and the path forces |k_mount (1 + i eta)(eps_stack - xi_receiver) /
w_1| (N/N), passive and active.

Library use: numpy (linear algebra), python-control (containers, frequency responses);
the rows, tuning, response evaluation and interaction figure are our own code.
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np

from avis_design.closed_loop import close_loop, pole_summary
from avis_design.controller import Controller, Signal
from avis_design.designs.base import DesignResult, register
from avis_design.margins import classical_margins_loop_at_a_time, loop_transfer, rig_loop_margins
from avis_design.rigs import Rig


@dataclass(frozen=True)
class Path:
    """One structural path of seed 003 (Fig. 2): actuator, stack mass, attachments, springs."""

    actuator: str
    stack: str  # stack-mass coordinate
    source_sensor: str  # attachment on the source (top of the stack)
    receiver_sensor: str  # attachment on the receiver (bottom of the mount)
    k_stack: str
    k_mount: str
    eta_mount: str
    mass: str


PATHS = (Path("f_3", "eps_g3", "xi_m1_g1", "xi_m1_g2", "k_m1", "k_m3", "eta_m3", "m_3"),
         Path("f_4", "eps_g4", "xi_m2_g1", "xi_m2_g2", "k_m2", "k_m4", "eta_m4", "m_4"))
SIGNALS = ("eps_g3", "eps_g4", "xi_m1_g1", "xi_m2_g1", "eps_g3_dot", "eps_g4_dot")
RECEIVER = ("xi_m1_g2", "xi_m2_g2")
BAND_HZ = (50.0, 400.0)  # the four source/receiver modes (85-310 Hz); stack modes are > 1 kHz
WIDE_HZ = (1.0, 5000.0)


def _rows(model, names) -> tuple[np.ndarray, np.ndarray]:
    """(Cq, Cv) of rig outputs ``names`` (displacement and velocity parts; no accelerations)."""
    arr = model.state_space_arrays(list(names), floor=None)
    C = np.asarray(arr.C, dtype=float)
    if np.any(np.asarray(arr.D)):
        raise ValueError(f"outputs {list(names)} have feedthrough; only displacements and velocities are allowed")
    return C[:, :model.n], C[:, model.n:]


def design_rows(model) -> dict:
    """Design-side output rows in q / q_dot space: ``{"e": (2, n), "v": (2, n)}`` (module docstring)."""
    B = np.asarray(model.numeric().B, dtype=float)
    Cq_stack, _ = _rows(model, [p.stack for p in PATHS])
    Cq_src, _ = _rows(model, [p.source_sensor for p in PATHS])
    v = np.stack([B[:, model.inputs.index(p.actuator)] for p in PATHS])  # collocated: B_i^T q_dot
    return {"e": Cq_stack - Cq_src, "v": v}


def _express(model, rows_q: np.ndarray, rows_v: np.ndarray, signals) -> np.ndarray:
    """Gains G with ``G @ y(signals) = rows_q q + rows_v q_dot`` exactly (least squares + check)."""
    Cq, Cv = _rows(model, signals)
    S = np.hstack([Cq, Cv])  # signals in state coordinates [q, q_dot]
    target = np.hstack([rows_q, rows_v])
    G = np.linalg.lstsq(S.T, target.T, rcond=None)[0].T
    res = np.abs(G @ S - target).max()
    if res > 1e-9 * max(1.0, np.abs(target).max()):
        raise ValueError(f"the design rows are not combinations of the signals {list(signals)} (residual {res:.3g})")
    return G


def pid_gains(model, *, g: float = 0.5, zeta: float = 0.6) -> dict:
    """kp (N/m) and kd (N s/m) per path from the tuning rules of the module docstring."""
    if not 0.0 <= g < 1.0:
        raise ValueError(f"stiffness compensation g must be in [0, 1) (1 cancels the whole stack), got {g!r}")
    if not 0.0 < zeta <= 5.0:
        raise ValueError(f"zeta must be in (0, 5], got {zeta!r}")
    v = model.values
    out = {}
    for p in PATHS:
        ks, km, m = float(v[p.k_stack]), float(v[p.k_mount]), float(v[p.mass])
        w = np.sqrt(((1.0 - g) * ks + km) / m)
        out[p.actuator] = {"kp": g * ks, "kd": float(2.0 * zeta * m * w), "w_stack_design_hz": float(w / (2 * np.pi))}
    return out


def pid_controller(model, rig_id: str, *, g: float = 0.5, zeta: float = 0.6) -> Controller:
    """The static per-path controller ``f = Kp e - Kd v`` on the rig signals ``SIGNALS``."""
    gains = pid_gains(model, g=g, zeta=zeta)
    rows = design_rows(model)
    kp = np.diag([gains[p.actuator]["kp"] for p in PATHS])
    kd = np.diag([gains[p.actuator]["kd"] for p in PATHS])
    G = _express(model, kp @ rows["e"], -kd @ rows["v"], SIGNALS)
    G[np.abs(G) < 1e-12 * np.abs(G).max()] = 0.0  # exact zeros: lstsq round-off on unused signals
    sys = control.ss(np.zeros((0, 0)), np.zeros((0, len(SIGNALS))), np.zeros((len(PATHS), 0)), G,
                     inputs=list(SIGNALS), outputs=[p.actuator for p in PATHS], name="pid")
    ins = tuple(Signal(s, model.output_unit(s)) for s in SIGNALS)
    outs = tuple(Signal(p.actuator, "N", f"stack control force {p.actuator}") for p in PATHS)
    return Controller(sys, "pid", rig_id, ins, outs, {"g": g, "zeta": zeta,
                                                       "gains": {a: dict(x) for a, x in gains.items()}})


def response(model, controller: Controller | None, f_hz: np.ndarray) -> dict:
    """Receiver response (x k_b) and path forces (N/N) per unit w_1 on the structurally damped
    model K + iH (seed 003 eqs. 1-3), passive (None) or with ``controller`` (continuous,
    inputs: rig displacement/velocity outputs)."""
    from derivations import two_path as d

    num = model.numeric()
    Kc = d.complex_stiffness(model)
    B = np.asarray(num.B, dtype=float)
    iw = model.inputs.index("w_1")
    CqR, _ = _rows(model, RECEIVER)
    CqS, _ = _rows(model, [p.stack for p in PATHS])
    v = model.values
    kmount = np.array([float(v[p.k_mount]) * (1 + 1j * float(v[p.eta_mount])) for p in PATHS])
    kb = float(v["k_b1"] + v["k_b2"])
    f_hz = np.asarray(f_hz, dtype=float)
    if controller is not None:
        Cq, Cv = _rows(model, controller.input_names)
        Kf = control.frequency_response(controller.sys, 2 * np.pi * f_hz).complex
        Kf = Kf.reshape(controller.sys.noutputs, controller.sys.ninputs, f_hz.size)
        cols = [model.inputs.index(u) for u in controller.output_names]
    rec = np.zeros((len(RECEIVER), f_hz.size))
    force = np.zeros((len(PATHS), f_hz.size))
    for j, f in enumerate(f_hz):
        w = 2 * np.pi * f
        H = np.linalg.inv(-w * w * num.M + Kc)  # q per generalised force
        q = H @ B[:, iw]
        if controller is not None:
            Y = (Cq + 1j * w * Cv) @ H  # y per generalised force
            Kj = Kf[:, :, j]
            Bu = B[:, cols]
            u = np.linalg.solve(np.eye(len(cols)) - Kj @ Y @ Bu, Kj @ Y @ B[:, iw])
            q = q + H @ Bu @ u
        rec[:, j] = np.abs(CqR @ q) * kb
        force[:, j] = np.abs(kmount * (CqS @ q - CqR @ q))
    return {"receiver": {r: rec[i] for i, r in enumerate(RECEIVER)},
            "path_force": {p.actuator: force[i] for i, p in enumerate(PATHS)}}


def _peaks(resp: dict) -> dict:
    return {k: {s: float(np.max(x)) for s, x in sub.items()} for k, sub in resp.items()}


def two_path_pid(rig: Rig, *, g: float = 0.5, zeta: float = 0.6) -> DesignResult:
    """Per-path stiffness compensation + collocated damping (module docstring)."""
    from avis_design.discrete_check import sampled_data_check

    model = rig.derive("kane")
    ctrl = pid_controller(model, rig.id, g=g, zeta=zeta)
    plant = model.to_statespace(outputs=list(dict.fromkeys([*SIGNALS, *RECEIVER])), floor=None)
    cl = pole_summary(close_loop(plant, [ctrl]))
    lm = rig_loop_margins(model, ctrl) if cl.stable else None
    cm = (classical_margins_loop_at_a_time(loop_transfer(
        model.to_statespace(outputs=list(SIGNALS), floor=None, inputs=ctrl.output_names), ctrl)) if cl.stable else [])
    f_band = np.linspace(*BAND_HZ, 1401)
    f_wide = np.logspace(np.log10(WIDE_HZ[0]), np.log10(WIDE_HZ[1]), 1500)
    passive, active = _peaks(response(model, None, f_band)), _peaks(response(model, ctrl, f_band))
    wide_p, wide_a = _peaks(response(model, None, f_wide)), _peaks(response(model, ctrl, f_wide))
    fs_min = next((fs for fs in (10_000.0, 20_000.0, 40_000.0)
                   if cl.stable and sampled_data_check(model, [ctrl], fs).stable), float("nan"))
    f_stack = model.modes().frequencies_hz[-2:]
    near = [float(np.max(cl.damping[np.abs(cl.frequencies_hz - f) < 0.5 * f])) for f in f_stack]
    figures = {"g": g, "zeta_design": zeta, "gains": ctrl.figures["gains"], "band_hz": BAND_HZ,
               "passive_peak_receiver_response": passive["receiver"], "active_peak_receiver_response": active["receiver"],
               "peak_reduction_ratio": {r: passive["receiver"][r] / active["receiver"][r] for r in RECEIVER},
               "passive_peak_path_force": passive["path_force"], "active_peak_path_force": active["path_force"],
               "wide_band_hz": WIDE_HZ, "wide_passive_peak_receiver_response": wide_p["receiver"],
               "wide_active_peak_receiver_response": wide_a["receiver"],
               "closed_loop_damping_near_stack_modes": near, "min_sample_rate_hz": fs_min,
               "damping_model": "design/stability: undamped real stiffness; performance: K + iH"}
    if lm is not None:
        figures.update({"loop_at_a_time_disk_margins": {a: d.alpha for a, d in zip(lm.actuators, lm.disk)},
                        "multiloop_disk_margin": lm.multiloop.alpha,
                        # what the path coupling costs: 1 = the loops do not interact
                        "interaction_margin_ratio": lm.multiloop.alpha / min(d.alpha for d in lm.disk),
                        "gain_margins": {a: m.gain_margin for a, m in zip(lm.actuators, cm)},
                        "phase_margins_deg": {a: m.phase_margin_deg for a, m in zip(lm.actuators, cm)}})
    ctrl = Controller(ctrl.sys, "pid", rig.id, ctrl.inputs, ctrl.outputs, {**ctrl.figures, **figures})
    return DesignResult(rig.id, ctrl, pole_summary(plant), cl, figures)


for _rig_id in ("two-path", "two-path-symmetric"):
    register(_rig_id, "pid")(two_path_pid)
