"""Design ``fxlms`` for ``cubic-hexapod`` (seed 004 section V): converged W frozen into a discrete FIR."""

import json

import numpy as np
import pytest

from avis_design import designs, export, rigs
from avis_design.adaptive import fxlms
from derivations.designs import cubic_hexapod as hexd
from derivations.designs import cubic_hexapod_fxlms as fxd

TONE = hexd.TONE_HZ
FS = 2000.0


@pytest.fixture(scope="module")
def rig():
    return rigs.load("cubic-hexapod")


@pytest.fixture(scope="module")
def result(rig):
    return designs.design(rig, "fxlms", fs_hz=FS)


def _simulate_ss(sys, u):
    """x(k+1) = A x + B u, y = C x + D u, plain loop (independent of the FxLMS code)."""
    A, B, C, D = (np.atleast_2d(np.asarray(m, float)) for m in (sys.A, sys.B, sys.C, sys.D))
    x = np.zeros(sys.nstates)
    out = []
    for uk in u:
        out.append((C @ x if sys.nstates else 0.0) + D @ uk)
        x = A @ x + B @ uk if sys.nstates else x
    return np.array(out)


def test_two_channel_design_attenuates_like_the_seed(result):
    """Seed Fig. 7 (two channels, 62.4 Hz): ~30 dB; here > 30 dB before and after the +20 % mass step."""
    f = result.figures
    assert f["channels"] == [0, 1]
    assert f["attenuation_db"] > 30 and f["attenuation_after_step_db"] > 30
    assert min(f["attenuation_per_channel_db"]) > 25 and min(f["attenuation_after_step_per_channel_db"]) > 25
    assert f["attenuation_raw_db"] > 20  # with the probe noise's own response left in
    assert 0 < f["samples_to_converge"] < (7.0 - 1.5) * FS
    assert (f["n_w"], f["n_v"], f["n_h"], f["mu_w"], f["mu_v"]) == (8, 128, 2, 0.003, 0.1)


def test_frozen_fir_is_the_discrete_filter_bank(result):
    c = result.controller
    assert c.kind == "fxlms" and c.is_discrete and c.sys.dt == pytest.approx(1 / FS, rel=0, abs=0)
    assert c.input_names == ["u_ref"] and [s.unit for s in c.inputs] == ["1"]
    assert c.output_names == ["F_1", "F_2"] and {s.unit for s in c.outputs} == {"N"}
    assert c.sys.nstates == 7 and np.allclose(c.sys.poles(), 0)  # FIR: every pole at z = 0
    # feedforward: open- and closed-loop summaries are the plant's
    assert np.array_equal(result.open_loop.poles, result.closed_loop.poles) and result.closed_loop.stable


def test_fir_reproduces_fxlms_command_sample_by_sample(result):
    """The restored filter (aux noise off, no adaptation) and the state space give the same f(k)."""
    ad = dict(result.controller.adaptation)
    fx = fxlms.FxLMS.from_state_dict({**ad, "aux_std": 0.0, "adapting": False, "identifying": False})
    rng = np.random.default_rng(0)
    u = np.concatenate([np.sin(2 * np.pi * TONE / FS * np.arange(300)), rng.standard_normal(200)])[:, None]
    f_lms = np.array([fx.command(uk) for uk in u])
    f_ss = _simulate_ss(result.controller.sys, u)
    np.testing.assert_allclose(f_ss, f_lms, rtol=1e-12, atol=1e-15)
    assert np.abs(f_lms).max() > 1e-3  # the filter is not zero


def test_converged_fir_cancels_the_tone_on_the_model(rig, result):
    """Independent check: W(e^jw) at the tone equals the ideal force -P2^-1 P_d (after the mass step)."""
    sc = hexd.fxlms_scenario(rig, fs=FS, duration_s=1.0, channels=(0, 1), mass_step=0.2, step_s=0.5)
    plant = sc.plants[1][1]
    z = np.exp(2j * np.pi * TONE / FS)
    n = plant.A.shape[0]
    Pd = (plant.C @ np.linalg.solve(z * np.eye(n) - plant.A, plant.Bd) + plant.Dd)[:, 0] * 0.01  # tone 0.01 m/s^2
    f_ideal = -np.linalg.solve(plant.frequency_response(TONE), Pd)
    f_fir = np.asarray(result.controller.sys(z))[:, 0]  # python-control's evaluation of the exported FIR
    assert np.linalg.norm(f_fir - f_ideal) / np.linalg.norm(f_ideal) < 0.05


def test_adaptation_section(result):
    ad = result.controller.adaptation
    json.dumps(ad)  # JSON-able
    assert ad["kind"] == "fxlms" and ad["fs_hz"] == FS
    assert ad["reference_names"] == ["u_ref"] and ad["actuator_names"] == ["F_1", "F_2"]
    assert ad["error_names"] == ["a_top_1", "a_top_2"] and ad["error_units"] == ["m/s^2", "m/s^2"]
    assert np.array(ad["W"]).shape == (2, 1, 8) and np.array(ad["V"]).shape == (2, 2, 128)
    # V is the identified secondary path: at the tone it matches the post-step plant's P2
    fx = fxlms.FxLMS.from_state_dict(ad)
    sc = hexd.fxlms_scenario(rig=rigs.load("cubic-hexapod"), fs=FS, duration_s=1.0, channels=(0, 1), step_s=0.5)
    P = sc.plants[1][1].frequency_response(TONE)
    assert np.linalg.norm(fx.model_response(TONE, FS) - P) / np.linalg.norm(P) < 0.5


def test_export_writes_the_discrete_controller(result, tmp_path):
    paths = export.write(result.controller, tmp_path, fs_hz=FS, formats=("json", "h"))
    doc = export.read_json(paths["json"])
    raw = json.loads(paths["json"].read_text())
    assert raw["metadata"]["discretization"]["method"] == "given-discrete"
    assert raw["metadata"]["sample_rate_hz"] == FS
    fx = fxlms.FxLMS.from_state_dict(raw["adaptation"])
    assert np.array_equal(fx.W, np.array(result.controller.adaptation["W"]))
    assert doc is not None
    with pytest.raises(ValueError, match="(?i)discrete|resampl"):
        export.write(result.controller, tmp_path / "other", fs_hz=10_000.0)


def test_fir_statespace_several_references_and_one_tap():
    rng = np.random.default_rng(1)
    W = rng.standard_normal((3, 2, 5))
    sys = fxd.fir_statespace(W, 1e-3, ["u1", "u2"], ["a", "b", "c"])
    u = rng.standard_normal((40, 2))
    direct = np.array([[sum(W[m, r, j] * u[k - j, r] for r in range(2) for j in range(5) if k - j >= 0)
                        for m in range(3)] for k in range(40)])
    np.testing.assert_allclose(_simulate_ss(sys, u), direct, rtol=1e-12, atol=1e-12)
    static = fxd.fir_statespace(W[:, :, :1], 1e-3, ["u1", "u2"], ["a", "b", "c"])
    assert static.nstates == 0 and np.allclose(static.D, W[:, :, 0])


@pytest.mark.parametrize("options, match", [
    (dict(channels=7), "channels must be 1..6"),
    (dict(channels=(0, 0)), "repeated legs"),
    (dict(channels=(6,)), "leg indices 0..5"),
    (dict(channels="ab"), "leg indices 0..5"),
    (dict(channels=True), "channels must be an int"),
    (dict(fs_hz=100.0), "fs_hz must be in"),
    (dict(fs_hz="fast"), "fs_hz must be a number"),
    (dict(duration_s=-1.0), "duration_s must be in"),
    (dict(duration_s=4.0), "duration_s = 4 s too short"),
    (dict(mass_step=None, duration_s=2.0), "must exceed control_on_s"),
    (dict(mass_step=-2.0), "mass_step must be in"),
    (dict(mu_ww=0.1), r"unknown option\(s\) \['mu_ww'\]"),
    (dict(seed=1.5), "seed must be an int"),
])
def test_bad_options(rig, options, match):
    with pytest.raises(ValueError, match=match):
        designs.design(rig, "fxlms", **options)


def test_six_channel_short_record_reaches_30_db_on_every_channel(rig):
    """6x6, no mass step, 16 s (control on at 6 s): >= 30 dB at the tone on all six errors in the last second
    (measured 35.4 dB worst channel; noise seeds 2, 3: 29.5, 25.4)."""
    run = fxd.adapt(rig, channels=6, duration_s=16.0, mass_step=None)
    f = run.figures
    assert f["channels"] == [0, 1, 2, 3, 4, 5] and f["n_h"] == 2
    assert min(f["attenuation_per_channel_db"]) > 30, f["attenuation_per_channel_db"]
    # cross-check of the figure by an independent lock-in (plain numpy, on e - e_injection)
    res = run.result
    k0, k1 = int(15 * FS), int(16 * FS)
    ph = np.exp(-2j * np.pi * TONE / FS * np.arange(k0, k1))
    quiet = res.e - res.e_injection
    amp = np.abs(2 * ph @ quiet[k0:k1] / (k1 - k0))
    amp0 = np.abs(2 * np.exp(-2j * np.pi * TONE / FS * np.arange(int(6 * FS))) @ quiet[: int(6 * FS)] / int(6 * FS))
    np.testing.assert_allclose(20 * np.log10(amp0 / amp), f["attenuation_per_channel_db"], rtol=1e-9)
    assert not res.diverged


@pytest.mark.slow
def test_six_channel_design_recovers_after_the_mass_step(rig, tmp_path):
    """Full 6x6 design (30 s, +20 % mass at 15 s): >= 25 dB on every channel before and after the step."""
    r = designs.design(rig, "fxlms", channels=6, fs_hz=FS)
    f = r.figures
    assert min(f["attenuation_per_channel_db"]) > 25, f["attenuation_per_channel_db"]
    assert min(f["attenuation_after_step_per_channel_db"]) > 25, f["attenuation_after_step_per_channel_db"]
    c = r.controller
    assert c.output_names == [f"F_{i}" for i in range(1, 7)] and c.sys.nstates == 7
    assert c.adaptation["error_names"] == [f"a_top_{i}" for i in range(1, 7)]
    assert np.array(c.adaptation["V"]).shape == (6, 6, 128) and np.array(c.adaptation["H"]).shape == (6, 1, 2)
    paths = export.write(c, tmp_path, fs_hz=FS, formats=("json",))
    fx = fxlms.FxLMS.from_state_dict(json.loads(paths["json"].read_text())["adaptation"])
    assert np.array_equal(fx.V, np.array(c.adaptation["V"]))


def test_notebook_writes_its_figures(run_notebook, monkeypatch):
    monkeypatch.setenv("AVIS_FXLMS_DURATION_S", "8")
    monkeypatch.setenv("AVIS_FXLMS_DURATION_6X6_S", "16")
    import matplotlib.image

    out = run_notebook("fxlms.py")
    for name in ("fxlms_error.png", "fxlms_error_history.png", "fxlms_convergence.png", "fxlms_attenuation.png"):
        path = out / name
        assert path.exists() and path.stat().st_size > 10_000, name
        img = matplotlib.image.imread(path)
        assert img.shape[0] > 200 and float(img[..., :3].std()) > 0.02, name  # not a blank canvas


def test_command_without_probe_is_the_frozen_fir(result):
    """command(u, probe=False) equals the exported FIR although aux_std > 0 (for a runtime that is not identifying)."""
    fx = fxlms.FxLMS.from_state_dict(result.controller.adaptation)
    assert fx.aux_std > 0
    u = np.random.default_rng(3).standard_normal((100, 1))
    f = np.array([fx.command(uk, probe=False) for uk in u])
    np.testing.assert_allclose(f, _simulate_ss(result.controller.sys, u), rtol=1e-12, atol=1e-15)
    assert np.all(fx.xi_hist == 0)
    with_probe = fxlms.FxLMS.from_state_dict(result.controller.adaptation)
    assert not np.allclose([with_probe.command(uk) for uk in u[:10]], f[:10])


@pytest.mark.slow
def test_two_channel_tuning_is_robust_over_noise_seeds(rig):
    """With H (n_h = 2) every channel is >= 30 dB down for noise seeds where the old tuning
    without H amplifies the tone (seeds 6, 7, 9 with the SplitMix64 probe)."""
    for seed in (6, 7, 9):
        f = fxd.adapt(rig, channels=(0, 1), seed=seed).figures
        assert min(f["attenuation_per_channel_db"]) > 30, (seed, f["attenuation_per_channel_db"])
        assert min(f["attenuation_after_step_per_channel_db"]) > 35, (seed, f["attenuation_after_step_per_channel_db"])
    old = fxd.adapt(rig, channels=(0, 1), seed=7, mu_w=0.001, mu_v=0.03, n_h=0).figures  # run_fxlms's tuning
    assert old["attenuation_db"] < 0


def test_design_figure_shows_the_tone_going_away(result):
    """The design panel (error PSD with control off / converged / after the step) puts the tone
    peak of the uncontrolled window >= 30 dB above the converged one at 62.4 Hz."""
    panel = result.curves["design"]["panels"][0]
    f = panel["f_hz"]
    k = int(np.argmin(np.abs(f - TONE)))
    off, on = panel["series"]["control off"], panel["series"]["converged (before the step)"]
    assert set(panel["series"]) == {"control off", "converged (before the step)", "after the mass step"}
    assert 10 * np.log10(off[k - 1:k + 2].max() / on[k - 1:k + 2].max()) > 30
    assert np.all(np.isfinite(panel["series"]["after the mass step"]))
