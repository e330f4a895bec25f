"""On-line adaptation from the controller file (issue 7 item 5): the validated ``adaptation``
section, the Python runtime replaying feaf.adapt / fxlms.simulate, and the C runtime
avis_adaptive.h agreeing with Python."""

import json
import shutil
import subprocess
from pathlib import Path

import control
import numpy as np
import pytest

from avis_design import export, runtime
from avis_design.adaptive import feaf, fxlms
from avis_design.controller import Controller, Signal
from avis_design.export.jsonfile import ControllerFileError, payload_sha256
from avis_design.runtime.adaptive import AdaptationDiverged, FeAFRuntime, FxLMSRuntime

CC = shutil.which("gcc") or shutil.which("cc")
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler found: the C adaptation tests are skipped")
CFLAGS = ["-O2", "-std=c99", "-Wall", "-Werror", "-Wextra", "-pedantic"]


@pytest.fixture(scope="module")
def setup(stage_rig):
    return feaf.build_setup(stage_rig)


def _record(setup, law="nlms", duration_s=1.0, **kw):
    return feaf.adapt(setup, duration_s=duration_s, law=law, mu=0.02, seed=3, record=True, save_every=1, **kw)


@pytest.fixture(scope="module")
def nlms(setup):
    return _record(setup)


def _export(setup, run, out_dir, *, section=None, base="feaf_test", formats=("json", "h", "npz")):
    ctrl = feaf.converged_controller(setup, setup.W0, setup.wa0)
    ad = feaf.adaptation_section(setup, run, setup.W0, setup.wa0) if section is None else section
    ctrl = Controller(ctrl.sys, ctrl.kind, ctrl.rig, ctrl.inputs, ctrl.outputs, {}, adaptation=ad)
    return export.write(ctrl, out_dir, fs_hz=setup.fs_hz, formats=formats, basename=base)


@pytest.fixture(scope="module")
def exported(setup, nlms, tmp_path_factory):
    return _export(setup, nlms, tmp_path_factory.mktemp("feaf_file"))


@pytest.fixture(scope="module")
def tight(setup):
    """A run stopped by a tight divergence bound (1e-4 x |w0|), on the same data as ``nlms``."""
    run = feaf.adapt(setup, duration_s=1.0, mu=0.02, seed=3, divergence_factor=1e-4, on_divergence="stop")
    assert run.diverged and run.stopped_at > 2000
    return run


def rel(a, b):
    """Worst deviation relative to the largest |b| (whole array)."""
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))) / np.max(np.abs(b)))


def rel_each(a, b):
    """Worst deviation per weight, relative to that weight's largest |value| over the record
    (weights of very different size: the stage mass 0.15 kg next to k_a = 148 N/m)."""
    a, b = np.asarray(a), np.asarray(b)
    scale = np.max(np.abs(b), axis=0)
    used = scale > 0
    assert np.all(np.abs(a[:, ~used]) == 0)
    return float(np.max(np.abs(a - b)[:, used] / scale[used]))


# ---------------------------------------------------------------------------------------------
# Python runtime == simulation
# ---------------------------------------------------------------------------------------------
def test_feaf_runtime_replays_the_simulation(exported, nlms, setup):
    """The signals feaf.adapt's law saw, fed to the runtime loaded from the file: same weights."""
    rt = runtime.load(exported["json"])
    assert isinstance(rt, FeAFRuntime) and rt.file.format_version == 2
    assert rt.error_names == list(feaf.ERROR_INPUTS)
    rec = nlms.recorded
    _, hist = rt.run(rec["inputs"], rec["errors"], history=True)
    assert rel_each(hist["avis"], nlms.W_history) <= 1e-9
    assert rel_each(hist["stage"][:, 0, :], nlms.wa_history) <= 1e-9
    assert rel_each(np.r_[nlms.W_history, rt.weights["avis"][None]], np.r_[nlms.W_history, nlms.W_final[None]]) <= 1e-9
    # the adaptation really moved the weights: stage mass +5 % (seed-test mismatch), far above 1e-9
    assert nlms.wa_final[0] / setup.wa0[0] - 1 > 0.03


def test_recording_does_not_change_the_simulation(setup):
    rec, plain = (feaf.adapt(setup, duration_s=0.45, mu=0.02, seed=3, save_every=1, record=r) for r in (True, False))
    assert np.array_equal(plain.W_history, rec.W_history) and plain.recorded is None
    assert rec.recorded["inputs"].shape == (2250, 6) and rec.recorded["errors"].shape == (2250, 8)


@pytest.mark.parametrize("law, options", [("rls", {"lam": 0.9999, "p0": 1e-2}),
                                          pytest.param("kalman", {"q": 1e-5, "r": 1.0, "p0": 1e-2},
                                                       marks=pytest.mark.slow)])
def test_rls_and_kalman_replay(setup, tmp_path, law, options):
    run = _record(setup, law=law, duration_s=0.6, **options)
    rt = runtime.load(_export(setup, run, tmp_path, formats=("json",))["json"])
    _, hist = rt.run(run.recorded["inputs"], run.recorded["errors"], history=True)
    assert rt.law == law
    assert rel_each(hist["avis"], run.W_history) <= 1e-9 and rel_each(hist["stage"][:, 0, :], run.wa_history) <= 1e-9
    assert abs(run.wa_final[0] / setup.wa0[0] - 1) > 0.01  # it adapted


def test_frozen_adaptive_equals_the_fixed_filter(exported):
    """adapting=False: the basis filters x weights equal the file's fixed state space (Tustin)."""
    rt, fixed = runtime.load(exported["json"]), runtime.load(exported["json"], adaptive=False)
    rng = np.random.default_rng(1)
    U = np.column_stack([rng.standard_normal((3000, 3)) * 1e-2, rng.standard_normal((3000, 3)) * 1e-3])
    rt.adapting = False
    assert rel(rt.run(U), fixed.run(U)) <= 1e-10


def test_step_run_reset_and_no_update_without_error(exported, nlms):
    rt = runtime.load(exported["json"])
    U, E = nlms.recorded["inputs"][:2300], nlms.recorded["errors"][:2300]  # 300 adapted samples
    Y = rt.run(U, E)
    W_run = rt.weights["avis"].copy()
    assert rel(W_run, rt.section["groups"][0]["initial_weights"]) > 1e-9  # it adapted
    rt.reset()
    assert rel(rt.weights["avis"], rt.section["groups"][0]["initial_weights"]) < 1e-15
    Ys = np.array([rt.step(u, e) for u, e in zip(U, E)])
    assert np.array_equal(Ys, Y) and np.array_equal(rt.weights["avis"], W_run)
    w = rt.weights["avis"].copy()
    rt.step(U[0])  # no error inputs: output only
    assert np.array_equal(rt.weights["avis"], w)
    with pytest.raises(ValueError, match="6 inputs"):
        rt.step(np.zeros(5))
    with pytest.raises(ValueError, match="8 error inputs"):
        rt.step(U[0], np.zeros(3))


def test_divergence_stops_like_the_simulation(setup, exported, tmp_path, nlms, tight):
    """A tight divergence bound: the runtime stops on the same sample as feaf.adapt, weights finite."""
    run = tight
    path = _export(setup, run, tmp_path, formats=("json",))["json"]
    rt = runtime.load(path)
    with pytest.warns(RuntimeWarning, match="diverged at sample"):
        Y = rt.run(nlms.recorded["inputs"], nlms.recorded["errors"])
    assert rt.diverged_at == run.stopped_at and not rt.adapting
    assert np.isfinite(Y).all() and np.isfinite(rt.weights["avis"]).all()
    strict = runtime.load(path, on_divergence="raise")
    with pytest.raises(AdaptationDiverged, match="diverged at sample") as info:
        strict.run(nlms.recorded["inputs"], nlms.recorded["errors"])
    assert info.value.sample == run.stopped_at
    # a non-finite error input: stopped, nothing NaN
    rt = runtime.load(exported["json"])
    E = nlms.recorded["errors"][:2500].copy()
    E[2400, 0] = np.inf
    with pytest.warns(RuntimeWarning, match="not finite"):
        Y = rt.run(nlms.recorded["inputs"][:2500], E)
    assert rt.diverged_at == 2400 and np.isfinite(Y).all() and np.isfinite(rt.weights["avis"]).all()


# ---------------------------------------------------------------------------------------------
# file section: checksum, validation, other formats
# ---------------------------------------------------------------------------------------------
def _rewrite(path, tmp_path, mutate, resign=True, name="bad.json"):
    doc = json.loads(Path(path).read_text())
    mutate(doc)
    if resign:
        doc["sha256"] = payload_sha256(doc)
    out = tmp_path / name
    out.write_text(json.dumps(doc))
    return out


def test_adaptation_is_covered_by_the_checksum(exported, tmp_path):
    def tamper(d):
        d["adaptation"]["groups"][1]["mu"] = 0.5
    bad = _rewrite(exported["json"], tmp_path, tamper, resign=False)
    with pytest.raises(ControllerFileError, match="sha256.*checksum mismatch"):
        runtime.load(bad)


BAD = [
    ("adaptation.kind", lambda a: a.update(kind="lms9")),
    ("adaptation.law", lambda a: a.update(law="sign-sign")),
    ("adaptation.law", lambda a: a.pop("law")),
    ("adaptation.groups[0].mu", lambda a: a["groups"][0].update(mu=-0.1)),
    ("adaptation.groups[1].mu", lambda a: a["groups"][1].update(mu=0.0)),
    ("adaptation.groups[0].initial_weights", lambda a: a["groups"][0]["initial_weights"].pop()),
    ("adaptation.groups[1].basis_scale", lambda a: a["groups"][1]["basis_scale"].__setitem__(0, -1.0)),
    ("adaptation.groups[1].outputs", lambda a: a["groups"][1].update(outputs=[2])),
    ("adaptation.groups[0].basis[0]", lambda a: a["groups"][0]["basis"].__setitem__(0, 99)),
    ("adaptation.groups[0].error_sign", lambda a: a["groups"][0].update(error_sign=0.5)),
    ("adaptation.groups[0].regressor_filter.a[0]", lambda a: a["groups"][0]["regressor_filter"]["a"].__setitem__(0, 2.0)),
    ("adaptation.error_filter.B", lambda a: a["error_filter"]["B"].pop()),
    ("adaptation.basis_filter.D[0]", lambda a: a["basis_filter"]["D"][0].pop()),
    ("adaptation.error_units", lambda a: a["error_units"].pop()),
    ("adaptation.fs_hz", lambda a: a.update(fs_hz=1000.0)),
    ("adaptation.law_parameters.lam", lambda a: a["law_parameters"].update(lam=1.5)),
    ("adaptation.groups[0].adapt_mask", lambda a: a["groups"][0].update(adapt_mask=[[1, 0]])),
]


@pytest.mark.parametrize("field, mutate", BAD, ids=[f"{f}-{i}" for i, (f, _) in enumerate(BAD)])
def test_bad_sections_name_the_field(exported, tmp_path, field, mutate):
    with pytest.raises(ControllerFileError) as info:
        runtime.load(_rewrite(exported["json"], tmp_path, lambda doc: mutate(doc["adaptation"])))
    assert info.value.field == field, str(info.value)


@pytest.mark.parametrize("field, put", [
    ("adaptation.groups[0].initial_weights[1][2]", lambda a: a["groups"][0]["initial_weights"][1].__setitem__(2, "@X@")),
    ("adaptation.divergence_factor", lambda a: a.update(divergence_factor="@X@")),
    ("adaptation.error_filter.A[0][0]", lambda a: a["error_filter"]["A"][0].__setitem__(0, "@X@")),
])
def test_non_finite_numbers_name_the_field(exported, tmp_path, field, put):
    """JSON has no Infinity token; 1e400 parses to inf and must be caught by the field check."""
    path = _rewrite(exported["json"], tmp_path, lambda doc: put(doc["adaptation"]))
    path.write_text(path.read_text().replace('"@X@"', "1e400"))
    with pytest.raises(ControllerFileError, match="finite") as info:
        runtime.load(path)
    assert info.value.field == field


def test_version_1_file_cannot_carry_adaptation_and_old_files_load(exported, tmp_path):
    bad = _rewrite(exported["json"], tmp_path, lambda d: d.update(format_version=1))
    with pytest.raises(ControllerFileError, match="'adaptation'.*format_version 2"):
        runtime.load(bad)
    old = _rewrite(exported["json"], tmp_path, lambda d: (d.update(format_version=1), d.pop("adaptation")), name="old.json")
    rt = runtime.load(old)
    assert isinstance(rt, runtime.RuntimeController) and rt.file.adaptation is None


def test_writer_refuses_a_bad_section_before_writing(setup, nlms, tmp_path):
    sec = feaf.adaptation_section(setup, nlms)
    sec["groups"][0]["mu"] = -1.0
    with pytest.raises(ControllerFileError, match=r"adaptation\.groups\[0\]\.mu.*positive"):
        _export(setup, nlms, tmp_path, section=sec)
    assert not list(tmp_path.iterdir())


def test_npz_and_header_carry_the_adaptation(exported, setup):
    z = np.load(exported["npz"])
    assert str(z["adaptation_kind"]) == "feaf" and int(z["format_version"]) == 2
    np.testing.assert_array_equal(z["ad_loop0_initial_weights"], setup.W0)
    assert json.loads(str(z["adaptation_json"]))["groups"][1]["name"] == "stage"
    text = Path(exported["h"]).read_text()
    for macro in ("FEAF_TEST_AD_CONFIG", "FEAF_TEST_AD_WORK", "FEAF_TEST_AD_LOOP_W0", "FEAF_TEST_AD_KIND_FEAF 1",
                  "FEAF_TEST_FORMAT_VERSION 2"):
        assert macro in text


# ---------------------------------------------------------------------------------------------
# C runtime
# ---------------------------------------------------------------------------------------------
DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include "avis_adaptive.h"
#include "feaf_test.h"

/* stdin: n, then n samples of u (NU) and e (NE); stdout per sample: y_adaptive (NY), y_fixed (NY),
 * weights of every loop (NW, physical units, after the sample); the last line: diverged_at */
int main(int argc, char **argv)
{
    static double work[FEAF_TEST_AD_WORK], wss[2 * FEAF_TEST_NX + 2];
    avis_feaf_config_t cfg = FEAF_TEST_AD_CONFIG;
    avis_feaf_t s;
    avis_ss_t fixed;
    double u[FEAF_TEST_NU], e[FEAF_TEST_AD_NE], y[FEAF_TEST_NY], yf[FEAF_TEST_NY], w[FEAF_TEST_AD_NW];
    long n, k;
    int g, i, off;
    if (argc > 1) cfg.divergence_factor = atof(argv[1]); /* optional override of the file's bound */
    if (fread(&n, sizeof n, 1, stdin) != 1) return 2;
    if (avis_feaf_init(&s, &cfg, work) != AVIS_OK) return 3;
    if (avis_ss_init(&fixed, FEAF_TEST_NX, FEAF_TEST_NU, FEAF_TEST_NY, FEAF_TEST_A, FEAF_TEST_B, FEAF_TEST_C,
                     FEAF_TEST_D, wss) != AVIS_OK) return 4;
    for (k = 0; k < n; ++k) {
        if (fread(u, sizeof(double), FEAF_TEST_NU, stdin) != FEAF_TEST_NU) return 5;
        if (fread(e, sizeof(double), FEAF_TEST_AD_NE, stdin) != FEAF_TEST_AD_NE) return 5;
        avis_feaf_step(&s, u, e, y);
        avis_ss_step(&fixed, u, yf);
        for (g = 0, off = 0; g < FEAF_TEST_AD_NLOOPS; ++g) {
            avis_feaf_weights(&s, g, w + off);
            off += FEAF_TEST_AD_LOOP_NOUT[g] * FEAF_TEST_AD_LOOP_NBASIS[g];
        }
        fwrite(y, sizeof(double), FEAF_TEST_NY, stdout);
        fwrite(yf, sizeof(double), FEAF_TEST_NY, stdout);
        fwrite(w, sizeof(double), FEAF_TEST_AD_NW, stdout);
    }
    for (i = 0; i < 1; ++i) { double d = (double)s.diverged_at; fwrite(&d, sizeof d, 1, stdout); }
    return 0;
}
"""


def compile_driver(header: Path, workdir: Path) -> Path:
    shutil.copy(header, workdir / "feaf_test.h")
    shutil.copy(runtime.header_path(), workdir / "avis_runtime.h")
    shutil.copy(runtime.adaptive_header_path(), workdir / "avis_adaptive.h")
    (workdir / "driver.c").write_text(DRIVER)
    exe = workdir / "driver"
    proc = subprocess.run([CC, *CFLAGS, "-o", str(exe), "driver.c", "-lm"], cwd=workdir, capture_output=True, text=True)
    assert proc.returncode == 0, f"C compile failed:\n{proc.stderr}"
    return exe


@pytest.fixture(scope="module")
def feaf_exe(exported, tmp_path_factory):
    if CC is None:
        pytest.skip("no C compiler")
    return compile_driver(Path(exported["h"]), tmp_path_factory.mktemp("feaf_c"))


def run_c(exe, U, E, ny, nw, *args):
    n = U.shape[0]
    data = np.int64(n).tobytes() + np.ascontiguousarray(np.hstack([U, E]), dtype="<f8").tobytes()
    proc = subprocess.run([str(exe), *args], input=data, capture_output=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    out = np.frombuffer(proc.stdout, dtype="<f8")
    body = out[:-1].reshape(n, 2 * ny + nw)
    return body[:, :ny], body[:, ny:2 * ny], body[:, 2 * ny:], int(out[-1])


@needs_cc
def test_c_nlms_and_fixed_feedforward_equal_python(exported, nlms, feaf_exe):
    exe = feaf_exe
    rt = runtime.load(exported["json"])
    fixed = runtime.load(exported["json"], adaptive=False)
    U, E = nlms.recorded["inputs"], nlms.recorded["errors"]
    Yc, Yfc, Wc, div = run_c(exe, U, E, rt.noutputs, 30)
    Y, H = rt.run(U, E, history=True)  # weights before each sample's update; C prints them after
    W = np.hstack([H["avis"].reshape(len(U), -1), H["stage"].reshape(len(U), -1)])
    W = np.vstack([W[1:], np.r_[rt.weights["avis"].ravel(), rt.weights["stage"].ravel()]])
    assert div == -1
    assert rel(Yfc, fixed.run(U)) <= 1e-12  # the fixed feedforward (avis_ss_step)
    # The adaptation is a long recursion: perturbing Python's own inputs by 1 ulp moves its
    # weights by ~1e-11 after 1 s (measured: the floor-position weights, ~1e5 N/m, move fast
    # along weakly excited directions), so C (other summation order) cannot be closer than that.
    # Checked: 1e-12 over the first 100 adapted samples, and over the whole record within 3x
    # the 1-ulp sensitivity of the Python runtime itself.
    early = slice(0, 2100)  # warm-up (2000 samples) + 100 adapted samples
    assert rel(Wc[early, :27], W[early, :27]) <= 1e-12 and rel(Wc[early, 27:], W[early, 27:]) <= 1e-12
    assert rel(Yc[early], Y[early]) <= 1e-12
    rng = np.random.default_rng(0)
    _, H = rt.run(U * (1 + 1e-16 * rng.standard_normal(U.shape)), E * (1 + 1e-16 * rng.standard_normal(E.shape)),
                  history=True)
    ulp = rel(H["avis"][1:].reshape(len(U) - 1, -1), W[:-1, :27])
    dev = rel(Wc[:, :27], W[:, :27])
    assert dev <= max(3 * ulp, 1e-12) and dev <= 3e-11, (dev, ulp)
    assert rel(Wc[:, 27:], W[:, 27:]) <= 3e-11 and rel(Yc, Y) <= 3e-11
    assert Wc[-1, 27] / Wc[0, 27] - 1 > 0.03  # the stage mass weight adapted in C too


@needs_cc
def test_c_divergence_stops_on_the_same_sample(nlms, tight, feaf_exe):
    U, E = nlms.recorded["inputs"], nlms.recorded["errors"]
    _, _, Wc, div = run_c(feaf_exe, U, E, 4, 30, "1e-4")
    assert div == tight.stopped_at and np.isfinite(Wc).all()
    assert np.array_equal(Wc[div], Wc[-1])  # frozen after the stop


# ---------------------------------------------------------------------------------------------
# FxLMS
# ---------------------------------------------------------------------------------------------
def _fx_plant(rng, n_act=2, n_err=2, nx=4, fs=2000.0):
    A = np.diag(rng.uniform(0.3, 0.8, nx))
    return fxlms.DiscretePlant(A=A, Bu=rng.standard_normal((nx, n_act)) * 0.5, Bd=rng.standard_normal((nx, 1)),
                               C=rng.standard_normal((n_err, nx)), Du=np.zeros((n_err, n_act)),
                               Dd=rng.standard_normal((n_err, 1)) * 0.1, fs=fs, delay=1)


def test_fxlms_runtime_replays_simulate(tmp_path):
    rng = np.random.default_rng(4)
    plant = _fx_plant(rng)
    fx = fxlms.FxLMS(1, 2, 2, n_w=4, n_v=16, mu_w=0.01, mu_v=0.02, aux_std=0.1, seed=11)
    n = 3000
    t = np.arange(n) / plant.fs
    ref = np.sin(2 * np.pi * 50 * t)[:, None]
    section = {**fx.state_dict(), "kind": "fxlms", "fs_hz": plant.fs, "reference_names": ["u_ref"],
               "error_names": ["e1", "e2"], "error_units": ["m/s^2", "m/s^2"], "actuator_names": ["F1", "F2"]}
    ctrl = Controller(control.ss([], [], [], np.zeros((2, 1)), 1 / plant.fs), "fxlms", "test",
                      (Signal("u_ref", "m/s^2"),), (Signal("F1", "N"), Signal("F2", "N")), {}, adaptation=section)
    path = export.write_json(ctrl, tmp_path / "fx.json", fs_hz=plant.fs)
    res = fxlms.simulate(plant, fx, ref, ref, control_on=0)
    rt = runtime.load(path)
    assert isinstance(rt, FxLMSRuntime)
    A = np.array([rt.step(ref[k], res.e[k]) for k in range(n)])
    assert rel(A, res.a) <= 1e-12
    assert rel(rt.weights["W"], fx.W) <= 1e-12 and rel(rt.weights["V"], fx.V) <= 1e-12
    assert np.linalg.norm(fx.W) > 1e-3  # it adapted
    bad = _rewrite(path, tmp_path, lambda d: d["adaptation"].update(W=[[[0.0] * 4]]))
    with pytest.raises(ControllerFileError, match="'adaptation.W'"):
        runtime.load(bad)
    bad = _rewrite(path, tmp_path, lambda d: d["adaptation"].update(mu_w=-1.0))
    with pytest.raises(ControllerFileError, match="'adaptation.mu_w'"):
        runtime.load(bad)
    bad = _rewrite(path, tmp_path, lambda d: d["adaptation"].pop("n_v"))
    with pytest.raises(ControllerFileError, match="'adaptation.n_v'.*missing"):
        runtime.load(bad)


FX_DRIVER = r"""
#include <stdio.h>
#include "avis_adaptive.h"
#include "fx_test.h"

/* stdin: n, then per sample u (N_REF), e (N_ERR); stdout per sample: f (N_ACT), W (all), and last diverged_at */
int main(void)
{
    static double work[FX_TEST_AD_WORK];
    avis_fxlms_config_t cfg = FX_TEST_AD_CONFIG;
    avis_fxlms_t s;
    double u[FX_TEST_AD_N_REF], e[FX_TEST_AD_N_ERR], f[FX_TEST_AD_N_ACT], d;
    long n, k;
    if (fread(&n, sizeof n, 1, stdin) != 1) return 2;
    if (avis_fxlms_init(&s, &cfg, work) != AVIS_OK) return 3;
    for (k = 0; k < n; ++k) {
        if (fread(u, sizeof(double), FX_TEST_AD_N_REF, stdin) != FX_TEST_AD_N_REF) return 5;
        if (fread(e, sizeof(double), FX_TEST_AD_N_ERR, stdin) != FX_TEST_AD_N_ERR) return 5;
        avis_fxlms_step(&s, u, e, f);
        fwrite(f, sizeof(double), FX_TEST_AD_N_ACT, stdout);
        fwrite(s.W, sizeof(double), FX_TEST_AD_N_ACT * FX_TEST_AD_N_REF * FX_TEST_AD_N_W, stdout);
    }
    d = (double)s.diverged_at;
    fwrite(&d, sizeof d, 1, stdout);
    return 0;
}
"""


@needs_cc
@pytest.mark.parametrize("leak", [0.0, 1e-4])
def test_c_fxlms_fixed_model_equals_python(tmp_path, leak):
    """FxLMS with a fixed secondary-path model (no probe, V given): C == Python runtime."""
    rng = np.random.default_rng(5)
    plant = _fx_plant(rng)
    # plain LMS steps: the normalised step of fxlms.FxLMS.update tracks the filtered-reference
    # power with `old = gh[..., -1].reshape(-1)`, a view that the history shift overwrites (power
    # over n_w - 1 taps; reported); avis_fxlms_step uses all n_w taps, so they differ there
    fx = fxlms.FxLMS(1, 2, 2, n_w=6, n_v=12, mu_w=0.002, mu_v=0.0, aux_std=0.0, seed=1, leak=leak, normalized=False)
    # the (already identified) model: the plant's impulse response, one-sample delay
    for j in range(2, 12):
        fx.V[:, :, j] = plant.C @ np.linalg.matrix_power(plant.A, j - 2) @ plant.Bu
    section = {**fx.state_dict(), "kind": "fxlms", "fs_hz": plant.fs, "reference_names": ["u_ref"],
               "error_names": ["e1", "e2"], "error_units": ["m/s^2", "m/s^2"], "actuator_names": ["F1", "F2"]}
    ctrl = Controller(control.ss([], [], [], np.zeros((2, 1)), 1 / plant.fs), "fxlms", "test",
                      (Signal("u_ref", "m/s^2"),), (Signal("F1", "N"), Signal("F2", "N")), {}, adaptation=section)
    paths = export.write(ctrl, tmp_path, fs_hz=plant.fs, formats=("json", "h"), basename="fx_test")
    n = 4000
    ref = np.sin(2 * np.pi * 50 * np.arange(n) / plant.fs)[:, None] + 0.1 * rng.standard_normal((n, 1))
    res = fxlms.simulate(plant, fx, ref, ref, control_on=0)
    assert "FX_TEST_AD_C_SUPPORTED 1" in Path(paths["h"]).read_text()
    (tmp_path / "c").mkdir()
    shutil.copy(paths["h"], tmp_path / "c" / "fx_test.h")
    shutil.copy(runtime.header_path(), tmp_path / "c" / "avis_runtime.h")
    shutil.copy(runtime.adaptive_header_path(), tmp_path / "c" / "avis_adaptive.h")
    (tmp_path / "c" / "driver.c").write_text(FX_DRIVER)
    proc = subprocess.run([CC, *CFLAGS, "-o", "driver", "driver.c", "-lm"], cwd=tmp_path / "c", capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    data = np.int64(n).tobytes() + np.ascontiguousarray(np.hstack([ref, res.e]), dtype="<f8").tobytes()
    out = subprocess.run([str(tmp_path / "c" / "driver")], input=data, capture_output=True, timeout=60)
    assert out.returncode == 0
    vals = np.frombuffer(out.stdout, dtype="<f8")
    body = vals[:-1].reshape(n, 2 + 12)
    rt = runtime.load(paths["json"])
    F, W = np.zeros((n, 2)), np.zeros((n, 12))
    for k in range(n):
        F[k] = rt.step(ref[k], res.e[k])
        W[k] = rt.weights["W"].ravel()
    assert int(vals[-1]) == -1
    assert rel(F, res.a) <= 1e-12 and rel(W[-1], fx.W.ravel()) <= 1e-12  # Python runtime == simulate
    assert rel(body[:, :2], F) <= 1e-12 and rel(body[:, 2:], W) <= 1e-12  # C == Python
    assert np.linalg.norm(W[-1]) > 1e-2  # it adapted


def test_export_at_another_rate_omits_the_section_and_says_so(setup, nlms, tmp_path):
    ctrl = feaf.converged_controller(setup, setup.W0, setup.wa0)
    ctrl = Controller(ctrl.sys, ctrl.kind, ctrl.rig, ctrl.inputs, ctrl.outputs, {},
                      adaptation=feaf.adaptation_section(setup, nlms))
    with pytest.warns(UserWarning, match="adaptation section not written.*5000 Hz.*10000 Hz"):
        path = export.write_json(ctrl, tmp_path / "f.json", fs_hz=10_000.0)
    doc = json.loads(path.read_text())
    assert "adaptation" not in doc and doc["format_version"] == 1
    assert any("adaptation section not written" in w for w in doc["checks"]["warnings"])
    assert isinstance(runtime.load(path), runtime.RuntimeController)
