"""Tests of the summation kernels of avis_adaptive.h (``avis__dot``, ``avis__dot2``,
``avis__axpy_finite``, ``avis__axpy``, the packed ``avis__pmv`` / ``avis__pmv2`` and the model
passes ``avis__vpass`` / ``avis__vpass_upd`` / ``avis__vpass2`` of the FxLMS packed paths).

The kernels fix the order of the long sums (16 partial sums, fixed combination), so every
build -- SIMD vectors of 2, 4 or 8 lanes, the plain-C99 fallback, the native ISA -- must give
the same bits without FMA contraction; each dot product must lie within the forward error
bound ``n * 2^-53 * sum |a_j b_j|`` of the exact sum (``math.fsum`` of exact products,
computed independently with Python's fractions); ``avis__axpy_finite`` must flag an infinite
or NaN result at any position and pass finite ones.
"""

from __future__ import annotations

import math
import struct
import subprocess
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from c_builds import build_all, needs_cc

pytestmark = needs_cc

# stdin: n, m, then a (n), b (n), c (m), d (m), v (n), scalars cst, e (float64);
# stdout: dot(a, b, n), dot2(a, b, n, c, d, m), axpy_finite(v, cst, e, a, n), then axpy(v, cst, e, a, n)
DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include "avis_adaptive.h"
static int rd(double *p, long n) { return fread(p, sizeof(double), (size_t)n, stdin) == (size_t)n; }
int main(void)
{
    double hdr[2], *a, *b, *c, *d, *v, sc[2], out[3];
    long n, m;
    if (!rd(hdr, 2)) return 2;
    n = (long)hdr[0]; m = (long)hdr[1];
    a = malloc((n + 1) * sizeof *a); b = malloc((n + 1) * sizeof *b); v = malloc((n + 1) * sizeof *v);
    c = malloc((m + 1) * sizeof *c); d = malloc((m + 1) * sizeof *d);
    if (!a || !b || !c || !d || !v) return 3;
    if (!rd(a, n) || !rd(b, n) || !rd(c, m) || !rd(d, m) || !rd(v, n) || !rd(sc, 2)) return 4;
    out[0] = avis__dot(a, b, (int)n);
    out[1] = avis__dot2(a, b, (int)n, c, d, (int)m);
    out[2] = avis__axpy_finite(v, sc[0], sc[1], a, (int)n);
    avis__axpy(v, sc[0], sc[1], a, (int)n);
    fwrite(out, sizeof(double), 3, stdout);
    fwrite(v, sizeof(double), (size_t)n, stdout);
    return 0;
}
"""


@pytest.fixture(scope="module")
def drivers(tmp_path_factory):
    root = tmp_path_factory.mktemp("adkern")
    return build_all(root, DRIVER, adaptive=True, libs=["-lm"])


def _run(exe, a, b, c, d, v, cst, e):
    payload = np.concatenate([[len(a), len(c)], a, b, c, d, v, [cst, e]]).astype("<f8").tobytes()
    proc = subprocess.run([str(exe)], input=payload, capture_output=True, timeout=30)
    assert proc.returncode == 0, proc.returncode
    out = np.frombuffer(proc.stdout, dtype="<f8")
    return out[:3], out[3:]


def _exact_dot(a, b) -> float:
    return float(sum(Fraction(x) * Fraction(y) for x, y in zip(a, b)))


def _bits(x) -> bytes:
    return struct.pack("<" + "d" * len(x), *x)


LENGTHS = [0, 1, 3, 4, 7, 8, 12, 15, 16, 17, 24, 28, 31, 33, 72, 128, 768, 1001]


@pytest.mark.parametrize("n", LENGTHS)
def test_kernels_same_bits_in_every_build_and_within_the_error_bound(drivers, n):
    rng = np.random.default_rng(n)
    a, b, v = rng.standard_normal(n), rng.standard_normal(n), rng.standard_normal(n)
    m = (n * 7) % 19
    c, d = rng.standard_normal(m), rng.standard_normal(m)
    results = {key: _run(exe, a, b, c, d, v, 0.3, -1.7) for key, exe in drivers.items()}
    ref_out, ref_v = results["novec"]
    for key, (out, vv) in results.items():
        assert _bits(out) == _bits(ref_out), key
        assert _bits(vv) == _bits(ref_v), key
    dot, dot2, finite = ref_out
    eps = 2.0**-53
    scale = float(np.sum(np.abs(a * b)))
    assert abs(dot - _exact_dot(a, b)) <= n * eps * scale + 1e-300
    scale2 = scale + float(np.sum(np.abs(c * d)))
    assert abs(dot2 - (_exact_dot(a, b) + _exact_dot(c, d))) <= (n + m) * eps * scale2 + 1e-300
    assert finite == 1.0
    # axpy: v + c * (e * x) elementwise, each operation rounded once (numpy does the same)
    assert _bits(ref_v) == _bits(v + 0.3 * (-1.7 * a))


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(n=st.integers(1, 90), pos=st.integers(0, 10**6), kind=st.sampled_from(["inf", "-inf", "nan", "overflow"]))
def test_axpy_finite_flags_any_non_finite_result(drivers, n, pos, kind):
    rng = np.random.default_rng(n)
    a, v = rng.standard_normal(n), rng.standard_normal(n)
    j = pos % n
    if kind == "overflow":  # finite inputs whose update overflows
        v[j], a[j] = 1e308, 1e308
    else:
        a[j] = float(kind)
    out, _ = _run(drivers["isa"], a, a, a[:0], a[:0], v, 1.0, 10.0)
    assert out[2] == 0.0
    out, _ = _run(drivers["native"], a, a, a[:0], a[:0], v, 1.0, 10.0)
    assert out[2] == 0.0


def test_dot_differs_from_serial_sum_by_rounding_only(drivers):
    """A sum with heavy cancellation: the lane order and the serial order both stay within
    the bound, and the bound is informative (far below the terms' size)."""
    n = 1000
    rng = np.random.default_rng(11)
    a = rng.standard_normal(n) * 1e3
    b = np.tile([1.0, -1.0], n // 2) * (1 + 1e-9 * rng.standard_normal(n))
    (dot, _, _), _ = _run(drivers["isa"], a, b, a[:0], a[:0], a, 0.0, 0.0)
    exact = _exact_dot(a, b)
    serial = 0.0
    for x, y in zip(a, b):
        serial += x * y
    bound = n * 2.0**-53 * float(np.sum(np.abs(a * b)))
    assert abs(dot - exact) <= bound and abs(serial - exact) <= bound
    assert bound < 1e-9 * float(np.sum(np.abs(a * b)))
    assert math.isfinite(dot)


# stdin: n (rows), ncol, then A (n x ncol row-major) and v (ncol); stdout: z = A v (n) through
# avis__pack + avis__pmv, the packed kernel of avis_feaf_init_packed / avis_fxlms_init_packed
PMV_DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include "avis_adaptive.h"
static int rd(double *p, long n) { return fread(p, sizeof(double), (size_t)n, stdin) == (size_t)n; }
int main(void)
{
    double hdr[2], *A, *v, *M, *z;
    long n, m, rows;
    if (!rd(hdr, 2)) return 2;
    n = (long)hdr[0]; m = (long)hdr[1];
    rows = AVIS_PMV_PAD_(n);
    if (rows > AVIS_PMV_ROWS(n) || rows < n) return 5;
    A = malloc((n * m + 1) * sizeof *A); v = malloc((m + 1) * sizeof *v);
    M = calloc((size_t)(AVIS_PMV_ROWS(n) * m + 1), sizeof *M); z = malloc((AVIS_PMV_ROWS(n) + 1) * sizeof *z);
    if (!A || !v || !M || !z) return 3;
    if (!rd(A, n * m) || !rd(v, m)) return 4;
    avis__pack(M, rows, 0, 0, A, n, m, m);
    avis__pmv(M, rows, m, v, z);
    fwrite(z, sizeof(double), (size_t)n, stdout);
    return 0;
}
"""


@pytest.fixture(scope="module")
def pmv_drivers(tmp_path_factory):
    return build_all(tmp_path_factory.mktemp("adpmv"), PMV_DRIVER, adaptive=True, libs=["-lm"])


def _pmv(exe, A, v):
    payload = np.concatenate([[A.shape[0], A.shape[1]], A.ravel(), v]).astype("<f8").tobytes()
    proc = subprocess.run([str(exe)], input=payload, capture_output=True, timeout=30)
    assert proc.returncode == 0, proc.returncode
    return np.frombuffer(proc.stdout, dtype="<f8")


def _serial_rows(A, v):
    """Each row summed from 0.0 in column order, one rounding per product and per add (the
    order the packed kernel documents; Python floats are IEEE doubles)."""
    out = []
    for row in A.tolist():
        acc = 0.0
        for a, x in zip(row, v.tolist()):
            acc += a * x
        out.append(acc)
    return np.array(out)


@pytest.mark.parametrize("n, m", [(1, 1), (3, 5), (7, 12), (8, 8), (9, 3), (36, 128), (45, 49), (78, 84), (130, 17)])
def test_packed_matvec_is_the_serial_row_sum_in_every_build(pmv_drivers, n, m):
    """avis__pmv (rows in lanes, chunks of up to 8 vectors, zero padding rows): every row is the
    serial sum of avis_ss_step, bit for bit, in every build (2, 4, 8 lanes, no vectors, native)."""
    rng = np.random.default_rng(100 * n + m)
    A, v = rng.standard_normal((n, m)), rng.standard_normal(m)
    ref = _serial_rows(A, v)
    for key, exe in pmv_drivers.items():
        assert _bits(_pmv(exe, A, v)) == _bits(ref), key
    # and within the forward error bound of the exact sum (independent of the order)
    for i in range(n):
        exact = _exact_dot(A[i], v)
        assert abs(ref[i] - exact) <= m * 2.0**-53 * float(np.sum(np.abs(A[i] * v))) + 1e-300


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(n=st.integers(1, 70), m=st.integers(1, 40), seed=st.integers(0, 2**32 - 1))
def test_packed_matvec_property(pmv_drivers, n, m, seed):
    rng = np.random.default_rng(seed)
    A, v = rng.standard_normal((n, m)) * 10.0 ** rng.integers(-3, 4, (n, 1)), rng.standard_normal(m)
    assert _bits(_pmv(pmv_drivers["isa"], A, v)) == _bits(_serial_rows(A, v))


# ---- the roofline inputs of benchmarks/adaptive.py and benchmarks/runtime.py ------------------
def _bench(name):
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"_bench_{name}", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@settings(max_examples=25, deadline=None)
@given(R=st.integers(1, 3), M=st.integers(1, 4), K=st.integers(1, 4), Nw=st.integers(1, 12), Nv=st.integers(1, 40),
       n_h=st.integers(0, 3), ident=st.booleans())
def test_fxlms_bytes_are_the_arrays_of_the_python_update(R, M, K, Nw, Nv, n_h, ident):
    """fxlms_bytes (from the dimensions) against the arrays of the Python FxLMS object: every
    array the update reads once, the new values written once."""
    from avis_design.adaptive import fxlms

    n_h = min(n_h, max(Nw, Nv))
    fx = fxlms.FxLMS(R, M, K, n_w=Nw, n_v=Nv, mu_w=1e-3, mu_v=0.1 if ident else 0.0, aux_std=0.1 if ident else 0.0,
                     n_h=n_h if ident else 0, mu_h=0.01)
    got = _bench("adaptive").fxlms_bytes((R, M, K, Nw, Nv), ident, n_h=n_h)
    read = fx.W.size + fx.u_hist.size + fx.V.size + fx.g_hist.size + R + K
    written = fx.W.size + fx.g_hist[..., 0].size + R + M
    if ident:
        read += fx.xi_hist.size + fx.H.size
        written += fx.V.size + fx.H.size + M
    assert got == {"read": 8 * read, "written": 8 * written, "footprint": 8 * (read + M)}


def test_fxlms_bytes_6x6_fixed_model_exceeds_l1():
    """The 6 x 6 fixed-V case of the benchmark: V alone is 36 KB (the published case's
    working set, 39.7 KB, lives in a 1 MB L2 behind a 32 KB L1d)."""
    b = _bench("adaptive").fxlms_bytes((1, 6, 6, 8, 128), False)
    assert b["read"] == 8 * (48 + 128 + 4608 + 288 + 1 + 6) == 40632
    assert b["written"] == 8 * (48 + 36 + 1 + 6)


def test_feaf_bytes_count_the_section_arrays():
    """feaf_bytes (from the dimensions) against the sizes of the section's own arrays."""
    bench = _bench("adaptive")
    _, section = bench.synthetic_6dof(seed=1, nxe=20)
    mask = [list(row) for row in section["groups"][0]["adapt_mask"]]  # distinct rows
    mask[0][0] = False  # a partial mask: 1 byte per weight read
    section["groups"][0]["adapt_mask"] = mask
    got = bench.feaf_bytes(section)
    bf, ef = section["basis_filter"], section["error_filter"]
    mats = sum(np.size(f[k]) for f in (bf, ef) for k in "ABCD")
    g = section["groups"][0]
    w = np.size(g["initial_weights"])
    nb, no = len(g["basis"]), len(g["outputs"])
    nu, ne, ny = np.shape(bf["D"])[1], np.shape(ef["D"])[1], np.shape(ef["D"])[0]
    read = 8 * (mats + bf["nx"] + ef["nx"] + nu + ne + 2 * w + nb + 3 * nb + 3 * no + 2 + 6) + 4 * (nb + no) + w
    written = 8 * (bf["nx"] + ef["nx"] + ny + (w - 1) + 3 * nb + 3 * no)
    assert got == {"read": read, "written": written, "footprint": read + 8 * ny}
    g["adapt_mask"][0][0] = True  # every weight adapted: no mask read
    assert bench.feaf_bytes(section)["read"] == read - w


def test_state_space_bytes_and_bandwidth_bound():
    """bytes_per_step of a state-space file is (nx + ny)(nx + nu) coefficients + state + input
    read, state + output written; the bandwidth bound is the larger of the two times."""
    import types

    rb = _bench("runtime")
    f = types.SimpleNamespace(realization="ss", A=np.zeros((24, 24)), B=np.zeros((24, 8)), C=np.zeros((8, 24)))
    b = rb.bytes_per_step(types.SimpleNamespace(file=f))
    assert b == {"read": 8 * (32 * 32 + 24 + 8), "written": 8 * 32, "footprint": 8 * (32 * 32 + 32 + 8)}
    bw = {"read": 1e11, "update": 2e10}
    assert rb.bandwidth_bound(b, bw) == pytest.approx(max(b["read"] / 1e11, b["written"] / 2e10), rel=1e-15)
    assert rb.bandwidth_bound({"read": 8e3, "written": 8}, bw) == pytest.approx(8e-8, rel=1e-15)


def test_bandwidth_kernel_runs_and_rejects_a_bad_size(tmp_path):
    """The streaming kernel builds with -std=c99 -Wall -Werror, times whole vectors of at least
    the bytes asked for, and an L1-sized buffer reads at least as fast as an L2-sized one within
    the noise of a loaded machine (30 %); nbytes < 1 is refused by name."""
    import shutil

    rb = _bench("runtime")
    exe = rb.bandwidth_program(shutil.which("cc"), tmp_path, "-O2")
    small, big = rb.measured_bandwidth(exe, 1000, timings=30), rb.measured_bandwidth(exe, 512 * 1024, timings=10)
    assert small["bytes"] >= 1000 and small["bytes"] % (64 * small["lanes"]) == 0
    for r in (small, big):
        assert 1e8 < r["read"] < 1e13 and 1e8 < r["update"] < 1e13
    assert small["read"] > 0.7 * big["read"]
    with pytest.raises(ValueError, match="nbytes"):
        rb.measured_bandwidth(exe, 0)


# ---- the kernels of the FxLMS packed paths: avis__pmv2 (fixed V: two samples per pass over V)
# and avis__vpass / avis__vpass_upd (identifying: eps and g in one pass, the pending V step) ----
# stdin: n, m, then A (n x m), v, w (m each), a (m), x (m + 1), y (m), se (16), te, c, e;
# stdout: pmv2 z, y (n each); vpass g, se (16), te; the reference avis__dot_acc / avis__dot of the
# same; vpass_upd g, the new a (m), se, te; the reference avis__axpy + avis__dot_acc / avis__dot;
# then for upd = 0, 1: avis__vpass2 on the rows a and w (g, g2, both rows, se, se2) and the same
# by avis__vpass(_upd) row by row
PASS_DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "avis_adaptive.h"
static int rd(double *p, long n) { return fread(p, sizeof(double), (size_t)n, stdin) == (size_t)n; }
static void wr(const double *p, long n) { fwrite(p, sizeof(double), (size_t)n, stdout); }
int main(void)
{
    double hdr[2], *A, *v, *w, *M, *z, *yz, *a, *a2, *x, *y, se0[17], se[17], sc[2], g;
    long n, m, rows;
    int upd;
    if (!rd(hdr, 2)) return 2;
    n = (long)hdr[0]; m = (long)hdr[1];
    rows = AVIS_PMV_PAD_(n);
    A = malloc((n * m + 1) * sizeof *A); v = malloc((m + 1) * sizeof *v); w = malloc((m + 1) * sizeof *w);
    M = calloc((size_t)(AVIS_PMV_ROWS(n) * m + 1), sizeof *M);
    z = malloc((AVIS_PMV_ROWS(n) + 1) * sizeof *z); yz = malloc((AVIS_PMV_ROWS(n) + 1) * sizeof *yz);
    a = malloc((m + 1) * sizeof *a); a2 = malloc((m + 1) * sizeof *a2); x = malloc((m + 2) * sizeof *x);
    y = malloc((m + 1) * sizeof *y);
    if (!A || !v || !w || !M || !z || !yz || !a || !a2 || !x || !y) return 3;
    if (!rd(A, n * m) || !rd(v, m) || !rd(w, m) || !rd(a, m) || !rd(x, m + 1) || !rd(y, m) || !rd(se0, 17) ||
        !rd(sc, 2)) return 4;
    avis__pack(M, rows, 0, 0, A, n, m, m);
    avis__pmv2(M, rows, m, v, w, z, yz);
    wr(z, n); wr(yz, n);
    memcpy(se, se0, sizeof se);
    g = avis__vpass(se, se + 16, a, x, y, (int)m);
    wr(&g, 1); wr(se, 17);
    memcpy(se, se0, sizeof se);
    avis__dot_acc(se, se + 16, a, x, (int)m);
    g = avis__dot(a, y, (int)m);
    wr(&g, 1); wr(se, 17);
    memcpy(a2, a, (size_t)m * sizeof *a);
    memcpy(se, se0, sizeof se);
    g = avis__vpass_upd(a2, sc[0], sc[1], x + 1, se, se + 16, x, y, (int)m);
    wr(&g, 1); wr(a2, m); wr(se, 17);
    memcpy(a2, a, (size_t)m * sizeof *a);
    memcpy(se, se0, sizeof se);
    avis__axpy(a2, sc[0], sc[1], x + 1, (int)m);
    avis__dot_acc(se, se + 16, a2, x, (int)m);
    g = avis__dot(a2, y, (int)m);
    wr(&g, 1); wr(a2, m); wr(se, 17);
    for (upd = 0; upd < 2; ++upd) { /* avis__vpass2 on rows a and w, then each row on its own */
        double g2[2], se2[17], *b2 = malloc((m + 1) * sizeof *b2);
        if (!b2) return 3;
        memcpy(a2, a, (size_t)m * sizeof *a); memcpy(b2, w, (size_t)m * sizeof *w);
        memcpy(se, se0, sizeof se); memcpy(se2, se0, sizeof se2);
        avis__vpass2(a2, b2, upd, sc[0], sc[1], -sc[1], x + 1, se, se + 16, se2, se2 + 16, x, y, (int)m, g2,
                     g2 + 1);
        wr(g2, 2); wr(a2, m); wr(b2, m); wr(se, 17); wr(se2, 17);
        memcpy(a2, a, (size_t)m * sizeof *a); memcpy(b2, w, (size_t)m * sizeof *w);
        memcpy(se, se0, sizeof se); memcpy(se2, se0, sizeof se2);
        g2[0] = upd ? avis__vpass_upd(a2, sc[0], sc[1], x + 1, se, se + 16, x, y, (int)m)
                    : avis__vpass(se, se + 16, a2, x, y, (int)m);
        g2[1] = upd ? avis__vpass_upd(b2, sc[0], -sc[1], x + 1, se2, se2 + 16, x, y, (int)m)
                    : avis__vpass(se2, se2 + 16, b2, x, y, (int)m);
        wr(g2, 2); wr(a2, m); wr(b2, m); wr(se, 17); wr(se2, 17);
        free(b2);
    }
    return 0;
}
"""


@pytest.fixture(scope="module")
def pass_drivers(tmp_path_factory):
    return build_all(tmp_path_factory.mktemp("adpass"), PASS_DRIVER, adaptive=True, libs=["-lm"])


def _pass(exe, n, m, seed):
    rng = np.random.default_rng(seed)
    A, v, w = rng.standard_normal((n, m)), rng.standard_normal(m), rng.standard_normal(m)
    a, x, y = rng.standard_normal(m), rng.standard_normal(m + 1), rng.standard_normal(m)
    se0 = rng.standard_normal(17)  # partial sums carried in from an earlier row, and the tail sum
    payload = np.concatenate([[n, m], A.ravel(), v, w, a, x, y, se0, [0.3, -1.7]]).astype("<f8").tobytes()
    proc = subprocess.run([str(exe)], input=payload, capture_output=True, timeout=30)
    assert proc.returncode == 0, proc.returncode
    out = np.frombuffer(proc.stdout, dtype="<f8")
    k2 = 2 + 2 * m + 34
    cuts = np.cumsum([n, n, 18, 18, 1 + m + 17, 1 + m + 17, k2, k2, k2])
    z, yz, vp, vp_ref, up, up_ref, p0, p0_ref, p1, p1_ref = np.split(out, cuts)
    return (A, v, w), z, yz, vp, vp_ref, up, up_ref, p0, p0_ref, p1, p1_ref


@pytest.mark.parametrize("n, m", [(1, 1), (7, 12), (36, 64), (36, 63), (45, 17), (130, 9)])
def test_packed_two_sample_matvec_and_model_pass_same_bits_in_every_build(pass_drivers, n, m):
    """avis__pmv2 = two serial row sums (z = A v, y = A w, as avis__pmv), avis__vpass /
    avis__vpass_upd = avis__dot_acc + avis__dot (after avis__axpy for the pending step) and
    avis__vpass2 = avis__vpass(_upd) on each of its two rows: the same bits as those references, in every build (2, 4, 8 lanes, no vectors, native), for lengths
    with and without trailing terms (m mod 16)."""
    outs = {key: _pass(exe, n, m, 7 * n + m) for key, exe in pass_drivers.items()}
    (A, v, w), *ref = outs["novec"]
    assert _bits(ref[0]) == _bits(_serial_rows(A, v)) and _bits(ref[1]) == _bits(_serial_rows(A, w))
    assert _bits(ref[2]) == _bits(ref[3]) and _bits(ref[4]) == _bits(ref[5])
    assert _bits(ref[6]) == _bits(ref[7]) and _bits(ref[8]) == _bits(ref[9])  # avis__vpass2 = two rows alone
    for key, (_, *got) in outs.items():
        for a_, b_ in zip(got, ref):
            assert _bits(a_) == _bits(b_), key
