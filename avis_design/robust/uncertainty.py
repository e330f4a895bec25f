"""Uncertainty models as LFTs: parametric (from the symbolic model), dynamic, from data.

Convention (same as :mod:`avis_design.robust.blocks` / MATLAB ``lft``): an uncertain
system is a generalized plant ``H`` with inputs ``[w; u]`` and outputs ``[z; y]``
closed from above by ``w = Delta z``::

    G(Delta) = F_u(H, Delta) = H22 + H21 Delta (I - H11 Delta)^{-1} H12,

``Delta = blkdiag(Delta_1, ...)`` in the ``blk`` structure of :class:`UncertainLFT`
(normalised: ``||Delta_i|| <= 1`` covers the uncertainty).  ``H11`` is
``sum(c) x sum(r)`` as ``mussv`` wants ``M``.

* :func:`parametric_lft` -- ranges on rig parameters.  The model matrices M, D, K, B
  must be affine in each uncertain parameter (checked with sympy: every second
  derivative vanishes); the exact dependence ``dM/dp, dD/dp, dK/dp, dB/dp`` is
  factored by an SVD into ``L R`` of rank ``r`` (one *repeated* real scalar
  block ``[-r, 0]`` when ``r > 1``).  Closing with a real ``delta`` reproduces the
  model re-evaluated at ``p = p0 + h delta`` exactly (:meth:`UncertainLFT.check`).
* :func:`input_multiplicative`, :func:`output_multiplicative`, :func:`additive` --
  dynamic uncertainty with a weight (full complex block).
* :func:`ucover` -- from a set of FRFs: nominal = rational fit of the average
  (or a given model), weight = stable minimum-phase fit that *covers* the
  maximum relative (or additive) deviation at every frequency point.

sympy for the derivatives, numpy/scipy for the numbers, python-control for the LTI
objects; fitting is our own code (:mod:`avis_design.robust.dfit`, :func:`fit_frd`).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import control
import numpy as np
import sympy as sp

from .blocks import BlockStructure
from .dfit import fit_magnitude

__all__ = ["UncertainLFT", "parametric_lft", "check_parametric", "input_multiplicative",
           "inverse_input_multiplicative", "output_multiplicative",
           "additive", "fit_frd", "freqresp", "relative_deviation", "UcoverResult", "ucover"]


# ============================================================================ helpers
def freqresp(sys, omega) -> np.ndarray:
    """Frequency response ``(nw, p, m)`` of a state-space / transfer function at ``omega`` (rad/s)."""
    sys = sys if isinstance(sys, control.StateSpace) else control.ss(sys)
    A, B, C, D = (np.asarray(M, float) for M in (sys.A, sys.B, sys.C, sys.D))
    omega = np.atleast_1d(np.asarray(omega, float))
    out = np.empty((len(omega), D.shape[0], D.shape[1]), complex)
    if A.size == 0:
        out[:] = D
        return out
    # Hessenberg-free but vectorised enough: eigen-decomposition when diagonalisable
    n = A.shape[0]
    I = np.eye(n)
    for k, w in enumerate(omega):
        out[k] = D + C @ np.linalg.solve(1j * w * I - A, B)
    return out


def _ss(A, B, C, D, **kw):
    A = np.asarray(A, float)
    return control.ss(A, np.asarray(B, float).reshape(A.shape[0], -1) if A.size else np.zeros((0, np.shape(D)[1])),
                      np.asarray(C, float).reshape(-1, A.shape[0]) if A.size else np.zeros((np.shape(D)[0], 0)),
                      np.asarray(D, float), **kw)


def _as_ss(sys) -> control.StateSpace:
    if isinstance(sys, control.StateSpace):
        return sys
    if isinstance(sys, control.TransferFunction):
        return control.tf2ss(sys)
    D = np.atleast_2d(np.asarray(sys, float))
    return control.ss(np.zeros((0, 0)), np.zeros((0, D.shape[1])), np.zeros((D.shape[0], 0)), D)


# ====================================================================== the LFT object
@dataclass
class UncertainLFT:
    """``G(Delta) = F_u(H, Delta)``; ``H`` inputs ``[w; u]``, outputs ``[z; y]``.

    H : control.StateSpace.
    blk : BlockStructure of Delta (``H11`` is ``sum(c) x sum(r)``).
    names : one name per block (parameter name or ``"Delta_I"``...).
    nominal_values, half_ranges : for parametric blocks, ``p = nominal + half_range * delta``.
    """

    H: control.StateSpace
    blk: BlockStructure
    names: tuple[str, ...]
    nominal_values: dict = field(default_factory=dict)
    half_ranges: dict = field(default_factory=dict)

    @property
    def nz(self) -> int:
        return self.blk.m_shape[0]

    @property
    def nw(self) -> int:
        return self.blk.m_shape[1]

    @property
    def nominal(self) -> control.StateSpace:
        """``G(0) = H22``."""
        H = self.H
        return _ss(H.A, H.B[:, self.nw:], H.C[self.nz:], H.D[self.nz:, self.nw:])

    def delta_matrix(self, pieces) -> np.ndarray:
        """Structured constant Delta from per-block pieces (dict by name or sequence)."""
        if isinstance(pieces, np.ndarray) and pieces.shape == self.blk.delta_shape:
            return pieces.astype(complex)
        if isinstance(pieces, dict):
            pieces = [pieces.get(n, 0.0) for n in self.names]
        pieces = [np.full((b.rows, b.cols), p) if (not b.is_scalar and np.ndim(p) == 0) else p
                  for b, p in zip(self.blk.blocks, pieces)]
        return self.blk.delta(pieces)

    def close(self, pieces) -> control.StateSpace:
        """``F_u(H, Delta)`` for a *constant* structured Delta (real for a real result)."""
        Delta = self.delta_matrix(pieces)
        if np.max(np.abs(Delta.imag), initial=0.0) > 0:
            raise ValueError("close() builds a real state space: give a real Delta (use close_frd for complex)")
        Delta = Delta.real
        H, nz, nw = self.H, self.nz, self.nw
        A, B, C, D = (np.asarray(M, float) for M in (H.A, H.B, H.C, H.D))
        B1, B2, C1, C2 = B[:, :nw], B[:, nw:], C[:nz], C[nz:]
        D11, D12, D21, D22 = D[:nz, :nw], D[:nz, nw:], D[nz:, :nw], D[nz:, nw:]
        X = np.linalg.solve(np.eye(nz) - D11 @ Delta, np.eye(nz))  # (I - D11 Delta)^-1
        # w = Delta z,  z = C1 x + D11 w + D12 u  ->  z = X (C1 x + D12 u)
        Ac = A + B1 @ Delta @ X @ C1
        Bc = B2 + B1 @ Delta @ X @ D12
        Cc = C2 + D21 @ Delta @ X @ C1
        Dc = D22 + D21 @ Delta @ X @ D12
        return _ss(Ac, Bc, Cc, Dc)

    def check(self, model, deltas: dict, omega, **kw) -> float:
        """:func:`check_parametric` for this (parametric) LFT."""
        return check_parametric(self, model, deltas, omega, **kw)

    def close_frd(self, Delta_w, omega) -> np.ndarray:
        """Frequency response ``(nw, ny, nu)`` of ``F_u(H, Delta(jw))``; ``Delta_w`` is a
        constant matrix, an array ``(nw, r, c)`` or an LTI system."""
        Hf = freqresp(self.H, omega)
        if isinstance(Delta_w, (control.StateSpace, control.TransferFunction)):
            Df = freqresp(Delta_w, omega)
        else:
            Df = np.asarray(Delta_w, complex)
            if Df.ndim == 2:
                Df = np.broadcast_to(Df, (len(Hf),) + Df.shape)
        nz, nw = self.nz, self.nw
        out = []
        for H, Dl in zip(Hf, Df):
            H11, H12, H21, H22 = H[:nz, :nw], H[:nz, nw:], H[nz:, :nw], H[nz:, nw:]
            out.append(H22 + H21 @ Dl @ np.linalg.solve(np.eye(nz) - H11 @ Dl, H12))
        return np.array(out)


# =========================================================================== parametric
def _affine_parts(expr_mats, sym, others):
    """d(mats)/d(sym) after checking affinity (second derivatives w.r.t. sym and others vanish)."""
    out = []
    for Mx in expr_mats:
        dM = Mx.diff(sym)
        if any(sp.simplify(e) != 0 for e in dM.diff(sym)):
            raise ValueError(f"the model is not affine in '{sym}' (nonzero second derivative); "
                             "parametric_lft needs M, D, K, B affine in each uncertain parameter")
        for o in others:
            if any(sp.simplify(e) != 0 for e in dM.diff(o)):
                raise ValueError(f"the model has a product of uncertain parameters '{sym}' and '{o}'; "
                                 "not an affine LFT in both (vary one of them)")
        out.append(dM)
    return out


def low_rank_factors(N: np.ndarray, rank_tol: float, name: str) -> tuple[np.ndarray, np.ndarray]:
    """``N = L R`` with r = numerical rank of N (SVD, singular values split evenly): the
    channels through which one real parameter enters (r = size of its repeated block)."""
    U, S, Vt = np.linalg.svd(N)
    r = int(np.sum(S > rank_tol * max(1.0, S[0] if S.size else 0.0)))
    if r == 0:
        raise ValueError(f"the model does not depend on '{name}'")
    return U[:, :r] * np.sqrt(S[:r]), np.sqrt(S[:r])[:, None] * Vt[:r]


def parametric_lft(model, ranges: dict, *, outputs: Sequence[str] | None = None,
                   inputs: Sequence[str] | None = None, rank_tol: float = 1e-10, **overrides) -> UncertainLFT:
    """Exact LFT of ``model`` (a :class:`~avis_design.mechanics.model.MechanicalModel`) in
    real normalised parameters.

    Parameters
    ----------
    ranges : ``{name: rel}`` (``p = p0 (1 + rel delta)``, e.g. ``0.2`` for +-20 %) or
        ``{name: (lo, hi)}`` (absolute, ``p = (lo+hi)/2 + (hi-lo)/2 delta``).
    outputs : coordinates, ``<q>_dot``, ``<q>_ddot`` or sensor names (default: the
        coordinates).  Sensor rows must not depend on an uncertain parameter.
    inputs : actuator inputs (default all); floor inputs are not included.
    overrides : other parameter values (SI) for the nominal point.

    The equation ``(M0 + d M1) q'' + (D0 + d D1) q' + (K0 + d K1) q = (B0 + d B1) u`` is
    rewritten ``M0 q'' + D0 q' + K0 q = B0 u - L w`` with ``w = d z``,
    ``z = R [q; q'; q''; u]`` where ``[K1 D1 M1 -B1] = L R`` (SVD, rank ``r``): one
    real block ``[-r, 0]`` per parameter, state ``x = [q; q']``.
    """
    names = list(ranges)
    if not names:
        raise ValueError("ranges is empty")
    syms = [model.symbol(n) for n in names]
    vals = {**model.values, **overrides}
    act = list(range(len(model.inputs))) if inputs is None else [model.inputs.index(i) for i in inputs]
    mats = [model.K, model.D, model.M, model.B[:, act]]
    num = model.numeric(**overrides)
    n = model.n
    nominal_values, half = {}, {}
    for nm in names:
        spec = ranges[nm]
        p0 = float(vals[nm])
        if np.ndim(spec) == 0:
            c, h = p0, abs(float(spec)) * abs(p0)
        else:
            lo, hi = (float(v) for v in spec)
            c, h = 0.5 * (lo + hi), 0.5 * (hi - lo)
        nominal_values[nm], half[nm] = c, h
    at_c = {**overrides, **nominal_values}
    num = model.numeric(**at_c)
    K0, D0, M0, B0 = num.K, num.D, num.M, num.B[:, act]
    nu = len(act)
    subs = {model.symbol(k): v for k, v in {**model.values, **at_c}.items()}
    Ls, Rs, blk_rows = [], [], []
    for nm, sym in zip(names, syms):
        others = [s for s in syms if s is not sym]
        dK, dD, dM, dB = (np.array(m.subs(subs).evalf(), dtype=float) for m in _affine_parts(mats, sym, others))
        for s_ in model.sensors:
            if sym in (s_.Cq.free_symbols | s_.Cv.free_symbols) and outputs and s_.name in outputs:
                raise ValueError(f"sensor '{s_.name}' depends on uncertain parameter '{nm}'")
        N = half[nm] * np.hstack([dK, dD, dM, -dB])  # n x (3n + nu)
        Li, Ri = low_rank_factors(N, rank_tol, nm)
        Ls.append(Li)
        Rs.append(Ri)
        blk_rows.append([-Li.shape[1], 0])
    L = np.hstack(Ls)  # n x nwd
    R = np.vstack(Rs)  # nwd x (3n + nu)
    nwd = L.shape[1]
    Mi = np.linalg.inv(M0)
    # q'' = Mi(-K0 q - D0 q' + B0 u - L w)
    Aqdd = np.hstack([-Mi @ K0, -Mi @ D0])  # on x = [q; q']
    Bqdd_w, Bqdd_u = -Mi @ L, Mi @ B0
    A = np.block([[np.zeros((n, n)), np.eye(n)], [Aqdd]])
    Bw = np.vstack([np.zeros((n, nwd)), Bqdd_w])
    Bu = np.vstack([np.zeros((n, nu)), Bqdd_u])
    Rq, Rv, Ra, Ru = R[:, :n], R[:, n:2 * n], R[:, 2 * n:3 * n], R[:, 3 * n:]
    Cz = np.hstack([Rq, Rv]) + Ra @ Aqdd
    Dzw = Ra @ Bqdd_w
    Dzu = Ra @ Bqdd_u + Ru
    outputs = list(outputs) if outputs is not None else list(model.coordinates)
    qn = list(model.coordinates)
    sens = {s.name: k for k, s in enumerate(model.sensors)}
    Cy = np.zeros((len(outputs), 2 * n))
    Dyw = np.zeros((len(outputs), nwd))
    Dyu = np.zeros((len(outputs), nu))
    for row, name in enumerate(outputs):
        if name in qn:
            Cy[row, qn.index(name)] = 1
        elif name.endswith("_ddot") and name[:-5] in qn:
            i = qn.index(name[:-5])
            Cy[row], Dyw[row], Dyu[row] = Aqdd[i], Bqdd_w[i], Bqdd_u[i]
        elif name.endswith("_dot") and name[:-4] in qn:
            Cy[row, n + qn.index(name[:-4])] = 1
        elif name in sens:
            Cy[row] = np.concatenate([num.sensors_q[sens[name]], num.sensors_v[sens[name]]])
        else:
            raise ValueError(f"unknown output '{name}'; available: {model.output_names()}")
    H = _ss(A, np.hstack([Bw, Bu]), np.vstack([Cz, Cy]),
            np.block([[Dzw, Dzu], [Dyw, Dyu]]),
            inputs=[f"w_{nm}_{i}" for nm, (r, _) in zip(names, blk_rows) for i in range(-r)]
            + [model.inputs[i] for i in act],
            outputs=[f"z_{nm}_{i}" for nm, (r, _) in zip(names, blk_rows) for i in range(-r)] + outputs)
    return UncertainLFT(H, BlockStructure(blk_rows), tuple(names), nominal_values, half)


def check_parametric(lft: UncertainLFT, model, deltas: dict, omega, *, outputs=None, inputs=None,
                     **overrides) -> float:
    """Max relative frequency-response error between ``lft.close(deltas)`` and the model
    re-evaluated at ``p = nominal + half_range * delta`` (same outputs/inputs)."""
    G = lft.close(deltas)
    vals = {nm: lft.nominal_values[nm] + lft.half_ranges[nm] * float(deltas.get(nm, 0.0)) for nm in lft.names}
    ref = model.to_statespace(outputs=outputs, floor=None, inputs=inputs, **{**overrides, **vals})
    a, b = freqresp(G, omega), freqresp(ref, omega)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


# ============================================================================== dynamic
def _weight_matrix(W, n):
    W = _as_ss(W)
    if W.ninputs == 1 and W.noutputs == 1 and n > 1:
        W = control.append(*([W] * n))
    if W.ninputs != n or W.noutputs != n:
        raise ValueError(f"weight must be SISO or {n}x{n}")
    return W


def input_multiplicative(G, W) -> UncertainLFT:
    """``G (I + W Delta)``, Delta full ``nu x nu``: ``z = W u``, ``y = G (u + w)``."""
    G = _as_ss(G)
    nu, ny = G.ninputs, G.noutputs
    W = _weight_matrix(W, nu)
    H = _stack([[np.zeros((nu, nu)), W], [G, G]])
    return UncertainLFT(H, BlockStructure([[nu, nu]]), ("Delta_I",))


def inverse_input_multiplicative(G, W) -> UncertainLFT:
    """``G (I + W Delta)^-1``, Delta full ``nu x nu``: ``u_p = u - W w``, ``z = u_p``,
    ``y = G u_p``.  The natural form for parameter spread in mechanical plants (a
    dynamic-stiffness perturbation, tolerated by high loop gain: RS needs
    ``|W S_I| < 1``)."""
    G = _as_ss(G)
    nu = G.ninputs
    W = _weight_matrix(W, nu)
    H = _stack([[-1.0 * W, np.eye(nu)], [-1.0 * (G * W), G]])
    return UncertainLFT(H, BlockStructure([[nu, nu]]), ("Delta_iI",))


def output_multiplicative(G, W) -> UncertainLFT:
    """``(I + W Delta) G``, Delta full ``ny x ny``: ``z = W G u``, ``y = G u + w``."""
    G = _as_ss(G)
    ny = G.noutputs
    W = _weight_matrix(W, ny)
    H = _stack([[np.zeros((ny, ny)), W * G], [np.eye(ny), G]])
    return UncertainLFT(H, BlockStructure([[ny, ny]]), ("Delta_O",))


def additive(G, W) -> UncertainLFT:
    """``G + W Delta``, Delta full ``ny x nu``: ``z = u``, ``y = G u + W w``
    (W is ``ny x ny`` or SISO)."""
    G = _as_ss(G)
    nu, ny = G.ninputs, G.noutputs
    W = _weight_matrix(W, ny)
    H = _stack([[np.zeros((nu, ny)), np.eye(nu)], [W, G]])
    return UncertainLFT(H, BlockStructure([[ny, nu]]), ("Delta_A",))


def _stack(rows) -> control.StateSpace:
    """Block matrix of LTI systems / constant arrays (each row same output count)."""
    row_sys = []
    for row in rows:
        parts = [_as_ss(p) for p in row]
        row_sys.append(parts)
    # build by horizontal concatenation of appended systems
    def hcat(parts):
        app = control.append(*parts)
        ny = [p.noutputs for p in parts]
        if len(set(ny)) != 1:
            raise ValueError("row blocks must have equal output counts")
        Sum = np.hstack([np.eye(ny[0])] * len(parts))
        return control.ss(app.A, app.B, Sum @ app.C, Sum @ app.D)

    rs = [hcat(p) for p in row_sys]
    app = control.append(*rs)
    nin = rs[0].ninputs
    Spl = np.vstack([np.eye(nin)] * len(rs))
    out = control.ss(app.A, app.B @ Spl, app.C, app.D @ Spl)
    return control.ss(out.A, out.B, out.C, out.D)


# ============================================================================ from data
def fit_frd(omega, H, order: int, *, strictly_proper: bool = False, iters: int = 20,
            reduce: bool = True, relative_degree: int | None = None) -> control.StateSpace:
    """Common-denominator rational fit of FRF data ``H`` (``(nw,)`` or ``(nw, p, m)``).

    The numerator degree is ``order - relative_degree`` (``strictly_proper`` means
    ``relative_degree = 1``).  Sanathanan-Koerner iterations of the linear least squares ``N_ij - H_ij d = 0``
    (weights ``1 / (max(|H_ij|, 0.1 max_w |H_ij|) |d_prev|)`` per entry), with unstable poles
    reflected to the left half plane and the numerators refitted; ``s`` normalised by the
    geometric-mean frequency.  Realisation: one controllable form per input column
    (``m * order`` states), then balanced truncation of Hankel singular values below
    ``1e-8`` of the largest (``reduce``).
    """
    omega = np.asarray(omega, float)
    Hd = np.asarray(H, complex)
    siso = Hd.ndim == 1
    if siso:
        Hd = Hd[:, None, None]
    nw, p, m = Hd.shape
    w0 = float(np.exp(np.mean(np.log(omega))))
    s = 1j * omega / w0
    n = int(order)
    rd = (1 if strictly_proper else 0) if relative_degree is None else int(relative_degree)
    if not 0 <= rd <= n:
        raise ValueError("relative_degree must be in 0..order")
    nn = n - rd
    Vd = np.vander(s, n + 1, increasing=True)  # d(s) = sum d_i s^i, d_n = 1
    Vn = Vd[:, :nn + 1]
    # per-entry weight: relative error where |H_ij| is large, absolute (floor 10 % of the
    # entry's peak) elsewhere, so that small off-diagonal dips do not dominate
    peak = np.max(np.abs(Hd), axis=0, keepdims=True)
    scale = np.maximum(np.abs(Hd), 0.1 * peak) + 1e-300
    dprev = np.ones(nw, complex)

    def solve_num(dvals):
        nums = np.zeros((p, m, nn + 1))
        for i in range(p):
            for j in range(m):
                wt = 1.0 / (scale[:, i, j] * np.abs(dvals))  # error of N/d - H, not of N - H d
                A = wt[:, None] * Vn
                b = wt * Hd[:, i, j] * dvals
                x, *_ = np.linalg.lstsq(np.vstack([A.real, A.imag]), np.concatenate([b.real, b.imag]), rcond=None)
                nums[i, j] = x
        return nums

    den = np.concatenate([np.zeros(n), [1.0]])
    for _ in range(iters):
        # unknowns: den d_0..d_{n-1} (shared), numerators per entry
        nent = p * m
        ncol = n + nent * (nn + 1)
        rows_r, rhs_r = [], []
        for e in range(nent):
            i, j = divmod(e, m)
            wt = 1.0 / (scale[:, i, j] * np.abs(dprev))
            blockA = np.zeros((nw, ncol), complex)
            blockA[:, :n] = -(Hd[:, i, j][:, None] * Vd[:, :n])
            blockA[:, n + e * (nn + 1): n + (e + 1) * (nn + 1)] = Vn
            rhs = Hd[:, i, j] * Vd[:, n]
            blockA *= wt[:, None]
            rhs = rhs * wt
            rows_r += [blockA.real, blockA.imag]
            rhs_r += [rhs.real, rhs.imag]
        x, *_ = np.linalg.lstsq(np.vstack(rows_r), np.concatenate(rhs_r), rcond=None)
        den = np.concatenate([x[:n], [1.0]])
        dprev = Vd @ den
    # stabilise: reflect RHP roots
    roots = np.roots(den[::-1])
    roots = np.where(roots.real > 0, -roots.conj(), roots)
    den = np.real(np.poly(roots))[::-1]
    nums = solve_num(Vd @ den)
    # realise column by column: (p x 1) N(s)/d(s) in controllable form, s = w0 * snorm
    # scale to physical s: d(s/w0) and N(s/w0); make monic in s
    k = np.arange(n + 1)
    den_s = den / w0 ** k  # coefficient of s^i
    lead = den_s[n]
    den_s = den_s / lead
    cols = []
    for j in range(m):
        num_s = np.zeros((p, n + 1))
        num_s[:, :nn + 1] = nums[:, j, :] / w0 ** np.arange(nn + 1) / lead
        # y = N/d u:  D = num_n (if proper), C = num_i - D den_i
        Dj = num_s[:, n:n + 1].copy()
        Cj = num_s[:, :n] - Dj @ den_s[None, :n]
        A = np.zeros((n, n))
        A[:-1, 1:] = np.eye(n - 1)
        A[-1] = -den_s[:n]
        Bj = np.zeros((n, 1))
        Bj[-1] = 1.0
        cols.append(control.ss(A, Bj, Cj, Dj))
    app = control.append(*cols)
    Sum = np.hstack([np.eye(p)] * m)
    sys = control.ss(app.A, app.B, Sum @ app.C, Sum @ app.D)
    if m > 1 and reduce:
        # columns share the poles: balanced truncation of the negligible Hankel values
        hsv = control.hsvd(sys)
        r = int(np.sum(hsv > 1e-8 * hsv[0]))
        if r < sys.nstates:
            sys = control.balred(sys, r, method="truncate")
    return control.ss(sys.A, sys.B, sys.C, sys.D)


def relative_deviation(G0f, Gs, kind: str = "input") -> np.ndarray:
    """Per frequency, ``max_i sigma_max`` of the deviation of ``Gs[i]`` from ``G0f``.

    ``kind``: ``"input"`` (``G0^-1 (Gi - G0)``, input multiplicative), ``"output"``
    (``(Gi - G0) G0^-1``), ``"additive"`` (``Gi - G0``) or ``"inverse_input"``
    (``Gi^-1 (G0 - Gi)``: ``Gi = G0 (I + E)^-1``).  ``G0f`` may also be a set
    ``(N, nw, p, m)`` (pairwise: deviation of ``Gs[i]`` from ``G0f[i]``).  Shapes ``(nw, p, m)`` and
    ``(N, nw, p, m)``; square G for the multiplicative kinds (``pinv`` otherwise).
    """
    G0f = np.asarray(G0f, complex)
    Gs = np.asarray(Gs, complex)
    pairwise = G0f.ndim == Gs.ndim
    if Gs.ndim == 2:
        G0f, Gs = G0f[..., None, None], Gs[..., None, None]
    nw = Gs.shape[1]
    out = np.zeros(nw)
    for k in range(nw):
        for i, Gi in enumerate(Gs[:, k]):
            G0 = G0f[i, k] if pairwise else G0f[k]
            E = Gi - G0
            if kind == "inverse_input":
                E = -np.linalg.pinv(Gi) @ E
            elif kind == "input":
                E = np.linalg.pinv(G0) @ E
            elif kind == "output":
                E = E @ np.linalg.pinv(G0)
            elif kind != "additive":
                raise ValueError("kind must be 'input', 'output', 'additive' or 'inverse_input'")
            out[k] = max(out[k], np.linalg.norm(E, 2))
    return out


@dataclass
class UcoverResult:
    """``ucover`` output: nominal, weight, the deviation it covers and the uncertain model."""

    nominal: control.StateSpace
    weight: control.StateSpace
    omega: np.ndarray
    deviation: np.ndarray  # max over the set, per frequency
    weight_magnitude: np.ndarray  # |W(j omega)| on the data grid (>= deviation)
    kind: str
    uncertain: UncertainLFT
    cover_factor: float  # gain applied after the fit to make |W| >= deviation everywhere


def ucover(omega, Gs, *, nominal=None, nominal_order: int = 4, weight_order: int = 2,
           kind: str = "input", strictly_proper: bool = False, margin: float = 1.01,
           reference=None, relative_degree: int | None = None) -> UcoverResult:
    """Nominal model and uncertainty weight covering a set of FRFs (MATLAB ``ucover`` idea).

    Parameters
    ----------
    omega : (nw,) rad/s.
    Gs : (N, nw) SISO or (N, nw, p, m) FRFs (measured, or from perturbed models).
    nominal : LTI nominal; default: :func:`fit_frd` of the average of ``Gs`` (order
        ``nominal_order``, ``strictly_proper`` as given).
    weight_order : order of the (scalar) weight, fitted by :func:`~.dfit.fit_magnitude`
        to the deviation and then scaled by ``cover_factor = max(margin * dev / |W|, 1)``
        so that ``|W(j w_k)| >= deviation_k`` at every frequency point.
    kind : ``"input"`` / ``"output"`` multiplicative, ``"additive"`` or ``"inverse_input"``.
    reference : optional ``(N, nw, p, m)`` set the same size as ``Gs``: the deviation of
        ``Gs[i]`` is then measured from ``reference[i]`` (e.g. the model at the same
        parameters, so that the weight covers only what the model lacks), while the
        returned uncertain model is still built on ``nominal``.
    """
    omega = np.asarray(omega, float)
    Gs = np.asarray(Gs, complex)
    if Gs.ndim == 2:
        Gs = Gs[:, :, None, None]
    if nominal is None:
        avg = Gs.mean(axis=0)
        nominal = fit_frd(omega, avg, nominal_order, strictly_proper=strictly_proper,
                          relative_degree=relative_degree)
    nominal = _as_ss(nominal)
    G0f = freqresp(nominal, omega)
    if reference is not None:
        ref = np.asarray(reference, complex)
        ref = ref[:, :, None, None] if ref.ndim == 2 else ref
        dev = relative_deviation(ref, Gs, kind)
    else:
        dev = relative_deviation(G0f, Gs, kind)
    floor = 1e-6 * max(np.max(dev), 1e-300)
    fit = fit_magnitude(omega, np.maximum(dev, floor), weight_order)
    W = fit.sys
    Wm = np.abs(freqresp(W, omega)[:, 0, 0])
    factor = float(max(np.max(margin * dev / Wm), 1.0))
    W = control.ss(W.A, W.B, W.C * factor, W.D * factor)
    Wm = Wm * factor
    if kind == "input":
        unc = input_multiplicative(nominal, W)
    elif kind == "output":
        unc = output_multiplicative(nominal, W)
    elif kind == "inverse_input":
        unc = inverse_input_multiplicative(nominal, W)
    else:
        unc = additive(nominal, W)
    return UcoverResult(nominal, W, omega, dev, Wm, kind, unc, factor)
