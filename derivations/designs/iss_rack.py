"""Ready designs for ``iss-rack`` (seed 002): H-infinity state feedback and decoupled PID.

* ``hinf-sf`` -- the H-infinity state feedback of seed 002 section 6: z = C1 x + D12 u with
  the seed's weights k_i = 100 on the platform pose, m_i = 1e8 on its velocity and
  n_i = 1 on the 8 VCM forces (eqs. 69-72, corrected: see ``derivations.iss_rack``),
  Riccati equation (74) and K = B2^T P (75) through
  :func:`avis_design.synthesis.hinfinity.hinf_state_feedback` (here D12^T D12 = I and
  C1^T D12 = 0, so its K = R^-1 (B2^T P + D12^T C1) is exactly B2^T P).  The controller
  is the static gain u = -K x from the 12 state measurements ``x, ..., psi, x_dot, ...,
  psi_dot`` (outputs of ``model.to_statespace``) to the VCM forces ``F_1..F_8``.
* ``pid`` -- the decoupling controller of seed 002 section 5 (eq. 67): generalized force
  Q = M a + K* q with K* = K - M Lambda (Lambda_j = K_jj / M_jj) distributed to the 8
  VCMs by B* = pinv(B) (B B* = I), so that each platform axis sees q_j'' + Lambda_j q_j
  = a_j up to the damping coupling; per axis a double loop: outer P on the position,
  inner PI on the velocity (the seed's inner acceleration loop is an algebraic loop on an
  ideal force actuator -- q'' responds to the force without delay -- so the inner loop is
  closed on the velocity; its integrator is a weak one, corner 1/100 of the PI zero, so
  that the exported controller has no repeated poles on the unit circle).

Both are verified in closed loop on the full 12-state model (poles of the interconnection
built by :func:`avis_design.closed_loop.close_loop`), independently of the synthesis, and
simulated for the seed's unit step disturbances (figures: peak and 2 % settling time of
each platform axis, open vs closed loop).
"""

from __future__ import annotations

import control
import numpy as np

from avis_design.closed_loop import close_loop, pole_summary
from avis_design.controller import Controller, Signal
from avis_design.designs.base import DesignResult, register
from avis_design.rigs import Rig
from avis_design.synthesis.hinfinity import hinf_state_feedback
from avis_design.synthesis.norms import hinf_norm

RIG = "iss-rack"
SEED_WEIGHTS = {"k": 100.0, "m": 1e8, "n": 1.0}  # seed 002 eq. (69)


def _names(model):
    coords = list(model.coordinates)
    n_act = sum(1 for i in model.inputs if i.startswith("F_"))
    return coords, [f"{c}_dot" for c in coords], list(model.inputs[:n_act]), list(model.inputs[n_act:])


def state_plant(model) -> control.StateSpace:
    """12-state plant, inputs = 8 VCM forces + 6 disturbances, outputs = the 12 states."""
    coords, dots, _, _ = _names(model)
    return model.to_statespace(outputs=coords + dots, floor=None)


def full_plant(model) -> control.StateSpace:
    """Plant with outputs pose, velocity and acceleration of the platform (eq. 57 and more)."""
    coords, dots, _, _ = _names(model)
    return model.to_statespace(outputs=coords + dots + [f"{c}_ddot" for c in coords], floor=None)


def _finite(figures: dict) -> dict:
    """Non-finite floats (an infinite gain margin) as None: the controller file refuses Inf/NaN."""
    def fix(v):
        if isinstance(v, float) and not np.isfinite(v):
            return None
        if isinstance(v, list):
            return [fix(x) for x in v]
        return v
    return {k: fix(v) for k, v in figures.items()}


def _signals(model, names):
    return tuple(Signal(n, model.output_unit(n)) for n in names)


def _force_signals(model, names):
    return tuple(Signal(n, model.input_units[model.inputs.index(n)], f"VCM force of actuator {n[2:]}") for n in names)


# ------------------------------------------------------------------ step disturbance study
def settling_time(t: np.ndarray, y: np.ndarray, band: float = 0.02) -> float:
    """First time after which |y - y_final| stays within ``band`` * max|y| (y_final = last
    sample); inf if the response is still outside the band in the last tenth of ``t``."""
    y = np.asarray(y, dtype=float)
    ref = np.max(np.abs(y))
    if ref == 0:
        return 0.0
    out = np.nonzero(np.abs(y - y[-1]) > band * ref)[0]
    if not out.size:
        return 0.0
    if out[-1] >= 0.9 * (len(t) - 1):
        return float("inf")
    return float(t[out[-1] + 1])


def time_grid(sys_: control.StateSpace, t_min: float = 60.0, t_max: float = 5000.0) -> np.ndarray:
    """Simulation grid: 10 time constants of the slowest pole (60 s to 5000 s), 20 samples per
    period of the fastest pole, 2001 to 8001 samples."""
    p = np.asarray(sys_.poles())
    slow, fast = float(np.min(np.abs(p.real))), float(np.max(np.abs(p)))
    t_end = float(np.clip(10.0 / slow, t_min, t_max))
    n = int(np.clip(20.0 * t_end * fast / (2 * np.pi), 2001, 8001))
    return np.linspace(0.0, t_end, n)


def step_study(open_loop: control.StateSpace, closed_loop: control.StateSpace, coords, disturbances) -> dict:
    """Unit step on each disturbance d_j (N or N m); response of the matching axis q_j.

    Returns {axis: {"peak_open", "peak_closed", "settling_open_s", "settling_closed_s"}}
    (settling: 2 % band, inf when not settled within the simulated 10 slowest time constants).
    """
    out = {}
    for c, d in zip(coords, disturbances):
        row = {}
        for tag, sys_ in (("open", open_loop), ("closed", closed_loop)):
            siso = sys_[list(sys_.output_labels).index(c), list(sys_.input_labels).index(d)]
            t = time_grid(sys_)
            y = np.squeeze(control.step_response(siso, T=t).outputs)
            row[f"peak_{tag}"] = float(np.max(np.abs(y)))
            row[f"settling_{tag}_s"] = settling_time(t, y)
        out[c] = row
    return out


def _step_figures(study: dict) -> dict:
    fig = {}
    for c, row in study.items():
        fig[f"step_peak_{c}_open"] = row["peak_open"]
        fig[f"step_peak_{c}_closed"] = row["peak_closed"]
        fig[f"step_settling_{c}_open_s"] = row["settling_open_s"]
        fig[f"step_settling_{c}_closed_s"] = row["settling_closed_s"]
    fig["step_peak_reduction_min"] = float(min(r["peak_open"] / r["peak_closed"] for r in study.values()))
    return fig


# ------------------------------------------------------------------ H-infinity state feedback
def hinf_weights(n_states: int, n_act: int, k: float, m: float, n: float):
    """C1 (20 x 12) and D12 (20 x 8) of eqs. (71)-(72), corrected (see CORRECTIONS)."""
    half = n_states // 2
    C1 = np.zeros((n_states + n_act, n_states))
    C1[:half, :half] = np.sqrt(k) * np.eye(half)
    C1[half:n_states, half:] = np.sqrt(m) * np.eye(half)
    D12 = np.zeros((n_states + n_act, n_act))
    D12[n_states:, :] = np.sqrt(n) * np.eye(n_act)
    return C1, D12


@register(RIG, "hinf-sf")
def iss_hinf_sf(rig: Rig, *, k: float = SEED_WEIGHTS["k"], m: float = SEED_WEIGHTS["m"],
                n: float = SEED_WEIGHTS["n"], gamma: float | None = None, backoff: float = 1.05,
                model=None) -> DesignResult:
    """H-infinity state feedback (seed 002 eqs. 68-75) with the seed's weights.

    ``gamma``: the level of the Riccati equation.  Default: the seed's level 1
    (||z||_2 < ||w||_2, eq. 73) if it is achievable, else ``backoff`` times the optimal
    level (which is then reported).
    """
    if min(k, m) < 0 or n <= 0:
        raise ValueError(f"weights need k >= 0, m >= 0, n > 0 (seed eq. 69), got k={k}, m={m}, n={n}")
    model = model or rig.derive("kane")
    coords, dots, acts, dists = _names(model)
    P = state_plant(model)
    A, Bw = P.A, P.B
    B2, B1 = Bw[:, :len(acts)], Bw[:, len(acts):]
    C1, D12 = hinf_weights(A.shape[0], len(acts), k, m, n)
    opt = hinf_state_feedback(A, B1, B2, C1, D12, gamma=None)
    gamma_opt = opt.gamma_design
    if gamma is None:
        gamma = 1.0 if gamma_opt < 1.0 else backoff * gamma_opt
    res = hinf_state_feedback(A, B1, B2, C1, D12, gamma=gamma)
    K = res.K
    ctrl_sys = control.ss(np.zeros((0, 0)), np.zeros((0, len(coords + dots))), np.zeros((len(acts), 0)), -K,
                          inputs=coords + dots, outputs=acts, name="hinf_sf")
    # independent verification: w -> z on the closed loop assembled here
    Acl = A - B2 @ K
    gcl, f_peak = hinf_norm(control.ss(Acl, B1, C1 - D12 @ K, np.zeros((C1.shape[0], B1.shape[1]))))
    plant = full_plant(model)
    controller = Controller(ctrl_sys, "hinf-sf", rig.id, _signals(model, coords + dots), _force_signals(model, acts),
                            {"gamma": float(gcl), "gamma_design": float(gamma), "gamma_opt": float(gamma_opt),
                             "weight_k": k, "weight_m": m, "weight_n": n})
    cl = close_loop(plant, [controller], exogenous=dists)
    study = step_study(plant, cl, coords, dists)
    max_force = _peak_forces(cl, acts, dists, controller)
    figures = {"gamma_closed_loop": float(gcl), "gamma_design": float(gamma), "gamma_opt": float(gamma_opt),
               "gamma_seed_level_achievable": bool(gamma_opt < 1.0),
               "riccati_residual_rel": riccati_residual(A, B1, B2, C1, D12, res.P, gamma),
               "K_equals_B2T_P": float(np.max(np.abs(K - B2.T @ res.P)) / np.max(np.abs(K))),
               "peak_vcm_force_unit_steps_N": max_force, **_step_figures(study)}
    figures = _finite(figures)
    return DesignResult(rig.id, Controller(ctrl_sys, "hinf-sf", rig.id, controller.inputs, controller.outputs,
                                           _finite({**controller.figures, **figures})),
                        pole_summary(plant), pole_summary(cl), figures)


def riccati_residual(A, B1, B2, C1, D12, P, gamma) -> float:
    """Relative residual of eq. (74) with gamma and R = D12^T D12 (C1^T D12 = 0 here)."""
    R = D12.T @ D12
    res = A.T @ P + P @ A + P @ (B1 @ B1.T / gamma**2 - B2 @ np.linalg.solve(R, B2.T)) @ P + C1.T @ C1
    scale = np.linalg.norm(A.T @ P, 2) + np.linalg.norm(C1.T @ C1, 2)
    return float(np.linalg.norm(res, 2) / scale)


def _peak_forces(cl, acts, dists, controller) -> float:
    """Largest VCM force over the six unit-step disturbance responses (N)."""
    # the VCM forces are the controller outputs: static gain on the state outputs of cl
    t = time_grid(cl)
    idx = [list(cl.output_labels).index(s) for s in controller.input_names]
    peak = 0.0
    for d in dists:
        y = control.step_response(cl[idx, list(cl.input_labels).index(d)], T=t).outputs
        y = np.asarray(y).reshape(len(idx), -1)
        F = controller.sys.D @ y
        peak = max(peak, float(np.max(np.abs(F))))
    return peak


# ------------------------------------------------------------------ decoupled double-loop PID
def decoupler(model, **overrides):
    """(B*, K*, Lambda) of eq. (67): B B* = I, K* = K - M Lambda, Lambda_j = K_jj / M_jj."""
    num = model.numeric(**overrides)
    _, _, acts, _ = _names(model)
    Bact = num.B[:, :len(acts)]
    Bstar = np.linalg.pinv(Bact)
    lam = np.diag(num.K) / np.diag(num.M)
    Kstar = num.K - num.M @ np.diag(lam)
    return Bstar, Kstar, lam


def double_loop_gains(f_inner_hz: float, ratio: float, pi_ratio: float):
    wv = 2 * np.pi * f_inner_hz
    return {"kv": wv, "ki": wv * wv / pi_ratio, "kp": wv / ratio, "leak": wv / pi_ratio / 100.0}


def pid_controller_matrices(model, f_inner_hz: float = 2.0, ratio: float = 4.0, pi_ratio: float = 4.0):
    """State-space (Ac, Bc, Cc, Dc) of the decoupled double-loop PID, y = [q; q'] -> F."""
    if f_inner_hz <= 0 or ratio <= 1 or pi_ratio <= 1:
        raise ValueError(f"need f_inner_hz > 0, ratio > 1, pi_ratio > 1; got {f_inner_hz}, {ratio}, {pi_ratio}")
    num = model.numeric()
    Bstar, Kstar, lam = decoupler(model)
    g = double_loop_gains(f_inner_hz, ratio, pi_ratio)
    n = model.n
    I, Z = np.eye(n), np.zeros((n, n))
    # xi' = -leak xi + (v_ref - q'),  v_ref = -kp q;  a = kv (v_ref - q') + ki xi
    Ac = -g["leak"] * I
    Bc = np.hstack([-g["kp"] * I, -I])
    Ca = g["ki"] * I
    Da = g["kv"] * np.hstack([-g["kp"] * I, -I])
    # F = B* (M a + K* q)
    Cc = Bstar @ num.M @ Ca
    Dc = Bstar @ (num.M @ Da + np.hstack([Kstar, Z]))
    return (Ac, Bc, Cc, Dc), (Ca, Da), g, lam


def loop_at_a_time_margins(model, Ac, Bc, Ca, Da) -> list[dict]:
    """Per decoupled axis j: the loop broken at the acceleration command a_j, the others closed.

    Returns per axis the phase margin (deg) and crossover (Hz) at the lowest-margin gain
    crossover, the lower gain margin (the loop gain may be reduced to this factor: the
    loops are conditionally stable, the weak integrator and the suspension resonance add up
    to -270 deg at low gain), 0 if there is none, the upper one (inf if none), and the
    SISO loop ``L_j`` (negative-feedback convention) itself.
    """
    P = state_plant(model)
    num = model.numeric()
    Bstar, Kstar, _ = decoupler(model)
    n = model.n
    Bact = P.B[:, :Bstar.shape[0]]
    A_a = P.A + Bact @ Bstar @ np.hstack([Kstar, np.zeros((n, n))])
    B_a = Bact @ Bstar @ num.M
    out = []
    for j in range(n):
        Zm = np.eye(n)
        Zm[j, j] = 0.0
        e = np.zeros((n, 1))
        e[j] = 1.0
        A = np.block([[A_a + B_a @ Zm @ Da, B_a @ Zm @ Ca], [Bc, Ac]])
        B = np.vstack([B_a @ e, np.zeros((n, 1))])
        C = -np.hstack([Da[j:j + 1], Ca[j:j + 1]])  # L_j = -(controller output j) / injected a_j
        Lj = control.ss(A, B, C, np.zeros((1, 1)))
        gms, pms, _, _, wgcs, _ = control.stability_margins(Lj, returnall=True)
        gms, pms, wgcs = np.atleast_1d(gms), np.atleast_1d(pms), np.atleast_1d(wgcs)
        lower = [g_ for g_ in gms if g_ < 1.0]
        upper = [g_ for g_ in gms if g_ > 1.0]
        k = int(np.argmin(pms)) if pms.size else None
        out.append({"gain_margin_lower": float(max(lower)) if lower else 0.0,  # loop gain may drop to this
                    "gain_margin_upper": float(min(upper)) if upper else float("inf"),
                    "phase_margin_deg": float(pms[k]) if k is not None else float("inf"),
                    "crossover_hz": float(wgcs[k] / (2 * np.pi)) if k is not None else float("nan"),
                    "loop": Lj})
    return out


@register(RIG, "pid")
def iss_pid(rig: Rig, *, f_inner_hz: float = 2.0, ratio: float = 4.0, pi_ratio: float = 4.0,
            model=None) -> DesignResult:
    """Decoupling (eq. 67) + per-axis double loop: outer P (position), inner PI (velocity).

    ``f_inner_hz``: inner-loop crossover; the outer loop is ``ratio`` times slower; the PI
    zero sits ``pi_ratio`` below the inner crossover.
    """
    model = model or rig.derive("kane")
    coords, dots, acts, dists = _names(model)
    (Ac, Bc, Cc, Dc), (Ca, Da), g, lam = pid_controller_matrices(model, f_inner_hz, ratio, pi_ratio)
    ctrl_sys = control.ss(Ac, Bc, Cc, Dc, inputs=coords + dots, outputs=acts, name="pid")
    margins = loop_at_a_time_margins(model, Ac, Bc, Ca, Da)
    plant = full_plant(model)
    figures = {"f_inner_hz": f_inner_hz, "f_outer_hz": f_inner_hz / ratio, "kp": g["kp"], "kv": g["kv"],
               "ki": g["ki"], "integrator_leak": g["leak"],
               "lambda_hz": [float(np.sqrt(max(x, 0.0)) / (2 * np.pi)) for x in lam]}
    for c_, mg in zip(coords, margins):
        figures[f"pm_{c_}_deg"] = mg["phase_margin_deg"]
        figures[f"gm_lower_{c_}"] = mg["gain_margin_lower"]
        figures[f"gm_upper_{c_}"] = mg["gain_margin_upper"]
        figures[f"crossover_{c_}_hz"] = mg["crossover_hz"]
    figures["phase_margin_min_deg"] = float(min(mg["phase_margin_deg"] for mg in margins))
    figures["gain_margin_lower_max"] = float(max(mg["gain_margin_lower"] for mg in margins))
    figures["gain_margin_upper_min"] = float(min(mg["gain_margin_upper"] for mg in margins))
    controller = Controller(ctrl_sys, "pid", rig.id, _signals(model, coords + dots), _force_signals(model, acts),
                            {})
    cl = close_loop(plant, [controller], exogenous=dists)
    study = step_study(plant, cl, coords, dists)
    figures.update(_step_figures(study))
    figures = _finite(figures)
    return DesignResult(rig.id, Controller(ctrl_sys, "pid", rig.id, controller.inputs, controller.outputs, figures),
                        pole_summary(plant), pole_summary(cl), figures)
