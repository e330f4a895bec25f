"""hinfsyn's per-gamma test against a plain reference implementation of the same test.

The reference (below) is the Glover-Doyle feasibility test written with the public scipy /
numpy calls only: ``np.block`` Hamiltonians, ``numpy.linalg.solve`` for every ``R^-1``
product, ``scipy.linalg.matrix_balance`` + ``eig(left=True, right=True)`` for the
imaginary-axis test of :func:`hinfinity._on_axis` on *every* Hamiltonian, then
``scipy.linalg.schur(sort='lhp')``, X tested before Y.  The library's ``_riccati_pair``
precomputes the gamma-independent products, calls LAPACK directly, skips the eigenvectors
when the Schur eigenvalues are clearly off (or on) the axis and may test Y first.  Checked:

* the same feasible / infeasible verdict at every level hinfsyn's bisection visits, on the
  textbook and seeded benchmark plants and on the rig designs' generalized plants (slow);
* the same ``X_inf``, ``Y_inf``, ``F``, ``L`` and the same central controller at the final
  level to 1e-10 relative;
* the Hamiltonian core agrees with the reference on seeded random Hamiltonians built to put
  eigenvalues on the axis, in the undecided band and clear of it (hypothesis);
* the LAPACK helpers agree with scipy / numpy (eigenvectors, linear solves, singular case,
  singular values, eigenvalues, the PSD test at its tolerance);
* the eigenvalue-only shortcut of the PBH / imaginary-axis-zero tests gives the full test's
  result on seeded modal systems with modes clear of, near and on the axis, controllable or
  not (hypothesis), and leaves the uncontrollable and axis modes to the full test.
"""

import math

import control
import numpy as np
import pytest
import scipy.linalg as sla
from hypothesis import given, settings, strategies as st

from avis_design.synthesis import examples as ex
from avis_design.synthesis import hinfinity as H

REL = 1e-10


# ---------------------------------------------------------------------------
# reference implementation (public scipy / numpy calls only)
# ---------------------------------------------------------------------------

def ref_riccati(Hm, axis_tol=1e-9, graph_rcond=1e-12):
    n = Hm.shape[0] // 2
    if n == 0:
        return np.zeros((0, 0)), 1.0
    if not np.all(np.isfinite(Hm)):
        return None
    Hb, (sc, _) = sla.matrix_balance(Hm, permute=False, separate=True)
    scale = max(1.0, np.linalg.norm(Hb, 1))
    ev, vl, vr = sla.eig(Hb, left=True, right=True)
    if not np.all(np.isfinite(ev)) or np.any(H._on_axis(ev, vl, vr, scale, damping=axis_tol)):
        return None
    _, Z, sdim = sla.schur(Hb, output="real", sort="lhp")
    if sdim != n:
        return None
    V = sc[:, None] * Z[:, :n]
    V = V / np.linalg.norm(V, axis=0, keepdims=True)
    U11, U21 = V[:n], V[n:]
    rc = 1.0 / np.linalg.cond(U11)
    if rc < graph_rcond:
        return None
    X = np.linalg.solve(U11.T, U21.T).T
    return 0.5 * (X + X.T), float(rc)


def ref_pair(N, gamma):
    """``(X, Y, F, L)`` or None: the Glover-Doyle test at ``gamma`` (X first, then Y)."""
    A, B1, B2, C1, C2, D11 = N.A, N.B1, N.B2, N.C1, N.C2, N.D11
    p1, m1 = D11.shape
    m2, p2 = B2.shape[1], C2.shape[0]
    B, C = np.hstack([B1, B2]), np.vstack([C1, C2])
    D1dot = np.hstack([D11, np.vstack([np.zeros((p1 - m2, m2)), np.eye(m2)])])
    Ddot1 = np.vstack([D11, np.hstack([np.zeros((p2, m1 - p2)), np.eye(p2)])])
    R = D1dot.T @ D1dot - sla.block_diag(gamma**2 * np.eye(m1), np.zeros((m2, m2)))
    Rt = Ddot1 @ Ddot1.T - sla.block_diag(gamma**2 * np.eye(p1), np.zeros((p2, p2)))
    try:
        Ax = A - B @ np.linalg.solve(R, D1dot.T @ C1)
        Hx = np.block([[Ax, -B @ np.linalg.solve(R, B.T)],
                       [-C1.T @ (np.eye(p1) - D1dot @ np.linalg.solve(R, D1dot.T)) @ C1, -Ax.T]])
        out = ref_riccati(Hx)
        if out is None or not H._psd(out[0]):
            return None
        X = out[0]
        Ay = A.T - C.T @ np.linalg.solve(Rt, Ddot1 @ B1.T)
        Hy = np.block([[Ay, -C.T @ np.linalg.solve(Rt, C)],
                       [-B1 @ (np.eye(m1) - Ddot1.T @ np.linalg.solve(Rt, Ddot1)) @ B1.T, -Ay.T]])
        out = ref_riccati(Hy)
        if out is None or not H._psd(out[0]):
            return None
        Y = out[0]
    except np.linalg.LinAlgError:
        return None
    if A.shape[0] and np.max(np.abs(np.linalg.eigvals(X @ Y))) >= gamma**2 * (1.0 - 1e-9):
        return None
    F = -np.linalg.solve(R, D1dot.T @ C1 + B.T @ X)
    L = -np.linalg.solve(Rt.T, (B1 @ Ddot1.T + Y @ C.T).T).T
    return X, Y, F, L


def rel(M, Mref):
    M, Mref = np.asarray(M), np.asarray(Mref)
    assert M.shape == Mref.shape
    if M.size == 0:
        return 0.0
    return float(np.max(np.abs(M - Mref)) / max(np.max(np.abs(Mref)), 1e-300))


def assert_same_as_reference(P, nmeas, ncon, monkeypatch, gamma_tol=1e-3):
    """hinfsyn's visited levels, verdicts, Riccati data and controller vs the reference."""
    P = control.ss(P)
    visited = []
    inner = H._riccati_pair

    def spy(N, g):
        sol, why = inner(N, g)
        visited.append((N, g, sol))
        return sol, why

    monkeypatch.setattr(H, "_riccati_pair", spy)
    r = H.hinfsyn(P, nmeas, ncon, gamma_tol=gamma_tol)
    monkeypatch.undo()
    assert len(visited) >= r.n_iter >= 5
    for N, g, sol in visited:
        ref = ref_pair(N, g)
        assert (sol is None) == (ref is None), f"verdict differs at gamma={g!r}"
        if sol is not None:
            for M, Mref in zip(sol[:4], ref):
                assert rel(M, Mref) <= REL
    # the controller hinfsyn returned is the central controller from the reference data
    N = visited[-1][0]
    ref = ref_pair(N, r.gamma_design)
    Kref = H._controller_original(N, r.gamma_design, ref + (1.0, 1.0))
    for M, Mref in zip((r.K.A, r.K.B, r.K.C, r.K.D), Kref):
        assert rel(M, Mref) <= REL
    return r


SMALL = {
    "skogestad_2_11": ex.skogestad_2_11,
    "scherer_1997_ex7": ex.scherer_1997_ex7,
    "testhinfsyn": ex.testhinfsyn_plant,
    "isolator_mixsyn": ex.isolator_mixsyn,
    "random_d11_d22": lambda: ("r", ex.random_generalized_plant(1, 3, 2, 2, 1, 1, True, True), 1, 1),
    "random_coupling": lambda: ("r", ex.random_generalized_plant(2, 3, 2, 2, 1, 1, False, False), 1, 1),
    "random_mimo": lambda: ("r", ex.random_generalized_plant(6, 4, 3, 3, 2, 2, False, False), 2, 2),
}


@pytest.mark.parametrize("name", sorted(SMALL))
def test_same_verdicts_and_controller_as_reference(name, monkeypatch):
    _, P, nmeas, ncon = SMALL[name]()
    assert_same_as_reference(P, nmeas, ncon, monkeypatch)


def test_lightly_damped_modal_plant_same_as_reference(monkeypatch):
    """Lightly damped modes (zeta = 0.02): Hamiltonian eigenvalues close to the axis, so
    the eigenvector-based axis test is exercised next to the shortcuts."""
    rng = np.random.default_rng(10)
    k = 5
    wn = np.logspace(0, 2, k)
    A = np.zeros((2 * k, 2 * k))
    for i, w in enumerate(wn):
        A[2 * i:2 * i + 2, 2 * i:2 * i + 2] = [[0.0, 1.0], [-w * w, -0.04 * w]]
    bw, bu, cz = np.zeros(2 * k), np.zeros(2 * k), np.zeros(2 * k)
    bw[1::2] = rng.standard_normal(k) * wn / math.sqrt(k)
    bu[1::2] = rng.standard_normal(k) * wn / math.sqrt(k)
    cz[0::2] = rng.standard_normal(k) * wn / math.sqrt(k)
    P = control.ss(A, np.column_stack([bw, np.zeros(2 * k), bu]), np.vstack([cz, np.zeros(2 * k), cz]),
                   [[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.1, 0.0]])
    assert_same_as_reference(P, 1, 1, monkeypatch)


@pytest.mark.slow
@pytest.mark.parametrize("rig", ["stage-on-avis", "tcn25"])
def test_rig_design_plants_same_as_reference(rig, monkeypatch):
    from avis_design import rigs
    from derivations.designs import stage_on_avis_hinf, tcn25

    module = {"stage-on-avis": stage_on_avis_hinf, "tcn25": tcn25}[rig]
    gp = module.hinf_plant(rigs.load(rig))
    assert_same_as_reference(gp.P, gp.nmeas, gp.ncon, monkeypatch)


# ---------------------------------------------------------------------------
# the Hamiltonian core on its own
# ---------------------------------------------------------------------------

def control_hamiltonian(rng, n, shift, gain):
    """``[[A, -B B^T], [-C^T C, -A^T]]`` with ``A`` shifted by ``shift``: eigenvalues on
    the axis (small ``gain`` against an unstable-free ``A`` near the axis) or clear of it."""
    A = rng.standard_normal((n, n))
    A = A - (np.max(np.linalg.eigvals(A).real) + shift) * np.eye(n)
    B = gain * rng.standard_normal((n, 1))
    C = gain * rng.standard_normal((1, n))
    return np.block([[A, B @ B.T], [-C.T @ C, -A.T]])   # H_inf-type sign: R = +B B^T


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 6),
       shift=st.sampled_from([0.0, 1e-9, 1e-7, 1e-5, 1e-3, 0.1, 1.0]),
       gain=st.sampled_from([1e-3, 0.3, 1.0, 3.0]))
def test_hamiltonian_core_matches_reference(seed, n, shift, gain):
    Hm = control_hamiltonian(np.random.default_rng(seed), n, shift, gain)
    ref = ref_riccati(Hm)
    got = H._ric_core(np.array(Hm, order="F"), 1e-9, 1e-12)
    assert (got is None) == (ref is None)
    if got is not None:
        assert rel(got[0], ref[0]) <= REL
        assert got[1] == pytest.approx(ref[1], rel=1e-8)


def test_hamiltonian_core_shortcut_bands(monkeypatch):
    """Scalar Hamiltonian [[a, r], [q, -a]], eigenvalues +-sqrt(a^2 + r q): purely imaginary
    (AXIS_SURE shortcut, no eigenvectors), a real pair +-1e-7 in the undecided band (the
    eigenvector test runs) and +-0.1 clear of the axis (AXIS_CLEAR shortcut); each verdict
    and solution equals the reference."""
    calls = []
    full = H._axis_failure
    monkeypatch.setattr(H, "_axis_failure", lambda *a: calls.append(1) or full(*a))
    a, q = 0.5, -1.0
    for lam2, none, eigvec_test in [(-4.0, True, False), (1e-14, False, True), (1e-2, False, False)]:
        Hm = np.array([[a, (lam2 - a * a) / q], [q, -a]])          # a^2 + r q = lam2
        calls.clear()
        got = H._ric_core(np.array(Hm, order="F"), 1e-9, 1e-12)
        ref = ref_riccati(Hm)
        assert (got is None) is none and (ref is None) is none
        assert bool(calls) is eigvec_test
        if got is not None:
            assert rel(got[0], ref[0]) <= REL


def test_public_riccati_from_hamiltonian_unchanged_semantics():
    """riccati_from_hamiltonian (validated entry point) = the core = the reference."""
    rng = np.random.default_rng(3)
    Hm = control_hamiltonian(rng, 4, 1.0, 0.3)
    X = H.riccati_from_hamiltonian(Hm)
    A, R, Q = Hm[:4, :4], Hm[:4, 4:], Hm[4:, :4]
    # A^T X + X A + X R X - Q = 0 with A + R X stable (the docstring's convention)
    res = A.T @ X + X @ A + X @ R @ X - Q
    assert np.max(np.abs(res)) <= 1e-10 * max(1.0, np.max(np.abs(X)))
    assert np.max(np.linalg.eigvals(A + R @ X).real) < 0
    assert rel(X, ref_riccati(Hm)[0]) <= REL
    with pytest.raises(H.SynthesisInputError, match="axis_tol"):
        H.riccati_from_hamiltonian(Hm, axis_tol=-1.0)


# ---------------------------------------------------------------------------
# LAPACK helpers
# ---------------------------------------------------------------------------

@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 9))
def test_eig_lr_matches_scipy(seed, n):
    M = np.random.default_rng(seed).standard_normal((n, n))
    ev, vl, vr = H._eig_lr(M)
    ev0, vl0, vr0 = sla.eig(M, left=True, right=True)
    assert np.allclose(ev, ev0, rtol=1e-12, atol=1e-12 * np.abs(ev0).max())
    assert np.allclose(vr, vr0, atol=1e-10) and np.allclose(vl, vl0, atol=1e-10)
    # they are eigenvectors
    assert np.allclose(M @ vr, vr * ev, atol=1e-10 * max(1.0, np.abs(M).max()))
    assert np.allclose(vl.conj().T @ M, ev[:, None] * vl.conj().T, atol=1e-10 * max(1.0, np.abs(M).max()))


def test_gesv_matches_numpy_and_raises_on_singular():
    rng = np.random.default_rng(0)
    A = rng.standard_normal((5, 5))
    B = rng.standard_normal((5, 3))
    assert np.allclose(H._gesv(A, B), np.linalg.solve(A, B), rtol=1e-13, atol=1e-13)
    with pytest.raises(np.linalg.LinAlgError):
        H._gesv(np.zeros((3, 3)), np.ones((3, 1)))


def test_lwork_cached_per_order():
    assert H._lwork("geev", 6) == H._lwork("geev", 6) >= 4 * 6
    assert H._lwork("gees", 6) >= 3 * 6


def test_svdvals_psd_eigvals_match_numpy():
    rng = np.random.default_rng(1)
    for n in (1, 2, 5, 12, 40):
        M = rng.standard_normal((n, n))
        assert np.allclose(H._svdvals(M), np.linalg.svd(M, compute_uv=False), rtol=1e-12, atol=1e-12 * n)
        ev, ev0 = np.sort_complex(H._eigvals(M)), np.sort_complex(np.linalg.eigvals(M))
        assert np.allclose(ev, ev0, rtol=1e-10, atol=1e-10 * np.abs(ev0).max())
        S = M @ M.T
        w = np.linalg.eigvalsh(S)
        shift = 1e-8 * max(1.0, np.abs(w).max())
        # PSD up to 1e-8 relative: the boundary cases either side of the tolerance
        assert H._psd(S) and H._psd(S - 0.5 * shift * np.eye(n) - w.min() * np.eye(n))
        assert not H._psd(S - 2.0 * shift * np.eye(n) - w.min() * np.eye(n))
    assert H._psd(np.zeros((0, 0)))


# ---------------------------------------------------------------------------
# eigenvalue-only shortcut of the PBH / axis-zero tests
# ---------------------------------------------------------------------------

def full_pbh(A, B, region):
    """_pbh_bad_modes with its shortcut disabled (the eigenvector-based test on every call)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(H, "_pbh_region_clear", lambda *args, **kwargs: False)
        return H._pbh_bad_modes(A, B, region=region)


def modal_system(rng, res, ims, scale, cond, uncontrollable):
    """``(A, B)`` with eigenvalues ``scale * (res + j ims)`` (conjugate pairs where ``ims > 0``)
    in random coordinates of condition ~``cond``; the modes flagged ``uncontrollable`` get a
    zero row of ``B`` in modal coordinates."""
    blocks, rows = [], []
    for re, im, unc in zip(res, ims, uncontrollable):
        if im > 0:
            blocks.append(scale * np.array([[re, im], [-im, re]]))
            rows += [not unc, not unc]
        else:
            blocks.append(np.array([[scale * re]]))
            rows.append(not unc)
    Lam = sla.block_diag(*blocks)
    n = Lam.shape[0]
    Bm = rng.standard_normal((n, 2)) * np.array(rows, float)[:, None]
    U, _ = np.linalg.qr(rng.standard_normal((n, n)))
    V, _ = np.linalg.qr(rng.standard_normal((n, n)))
    T = U @ np.diag(np.logspace(0, np.log10(cond), n)) @ V
    return T @ Lam @ np.linalg.inv(T), T @ Bm


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000), k=st.integers(1, 4),
       res=st.lists(st.sampled_from([-1.0, -0.3, -1e-3, -1e-6, -1e-9, 0.0, 1e-9, 1e-6, 1e-3, 0.5]),
                    min_size=4, max_size=4),
       complex_modes=st.lists(st.booleans(), min_size=4, max_size=4),
       unc=st.lists(st.booleans(), min_size=4, max_size=4),
       scale=st.sampled_from([1.0, 1e3, 1e-2]), cond=st.sampled_from([1.0, 1e2, 1e4]),
       region=st.sampled_from(["closed_rhp", "axis"]))
def test_pbh_shortcut_gives_the_full_test_result(seed, k, res, complex_modes, unc, scale, cond, region):
    rng = np.random.default_rng(seed)
    ims = [float(rng.uniform(0.5, 3.0)) if c else 0.0 for c in complex_modes[:k]]
    A, B = modal_system(rng, res[:k], ims, scale, cond, unc[:k])
    full = full_pbh(A, B, region)
    if H._pbh_region_clear(A, B, region):
        assert full == []
    assert H._pbh_bad_modes(A, B, region=region) == full


def test_pbh_shortcut_fires_and_defers():
    """The shortcut decides well-damped (stable or unstable, controllable) spectra and
    leaves uncontrollable unstable modes and axis modes to the full test."""
    rng = np.random.default_rng(4)
    A, B = modal_system(rng, [-1.0, -0.3, 0.5], [2.0, 0.0, 1.0], 10.0, 1e2, [False] * 3)
    assert H._pbh_region_clear(A, B, "closed_rhp") and H._pbh_region_clear(A, B, "axis")
    A, B = modal_system(rng, [-1.0, 0.5], [2.0, 0.0], 10.0, 1e2, [False, True])
    assert not H._pbh_region_clear(A, B, "closed_rhp")
    assert len(H._pbh_bad_modes(A, B)) == 1 == len(full_pbh(A, B, "closed_rhp"))
    A, B = modal_system(rng, [-1.0, 0.0], [2.0, 1.0], 10.0, 1e2, [False, True])
    assert not H._pbh_region_clear(A, B, "axis")
    assert len(H._pbh_bad_modes(A, B, region="axis")) == 2 == len(full_pbh(A, B, "axis"))

