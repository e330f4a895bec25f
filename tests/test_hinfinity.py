"""Tests for avis_design.synthesis: H-infinity norm, LMI cross-checks, hinfsyn, state feedback,
and the closed-loop check inside hinfsyn (stability relative to scale against the full
eigenvector-based criterion, closed-form norms, SLICOT AB13DD and our own hinf_norm, the
fallback when SLICOT fails).

Reference values:
* Skogestad & Postlethwaite, Multivariable Feedback Control (2nd ed.), Example 2.11
  (S/KS mixed sensitivity): optimal gamma = 1.37.
* python-control tests/robust_test.py ``testHinfsyn`` plant and its expected
  (Octave/SB10AD) controller K = ss(-3, 1, -1, 0).
* Scherer, Gahinet & Chilali, IEEE TAC 42(7) 1997, Example 7: H-infinity channel
  alone, optimal gamma = 9.508.
"""

import math

import control
import cvxpy as cp
import numpy as np
import pytest
import scipy.linalg as sla
import slycot

from avis_design.synthesis.examples import random_generalized_plant
from avis_design.synthesis import (SynthesisError, hinf_norm, hinf_norm_lmi, hinf_state_feedback,
                                   hinf_synthesis_lmi_gamma, hinfsyn, is_stable, lft_lower,
                                   mixsyn_plant)
from avis_design.synthesis.hinfinity import _gamma_d, _normalise, check_plant
from avis_design.synthesis.norms import freqresp_sigma

# cvxpy warns "Solution may be inaccurate" on some SDPs; the tolerances below cover it
pytestmark = pytest.mark.filterwarnings("ignore:Solution may be inaccurate")


# ---------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------

def random_stable(rng, n, m, p, discrete=False):
    """Random stable system with resonant modes (poles mixed real/complex)."""
    A = rng.standard_normal((n, n))
    ev = np.linalg.eigvals(A)
    if discrete:
        A = 0.97 * A / np.max(np.abs(ev))
    else:
        A = A - (np.max(ev.real) + rng.uniform(0.05, 1.0)) * np.eye(n)
    B = rng.standard_normal((n, m))
    C = rng.standard_normal((p, n))
    D = 0.3 * rng.standard_normal((p, m))
    return control.ss(A, B, C, D, 1.0 if discrete else 0)


def ab13dd(sys):
    A, B, C, D = (np.asarray(M, dtype=float) for M in (sys.A, sys.B, sys.C, sys.D))
    n, m, p = A.shape[0], B.shape[1], C.shape[0]
    dico = "D" if sys.isdtime(strict=True) else "C"
    g, f = slycot.ab13dd(dico, "I", "N", "D", n, m, p, A, np.eye(n), B, C, D)
    return g, f


random_plant = random_generalized_plant  # one definition, shared with the benchmarks


def assert_verified(r, P, nmeas, ncon, tol=1e-3):
    lo, hi = r.gamma_opt_bounds
    assert lo <= hi
    assert is_stable(r.CL)
    # recompute independently of the result object
    CL = lft_lower(P, r.K, nmeas, ncon)
    g, _ = hinf_norm(CL)
    assert g == pytest.approx(r.gamma, rel=1e-6, abs=1e-12)
    assert g <= hi * (1 + tol) + 1e-12


# ---------------------------------------------------------------------------
# norms
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("discrete", [False, True])
def test_hinf_norm_vs_ab13dd_and_sweep(discrete):
    rng = np.random.default_rng(1234 + discrete)
    for _ in range(12):
        n, m, p = rng.integers(1, 7), rng.integers(1, 4), rng.integers(1, 4)
        sys = random_stable(rng, n, m, p, discrete)
        g, w = hinf_norm(sys)
        gs, _ = ab13dd(sys)
        assert g == pytest.approx(gs, rel=3e-6)
        # our value is a gain actually attained at w (a lower bound) ...
        if math.isinf(w):
            assert g == pytest.approx(np.linalg.svd(sys.D, compute_uv=False)[0], rel=1e-12)
        else:
            assert freqresp_sigma(sys, [w])[0] == pytest.approx(g, rel=1e-9)
        # ... and no frequency of a dense sweep exceeds it
        om = np.linspace(0, np.pi, 4001) if discrete else np.concatenate(
            [[0.0], np.logspace(-3, 3, 4000)])
        assert freqresp_sigma(sys, om).max() <= g * (1 + 2e-6)


def test_hinf_norm_analytic_resonance():
    for zeta in (0.5, 0.1, 0.01, 0.001):
        wn = 7.0
        G = control.tf([wn**2], [1, 2 * zeta * wn, wn**2])
        g, w = hinf_norm(G)
        assert g == pytest.approx(1 / (2 * zeta * math.sqrt(1 - zeta**2)), rel=2e-6)
        assert w == pytest.approx(wn * math.sqrt(1 - 2 * zeta**2), rel=1e-3)


def test_hinf_norm_discrete_analytic():
    # G(z) = 1 / (z - a): peak 1/(1-|a|) at theta = 0 (a > 0) or pi (a < 0)
    dt = 0.01
    for a in (0.9, -0.8):
        g, w = hinf_norm(control.ss([[a]], [[1]], [[1]], [[0]], dt))
        assert g == pytest.approx(1 / (1 - abs(a)), rel=2e-6)
        assert w == pytest.approx(0.0 if a > 0 else math.pi / dt, abs=1e-6)


def test_hinf_norm_unstable_and_static():
    g, w = hinf_norm(control.tf([1], [1, -1]))
    assert math.isinf(g)
    g, w = hinf_norm(control.tf([1], [1, 0, 4]))       # poles on the axis at +-2j
    assert math.isinf(g) and w == pytest.approx(2.0)
    g, _ = hinf_norm(np.array([[3.0, 4.0]]))
    assert g == pytest.approx(5.0)
    assert is_stable(control.tf([1], [1, 1]))
    assert not is_stable(control.tf([1], [1, 1]), margin=1.5)
    assert not is_stable(control.tf([1], [1, 0]))
    assert is_stable(control.ss([[0.5]], [[1]], [[1]], [[0]], 1.0))
    assert not is_stable(control.ss([[1.0]], [[1]], [[1]], [[0]], 1.0))


def test_hinf_norm_lmi_agrees():
    rng = np.random.default_rng(7)
    for discrete in (False, True):
        for _ in range(3):
            sys = random_stable(rng, 3, 2, 2, discrete)
            g, _ = hinf_norm(sys)
            assert hinf_norm_lmi(sys) == pytest.approx(g, rel=1e-4)


# ---------------------------------------------------------------------------
# hinfsyn: literature values
# ---------------------------------------------------------------------------

def skogestad_2_11_plant():
    s = control.tf("s")
    G = 200 / ((10 * s + 1) * (0.05 * s + 1) ** 2)
    M, wB, A = 1.5, 10.0, 1e-4
    Wp = (s / M + wB) / (s + wB * A)
    return G, Wp, mixsyn_plant(G, W1=Wp, W2=1.0)


def test_skogestad_example_2_11():
    G, Wp, P = skogestad_2_11_plant()
    r = hinfsyn(P, 1, 1)
    assert r.gamma == pytest.approx(1.37, rel=1e-2)
    lo, hi = r.gamma_opt_bounds
    assert hi - lo <= 1e-3 * hi
    assert_verified(r, P, 1, 1)
    # the design meets ||W_P S||_inf <= gamma and ||K S||_inf <= gamma
    K = r.K
    S = control.feedback(1, G * K)
    assert hinf_norm(Wp * S)[0] <= r.gamma * (1 + 1e-6)
    assert hinf_norm(K * S)[0] <= r.gamma * (1 + 1e-6)
    assert list(r.CL.input_labels) == ["w[0]"]
    assert list(r.CL.output_labels) == ["z1[0]", "z2[0]"]
    assert list(r.K.input_labels) == ["e[0]"] and list(r.K.output_labels) == ["u[0]"]
    # the LMI value is a verified-feasible level, hence never below our infeasible bound
    # (on this badly scaled plant CLARABEL stops early: ~1.43 instead of 1.366)
    assert hinf_synthesis_lmi_gamma(P, 1, 1) >= lo * (1 - 1e-6)


def test_python_control_testHinfsyn_plant():
    # python-control tests/robust_test.py::testHinfsyn; Octave (SB10AD) gives
    # K = ss(-3, 1, -1, 0).  Here x' = -x + w + u, z = x + u, y = x + w: the
    # observer xhat' = -3 xhat + y is exact, u = -xhat makes z = 0, so the
    # optimal gamma is 0 (infimum) and the central controller is that K.
    p = control.ss(-1, [[1, 1]], [[1], [1]], [[0, 1], [1, 0]])
    r = hinfsyn(p, 1, 1)
    np.testing.assert_allclose(r.K.A, [[-3]], atol=1e-6)
    np.testing.assert_allclose(r.K.B, [[1]], atol=1e-6)
    np.testing.assert_allclose(r.K.C, [[-1]], atol=1e-6)
    np.testing.assert_allclose(r.K.D, [[0]], atol=1e-6)
    np.testing.assert_allclose(r.CL.A, [[-1, -1], [1, -3]], atol=1e-6)
    assert r.gamma < 1e-6
    assert r.gamma_opt_bounds[0] == 0.0          # never infeasible: the optimum is 0
    assert r.gamma_opt_bounds[1] < 1e-6


def test_scherer_gahinet_chilali_example_7():
    # SGC 1997 Example 7, H-infinity channel z_inf = [x1; u], y = x2 + 2 w.
    A = np.array([[0, 10, 2], [-1, 1, 0], [0, 2, -5.0]])
    B1 = np.array([[1], [0], [1.0]])
    B2 = np.array([[0], [1], [0.0]])
    C1 = np.array([[1, 0, 0], [0, 0, 0.0]])
    D12 = np.array([[0], [1.0]])
    C2 = np.array([[0, 1, 0.0]])
    D21 = np.array([[2.0]])
    P = control.ss(A, np.hstack([B1, B2]), np.vstack([C1, C2]),
                   np.block([[np.zeros((2, 1)), D12], [D21, np.zeros((1, 1))]]))
    r = hinfsyn(P, 1, 1, gamma_tol=1e-5)
    assert r.gamma == pytest.approx(9.508, abs=1e-3)
    assert_verified(r, P, 1, 1, tol=1e-5)
    assert hinf_synthesis_lmi_gamma(P, 1, 1) == pytest.approx(9.508, abs=2e-3)


# ---------------------------------------------------------------------------
# hinfsyn vs the LMI optimum on random plants
# ---------------------------------------------------------------------------

RANDOM_CASES = [
    # seed, (n, m1, p1, m2, p2), d11, d22
    (0, (2, 1, 1, 1, 1), True, True),
    (1, (3, 2, 2, 1, 1), True, True),
    (3, (4, 2, 3, 2, 1), True, False),
    (4, (3, 3, 2, 1, 2), True, True),
    (6, (4, 3, 3, 2, 2), False, True),
]


@pytest.mark.parametrize("seed,dims,d11,d22", RANDOM_CASES)
def test_random_plants_riccati_vs_lmi(seed, dims, d11, d22):
    n, m1, p1, m2, p2 = dims
    P = random_plant(seed, n, m1, p1, m2, p2, d11, d22)
    r = hinfsyn(P, p2, m2)
    assert_verified(r, P, p2, m2)
    g_lmi = hinf_synthesis_lmi_gamma(P, p2, m2)
    lo, hi = r.gamma_opt_bounds
    assert hi == pytest.approx(g_lmi, rel=1e-2)
    # the LMI optimum lies inside our bisection bracket (up to solver accuracy)
    assert lo <= g_lmi * (1 + 1e-4)
    assert hi >= g_lmi * (1 - 1e-4)


def test_gamma_max_argument_and_infeasible_gamma_max():
    P = random_plant(1, 3, 2, 2, 1, 1)
    r = hinfsyn(P, 1, 1, gamma_max=50.0)
    assert_verified(r, P, 1, 1)
    with pytest.raises(SynthesisError, match="not achievable"):
        hinfsyn(P, 1, 1, gamma_max=0.5 * r.gamma_opt_bounds[0])


# ---------------------------------------------------------------------------
# the control.hinfsyn (slycot sb10ad) trap
# ---------------------------------------------------------------------------

# Plant 1 (= random_plant(5, 2, 2, 2, 1, 1)), D11 != 0, D22 != 0.
TRAP_P1 = dict(
    A=[[-0.8019314252534474, -1.324358995628145],
       [-0.24836162209524854, 0.4204452380655215]],
    B=[[1.1360465324896427, 0.10970639932180819, -0.5526473205362324],
       [-0.7847803553442784, 0.7487457707345911, 1.6347830429585775]],
    C=[[0.27276877584472176, -1.2333286640307717],
       [-0.9582652054360887, 1.6000190889991115],
       [0.2028824405086084, -1.7321348424395848]],
    D=[[-0.04184809640851291, -0.5816129867223743, -0.7133133716322436],
       [-0.31464404703077725, -0.24400291163842872, 0.5533784703532895],
       [-0.06308597192528916, -0.5894312580326048, 0.12289134796713508]],
)
# Plant 2 (= random_plant(2, 3, 2, 2, 1, 1, d11=False, d22=False)): D11 = 0, D22 = 0.
TRAP_P2 = dict(
    A=[[0.18905338179353307, -0.5227484414807474, -0.41306354339189344],
       [-2.4414673826398556, 1.799707382720902, 1.1441658720372287],
       [-0.32542283686782436, 0.7738065867276614, 0.28121066979764925]],
    B=[[-0.5538228364240524, 0.9775674511260357, -0.31055654665915255],
       [-0.3288239040579627, -0.7921467553588982, 0.45495807124085547],
       [-0.09919805171738795, 0.5452887139646817, -0.6071856998706371]],
    C=[[0.12682784711186987, -0.8922740434297903, 0.8414649723701431],
       [0.18803508698068597, 0.33057100813532614, 0.41050391297026284],
       [-1.0107575001533344, 0.7831809961440773, 2.0567028183423686]],
    D=[[0.0, 0.0, -1.6384425032355252],
       [0.0, 0.0, -1.7294114671544816],
       [-1.50483141386432, 0.8414588934539998, 0.0]],
)


def _ss(d):
    return control.ss(*(np.array(d[k]) for k in "ABCD"))


def test_control_hinfsyn_reports_gamma_below_optimum_d11():
    """control.hinfsyn's reported gamma vs the recomputed norm of its own closed loop.

    Observed with python-control 0.10.2 / slycot 0.7: sb10ad reports gamma ~ 0.085,
    below even the D11 (Parrott) lower bound 0.614 that no controller can beat,
    while the closed loop of the returned controller has norm ~ 1.81.  Our
    bisection gives 1.685, confirmed by the LMI optimum.
    """
    P = _ss(TRAP_P1)
    _, CLc, gam_c, _ = control.hinfsyn(P, 1, 1)
    true_c, _ = hinf_norm(CLc)
    g_lower = _gamma_d(_normalise(*check_plant(P, 1, 1)))
    assert gam_c < g_lower                 # reported value is impossible
    assert true_c > 1.5 * gam_c            # and inconsistent with its own closed loop
    r = hinfsyn(P, 1, 1)
    assert_verified(r, P, 1, 1)
    assert r.gamma_opt_bounds[0] >= g_lower
    g_lmi = hinf_synthesis_lmi_gamma(P, 1, 1)
    assert r.gamma == pytest.approx(g_lmi, rel=2e-3)
    assert r.gamma < true_c                # ours is also the better controller


def test_control_hinfsyn_d11_ignored_square_case():
    """testHinfsyn plant with D11 = 1: the optimum is still 0 (Dk can cancel D11
    through the square D12, D21), sb10ad reports ~1e-8 but its closed loop has norm 2."""
    p = control.ss(-1, [[1, 1]], [[1], [1]], [[1, 1], [1, 0]])
    _, CLc, gam_c, _ = control.hinfsyn(p, 1, 1)
    assert gam_c < 1e-6
    assert hinf_norm(CLc)[0] == pytest.approx(2.0, rel=1e-6)
    r = hinfsyn(p, 1, 1)
    assert_verified(r, p, 1, 1)
    assert r.gamma < 1e-6


def test_control_hinfsyn_unstable_closed_loop_d11_zero():
    """Standard plant (D11 = 0, D22 = 0): sb10ad iterates so close to the optimum that
    its controller has a pole at ~ -3e11 and the closed loop is unstable."""
    P = _ss(TRAP_P2)
    _, CLc, gam_c, _ = control.hinfsyn(P, 1, 1)
    assert not is_stable(CLc)
    assert math.isinf(hinf_norm(CLc)[0])
    r = hinfsyn(P, 1, 1)
    assert_verified(r, P, 1, 1)
    assert r.gamma == pytest.approx(gam_c, rel=2e-3)   # the reported level itself is right


def test_control_hinfsyn_consistent_cases_agree_with_ours():
    """On plants where sb10ad's controller is valid, both gammas agree (ours within tol)."""
    for seed, dims in [(0, (2, 1, 1, 1, 1)), (1, (3, 2, 2, 1, 1))]:
        n, m1, p1, m2, p2 = dims
        P = random_plant(seed, n, m1, p1, m2, p2)
        _, CLc, gam_c, _ = control.hinfsyn(P, p2, m2)
        true_c, _ = hinf_norm(CLc)
        assert true_c == pytest.approx(gam_c, rel=1e-4)
        r = hinfsyn(P, p2, m2)
        assert gam_c * (1 - 1e-6) <= r.gamma <= gam_c * (1 + 1e-3)


# ---------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------

def test_rank_deficient_d12():
    P = control.ss([[-1.0]], [[1.0, 1.0]], [[1.0], [1.0]], [[0.0, 0.0], [1.0, 0.0]])
    with pytest.raises(SynthesisError, match="D12"):
        hinfsyn(P, 1, 1)
    assert issubclass(SynthesisError, ValueError)


def test_rank_deficient_d21():
    P = control.ss([[-1.0]], [[1.0, 1.0]], [[1.0], [1.0]], [[0.0, 1.0], [0.0, 0.0]])
    with pytest.raises(SynthesisError, match="D21"):
        hinfsyn(P, 1, 1)


def test_not_stabilisable_and_not_detectable():
    # unstable mode x2 not driven by u
    A = np.diag([-1.0, 1.0])
    P = control.ss(A, [[1, 1], [1, 0]], [[1, 1], [1, 1]], [[0, 1], [1, 0]])
    with pytest.raises(SynthesisError, match="stabilisable"):
        hinfsyn(P, 1, 1)
    P = control.ss(A, [[1, 1], [1, 1]], [[1, 1], [1, 0]], [[0, 1], [1, 0]])
    with pytest.raises(SynthesisError, match="detectable"):
        hinfsyn(P, 1, 1)


def test_imaginary_axis_zeros_of_p12_and_p21():
    # x' = -x + w + u, z = -x + u: P12 = (s)/(s+1) has a zero at s = 0
    P = control.ss(-1, [[1, 1]], [[-1], [1]], [[0, 1], [1, 0]])
    with pytest.raises(SynthesisError, match="P12.*imaginary axis"):
        hinfsyn(P, 1, 1)
    # y = -x + w: P21 = s/(s+1) has a zero at s = 0
    P = control.ss(-1, [[1, 1]], [[1], [-1]], [[0, 1], [1, 0]])
    with pytest.raises(SynthesisError, match="P21.*imaginary axis"):
        hinfsyn(P, 1, 1)
    # the same structure with the zero moved to s = -0.1 is accepted
    P = control.ss(-1, [[1, 1]], [[-0.9], [1]], [[0, 1], [1, 0]])
    assert_verified(hinfsyn(P, 1, 1), P, 1, 1)


def test_discrete_plant_is_solved_in_discrete_time():
    """hinfsyn on a discrete plant returns a discrete controller whose closed loop, by the
    discrete H-infinity norm (an independent computation), is stable and within gamma."""
    P = control.ss([[0.5]], [[1, 1]], [[1], [1]], [[0, 1], [1, 0]], 0.1)
    res = hinfsyn(P, 1, 1)
    assert res.K.dt == 0.1
    cl = lft_lower(P, res.K, 1, 1)
    assert is_stable(cl)
    assert hinf_norm(cl)[0] <= res.gamma * (1 + 1e-6)


# ---------------------------------------------------------------------------
# state feedback
# ---------------------------------------------------------------------------

def _sf_lmi_gamma(A, B1, B2, C1, D12):
    """Independent optimal state-feedback level: min g s.t. the BRL in (Q, Y), K = -Y Q^-1."""
    n, m1, m2, p1 = A.shape[0], B1.shape[1], B2.shape[1], C1.shape[0]
    Q = cp.Variable((n, n), symmetric=True)
    Y = cp.Variable((m2, n))
    g = cp.Variable()
    M = cp.bmat([
        [A @ Q + Q @ A.T + B2 @ Y + Y.T @ B2.T, B1, (C1 @ Q + D12 @ Y).T],
        [B1.T, -g * np.eye(m1), np.zeros((m1, p1))],
        [C1 @ Q + D12 @ Y, np.zeros((p1, m1)), -g * np.eye(p1)],
    ])
    N = n + m1 + p1
    prob = cp.Problem(cp.Minimize(g), [0.5 * (M + M.T) << -1e-8 * np.eye(N), Q >> 1e-8 * np.eye(n)])
    prob.solve(solver="CLARABEL")
    return g.value


@pytest.mark.parametrize("seed,cross", [(10, False), (11, True), (12, True)])
def test_state_feedback_optimal_vs_lmi(seed, cross):
    rng = np.random.default_rng(seed)
    n, m1, m2 = 3, 2, 1
    A = rng.standard_normal((n, n))
    B1 = rng.standard_normal((n, m1))
    B2 = rng.standard_normal((n, m2))
    if cross:
        C1 = rng.standard_normal((2, n))
        D12 = rng.standard_normal((2, m2))
    else:                                          # C1^T D12 = 0, D12^T D12 = I
        C1 = np.vstack([rng.standard_normal((1, n)), np.zeros((1, n))])
        D12 = np.array([[0.0], [1.0]])
    r = hinf_state_feedback(A, B1, B2, C1, D12)
    lo, hi = r.gamma_opt_bounds
    assert is_stable(control.ss(A - B2 @ r.K, B1, C1 - D12 @ r.K, 0))
    CL = control.ss(A - B2 @ r.K, B1, C1 - D12 @ r.K, np.zeros((2, m1)))
    assert hinf_norm(CL)[0] == pytest.approx(r.gamma, rel=1e-9)
    assert r.gamma <= hi * (1 + 1e-3)
    assert hi == pytest.approx(_sf_lmi_gamma(A, B1, B2, C1, D12), rel=1e-2)
    # Riccati residual and the gain formula
    R = D12.T @ D12
    g = r.gamma_design
    Pm = r.P
    Ar = A - B2 @ np.linalg.solve(R, D12.T @ C1)
    Qr = C1.T @ (np.eye(2) - D12 @ np.linalg.solve(R, D12.T)) @ C1
    res = Ar.T @ Pm + Pm @ Ar + Pm @ (B1 @ B1.T / g**2 - B2 @ np.linalg.solve(R, B2.T)) @ Pm + Qr
    assert np.max(np.abs(res)) <= 1e-7 * max(1.0, np.max(np.abs(Pm)) ** 2)
    np.testing.assert_allclose(r.K, np.linalg.solve(R, B2.T @ Pm + D12.T @ C1), rtol=1e-10)
    if not cross:
        np.testing.assert_allclose(r.K, B2.T @ Pm, rtol=1e-10, atol=1e-12)


def test_state_feedback_given_gamma_and_infeasible():
    A = np.array([[0.0, 1.0], [-1.0, -0.2]])
    B1 = np.array([[0.0], [1.0]])
    B2 = np.array([[0.0], [1.0]])
    C1 = np.array([[1.0, 0.0], [0.0, 0.0]])
    D12 = np.array([[0.0], [1.0]])
    opt = hinf_state_feedback(A, B1, B2, C1, D12)
    r = hinf_state_feedback(A, B1, B2, C1, D12, gamma=2 * opt.gamma_opt_bounds[1])
    assert r.gamma <= 2 * opt.gamma_opt_bounds[1]
    assert r.gamma >= opt.gamma_opt_bounds[0]
    with pytest.raises(SynthesisError, match="not achievable"):
        hinf_state_feedback(A, B1, B2, C1, D12, gamma=0.5 * opt.gamma_opt_bounds[0])
    with pytest.raises(SynthesisError, match="D12"):
        hinf_state_feedback(A, B1, B2, C1, np.zeros((2, 1)))


def test_lft_lower_matches_control_lft_with_d22():
    P = random_plant(3, 3, 2, 2, 1, 1, d11=True, d22=True)
    K = control.ss([[-2.0, 0.3], [0.1, -1.0]], [[1.0], [0.5]], [[0.4, -0.2]], [[0.3]])
    CL = lft_lower(P, K, 1, 1)
    CLc = P.lft(K)           # python-control StateSpace.lft (lower LFT, u = K y)
    om = np.logspace(-2, 2, 30)
    np.testing.assert_allclose(CL(1j * om), CLc(1j * om), rtol=1e-9, atol=1e-12)


def test_random_plant_sweep_vs_lmi():
    """100 random plants of mixed sizes/D-structure: every synthesis verifies and the
    bisection bracket agrees with the LMI optimum (where the SDP solves reliably)."""
    from avis_design.synthesis import LMIError
    rng = np.random.default_rng(99)
    lmi_failures = 0
    for i in range(100):
        n = int(rng.integers(1, 7))
        m1, p1 = int(rng.integers(1, 4)), int(rng.integers(1, 4))
        m2, p2 = int(rng.integers(1, min(p1, 3) + 1)), int(rng.integers(1, min(m1, 3) + 1))
        d11, d22 = bool(rng.integers(0, 2)), bool(rng.integers(0, 2))
        P = random_plant(1000 + i, n, m1, p1, m2, p2, d11, d22)
        r = hinfsyn(P, p2, m2)
        assert_verified(r, P, p2, m2)
        try:
            g_lmi = hinf_synthesis_lmi_gamma(P, p2, m2)
        except LMIError:
            lmi_failures += 1
            continue
        assert r.gamma_opt_bounds[1] == pytest.approx(g_lmi, rel=1e-2, abs=1e-6)
    assert lmi_failures <= 5


# ---------------------------------------------------------------------------
# the closed-loop check inside hinfsyn (stability relative to scale, AB13DD norm)
# ---------------------------------------------------------------------------

def _full_stability(A):
    """The stability criterion of ``_closed_loop_stable`` without its shortcut (public scipy calls)."""
    from avis_design.synthesis import hinfinity as H

    if A.shape[0] == 0:
        return True
    Ab = sla.matrix_balance(A, permute=False)[0]
    ev, vl, vr = sla.eig(Ab, left=True, right=True)
    scale = max(1.0, np.linalg.norm(Ab, 1))
    return bool(np.all(np.isfinite(ev)) and ev.real.max() < 0 and not H._on_axis(ev, vl, vr, scale).any())


def test_closed_loop_check_values_and_tolerances():
    from avis_design.synthesis import hinfinity as H

    # 1/(s+1): norm 1; 2/(s^2 + 0.2 s + 1): resonant peak 2 / (0.2 sqrt(1 - 0.01)) = 10.0504
    assert H._verify_matrices((np.array([[-1.0]]), np.array([[1.0]]), np.array([[1.0]]),
                               np.zeros((1, 1)))) == pytest.approx(1.0, rel=1e-9)
    A = np.array([[0.0, 1.0], [-1.0, -0.2]])
    mats = (A, np.array([[0.0], [2.0]]), np.array([[1.0, 0.0]]), np.zeros((1, 1)))
    assert H._verify_matrices(mats) == pytest.approx(2.0 / (0.2 * math.sqrt(0.99)), rel=1e-9)
    # unstable, marginal (Re below the accuracy floor of a matrix of size 1e6) and
    # undamped-in-the-relative-sense poles are rejected; a slow well-damped pole is not
    for lam, scale, stable in [(0.1, 1.0, False), (-1e-14, 1.0, False), (-1e-7, 1e6, False),
                               (-1e-6, 1.0, True), (-1e-6, 1e3, True)]:
        Acl = np.diag([lam, -scale])
        assert H._closed_loop_stable(Acl) is stable, (lam, scale)
        assert _full_stability(Acl) is stable
    # a resonance with damping ratio 1e-10 is on the axis; 1e-6 is not
    for zeta, stable in [(1e-10, False), (1e-6, True)]:
        w = 10.0
        Acl = np.array([[0.0, 1.0], [-w * w, -2 * zeta * w]])
        assert H._closed_loop_stable(Acl) is stable
    assert math.isinf(H._verify_matrices((np.diag([0.1, -1.0]), np.ones((2, 1)), np.ones((1, 2)),
                                          np.zeros((1, 1)))))


@pytest.mark.parametrize("seed", range(6))
def test_closed_loop_stability_shortcut_matches_full_criterion(seed):
    """The eigenvector-free shortcut decides like the full axis test on matrices with poles
    clear of the axis, near it (relative 1e-12 .. 1e-5) and on it."""
    from avis_design.synthesis import hinfinity as H

    rng = np.random.default_rng(seed)
    for shift in (1.0, 1e-3, 1e-5, 1e-8, 1e-12, 0.0, -1e-3):
        n = int(rng.integers(1, 8))
        A = rng.standard_normal((n, n)) * 10.0 ** rng.uniform(-2, 4)
        A = A - (np.linalg.eigvals(A).real.max() + shift * np.abs(A).max()) * np.eye(n)
        assert H._closed_loop_stable(A) == _full_stability(A), (seed, shift)


def test_hinfsyn_gamma_is_the_ab13dd_norm_and_the_referee_agrees():
    """HinfResult.gamma = AB13DD's norm of CL (no equilibration, 1e-10); our own level-set
    iteration hinf_norm agrees to its 1e-6 accuracy."""
    for seed in (0, 1, 2):
        P = random_plant(seed, 3, 2, 2, 1, 1, seed % 2 == 0, seed == 1)
        r = hinfsyn(P, 1, 1)
        A, B, C, D = (np.asarray(M) for M in (r.CL.A, r.CL.B, r.CL.C, r.CL.D))
        n, m, p = A.shape[0], B.shape[1], C.shape[0]
        g_ab = slycot.ab13dd("C", "I", "N", "D", n, m, p, A, np.eye(n), B, C, D, tol=1e-10)[0]
        assert r.gamma == pytest.approx(g_ab, rel=1e-12)
        assert hinf_norm(r.CL)[0] == pytest.approx(r.gamma, rel=2e-6)


def test_closed_loop_norm_falls_back_to_hinf_norm_when_slicot_fails(monkeypatch):
    from avis_design.synthesis import hinfinity as H
    from avis_design.synthesis.examples import skogestad_2_11

    _, P, nmeas, ncon = skogestad_2_11()
    r0 = hinfsyn(P, nmeas, ncon)

    def broken(*args, **kwargs):
        raise slycot.exceptions.SlycotArithmeticError("QR algorithm did not converge", 2)

    monkeypatch.setattr(H.slycot, "ab13dd", broken)
    r1 = hinfsyn(P, nmeas, ncon)
    assert r1.gamma_design == r0.gamma_design
    assert r1.gamma == pytest.approx(hinf_norm(r0.CL)[0], rel=1e-12)
    assert r1.gamma == pytest.approx(r0.gamma, rel=2e-6)
