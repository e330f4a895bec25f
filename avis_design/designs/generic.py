"""Designs for any rig, from what its model declares: actuators, sensors, modes, spreads.

Every design is ``fn(rig, **options) -> DesignResult`` registered with
:func:`~avis_design.designs.base.register_generic`.  It reads ``model = rig.derive("kane")``
(coordinates, inputs and their B columns, sensor rows Cq/Cv, floor inputs, modes) and the
derivation module's ``ACTUATORS`` (default: every model input) and ``MEASUREMENTS``
(default: the model's sensors); ``actuators=`` / ``sensors=`` options select others.  Where
a design cannot apply it raises :class:`~avis_design.designs.base.DesignNotApplicable`
saying why and what to try.

Library and ours: python-control holds the state spaces (series, frequency responses),
:mod:`avis_design.synthesis` solves the H-infinity problem (``hinfsyn``), scipy the
assignments, least squares and eigenproblems; the pairings, mode selection, generalized-plant
specification, sensor models and scalings and the independent checks are this module's.

Conventions: SI units; modes are the undamped modes of (M, K), mass-normalised
(``Phi^T M Phi = I``), ascending, numbered from 1 and named by their dominant coordinate
(largest share of the modal kinetic energy ``|phi_j (M phi)_j|``).  Controllers map the
measurements to the actuator signals, ``u = K y`` (feedback sign inside).  Closed loops are
checked with :func:`~avis_design.closed_loop.close_loop` and their poles compared with the
passive rig's (:func:`~avis_design.closed_loop.pole_summary` warnings).

* ``skyhook``: collocated velocity feedback ``u_j = -g_k sign_k y_i`` on actuator/sensor
  pairs whose sensor row matches the actuator's B column (``|cos|`` in the ``M^-1`` metric
  at least ``collocation_min``); the gains (least squares, non-negative) bring the
  closed-loop damping of the modes the pairs reach as close to ``zeta`` as the layout allows.
* ``pid``: modal decoupling on the modes the actuators drive and the sensors see (the
  controllable and observable subspace when rank B < n), per-mode velocity feedback for a
  target damping and an optional position PID; the other modes are left alone and named.
  With ``tune="hinf"`` the rule-based gains start a fixed-structure H-infinity tuning
  (:mod:`avis_design.synthesis.structured`) on the ``hinf`` design's weighted plant.
* ``hinf``: H-infinity output feedback from a short specification (transmissibility bound,
  effort roll-off bandwidth, sensor noise, effort limit) through :func:`hinf_design`, the one
  H-infinity body the built-in H-infinity designs are configurations of.  Position, velocity
  and acceleration measurements; accelerations enter through a leaky integrator
  (:func:`integrated_acceleration_plant`) that the controller keeps, and every measurement is
  scaled by its static gain (:func:`sensor_static_gains`) for the synthesis.
* ``mu``: the ``hinf`` family searched with mu analysis over the rig file's parameter
  spreads (real parametric uncertainty), the mu bounds checked by sampling the spread box.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import control
import numpy as np
import scipy.linalg

from avis_design.closed_loop import close_loop, pole_summary
from avis_design.controller import Controller, Signal
from avis_design.controllers.decoupling import AxisLoop, decoupled_controller, modal_decoupling
from avis_design.designs.base import DesignNotApplicable, DesignResult, register_generic
from avis_design.frequency import loop_response

__all__ = ["Declared", "declared", "mode_names", "modal_damping_closed_loop", "HinfSpec", "hinf_design",
           "hinf_spec_plant", "integrated_acceleration_plant", "sensor_static_gains", "peaks",
           "static_compliance_scales", "verify_gamma", "generic_skyhook", "generic_pid",
           "generic_hinf", "generic_hinf_spec", "generic_mu", "spread_ranges", "skyhook_check", "pid_check",
           "hinf_check", "mu_check"]


# ----------------------------------------------------------------------------- what the rig declares
@dataclass(frozen=True)
class Declared:
    """The numbers a generic design works from (SI).

    ``B``: the selected actuators' columns (n x m); ``velocity`` / ``position`` /
    ``acceleration``: ``{measurement: row}`` with ``y = row . q'`` (``q``, ``q''``; an
    acceleration sensor that reads no floor motion counts as an acceleration);
    ``other``: measurements of none of these kinds alone.  ``w2``/``Phi``/``c``: undamped
    modes (ascending, mass-normalised) and modal damping ``(Phi^T D Phi)_ii``.
    """

    rig: str
    model: Any
    M: np.ndarray
    D: np.ndarray
    K: np.ndarray
    actuators: tuple[str, ...]
    B: np.ndarray
    measurements: tuple[str, ...]
    velocity: dict
    position: dict
    acceleration: dict
    other: tuple[str, ...]
    w2: np.ndarray
    Phi: np.ndarray
    c: np.ndarray

    @property
    def n(self) -> int:
        return self.M.shape[0]

    @property
    def f_hz(self) -> np.ndarray:
        return np.sqrt(np.clip(self.w2, 0.0, None)) / (2 * np.pi)

    @property
    def zeta(self) -> np.ndarray:
        w = np.sqrt(np.clip(self.w2, 0.0, None))
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(w > 0, self.c / (2 * w), np.inf)


def declared(rig, actuators: Sequence[str] | None = None, sensors: Sequence[str] | None = None,
             model=None) -> Declared:
    """The rig's model with its declared (or the selected) actuators and measurements."""
    model = model or rig.derive("kane")
    module = rig.derivation_module() if hasattr(rig, "derivation_module") else None
    acts = tuple(actuators) if actuators is not None else tuple(getattr(module, "ACTUATORS", model.inputs))
    bad = [a for a in acts if a not in model.inputs]
    if bad or not acts:
        raise ValueError(f"rig '{rig.id}': actuators {bad or '(none)'} are not model inputs; choose from {list(model.inputs)}")
    default_meas = getattr(module, "MEASUREMENTS", None)
    meas = tuple(sensors) if sensors is not None else tuple(default_meas if default_meas is not None
                                                              else (s.name for s in model.sensors))
    avail = model.output_names()
    bad = [s for s in meas if s not in avail]
    if bad:
        raise ValueError(f"rig '{rig.id}': measurements {bad} are not model outputs; choose from {avail}")
    num = model.numeric()
    n = model.n
    qn = list(model.coordinates)
    sens = {s.name: i for i, s in enumerate(model.sensors)}
    vel, pos, acc, other = {}, {}, {}, []
    for name in meas:
        e = np.zeros(n)
        if name in qn:
            e[qn.index(name)] = 1.0
            pos[name] = e
        elif name.endswith("_ddot") and name[:-5] in qn:
            e[qn.index(name[:-5])] = 1.0
            acc[name] = e
        elif name.endswith("_dot") and name[:-4] in qn:
            e[qn.index(name[:-4])] = 1.0
            vel[name] = e
        else:
            k = sens[name]
            cq, cv = num.sensors_q[k], num.sensors_v[k]
            ca = num.sensors_a[k] if num.sensors_a is not None else np.zeros(n)
            c0 = [r[k] for r in (num.sensors_0q, num.sensors_0v) if r is not None]
            floor_free = not any(np.any(r) for r in c0)
            if np.any(cv) and not np.any(cq) and not np.any(ca):
                vel[name] = cv.copy()
            elif np.any(cq) and not np.any(cv) and not np.any(ca):
                pos[name] = cq.copy()
            elif np.any(ca) and not np.any(cq) and not np.any(cv) and floor_free:
                acc[name] = ca.copy()
            else:
                other.append(name)
    w2, Phi = scipy.linalg.eigh(num.K, num.M)
    order = np.argsort(w2)
    w2, Phi = w2[order], Phi[:, order]
    B = num.B[:, [model.inputs.index(a) for a in acts]]
    return Declared(rig.id, model, num.M, num.D, num.K, acts, B, meas, vel, pos, acc, tuple(other), w2, Phi,
                    np.diag(Phi.T @ num.D @ Phi).copy())


def mode_names(dec: Declared) -> list[dict]:
    """Per mode: number (from 1), frequency (Hz), passive damping, dominant coordinate and
    its share of the modal kinetic energy."""
    out = []
    for i in range(dec.n):
        phi = dec.Phi[:, i]
        share = np.abs(phi * (dec.M @ phi))
        share = share / share.sum()
        j = int(np.argmax(share))
        out.append({"mode": i + 1, "f_hz": float(dec.f_hz[i]), "zeta_passive": float(dec.zeta[i]),
                    "dominant": dec.model.coordinates[j], "share": float(share[j])})
    return out


def _label(m: dict) -> str:
    return f"mode {m['mode']} ({m['f_hz']:.4g} Hz, {m['dominant']} {100 * m['share']:.0f} %)"


def _fraction(dec: Declared, U: np.ndarray) -> np.ndarray:
    """Per mode, the M-norm of its projection on span(M^-1 U) (1: entirely in that span)."""
    if U.size == 0:
        return np.zeros(dec.n)
    V = np.linalg.solve(dec.M, U)
    G = V.T @ dec.M @ V
    P = V @ np.linalg.pinv(G, rcond=1e-12) @ V.T @ dec.M  # M-orthogonal projector
    X = P @ dec.Phi
    return np.sqrt(np.clip(np.einsum("ij,ij->j", X, dec.M @ X), 0.0, 1.0))


def _independent(rows: np.ndarray, tol: float = 1e-6) -> bool:
    """Whether the rows are independent: no more rows than columns, and the smallest/largest
    singular value of the row-normalised matrix above ``tol``."""
    norms = np.linalg.norm(rows, axis=1, keepdims=True)
    if rows.shape[0] > rows.shape[1] or np.any(norms == 0):
        return False
    s = np.linalg.svd(rows / norms, compute_uv=False)
    return bool(s[-1] > tol * s[0])


def modal_damping_closed_loop(dec: Declared, cl: control.StateSpace) -> np.ndarray:
    """Damping ratio of the closed-loop pole most like each mode (:func:`_modal_zeta`) of a
    loop built by :func:`~avis_design.closed_loop.close_loop` (plant states first)."""
    labels = list(cl.state_labels)
    n = dec.n
    # close_loop puts the plant's states [q; q'] first (named <plant>_<state>)
    if not all(labels[k].endswith(c) and labels[n + k].endswith(f"{c}_dot")
               for k, c in enumerate(dec.model.coordinates)):
        raise ValueError(f"closed loop states {labels[:2 * n]} do not start with the plant's [q; q']")
    return _modal_zeta(dec, np.asarray(cl.A, float))


def _modal_zeta(dec: Declared, A: np.ndarray) -> np.ndarray:
    """Closed-loop eigenvalues (Im >= 0) of A (states ``[q; q'; ...]``) assigned one to one
    to the modes by their modal energy share ``(w_i^2 |eta_i|^2 + |eta_i'|^2) / sum``
    (``eta = Phi^T M q``); returns each mode's pole damping ratio (1 for a real pole)."""
    from scipy.optimize import linear_sum_assignment

    n = dec.n
    lam, V = np.linalg.eig(A)
    keep = lam.imag >= 0
    lam, V = lam[keep], V[:, keep]
    T = dec.Phi.T @ dec.M
    eta, etad = T @ V[:n], T @ V[n:2 * n]
    E = np.abs(eta) ** 2 * np.clip(dec.w2, 0.0, None)[:, None] + np.abs(etad) ** 2
    share = E / np.maximum(E.sum(axis=0, keepdims=True), 1e-300)
    rows, cols = linear_sum_assignment(-share)
    out = np.full(n, np.nan)
    w = np.abs(lam[cols])
    out[rows] = np.where(w > 0, -lam[cols].real / np.maximum(w, 1e-300), 1.0)
    return out


def _signals(model, names) -> tuple[Signal, ...]:
    return tuple(Signal(nm, model.output_unit(nm)) for nm in names)


def _actuator_signals(model, names) -> tuple[Signal, ...]:
    return tuple(Signal(a, model.input_units[model.inputs.index(a)]) for a in names)


def _pairs(model) -> list[tuple[str, str]]:
    """(floor input, coordinate) pairs for the transmissibility figures: by order when the
    floor has one input per coordinate, else by the name ``<coordinate>0``, else (no name
    matches, e.g. several bodies) by the static rigid motion: each coordinate with the floor
    input of the same unit that carries it along one to one at DC (``|(K^-1 K0)_cj| = 1``
    within 1e-6, the largest such entry of the row)."""
    if len(model.floor_inputs) == model.n:
        return list(zip(model.floor_inputs, model.coordinates))
    named = [(f"{c}0", c) for c in model.coordinates if f"{c}0" in model.floor_inputs]
    if named or not model.floor_inputs:
        return named
    num = model.numeric()
    try:
        G = np.linalg.solve(num.K, num.K0)
    except np.linalg.LinAlgError:
        return []
    out = []
    for i, c in enumerate(model.coordinates):
        ok = [j for j, u in enumerate(model.floor_units)
              if u == model.coordinate_units[i] and abs(abs(G[i, j]) - 1.0) <= 1e-6]
        if ok:
            out.append((model.floor_inputs[max(ok, key=lambda j: abs(G[i, j]))], c))
    return out


def _result(rig, dec: Declared, ctrl: Controller, figures: dict, f_hz: np.ndarray) -> DesignResult:
    """Closed-loop check (poles with the passive reference), passive/active peak transmissibility."""
    model = dec.model
    plant = model.to_statespace(outputs=ctrl.input_names, floor=None)
    cl = close_loop(plant, [ctrl])
    ol = pole_summary(plant)
    pairs = _pairs(model)
    figures = dict(figures)
    if pairs:
        passive, active = peaks(model, None, f_hz, pairs=pairs), peaks(model, ctrl, f_hz, pairs=pairs)
        figures["passive_peak_transmissibility"] = {c: v["transmissibility"] for c, v in passive.items()}
        figures["active_peak_transmissibility"] = {c: v["transmissibility"] for c, v in active.items()}
    figures["open_loop_modes_hz"] = [float(f) for f in dec.f_hz]
    ctrl = Controller(ctrl.sys, ctrl.kind, rig.id, ctrl.inputs, ctrl.outputs, {**ctrl.figures, **figures})
    return DesignResult(rig.id, ctrl, ol, pole_summary(cl, passive=ol), figures)


def _grid(dec: Declared, f_hi_hz: float | None = None) -> np.ndarray:
    f = dec.f_hz[dec.f_hz > 0]
    lo = (f.min() if f.size else 1.0) / 10
    hi = max(f_hi_hz or 0.0, 10 * (f.max() if f.size else 1.0))
    return np.logspace(np.log10(lo), np.log10(hi), 800)


def _without_velocity_hint(dec: Declared, design: str = "skyhook") -> str:
    """What to try on a rig without velocity sensors (for the skyhook / pid refusals)."""
    acc = (f" ('hinf' and 'mu' take the accelerations {list(dec.acceleration)} through a leaky integrator)"
           if dec.acceleration else "")
    if dec.position and design != "pid":
        return "'pid' with position_fc_hz or 'hinf'" + acc
    return ("'hinf'" if dec.position or dec.acceleration else "'hinf' after declaring sensors") + acc


# ----------------------------------------------------------------------------- skyhook
def _skyhook_pairs(rig, dec: Declared, collocation_min: float):
    """The collocated actuator/velocity-sensor pairs of ``skyhook`` (its docstring):
    ``(sensor names, sensor rows C, cos matrix, [(sensor i, actuator j)])``; raises
    :class:`DesignNotApplicable` without a velocity sensor or a pair with
    ``|cos| >= collocation_min``."""
    from scipy.optimize import linear_sum_assignment

    if not dec.velocity:
        raise DesignNotApplicable(
            f"rig '{rig.id}' declares no velocity sensor (measurements {list(dec.measurements)}); skyhook needs a "
            "velocity sensor collocated with each actuator: declare geophones along the actuators "
            f"(sensors=...), or try {_without_velocity_hint(dec)}")
    names = list(dec.velocity)
    C = np.array([dec.velocity[s] for s in names])
    Mi = np.linalg.inv(dec.M)
    G = C @ Mi @ dec.B
    cn = np.sqrt(np.einsum("ij,jk,ik->i", C, Mi, C))
    bn = np.sqrt(np.einsum("ji,jk,ki->i", dec.B, Mi, dec.B))
    cos = G / np.maximum(np.outer(cn, bn), 1e-300)
    ri, cj = linear_sum_assignment(-np.abs(cos))
    pairs = [(int(i), int(j)) for i, j in zip(ri, cj) if abs(cos[i, j]) >= collocation_min]
    if not pairs:
        i, j = np.unravel_index(np.argmax(np.abs(cos)), cos.shape)
        raise DesignNotApplicable(
            f"rig '{rig.id}': no actuator has a collocated velocity sensor (best pair {dec.actuators[j]}/{names[i]} "
            f"with |cos| = {abs(cos[i, j]):.3g} < collocation_min {collocation_min}); put a velocity sensor along "
            "an actuator, lower collocation_min (non-collocated loops may destabilise), or try 'pid' or 'hinf'")
    return names, C, cos, pairs


def skyhook_check(rig, *, collocation_min: float = 0.95, actuators: Sequence[str] | None = None,
                  sensors: Sequence[str] | None = None, **_options) -> None:
    """The applicability check of ``skyhook`` (what it refuses before any gain is computed:
    no velocity sensor, no collocated pair); raises :class:`DesignNotApplicable`."""
    _skyhook_pairs(rig, declared(rig, actuators, sensors), collocation_min)


@register_generic("skyhook", check=skyhook_check)
def generic_skyhook(rig, *, zeta: float = 0.5, collocation_min: float = 0.95, min_participation: float = 0.5,
                    actuators: Sequence[str] | None = None, sensors: Sequence[str] | None = None) -> DesignResult:
    """Collocated skyhook: velocity feedback on actuator/sensor pairs, modal damping ``zeta``.

    Pairing: ``cos_ij = c_i M^-1 b_j / (|c_i|_{M^-1} |b_j|_{M^-1})`` for velocity sensor row
    ``c_i`` (m/s per q') and actuator column ``b_j`` (N or N m per actuator unit); an
    assignment maximises ``|cos|`` and keeps pairs with ``|cos| >= collocation_min`` (1: the
    sensor measures exactly the velocity the actuator does work on).  Law:
    ``u_j = -g_k sign(cos_k) y_i`` (actuator units per sensor unit), which adds the damping
    ``sum_k g_k sign_k b_j c_i`` (symmetric positive semi-definite when exactly collocated).
    Targeted modes: up to rank(B of the pairs) modes with the largest share (at least
    ``min_participation``) in the span the paired actuators push.  Gains ``g >= 0``: first
    the targeted block of ``Phi^T (D + D_a) Phi`` fitted to ``diag(2 zeta w)`` (non-negative
    least squares, in zeta units), then refined by least squares on the closed-loop damping
    of the pole most like each targeted mode (:func:`_modal_zeta`).  A decentralised
    damper cannot always reach ``zeta`` on every mode (the geometry fixes the ratios, and a
    stiff damper pins its point): ``targeted_zeta_range`` gives what was reached.  The
    figures give the decoupled (diagonal) estimate and the closed-loop modal damping per
    mode and name the modes left alone.
    """
    from scipy.optimize import least_squares, nnls

    if not 0 < zeta < 2:
        raise ValueError(f"skyhook: zeta must be in (0, 2), got {zeta}")
    if not 0 < collocation_min <= 1 or not 0 < min_participation <= 1:
        raise ValueError(f"skyhook: collocation_min and min_participation must be in (0, 1], got "
                         f"{collocation_min}, {min_participation}")
    dec = declared(rig, actuators, sensors)
    names, C, cos, pairs = _skyhook_pairs(rig, dec, collocation_min)
    Bp = dec.B[:, [j for _, j in pairs]]
    modes = mode_names(dec)
    part = _fraction(dec, Bp)
    w = np.sqrt(np.clip(dec.w2, 0.0, None))
    order = [i for i in np.argsort(-part, kind="stable") if part[i] >= min_participation and w[i] > 0]
    target: list[int] = []
    rankp = np.linalg.matrix_rank(Bp)
    for i in order:
        if len(target) < rankp and _independent((dec.Phi[:, target + [i]].T @ Bp)):
            target.append(int(i))
    if not target:
        raise DesignNotApplicable(
            f"rig '{rig.id}': the collocated actuators {[dec.actuators[j] for _, j in pairs]} reach no suspension "
            f"mode with a share >= min_participation {min_participation} (shares "
            f"{[round(float(p), 3) for p in part]}); lower min_participation or try 'hinf'")
    target.sort()
    sign = np.array([np.sign(cos[i, j]) for i, j in pairs])
    # modal damping matrix per unit gain of pair k: sign_k (Phi^T b_j)(c_i Phi)
    Pk = [s * np.outer(dec.Phi.T @ dec.B[:, j], C[i] @ dec.Phi) for (i, j), s in zip(pairs, sign)]
    # linear start: the targeted block of Phi^T (D + D_a) Phi close to diag(2 zeta w), in zeta units
    rows_ls, rhs = [], []
    for a_, i in enumerate(target):
        for l in target[a_:]:
            sc = 1.0 / (2 * np.sqrt(w[i] * w[l]))
            rows_ls.append([0.5 * (P[i, l] + P[l, i]) * sc for P in Pk])
            rhs.append(zeta - dec.c[i] * sc if i == l else 0.0)
    A_ls, b_ls = np.array(rows_ls), np.array(rhs)
    if np.all(zeta <= dec.zeta[target]):
        raise ValueError(f"skyhook: zeta = {zeta} is at or below the passive damping of the targeted modes "
                         f"{[round(float(z), 4) for z in dec.zeta[target]]}: ask for more damping")
    colscale = np.maximum(np.abs(A_ls).max(axis=0), 1e-300)
    g0 = nnls(A_ls / colscale, b_ls)[0] / colscale
    if not np.any(g0 > 0):
        raise DesignNotApplicable(f"rig '{rig.id}': no non-negative skyhook gain adds damping to the targeted modes "
                                  "(the pairs' damping is not positive there); check the sensor polarity or try 'hinf'")
    Mi_ = np.linalg.inv(dec.M)
    Z, I = np.zeros((dec.n, dec.n)), np.eye(dec.n)

    def closed(g):
        Da = sum(gk * s * np.outer(dec.B[:, j], C[i]) for gk, (i, j), s in zip(g, pairs, sign))
        return np.block([[Z, I], [-Mi_ @ dec.K, -Mi_ @ (dec.D + Da)]])

    # refine on the closed-loop modal damping itself (the block fit ignores the coupling)
    gs = max(float(np.max(g0)), 1e-300)
    fit = least_squares(lambda x: _modal_zeta(dec, closed(x * gs))[target] - zeta, g0 / gs,
                        bounds=(0.0, np.inf), x_scale=1.0)
    g = fit.x * gs
    if np.max(np.abs(_modal_zeta(dec, closed(g))[target] - zeta)) > np.max(np.abs(_modal_zeta(dec, closed(g0))[target]
                                                                                 - zeta)):
        g = g0
    added = np.diag(sum(gk * Pk_ for gk, Pk_ in zip(g, Pk)))  # modal damping added (diagonal)
    used = [k for k in range(len(pairs)) if g[k] > 0]
    sens_used = sorted({pairs[k][0] for k in used})
    acts_used = sorted({pairs[k][1] for k in used})
    Kmat = np.zeros((len(acts_used), len(sens_used)))
    for k in used:
        i, j = pairs[k]
        Kmat[acts_used.index(j), sens_used.index(i)] = -g[k] * sign[k]
    ins, outs = [names[i] for i in sens_used], [dec.actuators[j] for j in acts_used]
    sys = control.ss(np.zeros((0, 0)), np.zeros((0, len(ins))), np.zeros((len(outs), 0)), Kmat,
                     inputs=ins, outputs=outs, name="skyhook")
    predicted = (dec.c + added) / (2 * np.maximum(w, 1e-300))  # diagonal (decoupled) estimate
    ctrl = Controller(sys, "skyhook", rig.id, _signals(dec.model, ins), _actuator_signals(dec.model, outs), {})
    plant = dec.model.to_statespace(outputs=ins, floor=None)
    achieved = modal_damping_closed_loop(dec, close_loop(plant, [ctrl]))
    figures = {"zeta_design": zeta,
               "pairs": [{"actuator": dec.actuators[j], "sensor": names[i], "cos": float(cos[i, j]),
                          "gain": float(g[k])} for k, (i, j) in enumerate(pairs)],
               "modes_targeted": [_label(modes[i]) for i in target],
               "modes_left_alone": [_label(m) for i, m in enumerate(modes) if i not in target],
               "predicted_zeta": [float(z) for z in predicted],
               "closed_loop_modal_zeta": [float(z) for z in achieved],
               "targeted_zeta_range": [float(np.min(achieved[target])), float(np.max(achieved[target]))]}
    return _result(rig, dec, ctrl, figures, _grid(dec))


# ----------------------------------------------------------------------------- pid
def _pid_modes(rig, dec: Declared, position_fc_hz: float | None, min_participation: float):
    """The sensor groups and the controlled modes of ``pid`` (the mode selection of its
    docstring): ``(groups, actuated shares, sensed shares, sorted mode indices)``; raises
    :class:`DesignNotApplicable` without the sensors the loops need or without a mode both
    driven and seen."""
    if not dec.velocity and position_fc_hz is None:
        raise DesignNotApplicable(
            f"rig '{rig.id}' declares no velocity sensor (measurements {list(dec.measurements)}): the modal "
            f"velocity loops need one; " + (f"give position_fc_hz for a position PID per mode on the position "
                                            f"sensors {list(dec.position)}, or " if dec.position else "")
            + f"try {_without_velocity_hint(dec, 'pid')}")
    if position_fc_hz is not None and not dec.position:
        raise DesignNotApplicable(f"rig '{rig.id}' declares no position sensor (measurements "
                                  f"{list(dec.measurements)}): drop position_fc_hz for velocity loops only")
    groups = [g for g in (dec.velocity, dec.position if position_fc_hz is not None else {}) if g]
    act_share = _fraction(dec, dec.B)
    sen_share = np.min([_fraction(dec, np.array(list(g.values())).T) for g in groups], axis=0)
    score = np.minimum(act_share, sen_share)
    modes = mode_names(dec)
    w = np.sqrt(np.clip(dec.w2, 0.0, None))
    S: list[int] = []
    for i in np.argsort(-score, kind="stable"):
        if score[i] < min_participation or w[i] <= 0:
            continue
        trial = S + [int(i)]
        if _independent(dec.Phi[:, trial].T @ dec.B) and all(
                _independent((np.array(list(g.values())) @ dec.Phi[:, trial]).T) for g in groups):
            S = trial
    if not S:
        k = int(np.argmax(score))
        raise DesignNotApplicable(
            f"rig '{rig.id}': no mode is both driven by the actuators and seen by the sensors with a share >= "
            f"min_participation {min_participation} (best {_label(modes[k])}: actuated {act_share[k]:.3g}, sensed "
            f"{sen_share[k]:.3g}); add actuators/sensors along the modes, lower min_participation, or try 'hinf'")
    S.sort()
    return groups, act_share, sen_share, S


def pid_check(rig, *, position_fc_hz: float | None = None, min_participation: float = 0.5,
              actuators: Sequence[str] | None = None, sensors: Sequence[str] | None = None, **_options) -> None:
    """The applicability check of ``pid`` (what it refuses before any loop is tuned: the
    sensors its loops need, a mode both driven and seen); raises :class:`DesignNotApplicable`."""
    _pid_modes(rig, declared(rig, actuators, sensors), position_fc_hz, min_participation)


@register_generic("pid", check=pid_check)
def generic_pid(rig, *, zeta: float = 0.7, position_fc_hz: float | None = None, position_pm_deg: float = 50.0,
                min_participation: float = 0.5, actuators: Sequence[str] | None = None,
                sensors: Sequence[str] | None = None, tune: str | None = None,
                tune_starts: int = 1) -> DesignResult:
    """Modal decoupling on the controllable and observable modes, one loop per mode.

    Mode selection: each mode's share (M-norm of its projection, 0..1) in the span the
    actuators push (``M^-1 B``) and in the span the sensors see (``M^-1 C^T``); modes are
    taken by decreasing ``min(shares)`` (at least ``min_participation``) while the actuators
    drive them independently (``Phi_S^T B`` full row rank) and the sensors tell them apart
    (``C Phi_S`` full column rank).  The rest are left alone: named in the figures, held
    still by the actuators where that needs no more rank (``extra_modes`` of
    :func:`~avis_design.controllers.decoupling.modal_decoupling`) and included in the
    sensor basis where the sensors can separate them (no estimation spillover).
    Per controlled mode i (plant ``eta_i / v_i = 1 / (s^2 + c_i s + w_i^2)``): velocity
    feedback ``kp_i = 2 zeta w_i - c_i`` (1/s) from the velocity sensors, and with
    ``position_fc_hz`` an outer position PID (crossover ``position_fc_hz``, phase margin
    ``position_pm_deg``) from the position sensors: a double loop when both are declared,
    a position PID alone when only position sensors are.

    ``tune="hinf"``: the rule-based gains are the start of a fixed-structure H-infinity
    tuning (:func:`_tune_pid_hinf`, :func:`~avis_design.synthesis.structured.tune_structured`)
    on the weighted plant of the ``hinf`` design (transmissibility and effort channels of
    :func:`generic_hinf_spec` at its defaults); ``tune_starts`` starts (the rule-based one and
    perturbed ones).
    """
    if tune is not None and tune != "hinf":
        raise ValueError(f"pid: tune must be None or 'hinf', got {tune!r}")
    if isinstance(tune_starts, bool) or not isinstance(tune_starts, int) or not 1 <= tune_starts <= 20:
        raise ValueError(f"pid: tune_starts must be an integer in 1..20, got {tune_starts!r}")
    if not 0 < zeta < 2:
        raise ValueError(f"pid: zeta must be in (0, 2), got {zeta}")
    if position_fc_hz is not None and not position_fc_hz > 0:
        raise ValueError(f"pid: position_fc_hz must be positive (Hz) or None, got {position_fc_hz}")
    if not 0 < min_participation <= 1:
        raise ValueError(f"pid: min_participation must be in (0, 1], got {min_participation}")
    dec = declared(rig, actuators, sensors)
    groups, act_share, sen_share, S = _pid_modes(rig, dec, position_fc_hz, min_participation)
    modes = mode_names(dec)
    w = np.sqrt(np.clip(dec.w2, 0.0, None))
    alone = [i for i in range(dec.n) if i not in S]
    extra = []
    for i in alone:  # hold still what the actuators can without losing rank
        if _independent(dec.Phi[:, S + extra + [i]].T @ dec.B):
            extra.append(i)
    basis = list(S)
    for i in alone:  # estimate with every mode the sensors can tell apart
        if all(_independent((np.array(list(g.values())) @ dec.Phi[:, basis + [i]]).T) for g in groups):
            basis.append(i)
    full = len(S) == dec.n
    dmod = modal_decoupling(dec.M, dec.D, dec.K, dec.B, axes=[f"mode{i + 1}" for i in S],
                            modes=None if full else S, extra_modes=() if full else extra)
    loops = []
    for k, i in enumerate(S):
        kv = float(2 * zeta * w[i] - dec.c[i])
        if dec.velocity and kv <= 0:
            raise ValueError(f"pid: zeta = {zeta} is below the passive damping {dec.zeta[i]:.4g} of "
                             f"{_label(modes[i])}: ask for more damping")
        if dec.velocity and position_fc_hz is not None:
            loops.append(AxisLoop(outer_fc_hz=position_fc_hz, outer_pm_deg=position_pm_deg, inner="velocity",
                                  inner_gain=kv))
        elif dec.velocity:
            loops.append(AxisLoop(inner="velocity", inner_gain=kv))
        else:
            loops.append(AxisLoop(outer_fc_hz=position_fc_hz, outer_pm_deg=position_pm_deg))
    try:
        ctrl = decoupled_controller(
            dec.model, dmod, loops, velocity_sensors=list(dec.velocity),
            position_sensors=list(dec.position) if position_fc_hz is not None else (), actuators=list(dec.actuators),
            basis=None if full else dec.Phi[:, sorted(basis)],
            kind="pid")
    except ValueError as exc:  # tune_pid: the phase margin is out of reach at that crossover
        raise DesignNotApplicable(f"rig '{rig.id}': {exc}") from None
    plant = dec.model.to_statespace(outputs=ctrl.input_names, floor=None)
    achieved = modal_damping_closed_loop(dec, close_loop(plant, [ctrl]))
    figures = {"zeta_design": zeta, "decoupling": "modal" if full else "modal (controllable subspace)",
               "residual_modal_coupling": dmod.residual_coupling,
               "position_fc_hz": position_fc_hz,
               "modes_controlled": [_label(modes[i]) for i in S],
               "modes_left_alone": [_label(modes[i]) for i in alone],
               "modes_left_alone_coordinates": [modes[i]["dominant"] for i in alone],
               "mode_shares": [{"mode": i + 1, "dominant": modes[i]["dominant"], "actuated": float(act_share[i]),
                                "sensed": float(sen_share[i])} for i in range(dec.n)],
               "closed_loop_modal_zeta": [float(z) for z in achieved]}
    if tune == "hinf":
        ctrl, tuned = _tune_pid_hinf(rig, dec, dmod, loops, ctrl, None if full else dec.Phi[:, sorted(basis)],
                                     position_fc_hz, tune_starts)
        plant = dec.model.to_statespace(outputs=ctrl.input_names, floor=None)
        tuned["closed_loop_modal_zeta_rule_based"] = figures["closed_loop_modal_zeta"]
        zeta_tuned = modal_damping_closed_loop(dec, close_loop(plant, [ctrl]))
        figures["closed_loop_modal_zeta"] = [float(z) for z in zeta_tuned]
        figures.update(tuned)
    return _result(rig, dec, ctrl, figures, _grid(dec, position_fc_hz))


def _tune_pid_hinf(rig, dec: Declared, dmod, loops: list[AxisLoop], ctrl: Controller, basis,
                   position_fc_hz: float | None, n_starts: int) -> tuple[Controller, dict]:
    """Fixed-structure H-infinity tuning of the modal PID (``pid`` with ``tune="hinf"``).

    Structure (:func:`~avis_design.synthesis.structured.decoupled_structure`): the same
    decoupling ``F = T_out v`` and sensor combinations ``eta = T_in E y`` as the rule-based
    design; per controlled mode the loop of the rule-based design with its gains free:
    velocity loop ``v_i = -kv_i wf_i/(s + wf_i) eta_i'`` (a roll-off ``wf_i`` is added,
    started at 10 times the highest suspension mode: static velocity feedback keeps its
    effort at high frequency, where the effort weight is 10), position PID ``kp, ki, kd, wf``
    (``wf``: the rule-based derivative filter, 10 times the crossover), or the cascade
    ``v_i = -kv_i (PID eta_i + eta_i')``.  Weighted plant: :func:`generic_hinf_spec` at its
    defaults (floor, actuator-force and sensor-noise inputs; payload displacement and
    actuator effort outputs), i.e. the ``hinf`` design's.  Figures: the weighted peak of the
    rule-based PID, of the start and of the tuned PID (exact norm, rechecked by a sweep;
    peak frequencies in Hz, None when the peak is at infinite frequency),
    the full-order optimum gamma on the same plant (``hinfsyn``) and the ratio tuned /
    full order (>= 1 - gamma_tol: a fixed structure cannot do better), and the tuned parameters
    left on a bound of their range (``tuned_parameters_at_bounds``: the structure wants more there).
    """
    from avis_design.controllers.decoupling import sensor_map
    from avis_design.synthesis import hinf_norm, lft_lower
    from avis_design.synthesis import structured as st

    spec = generic_hinf_spec(rig, dec=dec, noise_per_static_gain=False)
    if spec.integrated or dec.acceleration:
        raise DesignNotApplicable(f"rig '{rig.id}': tune='hinf' tunes the velocity/position loops; the declared "
                                  f"accelerations {list(dec.acceleration)} have no place in them: select "
                                  "sensors=... without them, or use 'hinf'")
    spec = dataclasses.replace(spec, measurement_scale={})
    gp = hinf_spec_plant(dec.model, spec)
    ys, us = list(gp.y), list(gp.u)
    groups = {"velocity": list(dec.velocity), "position": list(dec.position) if position_fc_hz is not None else []}
    rows = {}
    for qty, names in groups.items():
        if names:
            E = dmod.T_in @ sensor_map(dec.model, names, qty, basis=basis)
            R = np.zeros((E.shape[0], len(ys)))
            R[:, [ys.index(nm) for nm in names]] = E
            rows[qty] = R
    T_out = dmod.T_out[[list(dec.actuators).index(u) for u in us]]
    wf_vel = 2 * np.pi * 10 * float(dec.f_hz.max())
    axes = []
    for loop, ax in zip(loops, dmod.axes):
        fig = ctrl.figures["axes"][ax]
        outer = fig.get("outer")
        pidv = {}
        if outer is not None:
            pidv = {k: (float(outer[k]) if outer[k] else None) for k in ("kp", "ki", "kd")}
            pidv["wf"] = 10 * float(outer["crossover_rad_s"]) if pidv["kd"] else None
        if loop.inner is not None and outer is not None:
            axes.append({"loop": "double", "kv": float(fig["inner"]["kp"]), **pidv})
        elif loop.inner is not None:
            axes.append({"loop": "velocity", "kv": float(fig["inner"]["kp"]), "wf": wf_vel})
        else:
            axes.append({"loop": "position", **pidv})
    structure = st.decoupled_structure(T_out, rows, axes, inputs=ys, outputs=us)
    # the rule-based controller in the weighted plant's signal order (unused measurements: zero columns)
    K0 = ctrl.sys
    cin = [list(K0.input_labels).index(y) if y in K0.input_labels else None for y in ys]
    cout = [list(K0.output_labels).index(u) for u in us]

    def cols(Mx):
        Mx = np.asarray(Mx, float)
        return np.column_stack([Mx[:, j] if j is not None else np.zeros(Mx.shape[0]) for j in cin])

    Kr = control.ss(K0.A, cols(K0.B) if K0.nstates else np.zeros((0, len(ys))),
                    np.asarray(K0.C, float)[cout] if K0.nstates else np.zeros((len(us), 0)),
                    cols(np.asarray(K0.D, float)[cout]))
    rule_peak, rule_w = hinf_norm(lft_lower(gp.P, Kr, gp.nmeas, gp.ncon))
    try:
        res = st.tune_structured(gp.P, gp.nmeas, gp.ncon, structure, n_starts=n_starts)
    except st.TuningFailure as exc:
        raise DesignNotApplicable(f"rig '{rig.id}': {exc}") from None
    gap = st.full_order_gap(gp.P, gp.nmeas, gp.ncon, res.peak, gamma_tol=spec.gamma_tol)
    K = res.K
    Bk, Dk = np.asarray(K.B, float), np.asarray(K.D, float)
    used = [j for j in range(len(ys)) if np.any(Dk[:, j]) or (K.nstates and np.any(Bk[:, j]))]
    ins = [ys[j] for j in used]
    Ku = control.ss(K.A, Bk[:, used] if K.nstates else np.zeros((0, len(used))), K.C, Dk[:, used],
                    inputs=ins, outputs=us, name="pid")
    ratio, tol = float(gap["ratio"]), float(spec.gamma_tol)

    def hz(w):  # peak frequency; None: at infinite frequency (a feedthrough peak; files refuse inf)
        return float(w / (2 * np.pi)) if np.isfinite(w) else None

    figures = {"tune": "hinf", "weighted_plant": "the hinf design's (generic_hinf_spec defaults)",
               "weighted_peak_rule_based": float(rule_peak),
               "weighted_peak_rule_based_hz": hz(rule_w),
               "weighted_peak_start": float(res.peak_start),
               "weighted_peak_tuned": float(res.peak), "weighted_peak_tuned_hz": hz(res.peak_rad_s),
               "weighted_peak_tuned_sweep": float(res.peak_sweep), "weighted_peak_tuned_grid": float(res.grid_peak),
               "weighted_peak_reduction": float(1 - res.peak / rule_peak),
               "gamma_full_order": gap["gamma"], "gamma_full_order_bounds": (gap["gamma_lower"], gap["gamma_upper"]),
               "gamma_full_order_verified": gap["gamma_verified"],
               "tuned_to_full_order_ratio": ratio,
               "tuned_vs_full_order": ("at the full-order optimum (within the bisection tolerance)"
                                       if ratio <= 1 + 2 * tol else f"{100 * (ratio - 1):.3g} % above the full-order "
                                                                    "optimum"),
               "tuning_converged": res.converged, "tuning_status": res.status,
               "tuned_parameters_at_bounds": dict(res.at_bounds),
               "tuning_grid_points": int(res.omega.size), "tuning_starts": n_starts,
               "tuned_parameters": {k: float(v) for k, v in res.values.items()},
               "tuned_spectral_abscissa": float(res.spectral_abscissa)}
    tuned = Controller(Ku, "pid", rig.id, _signals(dec.model, ins), _actuator_signals(dec.model, us),
                       {"tuning": "structured H-infinity", "tuned_parameters": figures["tuned_parameters"]})
    return tuned, figures


# ----------------------------------------------------------------------------- H-infinity body
@dataclass(frozen=True)
class HinfSpec:
    """An H-infinity design as data: the generalized plant of
    :func:`~avis_design.synthesis.plants.avis_plant` and what to report.

    ``payload`` (performance coordinates, displacement), ``measurements``, ``controls``;
    the weights as ``avis_plant`` takes them (one weight, or ``{signal: weight}``).
    ``gamma_relax``: the controller is the central one at ``gamma_relax`` times the
    optimal gamma's upper bracket (1: the near-optimal one).  ``pairs`` (floor input,
    coordinate) and ``compliance`` ``{coordinate: (actuators, scale)}`` define the peak
    figures over ``f_hz`` (Hz): compliance is ``max_j |q_c / u_j| * scale`` (``scale`` one
    number, or ``{actuator: scale}``).
    ``effort_rolloff_hz``: where the effort weight crosses 1 (reported).  ``inputs`` /
    ``outputs``: Signals of the controller (default: the model's names and units).
    ``options``: the design's own options, echoed in the figures.  ``margins``: compute the
    margins at the plant input (False leaves them NaN, for candidate controllers).
    ``integrated``: ``{measurement: acceleration row}`` of acceleration measurements
    (``y = row . q''``) that enter the synthesis through the leaky integrator
    ``1 / (s + leak_rad_s)`` (:func:`integrated_acceleration_plant`; the controller keeps
    that filter on its input).  ``measurement_scale``: ``{measurement: g}``; the synthesis
    sees ``y / g`` (conditioning only: the H-infinity problem is the same) and the
    controller's input gain ``1 / g`` undoes it.
    """

    payload: tuple[str, ...]
    measurements: tuple[str, ...]
    controls: tuple[str, ...]
    performance_weight: Any
    effort_weight: Any
    f_hz: np.ndarray
    floor_weight: Any = 1.0
    force_weight: Any = None
    noise_weight: Any = None
    gamma_relax: float = 1.0
    gamma_tol: float = 1e-3
    pairs: tuple[tuple[str, str], ...] = ()
    compliance: dict = field(default_factory=dict)
    effort_rolloff_hz: float = float("nan")
    inputs: tuple[Signal, ...] | None = None
    outputs: tuple[Signal, ...] | None = None
    options: dict = field(default_factory=dict)
    margins: bool = True
    integrated: dict = field(default_factory=dict)
    leak_rad_s: float = float("nan")
    measurement_scale: dict = field(default_factory=dict)


def integrated_acceleration_plant(model, outputs: Sequence[str], integrated: dict, leak_rad_s: float, *,
                                  floor: str | None = "displacement", inputs: Sequence[str] | None = None):
    """The rig state space with ``outputs`` and, for every ``{name: row}`` of ``integrated``,
    the output ``name = row . q'' / (s + leak_rad_s)`` (a leaky-integrated acceleration:
    about the velocity ``row . q'`` above ``leak_rad_s``, rad/s).

    ``row . q''`` alone is improper with floor displacement input when ``D0 != 0``
    (``q'' = p' + M^-1 D0 x0'`` in the shifted states ``p = q' - M^-1 D0 x0`` of
    :meth:`~avis_design.mechanics.model.MechanicalModel.to_statespace`); the filtered signal
    is proper: with ``G = row M^-1 D0``, state ``xi' = -leak xi + row . p' - leak G x0``,
    output ``xi + G x0``.  One filter state per integrated measurement, named
    ``<name>_int``.  ``floor``/``inputs`` as ``to_statespace``."""
    if not leak_rad_s > 0:
        raise ValueError(f"leak_rad_s must be positive (rad/s), got {leak_rad_s!r}")
    arr = model.state_space_arrays(list(outputs), floor=floor, inputs=inputs)
    A, Bz, C, D = (np.asarray(x, float) for x in (arr.A, arr.B, arr.C, arr.D))
    n, nx, nw = model.n, A.shape[0], Bz.shape[1]
    names = list(integrated)
    rows = np.array([np.asarray(integrated[k], float) for k in names]).reshape(len(names), n)
    num = model.numeric()
    floor_cols = [j for j, lab in enumerate(arr.input_labels) if lab in model.floor_inputs]
    G = np.zeros((len(names), nw))
    if floor == "displacement" and floor_cols:
        G[:, floor_cols] = rows @ np.linalg.solve(num.M, num.D0)
    elif floor not in (None, "displacement") and floor_cols:
        raise ValueError("integrated accelerations are built for floor='displacement' or None")
    na = len(names)
    Aa = np.zeros((nx + na, nx + na))
    Aa[:nx, :nx] = A
    Aa[nx:, :nx] = rows @ A[n:2 * n]
    Aa[nx:, nx:] = -leak_rad_s * np.eye(na)
    Ba = np.vstack([Bz, rows @ Bz[n:2 * n] - leak_rad_s * G])
    Ca = np.vstack([np.hstack([C, np.zeros((C.shape[0], na))]), np.hstack([np.zeros((na, nx)), np.eye(na)])])
    Da = np.vstack([D, G])
    return control.ss(Aa, Ba, Ca, Da, states=list(arr.state_labels) + [f"{k}_int" for k in names],
                      inputs=list(arr.input_labels), outputs=list(arr.output_labels) + names,
                      name=f"{model.rig or model.name}")


def hinf_spec_plant(model, spec: HinfSpec):
    """The generalized plant of ``spec`` (a :class:`~avis_design.synthesis.plants.GeneralizedPlant`):
    :func:`~avis_design.synthesis.plants.avis_plant`, or with ``spec.integrated`` the same
    channels on :func:`integrated_acceleration_plant` (measurements unscaled: the
    ``measurement_scale`` is applied by :func:`hinf_design`)."""
    from avis_design.synthesis.plants import avis_plant, generalized_plant

    if not spec.integrated:
        return avis_plant(model, payload=list(spec.payload), measurements=list(spec.measurements),
                          controls=list(spec.controls), performance_weight=spec.performance_weight,
                          effort_weight=spec.effort_weight, floor_weight=spec.floor_weight,
                          force_weight=spec.force_weight, noise_weight=spec.noise_weight)
    controls = list(spec.controls)
    other = [i for i in model.inputs if i not in controls]
    act = controls + (other if spec.force_weight is not None else [])
    direct = [m for m in spec.measurements if m not in spec.integrated]
    outs = list(dict.fromkeys([*spec.payload, *direct]))
    floor = "displacement" if spec.floor_weight is not None else None
    rig_ss = integrated_acceleration_plant(model, outs, spec.integrated, spec.leak_rad_s, floor=floor, inputs=act)

    def per(w, name):
        return w[name] if isinstance(w, dict) else w

    dist = {f: per(spec.floor_weight, f) for f in model.floor_inputs} if floor else {}
    dist.update({o: per(spec.force_weight, o) for o in other} if spec.force_weight is not None else {})
    return generalized_plant(
        rig_ss, controls=controls, measurements=list(spec.measurements),
        performance={q: per(spec.performance_weight, q) for q in spec.payload},
        control_weights={c: per(spec.effort_weight, c) for c in controls}, disturbances=dist,
        input_disturbances={c: per(spec.force_weight, c) for c in controls} if spec.force_weight is not None else {},
        noise={m: per(spec.noise_weight, m) for m in spec.measurements} if spec.noise_weight is not None else {})


def _measurement_filter(spec: HinfSpec) -> control.StateSpace:
    """``y_synthesis = F y``: per measurement ``1 / (g s + g leak)`` for an integrated
    acceleration, ``1 / g`` otherwise (``g`` from ``spec.measurement_scale``, default 1)."""
    meas = list(spec.measurements)
    g = np.array([float(spec.measurement_scale.get(m, 1.0)) for m in meas])
    ii = [k for k, m in enumerate(meas) if m in spec.integrated]
    na, ny = len(ii), len(meas)
    A = -spec.leak_rad_s * np.eye(na) if na else np.zeros((0, 0))
    B = np.zeros((na, ny))
    C = np.zeros((ny, na))
    D = np.diag(1.0 / g)
    for r, k in enumerate(ii):
        B[r, k] = 1.0
        C[k, r] = 1.0 / g[k]
        D[k, k] = 0.0
    return control.ss(A, B, C, D, inputs=meas, outputs=meas)


def _scaled_plant(gp, spec: HinfSpec):
    """``gp.P`` with its measurement rows divided by ``spec.measurement_scale``."""
    if not spec.measurement_scale:
        return gp.P
    P = gp.P
    ny = P.noutputs
    s = np.ones(ny)
    for k, m in enumerate(gp.y):
        s[ny - gp.nmeas + k] = 1.0 / float(spec.measurement_scale.get(m, 1.0))
    return control.ss(P.A, P.B, s[:, None] * np.asarray(P.C), s[:, None] * np.asarray(P.D),
                      inputs=list(P.input_labels), outputs=list(P.output_labels), states=list(P.state_labels))


def peaks(model, controller: Controller | None, f_hz: np.ndarray, *, pairs: Sequence[tuple[str, str]],
          compliance: dict | None = None) -> dict:
    """Per coordinate of ``pairs`` (floor input, coordinate): peak transmissibility
    ``|q / q0|`` (m/m, rad/rad; floor displacement input) over ``f_hz`` and its frequency,
    and with ``compliance = {coordinate: (actuators, scale)}`` the normalised compliance
    ``max_j max_f |q / u_j| * scale`` (``scale`` a number or ``{actuator: scale}``).  ``controller`` None: the passive rig."""
    f_hz = np.asarray(f_hz, dtype=float)
    resp, ins, ous = _floor_response(model, [controller] if controller else [], f_hz)
    out = {}
    for f0, c in pairs:
        t = np.abs(resp[ous.index(c), ins.index(f0)])
        entry = {"transmissibility": float(t.max()), "transmissibility_peak_hz": float(f_hz[t.argmax()])}
        if compliance and c in compliance:
            acts, scale = compliance[c]
            if isinstance(scale, dict):
                entry["compliance_normalised"] = max(
                    float(np.abs(resp[ous.index(c), ins.index(f"ff_{a}" if controller else a)]).max()) * float(scale[a])
                    for a in acts)
            else:
                entry["compliance_normalised"] = max(
                    float(np.abs(resp[ous.index(c), ins.index(f"ff_{a}" if controller else a)]).max())
                    for a in acts) * float(scale)
        out[c] = entry
    return out


def _floor_response(model, controllers, f_hz: np.ndarray):
    """:func:`~avis_design.frequency.loop_response` with floor displacement inputs; when a
    measured acceleration is improper with floor displacement (``D0 != 0``), computed with
    floor velocity inputs ``x0_dot`` instead and their columns multiplied by ``j w``
    (displacement = velocity / (j w)), relabelled ``x0``."""
    try:
        return loop_response(model, controllers, f_hz)
    except ValueError as exc:
        if "improper" not in str(exc):
            raise
    resp, ins, ous = loop_response(model, controllers, f_hz, floor="velocity")
    resp = np.array(resp, dtype=complex)
    jw = 2j * np.pi * np.asarray(f_hz, float)
    ins = list(ins)
    for k, lab in enumerate(ins):
        if lab.endswith("_dot") and lab[:-4] in model.floor_inputs:
            resp[:, k, :] = resp[:, k, :] * jw
            ins[k] = lab[:-4]
    return resp, ins, ous


def _freqresp(sys, w: np.ndarray) -> np.ndarray:
    """(nw, ny, nu) frequency response by batched solves (no python-control)."""
    A, B, C, D = (np.asarray(m, float) for m in (sys.A, sys.B, sys.C, sys.D))
    if A.size == 0:
        return np.broadcast_to(D, (len(w),) + D.shape).astype(complex)
    n = A.shape[0]
    S = 1j * w[:, None, None] * np.eye(n) - A
    return C @ np.linalg.solve(S, np.broadcast_to(B, (len(w),) + B.shape)) + D


def verify_gamma(P, K, nmeas: int, ncon: int, gamma: float, *, rtol: float = 2e-3) -> dict:
    """Independent check of a claimed closed-loop H-infinity norm ``gamma``.

    ``F_l(P, K)(jw) = P11 + P12 K (I - P22 K)^-1 P21`` from the frequency responses of P and
    K (no state-space LFT), ``sigma_max`` on a log grid around the closed-loop pole
    magnitudes plus every pole's ``|Im p|``, refined around the three best points; the
    closed loop's stability from the eigenvalues of ``lft_lower(P, K)``.  Raises
    :class:`~avis_design.synthesis.hinfinity.SynthesisError` if the loop is unstable or
    the sweep finds more than ``gamma`` (relative 1e-6); ``consistent`` tells whether it
    reaches ``gamma`` within ``rtol``.  Frequencies in rad/s.
    """
    from scipy.optimize import minimize_scalar

    from avis_design.synthesis import lft_lower
    from avis_design.synthesis.hinfinity import SynthesisError

    CL = lft_lower(P, K, nmeas, ncon)
    ps = pole_summary(CL)
    if ps.verdict != "stable":
        raise SynthesisError(f"closed loop F_l(P, K) is {ps.verdict} (max Re p = {-ps.stability_margin:.3g} 1/s)")
    ny, nu = P.noutputs - nmeas, P.ninputs - ncon

    def sigma(w):
        w = np.atleast_1d(np.asarray(w, float))
        Pw, Kw = _freqresp(P, w), _freqresp(K, w)
        P11, P12, P21, P22 = Pw[:, :ny, :nu], Pw[:, :ny, nu:], Pw[:, ny:, :nu], Pw[:, ny:, nu:]
        X = np.linalg.solve(np.eye(nmeas)[None] - P22 @ Kw, P21)
        return np.linalg.svd(P11 + P12 @ Kw @ X, compute_uv=False)[:, 0]

    mag = np.abs(ps.poles)
    mag = mag[mag > 0]
    lo, hi = (mag.min() / 100, mag.max() * 100) if mag.size else (1e-2, 1e4)
    w = np.unique(np.concatenate([[0.0], np.logspace(np.log10(lo), np.log10(hi), 600),
                                  np.abs(ps.poles.imag[ps.poles.imag > 0])]))
    s = sigma(w)
    best_w, best = float(w[np.argmax(s)]), float(s.max())
    for k in np.argsort(-s)[:3]:
        a, b = w[max(k - 1, 0)], w[min(k + 1, len(w) - 1)]
        if b <= a:
            continue
        r = minimize_scalar(lambda x: -float(sigma(x)[0]), bounds=(a, b), method="bounded",
                            options={"xatol": 1e-10 * max(b, 1.0)})
        if -r.fun > best:
            best, best_w = float(-r.fun), float(r.x)
    if best > gamma * (1 + 1e-6):
        raise SynthesisError(f"the frequency sweep finds ||F_l(P, K)|| >= {best:.6g} at {best_w / (2 * np.pi):.4g} Hz "
                             f"> the claimed gamma {gamma:.6g}")
    return {"gamma_frequency_sweep": best, "gamma_frequency_sweep_hz": best_w / (2 * np.pi),
            "consistent": bool(best >= gamma * (1 - rtol))}


def _multiloop_alpha(lm) -> float:
    """Simultaneous disk margin of :func:`~avis_design.margins.rig_loop_margins` ``lm``: the
    D-scaled multiloop margin, or with one actuator loop (``lm.multiloop`` None) that loop's
    disk margin, which is the same quantity; NaN without margins."""
    if lm is None:
        return float("nan")
    if lm.multiloop is not None:
        return float(lm.multiloop.alpha)
    if len(lm.disk) == 1:
        return float(lm.disk[0].alpha)
    return float("nan")


def hinf_design(rig, model, spec: HinfSpec, kind: str = "hinf") -> DesignResult:
    """The one H-infinity body: plant, gamma iteration, independent checks, figures.

    :func:`~avis_design.synthesis.hinfsyn` bisects gamma (its result's norm recomputed by
    SLICOT ``AB13DD``, a frequency-domain level-set iteration independent of the Riccati synthesis); with
    ``gamma_relax > 1`` the central controller at ``gamma_relax`` times the optimal bracket's
    upper end is used instead (norm recomputed again).  :func:`verify_gamma` then checks the
    returned norm by a frequency sweep, and the physical loop (rig plant, controller wired by
    names) is checked by its poles.  The synthesis sees ``spec.measurement_scale``-scaled and
    ``spec.integrated`` leaky-integrated measurements; the controller returned is ``K F``
    (:func:`_measurement_filter`), a map of the raw measurements.  Figures (the same keys for every configuration):
    gamma (recomputed), gamma_opt, gamma_bounds, gamma_relax, gamma_design,
    gamma_frequency_sweep, plant / controller sizes, the fastest controller pole, margins at
    the plant input, passive and active peaks per axis.
    """
    from avis_design.margins import rig_loop_margins
    from avis_design.synthesis import hinfsyn

    if not spec.gamma_relax >= 1.0:
        raise ValueError(f"gamma_relax must be >= 1 (a factor on gamma_opt), got {spec.gamma_relax!r}")
    if not spec.gamma_tol > 0:
        raise ValueError(f"gamma_tol must be positive, got {spec.gamma_tol!r}")
    gp = hinf_spec_plant(model, spec)
    P = _scaled_plant(gp, spec)
    opt = hinfsyn(P, gp.nmeas, gp.ncon, gamma_tol=spec.gamma_tol)
    res = opt
    if spec.gamma_relax > 1.0:
        # gamma_tol = 1 stops the bisection at once: the central controller at gamma_max;
        # hinfsyn still recomputes its closed-loop norm (res.gamma) independently
        res = hinfsyn(P, gp.nmeas, gp.ncon, gamma_tol=1.0, gamma_max=spec.gamma_relax * opt.gamma_opt_bounds[1])
    K = res.K
    check = verify_gamma(P, K, gp.nmeas, gp.ncon, res.gamma)
    meas, ctrls = list(spec.measurements), list(spec.controls)
    Ksys = control.ss(K.A, K.B, K.C, K.D, inputs=meas, outputs=ctrls)
    if spec.integrated or spec.measurement_scale:  # the controller of the raw measurements: K F
        Ksys = control.series(_measurement_filter(spec), Ksys)
    ins = spec.inputs or _signals(model, meas)
    outs = spec.outputs or _actuator_signals(model, ctrls)
    ctrl = Controller(control.ss(Ksys.A, Ksys.B, Ksys.C, Ksys.D, inputs=meas, outputs=ctrls, name=kind), kind, rig.id,
                      ins, outs, {"gamma": res.gamma, "gamma_bounds": tuple(opt.gamma_opt_bounds)})
    plant = model.to_statespace(outputs=meas, floor=None)
    cl = close_loop(plant, [ctrl])
    pairs, comp = list(spec.pairs), dict(spec.compliance)
    passive = peaks(model, None, spec.f_hz, pairs=pairs, compliance=comp)
    active = peaks(model, ctrl, spec.f_hz, pairs=pairs, compliance=comp)
    lm = rig_loop_margins(model, ctrl) if spec.margins else None
    kp = np.asarray(Ksys.poles())
    figures = {**spec.options,
               "gamma": res.gamma, "gamma_opt": opt.gamma, "gamma_bounds": tuple(opt.gamma_opt_bounds),
               "gamma_relax": spec.gamma_relax, "gamma_design": res.gamma_design,
               "gamma_frequency_sweep": check["gamma_frequency_sweep"],
               "gamma_frequency_sweep_hz": check["gamma_frequency_sweep_hz"],
               "generalized_plant_states": gp.P.nstates, "controller_states": int(Ksys.nstates),
               "controller_fastest_pole_hz": float(np.abs(kp).max() / (2 * np.pi)) if kp.size else 0.0,
               "effort_rolloff_hz": float(spec.effort_rolloff_hz),
               "open_loop_modes_hz": [float(f) for f in model.modes().frequencies_hz],
               "loop_at_a_time_disk_margins": {a: d.alpha for a, d in zip(ctrls, lm.disk)} if lm else {},
               "multiloop_disk_margin": _multiloop_alpha(lm),
               "sigma_min_I_plus_L": lm.sigma.beta if lm else float("nan"),
               "passive_peaks": passive, "active_peaks": active,
               "passive_peak_transmissibility": {c: v["transmissibility"] for c, v in passive.items()},
               "active_peak_transmissibility": {c: v["transmissibility"] for c, v in active.items()},
               "peak_transmissibility_ratio": {c: passive[c]["transmissibility"] / active[c]["transmissibility"]
                                               for c in passive}}
    ctrl = Controller(ctrl.sys, ctrl.kind, rig.id, ctrl.inputs, ctrl.outputs, {**ctrl.figures, **figures})
    ol = pole_summary(plant)
    return DesignResult(rig.id, ctrl, ol, pole_summary(cl, passive=ol), figures)


# ----------------------------------------------------------------------------- hinf from a short spec
def _effort_scales(dec: Declared) -> np.ndarray:
    """Per actuator, the signal that statically moves the payload 1 m on the translation it
    moves most: ``1 / max_i |(K^-1 b_j)_i|`` over the coordinates in m (all coordinates if
    none is), in actuator units per m."""
    if np.linalg.matrix_rank(dec.K) < dec.n:
        raise DesignNotApplicable(f"rig '{dec.rig}': K is singular (a free rigid-body motion): the effort scale "
                                  "needs a suspension on every coordinate; add mounts or try 'pid'")
    G = np.abs(np.linalg.solve(dec.K, dec.B))
    trans = [i for i, u in enumerate(dec.model.coordinate_units) if u == "m"]
    m = G[trans or list(range(dec.n))].max(axis=0)
    if np.any(m == 0):
        raise DesignNotApplicable(f"rig '{dec.rig}': actuators {[a for a, x in zip(dec.actuators, m) if x == 0]} "
                                  "move no translation; leave them out (actuators=...)")
    return 1.0 / m


def static_compliance_scales(model, actuators: Sequence[str]) -> dict:
    """``{coordinate: (actuators, {actuator: 1 / |(K^-1 B)_{c,a}|})}`` over the actuators with a
    static passive compliance on c (at least 1e-6 of the largest): for :func:`peaks`, the
    compliance relative to its static passive value."""
    num = model.numeric()
    B = num.B[:, [model.inputs.index(a) for a in actuators]]
    G0 = np.abs(np.linalg.solve(num.K, B))
    comp = {}
    for i, c in enumerate(model.coordinates):
        keep = [j for j in range(len(actuators)) if G0[i, j] > 1e-6 * G0[i].max()]
        if keep:
            comp[c] = ([actuators[j] for j in keep], {actuators[j]: 1.0 / float(G0[i, j]) for j in keep})
    return comp


def sensor_static_gains(dec: Declared, effort_scales: np.ndarray | None = None) -> dict:
    """Per measurement, its static gain ``g`` (sensor units per m, m/s or m/s^2 of the motion
    it reads, 1 for a plain coordinate): ``max_j |r . (K^-1 K0)_j|`` with ``r`` the sensor's
    position, velocity or acceleration row and ``(K^-1 K0)_j`` the rigid motion a unit floor
    input ``j`` carries the rig along with at DC; for a sensor that sees no floor motion
    (or a rig without a floor), ``max_j |r . K^-1 b_j| s_j`` over the actuators, ``s_j``
    the effort scale (the actuator signal moving the payload 1 m, :func:`_effort_scales`);
    1 where both are 0."""
    s_act = _effort_scales(dec) if effort_scales is None else np.asarray(effort_scales, float)
    num = dec.model.numeric()
    rigid = np.linalg.solve(dec.K, num.K0) if dec.model.floor_inputs else np.zeros((dec.n, 0))
    driven = np.linalg.solve(dec.K, dec.B) * s_act[None, :]
    out = {}
    for group in (dec.position, dec.velocity, dec.acceleration):
        for name, row in group.items():
            g = float(np.abs(row @ rigid).max()) if rigid.size else 0.0
            if not g > 1e-12 * np.abs(row).max():
                g = float(np.abs(row @ driven).max())
            out[name] = g if g > 1e-12 * np.abs(row).max() else 1.0
    return out


def generic_hinf_spec(rig, *, transmissibility_bound: float = 2.0, bandwidth_hz: float | None = None,
                      sensor_noise_rel: float = 1e-3, effort_limit_rel: float = 5.0,
                      force_disturbance_rel: float | None = 0.1, gamma_relax: float = 1.0, gamma_tol: float = 1e-3,
                      actuators: Sequence[str] | None = None, sensors: Sequence[str] | None = None,
                      dec: Declared | None = None, noise_per_static_gain: bool = True) -> HinfSpec:
    """The :class:`HinfSpec` of design ``hinf`` (see :func:`generic_hinf`).

    ``noise_per_static_gain=False``: the sensor noise ``sensor_noise_rel * w_s`` (velocity)
    and ``sensor_noise_rel`` (position) directly in the sensor's units (``g = 1``), the plant
    the ``pid`` tuning (``tune="hinf"``) is defined on."""
    from avis_design.synthesis import makeweight

    for name, v in (("transmissibility_bound", transmissibility_bound), ("sensor_noise_rel", sensor_noise_rel),
                    ("effort_limit_rel", effort_limit_rel)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ValueError(f"hinf: {name} must be a positive number, got {v!r}")
    if force_disturbance_rel is not None and not force_disturbance_rel > 0:
        raise ValueError(f"hinf: force_disturbance_rel must be positive or None, got {force_disturbance_rel!r}")
    dec = dec or declared(rig, actuators, sensors)
    model = dec.model
    if dec.other:
        raise DesignNotApplicable(
            f"rig '{rig.id}': measurements {list(dec.other)} are not pure positions, velocities or accelerations "
            "(a sensor row mixing them, or reading the floor); choose sensors=... (e.g. '<coordinate>_dot')")
    meas = list(dec.velocity) + list(dec.position) + list(dec.acceleration)
    if not meas:
        raise DesignNotApplicable(f"rig '{rig.id}' declares no measurement; give sensors=...")
    if not model.floor_inputs and force_disturbance_rel is None:
        raise DesignNotApplicable(f"rig '{rig.id}' has no floor inputs (no transmissibility) and "
                                  "force_disturbance_rel=None leaves no disturbance: give force_disturbance_rel")
    f_pos = dec.f_hz[dec.f_hz > 0]
    if not f_pos.size:
        raise DesignNotApplicable(f"rig '{rig.id}' has no suspension mode (all frequencies 0); try 'pid'")
    ws = 2 * np.pi * float(f_pos.min())
    bw = 10 * ws / (2 * np.pi) if bandwidth_hz is None else float(bandwidth_hz)
    if not bw > 0:
        raise ValueError(f"hinf: bandwidth_hz must be positive, got {bandwidth_hz!r}")
    s_act = _effort_scales(dec)
    eff = makeweight(1.0 / effort_limit_rel, 2 * np.pi * bw, 10.0) if effort_limit_rel > 1 else None
    if eff is None:
        raise ValueError(f"hinf: effort_limit_rel must exceed 1 (the weight must rise to 10 at high frequency), "
                         f"got {effort_limit_rel}")
    effort = {a: eff * (1.0 / s) for a, s in zip(dec.actuators, s_act)}
    gain = sensor_static_gains(dec, s_act)
    if not noise_per_static_gain:
        gain = {y: 1.0 for y in gain}
    noise = ({y: sensor_noise_rel * ws * gain[y] for y in dec.velocity}
             | {y: sensor_noise_rel * gain[y] for y in dec.position}
             | {y: sensor_noise_rel * ws * gain[y] for y in dec.acceleration})
    others = [i for i in model.inputs if i not in dec.actuators]
    force = None
    if force_disturbance_rel is not None:
        force = {a: force_disturbance_rel * s for a, s in zip(dec.actuators, s_act)}
        num = dec.model.numeric()
        for o in others:  # undeclared inputs enter as disturbances of the same size
            b = num.B[:, model.inputs.index(o)]
            x = np.abs(np.linalg.solve(dec.K, b)).max()
            force[o] = force_disturbance_rel / x if x > 0 else force_disturbance_rel
    comp = static_compliance_scales(model, dec.actuators)
    f_hz = _grid(dec, bw)
    rows = np.linalg.norm(dec.B, axis=1)
    payload = tuple(c for c, r in zip(model.coordinates, rows) if r > 1e-9 * rows.max())
    return HinfSpec(payload=payload, measurements=tuple(meas), controls=tuple(dec.actuators),
                    performance_weight=1.0 / transmissibility_bound, effort_weight=effort,
                    floor_weight=1.0 if model.floor_inputs else None, force_weight=force, noise_weight=noise,
                    gamma_relax=gamma_relax, gamma_tol=gamma_tol, pairs=tuple(_pairs(model)), compliance=comp,
                    effort_rolloff_hz=bw, f_hz=f_hz, integrated=dict(dec.acceleration), leak_rad_s=ws,
                    measurement_scale=gain,
                    options={"transmissibility_bound": transmissibility_bound, "bandwidth_hz": bw,
                             "sensor_noise_rel": sensor_noise_rel, "effort_limit_rel": effort_limit_rel,
                             "force_disturbance_rel": force_disturbance_rel,
                             "performance_coordinates": list(payload),
                             "performance_left_out": [c for c in model.coordinates if c not in payload]})


def hinf_check(rig, *, transmissibility_bound: float = 2.0, bandwidth_hz: float | None = None,
               sensor_noise_rel: float = 1e-3, effort_limit_rel: float = 5.0,
               force_disturbance_rel: float | None = 0.1, actuators: Sequence[str] | None = None,
               sensors: Sequence[str] | None = None, **_options) -> None:
    """The applicability check of ``hinf``: its specification, :func:`generic_hinf_spec`, which
    raises :class:`DesignNotApplicable` for what the synthesis cannot be set up on."""
    generic_hinf_spec(rig, transmissibility_bound=transmissibility_bound, bandwidth_hz=bandwidth_hz,
                      sensor_noise_rel=sensor_noise_rel, effort_limit_rel=effort_limit_rel,
                      force_disturbance_rel=force_disturbance_rel, actuators=actuators, sensors=sensors)


@register_generic("hinf", check=hinf_check)
def generic_hinf(rig, *, transmissibility_bound: float = 2.0, bandwidth_hz: float | None = None,
                 sensor_noise_rel: float = 1e-3, effort_limit_rel: float = 5.0,
                 force_disturbance_rel: float | None = 0.1, gamma_relax: float = 1.0, gamma_tol: float = 1e-3,
                 actuators: Sequence[str] | None = None, sensors: Sequence[str] | None = None) -> DesignResult:
    """H-infinity output feedback from a short specification.

    Generalized plant (all per unit normalised exogenous signal):

    * w: floor displacement on every floor input (1 m or 1 rad per unit), a force disturbance
      on every actuator of ``force_disturbance_rel * s_j`` (``s_j``: the actuator signal
      that statically moves the payload 1 m on the translation it moves most) and on
      every undeclared model input alike; sensor noise ``sensor_noise_rel * w_s * g`` on
      velocity (and integrated acceleration) sensors and ``sensor_noise_rel * g`` on position
      sensors (w_s = 2 pi f_1, the lowest suspension mode; ``g`` the sensor's static gain,
      :func:`sensor_static_gains`: the noise relative to the sensor's response to floor
      motion of 1 m at w_s, in the sensor's own units);
    * z: the absolute displacement of every coordinate an actuator acts on directly (nonzero
      row of B; the others, e.g. the yaw of a rig with vertical actuators only, would fix
      gamma at their passive peak) weighted ``1 / transmissibility_bound`` (|T| below the
      bound on those axes at gamma <= 1) and every actuator signal weighted
      ``makeweight(1 / effort_limit_rel, 2 pi bandwidth_hz, 10) / s_j``: at low frequency
      up to ``effort_limit_rel * s_j`` per unit floor motion, rolling off above
      ``bandwidth_hz`` (default 10 f_1);
    * y: the declared position and velocity measurements, and acceleration measurements
      through the leaky integrator ``1 / (s + w_s)`` (:func:`integrated_acceleration_plant`:
      about the sensor's velocity above f_1, and proper with floor displacement input; an
      inertial sensor does not see the floor at DC, a zero of the measurement channel at
      s = 0 that a lower corner brings closer to the imaginary axis of the filter Riccati);
      the controller keeps that filter on its acceleration inputs.  Every measurement is
      divided by its static gain ``g`` for the synthesis (conditioning), undone on the
      controller's input.

    Peak figures per coordinate over 0.1 f_1 .. max(bandwidth, 10 f_max): transmissibility
    from the floor input of the same axis, and compliance as the peak over actuators of
    ``|q_c / u_j|`` relative to its static passive value (1 at DC for the passive rig).

    Then :func:`hinf_design`: gamma bisection, the controller's norm recomputed twice
    (SLICOT AB13DD level-set iteration, frequency sweep), the physical loop checked by its poles.  A
    numerical failure of the synthesis raises
    :class:`~avis_design.synthesis.hinfinity.SynthesisError` (a design that failed, not a
    design that does not apply).
    """
    dec = declared(rig, actuators, sensors)
    spec = generic_hinf_spec(rig, transmissibility_bound=transmissibility_bound, bandwidth_hz=bandwidth_hz,
                             sensor_noise_rel=sensor_noise_rel, effort_limit_rel=effort_limit_rel,
                             force_disturbance_rel=force_disturbance_rel, gamma_relax=gamma_relax,
                             gamma_tol=gamma_tol, dec=dec)
    with _synthesis_context(rig):
        return hinf_design(rig, dec.model, spec)


class _synthesis_context:
    """Re-raise a plain :class:`~avis_design.synthesis.hinfinity.SynthesisError` with the rig
    named (subclasses, e.g. bad-input ones, pass unchanged)."""

    def __init__(self, rig):
        self.rig = rig

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        from avis_design.synthesis.hinfinity import SynthesisError

        if exc_type is SynthesisError:
            raise SynthesisError(f"rig '{self.rig.id}': H-infinity synthesis failed: {exc}") from exc
        return False


# ----------------------------------------------------------------------------- mu
def spread_ranges(rig, normal_sigmas: float = 3.0) -> dict:
    """``{parameter: (lo, hi)}`` (SI) from the rig file's spreads: a uniform spread's range,
    a normal one's mean +- ``normal_sigmas`` standard deviations."""
    from avis_design.sweep import parse_param

    out = {}
    for name, p in getattr(rig, "parameters", {}).items():
        if getattr(p, "spread", ""):
            d = parse_param(name, rig)
            out[name] = (d.a, d.b) if d.kind == "uniform" else (d.a - normal_sigmas * d.b, d.a + normal_sigmas * d.b)
    return out


def _mu_grid(loop, f_lo_hz: float, f_hi_hz: float, n_omega: int) -> np.ndarray:
    """mu grid (rad/s): a log grid, every nominal closed-loop pole's |Im p| (+-1 %), and the
    frequencies where the loop loses stability along the rays from the centre of the box."""
    from avis_design.robust.montecarlo import crossing_frequencies

    w = [2 * np.pi * np.logspace(np.log10(f_lo_hz), np.log10(f_hi_hz), n_omega)]
    p = loop.poles(np.zeros(len(loop.names)))
    im = np.abs(p.imag[p.imag > 0])
    im = im[(im >= 2 * np.pi * f_lo_hz) & (im <= 2 * np.pi * f_hi_hz)]
    w.append(np.concatenate([im * 0.99, im, im * 1.01]))
    rays = crossing_frequencies(loop)
    w.append(np.array([wc for _, wc in rays if wc > 0]))
    return np.unique(np.concatenate(w)), rays


def _mu_analysis(loop, omega: np.ndarray, bound: float) -> dict:
    """mu upper bounds (Osborne D-scaling; real blocks as complex: an upper bound of real mu)
    of robust stability and of robust performance ``|T| / bound`` on ``omega``."""
    from avis_design.robust.analysis import robust_performance, robust_stability

    rs = robust_stability(loop.stab, delta_inputs=loop.delta_inputs, delta_outputs=loop.delta_outputs,
                          blk=loop.blk, omega=omega, method="osborne", compute_lower=False)
    P = loop.perf
    io = list(P.output_labels).index(loop.perf_output)
    C, D = np.array(P.C, float), np.array(P.D, float)
    C[io] /= bound
    D[io] /= bound
    Ps = control.ss(P.A, P.B, C, D, inputs=list(P.input_labels), outputs=list(P.output_labels))
    w = omega[omega > 0]  # the velocity transmissibility is 0 at DC
    rp = robust_performance(Ps, delta_inputs=loop.delta_inputs, delta_outputs=loop.delta_outputs, blk=loop.blk,
                            perf_inputs=[loop.perf_input], perf_outputs=[loop.perf_output], omega=w,
                            method="osborne", compute_lower=False)
    return {"rs": rs, "rp": rp, "mu_rs": float(np.max(rs.mu.upper)), "mu_rp": float(rp.peak_upper)}


def _mu_ranges(rig, normal_sigmas: float) -> dict:
    """:func:`spread_ranges` of ``mu``; raises :class:`DesignNotApplicable` without a spread."""
    ranges = spread_ranges(rig, normal_sigmas)
    if not ranges:
        raise DesignNotApplicable(f"rig '{rig.id}' gives no parameter a spread: mu needs the uncertainty; add "
                                  "'spread = \"uniform:LO:HI\"' (with spread_source) to the rig file's uncertain "
                                  "parameters, or use 'hinf'")
    return ranges


def _mu_needs_floor(rig, dec: Declared) -> None:
    if not dec.model.floor_inputs:
        raise DesignNotApplicable(f"rig '{rig.id}' has no floor inputs: the mu design bounds the transmissibility")


def _mu_pair(rig, model, spec: HinfSpec, pair) -> tuple:
    """The transmissibility pair of ``mu``: ``pair`` as given, else the first pair ending on a
    coordinate the H-infinity design weights; raises :class:`DesignNotApplicable` if none does."""
    if pair is None:  # the first axis the H-infinity design weights
        pair = next((pq for pq in spec.pairs if pq[1] in spec.payload), None)
        if pair is None:
            usable = [(f, c) for f in model.floor_inputs for c in spec.payload]
            raise DesignNotApplicable(
                f"rig '{rig.id}': no transmissibility pair (floor input, coordinate) ends on a coordinate the "
                f"H-infinity design weights ({list(spec.payload)}; pairs found: {list(spec.pairs)}); give "
                f"pair=(floor input, coordinate), e.g. one of {usable}")
    return tuple(pair)


def mu_check(rig, *, transmissibility_bound: float = 2.0, bandwidth_hz: float | None = None,
             sensor_noise_rel: float = 1e-3, effort_limit_rel: float = 5.0, force_disturbance_rel: float | None = 0.1,
             normal_sigmas: float = 3.0, pair: tuple | None = None, actuators: Sequence[str] | None = None,
             sensors: Sequence[str] | None = None, **_options) -> None:
    """The applicability check of ``mu`` (what it refuses before any synthesis: no spread, no
    floor input, the ``hinf`` specification's refusals, no transmissibility pair); the
    refusals found only after the synthesis (spreads that are no exact LFT, a sampled box
    that contradicts the bounds) are not checked here.  Raises :class:`DesignNotApplicable`."""
    _mu_ranges(rig, normal_sigmas)
    dec = declared(rig, actuators, sensors)
    _mu_needs_floor(rig, dec)
    spec = generic_hinf_spec(rig, transmissibility_bound=transmissibility_bound, bandwidth_hz=bandwidth_hz,
                             sensor_noise_rel=sensor_noise_rel, effort_limit_rel=effort_limit_rel,
                             force_disturbance_rel=force_disturbance_rel, dec=dec)
    _mu_pair(rig, dec.model, spec, pair)


@register_generic("mu", check=mu_check)
def generic_mu(rig, *, gamma_relax: tuple = (1.0, 2.0), transmissibility_bound: float = 2.0,
               bandwidth_hz: float | None = None, sensor_noise_rel: float = 1e-3, effort_limit_rel: float = 5.0,
               force_disturbance_rel: float | None = 0.1, normal_sigmas: float = 3.0, pair: tuple | None = None,
               n_samples: int = 100, seed: int = 0, n_omega: int = 80,
               actuators: Sequence[str] | None = None, sensors: Sequence[str] | None = None) -> DesignResult:
    """Robust H-infinity by mu analysis over the rig file's parameter spreads.

    Uncertainty: every parameter with a ``spread`` (:func:`spread_ranges`), one real scalar
    block per parameter (repeated by the rank of its entry in M, D, K, B, K0, D0: the exact
    LFT of :func:`~avis_design.robust.montecarlo.parametric_loop`), ``delta`` normalised to
    the box ``[-1, 1]``.  Candidates: the ``hinf`` design's central controller at each
    ``gamma_relax`` factor.  For each, mu upper bounds on a grid (:func:`_mu_grid`):
    robust stability (certified radius ``1 / mu_rs`` in units of the box) and robust
    performance of ``|T| / transmissibility_bound`` for ``pair`` (floor input, coordinate;
    default the first axis the H-infinity performance weights): ``mu_rp < 1`` guarantees
    ``|T| < bound`` over the whole box.
    The candidate with the smallest ``mu_rp`` is kept: a mu-guided choice within the
    H-infinity family, not D-K iteration.

    Recomputation (exact, independent of mussv): ``n_samples`` uniform samples of the box
    and the first crossings along rays to the vertices / axes give lower bounds,
    ``mu_rs >= 1 / ||delta||`` of any destabilising delta and ``mu_rp >= min(|T(delta)| /
    bound, 1 / ||delta||)`` (main loop theorem); every sample inside the certified radius
    must be stable and every sample with ``||delta|| <= 1 / mu_rp`` must have
    ``|T| / bound < mu_rp``.  Any violation (a grid that missed a peak) refuses the design.
    """
    from avis_design.margins import rig_loop_margins
    from avis_design.robust import montecarlo as mc

    ranges = _mu_ranges(rig, normal_sigmas)
    relax = tuple(float(g) for g in (gamma_relax if isinstance(gamma_relax, (tuple, list)) else (gamma_relax,)))
    if not relax or any(not g >= 1 for g in relax):
        raise ValueError(f"mu: gamma_relax must be factors >= 1, got {gamma_relax!r}")
    if int(n_samples) < 1 or int(n_omega) < 10:
        raise ValueError(f"mu: n_samples must be >= 1 and n_omega >= 10, got {n_samples!r}, {n_omega!r}")
    dec = declared(rig, actuators, sensors)
    model = dec.model
    _mu_needs_floor(rig, dec)
    best, tried = None, []
    for g in relax:
        spec = generic_hinf_spec(rig, transmissibility_bound=transmissibility_bound, bandwidth_hz=bandwidth_hz,
                                 sensor_noise_rel=sensor_noise_rel, effort_limit_rel=effort_limit_rel,
                                 force_disturbance_rel=force_disturbance_rel, gamma_relax=g, dec=dec)
        spec = dataclasses.replace(spec, margins=False)
        pair = _mu_pair(rig, model, spec, pair)
        with _synthesis_context(rig):
            res = hinf_design(rig, model, spec, kind="mu")
        try:
            loop = mc.parametric_loop(model, res.controller, ranges, pair=pair)
        except ValueError as exc:
            raise DesignNotApplicable(f"rig '{rig.id}': the spreads {sorted(ranges)} do not enter as an exact "
                                      f"LFT ({exc}); give spreads to parameters that enter M, D, K, B affinely") from None
        f1 = float(dec.f_hz[dec.f_hz > 0].min())
        omega, rays = _mu_grid(loop, f1 / 20, 2 * float(spec.effort_rolloff_hz), int(n_omega))
        mu = _mu_analysis(loop, omega, transmissibility_bound)
        tried.append({"gamma_relax": g, "mu_rs_upper": mu["mu_rs"], "mu_rp_upper": mu["mu_rp"], "gamma": res.figures["gamma"]})
        if best is None or mu["mu_rp"] < best[0]["mu_rp"]:
            best = (mu, g, res, loop, omega, rays)
    mu, g, res, loop, omega, rays = best
    # exact recomputation by sampling the box
    rng = np.random.default_rng(seed)
    delta = rng.uniform(-1.0, 1.0, (int(n_samples), len(loop.names)))
    ev = mc.evaluate_samples(loop, delta, omega[omega > 0])
    r = ev["delta_norm"]
    t_ray = min((t for t, _ in rays), default=np.inf)
    unstable_r = float(np.min(r[~ev["stable"]])) if np.any(~ev["stable"]) else np.inf
    mu_rs_lower = 1.0 / min(t_ray, unstable_r)
    nominal = loop.gain(np.zeros(len(loop.names)), omega[omega > 0]).max() / transmissibility_bound
    gn = np.where(ev["stable"], ev["gain"].max(axis=1), np.inf) / transmissibility_bound
    with np.errstate(divide="ignore"):
        mu_rp_lower = float(max(nominal, np.max(np.minimum(gn, 1.0 / r))))
    inside = r < 1.0 / mu["mu_rs"]
    ball = r <= 1.0 / mu["mu_rp"]
    checks = {"stable inside the certified radius": bool(np.all(ev["stable"][inside])),
              "destabilising radius >= certified radius": bool(mu_rs_lower <= mu["mu_rs"] * (1 + 1e-9)),
              "sampled RP lower bound <= mu_rp upper": bool(mu_rp_lower <= mu["mu_rp"] * (1 + 1e-9)),
              "|T| / bound < mu_rp in the RP ball": bool(np.all(gn[ball] < mu["mu_rp"] * (1 + 1e-9)))}
    if not all(checks.values()):
        raise DesignNotApplicable(f"rig '{rig.id}': the sampled spread box contradicts the mu bounds "
                                  f"({[k for k, v in checks.items() if not v]}); refine the grid (n_omega)")
    lm = rig_loop_margins(model, res.controller)
    stable_all = bool(np.all(ev["stable"]))
    figures = dict(res.figures)
    figures.update({
        "loop_at_a_time_disk_margins": {a: d.alpha for a, d in zip(res.controller.output_names, lm.disk)} if lm else {},
        "multiloop_disk_margin": _multiloop_alpha(lm),
        "sigma_min_I_plus_L": lm.sigma.beta if lm else float("nan"),
        "uncertain_parameters": {k: [float(a), float(b)] for k, (a, b) in ranges.items()},
        "mu_pair": list(pair), "gamma_relax": g, "candidates": tried, "n_omega_mu": int(omega.size),
        "mu_rs_upper": mu["mu_rs"], "mu_rs_lower_sampled": float(mu_rs_lower),
        "certified_radius": 1.0 / mu["mu_rs"], "robustly_stable_on_box": bool(mu["mu_rs"] < 1),
        "mu_rp_upper": mu["mu_rp"], "mu_rp_lower_sampled": mu_rp_lower,
        "transmissibility_bound_holds_on_box": bool(mu["mu_rp"] < 1),
        "nominal_peak_transmissibility": float(nominal * transmissibility_bound),
        "sampled_worst_peak_transmissibility": float(np.max(gn) * transmissibility_bound),
        "n_samples": int(n_samples), "sampled_all_stable": stable_all, "mu_checks": checks})
    ctrl = Controller(res.controller.sys, "mu", rig.id, res.controller.inputs, res.controller.outputs, dict(figures))
    rs = mu["rs"]
    curves = {"mu": {"f_hz": rs.omega / (2 * np.pi), "upper": np.asarray(rs.mu.upper),
                     "lower": np.zeros_like(np.asarray(rs.mu.upper)),
                     "what": "robust stability over the spread box (upper bound; lower: not computed)"}}
    return DesignResult(rig.id, ctrl, res.open_loop, res.closed_loop, figures, curves)
