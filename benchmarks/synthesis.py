"""Benchmark: ``avis_design.synthesis.hinfsyn`` next to slycot ``sb10ad`` at the same gamma tolerance.

Same plants, same process, one BLAS thread for both (``OPENBLAS_NUM_THREADS`` /
``OMP_NUM_THREADS`` default to 1 here, set before numpy is imported): the textbook plants
(:mod:`avis_design.synthesis.examples`), seeded random plants and the generalized plants of
the rig designs (``stage-on-avis`` hinf, ``tcn25`` hinf, the iss-rack output-feedback
problem, built by :mod:`avis_design.synthesis.plants`) -- 11 plants -- and a scaling table
of seeded lightly damped modal plants of order 10 .. 160 (:func:`scaling_plant`).

Protocol (what is library and what is ours)
-------------------------------------------
* ours: ``hinfsyn(P, nmeas, ncon, gamma_tol=rtol)`` (our gamma iteration, Riccati tests,
  central controller and its verification by the closed-loop H-infinity norm, all inside
  the timed call).
* slycot: ``sb10ad(..., job=1, gtol=rtol * gamma)`` called directly -- ``job=1`` is
  SB10AD's plain bisection (``job=3``, python-control's choice, adds a scan downwards in
  absolute steps of ``max(0.1, gtol)``); SB10AD's ``gtol`` is an *absolute* bracket width,
  so the relative ``rtol`` is converted with our verified gamma (a head start for slycot: it
  is told the scale of the answer), and never below our absolute floor
  ``1e-8 (1 + max |B|, |C|, |D|)`` (a plant whose optimum is 0).  Its start level is
  the first feasible level our search reaches, ``max(1, 2 gamma_D11) * 4^k`` (the same
  upper bound, without the search that finds it).
* both results are re-verified the same way, by a referee outside both timed calls:
  ``hinf_norm(lft_lower(P, K))`` of :mod:`avis_design.synthesis.norms` (our own level-set
  iteration; ``inf`` = unstable closed loop).  ``gap`` = (verified gamma / best verified
  gamma of that plant) - 1.
* ``verify`` column: CPU time of the closed-loop check our call runs on its controller
  (``hinfinity._verified_norm``: the closed loop from plain matrices, stability with a
  tolerance relative to scale, the norm by SLICOT ``ab13dd``), the part of our timed call
  that ``sb10ad`` has no counterpart for.
* two ratios: ``cpu ratio`` = ours / ``sb10ad`` alone, and ``vs checked`` = ours /
  (``sb10ad`` + the same check of *its* controller, timed the same way) -- what a careful
  user runs, since SB10AD's reported gamma is not a verified closed-loop norm (it is off
  on some plants, see the gap column).
* times: best of ``--repeat`` runs, wall (``perf_counter``) and CPU (``process_time``);
  the 1-minute load average is printed before and after (other processes share the
  cores, so compare the CPU columns and repeat on a quiet machine before drawing fine
  conclusions).  Growth exponent of the scaling table: least-squares slope of
  ``log(CPU time)`` against ``log(order)``.

Usage:  .venv/bin/python benchmarks/synthesis.py [--repeat N] [--rtol R] [--orders 10 20 40 80 160]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import math  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import control  # noqa: E402
import numpy as np  # noqa: E402
import slycot  # noqa: E402

from avis_design import rigs  # noqa: E402
from avis_design.synthesis import examples as ex  # noqa: E402
from avis_design.synthesis import hinf_norm, hinfsyn, lft_lower, makeweight  # noqa: E402
from avis_design.synthesis.hinfinity import (_abs_floor, _gamma_d, _normalise, _verified_norm,  # noqa: E402
                                             check_plant)
from avis_design.synthesis.plants import avis_plant  # noqa: E402
from derivations.designs import stage_on_avis_hinf, tcn25 as tcn25_designs  # noqa: E402


def plants():
    """The 11 benchmark plants: ``(name, P, nmeas, ncon)``."""
    yield ex.skogestad_2_11()
    yield ex.scherer_1997_ex7()
    yield ex.testhinfsyn_plant()
    for seed, dims, d11, d22 in [(0, (2, 1, 1, 1, 1), True, True), (1, (3, 2, 2, 1, 1), True, True),
                                 (2, (3, 2, 2, 1, 1), False, False), (6, (4, 3, 3, 2, 2), False, False)]:
        n, m1, p1, m2, p2 = dims
        yield (f"random seed={seed} n={n} D11/D22={'y' if d11 else '0'}",
               ex.random_generalized_plant(seed, n, m1, p1, m2, p2, d11, d22), p2, m2)
    yield ex.isolator_mixsyn()
    gp = stage_on_avis_hinf.hinf_plant(rigs.load("stage-on-avis"))
    yield f"stage-on-avis hinf ({gp.P.nstates} states)", gp.P, gp.nmeas, gp.ncon
    gp = tcn25_designs.hinf_plant(rigs.load("tcn25"))
    yield f"tcn25 hinf ({gp.P.nstates} states)", gp.P, gp.nmeas, gp.ncon
    # the 12-state iss-rack model, output feedback from the six platform poses to the 8 VCMs,
    # disturbed by the six platform forces/torques (its ready design is state feedback)
    rack = rigs.load("iss-rack").derive()
    gp = avis_plant(rack, payload=list(rack.coordinates), measurements=list(rack.coordinates),
                    controls=[i for i in rack.inputs if i.startswith("F_")], performance_weight=100.0,
                    effort_weight=makeweight(0.01, 2 * np.pi * 5, 10), force_weight=1.0, noise_weight=1e-4)
    yield f"iss-rack output feedback ({gp.P.nstates} states)", gp.P, gp.nmeas, gp.ncon


def scaling_plant(n: int):
    """Seeded plant of order ``n`` (even) for the scaling table: ``(P, nmeas, ncon)``.

    ``n / 2`` lightly damped modes (``zeta = 0.02``, natural frequencies log-spaced over
    1 .. 100 rad/s), a force disturbance ``w1`` and the control force ``u`` entering through
    random modal gains, one measured output ``y`` (random modal gains) with sensor noise
    ``w2`` (``D21 = [0, 0.1]``), performance ``z = [y_free; u]`` (``D12 = [0; 1]``); gains
    scaled by ``1/sqrt(n)`` so the optimal gamma stays of order 1..100 as ``n`` grows.
    """
    rng = np.random.default_rng(n)
    k = max(1, n // 2)
    wn = np.logspace(0, 2, k)
    A = np.zeros((2 * k, 2 * k))
    for i, w in enumerate(wn):
        A[2 * i:2 * i + 2, 2 * i:2 * i + 2] = [[0.0, 1.0], [-w * w, -0.04 * w]]
    bw, bu = np.zeros(2 * k), np.zeros(2 * k)
    bw[1::2] = rng.standard_normal(k) * wn / math.sqrt(k)
    bu[1::2] = rng.standard_normal(k) * wn / math.sqrt(k)
    cz = np.zeros(2 * k)
    cz[0::2] = rng.standard_normal(k) * wn / math.sqrt(k)
    B = np.column_stack([bw, np.zeros(2 * k), bu])
    C = np.vstack([cz, np.zeros(2 * k), cz])
    D = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.1, 0.0]])
    return control.ss(A, B, C, D), 1, 1


def best_time(fn, repeat):
    """``(best wall s, best CPU s, result of the last call)`` over ``repeat`` calls."""
    wall, cpu, out = math.inf, math.inf, None
    for _ in range(max(1, repeat)):
        t, c = time.perf_counter(), time.process_time()
        out = fn()
        cpu = min(cpu, time.process_time() - c)
        wall = min(wall, time.perf_counter() - t)
    return wall, cpu, out


def verified_gamma(P, K, nmeas, ncon):
    """Closed-loop H-infinity norm ``||F_l(P, K)||_inf`` by the referee ``hinf_norm`` (``inf`` if unstable)."""
    return float(hinf_norm(lft_lower(P, K, nmeas, ncon))[0])


def checked_gamma(P, K, nmeas, ncon):
    """The closed-loop check inside ``hinfsyn`` applied to ``K`` (``inf`` if unstable)."""
    return _verified_norm(P, K, nmeas, ncon)


def start_level(P, nmeas, ncon, gamma):
    """First feasible level of our search: ``max(1, 2 gamma_D11) * 4^k`` just above ``gamma``."""
    gd = _gamma_d(_normalise(*check_plant(P, nmeas, ncon)))
    g = max(1.0, 2.0 * gd)
    while g <= gamma:
        g *= 4.0
    return g


def sb10ad(P, nmeas, ncon, gamma0, gtol):
    """slycot ``sb10ad`` bisection (``job=1``) from ``gamma0`` to absolute width ``gtol``: controller."""
    n, m, p = P.nstates, P.ninputs, P.noutputs
    out = slycot.sb10ad(n, m, p, ncon, nmeas, gamma0, P.A, P.B, P.C, P.D, job=1, gtol=gtol)
    return control.ss(out[1], out[2], out[3], out[4]), float(out[0])


def compare(name, P, nmeas, ncon, rtol, repeat):
    """One table row: times, verified gammas and gaps of ours and of sb10ad."""
    P = control.ss(P)
    try:
        w_o, c_o, r = best_time(lambda: hinfsyn(P, nmeas, ncon, gamma_tol=rtol), repeat)
    except Exception as exc:  # reported in the table, the run goes on
        nan = math.nan
        return dict(name=f"{name} [hinfsyn {type(exc).__name__}]", n=P.nstates, w_o=nan, c_o=nan, w_s=nan,
                    c_s=nan, c_v=nan, c_vs=nan, g_o=nan, g_s=nan, gap_o=nan, gap_s=nan, n_eval=0)
    _, c_v, _ = best_time(lambda: checked_gamma(P, r.K, nmeas, ncon), repeat)
    g_o = verified_gamma(P, r.K, nmeas, ncon)
    gtol = max(rtol * g_o, _abs_floor(P))          # our stopping rule, as an absolute width
    g0 = start_level(P, nmeas, ncon, r.gamma_opt_bounds[1])
    try:
        w_s, c_s, (Ks, _) = best_time(lambda: sb10ad(P, nmeas, ncon, g0, gtol), repeat)
        _, c_vs, _ = best_time(lambda: checked_gamma(P, Ks, nmeas, ncon), repeat)
        g_s = verified_gamma(P, Ks, nmeas, ncon)
        err = ""
    except Exception as exc:  # slycot raises on some plants
        w_s = c_s = c_vs = g_s = math.nan
        err = f" [sb10ad {type(exc).__name__}]"
    best = np.nanmin([g_o, g_s])
    gap = [(g / best - 1.0) if best > 1e-12 else g - best for g in (g_o, g_s)]
    return dict(name=name + err, n=P.nstates, w_o=w_o, c_o=c_o, w_s=w_s, c_s=c_s, c_v=c_v, c_vs=c_vs, g_o=g_o,
                g_s=g_s,
                gap_o=gap[0], gap_s=gap[1], n_eval=r.n_iter)


HEADER = (f"{'plant':34s} {'n':>4s} {'evals':>5s} {'ours ms':>9s} {'cpu':>9s} {'verify':>7s} {'sb10ad ms':>9s} "
          f"{'cpu':>9s} {'cpu ratio':>9s} {'vs checked':>10s}  {'ours gamma':>11s} {'gap':>9s} {'sb10ad gamma':>12s} "
          f"{'gap':>9s}")


def print_row(row):
    ratio = row["c_o"] / row["c_s"] if row["c_s"] > 0 else math.nan
    checked = row["c_o"] / (row["c_s"] + row["c_vs"]) if row["c_s"] + row["c_vs"] > 0 else math.nan
    print(f"{row['name'][:34]:34s} {row['n']:4d} {row['n_eval']:5d} {1e3 * row['w_o']:9.2f} {1e3 * row['c_o']:9.2f} "
          f"{1e3 * row['c_v']:7.2f} {1e3 * row['w_s']:9.2f} {1e3 * row['c_s']:9.2f} {ratio:9.3g} {checked:10.3g}  "
          f"{row['g_o']:11.6g} {row['gap_o']:9.2e} "
          f"{row['g_s']:12.6g} {row['gap_s']:9.2e}")


def growth_exponent(orders, times):
    """Least-squares slope of ``log(time)`` against ``log(order)`` (nan with < 2 finite points)."""
    o, t = np.asarray(orders, float), np.asarray(times, float)
    ok = np.isfinite(t) & (t > 0)
    if ok.sum() < 2:
        return math.nan
    return float(np.polyfit(np.log(o[ok]), np.log(t[ok]), 1)[0])


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--rtol", type=float, default=1e-3, help="relative gamma tolerance of both solvers")
    ap.add_argument("--orders", type=int, nargs="*", default=[10, 20, 40, 80, 160])
    args = ap.parse_args(argv)
    warnings.filterwarnings("ignore")
    print(f"load average before: {os.getloadavg()}; rtol = {args.rtol:g}; best of {args.repeat}")
    print(HEADER)
    print("-" * len(HEADER))
    rows = []
    for name, P, nmeas, ncon in plants():
        rows.append(compare(name, P, nmeas, ncon, args.rtol, args.repeat))
        print_row(rows[-1])
    slower = [r["name"] for r in rows if r["c_o"] > r["c_s"]]
    print(f"ours slower (CPU) than sb10ad on {len(slower)} of {len(rows)} plants: {slower}")
    slower_c = [r["name"] for r in rows if r["c_o"] > r["c_s"] + r["c_vs"]]
    print(f"ours slower (CPU) than sb10ad + re-verification on {len(slower_c)} of {len(rows)} plants: {slower_c}")
    scale = []
    if args.orders:
        print("\nscaling (lightly damped modal plants, see scaling_plant; repeat 1 above order 40)")
        print(HEADER)
        for n in args.orders:
            P, nmeas, ncon = scaling_plant(n)
            scale.append(compare(f"modal order {n}", P, nmeas, ncon, args.rtol,
                                 args.repeat if n <= 40 else 1))
            print_row(scale[-1])
        orders = [r["n"] for r in scale]
        print(f"growth exponent of CPU time: ours {growth_exponent(orders, [r['c_o'] for r in scale]):.2f}, "
              f"sb10ad {growth_exponent(orders, [r['c_s'] for r in scale]):.2f}")
    print(f"\nload average after: {os.getloadavg()}.  cpu ratio = ours / sb10ad CPU time (verify: our "
          "closed-loop check, included in ours; vs checked = ours / (sb10ad + that check of its controller)); "
          "gaps relative to the best verified gamma of the row (closed-loop norms recomputed by hinf_norm).")
    return rows, scale


if __name__ == "__main__":
    main()
