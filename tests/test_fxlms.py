"""Filtered-x LMS with on-line secondary-path modelling (seed 004 eqs. 4.1-4.18)."""

import numpy as np
import pytest

from avis_design import rigs
from avis_design.adaptive import fxlms, probe_noise
from derivations.designs import cubic_hexapod as designs

TONE = designs.TONE_HZ


@pytest.fixture(scope="module")
def rig():
    return rigs.load("cubic-hexapod")


def _toy_plant(fs=2000.0, f0=60.0, zeta=0.05, delay=1):
    """A SISO mass-spring-damper (force -> acceleration) and the same path for the disturbance."""
    import control

    w = 2 * np.pi * f0
    sys = control.ss([[0, 1], [-w**2, -2 * zeta * w]], [[0, 0], [1, 1]], [[-w**2, -2 * zeta * w]], [[1, 1]])
    return fxlms.discretize(sys, fs, 1, delay)


def test_secondary_path_identification_converges_to_impulse_response():
    """With control off, V converges to the first n_v samples of the true impulse response (white aux noise)."""
    plant = _toy_plant(zeta=0.1)
    n = 6000
    ctrl = fxlms.FxLMS(1, 1, 1, n_w=4, n_v=64, mu_w=0.0, mu_v=0.05, aux_std=1.0, seed=3)
    fxlms.simulate(plant, ctrl, np.zeros(n), np.zeros(n), control_on=n)
    h = np.zeros(64)
    x = plant.Bu[:, 0].copy()
    h[1] = plant.Du[0, 0]
    for j in range(2, 64):
        h[j] = (plant.C @ x)[0]
        x = plant.A @ x
    err = np.linalg.norm(ctrl.V[0, 0] - h) / np.linalg.norm(h)
    assert err < 0.15
    # and without the aux noise nothing is identified (the seed's e*f gradient is not used)
    ctrl0 = fxlms.FxLMS(1, 1, 1, n_w=4, n_v=64, mu_w=0.0, mu_v=0.05, aux_std=0.0, seed=3)
    fxlms.simulate(plant, ctrl0, np.zeros(n), np.zeros(n), control_on=n)
    assert np.all(ctrl0.V == 0)


def test_toy_siso_cancels_tone():
    plant = _toy_plant(zeta=0.1)
    fs, n = plant.fs, 12000
    t = np.arange(n) / fs
    ref = np.sin(2 * np.pi * 60.0 * t)
    ctrl = fxlms.FxLMS(1, 1, 1, n_w=8, n_v=64, mu_w=0.001, mu_v=0.03, aux_std=0.02, seed=1)
    res = fxlms.simulate(plant, ctrl, ref, 0.02 * ref, control_on=int(1.0 * fs))
    assert res.attenuation_db(60.0, (0.0, 1.0), (4.0, 5.0)) > 30
    assert res.attenuation_db(60.0, (0.0, 1.0), (0.5, 1.0)) < 3  # nothing before control is switched on
    assert not res.diverged and np.all(np.isfinite(res.e))


def test_hexapod_siso_converges_and_recovers_after_mass_step(rig):
    """SISO on leg 1: >= 30 dB at 62.4 Hz, then a +20 % payload-mass step at 7 s, recovered (seed Fig. 7)."""
    sc = designs.fxlms_scenario(rig, channels=(0,), duration_s=14.0, control_on_s=1.5, mass_step=0.2, step_s=7.0)
    res = designs.run_fxlms(sc)
    before = (0.0, 1.5)
    assert res.attenuation_db(TONE, before, (5.0, 6.0)) > 30
    assert res.attenuation_db(TONE, before, (12.0, 13.0)) > 30
    # the seed reports total (not probe-corrected) figures: the raw error with the aux noise is still >= 20 dB down
    assert res.attenuation_db(TONE, before, (12.0, 13.0), quiet=False) > 20
    # the model tracked the change: V's response at the tone matches the new plant, not the old one
    H_new = sc.plants[1][1].frequency_response(TONE)[0, 0]
    H_old = sc.plants[0][1].frequency_response(TONE)[0, 0]
    H_v = res.controller.model_response(TONE, sc.fs)[0, 0]
    assert abs(np.angle(H_v / H_new)) < np.radians(45)
    assert abs(H_v - H_new) < abs(H_v - H_old)


def test_hexapod_two_channel(rig):
    """Multichannel (2 actuators x 2 error sensors, the seed's two-channel run), with a mass step."""
    sc = designs.fxlms_scenario(rig, channels=(0, 1), duration_s=14.0, control_on_s=1.5, mass_step=0.2, step_s=7.0)
    res = designs.run_fxlms(sc)
    before = (0.0, 1.5)
    assert res.e.shape[1] == 2 and res.a.shape[1] == 2
    assert res.attenuation_db(TONE, before, (6.0, 7.0)) > 30
    assert res.attenuation_db(TONE, before, (12.0, 13.0)) > 30
    # each channel, not only the norm
    a0 = res.tone_amplitude(TONE, *before)
    a1 = res.tone_amplitude(TONE, 12.0, 13.0)
    assert np.all(20 * np.log10(a0 / a1) > 25)


def test_divergence_raises_with_too_large_step(rig):
    sc = designs.fxlms_scenario(rig, channels=(0,), duration_s=4.0, control_on_s=1.0, mass_step=None)
    with pytest.raises(fxlms.DivergenceError) as info:
        designs.run_fxlms(sc, mu_w=3.0)  # normalised step above the NLMS bound of 2
    err = info.value
    assert err.sample > sc.control_on
    assert np.all(np.isfinite(err.result.e))
    # "stop" flags and keeps a finite record of full length, controller off after the stop
    res = designs.run_fxlms(sc, mu_w=3.0, on_divergence="stop")
    assert res.diverged and res.stopped_at == err.sample
    assert res.e.shape[0] == sc.reference.shape[0] and np.all(np.isfinite(res.e))
    assert np.all(res.controller.W == 0)
    # the seed's plain LMS (step in physical units) with a step far too large: caught too
    with pytest.raises(fxlms.DivergenceError):
        designs.run_fxlms(sc, mu_w=20.0, normalized=False)
    # the nominal steps do not trip the detector
    assert not designs.run_fxlms(sc).diverged
    assert not designs.run_fxlms(sc, mu_w=1e-3, normalized=False).diverged


def test_plain_lms_matches_reference_loop():
    """The vectorised update equals the plain nested-loop implementation (plain LMS, same noise)."""
    rng = np.random.default_rng(5)
    R, M, K, Nw, Nv = 2, 3, 2, 5, 7
    ctrl = fxlms.FxLMS(R, M, K, n_w=Nw, n_v=Nv, mu_w=1e-3, mu_v=1e-2, aux_std=1.0, normalized=False, remove_aux=True)
    ctrl.V[:] = rng.standard_normal(ctrl.V.shape)
    ctrl.W[:] = rng.standard_normal(ctrl.W.shape)
    W = ctrl.W.tolist()
    V = ctrl.V.tolist()
    u_hist = [[0.0] * max(Nw, Nv) for _ in range(R)]
    xi_hist = [[0.0] * Nv for _ in range(M)]
    g_hist = [[[[0.0] * Nw for _ in range(R)] for _ in range(M)] for _ in range(K)]
    for _ in range(20):
        u = rng.standard_normal(R)
        xi = rng.standard_normal(M)
        e = rng.standard_normal(K)
        # vectorised: inject known xi
        f_vec = ctrl.command(u) - ctrl.xi_hist[:, 0]
        ctrl.xi_hist[:, 0] = xi
        ctrl.update(e)
        for r in range(R):
            u_hist[r].pop()
            u_hist[r].insert(0, float(u[r]))
        for m in range(M):
            xi_hist[m].pop()
            xi_hist[m].insert(0, float(xi[m]))
        f_ref = fxlms.reference_step_python(W, V, u_hist, xi_hist, g_hist, e.tolist(), 1e-3, 1e-2)
        np.testing.assert_allclose(f_vec, f_ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(ctrl.W, np.array(W), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(ctrl.V, np.array(V), rtol=1e-10, atol=1e-12)


def test_bad_arguments():
    with pytest.raises(ValueError):
        fxlms.FxLMS(1, 1, 1, n_w=0)
    with pytest.raises(ValueError):
        fxlms.FxLMS(1, 1, 1, mu_w=-1)
    plant = _toy_plant()
    ctrl = fxlms.FxLMS(1, 2, 1)
    with pytest.raises(ValueError, match="channel"):
        fxlms.simulate(plant, ctrl, np.zeros(10), np.zeros(10))
    with pytest.raises(ValueError, match="on_divergence"):
        fxlms.simulate(plant, fxlms.FxLMS(1, 1, 1), np.zeros(10), np.zeros(10), on_divergence="ignore")


# -- state_dict / from_state_dict (the runtime loads filters from the controller file) ------------
def _feed(ctrl, us, es):
    """Run command/update on given u, e; returns commands (N, M) and eps (N, K)."""
    a, eps = [], []
    for u, e in zip(us, es):
        a.append(ctrl.command(u))
        eps.append(ctrl.update(e))
    return np.array(a), np.array(eps)


def _random_filter(n_h=0, seed=11):
    rng = np.random.default_rng(4)
    ctrl = fxlms.FxLMS(2, 3, 2, n_w=5, n_v=7, mu_w=0.05, mu_v=0.02, aux_std=0.3, seed=seed, leak=1e-4,
                       n_h=n_h, mu_h=0.1)
    ctrl.W[:] = rng.standard_normal(ctrl.W.shape)
    ctrl.V[:] = rng.standard_normal(ctrl.V.shape)
    ctrl.H[:] = rng.standard_normal(ctrl.H.shape)
    return ctrl


@pytest.mark.parametrize("n_h", [0, 4])
def test_state_dict_round_trip_is_bit_identical(n_h):
    """Restored (through JSON) at zero history, the copy produces bit-identical commands, eps and weights."""
    import json

    orig = _random_filter(n_h)
    d = json.loads(json.dumps(orig.state_dict()))
    expected = {"n_ref", "n_act", "n_err", "n_w", "n_v", "mu_w", "mu_v", "aux_std", "normalized", "remove_aux",
                "seed", "leak", "n_h", "mu_h", "eps", "W", "V", "H", "adapting", "identifying", "probe_state"}
    assert set(d) == expected
    assert np.array(d["W"]).shape == (3, 2, 5) and np.array(d["V"]).shape == (2, 3, 7)
    copy = fxlms.FxLMS.from_state_dict(d)
    assert np.array_equal(copy.W, orig.W) and np.array_equal(copy.V, orig.V) and np.array_equal(copy.H, orig.H)
    rng = np.random.default_rng(9)
    us, es = rng.standard_normal((300, 2)), rng.standard_normal((300, 2))
    a0, eps0 = _feed(orig, us, es)
    a1, eps1 = _feed(copy, us, es)
    assert np.array_equal(a0, a1) and np.array_equal(eps0, eps1)  # same seed -> same aux noise
    assert np.array_equal(copy.W, orig.W) and np.array_equal(copy.V, orig.V)
    assert not np.array_equal(copy.W, np.array(d["W"]))  # it did adapt (the comparison is not vacuous)
    # the restored W/V are the live arrays (the _W2/_V2 views), not detached copies
    assert np.shares_memory(copy._W2, copy.W) and np.shares_memory(copy._V2, copy.V)


def test_state_dict_flags_seed_and_extra_keys():
    orig = _random_filter()
    orig.adapting, orig.identifying = False, True
    d = orig.state_dict()
    copy = fxlms.FxLMS.from_state_dict({**d, "kind": "fxlms", "fs_hz": 2000.0})
    assert copy.adapting is False and copy.identifying is True
    w0 = copy.W.copy()
    _feed(copy, np.ones((50, 2)), np.ones((50, 2)))
    assert np.array_equal(copy.W, w0) and not np.array_equal(copy.V, orig.V)  # W frozen, V identified
    # without a stored probe position: a different seed gives different aux noise, the same seed the same
    fresh = {k: v for k, v in d.items() if k != "probe_state"}
    a_same = _feed(fxlms.FxLMS.from_state_dict(fresh), np.zeros((20, 2)), np.zeros((20, 2)))[0]
    a_ref = _feed(fxlms.FxLMS.from_state_dict(fresh), np.zeros((20, 2)), np.zeros((20, 2)))[0]
    a_other = _feed(fxlms.FxLMS.from_state_dict({**fresh, "seed": 12}), np.zeros((20, 2)), np.zeros((20, 2)))[0]
    assert np.array_equal(a_same, a_ref) and not np.allclose(a_same, a_other)
    assert np.array_equal(a_same, _feed(fxlms.FxLMS(2, 3, 2, n_w=5, n_v=7, aux_std=0.3, seed=11),
                                        np.zeros((20, 2)), np.zeros((20, 2)))[0])
    assert fxlms.FxLMS.from_state_dict({**d, "seed": None}).seed is None
    with pytest.raises(ValueError, match="unknown key.*fs_hz"):
        fxlms.FxLMS.from_state_dict({**d, "fs_hz": 2000.0}, strict=True)


@pytest.mark.parametrize("change, match", [
    (lambda d: d.pop("V"), r"missing key\(s\) \['V'\]"),
    (lambda d: d.pop("mu_w"), "missing.*mu_w"),
    (lambda d: d.update(W=np.zeros((3, 2, 4)).tolist()), r"'W' has shape \(3, 2, 4\), expected \(3, 2, 5\)"),
    (lambda d: d.update(V=[[1.0, "x"]]), "'V' is not a numeric array"),
    (lambda d: d.update(W=np.full((3, 2, 5), np.nan).tolist()), "'W' has non-finite"),
    (lambda d: d.update(n_w=5.0), "'n_w' must be an int"),
    (lambda d: d.update(n_act=True), "'n_act' must be an int"),
    (lambda d: d.update(mu_v="0.1"), "'mu_v' must be a finite number"),
    (lambda d: d.update(normalized=1), "'normalized' must be a bool"),
    (lambda d: d.update(seed=1.5), "'seed' must be an int or None"),
    (lambda d: d.update(n_v=0), "n_v must be >= 1"),
    (lambda d: d.update(kind="feaf"), "'kind' is 'feaf'"),
    (lambda d: d.update(probe_state="12"), "'probe_state' must be 16 hex digits"),
    (lambda d: d.update(probe_state=17), "'probe_state' must be 16 hex digits"),
    (lambda d: d.update(seed=-1), r"seed must be an integer in \[0, 2\*\*64\)"),
])
def test_from_state_dict_rejects_bad_state(change, match):
    d = _random_filter().state_dict()
    change(d)
    with pytest.raises(ValueError, match=match):
        fxlms.FxLMS.from_state_dict(d)
    with pytest.raises(ValueError, match="expected a dict"):
        fxlms.FxLMS.from_state_dict([1, 2])


@pytest.mark.parametrize("n_before", [0, 1, 4095, 4096, 5000])
def test_restored_filter_continues_the_probe_sequence(n_before):
    """state_dict carries the probe position: the restored filter's xi(k) are the original's next ones
    (also across the 4096-sample block boundaries of the vectorised draw)."""
    import json

    orig = fxlms.FxLMS(1, 3, 2, n_w=2, n_v=3, mu_w=0.0, mu_v=0.0, aux_std=0.25, seed=7)
    for _ in range(n_before):
        orig.command(np.zeros(1))
    copy = fxlms.FxLMS.from_state_dict(json.loads(json.dumps(orig.state_dict())))
    xi_o, xi_c = [], []
    for _ in range(300):
        orig.command(np.zeros(1))
        copy.command(np.zeros(1))
        xi_o.append(orig.xi_hist[:, 0].copy())
        xi_c.append(copy.xi_hist[:, 0].copy())
    assert np.array_equal(xi_o, xi_c)
    # independent check: the probe values are the generator's, 3 channels per sample, times aux_std
    z = probe_noise.ProbeNoise(3, seed=7).draw(n_before + 300)[n_before:]
    assert np.array_equal(np.array(xi_o), z * 0.25) and np.std(xi_o) > 0.2
    # probe=False does not advance the generator
    p = orig.probe.state
    orig.command(np.zeros(1), probe=False)
    assert orig.probe.state == p and np.all(orig.xi_hist[:, 0] == 0)


def test_simulate_tracks_the_model_and_the_true_path(rig):
    """track_hz records V(e^jw) and the active plant's P2 every track_every samples (P2 switches at the step)."""
    sc = designs.fxlms_scenario(rig, channels=(0,), duration_s=2.0, control_on_s=1.0, mass_step=0.2, step_s=1.0)
    res = designs.run_fxlms(sc, track_hz=TONE, track_every=250)
    assert res.track_k.tolist() == list(range(249, 4000, 250))
    assert res.track_V.shape == res.track_P.shape == (16, 1, 1)
    np.testing.assert_allclose(res.track_V[-1], res.controller.model_response(TONE, sc.fs))
    P0, P1 = (sc.plants[i][1].frequency_response(TONE) for i in (0, 1))
    assert np.allclose(res.track_P[:8], P0) and np.allclose(res.track_P[8:], P1) and not np.allclose(P0, P1)
    assert designs.run_fxlms(sc).track_V is None
    with pytest.raises(ValueError, match="track_hz"):
        designs.run_fxlms(sc, track_hz=5000.0)
