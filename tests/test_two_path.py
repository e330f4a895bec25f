"""two-path (seed 003): derivations, the print, rig files, Table 1, and the L2 results of Sec. 5-6."""

import dataclasses
import random

import numpy as np
import pytest
import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.signal import find_peaks

from avis_design import rigs
from derivations import two_path_analysis as tp
from avis_design.mechanics.model import assert_symbolically_equal
from derivations import two_path as d


RIG = "two-path"  # conftest gives the rig, kane and newton fixtures


@pytest.fixture(scope="module")
def sym_rig():
    return rigs.load("two-path-symmetric")


@pytest.fixture(scope="module")
def sym_model(sym_rig):
    return sym_rig.derive("newton")


@pytest.fixture(scope="module")
def control(sym_model):
    return tp.phase_matched_control(sym_model)


def _zero(m: sp.Matrix) -> bool:
    return m.applyfunc(sp.simplify) == sp.zeros(*m.shape)


def _ctilde() -> dict:
    return {k: k * (1 + sp.I * eta) for k, eta in d.ELEMENTS}


# --- derivations ------------------------------------------------------------------------
def test_kane_equals_newton_symbolically(kane, newton):
    assert_symbolically_equal(kane, newton)
    assert kane.D == sp.zeros(6, 6)  # structural damping lives in H, not in D
    assert kane.K0.shape == (6, 0) and kane.D0.shape == (6, 0)  # fixed frame
    assert kane.inputs == ("w_1", "f_3", "f_4")


def test_equality_check_detects_a_sign_error(kane):
    tampered = dataclasses.replace(kane, K=kane.K.subs(d.l_s2, -d.l_s2), method="tampered")
    with pytest.raises(AssertionError, match=r"K\[0,4\]"):
        assert_symbolically_equal(kane, tampered)


def test_loss_matrix_by_two_routes(kane):
    K_n, H_n = d.newton_complex_stiffness_symbolic()
    assert _zero(K_n - kane.K)
    assert _zero(d.loss_matrix(kane) - H_n)


def test_print_eqs_1_to_3_entry_by_entry(kane):
    """Eq. (3) with k~ = k (1 + i eta), as read, equals K + i H entry by entry; (2) and (1) too."""
    printed = d.printed_stiffness(_ctilde())
    derived = kane.K + sp.I * d.loss_matrix(kane)
    for i in range(6):
        for j in range(6):
            assert sp.simplify(printed[i, j] - derived[i, j]) == 0, f"K~({i + 1},{j + 1})"
    assert kane.M == d.PRINTED_M
    assert kane.B == d.PRINTED_B


def test_symmetry_and_definiteness(kane):
    H = d.loss_matrix(kane)
    assert _zero(kane.K - kane.K.T) and _zero(H - H.T)
    num = kane.numeric()
    assert np.all(np.linalg.eigvalsh(num.M) > 0)
    assert np.all(np.linalg.eigvalsh(num.K) > 0)  # receiver on base mounts: no rigid-body mode
    assert np.all(np.linalg.eigvalsh(d.loss_matrix_numeric(kane)) > -1e-9)
    undamped = {f"eta_{n}": 0.0 for n in ("m1", "m2", "m3", "m4", "b1", "b2")}
    assert np.all(d.loss_matrix_numeric(kane, **undamped) == 0)


def test_complex_stiffness_values(rig, kane):
    Kc = d.complex_stiffness(kane)
    assert Kc.dtype == complex
    np.testing.assert_allclose(Kc, d.complex_stiffness(rig.values), rtol=1e-14)
    v = rig.values
    # stack-3 diagonal: k_m1 (1 + i eta_m1) + k_m3 (1 + i eta_m3)
    assert Kc[2, 2] == pytest.approx(v["k_m1"] * (1 + 0.034j) + v["k_m3"] * (1 + 0.3j), rel=1e-12)
    assert d.complex_stiffness(kane, eta_m3=0.5)[2, 2].imag == pytest.approx(v["k_m1"] * 0.034 + v["k_m3"] * 0.5)
    with pytest.raises(ValueError, match="unknown parameters"):
        d.complex_stiffness(kane, eta_m5=0.1)


def test_viscous_equivalent_eq6(kane):
    f = 400.0
    D = d.viscous_damping(kane, f)
    K = kane.numeric().K
    np.testing.assert_allclose(K + 1j * 2 * np.pi * f * D, d.complex_stiffness(kane), rtol=1e-13)
    assert D[2, 2] == pytest.approx((5.64e6 * 0.034 + 0.61e6 * 0.3) / (2 * np.pi * f))  # c = eta k / omega
    with pytest.raises(ValueError, match="positive frequency"):
        d.viscous_damping(kane, 0.0)


def test_mount_transformation_eq4(kane):
    Pi = d.mount_transformation(kane)
    np.testing.assert_allclose(Pi, np.asarray(d.PI.subs({d.l_s1: 0.1, d.l_s2: 0.1}), dtype=float))
    rng = np.random.default_rng(0)
    q = rng.normal(size=6)
    qp = np.linalg.solve(Pi, q)
    sensors = dict(zip([s.name for s in kane.sensors], kane.numeric().sensors_q @ q))
    for name, value in zip(d.MOUNT_COORDINATES, qp):
        expected = sensors[name] if name in sensors else q[d.COORDINATES.index(name)]
        assert value == pytest.approx(expected)
    # asymmetric lever arms: Pi is the inverse of the attachment map
    Pi2 = d.mount_transformation(kane, l_s1=0.07, l_s2=0.13)
    e1, t1 = 1e-3, 2e-3
    np.testing.assert_allclose(Pi2 @ [e1 - 0.07 * t1, e1 + 0.13 * t1, 0, 0, 0, 0], [e1, 0, 0, 0, t1, 0], atol=1e-15)


def test_print_A1_kappa_prime_symmetric(kane):
    """kappa' = (-omega^2 M + K~) Pi (eq. 27) under the Sec. 5 symmetry equals (A.1) as read."""
    sym = d.symmetric_substitution()
    mf = d.mount_form(kane)  # eq. (5): M' = M Pi, K' = K Pi, H' = H Pi
    assert _zero(mf["K"] + sp.I * mf["H"] - (kane.K + sp.I * d.loss_matrix(kane)) * d.PI)
    derived = (-d.omega ** 2 * mf["M"] + mf["K"] + sp.I * mf["H"]).subs(sym)
    printed = d.printed_kappa_prime_symmetric().xreplace(_ctilde())
    assert _zero(derived - printed)


def test_print_A3_minor_is_numerator(sym_model):
    f = np.array([150.0, 280.0])
    kp = tp.mount_dynamic_stiffness(sym_model, f)
    for i in range(len(f)):
        minor = np.linalg.det(np.delete(np.delete(kp[i], 2, axis=0), 1, axis=1))
        assert -minor == pytest.approx(tp.numerator_H23(sym_model, f[i : i + 1])[0], rel=1e-8)


def test_print_appendix_A6_to_A10():
    """Im{A}..Im{E} of Lambda (A.4)-(A.10), our reading (and A.9 corrected), equal the model's, exactly."""
    poly = d.appendix_lambda()
    assert poly.degree() == 4
    coeffs = {"A": poly.coeff_monomial(d.lam ** 4), "B": -poly.coeff_monomial(d.lam ** 3),
              "C": poly.coeff_monomial(d.lam ** 2), "D": -poly.coeff_monomial(d.lam),
              "E": poly.coeff_monomial(1)}
    printed = d.printed_appendix_imaginary_parts()
    rnd = random.Random(3)
    free = [d.l_s1, d.l_r1, d.m_1, d.m_3, d.I_y1, d.k_m1, d.k_m3, d.k_b1, d.eta_m1, d.eta_m3, d.eta_b1]
    for _ in range(2):
        point = {s: sp.Rational(rnd.randint(2, 40), rnd.randint(2, 9)) for s in free}
        for key, c in coeffs.items():
            im = sp.im(sp.expand(c.xreplace(_ctilde()).xreplace(point)))
            assert sp.nsimplify(im - printed[key].xreplace(point)) == 0, key
            if key == "D":  # (A.9) as printed misses l_s^2 / l_r^2 in one term
                as_printed = d.printed_appendix_imaginary_parts(corrected=False)["D"]
                assert sp.nsimplify(im - as_printed.xreplace(point)) != 0
    # and the reading matters: alpha_B2 without the parenthesis does not fit
    ls, lr, m1, I1 = d.l_s1, d.l_r1, d.m_1, d.I_y1
    wrong = 2 * I1 / (ls ** 2 * m1) + lr ** 2 / ls ** 2 * (1 - lr ** 2 * m1 / I1)
    right = 2 * (I1 / (ls ** 2 * m1) + lr ** 2 / ls ** 2 - 1 - lr ** 2 * m1 / I1)
    assert sp.simplify(wrong - right) != 0


def test_print_appendix_A23_to_A25():
    """Re{Lambda} = A_eta eta_m3^2 + B_eta eta_m3 + C_eta (eq. 31) with (A.23)-(A.25) corrected."""
    re_lambda = sp.expand(sp.re(sp.expand(d.appendix_lambda().as_expr().xreplace(_ctilde()))))
    rnd = random.Random(7)
    free = [d.l_s1, d.l_r1, d.m_1, d.m_3, d.I_y1, d.k_m1, d.k_m3, d.k_b1, d.eta_m1, d.eta_b1, d.lam]
    for corrected in (True, False):
        parts = d.printed_appendix_real_parts(corrected)
        quadratic = parts["A_eta"] * d.eta_m3 ** 2 + parts["B_eta"] * d.eta_m3 + parts["C_eta"]
        point = {s: sp.Rational(rnd.randint(2, 40), rnd.randint(2, 9)) for s in free}
        point[d.eta_m3] = sp.Rational(3, 7)
        residual = sp.nsimplify((re_lambda - quadratic).xreplace(point))
        assert (residual == 0) == corrected


# --- rig files ----------------------------------------------------------------------------
TABLE2 = {  # seed 003 Table 2 as printed, SI
    "m_1": 1.081, "m_2": 1.081, "m_3": 0.075, "m_4": 0.067, "I_y1": 8.347e-3, "I_y2": 8.347e-3,
    "k_m1": 5.46e6, "eta_m1": 0.034, "k_m2": 2.48e6, "eta_m2": 0.036, "k_m3": 0.61e6, "eta_m3": 0.300,
    "k_m4": 0.53e6, "eta_m4": 0.256, "k_b1": 0.42e6, "eta_b1": 0.300, "k_b2": 0.42e6, "eta_b2": 0.300,
    "l_s1": 0.1, "l_s2": 0.1, "l_r1": 0.136, "l_r2": 0.136, "d": 0.05,
}


def test_rig_is_table2_except_documented_correction(rig):
    corrected = {c.parameter for c in d.TABLE2_CORRECTIONS}
    assert corrected == {"k_m1"}
    for name, printed in TABLE2.items():
        p = rig.parameters[name]
        assert p.source.startswith("seed 003: Table 2"), name
        if name in corrected:
            assert p.value == pytest.approx(5.64e6) and "5.46" in p.source
        else:
            assert p.value == pytest.approx(printed, rel=1e-12), name
    assert set(rig.parameters) == set(TABLE2)


def test_symmetric_rig_is_the_symmetric_variant(rig, sym_rig):
    v = sym_rig.values
    assert d.symmetric_values(v) == v
    for name in ("m_1", "m_3", "I_y1", "k_m1", "eta_m1", "k_m3", "eta_m3", "k_b1", "eta_b1", "l_s1", "l_r1", "d"):
        assert v[name] == rig.values[name], name
    assert all(p.source.startswith("seed 003") for p in sym_rig.parameters.values())


# --- Table 1 ------------------------------------------------------------------------------
def test_table1_model_natural_frequencies(kane):
    """Undamped (real K) modes vs Table 1: 84.85 117.02 237.52 302.32 1119.76 1546.31 Hz."""
    f = kane.modes().frequencies_hz
    np.testing.assert_allclose(f, d.TABLE1_MODEL_HZ, rtol=2.5e-3, atol=0)  # worst: 237.52 vs 237
    assert np.max(np.abs(f - d.TABLE1_MODEL_HZ)) < 0.53
    assert sum(np.round(f) == d.TABLE1_MODEL_HZ) == 5


def test_symmetric_natural_frequencies(sym_model):
    """Sec. 5: 86 119 249 310 1534 1558 Hz; every one within rounding (0.5 Hz)."""
    f = sym_model.modes().frequencies_hz
    assert np.max(np.abs(f - d.SYMMETRIC_MODEL_HZ)) < 0.5
    np.testing.assert_array_equal(np.round(f), d.SYMMETRIC_MODEL_HZ)


def test_printed_k_m1_misses_the_stack_modes(kane, sym_model):
    """With Table 2's 5.46 kN/mm the path-1 stack modes are 1.5 % low; the others hardly move."""
    f = kane.modes(k_m1=5.46e6).frequencies_hz
    rel = np.abs(f / d.TABLE1_MODEL_HZ - 1)
    assert np.all(rel[:5] < 3e-3) and rel[5] > 0.01
    fs = sym_model.modes(k_m1=5.46e6, k_m2=5.46e6).frequencies_hz
    rel_s = np.abs(fs / d.SYMMETRIC_MODEL_HZ - 1)
    assert np.all(rel_s[4:] > 0.01)
    assert np.round(fs[2]) == 248  # Sec. 5 prints 249


# --- Sec. 5: control forces and L2 --------------------------------------------------------
def test_frequency_grid():
    f = tp.frequency_grid()
    assert len(f) == 9801 and f[0] == 20.0 and f[-1] == pytest.approx(1000.0, abs=1e-12)
    np.testing.assert_allclose(np.diff(f), 0.1, atol=1e-12)


def _L2_scalar(model, f):
    """Eqs. (12)-(25) at one frequency, written out in magnitudes and phases (independent check)."""
    num = model.numeric()
    kappa_p = (d.complex_stiffness(model) - (2 * np.pi * f) ** 2 * num.M) @ d.mount_transformation(model)
    H = np.linalg.inv(kappa_p)
    dd = model.values["d"]
    W = 2.0
    Q1 = H @ np.array([W, 0, 0, 0, W * dd, 0])  # eq. (12)
    b11 = np.angle(Q1[0])
    b13, b14 = np.angle(H[0, 2]), np.angle(H[0, 3])
    A = np.array([[abs(H[0, 2]), abs(H[0, 3])], [abs(H[1, 2]), abs(H[1, 3])]])
    F3, F4 = np.linalg.solve(A, -np.array([abs(Q1[0]), abs(Q1[1])]))  # eq. (22)
    phi3, phi4 = b11 - b13, b11 - b14  # eqs. (18)-(19)
    Qa = Q1 + H @ np.array([0, 0, F3 * np.exp(1j * phi3), F4 * np.exp(1j * phi4), 0, 0])
    return 20 * np.log10(abs(Q1[1]) / abs(Qa[1])), abs(Qa[0]) / abs(Q1[0])


def test_batched_solution_equals_one_frequency_at_a_time(sym_model, control):
    idx = [0, 1234, 4000, 9800]
    for i in idx:
        L2, xi1 = _L2_scalar(sym_model, control.f_hz[i])
        assert control.L2[i] == pytest.approx(L2, abs=1e-8)
        assert xi1 < 1e-10
    H = tp.mount_compliance(sym_model, control.f_hz[idx])
    for k, i in enumerate(idx):
        kp = tp.mount_dynamic_stiffness(sym_model, [control.f_hz[i]])[0]
        np.testing.assert_allclose(H[k] @ kp, np.eye(6), atol=1e-10)


def test_xi1_is_cancelled_and_eq22_holds(control):
    assert np.max(np.abs(control.xi1_after) / np.abs(control.Xi11)) < 1e-9
    r1 = np.abs(control.H13) * control.F3 + np.abs(control.H14) * control.F4 + np.abs(control.Xi11)
    r2 = np.abs(control.H23) * control.F3 + np.abs(control.H24) * control.F4 + np.abs(control.Xi21)
    assert np.max(np.abs(r1) / np.abs(control.Xi11)) < 1e-8
    assert np.max(np.abs(r2) / np.abs(control.Xi21)) < 1e-8


def test_fig5_sign_below_first_and_past_fourth_mode(sym_model, control):
    modes = sym_model.modes().frequencies_hz
    f, L2 = control.f_hz, control.L2
    assert np.all(L2[f < modes[0]] > 10)  # positive below the first mode (86 Hz)
    assert np.all(L2[f > modes[3]] < 0)  # negative beyond the fourth (310 Hz), up to 1000 Hz
    flat = L2[f >= 500]
    assert np.ptp(flat) < 0.1  # "no changes occur between 500 and 1000 Hz"


def test_fig5_two_peaks_second_near_280Hz(control):
    f, L2 = control.f_hz, control.L2
    peaks, _ = find_peaks(L2, prominence=20, height=20)
    assert len(peaks) == 2
    assert 160 < f[peaks[0]] < 185  # peak 1 (172.8 Hz)
    assert abs(f[peaks[1]] - 280) < 2  # peak 2, Sec. 6.1: "about 280 Hz" (279.6 Hz)
    assert np.all(L2[peaks] > 40)


def test_fig5_two_valleys_where_eq23_denominator_vanishes(control):
    f, L2, den = control.f_hz, control.L2, control.denominator
    crossings = np.flatnonzero(np.diff(np.sign(den)))
    assert len(crossings) == 2  # valleys 1 and 2 (96.1 and 111.0 Hz)
    assert np.all((f[crossings] > 90) & (f[crossings] < 115))
    median = np.median(np.abs(control.F3))
    for i in crossings:
        assert min(L2[i], L2[i + 1]) < -5
        assert max(abs(control.F3[i]), abs(control.F3[i + 1])) > 10 * median  # F -> +-inf (Fig. 9)


def test_fig6_second_peak_is_a_zero_of_H23_numerator(sym_model, control):
    f_peak = control.f_hz[np.argmax(np.where(control.f_hz > 250, control.L2, -np.inf))]
    f = np.arange(250.0, 320.0, 0.1)
    n = np.abs(tp.numerator_H23(sym_model, f))
    assert abs(f[np.argmin(n)] - f_peak) < 2


def test_table3_predicted_L2_at_400Hz(rig):
    model = rig.derive("newton")  # the experiment's (asymmetric) parameters
    assert tp.insertion_loss_L2(model, [400.0])[0] == pytest.approx(-6.0, abs=0.5)  # -5.99 dB


def test_fig7_more_rubber_damping_moves_peak2_up_and_narrows_it(sym_model):
    f = np.arange(240.0, 340.0, 0.1)
    peak_f, width = [], []
    for eta in (0.3, 0.5):
        L2 = tp.insertion_loss_L2(sym_model, f, eta_m3=eta, eta_m4=eta)
        peak_f.append(f[np.argmax(L2)])
        width.append(np.sum(L2 > 6))
    assert peak_f[1] > peak_f[0] + 5
    assert width[1] < width[0]
    L2 = tp.insertion_loss_L2(sym_model, f, eta_m3=0.7, eta_m4=0.7)
    assert L2.max() < 0  # past (eta_m3)_t: the second peak is gone


# --- Sec. 6: transitional values ------------------------------------------------------------
def test_transitional_values(sym_model):
    t = tp.second_peak_transition(sym_model)
    assert t.value == pytest.approx(0.6803, abs=1e-3) and t.f_hz == pytest.approx(300.71, abs=0.05)
    t = tp.first_peak_transition(sym_model)
    assert t.value == pytest.approx(1.468, abs=1e-3) and t.f_hz == pytest.approx(200.8, abs=0.05)
    t = tp.moment_arm_transition(sym_model)
    assert t.value == pytest.approx(0.410, abs=1.5e-3) and t.f_hz == pytest.approx(173.9, abs=0.1)
    t = tp.valley_transition(sym_model)
    assert t.value == pytest.approx(0.434, abs=2e-3) and t.f_hz == pytest.approx(104.1, abs=0.15)


def test_features_switch_at_the_transitions(sym_model):
    """Fig. 8 and 10: just before a transition the feature is there, just after it is gone."""
    def fine_max(f0, f1, **ov):
        return tp.insertion_loss_L2(sym_model, np.arange(f0, f1, 0.001), **ov).max()

    assert fine_max(299, 302, eta_m3=0.679, eta_m4=0.679) > 5
    assert fine_max(299, 302, eta_m3=0.681, eta_m4=0.681) < 0
    assert fine_max(200, 201.5, eta_m3=1.467, eta_m4=1.467) > 20
    assert fine_max(200, 201.5, eta_m3=1.469, eta_m4=1.469) < 1
    assert fine_max(173, 175, d=0.0411) > 20
    assert fine_max(173, 175, d=0.0409) < 1
    f = np.arange(90.0, 120.0, 0.01)
    for eta, n in ((0.430, 2), (0.440, 0)):
        den = tp.phase_matched_control(sym_model, f, eta_m3=eta, eta_m4=eta).denominator
        assert np.count_nonzero(np.diff(np.sign(den))) == n


def test_printed_k_m1_misses_the_transitional_values(sym_model):
    t = tp.second_peak_transition(sym_model, k_m1=5.46e6, k_m2=5.46e6)
    assert abs(t.value - 0.6803) > 5e-3  # 0.674 at 300.0 Hz
    t = tp.first_peak_transition(sym_model, k_m1=5.46e6, k_m2=5.46e6)
    assert abs(t.value - 1.468) > 1e-2  # 1.492


def test_unknown_override_refused(sym_model):
    with pytest.raises(ValueError, match="unknown parameters"):
        tp.phase_matched_control(sym_model, [100.0], eta_m9=0.1)


def test_every_print_reading_is_in_the_docstring():
    for r in d.PRINT_READINGS:
        assert f"* {r.where} --" in d.__doc__, r.where
        assert r.reading
    for c in d.TABLE2_CORRECTIONS:
        assert f"* Table 2, {c.parameter} --" in d.__doc__
        assert c.printed and c.used and c.reason


@settings(max_examples=25, deadline=None, derandomize=True)
@given(scale=st.lists(st.floats(0.5, 2.0), min_size=len(TABLE2), max_size=len(TABLE2)),
       f=st.floats(20.0, 1000.0))
def test_property_routes_agree_and_xi1_cancels(kane, newton, scale, f):
    """Random physical parameters: Kane == Newton numerically, xi_1 cancelled, (22) solved."""
    values = {name: v * s for (name, v), s in zip(TABLE2.items(), scale)}
    a, b = kane.numeric(**values), newton.numeric(**values)
    np.testing.assert_allclose(a.K, b.K, rtol=1e-12)
    np.testing.assert_allclose(a.B, b.B, rtol=1e-12)
    c = tp.phase_matched_control(kane, [f], **values)
    assert abs(c.xi1_after[0]) <= 1e-8 * abs(c.Xi11[0])
    assert np.isfinite(c.L2[0]) or c.denominator[0] == 0


def test_seed_iteration_eqs_30_31_with_appendix(sym_model, newton):
    """Sec. 6.1: 'after four iterations, (eta_m3)_t = 0.6803 and omega_t / 2 pi = 300.71 Hz'."""
    its = tp.appendix_second_peak_iteration(sym_model, eta0=0.3, f0_hz=280.0, iterations=8)
    assert its[3].eta == pytest.approx(0.6803, abs=5e-4) and its[3].f_hz == pytest.approx(300.71, abs=0.05)
    exact = tp.second_peak_transition(sym_model)  # the direct solve of (28)-(29) on H'
    assert its[-1].eta == pytest.approx(exact.value, abs=1e-7)
    assert its[-1].f_hz == pytest.approx(exact.f_hz, abs=1e-5)
    with pytest.raises(ValueError, match="symmetric system only"):
        tp.appendix_second_peak_iteration(newton)
