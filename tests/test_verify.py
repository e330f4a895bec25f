"""`verify`: file replay against the design; the export CLI; fuzzing the loader."""

import json

import control
import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from avis_design import export
from avis_design.cli import main
from avis_design.controller import Controller, Signal
from avis_design.export.jsonfile import ControllerFileError, read_json
from avis_design.export.verify import verify


def lead_lag():
    s = control.tf("s")
    k = control.ss(50 * (1 + s / 60) / (1 + s / 600) / (1 + s / 3000))
    return Controller(k, "leadlag", "test", (Signal("e", "m"),), (Signal("u", "N"),))


def pid():
    s = control.tf("s")
    k = control.ss(200 * (1 + 20 / s) * (1 + s / 100) / (1 + s / 900))
    return Controller(k, "pid", "test", (Signal("e", "m"),), (Signal("u", "N"),))


@pytest.mark.parametrize("make", [lead_lag, pid])
def test_verify_passes_on_a_tustin_export(tmp_path, make):
    path = export.write_json(make(), tmp_path / "c.json", fs_hz=8000.0, method="tustin")
    rep = verify(path)
    assert rep.passed, str(rep)
    names = [n for n, _, _ in rep.steps]
    assert names[:2] == ["load", "impulse"] and "sines" in names


def test_verify_fails_a_zoh_export_at_low_rate(tmp_path):
    """ZOH's half-sample delay is a 16 % error at fs/20: the sine replay must catch it."""
    path = export.write_json(lead_lag(), tmp_path / "c.json", fs_hz=2000.0, method="zoh")
    rep = verify(path)
    assert not rep.passed
    assert [p for n, p, _ in rep.steps if n == "sines"] == [False]


def test_verify_reports_a_tampered_file(tmp_path):
    path = export.write_json(lead_lag(), tmp_path / "c.json", fs_hz=8000.0)
    doc = json.loads(path.read_text())
    doc["coefficients"]["state_space"]["D"][0][0] *= 1.001
    path.write_text(json.dumps(doc))
    rep = verify(path)
    assert not rep.passed and rep.steps[0][0] == "load" and rep.steps[0][1] is False
    assert "checksum" in rep.steps[0][2].lower() or "sha256" in rep.steps[0][2].lower()


def test_continuous_design_is_stored_and_validated(tmp_path):
    c = lead_lag()
    path = export.write_json(c, tmp_path / "c.json", fs_hz=8000.0)
    f = read_json(path)
    cont = f.continuous_sys()
    w = np.array([10.0, 1000.0])
    np.testing.assert_allclose(cont.frequency_response(w).complex.ravel(), c.sys.frequency_response(w).complex.ravel(), rtol=1e-12)
    doc = json.loads(path.read_text())
    doc["coefficients"]["continuous"]["A"] = [[1.0]]
    from avis_design.export.jsonfile import payload_sha256

    doc.pop("sha256")
    doc["sha256"] = payload_sha256(doc)
    path.write_text(json.dumps(doc))
    with pytest.raises(ControllerFileError, match="coefficients.continuous.A"):
        read_json(path)


def test_cli_export_and_verify(tmp_path):
    runner = CliRunner()
    res = runner.invoke(main, ["export", "stage-on-avis", "--controller", "skyhook", "--fs", "5000", "--realization", "ss",
                               "--formats", "json,h", "-o", str(tmp_path)])
    assert res.exit_code == 0, res.output
    path = tmp_path / "stage-on-avis_skyhook.json"
    assert path.exists() and (tmp_path / "stage-on-avis_skyhook.h").exists()
    assert not (tmp_path / "stage-on-avis_skyhook.mat").exists()
    ok = runner.invoke(main, ["verify", str(path)])
    assert ok.exit_code == 0 and "result: PASS" in ok.output
    path.write_text(path.read_text().replace('"format_version": 1', '"format_version": 99'))
    bad = runner.invoke(main, ["verify", str(path)])
    # a file of an unknown format version is bad input (exit 2), named with its path and field
    assert bad.exit_code == 2 and str(path) in bad.output and "format_version" in bad.output, bad.output


def test_cli_export_refuses_bad_format(tmp_path):
    res = CliRunner().invoke(main, ["export", "stage-on-avis", "--controller", "pid", "--fs", "5000", "--formats", "xlsx",
                                    "-o", str(tmp_path)])
    assert res.exit_code == 2


@pytest.fixture(scope="module")
def valid_doc(tmp_path_factory):
    path = export.write_json(lead_lag(), tmp_path_factory.mktemp("fz") / "c.json", fs_hz=8000.0)
    return json.loads(path.read_text())


def _mutate(doc, path, value):
    node = doc
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value


PATHS = [("format",), ("format_version",), ("metadata", "sample_rate_hz"), ("metadata", "inputs"),
         ("metadata", "realization"), ("coefficients", "state_space", "nx"), ("coefficients", "state_space", "A"),
         ("coefficients", "state_space", "D"), ("coefficients", "sos"), ("coefficients", "continuous"), ("checks",),
         ("sha256",), ("metadata", "outputs")]
VALUES = st.one_of(st.none(), st.booleans(), st.integers(-3, 10**6), st.floats(allow_nan=False, allow_infinity=False),
                   st.text(max_size=5), st.lists(st.integers(-2, 2), max_size=3),
                   st.lists(st.lists(st.floats(-1e3, 1e3), max_size=3), max_size=3), st.dictionaries(st.text(max_size=3), st.integers(), max_size=2))


@settings(max_examples=150, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(where=st.sampled_from(PATHS), value=VALUES)
def test_fuzz_loader_only_raises_controller_file_errors(tmp_path, valid_doc, where, value):
    import copy

    doc = copy.deepcopy(valid_doc)
    _mutate(doc, where, value)
    path = tmp_path / "fuzz.json"
    path.write_text(json.dumps(doc))
    try:
        read_json(path)
    except ControllerFileError as exc:
        assert str(path) in str(exc)
    else:  # a mutation that happens to leave the document valid must keep the checksum right
        assert doc == valid_doc


@settings(max_examples=60, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.binary(max_size=200))
def test_fuzz_loader_on_garbage_bytes(tmp_path, data):
    path = tmp_path / "garbage.json"
    path.write_bytes(data)
    with pytest.raises(ControllerFileError):
        read_json(path)


def _fxlms_controller(consistent: bool = True):
    """A 1-reference, 2-actuator FxLMS file: its frozen FIR is W (or, if not consistent, W halved)."""
    from avis_design.adaptive import fxlms

    fs = 2000.0
    rng = np.random.default_rng(4)
    fx = fxlms.FxLMS(1, 2, 2, n_w=4, n_v=16, mu_w=1e-3, mu_v=1e-2, aux_std=0.01)
    fx.W[...] = rng.standard_normal(fx.W.shape) * 0.1
    fx.V[...] = rng.standard_normal(fx.V.shape) * 0.01
    taps = fx.W[:, 0, :] * (1.0 if consistent else 0.5)  # F_m(k) = sum_j W[m, 0, j] u(k - j)
    A = np.eye(3, k=-1)
    B = np.eye(3, 1)
    sys = control.ss(A, B, taps[:, 1:], taps[:, :1], 1 / fs)
    section = {**fx.state_dict(), "kind": "fxlms", "fs_hz": fs, "reference_names": ["u_ref"],
               "error_names": ["a1", "a2"], "error_units": ["m/s^2", "m/s^2"], "actuator_names": ["F1", "F2"]}
    return Controller(sys, "fxlms", "test", (Signal("u_ref", "1"),), (Signal("F1", "N"), Signal("F2", "N")),
                      {}, adaptation=section), fs


@pytest.mark.parametrize("consistent", [True, False])
def test_verify_checks_the_adaptation_section_against_the_coefficients(tmp_path, consistent):
    ctrl, fs = _fxlms_controller(consistent)
    path = export.write_json(ctrl, tmp_path / "fx.json", fs_hz=fs)
    rep = verify(path, n_samples=600)
    steps = {name: (ok, detail) for name, ok, detail in rep.steps}
    assert steps["adaptation: frozen"][0] is consistent, steps["adaptation: frozen"][1]
    assert steps["adaptation: bounded"][0] is True
    assert rep.passed is consistent


def test_verify_without_adaptation_has_no_adaptation_steps(tmp_path):
    path = export.write_json(lead_lag(), tmp_path / "ll.json", fs_hz=10_000.0)
    assert not [name for name, _, _ in verify(path, n_samples=500).steps if name.startswith("adaptation")]
