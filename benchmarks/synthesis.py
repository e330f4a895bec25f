"""Benchmark: ``avis_design.synthesis.hinfsyn`` next to ``control.hinfsyn`` (slycot sb10ad).

Same plants, same process: textbook plants (:mod:`avis_design.synthesis.examples`), seeded
random plants, and the generalized plants of
the rig designs (``stage-on-avis`` hinf, ``tcn25`` hinf, built by
:mod:`avis_design.synthesis.plants`).  Per plant: best-of-N wall time of each solver,
their ratio (ours / control), our verified gamma (``HinfResult.gamma``, the recomputed
closed-loop norm) and control.hinfsyn's reported gamma next to its verified one (the
closed-loop norm recomputed with ``avis_design.synthesis.hinf_norm``; ``inf`` =
unstable closed loop).

Usage:  .venv/bin/python benchmarks/synthesis.py [--repeat N]
"""

from __future__ import annotations

import argparse
import time
import warnings

import control
import numpy as np

from avis_design import rigs
from derivations.designs import stage_on_avis_hinf, tcn25 as tcn25_designs
from avis_design.synthesis import examples as ex
from avis_design.synthesis import hinf_norm, hinfsyn, lft_lower, makeweight
from avis_design.synthesis.plants import avis_plant


def plants():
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


def best_time(fn, repeat):
    best, out = np.inf, None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    warnings.filterwarnings("ignore")
    hdr = (f"{'plant':32s} {'ours ms':>9s} {'ctrl ms':>9s} {'ratio':>6s}  {'ours gamma':>11s} "
           f"{'ctrl reported':>13s} {'ctrl verified':>13s}")
    print(hdr)
    print("-" * len(hdr))
    rows = []
    for name, P, nmeas, ncon in plants():
        t_ours, r = best_time(lambda: hinfsyn(P, nmeas, ncon), args.repeat)
        try:
            t_c, out = best_time(lambda: control.hinfsyn(P, nmeas, ncon), args.repeat)
            Kc, _, gam_c, _ = out
            ver_c = hinf_norm(lft_lower(P, Kc, nmeas, ncon))[0]
            c_ms, ratio = f"{1e3 * t_c:9.2f}", f"{t_ours / t_c:6.3g}"
        except Exception as exc:  # slycot raises on some plants
            c_ms, ratio, gam_c, ver_c = "    error", "   n/a", float("nan"), float("nan")
            name = f"{name} [{type(exc).__name__}]"
        print(f"{name:32s} {1e3 * t_ours:9.2f} {c_ms} {ratio}  {r.gamma:11.6g} {gam_c:13.6g} {ver_c:13.6g}")
        rows.append((name, t_ours, r.gamma, gam_c, ver_c))
    print(f"\nratio = ours / control.hinfsyn, best of {args.repeat} runs each; gammas are closed-loop "
          "H-infinity norms recomputed by avis_design.synthesis.hinf_norm.")
    return rows


if __name__ == "__main__":
    main()
