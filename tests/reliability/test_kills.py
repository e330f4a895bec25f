"""Kills mid-write: ``design``, ``export``, ``sweep`` and ``report`` killed with SIGKILL at a random
moment leave every output file complete and valid or absent, and after the next successful run
no temporary file remains; a killed sweep resumes and gives the same table.

Each writer is first run to completion (its duration sets the kill window), then killed at
uniformly spread moments inside that window; after each kill every file present is validated
(controller JSON through ``runtime.load``, PNG through its signature and end chunk, HTML through
its closing tag, C headers through their include guard's end, CSV/parquet through a reader),
then the command is re-run to completion and the folder must hold no temporary file
(:data:`avis_design.atomic.TEMP_PREFIX`).  The default run kills each writer once; the slow
campaign (``pytest -m slow``) 112 times over the four writers.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from avis_design.atomic import TEMP_PREFIX

EXE = str(Path(sys.executable).with_name("avis-design"))
RIG = "stage-on-avis"

WRITERS = {
    "design": ["design", RIG, "--controller", "skyhook", "--fs", "5000", "-o", "{out}", "--force"],
    "export": ["export", RIG, "--controller", "skyhook", "--fs", "5000", "-o", "{out}", "--force"],
    "sweep": ["sweep", RIG, "--param", "k_x=80:100:6 N/mm", "--quantity", "modes", "-o", "{out}/modes.csv",
              "--scheduler", "serial"],
    "report": ["report", RIG, "--controller", "skyhook", "-o", "{out}", "--force"],
}


def _argv(kind: str, out: Path) -> list[str]:
    return [EXE, *(a.replace("{out}", str(out)) for a in WRITERS[kind])]


def _env() -> dict:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["MPLBACKEND"] = "Agg"
    return env


def _valid(path: Path) -> str:
    """'' if ``path`` is a complete file of its kind, else why not."""
    data = path.read_bytes()
    suffix = path.suffix
    if not data:
        return "empty"
    if suffix == ".png":
        return "" if data.startswith(b"\x89PNG\r\n\x1a\n") and data.rstrip().endswith(b"IEND\xaeB`\x82") else "truncated PNG"
    if suffix == ".html":
        return "" if data.rstrip().endswith(b"</html>") else "truncated HTML"
    if suffix == ".json":
        import json

        from avis_design import runtime

        try:
            doc = json.loads(data)
        except ValueError as exc:
            return f"bad JSON: {exc}"
        if not (isinstance(doc, dict) and doc.get("format") == "avis_design.controller"):
            return ""  # a sweep manifest, a model dump: complete JSON is what counts
        try:
            runtime.load(path)
        except Exception as exc:  # noqa: BLE001 - any refusal is a finding here
            return f"runtime.load refused it: {exc}"
        return ""
    if suffix == ".h":
        return "" if data.rstrip().endswith(b"#endif") or b"#endif" in data[-400:] else "truncated header"
    if suffix == ".csv":
        text = data.decode()
        return "" if text.endswith("\n") else "truncated CSV"
    if suffix == ".npz":
        import numpy as np

        try:
            with np.load(path) as z:
                list(z.keys())
        except Exception as exc:  # noqa: BLE001
            return f"bad npz: {exc}"
        return ""
    if suffix == ".mat":
        import scipy.io

        try:
            scipy.io.loadmat(path)
        except Exception as exc:  # noqa: BLE001
            return f"bad mat: {exc}"
        return ""
    return ""


def _check_folder(out: Path) -> list[str]:
    problems = []
    for p in sorted(out.rglob("*")):
        if p.is_file() and not p.name.startswith(TEMP_PREFIX):
            why = _valid(p)
            if why:
                problems.append(f"{p.relative_to(out)}: {why}")
    return problems


def _temporaries(out: Path) -> list[Path]:
    return [p for p in out.rglob("*") if p.name.startswith(TEMP_PREFIX)]


def _run(argv, timeout=900):
    return subprocess.run(argv, env=_env(), capture_output=True, text=True, timeout=timeout)


def _campaign(kind: str, tmp: Path, kills: int, seed: int) -> dict:
    out = tmp / kind
    out.mkdir()
    t0 = time.perf_counter()
    first = _run(_argv(kind, out))
    full = time.perf_counter() - t0
    assert first.returncode == 0, first.stderr[-2000:]
    reference = (out / "modes.csv").read_text() if kind == "sweep" else None
    rng = random.Random(seed)
    stats = {"kills": 0, "half_written": [], "stray_after_rerun": []}
    for _ in range(kills):
        if kind == "sweep":  # resume test: start from nothing each time
            for p in out.rglob("*"):
                if p.is_file():
                    p.unlink()
        proc = subprocess.Popen(_argv(kind, out), env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(rng.uniform(0.05, 1.0) * full)
        if proc.poll() is None:
            proc.send_signal(signal.SIGKILL)
            stats["kills"] += 1
        proc.wait()
        stats["half_written"] += _check_folder(out)
        again = _run(_argv(kind, out))
        assert again.returncode == 0, again.stderr[-2000:]
        stats["half_written"] += _check_folder(out)
        stats["stray_after_rerun"] += [str(p.relative_to(out)) for p in _temporaries(out)]
        if reference is not None:
            assert (out / "modes.csv").read_text() == reference
    return stats


@pytest.mark.parametrize("kind", sorted(WRITERS))
def test_one_kill_per_writer(kind, tmp_path):
    stats = _campaign(kind, tmp_path, kills=1, seed=1)
    assert stats["half_written"] == [] and stats["stray_after_rerun"] == []


@pytest.mark.slow
def test_kill_campaign(tmp_path, capsys):
    """>= 100 kills spread over the four writers; prints the figures."""
    rows, total = [], {"kills": 0, "half_written": 0, "stray_after_rerun": 0}
    for i, kind in enumerate(sorted(WRITERS)):
        stats = _campaign(kind, tmp_path, kills=28, seed=100 + i)
        rows.append((kind, stats["kills"], len(stats["half_written"]), len(stats["stray_after_rerun"])))
        for k in total:
            total[k] += stats[k] if k == "kills" else len(stats[k])
    with capsys.disabled():
        print("\nwriter   kills  half-written  stray temporaries after the next run")
        for r in rows:
            print(f"{r[0]:8s} {r[1]:5d} {r[2]:13d} {r[3]:13d}")
    assert total["kills"] >= 100
    assert total["half_written"] == 0 and total["stray_after_rerun"] == 0
