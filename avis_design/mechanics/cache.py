"""On-disk cache of derived :class:`~avis_design.mechanics.MechanicalModel` objects.

A symbolic derivation (Kane's method for ``tcn25`` takes ~1.4 s) is a pure function of
the source code that performs it, so its result is cached under a key made of

* the derivation module name and the method (``"kane"``, ``"newton"``...);
* the SHA-256 of the source of the derivation module **and of every project module it
  imports, transitively** (imports found with :mod:`ast`, followed while they resolve to
  files of the derivation's own top-level package or of ``avis_design``): a change in
  ``derivations/tcn25.py`` or in ``avis_design/mechanics/blocks.py`` is a miss;
* the versions of the toolkit, sympy, symengine and pint, and the Python version (the
  pickle format).

So an entry is never stale: if any of those sources changed, the key changed.  The key
is computed without importing anything: module files are located from the package
directories (never by importing parent packages) and versions read from the installed
distributions' metadata when the package is not imported yet, so a cache hit costs file
reads and hashes only.  :func:`cached_value` stores other pure results of those sources
under keys the caller extends (the parsed rig files and the numeric snapshots that make
a repeated ``avis-design check`` fast, :mod:`avis_design.rigs`).  Both go through one
read / validate / compute / write path (:func:`_through_cache`): an entry
``<name>-<key[:32]>.pickle`` (``derivations.tcn25.kane-...``, ``snapshot.tcn25.kane-...``) is a
pickle of ``{"key", "name", "value"}`` written atomically (temporary file in the cache
directory, fsync, ``os.replace``); an entry that cannot be read, or that reads as something
else than a value of the expected type under that key and name, is recomputed and rewritten.
Counters: :data:`STATS` (derivations), :data:`VALUE_STATS` (other values).

All of it is our own code on the standard library (``ast``, ``hashlib``, ``pickle``,
``importlib.util``, and the shared atomic writer :mod:`avis_design.atomic`); no numerical library is involved.

The directory is ``$AVIS_DESIGN_CACHE`` if set, else ``~/.cache/avis_design``; set
``AVIS_DESIGN_NO_CACHE=1`` to bypass the cache (derive every time, write nothing).
Errors writing the cache (read-only directory, full disk) never fail a derivation.

The key is computed from the files on disk when :func:`cached_derive` is called, so the
``derive_fn`` passed must come from those files (as in a CLI run, which imports and
derives at once).  Pickles execute code when loaded: the cache directory must be
writable only by its user, like any ``~/.cache``.
"""

from __future__ import annotations

import ast
import dataclasses
import hashlib
import importlib.util
import json
import os
import pickle
import sys
from pathlib import Path
from typing import Any, Callable

import avis_design
from avis_design.atomic import atomic_write
from avis_design.mechanics.model import MechanicalModel

ENV_DIR = "AVIS_DESIGN_CACHE"
ENV_DISABLE = "AVIS_DESIGN_NO_CACHE"
_FORMAT = 3  # bump when the entry layout changes (3: one {"key", "name", "value"} layout)
_VERSIONED = ("sympy", "symengine", "pint")  # their results end up in entries


def cache_dir() -> Path:
    """``$AVIS_DESIGN_CACHE`` or ``~/.cache/avis_design``."""
    env = os.environ.get(ENV_DIR)
    return Path(env).expanduser() if env else Path.home() / ".cache" / "avis_design"


def enabled() -> bool:
    return os.environ.get(ENV_DISABLE, "").strip().lower() not in ("1", "true", "yes", "on")


# --- source fingerprint ---------------------------------------------------------------------
def _origin(name: str) -> Path | None:
    """The source file of module ``name`` (None if it is not a .py file or cannot be found).

    Imports nothing: an imported module gives its ``__file__``; otherwise the top-level
    package is found on ``sys.path`` (``find_spec`` of a top-level name does not import)
    and the submodule's file looked up in its directories.
    """
    mod = sys.modules.get(name)
    origin = getattr(mod, "__file__", None) if mod is not None else None
    if origin is not None:
        return Path(origin) if origin.endswith(".py") else None
    top, _, rest = name.partition(".")
    try:
        spec = importlib.util.find_spec(top)
    except (ImportError, ValueError, AttributeError):
        return None
    if spec is None:
        return None
    if not rest:
        return Path(spec.origin) if spec.origin and spec.origin.endswith(".py") else None
    *parents, leaf = rest.split(".")
    for folder in spec.submodule_search_locations or ():
        base = Path(folder).joinpath(*parents)
        for candidate in (base / leaf / "__init__.py", base / f"{leaf}.py"):
            if candidate.is_file():
                return candidate
    return None


def _version(dist: str) -> str:
    """Version of an installed distribution, without importing it when it is not imported.

    The ``<dist>-<version>.dist-info`` folder next to the package gives it (what
    ``importlib.metadata`` reads, at a tenth of the cost); ``importlib.metadata`` otherwise.
    """
    mod = sys.modules.get(dist)
    version = getattr(mod, "__version__", None) if mod is not None else None
    if version is not None:
        return str(version)
    try:
        spec = importlib.util.find_spec(dist)
    except (ImportError, ValueError, AttributeError):
        spec = None
    if spec is not None and spec.origin:
        site = Path(spec.origin).parent.parent if spec.submodule_search_locations else Path(spec.origin).parent
        infos = list(site.glob(f"{dist}-*.dist-info"))
        if len(infos) == 1:
            return infos[0].name[len(dist) + 1:-len(".dist-info")]
    from importlib import metadata

    try:
        return str(metadata.version(dist))
    except metadata.PackageNotFoundError:
        return "absent"


_IMPORTS_MEMO: dict[str, frozenset[str]] = {}


_INDEX_NAME = "imports-index.json"
_index_state = {"loaded": None, "dirty": False}


def _index() -> dict:
    """The on-disk index (module name and content hash) -> imports, loaded once per process.

    ``ast.parse`` of the sources costs more than the rest of a cache hit; the index is
    keyed on the content's SHA-256, so an edited file is parsed again, never misread.
    """
    folder = str(cache_dir())
    if _index_state["loaded"] != folder:
        _IMPORTS_MEMO.clear()
        _index_state.update(loaded=folder, dirty=False)
        if enabled():
            try:
                data = json.loads((Path(folder) / _INDEX_NAME).read_text())
                if isinstance(data, dict) and data.get("format") == _FORMAT:
                    _IMPORTS_MEMO.update({k: frozenset(v) for k, v in data.get("imports", {}).items()
                                          if isinstance(v, list)})
            except (OSError, ValueError):
                pass
    return _IMPORTS_MEMO


def _save_index() -> None:
    if not (_index_state["dirty"] and enabled()):
        return
    path = cache_dir() / _INDEX_NAME
    text = json.dumps({"format": _FORMAT, "imports": {k: sorted(v) for k, v in _IMPORTS_MEMO.items()}})
    if _atomic_bytes(path, text.encode()):
        _index_state["dirty"] = False


def _imports(path: Path, name: str, is_package: bool, data: bytes | None = None) -> set[str]:
    """Absolute names of the modules a source file imports (and of ``from X import y`` submodules)."""
    data = path.read_bytes() if data is None else data
    memo = _index()
    memo_key = f"{name}:{int(is_package)}:{hashlib.sha256(data).hexdigest()}"
    hit = memo.get(memo_key)
    if hit is not None:
        return set(hit)
    out = _parse_imports(data, path, name, is_package)
    memo[memo_key] = frozenset(out)
    _index_state["dirty"] = True
    return out


def _parse_imports(data: bytes, path: Path, name: str, is_package: bool) -> set[str]:
    try:
        tree = ast.parse(data, filename=str(path))
    except (SyntaxError, ValueError):
        return set()
    package = name if is_package else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".") if package else []
                base_parts = parts[: len(parts) - (node.level - 1)] if node.level > 1 else parts
                base = ".".join(base_parts + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            if base:
                out.add(base)
                out.update(f"{base}.{alias.name}" for alias in node.names if alias.name != "*")
    return out


def source_files(module_name: str) -> list[tuple[str, Path]]:
    """(module, file) of ``module_name`` and the project modules it imports, transitively.

    Followed: modules in the derivation's top-level package and in ``avis_design``
    (parent packages' ``__init__`` files included, since importing runs them).
    """
    return [(name, path) for name, path, _ in _sources(module_name)]


def _sources(module_name: str) -> list[tuple[str, Path, bytes]]:
    """(module, file, content) of :func:`source_files`; each file read once."""
    roots = {module_name.partition(".")[0], "avis_design"}
    seen: dict[str, tuple[Path, bytes]] = {}
    todo = [module_name]
    while todo:
        name = todo.pop()
        if name in seen or name.partition(".")[0] not in roots:
            continue
        path = _origin(name)
        if path is None:
            if name == module_name:
                raise ModuleNotFoundError(f"no source file for derivation module '{module_name}'")
            continue  # e.g. 'from pkg import function': not a module
        data = path.read_bytes()
        seen[name] = (path, data)
        parts = name.split(".")
        todo.extend(".".join(parts[:i]) for i in range(1, len(parts)))  # parent packages
        todo.extend(_imports(path, name, path.name == "__init__.py", data))
    _save_index()
    return sorted((name, path, data) for name, (path, data) in seen.items())


def fingerprint(module_name: str) -> str:
    """SHA-256 over the sources of :func:`source_files` and the versions in the key."""
    h = hashlib.sha256()
    h.update(versions().encode())
    for name, _, data in _sources(module_name):
        h.update(f"{name}\0{len(data)}\0".encode())
        h.update(data)
    return h.hexdigest()


def versions() -> str:
    """The versions every key includes (toolkit, sympy, symengine, pint, Python, entry format)."""
    dists = ";".join(f"{d}={_version(d)}" for d in _VERSIONED)
    return f"format={_FORMAT};avis_design={avis_design.__version__};{dists};python={sys.version_info[:3]}\n"


def cache_key(module_name: str, method: str) -> str:
    return hashlib.sha256(f"{module_name}\0{method}\0{fingerprint(module_name)}".encode()).hexdigest()


def _folder(directory: Path | str | None) -> Path:
    return Path(directory) if directory is not None else cache_dir()


def _entry_path(folder: Path, name: str, key: str) -> Path:
    return folder / f"{name.replace(os.sep, '_')}-{key[:32]}.pickle"


def entry_path(module_name: str, method: str, directory: Path | str | None = None) -> Path:
    """Where the entry of (module, method) for the current sources lives."""
    return _entry_path(_folder(directory), f"{module_name}.{method}", cache_key(module_name, method))


# --- read / write -------------------------------------------------------------------------------
def _atomic_bytes(path: Path, data: bytes) -> bool:
    """Atomic write (:func:`avis_design.atomic.atomic_write`, replacing).  False on failure
    (a cache that cannot be written is only slower, never wrong)."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(path, lambda fh: fh.write(data), force=True, binary=True)
        return True
    except OSError:
        return False


def _write(path: Path, entry: dict) -> bool:
    """Pickle ``entry`` to ``path`` atomically (:func:`_atomic_bytes`)."""
    return _atomic_bytes(path, pickle.dumps(entry, protocol=pickle.HIGHEST_PROTOCOL))


@dataclasses.dataclass
class Stats:
    """Counters of this process (for tests and ``--debug`` output)."""

    hits: int = 0
    misses: int = 0
    rejected: int = 0  # entries present but unreadable or not matching: recomputed
    write_failures: int = 0


STATS = Stats()  # derivations (cached_derive)
VALUE_STATS = Stats()  # other values (cached_value: parsed rigs, numeric snapshots)


def _through_cache(name: str, key_fn: Callable[[], str], compute: Callable[[], Any], expected: type,
                   stats: Stats, directory: Path | str | None, store: Callable[[Any], Any] | None = None) -> Any:
    """The one read / validate / compute / write path behind :func:`cached_derive` and
    :func:`cached_value`.

    ``name`` is the entry's readable name (``"derivations.tcn25.kane"``, ``"snapshot.tcn25.kane"``),
    ``key_fn()`` its full key (called only when the cache is enabled: it hashes sources).  The
    entry ``<dir>/<name>-<key[:32]>.pickle`` holds ``{"key", "name", "value"}``; one that cannot
    be unpickled, or whose key, name or value type (``expected``) does not match, is counted in
    ``stats.rejected``, recomputed and rewritten.  ``store(value)`` is what gets pickled
    (default: the value itself).
    """
    if not enabled():
        return compute()
    key = key_fn()
    path = _entry_path(_folder(directory), name, key)
    existed = True
    try:
        with open(path, "rb") as fh:
            entry = pickle.load(fh)
    except FileNotFoundError:
        entry, existed = None, False
    except Exception:  # truncated, garbage, unpicklable: recompute  # noqa: BLE001
        entry = None
    if (isinstance(entry, dict) and entry.get("key") == key and entry.get("name") == name
            and isinstance(entry.get("value"), expected)):
        stats.hits += 1
        return entry["value"]
    stats.misses += 1
    if existed:
        stats.rejected += 1
    value = compute()
    if not isinstance(value, expected):
        raise TypeError(f"{name}: computed {type(value).__name__}, not a {expected.__name__}")
    if not _write(path, {"key": key, "name": name, "value": value if store is None else store(value)}):
        stats.write_failures += 1
    return value


def cached_derive(module_name: str, method: str, derive_fn: Callable[[], MechanicalModel],
                  directory: Path | str | None = None) -> MechanicalModel:
    """``derive_fn()`` through the on-disk cache (see the module docstring).

    ``module_name``/``method`` name the derivation (``"derivations.tcn25"``, ``"kane"``);
    ``derive_fn`` computes it on a miss.  ``directory`` overrides :func:`cache_dir`.
    Counters: :data:`STATS`.
    """
    # dataclasses.replace: a copy without the per-model compiled function (unpicklable, rebuilt on demand)
    return _through_cache(f"{module_name}.{method}", lambda: cache_key(module_name, method), derive_fn,
                          MechanicalModel, STATS, directory, store=dataclasses.replace)


def cached_value(kind: str, label: str, key: str, compute: Callable[[], Any], expected: type,
                 directory: Path | str | None = None) -> Any:
    """``compute()`` through the on-disk cache under ``key`` (the caller's SHA-256 hex digest,
    which must cover every input of ``compute``, e.g. a :func:`fingerprint` and file contents).

    ``kind``/``label`` name the entry (``"snapshot"``, ``"tcn25.kane"``); an entry whose
    key, name or type (``expected``) does not match is recomputed and rewritten.  Same path
    as :func:`cached_derive` (:func:`_through_cache`), with its counters in :data:`VALUE_STATS`.
    """
    def full_key() -> str:  # the versions too: a value may hold objects of those packages
        return hashlib.sha256(f"{kind}\0{label}\0{key}\0{versions()}".encode()).hexdigest()

    return _through_cache(f"{kind}.{label}", full_key, compute, expected, VALUE_STATS, directory)


def clear(directory: Path | str | None = None) -> int:
    """Remove every cache entry (``*.pickle``) in the cache directory; returns how many."""
    folder = _folder(directory)
    n = 0
    try:
        (folder / _INDEX_NAME).unlink()
    except OSError:
        pass
    _index_state["loaded"] = None
    for p in folder.glob("*.pickle"):
        try:
            p.unlink()
            n += 1
        except OSError:
            pass
    return n
