"""Tests of avis_design.export: discretisation, realisations, checks, the JSON file and other formats."""

from __future__ import annotations

import json
import math
import os
import warnings

import control
import numpy as np
import pytest
import scipy.io
import scipy.signal

from avis_design.controller import Controller, Signal
from avis_design import export
from avis_design.export import ControllerFileError, UnstableControllerError
from avis_design.export.jsonfile import payload_sha256
from avis_design.export.realization import offdiagonal_coupling

FS = 2000.0  # Hz
T = 1.0 / FS


# ----------------------------------------------------------------------------- controllers


def tf_ss(num, den) -> control.StateSpace:
    return control.ss(control.tf(num, den))


def pid(kp=2.0, ki=30.0, kd=0.01, f_d=200.0) -> Controller:
    """kp + ki/s + kd s/(tau s + 1), derivative tamed at f_d Hz."""
    tau = 1.0 / (2 * np.pi * f_d)
    sys = tf_ss([kd + kp * tau, kp + ki * tau, ki], [tau, 1.0, 0.0])
    return Controller(sys, "pid", "test-rig", (Signal("z_err", "m", "height error"),), (Signal("F_z", "N"),), {"crossover_hz": 20.0})


def lead_lag(f_z, f_p, k) -> control.StateSpace:
    wz, wp = 2 * np.pi * f_z, 2 * np.pi * f_p
    return tf_ss([k / wz, k], [1 / wp, 1.0])


def diag_leadlag() -> Controller:
    ch0 = lead_lag(5.0, 50.0, 2.0)
    w = 2 * np.pi * 150.0
    ch1 = control.ss(control.tf([1 / (2 * np.pi * 10), 1.0], [1 / (2 * np.pi * 100), 1.0]) * control.tf([w**2], [1, 1.4 * w, w**2]) * 0.5)
    sys = control.append(ch0, ch1)
    return Controller(
        sys, "leadlag", "test-rig", (Signal("x", "m"), Signal("y", "m")), (Signal("F_x", "N"), Signal("F_y", "N")), {"phase_lead_deg": 55.0}
    )


def mimo3() -> Controller:
    A = np.array([[-20.0, 5.0, 0.0], [-5.0, -20.0, 3.0], [0.0, 0.0, -100.0]])
    B = np.array([[1.0, 0.0], [0.0, 2.0], [1.0, -1.0]])
    C = np.array([[3.0, 0.0, 1.0], [0.5, -2.0, 4.0]])
    D = np.array([[0.1, 0.0], [0.02, -0.3]])
    return Controller(
        control.ss(A, B, C, D),
        "hinf",
        "test-rig",
        (Signal("a_z", "m/s\u00b2"), Signal("v_rx", "rad/s")),
        (Signal("F_z", "N"), Signal("M_x", "N m")),
        {"gamma": 1.7},
    )


def lowpass(f0=50.0, zeta=0.7) -> Controller:
    w = 2 * np.pi * f0
    return Controller(tf_ss([w**2], [1.0, 2 * zeta * w, w**2]), "lowpass", "test-rig", (Signal("u", "V"),), (Signal("y", "V"),))


def static_gain() -> Controller:
    return Controller(control.ss([], [], [], [[1.5], [-0.5]]), "gain", "test-rig", (Signal("e", "m"),), (Signal("F1", "N"), Signal("F2", "N")))


def unstable() -> Controller:
    return Controller(tf_ss([1.0], [1.0, -10.0]), "observer", "test-rig", (Signal("u", "V"),), (Signal("y", "V"),))


def cresp(sys, f):
    """Continuous response with scipy (independent of the code under test), (nf, ny, nu)."""
    out = np.zeros((len(f), sys.noutputs, sys.ninputs), dtype=complex)
    for i in range(sys.noutputs):
        for j in range(sys.ninputs):
            sub = control.ss(sys.A, sys.B[:, [j]], sys.C[[i], :], sys.D[[i], [j]])
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", scipy.signal.BadCoefficients)
                _, h = scipy.signal.freqresp((sub.A, sub.B, sub.C, sub.D), w=2 * np.pi * np.asarray(f))
            out[:, i, j] = h
    return out


def dresp(A, B, C, D, dt, f):
    """Discrete response with scipy.signal.dfreqresp, SISO."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", scipy.signal.BadCoefficients)
        _, h = scipy.signal.dfreqresp((A, B, C, D, dt), w=2 * np.pi * np.asarray(f) * dt)
    return h


# ----------------------------------------------------------------------------- discretisation


def test_tustin_lowpass_matches_continuous_below_fs10():
    c = lowpass()
    d = export.discretize(c, FS, "tustin")
    assert d.sys.dt == T and d.is_discrete
    f = np.logspace(-1, math.log10(FS / 10), 300)
    hc = cresp(c.sys, f)[:, 0, 0]
    hd = dresp(d.sys.A, d.sys.B, d.sys.C, d.sys.D, T, f)
    dev = np.abs(hd - hc) / np.abs(hc)
    assert dev.max() < 0.10  # the stated default tolerance of the check
    # ... and it is the warping error: 3.3 % frequency error at fs/10 times the -2 slope
    assert dev.max() == pytest.approx(2 * (2 * np.pi * 0.1) ** 2 / 12, rel=0.05)
    # the check report measures the same thing
    prep = export.prepare(c, fs_hz=FS, method="tustin")
    assert prep.checks["response"]["passed"]
    assert prep.checks["response"]["worst_relative_deviation"] == pytest.approx(dev.max(), rel=0.05)
    # Tustin is exactly the frequency warp w_c = (2/T) tan(w T / 2)
    warped = cresp(c.sys, (2 / T) * np.tan(np.pi * f * T) / (2 * np.pi))[:, 0, 0]
    np.testing.assert_allclose(hd, warped, rtol=1e-10)


def test_tustin_prewarp_exact_at_prewarp_frequency():
    c = lowpass(f0=300.0, zeta=0.3)
    d = export.discretize(c, FS, "tustin", prewarp_hz=300.0)
    hd = dresp(d.sys.A, d.sys.B, d.sys.C, d.sys.D, T, [300.0])
    hc = cresp(c.sys, [300.0])[:, 0, 0]
    np.testing.assert_allclose(hd, hc, rtol=1e-10)
    plain = export.discretize(c, FS, "tustin")
    assert abs(dresp(plain.sys.A, plain.sys.B, plain.sys.C, plain.sys.D, T, [300.0])[0] - hc[0]) > 1e-3 * abs(hc[0])
    with pytest.raises(ValueError, match="prewarp"):
        export.discretize(c, FS, "zoh", prewarp_hz=300.0)
    with pytest.raises(ValueError, match="fs/2"):
        export.discretize(c, FS, "tustin", prewarp_hz=FS)


def test_zoh_pole_mapping_exp_pT():
    c = mimo3()
    d = export.discretize(c, FS, "zoh")
    pc = np.linalg.eigvals(c.sys.A)
    pd = np.linalg.eigvals(d.sys.A)
    np.testing.assert_allclose(np.sort_complex(pd), np.sort_complex(np.exp(pc * T)), rtol=0, atol=1e-13)
    # ZOH is exact at DC
    np.testing.assert_allclose(d.sys.C @ np.linalg.solve(np.eye(3) - d.sys.A, d.sys.B) + d.sys.D,
                               -c.sys.C @ np.linalg.solve(c.sys.A, c.sys.B) + c.sys.D, rtol=1e-10)


def test_matched_pole_zero():
    sys = lead_lag(5.0, 50.0, 2.0) * lowpass(100.0, 0.5).sys
    c = Controller(control.ss(sys), "ll", "r", (Signal("u", "V"),), (Signal("y", "V"),))
    d = export.discretize(c, FS, "matched")
    pc, zc = np.linalg.eigvals(c.sys.A), np.asarray(control.ss(c.sys).zeros())
    pd, zd = np.linalg.eigvals(d.sys.A), np.asarray(d.sys.zeros())
    np.testing.assert_allclose(np.sort_complex(pd), np.sort_complex(np.exp(pc * T)), atol=1e-12)
    expected_z = np.concatenate([np.exp(zc * T), -np.ones(len(pc) - len(zc))])  # zeros at infinity -> z = -1
    np.testing.assert_allclose(np.sort_complex(zd), np.sort_complex(expected_z), atol=1e-7)
    dc_c = cresp(c.sys, [0.0])[0, 0, 0]
    dc_d = dresp(d.sys.A, d.sys.B, d.sys.C, d.sys.D, T, [0.0])[0]
    assert dc_d == pytest.approx(dc_c, rel=1e-10)
    with pytest.raises(ValueError, match="SISO"):
        export.discretize(mimo3(), FS, "matched")


def test_matched_with_integrator_matches_gain_at_fs_over_100():
    c = pid()
    d = export.discretize(c, FS, "matched")
    f = FS / 100
    assert abs(dresp(d.sys.A, d.sys.B, d.sys.C, d.sys.D, T, [f])[0]) == pytest.approx(abs(cresp(c.sys, [f])[0, 0, 0]), rel=1e-10)
    assert np.max(np.abs(np.linalg.eigvals(d.sys.A))) == pytest.approx(1.0, abs=1e-15)


def test_static_gain_passes_through_and_discrete_rules():
    c = static_gain()
    d = export.discretize(c, FS, "zoh")
    assert d.sys.nstates == 0 and d.sys.dt == T
    np.testing.assert_array_equal(d.sys.D, c.sys.D)
    assert export.discretize(d, FS) is d  # already discrete at this rate
    with pytest.raises(ValueError, match="resampling"):
        export.discretize(d, 2 * FS)
    with pytest.raises(ValueError, match="unknown discretisation"):
        export.discretize(c, FS, "foh")
    with pytest.raises(ValueError, match="positive"):
        export.discretize(c, -1.0)


# ----------------------------------------------------------------------------- realisations


def test_schur_realization_is_quasi_triangular_and_equivalent():
    d = export.discretize(mimo3(), FS, "tustin")
    r = export.ss_realization(d.sys)
    assert r.form == "real_schur"
    assert np.all(np.tril(r.A, -2) == 0.0)
    for k in range(r.nx - 1):  # a nonzero subdiagonal entry only inside a 2x2 block
        if r.A[k + 1, k] != 0.0:
            assert (k == 0 or r.A[k, k - 1] == 0.0) and (k + 2 >= r.nx or r.A[k + 2, k + 1] == 0.0)
    f = np.logspace(-1, math.log10(0.45 * FS), 50)
    direct = np.array([d.sys.C @ np.linalg.solve(np.exp(2j * np.pi * fi * T) * np.eye(3) - d.sys.A, d.sys.B) + d.sys.D for fi in f])
    np.testing.assert_allclose(r.freqresp(f), direct, rtol=1e-12, atol=1e-12 * np.abs(direct).max())


def test_sos_refused_for_coupled_mimo():
    d = export.discretize(mimo3(), FS)
    assert offdiagonal_coupling(d.sys) > 0.1
    with pytest.raises(ValueError, match="not diagonal"):
        export.sos_realization(d.sys)
    with pytest.raises(ValueError, match="realization='ss'"):
        export.prepare(mimo3(), fs_hz=FS, realization="sos")
    non_square = Controller(control.ss([[-1.0]], [[1.0, 1.0]], [[1.0]], [[0.0, 0.0]]), "k", "r", (Signal("a", "m"), Signal("b", "m")), (Signal("F", "N"),))
    with pytest.raises(ValueError, match="2"):
        export.prepare(non_square, fs_hz=FS, realization="sos")


def test_sos_diagonal_mimo_one_cascade_per_channel_equals_dlsim():
    d = export.discretize(diag_leadlag(), FS)
    assert offdiagonal_coupling(d.sys) == 0.0
    s = export.sos_realization(d.sys)
    assert [(ch.input, ch.output) for ch in s.channels] == [(0, 0), (1, 1)]
    assert [ch.sos.shape[0] for ch in s.channels] == [1, 2]  # first-order channel, third-order channel
    U = np.random.default_rng(3).standard_normal((4000, 2))
    _, Y, _ = scipy.signal.dlsim((d.sys.A, d.sys.B, d.sys.C, d.sys.D, T), U)
    for ch in s.channels:
        y = scipy.signal.sosfilt(ch.sos, U[:, ch.input])
        assert np.max(np.abs(y - Y[:, ch.output])) <= 1e-12 * np.max(np.abs(Y[:, ch.output]))


def test_sos_keeps_delay_of_strictly_proper_channel():
    # ZOH of a lowpass is strictly proper: b0 must be 0 (scipy.signal.zpk2sos alone would drop the delay)
    d = export.discretize(lowpass(), FS, "zoh")
    s = export.sos_realization(d.sys)
    assert s.channels[0].sos[0, 0] == 0.0
    U = np.random.default_rng(4).standard_normal(3000)
    _, Y, _ = scipy.signal.dlsim((d.sys.A, d.sys.B, d.sys.C, d.sys.D, T), U)
    assert np.max(np.abs(scipy.signal.sosfilt(s.channels[0].sos, U) - Y[:, 0])) <= 1e-12 * np.max(np.abs(Y))


# ----------------------------------------------------------------------------- checks


def test_check_report_stability_margin_and_float32():
    prep = export.prepare(diag_leadlag(), fs_hz=FS)
    rep = prep.checks
    max_abs = np.max(np.abs(np.linalg.eigvals(prep.discrete.sys.A)))
    assert rep["stability"]["status"] == "stable"
    assert rep["stability"]["margin"] == pytest.approx(1 - max_abs, rel=1e-9)
    q = prep.state_space.A.astype(np.float32).astype(float)
    assert rep["float32"]["stability"]["max_abs_pole"] == pytest.approx(np.max(np.abs(np.linalg.eigvals(q))), rel=1e-12)
    assert 0 < rep["float32"]["worst_relative_deviation"] < 1e-5
    assert rep["passed"] and rep["warnings"] == []
    # an integrator is marginal (simple pole on the unit circle), accepted
    assert export.prepare(pid(), fs_hz=FS).checks["stability"]["status"] == "marginal"
    # a repeated pole on the unit circle (double integrator) is unstable
    dbl = Controller(tf_ss([1.0], [1.0, 0.0, 0.0]), "ii", "r", (Signal("u", "V"),), (Signal("y", "V"),))
    assert export.stability(np.linalg.eigvals(export.discretize(dbl, FS).sys.A))["status"] == "unstable"


def test_response_check_flags_zoh_half_sample_delay():
    # ZOH lags by w T / 2 (0.31 rad at fs/10): the 10 % check must fail and say so; Tustin passes
    prep = export.prepare(lowpass(200.0), fs_hz=FS, method="zoh")
    resp = prep.checks["response"]
    assert not resp["passed"] and resp["worst_relative_deviation"] > 0.10
    assert any("deviates" in w for w in prep.checks["warnings"])
    assert export.prepare(lowpass(200.0), fs_hz=FS, method="tustin").checks["response"]["passed"]


# ----------------------------------------------------------------------------- JSON file


def load_doc(path):
    return json.loads(path.read_text())


def dump_doc(path, doc, rehash=True):
    if rehash:
        doc["sha256"] = payload_sha256(doc)
    path.write_text(json.dumps(doc))


@pytest.mark.parametrize("make,realization", [(pid, "ss"), (pid, "sos"), (diag_leadlag, "sos"), (mimo3, "ss"), (static_gain, "ss")])
def test_round_trip(tmp_path, make, realization):
    c = make()
    prep = export.prepare(c, fs_hz=FS, realization=realization)
    paths = export.write(c, tmp_path, fs_hz=FS, realization=realization)
    assert set(paths) == {"json", "h", "mat", "npz"} and all(p.exists() for p in paths.values())
    f = export.read_json(paths["json"])
    for k in "ABCD":
        np.testing.assert_array_equal(getattr(f, k), getattr(prep.state_space, k))
    if realization == "sos":
        for got, want in zip(f.sos, prep.sos.channels):
            np.testing.assert_array_equal(got["sections"], want.sos)
    doc = load_doc(paths["json"])
    assert f.sha256 == doc["sha256"] == payload_sha256(doc)
    md = f.metadata
    assert doc["format"] == "avis_design.controller" and doc["format_version"] == 1
    assert md["sample_rate_hz"] == FS and md["dt_s"] == T and md["realization"] == realization
    assert [s["name"] for s in md["inputs"]] == c.input_names and [s["unit"] for s in md["outputs"]] == [s.unit for s in c.outputs]
    assert md["kind"] == c.kind and md["rig"] == c.rig and md["figures"] == c.figures
    assert md["discretization"]["method"] == "tustin" and md["toolkit"]["version"] == export.toolkit_version()
    assert md["created_utc"].endswith("Z")
    assert doc["checks"]["stability"]["status"] in ("stable", "marginal")
    # the file's controller is the discrete one
    back = f.controller()
    assert back.sys.dt == T and back.input_names == c.input_names
    # .mat and .npz carry the same numbers
    m = scipy.io.loadmat(paths["mat"])
    z = np.load(paths["npz"])
    for k in "ABCD":
        np.testing.assert_array_equal(z[k], getattr(f, k))
        if getattr(f, k).size:
            np.testing.assert_array_equal(m[k], getattr(f, k))
    assert float(m["Ts"].squeeze()) == T and float(z["Ts"]) == T
    assert [str(x) for x in z["input_names"]] == c.input_names
    assert [str(np.squeeze(x)) for x in m["output_names"].ravel()] == c.output_names
    assert str(z["sha256"]) == f.sha256
    header = paths["h"].read_text()
    assert f.sha256 in header and "#ifndef AVIS_CTRL_" in header and "static const double" in header


def test_tampered_coefficient_fails_checksum(tmp_path):
    p = export.write_json(pid(), tmp_path / "pid.json", fs_hz=FS)
    doc = load_doc(p)
    doc["coefficients"]["state_space"]["A"][0][0] += 1e-9
    dump_doc(p, doc, rehash=False)
    with pytest.raises(ControllerFileError, match="checksum mismatch") as exc:
        export.read_json(p)
    assert exc.value.field == "sha256" and str(p) in str(exc.value)


def test_missing_field_named(tmp_path):
    p = export.write_json(pid(), tmp_path / "pid.json", fs_hz=FS)
    for rehash in (False, True):  # the field error comes first, with or without a valid checksum
        doc = load_doc(p)
        del doc["metadata"]["sample_rate_hz"]
        q = tmp_path / f"missing_{rehash}.json"
        dump_doc(q, doc, rehash=rehash)
        with pytest.raises(ControllerFileError) as exc:
            export.read_json(q)
        assert exc.value.field == "metadata.sample_rate_hz" and "missing" in str(exc.value) and str(q) in str(exc.value)
    doc = load_doc(p)
    del doc["sha256"]
    dump_doc(q, doc, rehash=False)
    with pytest.raises(ControllerFileError, match="'sha256': required field is missing"):
        export.read_json(q)


def test_bad_files_each_name_the_field(tmp_path):
    p = export.write_json(mimo3(), tmp_path / "m.json", fs_hz=FS)
    base = load_doc(p)

    def expect(field, mutate):
        doc = json.loads(json.dumps(base))
        mutate(doc)
        q = tmp_path / "bad.json"
        dump_doc(q, doc)
        with pytest.raises(ControllerFileError) as exc:
            export.read_json(q)
        assert exc.value.field == field, str(exc.value)
        assert str(q) in str(exc.value)

    expect("format_version", lambda d: d.update(format_version=3))
    expect("format", lambda d: d.update(format="something.else"))
    expect("coefficients.state_space.A", lambda d: d["coefficients"]["state_space"]["A"].pop())
    expect("coefficients.state_space.B[1]", lambda d: d["coefficients"]["state_space"]["B"][1].append(0.0))
    expect("coefficients.state_space.D[0][0]", lambda d: d["coefficients"]["state_space"]["D"][0].__setitem__(0, "0.1"))
    expect("metadata.dt_s", lambda d: d["metadata"].update(dt_s=1.0))
    expect("metadata.realization", lambda d: d["metadata"].update(realization="modal"))
    expect("coefficients.sos", lambda d: d["metadata"].update(realization="sos"))
    q = tmp_path / "nan.json"
    q.write_text(p.read_text().replace(json.dumps(base["coefficients"]["state_space"]["A"][0][0]), "NaN", 1))
    with pytest.raises(ControllerFileError, match="non-finite"):
        export.read_json(q)
    q.write_text("{not json")
    with pytest.raises(ControllerFileError, match="not valid JSON"):
        export.read_json(q)


def test_nan_refused(tmp_path, monkeypatch):
    c = pid()
    bad = Controller(c.sys, c.kind, c.rig, c.inputs, c.outputs, {"gamma": float("nan")})
    with pytest.raises(ValueError, match="NaN"):
        export.write(bad, tmp_path, fs_hz=FS)
    # a non-finite coefficient (e.g. from a singular discretisation) is refused too
    import avis_design.export.writer as writer

    real = writer.ss_realization

    def poisoned(sys):
        r = real(sys)
        A = r.A.copy()
        A[1, 0] = np.inf
        return export.StateSpaceRealization(A, r.B, r.C, r.D, r.dt)

    monkeypatch.setattr(writer, "ss_realization", poisoned)
    with pytest.raises(ValueError, match=r"A\[1\]\[0\] is inf"):
        export.write(c, tmp_path, fs_hz=FS)
    assert list(tmp_path.iterdir()) == []


def test_unstable_refused_and_allowed_with_reason(tmp_path):
    with pytest.raises(UnstableControllerError, match="allow_unstable"):
        export.write(unstable(), tmp_path, fs_hz=FS)
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ValueError, match="reason"):
        export.write(unstable(), tmp_path, fs_hz=FS, allow_unstable="  ")
    reason = "open-loop observer, bench test only"
    paths = export.write(unstable(), tmp_path, fs_hz=FS, allow_unstable=reason, formats=("json",))
    f = export.read_json(paths["json"])
    assert f.metadata["allow_unstable"] == reason
    assert f.checks["stability"]["status"] == "unstable" and f.checks["stability"]["margin"] < 0
    assert f.checks["stability"]["max_abs_pole"] == pytest.approx((1 + 10 * T / 2) / (1 - 10 * T / 2), rel=1e-12)


def test_overwrite_refused_without_force(tmp_path):
    paths = export.write(pid(), tmp_path, fs_hz=FS)
    before = {k: p.read_bytes() for k, p in paths.items()}
    with pytest.raises(FileExistsError, match="--force"):
        export.write(pid(), tmp_path, fs_hz=2 * FS)
    with pytest.raises(FileExistsError, match="--force"):
        export.write_json(pid(), paths["json"], fs_hz=2 * FS)
    assert {k: p.read_bytes() for k, p in paths.items()} == before
    export.write(pid(), tmp_path, fs_hz=2 * FS, force=True)
    assert export.read_json(paths["json"]).fs_hz == 2 * FS
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in paths.values())


def test_atomic_write_leaves_target_and_no_temp_file(tmp_path, monkeypatch):
    target = export.write_json(pid(), tmp_path / "pid.json", fs_hz=FS)
    before = target.read_bytes()

    def half_dump(obj, fh, **kw):
        fh.write(json.dumps(obj)[:100])
        raise OSError("disk full (simulated)")

    monkeypatch.setattr(json, "dump", half_dump)
    with pytest.raises(OSError, match="disk full"):
        export.write_json(pid(), target, fs_hz=2 * FS, force=True)
    assert target.read_bytes() == before
    fresh = tmp_path / "fresh.json"
    with pytest.raises(OSError, match="disk full"):
        export.write_json(pid(), fresh, fs_hz=FS)
    assert not fresh.exists()
    assert os.listdir(tmp_path) == ["pid.json"]  # no temporary file left behind


def test_write_removes_files_it_created_when_a_later_format_fails(tmp_path, monkeypatch):
    def boom(*a, **k):
        raise RuntimeError("savemat failed (simulated)")

    monkeypatch.setattr(scipy.io, "savemat", boom)
    with pytest.raises(RuntimeError, match="savemat"):
        export.write(pid(), tmp_path, fs_hz=FS)
    assert os.listdir(tmp_path) == []


def test_header_escapes_names_and_units(tmp_path):
    paths = export.write(mimo3(), tmp_path, fs_hz=FS, formats=("h",), basename="3-state ctrl")
    text = paths["h"].read_text()
    assert "#ifndef AVIS_CTRL_3_STATE_CTRL_H" not in text  # identifiers cannot start with a digit
    assert "#define C_3_STATE_CTRL_NX 3" in text
    assert '"m/s\\302\\262"' in text  # UTF-8 of the superscript two as octal escapes
    assert text.isascii()


def test_float32_out_of_range_is_flagged(tmp_path):
    c = Controller(control.ss([[-1.0]], [[1.0]], [[1.0]], [[1e39]]), "big", "r", (Signal("u", "V"),), (Signal("y", "V"),))
    paths = export.write(c, tmp_path, fs_hz=FS, formats=("json", "h"), basename="big")
    f32 = export.read_json(paths["json"]).checks["float32"]
    assert f32 == {"representable": False, "reason": "a coefficient exceeds the float32 range", "passed": False}
    assert '#error "BIG: a coefficient exceeds the float range' in paths["h"].read_text()


def test_response_check_catches_warped_notch_and_prewarp_fixes_it():
    w = 2 * np.pi * 80.0  # zeta = 0.01 notch: Tustin shifts it by ~0.4 Hz, more than its width
    sys = control.tf([1, 2 * 0.01 * w, w**2], [1, 2 * 0.5 * w, w**2])
    c = Controller(control.ss(sys), "notch", "r", (Signal("e", "m"),), (Signal("F", "N"),))
    plain = export.prepare(c, fs_hz=FS).checks["response"]
    assert not plain["passed"] and 70 < plain["worst_at_hz"] < 90
    warped = export.prepare(c, fs_hz=FS, prewarp_hz=80.0).checks["response"]
    assert warped["passed"] and warped["worst_relative_deviation"] < 0.05
