"""Fixed-structure H-infinity tuning: the free gains of a given controller structure that
minimise the peak largest singular value of a weighted closed loop (hinfstruct/systune style).

Problem
-------
Generalized plant ``P: [w; u] -> [z; y]`` (last ``ncon`` inputs ``u``, last ``nmeas``
outputs ``y``), controller ``u = K(theta, s) y`` (positive LFT, as
:func:`~avis_design.synthesis.hinfinity.lft_lower`), closed loop ``T = F_l(P, K)``::

    minimise   ||T(theta)||_inf = max_w sigma_max(T(theta, jw))   over the free parameters theta

Structure (:class:`Structure`): a sum of rank-one terms ``K(s) = sum_k u_k c_k(s) r_k^T``
with numeric columns ``u_k`` (``ncon``) and rows ``r_k`` (``nmeas``) and SISO factors
``c_k(s)``, each a product of parametrised blocks (:class:`Block`): gain, parallel PID
``kp + ki/s + kd s/(1 + s/wf)``, first-order low-pass ``wf/(s + wf)``, lead-lag
``(1 + s/wz)/(1 + s/wp)``, notch ``(s^2 + 2 zz wn s + wn^2)/(s^2 + 2 zp wn s + wn^2)``.
Parameters are named (:class:`Param`), so terms may share them (a cascade
``v = -kv (C_out eta + eta')`` is two terms with the common ``kv``); a block argument given as
a number is fixed.  Decoupling PID per mode, double loop / cascade and lead-lag + notch are
all of this form (:func:`decoupled_structure`, :func:`siso_structure`).  Units: frequencies in
rad/s, gains in the units of ``u`` per unit of ``y``.

Method (epigraph NLP with cutting planes in frequency and direction)
--------------------------------------------------------------------
With ``C = diag(c_k(jw))``, ``U = [u_k]``, ``R = [r_k^T]`` (push-through identity)::

    T(jw) v = P11 v + P12 U C (I - G C)^-1 R P21 v,     G = R P22 U     (nt x nt, nt terms)

evaluated in real arithmetic (real and imaginary parts; the complex ``nt x nt`` solve by
Gaussian elimination with the pivot order of the current point, no square roots).
``sigma_max(T)^2 = max_{|v|=1} |T v|^2``, so the NLP::

    min_{theta, s}  s    s.t.  |T(theta, jw_k) v|^2 <= s   for every cut (w_k, v)

is a relaxation (outer approximation) of the grid problem; its cuts are the top right
singular vectors of ``T(jw_k)`` at the start and, after every solve, at the frequencies
near the peak and at the exact peak frequency (Hamiltonian norm), which is added to the
grid.  Each solve is confined to a trust region around the current point (widened after a
solve that lowers the exact norm, narrowed after one that does not).  The loop ends when
the best exact norm is within ``rtol`` of the NLP's ``sqrt(s)`` and the solution is inside
the trust region (the relaxation's local optimum: the point is then ``rtol``-optimal
locally).  Free parameters declared positive are optimised as ``log theta``.
Closed-loop stability is not in the NLP: after each solve the spectral abscissa of
``F_l(P, K)`` is checked; an unstable result adds the frequencies of its unstable poles
(``|Im p|``, +-5 %) to the grid (the peak there is what the optimiser must not cross),
halves the trust region and repeats the solve from the last stable point.  Several starts
(the given start and log-normal perturbations of it); the best stable result by exact
norm is kept.

Who does what
-------------
* casadi: symbolic expressions (one SX function per grid frequency, mapped over the grid
  in an MX graph), exact first derivatives (constraint Jacobian, objective gradient) by
  algorithmic differentiation, the NLP interface (``nlpsol``); IPOPT (interior point,
  through casadi) solves each NLP, by default with a limited-memory Hessian
  (``ipopt_options={"hessian_approximation": "exact"}`` for casadi's exact one).
* Ours: the structure (blocks, named parameters, realisation), the closed-loop frequency
  response in real arithmetic (the complex ``nt x nt`` solve by Gaussian elimination in the
  pivot order of the current point), the epigraph/cutting-plane formulation, the refinement and
  stability loop, the starts, and the verification.
* Verification (independent of the NLP): the exact norm of the tuned loop by
  :func:`~avis_design.synthesis.norms.hinf_norm` (Hamiltonian level-set iteration) on the
  state-space ``lft_lower(P, K)`` of the realised controller, cross-checked by a numpy
  frequency sweep of ``P11 + P12 K (I - P22 K)^-1 P21`` (the standard LFT formula, not the
  push-through one).  :func:`full_order_gap` gives the full-order optimum by
  :func:`~avis_design.synthesis.hinfinity.hinfsyn` on the same plant (its gamma recomputed
  by SLICOT ``ab13dd`` and by a sweep) and the ratio tuned / full order (>= 1 up to the
  bisection tolerance: a fixed structure cannot beat the full-order optimum).
* numpy: frequency responses of P by batched linear solves, SVDs; python-control:
  the controller's StateSpace.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import control
import numpy as np

from avis_design import validate as _v
from avis_design.validate import InputError

__all__ = ["StructureError", "TuningFailure", "Param", "Block", "gain", "pid", "lowpass", "leadlag", "notch",
           "Term", "Structure", "decoupled_structure", "siso_structure", "StructuredResult", "tune_structured",
           "realize", "structure_response", "closed_loop_sigma", "full_order_gap", "RANGE"]


class StructureError(InputError):
    """A structure, grid or option the tuning cannot use (names the argument)."""


class TuningFailure(RuntimeError):
    """The tuning found no stable result (a numerical failure, not bad input)."""


# ----------------------------------------------------------------------------- complex arithmetic by parts
class _Cx:
    """``re + j im`` with ``re``, ``im`` floats, numpy arrays or casadi SX (same code for all)."""

    __slots__ = ("re", "im")

    def __init__(self, re, im=0.0):
        self.re, self.im = re, im

    @staticmethod
    def of(x) -> "_Cx":
        return x if isinstance(x, _Cx) else _Cx(x, 0.0)

    def __add__(self, o):
        o = _Cx.of(o)
        return _Cx(self.re + o.re, self.im + o.im)

    __radd__ = __add__

    def __sub__(self, o):
        o = _Cx.of(o)
        return _Cx(self.re - o.re, self.im - o.im)

    def __rsub__(self, o):
        return _Cx.of(o) - self

    def __mul__(self, o):
        o = _Cx.of(o)
        return _Cx(self.re * o.re - self.im * o.im, self.re * o.im + self.im * o.re)

    __rmul__ = __mul__

    def __truediv__(self, o):
        o = _Cx.of(o)
        d = o.re * o.re + o.im * o.im
        return _Cx((self.re * o.re + self.im * o.im) / d, (self.im * o.re - self.re * o.im) / d)

    def __rtruediv__(self, o):
        return _Cx.of(o) / self


# ----------------------------------------------------------------------------- structure
@dataclass(frozen=True)
class Param:
    """A named parameter: ``start`` value, bounds, and whether it is free.

    ``positive``: the parameter must stay > 0 and is optimised as ``log(theta)`` (frequencies,
    and gains whose sign is fixed by the structure); else it is optimised as
    ``theta / scale`` with ``scale = |start|`` (1 if the start is 0).  ``lower``/``upper``
    bound ``theta`` itself (None: unbounded; for a positive parameter ``start / 1e3`` and
    ``start * 1e3``, :data:`RANGE`).
    """

    name: str
    start: float
    lower: float | None = None
    upper: float | None = None
    positive: bool = True
    free: bool = True


@dataclass(frozen=True)
class Block:
    """A parametrised SISO factor: ``kind`` in gain, pid, lowpass, leadlag, notch; ``args``:
    parameter names (str) or fixed numbers, in the order of the constructor functions."""

    kind: str
    args: tuple


def gain(k) -> Block:
    """``k``."""
    return Block("gain", (k,))


def pid(kp=None, ki=None, kd=None, wf=None) -> Block:
    """Parallel PID ``kp + ki/s + kd s/(1 + s/wf)`` (a term given as None is absent; ``wf``
    (rad/s) is needed with ``kd``)."""
    if kd is not None and wf is None:
        raise StructureError("pid: a derivative term kd needs its filter frequency wf", "wf")
    if kp is None and ki is None and kd is None:
        raise StructureError("pid: give at least one of kp, ki, kd", "kp")
    return Block("pid", (kp, ki, kd, wf))


def lowpass(wf) -> Block:
    """First-order low-pass ``wf / (s + wf)`` (unit DC gain, ``wf`` in rad/s)."""
    return Block("lowpass", (wf,))


def leadlag(wz, wp) -> Block:
    """Lead-lag ``(1 + s/wz) / (1 + s/wp)`` (rad/s; lead when ``wz < wp``)."""
    return Block("leadlag", (wz, wp))


def notch(wn, zz, zp) -> Block:
    """Notch ``(s^2 + 2 zz wn s + wn^2) / (s^2 + 2 zp wn s + wn^2)`` (``wn`` rad/s; depth
    ``zz/zp`` at ``wn``)."""
    return Block("notch", (wn, zz, zp))


@dataclass(frozen=True)
class Term:
    """``column (ncon) * prod(blocks)(s) * row (nmeas)^T``."""

    column: np.ndarray
    row: np.ndarray
    blocks: tuple[Block, ...]


@dataclass(frozen=True)
class Structure:
    """``K(s) = sum_k column_k c_k(s) row_k^T`` with named parameters (see the module docstring).

    ``inputs`` / ``outputs``: the controller's signal names (measurements, controls).
    ``labels``: optional description of each term (for reports).
    """

    terms: tuple[Term, ...]
    params: tuple[Param, ...]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    labels: tuple[str, ...] = ()

    @property
    def free(self) -> list[Param]:
        return [p for p in self.params if p.free]

    @property
    def start(self) -> dict:
        return {p.name: float(p.start) for p in self.params}

    def with_values(self, values: dict) -> "Structure":
        """The same structure with the given parameter values as starts."""
        ps = tuple(Param(p.name, float(values.get(p.name, p.start)), p.lower, p.upper, p.positive, p.free)
                   for p in self.params)
        return Structure(self.terms, ps, self.inputs, self.outputs, self.labels)


_BLOCK_ARITY = {"gain": 1, "pid": 4, "lowpass": 1, "leadlag": 2, "notch": 3}


def _check_structure(st: Structure, nmeas: int | None = None, ncon: int | None = None) -> Structure:
    if not isinstance(st, Structure):
        raise StructureError(f"structure: must be a Structure, got {type(st).__name__}", "structure")
    if not st.terms:
        raise StructureError("structure: has no term", "structure")
    names = [p.name for p in st.params]
    if len(set(names)) != len(names):
        raise StructureError(f"structure: parameter names repeat: {names}", "structure")
    for p in st.params:
        if not (isinstance(p.start, (int, float, np.floating)) and math.isfinite(p.start)):
            raise StructureError(f"structure: parameter '{p.name}' start must be finite, got {p.start!r}", p.name)
        if p.positive and not p.start > 0:
            raise StructureError(f"structure: positive parameter '{p.name}' must start > 0, got {p.start!r}", p.name)
        lo = p.lower if p.lower is not None else -math.inf
        hi = p.upper if p.upper is not None else math.inf
        if not lo <= p.start <= hi:
            raise StructureError(f"structure: parameter '{p.name}' start {p.start!r} outside [{lo}, {hi}]", p.name)
    if not st.free:
        raise StructureError("structure: has no free parameter (nothing to tune)", "structure")
    ni, no = len(st.inputs), len(st.outputs)
    if nmeas is not None and (ni != nmeas or no != ncon):
        raise StructureError(f"structure: maps {ni} inputs to {no} outputs, the plant has nmeas={nmeas}, "
                             f"ncon={ncon}", "structure")
    used = set()
    for k, t in enumerate(st.terms):
        col, row = np.asarray(t.column, float).ravel(), np.asarray(t.row, float).ravel()
        if col.size != no or row.size != ni or not (np.all(np.isfinite(col)) and np.all(np.isfinite(row))):
            raise StructureError(f"structure: term {k} needs a finite column of {no} and row of {ni} entries, got "
                                 f"{col.size} and {row.size}", "structure")
        for b in t.blocks:
            if b.kind not in _BLOCK_ARITY or len(b.args) != _BLOCK_ARITY[b.kind]:
                raise StructureError(f"structure: term {k} has an unknown block {b.kind!r}/{len(b.args)} args",
                                     "structure")
            for a in b.args:
                if isinstance(a, str):
                    if a not in names:
                        raise StructureError(f"structure: term {k} uses the undeclared parameter '{a}'", a)
                    used.add(a)
                elif a is not None and not (isinstance(a, (int, float, np.floating)) and math.isfinite(a)):
                    raise StructureError(f"structure: term {k} block {b.kind} has a bad fixed value {a!r}",
                                         "structure")
    unused = [p.name for p in st.free if p.name not in used]
    if unused:
        raise StructureError(f"structure: free parameters {unused} appear in no block", unused[0])
    return st


def _arg(a, values):
    if a is None:
        return None
    return values[a] if isinstance(a, str) else float(a)


def _block_response(b: Block, values: dict, s: _Cx) -> _Cx:
    x = [_arg(a, values) for a in b.args]
    if b.kind == "gain":
        return _Cx.of(x[0])
    if b.kind == "pid":
        kp, ki, kd, wf = x
        out = _Cx(0.0, 0.0)
        if kp is not None:
            out = out + kp
        if ki is not None:
            out = out + ki / s
        if kd is not None:
            out = out + kd * s / (1.0 + s / wf)
        return out
    if b.kind == "lowpass":
        return x[0] / (s + x[0])
    if b.kind == "leadlag":
        return (1.0 + s / x[0]) / (1.0 + s / x[1])
    wn, zz, zp = x  # notch
    return (s * s + 2.0 * zz * wn * s + wn * wn) / (s * s + 2.0 * zp * wn * s + wn * wn)


def _term_response(t: Term, values: dict, s: _Cx) -> _Cx:
    c = _Cx(1.0, 0.0)
    for b in t.blocks:
        c = c * _block_response(b, values, s)
    return c


def _block_ss(b: Block, values: dict) -> control.StateSpace:
    x = [_arg(a, values) for a in b.args]
    if b.kind == "gain":
        return control.ss([], [], [], [[x[0]]])
    if b.kind == "pid":  # kp + ki/s + kd wf - kd wf^2 / (s + wf)
        kp, ki, kd, wf = x
        A, Bm, C, D = [], [], [], (kp or 0.0) + ((kd * wf) if kd is not None else 0.0)
        if ki is not None:
            A.append(0.0), Bm.append(1.0), C.append(ki)
        if kd is not None:
            A.append(-wf), Bm.append(1.0), C.append(-kd * wf * wf)
        if not A:
            return control.ss([], [], [], [[D]])
        return control.ss(np.diag(A), np.array(Bm)[:, None], np.array(C)[None, :], [[D]])
    if b.kind == "lowpass":
        return control.ss([[-x[0]]], [[1.0]], [[x[0]]], [[0.0]])
    if b.kind == "leadlag":
        wz, wp = x
        return control.ss([[-wp]], [[1.0]], [[(wp / wz) * (wz - wp)]], [[wp / wz]])
    wn, zz, zp = x
    return control.ss([[0.0, 1.0], [-wn * wn, -2.0 * zp * wn]], [[0.0], [1.0]], [[0.0, 2.0 * (zz - zp) * wn]],
                      [[1.0]])


def realize(st: Structure, values: dict | None = None) -> control.StateSpace:
    """The controller ``K`` of ``st`` at ``values`` (default: the starts) as a StateSpace
    (block-diagonal over the terms: ``A = diag(A_k)``, ``B = [B_k r_k^T]``, ``C = [u_k C_k]``,
    ``D = sum u_k D_k r_k^T``), inputs/outputs named as the structure's."""
    values = {**st.start, **(values or {})}
    ni, no = len(st.inputs), len(st.outputs)
    As, Bs, Cs = [], [], []
    D = np.zeros((no, ni))
    for t in st.terms:
        sysk = control.ss([], [], [], [[1.0]])
        for b in t.blocks:
            sysk = control.series(sysk, _block_ss(b, values))
        col, row = np.asarray(t.column, float).reshape(-1, 1), np.asarray(t.row, float).reshape(1, -1)
        Ak, Bk, Ck, Dk = (np.asarray(m, float) for m in (sysk.A, sysk.B, sysk.C, sysk.D))
        if Ak.size:
            As.append(Ak), Bs.append(Bk @ row), Cs.append(col @ Ck)
        D += col @ (Dk @ row)
    if As:
        import scipy.linalg

        A = scipy.linalg.block_diag(*As)
        B = np.vstack(Bs)
        C = np.hstack(Cs)
    else:
        A, B, C = np.zeros((0, 0)), np.zeros((0, ni)), np.zeros((no, 0))
    return control.ss(A, B, C, D, inputs=list(st.inputs), outputs=list(st.outputs), name="structured")


def _term_c(t: Term, values: dict, omega) -> np.ndarray:
    w = np.asarray(omega, float)
    c = _term_response(t, values, _Cx(np.zeros_like(w), w))
    return np.broadcast_to(np.asarray(c.re, float) + 1j * np.asarray(c.im, float), w.shape)


def structure_response(st: Structure, values: dict | None, omega) -> np.ndarray:
    """``K(j omega)`` (len(omega), ncon, nmeas) complex, from the blocks' formulas (no state space)."""
    values = {**st.start, **(values or {})}
    w = np.asarray(omega, float)
    out = np.zeros((w.size, len(st.outputs), len(st.inputs)), complex)
    for t in st.terms:
        ck = _term_c(t, values, w)
        out += ck[:, None, None] * np.outer(np.asarray(t.column, float), np.asarray(t.row, float))[None]
    return out


# ----------------------------------------------------------------------------- ready-made structures
def decoupled_structure(column: np.ndarray, rows: dict, axes: Sequence[dict], *, inputs: Sequence[str],
                        outputs: Sequence[str]) -> Structure:
    """Decoupling controller ``u = T_out v``, one loop per axis (sign: ``v_i = -(...)``).

    ``column``: ``T_out`` (ncon x n_axes); ``rows``: ``{"position": Rp, "velocity": Rv}``
    (n_axes x nmeas: the axis position ``eta_i = Rp[i] y`` and velocity ``eta_i' = Rv[i] y``).
    ``axes[i]``: the loop and its starting values, one of

    * ``{"loop": "velocity", "kv": ..., "wf": ...}``: ``v_i = -kv wf/(s + wf) eta_i'``
      (velocity feedback with a roll-off; ``wf`` None: none);
    * ``{"loop": "position", "kp", "ki", "kd", "wf"}``: ``v_i = -PID(s) eta_i``;
    * ``{"loop": "double", "kv", "kp", "ki", "kd", "wf"}``: the cascade
      ``v_i = -kv (PID(s) eta_i + eta_i')`` (inner velocity gain ``kv`` shared by both terms).

    Parameters are named ``<name>_<axis number from 1>`` (``kv_1``, ``wf_3``...); every
    value given is a free positive parameter (its start), except the names listed in
    ``axes[i]["fixed"]``; a value None (or a missing key) leaves that term out.
    """
    T = np.asarray(column, float)
    terms, params, labels = [], [], []
    for i, ax in enumerate(axes):
        loop = ax.get("loop")
        fixed = set(ax.get("fixed", ()))
        nm = {k: f"{k}_{i + 1}" for k in ("kv", "kp", "ki", "kd", "wf")}

        def par(k):
            v = ax.get(k)
            if v is None:
                return None
            params.append(Param(nm[k], float(v), positive=True, free=k not in fixed))
            return nm[k]

        col = -T[:, i]
        if loop == "velocity":
            kv, wf = par("kv"), par("wf")
            if kv is None:
                raise StructureError(f"axes[{i}]: a velocity loop needs kv", "axes")
            blocks = (gain(kv),) + ((lowpass(wf),) if wf else ())
            terms.append(Term(col, np.asarray(rows["velocity"], float)[i], blocks))
            labels.append(f"axis {i + 1}: velocity")
        elif loop in ("position", "double"):
            kv = par("kv") if loop == "double" else None
            if loop == "double" and kv is None:
                raise StructureError(f"axes[{i}]: a double loop needs kv", "axes")
            kp, ki, kd, wf = par("kp"), par("ki"), par("kd"), par("wf")
            pid_block = pid(kp, ki, kd, wf)
            pre = (gain(kv),) if kv else ()
            terms.append(Term(col, np.asarray(rows["position"], float)[i], pre + (pid_block,)))
            labels.append(f"axis {i + 1}: position PID")
            if loop == "double":
                terms.append(Term(col, np.asarray(rows["velocity"], float)[i], (gain(kv),)))
                labels.append(f"axis {i + 1}: inner velocity")
        else:
            raise StructureError(f"axes[{i}]: loop must be 'velocity', 'position' or 'double', got {loop!r}", "axes")
    return Structure(tuple(terms), tuple(params), tuple(inputs), tuple(outputs), tuple(labels))


def siso_structure(blocks: Sequence[Block], params: Sequence[Param], *, sign: float = 1.0, input: str = "y",
                   output: str = "u") -> Structure:
    """A SISO controller ``u = sign * prod(blocks)(s) y`` (e.g. gain + lead-lag + notch)."""
    return Structure((Term(np.array([float(sign)]), np.array([1.0]), tuple(blocks)),), tuple(params), (input,),
                     (output,), ("siso",))


# ----------------------------------------------------------------------------- frequency responses
def _freqresp(sys, w: np.ndarray) -> np.ndarray:
    """(nw, ny, nu) frequency response by batched solves."""
    A, B, C, D = (np.asarray(m, float) for m in (sys.A, sys.B, sys.C, sys.D))
    if A.size == 0:
        return np.broadcast_to(D, (len(w),) + D.shape).astype(complex)
    n = A.shape[0]
    S = 1j * np.asarray(w, float)[:, None, None] * np.eye(n) - A
    return C @ np.linalg.solve(S, np.broadcast_to(B, (len(w),) + B.shape)) + D


def closed_loop_sigma(P, nmeas: int, ncon: int, st: Structure, values: dict | None, omega,
                      vectors: bool = False):
    """``sigma_max(F_l(P, K)(j omega))`` by the standard LFT formula ``P11 + P12 K (I - P22 K)^-1 P21``
    from the frequency responses of P and of the structure's blocks (rad/s).  With
    ``vectors``: also the top right singular vectors (len(omega), nw)."""
    w = np.atleast_1d(np.asarray(omega, float))
    Pw = _freqresp(P, w)
    Kw = structure_response(st, values, w)
    nz, nw = P.noutputs - nmeas, P.ninputs - ncon
    P11, P12, P21, P22 = Pw[:, :nz, :nw], Pw[:, :nz, nw:], Pw[:, nz:, :nw], Pw[:, nz:, nw:]
    X = np.linalg.solve(np.eye(nmeas)[None] - P22 @ Kw, P21)
    T = P11 + P12 @ Kw @ X
    if not vectors:
        return np.linalg.svd(T, compute_uv=False)[:, 0]
    _, sv, Vh = np.linalg.svd(T)
    return sv[:, 0], Vh[:, 0, :].conj()


# ----------------------------------------------------------------------------- the NLP
def _to_x(p: Param, v: float) -> float:
    return math.log(v) if p.positive else v / (abs(p.start) or 1.0)


def _from_x(p: Param, x):
    import casadi as ca

    if p.positive:
        return ca.exp(x) if isinstance(x, (ca.SX, ca.MX)) else math.exp(x)
    return x * (abs(p.start) or 1.0)


#: Default range of a positive parameter without bounds: start / RANGE .. start * RANGE.
RANGE = 1e3


def _x_bounds(p: Param) -> tuple[float, float]:
    if p.positive:
        lo = p.lower if p.lower is not None and p.lower > 0 else p.start / RANGE
        hi = p.upper if p.upper is not None else p.start * RANGE
        return math.log(lo), math.log(hi)
    lo = p.lower if p.lower is not None else -math.inf
    hi = p.upper if p.upper is not None else math.inf
    sc = abs(p.start) or 1.0
    return lo / sc, hi / sc


@dataclass
class _Plant:
    """P's partition and the frequency-independent pieces of the push-through formula."""

    P: control.StateSpace
    nmeas: int
    ncon: int
    U: np.ndarray  # ncon x nt
    R: np.ndarray  # nt x nmeas


def _pivots(M: np.ndarray) -> list[int]:
    """Row order of Gaussian elimination with partial pivoting on the numeric ``M``."""
    M = np.array(M, complex)
    n = M.shape[0]
    order = list(range(n))
    for k in range(n):
        j = k + int(np.argmax(np.abs(M[k:, k])))
        if j != k:
            M[[k, j]] = M[[j, k]]
            order[k], order[j] = order[j], order[k]
        if M[k, k] != 0:
            M[k + 1:] -= np.outer(M[k + 1:, k] / M[k, k], M[k])
    return order


def _cx_solve(M: list, H: list, order: list[int]) -> list:
    """Solve ``M Z = H`` (lists of rows of :class:`_Cx`) by Gaussian elimination in the fixed
    row ``order`` (the numeric pivots of the current point; no square roots, no branching)."""
    M = [list(M[i]) for i in order]
    H = [list(H[i]) for i in order]
    n, m = len(M), len(H[0])
    for k in range(n):
        piv = M[k][k]
        for i in range(k + 1, n):
            f = M[i][k] / piv
            for j in range(k + 1, n):
                M[i][j] = M[i][j] - f * M[k][j]
            for j in range(m):
                H[i][j] = H[i][j] - f * H[k][j]
    Z = [[None] * m for _ in range(n)]
    for i in range(n - 1, -1, -1):
        for j in range(m):
            acc = H[i][j]
            for l in range(i + 1, n):
                acc = acc - M[i][l] * Z[l][j]
            Z[i][j] = acc / M[i][i]
    return Z


def _frequency_function(st: Structure, nt: int, nz: int, nc: int):
    """casadi SX Function of one grid frequency: ``(x, w, Pi, G, H, A0, PU) -> |T v_j|^2``
    (j = 1..nc).  Data (numeric at call time, real and imaginary parts stacked as
    ``[re, im]`` columns): ``Pi`` the pivot permutation (nt x nt), ``G = R P22 U``
    (nt x nt), ``H = R P21 V`` (nt x nc), ``A0 = P11 V`` (nz x nc), ``PU = P12 U`` (nz x nt)."""
    import casadi as ca

    free = st.free
    x = ca.SX.sym("x", len(free))
    w = ca.SX.sym("w")
    Pi = ca.SX.sym("Pi", nt, nt)
    G = ca.SX.sym("G", nt, 2 * nt)
    H = ca.SX.sym("H", nt, 2 * nc)
    A0 = ca.SX.sym("A0", nz, 2 * nc)
    PU = ca.SX.sym("PU", nz, 2 * nt)
    values = dict(st.start)
    for k, p in enumerate(free):
        values[p.name] = _from_x(p, x[k])
    sc = _Cx(0.0, w)
    cs = [_term_response(t, values, sc) for t in st.terms]
    # Pi M = Pi - (Pi G) C and Pi H, row by row
    PG = [[_Cx(ca.mtimes(Pi[a, :], G[:, b]), ca.mtimes(Pi[a, :], G[:, nt + b])) for b in range(nt)]
          for a in range(nt)]
    M = [[_Cx(Pi[a, b], 0.0) - PG[a][b] * cs[b] for b in range(nt)] for a in range(nt)]
    Hp = [[_Cx(ca.mtimes(Pi[a, :], H[:, j]), ca.mtimes(Pi[a, :], H[:, nc + j])) for j in range(nc)]
          for a in range(nt)]
    Z = _cx_solve(M, Hp, list(range(nt)))
    Wc = [[cs[b] * Z[b][j] for j in range(nc)] for b in range(nt)]
    Wr = ca.vertcat(*[ca.horzcat(*[e.re for e in row]) for row in Wc])
    Wi = ca.vertcat(*[ca.horzcat(*[e.im for e in row]) for row in Wc])
    PUr, PUi = PU[:, :nt], PU[:, nt:]
    Tr = A0[:, :nc] + ca.mtimes(PUr, Wr) - ca.mtimes(PUi, Wi)
    Ti = A0[:, nc:] + ca.mtimes(PUr, Wi) + ca.mtimes(PUi, Wr)
    return ca.Function("cut", [x, w, Pi, G, H, A0, PU], [ca.sum1(Tr * Tr + Ti * Ti).T])


def _solve_nlp(pl: _Plant, st: Structure, x0: np.ndarray, cuts: dict, s_scale: float, ipopt: dict,
               radius: float = math.inf) -> tuple:
    """One IPOPT solve of the epigraph NLP over the cuts ``{w: V (nw x ncut)}``; returns
    (x, sqrt(s), status).  Cut vectors are padded to a common count with zero columns
    (constraints ``0 <= s``)."""
    import casadi as ca

    free = st.free
    vals0 = _values(st, x0)
    nz, nw = pl.P.noutputs - pl.nmeas, pl.P.ninputs - pl.ncon
    nt = len(st.terms)
    ws = np.array(sorted(cuts))
    nc = max(cuts[w].shape[1] for w in ws)
    Pw = _freqresp(pl.P, ws)
    c0 = np.array([_term_c(t, vals0, ws) for t in st.terms]).T  # (N, nt) at the current point
    data = {k: [] for k in ("w", "Pi", "G", "H", "A0", "PU")}
    for i, w in enumerate(ws):
        V = np.zeros((nw, nc), complex)
        V[:, :cuts[w].shape[1]] = cuts[w]
        P11, P12, P21, P22 = Pw[i, :nz, :nw], Pw[i, :nz, nw:], Pw[i, nz:, :nw], Pw[i, nz:, nw:]
        G = pl.R @ P22 @ pl.U
        order = _pivots(np.eye(nt) - G * c0[i][None, :])
        Pi = np.eye(nt)[order]
        cat = lambda X: np.hstack([X.real, X.imag])
        data["w"].append(np.array([[w]]))
        data["Pi"].append(Pi)
        data["G"].append(cat(G))
        data["H"].append(cat(pl.R @ P21 @ V))
        data["A0"].append(cat(P11 @ V))
        data["PU"].append(cat(P12 @ pl.U))
    F = _frequency_function(st, nt, nz, nc).map(len(ws))
    x = ca.MX.sym("x", len(free))
    sv = ca.MX.sym("s")
    out = F(x, *[ca.DM(np.hstack(data[k])) for k in ("w", "Pi", "G", "H", "A0", "PU")])
    gg = ca.vec(out) / s_scale - sv
    nlp = {"x": ca.vertcat(x, sv), "f": sv, "g": gg}
    opts = {"print_time": False, "ipopt": {"print_level": 0, "sb": "yes", "max_iter": 300, "tol": 1e-8,
                                           "acceptable_tol": 1e-5, "hessian_approximation": "limited-memory",
                                           **ipopt}}
    solver = ca.nlpsol("structured_hinf", "ipopt", nlp, opts)
    lbx = [max(_x_bounds(p)[0], xi - radius) for p, xi in zip(free, x0)] + [0.0]
    ubx = [min(_x_bounds(p)[1], xi + radius) for p, xi in zip(free, x0)] + [ca.inf]
    g0 = ca.Function("g0", [x], [ca.vec(out) / s_scale])(x0)
    s0 = float(np.max(np.asarray(g0))) * 1.01
    sol = solver(x0=list(x0) + [s0], lbx=lbx, ubx=ubx, lbg=-ca.inf, ubg=0.0)
    xs = np.asarray(sol["x"]).ravel()
    status = solver.stats().get("return_status", "")
    return xs[:-1], math.sqrt(max(float(xs[-1]), 0.0) * s_scale), status


@dataclass
class StructuredResult:
    """The tuned structure and its checks (norms: of the weighted closed loop ``F_l(P, K)``).

    ``values``: every parameter's tuned value; ``K``: realised controller (StateSpace);
    ``peak``: exact H-infinity norm (:func:`~avis_design.synthesis.norms.hinf_norm`) of the
    tuned loop at ``peak_rad_s``; ``peak_sweep``: the same by a frequency sweep of the
    standard LFT formula (refined around the peak); ``peak_start``: exact norm at the start;
    ``grid_peak``: the NLP's ``sqrt(s)`` on its final grid and cuts; ``converged``: exact
    norm within ``rtol`` of ``grid_peak``; ``starts``: per start, its exact initial and
    final norms and the number of refinements; ``omega``: the final grid (rad/s);
    ``spectral_abscissa``: ``max Re p`` of the tuned loop (1/s); ``at_bounds``: the free
    parameters whose tuned value sits on one of their bounds (within 1e-6 in the optimised
    variable: ``log theta`` or ``theta / scale``), with ``"lower"`` or ``"upper"`` (a bound
    that stops the descent: the structure wants more range there).
    """

    structure: Structure
    values: dict
    K: control.StateSpace
    CL: control.StateSpace
    peak: float
    peak_rad_s: float
    peak_sweep: float
    peak_start: float
    grid_peak: float
    converged: bool
    spectral_abscissa: float
    omega: np.ndarray
    starts: list = field(default_factory=list)
    status: str = ""
    at_bounds: dict = field(default_factory=dict)


def _loop(pl: _Plant, st: Structure, values: dict):
    from .hinfinity import lft_lower

    K = realize(st, values)
    CL = lft_lower(pl.P, K, pl.nmeas, pl.ncon)
    A = np.asarray(CL.A, float)
    ev = np.linalg.eigvals(A) if A.size else np.zeros(0)
    return K, CL, ev


def _values(st: Structure, x: np.ndarray) -> dict:
    v = dict(st.start)
    for k, p in enumerate(st.free):
        v[p.name] = float(_from_x(p, float(x[k])))
    return v


def _default_grid(P: control.StateSpace, n: int = 60) -> np.ndarray:
    p = np.linalg.eigvals(np.asarray(P.A, float)) if P.nstates else np.zeros(0)
    mag = np.abs(p[np.abs(p) > 0])
    lo, hi = (mag.min() / 10, mag.max() * 10) if mag.size else (1e-2, 1e3)
    im = np.abs(p.imag[p.imag > 0])
    return np.unique(np.concatenate([np.logspace(np.log10(lo), np.log10(hi), n), im]))


def _add_cut(cuts: dict, w: float, v: np.ndarray, tol: float = 1e-3) -> None:
    v = np.asarray(v, complex).reshape(-1, 1)
    v = v / max(np.linalg.norm(v), 1e-300)
    if w in cuts:
        V = cuts[w]
        if np.max(np.abs(V.conj().T @ v)) > 1 - tol:  # (nearly) the same direction already there
            return
        cuts[w] = np.hstack([V, v])
    else:
        cuts[w] = v


def _sweep_peak(pl: _Plant, st: Structure, values: dict, w_peak: float, omega: np.ndarray) -> float:
    from scipy.optimize import minimize_scalar

    extra = [w_peak] if 0 < w_peak < np.inf else []
    w = np.unique(np.concatenate([omega, extra, np.geomspace(omega.min() / 100, omega.max() * 100, 400)]))
    s = closed_loop_sigma(pl.P, pl.nmeas, pl.ncon, st, values, w)
    best = float(s.max())
    for k in np.argsort(-s)[:3]:
        a, b = w[max(k - 1, 0)], w[min(k + 1, len(w) - 1)]
        if b > a:
            r = minimize_scalar(lambda x: -float(closed_loop_sigma(pl.P, pl.nmeas, pl.ncon, st, values, [x])[0]),
                                bounds=(a, b), method="bounded", options={"xatol": 1e-10 * max(b, 1.0)})
            best = max(best, float(-r.fun))
    return best


def tune_structured(P, nmeas: int, ncon: int, structure: Structure, *, omega=None, n_starts: int = 3,
                    seed: int = 0, rtol: float = 1e-2, max_refine: int = 10, spread: float = 0.5,
                    n_directions: int = 3, radius: float = 1.0,
                    ipopt_options: dict | None = None) -> StructuredResult:
    """Tune ``structure``'s free parameters to minimise ``||F_l(P, K)||_inf`` (module docstring).

    ``P``: generalized plant (continuous-time StateSpace), last ``ncon`` inputs the controls,
    last ``nmeas`` outputs the measurements; ``structure`` maps the measurements to the
    controls (``u = K y``) and its starts must stabilise the loop.  ``omega``: initial grid
    (rad/s; default a log grid over 0.1 .. 10 times P's pole magnitudes and every pole's
    ``|Im p|``), refined by the loop.  ``n_starts``: the given start plus ``n_starts - 1``
    perturbed ones (log-normal factor ``exp(spread N(0, 1))`` on positive parameters, seeded
    by ``seed``); ``rtol``: relative agreement asked between the exact norm and the NLP peak;
    ``n_directions``: singular directions per grid frequency in the first cuts; ``radius``:
    initial trust region of each solve around the current point (in ``log theta`` for
    positive parameters, ``theta / scale`` else), doubled after an improving solve (up to 4
    times) and halved after one that does not improve the exact norm.  ``ipopt_options``:
    passed to IPOPT (default: limited-memory Hessian; the gradients are exact).
    Raises :class:`StructureError` on bad input and :class:`TuningFailure` when no start
    gives a stable loop.
    """
    from .hinfinity import SynthesisError
    from .norms import hinf_norm

    P = _v.lti(P, "P", error=StructureError)
    if P.isdtime(strict=True):
        raise StructureError("P: must be continuous time", "P")
    nmeas = _v.integer(nmeas, "nmeas", minimum=1, error=StructureError)
    ncon = _v.integer(ncon, "ncon", minimum=1, error=StructureError)
    if nmeas >= P.noutputs or ncon >= P.ninputs:
        raise StructureError(f"nmeas/ncon: P has {P.noutputs} outputs and {P.ninputs} inputs, got nmeas={nmeas}, "
                             f"ncon={ncon} (no performance channel left)", "nmeas")
    st = _check_structure(structure, nmeas, ncon)
    if omega is None:
        omega = _default_grid(P)
    omega = np.unique(np.atleast_1d(_v.array(omega, "omega", ndim=(0, 1), error=StructureError)))
    omega = _v.frequencies(omega, "omega", error=StructureError)
    n_starts = _v.integer(n_starts, "n_starts", minimum=1, maximum=50, error=StructureError)
    max_refine = _v.integer(max_refine, "max_refine", minimum=1, maximum=100, error=StructureError)
    n_directions = _v.integer(n_directions, "n_directions", minimum=1, error=StructureError)
    rtol = _v.real(rtol, "rtol", positive=True, error=StructureError)
    spread = _v.real(spread, "spread", nonnegative=True, error=StructureError)
    radius0 = _v.real(radius, "radius", positive=True, error=StructureError)
    pl = _Plant(P, nmeas, ncon, np.column_stack([np.asarray(t.column, float) for t in st.terms]),
                np.vstack([np.asarray(t.row, float) for t in st.terms]))
    free = st.free
    rng = np.random.default_rng(seed)
    x_start = np.array([_to_x(p, p.start) for p in free])
    lbx = np.array([_x_bounds(p)[0] for p in free])
    ubx = np.array([_x_bounds(p)[1] for p in free])
    starts = [x_start]
    for _ in range(n_starts - 1):
        dx = spread * rng.standard_normal(len(free))
        xs = np.array([x + d if p.positive else x * (1 + d) for x, d, p in zip(x_start, dx, free)])
        starts.append(np.clip(xs, lbx, ubx))

    def exact(x):
        vals = _values(st, x)
        try:
            K, CL, ev = _loop(pl, st, vals)
        except SynthesisError:
            return vals, None, None, np.inf, np.inf, 0.0, np.zeros(0)
        a = float(ev.real.max()) if ev.size else -np.inf
        if a >= 0:
            return vals, K, CL, a, np.inf, 0.0, ev
        g, wpk = hinf_norm(CL)
        return vals, K, CL, a, float(g), float(wpk), ev

    def on_grid(w):  # a peak at 0 or at infinity: the grid's ends, widened
        return float(w) if 0 < w < np.inf else (omega.min() / 10 if w <= 0 else omega.max() * 10)

    best, records = None, []
    peak_start = None
    for k0, x in enumerate(starts):
        vals, K, CL, a, g, wpk, ev = exact(x)
        if k0 == 0:
            peak_start = g
        rec = {"start": k0, "stable": bool(np.isfinite(g)), "peak_start": g, "refinements": 0}
        records.append(rec)
        if not np.isfinite(g):
            continue
        grid = np.unique(np.concatenate([omega, [on_grid(wpk)]]))
        sig, Vv = closed_loop_sigma(P, nmeas, ncon, st, vals, grid, vectors=True)
        scale = float(sig.max()) ** 2
        cuts: dict = {}
        for w, v in zip(grid, Vv):
            _add_cut(cuts, float(w), v)
        if n_directions > 1:  # further singular directions at each frequency
            Pw = _freqresp(P, grid)
            Kw = structure_response(st, vals, grid)
            nz, nw = P.noutputs - nmeas, P.ninputs - ncon
            T = Pw[:, :nz, :nw] + Pw[:, :nz, nw:] @ Kw @ np.linalg.solve(
                np.eye(nmeas)[None] - Pw[:, nz:, nw:] @ Kw, Pw[:, nz:, :nw])
            _, _, Vh = np.linalg.svd(T)
            for j in range(1, min(n_directions, Vh.shape[1])):
                for w, vh in zip(grid, Vh[:, j, :]):
                    _add_cut(cuts, float(w), vh.conj())
        cur = (x, g, wpk, vals, K, CL, a)
        status, grid_peak, conv = "", np.nan, False
        radius = radius0
        for it in range(max_refine):
            rec["refinements"] = it + 1
            xn, tpk, status = _solve_nlp(pl, st, cur[0], cuts, scale, dict(ipopt_options or {}), radius)
            vals_n, K_n, CL_n, a_n, g_n, w_n, ev_n = exact(xn)
            if not np.isfinite(g_n):  # unstable: the grid must see the crossing
                im = np.abs(ev_n.imag[(ev_n.real >= 0) & (ev_n.imag >= 0)]) if ev_n.size else np.zeros(0)
                new = [f * wi for wi in im[im > 0] for f in (0.95, 1.0, 1.05)]
                if not new:  # a real unstable pole: densify the low end
                    new = list(np.geomspace(min(cuts) / 100, min(cuts), 5)[:-1])
                sig_c, Vc = closed_loop_sigma(P, nmeas, ncon, st, cur[3], new, vectors=True)
                for w, v in zip(new, Vc):
                    _add_cut(cuts, float(w), v)
                radius /= 2
                continue
            grid_peak = tpk
            # a solution on the trust region's edge (not on a parameter bound) is no local optimum
            step = np.abs(xn - cur[0])
            edge = bool(np.any((step >= radius * (1 - 1e-3)) & (xn > lbx + 1e-9) & (xn < ubx - 1e-9)))
            if g_n < cur[1]:  # trust region: accept and widen, else shrink
                cur = (xn, g_n, w_n, vals_n, K_n, CL_n, a_n)
                radius = min(2 * radius, 4 * radius0)
            else:
                radius /= 2
            # converged: the best exact norm is within rtol of the relaxation's (local) optimum
            conv = cur[1] <= tpk * (1 + rtol) and not edge
            if conv:
                break
            # cuts: the exact peak and the top directions near the peak at the new point
            w_n = on_grid(w_n)
            grid_all = np.array(sorted(set(cuts) | {w_n}))
            sig_n, Vn = closed_loop_sigma(P, nmeas, ncon, st, vals_n, grid_all, vectors=True)
            for w, sgm, v in zip(grid_all, sig_n, Vn):
                if sgm >= tpk * (1 - 5 * rtol) or w == w_n:
                    _add_cut(cuts, float(w), v)
        rec.update({"peak": cur[1], "grid_peak": grid_peak, "converged": bool(conv), "status": status})
        if best is None or cur[1] < best[0][1]:
            best = (cur, grid_peak, conv, status, np.array(sorted(cuts)))
    if best is None:
        raise TuningFailure(f"tune_structured: none of the {n_starts} starts gives a stable closed loop "
                            f"(start peaks {[r['peak_start'] for r in records]}); give a stabilising start")
    (x, g, wpk, vals, K, CL, a), grid_peak, conv, status, grid = best
    sweep = _sweep_peak(pl, st, vals, wpk, grid)
    return StructuredResult(st.with_values(vals), vals, K, CL, g, wpk, sweep, float(peak_start), float(grid_peak),
                            bool(conv), float(a), grid, records, status, _at_bounds(free, x, lbx, ubx))


def _at_bounds(free: Sequence[Param], x: np.ndarray, lbx: np.ndarray, ubx: np.ndarray, tol: float = 1e-6) -> dict:
    """``{name: "lower" | "upper"}`` of the free parameters within ``tol`` of a bound (optimised variable)."""
    out = {}
    for p, xi, lo, hi in zip(free, x, lbx, ubx):
        if np.isfinite(lo) and xi <= lo + tol * max(1.0, abs(lo)):
            out[p.name] = "lower"
        elif np.isfinite(hi) and xi >= hi - tol * max(1.0, abs(hi)):
            out[p.name] = "upper"
    return out


# ----------------------------------------------------------------------------- the full-order reference
def full_order_gap(P, nmeas: int, ncon: int, peak: float, *, gamma_tol: float = 1e-3) -> dict:
    """The full-order optimum on the same plant and the ratio ``peak / gamma``.

    :func:`~avis_design.synthesis.hinfinity.hinfsyn` (gamma bisection): ``gamma`` is the exact
    norm of its closed loop (SLICOT ``ab13dd``), re-checked here by a frequency sweep of the
    standard LFT formula (must not exceed it by more than 1e-6 relative); ``gamma_lower``:
    the bracket's infeasible end, a lower bound on every stabilising controller's norm, so
    ``peak >= gamma_lower`` must hold (``consistent``).  ``ratio = peak / gamma``.
    """
    from .hinfinity import hinfsyn, lft_lower

    peak = _v.real(peak, "peak", positive=True, error=StructureError)
    res = hinfsyn(P, nmeas, ncon, gamma_tol=gamma_tol)
    CL = lft_lower(P, res.K, nmeas, ncon)
    p = np.linalg.eigvals(np.asarray(CL.A, float))
    mag = np.abs(p[np.abs(p) > 0])
    w = np.unique(np.concatenate([np.logspace(np.log10(mag.min() / 100), np.log10(mag.max() * 100), 800),
                                  np.abs(p.imag[p.imag > 0])]))
    sweep = float(np.linalg.svd(_freqresp(CL, w), compute_uv=False)[:, 0].max())
    lo, hi = (float(b) for b in res.gamma_opt_bounds)
    return {"gamma": float(res.gamma), "gamma_lower": lo, "gamma_upper": hi, "gamma_sweep": sweep,
            "gamma_verified": bool(sweep <= res.gamma * (1 + 1e-6)), "controller_states": int(res.K.nstates),
            "ratio": peak / float(res.gamma), "consistent": bool(peak >= lo * (1 - 1e-9))}
