"""Structured singular value (mu) bounds, MATLAB ``mussv`` semantics.

Who does what
-------------
* **cvxpy + Clarabel** solve the semidefinite programs of the LMI bisection
  (``method="sdp"``, and the fallback of ``method="lmi"``; each bisection step is one
  small SDP; the problem is compiled once per call with cvxpy ``Parameter`` objects
  and re-solved).  **Clarabel** (called directly, no cvxpy compile) solves the small
  dual SDP that certifies the smooth bound's tolerance.
* **numpy / scipy** do the linear algebra (``eig``, ``svd``, ``eigh``, Cholesky),
  the root finding (``scipy.optimize.brentq``) and the local search of the lower
  bound (``scipy.optimize.minimize``, Nelder-Mead).
* **python-control** is only used to read frequency responses
  (``FrequencyResponseData``) and to evaluate LTI systems on a grid.
* **Our own code**: everything else -- input handling; Osborne balancing of the
  block-norm matrix (initial D); the smooth D(-G) bound (:class:`_SmoothDG`: exact
  gradients of a log-sum-exp smoothing of ``lambda_max`` minimised by a small dense
  BFGS along a ladder of smoothing levels, warm-started from the previous frequency)
  and its dual certificate; assembly of the D(-G) LMI (Hermitian blocks in a
  real symmetric embedding, normalisation ``trace D = m``) and its bisection, where
  every SDP answer is turned into a certificate recomputed in extended precision;
  the lower-bound search and the construction/verification of ``Delta``:

  1. power iterations (Packard-Doyle fixed-point form for complex scalars and full,
     also rectangular, blocks; real scalars get a projected-gradient step on the
     eigenvalue in the style of Young-Doyle's mixed power iteration) from several
     starts, plus the structured identity and the sign vertices of the real
     parameters; every candidate direction ``Q`` is *certified*: complex case
     ``Delta = e^{-j arg lambda} Q / |lambda|``; real case: Gauss-Newton on ``q`` until
     an eigenvalue of ``M Q`` is exactly real; mixed case: smallest ``a`` (grid +
     ``brentq``) with ``det(I - M a (Q_r + e^{j theta} Q_c)) = 0``;
  2. only where the gap to the upper bound stays above ``10 tol``: Nelder-Mead on
     the block parameters; for mixed structures a Nelder-Mead search over the real
     parameters ``delta_r`` with the complex blocks solved exactly (one block) or by
     power iteration on ``F(delta_r) = M_CC + M_CR Dr (I - M_RR Dr)^{-1} M_RC``; for
     non-repeated real scalars (<= 6) an exhaustive search on the 2-faces of the
     cube (``det(I - M diag(d))`` is affine in each ``d_i``).

Note: ``avis_design.robust.mussv`` (the package attribute) is the function; the
module is ``importlib.import_module("avis_design.robust.mussv")``.

Conventions
-----------
Block structures follow MATLAB's ``blk`` (see :mod:`avis_design.robust.blocks`):
``[-r, 0]`` repeated real scalar, ``[r, 0]`` repeated complex scalar, ``[r, c]``
full ``r x c`` complex block; ``Delta`` is ``sum(r) x sum(c)`` and ``M`` is
``sum(c) x sum(r)``.  ``mu(M) = 1 / min{sigma_max(Delta): Delta structured,
det(I - M Delta) = 0}``.

Upper bound certificate (MATLAB ``VLmi`` form, ``Dr``/``Dc``/``Gcr``):

    M^H D_left M + j (G M - M^H G^H) - upper^2 D_right  <=  0,

``D_left`` (``n x n``) and ``D_right`` (``m x m``) positive definite, commuting with
the structure, ``G`` (``m x n``) Hermitian blocks on real blocks only (``G = 0``
without real blocks).  For ``G = 0`` this is
``sigma_max(D_left^{1/2} M D_right^{-1/2}) <= upper``.  The reported ``upper`` is
*recomputed* from the returned ``D``/``G`` (smallest ``beta`` satisfying the
inequality, a Hermitian eigenvalue problem), so it is a valid bound whatever the
solver accuracy.

Upper bound method (``method="lmi"``, the default).  The smooth bound
(:func:`_smooth_upper`) minimises ``lambda_max(N^H N + j(Gh N - N^H Gh^H))`` over the
scalings (``N = T_L M T_R^{-1}``, ``D = T^H T``, ``G = T_R^H Gh T_L``) starting from the
better of the Osborne scaling and the previous frequency's ``(D, G)``.  Its tolerance
is *certified by duality*: any ``W >= 0`` whose G terms vanish, ``tr(W j(G M - M^H G^H))
= 0`` for all admissible ``G``, gives ``best D(-G) bound^2 >= min_i tr_i(M W M^H) /
tr_i(W)`` (generalised eigenvalue for repeated scalars), because ``tr(W (M^H D_L M +
j(GM - M^H G^H) - b^2 D_R)) <= 0`` for every feasible ``(D, G, b)``.  ``W`` is built
from the top eigenvectors (smoothing weights, then a small SDP for the weights).
The dual bound is reported in ``info["dual"]``; where it (or the lower bound on mu)
is not within ``tol`` of the smooth bound, the LMI bisection runs from the bracket
``[max(lower, dual), smooth bound]`` (``info["lmi_fallbacks"]`` counts these points).
For real blocks the G terms of ``W`` vanish to the SDP solver's tolerance (checked
to ``1e-8`` relative), so there the dual bound is exact only to that tolerance;
the *upper bound itself* is always the recomputed certificate above.

Lower bound certificate: ``delta`` is structured, ``sigma_max(delta) = 1/lower``
and ``I - M delta`` is singular (``delta_residual`` = its smallest singular value,
relative to ``1 + ||M delta||``, is checked to be below ``1e-7``).

Scale: mu is homogeneous, ``mu(c M) = |c| mu(M)``.  A point whose largest entry lies
outside ``[2^-30, 2^30]`` is computed for ``M / c`` with ``c`` a power of two (exact in
floating point) and the bounds, ``G`` and ``delta`` are scaled back; ``D`` is unchanged.

Arguments are checked on entry (:mod:`avis_design.validate`): ``M`` finite (entries
``max(|Re|, |Im|)`` in ``[1e-300, 1e300]`` or exactly zero, so the scaled-back bounds stay
finite), frequencies finite and >= 0, ``blk`` a valid structure of ``M``'s shape, ``tol``
in (0, 0.5], integer ``n_starts``/``seed``, bool flags; a bad argument raises
:class:`~avis_design.validate.InputError` naming it.
"""
from __future__ import annotations

import itertools
import warnings
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
import scipy.optimize as sopt

from avis_design import validate as _v
from avis_design.validate import InputError

from .blocks import BlockStructure

__all__ = ["MuResult", "mussv", "mu_plot", "robust_stability_margin"]

_RESID_TOL = 1e-7
_FACE_SEARCH_MAX = 6  # exhaustive 2-face search for <= this many real scalars
_KAPPA = 1e6  # bound on |G| (after preconditioning) in the LMI normalisation
_LOW_FLOOR = 1e-8  # lower bounds below this fraction of sigma_max(M) are reported as 0
_D_FLOOR = 1e-7  # D_right >= _D_FLOOR I and trace(D_right) = m (after preconditioning)
_M_MAX, _M_MIN = 1e300, 1e-300  # accepted range of max |M| per point (or exactly 0)
_SCALE_FREE = 30  # points with max |M| in [2^-30, 2^30] are computed unscaled


# =========================================================================== result
@dataclass
class MuResult:
    """Bounds on mu over a frequency grid (length ``nw``; ``nw = 1`` for one matrix).

    Attributes
    ----------
    upper, lower : ndarray (nw,)
        ``lower <= mu <= upper`` at each point.
    D_left, D_right : ndarray (nw, n, n), (nw, m, m)
        Scalings certifying ``upper`` (LMI form, see module docstring).
    G : ndarray (nw, m, n) or None
        Mixed-mu G scaling; ``None`` when the structure has no real block.
    delta : ndarray (nw, sum r, sum c)
        Structured perturbation with ``sigma_max = 1/lower`` and ``I - M delta``
        singular.  NaN where ``lower == 0`` (no destabilising perturbation found).
    delta_residual : ndarray (nw,)
        ``sigma_min(I - M delta) / (1 + ||M delta||)`` (NaN where ``lower == 0``).
    omega : ndarray (nw,) or None
        Frequencies (rad/s) when known (FRD / LTI input or ``omega=`` given).
    """

    upper: np.ndarray
    lower: np.ndarray
    D_left: np.ndarray
    D_right: np.ndarray
    G: Optional[np.ndarray]
    delta: np.ndarray
    delta_residual: np.ndarray
    blk: BlockStructure
    method: str
    omega: Optional[np.ndarray] = None
    info: dict = field(default_factory=dict)

    @property
    def D(self) -> tuple[np.ndarray, np.ndarray]:
        """``(D_left, D_right)``."""
        return self.D_left, self.D_right

    @property
    def bounds(self) -> np.ndarray:
        """``(nw, 2)`` array ``[upper, lower]`` like MATLAB's ``bounds``."""
        return np.column_stack([self.upper, self.lower])

    def __len__(self) -> int:
        return len(self.upper)


# ==================================================================== input handling
def _omega(omega, name="omega"):
    return _v.frequencies(omega, name, allow_zero=True, increasing=False)


def _coerce(M, omega):
    """Return (Ms (nw,n,m) complex, omega or None); InputError naming ``M``/``omega``."""
    try:  # python-control is a project dependency (FRD / LTI inputs)
        import control as ct
    except ImportError:  # pragma: no cover
        ct = None
    if ct is not None and isinstance(M, ct.FrequencyResponseData):
        data = _v.array(M.frdata, "M (frequency response data)", ndim=(1, 3), complex_ok=True)
        if data.ndim == 1:
            data = data.reshape(1, 1, -1)
        w = _omega(np.asarray(M.omega, dtype=float).ravel(), "M.omega")
        A = np.moveaxis(data.astype(complex), -1, 0).copy()
    elif ct is not None and isinstance(M, ct.LTI):
        if omega is None:
            raise InputError("omega: an LTI system M needs omega= (frequency grid, rad/s)", "omega")
        w = _omega(omega)
        Ms = _v.lti(M, "M", max_abs=_M_MAX)
        fr = ct.frequency_response(Ms, w)
        data = np.asarray(fr.frdata, dtype=complex)
        data = data.reshape(Ms.noutputs, Ms.ninputs, -1)
        A = np.moveaxis(data, -1, 0).copy()
        if not np.all(np.isfinite(A)):
            raise InputError("M: the frequency response is not finite on omega (a pole on the grid?)", "M")
    else:
        if isinstance(M, (str, bytes)) or np.asarray(M).dtype == object:
            raise InputError("M: must be a numeric array, a FrequencyResponseData or an LTI system", "M")
        A = _v.array(M, "M", ndim=(0, 2, 3), complex_ok=True).astype(complex)
        if A.ndim == 0:
            A = A.reshape(1, 1, 1)
        elif A.ndim == 2:
            A = A[None]
        w = None if omega is None else _omega(omega)
        if w is not None and len(w) != A.shape[0]:
            raise InputError(f"omega: has {len(w)} points but M has {A.shape[0]}", "omega")
    if A.shape[0] == 0:
        raise InputError("M: no frequency points", "M")
    big = _max_abs(A)
    if np.any(big > _M_MAX) or np.any((big > 0) & (big < _M_MIN)):
        k = int(np.flatnonzero((big > _M_MAX) | ((big > 0) & (big < _M_MIN)))[0])
        raise InputError(f"M: largest entry at point {k} is {big[k]:.3g}, outside [{_M_MIN:g}, {_M_MAX:g}] "
                         "(the bounds would overflow); mu(c M) = |c| mu(M): rescale M", "M")
    return A, w


def _max_abs(A):
    """Per point ``max(|Re|, |Im|)`` (no overflow in ``abs``)."""
    return np.maximum(np.abs(A.real).max(axis=(1, 2), initial=0.0), np.abs(A.imag).max(axis=(1, 2), initial=0.0))


def _scale_of(Mk) -> float:
    """Power of two ``c`` with ``max |M / c|`` in [0.5, 1), or 1 when no scaling is needed."""
    big = float(_max_abs(Mk[None])[0])
    if big == 0.0 or 2.0 ** -_SCALE_FREE <= big <= 2.0 ** _SCALE_FREE:
        return 1.0
    return float(np.ldexp(1.0, int(np.frexp(big)[1])))


# ====================================================================== upper bound
def _upper_certificate(M, DL, DR, G=None):
    """Smallest beta >= 0 with M^H DL M + j(G M - M^H G^H) <= beta^2 DR (inf if DR not PD).

    Computed in diagonally equilibrated coordinates (``t = sqrt(diag DL)``,
    ``s = sqrt(diag DR)``, ``N = T M S^{-1}``).  Near-optimal scalings can be
    nearly singular (rank-one M), and then the D and G terms are large and cancel:
    the quadratic form is therefore accumulated in extended precision
    (``numpy.longdouble``) and the result is padded by a rounding-error bound, so
    the returned value is a bound for the stored (double) M, D, G.
    """
    t2 = np.real(np.diag(DL))
    s2 = np.real(np.diag(DR))
    if not (np.all(t2 > 0) and np.all(s2 > 0)):
        return np.inf
    ld, cld = np.longdouble, np.clongdouble
    tl, sl = np.sqrt(t2.astype(ld)), np.sqrt(s2.astype(ld))
    Nl = (tl[:, None] * M.astype(cld)) / sl[None, :]
    RLl = DL.astype(cld) / np.outer(tl, tl)
    RLl = 0.5 * (RLl + RLl.conj().T)
    Al = Nl.conj().T @ RLl @ Nl
    aN = np.abs(Nl).astype(float)
    E = aN.T @ np.abs(RLl).astype(float) @ aN  # entrywise size of the summands
    if G is not None:
        Ghl = G.astype(cld) / np.outer(sl, tl)
        GN = Ghl @ Nl
        Al = Al + 1j * (GN - GN.conj().T)
        E = E + 2 * np.abs(Ghl).astype(float) @ aN
    A = (0.5 * (Al + Al.conj().T)).astype(complex)
    RR = (DR.astype(cld) / np.outer(sl, sl)).astype(complex)
    RR = 0.5 * (RR + RR.conj().T)
    try:
        L = np.linalg.cholesky(RR)
    except np.linalg.LinAlgError:
        return np.inf
    lmin = np.linalg.eigvalsh(RR)[0]
    if not lmin > 0:
        return np.inf
    X = np.linalg.solve(L, A)  # (numpy: much faster than scipy's triangular solve here)
    X = np.linalg.solve(L, X.conj().T).conj().T
    X = 0.5 * (X + X.conj().T)
    lam = np.linalg.eigvalsh(X)[-1]
    # rounding: extended-precision accumulation of A, then double-precision
    # rounding of A, Cholesky solves and the eigenvalue
    k = M.shape[0] + M.shape[1] + 2
    eps_l, eps_d = float(np.finfo(ld).eps), float(np.finfo(float).eps)
    pad = (4 * k * eps_l * np.linalg.norm(E, 2) / lmin
           + 8 * k * eps_d * (np.linalg.norm(X, 2) + np.linalg.norm(A, 2) / lmin))
    return float(np.sqrt(max(lam + pad, 0.0)))


def _osborne(M, bs: BlockStructure, iters: int = 200):
    """Osborne balancing of the matrix of block Frobenius norms.

    Returns ``(DL, DR, s)`` with ``s`` the per-block scale (``D_i = s_i^2 I``).
    """
    K = bs.n_blocks
    A = np.empty((K, K))
    for i in range(K):
        for j in range(K):
            A[i, j] = np.linalg.norm(M[bs.m_rows(i), bs.m_cols(j)])
    np.fill_diagonal(A, 0.0)
    s = np.ones(K)
    if K > 1:
        for _ in range(iters):
            change = 0.0
            for i in range(K):
                B = A * np.outer(s, 1.0 / s)
                r = np.linalg.norm(B[i, :])
                c = np.linalg.norm(B[:, i])
                if r <= 0 or c <= 0:
                    continue
                f = np.clip(np.sqrt(c / r), 1e-2, 1e2)
                s[i] *= f
                change = max(change, abs(np.log(f)))
            s = np.clip(s / np.exp(np.mean(np.log(s))), 1e-6, 1e6)
            if change < 1e-8:
                break
    DL, DR = bs.d_scalings([si**2 for si in s])
    return DL, DR, s


def _herm_basis(r: int):
    """Real basis of r x r Hermitian matrices (r^2 elements)."""
    out = []
    for k in range(r):
        E = np.zeros((r, r), complex)
        E[k, k] = 1
        out.append(E)
    for k in range(r):
        for l in range(k + 1, r):
            E = np.zeros((r, r), complex)
            E[k, l] = E[l, k] = 1
            out.append(E)
            F = np.zeros((r, r), complex)
            F[k, l], F[l, k] = 1j, -1j
            out.append(F)
    return out


def _realify(H):
    """Real symmetric embedding [[Re, -Im], [Im, Re]] of a Hermitian matrix."""
    return np.block([[H.real, -H.imag], [H.imag, H.real]])


class _DGLmi:
    """Compiled cvxpy problem: min t s.t. sum_k x_k (C_k - beta^2 B_k) <= t I.

    Normalisation: ``trace(D_right) = m``, ``D_right >= _D_FLOOR I``, ``|G| <=
    _KAPPA`` (on the Osborne-preconditioned matrix); ``t < 0`` means beta is
    feasible.  The floor bounds the spread of D, hence the rounding error of the
    certificate (see :func:`_upper_certificate`).

    ``x`` parametrises the D blocks (and G blocks for real blocks); ``C_k`` depend on M
    and are cvxpy Parameters, so the problem is compiled once per block structure.
    """

    def __init__(self, bs: BlockStructure, use_g: bool):
        import cvxpy as cp

        self.bs = bs
        n, m = bs.m_shape
        self.n, self.m = n, m
        dl, dr, gg = [], [], []
        greal = []  # (block index, basis matrix) of G variables
        for i, b in enumerate(bs.blocks):
            if b.kind == "full":
                DL = np.zeros((n, n), complex)
                DR = np.zeros((m, m), complex)
                DL[bs.m_rows(i), bs.m_rows(i)] = np.eye(b.cols)
                DR[bs.m_cols(i), bs.m_cols(i)] = np.eye(b.rows)
                dl.append(DL)
                dr.append(DR)
            else:
                for H in _herm_basis(b.rows):
                    DL = np.zeros((n, n), complex)
                    DR = np.zeros((m, m), complex)
                    DL[bs.m_rows(i), bs.m_rows(i)] = H
                    DR[bs.m_cols(i), bs.m_cols(i)] = H
                    dl.append(DL)
                    dr.append(DR)
        self.nd = len(dl)
        if use_g:
            for i in bs.real_indices:
                for H in _herm_basis(bs.blocks[i].rows):
                    G = np.zeros((m, n), complex)
                    G[bs.m_cols(i), bs.m_rows(i)] = H
                    gg.append(G)
                    greal.append((i, H))
        self.ng = len(gg)
        self.dl, self.dr, self.gg = dl, dr, gg
        K = self.nd + self.ng
        N = 2 * m
        Bmat = np.zeros((N * N, K))
        for k in range(self.nd):
            Bmat[:, k] = _realify(dr[k]).ravel(order="F")
        self.x = cp.Variable(K)
        self.t = cp.Variable()
        self.P = cp.Parameter((N * N, K))
        self.beta2 = cp.Parameter(nonneg=True)
        L = cp.reshape(self.P @ self.x - self.beta2 * (Bmat @ self.x), (N, N), order="F")
        cons = []
        Dmat = Bmat[:, : self.nd]
        DRx = cp.reshape(Dmat @ self.x[: self.nd], (N, N), order="F")
        DRs = 0.5 * (DRx + DRx.T)
        cons += [DRs >> _D_FLOOR * np.eye(N), cp.trace(DRs) == N]
        if self.ng:
            p = sum(bs.blocks[i].rows for i in bs.real_indices)
            off, offs = 0, {}
            for i in bs.real_indices:
                offs[i] = off
                off += bs.blocks[i].rows
            Gm = np.zeros((4 * p * p, self.ng))
            for k, (i, H) in enumerate(greal):
                GB = np.zeros((p, p), complex)
                r = bs.blocks[i].rows
                GB[offs[i]: offs[i] + r, offs[i]: offs[i] + r] = H
                Gm[:, k] = _realify(GB).ravel(order="F")
            Gx = cp.reshape(Gm @ self.x[self.nd:], (2 * p, 2 * p), order="F")
            Gs = 0.5 * (Gx + Gx.T)
            cons += [Gs << _KAPPA * np.eye(2 * p), Gs >> -_KAPPA * np.eye(2 * p)]
        cons.append(0.5 * (L + L.T) << self.t * np.eye(N))
        self.prob = cp.Problem(cp.Minimize(self.t), cons)

    def set_matrix(self, M):
        Mh = M.conj().T
        cols = []
        for k in range(self.nd):
            cols.append(_realify(Mh @ self.dl[k] @ M).ravel(order="F"))
        for k in range(self.ng):
            GM = self.gg[k] @ M
            cols.append(_realify(1j * (GM - GM.conj().T)).ravel(order="F"))
        self.P.value = np.column_stack(cols)

    def solve(self, beta):
        self.beta2.value = float(beta) ** 2
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                self.prob.solve(solver="CLARABEL")
        except (KeyboardInterrupt, SystemExit):
            raise
        except BaseException:  # solver failure (Clarabel panics are BaseException): "no information"
            return None
        if self.x.value is None or self.prob.status not in ("optimal", "optimal_inaccurate"):
            return None
        x = np.asarray(self.x.value)
        DL = sum(x[k] * self.dl[k] for k in range(self.nd))
        DR = sum(x[k] * self.dr[k] for k in range(self.nd))
        G = None
        if self.ng:
            G = sum(x[self.nd + k] * self.gg[k] for k in range(self.ng))
        return DL, DR, G


def _lmi_upper(M, bs, lmi: _DGLmi, DL0, DR0, beta0, lower, tol, maxit=60):
    """Bisection on beta with certificates; works on the Osborne-preconditioned matrix."""
    n, m = bs.m_shape
    SL = np.sqrt(np.real(np.diag(DL0)))
    SR = np.sqrt(np.real(np.diag(DR0)))
    Mt = (SL[:, None] * M / SR[None, :]) / beta0
    lmi.set_matrix(Mt)
    lo = max(lower / beta0, 0.0)
    hi = 1.0
    best = (np.eye(n, dtype=complex), np.eye(m, dtype=complex), None)
    nsolve = 0
    for _ in range(maxit):
        if hi - lo <= tol * hi or hi <= 1e-12:
            break
        b = 0.5 * (lo + hi)
        sol = lmi.solve(b)
        nsolve += 1
        if sol is None:
            lo = b  # no information; be conservative for optimality (not validity)
            continue
        DLt, DRt, Gt = sol
        bc = _upper_certificate(Mt, DLt, DRt, Gt)
        if bc < hi:
            hi, best = bc, (DLt, DRt, Gt)
        if not bc <= b * (1 + 1e-9):
            lo = b
    DLt, DRt, Gt = best
    DL = SL[:, None] * DLt * SL[None, :]
    DR = SR[:, None] * DRt * SR[None, :]
    G = None if Gt is None else beta0 * (SR[:, None] * Gt * SL[None, :])
    return DL, DR, G, nsolve


# ============================================================ smooth D(-G) bound
_P_STAGES = (8.0, 64.0, 512.0, 4096.0, 32768.0, 262144.0)  # smoothing ladder (relative)
_X_MAX = 15.0  # |log-scaling| (and |T entries| <= e^15) bound of the smooth search
_K_DUAL = 8  # at most this many top eigenvectors in the dual SDP
_W_KEEP = 1e-13  # eigenvectors with a smoothing weight below this are dropped


def _bfgs(fg, x0, H0=None, maxiter=200, gtol=1e-12, ftol=0.0, max_fev=400):
    """Dense BFGS with Armijo backtracking for the small smooth D(-G) problems.

    ``fg(x) -> (f, grad)``.  (Our own loop: for a few dozen variables it avoids the
    per-iteration overhead of the compiled L-BFGS-B driver.)  Returns ``(x, f, H,
    nfev)`` with ``H`` the inverse-Hessian estimate (a warm start for the next call).
    """
    x = np.asarray(x0, float).copy()
    f, g = fg(x)
    nfev = 1
    d_ = x.size
    H = np.eye(d_) if H0 is None else H0.copy()
    fresh = H0 is None
    small = 0
    for _ in range(maxiter):
        if not np.isfinite(f) or np.max(np.abs(g), initial=0.0) <= gtol or nfev >= max_fev:
            break
        d = -H @ g
        gd = g @ d
        if not gd < 0:
            H, fresh = np.eye(d_), True
            d, gd = -g, -(g @ g)
        a, ok = 1.0, False
        for nb in range(30):
            xn = x + a * d
            fn, gn = fg(xn)
            nfev += 1
            if np.isfinite(fn) and fn <= f + 1e-4 * a * gd:
                ok = True
                break
            # quadratic interpolation of the step, safeguarded to [0.05, 0.5] a
            den = 2.0 * (fn - f - a * gd) if np.isfinite(fn) else 0.0
            a = a * min(max(-gd * a / den, 0.05), 0.5) if den > 0 else 0.3 * a
        if not ok:
            break
        if nb > 3:  # poor model: restart the inverse Hessian from a scaled identity
            fresh = True
        sv, yv = xn - x, gn - g
        sy = sv @ yv
        df = f - fn
        x, f, g = xn, fn, gn
        if sy > 1e-12 * np.linalg.norm(sv) * np.linalg.norm(yv):
            if fresh:
                H = (sy / (yv @ yv)) * np.eye(d_)
                fresh = False
            rho = 1.0 / sy
            Hy = H @ yv
            H = H - rho * (np.outer(sv, Hy) + np.outer(Hy, sv)) + (rho * rho * (yv @ Hy) + rho) * np.outer(sv, sv)
        if df <= 1e-15 * max(abs(f), 1e-300) and a < 1e-6:
            break
        small = small + 1 if (df <= ftol and a == 1.0) else 0
        if small >= 2:
            break
    return x, f, H, nfev


def _svec(S):
    """Clarabel's ``PSDTriangleConeT`` vectorisation: upper triangle by columns,
    off-diagonal entries times sqrt(2)."""
    iu = np.triu_indices(S.shape[0])
    # column-wise upper triangle: order by (col, row)
    order = np.lexsort((iu[0], iu[1]))
    r, c = iu[0][order], iu[1][order]
    return S[r, c] * np.where(r == c, 1.0, np.sqrt(2.0))


class _SmoothDG:
    """Smooth minimisation of the D(-G) bound over scalings ``T`` and a G scaling.

    Parametrisation: ``D = T^H T`` with ``T_i = exp(x_i) I`` for full blocks and
    non-repeated scalars, ``T_i`` a general complex ``r x r`` matrix for repeated
    scalars; ``N = T_L M T_R^{-1}`` and a block-diagonal Hermitian ``Gh`` (``m x n``,
    non-zero on the real blocks only) give

        H(theta) = N^H N + j (Gh N - N^H Gh^H),   upper^2 = lambda_max(H),

    which is the LMI of the module docstring after the congruence with ``T_R``
    (``D_left = T_L^H T_L``, ``D_right = T_R^H T_R``, ``G = T_R^H Gh T_L``).  The
    nonsmooth ``lambda_max`` is replaced by ``f_p = lambda_1 + (s/p) log sum_j
    exp(p (lambda_j - lambda_1) / s)`` (``s`` the stage's ``lambda_1``; ``f_p -
    lambda_max`` lies in ``[0, s log(m) / p]``) whose gradient is exact:
    ``d lambda_j = v_j^H dH v_j`` with ``dN = K_L N - N K_R``, ``K = dT T^{-1}``.
    """

    def __init__(self, bs: BlockStructure, use_g: bool):
        self.bs = bs
        self.n, self.m = bs.m_shape
        self.dpar = []  # (kind, i, rows, cols, offset, r)
        off = 0
        for i, b in enumerate(bs.blocks):
            if b.kind == "full" or b.rows == 1:
                self.dpar.append(("s", i, bs.m_rows(i), bs.m_cols(i), off, 1))
                off += 1
            else:
                self.dpar.append(("T", i, bs.m_rows(i), bs.m_cols(i), off, b.rows))
                off += 2 * b.rows * b.rows
        self.nd = off
        self.gpar = []  # (i, rows, cols, offset, r, basis)
        if use_g:
            for i in bs.real_indices:
                r = bs.blocks[i].rows
                basis = _herm_basis(r)
                self.gpar.append((i, bs.m_rows(i), bs.m_cols(i), off, r, basis))
                off += len(basis)
        self.size = off
        self._xcap = np.full(self.nd, _X_MAX)
        for kind, i, _, _, o, r in self.dpar:
            if kind == "T":
                self._xcap[o: o + 2 * r * r] = np.exp(_X_MAX)
        self.all_scalar = all(d[0] == "s" for d in self.dpar)
        # vectorised gradient of the scalar-D blocks and of the non-repeated real G blocks
        sd = [d for d in self.dpar if d[0] == "s"]
        self.s_off = np.array([d[4] for d in sd], int)
        self.P_row = np.zeros((len(sd), self.n))
        self.P_col = np.zeros((len(sd), self.m))
        for k, d in enumerate(sd):
            self.P_row[k, d[2]] = 1.0
            self.P_col[k, d[3]] = 1.0
        g1 = [g for g in self.gpar if g[4] == 1]
        self.g1_off = np.array([g[3] for g in g1], int)
        self.g1_row = np.array([g[1].start for g in g1], int)
        self.g1_col = np.array([g[2].start for g in g1], int)
        rows_of = np.zeros(self.n, int)
        cols_of = np.zeros(self.m, int)
        for k, (_, i, rs, cs, _, _) in enumerate(self.dpar):
            rows_of[rs], cols_of[cs] = k, k
        self.rows_of, self.cols_of = rows_of, cols_of
        self.M = None

    # ----------------------------------------------------------- parameters
    def theta0(self, s):
        """Parameters of ``D_i = s_i^2 I``, ``G = 0``."""
        th = np.zeros(self.size)
        for kind, i, _, _, off, r in self.dpar:
            if kind == "s":
                th[off] = np.log(s[i])
            else:
                th[off: off + r * r] = (s[i] * np.eye(r)).ravel()
        return th

    def admissible(self, th):
        """Scalings within ``exp(+-_X_MAX)`` (beyond, the evaluation reports inf)."""
        return bool(np.all(np.abs(th[: self.nd]) <= self._xcap))

    def _blocks(self, th):
        """Per D block: scalar ``t`` or matrix ``T``."""
        out = []
        for kind, i, _, _, off, r in self.dpar:
            if kind == "s":
                out.append(np.exp(th[off]))
            else:
                out.append(th[off: off + r * r].reshape(r, r) + 1j * th[off + r * r: off + 2 * r * r].reshape(r, r))
        return out

    def _gh(self, th):
        Gh = np.zeros((self.m, self.n), complex)
        for i, rs, cs, off, r, basis in self.gpar:
            h = th[off: off + len(basis)]
            Gh[cs, rs] = h[0] if r == 1 else sum(hk * Hk for hk, Hk in zip(h, basis))
        return Gh

    def scaled(self, th, M=None):
        """``(N, Gh, Tinv)``; ``Tinv`` holds the inverse of each matrix block."""
        M = self.M if M is None else M
        tb = self._blocks(th)
        if self.all_scalar:
            t = np.array(tb)
            N = (t[self.rows_of][:, None] * M) / t[self.cols_of][None, :]
            return N, (self._gh(th) if self.gpar else None), tb
        TL = np.zeros((self.n, self.n), complex)
        TRi = np.zeros((self.m, self.m), complex)
        inv = []
        for (kind, i, rs, cs, _, r), T in zip(self.dpar, tb):
            if kind == "s":
                TL[rs, rs] = T * np.eye(rs.stop - rs.start)
                TRi[cs, cs] = np.eye(cs.stop - cs.start) / T
                inv.append(1.0 / T)
            else:
                Ti = np.linalg.inv(T)
                TL[rs, rs], TRi[cs, cs] = T, Ti
                inv.append(Ti)
        N = TL @ M @ TRi
        return N, (self._gh(th) if self.gpar else None), inv

    def certificate(self, th, beta0):
        """``(D_left, D_right, G)`` of the original (unnormalised) problem."""
        tb = self._blocks(th)
        pieces = [T * T if k[0] == "s" else T.conj().T @ T for k, T in zip(self.dpar, tb)]
        DL, DR = self.bs.d_scalings(pieces)
        G = None
        if self.gpar:
            Gh = self._gh(th)
            TL = np.zeros((self.n, self.n), complex)
            TR = np.zeros((self.m, self.m), complex)
            for (kind, i, rs, cs, _, r), T in zip(self.dpar, tb):
                TL[rs, rs] = T * np.eye(rs.stop - rs.start) if kind == "s" else T
                TR[cs, cs] = T * np.eye(cs.stop - cs.start) if kind == "s" else T
            G = beta0 * (TR.conj().T @ Gh @ TL)
        return DL, DR, G

    # ------------------------------------------------------------- function
    def hmat(self, th):
        N, Gh, inv = self.scaled(th)
        H = N.conj().T @ N
        if Gh is not None:
            GN = Gh @ N
            H = H + 1j * (GN - GN.conj().T)
        return 0.5 * (H + H.conj().T), N, Gh, inv

    def lam_max(self, th):
        if not self.admissible(th):
            return np.inf
        try:
            return float(np.linalg.eigvalsh(self.hmat(th)[0])[-1])
        except (np.linalg.LinAlgError, ValueError):
            return np.inf

    def fun(self, th, p, s):
        """``(f_p, grad)`` and, as attribute ``last``, the eigen data."""
        if not self.admissible(th):
            return np.inf, np.zeros(self.size)
        try:
            H, N, Gh, inv = self.hmat(th)
            lam, V = np.linalg.eigh(H)
        except (np.linalg.LinAlgError, ValueError):
            return np.inf, np.zeros(self.size)
        if not np.all(np.isfinite(lam)):
            return np.inf, np.zeros(self.size)
        l1 = lam[-1]
        e = np.exp((p / s) * (lam - l1))
        se = e.sum()
        keep = e > _W_KEEP * se
        w = e[keep] / se
        f = l1 + (s / p) * np.log(se)
        Vk = V[:, keep]
        self.last = (lam, V, N, Gh, inv)
        return f, self._grad(Vk, w, N, Gh, inv)

    def _grad(self, Vk, w, N, Gh, inv):
        """Gradient of ``sum_j w_j lambda_j`` (eigenvectors ``Vk``)."""
        g = np.zeros(self.size)
        Y = N @ Vk
        Z = N.conj().T @ Y
        if Gh is not None:
            Wv = Gh.conj().T @ Vk
            Q = N.conj().T @ Wv
            rl = (np.abs(Y) ** 2 - np.imag(Wv.conj() * Y)) @ w
            rc = (np.real(Z.conj() * Vk) - np.imag(Q.conj() * Vk)) @ w
        else:
            rl = (np.abs(Y) ** 2) @ w
            rc = np.real(Z.conj() * Vk) @ w
        g[self.s_off] = 2.0 * (self.P_row @ rl - self.P_col @ rc)
        for (kind, i, rs, cs, off, r), Ti in zip(self.dpar, inv):
            if kind == "T":
                Yw = Y[rs] * w
                C = Yw @ Y[rs].conj().T - (Vk[cs] * w) @ Z[cs].conj().T
                if Gh is not None:
                    C = C + 1j * (Yw @ Wv[rs].conj().T - (Vk[cs] * w) @ Q[cs].conj().T)
                Gam = (Ti @ C).T
                g[off: off + r * r] = 2.0 * Gam.real.ravel()
                g[off + r * r: off + 2 * r * r] = -2.0 * Gam.imag.ravel()
        if len(self.g1_off):
            # 2 Re(j sum_j w_j y_row conj(v_col)) = -2 Im(...)
            g[self.g1_off] = -2.0 * np.imag((Y[self.g1_row] * Vk[self.g1_col].conj()) @ w)
        for i, rs, cs, off, r, basis in self.gpar:
            if r > 1:
                X = 1j * ((Y[rs] * w) @ Vk[cs].conj().T)
                S = X + X.conj().T
                g[off: off + len(basis)] = [np.real(np.sum(Hk.T * S)) for Hk in basis]
        return g

    # ----------------------------------------------------------------- dual
    def dual_bound(self, target=None):
        """Lower bound on ``min lambda_max(H)`` over all scalings (normalised units).

        From the last evaluation's eigenvectors: ``W = T_R^{-1} V diag(w) V^H T_R^{-H}``
        (``w >= 0``) satisfies ``tr(W (M^H D_L M + j(G M - M^H G^H) - b D_R)) <= 0``
        for every feasible ``(D, G, b)``; when the G terms of ``W`` vanish, ``b >=
        min_i a_i / b_i`` (per block ``a_i = tr_i(M W M^H)``, ``b_i = tr_i(W)``;
        generalised eigenvalue for repeated scalars).  ``w``: the smoothing weights,
        then ``W = T_R^{-1} V_k Z V_k^H T_R^{-H}`` with ``Z`` from the small SDP of
        :func:`_dual_subspace_sdp` on the top eigenvectors ``V_k``.  The G terms are
        zero to the solver's tolerance only (checked to ``1e-8 lambda_1``), so for
        real blocks the bound is exact up to that tolerance.  Returns the bound or ``0``.
        """
        lam, V, N, Gh, inv = self.last
        l1 = lam[-1]
        best = 0.0
        # candidate eigenvectors: the top cluster
        k = int(np.sum(lam >= l1 - max(0.05 * abs(l1), 1e-300)))
        ng = sum(len(g[5]) for g in self.gpar)
        k = min(max(k, ng + 2, 2), V.shape[1], _K_DUAL)
        Vk = V[:, -k:]
        Y = N @ Vk
        A = np.array([np.sum(np.abs(Y[rs]) ** 2, axis=0) for (_, _, rs, _, _, _) in self.dpar])
        B = np.array([np.sum(np.abs(Vk[cs]) ** 2, axis=0) for (_, _, _, cs, _, _) in self.dpar])
        if self.gpar:
            Gc = self._g_terms(Vk, Y)
        else:
            Gc = np.zeros((0, k))
        # (1) weights of the last smoothing stage
        wt = getattr(self, "last_w", None)
        if wt is not None and len(wt) == len(lam):
            w = wt[-k:]
            if w.sum() > 0:
                w = w / w.sum()
                resid = np.abs(Gc @ w).max(initial=0.0) if Gc.size else 0.0
                if resid <= 1e-10 * max(abs(l1), 1e-300):
                    best = max(best, self._ratio(A, B, w, Vk, Y))
        if target is None or best >= target:
            return best
        Z = _dual_subspace_sdp(self, Vk, Y, Gc, target)
        if Z is not None:
            wz, U = np.linalg.eigh(0.5 * (Z + Z.conj().T))
            wz = np.clip(wz, 0.0, None)
            if wz.sum() > 0:
                wz = wz / wz.sum()
                Vz, Yz = Vk @ U, Y @ U  # W = T_R^{-1} Vz diag(wz) Vz^H T_R^{-H}
                Az = np.array([np.sum(np.abs(Yz[rs]) ** 2, axis=0) for (_, _, rs, _, _, _) in self.dpar])
                Bz = np.array([np.sum(np.abs(Vz[cs]) ** 2, axis=0) for (_, _, _, cs, _, _) in self.dpar])
                Gz = self._g_terms(Vz, Yz) if self.gpar else np.zeros((0, k))
                resid = np.abs(Gz @ wz).max(initial=0.0) if Gz.size else 0.0
                if resid <= 1e-8 * max(abs(l1), 1e-300):
                    best = max(best, self._ratio(Az, Bz, wz, Vz, Yz))
        return best

    def _g_terms(self, Vk, Y):
        """``v_j^H j (G_k N - N^H G_k^H) v_j`` for each G basis element ``k`` and column ``j``."""
        rowsout = []
        for i, rs, cs, off, r, basis in self.gpar:
            # -2 Im(v_c^H G_k y_r) per column
            for Hk in ([np.ones((1, 1))] if r == 1 else basis):
                rowsout.append(-2.0 * np.imag(np.sum(Vk[cs].conj() * (Hk @ Y[rs]), axis=0)))
        return np.array(rowsout)

    def _ratio(self, A, B, w, Vk, Y):
        """``min_i`` of the block ratios (generalised eigenvalue for matrix blocks)."""
        out = np.inf
        for k, (kind, i, rs, cs, off, r) in enumerate(self.dpar):
            if kind == "s":
                b = B[k] @ w
                if b > 0:
                    out = min(out, (A[k] @ w) / b)
            else:
                Ak = (Y[rs] * w) @ Y[rs].conj().T
                Bk = (Vk[cs] * w) @ Vk[cs].conj().T
                Bk = 0.5 * (Bk + Bk.conj().T)
                lb = np.linalg.eigvalsh(Bk)
                if lb[-1] <= 0:
                    continue
                out = min(out, _pencil_min(Ak, Bk))
        return float(max(out, 0.0)) if np.isfinite(out) else 0.0


def _pencil_min(A, B):
    """Largest ``t >= 0`` with ``A - t B >= 0`` (``A``, ``B`` Hermitian PSD, B may be singular).

    ``1 / t = lambda_max(A_r^{-1/2} B_r A_r^{-1/2})`` on the range of ``A`` (0 when ``B``
    reaches outside it), then checked and shrunk until ``lambda_min(A - t B)`` is
    nonnegative up to rounding."""
    A = 0.5 * (A + A.conj().T)
    la, U = np.linalg.eigh(A)
    sc = max(la[-1], np.linalg.norm(B, 2), 1e-300)
    keep = la > 1e-10 * sc
    if not keep.any():
        return 0.0
    Bu = U.conj().T @ B @ U
    if np.linalg.norm(Bu[np.ix_(~keep, ~keep)], 2) > 1e-10 * sc if (~keep).any() else False:
        return 0.0
    ir = 1.0 / np.sqrt(la[keep])
    X = ir[:, None] * Bu[np.ix_(keep, keep)] * ir[None, :]
    lmax = np.linalg.eigvalsh(0.5 * (X + X.conj().T))[-1]
    if lmax <= 0:
        return np.inf
    t = 1.0 / lmax
    for _ in range(60):
        if np.linalg.eigvalsh(A - t * B)[0] >= -1e-12 * sc:
            return float(t)
        t *= 1 - 1e-6
    return 0.0


def _dual_subspace_sdp(sm, Vk, Y, Gc, target):
    """Dual weights ``Z`` (``k x k`` Hermitian, ``Z >= 0``, ``tr Z = 1``) on the top
    eigenvectors ``Vk`` (``Y = N Vk``) maximising ``tau`` subject to

        tr(Z (A_i - t B_i)) >= tau            (blocks with scalar D),
        [Y Z Y^H]_i - t [Vk Z Vk^H]_i >= tau I (repeated scalars),
        tr(Z Gamma_g) = 0                      (each G basis element),

    at ``t = target`` (``A_i = Y_i^H Y_i``, ``B_i = Vk_i^H Vk_i``, ``Gamma_g = Vk^H j(G_g N
    - N^H G_g^H) Vk``).  A small conic problem solved with Clarabel directly (no cvxpy
    compile).  Returns ``Z`` or None.
    """
    import clarabel
    import scipy.sparse as sp

    k = Vk.shape[1]
    basis = _herm_basis(k)
    nb = len(basis)
    rows_zero, b_zero = [[np.trace(E).real for E in basis] + [0.0]], [1.0]
    for i, rs, cs, off, r, gb in sm.gpar:
        for Hk in ([np.ones((1, 1))] if r == 1 else gb):
            X = Vk[cs].conj().T @ (Hk @ Y[rs])
            Gam = 1j * (X - X.conj().T)
            rows_zero.append([np.real(np.sum(E.T * Gam)) for E in basis] + [0.0])
            b_zero.append(0.0)
    rows_nn = []
    psd_blocks = []  # (A block, b block, dim)
    for kind, i, rs, cs, off, r in sm.dpar:
        if kind == "s":
            C = Y[rs].conj().T @ Y[rs] - target * (Vk[cs].conj().T @ Vk[cs])
            rows_nn.append([-np.real(np.sum(E.T * C)) for E in basis] + [1.0])
        else:
            cols = [-_svec(_realify(Y[rs] @ E @ Y[rs].conj().T - target * (Vk[cs] @ E @ Vk[cs].conj().T)))
                    for E in basis]
            cols.append(_svec(_realify(np.eye(r, dtype=complex))))
            psd_blocks.append(np.column_stack(cols))
    cols = [-_svec(_realify(E)) for E in basis] + [np.zeros(len(_svec(np.zeros((2 * k, 2 * k)))))]
    psd_blocks.append(np.column_stack(cols))
    A = np.vstack([np.array(rows_zero)] + ([np.array(rows_nn)] if rows_nn else []) + psd_blocks)
    b = np.concatenate([b_zero, np.zeros(A.shape[0] - len(b_zero))])
    cones = [clarabel.ZeroConeT(len(b_zero))]
    if rows_nn:
        cones.append(clarabel.NonnegativeConeT(len(rows_nn)))
    for kind, i, rs, cs, off, r in sm.dpar:
        if kind != "s":
            cones.append(clarabel.PSDTriangleConeT(2 * r))
    cones.append(clarabel.PSDTriangleConeT(2 * k))
    q = np.zeros(nb + 1)
    q[-1] = -1.0
    st = clarabel.DefaultSettings()
    st.verbose = False
    try:
        solver = clarabel.DefaultSolver(sp.csc_matrix((nb + 1, nb + 1)), q, sp.csc_matrix(A), b, cones, st)
        sol = solver.solve()
    except (KeyboardInterrupt, SystemExit):
        raise
    except BaseException:  # solver failure (a Clarabel panic is a BaseException): no dual
        return None
    if str(sol.status) not in ("Solved", "AlmostSolved"):
        return None
    z = np.asarray(sol.x)[:nb]
    return sum(zb * E for zb, E in zip(z, basis))


def _smooth_upper(M, bs, sm: _SmoothDG, s_osb, beta0, tol, lower=0.0, warm=None, maxiter=200):
    """Smooth D(-G) upper bound on ``M / beta0``.

    Starts from the Osborne scaling ``s_osb`` and, when given, the warm start ``warm``
    (``theta`` of the previous point, G in units of ``beta0``); runs the smoothing
    ladder :data:`_P_STAGES` with BFGS (:func:`_bfgs`, warm-started from stage to stage) and stops once
    the dual bound of :meth:`_SmoothDG.dual_bound` (or ``lower``) is within ``tol`` of
    the bound.  Returns ``(theta, ub, dual, n_evals)`` in units of ``beta0``
    (``ub = sqrt(lambda_max)`` in double precision; the certificate is recomputed by
    the caller).
    """
    sm.M = M / beta0
    starts = [sm.theta0(s_osb)]
    if warm is not None:
        th_w, b_w = warm
        th_w = th_w.copy()
        for i, rs, cs, off, r, basis in sm.gpar:
            th_w[off: off + len(basis)] *= b_w / beta0
        starts.append(th_w)
    vals = [sm.lam_max(t) for t in starts]
    k = int(np.argmin(vals))
    th, lam = starts[k], vals[k]
    if not np.isfinite(lam):
        return starts[0], np.inf, 0.0, len(starts)
    nev = len(starts)
    dual = 0.0
    low = (lower / beta0) ** 2 if lower > 0 else 0.0
    best_th, best_lam = th, lam
    H = None
    for p in _P_STAGES:
        s = max(best_lam, 1e-300)
        x, _, H, nf = _bfgs(lambda t: sm.fun(t, p, s), best_th, H0=H, maxiter=maxiter,
                            gtol=1e-13 * s, ftol=1e-12 * s)
        nev += nf
        lam_new = sm.lam_max(x)
        nev += 1
        if lam_new < best_lam:
            best_th, best_lam = x, lam_new
        # dual bound from the eigen data at best_th with the stage's weights
        f = sm.fun(best_th, p, s)[0]
        nev += 1
        lamv = sm.last[0]
        e = np.exp((p / s) * (lamv - lamv[-1]))
        sm.last_w = e / e.sum()
        target = best_lam * (1 - tol) ** 2
        if low >= target:
            break
        dual = max(dual, sm.dual_bound(target))
        if dual >= target or not np.isfinite(f):
            break
    ub = float(np.sqrt(max(best_lam, 0.0)))
    return best_th, ub, float(np.sqrt(max(dual, 0.0))), nev


# ====================================================================== lower bound
def _unit(v):
    nv = np.linalg.norm(v)
    return v / nv if nv > 0 else v


def _split_real(bs, pieces):
    """(Q_real, Q_complex) matrices from pieces."""
    z = [0.0 if b.is_scalar else np.zeros((b.rows, b.cols)) for b in bs.blocks]
    pr = [pieces[i] if b.is_real else z[i] for i, b in enumerate(bs.blocks)]
    pc = [z[i] if b.is_real else pieces[i] for i, b in enumerate(bs.blocks)]
    return bs.delta(pr), bs.delta(pc)


def _piece_norm(bs, pieces):
    out = 0.0
    for b, p in zip(bs.blocks, pieces):
        out = max(out, abs(p) if b.is_scalar else np.linalg.svd(p, compute_uv=False)[0])
    return out


def _verify(M, Delta):
    X = M @ Delta
    res = np.linalg.svd(np.eye(X.shape[0]) - X, compute_uv=False)[-1]
    return res / (1.0 + np.linalg.norm(X, 2))


def _polish_real(M, bs, pieces, lam_target=None, iters=30):
    """Pure-real structure: Gauss-Newton on q to make an eigenvalue of M Q exactly real.

    Returns (lam_real, pieces) or (0, pieces)."""
    q = np.array([float(np.real(p)) for p in pieces])
    sel = []
    for i in range(bs.n_blocks):
        sel.append((bs.m_cols(i), bs.m_rows(i)))

    def eigs(q):
        Q = bs.delta(list(q))
        w, vr = np.linalg.eig(M @ Q)
        return w, vr

    w, vr = eigs(q)
    scale = max(np.max(np.abs(w)), 1e-300)
    if lam_target is None:
        k = int(np.argmax(np.abs(w.real) - 3 * np.abs(w.imag)))
    else:
        k = int(np.argmin(np.abs(w - lam_target)))
    lam = w[k]
    for _ in range(iters):
        if abs(lam.imag) <= 1e-13 * scale:
            return float(lam.real), list(q)
        x = vr[:, k]
        wl, vl = np.linalg.eig((M @ bs.delta(list(q))).conj().T)
        kl = int(np.argmin(np.abs(wl.conj() - lam)))
        y = vl[:, kl]
        den = y.conj() @ x
        if abs(den) < 1e-14:
            break
        g = np.array([(y.conj() @ (M[:, cs] @ x[rs])) / den for cs, rs in sel])
        gi = g.imag
        nrm = gi @ gi
        if nrm <= 1e-300:
            break
        q = q - lam.imag * gi / nrm
        w, vr = eigs(q)
        k = int(np.argmin(np.abs(w - lam)))
        lam = w[k]
    if abs(lam.imag) <= 1e-11 * scale:
        return float(lam.real), list(q)
    return 0.0, list(q)


def _certify(M, bs, pieces):
    """Best certified lower bound from a direction ``pieces``.

    Returns (lower, Delta or None)."""
    if not bs.has_real:
        Q = bs.delta(pieces)
        w = np.linalg.eigvals(M @ Q)
        k = int(np.argmax(np.abs(w)))
        lam = w[k]
        nq = _piece_norm(bs, pieces)
        if abs(lam) <= 1e-14 * max(1.0, np.linalg.norm(M)) or nq == 0:
            return 0.0, None
        Delta = Q * np.exp(-1j * np.angle(lam)) / abs(lam)
        return abs(lam) / nq, Delta
    if not bs.has_complex:
        lam, q = _polish_real(M, bs, pieces)
        nq = np.max(np.abs(q)) if len(q) else 0.0
        if lam == 0.0 or nq == 0:
            return 0.0, None
        Delta = bs.delta([qi / lam for qi in q])
        return abs(lam) / nq, Delta
    # mixed
    Qr, Qc = _split_real(bs, pieces)
    nq = _piece_norm(bs, pieces)
    if nq == 0:
        return 0.0, None
    n = M.shape[0]
    I = np.eye(n)
    MQr, MQc = M @ Qr, M @ Qc
    wr = np.linalg.eigvals(MQr)
    scl = max(np.max(np.abs(wr)), 1e-300)
    realpos = wr.real[(np.abs(wr.imag) <= 1e-12 * scl) & (wr.real > 0)]
    a_s = 1.0 / realpos.max() if realpos.size else np.inf
    sM = np.linalg.norm(M, 2) * nq
    if sM == 0:
        return 0.0, None
    a_min = 1.0 / sM

    def g(a):
        try:
            X = np.linalg.solve(I - a * MQr, MQc)
        except np.linalg.LinAlgError:
            return np.inf
        return a * np.max(np.abs(np.linalg.eigvals(X))) - 1.0

    a_max = min(a_s, 1e4 * a_min)
    grid = np.geomspace(a_min, a_max * (1 - 1e-9) if np.isfinite(a_s) else a_max, 48)
    prev_a = None
    a_star = None
    for a in grid:
        ga = g(a)
        if ga >= 0:
            if prev_a is None:
                a_star = a
            else:
                try:
                    a_star = sopt.brentq(g, prev_a, a, xtol=1e-15 * a, rtol=1e-14, maxiter=200)
                except (ValueError, RuntimeError):
                    a_star = a
            break
        prev_a = a
    if a_star is None:
        if np.isfinite(a_s) and a_s <= a_max:
            Delta = a_s * Qr
            return 1.0 / (a_s * nq), Delta
        return 0.0, None
    try:
        X = np.linalg.solve(I - a_star * MQr, MQc)
    except np.linalg.LinAlgError:  # the real part alone is destabilising at a_star
        Delta = a_star * Qr
        nd = np.linalg.norm(Delta, 2)
        return (1.0 / nd, Delta) if nd > 0 else (0.0, None)
    mu_e = np.linalg.eigvals(X)
    k = int(np.argmin(np.abs(a_star * np.abs(mu_e) - 1.0)))
    theta = -np.angle(mu_e[k])
    Delta = a_star * (Qr + np.exp(1j * theta) * Qc)
    return 1.0 / (a_star * nq), Delta


def _real_face_search(M, bs, a_max, ngrid=120):
    """Pure non-repeated real scalars: exhaustive search on the 2-faces of the cube.

    ``det(I - M diag(delta))`` is affine in each ``delta_i``.  With all but two
    entries at ``+-a`` and two free entries ``y, z`` it is ``A + B y + C z + D y z``,
    whose real roots follow from a quadratic; we look for the smallest ``a`` with
    a real root in ``[-a, a]^2`` (grid, then bisection).  Contains the 1-faces
    (roots entering through an edge) and vertices as limits.  Returns
    ``(lower, Delta)`` or ``(0, None)``.
    """
    K = bs.n_blocks
    n = M.shape[0]
    smax = np.linalg.norm(M, 2)
    if smax == 0 or K < 2:
        return 0.0, None
    a_min = 1.0 / smax
    a_max = max(min(a_max, 1e3 * a_min), a_min * (1 + 1e-9))
    grid = np.geomspace(a_min, a_max, ngrid)
    I = np.eye(n)

    def coeffs(a, s, j, l):
        # a: (g,) array; returns A,B,C,D arrays over a
        base = a[:, None] * s[None, :]
        dets = []
        for yv, zv in ((0, 0), (1, 0), (0, 1), (1, 1)):
            d = base.copy()
            d[:, j], d[:, l] = yv, zv
            dets.append(np.linalg.det(I[None] - M[None] * d[:, None, :]))
        A = dets[0]
        B = dets[1] - A
        C = dets[2] - A
        D = dets[3] - A - B - C
        return A, B, C, D

    def solve_batch(a, s, j, l):
        """For each a: smallest max(|y|,|z|) over real roots, and the root (nan if none in box)."""
        A, B, C, D = coeffs(a, s, j, l)
        p2 = np.imag(B * np.conj(D))
        p1 = np.imag(A * np.conj(D) + B * np.conj(C))
        p0 = np.imag(A * np.conj(C))
        sc = np.maximum(np.maximum(np.abs(p2), np.abs(p1)), np.maximum(np.abs(p0), 1e-300))
        quad = np.abs(p2) > 1e-12 * sc
        disc = p1 * p1 - 4 * p2 * p0
        sq = np.sqrt(np.where(disc >= 0, disc, np.nan))
        with np.errstate(divide="ignore", invalid="ignore"):
            # numerically stable quadratic roots; linear case when p2 ~ 0
            qq = -0.5 * (p1 + np.copysign(sq, p1))
            y1 = np.where(quad, qq / p2, -p0 / p1)
            y2 = np.where(quad, p0 / qq, np.nan)
            best_m = np.full(a.shape, np.inf)
            best_y = np.full(a.shape, np.nan)
            best_z = np.full(a.shape, np.nan)
            for y in (y1, y2):
                den = C + D * y
                z = np.real(-(A + B * y) / den)
                mm_ = np.maximum(np.abs(y), np.abs(z))
                ok = np.isfinite(mm_) & (mm_ <= a * (1 + 1e-12)) & (mm_ < best_m)
                best_m = np.where(ok, mm_, best_m)
                best_y = np.where(ok, y, best_y)
                best_z = np.where(ok, z, best_z)
        return best_m, best_y, best_z

    jobs = []
    for j, l in itertools.combinations(range(K), 2):
        others = [i for i in range(K) if i not in (j, l)]
        for signs in itertools.product((-1.0, 1.0), repeat=len(others)):
            sv = np.zeros(K)
            sv[others] = signs
            bm, _, _ = solve_batch(grid, sv, j, l)
            feas = np.isfinite(bm)
            if feas.any():
                k = int(np.argmax(feas))
                jobs.append((grid[k], k, sv, j, l))
    jobs.sort(key=lambda t: t[0])
    best_a, best_d = np.inf, None
    for a_hi, k, sv, j, l in jobs:
        lo = grid[k - 1] if k > 0 else a_hi
        if lo >= best_a:
            break
        hi = a_hi
        if k > 0:
            for _ in range(60):
                mid = np.array([0.5 * (lo + hi)])
                if np.isfinite(solve_batch(mid, sv, j, l)[0][0]):
                    hi = mid[0]
                else:
                    lo = mid[0]
                if hi - lo <= 1e-14 * hi:
                    break
        bm, by, bz = solve_batch(np.array([hi]), sv, j, l)
        if not np.isfinite(bm[0]):
            continue
        d = hi * sv
        d[j], d[l] = by[0], bz[0]
        nd = np.max(np.abs(d))
        if nd < best_a:
            best_a, best_d = nd, d
    if best_d is None:
        return 0.0, None
    Delta = bs.delta(list(best_d))
    return 1.0 / best_a, Delta


def _pieces_from_vectors(bs, a, w, qreal):
    out = []
    for i, b in enumerate(bs.blocks):
        ai, wi = a[bs.m_rows(i)], w[bs.m_cols(i)]
        if b.is_real:
            out.append(float(qreal[i]))
        elif b.kind == "complex":
            s = np.vdot(ai, wi)
            out.append(np.exp(1j * np.angle(s)) if abs(s) > 0 else 1.0 + 0j)
        else:
            na, nw = np.linalg.norm(ai), np.linalg.norm(wi)
            if na > 0 and nw > 0:
                out.append(np.outer(wi, ai.conj()) / (na * nw))
            else:
                X = np.zeros((b.rows, b.cols), complex)
                X[0, 0] = 1
                out.append(X)
    return out


def _nrm(x):
    return float(np.sqrt(np.real(np.vdot(x, x))))


class _PowerIndex:
    """Index arrays that vectorise the per-block operations of the power iteration."""

    def __init__(self, bs: BlockStructure):
        sc = [i for i, b in enumerate(bs.blocks) if b.is_scalar]
        fu = [i for i, b in enumerate(bs.blocks) if not b.is_scalar]
        ar = lambda sl: np.arange(sl.start, sl.stop)
        cat = lambda xs: np.concatenate(xs) if xs else np.zeros(0, int)
        self.sc, self.fu = sc, fu
        self.sc_rows = cat([ar(bs.m_rows(i)) for i in sc])
        self.sc_cols = cat([ar(bs.m_cols(i)) for i in sc])
        self.sc_sizes = np.array([bs.blocks[i].rows for i in sc], int)
        self.sc_starts = np.concatenate([[0], np.cumsum(self.sc_sizes)[:-1]]).astype(int)
        self.sc_real = np.array([bs.blocks[i].is_real for i in sc], bool)
        self.fu_rows = cat([ar(bs.m_rows(i)) for i in fu])
        self.fu_cols = cat([ar(bs.m_cols(i)) for i in fu])
        self.fu_c = np.array([bs.blocks[i].cols for i in fu], int)  # rows of M
        self.fu_r = np.array([bs.blocks[i].rows for i in fu], int)  # cols of M
        self.fu_rstarts = np.concatenate([[0], np.cumsum(self.fu_c)[:-1]]).astype(int)
        self.fu_cstarts = np.concatenate([[0], np.cumsum(self.fu_r)[:-1]]).astype(int)

    def sc_inner(self, a, w):
        """Per scalar block: a_i^H w_i."""
        if not len(self.sc):
            return np.zeros(0, complex)
        return np.add.reduceat(np.conj(a[self.sc_rows]) * w[self.sc_cols], self.sc_starts)

    def fu_norms(self, a, w):
        if not len(self.fu):
            return np.zeros(0), np.zeros(0)
        xa = a[self.fu_rows]
        xw = w[self.fu_cols]
        na = np.sqrt(np.add.reduceat((xa.real**2 + xa.imag**2), self.fu_rstarts))
        nw = np.sqrt(np.add.reduceat((xw.real**2 + xw.imag**2), self.fu_cstarts))
        return na, nw


def _phase(x):
    ax = np.abs(x)
    return np.where(ax > 1e-300, x / np.where(ax > 1e-300, ax, 1.0), 1.0)


def _power_iteration(M, bs, b0, w0, iters=150, step=1.0, return_vectors=False, index=None):
    """Power iteration: Packard-Doyle for complex blocks, projected gradient on real q.

    Vectors: ``a, z`` in C^n (rows of M), ``b, w`` in C^m (columns of M); at a fixed
    point ``M b = beta a``, ``M^H z = beta w``, ``b = Q a``, ``z = Q^H w`` with ``Q``
    structured of unit norm, so ``rho(M Q) >= beta``.  Complex scalars: ``q = phase
    (a_i^H w_i)``; full blocks: ``Q_i = w_i a_i^H / (|w_i| |a_i|)``; real scalars
    (Young-Doyle style): ``q_i <- clip(q_i + step Re(w_i^H a_i conj(z^H a)/|z^H a|))``,
    a projected gradient step on the eigenvalue.  Returns the pieces of ``Q``.
    """
    ix = index if index is not None else _PowerIndex(bs)
    Mh = M.conj().T
    tiny = 1e-300
    qr = np.ones(int(ix.sc_real.sum()))  # real scalars, in order of the scalar blocks
    b = b0 / max(_nrm(b0), tiny)
    w = w0 / max(_nrm(w0), tiny)
    a = M @ b
    a = a / max(_nrm(a), tiny)
    z = np.zeros(M.shape[0], complex)
    bn = np.zeros(M.shape[1], complex)
    for _ in range(iters):
        a = M @ b
        na_ = _nrm(a)
        if na_ < 1e-14:
            break
        a /= na_
        if len(ix.sc):
            fac = np.conj(_phase(ix.sc_inner(a, w)))
            fac[ix.sc_real] = qr
            z[ix.sc_rows] = np.repeat(fac, ix.sc_sizes) * w[ix.sc_cols]
        if len(ix.fu):
            na, nw = ix.fu_norms(a, w)
            fac = np.where(na > tiny, nw / np.where(na > tiny, na, 1.0), 0.0)
            z[ix.fu_rows] = np.repeat(fac, ix.fu_c) * a[ix.fu_rows]
        w = Mh @ z
        nw_ = _nrm(w)
        if nw_ < 1e-14:
            break
        w /= nw_
        if len(ix.sc):
            inner = ix.sc_inner(a, w)
            fac = _phase(inner)
            if len(qr):
                za = np.vdot(z, a)
                ph = np.conj(za) / abs(za) if abs(za) > tiny else 1.0
                # d lambda / d q_i is proportional to w_i^H a_i / (z^H a)
                qr = np.clip(qr + step * np.real(np.conj(inner[ix.sc_real]) * ph), -1.0, 1.0)
                fac[ix.sc_real] = qr
            bn[ix.sc_cols] = np.repeat(fac, ix.sc_sizes) * a[ix.sc_rows]
        if len(ix.fu):
            na, nw = ix.fu_norms(a, w)
            fac = np.where(nw > tiny, na / np.where(nw > tiny, nw, 1.0), 0.0)
            bn[ix.fu_cols] = np.repeat(fac, ix.fu_r) * w[ix.fu_cols]
        nb = _nrm(bn)
        if nb < 1e-14:
            break
        done = _nrm(bn / nb - b) < 1e-11
        b = bn / nb
        if done:
            break
    qreal = np.zeros(bs.n_blocks)
    for j, i in enumerate(np.array(ix.sc)[ix.sc_real] if len(ix.sc) else []):
        qreal[i] = qr[j]
    pieces = _pieces_from_vectors(bs, a, w, qreal)
    return (pieces, b.copy(), w.copy()) if return_vectors else pieces


def _encode(bs, pieces):
    v = []
    for b, p in zip(bs.blocks, pieces):
        if b.is_real:
            v.append(np.arcsin(np.clip(np.real(p), -1, 1)))
        elif b.kind == "complex":
            v.append(np.angle(p))
        else:
            U, s, Vh = np.linalg.svd(np.asarray(p))
            u, vv = U[:, 0] * s[0], Vh[0].conj()
            v.extend(np.concatenate([u.real, u.imag, vv.real, vv.imag]))
    return np.array(v, dtype=float)


def _decode(bs, v):
    out, k = [], 0
    for b in bs.blocks:
        if b.is_real:
            out.append(float(np.sin(v[k])))
            k += 1
        elif b.kind == "complex":
            out.append(np.exp(1j * v[k]))
            k += 1
        else:
            r, c = b.rows, b.cols
            u = v[k: k + r] + 1j * v[k + r: k + 2 * r]
            k += 2 * r
            vv = v[k: k + c] + 1j * v[k + c: k + 2 * c]
            k += 2 * c
            nu, nv = np.linalg.norm(u), np.linalg.norm(vv)
            if nu == 0 or nv == 0:
                out.append(np.zeros((r, c), complex))
            else:
                out.append(np.outer(u, vv.conj()) / (nu * nv))
    return out


def _complex_mu_lower(F, cbs, rng, warm=None):
    """Certified lower bound of complex mu for ``F`` (complex structure ``cbs``).

    Exact for a single block (sigma_max for a full block, spectral radius for a
    repeated scalar); power iteration otherwise.  Returns ``(mu, Delta_c)``.
    """
    if cbs.n_blocks == 1:
        b = cbs.blocks[0]
        if b.kind == "full":
            U, s, Vh = np.linalg.svd(F)
            if s[0] <= 0:
                return 0.0, None
            return s[0], np.outer(Vh[0].conj(), U[:, 0].conj()) / s[0]
        w = np.linalg.eigvals(F)
        k = int(np.argmax(np.abs(w)))
        if abs(w[k]) <= 0:
            return 0.0, None
        return abs(w[k]), np.eye(b.rows) / w[k]
    best = (0.0, None)
    if warm is not None and warm.get("bw") is not None:
        starts = [warm["bw"]]
    else:
        U, s, Vh = np.linalg.svd(F)
        starts = [(Vh[0].conj(), Vh[0].conj())]
        mm = F.shape[1]
        starts.append((rng.standard_normal(mm) + 1j * rng.standard_normal(mm),
                       rng.standard_normal(mm) + 1j * rng.standard_normal(mm)))
    cands, vecs = [], []
    for b0, w0 in starts:
        if warm is not None and "ix" not in warm:
            warm["ix"] = _PowerIndex(cbs)
        p, bb, ww = _power_iteration(F, cbs, b0, w0, iters=40, return_vectors=True,
                                     index=None if warm is None else warm["ix"])
        cands.append(p)
        vecs.append((bb, ww))
    if cbs.all_square:
        cands.append([1.0 if b.is_scalar else np.eye(b.rows) for b in cbs.blocks])
    for k, p in enumerate(cands):
        low, D = _certify(F, cbs, p)
        if low > best[0]:
            best = (low, D)
            if warm is not None and k < len(vecs):
                warm["bw"] = vecs[k]
    return best


class _MixedLower:
    """Mixed lower bound through the real parameters.

    For real values ``delta_r`` (one per real block) the loop closed with the real
    blocks leaves the complex blocks facing ``F(delta_r) = M_CC + M_CR Dr (I - M_RR
    Dr)^{-1} M_RC``; a destabilising complex ``Delta_c`` of size
    ``1/mu_C(F(delta_r))`` then makes ``I - M Delta`` singular.  We minimise
    ``h(delta_r) = max(|delta_r|_inf, 1/mu_C(F(delta_r)))`` (Nelder-Mead).
    """

    def __init__(self, M, bs, rng):
        self.M, self.bs, self.rng = M, bs, rng
        ridx, cidx = bs.real_indices, bs.complex_indices
        self.ridx = ridx
        cat = lambda sl: np.concatenate([np.arange(x.start, x.stop) for x in sl]) if sl else np.zeros(0, int)
        self.Rr = cat([bs.m_rows(i) for i in ridx])
        self.Rc = cat([bs.m_cols(i) for i in ridx])
        self.Cr = cat([bs.m_rows(i) for i in cidx])
        self.Cc = cat([bs.m_cols(i) for i in cidx])
        self.cbs = BlockStructure.from_blocks([bs.blocks[i] for i in cidx])
        self.sizes = [bs.blocks[i].rows for i in ridx]
        self.MRR = M[np.ix_(self.Rr, self.Rc)]
        self.MRC = M[np.ix_(self.Rr, self.Cc)]
        self.MCR = M[np.ix_(self.Cr, self.Rc)]
        self.MCC = M[np.ix_(self.Cr, self.Cc)]
        self.big = 1e6 / max(np.linalg.norm(M, 2), 1e-300)
        self.warm = {}
        self.best_seen = (np.inf, None)

    def _Dr(self, d):
        return np.diag(np.repeat(d, self.sizes)).astype(complex)

    def evaluate(self, d):
        d = np.asarray(d, dtype=float)
        Dr = self._Dr(d)
        A = np.eye(len(self.Rr)) - self.MRR @ Dr
        try:
            F = self.MCC + self.MCR @ Dr @ np.linalg.solve(A, self.MRC)
        except np.linalg.LinAlgError:
            return self.big, None
        if not np.all(np.isfinite(F)):
            return self.big, None
        mu_c, Dc = _complex_mu_lower(F, self.cbs, self.rng, self.warm)
        if mu_c <= 0 or Dc is None:
            return self.big, None
        h = max(np.max(np.abs(d), initial=0.0), 1.0 / mu_c)
        if h < self.best_seen[0]:  # the complex part is warm-started: keep the best seen
            self.best_seen = (h, (Dr, Dc))
        return h, (Dr, Dc)

    def assemble(self, parts):
        Dr, Dc = parts
        Delta = np.zeros(self.bs.delta_shape, dtype=complex)
        Delta[np.ix_(self.Rc, self.Rr)] = Dr
        Delta[np.ix_(self.Cc, self.Cr)] = Dc
        return Delta

    def run(self, starts, maxfev=None, n_best=3, h_target=0.0, best=None):
        """Nelder-Mead on ``h`` from the ``n_best`` best of ``starts``; stops early
        once ``h <= h_target`` (the upper bound says no better value exists).
        Returns ``(best_h, best_d)``."""
        nr = len(self.ridx)
        vals = sorted(((self.evaluate(d0)[0], np.asarray(d0, float)) for d0 in starts),
                      key=lambda t: t[0])[:n_best]
        best_h, best_d = best if best is not None else (np.inf, None)
        if vals and vals[0][0] < best_h:
            best_h, best_d = vals[0]
        maxfev = maxfev or 80 * (nr + 1)
        for h0, d0 in vals:
            if best_h <= h_target:
                break
            if not np.isfinite(h0) or h0 >= self.big:
                continue
            res = sopt.minimize(lambda d: self.evaluate(d)[0], d0, method="Nelder-Mead",
                                options={"maxfev": maxfev, "xatol": 1e-12, "fatol": 1e-14})
            if res.fun < best_h:
                best_h, best_d = res.fun, res.x
        return best_h, best_d

    def result(self):
        """``(lower, Delta)`` for the best point evaluated so far."""
        h, parts = self.best_seen
        if parts is None or h >= self.big:
            return 0.0, None
        Delta = self.assemble(parts)
        return 1.0 / np.linalg.norm(Delta, 2), Delta


def _finish_lower(M, bs, low, Delta):
    """Final checks of a lower-bound candidate -> (lower, Delta, residual)."""
    if Delta is None or not low > 0:
        return 0.0, None, np.nan
    # a "destabilising" Delta 1e8 times larger than 1/||M|| is numerically meaningless
    if low < _LOW_FLOOR * np.linalg.norm(M, 2):
        return 0.0, None, np.nan
    if not bs.is_structured(Delta, atol=1e-9):
        raise RuntimeError("internal error: lower-bound Delta lost its block structure")
    res = _verify(M, Delta)
    if not res <= _RESID_TOL:
        return 0.0, None, np.nan
    return 1.0 / np.linalg.norm(Delta, 2), Delta, res


def _lower_stage1(M, bs, rng, n_starts=6):
    """Cheap lower bound: power iterations from several starts, structured identity,
    vertices of the real parameters; each candidate direction is certified.

    Returns ``(lower, Delta, residual, state)``; ``state`` feeds :func:`_lower_stage2`.
    """
    n, m = M.shape
    cands = []
    # structured identity direction (gives rho(M), resp. rho_R(M)) when blocks are square
    if bs.all_square:
        cands.append([1.0 if b.is_scalar else np.eye(b.rows) for b in bs.blocks])
    # power iteration starts: dominant singular vectors and random vectors
    U, s, Vh = np.linalg.svd(M)
    starts = [(Vh[0].conj(), Vh[0].conj())]
    for _ in range(n_starts - 1):
        starts.append((rng.standard_normal(m) + 1j * rng.standard_normal(m),
                       rng.standard_normal(m) + 1j * rng.standard_normal(m)))
    structs = [bs] if not bs.has_real else [bs, bs.complexified()]
    for b0, w0 in starts:
        for st in structs:
            p = _power_iteration(M, st, b0, w0)
            if st is not bs:  # complexified: map real blocks back to real directions
                p_re = [np.real(pi) if blk.is_real else pi for blk, pi in zip(bs.blocks, p)]
                p_sg = [(np.sign(np.real(pi)) or 1.0) if blk.is_real else pi
                        for blk, pi in zip(bs.blocks, p)]
                cands.extend([p_re, p_sg])
            else:
                cands.append(p)
    if bs.has_real:  # vertices of the real parameters (exhaustive when few)
        ridx = bs.real_indices
        nr = len(ridx)
        base = cands[1] if len(cands) > 1 else cands[0]
        if nr <= 8:
            patterns = [np.array([1 if (k >> j) & 1 else -1 for j in range(nr)]) for k in range(2 ** nr)]
        else:
            patterns = [rng.choice([-1, 1], nr) for _ in range(128)]
        for pat in patterns:
            p = list(base)
            for j, i in enumerate(ridx):
                p[i] = float(pat[j])
            cands.append(p)
    best_low, best_p = -1.0, None
    scored = []
    for p in cands:
        low, D = _certify(M, bs, p)
        scored.append((low, D))
        if low > best_low:
            best_low, best_p = low, p
    low, Delta = 0.0, None
    if best_p is not None and best_low > 0:
        low, Delta = _certify(M, bs, best_p)
    low, Delta, res = _finish_lower(M, bs, low, Delta)
    scored.sort(key=lambda t: -t[0])
    return low, Delta, res, {"best_p": best_p, "scored": scored[:6]}


def _lower_stage2(M, bs, rng, low, Delta, res, state, up, gap_tol):
    """Local refinement of the lower bound (used when the gap to the upper bound is
    not closed): Nelder-Mead over the block parameters of the certified value; for
    mixed structures a search over the real parameters (:class:`_MixedLower`); for
    non-repeated real scalars an exhaustive 2-face search."""
    best_p = state["best_p"]
    # (1) Nelder-Mead over the block parameters
    mixed_struct = bs.has_real and bs.has_complex
    face = (not bs.has_complex and all(b.rows == 1 for b in bs.blocks)
            and 2 <= bs.n_blocks <= _FACE_SEARCH_MAX)
    if best_p is not None and (bs.has_real or len(bs) > 1) and not face and not mixed_struct:
        v0 = _encode(bs, best_p)

        def f(v):
            try:
                return -_certify(M, bs, _decode(bs, v))[0]
            except (np.linalg.LinAlgError, ValueError):
                return 0.0

        maxfev = 40 * (len(v0) + 2)
        r = sopt.minimize(f, v0, method="Nelder-Mead",
                          options={"maxfev": maxfev, "xatol": 1e-10, "fatol": 1e-12})
        if -r.fun > low:
            l2, D2, r2 = _finish_lower(M, bs, *_certify(M, bs, _decode(bs, r.x)))
            if l2 > low:
                low, Delta, res = l2, D2, r2
    # (2) mixed structures: search over the real parameters, complex part exact/power
    if bs.has_real and bs.has_complex:
        mixed = _MixedLower(M, bs, rng)
        ridx = bs.real_indices
        starts = [np.zeros(len(ridx))]
        from_cert = [D for _, D in state["scored"] if D is not None]
        if Delta is not None:
            from_cert.insert(0, Delta)
        for D in from_cert:
            starts.append(np.array([np.real(D[bs.m_cols(i), bs.m_rows(i)][0, 0]) for i in ridx]))
        h_target = 1.0 / (up * (1 - gap_tol)) if up > 0 else 0.0
        best = mixed.run(starts, h_target=h_target)
        if best[0] > h_target:
            # coarse sampling of the box |delta_r| <= R (R = 1/lower covers the optimum)
            R = 1.0 / low if low > 0 else 4.0 / up
            R = min(R, 10.0 / up) if up > 0 else R
            nr = len(ridx)
            if nr <= 3:
                g1 = np.linspace(-R, R, {1: 41, 2: 19, 3: 9}[nr])
                samples = np.array(list(itertools.product(g1, repeat=nr)))
            else:
                samples = rng.uniform(-R, R, (400, nr))
            best = mixed.run(samples, h_target=h_target, best=best)
        l2, D2, r2 = _finish_lower(M, bs, *mixed.result())
        if l2 > low:
            low, Delta, res = l2, D2, r2
    # (3) non-repeated real scalars only: exhaustive 2-face search
    if face:
        a_max = 1.0 / low if low > 0 else np.inf
        l2, D2, r2 = _finish_lower(M, bs, *_real_face_search(M, bs, a_max))
        if l2 > low:
            low, Delta, res = l2, D2, r2
    return low, Delta, res


# ============================================================================= main
def mussv(M, blk, *, method: str = "lmi", tol: float = 1e-6, omega=None,
          n_starts: int = 6, seed: int = 0, refine: bool = True,
          compute_lower: bool = True, warm_start: bool = True) -> MuResult:
    """Upper and lower bounds on the structured singular value.

    Parameters
    ----------
    M : array (n, m) or (nw, n, m), or python-control ``FrequencyResponseData``
        (then ``omega`` is taken from it), or an LTI system (needs ``omega``).
    blk : array_like (K, 2) or BlockStructure
        MATLAB block structure; ``M`` must be ``sum(c) x sum(r)``.
    method : ``"lmi"``, ``"sdp"`` or ``"osborne"``
        ``"osborne"``: upper bound ``sigma_max(D^{1/2} M D^{-1/2})`` with Osborne
        balanced block-scalar D (real blocks treated as complex, ``G = 0``).
        ``"lmi"``: the best D(-G) bound to relative accuracy ``tol`` -- the smooth
        bound with its dual certificate, LMI bisection only where that does not
        certify ``tol`` (module docstring).  ``"sdp"``: LMI bisection (cvxpy +
        Clarabel) from the Osborne bound, the reference implementation.
    tol : float
        Relative tolerance of the best D(-G) bound (dual gap resp. bisection).
    omega : array_like, optional
        Frequencies for an array / LTI ``M``.
    n_starts, seed, refine :
        Lower-bound search: number of power-iteration starts, RNG seed, local
        refinement on/off (run only where ``upper - lower > 10 tol upper``).
    compute_lower : bool
        ``False`` skips the lower bound (``lower = 0``, ``delta`` NaN): upper bound
        only, e.g. for timing.
    warm_start : bool
        ``method="lmi"``: also start each frequency from the previous point's
        scalings (the better of that and the Osborne start is used).

    Returns
    -------
    MuResult
        ``info``: ``lmi_solves`` (SDP solves), ``smooth_evals`` (eigenvalue
        evaluations of the smooth bound), ``lmi_fallbacks`` (points finished by the
        LMI), ``dual`` (per point: lower bound on the best D(-G) bound; 0 where no
        dual was found, NaN where not computed).

    Raises
    ------
    InputError (a ValueError) naming the argument: see the module docstring.
    """
    method = _v.choice(method, "method", ("lmi", "sdp", "osborne"))
    tol = _v.real(tol, "tol", positive=True, maximum=0.5)
    n_starts = _v.integer(n_starts, "n_starts", minimum=1, maximum=1000)
    seed = _v.integer(seed, "seed", minimum=0)
    refine = _v.boolean(refine, "refine")
    compute_lower = _v.boolean(compute_lower, "compute_lower")
    warm_start = _v.boolean(warm_start, "warm_start")
    bs = _block_structure(blk)
    Ms, w = _coerce(M, omega)
    try:
        bs.check_matrix(Ms)
    except ValueError as exc:
        raise InputError(f"M: {exc}", "M") from None
    nw, n, m = Ms.shape
    rng = np.random.default_rng(seed)
    upper = np.zeros(nw)
    lower = np.zeros(nw)
    DLs = np.zeros((nw, n, n), complex)
    DRs = np.zeros((nw, m, m), complex)
    Gs = np.zeros((nw, m, n), complex) if bs.has_real else None
    deltas = np.full((nw,) + bs.delta_shape, np.nan, dtype=complex)
    resid = np.full(nw, np.nan)
    lmi = smooth = prev = None
    nsolves = n_evals = n_fallback = 0
    duals = np.full(nw, np.nan)
    for k in range(nw):
        c = _scale_of(Ms[k])
        Mk = Ms[k] / c  # exact: c is a power of two
        if compute_lower:
            low, Delta, res, state = _lower_stage1(Mk, bs, rng, n_starts=n_starts)
        else:
            low, Delta, res, state = 0.0, None, np.nan, None
        # Osborne initial D, compared with D = I
        DL0, DR0, s_osb = _osborne(Mk, bs)
        b_os = _upper_certificate(Mk, DL0, DR0)
        b_id = np.linalg.norm(Mk, 2)
        if not b_os <= b_id:
            DL0, DR0 = np.eye(n, dtype=complex), np.eye(m, dtype=complex)
            b_os, s_osb = b_id, np.ones(bs.n_blocks)
        DL, DR, G, ub = DL0, DR0, None, b_os
        run_lmi = method == "sdp"
        if method != "osborne" and b_os > 0 and (b_os - low) > tol * b_os:
            dual_k = 0.0
            if method == "lmi":
                if smooth is None:
                    smooth = _SmoothDG(bs, use_g=bs.has_real)
                th, _, dual_s, nev = _smooth_upper(Mk, bs, smooth, s_osb, b_os, tol, low,
                                                   warm=prev if warm_start else None)
                n_evals += nev
                DL1, DR1, G1 = smooth.certificate(th, b_os)
                ub1 = _upper_certificate(Mk, DL1, DR1, G1)
                if ub1 < ub:
                    DL, DR, G, ub = DL1, DR1, G1, ub1
                    prev = (th, b_os)
                dual_k = dual_s * b_os
                # within tol of the best D(-G) bound (dual) or of mu itself (lower)?
                run_lmi = not max(dual_k, low) >= ub * (1 - tol)
                n_fallback += int(run_lmi)
            if run_lmi:
                if lmi is None:
                    lmi = _DGLmi(bs, use_g=bs.has_real)
                DL1, DR1, G1, ns = _lmi_upper(Mk, bs, lmi, DL, DR, ub, max(low, dual_k), tol)
                nsolves += ns
                ub1 = _upper_certificate(Mk, DL1, DR1, G1)
                if ub1 < ub:
                    DL, DR, G, ub = DL1, DR1, G1, ub1
            duals[k] = dual_k * c
        # normalise D so that D_right has unit largest eigenvalue (bound unchanged)
        sc = np.max(np.abs(np.linalg.eigvalsh(0.5 * (DR + DR.conj().T))))
        if sc > 0:
            DL, DR = DL / sc, DR / sc
            if G is not None:
                G = G / sc
        upper[k] = ub * c
        gap_tol = max(10 * tol, 1e-9)
        if compute_lower and refine and ub - low > gap_tol * ub:
            low, Delta, res = _lower_stage2(Mk, bs, rng, low, Delta, res, state, ub, gap_tol)
        if low > ub * (1 + 1e-6) + 1e-12 * max(1.0, np.linalg.norm(Mk, 2)):
            raise RuntimeError(
                f"mussv internal check failed at point {k}: lower {low * c:.9g} > "
                f"upper {ub * c:.9g}"
            )
        lower[k], resid[k] = low * c, res
        if Delta is not None:
            deltas[k] = Delta / c
        DLs[k], DRs[k] = DL, DR
        if Gs is not None and G is not None:
            Gs[k] = G * c
    return MuResult(upper=upper, lower=lower, D_left=DLs, D_right=DRs, G=Gs, delta=deltas,
                    delta_residual=resid, blk=bs, method=method, omega=w,
                    info={"lmi_solves": nsolves, "smooth_evals": n_evals, "lmi_fallbacks": n_fallback,
                          "dual": duals})


def _block_structure(blk) -> BlockStructure:
    """``blk`` as BlockStructure; its ValueErrors become InputError naming ``blk``."""
    if isinstance(blk, BlockStructure):
        return blk
    if isinstance(blk, (str, bytes)):
        raise InputError(f"blk: must be a K x 2 block structure, got {blk!r}", "blk")
    try:
        return BlockStructure(blk)
    except (ValueError, TypeError) as exc:
        raise InputError(f"blk: {exc}", "blk") from None


def _result(result) -> MuResult:
    if not isinstance(result, MuResult):
        raise InputError(f"result: must be a MuResult (from mussv), got {type(result).__name__}", "result")
    return result


# ========================================================================== helpers
def robust_stability_margin(result: MuResult) -> tuple[float, float]:
    """``(k_lower, k_upper)`` bounds on the stability margin ``1 / max_w mu``.

    The loop is robustly stable for all structured ``Delta`` with
    ``||Delta|| < k_lower = 1 / max(upper)``, and a destabilising ``Delta`` of size
    ``k_upper = 1 / max(lower)`` exists.  ``result``: a :class:`MuResult` (InputError
    otherwise).
    """
    _result(result)
    mu_u, mu_l = float(np.max(result.upper)), float(np.max(result.lower))
    return (np.inf if mu_u == 0 else 1.0 / mu_u, np.inf if mu_l == 0 else 1.0 / mu_l)


def mu_plot(result: MuResult, ax=None):
    """Plot upper and lower bounds against frequency (log-log).  Returns the axes.

    ``result``: a :class:`MuResult`; ``ax``: a matplotlib Axes or None (InputError otherwise)."""
    import matplotlib.pyplot as plt  # lazy

    _result(result)
    if ax is not None and not hasattr(ax, "loglog"):
        raise InputError(f"ax: must be a matplotlib Axes or None, got {type(ax).__name__}", "ax")
    if ax is None:
        _, ax = plt.subplots()
    x = result.omega if result.omega is not None else np.arange(1, len(result) + 1)
    up = np.where(result.upper > 0, result.upper, np.nan)
    lo = np.where(result.lower > 0, result.lower, np.nan)
    ax.loglog(x, up, "-", label="mu upper bound")
    ax.loglog(x, lo, "--", label="mu lower bound")
    ax.set_xlabel("frequency [rad/s]" if result.omega is not None else "point")
    ax.set_ylabel("mu")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    return ax
