"""FeAF (seed 000 eqs. 18-28): basis from the model, S^-1 models, NLMS/RLS/Kalman adaptation
with the seed-test mismatch, divergence detection, the ``feaf`` design and the notebook."""

import json
from pathlib import Path

import numpy as np
import pytest
import scipy.signal

from avis_design.adaptive import feaf


@pytest.fixture(scope="module")
def setup(stage_rig):
    return feaf.build_setup(stage_rig)


@pytest.fixture(scope="module")
def nlms_run(setup):
    return feaf.adapt(setup, duration_s=4.0, law="nlms", mu=0.02, seed=3)


def test_basis_is_built_from_the_model(setup, stage_kane):
    from avis_design.controllers import stage_feedforward
    from avis_design.controllers.floor_feedforward import floor_force_gains

    assert setup.basis_names == ("x0_dot_hat", "z0_dot_hat", "theta0_dot_hat", "x0_hat", "z0_hat", "theta0_hat",
                                 "r_ddot", "r_dot", "r")
    assert setup.stage_basis_names == ("r_ddot", "r_dot", "r")
    GD, GK = floor_force_gains(stage_kane, ("F_x", "F_z", "M"))
    np.testing.assert_allclose(setup.W0[:, :3], -GD)
    np.testing.assert_allclose(setup.W0[:, 3:6], -GK)
    g2, g1, g0 = stage_feedforward(stage_kane).numeric(stage_kane.values)
    np.testing.assert_allclose(setup.W0[:, 6:], np.column_stack([g2[:3], g1[:3], g0[:3]]))  # eq. (14)
    v = stage_kane.values
    np.testing.assert_allclose(setup.wa0, [v["m_a"], v["d_a"], v["k_a"]])  # eq. (11)
    # eq. (14) in the print: F_x = m_a r'', M = h_a m_a r'' - m_a g r
    assert setup.W0[0, 6] == pytest.approx(v["m_a"]) and setup.W0[2, 8] == pytest.approx(-v["m_a"] * v["g"])
    mask = feaf.structure_mask(setup)
    assert mask[1].sum() == 2 and mask[0, 6:].all() and not mask[1, 6:].any()
    assert feaf.structure_mask(setup, "full").all()


def test_filtered_error_model_maps_forces_back(setup):
    """Nominal plant: eps(k) = W u(k-1) (AVIS, eq. 24 with weak integration) and
    eps_a(k) = -L u_a(k-1) (stage, eq. 28): impulse responses to 1e-3."""
    assert feaf.spectral_radius(setup.Gi_inv) < 1 and feaf.spectral_radius(setup.Ga_inv) < 1
    cl = feaf.closed_loop(setup, feaf.Mismatch())
    ins, outs = list(cl.input_labels), list(cl.output_labels)
    A, B, C, D = (np.asarray(m) for m in (cl.A, cl.B, cl.C, cl.D))
    n = 3000
    oe = [outs.index(o) for o in ("epsi_x", "epsi_z", "epsi_M", "eps_a")]
    W = scipy.signal.lfilter(*setup.W_filter, np.r_[1.0, np.zeros(n - 2)])
    L = scipy.signal.lfilter(*setup.L_filter, np.r_[1.0, np.zeros(n - 2)])
    for j, name in enumerate(("ff_F_x", "ff_F_z", "ff_M", "ff_F_a")):
        x = np.zeros(A.shape[0])
        h = np.zeros((n, 4))
        for k in range(n):
            u = np.zeros(B.shape[1])
            u[ins.index(name)] = 1.0 if k == 0 else 0.0
            h[k] = C[oe] @ x + D[oe] @ u
            x = A @ x + B @ u
        expected = np.zeros((n, 4))
        expected[1:, j] = W if j < 3 else -L
        scale = np.array([1.0, 1.0, 0.1, 1.0])  # N, N, N m (0.1 m lever) per unit force
        assert h[0] @ h[0] == 0  # strictly causal
        if j < 3:
            np.testing.assert_allclose(h[:, :3] * scale[:3] / scale[j], expected[:, :3], atol=2e-3)
        else:
            np.testing.assert_allclose(h[:, 3], expected[:, 3], atol=1e-3)


def test_nlms_removes_the_mismatch(setup, nlms_run):
    run = nlms_run
    assert not run.diverged
    m_a = setup.model.values["m_a"]
    assert run.wa_converged[0] == pytest.approx(1.05 * m_a, rel=0.01)  # stage mass +5 % learnt (eq. 26)
    assert run.W_converged[0, 6] == pytest.approx(1.05 * m_a / 0.9, rel=0.03)  # F_x: m_a r'' / k_act
    assert run.W_converged[1, 4] == pytest.approx(setup.W0[1, 4] / 0.9, rel=0.03)  # F_z: -k_z z0 / k_act
    first, last = run.eps_rms["first_s"], run.eps_rms["last_s"]
    assert np.all(last[[0, 2, 3]] < 0.05 * first[[0, 2, 3]])  # x, M and stage: the reaction forces are learnt
    assert last[1] < 2 * first[1]  # z: no reaction force, already at its noise level
    ev = feaf.evaluate(setup, run.W_converged, run.wa_converged)
    ev0 = feaf.evaluate(setup, setup.W0, setup.wa0)
    assert np.all(ev.attenuation > 10 * ev0.attenuation)  # every harmonic at least 10x better than the model
    assert np.all(ev.attenuation > 100)
    assert ev.stage_error_rms_m < 0.1 * ev0.stage_error_rms_m
    assert "seed Table 1" in ev.table()


@pytest.mark.parametrize("law, options, gain, mass_tol", [
    ("kalman", {"q": 1e-5, "r": 1.0, "p0": 1e-2}, 20.0, 0.01),
    ("rls", {"lam": 0.9999, "p0": 1e-2}, 20.0, 0.01),
])
def test_rls_and_kalman_converge(setup, law, options, gain, mass_tol):
    run = feaf.adapt(setup, duration_s=3.0, law=law, seed=5, **options)
    assert not run.diverged
    ev = feaf.evaluate(setup, run.W_converged, run.wa_converged)
    ev0 = feaf.evaluate(setup, setup.W0, setup.wa0)
    assert np.all(ev.attenuation > gain * ev0.attenuation)
    assert run.wa_converged[0] == pytest.approx(1.05 * setup.model.values["m_a"], rel=mass_tol)


def test_modified_error_restores_the_nlms_step_range(setup):
    """Plain FeAF (error from past weights) diverges at mu = 1; the modified filtered error is
    stable at mu = 1.5, inside the theoretical NLMS range (0, 2)."""
    plain = feaf.adapt(setup, duration_s=2.0, law="nlms", mu=1.0, seed=1, modified=False, on_divergence="stop")
    assert plain.diverged
    mod = feaf.adapt(setup, duration_s=2.0, law="nlms", mu=1.5, seed=1)
    assert not mod.diverged and np.all(mod.eps_rms["last_s"] < 0.01)


def test_divergence_is_detected_not_nan(setup):
    with pytest.raises(feaf.FeAFDiverged, match="diverged at sample") as info:
        feaf.adapt(setup, duration_s=2.0, law="nlms", mu=4.0, seed=1)
    assert info.value.sample > 0 and info.value.result is not None
    run = feaf.adapt(setup, duration_s=2.0, law="nlms", mu=4.0, seed=1, on_divergence="stop")
    assert run.diverged and run.stopped_at == info.value.sample
    for arr in (run.W_final, run.wa_final, run.W_history, run.W_converged):
        assert np.all(np.isfinite(arr))
    # a documented stable step stays bounded on the same data
    ok = feaf.adapt(setup, duration_s=2.0, law="nlms", mu=0.3, seed=1)
    assert not ok.diverged


def test_bad_input(setup, stage_rig):
    with pytest.raises(ValueError, match="unknown gain law"):
        feaf.adapt(setup, duration_s=0.1, law="lms2")
    with pytest.raises(ValueError, match="mu"):
        feaf.adapt(setup, duration_s=0.1, mu=0.0)
    with pytest.raises(ValueError, match="lam"):
        feaf.adapt(setup, duration_s=0.1, law="rls", lam=1.5)
    with pytest.raises(ValueError, match="on_divergence"):
        feaf.adapt(setup, duration_s=0.1, on_divergence="ignore")
    with pytest.raises(ValueError, match="structure"):
        feaf.adapt(setup, duration_s=0.1, structure="diagonal")
    with pytest.raises(ValueError, match="fs_hz"):
        feaf.build_setup(stage_rig, fs_hz=500.0)
    with pytest.raises(ValueError, match="weak_integrator_hz"):
        feaf.build_setup(stage_rig, weak_integrator_hz=0.0)


def test_noisy_psd_and_output_noise_limit(setup, nlms_run):
    spec = feaf.noisy_spectra(setup, nlms_run.W_converged, nlms_run.wa_converged, duration_s=5.0, seed=2)
    f = spec["f_hz"]
    k15 = np.argmin(np.abs(f - 15))
    act, pas, lim = spec["active"]["theta_ddot"], spec["passive"]["theta_ddot"], spec["noise_only"]["theta_ddot"]
    assert act[k15] < 1e-3 * pas[k15]  # the reference harmonic is gone from the PSD
    band = (f > 10) & (f < 100)
    assert np.median(act[band] / pas[band]) < 0.1  # floor feedforward + skyhook above the suspension mode
    assert np.all(lim[band] <= act[band] * 1.5)  # the output-noise limit is below what is measured
    h_act, h_floor = spec["active"]["harmonics"], spec["active"]["harmonic_floor"]
    assert np.all(spec["passive"]["harmonics"] > 50 * h_act) and np.all(h_floor > 0)
    assert spec["active"]["stage_error_rms_m"] < 1e-7


def test_table1_measure_is_the_psd_peak_height_ratio(setup, nlms_run):
    """Seed Table 1 ratios PSD peak heights (Fig. 8), i.e. powers.  Checked independently: a
    tone-dominated passive PSD peak equals A^2 / 2 / ENBW (Hann: 1.5 bins) for the exact
    steady-state amplitude A; and the converged FeAF beats every Table 1 entry on this model
    (the seed's measured values include the unmodelled dynamics of the real rig)."""
    W, wa = nlms_run.W_converged, nlms_run.wa_converged
    spec = feaf.noisy_spectra(setup, W, wa, duration_s=6.0, seed=2)
    ev = feaf.evaluate(setup, W, wa)
    f, res = spec["f_hz"], spec["resolution_hz"]
    assert res == 1.0
    for j, h in enumerate((5.0, 15.0)):  # 25/35 Hz: the floor-driven suspension resonance adds to the passive peak
        peak = spec["passive"]["theta_ddot"][np.argmin(np.abs(f - h))]
        assert peak == pytest.approx(ev.theta_passive[j] ** 2 / 2 / (1.5 * res), rel=0.1)  # floor content adds at random
    att = spec["psd_attenuation"]
    assert np.all(att > np.array([feaf.SEED_TABLE1[h] for h in ev.harmonics_hz]))
    text = feaf.table1(ev, spec)
    assert "PSD peak ratio (1 Hz bins)" in text and "2.4e+06" in text
    # the measure itself: a known pair of spectra, the peak searched +-1 bin around the harmonic
    fk = np.arange(0.0, 50.0)
    Sp, Sa = np.ones(50), np.ones(50)
    Sp[16], Sa[15] = 400.0, 2.0
    np.testing.assert_allclose(feaf.psd_peak_attenuation(fk, Sp, Sa, [15.0, 30.0]), [200.0, 1.0])
    with pytest.raises(ValueError, match="outside the PSD's frequency range"):
        feaf.psd_peak_attenuation(fk, Sp, Sa, [60.0])
    with pytest.raises(ValueError, match="one length"):
        feaf.psd_peak_attenuation(fk, Sp[:-1], Sa, [15.0])


def test_least_squares_reference_recovers_the_mismatch_and_bounds_the_adaptation(setup, nlms_run):
    """The output-optimal frozen weights (least squares on the true plant, by simulation of one
    response per weight) recover the true parameters independently of FeAF, and agree with the
    adapted weights where those are well determined.  On the broadband theta'' (10-100 Hz) the
    least-squares weights sit near the output-noise limit while FeAF, which minimises the
    force-level filtered error, leaves a larger floor residual (measured 1.9x vs 7.5x)."""
    W, wa = feaf.least_squares_weights(setup, duration_s=6.0, seed=3)
    m_a = setup.model.values["m_a"]
    assert wa[0] == pytest.approx(1.05 * m_a, rel=2e-3)
    assert W[0, 6] == pytest.approx(1.05 * m_a / 0.9, rel=2e-3)  # F_x: m_a r'' / k_act
    assert W[1, 4] == pytest.approx(setup.W0[1, 4] / 0.9, rel=2e-3)  # F_z: -k_z z0 / k_act
    assert W[0, 6] == pytest.approx(nlms_run.W_converged[0, 6], rel=0.03)
    assert W[1, 4] == pytest.approx(nlms_run.W_converged[1, 4], rel=0.03)
    ratio = {}
    for label, (Wx, wx) in (("ls", (W, wa)), ("feaf", (nlms_run.W_converged, nlms_run.wa_converged))):
        spec = feaf.noisy_spectra(setup, Wx, wx, duration_s=6.0, seed=2)
        band = (spec["f_hz"] > 10) & (spec["f_hz"] < 100)
        ratio[label] = np.median(spec["active"]["theta_ddot"][band] / spec["noise_only"]["theta_ddot"][band])
    assert 1.0 <= ratio["ls"] < 4 and ratio["ls"] < ratio["feaf"] < 30
    with pytest.raises(ValueError, match="skip_s"):
        feaf.least_squares_weights(setup, duration_s=2.0, skip_s=2.0)


def test_weak_integrator_drift_closed_form_matches_the_filtered_noise(stage_rig):
    """var(n / (s + w)) = N^2 / (4 w), var(n / (s + w)^2) = N^2 / (8 w^3), checked against the
    discrete basis filter run on 2000 s of white noise (a corner of 0.3 Hz keeps it short)."""
    setup = feaf.build_setup(stage_rig, fs_hz=1250.0, weak_integrator_hz=0.3)
    noise = feaf.Noise(floor_accel_density=(1e-6, 2e-6, 7e-6))
    drift = feaf.weak_integrator_drift(setup, noise)
    n = int(2000 * setup.fs_hz)
    a = np.random.default_rng(0).standard_normal((n, 3)) * np.array(noise.floor_accel_density) * np.sqrt(setup.fs_hz / 2)
    b_, a_ = setup.wi_filter
    v = scipy.signal.lfilter(b_, a_, a, axis=0)
    x = scipy.signal.lfilter(b_, a_, v, axis=0)
    skip = int(60 * setup.fs_hz)  # the corner's settling (1/w ~ 0.5 s, a margin for x)
    for j, f in enumerate(setup.model.floor_inputs):
        assert np.std(v[skip:, j]) == pytest.approx(drift[f]["velocity"], rel=0.05)
        assert np.std(x[skip:, j]) == pytest.approx(drift[f]["position"], rel=0.1)
    # the default corner: 4.3 um for 1e-6 m/s^2/sqrt(Hz) (module docstring)
    assert feaf.weak_integrator_drift(feaf.build_setup(stage_rig))["x0"]["position"] == pytest.approx(4.3e-6, rel=0.02)


def _basis_record(setup, n: int, *, seed: int, floor_scale: float):
    """A record of the feedforward inputs (random floor accelerations, the seed reference) and the
    basis signals the simulation computes from it: (U, Psi, Psi_a)."""
    ref = feaf.reference_samples(np.arange(n) * setup.T, setup.T)
    a0 = np.random.default_rng(seed).standard_normal((n, 3)) * floor_scale
    Psi, Psi_a = feaf.basis_signals(setup, ref, a0)
    return np.column_stack([a0, ref["r_avg"], ref["r_dot"], ref["r_ddot"]]), Psi, Psi_a


def test_converged_controller_reproduces_the_discrete_feedforward(setup, nlms_run):
    """The exported fixed filter set (Tustin at fs) computes exactly Psi(k) W during adaptation."""
    from avis_design.export import discretize

    ctrl = feaf.converged_controller(setup, nlms_run.W_converged, nlms_run.wa_converged)
    disc = discretize(ctrl, setup.fs_hz, method="tustin")
    U, Psi, Psi_a = _basis_record(setup, 2000, seed=0, floor_scale=1e-3)
    s = disc.sys
    _, Y, _ = scipy.signal.dlsim((s.A, s.B, s.C, s.D, setup.T), U)
    expected = np.column_stack([Psi @ nlms_run.W_converged.T, Psi_a @ nlms_run.wa_converged])
    np.testing.assert_allclose(Y, expected, rtol=1e-7, atol=1e-9 * np.abs(expected).max())


def test_feaf_design_exports_with_setup_and_adaptation_section(stage_rig, tmp_path):
    from avis_design import export
    from avis_design.designs import available, design

    assert "feaf" in available("stage-on-avis")
    res = design(stage_rig, "feaf", duration_s=2.0)
    panels = res.curves["design"]["panels"]  # the Fig. 8 style PSDs for the design figure
    assert [p["title"] for p in panels] == ["z1_ddot", "theta_ddot"]
    assert set(panels[1]["series"]) == {"floor", "passive", "active (FeAF converged)", "output noise"}
    assert res.closed_loop.stable
    assert res.controller.output_names == ["F_x", "F_z", "M", "F_a"]
    paths = export.write(res.controller, tmp_path, fs_hz=5000.0)
    doc = json.loads(Path(paths["json"]).read_text())
    fig = doc["metadata"]["figures"]
    assert fig["adaptation"]["law"] == "nlms" and fig["adaptation"]["mu"] == 0.02
    assert np.array(fig["setup"]["initial_weights"]).shape == (3, 9)
    assert np.array(fig["converged_weights"]).shape == (3, 9)
    assert fig["setup"]["S_inv_avis"]["spectral_radius"] < 1
    assert len(fig["theta_ddot_attenuation"]) == 4
    assert fig["psd_resolution_hz"] == 1.0 and fig["seed_table1_psd_attenuation"] == [45.0, 1.3e5, 2.4e6, 1.0e4]
    assert np.all(np.array(fig["theta_ddot_psd_attenuation"]) > 1e3)  # 2 s of adaptation: short of converged
    assert 1.0 < fig["theta_ddot_over_output_noise_10_100_hz"] < 100
    assert 0 < fig["stage_error_noisy_rms_m"] < fig["stage_error_noisy_peak_m"] < 180e-9  # seed Fig. 9 bound
    assert fig["floor_estimate_drift"]["theta0"]["position"] > fig["floor_estimate_drift"]["x0"]["position"] > 0
    assert doc["checks"]["passed"]
    # the on-line set-up is the file's validated adaptation section (format 2), started from
    # the converged weights; the adaptive runtime frozen reproduces the fixed filter
    from avis_design import runtime

    ad = doc["adaptation"]
    assert doc["format_version"] == 2 and ad["kind"] == "feaf" and ad["law"] == "nlms"
    assert ad["groups"][0]["mu"] == 0.02 and ad["warmup_samples"] == 2000
    np.testing.assert_array_equal(ad["groups"][0]["initial_weights"], res.controller.adaptation["groups"][0]["initial_weights"])
    np.testing.assert_allclose(np.array(ad["groups"][1]["initial_weights"])[0], fig["converged_stage_weights"], rtol=1e-15)
    rt, fixed = runtime.load(paths["json"]), runtime.load(paths["json"], adaptive=False)
    rng = np.random.default_rng(2)
    U = np.column_stack([rng.standard_normal((2000, 3)) * 1e-2, rng.standard_normal((2000, 3)) * 1e-3])
    Y = fixed.run(U)
    assert np.max(np.abs(rt.run(U) - Y)) <= 1e-10 * np.max(np.abs(Y))


def test_notebook_executes(run_notebook, monkeypatch):
    monkeypatch.setenv("AVIS_FEAF_DURATION_S", "3")
    out = run_notebook("feaf.py")
    for name in ("feaf_psd.png", "feaf_weights.png", "feaf_hold_ceiling.png", "feaf_floor_transmissibility.png"):
        assert (out / name).stat().st_size > 10_000
    table = (out / "feaf_attenuation.txt").read_text()
    assert "seed Table 1" in table and "2.4e+06" in table.replace("2400000.0", "2.4e+06")


def test_adaptation_filters_equal_the_simulation_signals(setup):
    """The file's basis filter (state space) reproduces basis_signals (lfilter), and the error
    filter reproduces the closed loop's filtered errors from the measured signals."""
    U, Psi, Psi_a = _basis_record(setup, 3000, seed=4, floor_scale=1e-2)
    A, B, C, D = feaf.basis_filter_ss(setup)
    _, Y, _ = scipy.signal.dlsim((A, B, C, D, setup.T), U)
    want = np.hstack([Psi, Psi_a])
    assert np.all(np.abs(Y - want).max(axis=0) <= 1e-12 * np.abs(want).max(axis=0))
    run = feaf.adapt(setup, duration_s=0.6, seed=2, record=True, save_every=1)
    A, B, C, D = feaf.error_filter_ss(setup)
    _, eps, _ = scipy.signal.dlsim((A, B, C, D, setup.T), run.recorded["errors"])
    sim = np.column_stack([run.outputs[f"eps_{c}"] for c in ("x", "z", "M", "a")])
    # (run.outputs holds the raw filtered errors, before the modified-error correction)
    assert np.all(np.abs(eps - sim).max(axis=0) <= 1e-9 * np.abs(sim).max(axis=0))


def test_noiseless_ceiling_at_the_higher_harmonics_is_the_zero_order_hold(stage_rig):
    """Without noise the adaptation converges to what the sampled feedforward can do: at 25 and
    35 Hz that is set by the zero-order hold (a residual of the order of (omega T)^2 / 24), so
    doubling the sample rate raises the attenuation there by more than 2x while 15 Hz stays
    far higher."""
    from avis_design.adaptive.feaf import Noise

    att = {}
    for fs in (2500.0, 5000.0):
        setup = feaf.build_setup(stage_rig, fs_hz=fs)
        run = feaf.adapt(setup, duration_s=6.0, mu=0.02, seed=0, noise=Noise().scaled(0.0, 0.0))
        att[fs] = feaf.evaluate(setup, run.W_converged, run.wa_converged).attenuation
    assert np.all(att[5000.0][2:] > 2.0 * att[2500.0][2:])
    assert att[5000.0][1] > 1e5 and att[5000.0][1] > 5 * att[5000.0][2]
    # the order of magnitude of the hold estimate at 25 Hz, 5 kHz: 24 / (omega T)^2, within 4x
    wT = 2 * np.pi * 25.0 / 5000.0
    assert 0.25 / (wT**2 / 24) < att[5000.0][2] < 4 / (wT**2 / 24)
