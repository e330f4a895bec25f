"""Per-sample cost of the controller runtimes.

Compares the Python runtime (``avis_design.runtime``, own numpy/pure-Python loop),
``scipy.signal.dlsim`` (SS) / ``scipy.signal.sosfilt`` (SOS), the obvious plain-Python
per-sample loop on lists (the "naive" baseline: a loop over samples, channels and sections in
Python floats, as a user would write it) and the compiled header-only C runtime
(``avis_runtime.h``): ``avis_ss_step`` for state space; for SOS both the per-channel
``avis_sos_step`` (one call per channel) and the channel-interleaved ``avis_sosbank_step``
(one call per sample, SIMD across channels).  Each in double and float.

Method (own code): every time is the minimum over many short rounds (C: one pass over a
1024-sample input ring, ~10-300 us; Python: 200-2000 samples), so that time slices lost to
other processes on a loaded machine do not count; per-sample times are that minimum over the
round length.  The C input ring stays in cache, as a sample just read from an ADC does (the
earlier version streamed a 96 MB record through memory, which on this VM cost ~20 ns/sample
for the loads alone, measured by summing that record).  The C programs are built with the flags a user would use: ``-O2``,
``-O3``, ``-O2 -march=native``, ``-O3 -march=native`` (all with ``-std=c99``, so no FMA
contraction: results equal the Python runtime's up to rounding, checked in the same run).

Arithmetic bound: FLOPs per step (state space 2(nx^2 + nx nu + ny nx + ny nu), SOS 9 per
section; padded SIMD lanes are not counted) divided by the machine's measured peak rate,
measured by a C kernel of 12 independent multiply-add chains (as many muls as adds, like the
steps; no FMA) compiled with the same flags: "scalar peak" (``-fno-tree-vectorize``, plain
double) and "SIMD peak" (GNU vector of the widest width the flags enable: 2 doubles for SSE2,
4 for AVX, 8 for AVX-512).  The earlier bound, a 64x64 mat-vec with one serial accumulator per
row (latency-bound, ~1 FLOP/cycle, a third of the scalar peak), is printed too for
comparison.  C/bound = step time / bound: 1 means the step runs at the peak rate.

Issue goal: the 24-state 8x8 controller and the 6-channel 4-section SOS bank within 3x of the
bound and >= 100x faster than the naive per-sample Python loop (a 100 kHz loop on one core).

Usage: ``.venv/bin/python benchmarks/runtime.py [--rounds N] [--header PATH] [--flags "-O2;-O3"]``
(``--header`` times another version of ``avis_runtime.h``, e.g. an old one; the bank rows are
skipped when it has no ``avis_sosbank``).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import control
import numpy as np
import scipy.signal

from avis_design import export, runtime
from avis_design.controller import Controller, Signal
from avis_design.export.formats import c_identifier

FS = 5000.0
RING = 1024  # C input ring (samples): in cache, like a sample just read from the ADC
FLAG_SETS = ("-O2", "-O3", "-O2 -march=native", "-O3 -march=native")

C_BENCH = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#define AVIS_WANT_FLOAT 1
#include "ctrl.h"
#include "avis_runtime.h"
#define WORK_N (@P@_NX > 0 ? 2 * @P@_NX : 1)
#define R @RING@

static double now(void) { struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec + 1e-9 * t.tv_nsec; }
/* buffers of the benchmark (input ring, output ring), not of the runtime */
static double u[R * @P@_NU], y[R * @P@_NY], y2[R * @P@_NY];
static float uf[R * @P@_NU], yf[R * @P@_NY], yf2[R * @P@_NY];

/* minimum over `rounds` passes of one ring of the per-sample time of BODY (k = sample index) */
#define TIME_MIN(best, BODY)                                                   \
    do {                                                                       \
        long r_, k;                                                            \
        best = 1e30;                                                           \
        for (r_ = 0; r_ < rounds; ++r_) {                                      \
            double t_ = now();                                                 \
            for (k = 0; k < R; ++k) { BODY; }                                  \
            t_ = now() - t_;                                                   \
            if (t_ < best) best = t_;                                          \
        }                                                                      \
        best /= R;                                                             \
    } while (0)

int main(int argc, char **argv)
{
    const long rounds = argc > 1 ? atol(argv[1]) : 300;
    double t_d, t_f, t_bd = -1, t_bf = -1, sink = 0.0;
    long k, mism = 0;
    srand(1);
    for (k = 0; k < R * @P@_NU; ++k) { u[k] = rand() / (double)RAND_MAX - 0.5; uf[k] = (float)u[k]; }
#ifdef @P@_REALIZATION_SOS
    int i;
    avis_sos_t ch[@P@_SOS_NCHANNELS]; avis_sosf_t chf[@P@_SOS_NCHANNELS];
    static double st[2 * @P@_SOS_NSECTIONS_TOTAL]; static float stf[2 * @P@_SOS_NSECTIONS_TOTAL];
    for (i = 0; i < @P@_SOS_NCHANNELS; ++i) {
        avis_sos_init(&ch[i], @P@_SOS_NSEC[i], @P@_SOS + 6 * @P@_SOS_OFFSET[i], st + 2 * @P@_SOS_OFFSET[i]);
        avis_sosf_init(&chf[i], @P@_SOS_NSEC[i], @P@_SOS_F32 + 6 * @P@_SOS_OFFSET[i], stf + 2 * @P@_SOS_OFFSET[i]);
    }
    TIME_MIN(t_d, for (i = 0; i < @P@_SOS_NCHANNELS; ++i)
                      y[k * @P@_NY + @P@_SOS_OUTPUT[i]] = avis_sos_step(&ch[i], u[k * @P@_NU + @P@_SOS_INPUT[i]]));
    TIME_MIN(t_f, for (i = 0; i < @P@_SOS_NCHANNELS; ++i)
                      yf[k * @P@_NY + @P@_SOS_OUTPUT[i]] = avis_sosf_step(&chf[i], uf[k * @P@_NU + @P@_SOS_INPUT[i]]));
#ifdef AVIS_SOSBANK_WORK
    {
#define NW AVIS_SOSBANK_WORK(@P@_SOS_NCHANNELS, @P@_SOS_NSECTIONS_TOTAL - @P@_SOS_NCHANNELS + 1)
        static double work[NW]; static float workf[NW];
        avis_sosbank_t b; avis_sosbankf_t bf;
        if (avis_sosbank_init(&b, @P@_SOS_NCHANNELS, @P@_SOS_NSEC, @P@_SOS_OFFSET, @P@_SOS, @P@_SOS_INPUT,
                              @P@_SOS_OUTPUT, @P@_NU, @P@_NY, work, NW) != AVIS_OK) return 2;
        if (avis_sosbankf_init(&bf, @P@_SOS_NCHANNELS, @P@_SOS_NSEC, @P@_SOS_OFFSET, @P@_SOS_F32, @P@_SOS_INPUT,
                               @P@_SOS_OUTPUT, @P@_NU, @P@_NY, workf, NW) != AVIS_OK) return 2;
        TIME_MIN(t_bd, avis_sosbank_step(&b, u + k * @P@_NU, y2 + k * @P@_NY));
        TIME_MIN(t_bf, avis_sosbankf_step(&bf, uf + k * @P@_NU, yf2 + k * @P@_NY));
        /* same state history on both sides: reset, one ring each, compare bit for bit */
        avis_sosbank_reset(&b); avis_sosbankf_reset(&bf);
        for (i = 0; i < @P@_SOS_NCHANNELS; ++i) { avis_sos_reset(&ch[i]); avis_sosf_reset(&chf[i]); }
        for (k = 0; k < R; ++k) {
            for (i = 0; i < @P@_SOS_NCHANNELS; ++i) {
                y[k * @P@_NY + @P@_SOS_OUTPUT[i]] = avis_sos_step(&ch[i], u[k * @P@_NU + @P@_SOS_INPUT[i]]);
                yf[k * @P@_NY + @P@_SOS_OUTPUT[i]] = avis_sosf_step(&chf[i], uf[k * @P@_NU + @P@_SOS_INPUT[i]]);
            }
            avis_sosbank_step(&b, u + k * @P@_NU, y2 + k * @P@_NY);
            avis_sosbankf_step(&bf, uf + k * @P@_NU, yf2 + k * @P@_NY);
        }
        for (k = 0; k < R * @P@_NY; ++k) mism += (y[k] != y2[k]) + (yf[k] != yf2[k]);
    }
#endif
#else
    avis_ss_t s; avis_ssf_t sf; double w[WORK_N]; float wf[WORK_N];
    avis_ss_init(&s, @P@_NX, @P@_NU, @P@_NY, @P@_A, @P@_B, @P@_C, @P@_D, w);
    avis_ssf_init(&sf, @P@_NX, @P@_NU, @P@_NY, @P@_A_F32, @P@_B_F32, @P@_C_F32, @P@_D_F32, wf);
    TIME_MIN(t_d, avis_ss_step(&s, u + k * @P@_NU, y + k * @P@_NY));
    TIME_MIN(t_f, avis_ssf_step(&sf, uf + k * @P@_NU, yf + k * @P@_NY));
#endif
    for (k = 0; k < R * @P@_NY; ++k) sink += y[k] + yf[k] + y2[k] + yf2[k];
    printf("%.6e %.6e %.6e %.6e %ld %g\n", t_d, t_f, t_bd, t_bf, mism, sink);
    return 0;
}
"""


def controllers():
    np.random.seed(0)  # control.rss draws from numpy's global generator
    w = 2 * np.pi * 80.0
    notch = control.tf([1, 2 * 0.02 * w, w**2], [1, 2 * 0.7 * w, w**2])
    tau = 1 / (2 * np.pi * 400.0)
    pid = control.tf([0.01 + 2 * tau, 2 + 30 * tau, 30.0], [tau, 1.0, 0.0])
    siso = Controller(control.ss(pid * notch), "pid_notch", "bench", (Signal("e", "m"),), (Signal("F", "N"),))
    sysm = control.rss(8, 3, 3)
    sysm = control.ss(sysm.A - 5 * np.eye(8), sysm.B, sysm.C, sysm.D)
    mimo = Controller(sysm, "hinf8", "bench", tuple(Signal(f"y{i}", "m") for i in range(3)), tuple(Signal(f"F{i}", "N") for i in range(3)))
    big = control.rss(24, 8, 8)
    big = control.ss(big.A - 20 * np.eye(24), big.B, big.C, big.D)
    mimo24 = Controller(big, "ss24x8x8", "bench", tuple(Signal(f"y{i}", "m") for i in range(8)),
                        tuple(Signal(f"F{i}", "N") for i in range(8)))
    # a decoupled 6-channel bank, 8th order per channel (4 sections): notch x notch x lead x lowpass
    chans = []
    for k in range(6):
        w1, w2, w3 = 2 * np.pi * (60 + 10 * k), 2 * np.pi * (150 + 20 * k), 2 * np.pi * 400
        n1 = control.tf([1, 2 * 0.02 * w1, w1**2], [1, 2 * 0.5 * w1, w1**2])
        n2 = control.tf([1, 2 * 0.02 * w2, w2**2], [1, 2 * 0.5 * w2, w2**2])
        lp = control.tf([w3**2], [1, 2 * 0.7 * w3, w3**2])
        ll = control.tf([1 / 50, 1], [1 / 500, 1]) * control.tf([1], [1 / 2000, 1])
        chans.append(control.ss(n1 * n2 * lp * ll))
    bank = chans[0]
    for c_ in chans[1:]:
        bank = control.append(bank, c_)
    bank6 = Controller(bank, "bank6x4", "bench", tuple(Signal(f"e{i}", "m") for i in range(6)),
                       tuple(Signal(f"F{i}", "N") for i in range(6)))
    return [(siso, "ss"), (siso, "sos"), (mimo, "ss"), (mimo24, "ss"), (bank6, "sos")]


C_MATVEC = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <time.h>
#define N 64
static double now(void) { struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec + 1e-9 * t.tv_nsec; }
int main(void) {
    static double A[N * N], x[N], y[N];
    long r, reps = 100; int i, j, k; double t0, t, best = 1e30, sink = 0;
    for (i = 0; i < N * N; ++i) A[i] = 1e-3 * (i % 17);
    for (i = 0; i < N; ++i) x[i] = 1.0 / (i + 1);
    for (k = 0; k < 300; ++k) {
        t0 = now();
        for (r = 0; r < reps; ++r) {
            for (i = 0; i < N; ++i) { double acc = 0; for (j = 0; j < N; ++j) acc += A[i * N + j] * x[j]; y[i] = acc; }
            x[r % N] += 1e-9 * y[(r + 1) % N]; sink += y[0];
        }
        t = now() - t0; if (t < best) best = t;
    }
    printf("%.6e %g\n", 2.0 * N * N * reps / best, sink);
    return 0;
}
"""

# 12 independent chains a = a*m + c (one mul, one add: the steps' mix), no FMA under -std=c99
C_PEAK = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <time.h>
#if defined(SCALAR)
#define LANES 1
typedef double vd;
#else
#if defined(__AVX512F__)
#define LANES 8
#elif defined(__AVX__)
#define LANES 4
#else
#define LANES 2
#endif
typedef double vd __attribute__((vector_size(LANES * sizeof(double))));
#endif
static double now(void) { struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec + 1e-9 * t.tv_nsec; }
#define STEP(a) a = a * m + c
int main(void)
{
    volatile double seed = 0.999999;
    vd m, c, a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10, a11;
    long r, reps = 5000; int k; double best = 1e30, t, sink = 0;
    m = (vd){0} + seed; c = (vd){0} + 1e-6 * seed;
    for (k = 0; k < 400; ++k) {
        a0 = m * 0; a1 = a0 + 1; a2 = a0 + 2; a3 = a0 + 3; a4 = a0 + 4; a5 = a0 + 5;
        a6 = a0 + 6; a7 = a0 + 7; a8 = a0 + 8; a9 = a0 + 9; a10 = a0 + 10; a11 = a0 + 11;
        t = now();
        for (r = 0; r < reps; ++r) {
            STEP(a0); STEP(a1); STEP(a2); STEP(a3); STEP(a4); STEP(a5);
            STEP(a6); STEP(a7); STEP(a8); STEP(a9); STEP(a10); STEP(a11);
        }
        t = now() - t; if (t < best) best = t;
        a0 = a0 + a1 + a2 + a3 + a4 + a5 + a6 + a7 + a8 + a9 + a10 + a11;
        sink += ((double *)&a0)[0];
    }
    printf("%.6e %d %g\n", 2.0 * 12 * LANES * reps / best, LANES, sink);
    return 0;
}
"""


def naive_python_per_sample(rt, U: np.ndarray, rounds: int = 30, n: int | None = None) -> float:
    """Seconds per sample of the obvious baseline: a plain-Python per-sample loop on lists
    (minimum over ``rounds`` runs of ``n`` samples, state reset each run; by default ``n`` is
    chosen for ~2 ms rounds, short enough to fit between preemptions on a loaded machine)."""
    if n is None:
        est = naive_python_per_sample(rt, U, rounds=3, n=5)
        n = int(np.clip(2e-3 / est, 10, 200))
    f = rt.file
    Ul = U[:n].tolist()
    best = np.inf
    if f.realization == "sos":
        chans = [(ch["input"], ch["sections"].tolist()) for ch in f.sos]
        for _ in range(rounds):
            t0 = time.perf_counter()
            states = [[[0.0, 0.0] for _ in secs] for _, secs in chans]
            for u in Ul:
                for (i, secs), st in zip(chans, states):
                    x = u[i]
                    for (b0, b1, b2, _, a1, a2), s_ in zip(secs, st):
                        y = b0 * x + s_[0]
                        s_[0] = b1 * x - a1 * y + s_[1]
                        s_[1] = b2 * x - a2 * y
                        x = y
            best = min(best, time.perf_counter() - t0)
        return best / n
    A, B, C, D = (m.tolist() for m in (f.A, f.B, f.C, f.D))
    nx = len(A)
    for _ in range(rounds):
        x = [0.0] * nx
        t0 = time.perf_counter()
        for u in Ul:
            y = [sum(c * xi for c, xi in zip(Ci, x)) + sum(d * ui for d, ui in zip(Di, u)) for Ci, Di in zip(C, D)]
            x = [sum(a * xi for a, xi in zip(Ai, x)) + sum(b * ui for b, ui in zip(Bi, u)) for Ai, Bi in zip(A, B)]
        best = min(best, time.perf_counter() - t0)
    return best / n


def flops_per_step(rt) -> float:
    f = rt.file
    if f.realization == "sos":
        return float(sum(9 * len(ch["sections"]) for ch in f.sos))
    nx, nu, ny = f.A.shape[0], f.B.shape[1], f.C.shape[0]
    return float(2 * (nx * nx + nx * nu + ny * nx + ny * nu))


def _cc(cc: str, flags: str, d: Path, src: str, exe: str, extra=()) -> Path:
    subprocess.run([cc, *flags.split(), "-std=c99", *extra, "-o", exe, src], cwd=d, check=True)
    return d / exe


def measured_rates(cc: str, tmp: Path, flags: str) -> dict:
    """FLOP/s of the serial mat-vec (old bound), the scalar peak and the SIMD peak for ``flags``."""
    d = tmp / ("rates" + flags.replace(" ", "_").replace("=", ""))
    d.mkdir()
    (d / "matvec.c").write_text(C_MATVEC)
    (d / "peak.c").write_text(C_PEAK)
    out = {}
    run = lambda exe: subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.split()
    out["matvec"] = float(run(_cc(cc, flags, d, "matvec.c", "matvec"))[0])
    out["scalar"] = float(run(_cc(cc, flags, d, "peak.c", "scalar", ("-DSCALAR", "-fno-tree-vectorize")))[0])
    r = run(_cc(cc, flags, d, "peak.c", "simd"))
    out["simd"], out["lanes"] = float(r[0]), int(r[1])
    return out


def min_per_sample(fn, n: int, rounds: int) -> float:
    best = np.inf
    for _ in range(rounds):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best / n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=300, help="C rounds (passes over the %d-sample ring) per timing" % RING)
    ap.add_argument("--header", type=Path, default=runtime.header_path(), help="avis_runtime.h to time")
    ap.add_argument("--flags", default=";".join(FLAG_SETS), help="';'-separated C flag sets")
    args = ap.parse_args()
    flag_sets = [f.strip() for f in args.flags.split(";") if f.strip()]
    cc = shutil.which("cc")
    tmp = Path(tempfile.mkdtemp(prefix="avis_bench_"))
    try:
        print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}; header {args.header}")
        rates = {}
        if cc:
            for fl in flag_sets:
                rates[fl] = measured_rates(cc, tmp, fl)
                r = rates[fl]
                print(f"cc {fl:<18}: serial mat-vec {r['matvec']:.3e}, scalar peak {r['scalar']:.3e}, "
                      f"SIMD peak ({r['lanes']} doubles) {r['simd']:.3e} FLOP/s")
        print()
        print(f"{'controller':>14} {'nx':>3} {'FLOP':>5} {'py s/sample':>12} {'scipy s/sample':>14} {'naive s/sample':>14}")
        cases = []
        for c, real in controllers():
            name = f"{c.kind}_{real}"
            paths = export.write(c, tmp, fs_hz=FS, realization=real, basename=name, formats=("json", "h"))
            rt = runtime.load(paths["json"])
            U = np.random.default_rng(1).uniform(-0.5, 0.5, (2000, rt.ninputs))
            t_py = min_per_sample(lambda: rt.run(U[:200]), 200, 10)
            if real == "ss":
                f = rt.file
                t_sp = min_per_sample(lambda: scipy.signal.dlsim((f.A, f.B, f.C, f.D, f.dt), U[:200]), 200, 10)
            else:
                t_sp = min_per_sample(lambda: [scipy.signal.sosfilt(ch["sections"], U[:, ch["input"]]) for ch in rt.file.sos], len(U), 30)
            t_naive = naive_python_per_sample(rt, U)
            print(f"{name:>14} {rt.nstates:>3} {flops_per_step(rt):5.0f} {t_py:12.3e} {t_sp:14.3e} {t_naive:14.3e}", flush=True)
            cases.append((name, real, rt, paths, t_sp, t_naive))
        if not cc:
            print("no C compiler (cc) found: no C rows")
            return
        print()
        print(f"{'controller':>14} {'cc flags':>18} {'C step':>14} {'dbl s/sample':>12} {'flt s/sample':>12} {'samples/s':>10}"
              f" {'naive/C':>8} {'scipy/C':>8} {'C/matvec':>8} {'C/scalar':>8} {'C/SIMD':>7}  bank==sos_step")
        for name, real, rt, paths, t_sp, t_naive in cases:
            flops = flops_per_step(rt)
            for fl in flag_sets:
                d = tmp / f"{name}{fl.replace(' ', '_').replace('=', '')}"
                d.mkdir()
                shutil.copy(paths["h"], d / "ctrl.h")
                shutil.copy(args.header, d / "avis_runtime.h")
                (d / "bench.c").write_text(C_BENCH.replace("@P@", c_identifier(name)).replace("@RING@", str(RING)))
                exe = _cc(cc, fl, d, "bench.c", "bench", ("-Wall", "-Werror"))
                out = subprocess.run([str(exe), str(args.rounds)], capture_output=True, text=True, check=True).stdout.split()
                t_d, t_f, t_bd, t_bf, mism = float(out[0]), float(out[1]), float(out[2]), float(out[3]), int(out[4])
                r = rates[fl]
                variants = [("ss_step" if real == "ss" else "sos_step", t_d, t_f, "")]
                if t_bd > 0:
                    variants.append(("sosbank_step", t_bd, t_bf, "yes" if mism == 0 else f"NO ({mism} differ)"))
                for label, td, tf, eq in variants:
                    print(
                        f"{name:>14} {fl:>18} {label:>14} {td:12.3e} {tf:12.3e} {1 / td:10.3e} {t_naive / td:8.0f} {t_sp / td:8.2f}"
                        f" {td / (flops / r['matvec']):8.2f} {td / (flops / r['scalar']):8.2f} {td / (flops / r['simd']):7.2f}  {eq}",
                        flush=True,
                    )
        print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
        print("py = avis_design.runtime (numpy per sample); naive = plain-Python per-sample loop on lists; scipy: dlsim "
              "for ss, sosfilt (compiled, whole record) for sos; C/matvec, C/scalar, C/SIMD = C double step time over "
              "FLOPs per step / (serial mat-vec rate, scalar peak, SIMD peak) of the same flags")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
