"""Benchmark: the seed 003 L2 map over (eta_m3, f) with avis_design.sweep.

Prints
* wall time of the map on a dask LocalCluster with 1 and with 2 worker processes
  (:func:`avis_design.sweep.local_cluster`: one thread each, no worker profiler; workers
  warmed up by a small sweep first, so imports and the model's lambdify -- cached per
  process -- are not timed; the tidy chunk tables are built on the workers) and
  the speed-up (goal >= 1.8x with 2 workers), each the best of ``--repeat`` runs;
* the machine's own ceiling for that speed-up: the same work as a plain loop in one
  process, then split over two processes at once (multiprocessing, no dask) -- on a VM
  whose two vCPUs share a physical core or memory bandwidth this is well below 2, and the
  dask speed-up is reported against it too;
* map points (eta_m3, f) per second of the serial sweep (vectorised over f per eta_m3)
  against a plain Python loop over the map points (one insertion_loss_L2 call per
  (eta_m3, f), timed on a subset) (goal >= 20x), and against a plain loop over eta_m3
  values without the sweep machinery (its overhead).

Usage: .venv/bin/python benchmarks/sweep.py [--n-eta 96] [--naive 400] [--repeat 3]
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import time

import numpy as np


def _plain_loop(etas) -> float:
    """Seconds for the L2 curves at ``etas`` in this process (imports and warm-up not timed)."""
    from avis_design import rigs
    from derivations import two_path_analysis as two_path

    model = rigs.load("two-path-symmetric").derive()
    f = two_path.frequency_grid()
    two_path.insertion_loss_L2(model, f[:10], eta_m3=0.5, eta_m4=0.5)
    t = time.perf_counter()
    for e in etas:
        two_path.insertion_loss_L2(model, f, eta_m3=e, eta_m4=e)
    return time.perf_counter() - t


def ceiling(n_eta: int, repeat: int) -> float:
    """Best-of-``repeat`` speed-up of splitting the plain loop over 2 processes (spawned, 1 BLAS thread)."""
    from avis_design.sweep import WORKER_ENV

    os.environ.update(WORKER_ENV)  # the spawned children inherit one BLAS thread each, like the workers
    etas = np.linspace(0.1, 2.0, n_eta)
    ctx = multiprocessing.get_context("spawn")
    best_one = best_two = float("inf")
    with ctx.Pool(2) as pool:
        pool.map(_plain_loop, [etas[:2], etas[:2]])  # warm both children
        for _ in range(repeat):
            best_one = min(best_one, pool.apply(_plain_loop, (etas,)))
            t = time.perf_counter()
            pool.map(_plain_loop, [etas[::2], etas[1::2]], chunksize=1)
            best_two = min(best_two, time.perf_counter() - t)
    return best_one / best_two


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n-eta", type=int, default=96, help="eta_m3 values in the map (default 96)")
    ap.add_argument("--naive", type=int, default=400, help="map points timed in the naive loop (default 400)")
    ap.add_argument("--repeat", type=int, default=3, help="runs per dask measurement, best taken (default 3)")
    args = ap.parse_args()

    from dask.distributed import Client

    from avis_design import rigs, sweep
    from derivations import two_path_analysis as two_path

    rig = rigs.load("two-path-symmetric")
    model = rig.derive()
    f = two_path.frequency_grid()
    params = [f"eta_m3=0.1:2.0:{args.n_eta}"]
    n_map = args.n_eta * f.size
    print(f"L2 map: {args.n_eta} eta_m3 x {f.size} frequencies = {n_map} points; {os.cpu_count()} CPUs; "
          f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())} (other processes skew the ratio)")

    t = time.perf_counter()
    serial = sweep.run_sweep(rig, params, "L2", scheduler="serial")
    t_serial = time.perf_counter() - t
    print(f"serial sweep           : {t_serial:7.2f} s  {n_map / t_serial:12.0f} map points/s"
          f"  (evaluation {serial.busy_seconds:.2f} s)")

    times = {}
    for n in (1, 2):
        with sweep.local_cluster(n) as lc, Client(lc) as client:
            sweep.run_sweep(rig, ["eta_m3=0.2:0.4:4"], "L2", client=client, chunk_size=1)  # warm-up
            times[n] = float("inf")
            for _ in range(args.repeat):
                t = time.perf_counter()
                res = sweep.run_sweep(rig, params, "L2", client=client)
                times[n] = min(times[n], time.perf_counter() - t)
            same = np.array_equal(res.dataset()["L2_dB"].values, serial.dataset()["L2_dB"].values)
            # busy = worker-side evaluation time: busy / (n wall) near 1 means no scheduler or
            # caller-side overhead; a low value with slow chunks means the cores were shared
            print(f"dask, {n} worker(s)     : {times[n]:7.2f} s  {n_map / times[n]:12.0f} map points/s"
                  f"  (equal to serial: {same}; workers busy {res.busy_seconds:.2f} s = "
                  f"{res.busy_seconds / (n * times[n]):.0%} of {n} x wall)")
    speed_up = times[1] / times[2]
    print(f"speed-up 2 vs 1 worker : {speed_up:7.2f}x  (goal >= 1.8x); load average now "
          f"{os.getloadavg()[0]:.2f}")
    c = ceiling(args.n_eta, args.repeat)
    print(f"machine ceiling        : {c:7.2f}x  (the plain loop split over 2 processes, no dask); "
          f"dask reaches {speed_up / c:.0%} of it")

    eta = np.linspace(0.1, 2.0, args.n_eta)
    t = time.perf_counter()
    for e in eta:
        two_path.insertion_loss_L2(model, f, eta_m3=e, eta_m4=e)
    t_loop_eta = time.perf_counter() - t
    print(f"plain loop over eta_m3 : {t_loop_eta:7.2f} s  {n_map / t_loop_eta:12.0f} map points/s"
          f"  (sweep machinery overhead {t_serial / t_loop_eta - 1:+.0%})")

    rng = np.random.default_rng(0)
    sub = [(eta[rng.integers(eta.size)], f[rng.integers(f.size)]) for _ in range(args.naive)]
    t = time.perf_counter()
    for e, fk in sub:
        two_path.insertion_loss_L2(model, [fk], eta_m3=e, eta_m4=e)
    t_naive = (time.perf_counter() - t) / args.naive
    print(f"naive loop over points : {t_naive * 1e3:7.3f} ms/point {1 / t_naive:12.0f} map points/s "
          f"(extrapolated {t_naive * n_map:.0f} s for the map)")
    print(f"serial sweep vs naive  : {t_naive * n_map / t_serial:7.0f}x  (goal >= 20x); "
          f"2 workers vs naive {t_naive * n_map / times[2]:.0f}x")


if __name__ == "__main__":
    main()
