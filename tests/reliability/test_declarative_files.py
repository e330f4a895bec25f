"""Malformed declarative rig files: mutations of the tables of docs/examples/first_rig.toml and the
declarative built-in rigs are refused by a RigError naming the file (and, for element edits, the
element), within 1 s; a mutant that loads derives by the direct route without a foreign error.

Operators act on the mechanics tables only (the parameter section is fuzzed by
test_rig_files.py): an expression replaced by hostile or nonsensical text, a key renamed, a
line dropped or duplicated, a table renamed, a number blown up.  The default run draws 300
mutants; ``pytest -m slow`` draws 3,000 and prints the outcome table.
"""

from __future__ import annotations

import random
import re
import signal
import time
from collections import Counter
from pathlib import Path

import pytest

from avis_design import rigs
from avis_design.mechanics.linearize import EquilibriumError

ROOT = Path(__file__).resolve().parents[2]
BASES = [ROOT / "docs" / "examples" / "first_rig.toml",
         *sorted((ROOT / "avis_design" / "rigs" / "declarative").glob("*.toml"))]
HOSTILE = ['"__import__(\'os\').system(\'true\')"', '"m.__class__"', '"lambda: 0"', '"k**k**k"', '"1/0"', '"sqrt()"',
           '"a if b else c"', '"[1, 2]"', '"x" * 5000', '""', '" "', '"nan"', '"inf"', "1e308", "-1e308", "nan", "inf",
           "true", '"m*"', '"(((((((((((((((((((((((((((((((((((((((((((((((((m)))))))))))))))))))))))))))))))))))))))))))))))))"',
           '"9**9**9"', '"sin(m, k)"', '"open"', "[]", "[1, 2, 3, 4]", "{ a = 1 }", '"\\u0000"', "0", "-1",
           '"-m"', '"m/0"', '"pi**9"', '"zz_unknown"']
TABLES = ["bodies", "isolators", "actuators", "sensors", "struts", "guided", "floor", "gravity"]


def _mutate(text: str, rng: random.Random) -> str:
    head, sep, mech = text.partition("\n[[bodies]]") if "\n[floor]" not in text else text.partition("\n[floor]")
    lines = mech.splitlines()
    op = rng.randrange(6)
    if op == 0:  # a value replaced
        idx = [i for i, line in enumerate(lines) if " = " in line]
        i = rng.choice(idx)
        key = lines[i].split(" = ", 1)[0]
        if rng.random() < 0.5 and lines[i].split(" = ", 1)[1].startswith("["):
            items = lines[i].split(" = ", 1)[1].strip("[]").split(", ")
            items[rng.randrange(len(items))] = rng.choice(HOSTILE)
            lines[i] = f"{key} = [{', '.join(items)}]"
        else:
            lines[i] = f"{key} = {rng.choice(HOSTILE)}"
    elif op == 1:  # a key renamed
        idx = [i for i, line in enumerate(lines) if " = " in line]
        i = rng.choice(idx)
        key, value = lines[i].split(" = ", 1)
        lines[i] = f"{key[:-1] if len(key) > 2 else key + 'x'} = {value}"
    elif op == 2 and lines:  # a line dropped
        del lines[rng.randrange(len(lines))]
    elif op == 3 and lines:  # a line duplicated
        i = rng.randrange(len(lines))
        lines.insert(i, lines[i])
    elif op == 4:  # a table renamed
        idx = [i for i, line in enumerate(lines) if line.startswith("[")]
        if idx:
            i = rng.choice(idx)
            lines[i] = lines[i].replace(lines[i].strip("[]"), rng.choice(TABLES + ["isolator", "body", "x"]))
    else:  # a number blown up
        idx = [i for i, line in enumerate(lines) if re.search(r"\b\d+(\.\d+)?\b", line)]
        if idx:
            i = rng.choice(idx)
            lines[i] = re.sub(r"\b\d+(\.\d+)?\b", rng.choice(["1e300", "0", "-5", "1e-300", "123456789"]), lines[i], 1)
    return head + sep + "\n".join(lines) + "\n"


class _Slow(Exception):
    pass


def _alarm(signum, frame):
    raise _Slow()


def _outcome(path: Path) -> str:
    """Outcome of loading ``path`` (and deriving it by the direct route if it loads).  "Over 1 s"
    is measured in this process's CPU time (a 2-core machine shared with other test processes
    swings wall time tenfold); a wall-clock alarm at 10 s stops a load that hangs."""
    signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, 10.0)
    c0 = time.process_time()
    try:
        rig = rigs.load(path)
        outcome = "valid"
    except rigs.RigError as exc:
        outcome = "refused" if str(path) in str(exc) else "unnamed"
    except _Slow:
        return "slow"
    except Exception as exc:  # noqa: BLE001 - the finding
        return f"foreign {type(exc).__name__}: {exc}"[:200]
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
    if time.process_time() - c0 > 1.0:
        return "slow"
    c1 = time.process_time()
    if outcome == "valid":
        try:
            rig.derive("newton").numeric()
        except (EquilibriumError, rigs.RigError, ValueError) as exc:
            return "refused" if isinstance(exc, (EquilibriumError, rigs.RigError)) else f"derive ValueError: {exc}"[:200]
        except Exception as exc:  # noqa: BLE001
            return f"derive foreign {type(exc).__name__}: {exc}"[:200]
    if time.process_time() - c1 > 5.0:
        return "slow derive"
    return outcome


def _campaign(tmp_path: Path, n: int, seed: int) -> Counter:
    rng = random.Random(seed)
    texts = [b.read_text() for b in BASES]
    for b in BASES:  # warm up: the first load imports sympy and builds pint's registry
        rigs.load(b)
    out = Counter()
    examples = {}
    for k in range(n):
        f = tmp_path / f"m{k % 50}.toml"
        f.write_text(_mutate(rng.choice(texts), rng))
        o = _outcome(f)
        key = o if o in ("valid", "refused", "unnamed", "slow") else o.split(":")[0]
        out[key] += 1
        examples.setdefault(key, (o, f.read_text()))
    out.examples = examples  # type: ignore[attr-defined]
    return out


def _bad(stats: Counter) -> dict:
    return {k: v for k, v in stats.items() if k not in ("valid", "refused")}


def test_declarative_mutants(tmp_path, monkeypatch):
    monkeypatch.setenv("AVIS_DESIGN_NO_CACHE", "1")
    stats = _campaign(tmp_path, 300, seed=7)
    bad = _bad(stats)
    assert not bad, (bad, {k: stats.examples[k] for k in bad})
    assert stats["refused"] > 100 and stats["valid"] > 10


@pytest.mark.slow
def test_declarative_campaign(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("AVIS_DESIGN_NO_CACHE", "1")
    stats = _campaign(tmp_path, 3000, seed=11)
    with capsys.disabled():
        print("\ndeclarative mutants:", dict(stats))
    assert not _bad(stats)
