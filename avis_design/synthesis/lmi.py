"""LMI (semidefinite programming) cross-checks for H-infinity analysis and synthesis.

Who does what
-------------
* cvxpy builds the semidefinite programs; the CLARABEL interior-point solver
  (SCS as a fallback) solves them.  Our own code: the LMIs themselves and the
  null-space projections (computed with ``scipy.linalg.null_space``).
* These functions are deliberately independent of the Riccati machinery in
  :mod:`avis_design.synthesis.hinfinity` and of the Hamiltonian iteration in
  :mod:`avis_design.synthesis.norms`: they exist to cross-check them.

Formulations
------------
* Bounded real lemma (continuous time), ``||G||_inf < gamma`` iff there is
  ``X = X^T > 0`` with ::

      [[A^T X + X A, X B,       C^T     ],
       [B^T X,      -gamma I,   D^T     ],   < 0
       [C,           D,        -gamma I ]]

  (discrete time: ``[[A^T X A - X, A^T X B, C^T], [B^T X A, B^T X B - gamma I,
  D^T], [C, D, -gamma I]] < 0``).  ``gamma`` enters linearly: minimise it.
* Output-feedback synthesis (Gahinet & Apkarian 1994, Int. J. Robust Nonlinear
  Control 4:421-448; Scherer, Gahinet & Chilali 1997): a stabilising
  controller of order ``n`` with ``||T_zw||_inf < gamma`` exists iff there are
  symmetric ``R, S`` with ::

      N_R^T [[A R + R A^T, R C1^T, B1], [C1 R, -gamma I, D11], [B1^T, D11^T, -gamma I]] N_R < 0
      N_S^T [[A^T S + S A, S B1, C1^T], [B1^T S, -gamma I, D11^T], [C1, D11, -gamma I]] N_S < 0
      [[R, I], [I, S]] >= 0

  with ``N_R = blkdiag(null([B2^T, D12^T]), I)`` and
  ``N_S = blkdiag(null([C2, D21]), I)``.  ``D22`` does not affect the optimal
  gamma.  Continuous time only.

Strict inequalities are imposed with a small margin ``eps`` (``<= -eps I``).
Every returned value has been checked a posteriori: the LMIs evaluated at the
solver's point hold to 1e-6 relative, so the returned gamma is (up to that
tolerance) *achievable*, i.e. an upper estimate of the infimum.  Its distance
from the infimum depends on the solver: at the H-infinity optimum the feasible
set degenerates (``R``, ``S`` grow, the coupling LMI becomes singular), so
CLARABEL often stops with status "optimal_inaccurate"; on random plants the
value is within ~5e-3 of the Riccati optimum, but on badly scaled plants
(slow weight poles, e.g. Skogestad-Postlethwaite Example 2.11 with its weight
pole at -1e-3) it can be several per cent high.  Use it as a cross-check, not
as the design tool.
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import scipy.linalg as sla

from avis_design import validate as _v

from .hinfinity import SynthesisInputError
from .norms import MAX_ENTRY, _is_discrete

__all__ = ["hinf_norm_lmi", "hinf_synthesis_lmi_gamma", "LMIError"]


class LMIError(RuntimeError):
    """The SDP solver failed or reported a non-optimal status."""


def _solve(prob: cp.Problem, solver: str | None, residual=None):
    """Solve with CLARABEL (then SCS); accept a solution only if ``residual()`` is small.

    ``residual()`` returns the worst constraint violation relative to the size
    of the LMI blocks; solutions flagged "inaccurate" are kept only if it is
    below 1e-6.
    """
    solvers = [solver] if solver else ["CLARABEL", "SCS"]
    errors = []
    for s in solvers:
        try:
            prob.solve(solver=s)
        except cp.error.SolverError as exc:  # pragma: no cover - solver specific
            errors.append(f"{s}: {exc}")
            continue
        if prob.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
            errors.append(f"{s}: status {prob.status}")
            continue
        viol = residual() if residual is not None else 0.0
        if viol <= 1e-6:
            return prob.value
        errors.append(f"{s}: status {prob.status}, relative LMI violation {viol:.2e}")
    raise LMIError("SDP not solved reliably: " + "; ".join(errors))


def _violation(pairs):
    """max over (matrix, sign) of the relative violation of sign*M <= 0."""
    worst = 0.0
    for M, scale in pairs:
        M = np.asarray(M, dtype=float)
        lam = float(np.linalg.eigvalsh(0.5 * (M + M.T)).max())
        worst = max(worst, lam / max(1.0, scale))
    return worst


def _sym(M):
    return 0.5 * (M + M.T)


def hinf_norm_lmi(sys, *, eps: float = 1e-9, solver: str | None = None) -> float:
    """H-infinity norm of a stable system from the bounded real lemma (cvxpy).

    Returns the minimal ``gamma`` (same units as ``sys``).  Raises
    :class:`LMIError` if the SDP is infeasible (e.g. ``sys`` unstable); InputError for a
    ``sys`` with inf/NaN or entries above 1e150, or ``eps`` not positive finite.
    """
    sys = _v.lti(sys, "sys", max_abs=MAX_ENTRY)
    eps = _v.real(eps, "eps", positive=True)
    A, B, C, D = (np.asarray(M, dtype=float) for M in (sys.A, sys.B, sys.C, sys.D))
    n, m, p = A.shape[0], B.shape[1], C.shape[0]
    if n == 0:
        return float(np.linalg.svd(D, compute_uv=False)[0])
    X = cp.Variable((n, n), symmetric=True)
    g = cp.Variable()
    Im, Ip = np.eye(m), np.eye(p)
    if _is_discrete(sys):
        M = cp.bmat([
            [A.T @ X @ A - X, A.T @ X @ B, C.T],
            [B.T @ X @ A, B.T @ X @ B - g * Im, D.T],
            [C, D, -g * Ip],
        ])
    else:
        M = cp.bmat([
            [A.T @ X + X @ A, X @ B, C.T],
            [B.T @ X, -g * Im, D.T],
            [C, D, -g * Ip],
        ])
    N = n + m + p
    cons = [_sym(M) << -eps * np.eye(N), X >> eps * np.eye(n)]
    prob = cp.Problem(cp.Minimize(g), cons)

    def residual():
        Mv = M.value
        return _violation([(Mv, np.abs(Mv).max()), (-X.value, np.abs(X.value).max())])

    return float(_solve(prob, solver, residual))


def hinf_synthesis_lmi_gamma(P, nmeas: int, ncon: int, *, eps: float = 1e-8,
                             solver: str | None = None) -> float:
    """Optimal output-feedback H-infinity level of ``P`` (Gahinet-Apkarian LMIs).

    ``P`` is the generalized plant with inputs ``[w; u]`` (last ``ncon`` are
    ``u``) and outputs ``[z; y]`` (last ``nmeas`` are ``y``), continuous time.
    Returns the minimal ``gamma`` over full-order stabilising controllers.
    Bad arguments (``P`` with inf/NaN, ``nmeas``/``ncon`` not integers >= 1, ``eps`` not
    positive finite) raise :class:`~avis_design.synthesis.hinfinity.SynthesisInputError`.
    """
    P = _v.lti(P, "P", max_abs=MAX_ENTRY, error=SynthesisInputError)
    nmeas = _v.integer(nmeas, "nmeas", minimum=1, error=SynthesisInputError)
    ncon = _v.integer(ncon, "ncon", minimum=1, error=SynthesisInputError)
    eps = _v.real(eps, "eps", positive=True, error=SynthesisInputError)
    if _is_discrete(P):
        raise NotImplementedError("hinf_synthesis_lmi_gamma: continuous-time plants only")
    A, B, C, D = (np.asarray(M, dtype=float) for M in (P.A, P.B, P.C, P.D))
    n = A.shape[0]
    m1 = B.shape[1] - ncon
    p1 = C.shape[0] - nmeas
    if m1 < 1 or p1 < 1:
        raise SynthesisInputError("ncon/nmeas: plant needs at least one exogenous input and one performance "
                                  f"output besides u and y; got ncon={ncon}, nmeas={nmeas} for a "
                                  f"{P.noutputs}x{P.ninputs} P", "ncon" if m1 < 1 else "nmeas")
    B1, B2 = B[:, :m1], B[:, m1:]
    C1, C2 = C[:p1, :], C[p1:, :]
    D11, D12, D21 = D[:p1, :m1], D[:p1, m1:], D[p1:, :m1]

    NR = sla.null_space(np.hstack([B2.T, D12.T]))   # (n + p1) x k
    NS = sla.null_space(np.hstack([C2, D21]))       # (n + m1) x l
    R = cp.Variable((n, n), symmetric=True)
    S = cp.Variable((n, n), symmetric=True)
    g = cp.Variable()
    cons = []
    checks = []
    if NR.shape[1] > 0:
        WR = sla.block_diag(NR, np.eye(m1))
        MR = cp.bmat([
            [A @ R + R @ A.T, R @ C1.T, B1],
            [C1 @ R, -g * np.eye(p1), D11],
            [B1.T, D11.T, -g * np.eye(m1)],
        ])
        cons.append(_sym(WR.T @ MR @ WR) << -eps * np.eye(WR.shape[1]))
        checks.append(lambda: WR.T @ MR.value @ WR)
    if NS.shape[1] > 0:
        WS = sla.block_diag(NS, np.eye(p1))
        MS = cp.bmat([
            [A.T @ S + S @ A, S @ B1, C1.T],
            [B1.T @ S, -g * np.eye(m1), D11.T],
            [C1, D11, -g * np.eye(p1)],
        ])
        cons.append(_sym(WS.T @ MS @ WS) << -eps * np.eye(WS.shape[1]))
        checks.append(lambda: WS.T @ MS.value @ WS)
    I = np.eye(n)
    coupling = cp.bmat([[R, I], [I, S]])
    cons.append(_sym(coupling) >> 0)
    cons.append(g >= 0)
    prob = cp.Problem(cp.Minimize(g), cons)

    def residual():
        mats = [c() for c in checks] + [-coupling.value]
        return _violation([(M, np.abs(M).max()) for M in mats])

    return float(_solve(prob, solver, residual))
