"""Generalized plants from the literature and a seeded random generator (own code).

Shared by the tests, the benchmarks and the notebooks so that each plant is typed in once.
Each function returns ``(name, P, nmeas, ncon)``, except :func:`random_generalized_plant`.
"""

from __future__ import annotations

import control
import numpy as np

from avis_design import validate as _v
from avis_design.synthesis.weights import makeweight, mixsyn_plant


def random_generalized_plant(seed: int, n: int, m1: int, p1: int, m2: int, p2: int, d11: bool = True,
                             d22: bool = True) -> control.StateSpace:
    """Random P with w (m1), u (m2) -> z (p1), y (p2); full-rank D12/D21 (generically A1-A4).

    ``seed`` and ``n`` are integers >= 0, the signal counts integers >= 1 (``m2 <= p1``,
    ``p2 <= m1`` for the ranks), ``d11``/``d22`` bools; InputError naming the argument otherwise.
    """
    seed = _v.integer(seed, "seed", minimum=0)
    n = _v.integer(n, "n", minimum=0, maximum=10_000)
    m1, p1, m2, p2 = (_v.integer(v, k, minimum=1, maximum=10_000)
                      for v, k in ((m1, "m1"), (p1, "p1"), (m2, "m2"), (p2, "p2")))
    if m2 > p1:
        raise _v.InputError(f"m2: D12 (p1 x m2) needs m2 <= p1 for full column rank, got m2={m2}, p1={p1}", "m2")
    if p2 > m1:
        raise _v.InputError(f"p2: D21 (p2 x m1) needs p2 <= m1 for full row rank, got p2={p2}, m1={m1}", "p2")
    d11, d22 = _v.boolean(d11, "d11"), _v.boolean(d22, "d22")
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    B = rng.standard_normal((n, m1 + m2))
    C = rng.standard_normal((p1 + p2, n))
    D = np.zeros((p1 + p2, m1 + m2))
    if d11:
        D[:p1, :m1] = 0.5 * rng.standard_normal((p1, m1))
    D[:p1, m1:] = rng.standard_normal((p1, m2))
    D[p1:, :m1] = rng.standard_normal((p2, m1))
    if d22:
        D[p1:, m1:] = 0.3 * rng.standard_normal((p2, m2))
    return control.ss(A, B, C, D)


def skogestad_2_11():
    """Skogestad & Postlethwaite Example 2.11: S/KS with W_P = (s/M + wB)/(s + wB A), W_u = 1 (gamma 1.37)."""
    s = control.tf("s")
    G = 200 / ((10 * s + 1) * (0.05 * s + 1) ** 2)
    return "S&P Ex 2.11 (S/KS)", mixsyn_plant(G, W1=(s / 1.5 + 10) / (s + 10 * 1e-4), W2=1.0), 1, 1


def scherer_1997_ex7():
    """Scherer, Gahinet, Chilali 1997, example 7, H-infinity channel (gamma 9.508)."""
    A = np.array([[0, 10, 2], [-1, 1, 0], [0, 2, -5.0]])
    P = control.ss(A, [[1, 0], [0, 1], [1, 0]], [[1, 0, 0], [0, 0, 0], [0, 1, 0]], [[0, 0], [0, 1], [2, 0]])
    return "SGC97 Ex 7 (Hinf channel)", P, 1, 1


def testhinfsyn_plant():
    """The plant of python-control's ``testHinfsyn`` (optimal gamma 0)."""
    return "testHinfsyn plant", control.ss(-1, [[1, 1]], [[1], [1]], [[0, 1], [1, 0]]), 1, 1


def isolator_mixsyn():
    """A lightly damped 3 Hz isolator with two actuator poles, S/KS/T with 2nd-order weights."""
    wn, z = 2 * np.pi * 3.0, 0.02
    Gi = control.tf([wn**2], [1, 2 * z * wn, wn**2]) * control.tf([1], [0.01, 1]) ** 2
    P = mixsyn_plant(Gi, makeweight(100, 5.0, 0.5, 2), makeweight(0.05, 200.0, 5.0, 1), makeweight(0.1, 60.0, 10.0, 2))
    return "isolator S/KS/T, order-2 weights", P, 1, 1
