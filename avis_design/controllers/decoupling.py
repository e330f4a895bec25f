"""Decoupling control: static (seed 002 eq. 67) and modal (seed 001), PID per decoupled axis.

Plant ``M q'' + D q' + K q = B F`` (:class:`~avis_design.mechanics.model.MechanicalModel`
convention; q in m/rad, F in actuator units, B may hold motor constants).

Static decoupling (seed 002, eq. 67: ``M* = M, B* B = I, K* - (K_i + K_d N) = K'``)
    ``F = B* (M v + K* q [+ D* q'])`` with ``B*`` the right inverse ``pinv(B)`` (``B B* = I``
    on the n coordinates: the print's ``B* B = I`` with the factors in the order in which
    they act on the forces), ``K* = K - M diag(M^-1 K)`` the stiffness compensation
    (off-diagonal stiffness; equals ``K - diag(K)`` = the print's ``K* = K - K'`` for a
    diagonal M) and optionally ``D* = D - M diag(M^-1 D)`` (the seed keeps the damping and
    notes it spoils the decoupling; ``compensate_damping=True`` removes that too).
    Then ``q_i'' + (M^-1 D)_ii q_i' + (M^-1 K)_ii q_i = v_i`` (+ damping coupling):
    one SISO plant per coordinate, from an acceleration command v_i (m/s^2, rad/s^2).
Modal decoupling (seed 001, recommendation 6.2)
    mass-normalised modes ``Phi`` (``Phi^T M Phi = I``, ``Phi^T K Phi = Omega^2``),
    ``q = Phi eta``, ``eta = Phi^T M q``, ``F = B* M Phi v``:
    ``eta_i'' + (Phi^T D Phi)_ii eta_i' + w_i^2 eta_i = v_i`` (+ off-diagonal modal damping).

Per axis: parallel PID with derivative filter ``C = kp + ki/s + kd s/(1 + s/w_f)``
(:func:`tune_pid`: crossover ``fc`` and phase margin placed exactly on the axis plant),
single loop on the axis coordinate, velocity loop, or the double loop of seed 002:
inner acceleration (or velocity) loop, outer position loop,
``v = -C_in (C_out eta + s^k eta)`` (regulation to zero, r = 0).

:func:`decoupled_controller` folds sensor combination, decoupling and the per-axis
controllers into one :class:`~avis_design.controller.Controller` from physical sensors
(rig output names) to physical actuators.

numpy/scipy for the matrices and the eigenproblem, python-control for the LTI algebra.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import control
import numpy as np
import scipy.linalg

from avis_design.controller import Controller, Signal
from avis_design.mechanics.model import MechanicalModel

__all__ = ["Decoupling", "static_decoupling", "modal_decoupling", "PID", "tune_pid", "AxisLoop",
           "axis_controller", "decoupled_controller", "sensor_map"]


@dataclass(frozen=True)
class Decoupling:
    """A decoupling transformation.

    T_in : (n x n) axis coordinates from q: ``eta = T_in q`` (static: I; modal: Phi^T M).
    T_out : (m x n) actuator signals from axis commands: ``F = T_out v``.
    Kc, Dc : (m x n) compensation ``F += Kc q + Dc q'`` (static decoupling only).
    wn2, c : per-axis stiffness and damping of the decoupled plants
        ``1/(s^2 + c_i s + wn2_i)`` (1/s^2 units: v in m/s^2 per m of eta).
    residual_coupling : largest off-diagonal |entry| of the decoupled damping and
        stiffness matrices, relative to the largest diagonal entry.
    """

    kind: str
    axes: tuple[str, ...]
    T_in: np.ndarray
    T_out: np.ndarray
    Kc: np.ndarray
    Dc: np.ndarray
    wn2: np.ndarray
    c: np.ndarray
    residual_coupling: float

    def axis_plant(self, i: int) -> control.TransferFunction:
        """eta_i / v_i = 1 / (s^2 + c_i s + wn2_i) (m per m/s^2)."""
        return control.tf([1.0], [1.0, float(self.c[i]), float(self.wn2[i])])


def _offdiag_ratio(*mats) -> float:
    r = 0.0
    for Mx in mats:
        d = np.max(np.abs(np.diag(Mx))) or 1.0
        off = Mx - np.diag(np.diag(Mx))
        r = max(r, float(np.max(np.abs(off)) / d) if off.size else 0.0)
    return r


def _right_inverse(B: np.ndarray) -> np.ndarray:
    n, m = B.shape
    if np.linalg.matrix_rank(B) < n:
        raise ValueError(f"decoupling: B ({n}x{m}) has rank {np.linalg.matrix_rank(B)} < {n}: "
                         "the actuators cannot drive every coordinate independently; decouple only the modes they "
                         "can drive (modal_decoupling(..., modes=[...]); the generic 'pid' design picks them)")
    return np.linalg.pinv(B)


def static_decoupling(M, D, K, B, *, axes: Sequence[str] | None = None, compensate_damping: bool = False) -> Decoupling:
    """Seed 002 eq. (67): ``F = B* (M v + K* q + D* q')``; see the module docstring."""
    M, D, K, B = (np.asarray(x, dtype=float) for x in (M, D, K, B))
    n = M.shape[0]
    Bs = _right_inverse(B)
    MiK, MiD = np.linalg.solve(M, K), np.linalg.solve(M, D)
    Kstar = K - M @ np.diag(np.diag(MiK))
    Dstar = D - M @ np.diag(np.diag(MiD)) if compensate_damping else np.zeros_like(D)
    Kd = np.linalg.solve(M, K - Kstar)
    Dd = np.linalg.solve(M, D - Dstar)
    return Decoupling("static", tuple(axes or [f"q{i}" for i in range(n)]), np.eye(n), Bs @ M, Bs @ Kstar,
                      Bs @ Dstar, np.diag(Kd).copy(), np.diag(Dd).copy(), _offdiag_ratio(Dd, Kd))


def modal_decoupling(M, D, K, B, *, axes: Sequence[str] | None = None, modes: Sequence[int] | None = None,
                     extra_modes: Sequence[int] = ()) -> Decoupling:
    """Seed 001: modal coordinates of the mass-normalised modes, ``F = B* M Phi v``.

    ``modes``: indices (ascending frequency, from 0) of the modes to decouple when the
    actuators cannot drive all n (under-actuated rigs): ``eta_S = Phi_S^T M q`` and
    ``F = pinv(Phi_A^T B)[:, :r] v`` with ``A = modes + extra_modes``, i.e. the minimum-norm
    forces that drive the r modes of S independently and put no force on the modes of
    ``extra_modes`` (those the actuators can hold still as well).  ``Phi_A^T B`` must have
    full row rank.  Default: all modes, ``F = pinv(B) M Phi v`` (B of rank n).
    """
    M, D, K, B = (np.asarray(x, dtype=float) for x in (M, D, K, B))
    n = M.shape[0]
    w2, Phi = scipy.linalg.eigh(K, M)
    order = np.argsort(w2)
    w2, Phi = w2[order], Phi[:, order]
    Dm = Phi.T @ D @ Phi
    if modes is None:
        Bs = _right_inverse(B)
        Z = np.zeros((B.shape[1], n))
        return Decoupling("modal", tuple(axes or [f"mode{i + 1}" for i in range(n)]), Phi.T @ M, Bs @ M @ Phi, Z, Z,
                          w2.copy(), np.diag(Dm).copy(), _offdiag_ratio(Dm))
    S = [int(i) for i in modes]
    A = S + [int(i) for i in extra_modes if int(i) not in S]
    if not S or len(set(A)) != len(A) or min(A) < 0 or max(A) >= n:
        raise ValueError(f"modal_decoupling: modes {list(modes)} / extra_modes {list(extra_modes)} must be distinct "
                         f"indices in 0..{n - 1}")
    Bm = Phi[:, A].T @ B
    rank = np.linalg.matrix_rank(Bm)
    if rank < len(A):
        raise ValueError(f"modal_decoupling: the actuators drive only {rank} independent combinations of modes "
                         f"{[i + 1 for i in A]}: choose fewer modes")
    r = len(S)
    T_out = np.linalg.pinv(Bm)[:, :r]
    Z = np.zeros((B.shape[1], n))
    return Decoupling("modal", tuple(axes or [f"mode{i + 1}" for i in S]), Phi[:, S].T @ M, T_out, Z, Z,
                      w2[S].copy(), np.diag(Dm)[S].copy(), _offdiag_ratio(Dm[np.ix_(S, S)]))


@dataclass(frozen=True)
class PID:
    """Parallel PID ``C(s) = kp + ki/s + kd s/(1 + s/wf)`` (units: u per unit of e; s).

    ``figures``: achieved crossover (rad/s) and phase margin (deg) on the tuning plant.
    """

    kp: float
    ki: float
    kd: float
    wf: float
    figures: dict = field(default_factory=dict)

    def tf(self) -> control.TransferFunction:
        s = control.tf("s")
        C = control.tf([self.kp], [1.0])
        if self.ki:
            C = C + self.ki / s
        if self.kd:
            C = C + self.kd * s / (1 + s / self.wf)
        return C


def tune_pid(plant, fc_hz: float, pm_deg: float | None = 50.0, *, terms: str = "PID",
             integrator_ratio: float = 10.0, filter_ratio: float = 10.0) -> PID:
    """PID with crossover exactly at ``fc_hz`` and phase margin ``pm_deg`` on the SISO ``plant``.

    ``L = plant * C`` (negative feedback).  ``terms``:
    * "PID": ``ki = kp wc/integrator_ratio``, derivative filter at ``filter_ratio wc``;
      kp, kd solve ``C(j wc) = -e^{j pm} / plant(j wc)`` (a 2x2 linear system);
    * "PD" (ki = 0) and "PI" (kd = 0; kp, ki from the same condition);
    * "P", "I", "D": one gain, only ``|L(j wc)| = 1`` is imposed (``pm_deg`` ignored).
    Raises ValueError when the condition needs a negative gain (the required phase is
    out of reach of these terms at ``fc``: change fc, pm or terms).
    """
    wc = 2 * math.pi * fc_hz
    wf = filter_ratio * wc
    G = complex(np.squeeze(control.frequency_response(plant, [wc]).complex))
    if G == 0:
        raise ValueError(f"plant has no gain at {fc_hz} Hz")
    jw = 1j * wc
    basis = {"P": 1.0, "I": 1 / jw, "D": jw / (1 + jw / wf)}
    terms = terms.upper()
    if terms in ("P", "I", "D"):
        k = {"P": 0.0, "I": 0.0, "D": 0.0}
        k[terms] = 1.0 / abs(G * basis[terms])  # positive gain: plant with positive gain
        pid = PID(k["P"], k["I"], k["D"], wf)
    else:
        if pm_deg is None:
            raise ValueError(f"terms {terms} need a phase margin target")
        target = -np.exp(1j * math.radians(pm_deg)) / G
        if terms == "PID":
            c1, c2 = 1 + wc / integrator_ratio / jw, basis["D"]
        elif terms == "PD":
            c1, c2 = 1.0 + 0j, basis["D"]
        elif terms == "PI":
            c1, c2 = 1.0 + 0j, basis["I"]
        else:
            raise ValueError(f"terms must be P, I, D, PI, PD or PID, got {terms!r}")
        A = np.array([[np.real(c1), np.real(c2)], [np.imag(c1), np.imag(c2)]])
        a, b = np.linalg.solve(A, [target.real, target.imag])
        if a < 0 or b < 0:
            raise ValueError(f"tune_pid: {pm_deg} deg phase margin at {fc_hz} Hz needs negative {terms} gains "
                             f"({a:.3g}, {b:.3g}); choose another crossover, margin or terms")
        if terms == "PID":
            pid = PID(a, a * wc / integrator_ratio, b, wf)
        elif terms == "PD":
            pid = PID(a, 0.0, b, wf)
        else:
            pid = PID(a, b, 0.0, wf)
    L = complex(np.squeeze(control.frequency_response(plant * pid.tf(), [wc]).complex))
    figures = {"crossover_rad_s": wc, "loop_gain_at_fc": abs(L),
               "phase_margin_deg_at_fc": (math.degrees(np.angle(L)) + 180.0) % 360.0}
    return PID(pid.kp, pid.ki, pid.kd, pid.wf, figures)


@dataclass(frozen=True)
class AxisLoop:
    """Per-axis loop specification.

    inner : None (single position loop), "velocity" or "acceleration" (seed 002 double
        loop, inner loop on s^k eta, tuned first with ``inner_terms`` at ``inner_fc_hz``).
    outer_fc_hz / outer_pm_deg / outer_terms : position loop (None: no position loop, i.e.
        the inner loop alone, e.g. skyhook velocity feedback).
    inner_pm_deg : phase margin of the inner loop when ``inner_terms`` has two or more
        terms (one-term inner loops only get their crossover).
    inner_gain : fixed P gain of the inner loop instead of tuning (e.g. a skyhook gain
        ``2 (zeta - zeta_i) w_i`` for a target damping).
    """

    outer_fc_hz: float | None = None
    outer_pm_deg: float = 50.0
    outer_terms: str = "PID"
    inner: str | None = None
    inner_fc_hz: float | None = None
    inner_terms: str = "P"
    inner_pm_deg: float = 60.0
    inner_gain: float | None = None


def axis_controller(plant, loop: AxisLoop) -> tuple[control.TransferFunction | None, control.TransferFunction | None, dict]:
    """``(C_out, C_in, figures)`` for one decoupled axis plant ``eta/v``.

    Inner plant ``s^k plant`` (k = 1 velocity, 2 acceleration); outer plant
    ``C_in plant / (1 + C_in s^k plant)`` from the inner set-point to eta.
    """
    s = control.tf("s")
    figures = {}
    C_in = None
    outer_plant = plant
    if loop.inner is not None:
        k = {"velocity": 1, "acceleration": 2}.get(loop.inner)
        if k is None or (loop.inner_fc_hz is None and loop.inner_gain is None):
            raise ValueError(f"inner must be 'velocity' or 'acceleration' with inner_fc_hz or inner_gain, "
                             f"got {loop.inner!r}")
        inner_plant = plant * s**k
        if loop.inner_gain is not None:
            pid_in = PID(float(loop.inner_gain), 0.0, 0.0, 0.0, {"fixed_gain": True})
        else:
            pid_in = tune_pid(inner_plant, loop.inner_fc_hz,
                              None if len(loop.inner_terms) == 1 else loop.inner_pm_deg, terms=loop.inner_terms)
        C_in = pid_in.tf()
        figures["inner"] = {"kp": pid_in.kp, "ki": pid_in.ki, "kd": pid_in.kd, **pid_in.figures}
        outer_plant = control.feedback(C_in * plant, s**k)
    C_out = None
    if loop.outer_fc_hz is not None:
        pid = tune_pid(outer_plant, loop.outer_fc_hz, loop.outer_pm_deg, terms=loop.outer_terms)
        C_out = pid.tf()
        figures["outer"] = {"kp": pid.kp, "ki": pid.ki, "kd": pid.kd, **pid.figures}
    if C_out is None and C_in is None:
        raise ValueError("AxisLoop needs an outer and/or an inner loop")
    return C_out, C_in, figures


def sensor_map(model: MechanicalModel, names: Sequence[str], quantity: str, *, basis: np.ndarray | None = None,
               **overrides) -> np.ndarray:
    """Matrix E with ``quantity_estimate = E y`` for the sensors ``names`` (rig output names).

    ``quantity``: "position" (q), "velocity" (q') or "acceleration" (q''). Each sensor must
    measure only that quantity (a coordinate, ``<c>_dot``, ``<c>_ddot``, or a model sensor
    with only Cq / only Cv rows).  Without ``basis`` the stacked map C must have full column
    rank n and ``E = pinv(C)``.  With ``basis`` V (n x k, e.g. the mode shapes the sensors
    can tell apart) the estimate lies in its span: ``E = V pinv(C V)``, C V of full column rank k.
    """
    num = model.numeric(**overrides)
    n = model.n
    qn = list(model.coordinates)
    sens = {s.name: i for i, s in enumerate(model.sensors)}
    rows = []
    for name in names:
        r = np.zeros(n)
        if quantity == "position" and name in qn:
            r[qn.index(name)] = 1
        elif quantity == "velocity" and name.endswith("_dot") and name[:-4] in qn:
            r[qn.index(name[:-4])] = 1
        elif quantity == "acceleration" and name.endswith("_ddot") and name[:-5] in qn:
            r[qn.index(name[:-5])] = 1
        elif name in sens and quantity in ("position", "velocity"):
            cq, cv = num.sensors_q[sens[name]], num.sensors_v[sens[name]]
            r, other = (cq, cv) if quantity == "position" else (cv, cq)
            if np.any(other != 0) or not np.any(r != 0):
                raise ValueError(f"sensor '{name}' does not measure {quantity} alone")
        else:
            raise ValueError(f"'{name}' is not a {quantity} sensor; available outputs: {model.output_names()}")
        rows.append(r)
    C = np.array(rows)
    if basis is not None:
        V = np.asarray(basis, dtype=float).reshape(n, -1)
        CV = C @ V
        if np.linalg.matrix_rank(CV) < V.shape[1]:
            raise ValueError(f"{quantity} sensors {list(names)} cannot tell the {V.shape[1]} basis directions apart "
                             f"(rank {np.linalg.matrix_rank(CV)})")
        return V @ np.linalg.pinv(CV)
    if np.linalg.matrix_rank(C) < n:
        raise ValueError(f"{quantity} sensors {list(names)} do not observe all {n} coordinates (rank "
                         f"{np.linalg.matrix_rank(C)})")
    return np.linalg.pinv(C)


def decoupled_controller(model: MechanicalModel, decoupling: Decoupling, loops: AxisLoop | Sequence[AxisLoop], *,
                         position_sensors: Sequence[str] = (), velocity_sensors: Sequence[str] = (),
                         acceleration_sensors: Sequence[str] = (), actuators: Sequence[str] | None = None,
                         kind: str = "pid-decoupled", basis: np.ndarray | None = None, **overrides) -> Controller:
    """One Controller from physical sensors to actuators with the decoupling folded in.

    Per axis i: ``v_i = -C_in,i (C_out,i eta_i + s^k eta_i)`` (a loop without inner part:
    ``v_i = -C_out,i eta_i``; without outer part: ``v_i = -C_in,i s^k eta_i``), realised
    with one copy of ``C_in,i`` (no duplicated integrator states); ``eta = T_in q_hat`` from
    the sensor groups (:func:`sensor_map`, with ``basis`` when the sensors see only a
    subspace); ``F = T_out v + Kc q_hat + Dc q_hat'``.  One AxisLoop per decoupled axis
    (``decoupling.axes``; may be fewer than the n coordinates).  Inputs: the sensors in the
    order position, velocity, acceleration; outputs: ``actuators`` (default all model
    inputs; ``decoupling`` must have been built with the matching B columns).
    Figures: per-axis tuning and ``residual_coupling``.
    """
    n_axes = len(decoupling.axes)
    loops = list(loops) if isinstance(loops, (list, tuple)) else [loops] * n_axes
    if len(loops) != n_axes:
        raise ValueError(f"need {n_axes} AxisLoop specs (one per axis), got {len(loops)}")
    actuators = list(actuators or model.inputs)
    groups = [("position", list(position_sensors)), ("velocity", list(velocity_sensors)),
              ("acceleration", list(acceleration_sensors))]
    names = [nm for _, g in groups for nm in g]
    ny = len(names)
    # selector: quantity estimate (n) = E_k @ y
    E = {}
    off = 0
    for qty, g in groups:
        if g:
            Sel = np.zeros((len(g), ny))
            Sel[:, off:off + len(g)] = np.eye(len(g))
            E[qty] = sensor_map(model, g, qty, basis=basis, **overrides) @ Sel
        off += len(g)
    need = {0: "position", 1: "velocity", 2: "acceleration"}

    def row(i: int, qty: str) -> control.StateSpace:
        if qty not in E:
            raise ValueError(f"axis {decoupling.axes[i]} needs {qty} sensors")
        return control.ss([], [], [], (decoupling.T_in[i] @ E[qty]).reshape(1, -1))

    figures = {"decoupling": decoupling.kind, "residual_coupling": decoupling.residual_coupling, "axes": {}}
    V = None
    for i, loop in enumerate(loops):
        C_out, C_in, fig = axis_controller(decoupling.axis_plant(i), loop)
        figures["axes"][decoupling.axes[i]] = fig
        k = {"velocity": 1, "acceleration": 2}.get(loop.inner, 0)
        if C_in is None:
            sys_i = control.ss(-1.0 * C_out) * row(i, need[0])
        elif C_out is None:
            sys_i = control.ss(-1.0 * C_in) * row(i, need[k])
        else:
            inner_set = control.parallel(control.ss(C_out) * row(i, need[0]), row(i, need[k]))
            sys_i = control.ss(-1.0 * C_in) * inner_set
        ei = np.zeros((n_axes, 1))
        ei[i] = 1
        part = control.ss([], [], [], ei) * sys_i
        V = part if V is None else control.parallel(V, part)
    F = control.ss([], [], [], decoupling.T_out) * V
    comp = np.zeros((decoupling.T_out.shape[0], ny))
    for mat, qty in ((decoupling.Kc, "position"), (decoupling.Dc, "velocity")):
        if np.any(mat) and qty not in E:
            raise ValueError(f"the {decoupling.kind} decoupling compensates {qty} terms: give {qty} sensors")
    if np.any(decoupling.Kc):
        comp += decoupling.Kc @ E["position"]
    if np.any(decoupling.Dc):
        comp += decoupling.Dc @ E["velocity"]
    if np.any(comp):
        F = control.parallel(F, control.ss([], [], [], comp))
    units = [model.output_unit(nm) for nm in names]
    sys = control.ss(F.A, F.B, F.C, F.D, inputs=names, outputs=actuators, name=kind)
    return Controller(sys, kind, model.rig, tuple(Signal(nm, u) for nm, u in zip(names, units)),
                      tuple(Signal(a, model.input_units[model.inputs.index(a)]) for a in actuators), figures)
