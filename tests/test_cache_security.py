"""The on-disk cache cannot be poisoned or served stale (avis_design.mechanics.cache).

Poisoning: the directory must be private (0700, the user's, not a link), the key file
0600; an entry is unpickled only after its HMAC verifies, so a malicious, damaged or
foreign entry is recomputed and rewritten, never loaded; the imports index is checked
data.  Staleness: imports of other top-level user packages and ``importlib.import_module``
/ ``__import__`` calls with literal names are followed; installed packages are not.
Concurrency: two processes filling one empty cache agree and leave no temporary files.
"""

import dataclasses
import hashlib
import importlib
import json
import os
import pickle
import shutil
import signal
import stat
import subprocess
import sys
import textwrap
import uuid
import warnings
from pathlib import Path

import pytest

from avis_design.mechanics import cache
from test_model_cache import Counter  # counts derive calls

ROOT = Path(__file__).resolve().parents[1]
KEY = "ab" * 32


@pytest.fixture
def cdir(tmp_path, monkeypatch):
    """A cache directory that does not exist yet (the cache creates it)."""
    d = tmp_path / "cache"
    monkeypatch.setenv(cache.ENV_DIR, str(d))
    monkeypatch.delenv(cache.ENV_DISABLE, raising=False)
    return d


def fill(value=None, label="one"):
    """One cached_value entry; returns its path (the only entry with that label)."""
    cache.cached_value("demo", label, KEY, lambda: {"v": 1} if value is None else value, dict)
    (path,) = cache.cache_dir().glob(f"demo.{label}-*.pickle")
    return path


def snapshot(folder: Path) -> dict:
    """Every file below ``folder`` with its bytes (links as their target)."""
    out = {}
    for p in sorted(folder.rglob("*")):
        out[str(p.relative_to(folder))] = os.readlink(p) if p.is_symlink() else (p.read_bytes() if p.is_file() else "dir")
    return out


def cache_warnings(fn):
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        result = fn()
    return result, [w for w in record if issubclass(w.category, cache.CacheDirectoryWarning)]


# --- the directory and the key -------------------------------------------------------------

@pytest.mark.parametrize("umask,nested", [(0o022, True), (0o000, True), (0o077, True), (0o277, False)])
def test_new_directory_and_key_are_private_whatever_the_umask(tmp_path, monkeypatch, umask, nested):
    # 0o277 takes the owner's write bit too: the cache restores it on what it creates
    d = tmp_path / "a" / "b" / "cache" if nested else tmp_path / "cache"  # missing parents are created
    monkeypatch.setenv(cache.ENV_DIR, str(d))
    monkeypatch.delenv(cache.ENV_DISABLE, raising=False)
    old = os.umask(umask)
    try:
        assert cache.cached_value("demo", "umask", KEY, lambda: {"v": 2}, dict) == {"v": 2}
    finally:
        os.umask(old)
    st, key = os.lstat(d), os.lstat(d / cache._KEY_NAME)
    assert stat.S_ISDIR(st.st_mode) and stat.S_IMODE(st.st_mode) == 0o700 and st.st_uid == os.getuid()
    assert stat.S_ISREG(key.st_mode) and stat.S_IMODE(key.st_mode) == 0o600 and key.st_uid == os.getuid()
    assert key.st_size == 32 and key.st_nlink == 1  # the temporary name it was linked from is gone
    assert sorted(p.name for p in d.iterdir() if not p.name.endswith(".pickle")) == [cache._KEY_NAME]
    hits = cache.VALUE_STATS.hits
    assert cache.cached_value("demo", "umask", KEY, lambda: pytest.fail("computed again"), dict) == {"v": 2}
    assert cache.VALUE_STATS.hits == hits + 1


def test_each_cache_directory_has_its_own_random_key(tmp_path):
    keys = set()
    for name in ("one", "two"):
        cache.cached_value("demo", "k", KEY, lambda: {}, dict, directory=tmp_path / name)
        keys.add((tmp_path / name / cache._KEY_NAME).read_bytes())
    assert len(keys) == 2


def _other_owner(path: Path, monkeypatch):
    """Make ``path`` belong to someone else: really (chown) as root, else by changing who we are."""
    if os.geteuid() == 0:
        os.chown(path, 54321, 54321, follow_symlinks=False)
    else:
        real = os.getuid()
        monkeypatch.setattr(cache.os, "getuid", lambda: real + 1)


@pytest.mark.parametrize("how,says", [
    ("group-readable", "chmod 700"), ("world-writable", "chmod 700"), ("other-traversable", "chmod 700"),
    ("symlink", "symbolic link"), ("not a directory", "not a directory"), ("other owner", "not by you"),
])
def test_directory_not_private_is_not_used_at_all(cdir, tmp_path, monkeypatch, how, says):
    stored = fill({"stored": True})  # an authentic entry, written while the directory was private
    assert stored.is_file()
    if how == "group-readable":
        cdir.chmod(0o750)
    elif how == "world-writable":
        cdir.chmod(0o777)
    elif how == "other-traversable":
        cdir.chmod(0o701)
    elif how == "symlink":  # the link points at a private directory with good entries: still refused
        real = tmp_path / "real"
        cdir.rename(real)
        cdir.symlink_to(real, target_is_directory=True)
    elif how == "not a directory":
        shutil.rmtree(cdir)
        cdir.write_bytes(b"some file")
    elif how == "other owner":
        _other_owner(cdir, monkeypatch)
    before = snapshot(tmp_path)
    fn = Counter(lambda: {"stored": False})
    counts = dataclasses.replace(cache.VALUE_STATS)

    def calls():
        return [cache.cached_value("demo", "one", KEY, fn, dict) for _ in range(3)]

    values, caught = cache_warnings(calls)
    assert values == [{"stored": False}] * 3 and fn.calls == 3  # computed every time, the entry never read
    assert len(caught) == 1  # one warning for the directory, not one per call
    message = str(caught[0].message)
    assert str(cdir) in message and says in message and "not used" in message
    assert snapshot(tmp_path) == before  # nothing written, nothing created
    assert cache.VALUE_STATS.not_private == counts.not_private + 3
    assert cache.VALUE_STATS.hits == counts.hits and cache.VALUE_STATS.rejected == counts.rejected


def test_directory_made_private_again_is_used(cdir):
    fill({"stored": True})
    cdir.chmod(0o755)
    _, caught = cache_warnings(lambda: cache.cached_value("demo", "one", KEY, lambda: {"stored": False}, dict))
    assert len(caught) == 1 and f"chmod 700 {cdir}" in str(caught[0].message)
    cdir.chmod(0o700)  # the fix the warning names
    assert cache.cached_value("demo", "one", KEY, lambda: pytest.fail("computed again"), dict) == {"stored": True}


@pytest.mark.parametrize("how", ["readable by others", "symlink", "other owner"])
def test_key_file_not_private_is_refused(cdir, tmp_path, monkeypatch, how):
    fill()
    key = cdir / cache._KEY_NAME
    if how == "readable by others":
        key.chmod(0o644)
    elif how == "symlink":
        elsewhere = tmp_path / "leaked.key"
        elsewhere.write_bytes(key.read_bytes())
        key.unlink()
        key.symlink_to(elsewhere)
    else:
        if os.geteuid() != 0:
            pytest.skip("giving a file away needs root")
        os.chown(key, 54321, 54321)
    before = snapshot(cdir)
    fn = Counter(lambda: {"v": 9})
    value, caught = cache_warnings(lambda: cache.cached_value("demo", "one", KEY, fn, dict))
    assert value == {"v": 9} and fn.calls == 1
    assert len(caught) == 1 and str(key) in str(caught[0].message) and "rm " in str(caught[0].message)
    assert snapshot(cdir) == before


@pytest.mark.parametrize("size", [0, 5, 33])
def test_damaged_key_is_replaced_and_its_entries_recomputed(cdir, size):
    path = fill({"v": 1})
    key = cdir / cache._KEY_NAME
    old = key.read_bytes()
    key.write_bytes((old * 2)[:size])
    fn = Counter(lambda: {"v": 1})
    rejected = cache.VALUE_STATS.rejected
    value, caught = cache_warnings(lambda: cache.cached_value("demo", "one", KEY, fn, dict))
    assert value == {"v": 1} and fn.calls == 1 and caught == []
    assert cache.VALUE_STATS.rejected == rejected + 1  # the old entry no longer verifies
    new = key.read_bytes()
    assert len(new) == 32 and new != old and stat.S_IMODE(key.stat().st_mode) == 0o600
    assert cache._unseal(new, path.read_bytes()) is not None  # rewritten under the new key


# --- entries: authenticated before unpickling ----------------------------------------------

class Evil:
    """A pickle whose loading writes a marker file: what an attacker would plant."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (exec, (f"open({str(self.marker)!r}, 'w').write('pwned')",))


@pytest.mark.parametrize("form", ["raw pickle", "zero tag", "foreign key", "sealed by another directory"])
def test_malicious_entry_is_never_unpickled(cdir, tmp_path, form):
    path = fill({"v": 1})
    secret = (cdir / cache._KEY_NAME).read_bytes()
    entry = pickle.loads(cache._unseal(secret, path.read_bytes()))
    proof, marker = tmp_path / "proof", tmp_path / "marker"
    pickle.loads(pickle.dumps(Evil(proof)))
    assert proof.read_text() == "pwned"  # the payload is real: loading it runs code
    body = pickle.dumps({"key": entry["key"], "name": entry["name"], "value": Evil(marker)})
    if form == "raw pickle":  # the old entry layout
        poison = body
    elif form == "zero tag":
        poison = cache._MAGIC + bytes(32) + body
    elif form == "foreign key":
        poison = cache._seal(os.urandom(32), body)
    else:  # authentic for another cache directory (another key), copied in here
        cache.cached_value("demo", "x", KEY, lambda: {}, dict, directory=tmp_path / "other")
        poison = cache._seal((tmp_path / "other" / cache._KEY_NAME).read_bytes(), body)
    path.write_bytes(poison)
    fn = Counter(lambda: {"v": 1})
    rejected = cache.VALUE_STATS.rejected
    assert cache.cached_value("demo", "one", KEY, fn, dict) == {"v": 1} and fn.calls == 1
    assert not marker.exists()
    assert cache.VALUE_STATS.rejected == rejected + 1
    assert cache._unseal(secret, path.read_bytes()) is not None  # rewritten, authentic again
    assert cache.cached_value("demo", "one", KEY, fn, dict) == {"v": 1} and fn.calls == 1  # then a hit


def _flip(pos):
    return lambda good: good[:pos(good)] + bytes([good[pos(good)] ^ 0x01]) + good[pos(good) + 1:]


DAMAGE = {
    "empty": lambda good: b"",
    "magic only": lambda good: good[: len(cache._MAGIC)],
    "tag cut": lambda good: good[: len(cache._MAGIC) + 31],
    "no body": lambda good: good[: len(cache._MAGIC) + 32],
    "last byte cut": lambda good: good[:-1],
    "byte appended": lambda good: good + b"\0",
    "flip in magic": _flip(lambda g: 0),
    "flip in tag": _flip(lambda g: len(cache._MAGIC) + 5),
    "flip in body": _flip(lambda g: len(g) // 2 + 20),
    "flip last bit": _flip(lambda g: len(g) - 1),
}


@pytest.mark.parametrize("damage", sorted(DAMAGE))
def test_damaged_entry_is_recomputed_and_rewritten(cdir, damage):
    path = fill({"v": 3})
    good = path.read_bytes()
    bad = DAMAGE[damage](good)
    assert bad != good
    path.write_bytes(bad)
    fn = Counter(lambda: {"v": 3})
    rejected = cache.VALUE_STATS.rejected
    assert cache.cached_value("demo", "one", KEY, fn, dict) == {"v": 3} and fn.calls == 1
    assert cache.VALUE_STATS.rejected == rejected + 1
    assert cache._unseal((cdir / cache._KEY_NAME).read_bytes(), path.read_bytes()) is not None


def test_swapped_authentic_entries_are_not_served(cdir):
    """An authentic entry copied over another's file: its name does not match, recomputed."""
    a, b = fill({"who": "a"}, label="a"), fill({"who": "b"}, label="b")
    shutil.copyfile(a, b)
    fn = Counter(lambda: {"who": "b"})
    assert cache.cached_value("demo", "b", KEY, fn, dict) == {"who": "b"} and fn.calls == 1


def test_entry_replaced_by_a_link_or_a_fifo(cdir, tmp_path):
    path = fill({"v": 4})
    target = tmp_path / "target.pickle"
    authentic = path.read_bytes()
    target.write_bytes(authentic)  # authentic bytes, but behind a link
    path.unlink()
    path.symlink_to(target)
    fn = Counter(lambda: {"v": 4})
    assert cache.cached_value("demo", "one", KEY, fn, dict) == {"v": 4} and fn.calls == 1
    assert not path.is_symlink() and path.is_file()  # the link was replaced, its target untouched
    assert target.read_bytes() == authentic
    path.unlink()
    os.mkfifo(path)  # opening a FIFO for reading would block without O_NONBLOCK

    def stuck(signum, frame):
        raise TimeoutError("reading a FIFO entry blocked")

    previous = signal.signal(signal.SIGALRM, stuck)
    signal.alarm(20)
    try:
        assert cache.cached_value("demo", "one", KEY, fn, dict) == {"v": 4} and fn.calls == 2
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    assert stat.S_ISREG(os.lstat(path).st_mode)


def test_entry_name_cannot_leave_the_directory(cdir):
    assert cache.cached_value("demo", f"..{os.sep}..{os.sep}escape", KEY, lambda: {"v": 5}, dict) == {"v": 5}
    (entry,) = [p for p in cdir.iterdir() if p.name.endswith(".pickle")]
    assert entry.parent == cdir and os.sep not in entry.name
    assert not list(cdir.parent.parent.glob("escape*"))


@pytest.mark.parametrize("kind,label,key,expected,what", [
    ("demo", "x", "", dict, "key"), ("demo", "x", 12, dict, "key"), ("", "x", KEY, dict, "kind"),
    ("demo", None, KEY, dict, "label"), ("demo", "x", KEY, "dict", "expected"),
])
def test_cached_value_bad_arguments(cdir, kind, label, key, expected, what):
    with pytest.raises(cache.CacheValueError, match=rf"cached_value: {what} must be"):
        cache.cached_value(kind, label, key, lambda: {}, expected)
    assert not cdir.exists()


def test_missing_derivation_source_is_named(cdir):
    with pytest.raises(cache.SourceNotFoundError, match="no source file for derivation module 'no_such_pkg_x.deriv'"):
        cache.cached_derive("no_such_pkg_x.deriv", "kane", lambda: pytest.fail("derived"))
    assert issubclass(cache.SourceNotFoundError, ModuleNotFoundError)  # what avis_design.rigs catches


def test_clear_removes_entries_and_index_but_keeps_the_key(cdir):
    fill()
    fill(label="two")
    key = (cdir / cache._KEY_NAME).read_bytes()
    (cdir / cache._INDEX_NAME).write_text("{}")
    assert cache.clear() == 2
    assert sorted(p.name for p in cdir.iterdir()) == [cache._KEY_NAME]
    assert (cdir / cache._KEY_NAME).read_bytes() == key


# --- source following: other top-level packages and dynamic imports -----------------------

DERIV = '''
import sympy as sp
from avis_design.mechanics.model import MechanicalModel
from {helper_pkg} import helper
{dynamic}

k, m = sp.symbols("k m", positive=True)


def derive():
    K = sp.Matrix([[helper.SCALE * dyn.FACTOR * k]])
    return MechanicalModel(name="tmp", method="direct", M=sp.Matrix([[m]]), D=sp.zeros(1, 1), K=K,
                           B=sp.Matrix([[1]]), K0=sp.zeros(1, 0), D0=sp.zeros(1, 0),
                           coordinates=("x",), coordinate_units=("m",), inputs=("F",), input_units=("N",),
                           floor_inputs=(), floor_units=(), parameters=(k, m))
'''

DYNAMIC = {
    "importlib.import_module": 'import importlib\ndyn = importlib.import_module("{dyn_pkg}.dyn")',
    "aliased module": 'import importlib as il\ndyn = il.import_module("{dyn_pkg}.dyn")',
    "aliased function": 'from importlib import import_module as load\ndyn = load("{dyn_pkg}.dyn")',
    "relative with package": 'import importlib\ndyn = importlib.import_module(".dyn", package="{dyn_pkg}")',
    "__import__": 'dyn = __import__("{dyn_pkg}.dyn", fromlist=["FACTOR"])',
    "inside a function": 'def _load():\n    import importlib\n    return importlib.import_module("{dyn_pkg}.dyn")\n'
                         'dyn = _load()',
}


@pytest.fixture
def packages(tmp_path, monkeypatch):
    """Three throw-away top-level packages on sys.path: the derivation's, a helper's and one
    imported dynamically.  ``write(scale=, factor=, dynamic=)`` rewrites them and reimports."""
    tag = uuid.uuid4().hex[:8]
    root = tmp_path / "src"
    names = {"deriv_pkg": f"avis_sec_d_{tag}", "helper_pkg": f"avis_sec_h_{tag}", "dyn_pkg": f"avis_sec_y_{tag}"}
    for pkg in names.values():
        (root / pkg).mkdir(parents=True)
        (root / pkg / "__init__.py").write_text("")
    monkeypatch.syspath_prepend(str(root))
    monkeypatch.setattr(sys, "dont_write_bytecode", True)  # same-second rewrites must not load a stale .pyc

    def forget():
        for name in [n for n in sys.modules if tag in n]:
            del sys.modules[name]
        importlib.invalidate_caches()

    def write(scale=1, factor=1, dynamic="importlib.import_module"):
        (root / names["helper_pkg"] / "helper.py").write_text(f"SCALE = {scale}\n")
        (root / names["dyn_pkg"] / "dyn.py").write_text(f"FACTOR = {factor}\n")
        (root / names["deriv_pkg"] / "deriv.py").write_text(
            DERIV.format(dynamic=DYNAMIC[dynamic].format(**names), **names))
        forget()
        return importlib.import_module(write.module)

    write.module = f"{names['deriv_pkg']}.deriv"
    write.helper = f"{names['helper_pkg']}.helper"
    write.dyn = f"{names['dyn_pkg']}.dyn"
    write.root, write.names, write.forget = root, names, forget
    yield write
    forget()


@pytest.mark.parametrize("dynamic", sorted(DYNAMIC))
def test_edits_in_another_package_and_in_a_dynamic_import_are_misses(packages, cdir, dynamic):
    mod = packages(scale=2, factor=3, dynamic=dynamic)
    files = dict(cache.source_files(packages.module))
    assert {packages.module, packages.helper, packages.dyn, "avis_design.mechanics.model"} <= set(files)
    assert files[packages.dyn] == packages.root / packages.names["dyn_pkg"] / "dyn.py"
    first_key = cache.cache_key(packages.module, "direct")
    assert cache.cached_derive(packages.module, "direct", mod.derive).K[0, 0] == 6 * mod.k
    fn = Counter(mod.derive)
    assert cache.cached_derive(packages.module, "direct", fn).K[0, 0] == 6 * mod.k and fn.calls == 0  # a hit

    mod = packages(scale=2, factor=5, dynamic=dynamic)  # only the dynamically imported module changed
    dyn_key = cache.cache_key(packages.module, "direct")
    assert dyn_key != first_key
    fn = Counter(mod.derive)
    assert cache.cached_derive(packages.module, "direct", fn).K[0, 0] == 10 * mod.k and fn.calls == 1

    mod = packages(scale=7, factor=5, dynamic=dynamic)  # only the helper in the other package changed
    assert cache.cache_key(packages.module, "direct") not in (first_key, dyn_key)
    fn = Counter(mod.derive)
    assert cache.cached_derive(packages.module, "direct", fn).K[0, 0] == 35 * mod.k and fn.calls == 1


def test_key_is_computed_without_importing_the_followed_packages(packages, cdir):
    packages(dynamic="importlib.import_module")
    packages.forget()
    files = dict(cache.source_files(packages.module))
    assert {packages.module, packages.helper, packages.dyn} <= set(files)
    assert not [n for n in sys.modules if any(pkg in n for pkg in packages.names.values())]


def test_installed_and_standard_library_modules_are_not_followed(packages, cdir, tmp_path, monkeypatch):
    site = tmp_path / "venv" / "lib" / "site-packages"  # an installed distribution on sys.path
    (site / "avis_sec_installed").mkdir(parents=True)
    (site / "avis_sec_installed" / "__init__.py").write_text("from . import inner\n")
    (site / "avis_sec_installed" / "inner.py").write_text("X = 1\n")
    monkeypatch.syspath_prepend(str(site))
    cache._ROOTS_MEMO.clear()
    packages()
    deriv = packages.root / packages.names["deriv_pkg"] / "deriv.py"
    deriv.write_text(deriv.read_text() + "\nimport json, email.mime.text, numpy, sympy.physics.mechanics\n"
                     "import avis_sec_installed.inner\n")
    packages.forget()
    names = {n for n, _ in cache.source_files(packages.module)}
    assert {packages.module, packages.helper, packages.dyn} <= names
    for outside in ("json", "email", "numpy", "sympy", "avis_sec_installed"):
        assert not [n for n in names if n == outside or n.startswith(outside + ".")], outside
    assert cache._installed(Path(json.__file__)) and cache._installed(Path(pytest.__file__))
    assert cache._installed(site / "avis_sec_installed" / "inner.py")
    assert not cache._installed(Path(cache.__file__)) and not cache._installed(deriv)
    before = cache.cache_key(packages.module, "direct")
    (site / "avis_sec_installed" / "inner.py").write_text("X = 2\n")  # installed code: not part of the key
    assert cache.cache_key(packages.module, "direct") == before


def test_parse_finds_literal_dynamic_imports_only():
    src = textwrap.dedent('''
        import importlib, importlib as il
        from importlib import import_module, import_module as im
        import builtins
        from . import sibling
        from .. import up
        from .sub.deep import thing
        importlib.import_module("a.one")
        il.import_module("a.two")
        import_module("a.three")
        im(name="a.four")
        importlib.import_module(".five", "b")
        importlib.import_module("..six", package="b.c")
        importlib.import_module(".seven", __package__)
        __import__("a.eight")
        builtins.__import__("a.nine", None, None, ["x", "*"])
        __import__("ten", globals(), locals(), [], 1)
        name = "a.computed"
        importlib.import_module(name)
        importlib.import_module(f"a.{name}")
        importlib.import_module(".no_anchor")
        importlib.import_module("...too.high", "b")
        other.import_module("a.not_importlib")
    ''').encode()
    got = cache._parse_imports(src, Path("pkg/sub/mod.py"), "pkg.sub.mod", False)
    assert got == {
        "importlib", "importlib.import_module", "builtins", "pkg.sub", "pkg.sub.sibling", "pkg", "pkg.up", "pkg.sub.sub.deep",
        "pkg.sub.sub.deep.thing", "a.one", "a.two", "a.three", "a.four", "b.five", "b.six", "pkg.sub.seven",
        "a.eight", "a.nine", "a.nine.x", "pkg.sub.ten",
    }
    top = cache._parse_imports(b"from .. import x\nfrom . import y\n", Path("t.py"), "t", False)
    assert top == set()  # relative imports beyond the top-level package name nothing


# --- the imports index: checked data -----------------------------------------------------------

def _hide_import(data: dict, module: str) -> dict:
    """The index with the imports of ``module`` emptied and its MAC left as it was."""
    data["imports"] = {k: ([] if k.startswith(module + ":") else v) for k, v in data["imports"].items()}
    return data


TAMPER = {
    "not json": lambda d: b"{not json",
    "a list": lambda d: json.dumps([1, 2]).encode(),
    "other format": lambda d: json.dumps({**d, "format": 3}).encode(),
    "imports a list": lambda d: json.dumps({**d, "imports": []}).encode(),
    "value not a list": lambda d: json.dumps({**d, "imports": {k: "x" for k in d["imports"]}}).encode(),
    "names not str": lambda d: json.dumps({**d, "imports": {k: [1] for k in d["imports"]}}).encode(),
    "no hmac": lambda d: json.dumps({k: v for k, v in d.items() if k != "hmac"}).encode(),
    "deep nesting": lambda d: b"[" * 100000 + b"]" * 100000,
}


@pytest.mark.parametrize("tamper", sorted(TAMPER) + ["hidden import"])
def test_tampered_index_is_ignored_and_rebuilt(packages, cdir, tamper):
    packages()
    cache._index_state["loaded"] = None
    honest = cache.cache_key(packages.module, "direct")  # parses the sources, writes the index
    index = cdir / cache._INDEX_NAME
    data = json.loads(index.read_text())
    assert set(data) == {"format", "imports", "hmac"} and data["imports"]
    if tamper == "hidden import":  # well-typed, would make an edit of the helper invisible if trusted
        bad = json.dumps(_hide_import(data, packages.module)).encode()
    else:
        bad = TAMPER[tamper](data)
    index.write_bytes(bad)
    cache._index_state["loaded"] = None  # as in a new process
    assert cache.cache_key(packages.module, "direct") == honest
    assert packages.helper in dict(cache.source_files(packages.module))
    assert index.read_bytes() != bad and cache._parse_index(index.read_bytes(),
                                                            (cdir / cache._KEY_NAME).read_bytes())  # rebuilt


def test_index_is_used_when_authentic(packages, cdir, monkeypatch):
    packages()
    cache._index_state["loaded"] = None
    honest = cache.cache_key(packages.module, "direct")
    cache._index_state["loaded"] = None

    def no_parsing(*args):
        raise AssertionError("parsed although the index has it")

    monkeypatch.setattr(cache, "_parse_imports", no_parsing)
    assert cache.cache_key(packages.module, "direct") == honest


# --- concurrency --------------------------------------------------------------------------------

FILLER = textwrap.dedent("""
    import dataclasses, hashlib, importlib, json, sys, time
    from pathlib import Path
    from avis_design.mechanics import cache

    barrier, me, module, n = Path(sys.argv[1]), sys.argv[2], sys.argv[3], int(sys.argv[4])
    mod = importlib.import_module(module)  # before the barrier: both start the cache at once
    (barrier / f"ready-{me}").touch()
    deadline = time.monotonic() + 60
    while len(list(barrier.glob("ready-*"))) < 2:
        if time.monotonic() > deadline:
            sys.exit("the other process never came")
        time.sleep(0.0005)
    out = {"derive": str(cache.cached_derive(module, "direct", mod.derive).K)}
    for i in range(n):
        def compute(i=i):
            time.sleep(0.002)  # widen the window in which both compute the same entry
            return {"i": i, "digest": hashlib.sha256(str(i).encode()).hexdigest()}
        out[f"v{i}"] = cache.cached_value("race", f"v{i}", hashlib.sha256(f"k{i}".encode()).hexdigest(), compute, dict)
    print(json.dumps({"values": out, "derive": dataclasses.asdict(cache.STATS),
                      "value": dataclasses.asdict(cache.VALUE_STATS)}))
""")


@pytest.mark.parametrize("start", ["no directory", "empty private directory"])
def test_two_processes_filling_one_cache(packages, cdir, tmp_path, start):
    n = 30
    mod = packages(scale=2, factor=3)
    if start == "empty private directory":
        cdir.mkdir(mode=0o700)
    barrier = tmp_path / "barrier"
    barrier.mkdir()
    env = {**os.environ, cache.ENV_DIR: str(cdir), "PYTHONDONTWRITEBYTECODE": "1",
           "PYTHONPATH": os.pathsep.join([str(packages.root), str(ROOT)])}
    env.pop(cache.ENV_DISABLE, None)
    procs = [subprocess.Popen([sys.executable, "-c", FILLER, str(barrier), str(i), packages.module, str(n)],
                              cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for i in range(2)]
    outs = []
    for p in procs:
        stdout, stderr = p.communicate(timeout=300)
        assert p.returncode == 0, stderr
        assert "CacheDirectoryWarning" not in stderr, stderr
        outs.append(json.loads(stdout))
    assert outs[0]["values"] == outs[1]["values"]
    for out in outs:  # every call either hit or computed, never failed to write or met a bad entry
        assert out["value"]["hits"] + out["value"]["misses"] == n and out["derive"]["hits"] + out["derive"]["misses"] == 1
        assert out["value"]["write_failures"] == out["derive"]["write_failures"] == 0
        assert out["value"]["rejected"] == out["derive"]["rejected"] == 0
    names = sorted(p.name for p in cdir.iterdir())
    entries = [x for x in names if x.endswith(".pickle")]
    assert len(entries) == n + 1
    assert sorted(set(names) - set(entries)) == sorted([cache._INDEX_NAME, cache._KEY_NAME])  # no temporary file
    assert not [x for x in names if x.startswith(".") or x.endswith(".tmp")]
    # every entry is authentic under the one key and holds what both processes returned
    counts = dataclasses.replace(cache.VALUE_STATS)
    for i in range(n):
        value = cache.cached_value("race", f"v{i}", hashlib.sha256(f"k{i}".encode()).hexdigest(),
                                   lambda: pytest.fail("computed again"), dict)
        assert value == outs[0]["values"][f"v{i}"]
    assert cache.VALUE_STATS.hits == counts.hits + n and cache.VALUE_STATS.rejected == counts.rejected
    model = cache.cached_derive(packages.module, "direct", lambda: pytest.fail("derived again"))
    assert str(model.K) == outs[0]["values"]["derive"] and model.K[0, 0] == 6 * mod.k
