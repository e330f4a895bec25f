"""Structural analysis of a state-space model: controllability and observability.

``controllability(sys)`` and ``observability(sys)`` return a report with a verdict, the
numerical rank, a PBH (Popov-Belevitch-Hautus) margin per mode, Gramian measures for stable
systems and the list of weak or hidden modes.  The verdict never comes from the rank of the
Krylov matrix ``[B, AB, ..., A^(n-1)B]``: its columns grow like ``|lambda|^k`` and its rank
is wrong as soon as the modes span a few decades or the states are in mixed units (nm next
to rad).  The Krylov rank is still reported, for information.

Method
------
1. Scale: ``At = D^-1 A D``, ``Bt = D^-1 B E``, ``D`` (states) and ``E`` (inputs) positive
   diagonal powers of 2 (exact): ``E`` gives every column of ``Bt`` the 1-norm of ``At``,
   ``D`` balances the rows of ``[At, Bt]`` against the columns of ``At``; the two steps
   alternate until they stop changing.  Neither changes controllability.
2. Eigenvalues of ``At`` with first-order error estimates; eigenvalues within 4x their
   estimated errors of each other are one repeated eigenvalue (a cluster).
3. PBH test per cluster: singular values of ``[At - z I, Bt] / ||[At, Bt]||_2`` (complex
   arithmetic) at the cluster centre and at each member ``z``.  The PBH margin is the
   smallest of them; the cluster has ``k`` hidden copies when ``k`` singular values are
   ``<= tol`` (so a repeated eigenvalue with geometric multiplicity above the number of
   inputs shows as hidden).
4. Staircase form of the scaled pair (slycot AB01ND, tolerance ``tol``): its uncontrollable
   block's eigenvalues are assigned to clusters; for a cluster the PBH test found hidden,
   the count is the larger of the two (a hidden Jordan chain counts all its states).  The
   staircase alone does not decide: on a pair whose modes span decades, rounding "finds"
   a hidden fast mode again after a few Krylov steps and the staircase reports it
   controllable (seen on the 1e-3..1e3 Hz test chain).  ``staircase_rank`` is reported.
5. ``rank = n - hidden states``; the verdict is ``rank == n``.

Who does what
-------------
* scipy: ``linalg.matrix_balance`` (LAPACK gebal) for ``D``; ``linalg.eig`` (geev) for
  eigenvalues and left/right eigenvectors; ``solve_continuous_lyapunov`` /
  ``solve_discrete_lyapunov`` for Gramians.  numpy: SVDs.
* slycot: ``ab01nd`` (SLICOT AB01ND, backward-stable orthogonal staircase).
* Our own: the scaling loop, the clustering, the PBH normalisation and counts, the
  assignment of the staircase's hidden eigenvalues, the column-normalised Krylov rank, the
  square-root Hankel singular values, the reports.  Observability is controllability of
  the dual pair ``(A^T, C^T)`` throughout.

Conventions
-----------
* ``tol`` (relative, default ``max(1e-12, n*n*eps)``): a PBH singular value at or below it
  is zero.  The PBH margin is the relative distance (scaled coordinates) to a pair for which
  that eigenvalue is uncontrollable.  Rounding puts hidden modes at about ``1e-16``, and at
  up to ``~1e-13`` after a dense state transform of condition ``1e6``; controllable modes
  of a well-conditioned model stay above ``1e-10`` after such a transform.
  A pair whose modes span ``f_min`` to ``f_max`` has margins of order ``f_min / f_max``
  or below for its slow modes, which is real: a relative model error of that size hides
  them.
* ``weak`` (default ``1e-6``): modes with a PBH margin below it are reported weak.
* A complex-conjugate pair is one mode, shown by its member with positive imaginary part;
  ``multiplicity`` and ``hidden`` count copies of that eigenvalue.
* Frequency and damping: continuous ``f = |lambda| / 2 pi``, ``zeta = -Re(lambda)/|lambda|``
  (NaN for ``lambda = 0``).  Discrete (``dt > 0``; ``dt=True`` means a period of 1) through
  ``s = log(z) / dt``; ``z = 0`` gives ``f = inf``, ``zeta = 1``.  The PBH test is the same
  in discrete time.
* Gramians (stable systems only: ``Re lambda < 0``, or ``|z| < 1`` with the discrete
  Lyapunov equation; otherwise ``None``): the eigenvalues and condition number are those of
  the Gramian of the scaled pair; the Hankel singular values are similarity-invariant and
  are those of the model as given (original input and output units), as ``control.hsvd``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Sequence

import numpy as np
import scipy.linalg as sla
import slycot

__all__ = [
    "ModeInfo",
    "GramianMeasures",
    "StructuralReport",
    "ControllabilityReport",
    "ObservabilityReport",
    "controllability",
    "observability",
    "controllability_matrix",
    "observability_matrix",
    "DEFAULT_WEAK",
]

DEFAULT_WEAK = 1e-6
_EPS = np.finfo(float).eps
_MAX_SCALING_SWEEPS = 20
_CLUSTER_FACTOR = 4.0


# --------------------------------------------------------------------------- reports


@dataclass(frozen=True)
class ModeInfo:
    """One mode: a real eigenvalue or a complex-conjugate pair, possibly repeated.

    ``eigenvalue`` is the cluster centre (imaginary part >= 0 for a pair), ``multiplicity``
    its algebraic multiplicity, ``hidden`` how many of those copies are not reached by the
    input (controllability) or not seen at the output (observability).  ``status`` is
    ``"hidden"`` (``hidden > 0``), ``"weak"`` (``pbh_margin < weak``) or ``"ok"``.
    """

    eigenvalue: complex
    multiplicity: int
    freq_hz: float
    damping: float
    pbh_margin: float
    hidden: int
    status: str

    @property
    def is_pair(self) -> bool:
        return self.eigenvalue.imag > 0


@dataclass(frozen=True)
class GramianMeasures:
    """Gramian measures of a stable system (see the module conventions)."""

    eigenvalues: np.ndarray  # of the Gramian of the scaled pair, descending
    condition: float  # max/min eigenvalue, inf when the Gramian is singular
    hankel_singular_values: np.ndarray | None  # descending; None without the other matrix


@dataclass(frozen=True)
class StructuralReport:
    """Common part of the controllability and observability reports."""

    n_states: int
    rank: int  # n_states minus the hidden states (see the module conventions)
    staircase_rank: int  # controllable dimension of the AB01ND staircase form alone
    krylov_rank: int  # rank of the column-normalised Krylov matrix, for information only
    modes: tuple[ModeInfo, ...]
    gramian: GramianMeasures | None
    tol: float
    weak: float
    dt: float  # 0 for continuous time
    state_scaling: np.ndarray  # diagonal of D, At = D^-1 A D (A^T for observability)

    kind: ClassVar[str] = "structure"
    _property: ClassVar[str] = "full"
    _hidden_word: ClassVar[str] = "hidden"

    @property
    def full(self) -> bool:
        return self.rank == self.n_states

    @property
    def weak_modes(self) -> list[ModeInfo]:
        """Modes that are hidden or whose PBH margin is below ``weak``."""
        return [m for m in self.modes if m.status != "ok"]

    @property
    def hidden_modes(self) -> list[ModeInfo]:
        return [m for m in self.modes if m.hidden > 0]

    @property
    def pbh_margins(self) -> np.ndarray:
        return np.array([m.pbh_margin for m in self.modes])

    def __str__(self) -> str:
        time = "continuous" if self.dt == 0 else f"discrete, dt={self.dt:g}"
        verdict = self._property if self.full else f"NOT {self._property}"
        lines = [
            f"{self.kind.capitalize()} ({time}, n={self.n_states}): {verdict}; "
            f"rank {self.rank}/{self.n_states} (PBH, tol={self.tol:.0e}); "
            f"staircase rank {self.staircase_rank}, Krylov rank {self.krylov_rank} "
            f"(information only)",
            f"{'eigenvalue':>28} {'mult':>4} {'f [Hz]':>11} {'zeta':>9} "
            f"{'PBH margin':>10}  verdict",
        ]
        lines += [self._row(m) for m in self.modes]
        lines.append(self._summary())
        return "\n".join(lines)

    def _row(self, m: ModeInfo) -> str:
        lam = m.eigenvalue
        eig = f"{lam.real:.4g} +/- {lam.imag:.4g}j" if m.is_pair else f"{lam.real:.4g}"
        if m.hidden:
            word = self._hidden_word if m.hidden == m.multiplicity else (
                f"{m.hidden} of {m.multiplicity} {self._hidden_word}")
        else:
            word = f"weak (< {self.weak:.0e})" if m.status == "weak" else self._property
        return (f"{eig:>28} {m.multiplicity:>4} {m.freq_hz:>11.4g} {m.damping:>9.3g} "
                f"{m.pbh_margin:>10.2e}  {word}")

    def _summary(self) -> str:
        weak = [m for m in self.weak_modes if m.hidden == 0]
        text = (f"summary: {self.n_states - self.rank} {self._hidden_word} state(s) in "
                f"{len(self.hidden_modes)} mode(s), {len(weak)} weak mode(s), "
                f"min PBH margin {self.pbh_margins.min():.2e}")
        if self.gramian is None:
            return text + "; Gramian: n/a (not stable)"
        return text + f"; Gramian condition (scaled) {self.gramian.condition:.2e}"


@dataclass(frozen=True)
class ControllabilityReport(StructuralReport):
    """Controllability of ``(A, B)``; ``controllable`` is the verdict."""

    kind: ClassVar[str] = "controllability"
    _property: ClassVar[str] = "controllable"
    _hidden_word: ClassVar[str] = "uncontrollable"

    @property
    def controllable(self) -> bool:
        return self.full


@dataclass(frozen=True)
class ObservabilityReport(StructuralReport):
    """Observability of ``(A, C)``; ``observable`` is the verdict."""

    kind: ClassVar[str] = "observability"
    _property: ClassVar[str] = "observable"
    _hidden_word: ClassVar[str] = "unobservable"

    @property
    def observable(self) -> bool:
        return self.full


# --------------------------------------------------------------------------- public API


def controllability(sys, *, tol: float | None = None,
                    weak: float = DEFAULT_WEAK) -> ControllabilityReport:
    """Controllability report of ``sys``.

    ``sys`` is a :class:`control.StateSpace` (continuous or discrete) or a pair ``(A, B)``,
    taken as continuous-time.  ``tol`` is the relative tolerance of the PBH test and of the
    staircase (default ``max(1e-12, n*n*eps)``), ``weak`` the PBH margin below which a mode
    is reported weak (see the module docstring).
    Raises ``ValueError`` for malformed or non-finite matrices.
    """
    A, B, C, dt = _unpack(sys, second="B")
    fields = _analyse_pair(A, B, C, dt, tol, weak)
    return ControllabilityReport(**fields)


def observability(sys, *, tol: float | None = None,
                  weak: float = DEFAULT_WEAK) -> ObservabilityReport:
    """Observability report of ``sys``, computed as controllability of ``(A^T, C^T)``.

    ``sys`` is a :class:`control.StateSpace` or a pair ``(A, C)`` (continuous-time).
    Same tolerances as :func:`controllability`.
    """
    A, C, B, dt = _unpack(sys, second="C")
    other = None if B is None else B.T
    fields = _analyse_pair(A.T, C.T, other, dt, tol, weak)
    return ObservabilityReport(**fields)


def controllability_matrix(A, B) -> np.ndarray:
    """``[B, AB, ..., A^(n-1) B]``, as ``control.ctrb`` (unscaled; do not take its rank)."""
    A = _check_square(A)
    B = _check_rows(B, "B", A.shape[0])
    blocks = [B]
    for _ in range(A.shape[0] - 1):
        blocks.append(A @ blocks[-1])
    return np.hstack(blocks)


def observability_matrix(A, C) -> np.ndarray:
    """``[C; CA; ...; C A^(n-1)]``, as ``control.obsv``."""
    A = _check_square(A)
    C = _check_cols(C, "C", A.shape[0])
    return controllability_matrix(A.T, C.T).T


# --------------------------------------------------------------------------- validation


def _finite_matrix(x, name: str) -> np.ndarray:
    try:
        M = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a real numeric matrix ({exc})") from None
    if M.ndim != 2:
        raise ValueError(f"{name} must be a 2-D matrix, got {M.ndim} dimension(s)")
    if not np.all(np.isfinite(M)):
        raise ValueError(f"{name} contains NaN or infinite entries")
    return M


def _check_square(A) -> np.ndarray:
    A = _finite_matrix(A, "A")
    if A.shape[0] != A.shape[1]:
        raise ValueError(f"A must be square, got shape {A.shape}")
    if A.shape[0] == 0:
        raise ValueError("A is empty: the system has no states")
    return A


def _check_rows(B, name: str, n: int) -> np.ndarray:
    B = _finite_matrix(B, name)
    if B.shape[0] != n:
        raise ValueError(f"{name} must have {n} rows (one per state of A), got shape {B.shape}")
    if B.shape[1] == 0:
        raise ValueError(f"{name} has no columns: the system has no inputs")
    return B


def _check_cols(C, name: str, n: int) -> np.ndarray:
    C = _finite_matrix(C, name)
    if C.shape[1] != n:
        raise ValueError(f"{name} must have {n} columns (one per state of A), got shape {C.shape}")
    if C.shape[0] == 0:
        raise ValueError(f"{name} has no rows: the system has no outputs")
    return C


def _unpack(sys, second: str):
    """``(A, X, Y, dt)``: X is B (second="B") or C, Y the other matrix or None."""
    if all(hasattr(sys, m) for m in ("A", "B", "C", "dt")):  # control.StateSpace or StateSpaceArrays
        A = _check_square(sys.A)
        B = _check_rows(sys.B, "B", A.shape[0])
        C = _check_cols(sys.C, "C", A.shape[0])
        dt = _timebase(sys.dt)
        return (A, B, C, dt) if second == "B" else (A, C, B, dt)
    if isinstance(sys, (tuple, list)) and len(sys) == 2:
        A = _check_square(sys[0])
        X = _check_rows(sys[1], "B", A.shape[0]) if second == "B" else \
            _check_cols(sys[1], "C", A.shape[0])
        return A, X, None, 0.0
    raise TypeError(f"expected a control.StateSpace or a pair (A, {second}), got {type(sys)!r}")


def _timebase(dt) -> float:
    if dt is None or dt is False or dt == 0:
        return 0.0
    if dt is True:
        return 1.0
    return float(dt)


# --------------------------------------------------------------------------- numerics


def _pow2(x: np.ndarray) -> np.ndarray:
    return 2.0 ** np.round(np.log2(x))


def _scale_pair(A: np.ndarray, B: np.ndarray):
    """``(At, Bt, d, e)`` with ``At = D^-1 A D``, ``Bt = D^-1 B E`` (see module conventions)."""
    n, m = B.shape
    At, Bt = A.copy(), B.copy()
    d, e = np.ones(n), np.ones(m)
    for _ in range(_MAX_SCALING_SWEEPS):
        target = np.linalg.norm(At, 1) or 1.0
        cols = np.linalg.norm(Bt, 1, axis=0)
        s = np.where(cols > 0, _pow2(target / np.where(cols > 0, cols, 1.0)), 1.0)
        Bt = Bt * s
        e *= s
        M = np.block([[At, Bt], [np.zeros((m, n + m))]])
        Mb, (sc, _) = sla.matrix_balance(M, permute=False, separate=True)
        At, Bt = Mb[:n, :n], Mb[:n, n:]
        d *= sc[:n]
        if np.all(s == 1.0) and np.all(sc == 1.0):
            break
    return At, Bt, d, e


def _staircase(At: np.ndarray, Bt: np.ndarray, tol: float):
    """Controllable dimension and eigenvalues of the uncontrollable block (slycot AB01ND)."""
    n, m = Bt.shape
    Ac, _, ncont, *_ = slycot.ab01nd(n, m, At.copy(), Bt.copy(), jobz="N", tol=tol)
    hidden = np.linalg.eigvals(Ac[ncont:, ncont:]) if ncont < n else np.zeros(0, complex)
    return int(ncont), hidden


def _eigen_errors(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues of ``A`` and first-order error estimates ``eps ||A||_F / s_i``.

    ``s_i = |y_i^H x_i| / (||y_i|| ||x_i||)`` (left/right eigenvectors, LAPACK ``geev``); the
    estimate is capped at ``sqrt(eps) ||A||_F``, the error scale of a defective eigenvalue.
    """
    lam, vl, vr = sla.eig(A, left=True, right=True)
    s = np.abs(np.sum(vl.conj() * vr, axis=0))
    s /= np.linalg.norm(vl, axis=0) * np.linalg.norm(vr, axis=0)
    norm = np.linalg.norm(A, "fro")
    with np.errstate(divide="ignore"):
        err = np.minimum(_EPS * norm / s, np.sqrt(_EPS) * norm)
    return lam, err


def _cluster(lam: np.ndarray, err: np.ndarray) -> list[np.ndarray]:
    """Index groups of eigenvalues that may be one repeated eigenvalue (single linkage).

    ``i`` and ``j`` are linked when ``|lam_i - lam_j| <= _CLUSTER_FACTOR (err_i + err_j)``.
    Merging two distinct eigenvalues is harmless: the PBH test also runs at each member.
    """
    parent = list(range(len(lam)))

    def root(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i in range(len(lam)):
        for j in range(i + 1, len(lam)):
            if abs(lam[i] - lam[j]) <= _CLUSTER_FACTOR * (err[i] + err[j]):
                parent[root(i)] = root(j)
    groups: dict[int, list[int]] = {}
    for i in range(len(lam)):
        groups.setdefault(root(i), []).append(i)
    return [np.array(g) for g in groups.values()]


def _assign_hidden(centres: np.ndarray, sizes: np.ndarray, hidden: np.ndarray) -> np.ndarray:
    """Count of hidden eigenvalues per cluster: nearest cluster first, within its size."""
    counts = np.zeros(len(centres), dtype=int)
    pairs = sorted((abs(h - c), i, k) for i, h in enumerate(hidden)
                   for k, c in enumerate(centres))
    done = set()
    for _, i, k in pairs:
        if i not in done and counts[k] < sizes[k]:
            counts[k] += 1
            done.add(i)
    return counts


def _pbh_svals(At: np.ndarray, Bt: np.ndarray, lam: complex, norm: float) -> np.ndarray:
    """Singular values of ``[At - lam I, Bt] / norm``, ascending (complex arithmetic)."""
    n = At.shape[0]
    M = np.hstack([At - lam * np.eye(n), Bt])
    return np.linalg.svd(M, compute_uv=False)[::-1] / norm


def _freq_damping(lam: complex, dt: float) -> tuple[float, float]:
    if dt > 0:
        if lam == 0:
            return np.inf, 1.0
        lam = np.log(lam) / dt
    wn = abs(lam)
    zeta = -lam.real / wn if wn > 0 else np.nan
    return wn / (2 * np.pi), float(zeta)


def _is_stable(lam: np.ndarray, dt: float) -> bool:
    return bool(np.all(np.abs(lam) < 1)) if dt > 0 else bool(np.all(lam.real < 0))


def _gramian(A: np.ndarray, B: np.ndarray, dt: float) -> np.ndarray:
    Q = B @ B.T
    W = sla.solve_discrete_lyapunov(A, Q) if dt > 0 else sla.solve_continuous_lyapunov(A, -Q)
    return (W + W.T) / 2


def _psd_factor(W: np.ndarray) -> np.ndarray:
    """``L`` with ``L L^T = W`` (negative rounding eigenvalues clipped to 0)."""
    w, V = np.linalg.eigh(W)
    return V * np.sqrt(np.clip(w, 0, None))


def _gramian_measures(At, Bt, Bu, Cu, dt) -> GramianMeasures:
    ev = np.linalg.eigvalsh(_gramian(At, Bt, dt))[::-1]
    cond = float(ev[0] / ev[-1]) if ev[-1] > 0 else np.inf
    hsv = None
    if Cu is not None:
        Lc = _psd_factor(_gramian(At, Bu, dt))
        Lo = _psd_factor(_gramian(At.T, Cu.T, dt))
        hsv = np.linalg.svd(Lo.T @ Lc, compute_uv=False)
    return GramianMeasures(eigenvalues=ev, condition=cond, hankel_singular_values=hsv)


def _krylov_rank(A: np.ndarray, B: np.ndarray) -> int:
    """Rank of the Krylov matrix with unit columns, tolerance ``max(shape)*eps*sigma_max``."""
    blocks, X = [], B
    for _ in range(A.shape[0]):
        norms = np.linalg.norm(X, axis=0)
        X = X / np.where(norms > 0, norms, 1.0)
        blocks.append(X)
        X = A @ X
    K = np.hstack(blocks)
    s = np.linalg.svd(K, compute_uv=False)
    return int(np.sum(s > max(K.shape) * _EPS * s[0])) if s[0] > 0 else 0


def _clusters(At: np.ndarray):
    """``(eigenvalues, index groups, centres)``; near-real centres are made real."""
    lam, err = _eigen_errors(At)
    groups = _cluster(lam, err)
    centres = np.array([lam[g].mean() for g in groups])
    spread = np.array([_CLUSTER_FACTOR * err[g].max() for g in groups])
    centres = np.where(np.abs(centres.imag) <= spread, centres.real + 0j, centres)
    return lam, groups, centres


def _pbh_cluster(At, Bt, points, size: int, norm: float, tol: float) -> tuple[float, int]:
    """``(margin, count)`` over the PBH test points of a cluster of ``size`` eigenvalues.

    ``margin`` is the smallest normalised singular value, ``count`` the largest number of
    the ``size`` smallest ones at or below ``tol`` at any one point.
    """
    svals = [_pbh_svals(At, Bt, z, norm) for z in points]
    return min(s[0] for s in svals), max(int(np.sum(s[:size] <= tol)) for s in svals)


def _modes(At, Bt, dt, hidden_eigs, tol, weak):
    """``(modes, eigenvalues, hidden state count)`` of the scaled pair.

    Hidden copies of a cluster: the PBH count (singular values of the normalised
    ``[At - z I, Bt]`` at or below ``tol``, z the centre or a member: a hidden eigenvalue is
    caught even if the clustering merged it with a neighbour or its computed copies are
    spread apart); if that is positive, raised to the staircase count (its hidden
    eigenvalues assigned to the cluster), at most the multiplicity.
    """
    lam, groups, centres = _clusters(At)
    sizes = np.array([len(g) for g in groups])
    staircase_counts = _assign_hidden(centres, sizes, hidden_eigs)
    norm = np.linalg.norm(np.hstack([At, Bt]), 2)
    modes, hidden_states = [], 0
    for g, c, size, h_sc in zip(groups, centres, sizes, staircase_counts):
        points = (c, *lam[g]) if size > 1 else (c,)
        margin, n_pbh = _pbh_cluster(At, Bt, points, size, norm, tol)
        hidden = int(min(size, max(h_sc, n_pbh))) if n_pbh else 0
        hidden_states += hidden
        if c.imag < 0:
            continue  # the conjugate with positive imaginary part stands for the pair
        f, zeta = _freq_damping(c, dt)
        status = "hidden" if hidden else ("weak" if margin < weak else "ok")
        modes.append(ModeInfo(complex(c), int(size), float(f), zeta, float(margin), hidden,
                              status))
    modes.sort(key=lambda m: (m.freq_hz, m.eigenvalue.real))
    return tuple(modes), lam, hidden_states


def _analyse_pair(A, B, other, dt, tol, weak) -> dict:
    """Everything for the controllability of ``(A, B)``; ``other`` is C (or None)."""
    n = A.shape[0]
    tol = float(max(1e-12, n * n * _EPS) if tol is None else tol)
    if not tol > 0:
        raise ValueError(f"tol must be positive, got {tol}")
    if not weak >= 0:
        raise ValueError(f"weak must be non-negative, got {weak}")
    At, Bt, d, e = _scale_pair(A, B)
    staircase_rank, hidden_eigs = _staircase(At, Bt, tol)
    modes, lam, hidden_states = _modes(At, Bt, dt, hidden_eigs, tol, weak)
    gram = None
    if _is_stable(lam, dt):
        Bu = Bt / e
        Cu = None if other is None else other * d
        gram = _gramian_measures(At, Bt, Bu, Cu, dt)
    return dict(n_states=n, rank=n - hidden_states, staircase_rank=staircase_rank,
                krylov_rank=_krylov_rank(A, B), modes=modes,
                gramian=gram, tol=tol, weak=float(weak), dt=dt, state_scaling=d)


# --------------------------------------------------------------------------- mechanical modes


def dominant_coordinates(A, M, coordinates: Sequence[str], modes: Sequence[ModeInfo]) -> list[str]:
    """The coordinate that carries most of each mode's kinetic energy, by mode.

    ``A`` is a state matrix whose first ``n = len(coordinates)`` states are the coordinates q
    and the next ``n`` their rates (the layout of :meth:`MechanicalModel.state_space_arrays`),
    ``M`` the n x n mass matrix.  For each mode the right eigenvector of ``A`` nearest to its
    eigenvalue gives the rate part ``v``; the share of coordinate ``i`` is
    ``Re(conj(v_i) (M v)_i) / Re(v^H M v)`` (kinetic energy, so metres and radians compare).
    A mode that is not mechanical (e.g. a filter state) gets ``"-"``.
    """
    A = np.asarray(A, dtype=float)
    M = np.asarray(M, dtype=float)
    n = len(coordinates)
    if A.shape[0] < 2 * n or M.shape != (n, n):
        raise ValueError(f"dominant_coordinates: A ({A.shape}) must start with {n} positions and {n} rates, "
                         f"M must be {n} x {n}")
    lam, vec = np.linalg.eig(A)
    names = []
    for mode in modes:
        k = int(np.argmin(np.abs(lam - mode.eigenvalue)))
        v = vec[n:2 * n, k]
        energy = np.real(np.conj(v) * (M @ v))
        total = float(np.sum(energy))
        if not np.isfinite(total) or total <= 1e-12 * float(np.sum(np.abs(vec[:, k]) ** 2)):
            names.append("-")
            continue
        names.append(coordinates[int(np.argmax(energy))])
    return names


@dataclass(frozen=True)
class ModeVerdict:
    """The check verdict with a rig's declared uncontrolled (or unobserved) modes accepted.

    ``hidden``: (kind, dominant coordinate, frequency in Hz) per hidden mode; ``accepted`` the
    ones whose coordinate the rig declares as meant to stay uncontrolled; ``unexpected`` the
    rest; ``declared_but_reached`` the declared coordinates whose modes are in fact reached.
    """

    hidden: tuple[tuple[str, str, float], ...]
    accepted: tuple[tuple[str, str, float], ...]
    unexpected: tuple[tuple[str, str, float], ...]
    declared_but_reached: tuple[str, ...]

    @property
    def ok(self) -> bool:
        return not self.unexpected

    def lines(self) -> list[str]:
        out = []
        for kind, coord, f in self.accepted:
            out.append(f"  {kind} mode at {f:.4g} Hz ({coord}): declared uncontrolled by the rig, accepted")
        for kind, coord, f in self.unexpected:
            out.append(f"  {kind} mode at {f:.4g} Hz ({coord}): NOT declared; declare it in [rig] uncontrolled "
                       "if it is meant to stay passive, or add an actuator/sensor that reaches it")
        for coord in self.declared_but_reached:
            out.append(f"  declared uncontrolled '{coord}', but every mode dominated by it is reached")
        return out


def mode_verdict(ctrb: ControllabilityReport, obsv: ObservabilityReport, names_c: Sequence[str],
                 names_o: Sequence[str], declared: Sequence[str] = ()) -> ModeVerdict:
    """Classify the hidden modes of a controllability and an observability report (modes named
    by :func:`dominant_coordinates`) against the coordinates a rig declares uncontrolled."""
    hidden = []
    for report, names, kind in ((ctrb, names_c, "uncontrollable"), (obsv, names_o, "unobservable")):
        for mode, name in zip(report.modes, names):
            if mode.hidden:
                hidden.append((kind, name, float(mode.freq_hz)))
    declared = tuple(declared)
    accepted = tuple(h for h in hidden if h[1] in declared)
    unexpected = tuple(h for h in hidden if h[1] not in declared)
    reached = tuple(c for c in declared if c not in {h[1] for h in hidden})
    return ModeVerdict(tuple(hidden), accepted, unexpected, reached)
