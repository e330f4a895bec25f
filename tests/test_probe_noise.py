"""The FxLMS probe-noise generator (avis_design/adaptive/probe_noise.py): SplitMix64 integers and
unit-variance Irwin-Hall doubles, the same bits in Python and in C (avis_adaptive.h), white with
the specified variance."""

import shutil
import struct
import subprocess

import numpy as np
import pytest

from avis_design import runtime
from avis_design.adaptive import probe_noise as pn

CC = shutil.which("gcc") or shutil.which("cc")
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler found: the C probe tests are skipped")
CFLAGS = ["-O2", "-std=c99", "-Wall", "-Werror", "-Wextra", "-pedantic"]
MASK = (1 << 64) - 1


def splitmix64_plain(state: int, n: int) -> list[int]:
    """SplitMix64 on Python integers (independent of the numpy uint64 arithmetic)."""
    out = []
    for _ in range(n):
        state = (state + 0x9E3779B97F4A7C15) & MASK
        z = state
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK
        out.append(z ^ (z >> 31))
    return out


def unit_plain(x4: list[int]) -> float:
    """The probe value from four outputs by the documented formula, on Python floats."""
    c = [((x >> 12) + 0.5) * 2.0 ** -52 - 0.5 for x in x4]
    return (((c[0] + c[1]) + c[2]) + c[3]) * 1.7320508075688772


def test_splitmix64_reference_values_and_plain_python():
    # the published first outputs of SplitMix64 from state 0 (e.g. the xoshiro authors' splitmix64.c)
    bits, state = pn.splitmix64(0, 3)
    assert [int(b) for b in bits] == [0xE220A8397B1DCDAF, 0x6E789E6AA1B965F4, 0x06C45D188009454F]
    assert state == 3 * pn.GAMMA & MASK
    for s0 in (1, 12345, MASK, 0x0123456789ABCDEF):
        bits, s1 = pn.splitmix64(s0, 1000)
        assert [int(b) for b in bits] == splitmix64_plain(s0, 1000)
        assert s1 == (s0 + 1000 * pn.GAMMA) & MASK
        assert [int(b) for b in pn.splitmix64(s1, 5)[0]] == splitmix64_plain(s0, 1005)[1000:]  # continues


def test_unit_values_follow_the_formula_bit_for_bit():
    s0 = pn.seed_state(3)
    raw = splitmix64_plain(s0, 4 * 500)
    z = pn.ProbeNoise(1, 3).draw(500)[:, 0]
    expected = np.array([unit_plain(raw[4 * i:4 * i + 4]) for i in range(500)])
    assert np.array_equal(z.view(np.uint64), expected.view(np.uint64))
    # extremes of the integer range stay inside (-2 sqrt 3, 2 sqrt 3) and are symmetric
    lo, hi = pn.unit_from_bits(np.zeros(4, np.uint64)), pn.unit_from_bits(np.full(4, MASK, np.uint64))
    assert lo == -hi and 3.46 < hi < 2 * np.sqrt(3)


def test_multichannel_layout_and_block_boundaries():
    """Channel m of sample k uses outputs 4 (k n_ch + m) .. + 3; next() across blocks == draw()."""
    n_ch, n = 3, 50
    z = pn.ProbeNoise(n_ch, seed=9).draw(n)
    raw = splitmix64_plain(pn.seed_state(9), 4 * n_ch * n)
    assert z[7, 2] == unit_plain(raw[4 * (7 * n_ch + 2):4 * (7 * n_ch + 2) + 4])
    p = pn.ProbeNoise(n_ch, seed=9, block=7)
    rows = np.array([p.next().copy() for _ in range(n)])
    assert np.array_equal(rows, z)
    assert p.state == (pn.seed_state(9) + 4 * n_ch * n * pn.GAMMA) & MASK
    q = pn.ProbeNoise(n_ch, state=p.state)  # continue from a stored position
    assert np.array_equal(q.draw(10), pn.ProbeNoise(n_ch, seed=9).draw(n + 10)[n:])
    assert pn.state_from_hex(pn.state_to_hex(p.state)) == p.state and len(pn.state_to_hex(1)) == 16


def test_statistics_mean_variance_whiteness():
    N = 400_000
    z = pn.ProbeNoise(2, seed=1).draw(N // 2).reshape(-1)  # both channels interleaved: one stream
    se = 1 / np.sqrt(N)
    assert abs(z.mean()) < 4 * se
    # Var z = 1; the standard error of the sample variance is sqrt(E z^4 - 1) / sqrt(N), E z^4 = 2.7
    assert abs(z.var() - 1) < 4 * np.sqrt(1.7) * se
    assert abs(np.mean(z**4) - 2.7) < 0.03  # Irwin-Hall n = 4: excess kurtosis -6/(5 n) = -0.3
    assert np.abs(z).max() < 2 * np.sqrt(3)
    zc = z - z.mean()
    rho = np.array([zc[:-lag] @ zc[lag:] for lag in range(1, 21)]) / (zc @ zc)
    assert np.all(np.abs(rho) < 4 * se), rho
    # neighbouring seeds (states 1 and 2) are not correlated: the output function decorrelates them
    other = pn.ProbeNoise(2, seed=2).draw(N // 2).reshape(-1)
    assert abs(np.corrcoef(z, other)[0, 1]) < 4 * se
    # exact in expectation: Var c_j = (1 - 2^-104) / 12 for the 2^52 symmetric grid points, so
    # Var z = 3 * 4 * Var c_j = 1 to double precision; checked against the grid's own moments
    k = np.arange(2**20, dtype=float)  # a 2^20-point grid of the same form has variance (1 - 2^-40) / 12
    c = (k + 0.5) * 2.0**-20 - 0.5
    assert c.mean() == 0.0 and abs(c.var() * 12 - (1 - 2.0**-40)) < 1e-15


@pytest.mark.parametrize("call, match", [
    (lambda: pn.ProbeNoise(2, seed=-1), r"seed must be an integer in \[0, 2\*\*64\)"),
    (lambda: pn.ProbeNoise(2, seed=2**64), r"seed must be an integer"),
    (lambda: pn.ProbeNoise(2, seed=1.5), r"seed must be an integer"),
    (lambda: pn.ProbeNoise(0), "n_ch must be >= 1"),
    (lambda: pn.ProbeNoise(1, block=0), "block must be >= 1"),
    (lambda: pn.ProbeNoise(1, state=-3), "state must be an integer"),
    (lambda: pn.splitmix64(0, -1), "n must be >= 0"),
    (lambda: pn.unit_from_bits(np.zeros(3, np.uint64)), "4 outputs"),
    (lambda: pn.state_from_hex("xyz"), "16 hex digits"),
])
def test_bad_inputs_name_the_argument(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_seed_none_draws_an_entropy_seed():
    a, b = pn.ProbeNoise(1, seed=None), pn.ProbeNoise(1, seed=None)
    assert a.state != b.state and not np.array_equal(a.draw(5), b.draw(5))


C_DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include "avis_adaptive.h"

/* argv: seed (decimal), n -> stdout: the state, n integers, n unit doubles (from the same state) */
int main(int argc, char **argv)
{
    uint64_t seed, st, st2;
    long n, i;
    if (argc < 3) return 2;
    seed = strtoull(argv[1], NULL, 10);
    n = atol(argv[2]);
    st = st2 = seed; /* SplitMix64: the seed is the state */
    fwrite(&st, sizeof st, 1, stdout);
    for (i = 0; i < n; ++i) { uint64_t x = avis_splitmix64(&st); fwrite(&x, sizeof x, 1, stdout); }
    for (i = 0; i < n; ++i) { double z = avis_probe_unit(&st2); fwrite(&z, sizeof z, 1, stdout); }
    return 0;
}
"""


@pytest.fixture(scope="module")
def c_probe(tmp_path_factory):
    if CC is None:
        pytest.skip("no C compiler")
    d = tmp_path_factory.mktemp("probe_c")
    shutil.copy(runtime.header_path(), d / "avis_runtime.h")
    shutil.copy(runtime.adaptive_header_path(), d / "avis_adaptive.h")
    (d / "probe.c").write_text(C_DRIVER)
    proc = subprocess.run([CC, *CFLAGS, "-o", "probe", "probe.c", "-lm"], cwd=d, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return d / "probe"


@needs_cc
@pytest.mark.parametrize("seed", [0, 1, 12, 2**63 + 5, 2**64 - 1])
def test_c_generator_is_bit_identical(c_probe, seed):
    n = 20_000
    out = subprocess.run([str(c_probe), str(seed), str(n)], capture_output=True, timeout=30).stdout
    assert len(out) == 8 * (1 + 2 * n)
    state = struct.unpack("<Q", out[:8])[0]
    ints = np.frombuffer(out[8:8 + 8 * n], dtype="<u8")
    dbl = np.frombuffer(out[8 + 8 * n:], dtype="<f8")
    assert state == pn.seed_state(seed) == seed
    assert np.array_equal(ints, pn.splitmix64(state, n)[0])
    z = pn.ProbeNoise(1, seed=seed).draw(n)[:, 0]
    assert np.array_equal(dbl.view(np.uint64), z.view(np.uint64))  # the same doubles, bit for bit
    assert 0.95 < float(np.var(dbl)) < 1.05
