"""Tests of avis_design.runtime (Python) and avis_runtime.h (C) against scipy and each other."""

from __future__ import annotations

import json
import shutil
import subprocess
import tempfile
from pathlib import Path

import control
import numpy as np
import pytest
import scipy.signal
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from avis_design import export, runtime
from avis_design.controller import Controller, Signal
from avis_design.export import ControllerFileError
from avis_design.export.checks import EPS64, float32_error_bound

FS = 2000.0
T = 1.0 / FS


# ----------------------------------------------------------------------------- controllers


def _tf(num, den):
    return control.ss(control.tf(num, den))


def pid():
    kp, ki, kd, tau = 2.0, 30.0, 0.01, 1.0 / (2 * np.pi * 200.0)
    return Controller(_tf([kd + kp * tau, kp + ki * tau, ki], [tau, 1.0, 0.0]), "pid", "r", (Signal("e", "m"),), (Signal("F", "N"),))


def diag_leadlag():
    w = 2 * np.pi * 150.0
    ch0 = _tf([2 / (2 * np.pi * 5), 2.0], [1 / (2 * np.pi * 50), 1.0])
    ch1 = control.ss(control.tf([1 / (2 * np.pi * 10), 1.0], [1 / (2 * np.pi * 100), 1.0]) * control.tf([0.5 * w**2], [1, 1.4 * w, w**2]))
    return Controller(control.append(ch0, ch1), "leadlag", "r", (Signal("x", "m"), Signal("y", "m")), (Signal("Fx", "N"), Signal("Fy", "N")))


def mimo3():
    A = np.array([[-20.0, 5.0, 0.0], [-5.0, -20.0, 3.0], [0.0, 0.0, -100.0]])
    B = np.array([[1.0, 0.0], [0.0, 2.0], [1.0, -1.0]])
    C = np.array([[3.0, 0.0, 1.0], [0.5, -2.0, 4.0]])
    D = np.array([[0.1, 0.0], [0.02, -0.3]])
    return Controller(control.ss(A, B, C, D), "hinf", "r", (Signal("a", "m/s^2"), Signal("w", "rad/s")), (Signal("F", "N"), Signal("M", "N m")))


def notch():
    """A lightly damped notch at 80 Hz times an integrator-ish lag: poles near z = 1."""
    w = 2 * np.pi * 80.0
    sys = control.tf([1, 2 * 0.01 * w, w**2], [1, 2 * 0.5 * w, w**2]) * control.tf([10.0], [1.0, 2 * np.pi * 0.5])
    return Controller(control.ss(sys), "notch", "r", (Signal("e", "m"),), (Signal("F", "N"),))


def bank5():
    """5 decoupled channels of order 1, 2, 3, 4, 8 (1, 1, 2, 2, 4 sections): the C SOS bank
    pads the short channels and, for 2 or 4 lanes, ends on a partly filled lane block."""
    s = control.tf("s")
    w = 2 * np.pi * np.array([80.0, 150.0, 200.0, 400.0])
    lead = (1 + s / (2 * np.pi * 10)) / (1 + s / (2 * np.pi * 100))
    low = w[1] ** 2 / (s**2 + 1.4 * w[1] * s + w[1] ** 2)
    notch = (s**2 + 0.1 * w[0] * s + w[0] ** 2) / (s**2 + w[0] * s + w[0] ** 2)
    notch2 = (s**2 + 0.1 * w[2] * s + w[2] ** 2) / (s**2 + w[2] * s + w[2] ** 2)
    low2 = w[3] ** 2 / (s**2 + 1.4 * w[3] * s + w[3] ** 2)
    chans = [lead, low, lead * low, notch * low, notch * notch2 * low2 * lead]
    sys = chans[0]
    for c in chans[1:]:
        sys = control.append(control.ss(sys), control.ss(c))
    names = [f"e{i}" for i in range(5)]
    return Controller(control.ss(sys), "bank5", "r", tuple(Signal(n, "m") for n in names), tuple(Signal(f"F{i}", "N") for i in range(5)))


def static_gain():
    return Controller(control.ss([], [], [], [[1.5], [-0.5]]), "gain", "r", (Signal("e", "m"),), (Signal("F1", "N"), Signal("F2", "N")))


CASES = {
    "pid_ss": (pid, "ss"),
    "pid_sos": (pid, "sos"),
    "leadlag_ss": (diag_leadlag, "ss"),
    "leadlag_sos": (diag_leadlag, "sos"),
    "mimo3_ss": (mimo3, "ss"),
    "notch_ss": (notch, "ss"),
    "notch_sos": (notch, "sos"),
    "bank5_sos": (bank5, "sos"),
    "gain_ss": (static_gain, "ss"),
}


def make_input(n, nu, seed=0):
    """White noise plus steps: exercises the integrator and the high frequencies."""
    rng = np.random.default_rng(seed)
    U = rng.standard_normal((n, nu))
    U += np.where(np.arange(n)[:, None] > n // 3, 1.0, 0.0) * rng.uniform(-2, 2, nu)
    return U




@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    out = tmp_path_factory.mktemp("exported")
    files = {}
    for name, (make, realization) in CASES.items():
        paths = export.write(make(), out, fs_hz=FS, realization=realization, basename=name)
        files[name] = paths
    return files


def rel_err(Y, Yref):
    """Per-output max error relative to the output's max magnitude."""
    return np.max(np.abs(Y - Yref), axis=0) / np.maximum(np.max(np.abs(Yref), axis=0), 1e-300)


# ----------------------------------------------------------------------------- Python runtime


@pytest.mark.parametrize("name", [n for n, (_, r) in CASES.items() if r == "ss"])
def test_ss_runtime_equals_dlsim(exported, name):
    rt = runtime.load(exported[name]["json"])
    f = rt.file
    U = make_input(5000, rt.ninputs)
    Y = rt.run(U)
    _, Yd, _ = scipy.signal.dlsim((f.A, f.B, f.C, f.D, f.dt), U) if f.A.size else (None, U @ f.D.T, None)
    Yd = np.asarray(Yd).reshape(Y.shape)
    assert np.all(rel_err(Y, Yd) <= 1e-12)
    assert rt.dt == T and rt.input_names == [s.name for s in CASES[name][0]().inputs]


@pytest.mark.parametrize("name", [n for n, (_, r) in CASES.items() if r == "sos"])
def test_sos_runtime_equals_sosfilt(exported, name):
    rt = runtime.load(exported[name]["json"])
    U = make_input(5000, rt.ninputs, seed=1)
    Y = rt.run(U)
    for ch in rt.file.sos:
        ref = scipy.signal.sosfilt(ch["sections"], U[:, ch["input"]])
        assert np.max(np.abs(Y[:, ch["output"]] - ref)) <= 1e-12 * np.max(np.abs(ref))
    # and the SOS cascade implements the same controller as the file's state space
    _, Yd, _ = scipy.signal.dlsim((rt.file.A, rt.file.B, rt.file.C, rt.file.D, rt.dt), U)
    assert np.all(rel_err(Y, np.asarray(Yd).reshape(Y.shape)) <= 1e-9)


@pytest.mark.parametrize("name", ["pid_ss", "leadlag_sos", "mimo3_ss"])
def test_step_equals_run_and_reset(exported, name):
    rt = runtime.load(exported[name]["json"])
    U = make_input(300, rt.ninputs, seed=2)
    Y = rt.run(U)
    rt.reset()
    Ys = np.array([rt.step(u) for u in U])
    np.testing.assert_array_equal(Ys, Y)
    rt.reset()
    first = rt.run(U[:100])
    rest = rt.run(U[100:], reset=False)
    np.testing.assert_allclose(np.vstack([first, rest]), Y, rtol=0, atol=1e-13 * np.abs(Y).max())
    with pytest.raises(ValueError, match="inputs"):
        rt.step(np.zeros(rt.ninputs + 1))


def test_load_validates_checksum(exported, tmp_path):
    src = exported["pid_ss"]["json"]
    doc = json.loads(src.read_text())
    doc["coefficients"]["state_space"]["D"][0][0] *= 1.0000001
    bad = tmp_path / "tampered.json"
    bad.write_text(json.dumps(doc))
    with pytest.raises(ControllerFileError, match="checksum") as exc:
        runtime.load(bad)
    assert str(bad) in str(exc.value)


# hypothesis: random stable SISO controllers, SOS and SS realisations agree


@st.composite
def stable_siso(draw):
    """Continuous stable SISO controllers with 1..6 poles between fs/1000 and fs/5, any zeros."""
    n_pairs = draw(st.integers(0, 3))
    n_real = draw(st.integers(0 if n_pairs else 1, 2))
    freq = st.floats(np.log10(FS / 1000), np.log10(FS / 5))
    poles = []
    for _ in range(n_pairs):
        w, z = 2 * np.pi * 10 ** draw(freq), draw(st.floats(0.05, 0.95))
        poles += [w * (-z + 1j * np.sqrt(1 - z * z)), w * (-z - 1j * np.sqrt(1 - z * z))]
    poles += [-2 * np.pi * 10 ** draw(freq) for _ in range(n_real)]
    n_zeros = draw(st.integers(0, len(poles)))
    zeros = []
    while len(zeros) < n_zeros:
        w = 2 * np.pi * 10 ** draw(freq) * draw(st.sampled_from([1.0, -1.0]))  # minimum- or non-minimum-phase
        if n_zeros - len(zeros) >= 2 and draw(st.booleans()):
            z = draw(st.floats(0.0, 0.95))
            zeros += [w * (-z + 1j * np.sqrt(1 - z * z)), w * (-z - 1j * np.sqrt(1 - z * z))]
        else:
            zeros.append(-w)
    k = 10 ** draw(st.floats(-2, 2)) * float(np.prod(np.abs(poles)) / max(np.prod(np.abs(zeros)), 1e-300))
    num, den = scipy.signal.zpk2tf(zeros, poles, k)
    method = draw(st.sampled_from(["tustin", "zoh", "matched"]))
    return Controller(control.ss(control.tf(np.real(num), np.real(den))), "random", "r", (Signal("u", "V"),), (Signal("y", "V"),)), method


@pytest.mark.slow  # ~15 s: the file's default run stays short
@settings(max_examples=60, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(stable_siso())
def test_property_sos_equals_ss_for_random_stable_siso(case):
    """SOS and SS runtimes agree to 1e-5 of the output range (measured: <= 6.3e-7 over 500
    examples, median 8e-14), or the SOS export is refused -- only when the cascade really
    deviates (H-inf relative > 1e-6) and never for a controller of order <= 3."""
    c, method = case
    U = make_input(2000, 1, seed=5)
    with tempfile.TemporaryDirectory() as tmp:
        r_ss = runtime.load(export.write_json(c, Path(tmp) / "ss.json", fs_hz=FS, method=method))
        Y_ss = r_ss.run(U)
        assert np.all(np.isfinite(Y_ss))
        try:
            p_sos = export.write_json(c, Path(tmp) / "sos.json", fs_hz=FS, method=method, realization="sos")
        except ValueError as exc:
            assert "realization='ss'" in str(exc) and "SOS realisation refused" in str(exc)
            assert c.sys.nstates > 3
            d = export.discretize(c, FS, method)
            forced = export.sos_realization(d.sys, sos_tol=np.inf)
            assert export.realization.sos_deviation(forced, export.ss_realization(d.sys)) > 1e-6
            return
        r_sos = runtime.load(p_sos)
    assert r_sos.file.checks["sos_vs_ss"]["passed"]
    Y_sos = r_sos.run(U)
    assert rel_err(Y_sos, Y_ss)[0] <= 1e-5


# ----------------------------------------------------------------------------- C runtime

CC = shutil.which("cc")
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler: shutil.which('cc') found nothing, C runtime tests skipped")

DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#define AVIS_WANT_FLOAT 1
#include "ctrl.h"
#include "avis_runtime.h"

#define WORK_N (@P@_NX > 0 ? 2 * @P@_NX : 1)

/* reads raw float64 input samples (NU per step) from stdin, writes raw float64 outputs;
   argv[1]: "d"/"f" double/float runtime (SOS: avis_sos_step per channel), SOS only:
   "b"/"g" avis_sosbank_step / avis_sosbankf_step per sample, "r"/"q" avis_sosbank_run /
   avis_sosbankf_run over the whole record */
int main(int argc, char **argv)
{
    const char mode = argc > 1 ? argv[1][0] : 'd';
    size_t n = 0, cap = 1024, k;
    double *U = malloc(cap * @P@_NU * sizeof(double)), *Y;
    float *Uf, *Yf;
    if (!U) return 5;
    while (fread(U + n * @P@_NU, sizeof(double), @P@_NU, stdin) == (size_t)@P@_NU)
        if (++n == cap && !(U = realloc(U, (cap *= 2) * @P@_NU * sizeof(double)))) return 5;
    Y = calloc(n * @P@_NY + 1, sizeof(double));
    Uf = malloc((n * @P@_NU + 1) * sizeof(float));
    Yf = calloc(n * @P@_NY + 1, sizeof(float));
    if (!Y || !Uf || !Yf) return 5;
    for (k = 0; k < n * @P@_NU; ++k) Uf[k] = (float)U[k];
#ifdef @P@_REALIZATION_SOS
    {
        avis_sos_t ch[@P@_SOS_NCHANNELS];
        avis_sosf_t chf[@P@_SOS_NCHANNELS];
        double st[2 * @P@_SOS_NSECTIONS_TOTAL];
        float stf[2 * @P@_SOS_NSECTIONS_TOTAL];
#define NW AVIS_SOSBANK_WORK(@P@_SOS_NCHANNELS, @P@_SOS_NSECTIONS_TOTAL - @P@_SOS_NCHANNELS + 1)
        double work[NW];
        float workf[NW];
        avis_sosbank_t b;
        avis_sosbankf_t bf;
        int i;
        for (i = 0; i < @P@_SOS_NCHANNELS; ++i) {
            const int off = @P@_SOS_OFFSET[i];
            if (avis_sos_init(&ch[i], @P@_SOS_NSEC[i], @P@_SOS + 6 * off, st + 2 * off) != AVIS_OK) return 2;
            if (avis_sosf_init(&chf[i], @P@_SOS_NSEC[i], @P@_SOS_F32 + 6 * off, stf + 2 * off) != AVIS_OK) return 2;
        }
        if (avis_sosbank_init(&b, @P@_SOS_NCHANNELS, @P@_SOS_NSEC, @P@_SOS_OFFSET, @P@_SOS, @P@_SOS_INPUT,
                              @P@_SOS_OUTPUT, @P@_NU, @P@_NY, work, NW) != AVIS_OK) return 2;
        if (avis_sosbankf_init(&bf, @P@_SOS_NCHANNELS, @P@_SOS_NSEC, @P@_SOS_OFFSET, @P@_SOS_F32, @P@_SOS_INPUT,
                               @P@_SOS_OUTPUT, @P@_NU, @P@_NY, workf, NW) != AVIS_OK) return 2;
        for (k = 0; k < n; ++k) {
            const double *u = U + k * @P@_NU;
            const float *uf = Uf + k * @P@_NU;
            double *y = Y + k * @P@_NY;
            float *yf = Yf + k * @P@_NY;
            switch (mode) {
            case 'd': for (i = 0; i < @P@_SOS_NCHANNELS; ++i) y[@P@_SOS_OUTPUT[i]] = avis_sos_step(&ch[i], u[@P@_SOS_INPUT[i]]); break;
            case 'f': for (i = 0; i < @P@_SOS_NCHANNELS; ++i) yf[@P@_SOS_OUTPUT[i]] = avis_sosf_step(&chf[i], uf[@P@_SOS_INPUT[i]]); break;
            case 'b': avis_sosbank_step(&b, u, y); break;
            case 'g': avis_sosbankf_step(&bf, uf, yf); break;
            default: break;
            }
        }
        if (mode == 'r') avis_sosbank_run(&b, U, Y, (long)n);
        if (mode == 'q') avis_sosbankf_run(&bf, Uf, Yf, (long)n);
    }
#else
    {
        avis_ss_t s;
        avis_ssf_t sf;
        double work[WORK_N];
        float workf[WORK_N];
        if (mode != 'd' && mode != 'f') return 4;
        if (avis_ss_init(&s, @P@_NX, @P@_NU, @P@_NY, @P@_A, @P@_B, @P@_C, @P@_D, work) != AVIS_OK) return 2;
        if (avis_ssf_init(&sf, @P@_NX, @P@_NU, @P@_NY, @P@_A_F32, @P@_B_F32, @P@_C_F32, @P@_D_F32, workf) != AVIS_OK) return 2;
        for (k = 0; k < n; ++k) {
            if (mode == 'f') avis_ssf_step(&sf, Uf + k * @P@_NU, Yf + k * @P@_NY);
            else avis_ss_step(&s, U + k * @P@_NU, Y + k * @P@_NY);
        }
    }
#endif
    if (mode == 'f' || mode == 'g' || mode == 'q')
        for (k = 0; k < n * @P@_NY; ++k) Y[k] = (double)Yf[k];
    if (fwrite(Y, sizeof(double), n * @P@_NY, stdout) != n * @P@_NY) return 3;
    free(U); free(Y); free(Uf); free(Yf);
    return 0;
}
"""

# -ffp-contract=off: no FMA contraction, so the SIMD bank and the scalar per-channel code
# round identically and can be compared bit for bit
CFLAGS = ["-O2", "-std=c99", "-Wall", "-Werror", "-Wextra", "-pedantic", "-ffp-contract=off"]

# builds of the SOS bank: lane count chosen by the ISA (2 for plain x86-64 -O2), forced 4 / 8
# lanes (GNU vectors wider than the ISA: lowered by the compiler), the plain-C99 fallback, and
# the native ISA (AVX-512 / AVX2 where available) at -O3
BANK_VARIANTS = {
    "isa": [],
    "lanes4": ["-DAVIS_SOSBANK_LANES=4"],
    "lanes8": ["-DAVIS_SOSBANK_LANES=8"],
    "novec": ["-DAVIS_NO_VECTOR_EXT"],
    "native": ["-O3", "-march=native"],
}
SOS_CASES = [n for n, (_, r) in CASES.items() if r == "sos"]
# every SOS case with the ISA's lanes; the 5-channel bank (padded sections, overlapping or
# masked last block depending on the lanes) with every variant; the 2-channel one natively
BANK_BUILDS = [(n, "isa") for n in SOS_CASES] + [("bank5_sos", v) for v in BANK_VARIANTS if v != "isa"]
BANK_BUILDS += [("leadlag_sos", "native")]


def _start_compile(header: Path, prefix: str, workdir: Path, extra=()):
    shutil.copy(header, workdir / "ctrl.h")
    shutil.copy(runtime.header_path(), workdir / "avis_runtime.h")
    (workdir / "driver.c").write_text(DRIVER.replace("@P@", prefix))
    exe = workdir / "driver"
    cmd = [CC, *CFLAGS, *extra, "-o", str(exe), "driver.c"]
    return exe, subprocess.Popen(cmd, cwd=workdir, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True), extra


def _finish_compile(job) -> Path:
    exe, proc, extra = job
    _, err = proc.communicate()
    assert proc.returncode == 0, f"C compile failed ({' '.join(extra)}):\n{err}"
    return exe


def compile_driver(header: Path, prefix: str, workdir: Path, extra=()) -> Path:
    return _finish_compile(_start_compile(header, prefix, workdir, extra))


def run_c(exe: Path, U: np.ndarray, mode: str, ny: int) -> np.ndarray:
    proc = subprocess.run([str(exe), mode], input=np.ascontiguousarray(U, dtype="<f8").tobytes(), capture_output=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    return np.frombuffer(proc.stdout, dtype="<f8").reshape(-1, ny)


@pytest.fixture(scope="module")
def drivers(exported):
    if CC is None:
        pytest.skip("no C compiler found (shutil.which('cc'))")
    tmp = Path(tempfile.mkdtemp(prefix="avis_c_"))
    jobs = {}  # compiled in parallel: the fixture's cost is the compiler's
    for name, paths in exported.items():
        d = tmp / name
        d.mkdir()
        jobs[name] = _start_compile(paths["h"], export.formats.c_identifier(name), d)
    for name, variant in BANK_BUILDS:
        if variant != "isa":
            d = tmp / f"{name}-{variant}"
            d.mkdir()
            jobs[name, variant] = _start_compile(exported[name]["h"], export.formats.c_identifier(name), d, BANK_VARIANTS[variant])
    exes = {key: _finish_compile(job) for key, job in jobs.items()}
    exes.update({(name, "isa"): exes[name] for name in SOS_CASES})
    yield exes
    shutil.rmtree(tmp, ignore_errors=True)


def _realization(rt):
    if rt.realization == "sos":
        return export.SOSRealization(
            tuple(export.SOSChannel(ch["input"], ch["output"], ch["sections"]) for ch in rt.file.sos), rt.ninputs, rt.noutputs, rt.dt
        )
    return export.StateSpaceRealization(rt.file.A, rt.file.B, rt.file.C, rt.file.D, rt.dt)


N_C = 20000


@needs_cc
@pytest.mark.parametrize("name", list(CASES))
def test_c_double_equals_python(exported, drivers, name):
    rt = runtime.load(exported[name]["json"])
    U = make_input(N_C, rt.ninputs, seed=7)
    Y_py = rt.run(U)
    Y_c = run_c(drivers[name], U, "d", rt.noutputs)
    assert Y_c.shape == Y_py.shape
    assert np.all(rel_err(Y_c, Y_py) <= 1e-12)
    # both are within the double-precision rounding bound of the exact result
    assert np.all(np.max(np.abs(Y_c - Y_py), axis=0) <= 2 * float32_error_bound(_realization(rt), U, eps=EPS64))


@needs_cc
@pytest.mark.parametrize("name", list(CASES))
def test_c_float_within_derived_bound(exported, drivers, name):
    rt = runtime.load(exported[name]["json"])
    U = make_input(N_C, rt.ninputs, seed=8)
    Y_py = rt.run(U)
    Y_f = run_c(drivers[name], U, "f", rt.noutputs)
    err = np.max(np.abs(Y_f - Y_py), axis=0)
    bound = float32_error_bound(_realization(rt), U)
    scale = np.max(np.abs(Y_py), axis=0)
    assert np.all(err <= bound), f"float32 error {err} exceeds the bound {bound}"
    assert np.all(err > 0)  # it really ran in float
    # the bound is informative: an integrator (marginal) accumulates rounding over the N
    # samples (PID: 5e-3 SS, 5e-2 SOS of the output range), stable controllers stay < 1e-3
    limit = 0.1 if rt.file.checks["stability"]["status"] == "marginal" else 1e-3
    assert np.all(bound <= limit * scale), f"bound {bound / scale} (relative) is vacuous"


@needs_cc
def test_c_sos_init_rejects_a0_not_one(tmp_path):
    src = tmp_path / "t.c"
    shutil.copy(runtime.header_path(), tmp_path / "avis_runtime.h")
    src.write_text(
        '#include "avis_runtime.h"\n'
        "int main(void) {\n"
        "    static const double bad[6] = {1, 0, 0, 2, 0, 0}, good[6] = {1, 0, 0, 1, 0, 0};\n"
        "    double st[2]; avis_sos_t f; avis_ss_t s; double w[2];\n"
        "    if (avis_sos_init(&f, 1, bad, st) != AVIS_EINVAL) return 1;\n"
        "    if (avis_sos_init(&f, 1, good, st) != AVIS_OK) return 2;\n"
        "    if (avis_ss_init(&s, 1, 1, 1, 0, 0, 0, good, w) != AVIS_EINVAL) return 3;\n"
        "    return avis_sos_step(&f, 3.0) == 3.0 ? 0 : 4;\n"
        "}\n"
    )
    exe = tmp_path / "t"
    proc = subprocess.run([CC, *CFLAGS, "-o", str(exe), str(src)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert subprocess.run([str(exe)]).returncode == 0


# ----------------------------------------------------------------------------- C SOS bank


@needs_cc
@pytest.mark.parametrize("name,variant", BANK_BUILDS)
def test_c_sosbank_equals_per_channel_and_python(exported, drivers, name, variant):
    """The channel-interleaved bank (SIMD across channels) does each channel's arithmetic in
    the same order as avis_sos_step: equal bit for bit, step by step and as a block run, in
    double and float; and within 1e-12 of the Python runtime (and so of scipy sosfilt)."""
    rt = runtime.load(exported[name]["json"])
    exe = drivers[name, variant]
    U = make_input(N_C, rt.ninputs, seed=9)
    Y_d = run_c(exe, U, "d", rt.noutputs)
    Y_b = run_c(exe, U, "b", rt.noutputs)
    np.testing.assert_array_equal(Y_b, Y_d)
    np.testing.assert_array_equal(run_c(exe, U, "r", rt.noutputs), Y_b)
    assert np.all(rel_err(Y_b, rt.run(U)) <= 1e-12)
    for ch in rt.file.sos:
        ref = scipy.signal.sosfilt(ch["sections"], U[:, ch["input"]])
        assert np.max(np.abs(Y_b[:, ch["output"]] - ref)) <= 1e-12 * np.max(np.abs(ref))
    Y_f = run_c(exe, U, "f", rt.noutputs)
    Y_g = run_c(exe, U, "g", rt.noutputs)
    np.testing.assert_array_equal(Y_g, Y_f)
    np.testing.assert_array_equal(run_c(exe, U, "q", rt.noutputs), Y_g)
    assert np.all(np.max(np.abs(Y_g - Y_b), axis=0) <= float32_error_bound(_realization(rt), U))
    assert np.all(np.max(np.abs(Y_g - Y_b), axis=0) > 0)  # it really ran in float


BANK_INIT_C = r"""
#include <string.h>
#include "avis_runtime.h"
/* channel 0: 1 section, input 1 -> output 0; channel 1: 2 sections, input 0 -> output 1 */
static const double sos[18] = {0.5, 0.1, 0.0, 1.0, -0.3, 0.0,
                               1.0, 0.2, 0.1, 1.0, -0.5, 0.06,
                               2.0, -1.0, 0.5, 1.0, 0.1, 0.2};
static const float sosf[18] = {0.5f, 0.1f, 0.0f, 1.0f, -0.3f, 0.0f,
                               1.0f, 0.2f, 0.1f, 1.0f, -0.5f, 0.06f,
                               2.0f, -1.0f, 0.5f, 2.0f, 0.1f, 0.2f}; /* a0 = 2 in the last row */
static const int nsec[2] = {1, 2}, off[2] = {0, 1}, in[2] = {1, 0}, out[2] = {0, 1};
static const int nsec0[2] = {1, 0}, offneg[2] = {0, -1}, inbig[2] = {1, 2}, inneg[2] = {-1, 0};
static const int outbig[2] = {0, 2}, outdup[2] = {1, 1};
#define NEED (AVIS_SOSBANK_WORK(2, 2) - AVIS_SOSBANK_LANES) /* without the alignment slack */

/* bank == per-channel avis_sos_step bit for bit over 200 samples (reset at 100); outputs no
 * channel feeds keep their value; rows of sections generated (stable, a0 = 1) if gen */
static double gsos[6 * 16];
static int check_bank(int nch, const int *ns, const int *of, const double *rows, const int *ip, const int *op,
                      int nu, int ny, double *work, size_t nwork)
{
    avis_sosbank_t b; avis_sos_t c[8]; double st[32], u[8], y[8], yc[8]; int k, i, fed[8] = {0};
    if (avis_sosbank_init(&b, nch, ns, of, rows, ip, op, nu, ny, work, nwork) != AVIS_OK) return 0;
    for (i = 0; i < nch; ++i) { avis_sos_init(&c[i], ns[i], rows + 6 * of[i], st + 2 * of[i]); fed[op[i]] = 1; }
    for (i = 0; i < ny; ++i) y[i] = 777.0;
    for (k = 0; k < 200; ++k) {
        for (i = 0; i < nu; ++i) u[i] = ((k * (i + 3)) % 7) - 3.0 + 0.125 * i;
        avis_sosbank_step(&b, u, y);
        for (i = 0; i < nch; ++i) yc[op[i]] = avis_sos_step(&c[i], u[ip[i]]);
        for (i = 0; i < ny; ++i)
            if (fed[i] ? y[i] != yc[i] : y[i] != 777.0) return 0;
        if (k == 100) { avis_sosbank_reset(&b); for (i = 0; i < nch; ++i) avis_sos_reset(&c[i]); }
    }
    return 1;
}

int main(void)
{
    static double work[256];
    avis_sosbank_t b; avis_sosbankf_t bf; float workf[256];
    if (avis_sosbank_init(NULL, 2, nsec, off, sos, in, out, 2, 2, work, 256) != AVIS_EINVAL) return 1;
    if (avis_sosbank_init(&b, 2, nsec, off, sos, in, out, 2, 2, NULL, 256) != AVIS_EINVAL) return 2;
    if (avis_sosbank_init(&b, 0, nsec, off, sos, in, out, 2, 2, work, 256) != AVIS_EINVAL) return 3;
    if (avis_sosbank_init(&b, 2, nsec0, off, sos, in, out, 2, 2, work, 256) != AVIS_EINVAL) return 4;
    if (avis_sosbank_init(&b, 2, nsec, off, sos, inbig, out, 2, 2, work, 256) != AVIS_EINVAL) return 5;
    if (avis_sosbank_init(&b, 2, nsec, off, sos, inneg, out, 2, 2, work, 256) != AVIS_EINVAL) return 6;
    if (avis_sosbank_init(&b, 2, nsec, off, sos, in, outbig, 2, 2, work, 256) != AVIS_EINVAL) return 7;
    if (avis_sosbank_init(&b, 2, nsec, off, sos, in, outdup, 2, 2, work, 256) != AVIS_EINVAL) return 8;
    if (avis_sosbankf_init(&bf, 2, nsec, off, sosf, in, out, 2, 2, workf, 256) != AVIS_EINVAL) return 9;
    if (avis_sosbank_init(&b, 2, nsec, off, sos, in, out, 2, 2, work, NEED - 1) != AVIS_EINVAL) return 10;
    if (avis_sosbank_init(&b, 2, nsec, off, sos, in, out, 0, 2, work, 256) != AVIS_EINVAL) return 11;
    if (avis_sosbank_init(&b, 2, nsec, offneg, sos, in, out, 2, 2, work, 256) != AVIS_EINVAL) return 12;
    if (!check_bank(2, nsec, off, sos, in, out, 2, 2, work, NEED)) return 13;
    if (!check_bank(2, nsec, off, sos, in, out, 2, 2, work + 1, NEED)) return 14;
    if (!check_bank(2, nsec, off, sos, in, out, 2, 2, work, 256)) return 15;
    {
        static const int n5[5] = {1, 2, 1, 3, 2}, o5[5] = {0, 1, 3, 4, 7};
        static const int pin[5] = {4, 2, 0, 1, 3}, pout[5] = {1, 0, 3, 4, 2}; /* permuted */
        static const int cin[3] = {1, 2, 3}, cout[3] = {2, 3, 4};               /* contiguous, shifted */
        static const int iin[5] = {0, 1, 2, 3, 4};                               /* identity */
        int r;
        for (r = 0; r < 9; ++r) {
            double *g = gsos + 6 * r;
            g[0] = 0.5 + 0.1 * r; g[1] = 0.1; g[2] = 0.05 * (r % 3); g[3] = 1.0; g[4] = -0.5 + 0.05 * r; g[5] = 0.1;
        }
        if (!check_bank(5, n5, o5, gsos, pin, pout, 5, 5, work, 256)) return 16;
        if (!check_bank(3, n5 + 1, o5 + 1, gsos, cin, cout, 4, 6, work, 256)) return 17;
        if (!check_bank(5, n5, o5, gsos, iin, iin, 5, 5, work + 1, 255)) return 18;
        if (!check_bank(1, n5 + 3, o5 + 3, gsos, cin + 2, cout, 4, 6, work, 256)) return 19;
    }
    return 0;
}
"""

BANK_INIT_CHECKS = {
    1: "NULL bank accepted", 2: "NULL work accepted", 3: "nch = 0 accepted", 4: "a channel with 0 sections accepted",
    5: "input index >= nu accepted", 6: "negative input index accepted", 7: "output index >= ny accepted",
    8: "two channels on one output accepted", 9: "float bank accepted a0 != 1", 10: "work one value too small accepted",
    11: "nu = 0 accepted", 12: "negative offset accepted",
    13: "minimal work (no alignment slack): bank differs from avis_sos_step (or init refused it)",
    14: "misaligned work: bank differs from avis_sos_step", 15: "aligned work: bank differs from avis_sos_step",
    16: "5 permuted channels (gather / scatter path): bank differs from avis_sos_step",
    17: "3 contiguous channels from input 1 to output 2 of 6: bank differs, or an output no channel feeds changed",
    18: "5 identity channels on misaligned work: bank differs from avis_sos_step",
    19: "one channel (input 3 -> output 2 of 6): bank differs, or an output no channel feeds changed",
}


@needs_cc
@pytest.mark.parametrize("variant", ["isa", "lanes4", "lanes8", "novec", "native"])
def test_c_sosbank_init_rejects_bad_input_and_handles_any_work_buffer(tmp_path, variant):
    shutil.copy(runtime.header_path(), tmp_path / "avis_runtime.h")
    (tmp_path / "t.c").write_text(BANK_INIT_C)
    exe = tmp_path / "t"
    proc = subprocess.run([CC, *CFLAGS, *BANK_VARIANTS[variant], "-o", str(exe), "t.c"], cwd=tmp_path, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    rc = subprocess.run([str(exe)]).returncode
    assert rc == 0, f"avis_sosbank ({variant}): check {rc} failed: {BANK_INIT_CHECKS.get(rc, 'crash')}"
