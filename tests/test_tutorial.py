"""docs/your_first_rig.md, executed: every ``avis-design`` command of its ``sh`` blocks runs, in
order, in an empty folder outside the project with no PYTHONPATH, on a copy of
docs/examples/first_rig.toml; the results are the ones the text states."""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TUTORIAL = ROOT / "docs" / "your_first_rig.md"
RIG = ROOT / "docs" / "examples" / "first_rig.toml"


def tutorial_commands() -> list[str]:
    text = TUTORIAL.read_text()
    blocks = re.findall(r"```sh\n(.*?)```", text, flags=re.S)
    return [line.strip() for b in blocks for line in b.splitlines() if line.strip().startswith("avis-design ")]


def test_tutorial_names_the_commands_the_issue_asks_for():
    cmds = " | ".join(tutorial_commands())
    for piece in ("check first_rig.toml", "--controller skyhook", "--controller hinf", "--controller pid",
                  "export first_rig.toml", "--fs 5000", "verify ", "sweep first_rig.toml"):
        assert piece in cmds, piece


@pytest.fixture(scope="module")
def ran(tmp_path_factory):
    """Run the tutorial once: {command: CompletedProcess}."""
    work = tmp_path_factory.mktemp("first_rig_tutorial")
    shutil.copy(RIG, work / "first_rig.toml")
    exe = Path(sys.executable).with_name("avis-design")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["MPLBACKEND"] = "Agg"
    out = {}
    for cmd in tutorial_commands():
        argv = [str(exe), *shlex.split(cmd)[1:]]
        proc = subprocess.run(argv, cwd=work, env=env, capture_output=True, text=True, timeout=900)
        out[cmd] = proc
        assert proc.returncode == 0, f"{cmd}\nstdout:\n{proc.stdout[-3000:]}\nstderr:\n{proc.stderr[-3000:]}"
    out["__dir__"] = work
    return out


def _find(ran, piece: str):
    return next(p for c, p in ran.items() if c != "__dir__" and piece in c)


def test_check_names_the_yaw_mode(ran):
    out = _find(ran, "check first_rig.toml").stdout
    assert "uncontrollable mode at 12.99 Hz (psi): declared uncontrolled by the rig, accepted" in out
    assert "unobservable mode at 12.99 Hz (psi): declared uncontrolled by the rig, accepted" in out


def test_check_fails_without_the_declaration(ran, tmp_path):
    text = (ran["__dir__"] / "first_rig.toml").read_text().replace('uncontrolled = ["psi"]\n', "")
    f = tmp_path / "no_decl.toml"
    f.write_text(text)
    exe = Path(sys.executable).with_name("avis-design")
    proc = subprocess.run([str(exe), "check", str(f)], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 1
    assert "uncontrollable mode at 12.99 Hz (psi): NOT declared" in proc.stdout


def test_designs_lists_the_generic_kinds(ran):
    out = _find(ran, "designs first_rig.toml").stdout
    for kind in ("skyhook", "pid", "hinf", "mu"):
        assert re.search(rf"^\s+{kind}\s", out, flags=re.M), (kind, out)


def test_pid_names_the_modes_it_leaves_alone(ran):
    out = _find(ran, "--controller pid").stdout
    assert "psi" in out and "left" in out.lower(), out


def test_hinf_gamma_recomputed(ran):
    out = _find(ran, "--controller hinf").stdout
    assert "gamma" in out.lower(), out


def test_export_and_verify(ran):
    work = ran["__dir__"]
    data = json.loads((work / "out" / "export" / "first-rig_skyhook.json").read_text())
    assert data["metadata"]["sample_rate_hz"] == 5000 and data["metadata"]["rig"] == "first-rig"
    assert [p["sensor"] for p in data["metadata"]["figures"]["pairs"]] == ["g1", "g2", "g3", "g4"]  # collocated
    assert (work / "out" / "export" / "first-rig_skyhook.h").is_file()
    out = _find(ran, "verify ").stdout
    assert "PASS" in out or "pass" in out.lower(), out


def test_sweep_rows(ran):
    import csv

    rows = list(csv.DictReader((ran["__dir__"] / "sweep.csv").open()))
    assert len(rows) == 4 * 6  # four points, six modes each
    k_v = sorted({float(r["k_v"]) for r in rows})
    assert k_v == pytest.approx([1.2e5, 1.4e5, 1.6e5, 1.8e5])
    # the vertical (bounce) mode is sqrt(4 k_v / m) / 2 pi exactly: one of the six at every point
    import math

    for k in k_v:
        f = [float(r["value"]) for r in rows if float(r["k_v"]) == k]
        assert min(abs(x - math.sqrt(4 * k / 120) / (2 * math.pi)) for x in f) < 1e-9 * f[0]
