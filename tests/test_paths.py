"""derivations.two_path_paths (seed 003): L1/L2, control forces, transitional values of Sec. 6,
Table 3, the sign pattern of Fig. 5, and the viscous time-domain model of eq. (6)."""

import numpy as np
import pytest
from scipy.signal import find_peaks

from avis_design import rigs
from derivations import two_path_analysis as tp
from derivations import two_path_paths as paths
from derivations import two_path as d


@pytest.fixture(scope="module")
def rig():
    return rigs.load("two-path")


@pytest.fixture(scope="module")
def sym_rig():
    return rigs.load("two-path-symmetric")


@pytest.fixture(scope="module")
def fig5(sym_rig):
    return paths.insertion_loss(sym_rig, tp.frequency_grid())


# --- insertion losses and control forces ----------------------------------------------------------
def test_L2_delegates_to_two_path(sym_rig, fig5):
    f = fig5["f_hz"]
    np.testing.assert_array_equal(fig5["L2"], tp.insertion_loss_L2(sym_rig.derive("newton"), f))
    assert fig5["L2"].shape == f.shape == (9801,)


def test_L1_is_the_cancelled_xi1(rig):
    """The phase-matched forces cancel xi_1 (eq. 20): chi1 at rounding level, L1 = inf."""
    r = paths.insertion_loss(rig, [60.0, 150.0, 400.0, 900.0])
    assert np.all(r["chi1"] < 1e-12)
    assert np.all(np.isinf(r["L1"]) & (r["L1"] > 0))
    np.testing.assert_allclose(np.abs(r["xi1_before"]), np.abs(paths.frf(rig, r["f_hz"], "xi_m1_g1")), rtol=1e-12)


def test_L1_is_finite_when_not_cancelled(rig):
    """The rounding-level rule is not a blanket inf: halve F3 and L1 is finite and small."""
    f = [400.0]
    c = paths.control_forces(rig, f)
    r = paths.insertion_loss(rig, f)
    H = tp.mount_compliance(rig.derive("newton"), f)
    after = r["xi1_before"] + H[:, 0, 2] * c["f3"] / 2 + H[:, 0, 3] * c["f4"]
    L1_half = 20 * np.log10(np.abs(r["xi1_before"]) / np.abs(after))
    assert np.isfinite(L1_half[0]) and 0 < L1_half[0] < 40
    scale = np.abs(r["xi1_before"]) + np.abs(H[:, 0, 2] * c["f3"]) + np.abs(H[:, 0, 3] * c["f4"])
    assert np.isfinite(paths._loss(r["xi1_before"], after, scale, 0.0)[0])


def test_noise_floor_limits_L1(rig):
    """Sec. 7: with noise in the simulation L1 is finite; it falls as the noise rises."""
    f = [400.0]
    amp = abs(paths.insertion_loss(rig, f)["xi1_before"][0])
    L1 = [paths.insertion_loss(rig, f, noise_rms=amp * r)["L1"][0] for r in (1e-3, 1e-2)]
    assert L1[0] == pytest.approx(20 * np.log10(np.sqrt(0.5 + 1e-6) / 1e-3), rel=1e-9)
    assert L1[0] > L1[1] > 0
    with pytest.raises(ValueError, match="noise_rms"):
        paths.insertion_loss(rig, f, noise_rms=-1.0)


def test_table3_L2_at_400Hz(rig):
    """Table 3: predicted L2 = -6 dB at 400 Hz (the experiment rig, not the symmetric one)."""
    L2 = paths.insertion_loss(rig, [400.0])["L2"][0]
    assert L2 == pytest.approx(-6.0, abs=0.5)
    assert L2 == pytest.approx(-5.99, abs=0.01)  # measured value of this model (report)


def test_control_forces_solve_eq22(rig):
    f = np.array([150.0, 400.0])
    c = paths.control_forces(rig, f, W=27.1)
    H = tp.mount_compliance(rig.derive("newton"), f)
    dd = rig.values["d"]
    lhs1 = np.abs(H[:, 0, 2]) * c["F3"] + np.abs(H[:, 0, 3]) * c["F4"]
    lhs2 = np.abs(H[:, 1, 2]) * c["F3"] + np.abs(H[:, 1, 3]) * c["F4"]
    np.testing.assert_allclose(lhs1, -27.1 * np.abs(H[:, 0, 0] + dd * H[:, 0, 4]), rtol=1e-9)
    np.testing.assert_allclose(lhs2, -27.1 * np.abs(H[:, 1, 0] + dd * H[:, 1, 4]), rtol=1e-9)
    np.testing.assert_allclose(c["phi3"], np.angle(H[:, 0, 0] + dd * H[:, 0, 4]) - np.angle(H[:, 0, 2]))  # (18)
    np.testing.assert_allclose(c["f4"], c["F4"] * np.exp(1j * c["phi4"]))
    # linear in W
    np.testing.assert_allclose(paths.control_forces(rig, f, W=1.0)["F3"] * 27.1, c["F3"], rtol=1e-12)


def test_overrides_reach_the_model(sym_rig):
    base = paths.insertion_loss(sym_rig, [280.0])["L2"][0]
    damped = paths.insertion_loss(sym_rig, [280.0], eta_m3=0.7, eta_m4=0.7)["L2"][0]
    assert abs(base - damped) > 3
    with pytest.raises(ValueError, match="unknown parameters"):
        paths.insertion_loss(sym_rig, [280.0], eta_m9=0.7)
    with pytest.raises(ValueError, match="positive"):
        paths.insertion_loss(sym_rig, [0.0, 10.0])


def test_rig_arguments(rig):
    by_id = paths.insertion_loss("two-path", [400.0])["L2"]
    by_model = paths.insertion_loss(rig.derive("kane"), [400.0])["L2"]
    np.testing.assert_allclose(by_id, by_model, rtol=1e-10)
    with pytest.raises(ValueError, match="not a two-path rig"):
        paths.model("tcn25")


# --- Fig. 5 --------------------------------------------------------------------------------------
def test_fig5_sign_pattern(sym_rig, fig5):
    """L2 > 0 below the first mode, < 0 past the fourth (Sec. 5), flat from 500 Hz on."""
    f, L2 = fig5["f_hz"], fig5["L2"]
    modes = sym_rig.derive("newton").modes().frequencies_hz
    assert modes[0] == pytest.approx(86, abs=0.5) and modes[3] == pytest.approx(310, abs=0.5)
    assert np.all(L2[f < modes[0]] > 0)
    assert np.all(L2[f > modes[3]] < 0)
    assert np.ptp(L2[f >= 500]) < 0.5  # "no changes occur between 500 and 1000 Hz"


def test_fig5_two_peaks_and_two_valleys(fig5):
    f, L2 = fig5["f_hz"], fig5["L2"]
    band = (f > 130) & (f < 320)
    peaks, _ = find_peaks(L2[band], prominence=10)
    assert len(peaks) == 2
    assert f[band][peaks[1]] == pytest.approx(280, abs=5)  # "about 280 Hz"
    assert np.all(L2[band][peaks] > 0)
    low = (f > 86) & (f < 119)
    valleys, _ = find_peaks(-L2[low], prominence=5)
    assert len(valleys) == 2 and np.all(L2[low][valleys] < -5)


def test_fig5_valleys_are_the_eq23_denominator_zeros(sym_rig, fig5):
    """Sec. 6.3: the valleys sit where |H13||H24| - |H14||H23| crosses zero (F3, F4 -> inf)."""
    f, L2 = fig5["f_hz"], fig5["L2"]
    c = paths.control_forces(sym_rig, f)
    crossings = np.flatnonzero(np.diff(np.sign(c["denominator"])))
    assert len(crossings) == 2
    low = (f > 86) & (f < 119)
    valleys, _ = find_peaks(-L2[low], prominence=5)
    np.testing.assert_allclose(f[low][valleys], f[crossings], atol=0.3)
    assert np.all(np.abs(c["F3"][crossings]) > 10 * np.median(np.abs(c["F3"])))


# --- transitional values (Sec. 6) ---------------------------------------------------------------
@pytest.mark.parametrize("feature", sorted(paths.FEATURES))
def test_transitional_values_within_2_percent(sym_rig, feature):
    t = paths.transitional_value(sym_rig, feature)
    ref = paths.FEATURES[feature]
    assert t.value == pytest.approx(ref.seed_value, rel=0.02)
    assert t.f_hz == pytest.approx(ref.seed_f_hz, rel=0.02)


def test_the_seed_values_are_the_printed_ones():
    got = {k: (v.seed_value, v.seed_f_hz) for k, v in paths.FEATURES.items()}
    assert got == {"second_peak": (0.6803, 300.71), "first_peak": (1.468, 200.8),
                   "first_peak_moment_arm": (0.410, 173.9), "valleys": (0.434, 104.1)}


def test_second_peak_disappears_across_its_transition(sym_rig):
    t = paths.transitional_value(sym_rig, "second_peak")
    f = np.arange(250.0, 330.0, 0.1)
    below = paths.insertion_loss(sym_rig, f, eta_m3=t.value - 0.02, eta_m4=t.value - 0.02)["L2"]
    above = paths.insertion_loss(sym_rig, f, eta_m3=t.value + 0.02, eta_m4=t.value + 0.02)["L2"]
    assert below.max() > 5 and above.max() < below.max() - 5


def test_transitional_value_options(sym_rig):
    with pytest.raises(ValueError, match="unknown L2 feature"):
        paths.transitional_value(sym_rig, "third_peak")
    t = paths.transitional_value(sym_rig, "valleys", guess=(0.35, 0.55))
    assert t.value == pytest.approx(paths.transitional_value(sym_rig, "valleys").value, rel=1e-5)


# --- viscous equivalent, eq. (6) -----------------------------------------------------------------
def test_viscous_model_is_eq6(rig):
    vm = paths.viscous_model(rig, 400.0)
    D = vm.numeric().D
    np.testing.assert_allclose(D, d.viscous_damping(rig.derive("newton"), 400.0), rtol=1e-12)
    np.testing.assert_allclose(vm.numeric(eta_m3=0.5).D, d.viscous_damping(rig.derive("newton"), 400.0, eta_m3=0.5),
                               rtol=1e-12)
    with pytest.raises(ValueError, match="positive design frequency"):
        paths.viscous_model(rig, 0.0)


def test_viscous_frf_equals_complex_stiffness_frf_only_at_design_frequency(rig):
    vm = paths.viscous_model(rig, 400.0)
    sys_ = vm.to_statespace(outputs=["xi_m1_g1", "xi_m2_g1"], floor=None, inputs=["w_1"])
    f = np.array([100.0, 400.0])
    G = sys_(2j * np.pi * f)[:, 0, :]
    X = np.vstack([paths.frf(rig, f, "xi_m1_g1"), paths.frf(rig, f, "xi_m2_g1")])
    np.testing.assert_allclose(G[:, 1], X[:, 1], rtol=1e-7)  # identical at 400 Hz (to the conditioning of (sI - A)^-1)
    assert np.max(np.abs(G[:, 0] / X[:, 0] - 1)) > 0.05  # eq. (6) holds at one frequency only


STEADY_RTOL = 1e-3  # transient left after 0.5 s (slowest mode 85 Hz, zeta 0.03) + input interpolation
FD, W = 400.0, 27.1  # Sec. 7: w_1 ~ 27.1 sin(800 pi t) N


@pytest.fixture(scope="module")
def t400():
    return np.arange(0.0, 0.5, 1 / 60_000)


@pytest.fixture(scope="module")
def uncontrolled(rig, t400):
    return paths.simulate_viscous(rig, FD, t400, {"w_1": W * np.cos(2 * np.pi * FD * t400)})


def test_time_domain_steady_state_matches_complex_frf(rig, t400, uncontrolled):
    """From rest, w_1 = W cos(2 pi 400 t): the last 10 periods of the viscous model's
    response agree with the complex-stiffness FRF within STEADY_RTOL (amplitude and phase)."""
    for name in ("xi_m1_g1", "xi_m2_g1", "xi_m2_g2"):
        X = W * paths.frf(rig, [FD], name)[0]
        assert abs(uncontrolled.steady_amplitude(name, FD) / X - 1) < STEADY_RTOL, name
    # the same simulation with a viscous model designed for another frequency does not match
    off = paths.simulate_viscous(rig, 100.0, t400, {"w_1": W * np.cos(2 * np.pi * FD * t400)})
    X = W * paths.frf(rig, [FD], "xi_m2_g1")[0]
    assert abs(off.steady_amplitude("xi_m2_g1", FD) / X - 1) > 20 * STEADY_RTOL


def test_time_domain_control_reproduces_table3(rig, t400, uncontrolled):
    """Fig. 11 / Table 3 in the time domain: the phase-matched forces drive xi_1 to (near) zero,
    and L2 from RMS values (Sec. 7) equals the frequency-domain L2 (-6 dB)."""
    forces = paths.harmonic_forces(rig, FD, t400, W=W)
    np.testing.assert_array_equal(forces["w_1"], uncontrolled.inputs["w_1"])
    after = paths.simulate_viscous(rig, FD, t400, forces)
    L1 = 20 * np.log10(uncontrolled.rms("xi_m1_g1") / after.rms("xi_m1_g1"))
    L2 = 20 * np.log10(uncontrolled.rms("xi_m2_g1") / after.rms("xi_m2_g1"))
    assert L1 > 40  # the seed's 40 dB is its noise floor; here only the decaying transient is left
    assert L2 == pytest.approx(paths.insertion_loss(rig, [FD])["L2"][0], abs=0.05)


def test_simulate_input_checks(rig):
    t = np.linspace(0, 0.01, 11)
    with pytest.raises(ValueError, match="unknown inputs"):
        paths.simulate_viscous(rig, 400.0, t, {"f_5": np.zeros(11)})
    with pytest.raises(ValueError, match="shape"):
        paths.simulate_viscous(rig, 400.0, t, np.zeros((2, 11)))
    sim = paths.simulate_viscous(rig, 400.0, t, np.zeros((3, 11)))
    assert all(np.all(y == 0) for y in sim.y.values())
