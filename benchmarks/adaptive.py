"""Samples per second of the on-line adaptation updates: FeAF and FxLMS, Python vs C vs plain loops.

FeAF (seed 000 eqs. 22-28, NLMS, modified filtered error; one sample = basis filters, output,
S^-1 error filter, regressor filters, update, divergence check):

* ``avis_design.runtime.adaptive.FeAFRuntime.step`` (the Python runtime, numpy per sample);
* a plain numpy loop: the same matrix-vector products with a full-matrix NLMS update and no
  loops/masks/divergence check (the obvious baseline a user would write);
* ``avis_feaf_step`` of ``avis_design/runtime/avis_adaptive.h`` compiled with ``-std=c99``
  and each of ``--flags`` (default ``-O2`` and ``-O3 -march=native``; time = minimum over
  rounds of one pass over a 1024-sample input ring in cache, as in benchmarks/runtime.py),
  initialised with ``avis_feaf_init_packed`` (the packed fast path; the bound table also
  times the plain ``avis_feaf_init``).

Configurations: the ``stage-on-avis`` set-up of :func:`avis_design.adaptive.feaf.build_setup`
(4 outputs, 12 basis functions, 8 error inputs, S^-1 with 44 states) and a synthetic 6-DOF
case (6 actuators, 6 floor axes -> 12 weak-integrator basis functions + r, r', r'' = 15,
12 error inputs, a 72-state S^-1, every weight adapted).  Target: the C update at >= 10 kHz
for the 6-DOF case with margin.

FxLMS (seed 004): ``avis_fxlms_step`` in C with a fixed secondary-path model V (no probe
noise, plain LMS step; ``avis_fxlms_init_packed``, the bound table also times the plain
``avis_fxlms_init``) and with on-line identification (``avis_fxlms_init_ident_packed``, the
bound table also times the plain ``avis_fxlms_init_ident``: probe noise from avis_probe_unit,
V and a 2-tap tone filter H adapted, NLMS steps: the design's set-up),
each against the Python runtime ``FxLMSRuntime.step`` in the same mode on the same ring; our
vectorised ``FxLMS.command`` + ``update`` with on-line V identification against a plain
per-sample Python loop (:func:`fxlms.reference_step_python`, the same algebra on lists).
Target: the identifying 6x6 update in C at >= 10 kHz with margin.

Arithmetic bound (printed per C row): FLOPs per sample counted from the algorithm
(:func:`feaf_flops`, :func:`fxlms_flops`: every multiply and add of the documented update,
the prospective-weight check and the commit both counted, as the C code does both) over the
SIMD FMA peak of the same flags measured in the same run (``benchmarks/runtime.py``
:func:`measured_peaks`); "%FLOP" = bound time / C time.
Bandwidth bound (printed per C row with the arithmetic one): the bytes an update must move
per sample (:func:`feaf_bytes`, :func:`fxlms_bytes`: every matrix, weight and history read once,
the new values written once) over the cache bandwidth of the same flags measured in the same
run on a buffer of the update's working-set size (``benchmarks/runtime.py``
:func:`measured_bandwidth`: reads by 8 vector sums, writes by an in-place update), the larger
of the read and the written time; the roofline bound is the larger of the arithmetic and the
bandwidth bound; "%FLOP", "%BW", "%roof" = each bound / C time.  With ``valgrind`` the
instructions per sample are counted too (callgrind, difference of 1 and 2 rounds, so
independent of the machine's load; AVX2 build of a ``-march=native`` set, valgrind has no
AVX-512).  ``os.getloadavg()`` is printed before and after.

Usage: ``.venv/bin/python benchmarks/adaptive.py [--samples N] [--rounds R] [--flags "-O2;-O3 -march=native"]
[--no-callgrind]``
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import control
import numpy as np

from avis_design import export, runtime
from avis_design.adaptive import fxlms
from avis_design.controller import Controller, Signal
from avis_design.runtime.adaptive import FeAFRuntime

FS = 5000.0
RING = 1024
# one timing program for both updates: %(kind)s is feaf or fxlms, the sizes come from bench.h
C_BENCH = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "avis_adaptive.h"
#include "bench.h"

static double U[1024][%(nu)s], E[1024][%(ne)s];

static double now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec + 1e-9 * t.tv_nsec;
}

int main(int argc, char **argv)
{
    static double work[BENCH_AD_WORK];
    avis_%(kind)s_config_t cfg = BENCH_AD_CONFIG;
    avis_%(kind)s_t s;
#if defined(BENCH_AD_IDENTIFYING) && BENCH_AD_IDENTIFYING /* the exported header's identification part */
    static double work_id[BENCH_AD_IDENT_WORK];
    avis_fxlms_ident_config_t id = BENCH_AD_IDENT_CONFIG;
#endif
    double y[%(ny)s], best = 1e30, sink = 0.0;
    long rounds = argc > 1 ? atol(argv[1]) : 200, i, k;
    /* stdin: the same 1024-sample ring the Python runtime runs on (u then e per sample) */
    for (k = 0; k < 1024; ++k)
        if (fread(U[k], sizeof(double), %(nu)s, stdin) != %(nu)s ||
            fread(E[k], sizeof(double), %(ne)s, stdin) != %(ne)s) return 2;
#if defined(BENCH_AD_IDENTIFYING) && BENCH_AD_IDENTIFYING && defined(AVIS_BENCH_PACKED)
    static double work_ip[AVIS_FXLMS_IDENT_PACKED_WORK(BENCH)];
    (void)work; (void)work_id;
    if (avis_fxlms_init_ident_packed(&s, &cfg, &id, work_ip, (long)(sizeof work_ip / sizeof work_ip[0])) != AVIS_OK)
        return 3;
#elif defined(BENCH_AD_IDENTIFYING) && BENCH_AD_IDENTIFYING
    (void)work;
    if (avis_fxlms_init_ident(&s, &cfg, &id, work_id) != AVIS_OK) return 3;
#elif defined(AVIS_BENCH_PACKED) /* the packed fast path, work sized from the header's macros */
    static double work_p[AVIS_%(KIND)s_PACKED_WORK(BENCH)];
    (void)work;
    if (avis_%(kind)s_init_packed(&s, &cfg, work_p, (long)(sizeof work_p / sizeof work_p[0])) != AVIS_OK) return 3;
#else
    if (avis_%(kind)s_init(&s, &cfg, work) != AVIS_OK) return 3;
#endif
    for (i = 0; i < rounds; ++i) {
        double t0 = now(), t1;
        for (k = 0; k < 1024; ++k) {
            avis_%(kind)s_step(&s, U[k], E[k], y);
            sink += y[0];
        }
        t1 = now();
        if (t1 - t0 < best) best = t1 - t0;
    }
    printf("%%.9g %%ld %%d %%.6g\n", best / 1024, s.diverged_at, s.adapting, sink);
    return 0;
}
"""
C_SIZES = {"feaf": dict(nu="BENCH_NU", ne="BENCH_AD_NE", ny="BENCH_NY"),
           "fxlms": dict(nu="BENCH_AD_N_REF", ne="BENCH_AD_N_ERR", ny="BENCH_AD_N_ACT")}


def _stable(rng, n, radius=(0.6, 0.995)):
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    return Q @ np.diag(rng.uniform(*radius, n)) @ Q.T


def _ss(A, B, C, D):
    return {"nx": int(A.shape[0]), "A": A.tolist(), "B": B.tolist(), "C": C.tolist(), "D": D.tolist()}


def synthetic_6dof(seed: int = 0, nxe: int = 72) -> tuple[Controller, dict]:
    """A 6-actuator FeAF set-up of the stage-on-avis structure with random stable filters."""
    rng = np.random.default_rng(seed)
    nf, ny, ne = 6, 6, 12
    nu, nb = nf + 3, 2 * nf + 3
    Ab = np.kron(np.eye(nf), np.array([[0.9999, 0.0], [1e-4, 0.9999]]))
    Bb = np.hstack([np.kron(np.eye(nf), np.array([[1e-4], [1e-8]])), np.zeros((2 * nf, 3))])
    Cb = np.vstack([np.kron(np.eye(nf), [[1.0, 0.0]]), np.kron(np.eye(nf), [[0.0, 1.0]]), np.zeros((3, 2 * nf))])
    Db = np.zeros((nb, nu))
    Db[2 * nf:, nf:] = np.eye(3)
    Ae = _stable(rng, nxe)
    Be, Ce, De = rng.standard_normal((nxe, ne)) * 0.1, rng.standard_normal((ny, nxe)) * 0.1, rng.standard_normal((ny, ne))
    group = {"name": "avis6", "outputs": list(range(ny)), "basis": list(range(nb)), "basis_scale": [1.0] * nb,
             "initial_weights": (0.1 * rng.standard_normal((ny, nb))).tolist(), "adapt_mask": [[True] * nb] * ny,
             "error_sign": 1.0, "regressor_filter": {"b": [0.99, -1.98, 0.99], "a": [1.0, -1.97, 0.9702]},
             "mu": 1e-3}
    section = {"kind": "feaf", "fs_hz": FS, "law": "nlms", "law_parameters": {"lam": 1.0, "p0": 1.0, "q": 0.0, "r": 1.0},
               "modified_error": True, "warmup_samples": 0, "divergence_factor": 1e6,
               "error_names": [f"e{i}" for i in range(ne)], "error_units": ["m/s^2"] * ne,
               "basis_filter": _ss(Ab, Bb, Cb, Db), "error_filter": _ss(Ae, Be, Ce, De), "groups": [group]}
    sys_ = control.ss([], [], [], np.zeros((ny, nu)), 1 / FS)
    ctrl = Controller(sys_, "feaf", "synthetic-6dof", tuple(Signal(f"u{i}", "m/s^2") for i in range(nu)),
                      tuple(Signal(f"F{i}", "N") for i in range(ny)), {}, adaptation=section)
    return ctrl, section


def stage_on_avis() -> tuple[Controller, dict]:
    from avis_design import rigs
    from avis_design.adaptive import feaf

    setup = feaf.build_setup(rigs.load("stage-on-avis"), fs_hz=FS)
    run = feaf.adapt(setup, duration_s=0.5, mu=0.02, seed=0)
    section = feaf.adaptation_section(setup, run)
    section["warmup_samples"] = 0  # every timed sample adapts
    section["divergence_factor"] = 1e12  # random error inputs: keep adapting through all rounds
    ctrl = feaf.converged_controller(setup, run.W_converged, run.wa_converged)
    return Controller(ctrl.sys, ctrl.kind, ctrl.rig, ctrl.inputs, ctrl.outputs, {}, adaptation=section), section


def plain_numpy_loop(section: dict, U: np.ndarray, E: np.ndarray) -> float:
    """The obvious baseline: filters as matrix products, full-matrix NLMS, no masks/checks."""
    A, B, C, D = (np.asarray(section["basis_filter"][k], dtype=float) for k in "ABCD")
    Ae, Be, Ce, De = (np.asarray(section["error_filter"][k], dtype=float) for k in "ABCD")
    ny = Ce.shape[0]
    W = np.zeros((ny, C.shape[0]))
    xb, xe, pf = np.zeros(A.shape[0]), np.zeros(Ae.shape[0]), np.zeros(C.shape[0])
    t0 = time.perf_counter()
    for u, e in zip(U, E):
        psi = C @ xb + D @ u
        xb = A @ xb + B @ u
        y = W @ psi
        eps = Ce @ xe + De @ e
        xe = Ae @ xe + Be @ e
        W -= (0.01 / (1.0 + pf @ pf)) * np.outer(eps, pf)
        pf = psi
    assert np.isfinite(y).all()
    return U.shape[0] / (time.perf_counter() - t0)


def python_runtime(path: Path, U: np.ndarray, E: np.ndarray) -> float:
    rt = runtime.load(path)
    assert isinstance(rt, FeAFRuntime)
    t0 = time.perf_counter()
    for u, e in zip(U, E):
        rt.step(u, e)
    rate = U.shape[0] / (time.perf_counter() - t0)
    assert rt.diverged_at is None, "the benchmark data made the Python runtime diverge"
    return rate


def _build(header: Path, workdir: Path, kind: str, flags: str, exe_name: str = "bench") -> Path | None:
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        return None
    if Path(header).resolve() != (workdir / "bench.h").resolve():
        shutil.copy(header, workdir / "bench.h")
    shutil.copy(runtime.header_path(), workdir / "avis_runtime.h")
    shutil.copy(runtime.adaptive_header_path(), workdir / "avis_adaptive.h")
    (workdir / "bench.c").write_text(C_BENCH % {"kind": kind, "KIND": kind.upper(), **C_SIZES[kind]})
    exe = workdir / exe_name
    subprocess.run([cc, *flags.split(), "-std=c99", "-Wall", "-Werror", "-o", str(exe), "bench.c", "-lm"], cwd=workdir,
                   check=True)
    return exe


PACKED_FLAG = "-DAVIS_BENCH_PACKED"  # added to the flags: the timing program runs avis_<kind>_init_packed


def _ring_bytes(U: np.ndarray, E: np.ndarray) -> bytes:
    return np.ascontiguousarray(np.hstack([U[:RING], E[:RING]]), dtype="<f8").tobytes()


def c_instructions(header: Path, workdir: Path, U: np.ndarray, E: np.ndarray, kind: str, flags: str) -> float | None:
    """Instructions per sample of the C update (callgrind: 2 rounds minus 1 round of the ring,
    so set-up cancels; independent of the load), or None without valgrind.  A -march=native
    set is built with -mno-avx512f (valgrind does not decode AVX-512)."""
    import re

    vg = shutil.which("valgrind")
    if vg is None:
        return None
    extra = " -mno-avx512f" if "march=native" in flags else ""
    exe = _build(header, workdir, kind, flags + extra, "bench_cg")
    if exe is None:
        return None
    tot = []
    for rounds in (1, 2):
        out = workdir / f"cg.{rounds}"
        p = subprocess.run([vg, "--tool=callgrind", f"--callgrind-out-file={out}", str(exe), str(rounds)],
                           input=_ring_bytes(U, E), capture_output=True)
        hit = re.search(rb"^(?:summary|totals):\s+(\d+)", out.read_bytes(), re.M) if p.returncode == 0 else None
        if hit is None:
            return None
        tot.append(int(hit.group(1)))
    return (tot[1] - tot[0]) / RING


def c_runtime(header: Path, rounds: int, workdir: Path, U: np.ndarray, E: np.ndarray, kind: str = "feaf",
              flags: str = "-O2") -> float:
    """Compile the timing program for ``kind`` against the exported header with ``-std=c99``
    and ``flags``; C samples/s (NaN without cc).

    An FxLMS header of a section that identifies on line (``BENCH_AD_IDENTIFYING``) runs
    ``avis_fxlms_init_ident`` with the header's ``BENCH_AD_IDENT_CONFIG`` (with ``PACKED_FLAG``
    in ``flags``: ``avis_fxlms_init_ident_packed``)."""
    exe = _build(header, workdir, kind, flags)
    if exe is None:
        return float("nan")
    ring = _ring_bytes(U, E)
    out = subprocess.run([str(exe), str(rounds)], input=ring, capture_output=True, check=True).stdout.split()
    per_sample, diverged_at, adapting = float(out[0]), int(out[1]), int(out[2])
    if diverged_at != -1 or not adapting:
        raise RuntimeError(f"C {kind} benchmark diverged at sample {diverged_at}: the timing would not include updates")
    return 1.0 / per_sample


def bench_feaf(samples: int, rounds: int) -> None:
    print("FeAF update (NLMS, modified error), samples/s:")
    print(f"{'configuration':44s} {'C -O2':>11s} {'Py runtime':>11s} {'numpy loop':>11s} {'C/Py':>7s} {'C/numpy':>8s}  10 kHz?")
    rng = np.random.default_rng(1)
    for name, build in (("stage-on-avis (4 out, 12 basis, 8 err)", stage_on_avis),
                        ("6-DOF (6 out, 15 basis, 12 err)", synthetic_6dof)):
        ctrl, section = build()
        with tempfile.TemporaryDirectory(prefix="avis_bench_ad_") as tmp:
            paths = export.write(ctrl, tmp, fs_hz=FS, formats=("json", "h"), basename="bench")
            nu, ne = ctrl.sys.ninputs, len(section["error_names"])
            # one zero-mean random ring (a non-zero mean is integrated twice by the floor basis)
            ring = rng.standard_normal((RING, nu + ne)) * 1e-4
            ring -= ring.mean(axis=0)
            reps = -(-samples // RING)
            U, E = np.tile(ring[:, :nu], (reps, 1))[:samples], np.tile(ring[:, nu:], (reps, 1))[:samples]
            py = python_runtime(paths["json"], U, E)
            base = plain_numpy_loop(section, U, E)
            c = c_runtime(paths["h"], rounds, Path(tmp), U, E, flags=f"-O2 {PACKED_FLAG}")
        nxe = section["error_filter"]["nx"]
        print(f"{name + f', S^-1 nx={nxe}':44s} {c:11.0f} {py:11.0f} {base:11.0f} {c / py:7.0f} {c / base:8.0f}  "
              f"{'yes' if c >= 1e4 else 'NO'} ({c / 1e4:.0f}x margin)")


def fxlms_case(cfg, ident: bool):
    """(controller, section, ring) of an FxLMS benchmark case (see :func:`bench_fxlms_c`)."""
    R, M, K, Nw, Nv = cfg
    rng = np.random.default_rng(3)
    if ident:
        fx = fxlms.FxLMS(R, M, K, n_w=Nw, n_v=Nv, mu_w=0.01, mu_v=0.1, aux_std=0.1, n_h=2, mu_h=0.01, seed=2)
    else:
        fx = fxlms.FxLMS(R, M, K, n_w=Nw, n_v=Nv, mu_w=1e-6, mu_v=0.0, aux_std=0.0, normalized=False)
    fx.V[...] = 1e-2 * rng.standard_normal(fx.V.shape)
    section = {**fx.state_dict(), "kind": "fxlms", "fs_hz": FS, "reference_names": [f"u{i}" for i in range(R)],
               "error_names": [f"e{i}" for i in range(K)], "error_units": ["m/s^2"] * K,
               "actuator_names": [f"F{i}" for i in range(M)]}
    ctrl = Controller(control.ss([], [], [], np.zeros((M, R)), 1 / FS), "fxlms", "bench",
                      tuple(Signal(f"u{i}", "m/s^2") for i in range(R)), tuple(Signal(f"F{i}", "N") for i in range(M)),
                      {}, adaptation=section)
    ring = rng.standard_normal((RING, R + K)) * 1e-2
    return ctrl, section, ring


def fxlms_flops(cfg, ident: bool, n_h: int = 2, packed: bool = False) -> int:
    """Multiplies and adds per sample of avis_fxlms_step with an error sample (check + commit).

    ``packed`` (identifying only): ``avis_fxlms_init_ident_packed`` computes each new V weight
    once (written into the second model buffer while it is checked), so V counts 3 per weight
    instead of 3 for the check and 3 for the commit; the rest is the same."""
    R, M, K, Nw, Nv = cfg
    f = 2 * M * R * Nw  # command
    g = 2 * K * M * R * Nv + 4 * K * M * R  # filtered reference + running power
    w = 2 * (2 * K * M * R * Nw + 2 * M * R * Nw)  # W: sum over errors and step, check and commit
    if not ident:
        return f + g + w
    eps = 2 * K * M * Nv + K  # modelling error
    h = 2 * R * n_h + 2 * K * R * n_h + K + 2 * 3 * K * R * n_h  # H: power, epsv, check + commit
    v = (1 if packed else 2) * 3 * K * M * Nv  # V: c2v * (epsv * xi) + V, check and commit (packed: once)
    return f + g + w + eps + h + v


def feaf_flops(section: dict) -> int:
    """Multiplies and adds per sample of avis_feaf_step with an error sample and an update."""
    bf, ef = section["basis_filter"], section["error_filter"]
    nu, nb = len(bf["B"][0]) if bf["nx"] else len(bf["D"][0]), len(bf["D"])
    ne, ny = len(ef["D"][0]), len(ef["D"])
    n = 2 * (bf["nx"] + nb) * (bf["nx"] + nu) + 2 * (ef["nx"] + ny) * (ef["nx"] + ne)
    for g in section["groups"]:
        no, k = len(g["outputs"]), len(g["basis"])
        na = int(np.sum(np.asarray(g["adapt_mask"], dtype=bool)))
        n += k + 2 * no * k  # scaled regressor, outputs
        n += no + 2 * no * k + 2 * no + 9 * no  # modified error, H_g(y_g)
        n += 2 * na + 2 * no + 6 * no * k + 3 * na  # power, gain, prospective weights + deviation, commit
        n += 9 * k  # regressor filter
    return n


def fxlms_bytes(cfg, ident: bool, n_h: int = 2, packed: bool = False) -> dict:
    """Bytes avis_fxlms_step with an error sample must move at least (8 per double; each array once).

    ``packed`` (fixed model): ``avis_fxlms_init_packed`` reads each half of the taps of V once
    for two consecutive samples, so V counts n_err n_act (1 + (n_v - 1) // 2) per sample (one
    half and tap 0) instead of n_err n_act n_v (the footprint, the working set the bandwidth is
    measured on, still holds all of V: the halves alternate).

    ``read``: W (n_act n_ref n_w), the u history window (n_ref max(n_w, n_v)), V (n_err n_act
    n_v), the g history (n_err n_act n_ref n_w), u and e; identifying also the probe history
    (n_act n_v) and H (n_err n_ref n_h).  ``written``: W, the new g of the history
    (n_err n_act n_ref, a ring: no shift), u(k) into its history, the command; identifying also
    V, H and the probe sample.  ``footprint`` = read + command (the working set)."""
    R, M, K, Nw, Nv = cfg
    nv_read = 1 + (Nv - 1) // 2 if packed and not ident else Nv
    read = M * R * Nw + R * max(Nw, Nv) + K * M * nv_read + K * M * R * Nw + R + K
    cycle = read + K * M * (Nv - nv_read)  # the arrays touched over two samples: all of V
    written = M * R * Nw + K * M * R + R + M
    if ident:
        read += M * Nv + K * R * n_h
        cycle += M * Nv + K * R * n_h
        written += K * M * Nv + K * R * n_h + M
    return {"read": 8 * read, "written": 8 * written, "footprint": 8 * (cycle + M)}


def feaf_bytes(section: dict) -> dict:
    """Bytes avis_feaf_step with an error sample and an update must move at least.

    ``read`` (doubles unless noted): both filters' ``[C D; A B]`` ((nx + n_out)(nx + n_in)), their
    states and inputs; per loop the weights and their initial values (n_out n_basis each), the
    mask (1 byte per weight, only if some weight is fixed), the basis indices (4 bytes) and
    scales, the output indices (4 bytes), the regressor-filter states and psi_f (3 n_basis), the
    H_g states (3 n_out), the sign, step and the 6 regressor-filter coefficients.  ``written``: the
    filter states, the adapted weights, the regressor and H_g states, the outputs.  Scratch
    vectors an ideal code keeps in registers are not counted.  ``footprint`` = read + outputs."""
    bf, ef = section["basis_filter"], section["error_filter"]
    nu, nb = len(bf["B"][0]) if bf["nx"] else len(bf["D"][0]), len(bf["D"])
    ne, ny = len(ef["D"][0]), len(ef["D"])
    nxb, nxe = bf["nx"], ef["nx"]
    read = 8 * ((nxb + nb) * (nxb + nu) + nxb + nu + (nxe + ny) * (nxe + ne) + nxe + ne)
    written = 8 * (nxb + nxe + ny)
    for g in section["groups"]:
        no, k = len(g["outputs"]), len(g["basis"])
        na = int(np.sum(np.asarray(g["adapt_mask"], dtype=bool)))
        read += 8 * (2 * no * k + k + 3 * k + 3 * no + 2 + 6) + 4 * (k + no) + (no * k if na < no * k else 0)
        written += 8 * (na + 3 * k + 3 * no)
    return {"read": read, "written": written, "footprint": read + 8 * ny}


def bench_fxlms_c(cfg, samples: int, rounds: int, ident: bool = False) -> tuple[float, float]:
    """C avis_fxlms_step vs the Python runtime on the same ring: samples/s.

    ``ident=False``: fixed V, no probe, plain LMS; ``True``: the design's identifying set-up
    (probe aux_std 0.1, V and H (n_h = 2) adapted, NLMS steps mu_w 0.01, mu_v 0.1, mu_h 0.01)."""
    R = cfg[0]
    ctrl, _, ring = fxlms_case(cfg, ident)
    with tempfile.TemporaryDirectory(prefix="avis_bench_fx_") as tmp:
        tmp = Path(tmp)
        paths = export.write(ctrl, tmp, fs_hz=FS, formats=("json", "h"), basename="bench")
        rt = runtime.load(paths["json"], on_divergence="raise")
        t0 = time.perf_counter()
        for k in range(samples):
            rt.step(ring[k % RING, :R], ring[k % RING, R:])
        py = samples / (time.perf_counter() - t0)
        # the packed fast paths: avis_fxlms_init_packed (fixed V) / avis_fxlms_init_ident_packed (identifying)
        c = c_runtime(paths["h"], rounds, tmp, ring[:, :R], ring[:, R:], kind="fxlms", flags=f"-O2 {PACKED_FLAG}")
    return c, py


CONFIGS = {  # name: (n_ref, n_act, n_err, n_w, n_v)
    "SISO, 8 / 128 taps": (1, 1, 1, 8, 128),
    "2 x 2 (seed Fig. 7), 8 / 128 taps": (1, 2, 2, 8, 128),
    "6 x 6, 8 / 128 taps": (1, 6, 6, 8, 128),
}


def bench_vectorised(cfg, n: int, rng) -> float:
    R, M, K, Nw, Nv = cfg
    ctrl = fxlms.FxLMS(R, M, K, n_w=Nw, n_v=Nv, mu_w=1e-4, mu_v=1e-4, aux_std=0.1, normalized=False)
    u = rng.standard_normal((n, R))
    e = rng.standard_normal((n, K))
    t0 = time.perf_counter()
    for k in range(n):
        ctrl.command(u[k])
        ctrl.update(e[k])
    return n / (time.perf_counter() - t0)


def bench_python(cfg, n: int, rng) -> float:
    R, M, K, Nw, Nv = cfg
    W = [[[0.0] * Nw for _ in range(R)] for _ in range(M)]
    V = [[[0.0] * Nv for _ in range(M)] for _ in range(K)]
    u_hist = [[0.0] * max(Nw, Nv) for _ in range(R)]
    xi_hist = [[0.0] * Nv for _ in range(M)]
    g_hist = [[[[0.0] * Nw for _ in range(R)] for _ in range(M)] for _ in range(K)]
    u = rng.standard_normal((n, R)).tolist()
    xi = (0.1 * rng.standard_normal((n, M))).tolist()
    e = rng.standard_normal((n, K)).tolist()
    t0 = time.perf_counter()
    for k in range(n):
        for r in range(R):
            u_hist[r].pop()
            u_hist[r].insert(0, u[k][r])
        for m in range(M):
            xi_hist[m].pop()
            xi_hist[m].insert(0, xi[k][m])
        fxlms.reference_step_python(W, V, u_hist, xi_hist, g_hist, e[k], 1e-4, 1e-4)
    return n / (time.perf_counter() - t0)


def limit(t_flop: float, t_bw: float, margin: float = 0.1) -> str:
    """Which bound of the roofline limits the update: "BW" (bandwidth: the FLOP % cannot exceed
    t_flop / t_bw), "FLOP", or "~both" when they are within ``margin`` of each other."""
    if t_bw > (1 + margin) * t_flop:
        return "BW"
    if t_flop > (1 + margin) * t_bw:
        return "FLOP"
    return "~both"


def bench_bound(rounds: int, flag_sets, callgrind: bool, only=()) -> None:
    """C updates against the arithmetic bound of each flag set, with instruction counts
    (``only``: the cases whose name contains one of these strings, default all)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("_bench_runtime", Path(__file__).with_name("runtime.py"))
    rt_bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(rt_bench)
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        print("no C compiler: no bound table")
        return
    cases = []
    rng = np.random.default_rng(1)
    for name, build in (("FeAF stage-on-avis", stage_on_avis), ("FeAF 6-DOF", synthetic_6dof)):
        ctrl, section = build()
        nu, ne = ctrl.sys.ninputs, len(section["error_names"])
        ring = rng.standard_normal((RING, nu + ne)) * 1e-4
        ring -= ring.mean(axis=0)
        cases.append((name, ctrl, ring[:, :nu], ring[:, nu:], "feaf", feaf_flops(section), feaf_bytes(section)))
    cfg = CONFIGS["6 x 6, 8 / 128 taps"]
    for ident in (False, True):
        ctrl, _, ring = fxlms_case(cfg, ident)
        cases.append((f"FxLMS 6x6 {'identifying' if ident else 'fixed V'}", ctrl, ring[:, :cfg[0]], ring[:, cfg[0]:],
                      "fxlms", fxlms_flops(cfg, ident), fxlms_bytes(cfg, ident)))
    with tempfile.TemporaryDirectory(prefix="avis_bench_bound_") as tmp:
        tmp = Path(tmp)
        peaks = {fl: rt_bench.measured_peaks(cc, tmp, fl) for fl in flag_sets}
        bw_exe, bw_seen = {fl: rt_bench.bandwidth_program(cc, tmp, fl) for fl in flag_sets}, {}
        for fl, r in peaks.items():
            print(f"cc {fl:<18}: SIMD FMA peak ({r['lanes']} doubles) {r['fma']:.3e} FLOP/s (the bound), "
                  f"mul+add peak {r['muladd']:.3e} FLOP/s")
            lv = [(n, rt_bench.measured_bandwidth(bw_exe[fl], n)) for n in rt_bench.BW_LEVELS]
            print(f"{'':22}  cache bandwidth read / update in place, B/s: " +
                  "; ".join(f"{n // 1024} KB {b['read']:.3e} / {b['update']:.3e}" for n, b in lv))
        print(f"{'update':26s} {'init':>6s} {'cc flags':>18s} {'FLOP':>6s} {'KB rd':>6s} {'KB wr':>6s} {'KB set':>6s} "
              f"{'read B/s':>9s} {'C s/sample':>11s} {'FLOP s':>9s} {'BW s':>9s} {'roof s':>9s} {'%FLOP':>6s} "
              f"{'%BW':>6s} {'%roof':>6s} {'% m+a':>6s} {'instr':>7s} {'FLOP/ins':>8s} {'limit':>6s}")
        for name, ctrl, U, E, kind, flops, traffic in cases:
            d = tmp / name.replace(" ", "_")
            d.mkdir()
            paths = export.write(ctrl, d, fs_hz=FS, formats=("json", "h"), basename="bench")
            if only and not any(o.lower() in name.lower() for o in only):
                continue
            for init in ("plain", "packed"):
                if init == "packed" and "identifying" in name:
                    flops = fxlms_flops(cfg, True, packed=True)
                if init == "packed" and "fixed V" in name:
                    traffic = fxlms_bytes(cfg, False, packed=True)
                for fl0 in flag_sets:
                    fl = f"{fl0} {PACKED_FLAG}" if init == "packed" else fl0
                    t = 1.0 / c_runtime(paths["h"], rounds, d, U, E, kind=kind, flags=fl)
                    ins = c_instructions(paths["h"], d, U, E, kind, fl) if callgrind else None
                    ins_s = f"{ins:7.0f} {flops / ins:8.2f}" if ins else f"{'-':>7s} {'-':>8s}"
                    key = (fl0, traffic["footprint"])  # one measurement for the plain and the packed row
                    bw = bw_seen[key] = bw_seen.get(key) or rt_bench.measured_bandwidth(bw_exe[fl0], key[1])
                    t_fl, t_bw = flops / peaks[fl0]["fma"], rt_bench.bandwidth_bound(traffic, bw)
                    t_roof = max(t_fl, t_bw)
                    print(f"{name:26s} {init:>6s} {fl0:>18s} {flops:6d} {traffic['read'] / 1024:6.1f} "
                          f"{traffic['written'] / 1024:6.1f} {traffic['footprint'] / 1024:6.1f} {bw['read']:9.2e} "
                          f"{t:11.3e} {t_fl:9.2e} {t_bw:9.2e} {t_roof:9.2e} {100 * t_fl / t:5.1f}% {100 * t_bw / t:5.1f}% "
                          f"{100 * t_roof / t:5.1f}% {100 * flops / peaks[fl0]['muladd'] / t:5.1f}% {ins_s} "
                          f"{limit(t_fl, t_bw):>6s}", flush=True)
    print("FLOP s = FLOP / SIMD FMA peak of the same flags; BW s = max(KB rd / read bandwidth, KB wr / update "
          "bandwidth), both measured on a buffer of the update's working set (KB set; read B/s printed); roof s = "
          "max(FLOP s, BW s), the roofline bound; %X = X / C time; % m+a = FLOP / mul+add peak / C time "
          "(-std=c99 code has no FMA); instr = instructions per sample (callgrind; AVX2 build for -march=native); "
          "init plain = avis_feaf_init / avis_fxlms_init(_ident), packed = avis_feaf_init_packed / "
          "avis_fxlms_init_packed (fixed V: KB rd counts V half per sample, each half read once for two samples) / "
          "avis_fxlms_init_ident_packed (identifying: FLOP counts each new V weight once, as it computes it); "
          "limit = the larger of FLOP s and BW s (BW: bandwidth-bound, %FLOP cannot exceed FLOP s / BW s; "
          "~both within 10 %)")


def main(argv=None) -> None:
    import os

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=4000)
    ap.add_argument("--rounds", type=int, default=300, help="C: rounds of 1024 samples (minimum taken)")
    ap.add_argument("--flags", default="-O2;-O3 -march=native", help="';'-separated C flag sets of the bound table")
    ap.add_argument("--no-callgrind", action="store_true", help="skip the instruction counts")
    ap.add_argument("--bound-only", action="store_true", help="only the table against the arithmetic bound")
    ap.add_argument("--only", action="append", default=[],
                    help="bound table: only the cases whose name contains this (repeatable; e.g. 'identifying')")
    args = ap.parse_args(argv)
    load = lambda: " ".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"load average before: {load()} ({os.cpu_count()} CPUs)")
    bench_bound(args.rounds, [f.strip() for f in args.flags.split(";") if f.strip()], not args.no_callgrind, args.only)
    if args.bound_only:
        print(f"load average after: {load()}")
        return
    print()
    bench_feaf(args.samples, args.rounds)
    print()
    print("FxLMS update, samples/s: C avis_fxlms_step (fixed V, plain LMS), the Python runtime (FxLMSRuntime:")
    print("command + update, fixed V), our vectorised FxLMS with on-line V identification, the plain Python loop:")
    rng = np.random.default_rng(0)
    print(f"{'configuration':36s} {'C -O2':>10s} {'Py runtime':>11s} {'vectorised':>11s} {'plain loop':>11s} "
          f"{'C/Py rt':>8s} {'vec/plain':>9s}  10 kHz in C?")
    for name, cfg in CONFIGS.items():
        n_py = max(args.samples // (cfg[1] * cfg[2]), 200)
        c, py_rt = bench_fxlms_c(cfg, args.samples, args.rounds)
        vec = bench_vectorised(cfg, args.samples, rng)
        py = bench_python(cfg, n_py, rng)
        print(f"{name:36s} {c:10.0f} {py_rt:11.0f} {vec:11.0f} {py:11.0f} {c / py_rt:8.0f} {vec / py:9.1f}  "
              f"{'yes' if c >= 1e4 else 'NO'} ({c / 1e4:.0f}x)")
    print()
    print("FxLMS with on-line identification (probe noise, V and H (2 taps) adapted, NLMS), samples/s:")
    print(f"{'configuration':36s} {'C ident':>10s} {'Py rt ident':>11s} {'C fixed V':>10s} {'C/Py rt':>8s} "
          f"{'ident/fixed':>11s}  10 kHz in C?")
    for name, cfg in CONFIGS.items():
        c_id, py_id = bench_fxlms_c(cfg, args.samples, args.rounds, ident=True)
        c_fix, _ = bench_fxlms_c(cfg, min(args.samples, 500), args.rounds)
        print(f"{name:36s} {c_id:10.0f} {py_id:11.0f} {c_fix:10.0f} {c_id / py_id:8.0f} {c_id / c_fix:11.2f}  "
              f"{'yes' if c_id >= 1e4 else 'NO'} ({c_id / 1e4:.0f}x)")
    print(f"load average after: {load()}")


if __name__ == "__main__":
    main()
