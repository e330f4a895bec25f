"""On-line adaptation from the controller file: the validated ``adaptation``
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
from avis_design.adaptive import feaf, fxlms, probe_noise
from avis_design.controller import Controller, Signal
from avis_design.export.jsonfile import ControllerFileError, payload_sha256
from avis_design.runtime.adaptive import AdaptationDiverged, FeAFRuntime, FxLMSRuntime, fxlms_ident_header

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
 * weights of every loop (NW, physical units, after the sample); the last line: diverged_at.
 * -DPACKED: the packed fast path (avis_feaf_init_packed, work sized from the header's macros) */
int main(int argc, char **argv)
{
#ifdef PACKED
    static double work[AVIS_FEAF_PACKED_WORK(FEAF_TEST)];
#else
    static double work[FEAF_TEST_AD_WORK];
#endif
    static double wss[2 * FEAF_TEST_NX + 2];
    avis_feaf_config_t cfg = FEAF_TEST_AD_CONFIG;
    avis_feaf_t s;
    avis_ss_t fixed;
    double u[FEAF_TEST_NU], e[FEAF_TEST_AD_NE], y[FEAF_TEST_NY], yf[FEAF_TEST_NY], w[FEAF_TEST_AD_NW];
    long n, k;
    int g, i, off;
    if (argc > 1) cfg.divergence_factor = atof(argv[1]); /* optional override of the file's bound */
    if (fread(&n, sizeof n, 1, stdin) != 1) return 2;
#ifdef PACKED
    if ((long)(sizeof work / sizeof work[0]) < avis_feaf_packed_work_size(&cfg)) return 6;
    if (avis_feaf_init_packed(&s, &cfg, work, avis_feaf_packed_work_size(&cfg) - 1) != AVIS_EINVAL) return 7;
    if (avis_feaf_init_packed(&s, &cfg, work, (long)(sizeof work / sizeof work[0])) != AVIS_OK) return 3;
#else
    if (avis_feaf_init(&s, &cfg, work) != AVIS_OK) return 3;
#endif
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


def compile_driver(header: Path, workdir: Path, extra=()) -> Path:
    shutil.copy(header, workdir / "feaf_test.h")
    shutil.copy(runtime.header_path(), workdir / "avis_runtime.h")
    shutil.copy(runtime.adaptive_header_path(), workdir / "avis_adaptive.h")
    (workdir / "driver.c").write_text(DRIVER)
    exe = workdir / "driver"
    proc = subprocess.run([CC, *CFLAGS, *extra, "-o", str(exe), "driver.c", "-lm"], cwd=workdir, capture_output=True,
                          text=True)
    assert proc.returncode == 0, f"C compile failed:\n{proc.stderr}"
    return exe


@pytest.fixture(scope="module", params=["rows", "packed"])
def feaf_exe(request, exported, tmp_path_factory):
    """The C driver on avis_feaf_init (rows) and on the packed fast path avis_feaf_init_packed."""
    if CC is None:
        pytest.skip("no C compiler")
    extra = ["-DPACKED"] if request.param == "packed" else []
    return compile_driver(Path(exported["h"]), tmp_path_factory.mktemp(f"feaf_c_{request.param}"), extra)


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
    for field, change in [("adaptation.probe_state", lambda a: a.update(probe_state="0x12")),
                          ("adaptation.probe_state", lambda a: a.update(probe_state=12)),
                          ("adaptation.seed", lambda a: a.update(seed=-1)),
                          ("adaptation.n_h", lambda a: a.update(n_h=17, H=[[[0.0] * 17]] * 2))]:
        with pytest.raises(ControllerFileError) as info:
            runtime.load(_rewrite(path, tmp_path, lambda d: change(d["adaptation"])))
        assert info.value.field == field, str(info.value)
    # the file's probe position: the runtime starts there, reset() returns there, a file without it
    # (written before probe_state existed) restarts the probe from seed
    assert rt.probe_state != probe_noise.seed_state(11)  # the simulation's draws moved it on
    rt.reset()
    assert rt.probe_state == probe_noise.state_from_hex(section["probe_state"]) == probe_noise.seed_state(11)
    old_file = runtime.load(_rewrite(path, tmp_path, lambda d: d["adaptation"].pop("probe_state"), name="old.json"))
    assert old_file.probe_state == probe_noise.seed_state(11)
    assert np.array_equal([old_file.step(ref[k], res.e[k]) for k in range(50)], A[:50])


FX_DRIVER = r"""
#include <stdio.h>
#include "avis_adaptive.h"
#include "fx_test.h"

/* stdin: n, then per sample u (N_REF), e (N_ERR); stdout per sample: f (N_ACT), W (all), and last diverged_at;
 * -DPACKED: the packed fast path (avis_fxlms_init_packed, work sized from the header's macros) */
int main(void)
{
#ifdef PACKED
    static double work[AVIS_FXLMS_PACKED_WORK(FX_TEST)];
#else
    static double work[FX_TEST_AD_WORK];
#endif
    avis_fxlms_config_t cfg = FX_TEST_AD_CONFIG;
    avis_fxlms_t s;
    double u[FX_TEST_AD_N_REF], e[FX_TEST_AD_N_ERR], f[FX_TEST_AD_N_ACT], d;
    long n, k;
    if (fread(&n, sizeof n, 1, stdin) != 1) return 2;
#ifdef PACKED
    if ((long)(sizeof work / sizeof work[0]) != avis_fxlms_packed_work_size(&cfg)) return 6;
    if (avis_fxlms_init_packed(&s, &cfg, work, avis_fxlms_packed_work_size(&cfg) - 1) != AVIS_EINVAL) return 7;
    if (avis_fxlms_init_packed(&s, &cfg, work, (long)(sizeof work / sizeof work[0])) != AVIS_OK) return 3;
#else
    if (avis_fxlms_init(&s, &cfg, work) != AVIS_OK) return 3;
#endif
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
@pytest.mark.parametrize("path", ["plain", "packed"])
@pytest.mark.parametrize("leak", [0.0, 1e-4])
def test_c_fxlms_fixed_model_equals_python(tmp_path, leak, path):
    """FxLMS with a fixed secondary-path model (no probe, V given): C == Python runtime, on
    avis_fxlms_init and on the packed fast path avis_fxlms_init_packed (its u and g rings wrap
    around many times in the 4000 samples)."""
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
    extra = ["-DPACKED"] if path == "packed" else []
    proc = subprocess.run([CC, *CFLAGS, *extra, "-o", "driver", "driver.c", "-lm"], cwd=tmp_path / "c", capture_output=True,
                          text=True)
    assert proc.returncode == 0, proc.stderr
    data = np.int64(n).tobytes() + np.ascontiguousarray(np.hstack([ref, res.e]), dtype="<f8").tobytes()
    out = subprocess.run([str(tmp_path / "c" / "driver")], input=data, capture_output=True, timeout=60)
    assert out.returncode == 0, out.returncode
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
    # a non-finite error sample: both discard that update and stop there, the weights frozen
    E = res.e.copy()
    E[2500, 1] = np.inf
    data = np.int64(n).tobytes() + np.ascontiguousarray(np.hstack([ref, E]), dtype="<f8").tobytes()
    out = subprocess.run([str(tmp_path / "c" / "driver")], input=data, capture_output=True, timeout=60)
    assert out.returncode == 0, out.returncode
    vals = np.frombuffer(out.stdout, dtype="<f8")
    Wc = vals[:-1].reshape(n, 2 + 12)[:, 2:]
    rt = runtime.load(paths["json"])
    with pytest.warns(RuntimeWarning, match="diverged at sample 2500"):
        for k in range(n):
            rt.step(ref[k], E[k])
    assert int(vals[-1]) == rt.diverged_at == 2500
    assert np.array_equal(Wc[2500], Wc[2499]) and np.array_equal(Wc[-1], Wc[2499]) and np.isfinite(Wc).all()
    assert rel(Wc[-1], rt.weights["W"].ravel()) <= 1e-12


# FX_DRIVER with a flag per sample (1: with e, 0: without): stdin n, then flag, u, e per sample
FX_FLAG_DRIVER = FX_DRIVER.replace(
    "        if (fread(u, sizeof(double), FX_TEST_AD_N_REF, stdin) != FX_TEST_AD_N_REF) return 5;",
    "        double flag;\n"
    "        if (fread(&flag, sizeof flag, 1, stdin) != 1) return 5;\n"
    "        if (fread(u, sizeof(double), FX_TEST_AD_N_REF, stdin) != FX_TEST_AD_N_REF) return 5;").replace(
    "avis_fxlms_step(&s, u, e, f);", "avis_fxlms_step(&s, u, flag != 0.0 ? e : NULL, f);")


@needs_cc
@pytest.mark.parametrize("n_v, every_build", [(13, False), pytest.param(12, True, marks=pytest.mark.slow),
                                              pytest.param(1, True, marks=pytest.mark.slow)])
def test_c_fxlms_fixed_model_packed_with_gaps_in_every_build(tmp_path, n_v, every_build):
    """The packed fixed-model path computes g in two halves of the taps, each for two samples:
    samples without e (no g, the pending half dropped) scattered through the record, n_v even,
    odd and 1: C == Python runtime (1e-12), the plain path likewise, and the packed path gives the
    same bits in every build (2, 4, 8 lanes, no vectors, native; tests/c_builds.py; the default
    run: the ISA build and the plain-C99 one)."""
    from c_builds import BUILDS, build_all

    assert FX_FLAG_DRIVER.count("flag") >= 3
    rng = np.random.default_rng(8)
    plant = _fx_plant(rng)
    fx = fxlms.FxLMS(1, 2, 2, n_w=6, n_v=n_v, mu_w=0.002, mu_v=0.0, aux_std=0.0, seed=1, normalized=False)
    fx.V[...] = 0.3 * rng.standard_normal(fx.V.shape)
    section = {**fx.state_dict(), "kind": "fxlms", "fs_hz": plant.fs, "reference_names": ["u_ref"],
               "error_names": ["e1", "e2"], "error_units": ["m/s^2", "m/s^2"], "actuator_names": ["F1", "F2"]}
    ctrl = Controller(control.ss([], [], [], np.zeros((2, 1)), 1 / plant.fs), "fxlms", "test",
                      (Signal("u_ref", "m/s^2"),), (Signal("F1", "N"), Signal("F2", "N")), {}, adaptation=section)
    paths = export.write(ctrl, tmp_path, fs_hz=plant.fs, formats=("json", "h"), basename="fx_test")
    n = 1500
    ref = np.sin(2 * np.pi * 50 * np.arange(n) / plant.fs)[:, None] + 0.1 * rng.standard_normal((n, 1))
    E = rng.standard_normal((n, 2))
    flags = (rng.random(n) > 0.25).astype(float)
    header = tmp_path / "fx_test_copy.h"
    shutil.copy(paths["h"], header)
    source = FX_FLAG_DRIVER.replace('#include "fx_test.h"', f'#include "{header}"')
    (tmp_path / "packed").mkdir()
    (tmp_path / "plain").mkdir()
    saved = dict(BUILDS)
    if not every_build:
        for key in set(BUILDS) - {"isa", "novec"}:
            del BUILDS[key]
    try:
        packed = build_all(tmp_path / "packed", "#define PACKED 1\n" + source, adaptive=True, libs=["-lm"])
        plain = build_all(tmp_path / "plain", source, adaptive=True, libs=["-lm"])
    finally:
        BUILDS.clear()
        BUILDS.update(saved)
    data = np.int64(n).tobytes() + np.ascontiguousarray(np.hstack([flags[:, None], ref, E]), dtype="<f8").tobytes()

    def run(exe):
        out = subprocess.run([str(exe)], input=data, capture_output=True, timeout=60)
        assert out.returncode == 0, out.returncode
        vals = np.frombuffer(out.stdout, dtype="<f8")
        assert int(vals[-1]) == -1
        return vals[:-1].reshape(n, 2 + fx.W.size)

    outs = {key: run(exe) for key, exe in packed.items()}
    rt = runtime.load(paths["json"])
    F, W = np.zeros((n, 2)), np.zeros((n, fx.W.size))
    for k in range(n):
        F[k] = rt.step(ref[k], E[k] if flags[k] else None)
        W[k] = rt.weights["W"].ravel()
    body = outs["novec"]
    for key, b in outs.items():
        assert b.tobytes() == body.tobytes(), key
    assert rel(body[:, :2], F) <= 1e-12 and rel(body[:, 2:], W) <= 1e-12
    assert rel(W[-1], W[0]) > 1e-3  # it adapted
    pl = run(plain["isa"])
    assert rel(pl[:, :2], F) <= 1e-12 and rel(pl[:, 2:], W) <= 1e-12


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


# ---------------------------------------------------------------------------------------------
# FxLMS with on-line secondary-path identification in C (probe noise, V and H adapted)
# ---------------------------------------------------------------------------------------------
FX_ID_DRIVER = r"""
#include <stdio.h>
#include "avis_adaptive.h"
#include "fx_id.h"

#define NW_ (FX_ID_AD_N_ACT * FX_ID_AD_N_REF * FX_ID_AD_N_W)
#define NV_ (FX_ID_AD_N_ERR * FX_ID_AD_N_ACT * FX_ID_AD_N_V)
#define NH_ (FX_ID_AD_N_ERR * FX_ID_AD_N_REF * FX_ID_AD_N_H + 1)

/* stdin: n, then per sample: flag (1: with e, 0: without), u (N_REF), e (N_ERR);
 * stdout per sample: f (N_ACT), W, V, H (after the sample); then diverged_at, the probe state (2 x 32 bits) */
int main(void)
{
    static double work[FX_ID_AD_IDENT_WORK];
    avis_fxlms_config_t cfg = FX_ID_AD_CONFIG;
    avis_fxlms_ident_config_t id = FX_ID_AD_IDENT_CONFIG;
    avis_fxlms_t s;
    double flag, u[FX_ID_AD_N_REF], e[FX_ID_AD_N_ERR], f[FX_ID_AD_N_ACT], d, h[NH_];
    long n, k;
    int i;
    if (avis_fxlms_ident_work_size(&cfg, &id) != FX_ID_AD_IDENT_WORK) return 6;
    if (fread(&n, sizeof n, 1, stdin) != 1) return 2;
    if (avis_fxlms_init_ident(&s, &cfg, &id, work) != AVIS_OK) return 3;
    for (k = 0; k < n; ++k) {
        if (fread(&flag, sizeof flag, 1, stdin) != 1) return 5;
        if (fread(u, sizeof(double), FX_ID_AD_N_REF, stdin) != FX_ID_AD_N_REF) return 5;
        if (fread(e, sizeof(double), FX_ID_AD_N_ERR, stdin) != FX_ID_AD_N_ERR) return 5;
        avis_fxlms_step(&s, u, flag != 0.0 ? e : NULL, f);
        for (i = 0; i < NH_ - 1; ++i) h[i] = s.H[i];
        h[NH_ - 1] = 0.0;
        fwrite(f, sizeof(double), FX_ID_AD_N_ACT, stdout);
        fwrite(s.W, sizeof(double), NW_, stdout);
        fwrite(s.V, sizeof(double), NV_, stdout);
        fwrite(h, sizeof(double), NH_, stdout);
    }
    d = (double)s.diverged_at;
    fwrite(&d, sizeof d, 1, stdout);
    d = (double)(s.probe >> 32);
    fwrite(&d, sizeof d, 1, stdout);
    d = (double)(s.probe & 0xffffffffu);
    fwrite(&d, sizeof d, 1, stdout);
    return 0;
}
"""


def _fx_id_case(tmp_path, *, n_act=2, n_err=2, n_w=4, n_v=16, n_h=2, normalized=True, remove_aux=True, leak=0.0,
                seed=11, n=2000):
    """An identifying FxLMS on a random plant: V identified first (control off, as the seed does), then
    that state exported; simulate from it (the error record) and build the C driver."""
    rng = np.random.default_rng(6)
    plant = _fx_plant(rng, n_act=n_act, n_err=n_err)
    mu = dict(mu_w=0.05, mu_v=0.05, mu_h=0.05) if normalized else dict(mu_w=1e-3, mu_v=0.1, mu_h=0.01)
    fx = fxlms.FxLMS(1, n_act, n_err, n_w=n_w, n_v=n_v, aux_std=0.1, seed=seed, n_h=n_h, normalized=normalized,
                     remove_aux=remove_aux, leak=leak, **mu)
    t = np.arange(n) / plant.fs
    ref = (np.sin(2 * np.pi * 50 * t) + 0.2 * np.sin(2 * np.pi * 170 * t))[:, None]
    fxlms.simulate(plant, fx, ref, 0.1 * ref, control_on=n)  # identification only
    fx.adapting = True  # the exported filter adapts W from zero and keeps identifying V
    section = {**fx.state_dict(), "kind": "fxlms", "fs_hz": plant.fs, "reference_names": ["u_ref"],
               "error_names": [f"e{i}" for i in range(n_err)], "error_units": ["m/s^2"] * n_err,
               "actuator_names": [f"F{i}" for i in range(n_act)]}
    ctrl = Controller(control.ss([], [], [], np.zeros((n_act, 1)), 1 / plant.fs), "fxlms", "test",
                      (Signal("u_ref", "m/s^2"),), tuple(Signal(f"F{i}", "N") for i in range(n_act)), {},
                      adaptation=section)
    paths = export.write(ctrl, tmp_path, fs_hz=plant.fs, formats=("json", "h"), basename="fx_id")
    fx = fxlms.FxLMS.from_state_dict(section)
    res = fxlms.simulate(plant, fx, ref, 0.1 * ref, control_on=0)
    d = tmp_path / "c"
    d.mkdir()
    shutil.copy(paths["h"], d / "fx_id.h")
    stored = json.loads(Path(paths["json"]).read_text())["adaptation"]
    header = Path(paths["h"]).read_text()  # the exporter carries the identification tables itself
    assert "#define FX_ID_AD_C_SUPPORTED 1" in header and "#define FX_ID_AD_IDENTIFYING 1" in header
    assert fxlms_ident_header(stored, "fx_id_ad") in header
    shutil.copy(runtime.header_path(), d / "avis_runtime.h")
    shutil.copy(runtime.adaptive_header_path(), d / "avis_adaptive.h")
    (d / "driver.c").write_text(FX_ID_DRIVER)
    proc = subprocess.run([CC, *CFLAGS, "-o", "driver", "driver.c", "-lm"], cwd=d, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    h = np.zeros(fx.V.shape)  # the true secondary path: one-sample delay, then C A^(j-2) Bu
    for j in range(2, fx.n_v):
        h[:, :, j] = plant.C @ np.linalg.matrix_power(plant.A, j - 2) @ plant.Bu
    res.true_V = h
    return paths["json"], d / "driver", fx, ref, res


def _run_fx_c(exe, ref, E, flags, sizes):
    n = ref.shape[0]
    rows = np.hstack([flags[:, None], ref, E])
    out = subprocess.run([str(exe)], input=np.int64(n).tobytes() + np.ascontiguousarray(rows, "<f8").tobytes(),
                         capture_output=True, timeout=60)
    assert out.returncode == 0, out.returncode
    vals = np.frombuffer(out.stdout, dtype="<f8")
    body = vals[:-3].reshape(n, sum(sizes))
    cuts = np.cumsum(sizes)[:-1]
    F, W, V, H = np.split(body, cuts, axis=1)
    return F, W, V, H[:, :-1], int(vals[-3]), (int(vals[-2]) << 32) | int(vals[-1])


def _run_fx_py(path, ref, E, flags, perturb=0.0):
    rt = runtime.load(path)
    rng = np.random.default_rng(0)
    if perturb:
        ref = ref * (1 + perturb * rng.standard_normal(ref.shape))
        E = E * (1 + perturb * rng.standard_normal(E.shape))
    F, W, V, H = [], [], [], []
    for k in range(ref.shape[0]):
        F.append(rt.step(ref[k], E[k] if flags[k] else None))
        w = rt.weights
        W.append(w["W"].ravel()), V.append(w["V"].ravel()), H.append(w["H"].ravel())
    return np.array(F), np.array(W), np.array(V), np.array(H), rt


@needs_cc
@pytest.mark.parametrize("case", [
    dict(n_h=2),
    dict(n_h=0, leak=1e-4),
    dict(n_h=3, normalized=False, remove_aux=False),
    dict(n_act=6, n_err=6, n_w=8, n_v=32, n_h=2, n=6000),
], ids=["2x2-nh2", "2x2-nh0-leak", "2x2-plain-lms-raw-error", "6x6-nh2"])
def test_c_fxlms_identifying_equals_python(tmp_path, case):
    """C avis_fxlms_step (probe, V and H identified on line) == the Python runtime: 1e-12 over the
    first 100 samples, over the whole record within 3x the Python runtime's own sensitivity to
    1-ulp input perturbations (and <= 1e-10); the last 50 samples without error (no probe, no update;
    at the end, so that the probe in the recorded error stays aligned with the runtime's)."""
    path, exe, fx, ref, res = _fx_id_case(tmp_path, **case)
    n, M = ref.shape[0], fx.n_act
    flags = np.ones(n)
    flags[-50:] = 0.0
    sizes = [M, fx.W.size, fx.V.size, fx.H.size + 1]
    Fc, Wc, Vc, Hc, div, state = _run_fx_c(exe, ref, res.e, flags, sizes)
    F, W, V, H, rt = _run_fx_py(path, ref, res.e, flags)
    assert div == -1 and rt.diverged_at is None
    assert state == rt.probe_state  # the same number of probe draws (none without e)
    early = slice(0, 100)
    for c_, p_ in ((Fc, F), (Wc, W), (Vc, V)):
        assert rel(c_[early], p_[early]) <= 1e-12
    if fx.n_h:
        assert rel(Hc[early], H[early]) <= 1e-12
    F1, W1, V1, _, _ = _run_fx_py(path, ref, res.e, flags, perturb=1e-16)
    for c_, p_, p1 in ((Fc, F, F1), (Wc, W, W1), (Vc, V, V1)):
        ulp, dev = rel(p1, p_), rel(c_, p_)
        assert dev <= max(3 * ulp, 1e-12) and dev <= 1e-10, (dev, ulp)
    # the run is meaningful: V (identified from the probe) is the plant's impulse response, it kept
    # adapting in the record, W adapted from zero
    V0 = np.array(rt.section["V"]).ravel()
    if fx.normalized:
        assert np.linalg.norm(V[-1] - res.true_V.ravel()) < 0.15 * np.linalg.norm(res.true_V)
    assert np.linalg.norm(V[-1] - V0) > 1e-3 * np.linalg.norm(V0) and np.linalg.norm(W[-1]) > 1e-2
    assert np.array_equal(W[-1], W[-51]) and np.array_equal(V[-1], V[-51])  # no update without e
    assert np.array_equal(F[-50:], np.array([rt.filter.W[:, 0, :] @ ref[k - np.arange(fx.n_w), 0]
                                             for k in range(n - 50, n)]))  # and no probe: the frozen FIR
    # and the Python runtime replays the simulation up to there (same probe)
    assert rel(F[:-50], res.a[:-50]) <= 1e-12


@needs_cc
def test_c_fxlms_identifying_divergence_stops_like_python(tmp_path):
    """A non-finite error sample: C and the Python runtime discard that update (W, V, H) and stop there."""
    path, exe, fx, ref, res = _fx_id_case(tmp_path, n=800)
    E = res.e.copy()
    E[500, 1] = np.inf
    flags = np.ones(len(ref))
    Fc, Wc, Vc, Hc, div, _ = _run_fx_c(exe, ref, E, flags, [fx.n_act, fx.W.size, fx.V.size, fx.H.size + 1])
    with pytest.warns(RuntimeWarning, match="diverged at sample 500"):
        F, W, V, H, rt = _run_fx_py(path, ref, E, flags)
    assert div == rt.diverged_at == 500 and not rt.adapting
    for c_, p_ in ((Wc, W), (Vc, V), (Hc, H)):
        assert np.array_equal(c_[500], c_[499]) and np.array_equal(p_[500], p_[499])  # the update was discarded
        assert np.array_equal(c_[-1], c_[499]) and np.isfinite(c_).all()  # frozen after the stop
        assert rel(c_[:500], p_[:500]) <= 1e-10
    assert np.isfinite(Fc).all() and rel(Fc, F) <= 1e-10


# the same driver on the packed identifying path (work from the header's macros, too small refused)
FX_ID_PACKED_DRIVER = FX_ID_DRIVER.replace(
    "static double work[FX_ID_AD_IDENT_WORK];", "static double work[AVIS_FXLMS_IDENT_PACKED_WORK(FX_ID)];").replace(
    "if (avis_fxlms_init_ident(&s, &cfg, &id, work) != AVIS_OK) return 3;",
    "if ((long)(sizeof work / sizeof work[0]) != avis_fxlms_ident_packed_work_size(&cfg, &id)) return 7;\n"
    "    if (avis_fxlms_init_ident_packed(&s, &cfg, &id, work, avis_fxlms_ident_packed_work_size(&cfg, &id) - 1)\n"
    "        != AVIS_EINVAL) return 8;\n"
    "    if (avis_fxlms_init_ident_packed(&s, &cfg, &id, work, (long)(sizeof work / sizeof work[0])) != AVIS_OK)\n"
    "        return 3;").replace(
    "fwrite(s.V, sizeof(double), NV_, stdout);",
    "avis_fxlms_model(&s, vm);\n        fwrite(vm, sizeof(double), NV_, stdout);").replace(
    "double flag,", "double vm[NV_], flag,")


def _fx_id_packed_exe(d, extra=(), name="driver_packed"):
    """The packed identifying driver, built next to the plain one of :func:`_fx_id_case`."""
    assert FX_ID_PACKED_DRIVER.count("avis_fxlms_init_ident_packed") == 2 and "avis_fxlms_model" in FX_ID_PACKED_DRIVER
    (d / f"{name}.c").write_text(FX_ID_PACKED_DRIVER)
    proc = subprocess.run([CC, *CFLAGS, *extra, "-o", name, f"{name}.c", "-lm"], cwd=d, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return d / name


@needs_cc
@pytest.mark.parametrize("case", [
    pytest.param(dict(n_h=2, n=1500), marks=pytest.mark.slow),  # the default set-up: also the divergence test's
    dict(n_h=3, normalized=False, remove_aux=False, leak=1e-4, n=1500),
    dict(n_act=6, n_err=6, n_w=8, n_v=32, n_h=2, n=1500),
    dict(n_h=2, n_v=20, n=1500),
], ids=["2x2-nh2", "2x2-plain-lms-raw-error-leak", "6x6-nh2", "2x2-nv20"])
def test_c_fxlms_identifying_packed_equals_plain(tmp_path, case):
    """avis_fxlms_init_ident_packed: the same bits as avis_fxlms_init_ident when n_v is a multiple
    of 16 (rings, one pass over V, double-buffered model: the same operations), else within the
    agreement tolerances of the plain path against Python (1e-12 over the first 100 samples, <= 3x
    Python's 1-ulp sensitivity over the record); the same probe draws, no update without e."""
    path, exe, fx, ref, res = _fx_id_case(tmp_path, **case)
    exe_p = _fx_id_packed_exe(exe.parent)
    n = ref.shape[0]
    flags = np.ones(n)
    flags[-50:] = 0.0
    sizes = [fx.n_act, fx.W.size, fx.V.size, fx.H.size + 1]
    plain, packed = _run_fx_c(exe, ref, res.e, flags, sizes), _run_fx_c(exe_p, ref, res.e, flags, sizes)
    assert packed[4] == plain[4] == -1 and packed[5] == plain[5]  # no divergence, the same probe position
    if fx.n_v % 16 == 0:
        for a, b in zip(packed[:4], plain[:4]):
            assert a.tobytes() == b.tobytes()
    else:
        F, W, V, H, _ = _run_fx_py(path, ref, res.e, flags)
        F1, W1, V1, _, _ = _run_fx_py(path, ref, res.e, flags, perturb=1e-16)
        for c_, p_, p1 in zip(packed[:3], (F, W, V), (F1, W1, V1)):
            assert rel(c_[:100], p_[:100]) <= 1e-12
            dev, ulp = rel(c_, p_), rel(p1, p_)
            assert dev <= max(3 * ulp, 1e-12) and dev <= 1e-10, (dev, ulp)
        assert rel(packed[3][:100], H[:100]) <= 1e-12
        assert rel(packed[2][-1], plain[2][-1]) > 0.0  # the order of eps differs: not the same bits here
    Vc = packed[2]
    assert rel(Vc[-51], Vc[0]) > 1e-4 and np.array_equal(Vc[-1], Vc[-51])  # V adapted; frozen without e
    if fx.n_v % 16 == 0:
        # samples without e scattered through the record (the pending V step applied without a
        # pass), and the exact V check forced on every sample (limit 0): still the plain path's bits
        exe_x = _fx_id_packed_exe(exe.parent, ["-DAVIS_FXLMS_VBOUND_LIMIT=0.0"], name="driver_exact")
        flags = (np.random.default_rng(1).random(n) > 0.2).astype(float)
        runs = [_run_fx_c(x, ref, res.e, flags, sizes) for x in (exe, exe_p, exe_x)]
        assert runs[0][4] == -1
        for run in runs[1:]:
            assert run[4:] == runs[0][4:]
            for a, b in zip(run[:4], runs[0][:4]):
                assert a.tobytes() == b.tobytes()


@needs_cc
def test_c_fxlms_identifying_packed_divergence_stops_like_plain(tmp_path):
    """A non-finite error sample on the packed identifying path: that update (W, V, H) discarded --
    the checked new model never becomes the one in use -- and adaptation stops, as on the plain path."""
    path, exe, fx, ref, res = _fx_id_case(tmp_path, n=800)
    exe_p = _fx_id_packed_exe(exe.parent)
    E = res.e.copy()
    E[500, 1] = np.inf
    flags = np.ones(len(ref))
    sizes = [fx.n_act, fx.W.size, fx.V.size, fx.H.size + 1]
    plain, packed = _run_fx_c(exe, ref, E, flags, sizes), _run_fx_c(exe_p, ref, E, flags, sizes)
    assert packed[4] == plain[4] == 500
    for a, b in zip(packed[:4], plain[:4]):  # n_v = 16: the same bits, before and after the stop
        assert a.tobytes() == b.tobytes()
    for c_ in packed[1:4]:
        assert np.array_equal(c_[500], c_[499]) and np.array_equal(c_[-1], c_[499]) and np.isfinite(c_).all()


@needs_cc
@pytest.mark.slow
def test_c_fxlms_identifying_packed_same_bits_in_every_build(tmp_path):
    """The packed identifying path gives the same bits in every build (2, 4, 8 lanes, no vectors,
    -O3 -march=native; tests/c_builds.py), with trailing terms (n_v = 20) and samples without e."""
    from c_builds import build_all

    path, exe, fx, ref, res = _fx_id_case(tmp_path, n_act=6, n_err=6, n_w=8, n_v=20, n_h=2, n=800)
    source = FX_ID_PACKED_DRIVER.replace('#include "fx_id.h"', f'#include "{exe.parent / "fx_id.h"}"')
    (tmp_path / "builds").mkdir()
    exes = build_all(tmp_path / "builds", source, adaptive=True, libs=["-lm"])
    n = ref.shape[0]
    flags = np.ones(n)
    flags[::7] = 0.0
    sizes = [fx.n_act, fx.W.size, fx.V.size, fx.H.size + 1]
    outs = {key: _run_fx_c(e, ref, res.e, flags, sizes) for key, e in exes.items()}
    base = outs["novec"]
    assert base[4] == -1 and rel(base[2][-1], base[2][0]) > 1e-4
    for key, out in outs.items():
        assert out[4:] == base[4:], key
        for a, b in zip(out[:4], base[:4]):
            assert a.tobytes() == b.tobytes(), key


def test_fxlms_ident_header_refuses_bad_sections():
    fx = fxlms.FxLMS(1, 2, 2, n_w=3, n_v=4, n_h=2, seed=5)
    sec = fx.state_dict()
    text = fxlms_ident_header(sec, "abc")
    assert "ABC_IDENT_CONFIG" in text and f"UINT64_C(0x{sec['probe_state']})" in text
    # by hand: W 2*1*3, u history 1*4, g history 2*2*1*3, V 2*2*4, xi history 2*4, H 2*1*2, xi 2, eps + epsv 2*2
    # (the C driver above checks the same number against avis_fxlms_ident_work_size)
    assert "#define ABC_IDENT_WORK 56" in text
    no_state = {k: v for k, v in sec.items() if k != "probe_state"}
    assert f"UINT64_C(0x{5:016x})" in fxlms_ident_header(no_state, "abc")  # a fresh filter: the seed
    with pytest.raises(ValueError, match="'probe_state' missing and 'seed' is null"):
        fxlms_ident_header({**no_state, "seed": None}, "abc")
    with pytest.raises(ValueError, match=r"lacks key\(s\) \['mu_h'\]"):
        fxlms_ident_header({k: v for k, v in sec.items() if k != "mu_h"}, "abc")
    with pytest.raises(ValueError, match="kind 'fxlms'"):
        fxlms_ident_header({**sec, "kind": "feaf"}, "abc")
    with pytest.raises(ValueError, match="C identifier"):
        fxlms_ident_header(sec, "9x")
    with pytest.raises(ValueError, match="'H' holds 2 numbers"):
        fxlms_ident_header({**sec, "H": [[[0.0]], [[1.0]]]}, "abc")


@needs_cc
def test_c_runs_the_exported_hexapod_design_like_python(tmp_path):
    """End to end: the cubic-hexapod ``fxlms`` design (2x2, n_v = 128, H with 2 taps, identified V and
    the probe position after its 14 s run) exported, then 1 s more on the post-step plant in the
    Python runtime and in C: C == Python (1e-12 over 100 samples, rounding limit over the second)."""
    from avis_design import designs, rigs
    from derivations.designs import cubic_hexapod as hexd

    rig = rigs.load("cubic-hexapod")
    ctrl = designs.design(rig, "fxlms", fs_hz=2000.0).controller
    paths = export.write(ctrl, tmp_path, fs_hz=2000.0, formats=("json", "h"), basename="fx_id")
    section = json.loads(Path(paths["json"]).read_text())["adaptation"]
    assert section["n_h"] == 2 and section["aux_std"] > 0 and section["probe_state"] != f"{2:016x}"
    sc = hexd.fxlms_scenario(rig, fs=2000.0, duration_s=1.0, channels=(0, 1), mass_step=0.2, step_s=0.5)
    fx = fxlms.FxLMS.from_state_dict(section)
    ref = np.asarray(sc.reference, float).reshape(len(sc.reference), -1)
    res = fxlms.simulate(sc.plants[1][1], fx, ref, sc.disturbance, control_on=0)
    d = tmp_path / "c"
    d.mkdir()
    shutil.copy(paths["h"], d / "fx_id.h")
    (d / "fx_id_ident.h").write_text(fxlms_ident_header(section, "fx_id"))
    shutil.copy(runtime.header_path(), d / "avis_runtime.h")
    shutil.copy(runtime.adaptive_header_path(), d / "avis_adaptive.h")
    (d / "driver.c").write_text(FX_ID_DRIVER)
    proc = subprocess.run([CC, *CFLAGS, "-o", "driver", "driver.c", "-lm"], cwd=d, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    flags = np.ones(len(ref))
    Fc, Wc, Vc, Hc, div, state = _run_fx_c(d / "driver", ref, res.e, flags,
                                          [fx.n_act, fx.W.size, fx.V.size, fx.H.size + 1])
    F, W, V, H, rt = _run_fx_py(paths["json"], ref, res.e, flags)
    assert div == -1 and state == rt.probe_state == fx.probe.state
    assert rel(F, res.a) <= 1e-12  # the runtime replays the simulation
    F1, W1, V1, H1, _ = _run_fx_py(paths["json"], ref, res.e, flags, perturb=1e-16)
    for c_, p_, p1 in ((Fc, F, F1), (Wc, W, W1), (Vc, V, V1), (Hc, H, H1)):
        assert rel(c_[:100], p_[:100]) <= 1e-12
        ulp, dev = rel(p1, p_), rel(c_, p_)
        assert dev <= max(3 * ulp, 1e-12) and dev <= 1e-10, (dev, ulp)
    assert rel(V[-1], np.ravel(section["V"])) > 1e-4 and rel(W[-1], np.ravel(section["W"])) > 1e-4  # both adapted


@needs_cc
@pytest.mark.slow
def test_c_packed_feaf_same_bits_in_every_build(exported, nlms, tmp_path):
    """The packed FeAF path (serial row sums, per-output deviation sums) does not depend on the
    lane count: the ISA default, 4 and 8 lanes, no vector extension and -O3 -march=native give
    the same bits without FMA contraction (tests/c_builds.py), and the row path of the same
    file agrees with it to rounding (1e-12 over the first adapted samples)."""
    from c_builds import build_all

    header = tmp_path / "feaf_test.h"
    shutil.copy(exported["h"], header)
    source = DRIVER.replace('#include "feaf_test.h"', f'#include "{header}"').replace(
        "#include <stdlib.h>", "#include <stdlib.h>\n#define PACKED 1")
    (tmp_path / "packed").mkdir()
    (tmp_path / "rows").mkdir()
    exes = build_all(tmp_path / "packed", source, adaptive=True, libs=["-lm"])
    U, E = nlms.recorded["inputs"][:2300], nlms.recorded["errors"][:2300]  # warm-up 2000, then 300 adapted
    outs = {key: run_c(exe, U, E, 4, 30) for key, exe in exes.items()}
    ref = outs["novec"]
    for key, (Y, Yf, W, div) in outs.items():
        assert div == -1 and Y.tobytes() == ref[0].tobytes() and W.tobytes() == ref[2].tobytes(), key
    rows = build_all(tmp_path / "rows", source.replace("#define PACKED 1", ""), adaptive=True, libs=["-lm"])
    Yr, _, Wr, _ = run_c(rows["isa"], U, E, 4, 30)
    assert rel(Yr, ref[0]) <= 1e-12
    assert rel(Wr[:, :27], ref[2][:, :27]) <= 1e-12 and rel(Wr[:, 27:], ref[2][:, 27:]) <= 1e-12
    assert rel(ref[2][-1], ref[2][0]) > 1e-9  # it adapted
