"""On-disk model cache (avis_design.mechanics.cache): hit, miss on source change, corrupt
entries, atomic writes, the directory override, and cached == fresh symbolically.  The
directory checks, the HMAC and the import following: tests/test_cache_security.py."""

import dataclasses
import importlib
import os
import pickle
import shutil
import subprocess
import sys
import textwrap
import uuid
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from avis_design import rigs
from avis_design.mechanics import cache
from avis_design.mechanics.model import MechanicalModel, assert_symbolically_equal

ROOT = Path(__file__).resolve().parents[1]

# one derivation module for every test here: a rig file can name it too (PARAMETERS, MEASUREMENTS)
DERIV = '''
import sympy as sp
from avis_design.mechanics.model import MechanicalModel
from avis_design.rigs import ParameterSpec
from {pkg} import helper

PARAMETERS = {{"k": ParameterSpec("N/m", "positive", "spring"), "m": ParameterSpec("kg", "positive", "mass")}}
k, m = sp.symbols("k m", positive=True)
MEASUREMENTS = ("x_ddot",)


def derive():
    K = sp.Matrix([[{factor} * helper.SCALE * k]])
    return MechanicalModel(name="tmp", method="direct", M=sp.Matrix([[m]]), D=sp.zeros(1, 1), K=K,
                           B=sp.Matrix([[1]]), K0=sp.zeros(1, 0), D0=sp.zeros(1, 0),
                           coordinates=("x",), coordinate_units=("m",), inputs=("F",), input_units=("N",),
                           floor_inputs=(), floor_units=(), parameters=(k, m))


METHODS = {{"direct": derive}}
'''


class Counter:
    def __init__(self, fn):
        self.fn, self.calls = fn, 0

    def __call__(self):
        self.calls += 1
        return self.fn()


@pytest.fixture
def tmp_deriv(tmp_path, monkeypatch):
    """A throw-away derivation package ``pkg.deriv`` (importing ``pkg.helper``) on sys.path."""
    pkg = f"avis_tmp_{uuid.uuid4().hex[:8]}"
    root = tmp_path / "src"
    (root / pkg).mkdir(parents=True)
    (root / pkg / "__init__.py").write_text("")
    (root / pkg / "helper.py").write_text("SCALE = 1\n")
    monkeypatch.syspath_prepend(str(root))
    monkeypatch.setattr(sys, "dont_write_bytecode", True)  # same-second rewrites must not reload a stale .pyc

    def write(factor: int = 1, scale: int | None = None):
        (root / pkg / "deriv.py").write_text(DERIV.format(pkg=pkg, factor=factor))
        if scale is not None:
            (root / pkg / "helper.py").write_text(f"SCALE = {scale}\n")
        shutil.rmtree(root / pkg / "__pycache__", ignore_errors=True)
        importlib.invalidate_caches()
        for name in (f"{pkg}.helper", f"{pkg}.deriv"):
            if name in sys.modules:
                importlib.reload(sys.modules[name])
        return importlib.import_module(f"{pkg}.deriv")

    write.name = f"{pkg}.deriv"
    write.root = root / pkg
    yield write
    for name in [n for n in sys.modules if n.startswith(pkg)]:
        del sys.modules[name]


@pytest.fixture
def cdir(tmp_path, monkeypatch):
    d = tmp_path / "cache"
    monkeypatch.setenv(cache.ENV_DIR, str(d))
    monkeypatch.delenv(cache.ENV_DISABLE, raising=False)
    return d


def test_hit_does_not_derive_again(tmp_deriv, cdir):
    mod = tmp_deriv(factor=3)
    fn = Counter(mod.derive)
    a = cache.cached_derive(tmp_deriv.name, "direct", fn)
    assert fn.calls == 1 and len(list(cdir.glob("*.pickle"))) == 1
    hits = cache.STATS.hits
    b = cache.cached_derive(tmp_deriv.name, "direct", fn)
    assert fn.calls == 1 and cache.STATS.hits == hits + 1
    assert b == a and b is not a and b.K[0, 0] == 3 * mod.k
    assert b.with_values({"k": 2.0, "m": 1.0}).modes().frequencies_hz[0] == pytest.approx(np.sqrt(6.0) / (2 * np.pi))


def test_method_is_part_of_the_key(tmp_deriv, cdir):
    mod = tmp_deriv()
    assert cache.entry_path(tmp_deriv.name, "direct") != cache.entry_path(tmp_deriv.name, "other")
    fn = Counter(mod.derive)
    cache.cached_derive(tmp_deriv.name, "direct", fn)
    cache.cached_derive(tmp_deriv.name, "other", fn)
    assert fn.calls == 2


def test_source_change_is_a_miss(tmp_deriv, cdir):
    mod = tmp_deriv(factor=1)
    first = cache.cached_derive(tmp_deriv.name, "direct", mod.derive)
    old_entry = cache.entry_path(tmp_deriv.name, "direct")
    mod = tmp_deriv(factor=2)  # the derivation's source changed
    assert cache.entry_path(tmp_deriv.name, "direct") != old_entry
    fn = Counter(mod.derive)
    second = cache.cached_derive(tmp_deriv.name, "direct", fn)
    assert fn.calls == 1 and second.K[0, 0] == 2 * mod.k != first.K[0, 0]
    assert old_entry.exists()  # still there, never served for the new source
    assert cache.cached_derive(tmp_deriv.name, "direct", fn).K[0, 0] == 2 * mod.k and fn.calls == 1


def test_change_in_an_imported_project_module_is_a_miss(tmp_deriv, cdir):
    mod = tmp_deriv(scale=1)
    files = dict(cache.source_files(tmp_deriv.name))
    assert {tmp_deriv.name, tmp_deriv.name.replace(".deriv", ".helper"), "avis_design.mechanics.model"} <= set(files)
    cache.cached_derive(tmp_deriv.name, "direct", mod.derive)
    mod = tmp_deriv(scale=5)  # deriv.py unchanged, helper.py changed
    fn = Counter(mod.derive)
    assert cache.cached_derive(tmp_deriv.name, "direct", fn).K[0, 0] == 5 * mod.k and fn.calls == 1


def test_key_depends_on_toolkit_version(tmp_deriv, cdir, monkeypatch):
    tmp_deriv()
    before = cache.cache_key(tmp_deriv.name, "direct")
    monkeypatch.setattr(cache.avis_design, "__version__", "999.0")
    assert cache.cache_key(tmp_deriv.name, "direct") != before


@pytest.mark.parametrize("garbage", [b"", b"not a pickle at all", "truncated", "other object", "wrong key",
                                     "not a model", "other name"])
def test_corrupt_entry_is_recomputed(tmp_deriv, cdir, garbage):
    mod = tmp_deriv(factor=7)
    cache.cached_derive(tmp_deriv.name, "direct", mod.derive)
    path = cache.entry_path(tmp_deriv.name, "direct")
    good = path.read_bytes()
    # the crafted entries below are authentic (sealed with this cache's key): the checks of
    # an entry's content are tested, not its HMAC (tests/test_cache_security.py)
    secret = (cdir / cache._KEY_NAME).read_bytes()
    entry = pickle.loads(cache._unseal(secret, good))
    if garbage == "truncated":
        garbage = good[: len(good) // 2]
    elif garbage == "other object":
        garbage = cache._seal(secret, pickle.dumps({"key": "x", "model": 42}))
    elif garbage == "not a model":  # right key and name, a value of another type
        entry["value"] = 42
        garbage = cache._seal(secret, pickle.dumps(entry))
    elif garbage == "other name":  # right key, the name of another entry
        entry["name"] = "snapshot.other"
        garbage = cache._seal(secret, pickle.dumps(entry))
    elif garbage == "wrong key":  # a well-formed entry of other sources under this name
        assert set(entry) == {"key", "name", "value"} and entry["name"] == f"{tmp_deriv.name}.direct"
        entry["key"] = "0" * 64
        entry["value"] = dataclasses.replace(entry["value"], K=sp.Matrix([[123]]))
        garbage = cache._seal(secret, pickle.dumps(entry))
    path.write_bytes(garbage)
    rejected = cache.STATS.rejected
    fn = Counter(mod.derive)
    model = cache.cached_derive(tmp_deriv.name, "direct", fn)
    assert fn.calls == 1 and cache.STATS.rejected == rejected + 1
    assert model.K[0, 0] == 7 * mod.k
    assert path.read_bytes() != garbage  # rewritten: next time a hit
    assert cache.cached_derive(tmp_deriv.name, "direct", fn) == model and fn.calls == 1


def test_write_is_atomic(tmp_deriv, cdir, monkeypatch):
    mod = tmp_deriv()

    def exploding_fsync(fd):  # the bytes are in the temporary file, then the disk fails
        raise OSError("disk full")

    monkeypatch.setattr(cache.os, "fsync", exploding_fsync)
    failures = cache.STATS.write_failures
    model = cache.cached_derive(tmp_deriv.name, "direct", mod.derive)  # the derivation still succeeds
    assert model.K[0, 0] == mod.k and cache.STATS.write_failures == failures + 1
    # neither a partial entry nor a temporary file is left (nor a key: its fsync failed too)
    assert [p.name for p in cdir.iterdir() if p.name != cache._INDEX_NAME] == []


def test_env_override_and_default(tmp_deriv, tmp_path, monkeypatch):
    monkeypatch.delenv(cache.ENV_DISABLE, raising=False)
    monkeypatch.delenv(cache.ENV_DIR, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cache.cache_dir() == tmp_path / "home" / ".cache" / "avis_design"
    mod = tmp_deriv()
    cache.cached_derive(tmp_deriv.name, "direct", mod.derive)
    assert len(list((tmp_path / "home" / ".cache" / "avis_design").glob("*.pickle"))) == 1
    monkeypatch.setenv(cache.ENV_DIR, str(tmp_path / "elsewhere"))
    assert cache.cache_dir() == tmp_path / "elsewhere"
    cache.cached_derive(tmp_deriv.name, "direct", mod.derive)
    assert len(list((tmp_path / "elsewhere").glob("*.pickle"))) == 1
    monkeypatch.setenv(cache.ENV_DISABLE, "1")
    fn = Counter(mod.derive)
    cache.cached_derive(tmp_deriv.name, "direct", fn)
    cache.cached_derive(tmp_deriv.name, "direct", fn)
    assert fn.calls == 2


def test_clear(tmp_deriv, cdir):
    mod = tmp_deriv()
    cache.cached_derive(tmp_deriv.name, "direct", mod.derive)
    assert cache.clear() == 1 and list(cdir.glob("*.pickle")) == []


def test_not_a_model_is_refused(tmp_deriv, cdir):
    tmp_deriv()
    with pytest.raises(TypeError, match=rf"{tmp_deriv.name}\.direct: computed str, not a MechanicalModel"):
        cache.cached_derive(tmp_deriv.name, "direct", lambda: "oops")
    assert list(cdir.glob("*.pickle")) == []


@pytest.mark.parametrize("rig_id,method", [("two-path", "kane"), ("tcn25", "newton"), ("stage-on-avis", "newton")])
def test_cached_model_equals_fresh_symbolically(cdir, rig_id, method):
    rig = rigs.load(rig_id)
    fn = rig.derivation_module().METHODS[method]
    fresh = fn()
    cache.cached_derive(rig.derivation, method, fn)
    loaded = cache.cached_derive(rig.derivation, method, lambda: pytest.fail("derived again"))
    assert isinstance(loaded, MechanicalModel)
    assert_symbolically_equal(fresh, loaded)
    assert loaded == fresh  # every field: matrices, parameters, sensors, notes
    assert [s.Cq for s in loaded.sensors] == [s.Cq for s in fresh.sensors]
    a, b = fresh.with_values(rig.values).numeric(), loaded.with_values(rig.values).numeric()
    for key in ("M", "D", "K", "B", "K0", "D0", "sensors_q", "sensors_v"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key))


def test_second_process_reads_the_entry_fast(cdir):
    """The goal of the issue: a repeated ``check tcn25`` does not re-derive (Kane, ~1.4 s)."""
    import time

    rig = rigs.load("tcn25")
    fn = Counter(rig.derivation_module().METHODS["kane"])
    t0 = time.perf_counter()
    fresh = cache.cached_derive(rig.derivation, "kane", fn)  # this process: a miss, writes the entry
    t_miss = time.perf_counter() - t0
    assert fn.calls == 1
    script = textwrap.dedent("""
        import time
        from avis_design import rigs
        from avis_design.mechanics import cache
        rig = rigs.load("tcn25")
        fn = rig.derivation_module().METHODS["kane"]
        t0 = time.perf_counter()
        model = cache.cached_derive(rig.derivation, "kane", fn)
        dt = time.perf_counter() - t0
        print(cache.STATS.hits, cache.STATS.misses, f"{dt:.4f}", model.K[0, 4])
    """)
    env = {**os.environ, cache.ENV_DIR: str(cdir)}
    env.pop(cache.ENV_DISABLE, None)
    out = subprocess.run([sys.executable, "-c", script], cwd=ROOT, env=env, capture_output=True, text=True,
                         check=True).stdout.split(maxsplit=3)
    hits, misses, t_hit, k15 = out
    assert (hits, misses) == ("1", "0")  # the other process derived nothing
    assert sp.sympify(k15, locals={str(s): s for s in fresh.parameters}) == fresh.K[0, 4]
    assert float(t_hit) < 0.5 and float(t_hit) < t_miss / 5


# --- rig and numeric-snapshot entries (the fast path of a repeated `avis-design check`) -------

RIG_FILE = '''[rig]
id = "tmp-rig"
title = "one mass on one spring"
derivation = "{module}"

[parameters]
k = {{ value = {k}, unit = "N/mm", source = "assumed: test" }}
m = {{ value = 2.0, unit = "kg", source = "assumed: test" }}
'''


@pytest.fixture
def tmp_rig(tmp_deriv):
    """write(factor, scale, k_n_per_mm) -> path of a rig file on the throw-away derivation."""
    rig_path = tmp_deriv.root.parent / "tmp_rig.toml"  # beside the derivation package it names

    def write(factor=1, scale=None, k=3.0):
        (tmp_deriv.root / "deriv.py").write_text(DERIV.format(pkg=tmp_deriv.name.split(".")[0], factor=factor))
        if scale is not None:
            (tmp_deriv.root / "helper.py").write_text(f"SCALE = {scale}\n")
        shutil.rmtree(tmp_deriv.root / "__pycache__", ignore_errors=True)
        importlib.invalidate_caches()
        for name in (tmp_deriv.name.replace(".deriv", ".helper"), tmp_deriv.name):
            if name in sys.modules:
                importlib.reload(sys.modules[name])
        rigs._MODEL_CACHE.clear()  # the in-process memo; the disk cache is what is tested
        rig_path.write_text(RIG_FILE.format(module=tmp_deriv.name, k=k))
        return rig_path

    return write


def load_own(path):
    """The rig file names its own (throw-away) derivation, which runs only when trusted."""
    return rigs.load(path, trust_derivation=True)


def snapshot_k(path) -> float:
    return float(load_own(path).snapshot("direct").numbers.K[0, 0])


def test_rig_and_snapshot_are_cached(tmp_rig, cdir):
    path = tmp_rig(factor=1, k=3.0)
    first = load_own(path)
    assert first.values == {"k": 3000.0, "m": 2.0}  # 3 N/mm in SI
    hits = cache.VALUE_STATS.hits
    again = load_own(path)
    assert again == first and again.source_key == first.source_key and cache.VALUE_STATS.hits == hits + 1
    snap = again.snapshot("direct")
    assert snap.numbers.K[0, 0] == 3000.0 and snap.numbers.M[0, 0] == 2.0 and snap.measurements == ("x_ddot",)
    hits = cache.VALUE_STATS.hits
    cached = load_own(path).snapshot("direct")
    assert cache.VALUE_STATS.hits == hits + 2 and cached is not snap
    np.testing.assert_array_equal(cached.numbers.K, snap.numbers.K)


def test_rig_file_edit_is_a_miss(tmp_rig, cdir):
    path = tmp_rig(k=3.0)
    assert snapshot_k(path) == 3000.0
    tmp_rig(k=5.0)  # same derivation, edited rig file
    assert load_own(path).values["k"] == 5000.0 and snapshot_k(path) == 5000.0


def test_derivation_source_edit_is_a_miss(tmp_rig, cdir):
    path = tmp_rig(factor=1)
    assert snapshot_k(path) == 3000.0
    tmp_rig(factor=4)  # derivation edited, rig file unchanged
    assert snapshot_k(path) == 12000.0


def test_imported_module_edit_is_a_miss(tmp_rig, cdir):
    path = tmp_rig(scale=1)
    assert snapshot_k(path) == 3000.0
    tmp_rig(scale=7)  # only the helper the derivation imports changed
    assert snapshot_k(path) == 21000.0


@pytest.mark.parametrize("what", ["avis_design", "sympy", "pint"])
def test_package_version_change_is_a_miss(tmp_rig, cdir, monkeypatch, what):
    path = tmp_rig()
    load_own(path).snapshot("direct")
    misses = cache.VALUE_STATS.misses
    if what == "avis_design":
        monkeypatch.setattr(cache.avis_design, "__version__", "999.0")
    else:
        real = cache._version
        monkeypatch.setattr(cache, "_version", lambda dist: "999.0" if dist == what else real(dist))
    assert snapshot_k(path) == 3000.0
    assert cache.VALUE_STATS.misses == misses + 2  # the rig and its snapshot, both recomputed


def test_invalid_rig_file_is_never_cached(tmp_rig, cdir):
    path = tmp_rig()
    path.write_text(path.read_text().replace("value = 2.0", "value = -2.0"))
    for _ in range(2):
        with pytest.raises(rigs.RigError, match="parameters.m"):
            load_own(path)
    assert list(cdir.glob("rig.*.pickle")) == []


def test_corrupt_snapshot_entry_is_recomputed(tmp_rig, cdir):
    path = tmp_rig()
    load_own(path).snapshot("direct")
    (entry,) = cdir.glob("snapshot.*.pickle")
    entry.write_bytes(pickle.dumps({"key": "0" * 64, "name": entry.name.rsplit("-", 1)[0], "value": 42}))
    rejected = cache.VALUE_STATS.rejected
    assert snapshot_k(path) == 3000.0 and cache.VALUE_STATS.rejected == rejected + 1


def test_fingerprint_imports_nothing(tmp_deriv, cdir):
    tmp_deriv()
    for name in [n for n in sys.modules if n.startswith(tmp_deriv.name.split(".")[0])]:
        del sys.modules[name]
    files = dict(cache.source_files(tmp_deriv.name))
    assert tmp_deriv.name in files and files[tmp_deriv.name] == tmp_deriv.root / "deriv.py"
    assert tmp_deriv.name not in sys.modules and tmp_deriv.name.replace(".deriv", ".helper") not in sys.modules


@pytest.mark.parametrize("rig_id", ["stage-on-avis", "two-path"])
def test_snapshot_equals_model_numbers(cdir, rig_id):
    rig = rigs.load(rig_id)
    model = rig.derive("kane")
    snap = rig.snapshot("kane")
    num = model.numeric()
    for key in ("M", "D", "K", "B", "K0", "D0", "sensors_q", "sensors_v"):
        np.testing.assert_array_equal(getattr(snap.numbers, key), getattr(num, key))
    assert snap.measurements == rig.derivation_module().MEASUREMENTS
    for floor in (None, "velocity") if model.floor_inputs else (None,):
        a = snap.state_space_arrays(list(snap.measurements), floor=floor)
        b = model.state_space_arrays(list(snap.measurements), floor=floor)
        for key in ("A", "B", "C", "D"):
            np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
        assert (a.state_labels, a.input_labels, a.output_labels) == (b.state_labels, b.input_labels, b.output_labels)
    if rig_id == "stage-on-avis":  # seed 000: 4 kg payload, 150 g stage, M(2,2) = m_1 + m_a
        assert snap.numbers.M[0, 0] == 4.0 and snap.numbers.M[1, 1] == pytest.approx(4.15)
    else:  # seed 003 Table 2: k_b1 = 1.36 kN/mm enters K(2,2) = k_m3 + k_m4 + k_b1 + k_b2
        v = rig.values
        assert snap.numbers.K[1, 1] == pytest.approx(v["k_m3"] + v["k_m4"] + v["k_b1"] + v["k_b2"])


def test_warm_check_path_imports_no_sympy_pint_or_derivation(cdir):
    """What `avis-design check` needs on a hit: rig, snapshot, state space; in a new process."""
    rigs.load("stage-on-avis").snapshot("kane")  # warm the entries
    script = textwrap.dedent("""
        import sys
        from avis_design import rigs
        from avis_design.mechanics import cache
        r = rigs.load("stage-on-avis")
        snap = r.snapshot("kane")
        ss = snap.state_space_arrays(list(snap.measurements), floor=None)
        heavy = [m for m in ("sympy", "pint", "symengine", r.derivation) if m in sys.modules]
        print(cache.VALUE_STATS.hits, cache.VALUE_STATS.misses, ss.A.shape[0], ",".join(heavy) or "-")
    """)
    env = {**os.environ, cache.ENV_DIR: str(cdir)}
    env.pop(cache.ENV_DISABLE, None)
    out = subprocess.run([sys.executable, "-c", script], cwd=ROOT, env=env, capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ["2", "0", "8", "-"]  # two hits, nothing derived, 4 DOF -> 8 states, no heavy import


# --- cached_value on its own: same path, its own counters ------------------------------------

def test_value_entry_name_hit_and_counters(cdir):
    key = "ab" * 32
    fn = Counter(lambda: {"gain": 2.5})
    before_derive = dataclasses.replace(cache.STATS)
    hits, misses = cache.VALUE_STATS.hits, cache.VALUE_STATS.misses
    assert cache.cached_value("demo", "one.two", key, fn, dict) == {"gain": 2.5}
    assert cache.cached_value("demo", "one.two", key, fn, dict) == {"gain": 2.5} and fn.calls == 1
    assert (cache.VALUE_STATS.hits, cache.VALUE_STATS.misses) == (hits + 1, misses + 1)
    assert cache.STATS == before_derive  # derivation counters untouched by values
    (entry,) = cdir.glob("*.pickle")
    assert entry.name.startswith("demo.one.two-") and len(entry.name) == len("demo.one.two-") + 32 + len(".pickle")
    # another key, kind or label is another entry
    cache.cached_value("demo", "one.two", "cd" * 32, fn, dict)
    cache.cached_value("other", "one.two", key, fn, dict)
    assert fn.calls == 3 and len(list(cdir.glob("*.pickle"))) == 3


def test_value_of_wrong_type_is_refused_and_not_written(cdir):
    with pytest.raises(TypeError, match=r"snapshot\.x\.kane: computed int, not a dict"):
        cache.cached_value("snapshot", "x.kane", "0" * 64, lambda: 3, dict)
    assert list(cdir.glob("*.pickle")) == []


def test_value_write_failure_is_counted_and_leaves_nothing(cdir, monkeypatch):
    def exploding_replace(src, dst):
        raise OSError("read-only")

    monkeypatch.setattr(cache.os, "replace", exploding_replace)
    failures = cache.VALUE_STATS.write_failures
    assert cache.cached_value("demo", "w", "1" * 64, lambda: [1, 2], list) == [1, 2]
    assert cache.VALUE_STATS.write_failures == failures + 1
    assert [p.name for p in cdir.iterdir()] == [cache._KEY_NAME]  # the key; no entry, no temporary file


def test_value_bypass_when_disabled(cdir, monkeypatch):
    monkeypatch.setenv(cache.ENV_DISABLE, "yes")
    fn = Counter(lambda: (1.0,))
    misses = cache.VALUE_STATS.misses
    for _ in range(2):
        assert cache.cached_value("demo", "off", "2" * 64, fn, tuple) == (1.0,)
    assert fn.calls == 2 and cache.VALUE_STATS.misses == misses and not cdir.exists()
