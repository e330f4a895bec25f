"""H-infinity output-feedback and state-feedback synthesis (Riccati / gamma iteration).

Who does what
-------------
* Our own code: plant checks (ranks, stabilisability/detectability and
  imaginary-axis zeros with PBH tests), the normalisation of the generalized
  plant to ``D12 = [0; I]``, ``D21 = [0, I]``, ``D22 = 0`` (orthogonal
  output/input rotations, scalings of ``u`` and ``y``, loop shifting of
  ``D22``), the Glover-Doyle feasibility test at a given ``gamma`` and the
  bisection on ``gamma``, the central-controller formulas for general ``D11``
  (Glover & Doyle 1988; Zhou, Doyle & Glover, *Robust and Optimal Control*,
  1996, Thm 17.1 with ``Q = 0``), the lower LFT, and the final verification.
* LAPACK through ``scipy.linalg.lapack`` (called directly, with the workspace sizes
  ``scipy.linalg.eig`` / ``schur`` use, to keep the per-gamma test free of wrapper
  overhead): ``dgebal`` (diagonal balancing), ``dgees`` (ordered real Schur form,
  ``Re lam < 0`` first, from which the stabilising Riccati solutions are read off),
  ``dgeev`` (eigenvalues, with left/right eigenvectors for the imaginary-axis test and the
  PBH tests), ``dgesv`` (the ``R^-1`` products), ``dgesdd`` / ``dsyevd`` (singular values,
  symmetric eigenvalues); numpy for the rest of the linear algebra.
* slycot ``ab13dd`` (SLICOT AB13DD, a frequency-domain level-set iteration that shares
  nothing with the Riccati synthesis): recomputes the closed-loop norm reported as
  ``HinfResult.gamma`` (our own :func:`avis_design.synthesis.norms.hinf_norm` iteration if
  SLICOT reports a failure).  Our own code: the closed loop from plain matrices and its
  stability test (eigenvalues, a tolerance relative to the scale of ``A_cl``).
* python-control: the ``StateSpace`` container only.  ``control.hinfsyn``
  (slycot ``sb10ad``) is *not* used; the tests compare against it.

Feasibility test at level ``gamma`` (normalised plant)
------------------------------------------------------
1. ``gamma > max(sigma_max([D1111, D1112]), sigma_max([D1111; D1121]))``;
2. the Hamiltonian ``H_inf(gamma)`` has no imaginary-axis eigenvalue and its
   stable invariant subspace is a graph: ``X_inf = Ric(H_inf) >= 0``;
3. the same for the dual Hamiltonian ``J_inf``: ``Y_inf = Ric(J_inf) >= 0``;
4. ``rho(X_inf Y_inf) < gamma^2``.

The products that do not depend on ``gamma`` are formed once per plant
(:class:`_GammaFree`); the eigenvector-based axis test (item 2) is skipped when every
Schur eigenvalue is clear of the axis or one is on it beyond doubt
(:data:`AXIS_CLEAR`, :data:`AXIS_SURE`).

The final controller is accepted only if the closed loop is internally stable (every
eigenvalue of ``A_cl`` in the open left half plane and off the imaginary axis in the sense
of the axis test, relative to ``||A_cl||_1``: :func:`_closed_loop_stable`) and its
recomputed H-infinity norm is ``<= gamma_upper * (1 + gamma_tol)``.

Conventions
-----------
* Generalized plant ``P`` maps ``[w; u] -> [z; y]``; the *last* ``ncon``
  inputs are the controls ``u`` and the *last* ``nmeas`` outputs are the
  measurements ``y`` (python-control / MATLAB convention).
* Controller ``u = K y`` (positive feedback convention of the LFT
  ``F_l(P, K)``), continuous time, units of ``P``'s signals.
* State feedback (:func:`hinf_state_feedback`): ``u = -K x``.
* Arguments are checked on entry (:mod:`avis_design.validate`): finite plant matrices
  (entries up to :data:`~avis_design.synthesis.norms.MAX_ENTRY`), integer ``nmeas`` /
  ``ncon`` (no bool or float), positive finite tolerances; a bad argument raises
  :class:`SynthesisInputError` (a :class:`SynthesisError` and an
  :class:`~avis_design.validate.InputError`) naming it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import control
import numpy as np
import scipy.linalg.lapack as _lapack
import slycot

from avis_design import validate as _v
from avis_design.validate import InputError

from .norms import MAX_ENTRY, _hinf_continuous, _is_discrete, hinf_norm, is_stable

__all__ = [
    "SynthesisError",
    "SynthesisInputError",
    "HinfResult",
    "StateFeedbackResult",
    "hinfsyn",
    "hinf_controller",
    "hinf_state_feedback",
    "lft_lower",
    "check_plant",
    "riccati_from_hamiltonian",
]


class SynthesisError(ValueError):
    """The H-infinity problem is ill-posed or no valid controller was found."""


class SynthesisInputError(SynthesisError, InputError):
    """A synthesis function was given an argument it cannot use (``argument`` names it)."""


def _plant_arg(P, name: str = "P") -> control.StateSpace:
    return _v.lti(P, name, max_abs=MAX_ENTRY, error=SynthesisInputError)


def _count(value, name: str) -> int:
    return _v.integer(value, name, minimum=1, error=SynthesisInputError)


# ----------------------------------------------------------------------------
# small helpers
# ----------------------------------------------------------------------------

def _solve(A, B):
    if A.shape[0] == 0:
        return np.zeros((0,) + B.shape[1:])
    return np.linalg.solve(A, B)


def _gesv(A, B):
    """``A^-1 B`` by LAPACK ``dgesv`` (LU with partial pivoting, the routine behind
    ``numpy.linalg.solve``); ``numpy.linalg.LinAlgError`` if ``A`` is exactly singular."""
    _, _, x, info = _lapack.dgesv(A, B)
    if info > 0:
        raise np.linalg.LinAlgError("Singular matrix")
    if info < 0:
        raise np.linalg.LinAlgError(f"dgesv: illegal argument {-info}")
    return x


def _smax(M):
    if M.size == 0:
        return 0.0
    return float(np.linalg.svd(M, compute_uv=False)[0])


def _labels(sys, kind):
    labels = getattr(sys, kind + "_labels", None)
    return list(labels) if labels is not None else None


def riccati_from_hamiltonian(H, *, axis_tol=1e-9, graph_rcond=1e-12):
    """Stabilising solution ``X`` of the Riccati equation with Hamiltonian ``H``.

    ``H`` (2n x 2n) = [[A, R], [Q, -A^T]]; ``X`` solves
    ``A^T X + X A + X R X - Q = 0`` with ``A + R X`` stable, i.e. the stable
    invariant subspace of ``H`` is ``span([I; X])``.

    Returns ``X`` or ``None`` if the stabilising solution does not exist: an
    eigenvalue ``lam`` of ``H`` is on the imaginary axis -- relative damping
    ``|Re lam| <= axis_tol * |lam|``, or ``|Re lam|`` below the accuracy floor
    ``max(500 eps ||Hb||_1, 10 eps ||Hb||_1 cond(lam))`` (``Hb`` = diagonally balanced
    ``H``, same eigenvalues; ``cond`` = eigenvalue condition number), so a slow but
    well-damped pair ``+-a`` (a weight pole at ``-a``) is not mistaken for an axis
    eigenvalue however large ``||H||`` is -- or the stable subspace is not a graph
    (``rcond(U11) < graph_rcond``);
    also ``None`` for an ``H`` with inf/NaN entries (a Hamiltonian formed at a level
    where it overflowed).  ``H`` must be real, square and of even size, the
    tolerances positive (SynthesisInputError otherwise).
    """
    out = _riccati_rcond(H, axis_tol=axis_tol, graph_rcond=graph_rcond)
    return None if out is None else out[0]


def _riccati_rcond(H, *, axis_tol=1e-9, graph_rcond=1e-12):
    """``(X, rcond(U11))`` of :func:`riccati_from_hamiltonian`, or None (same checks)."""
    H = _v.array(H, "H", ndim=2, finite=False, error=SynthesisInputError)
    if H.shape[0] != H.shape[1] or H.shape[0] % 2:
        raise SynthesisInputError(f"H: must be square of even size 2n x 2n, got {H.shape}", "H")
    axis_tol = _v.real(axis_tol, "axis_tol", positive=True, error=SynthesisInputError)
    graph_rcond = _v.real(graph_rcond, "graph_rcond", positive=True, error=SynthesisInputError)
    return _ric_core(np.array(H, dtype=float, order="F"), axis_tol, graph_rcond)


_LWORK: dict = {}


def _lwork(name, n2):
    """Optimal LAPACK workspace of ``dgeev`` (both eigenvector sets) / ``dgees`` for order ``n2``
    (the size scipy.linalg.eig / schur query; depends on the order only)."""
    key = (name, n2)
    if key not in _LWORK:
        if name == "geev":
            _LWORK[key] = int(_lapack.dgeev_lwork(n2, compute_vl=1, compute_vr=1)[0].real)
        elif name == "geev0":
            _LWORK[key] = int(_lapack.dgeev_lwork(n2, compute_vl=0, compute_vr=0)[0].real)
        else:
            _LWORK[key] = int(_lapack.dgees(lambda x, y=None: None, np.eye(n2), lwork=-1)[-2][0].real)
    return _LWORK[key]


def _lhp(re, im):
    return re < 0.0


def _complex_eigvecs(wi, v):
    """Complex eigenvectors from LAPACK's real storage of conjugate pairs (columns ``j, j+1``)."""
    vc = v.astype(complex)
    j = np.flatnonzero(wi > 0)
    vc[:, j] += 1j * v[:, j + 1]
    vc[:, j + 1] = vc[:, j].conj()
    return vc


#: Shortcuts of the imaginary-axis test of :func:`_ric_core` from the eigenvalues of the
#: Schur factorisation (no eigenvectors).  The test's floor lies between ``AXIS_FLOOR_EPS
#: eps ||Hb||_1`` (1.1e-13) and ``10 sqrt(eps) ||Hb||_1`` (1.5e-7, the condition-number cap)
#: and assumes computed eigenvalues are accurate to a tenth of it; under that error model an
#: eigenvalue with ``|Re lam| > AXIS_CLEAR ||Hb||_1`` is off the axis and one with
#: ``|Re lam| <= AXIS_SURE ||Hb||_1`` is on it whichever factorisation computed it.  Only
#: the band in between needs the eigenvectors (``dgeev``) and condition numbers.
AXIS_CLEAR = 1e-6
AXIS_SURE = 50.0 * np.finfo(float).eps


def _eig_lr(M):
    """``(ev, vl, vr)`` of a real square ``M`` (order >= 1) as ``scipy.linalg.eig(M, left=True,
    right=True)``: LAPACK ``dgeev`` with scipy's workspace, complex eigenvectors only when
    some eigenvalue is complex; ``numpy.linalg.LinAlgError`` if the QR algorithm fails."""
    wr, wi, vl, vr, info = _lapack.dgeev(M, compute_vl=1, compute_vr=1, lwork=_lwork("geev", M.shape[0]))
    if info != 0:
        raise np.linalg.LinAlgError("eig algorithm (geev) did not converge")
    if wi.any():
        vl, vr = _complex_eigvecs(wi, vl), _complex_eigvecs(wi, vr)
    return wr + 1j * wi, vl, vr


def _axis_failure(Hb, scale, axis_tol):
    """True if ``Hb`` has an eigenvalue on the imaginary axis (or non-finite) in the sense
    of :func:`_on_axis` (eigenvalues and eigenvectors from :func:`_eig_lr`)."""
    ev, vl, vr = _eig_lr(Hb)
    if not np.isfinite(ev).all():
        return True
    return bool(_on_axis(ev, vl, vr, scale, damping=axis_tol).any())


def _ric_core(H, axis_tol, graph_rcond):
    """Check-free core of :func:`_riccati_rcond` for a float64 ``H`` of even order (overwritten).

    LAPACK is called directly with scipy's workspace sizes: ``dgebal`` (scaling only, as
    ``scipy.linalg.matrix_balance(permute=False)``), ``dgees`` ordered by ``Re lam < 0``
    (``scipy.linalg.schur(sort='lhp')``) and, when the smallest ``|Re lam|`` of the Schur
    form lies between ``AXIS_SURE`` and ``AXIS_CLEAR`` times ``||Hb||_1`` (or ``dgees``
    failed), ``dgeev`` with eigenvectors for the imaginary-axis test of :func:`_on_axis`
    (``scipy.linalg.eig``).  A LAPACK failure raises ``numpy.linalg.LinAlgError`` as those
    functions do (after the axis test: an ``H`` with axis eigenvalues gives None).
    """
    n2 = H.shape[0]
    n = n2 // 2
    if n == 0:
        return np.zeros((0, 0)), 1.0
    if not np.isfinite(H).all():
        return None
    # diagonal similarity scaling (eigenvalues unchanged) keeps ||H|| and hence
    # the imaginary-axis tolerance meaningful when R^-1 has a large block
    Hb, _, _, sc, info = _lapack.dgebal(H, scale=1, permute=0, overwrite_a=1)
    if info < 0:
        raise np.linalg.LinAlgError(f"dgebal: illegal argument {-info}")
    scale = max(1.0, float(np.add.reduce(np.abs(Hb), axis=0).max()))      # ||Hb||_1
    _, sdim, wr, wi, Z, _, info = _lapack.dgees(_lhp, Hb, lwork=_lwork("gees", n2), overwrite_a=0, sort_t=1)
    finite = math.isfinite(wr.sum() + wi.sum()) or (np.isfinite(wr).all() and np.isfinite(wi).all())
    gap = np.abs(wr).min() / scale if info == 0 and finite else math.nan
    if gap <= AXIS_SURE:
        return None
    if not (gap > AXIS_CLEAR and axis_tol < AXIS_CLEAR) and _axis_failure(Hb, scale, axis_tol):
        return None
    if info != 0:
        raise np.linalg.LinAlgError(f"Schur form / reordering failed (gees info {info})")
    if sdim != n:
        return None
    V = sc[:, None] * Z[:, :n]                     # stable subspace of H
    V = V / np.sqrt(np.add.reduce(V * V, axis=0, keepdims=True))     # unit columns (numpy.linalg.norm)
    U11, U21 = V[:n], V[n:]
    s = _svdvals(U11)
    rc = 1.0 / (s[0] / s[-1]) if s[-1] > 0 else 0.0
    if not rc >= graph_rcond:
        return None
    X = _gesv(U11.T, U21.T).T
    X = 0.5 * (X + X.T)
    return X, float(rc)


def _svdvals(M):
    """Singular values (descending) of a real ``M``: LAPACK ``dgesdd`` without vectors and with
    the optimal workspace, the call behind ``numpy.linalg.svd(M, compute_uv=False)``."""
    key = ("gesdd0",) + M.shape
    if key not in _LWORK:
        _LWORK[key] = int(_lapack.dgesdd_lwork(M.shape[0], M.shape[1], compute_uv=0)[0].real)
    _, s, _, info = _lapack.dgesdd(M, compute_uv=0, lwork=_LWORK[key])
    if info != 0:
        raise np.linalg.LinAlgError("SVD did not converge" if info > 0 else f"dgesdd: illegal argument {-info}")
    return s


def _psd(X, tol=1e-8):
    """``X`` (symmetric) is positive semidefinite up to ``tol`` relative: smallest eigenvalue
    ``>= -tol * max(1, max |eig|)``.  Eigenvalues (ascending) by LAPACK ``dsyevd`` on the lower
    triangle without vectors, with the optimal workspace: the call behind
    ``numpy.linalg.eigvalsh``."""
    n = X.shape[0]
    if n == 0:
        return True
    key = ("syevd0", n)
    if key not in _LWORK:
        _LWORK[key] = int(_lapack.dsyevd_lwork(n, compute_v=0, lower=1)[0])
    w, _, info = _lapack.dsyevd(X, compute_v=0, lower=1, lwork=_LWORK[key])
    if info != 0:
        raise np.linalg.LinAlgError("Eigenvalues did not converge" if info > 0
                                    else f"dsyevd: illegal argument {-info}")
    lo, hi = float(w[0]), float(w[-1])
    return bool(lo >= -tol * max(1.0, -lo, hi))


def lft_lower(P, K, nmeas: int, ncon: int) -> control.StateSpace:
    """Closed loop ``F_l(P, K)`` from ``w`` to ``z`` with ``u = K y`` (our own code).

    Handles ``D22 != 0`` (raises :class:`SynthesisError` if ``I - D22 DK`` is
    singular, i.e. the loop is ill-posed).  Signal names of ``w`` and ``z``
    are taken from ``P``.  ``K`` must be ``ncon x nmeas`` and share ``P``'s timebase
    (SynthesisInputError otherwise).
    """
    P, K = _plant_arg(P, "P"), _plant_arg(K, "K")
    nmeas, ncon = _count(nmeas, "nmeas"), _count(ncon, "ncon")
    if ncon > P.ninputs or nmeas > P.noutputs:
        raise SynthesisInputError(f"ncon/nmeas: P has {P.ninputs} inputs and {P.noutputs} outputs, "
                                  f"got ncon={ncon}, nmeas={nmeas}", "ncon")
    if K.ninputs != nmeas or K.noutputs != ncon:
        raise SynthesisInputError(f"K: must map the {nmeas} measurements to the {ncon} controls "
                                  f"({ncon}x{nmeas}), got {K.noutputs}x{K.ninputs}", "K")
    if K.nstates and _is_discrete(P) != _is_discrete(K):
        raise SynthesisInputError(f"K: sampling time {K.dt} does not match P's {P.dt}", "K")
    mats = _lft_matrices(*(np.asarray(M, dtype=float) for M in (P.A, P.B, P.C, P.D, K.A, K.B, K.C, K.D)),
                         nmeas, ncon)
    return _closed_loop_ss(P, mats, ncon, nmeas)


def _lft_matrices(A, B, C, D, Ak, Bk, Ck, Dk, nmeas, ncon):
    """``(Acl, Bcl, Ccl, Dcl)`` of ``F_l(P, K)`` from float arrays (no checks; the formulas of
    :func:`lft_lower`).  SynthesisError if ``I - D22 DK`` is singular."""
    m1 = B.shape[1] - ncon
    p1 = C.shape[0] - nmeas
    B1, B2 = B[:, :m1], B[:, m1:]
    C1, C2 = C[:p1], C[p1:]
    D11, D12 = D[:p1, :m1], D[:p1, m1:]
    D21, D22 = D[p1:, :m1], D[p1:, m1:]
    M = np.eye(nmeas) - D22 @ Dk
    if np.linalg.cond(M) > 1e12:
        raise SynthesisError("closed loop is ill-posed: I - D22*DK is singular")
    Mi = np.linalg.inv(M)
    # y = Mi (C2 x + D22 Ck xk + D21 w);  u = Ck xk + Dk y
    Yx, Yk, Yw = Mi @ C2, Mi @ D22 @ Ck, Mi @ D21
    Ux, Uk, Uw = Dk @ Yx, Ck + Dk @ Yk, Dk @ Yw
    n = A.shape[0]
    Acl = np.empty((n + Ak.shape[0],) * 2)
    Acl[:n, :n] = A + B2 @ Ux
    Acl[:n, n:] = B2 @ Uk
    Acl[n:, :n] = Bk @ Yx
    Acl[n:, n:] = Ak + Bk @ Yk
    Bcl = np.vstack([B1 + B2 @ Uw, Bk @ Yw])
    Ccl = np.hstack([C1 + D12 @ Ux, D12 @ Uk])
    Dcl = D11 + D12 @ Uw
    return Acl, Bcl, Ccl, Dcl


def _closed_loop_ss(P, mats, ncon, nmeas):
    """The closed loop ``mats = (Acl, Bcl, Ccl, Dcl)`` as a StateSpace with ``P``'s timebase and
    the names of ``P``'s exogenous inputs and performance outputs."""
    ins = _labels(P, "input")
    outs = _labels(P, "output")
    kw = {}
    if ins is not None and outs is not None:
        kw = dict(inputs=ins[:P.ninputs - ncon], outputs=outs[:P.noutputs - nmeas])
    return control.ss(*mats, P.dt, **kw)


# ----------------------------------------------------------------------------
# plant checks
# ----------------------------------------------------------------------------

#: Relative damping ``|Re lam| / |lam|`` below which an eigenvalue counts as on the
#: imaginary axis in the axis-zero tests (a damping ratio of 1e-9 is physically absent).
AXIS_DAMPING_TOL = 1e-9

#: Multiple of ``eps * scale`` (``scale`` = norm of the matrices tested) below which the
#: real part of an eigenvalue is indistinguishable from zero (eigenvalue accuracy floor).
AXIS_FLOOR_EPS = 500.0


def _eig_error_bounds(ev, vl, vr, scale):
    """First-order error bound ``eps * scale * cond(lam)`` of each computed eigenvalue.

    ``cond(lam) = ||y|| ||x|| / |y^H x|`` (Wilkinson's eigenvalue condition number, right
    and left eigenvectors ``x``, ``y``); for a (nearly) defective eigenvalue the computed
    condition number is of order ``1/sqrt(eps)`` and the bound grows to the actual
    ``sqrt(eps)``-sized perturbation of a Jordan block (the condition number is capped
    at ``1/sqrt(eps)``, the size-2 Jordan block value, so an exactly defective eigenvalue
    gets the bound ``sqrt(eps) * scale``).
    """
    eps = np.finfo(float).eps
    num = np.linalg.norm(vl, axis=0) * np.linalg.norm(vr, axis=0)
    den = np.abs(np.sum(vl.conj() * vr, axis=0))
    with np.errstate(divide="ignore", invalid="ignore"):
        cond = np.where(den > 0, num / np.maximum(den, 1e-300), np.inf)
    return eps * scale * np.minimum(cond, 1.0 / math.sqrt(eps))


def _on_axis(ev, vl, vr, scale, damping=None):
    """Mask of eigenvalues indistinguishable from the imaginary axis.

    ``lam`` is on the axis if ``|Re lam| <= AXIS_DAMPING_TOL * |lam|`` (relative damping),
    or ``|Re lam|`` is below the accuracy floor ``max(AXIS_FLOOR_EPS * eps * scale,
    10 * eps * scale * cond(lam))``.  The test is relative to the eigenvalue's own
    magnitude, so a slow but well-damped mode (a weight pole at ``s = -1e-6`` in a plant
    whose matrices are of size 1e5) is off the axis, while a (possibly defective) pole
    at ``s = 0`` whose computed value is perturbed by rounding is on it.  ``damping``
    overrides :data:`AXIS_DAMPING_TOL`.
    """
    eps = np.finfo(float).eps
    damping = AXIS_DAMPING_TOL if damping is None else damping
    floor = np.maximum(AXIS_FLOOR_EPS * eps * scale, 10.0 * _eig_error_bounds(ev, vl, vr, scale))
    return (np.abs(ev.real) <= damping * np.abs(ev)) | (np.abs(ev.real) <= floor)


def _pbh_region_clear(A, B, region, ev=None) -> bool:
    """True if the rank test of :func:`_pbh_bad_modes` on ``(A, B)`` is certain to find nothing.

    Decided from eigenvalues without eigenvectors (``ev``: the eigenvalues of ``A`` or of
    ``A^T``, computed if None), with ``ub = max(1, ||A||_F, ||B||_F)`` (Frobenius bounds the
    2-norm ``scale`` of the full test from above):

    * every ``lam`` has ``|Re lam| > AXIS_CLEAR ub`` and relative damping
      ``> 10 AXIS_DAMPING_TOL``: the region's axis floor is at most ``10 sqrt(eps) scale``
      (1.5e-7 scale, the condition-number cap), so none is on the axis, and for ``"axis"``
      nothing is selected;
    * ``"closed_rhp"``: the selected eigenvalues are then exactly those with ``Re lam > 0``;
      each passes the rank test if ``sigma_n([A - lam I, B]) > AXIS_CLEAR ub``, since the
      test's threshold is at most ``max(1e-8, 1e3 eps, 10 sqrt(eps)) scale``.

    Under the error model of :data:`AXIS_CLEAR` (computed eigenvalues accurate to well below
    these margins, so ``sigma_n`` moves by less than them too) the verdict is the same
    whichever eigenvalue computation (with or without eigenvectors) produced ``lam``.
    """
    if ev is None:
        ev = _eigvals(A)
    if not np.isfinite(ev).all():
        return False
    ub = max(1.0, math.sqrt(float(np.sum(A * A))), math.sqrt(float(np.sum(B * B))))
    are = np.abs(ev.real)
    if not (are.min() > AXIS_CLEAR * ub and (are > 10.0 * AXIS_DAMPING_TOL * np.abs(ev)).all()):
        return False
    if region == "axis":
        return True
    n = A.shape[0]
    for lam in ev[ev.real > 0]:
        M = np.hstack([A - lam * np.eye(n), B])
        if np.linalg.svd(M, compute_uv=False)[n - 1] <= AXIS_CLEAR * ub:
            return False
    return True


def _pbh_bad_modes(A, B, *, region="closed_rhp", ev=None):
    """Eigenvalues of A in the region that fail the PBH rank test rank[A - lam I, B] = n.

    ``region="closed_rhp"``: ``Re lam >= 0`` or on the imaginary axis in the sense of
    :func:`_on_axis` (stabilisability/detectability: a slow but stable mode, e.g. a weight
    pole at ``-1e-6`` in a D-scaled plant of size 1e4, needs no control);
    ``region="axis"``: eigenvalues on the imaginary axis in the sense of :func:`_on_axis`
    (relative damping below :data:`AXIS_DAMPING_TOL` or real part within the eigenvalue
    accuracy floor).  ``scale = max(1, ||A||_2, ||B||_2)``.

    Rank test: ``[A - lam I, B]`` is rank deficient when its n-th singular value is
    ``<= 1e-8 * scale``, but at most ``0.1 * gap`` (``gap`` = distance from ``lam`` to the
    nearest eigenvalue outside ``lam``'s cluster of numerically coincident eigenvalues,
    those within ten error bounds): a neighbouring mode at distance ``gap`` (say a weight
    pole at ``-1e-6`` next to an integrator) lowers the singular value to about ``gap``
    whether or not ``lam`` itself is controllable, so the test is only asked to
    distinguish what the spectrum separates; and never below the accuracy floor
    ``max(1e3 eps scale, 10 * err(lam))`` of a truly uncontrollable mode.

    ``ev``: optional eigenvalues of ``A`` (or of ``A^T``) for the shortcut
    :func:`_pbh_region_clear`, which returns ``[]`` without eigenvectors or rank tests when
    every eigenvalue is far outside the region.
    """
    n = A.shape[0]
    bad = []
    if n == 0:
        return bad
    if _pbh_region_clear(A, B, region, ev):
        return bad
    eps = np.finfo(float).eps
    scale = max(1.0, np.linalg.norm(A, 2), np.linalg.norm(B, 2) if B.size else 0.0)
    ev, vl, vr = _eig_lr(A)
    err = _eig_error_bounds(ev, vl, vr, scale)
    if region == "axis":
        sel = _on_axis(ev, vl, vr, scale)
    else:  # the closed RHP: Re >= 0, or on the axis in the relative sense (a slow stable pole is not)
        sel = (ev.real >= 0) | _on_axis(ev, vl, vr, scale)
    for i in np.flatnonzero(sel):
        lam = ev[i]
        dist = np.abs(ev - lam)
        other = dist > 10.0 * (err + err[i])
        gap = float(dist[other].min()) if np.any(other) else math.inf
        thresh = max(min(1e-8 * scale, 0.1 * gap), 1e3 * eps * scale, 10.0 * float(err[i]))
        M = np.hstack([A - lam * np.eye(n), B]).astype(complex)
        s = np.linalg.svd(M, compute_uv=False)
        if s[n - 1] <= thresh:
            bad.append(complex(lam))
    return bad


def check_plant(P, nmeas: int, ncon: int):
    """Check the standard H-infinity assumptions; raise SynthesisError if violated.

    Returns the partitioned matrices ``(A, B1, B2, C1, C2, D11, D12, D21, D22)``.
    Bad arguments (non-finite or huge matrices, ``nmeas``/``ncon`` not integers >= 1)
    raise :class:`SynthesisInputError`.
    """
    return _check_plant(_plant_arg(P, "P"), _count(nmeas, "nmeas"), _count(ncon, "ncon"))


def _check_plant(P, nmeas, ncon):
    """:func:`check_plant` for an already validated StateSpace ``P`` and counts."""
    if _is_discrete(P):
        raise SynthesisInputError(
            "P: hinfsyn handles continuous-time plants only; for a discrete-time plant use "
            "avis_design.synthesis.dhinfsyn (exact bilinear transform)", "P")
    A, B, C, D = (np.asarray(M, dtype=float) for M in (P.A, P.B, P.C, P.D))
    m, p = B.shape[1], C.shape[0]
    if not (0 < ncon < m) or not (0 < nmeas < p):
        raise SynthesisInputError(
            f"ncon/nmeas: need 0 < ncon < ninputs ({m}) and 0 < nmeas < noutputs ({p}): P must have "
            f"at least one exogenous input w and one performance output z besides u and y; "
            f"got ncon={ncon}, nmeas={nmeas}", "ncon" if not 0 < ncon < m else "nmeas")
    m1, p1 = m - ncon, p - nmeas
    B1, B2 = B[:, :m1], B[:, m1:]
    C1, C2 = C[:p1], C[p1:]
    D11, D12 = D[:p1, :m1], D[:p1, m1:]
    D21, D22 = D[p1:, :m1], D[p1:, m1:]

    s12 = np.linalg.svd(D12, compute_uv=False)
    if D12.shape[0] < D12.shape[1] or s12.size == 0 or s12[-1] <= 1e-10 * max(1.0, s12[0]):
        raise SynthesisError(
            f"D12 ({D12.shape[0]}x{D12.shape[1]}, singular values {np.round(s12, 12).tolist()}) "
            "is not full column rank: every control input must appear directly in the "
            "performance output z (singular problem). Add a control-effort weight "
            "(e.g. W2 / W_u with nonzero high-frequency gain, or a small constant eps*u in z)")
    s21 = np.linalg.svd(D21, compute_uv=False)
    if D21.shape[1] < D21.shape[0] or s21.size == 0 or s21[-1] <= 1e-10 * max(1.0, s21[0]):
        raise SynthesisError(
            f"D21 ({D21.shape[0]}x{D21.shape[1]}, singular values {np.round(s21, 12).tolist()}) "
            "is not full row rank: every measurement must be corrupted directly by an "
            "exogenous input (singular problem). Add measurement noise "
            "(an extra input w_n entering y through eps*I)")
    ev_a = _eigvals(A) if A.shape[0] else None      # shortcut data of both PBH tests on A
    bad = _pbh_bad_modes(A, B2, ev=ev_a)
    if bad:
        raise SynthesisError(
            f"(A, B2) is not stabilisable: mode(s) {bad} cannot be moved by u. Typical cause: "
            "a weight with a pole on the imaginary axis or in the RHP (e.g. an integrator in "
            "W1) that u does not drive; shift weight poles into the open LHP (s -> s + eps)")
    bad = _pbh_bad_modes(A.T, C2.T, ev=ev_a)
    if bad:
        raise SynthesisError(
            f"(C2, A) is not detectable: mode(s) {bad} are not seen by y. Typical cause: a "
            "control weight W2/W3 with a pole on the imaginary axis or RHP; shift it into "
            "the open LHP, or measure the mode")
    # imaginary-axis zeros of P12 = (A, B2, C1, D12): unobservable axis modes of
    # (C1 - D12 D12^+ C1, A - B2 D12^+ C1)
    D12p = np.linalg.pinv(D12)
    At = A - B2 @ D12p @ C1
    Ct = C1 - D12 @ D12p @ C1
    bad = _pbh_bad_modes(At.T, Ct.T, region="axis")
    if bad:
        raise SynthesisError(
            f"P12 (u -> z) has invariant zero(s) on the imaginary axis at s = {bad}: the "
            "H-infinity Riccati equation has no stabilising solution. Typical cause: a "
            "plant zero or a weight pole/zero on the axis (e.g. an integrator in W1 and "
            "an integrator in G); shift the weight's poles/zeros slightly off the axis")
    D21p = np.linalg.pinv(D21)
    Ah = A - B1 @ D21p @ C2
    Bh = B1 - B1 @ D21p @ D21
    bad = _pbh_bad_modes(Ah, Bh, region="axis")
    if bad:
        raise SynthesisError(
            f"P21 (w -> y) has invariant zero(s) on the imaginary axis at s = {bad}: the "
            "filter Riccati equation has no stabilising solution. Typical cause: a "
            "disturbance/noise weight with a pole or zero on the axis; shift it off the axis")
    return A, B1, B2, C1, C2, D11, D12, D21, D22


# ----------------------------------------------------------------------------
# normalisation and Glover-Doyle formulas
# ----------------------------------------------------------------------------

@dataclass
class _Normalised:
    A: np.ndarray
    B1: np.ndarray
    B2: np.ndarray
    C1: np.ndarray
    C2: np.ndarray
    D11: np.ndarray
    D22: np.ndarray
    Tu: np.ndarray   # u = Tu u_n
    Ty: np.ndarray   # y_n = Ty y


def _normalise(A, B1, B2, C1, C2, D11, D12, D21, D22) -> _Normalised:
    m2 = B2.shape[1]
    p2 = C2.shape[0]
    U, s, Vt = np.linalg.svd(D12, full_matrices=True)       # D12 = U[:, :m2] diag(s) Vt
    Uperm = np.hstack([U[:, m2:], U[:, :m2]])               # identity block at the bottom
    Tu = Vt.T @ np.diag(1.0 / s)
    U2, s2, V2t = np.linalg.svd(D21, full_matrices=True)    # D21 = U2 diag(s2) V2t[:p2]
    V2 = V2t.T
    Vperm = np.hstack([V2[:, p2:], V2[:, :p2]])
    Ty = np.diag(1.0 / s2) @ U2.T
    return _Normalised(
        A=A, B1=B1 @ Vperm, B2=B2 @ Tu, C1=Uperm.T @ C1, C2=Ty @ C2,
        D11=Uperm.T @ D11 @ Vperm, D22=Ty @ D22 @ Tu, Tu=Tu, Ty=Ty)


def _gamma_d(N: _Normalised):
    p1, m1 = N.D11.shape
    m2, p2 = N.B2.shape[1], N.C2.shape[0]
    D1 = N.D11[: p1 - m2, :]          # [D1111, D1112]
    D2 = N.D11[:, : m1 - p2]          # [D1111; D1121]
    return max(_smax(D1), _smax(D2))


def _riccati_pair(N: _Normalised, gamma):
    """X_inf, Y_inf and the gains F, L of the normalised problem at ``gamma``.

    Returns ``((X, Y, F, L), "feasible")`` or ``(None, reason)``.
    """
    try:
        return _riccati_pair_unchecked(N, gamma)
    except np.linalg.LinAlgError as exc:
        return None, f"singular matrix at gamma = {gamma:.6g} (at the D11 bound?): {exc}"


@dataclass
class _GammaFree:
    """The gamma-independent parts of the two Hamiltonians of :func:`_riccati_pair`.

    ``R(gamma) = D1dot^T D1dot - diag(gamma^2 I_m1, 0)`` and
    ``Rt(gamma) = Ddot1 Ddot1^T - diag(gamma^2 I_p1, 0)`` differ from the stored Gram
    matrices only on the first ``m1`` / ``p1`` diagonal entries; every product that does
    not involve ``R^-1`` / ``Rt^-1`` is formed here once per plant.
    """

    B: np.ndarray        # [B1, B2]
    C: np.ndarray        # [C1; C2]
    Gx: np.ndarray       # D1dot^T D1dot
    Gy: np.ndarray       # Ddot1 Ddot1^T
    D1dotT_C1: np.ndarray
    B1_Ddot1T: np.ndarray
    Ddot1_B1T: np.ndarray
    D1dot: np.ndarray
    D1dotT: np.ndarray
    Ddot1: np.ndarray
    Ddot1T: np.ndarray
    BT: np.ndarray
    AT: np.ndarray
    CT: np.ndarray
    B1T: np.ndarray
    C1T: np.ndarray
    Ip1: np.ndarray
    Im1: np.ndarray
    Ex: np.ndarray       # diag(I_m1, 0): R(gamma) = Gx - gamma^2 Ex
    Ey: np.ndarray       # diag(I_p1, 0): Rt(gamma) = Gy - gamma^2 Ey
    first: str = "X"     # Hamiltonian tested first (the one that failed last)


def _gamma_free(N: _Normalised) -> _GammaFree:
    """The :class:`_GammaFree` data of ``N``, formed on first use and kept on ``N``."""
    pre = N.__dict__.get("_pre")
    if pre is not None:
        return pre
    A, B1, B2, C1, C2, D11 = N.A, N.B1, N.B2, N.C1, N.C2, N.D11
    p1, m1 = D11.shape
    m2, p2 = B2.shape[1], C2.shape[0]
    B = np.hstack([B1, B2])
    C = np.vstack([C1, C2])
    D1dot = np.hstack([D11, np.vstack([np.zeros((p1 - m2, m2)), np.eye(m2)])])
    Ddot1 = np.vstack([D11, np.hstack([np.zeros((p2, m1 - p2)), np.eye(p2)])])
    D1dotT_C1 = D1dot.T @ C1
    B1_Ddot1T = B1 @ Ddot1.T
    pre = _GammaFree(
        B=B, C=C, Gx=D1dot.T @ D1dot, Gy=Ddot1 @ Ddot1.T,
        D1dotT_C1=D1dotT_C1, B1_Ddot1T=B1_Ddot1T, Ddot1_B1T=Ddot1 @ B1.T, D1dot=D1dot, D1dotT=D1dot.T,
        Ddot1=Ddot1, Ddot1T=Ddot1.T, BT=B.T,
        AT=A.T, CT=C.T, B1T=B1.T, C1T=C1.T, Ip1=np.eye(p1), Im1=np.eye(m1),
        Ex=np.diag(np.r_[np.ones(m1), np.zeros(m2)]), Ey=np.diag(np.r_[np.ones(p1), np.zeros(p2)]))
    N.__dict__["_pre"] = pre
    return pre


def _hamiltonian(A11, A12, A21):
    """``[[A11, A12], [A21, -A11^T]]`` as a Fortran-ordered array (LAPACK works on it in place)."""
    n = A11.shape[0]
    H = np.empty((2 * n, 2 * n), order="F")
    H[:n, :n] = A11
    H[:n, n:] = A12
    H[n:, :n] = A21
    H[n:, n:] = -A11.T
    return H


def _x_side(N: _Normalised, pre: _GammaFree, R):
    """``(X_inf, rcond)`` from the ``X`` Hamiltonian, or the reason it fails (a string)."""
    # a solve per right-hand side, as a multi-column solve may round differently
    Ax = N.A - pre.B @ _gesv(R, pre.D1dotT_C1)
    Hx = _hamiltonian(Ax, -pre.B @ _gesv(R, pre.BT),
                      -pre.C1T @ (pre.Ip1 - pre.D1dot @ _gesv(R, pre.D1dotT)) @ N.C1)
    return _psd_solution(Hx, "X")


def _y_side(N: _Normalised, pre: _GammaFree, Rt):
    """``(Y_inf, rcond)`` from the dual ``Y`` Hamiltonian, or the reason it fails (a string)."""
    Ay = pre.AT - pre.CT @ _gesv(Rt, pre.Ddot1_B1T)
    Hy = _hamiltonian(Ay, -pre.CT @ _gesv(Rt, pre.C),
                      -N.B1 @ (pre.Im1 - pre.Ddot1T @ _gesv(Rt, pre.Ddot1)) @ pre.B1T)
    return _psd_solution(Hy, "Y")


def _psd_solution(H, name: str):
    """``(X, rcond)``, the stabilising solution of Hamiltonian ``H`` if it is positive
    semidefinite, else the reason (a string naming ``name``'s Hamiltonian or solution)."""
    out = _ric_core(H, 1e-9, 1e-12)
    if out is None:
        return f"{name} Hamiltonian has imaginary-axis eigenvalues or no graph subspace"
    if not _psd(out[0]):
        return f"{name}_inf is not positive semidefinite"
    return out


def _riccati_pair_unchecked(N: _Normalised, gamma):
    """Glover-Doyle tests at ``gamma`` (module docstring, items 2-4).

    ``X`` Hamiltonian ``[[A - B R^-1 D1dot^T C1, -B R^-1 B^T],
    [-C1^T (I - D1dot R^-1 D1dot^T) C1, -(.)^T]]``, the ``Y`` Hamiltonian its dual with
    ``Rt`` (ZDG section 17.2; ``R``, ``Rt`` as in :class:`_GammaFree`).  The products that
    do not depend on ``gamma`` come from :func:`_gamma_free`, formed once per plant; the
    Riccati solutions come from :func:`_ric_core`.  Feasible iff both Hamiltonian tests
    pass and ``rho(X Y) < gamma^2``: the two tests are independent, so the side that
    failed at the previous level of the same plant is tried first (a bisection's
    infeasible levels tend to fail the same way) and the other is skipped if it fails.
    """
    pre = _gamma_free(N)
    n = N.A.shape[0]
    p1, m1 = N.D11.shape
    g2 = gamma**2
    R = pre.Gx - g2 * pre.Ex          # exact: only the first m1 diagonal entries change
    Rt = pre.Gy - g2 * pre.Ey
    got = {}
    for side in ((pre.first, "Y" if pre.first == "X" else "X")):
        out = _x_side(N, pre, R) if side == "X" else _y_side(N, pre, Rt)
        if isinstance(out, str):
            pre.first = side
            return None, out
        got[side] = out
    (X, rc_x), (Y, rc_y) = got["X"], got["Y"]
    rho = float(np.abs(_eigvals(X @ Y)).max()) if n else 0.0
    if rho >= gamma**2 * (1.0 - 1e-9):
        return None, f"rho(X Y) = {rho:.6g} >= gamma^2 = {gamma**2:.6g}"
    F = -_gesv(R, pre.D1dotT_C1 + pre.B.T @ X)
    L = -_gesv(Rt.T, (pre.B1_Ddot1T + Y @ pre.C.T).T).T
    return (X, Y, F, L, rc_x, rc_y), "feasible"


def _central_controller(N: _Normalised, gamma, X, Y, F, L):
    """Central controller (Q = 0) of ZDG Thm 17.1 for the normalised plant, D22 = 0."""
    A, B1, B2, C2, D11 = N.A, N.B1, N.B2, N.C2, N.D11
    n = A.shape[0]
    p1, m1 = D11.shape
    m2, p2 = B2.shape[1], C2.shape[0]
    B = np.hstack([B1, B2])
    a, b = p1 - m2, m1 - p2
    D1111, D1112 = D11[:a, :b], D11[:a, b:]
    D1121, D1122 = D11[a:, :b], D11[a:, b:]
    g2 = gamma**2
    Ga = g2 * np.eye(a) - D1111 @ D1111.T
    Gb = g2 * np.eye(b) - D1111.T @ D1111
    Dh11 = -D1121 @ D1111.T @ _solve(Ga, D1112) - D1122
    M12 = np.eye(m2) - D1121 @ _solve(Gb, D1121.T)
    N21 = np.eye(p2) - D1112.T @ _solve(Ga, D1112)
    Dh12 = np.linalg.cholesky(0.5 * (M12 + M12.T))          # Dh12 Dh12^T = M12
    Dh21 = np.linalg.cholesky(0.5 * (N21 + N21.T)).T        # Dh21^T Dh21 = N21
    F12 = F[b:m1, :]
    F2 = F[m1:, :]
    L12 = L[:, a:p1]
    L2 = L[:, p1:]
    Z = np.linalg.inv(np.eye(n) - Y @ X / g2)
    Bh2 = Z @ (B2 + L12) @ Dh12
    Ch2 = -Dh21 @ (C2 + F12)
    Bh1 = -Z @ L2 + Bh2 @ np.linalg.solve(Dh12, Dh11)
    Dh21i_Ch2 = np.linalg.solve(Dh21, Ch2)
    Ch1 = F2 + Dh11 @ Dh21i_Ch2
    Ah = A + B @ F + Bh1 @ Dh21i_Ch2
    return Ah, Bh1, Ch1, Dh11


def _controller_original(N: _Normalised, gamma, sol):
    Ak, Bk, Ck, Dk = _central_controller(N, gamma, *sol[:4])
    # loop shift for D22: u_n = K0 (y_n - D22n u_n)
    D22 = N.D22
    M = np.eye(D22.shape[1]) + Dk @ D22
    if np.linalg.cond(M) > 1e12:
        raise SynthesisError("loop shifting of D22 failed: I + DK*D22 is singular")
    Mi = np.linalg.inv(M)
    Ak2 = Ak - Bk @ D22 @ Mi @ Ck
    Bk2 = Bk - Bk @ D22 @ Mi @ Dk
    Ck2 = Mi @ Ck
    Dk2 = Mi @ Dk
    # back to the original u and y:  u = Tu u_n,  y_n = Ty y
    return Ak2, Bk2 @ N.Ty, N.Tu @ Ck2, N.Tu @ Dk2 @ N.Ty


# ----------------------------------------------------------------------------
# gamma bisection
# ----------------------------------------------------------------------------

def _bisect(feasible, lo, hi, rtol, abs_floor, max_iter=200):
    """Bisection for the smallest feasible gamma; feasible(hi) must be True.

    Geometric midpoints when lo > 0.  Stops when hi - lo <= rtol * hi or
    hi <= abs_floor.  Returns (lo, hi, n_evaluations).
    """
    it = 0
    while hi - lo > rtol * hi and hi > abs_floor and it < max_iter:
        mid = math.sqrt(lo * hi) if lo > 0 else 0.1 * hi
        if feasible(mid):
            hi = mid
        else:
            lo = mid
        it += 1
    return lo, hi, it


@dataclass
class HinfResult:
    """Result of :func:`hinfsyn` and :func:`hinf_controller`.

    Unpacks like python-control's ``control.hinfsyn``::

        K, CL, gam, rcond = hinfsyn(P, nmeas, ncon)

    (``result[0]`` .. ``result[3]`` index the same 4-tuple).

    Attributes
    ----------
    K : controller ``u = K y`` (control.StateSpace, continuous time), inputs
        named like ``P``'s measurements, outputs like ``P``'s controls.
    CL : closed loop ``w -> z`` = ``F_l(P, K)`` with ``P``'s signal names.
    gamma : H-infinity norm of ``CL`` recomputed by SLICOT ``AB13DD`` (slycot ``ab13dd``,
        relative accuracy :data:`VERIFY_RTOL`; :func:`avis_design.synthesis.norms.hinf_norm`
        if SLICOT fails), not a solver's claim.
    gamma_opt_bounds : ``(lower, upper)`` bisection bracket of the optimal
        gamma: ``lower`` infeasible (or the D11 bound), ``upper`` feasible
        (:func:`hinf_controller`: ``(nan, gamma_design)``, no bisection).
    gamma_design : gamma at which the central-controller formulas were evaluated.
    X, Y : stabilising solutions ``X_inf``, ``Y_inf`` at ``gamma_design`` for the
        normalised plant (same state coordinates as ``P``).
    n_iter : number of feasibility tests.
    rcond : 4 reciprocal condition numbers, in python-control / SLICOT SB10AD order:
        ``[0]`` of the control transformation ``Tu`` (``= sigma_min/sigma_max`` of
        ``D12``), ``[1]`` of the measurement transformation ``Ty`` (of ``D21``),
        ``[2]``, ``[3]`` of the matrix ``U11`` of the stable invariant subspace
        ``[U11; U21]`` of the X and Y Hamiltonians (``X = U21 U11^-1``).  The last two
        measure how close the Riccati solutions are to blowing up (small near the
        optimal gamma); they are not SLICOT's Riccati condition estimates.
    """

    K: control.StateSpace
    CL: control.StateSpace
    gamma: float
    gamma_opt_bounds: tuple
    gamma_design: float
    X: np.ndarray
    Y: np.ndarray
    n_iter: int = 0
    rcond: np.ndarray = field(default_factory=lambda: np.full(4, math.nan))

    def _as_tuple(self):
        return (self.K, self.CL, self.gamma, self.rcond)

    def __iter__(self):
        return iter(self._as_tuple())

    def __getitem__(self, index):
        return self._as_tuple()[index]

    def __len__(self):
        return 4


def _plant_and_partition(P, nmeas, ncon):
    """``(StateSpace, nmeas, ncon)`` from a StateSpace with counts or a GeneralizedPlant."""
    from .plants import GeneralizedPlant

    if isinstance(P, GeneralizedPlant):
        for label, given, own in (("nmeas", nmeas, P.nmeas), ("ncon", ncon, P.ncon)):
            if given is not None and _count(given, label) != own:
                raise SynthesisInputError(
                    f"{label}: the GeneralizedPlant has {label}={own}, got {given}; omit it or pass {own}",
                    label)
        return _plant_arg(P.P, "P"), P.nmeas, P.ncon
    P = _plant_arg(P, "P")
    if nmeas is None or ncon is None:
        label = "nmeas" if nmeas is None else "ncon"
        raise SynthesisInputError(f"{label}: required unless P is a GeneralizedPlant", label)
    return P, _count(nmeas, "nmeas"), _count(ncon, "ncon")


def _rcond_transforms(parts):
    D12, D21 = parts[6], parts[7]
    s12 = np.linalg.svd(D12, compute_uv=False)
    s21 = np.linalg.svd(D21, compute_uv=False)
    return float(s12[-1] / s12[0]), float(s21[-1] / s21[0])


def _eigvals(M):
    """Eigenvalues of a real square ``M`` (order >= 1): LAPACK ``dgeev`` without eigenvectors and
    with the optimal workspace, the call behind ``numpy.linalg.eigvals``."""
    wr, wi, _, _, info = _lapack.dgeev(M, compute_vl=0, compute_vr=0, lwork=_lwork("geev0", M.shape[0]))
    if info != 0:
        raise np.linalg.LinAlgError("eig algorithm (geev) did not converge")
    return wr + 1j * wi


def _closed_loop_stable(Acl) -> bool:
    """Internal stability of a continuous closed loop, by a tolerance relative to its scale.

    ``Ab`` = ``Acl`` diagonally balanced (LAPACK ``dgebal``, scaling only: same eigenvalues,
    as in :func:`_ric_core`), ``scale = max(1, ||Ab||_1)``.  Stable iff every eigenvalue
    ``lam`` has ``Re lam < 0`` and is off the imaginary axis in the sense of
    :func:`_on_axis` (relative damping above :data:`AXIS_DAMPING_TOL`, real part above the
    accuracy floor ``max(AXIS_FLOOR_EPS eps scale, 10 eps scale cond(lam))``).  Balancing
    keeps the floor tied to the accuracy of the eigenvalues: a controller with entries of
    size 1e7 (a D-scaled plant) next to a well-conditioned weight pole at ``-1e-6`` leaves
    that pole stable.  The eigenvectors (for the condition numbers) are computed only when
    some eigenvalue has ``|Re lam| <= AXIS_CLEAR scale`` or relative damping
    ``<= 10 AXIS_DAMPING_TOL``; beyond both margins the verdict cannot depend on them (the
    floor is at most ``10 sqrt(eps) scale``).
    """
    if Acl.shape[0] == 0:
        return True
    if not np.isfinite(Acl).all():
        return False
    Ab, _, _, _, info = _lapack.dgebal(Acl, scale=1, permute=0)
    if info < 0:
        raise np.linalg.LinAlgError(f"dgebal: illegal argument {-info}")
    ev = _eigvals(Ab)
    if not np.isfinite(ev).all() or ev.real.max() >= 0.0:
        return False
    scale = max(1.0, float(np.add.reduce(np.abs(Ab), axis=0).max()))
    re = -ev.real
    if re.min() > AXIS_CLEAR * scale and (re > 10.0 * AXIS_DAMPING_TOL * np.abs(ev)).all():
        return True
    ev, vl, vr = _eig_lr(Ab)
    return bool(np.isfinite(ev).all() and ev.real.max() < 0.0 and not _on_axis(ev, vl, vr, scale).any())


#: Relative accuracy asked of SLICOT ``AB13DD`` in the closed-loop verification.
VERIFY_RTOL = 1e-10


def _closed_loop_norm(Acl, Bcl, Ccl, Dcl) -> float:
    """H-infinity norm of a stable continuous closed loop by SLICOT ``AB13DD`` (slycot).

    ``AB13DD`` is the Bruinsma-Steinbuch level-set iteration on the structured Hamiltonian
    of ``G(s) = Ccl (sI - Acl)^-1 Bcl + Dcl`` (relative accuracy :data:`VERIFY_RTOL`): a
    frequency-domain computation that shares nothing with the Riccati/Schur synthesis.
    SLICOT's equilibration is off (``equil='N'``): on ill-conditioned near-optimal closed
    loops (``cond(Acl)`` 1e9..1e11) its scaling can lift the computed peak above the design
    level, which bounds the true norm, by up to 2e-5 relative, while the unscaled run stays
    within 1e-7 of our own level-set iteration.  Should SLICOT report a failure, our own
    level-set iteration (:func:`avis_design.synthesis.norms.hinf_norm`, relative accuracy
    1e-6) is used instead.
    """
    n, m, p = Acl.shape[0], Bcl.shape[1], Ccl.shape[0]
    if m == 0 or p == 0:
        return 0.0
    if n == 0:
        return _smax(Dcl)
    try:
        return float(slycot.ab13dd("C", "I", "N", "D", n, m, p, Acl, np.eye(n), Bcl, Ccl, Dcl,
                                   tol=VERIFY_RTOL)[0])
    except (slycot.exceptions.SlycotError, ValueError, ArithmeticError):
        return float(_hinf_continuous(Acl, Bcl, Ccl, Dcl, 1e-6)[0])


def _verify_matrices(mats) -> float:
    """Verified closed-loop norm of ``mats = (Acl, Bcl, Ccl, Dcl)``: ``inf`` if not stable
    (:func:`_closed_loop_stable`), else :func:`_closed_loop_norm`."""
    if not _closed_loop_stable(mats[0]):
        return math.inf
    return _closed_loop_norm(*mats)


def _verified_norm(P, K, nmeas: int, ncon: int) -> float:
    """The closed-loop verification :func:`hinfsyn` applies, for any controller ``K`` of a
    continuous plant ``P`` (StateSpace, ``u = K y``): ``||F_l(P, K)||_inf`` by
    :func:`_closed_loop_norm`, ``inf`` if the closed loop is not stable.  No argument checks."""
    mats = _lft_matrices(*(np.asarray(M, dtype=float) for M in (P.A, P.B, P.C, P.D, K.A, K.B, K.C, K.D)),
                         nmeas, ncon)
    return _verify_matrices(mats)


def _build_and_verify(P, N, g, sol, nmeas, ncon):
    """Controller at level ``g`` from the Riccati data ``sol``: ``(K, CL, ||CL||)`` or a reason.

    The closed loop is formed from the plain matrices (:func:`_lft_matrices`), its stability
    and norm checked by :func:`_verify_matrices`; the StateSpace objects are built once.
    """
    try:
        Ak, Bk, Ck, Dk = _controller_original(N, g, sol)
        mats = _lft_matrices(P.A, P.B, P.C, P.D, Ak, Bk, Ck, Dk, nmeas, ncon)
    except (np.linalg.LinAlgError, SynthesisError) as exc:
        return None, f"gamma={g:.6g}: {exc}"
    gcl = _verify_matrices(mats)
    if math.isinf(gcl):
        return None, f"gamma={g:.6g}: closed loop not stable"
    kw = {}
    ins, outs = _labels(P, "input"), _labels(P, "output")
    if ins is not None and outs is not None:
        kw = dict(inputs=outs[P.noutputs - nmeas:], outputs=ins[P.ninputs - ncon:])
    K = control.ss(Ak, Bk, Ck, Dk, **kw)
    return (K, _closed_loop_ss(P, mats, ncon, nmeas), float(gcl)), ""


def _optimal_bracket(N, gd, gamma_tol, abs_floor, gamma_max=None):
    """Bisection bracket ``(lo, hi, cache, n_eval)`` of the optimal gamma of the normalised problem."""
    n_eval = [0]
    cache = {}

    def feasible(g):
        n_eval[0] += 1
        if g <= gd * (1.0 + 1e-12):
            return False
        sol, why = _riccati_pair(N, g)
        cache[g] = (sol, why)
        return sol is not None

    if gamma_max is not None:
        hi = float(gamma_max)
        if not feasible(hi):
            raise SynthesisError(
                f"gamma_max = {hi:g} is not achievable: {cache.get(hi, (None, 'below the D11 bound'))[1]}")
        lo = gd
    else:
        hi = max(1.0, 2.0 * gd)
        lo = gd
        while not feasible(hi):
            lo = hi
            hi *= 4.0
            if hi > 1e12:
                raise SynthesisError(
                    "no gamma < 1e12 passes the Riccati tests "
                    f"({cache[lo][1] if lo in cache else 'D11 bound'}); check the plant scaling "
                    "and that the weights make the problem well posed")
    lo, hi, _ = _bisect(feasible, lo, hi, gamma_tol, abs_floor)
    return lo, hi, cache, n_eval[0]


def _abs_floor(P):
    return 1e-8 * (1.0 + max(np.abs(M).max() if M.size else 0.0 for M in (P.B, P.C, P.D)))


def hinfsyn(P, nmeas: int | None = None, ncon: int | None = None, *, gamma_tol: float = 1e-3,
            gamma_max: float | None = None) -> HinfResult:
    """Near-optimal H-infinity output-feedback controller by gamma bisection.

    Parameters
    ----------
    P : generalized plant ``[w; u] -> [z; y]``: a StateSpace or TransferFunction
        (last ``ncon`` inputs are ``u``, last ``nmeas`` outputs are ``y``), or a
        :class:`~avis_design.synthesis.plants.GeneralizedPlant` (its ``nmeas``/``ncon``
        are used; passing different counts is an error).  A discrete-time plant is
        solved by :func:`avis_design.synthesis.discrete.dhinfsyn` (exact bilinear
        transform, the closed loop verified by the discrete H-infinity norm).
    gamma_tol : relative width of the final bisection bracket; the returned
        controller satisfies ``||F_l(P, K)||_inf <= upper * (1 + gamma_tol)``.
    gamma_max : optional upper bound to start from (must be feasible);
        default: found by doubling.

    Returns
    -------
    HinfResult, which also unpacks as ``K, CL, gamma, rcond`` like ``control.hinfsyn``.

    Raises
    ------
    SynthesisError : rank / stabilisability / detectability / imaginary-axis
        zero violations (with a hint what to change), no feasible gamma below
        1e12, or a controller that fails the final verification.
    SynthesisInputError : (a SynthesisError) a bad argument, named: ``P`` with
        inf/NaN or entries above 1e150, ``nmeas``/``ncon`` not integers in range
        (or missing for a StateSpace), ``gamma_tol`` not positive finite,
        ``gamma_max`` not positive finite or None.
    """
    P, nmeas, ncon = _plant_and_partition(P, nmeas, ncon)
    if _is_discrete(P):  # the discrete problem, by the exact bilinear transform
        from .discrete import dhinfsyn

        return dhinfsyn(P, nmeas, ncon, gamma_tol=gamma_tol, gamma_max=gamma_max)
    gamma_tol = _v.real(gamma_tol, "gamma_tol", positive=True, error=SynthesisInputError)
    if gamma_max is not None:
        gamma_max = _v.real(gamma_max, "gamma_max", positive=True, error=SynthesisInputError)
    parts = _check_plant(P, nmeas, ncon)
    N = _normalise(*parts)
    gd = _gamma_d(N)
    abs_floor = _abs_floor(P)
    lo, hi, cache, n_eval = _optimal_bracket(N, gd, gamma_tol, abs_floor, gamma_max)
    rc_u, rc_y = _rcond_transforms(parts)

    # controller at hi, backing off slightly if the verification fails
    failures = []
    for g in (hi, hi * (1 + 0.25 * gamma_tol), hi * (1 + 0.5 * gamma_tol)):
        sol, why = cache.get(g) or _riccati_pair(N, g)
        if sol is None:
            failures.append(f"gamma={g:.6g}: {why}")
            continue
        out, why = _build_and_verify(P, N, g, sol, nmeas, ncon)
        if out is None:
            failures.append(why)
            continue
        K, CL, gcl = out
        if gcl <= hi * (1.0 + gamma_tol) or gcl <= abs_floor:
            return HinfResult(K=K, CL=CL, gamma=gcl, gamma_opt_bounds=(float(lo), float(hi)),
                              gamma_design=float(g), X=sol[0], Y=sol[1], n_iter=n_eval,
                              rcond=np.array([rc_u, rc_y, sol[4], sol[5]]))
        failures.append(f"gamma={g:.6g}: recomputed closed-loop norm {gcl:.6g} > {hi * (1 + gamma_tol):.6g}")
    raise SynthesisError("controller failed verification: " + "; ".join(failures)
                         + ". Try a larger gamma_tol or rescale the plant/weights.")


def hinf_controller(P, nmeas: int | None = None, ncon: int | None = None, gamma: float | None = None, *,
                    gamma_tol: float = 1e-3) -> HinfResult:
    """Central H-infinity controller at a given level ``gamma`` (SLICOT SB10FD-style).

    Evaluates the Glover-Doyle central-controller formulas (ZDG Thm 17.1, ``Q = 0``) at
    ``gamma`` without bisecting; ``P``, ``nmeas``, ``ncon`` as in :func:`hinfsyn`.  The
    controller is verified: the closed loop ``F_l(P, K)`` is stable and its recomputed
    H-infinity norm is ``< gamma * (1 + 1e-6)``.

    Raises SynthesisError when ``gamma`` is not achievable: the message gives the failed
    test and the smallest feasible gamma found by bisection (relative bracket width
    ``gamma_tol``).  ``gamma`` must be positive finite (SynthesisInputError).
    """
    P, nmeas, ncon = _plant_and_partition(P, nmeas, ncon)
    if _is_discrete(P):
        from .discrete import dhinf_controller

        return dhinf_controller(P, nmeas, ncon, gamma, gamma_tol=gamma_tol)
    if gamma is None:
        raise SynthesisInputError("gamma: required (the H-infinity level to design for)", "gamma")
    gamma = _v.real(gamma, "gamma", positive=True, error=SynthesisInputError)
    gamma_tol = _v.real(gamma_tol, "gamma_tol", positive=True, error=SynthesisInputError)
    parts = _check_plant(P, nmeas, ncon)
    N = _normalise(*parts)
    gd = _gamma_d(N)
    if gamma <= gd * (1.0 + 1e-12):
        sol, why = None, f"gamma is not above the D11 bound {gd:.6g}"
    else:
        sol, why = _riccati_pair(N, gamma)
    out = None
    if sol is not None:
        out, why = _build_and_verify(P, N, gamma, sol, nmeas, ncon)
        if out is not None and out[2] >= gamma * (1.0 + 1e-6) and out[2] > _abs_floor(P):
            why = f"recomputed closed-loop norm {out[2]:.6g} >= gamma"
            out = None
    if out is None:
        try:
            lo, hi, _, _ = _optimal_bracket(N, gd, gamma_tol, _abs_floor(P))
            best = f"the smallest feasible gamma found is {hi:.6g} (optimum in [{lo:.6g}, {hi:.6g}])"
        except SynthesisError as exc:
            best = f"no feasible gamma found either ({exc})"
        raise SynthesisError(f"gamma = {gamma:.6g} is not achievable: {why}; {best}")
    K, CL, gcl = out
    rc_u, rc_y = _rcond_transforms(parts)
    return HinfResult(K=K, CL=CL, gamma=gcl, gamma_opt_bounds=(math.nan, float(gamma)),
                      gamma_design=float(gamma), X=sol[0], Y=sol[1], n_iter=1,
                      rcond=np.array([rc_u, rc_y, sol[4], sol[5]]))


# ----------------------------------------------------------------------------
# state feedback
# ----------------------------------------------------------------------------

@dataclass
class StateFeedbackResult:
    """Result of :func:`hinf_state_feedback`.

    K : gain of ``u = -K x`` (ncon x n).
    P : stabilising Riccati solution (n x n, >= 0) at ``gamma_design``.
    gamma : recomputed H-infinity norm of ``(A - B2 K, B1, C1 - D12 K, 0)``.
    gamma_design : gamma used in the Riccati equation.
    gamma_opt_bounds : bisection bracket (only when ``gamma=None``, else
        ``(nan, gamma_design)``).
    CL : the closed loop ``w -> z`` as control.StateSpace.
    """

    K: np.ndarray
    P: np.ndarray
    gamma: float
    gamma_design: float = math.nan
    gamma_opt_bounds: tuple = (math.nan, math.nan)
    CL: control.StateSpace | None = field(default=None, repr=False)


def _sf_solve(A, B1, B2, C1, D12, gamma):
    R = D12.T @ D12
    n = A.shape[0]
    RinvS = np.linalg.solve(R, D12.T @ C1)          # R^-1 D12^T C1
    Ar = A - B2 @ RinvS
    Q = C1.T @ (np.eye(C1.shape[0]) - D12 @ np.linalg.solve(R, D12.T)) @ C1
    G = B1 @ B1.T / gamma**2 - B2 @ np.linalg.solve(R, B2.T)
    # Ar^T P + P Ar + P G P + Q = 0  <->  Hamiltonian [[Ar, G], [-Q, -Ar^T]]
    H = np.block([[Ar, G], [-Q, -Ar.T]])
    Pm = riccati_from_hamiltonian(H)
    if Pm is None or not _psd(Pm):
        return None
    K = np.linalg.solve(R, B2.T @ Pm + D12.T @ C1)
    Acl = A - B2 @ K
    if n and np.max(np.linalg.eigvals(Acl).real) >= 0:
        return None
    return Pm, K


def hinf_state_feedback(A, B1, B2, C1, D12, gamma: float | None = None, *,
                        gamma_tol: float = 1e-3) -> StateFeedbackResult:
    """H-infinity state feedback ``u = -K x`` for ``x' = A x + B1 w + B2 u``,
    ``z = C1 x + D12 u`` (no ``D11``).

    Riccati equation (``R = D12^T D12`` > 0)::

        A^T P + P A + P (B1 B1^T / gamma^2 - B2 R^-1 B2^T) P + C1^T C1
          - cross terms from S = C1^T D12 (handled by A -> A - B2 R^-1 S^T,
            C1^T C1 -> C1^T (I - D12 R^-1 D12^T) C1) = 0,
        K = R^-1 (B2^T P + D12^T C1).

    With ``D12^T D12 = I`` and ``C1^T D12 = 0`` this is ``K = B2^T P`` (the
    Riccati state feedback of the classic space-rack formulation) with the
    disturbance term ``B1 B1^T / gamma^2`` added.  ``gamma=None`` bisects for
    the optimal level.  The result is verified: the closed loop
    ``(A - B2 K, B1, C1 - D12 K)`` is stable and its recomputed norm is at
    most ``gamma_design * (1 + gamma_tol)``; otherwise SynthesisError.

    Arguments (SynthesisInputError naming the bad one): finite real matrices (1-D
    arrays are read as rows, ``np.atleast_2d``) with entries up to 1e150 and shapes
    ``A`` n x n, ``B1`` n x m1, ``B2`` n x m2, ``C1`` p x n, ``D12`` p x m2; ``gamma``
    None or positive finite; ``gamma_tol`` positive finite.
    """
    mats = {}
    for label, M in (("A", A), ("B1", B1), ("B2", B2), ("C1", C1), ("D12", D12)):
        M = _v.array(M, label, ndim=(0, 1, 2), max_abs=MAX_ENTRY, error=SynthesisInputError)
        mats[label] = np.atleast_2d(M)
    A, B1, B2, C1, D12 = (mats[k] for k in ("A", "B1", "B2", "C1", "D12"))
    n = A.shape[0]
    if A.shape != (n, n):
        raise SynthesisInputError(f"A: must be square, got {A.shape}", "A")
    for label, M in (("B1", B1), ("B2", B2)):
        if M.shape[0] != n:
            raise SynthesisInputError(f"{label}: must have {n} rows (A is {n}x{n}), got {M.shape}", label)
    if C1.shape[1] != n:
        raise SynthesisInputError(f"C1: must have {n} columns (A is {n}x{n}), got {C1.shape}", "C1")
    if gamma is not None:
        gamma = _v.real(gamma, "gamma", positive=True, error=SynthesisInputError)
    gamma_tol = _v.real(gamma_tol, "gamma_tol", positive=True, error=SynthesisInputError)
    if D12.shape != (C1.shape[0], B2.shape[1]):
        raise SynthesisInputError(f"D12: must be {C1.shape[0]}x{B2.shape[1]}, got {D12.shape}", "D12")
    s = np.linalg.svd(D12, compute_uv=False)
    if D12.shape[0] < D12.shape[1] or s[-1] <= 1e-10 * max(1.0, s[0]):
        raise SynthesisError("D12 is not full column rank: penalise every control input in z "
                             "(add a control-effort weight)")
    bad = _pbh_bad_modes(A, B2)
    if bad:
        raise SynthesisError(f"(A, B2) is not stabilisable: modes {bad}")
    lo_b, hi_b = math.nan, math.nan
    if gamma is None:
        hi = 1.0
        lo = 0.0
        while _sf_solve(A, B1, B2, C1, D12, hi) is None:
            lo = hi
            hi *= 4.0
            if hi > 1e12:
                raise SynthesisError("no gamma < 1e12 admits a stabilising Riccati solution "
                                     "(check for imaginary-axis zeros of (A, B2, C1, D12))")
        scale = 1.0 + max(np.abs(M).max() for M in (B1, C1))
        lo, hi, _ = _bisect(lambda g: _sf_solve(A, B1, B2, C1, D12, g) is not None,
                            lo, hi, gamma_tol, 1e-8 * scale)
        gamma = hi
        lo_b, hi_b = lo, hi
    else:
        hi_b = float(gamma)
    sol = _sf_solve(A, B1, B2, C1, D12, float(gamma))
    if sol is None:
        raise SynthesisError(f"gamma = {gamma:g} is not achievable by state feedback "
                             "(Riccati equation has no stabilising P >= 0)")
    Pm, K = sol
    CL = control.ss(A - B2 @ K, B1, C1 - D12 @ K, np.zeros((C1.shape[0], B1.shape[1])))
    gcl, _ = hinf_norm(CL)
    if not is_stable(CL) or gcl > gamma * (1.0 + gamma_tol) + 1e-12:
        raise SynthesisError(f"state feedback failed verification: closed-loop norm {gcl:g} "
                             f"vs gamma {gamma:g}")
    return StateFeedbackResult(K=K, P=Pm, gamma=float(gcl), gamma_design=float(gamma),
                               gamma_opt_bounds=(lo_b, hi_b), CL=CL)
