"""Time each rig's derivation by each method next to sympy's plain baseline.

Two comparisons per rig, in the same run:

* whole derivations: each method of the rig's derivation module (Kane, second route),
  best of ``--repeat`` fresh processes (the module's import is not timed);
* the linearisation step alone, like for like: our
  :func:`avis_design.mechanics.linearize.linearize_kane` (symengine Jacobians at the
  operating point) against sympy's ``KanesMethod.linearize`` (the plain baseline) on the
  very ``KanesMethod`` objects the derivation built, in a subprocess stopped after
  ``--baseline-timeout`` seconds (default 600, as the issue asks).  Both sides are timed
  the same way: sympy's cache cleared before every call, best of ``--repeat`` calls (the
  baseline is repeated only while the repeats fit in the timeout).

Baseline timings depend only on the code that builds the ``KanesMethod`` objects (the
derivation module and the project modules it imports, except our linearisation, the
model container and the caches, which run after it) and on sympy, so
``--baseline-json FILE`` stores them under a hash of exactly those sources (see
:func:`baseline_key`) and reuses them while it matches; our side is always measured afresh.

Declarative rigs (``--declarative``): the generic derivations of a rig file
(:mod:`avis_design.mechanics.topology`: reading the tables and deriving, Kane and direct)
next to the hand-written derivation of the same rig, fresh processes, best of ``--repeat``;
and the growth of the generic derivation with the number of isolators of a payload on
N isolators (N = 4, 8, 16, 32; each isolator its own three stiffness and damping
parameters, four actuators and four geophones), with the log-log slope per doubling.

Run: ``.venv/bin/python benchmarks/derive.py [--baseline-timeout 120] [--rigs a,b]
[--baseline-json out/derive_baseline.json]``, or ``... --declarative``.
"""

from __future__ import annotations

import argparse
import importlib
import json
import multiprocessing as mp
import time
from pathlib import Path

from avis_design import rigs


def _derive_worker(module_name: str, method: str, queue) -> None:
    module = importlib.import_module(module_name)  # the import (sympy, module constants) is not timed
    t0 = time.perf_counter()
    module.METHODS[method]()
    queue.put(time.perf_counter() - t0)


def derivation_time(module_name: str, method: str, repeat: int) -> float:
    """Best of ``repeat`` fresh processes (spawn) of one derivation: nothing memoised
    (e.g. ``functools.lru_cache`` in a derivation) carries over from an earlier run."""
    ctx = mp.get_context("spawn")
    best = float("inf")
    for _ in range(max(repeat, 1)):
        queue = ctx.Queue()
        proc = ctx.Process(target=_derive_worker, args=(module_name, method, queue))
        proc.start()
        proc.join()
        if not queue.empty():
            best = min(best, queue.get())
    return best


def _baseline_worker(module_name: str, queue, run_baseline: bool) -> None:
    """One fresh process: run the Kane derivation with hooks that time our linearize_kane
    where the derivation calls it and capture its KanesMethod objects; then time
    KanesMethod.linearize on them."""
    import sys

    import sympy.physics.mechanics as me
    import sympy.physics.mechanics.linearize  # noqa: F401  (its import is not the baseline's cost)

    from avis_design.mechanics import linearize as lin

    captured, ours = [], [0.0]
    original_km, original_lin = me.KanesMethod, lin.linearize_kane

    class Hooked(original_km):
        def kanes_equations(self, bodies=None, loads=None):
            out = super().kanes_equations(bodies, loads)
            captured.append(self)
            return out

    def timed_linearize(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return original_lin(*args, **kwargs)
        finally:
            ours[0] += time.perf_counter() - t0

    module = importlib.import_module(module_name)
    patched = [m for m in list(sys.modules.values()) if getattr(m, "linearize_kane", None) is original_lin]
    me.KanesMethod = Hooked
    for m in patched:
        m.linearize_kane = timed_linearize
    try:
        module.METHODS["kane"]()
    finally:
        me.KanesMethod = original_km
        for m in patched:
            m.linearize_kane = original_lin
    queue.put(("ours", ours[0]))
    if not run_baseline:
        return
    if not captured:
        queue.put(("n/a", "derivation does not use KanesMethod.kanes_equations"))
        return
    t0 = time.perf_counter()
    try:
        for kane in captured:
            kane.linearize(A_and_B=False, simplify=False)
    except Exception as exc:  # constrained systems may need an operating point sympy cannot take
        queue.put(("error", f"{type(exc).__name__}"))
        return
    queue.put(("ok", time.perf_counter() - t0))


def _one_process(module_name: str, timeout_s: float, run_baseline: bool):
    """(ours seconds or None, status, value) of one worker process."""
    ctx = mp.get_context("spawn")  # a fresh interpreter: no derivation memoised by this process (fork would copy it)
    queue = ctx.Queue()
    proc = ctx.Process(target=_baseline_worker, args=(module_name, queue, run_baseline))
    proc.start()
    proc.join(timeout_s)
    timed_out = proc.is_alive()
    if timed_out:
        proc.terminate()
        proc.join()
    msgs = []
    while not queue.empty():
        msgs.append(queue.get())
    ours = next((v for k, v in msgs if k == "ours"), None)
    if timed_out:
        return ours, "timeout", f"> {timeout_s:g} s"
    if not run_baseline:
        return ours, "skipped", ""
    status, value = next(((k, v) for k, v in msgs if k != "ours"), ("error", "worker died"))
    return ours, status, value


def baseline(module_name: str, timeout_s: float, repeat: int, run_baseline: bool = True, ours_repeat: int = 0):
    """(our linearize_kane seconds, baseline seconds or None, why): best of ``repeat`` fresh
    processes for both (a process is repeated only while its baseline fits the timeout
    again), each timing one in-situ call of ours and one baseline call, like a CLI run."""
    best_ours, best_base, why = None, None, ""
    used = 0.0
    for i in range(max(repeat, 1)):
        t0 = time.perf_counter()
        ours, status, value = _one_process(module_name, timeout_s, run_baseline)
        used += time.perf_counter() - t0
        if ours is not None:
            best_ours = ours if best_ours is None else min(best_ours, ours)
        if status == "ok":
            best_base = value if best_base is None else min(best_base, value)
        elif status != "skipped":
            why = str(value)
            break
        if run_baseline and used / (i + 1) * (i + 2) > timeout_s:
            break  # another process would not fit the timeout budget
    for _ in range(max(ours_repeat - (i + 1), 0)):  # more fresh processes for ours alone
        ours, _, _ = _one_process(module_name, timeout_s, False)
        if ours is not None:
            best_ours = ours if best_ours is None else min(best_ours, ours)
    if not run_baseline:
        why = "reused"
    return best_ours, best_base, ("" if best_base is not None else why)


# project modules that never touch the KanesMethod objects the baseline linearises
_NOT_BASELINE = {"avis_design", "avis_design.mechanics.linearize", "avis_design.mechanics.model",
                 "avis_design.mechanics.cache", "avis_design.rigs", "avis_design.units"}


def baseline_key(module_name: str, timeout_s: float) -> str:
    """Hash of what the baseline timing depends on: the sources that build the Kane
    equations (derivation + imported project modules, minus :data:`_NOT_BASELINE`), the
    sympy and Python versions and the timeout."""
    import hashlib
    import sys

    import sympy

    from avis_design.mechanics.cache import source_files

    h = hashlib.sha256(f"sympy={sympy.__version__};python={sys.version_info[:3]};timeout={timeout_s:g}".encode())
    for name, path in source_files(module_name):
        if name not in _NOT_BASELINE:
            h.update(f"\0{name}\0".encode())
            h.update(path.read_bytes())
    return f"{module_name}:{h.hexdigest()}"


def _load_json(path: Path | None) -> dict:
    if path is None or not path.exists():
        return {}
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise SystemExit(f"--baseline-json {path}: cannot read it ({exc})") from None
    if not isinstance(data, dict):
        raise SystemExit(f"--baseline-json {path}: expected a JSON object, got {type(data).__name__}")
    return data


DECLARATIVE = Path(__file__).resolve().parents[1] / "avis_design" / "rigs" / "declarative"


def _declarative_worker(data: dict, name: str, method: str, queue) -> None:
    from avis_design.mechanics import topology

    import sympy  # noqa: F401  (imports are not timed, as for the hand-written modules)
    import sympy.physics.mechanics  # noqa: F401

    from avis_design.units import registry

    registry()  # pint's unit registry: loaded by every rig-file load anyway, not part of deriving

    t0 = time.perf_counter()
    topo, _ = topology.read(data, f"{name}.toml", name, list(data.get("parameters", {})))
    topology.METHOD_FUNCTIONS[method](topo)
    queue.put(time.perf_counter() - t0)


def declarative_time(data: dict, name: str, method: str, repeat: int) -> float:
    """Best of ``repeat`` fresh processes: read the tables and derive by ``method``."""
    ctx = mp.get_context("spawn")
    best = float("inf")
    for _ in range(max(repeat, 1)):
        queue = ctx.Queue()
        proc = ctx.Process(target=_declarative_worker, args=(data, name, method, queue))
        proc.start()
        proc.join()
        if not queue.empty():
            best = min(best, queue.get())
    return best


def isolator_ring(n: int) -> dict:
    """A 100 kg payload on ``n`` three-axis isolators on a circle of 0.5 m, 0.1 m below the CoM,
    each with its own parameters; four vertical actuators and four vertical geophones."""
    import math

    params = {"m": 100.0, "I": 5.0}
    tables = {"bodies": [{"name": "payload", "mass": "m", "inertia": ["I", "I", "I"]}], "isolators": [],
              "actuators": [], "sensors": []}
    for i in range(n):
        a = 2 * math.pi * i / n
        x, y = round(0.5 * math.cos(a), 6), round(0.5 * math.sin(a), 6)
        for ax in "xyz":
            params[f"k{ax}{i}"], params[f"c{ax}{i}"] = 1e5, 50.0
        tables["isolators"].append({"name": f"iso{i}", "body": "payload", "at": [x, y, -0.1],
                                    "stiffness": [f"k{ax}{i}" for ax in "xyz"],
                                    "damping": [f"c{ax}{i}" for ax in "xyz"]})
    for j in range(4):
        a = 2 * math.pi * j / 4 + 0.3
        at = [round(0.4 * math.cos(a), 6), round(0.4 * math.sin(a), 6), -0.1]
        tables["actuators"].append({"name": f"u{j}", "body": "payload", "at": at, "direction": [0, 0, 1]})
        tables["sensors"].append({"name": f"g{j}", "kind": "velocity", "body": "payload", "at": at,
                                  "direction": [0, 0, 1]})
    tables["parameters"] = {k: {"value": v, "unit": "", "source": "assumed: benchmark"} for k, v in params.items()}
    return tables


def declarative_main(repeat: int) -> None:
    import tomllib

    print(f"{'rig':16s} {'method':7s} {'hand-written [s]':>17s} {'rig file [s]':>13s} {'ratio':>6s}")
    for path in sorted(DECLARATIVE.glob("*.toml")):
        data = tomllib.loads(path.read_text())
        rig = rigs.load(data["rig"]["id"])
        for method in ("kane", "newton"):
            hand = derivation_time(rig.derivation, method, repeat)
            generic = declarative_time(data, rig.id, "newton" if method == "newton" else "kane", repeat)
            print(f"{rig.id:16s} {method:7s} {hand:17.3f} {generic:13.3f} {generic / hand:6.2f}", flush=True)
    print(f"\n{'isolators':>9s} {'kane [s]':>9s} {'slope':>6s} {'direct [s]':>11s} {'slope':>6s}")
    import math

    last = {}
    for n in (4, 8, 16, 32):
        data = isolator_ring(n)
        row = [f"{n:9d}"]
        for method in ("kane", "newton"):
            t = declarative_time(data, f"ring{n}", method, repeat)
            slope = f"{math.log2(t / last[method]):6.2f}" if method in last else f"{'-':>6s}"
            last[method] = t
            row += [f"{t:9.3f}" if method == "kane" else f"{t:11.3f}", slope]
        print(" ".join(row), flush=True)
    print("slope = log2(time ratio) per doubling of the isolators: 1 linear, 2 quadratic")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--declarative", action="store_true",
                    help="compare the declarative rig files with their hand-written derivations and time "
                         "4..32 isolators")
    ap.add_argument("--baseline-timeout", type=float, default=600.0)
    ap.add_argument("--rigs", default=",".join(rigs.names()))
    ap.add_argument("--repeat", type=int, default=3, help="best of N for the derivations and for ours")
    ap.add_argument("--baseline-repeat", type=int, default=None,
                    help="best of N fresh processes for the baseline (default: --repeat; each within the timeout)")
    ap.add_argument("--baseline-json", type=Path, default=None,
                    help="store baseline timings here and reuse them while the derivation's fingerprint matches")
    args = ap.parse_args()
    if args.declarative:
        declarative_main(args.repeat)
        return
    stored = _load_json(args.baseline_json)
    print(f"{'rig':20s} {'derivation [s] per method':34s} {'linearise: ours [s]':>20s} {'KanesMethod.linearize [s]':>26s} {'ratio':>7s}")
    total, per_rig = 0.0, {}
    for name in args.rigs.split(","):
        rig = rigs.load(name)
        module = importlib.import_module(rig.derivation)
        times = {m: derivation_time(rig.derivation, m, args.repeat) for m in module.METHODS}
        total += sum(times.values())
        per_rig[name] = sum(times.values())
        key = baseline_key(rig.derivation, args.baseline_timeout)
        old = stored.get(key)
        n_base = args.repeat if args.baseline_repeat is None else args.baseline_repeat
        ours, base, why = baseline(rig.derivation, args.baseline_timeout, n_base, run_baseline=old is None,
                                   ours_repeat=args.repeat)
        if old is not None:
            base, why = old.get("seconds"), old.get("why", "") + " (stored)"
        elif args.baseline_json is not None and why != "worker died":
            stored[key] = {"seconds": base, "why": why}
        per = ", ".join(f"{m} {t:.2f}" for m, t in times.items())
        o = f"{ours:20.4f}" if ours is not None else f"{'-':>20s}"
        b = f"{base:26.3f}" if base is not None else f"{why:>26s}"
        r = f"{base / ours:7.1f}" if base is not None and ours else f"{'-':>7s}"
        mark = " (baseline stored)" if old is not None else ""
        print(f"{name:20s} {per:34s} {o} {b} {r}{mark}", flush=True)
    if args.baseline_json is not None:
        args.baseline_json.parent.mkdir(parents=True, exist_ok=True)
        args.baseline_json.write_text(json.dumps(stored, indent=1, sort_keys=True))
    slowest = max(per_rig, key=per_rig.get)
    print(f"\nall rigs, all methods: {total:.2f} s, slowest rig {slowest} {per_rig[slowest]:.2f} s"
          " (goals: each rig < 20 s, all < 60 s)")


if __name__ == "__main__":
    main()
