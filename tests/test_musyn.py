"""D-K iteration (musyn) on the S&P distillation example, driver logic, tcn25 design, notebook."""


import control
import numpy as np
import pytest

from avis_design.robust.dfit import is_stable_minimum_phase
from avis_design.robust.musyn import (d_fit_step, distillation_rp_plant, k_step, mu_step, musyn, scale_plant)
from avis_design.robust.mussv import mussv
from avis_design.synthesis import hinf_norm, is_stable, lft_lower

OMEGA = np.logspace(-3, 2, 24)


@pytest.fixture(scope="module")
def distillation():
    P, blk = distillation_rp_plant()
    res = musyn(P, blk, 2, 2, omega=OMEGA, max_iter=3, fit_order=2, dense_factor=2)
    return P, blk, res


def test_musyn_textbook_mu_decreases_and_is_verified(distillation):
    P, blk, res = distillation
    h = res.history
    assert len(h) >= 2
    first = h[0]
    assert first.fit_orders == (0, 0)  # iteration 1 is the pure H-infinity design
    # S&P Table 8.2: iteration 1 gamma 1.1823, mu 1.1818 (our grid/bisection: within 2 %)
    assert first.gamma == pytest.approx(1.18, rel=0.02)
    assert min(x.mu_peak for x in h[1:]) < first.mu_peak * 0.95  # D-K improves on H-infinity
    assert res.mu <= first.gamma
    assert res.mu < first.mu_peak
    # closed loop stable, recomputed independently of musyn (python-control frequency response)
    CL = lft_lower(P, res.K, 2, 2)
    assert is_stable(CL)
    Mf = np.moveaxis(np.asarray(CL(1j * res.omega_dense)), -1, 0)  # python-control evaluation
    mu = mussv(Mf, blk)
    assert float(np.max(mu.upper)) == pytest.approx(res.mu, rel=1e-3)
    assert np.max(mu.lower) <= res.mu * (1 + 1e-6)
    # the returned mu is on a denser grid than the iteration grid
    assert len(res.omega_dense) > len(res.omega)
    assert "peak mu" in res.table()


def test_k_step_gamma_bounds_scaled_mu(distillation):
    P, blk, res = distillation
    # the K-step gamma is the H-inf norm of the D-scaled closed loop, an upper bound on
    # sigma_max(D M D^-1) >= mu at every frequency for the D that produced it
    it = res.best_iteration
    Ps = scale_plant(P, blk, res.dscales, 2, 2) if res.dscales else P
    g, _ = hinf_norm(lft_lower(Ps, res.K, 2, 2))
    assert g == pytest.approx(res.history[it - 1].gamma, rel=1e-3)
    assert res.history[it - 1].mu_peak <= g * (1 + 1e-3)
    for d in res.dscales:
        assert is_stable_minimum_phase(d)


def test_driver_stops_without_improvement_and_uses_plugged_steps():
    P, blk = distillation_rp_plant()
    calls = {"k": 0, "mu": 0, "dfit": 0}

    def k(Ps, nmeas, ncon, **kw):
        calls["k"] += 1
        return k_step(Ps, nmeas, ncon, **kw)

    def mu(CL, b, omega, **kw):
        calls["mu"] += 1
        r = mu_step(CL, b, omega, **kw)
        r.upper[:] = 2.0  # constant peak: no improvement after iteration 1
        return r

    def dfit(m, b, omega, order, **kw):
        calls["dfit"] += 1
        return d_fit_step(m, b, omega, order, **kw)

    res = musyn(P, blk, 2, 2, omega=OMEGA[::3], max_iter=6, fit_order=1, dense_factor=1,
                steps={"k": k, "mu": mu, "dfit": dfit}, mussv_options={"method": "osborne", "compute_lower": False})
    assert len(res.history) == 2 and calls == {"k": 2, "mu": 2, "dfit": 1}
    assert res.best_iteration == 1


def test_driver_never_returns_unstable_loop():
    P, blk = distillation_rp_plant()
    state = {"n": 0}

    class Fake:
        def __init__(self, K, gamma):
            self.K, self.gamma = K, gamma

    def k(Ps, nmeas, ncon, **kw):
        state["n"] += 1
        r = k_step(Ps, nmeas, ncon, **kw)
        if state["n"] == 1:
            return r
        return Fake(control.ss([], [], [], 50.0 * np.eye(2)), 0.01)  # destabilising static gain

    def mu(CL, b, omega, **kw):
        r = mu_step(CL, b, omega, **kw) if is_stable(CL) else None
        if r is None:  # an unstable loop with a (bogus) tiny mu must still be rejected
            r = mu_step(lft_lower(P, control.ss([], [], [], np.zeros((2, 2))), 2, 2), b, omega, **kw)
            r.upper[:] = 1e-3
        return r

    res = musyn(P, blk, 2, 2, omega=OMEGA[::3], max_iter=3, fit_order=1, dense_factor=1,
                steps={"k": k, "mu": mu}, mussv_options={"method": "osborne", "compute_lower": False})
    assert not res.history[1].stable
    assert res.best_iteration == 1
    assert is_stable(lft_lower(P, res.K, 2, 2))


def test_musyn_rejects_bad_structure():
    P, blk = distillation_rp_plant()
    with pytest.raises(ValueError):
        musyn(P, [[1, 1], [2, 2]], 2, 2, omega=OMEGA)  # blk does not match P's channels


def test_scale_plant_scales_channels():
    P, blk = distillation_rp_plant()
    d = control.ss([[-1.0]], [[1.0]], [[3.0]], [[2.0]])  # (2s + 5)/(s + 1)
    Ps = scale_plant(P, blk, [d, d], 2, 2)
    w = np.array([0.3, 3.0])
    a = np.asarray(P(1j * w))
    b = np.asarray(Ps(1j * w))
    dv = (2 * 1j * w + 5) / (1j * w + 1)
    np.testing.assert_allclose(b[0, 4], dv * a[0, 4])  # z_I1 row scaled by d
    np.testing.assert_allclose(b[2, 0], a[2, 0] / dv)  # w_I1 column scaled by 1/d
    np.testing.assert_allclose(b[2, 2], a[2, 2])  # performance block untouched
    np.testing.assert_allclose(b[4, 4], a[4, 4])  # measurement / control untouched
    np.testing.assert_allclose(b[0, 1], 0 * a[0, 1], atol=1e-12)  # z_I1 from w_I2 stays 0


# ------------------------------------------------------------------------------ tcn25
@pytest.fixture(scope="module")
def tcn25_rig():
    from avis_design import rigs

    rig = rigs.load("tcn25")
    return rig, rig.derive("kane")


def _check_design(res, min_db):
    assert res.closed_loop.stable
    ctrl = res.controller
    assert ctrl.input_names == ["sz1", "sz2", "sz3"]
    assert ctrl.output_names == ["az1", "az2", "az3", "az4"]
    f = res.figures
    assert f["passive_transmissibility_db_at_resonance"] > 15  # lightly damped suspension
    assert f["reduction_db_at_resonance"] > min_db
    assert np.isfinite(f["mu_robust_performance"])
    return f


def test_tcn25_mu_design(tcn25_rig):
    from derivations.designs.tcn25_mu import tcn25_mu

    rig, model = tcn25_rig
    res = tcn25_mu(rig, model=model)
    f = _check_design(res, 20.0)  # seed 001: ~20 dB around the suspension resonance
    assert f["mu_robust_performance"] < 1.0  # robust performance over the FRF-set cover
    assert f["rot_reduction_db_at_resonance"] > 10.0
    assert f["frf_set_closed_loops_stable"]
    hist = f["musyn_history"]
    assert min(h[2] for h in hist[1:]) < hist[0][2]
    assert res.controller.sys.nstates <= f["controller_states_full"]


@pytest.mark.slow
def test_tcn25_mu_registered_and_cheap_variant(tcn25_rig):
    from avis_design.designs import available, design

    rig, model = tcn25_rig
    assert "mu" in available("tcn25")
    res = design(rig, "mu", model=model, n_frf=6, max_iter=2, n_omega=40)
    _check_design(res, 10.0)


# ---------------------------------------------------------------------------- notebook



def test_musyn_with_a_repeated_scalar_block():
    """A repeated complex scalar (same delta on both input channels) is scaled as a full
    block during the iteration (a subset of its D-scales: conservative) and the result's
    mu is computed with the true structure, so it is at most the iteration's peak."""
    import numpy as np

    from avis_design.robust.blocks import BlockStructure
    from avis_design.robust.musyn import distillation_rp_plant, iteration_structure, musyn
    from avis_design.robust.mussv import mussv
    from avis_design.robust.uncertainty import freqresp

    P, _ = distillation_rp_plant()
    blk = [[2, 0], [2, 2]]
    it = iteration_structure(BlockStructure(blk))
    assert [b.kind for b in it.blocks] == ["full", "full"]
    res = musyn(P, blk, 2, 2, omega=np.logspace(-3, 2, 30), max_iter=3, fit_order=2)
    assert np.isfinite(res.mu) and res.mu <= min(h.mu_peak for h in res.history) * (1 + 1e-3)
    check = mussv(freqresp(res.CL, res.omega_dense), blk, omega=res.omega_dense)
    assert np.max(check.upper) == pytest.approx(res.mu, rel=1e-3)
