"""tcn25 (seed 001): Kane == direct assembly, Appendix B entry by entry, T, S, A, geophone.

The expected entries are the OCR'd print of seed 001 pasted verbatim (unicode minus,
tilde, flattened superscripts) and parsed by :func:`parse_ocr`; the derived ones come
from ``derivations/tcn25.py``.
"""

import re

import control
import numpy as np
import pytest
import sympy as sp

from avis_design.mechanics.model import assert_symbolically_equal
from derivations import tcn25 as d

# --- seed 001, Appendix B, verbatim ---------------------------------------------------------
B8_ZEROS = (
    '12= C˜13= C˜14= C˜21= C˜23= C˜25='
    ' 31= C˜32= C˜36= C˜41= C˜52= C˜63= 0 (B.8)'
)
B9_B32_DAMPING = '11= b11+ b41+ b31+ b21 (B.9) C˜15= −b11pz− b41pz− b31pz− b21pz (B.10) C˜16= −b11py− b41py+ b21py+ b31py (B.11) C˜22= b32+ b42+ b12+ b22 (B.12) C˜24= b12pz+ b42pz+ b32pz+ b22pz (B.13) C˜26= b12px− b42px− b32px+ b22px (B.14) C˜33= b13+ b23+ b33+ b43 (B.15) C˜34= b13py− b23py− b33py+ b43py (B.16) C˜35= −b13px− b23px+ b33px+ b43px (B.17) C˜42= b12pz+ b42pz+ b32pz+ b22pz (B.18) C˜43= b13py− b23py− b33py+ b43py (B.19) C˜44= b32p2z+ b33p2y+ b12p2z+ b42p2z+ b43p2y+ b13p2y+ b22p2z+ b23p2y (B.20) C˜45= −b33pypx+ b43pypx+ b23pypx− b13pypx (B.21) C˜46= −b32pxpz− b42pxpz+ b12pxpz+ b22pxpz (B.22) C˜51= −b41pz− b31pz− b21pz− b11pz (B.23) C˜53= b33px+ b43px− b13px− b23px (B.24) C˜54= b43pxpy− b13pxpy+ b23pxpy− b33pxpy (B.25) C˜55= b41p2z+ b43p2x+ b33p2x+ b13p2x+ b11p2z+ b31p2z+ b21p2z+ b23p2x (B.26) C˜56= b41pypz− b31pypz− b21pypz+ b11pypz (B.27) C˜61= −b11py− b41py+ b21py+ b31py (B.28) C˜62= b12px− b42px− b32px+ b22px (B.29) C˜64= −b32pxpz− b42pxpz+ b12pxpz+ b22pxpz (B.30) C˜65= −b31pzpy+ b41pzpy− b21pypz+ b11pypz (B.31) C˜66= b41p2y+ b11p2y+ b12p2x+ b42p2x+ b22p2x+ b21p2y+ b31p2y+ b32p2x (B.32)'
B33_ZEROS = (
    '12= K˜13= K˜14= K˜21= K˜23= K˜25='
    ' 31= K˜32= K˜36= K˜41= K˜52= K˜63= 0 (B.33)'
)
B34_B57_STIFFNESS = '11= k21+ k11+ k41+ k31 (B.34) K˜15= −k31pz− k41pz− k21pz− k11pz (B.35) K˜16= k21py− k11py+ k31py− k41py (B.36) K˜22= k32+ k22+ k42+ k12 (B.37) K˜24= k32pz+ k42pz+ k22pz+ k12pz (B.38) K˜26= k12px− k42px− k32px+ k22px (B.39) K˜33= k13+ k23+ k33+ k43 (B.40) K˜34= k13py− k23py− k33py+ k43py (B.41) K˜35= −k13px− k23px+ k33px+ k43px (B.42) K˜42= k32pz+ k42pz+ k22pz+ k12pz (B.43) K˜43= k13py− k23py− k33py+ k43py (B.44) K˜44= k43p2y+ k23p2y+ k13p2y+ k22p2z+ k42p2z+ k33p2y+ k32p2z+ k12p2z (B.45) K˜45= −k33pxpy+ k43pxpy− k13pxpy+ k23pxpy (B.46) K˜46= −k42pzpx− k32pxpz+ k22pxpz+ k12pxpz (B.47) K˜51= −k31pz− k41pz− k11pz− k21pz (B.48) K˜53= k43px+ k33px− k13px− k23px (B.49) K˜54= k43pxpy+ k23pxpy− k13pxpy− k33pypx (B.50) K˜55= k41p2z+ k33p2x+ k13p2x+ k21p2z+ k11p2z+ k23p2x+ k31p2z+ k43p2x (B.51) K˜56= −k31pypz+ k11pzpy+ k41pzpy− k21pypz (B.52) K˜61= k21py− k11py+ k31py− k41py (B.53) K˜62= k12px− k42px− k32px+ k22px (B.54) K˜64= −k42pzpx+ k12pzpx− k32pzpx+ k22pzpx (B.55) K˜65= k11pypz− k21pypz+ k41pypz− k31pypz (B.56) K˜66= k31p2y+ k22p2x+ k12p2x+ k32p2x+ k42p2x+ k41p2y+ k21p2y+ k11p2y (B.57)'
B58_T = (
    '0 0 τ3 0 0 0 τ7 0 '
    'τ1 0 0 0 τ5 0 0 0 '
    '0 τ2 0 τ4 0 τ 6 0 τ8 '
    'τ1pz τ2py 0 −τ4py τ5pz −τ6py 0 τ8py 0 −τ2px −τ3pz −τ4px 0 τ 6px −τ7pz τ8px τ1px 0 τ3py 0 −τ5px 0 −τ7py 0 '
)
A12_S = (
    '−0.3947 0 1.0000 0.1158 −0.3947 −0.1158 '
    '0.5000 0.1467 0 −0.1467 −0.5000 0 '
    '0 −0.5000 0 −0.0000 0 −0.5000 '
    '0 −1.3333 0 1.3333 0 0 '
    '0 0 0 1.0526 0 −1.0526 '
    '1.0526 0 0 0 1.0526 0 '
)
A5_A = (
    '0.0000 −0.5000 −0.0000 0.0000 −0.0000 −0.6485 0.0974 0.1233 −0.2500 −0.6667 0.5263 −0.0000 '
    '−0.5000 0.0000 −0.0000 0.0000 −0.0000 −0.5119 0.0974 −0.1233 −0.2500 0.6667 0.5263 −0.0000 0 0.5000 −0.0000 0.0000 −0.0000 −0.6485 '
    '−0.0974 −0.1233 −0.2500 0.6667 −0.5263 −0.0000 0.5000 0.0000 −0.0000 0.0000 −0.0000 −0.5119 '
    '−0.0974 0.1233 −0.2500 −0.6667 −0.5263 0.0000 '
)


# --- parsing the OCR'd print ------------------------------------------------------------------
FACTOR = re.compile(r"[bk][1-4][1-3]|p2[xyz]|p[xyz]|τ\s?[1-8]")
SYMBOLS = {**d.SYM, **{f"τ{j}": d.tau[j - 1] for j in range(1, 9)}}


def _factor(tok: str) -> sp.Expr:
    tok = tok.replace(" ", "")
    if tok.startswith("p2"):
        return SYMBOLS["p" + tok[2]] ** 2  # flattened superscript: p2z is pz^2
    return SYMBOLS[tok]


def parse_ocr(text: str) -> sp.Expr:
    """One OCR'd entry, e.g. '−b11pz− b41pz' or '−τ4py' or '0', as a sympy expression."""
    text = text.replace("−", "-").replace(" ", "")
    if text == "0":
        return sp.Integer(0)
    total = sp.Integer(0)
    for sign, term in re.findall(r"([+-]?)([^+-]+)", text):
        factors = FACTOR.findall(term)
        assert "".join(f.replace(" ", "") for f in factors) == term, f"unparsed OCR term {term!r}"
        total += (-1 if sign == "-" else 1) * sp.Mul(*[_factor(f) for f in factors])
    return total


def entries(text: str) -> list[tuple[str, int, int, str]]:
    """(equation, row, col, OCR expression) for 'C˜15= ... (B.10)' (the first label of a line lost its letter)."""
    found = re.findall(r"(?:[CK]˜)?([1-6])([1-6])=\s*(.*?)\s*\((B\.\d+)\)", text)
    return [(eq, int(r), int(c), expr) for r, c, expr, eq in found]


def zeros(text: str) -> list[tuple[int, int]]:
    return [(int(r), int(c)) for r, c in re.findall(r"([1-6])([1-6])=", text)]


def numbers(text: str, shape) -> np.ndarray:
    return np.array([float(v.replace("−", "-")) for v in text.split()]).reshape(shape)


def t_matrix() -> sp.Matrix:
    tokens = re.findall(r"−?τ\s?\d(?:p[xyz])?|0", B58_T)
    assert len(tokens) == 48
    return sp.Matrix(6, 8, [parse_ocr(t) for t in tokens])


DAMPING = entries(B9_B32_DAMPING)
STIFFNESS = entries(B34_B57_STIFFNESS)
CASES = ([("D", f"B.8 C{r}{c}", r, c, "0") for r, c in zeros(B8_ZEROS)]
         + [("D", f"{eq} C{r}{c}", r, c, e) for eq, r, c, e in DAMPING]
         + [("K", f"B.33 K{r}{c}", r, c, "0") for r, c in zeros(B33_ZEROS)]
         + [("K", f"{eq} K{r}{c}", r, c, e) for eq, r, c, e in STIFFNESS])


# --- fixtures -----------------------------------------------------------------------------------
RIG = "tcn25"  # conftest gives the rig, kane and newton fixtures


def _zero(expr) -> bool:
    return sp.expand(expr) == 0


# --- the two routes ---------------------------------------------------------------------------
def test_kane_equals_direct_assembly_symbolically(kane, newton):
    assert kane.method == "kane" and newton.method == "newton"
    for key in ("M", "D", "K", "B", "K0", "D0"):
        diff = (getattr(kane, key) - getattr(newton, key)).applyfunc(sp.expand)
        assert diff == sp.zeros(*diff.shape), key
    assert_symbolically_equal(kane, newton)
    assert [s.name for s in kane.sensors] == [s.name for s in newton.sensors] == list(d.SENSOR_NAMES)
    for a, b in zip(kane.sensors, newton.sensors):
        assert (a.Cv - b.Cv).applyfunc(sp.expand) == sp.zeros(1, 6), a.name
        assert a.Cq == sp.zeros(1, 6)


def test_names_are_the_seeds(kane):
    assert kane.coordinates == ("x", "y", "z", "phi", "theta", "psi")
    assert kane.inputs == ("ay1", "az1", "ax2", "az2", "ay3", "az3", "ax4", "az4")
    assert kane.floor_inputs == ("x0", "y0", "z0", "phi0", "theta0", "psi0")
    names = set(kane.parameter_names)
    assert {f"k{i}{j}" for i in range(1, 5) for j in range(1, 4)} <= names
    assert {f"b{i}{j}" for i in range(1, 5) for j in range(1, 4)} <= names
    assert {f"tau{j}" for j in range(1, 9)} | {"px", "py", "pz"} <= names


# --- Appendix B entry by entry ------------------------------------------------------------------
def test_transcription_covers_every_entry_once():
    assert len(DAMPING) == len(STIFFNESS) == 24  # B.9-B.32, B.34-B.57
    assert [eq for eq, *_ in DAMPING] == [f"B.{n}" for n in range(9, 33)]
    assert [eq for eq, *_ in STIFFNESS] == [f"B.{n}" for n in range(34, 58)]
    for key in ("D", "K"):
        cells = sorted((r, c) for k, _, r, c, _ in CASES if k == key)
        assert cells == [(r, c) for r in range(1, 7) for c in range(1, 7)], key


@pytest.mark.parametrize("key,label,row,col,printed", CASES, ids=[c[1] for c in CASES])
def test_appendix_b_entry(kane, key, label, row, col, printed):
    """C~ (B.8-B.32) is model.D, K~ (B.33-B.57) is model.K, 1-based as printed."""
    derived = getattr(kane, key)[row - 1, col - 1]
    expected = parse_ocr(printed)
    assert _zero(derived - expected), f"{label}: print {expected} vs derived {derived}"


def test_parser_rejects_garbage():
    with pytest.raises(AssertionError):
        parse_ocr("b11pz− b4lpz")  # OCR 'l' for '1' would not pass silently
    assert parse_ocr("−b32p2z+ τ 6px") == -d.b[3, 2] * d.pz ** 2 + d.tau[5] * d.px


def test_appendix_b_would_catch_a_sign_error(kane):
    """The entry test is not vacuous: the same print with the isolator-2 y offset flipped fails."""
    _, _, r, c, printed = next(case for case in CASES if case[1] == "B.36 K16")
    flipped = parse_ocr(printed).subs(d.k[2, 1], -d.k[2, 1])
    assert not _zero(kane.K[r - 1, c - 1] - flipped)


def test_inertia_matrix(kane):
    assert kane.M == sp.diag(d.m, d.m, d.m, d.Ixx, d.Iyy, d.Izz)


# --- actuator matrix T (B.58) ------------------------------------------------------------------
def test_actuator_matrix_T_B58(kane):
    T = t_matrix()
    assert (kane.B - T).applyfunc(sp.expand) == sp.zeros(6, 8)
    assert T[3, 0] == d.tau[0] * d.pz and T[4, 5] == d.tau[5] * d.px  # spot checks of the parse


def test_floor_moves_as_a_rigid_body(kane):
    """Moving floor and payload together stretches nothing: K0 = K, D0 = D."""
    assert (kane.K0 - kane.K).applyfunc(sp.expand) == sp.zeros(6, 6)
    assert (kane.D0 - kane.D).applyfunc(sp.expand) == sp.zeros(6, 6)


def test_symmetric_and_definite(kane):
    for key in ("M", "K", "D"):
        mat = getattr(kane, key)
        assert (mat - mat.T).applyfunc(sp.expand) == sp.zeros(6, 6), key
    num = kane.numeric()
    for key in ("M", "K", "D"):
        assert np.all(np.linalg.eigvalsh(getattr(num, key)) > 0), key


# --- sensor matrix S (A.12) and actuator matrix A (A.5) ---------------------------------------------
def test_sensor_matrix_S_A12_to_4_decimals(kane):
    S = d.sensor_matrix(kane)
    num = np.array(S.subs({d.px: 0.475, d.py: 0.375, d.pz_g: kane.values["pz_g"]}), dtype=float)
    np.testing.assert_allclose(num, numbers(A12_S, (6, 6)), atol=5e-5, rtol=0)
    # and from the model's own (compiled) sensor rows at the rig values
    np.testing.assert_allclose(np.linalg.inv(kane.numeric().sensors_v), numbers(A12_S, (6, 6)), atol=5e-5, rtol=0)


def test_sensor_matrix_symbolic_structure(kane):
    S = d.sensor_matrix(kane)
    assert S[5, 0] == 1 / (2 * d.px) and S[3, 3] == 1 / (2 * d.py)  # 1.0526, 1.3333 give px, py
    assert S[0, 3] == d.pz_g / (2 * d.px)  # 0.1158 gives the geophone depth


def test_printed_table_a2_polarity_does_not_give_S(kane):
    """Correction 'Table A.2': with every geophone positive along its axis, S is not the print."""
    Cv = kane.numeric().sensors_v
    rows = [d.SENSOR_POLARITY[s.name] * Cv[i] for i, s in enumerate(kane.sensors)]  # undo the polarity
    C = np.array(rows)  # all-positive polarity
    assert np.abs(np.linalg.inv(C) - numbers(A12_S, (6, 6))).max() > 0.1
    assert any(c.where == "Table A.2" for c in d.CORRECTIONS)


def test_actuator_matrix_A_A5_to_4_decimals(kane):
    A = d.actuator_matrix(kane)
    np.testing.assert_allclose(A, numbers(A5_A, (8, 6)), atol=5e-5, rtol=0)
    # a = A u realises the logical forces: T A = diag(|tau|)
    np.testing.assert_allclose(kane.numeric().B @ A, 10.0 * np.eye(6), atol=1e-9)


def test_actuator_polarity_is_needed_for_A(kane):
    positive = {f"tau{j}": 10.0 for j in range(1, 9)}
    assert np.abs(d.actuator_matrix(kane, **positive) - numbers(A5_A, (8, 6))).max() > 0.1


def test_geometry_values_from_the_print(rig):
    p = rig.parameters
    assert p["px"].value == 0.475 and p["py"].value == 0.375
    assert p["pz"].value == pytest.approx(0.185) and p["pz_g"].value == pytest.approx(0.110)
    for name in ("px", "py", "pz", "pz_g"):
        assert p[name].source.startswith("seed 001")
    for par in p.values():
        assert par.source.startswith(("seed", "assumed:", "standard"))


# --- the rig as a plant -------------------------------------------------------------------------------
def test_measurements_are_the_geophones_and_plant_is_controllable_observable(kane):
    assert d.MEASUREMENTS == ("sy1", "sz1", "sx2", "sz2", "sy3", "sz3")
    sys_ = kane.to_statespace(outputs=list(d.MEASUREMENTS), floor=None)
    assert sys_.noutputs == 6 and sys_.ninputs == 8 and sys_.nstates == 12
    assert np.linalg.matrix_rank(control.ctrb(sys_.A, sys_.B)) == 12
    assert np.linalg.matrix_rank(control.obsv(sys_.A, sys_.C)) == 12


def test_suspension_modes_plausible(kane):
    modes = kane.modes()
    assert np.all((modes.frequencies_hz > 1.0) & (modes.frequencies_hz < 5.0))
    assert np.all((modes.damping_ratios > 0.02) & (modes.damping_ratios < 0.15))


def test_floor_transmissibility_is_one_at_dc(kane):
    sys_ = kane.to_statespace(outputs=["z"], floor="displacement", inputs=[])
    dc = sys_.dcgain()
    np.testing.assert_allclose(np.asarray(dc).ravel(), [0, 0, 1, 0, 0, 0], atol=1e-9)


def test_corrections_documented():
    where = {c.where for c in d.CORRECTIONS}
    assert {"B.8, B.9, B.33, B.34", "Table A.1", "Table A.2", "B.1, M~", "B.58"} <= where
    for c in d.CORRECTIONS:
        assert c.printed and c.used and c.reason
        assert f"* {c.where} --" in d.__doc__, f"correction {c.where!r} not in the derivation docstring"


# --- geophone (A.4) and compensation --------------------------------------------------------------------
def test_geophone_model_a4(rig):
    v = rig.values
    H = d.geophone_from_values(v)
    G, w = v["G_g"], 2 * np.pi * v["f_g"]
    assert abs(H(1j * 1e4 * w) + G) < 1e-3 * G  # velocity sensor above the resonance, gain -G
    low = abs(H(1j * 1e-3 * w)), abs(H(1j * 1e-2 * w))
    assert low[1] / low[0] == pytest.approx(100, rel=1e-2)  # ~ s^2 (jerk-like w.r.t. displacement) below it
    assert abs(H(1j * w)) == pytest.approx(G / (2 * v["xi_g"]), rel=1e-9)


def test_geophone_compensation_flat_1_to_100_hz(rig):
    v = rig.values
    H = d.geophone_from_values(v)
    C = d.geophone_compensator(v["G_g"], v["xi_g"], v["f_g"])
    f = np.logspace(0, 2, 201)
    mag_db = 20 * np.log10(np.abs((H * C)(2j * np.pi * f)))
    assert np.max(np.abs(mag_db)) < 1.0
    assert np.all(np.real(control.poles(C)) < 0)
    # the uncompensated geophone (scaled by 1/G) is far from flat there: the test can fail
    raw_db = 20 * np.log10(np.abs(H(2j * np.pi * f)) / v["G_g"])
    assert np.max(np.abs(raw_db)) > 10


def test_compensator_corner_limits_the_flat_band(rig):
    v = rig.values
    H = d.geophone_from_values(v)
    C = d.geophone_compensator(v["G_g"], v["xi_g"], v["f_g"], f_c=1.0)
    assert abs(20 * np.log10(abs((H * C)(2j * np.pi * 1.0)))) == pytest.approx(3.01, abs=0.01)


def test_digital_compensator_flat_1_to_100_hz(rig):
    v = rig.values
    dt = 1e-3
    H = d.geophone_from_values(v)
    C = d.geophone_compensator(v["G_g"], v["xi_g"], v["f_g"], dt=dt)
    assert C.dt == dt and np.all(np.abs(control.poles(C)) < 1)
    f = np.logspace(0, 2, 101)
    w = 2 * np.pi * f
    mag_db = 20 * np.log10(np.abs(H(1j * w) * C(np.exp(1j * w * dt))))
    assert np.max(np.abs(mag_db)) < 1.0


def test_logical_plant_is_the_velocity_response_to_generalized_forces(kane):
    """S s and a = pinv(T) u make the plant s (M s^2 + D s + K)^-1, coupled only by the mechanics."""
    P = d.logical_plant(kane)
    assert P.input_labels == ["u_x", "u_y", "u_z", "u_phi", "u_theta", "u_psi"]
    num = kane.numeric()
    for s in (2j * np.pi * 0.5, 2j * np.pi * 3.0, 2j * np.pi * 40.0):
        expected = s * np.linalg.inv(num.M * s ** 2 + num.D * s + num.K)
        np.testing.assert_allclose(P(s), expected, rtol=1e-8, atol=1e-12)
    P2 = d.logical_plant(kane, ("z", "phi"))
    assert P2.output_labels == ["z_dot", "phi_dot"]
    np.testing.assert_allclose(P2(2j * np.pi), P(2j * np.pi)[2:4, 2:4], rtol=1e-10, atol=1e-12)


# --- reduced 2-DOF (z, theta_x) model ----------------------------------------------------------------
def test_reduced_z_phi_model(kane):
    r = d.reduced_model(kane)
    assert r.coordinates == ("z", "phi") and r.floor_inputs == ("z0", "phi0")
    assert r.M == sp.diag(d.m, d.Ixx)
    assert r.K == kane.K.extract([2, 3], [2, 3]) and r.D == kane.D.extract([2, 3], [2, 3])
    assert "ax2" not in r.inputs and "ax4" not in r.inputs and "az1" in r.inputs and "ay1" in r.inputs
    assert "sx2" not in [s.name for s in r.sensors]
    f = r.modes().frequencies_hz
    assert f.shape == (2,) and np.all((f > 1) & (f < 5))
    sys_ = r.to_statespace(outputs=["sz1", "sz2"], floor=None)
    assert sys_.nstates == 4


def test_reduced_model_matches_full_when_decoupled(kane):
    """With pz = 0 and symmetric isolators z decouples: the reduced z mode is the full model's."""
    r = d.reduced_model(kane, ("z",))
    fz = r.modes(pz=0.0).frequencies_hz[0]
    full = kane.modes(pz=0.0).frequencies_hz
    assert np.min(np.abs(full - fz)) < 1e-9
