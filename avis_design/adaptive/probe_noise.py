"""The FxLMS probe noise: a specified generator that Python and C reproduce bit for bit.

Seed 004's on-line secondary-path identification (eqs. 4.6, 4.10, 4.17 with the auxiliary
noise of :mod:`avis_design.adaptive.fxlms`) needs a white probe xi of known variance
``aux_std**2`` on every actuator.  numpy's generators cannot be reproduced in the C runtime
(``avis_design/runtime/avis_adaptive.h``), so the probe is drawn from this generator, written
out here and in C (``avis_splitmix64``, ``avis_probe_unit``) with the same integer and
floating-point operations in the same order.

Integers: **SplitMix64** (Steele, Lea & Flood, "Fast splittable pseudorandom number
generators", OOPSLA 2014; the seeding generator of xoshiro/Java's SplittableRandom), all
arithmetic modulo 2**64::

    state <- state + 0x9E3779B97F4A7C15
    z = state
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9
    z = (z ^ (z >> 27)) * 0x94D049BB133111EB
    output z ^ (z >> 31)

Chosen because the state is one 64-bit word that advances by a constant: the n-th output
depends only on ``state + n * gamma``, so numpy draws whole blocks with vectorised uint64
arithmetic (wrap-around is the intended modulo), a position is one integer (stored in the
controller file as 16 hex digits) and it passes BigCrush.  A user seed is the initial state,
as in the reference implementation and Java's ``SplittableRandom(seed)`` (:func:`seed_state`);
the output function decorrelates neighbouring seeds (tested).

Doubles: each probe value is an **Irwin-Hall sum of four uniforms**, scaled to unit variance::

    c_j = ((x_j >> 12) + 0.5) * 2**-52 - 0.5        in (-1/2, 1/2), j = 0..3 (four outputs)
    z   = (((c_0 + c_1) + c_2) + c_3) * sqrt(3)     (sqrt(3) = 1.7320508075688772)

Why not Box-Muller: it needs log, cos and sin, whose last bit differs between libm and
numpy's SIMD loops; every operation above is an IEEE-754 add or multiply (correctly
rounded, the c_j even exact), so C (without FMA contraction, as ``-std=c99`` compiles) and
numpy give identical doubles.  The probe only has to be white with a known power (the LMS
update of V uses second-order statistics); the sum of four is close to Gaussian (excess
kurtosis -0.3) and bounded, |z| < 2 sqrt(3) = 3.46 (no rare large actuator spikes).

Moments: c_j is uniform on the 2**52 points (k + 1/2) 2**-52 - 1/2, symmetric about 0, so
E z = 0 exactly and Var c_j = (1 - 2**-104) / 12, hence Var z = 3 (1 - 2**-104) / 3 = 1 up
to the rounding of sqrt(3) (relative 1e-16): E xi^2 = aux_std^2.  Channel m of sample k
uses outputs 4 (k n_ch + m) .. 4 (k n_ch + m) + 3 (sample-major, then channel).

Library use: numpy (uint64 arrays, vectorised over blocks); the generator is our code.
"""

from __future__ import annotations

import math
import secrets

import numpy as np

__all__ = ["GAMMA", "N_SUM", "SQRT3", "ProbeNoise", "seed_state", "splitmix64", "unit_from_bits"]

MASK64 = (1 << 64) - 1
GAMMA = 0x9E3779B97F4A7C15
_M1 = 0xBF58476D1CE4E5B9
_M2 = 0x94D049BB133111EB
N_SUM = 4  # uniforms per probe value
SQRT3 = math.sqrt(3.0)  # 1.7320508075688772, the same literal in avis_adaptive.h
_TWO_M52 = 2.0 ** -52


def _mix(z: np.ndarray) -> np.ndarray:
    """SplitMix64's output function on a uint64 array (wraps modulo 2**64)."""
    z = (z ^ (z >> np.uint64(30))) * np.uint64(_M1)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(_M2)
    return z ^ (z >> np.uint64(31))


def seed_state(seed: int) -> int:
    """Initial state for a user seed 0 <= seed < 2**64: the seed itself (SplitMix64's convention)."""
    return _check_state(seed, "seed")


def splitmix64(state: int, n: int) -> tuple[np.ndarray, int]:
    """The next ``n`` outputs (uint64 array) from ``state`` and the state after them."""
    state = _check_state(state)
    if int(n) < 0:
        raise ValueError(f"probe noise: n must be >= 0, got {n}")
    with np.errstate(over="ignore"):
        z = np.uint64(state) + np.uint64(GAMMA) * np.arange(1, int(n) + 1, dtype=np.uint64)
    return _mix(z), (state + int(n) * GAMMA) & MASK64


def unit_from_bits(x: np.ndarray) -> np.ndarray:
    """Unit-variance probe values from uint64 outputs, shape (..., 4) -> (...) (module doc)."""
    x = np.asarray(x, dtype=np.uint64)
    if x.shape[-1:] != (N_SUM,):
        raise ValueError(f"probe noise: the last axis must hold {N_SUM} outputs, got shape {x.shape}")
    c = ((x >> np.uint64(12)).astype(np.float64) + 0.5) * _TWO_M52 - 0.5  # exact
    return (((c[..., 0] + c[..., 1]) + c[..., 2]) + c[..., 3]) * SQRT3


def _check_state(state, what: str = "state") -> int:
    if isinstance(state, bool) or not isinstance(state, (int, np.integer)) or not 0 <= int(state) <= MASK64:
        raise ValueError(f"probe noise: {what} must be an integer in [0, 2**64), got {state!r}")
    return int(state)


def state_to_hex(state: int) -> str:
    """The state as 16 lower-case hex digits (how the controller file stores it: JSON-safe)."""
    return f"{_check_state(state):016x}"


def state_from_hex(text: str) -> int:
    if not isinstance(text, str) or len(text) != 16 or any(ch not in "0123456789abcdefABCDEF" for ch in text):
        raise ValueError(f"probe noise: state must be 16 hex digits, got {text!r}")
    return int(text, 16)


class ProbeNoise:
    """Unit-variance white probe values for ``n_ch`` channels, drawn in vectorised blocks.

    ``seed`` (int in [0, 2**64) or None for an OS-entropy seed) or ``state`` (a generator
    position, e.g. :attr:`state` of another instance; takes precedence).  :meth:`next`
    returns the (n_ch,) values of the next sample; :attr:`state` is the position of the
    next unused value, so ``ProbeNoise(n_ch, state=p.state)`` continues ``p`` exactly.
    """

    def __init__(self, n_ch: int, seed: int | None = 0, *, state: int | None = None, block: int = 4096):
        if isinstance(n_ch, bool) or int(n_ch) < 1:
            raise ValueError(f"probe noise: n_ch must be >= 1, got {n_ch!r}")
        if int(block) < 1:
            raise ValueError(f"probe noise: block must be >= 1, got {block!r}")
        self.n_ch, self.block = int(n_ch), int(block)
        if state is None:
            state = seed_state(secrets.randbits(64) if seed is None else seed)
        self._start = _check_state(state)  # position of row 0 of the current block
        self._rows = np.zeros((0, self.n_ch))
        self._i = 0

    @property
    def state(self) -> int:
        """Generator position of the next unused value (sample-major, N_SUM outputs per value)."""
        return (self._start + self._i * self.n_ch * N_SUM * GAMMA) & MASK64

    def draw(self, n: int) -> np.ndarray:
        """The next ``n`` samples (n, n_ch), advancing the position."""
        bits, end = splitmix64(self.state, int(n) * self.n_ch * N_SUM)
        self._start, self._rows, self._i = end, self._rows[:0], 0
        out = unit_from_bits(bits.reshape(int(n), self.n_ch, N_SUM))
        return out

    def next(self) -> np.ndarray:
        """The next sample's (n_ch,) values (a view into the current block: copy to keep)."""
        if self._i >= self._rows.shape[0]:
            start = self.state
            bits, _ = splitmix64(start, self.block * self.n_ch * N_SUM)
            self._rows = unit_from_bits(bits.reshape(self.block, self.n_ch, N_SUM))
            self._start, self._i = start, 0
        self._i += 1
        return self._rows[self._i - 1]
