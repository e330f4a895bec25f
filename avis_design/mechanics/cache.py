"""On-disk cache of derived :class:`~avis_design.mechanics.MechanicalModel` objects.

A symbolic derivation (Kane's method for ``tcn25`` takes ~1.4 s) is a pure function of
the source code that performs it, so its result is cached under a key made of

* the derivation module name and the method (``"kane"``, ``"newton"``...);
* the SHA-256 of the source of the derivation module **and of every user module it
  imports, transitively**: imports are found with :mod:`ast` (``import``, ``from ... import``,
  and ``importlib.import_module("name")`` / ``__import__("name")`` calls with a string-literal
  name) and followed to any module whose file is neither in the standard library nor in an
  installed distribution (``site-packages``, ``dist-packages``), i.e. project and user code
  anywhere on ``sys.path``; the derivation's own top-level package and ``avis_design`` are
  always followed.  A change in ``derivations/tcn25.py``, in a helper package next to it or
  in ``avis_design/mechanics/blocks.py`` is a miss.  A module named by a computed string
  cannot be seen and is not followed;
* the versions of the toolkit, sympy, symengine and pint, and the Python version (the
  pickle format).

So an entry is never stale: if any of those sources changed, the key changed.  The key
is computed without importing anything: module files are located from the package
directories (never by importing parent packages) and versions read from the installed
distributions' metadata when the package is not imported yet, so a cache hit costs file
reads and hashes only.  :func:`cached_value` stores other pure results of those sources
under keys the caller extends (the parsed rig files and the numeric snapshots that make
a repeated ``avis-design check`` fast, :mod:`avis_design.rigs`).  Both go through one
read / verify / compute / write path (:func:`_through_cache`).  Counters: :data:`STATS`
(derivations), :data:`VALUE_STATS` (other values).

Trust model.  Unpickling runs code, so an entry is only unpickled when it provably was
written by this user's own cache code:

* the directory (``$AVIS_DESIGN_CACHE`` if set, else ``~/.cache/avis_design``) is created
  with mode 0700 and, before every use, must be a real directory (not a symbolic link)
  owned by ``os.getuid()`` with no group or other permission bits.  Otherwise the cache is
  not used at all (every result is computed, nothing is read or written) and one
  :class:`CacheDirectoryWarning` per directory names it and the fix (``chmod 700 DIR``);
* the directory holds a per-user secret key, ``hmac.key``: 32 bytes from :mod:`secrets`
  in a file created with ``os.open(O_CREAT | O_EXCL)`` and mode 0600 (written to a
  temporary name, then hard-linked into place, so a concurrent reader never sees a partial
  key).  It is opened relative to the checked directory's descriptor, without following
  links, and must be a regular file of the user with no group or other bits;
* an entry ``<name>-<key[:32]>.pickle`` is ``MAGIC + tag + body`` with
  ``tag = HMAC-SHA256(secret, MAGIC + body)`` and ``body`` the pickle of
  ``{"key", "name", "value"}``.  The tag is checked (constant time) *before*
  ``pickle.loads``; an entry that fails it (truncated, bit-flipped, written under another
  key, not an entry at all, a link or a special file) is never unpickled.  An authentic
  entry whose key, name or value type does not match is not served either.  Both are
  counted in ``stats.rejected``, recomputed and rewritten; none of this is ever an error;
* the imports index ``imports-index.json`` (the imports of each source file, keyed on the
  file's SHA-256, so that a hit need not parse the sources) is JSON, which cannot run code;
  it is still treated as untrusted data: its types are checked and it carries an HMAC of
  its content under the same key, so a damaged index cannot hide an import and make a key
  stale.  It is then simply ignored and rebuilt.

What is trusted, then: the user's own account (anyone who can write the user's files can
change the sources anyway) and the key's secrecy, which rests on the 0700 directory and
the 0600 key file.  Entries are written atomically (:func:`avis_design.atomic.atomic_write`:
temporary file in the cache directory, fsync, ``os.replace``), so processes filling one
cache concurrently each see a missing or a whole entry and leave no temporary files.
The parent directories are not checked: do not point ``$AVIS_DESIGN_CACHE`` below a
directory other users can rename things in.

All of it is our own code on the standard library (``ast``, ``hashlib``, ``hmac``,
``pickle``, ``importlib.util``, and the shared atomic writer); no numerical library is
involved.  Set ``AVIS_DESIGN_NO_CACHE=1`` to bypass the cache (derive every time, write
nothing).  Errors writing the cache (read-only directory, full disk) never fail a
derivation.  The key is computed from the files on disk when :func:`cached_derive` is
called, so the ``derive_fn`` passed must come from those files (as in a CLI run, which
imports and derives at once).
"""

from __future__ import annotations

import ast
import dataclasses
import hashlib
import hmac
import importlib.util
import json
import os
import pickle
import stat
import sys
import sysconfig
import warnings
from pathlib import Path
from typing import Any, Callable

import avis_design
from avis_design.atomic import atomic_write
from avis_design.mechanics.model import MechanicalModel

ENV_DIR = "AVIS_DESIGN_CACHE"
ENV_DISABLE = "AVIS_DESIGN_NO_CACHE"
_FORMAT = 4  # bump when the entry layout changes (4: HMAC-authenticated entries and index)
_VERSIONED = ("sympy", "symengine", "pint")  # their results end up in entries
_ALWAYS_FOLLOWED = ("avis_design",)
_KEY_NAME = "hmac.key"
_KEY_BYTES = 32
_INDEX_NAME = "imports-index.json"
_MAGIC = b"AVISDC4\n"  # first bytes of every entry; part of the authenticated bytes
_TAG_BYTES = hashlib.sha256().digest_size
_INDEX_DOMAIN = b"avis_design imports index\0"  # index MACs can never pass as entry MACs
# the checks need uids and descriptor-relative, link-refusing opens (POSIX)
_SUPPORTED = (hasattr(os, "getuid") and hasattr(os, "O_NOFOLLOW") and hasattr(os, "O_DIRECTORY")
              and {os.open, os.link, os.rename, os.unlink, os.stat} <= os.supports_dir_fd)


class CacheError(Exception):
    """Base class of this module's errors."""


class CacheValueError(CacheError, TypeError):
    """A computed value, or an argument of :func:`cached_value`, of the wrong type."""


class SourceNotFoundError(CacheError, ModuleNotFoundError):
    """The derivation module has no source file to fingerprint."""


class CacheDirectoryWarning(UserWarning):
    """The cache directory is not private to the user; the cache is not used."""


def cache_dir() -> Path:
    """``$AVIS_DESIGN_CACHE`` or ``~/.cache/avis_design``."""
    env = os.environ.get(ENV_DIR)
    return Path(env).expanduser() if env else Path.home() / ".cache" / "avis_design"


def enabled() -> bool:
    return os.environ.get(ENV_DISABLE, "").strip().lower() not in ("1", "true", "yes", "on")


# --- the private directory and its key ------------------------------------------------------
class _NotPrivate(Exception):
    """Internal: the directory (or its key file) cannot be trusted; ``str`` is the warning."""


_WARNED: set[str] = set()


def _warn_once(folder: Path, message: str) -> None:
    """Warn about ``folder`` once per process, at the first caller outside this module."""
    if str(folder) in _WARNED:
        return
    _WARNED.add(str(folder))
    frame, level = sys._getframe(0), 1
    while frame.f_back is not None and frame.f_globals.get("__name__") == __name__:
        frame, level = frame.f_back, level + 1
    warnings.warn(message, CacheDirectoryWarning, stacklevel=level)


def _dir_problem(folder: Path, st: os.stat_result) -> str | None:
    """Why a directory with status ``st`` (from ``lstat``) is not private, or None."""
    where = f"avis_design cache directory {folder}"
    tail = "; the cache is not used (results are computed, nothing is read or written)"
    if stat.S_ISLNK(st.st_mode):
        return (f"{where} is a symbolic link{tail}. Fix: point {ENV_DIR} at a real directory, "
                f"or replace the link by one: rm {folder} && mkdir -m 700 {folder}")
    if not stat.S_ISDIR(st.st_mode):
        return f"{where} is not a directory{tail}. Fix: remove it, or set {ENV_DIR} to another directory"
    if st.st_uid != os.getuid():
        return (f"{where} is owned by uid {st.st_uid}, not by you (uid {os.getuid()}){tail}. "
                f"Fix: set {ENV_DIR} to a directory of your own (it is created with mode 700)")
    if stat.S_IMODE(st.st_mode) & 0o077:
        return (f"{where} has mode {stat.S_IMODE(st.st_mode):03o}: other users can access it{tail}. "
                f"Fix: chmod 700 {folder} (or remove it: it is recreated private)")
    return None


def _make_private_dir(folder: Path) -> None:
    """Create ``folder`` with mode 0700 (its parents with the default mode)."""
    folder.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.mkdir(folder, 0o700)
    except FileExistsError:  # another process won the race: checked like any existing folder
        return
    if stat.S_IMODE(os.lstat(folder).st_mode) != 0o700:  # the umask removed owner bits
        os.chmod(folder, 0o700)


def _secret(folder: Path, create: bool) -> bytes | None:
    """The key of the private cache ``folder``; None if ``folder`` or the key does not exist
    and ``create`` is false.

    Raises :class:`_NotPrivate` (the message names the folder and the fix) if ``folder`` is
    not a directory of the user with mode 0700 or the key file is not a 0600 regular file of
    the user, and :class:`OSError` if they cannot be created.  The folder is checked with
    ``lstat``, opened without following links and checked again on the descriptor (the same
    inode), and the key read or created relative to that descriptor.
    """
    if not _SUPPORTED:
        raise _NotPrivate(f"avis_design cache directory {folder}: this platform cannot check that it is private "
                          f"(no uids or descriptor-relative opens); the cache is not used. "
                          f"Fix: set {ENV_DISABLE}=1 to silence this")
    try:
        st = os.lstat(folder)
    except FileNotFoundError:
        if not create:
            return None
        _make_private_dir(folder)
        st = os.lstat(folder)
    if (create and not os.environ.get(ENV_DIR) and stat.S_ISDIR(st.st_mode) and st.st_uid == os.getuid()
            and stat.S_IMODE(st.st_mode) & 0o077):
        # the default folder of this user, made with the umask's mode by an older release: tighten it
        # (its old entries carry no tag and are never read)
        os.chmod(folder, 0o700)
        st = os.lstat(folder)
    problem = _dir_problem(folder, st)
    if problem:
        raise _NotPrivate(problem)
    fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW)
    try:
        fst = os.fstat(fd)
        if (fst.st_dev, fst.st_ino) != (st.st_dev, st.st_ino):
            raise _NotPrivate(_dir_problem(folder, fst) or
                              f"avis_design cache directory {folder} was replaced while it was checked; "
                              f"the cache is not used. Fix: find out what replaces it")
        for _ in range(3):  # a lost creation race is followed by reading the winner's key
            secret = _read_key(folder, fd)
            if secret is not None or not create:
                return secret
            secret = _new_key(fd)
            if secret is not None:
                return secret
        raise OSError(f"{folder / _KEY_NAME}: could not create the cache key")
    finally:
        os.close(fd)


def _read_key(folder: Path, dir_fd: int) -> bytes | None:
    """The key in the directory ``dir_fd``; None if absent; a key of the wrong size is
    replaced (a crash mid-creation cannot leave one, but a damaged disk can)."""
    path = folder / _KEY_NAME
    fix = f"Fix: rm {path} (a new key is made; entries are recomputed)"
    try:
        kfd = os.open(_KEY_NAME, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK, dir_fd=dir_fd)
    except FileNotFoundError:
        return None
    except OSError as exc:  # ELOOP: a symbolic link
        raise _NotPrivate(f"avis_design cache key {path} cannot be opened safely ({exc.strerror}); "
                          f"the cache is not used. {fix}") from None
    try:
        st = os.fstat(kfd)
        if not stat.S_ISREG(st.st_mode) or st.st_uid != os.getuid() or stat.S_IMODE(st.st_mode) & 0o077:
            raise _NotPrivate(f"avis_design cache key {path} is not a private file of yours "
                              f"(mode {stat.S_IMODE(st.st_mode):03o}, uid {st.st_uid}); the cache is not used. {fix}")
        secret = os.read(kfd, _KEY_BYTES + 1)
    finally:
        os.close(kfd)
    if len(secret) != _KEY_BYTES:
        return _new_key(dir_fd, replace=True)
    return secret


def _new_key(dir_fd: int, replace: bool = False) -> bytes | None:
    """Create the key file in the directory ``dir_fd``; None if another process created it first.

    The bytes go to a temporary file (``O_CREAT | O_EXCL``, mode 0600) that is then
    hard-linked to the key's name, which fails if it exists: the key appears whole or not at
    all.  ``replace`` renames over an existing (damaged) key instead.
    """
    import secrets

    secret = secrets.token_bytes(_KEY_BYTES)
    tmp = f".{_KEY_NAME}.{secrets.token_hex(8)}.tmp"
    kfd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o600, dir_fd=dir_fd)
    try:
        try:
            os.fchmod(kfd, 0o600)  # exactly 0600: the umask may have taken the owner's bits
            if os.write(kfd, secret) != _KEY_BYTES:
                raise OSError("short write of the cache key")
            os.fsync(kfd)
        finally:
            os.close(kfd)
        if replace:
            os.rename(tmp, _KEY_NAME, src_dir_fd=dir_fd, dst_dir_fd=dir_fd)
        else:
            try:
                os.link(tmp, _KEY_NAME, src_dir_fd=dir_fd, dst_dir_fd=dir_fd)
            except FileExistsError:
                return None
            except OSError:
                # no hard links on this file system: rename if still absent; a race may then make
                # two keys, whose entries fail each other's check (recomputed, never wrong)
                try:
                    os.stat(_KEY_NAME, dir_fd=dir_fd, follow_symlinks=False)
                    return None
                except FileNotFoundError:
                    os.rename(tmp, _KEY_NAME, src_dir_fd=dir_fd, dst_dir_fd=dir_fd)
        os.fsync(dir_fd)
        return secret
    finally:
        try:
            os.unlink(tmp, dir_fd=dir_fd)
        except FileNotFoundError:
            pass


def _seal(secret: bytes, body: bytes) -> bytes:
    """The bytes of an entry: ``MAGIC + HMAC-SHA256(secret, MAGIC + body) + body``."""
    return _MAGIC + hmac.new(secret, _MAGIC + body, hashlib.sha256).digest() + body


def _unseal(secret: bytes, data: bytes) -> bytes | None:
    """The body of an entry's bytes ``data`` if its tag verifies under ``secret``, else None."""
    head = len(_MAGIC) + _TAG_BYTES
    if len(data) < head or not data.startswith(_MAGIC):
        return None
    tag, body = data[len(_MAGIC):head], data[head:]
    expected = hmac.new(secret, _MAGIC + body, hashlib.sha256).digest()
    return body if hmac.compare_digest(tag, expected) else None


def _read_regular(path: Path) -> bytes:
    """The bytes of ``path``, refusing links (``O_NOFOLLOW``) and non-regular files (``OSError``);
    ``O_NONBLOCK`` so that a FIFO cannot block the read.  ``FileNotFoundError`` if absent."""
    fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    with os.fdopen(fd, "rb") as fh:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise OSError(f"{path}: not a regular file")
        return fh.read()


# --- source fingerprint ---------------------------------------------------------------------
def _origin(name: str) -> Path | None:
    """The source file of module ``name`` (None if it is not an existing .py file or cannot be found).

    Imports nothing: an imported module gives its ``__file__``; otherwise the top-level
    package is found on ``sys.path`` (``find_spec`` of a top-level name does not import)
    and the submodule's file looked up in its directories.
    """
    mod = sys.modules.get(name)
    origin = getattr(mod, "__file__", None) if mod is not None else None
    if origin is not None:
        # a file inside a zip archive (zipimport) has a .py name but no file to hash
        return Path(origin) if origin.endswith(".py") and os.path.isfile(origin) else None
    top, _, rest = name.partition(".")
    try:
        spec = importlib.util.find_spec(top)
    except (ImportError, ValueError, AttributeError):
        return None
    if spec is None:
        return None
    if not rest:
        return Path(spec.origin) if spec.origin and spec.origin.endswith(".py") and os.path.isfile(spec.origin) \
            else None
    *parents, leaf = rest.split(".")
    for folder in spec.submodule_search_locations or ():
        base = Path(folder).joinpath(*parents)
        for candidate in (base / leaf / "__init__.py", base / f"{leaf}.py"):
            if candidate.is_file():
                return candidate
    return None


_ROOTS_MEMO: dict[tuple[str, ...], tuple[str, ...]] = {}


def _installed_roots() -> tuple[str, ...]:
    """Directories (real paths, with a trailing separator) of the standard library and of
    installed distributions: the interpreter's and the base interpreter's ``stdlib`` /
    ``platstdlib`` / ``purelib`` / ``platlib``, ``site``'s directories and every ``sys.path``
    entry named ``site-packages`` or ``dist-packages``.  Memoised per ``sys.path``."""
    memo_key = tuple(sys.path)
    hit = _ROOTS_MEMO.get(memo_key)
    if hit is not None:
        return hit
    import site

    found: set[str] = set()
    bases = {"base": sys.base_prefix, "platbase": sys.base_exec_prefix,
             "installed_base": sys.base_prefix, "installed_platbase": sys.base_exec_prefix}
    for paths in (sysconfig.get_paths(), sysconfig.get_paths(vars=bases)):
        found.update(paths[k] for k in ("stdlib", "platstdlib", "purelib", "platlib") if paths.get(k))
    for getter in ("getsitepackages", "getusersitepackages"):
        try:
            more = getattr(site, getter)()
        except (AttributeError, OSError):  # some embedded or old-venv site modules lack them
            continue
        found.update([more] if isinstance(more, str) else more)
    found.update(p for p in sys.path if p and {"site-packages", "dist-packages"} & set(Path(p).parts))
    roots = tuple(sorted({os.path.join(os.path.realpath(p), "") for p in found}))
    _ROOTS_MEMO.clear()
    _ROOTS_MEMO[memo_key] = roots
    return roots


_REAL_DIRS: dict[str, str] = {}  # realpath of a folder: a hit resolves a few folders, not every file


def _installed(path: Path) -> bool:
    """Whether ``path`` belongs to the standard library or an installed distribution."""
    folder, name = os.path.split(os.path.abspath(path))
    real_folder = _REAL_DIRS.get(folder)
    if real_folder is None:
        if len(_REAL_DIRS) > 4096:
            _REAL_DIRS.clear()
        real_folder = _REAL_DIRS[folder] = os.path.realpath(folder)
    real = os.path.join(real_folder, name)
    return any(real.startswith(root) for root in _installed_roots())


_IMPORTS_MEMO: dict[str, frozenset[str]] = {}
_index_state = {"loaded": None, "dirty": False}


def _index_mac(secret: bytes, imports: dict) -> str:
    text = json.dumps({"format": _FORMAT, "imports": imports}, sort_keys=True, separators=(",", ":"))
    return hmac.new(secret, _INDEX_DOMAIN + text.encode(), hashlib.sha256).hexdigest()


def _parse_index(data: bytes, secret: bytes) -> dict[str, frozenset[str]]:
    """The index in ``data`` if it is well-typed and its HMAC verifies, else empty."""
    try:
        obj = json.loads(data)
    except (ValueError, RecursionError):
        return {}
    if not (isinstance(obj, dict) and obj.get("format") == _FORMAT and isinstance(obj.get("hmac"), str)
            and isinstance(obj.get("imports"), dict)):
        return {}
    imports = obj["imports"]
    if not all(isinstance(v, list) and all(isinstance(n, str) for n in v) for v in imports.values()):
        return {}
    if not hmac.compare_digest(obj["hmac"], _index_mac(secret, imports)):
        return {}
    return {k: frozenset(v) for k, v in imports.items()}


def _index() -> dict:
    """The on-disk index (module name and content hash) -> imports, loaded once per process.

    ``ast.parse`` of the sources costs more than the rest of a cache hit; the index is
    keyed on the content's SHA-256, so an edited file is parsed again, never misread.  It is
    read only from a private cache directory and only if it verifies (:func:`_parse_index`).
    """
    folder = cache_dir()
    if _index_state["loaded"] != str(folder):
        _IMPORTS_MEMO.clear()
        _index_state.update(loaded=str(folder), dirty=False)
        if enabled():
            try:
                secret = _secret(folder, create=False)
                if secret is not None:
                    _IMPORTS_MEMO.update(_parse_index(_read_regular(folder / _INDEX_NAME), secret))
            except _NotPrivate as exc:
                _warn_once(folder, str(exc))
            except OSError:
                pass
    return _IMPORTS_MEMO


def _save_index() -> None:
    if not (_index_state["dirty"] and enabled()):
        return
    folder = cache_dir()
    try:
        secret = _secret(folder, create=True)
    except _NotPrivate as exc:
        _warn_once(folder, str(exc))
        return
    except OSError:
        return
    imports = {k: sorted(v) for k, v in _IMPORTS_MEMO.items()}
    text = json.dumps({"format": _FORMAT, "imports": imports, "hmac": _index_mac(secret, imports)})
    if _atomic_bytes(folder / _INDEX_NAME, text.encode()):
        _index_state["dirty"] = False


def _imports(path: Path, name: str, is_package: bool, data: bytes | None = None) -> set[str]:
    """Absolute names of the modules a source file imports (:func:`_parse_imports`), via the index."""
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


def _literal_str(node: ast.AST | None) -> str | None:
    return node.value if isinstance(node, ast.Constant) and isinstance(node.value, str) else None


def _call_arg(call: ast.Call, position: int, keyword: str) -> ast.AST | None:
    if len(call.args) > position:
        return call.args[position]
    return next((k.value for k in call.keywords if k.arg == keyword), None)


def _relative(package: str, level: int, module: str) -> str | None:
    """``from <level dots><module> import`` in ``package``, absolute (None above the top)."""
    parts = package.split(".") if package else []
    if level - 1 >= len(parts):  # beyond the top-level package: an ImportError when run
        return None
    base = parts[: len(parts) - (level - 1)]
    return ".".join(base + ([module] if module else [])) or None


def _parse_imports(data: bytes, path: Path, name: str, is_package: bool) -> set[str]:
    """Absolute names a source imports: ``import a.b`` gives ``a.b``; ``from a import b``
    gives ``a`` and ``a.b`` (``b`` may be a submodule); relative imports are resolved against
    the module's package; ``importlib.import_module("a.b"[, package])`` and
    ``__import__("a.b", ..., fromlist, level)`` with literal arguments count as imports
    (``importlib`` and ``import_module`` found under any alias the module binds)."""
    try:
        tree = ast.parse(data, filename=str(path))
    except (SyntaxError, ValueError):
        return set()
    package = name if is_package else name.rpartition(".")[0]
    out: set[str] = set()
    importlib_names, import_module_names = {"importlib"}, set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
            importlib_names.update(alias.asname for alias in node.names if alias.name == "importlib" and alias.asname)
        elif isinstance(node, ast.ImportFrom):
            base = _relative(package, node.level, node.module or "") if node.level else (node.module or "")
            if base:
                out.add(base)
                out.update(f"{base}.{alias.name}" for alias in node.names if alias.name != "*")
            if node.module == "importlib" and not node.level:
                import_module_names.update(alias.asname or alias.name for alias in node.names
                                           if alias.name == "import_module")
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        func, kind = node.func, None
        if isinstance(func, ast.Name):
            kind = "import_module" if func.id in import_module_names else "__import__" if func.id == "__import__" \
                else None
        elif isinstance(func, ast.Attribute) and isinstance(func.value, ast.Name):
            if func.attr == "import_module" and func.value.id in importlib_names:
                kind = "import_module"
            elif func.attr == "__import__" and func.value.id in importlib_names | {"builtins"}:
                kind = "__import__"
        target = _literal_str(_call_arg(node, 0, "name")) if kind else None
        if not target:
            continue
        if kind == "import_module":
            if target.startswith("."):
                anchor = _call_arg(node, 1, "package")
                anchor_name = package if isinstance(anchor, ast.Name) and anchor.id == "__package__" \
                    else _literal_str(anchor)
                if anchor_name is None:
                    continue
                dots = len(target) - len(target.lstrip("."))
                target = _relative(anchor_name, dots, target[dots:])
            if target:
                out.add(target)
        else:
            level = _call_arg(node, 4, "level")
            level = level.value if isinstance(level, ast.Constant) and isinstance(level.value, int) else 0
            base = _relative(package, level, target) if level > 0 else target
            if not base:
                continue
            out.add(base)
            fromlist = _call_arg(node, 3, "fromlist")
            if isinstance(fromlist, (ast.List, ast.Tuple)):
                out.update(f"{base}.{s}" for s in map(_literal_str, fromlist.elts) if s and s != "*")
    return out


def source_files(module_name: str) -> list[tuple[str, Path]]:
    """(module, file) of ``module_name`` and the user modules it imports, transitively.

    Followed: every imported module whose file is not in the standard library or an
    installed distribution (:func:`_installed_roots`), and always the derivation's own
    top-level package and ``avis_design`` (parent packages' ``__init__`` files included,
    since importing runs them).
    """
    return [(name, path) for name, path, _ in _sources(module_name)]


def _sources(module_name: str) -> list[tuple[str, Path, bytes]]:
    """(module, file, content) of :func:`source_files`; each file read once."""
    always = {module_name.partition(".")[0], *_ALWAYS_FOLLOWED}
    installed_top: dict[str, bool] = {}  # a regular package installed as a whole: skip its submodules unlooked
    seen: dict[str, tuple[Path, bytes]] = {}
    skipped: set[str] = set()
    todo = [module_name]
    while todo:
        name = todo.pop()
        if name in seen or name in skipped:
            continue
        top = name.partition(".")[0]
        if top not in always:
            if top not in installed_top:
                top_path = _origin(top)
                installed_top[top] = top_path is not None and top_path.name == "__init__.py" and _installed(top_path)
            if installed_top[top]:
                skipped.add(name)
                continue
        path = _origin(name)
        if path is None or (top not in always and _installed(path)):
            if name == module_name:
                raise SourceNotFoundError(f"no source file for derivation module '{module_name}'")
            skipped.add(name)  # a builtin, an extension, an installed module or 'from m import function'
            continue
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


def versions() -> str:
    """The versions every key includes (toolkit, sympy, symengine, pint, Python, entry format)."""
    dists = ";".join(f"{d}={_version(d)}" for d in _VERSIONED)
    return f"format={_FORMAT};avis_design={avis_design.__version__};{dists};python={sys.version_info[:3]}\n"


def cache_key(module_name: str, method: str) -> str:
    return hashlib.sha256(f"{module_name}\0{method}\0{fingerprint(module_name)}".encode()).hexdigest()


def _folder(directory: Path | str | None) -> Path:
    return Path(directory) if directory is not None else cache_dir()


def _entry_path(folder: Path, name: str, key: str) -> Path:
    safe = "".join("_" if c in (os.sep, os.altsep, "\0") else c for c in name)  # stays inside the folder
    return folder / f"{safe}-{key[:32]}.pickle"


def entry_path(module_name: str, method: str, directory: Path | str | None = None) -> Path:
    """Where the entry of (module, method) for the current sources lives."""
    return _entry_path(_folder(directory), f"{module_name}.{method}", cache_key(module_name, method))


# --- read / write -------------------------------------------------------------------------------
def _atomic_bytes(path: Path, data: bytes) -> bool:
    """Atomic write (:func:`avis_design.atomic.atomic_write`, replacing) into the existing,
    checked cache directory.  False on failure (a cache that cannot be written is only
    slower, never wrong)."""
    try:
        atomic_write(path, lambda fh: fh.write(data), force=True, binary=True)
        return True
    except OSError:
        return False


@dataclasses.dataclass
class Stats:
    """Counters of this process (for tests and ``--debug`` output)."""

    hits: int = 0
    misses: int = 0
    rejected: int = 0  # entries present but not authentic, unreadable or not matching: recomputed
    write_failures: int = 0
    not_private: int = 0  # calls that did not use the cache: its directory is not private


STATS = Stats()  # derivations (cached_derive)
VALUE_STATS = Stats()  # other values (cached_value: parsed rigs, numeric snapshots)


def _through_cache(name: str, key_fn: Callable[[], str], compute: Callable[[], Any], expected: type,
                   stats: Stats, directory: Path | str | None, store: Callable[[Any], Any] | None = None) -> Any:
    """The one read / verify / compute / write path behind :func:`cached_derive` and
    :func:`cached_value`.

    ``name`` is the entry's readable name (``"derivations.tcn25.kane"``, ``"snapshot.tcn25.kane"``),
    ``key_fn()`` its full key (called only when the cache is enabled: it hashes sources).  The
    directory is checked and its key read (:func:`_secret`); if it is not private, ``compute()``
    is returned and nothing is read or written.  The entry ``<dir>/<name>-<key[:32]>.pickle`` is
    unpickled only if its HMAC verifies (:func:`_unseal`) and served only if it holds
    ``{"key", "name", "value"}`` with this key and name and a value of type ``expected``;
    any other entry present is counted in ``stats.rejected``, recomputed and rewritten.
    ``store(value)`` is what gets pickled (default: the value itself).
    """
    if not enabled():
        return compute()
    key = key_fn()
    folder = _folder(directory)
    try:
        secret = _secret(folder, create=True)
    except _NotPrivate as exc:
        _warn_once(folder, str(exc))
        stats.not_private += 1
        stats.misses += 1
        return _checked(name, compute(), expected)
    except OSError:  # cannot create the directory or the key: compute, count, go on
        secret = None
    path = _entry_path(folder, name, key)
    entry, existed = None, secret is not None
    if secret is not None:
        try:
            body = _unseal(secret, _read_regular(path))
            if body is not None:
                entry = pickle.loads(body)  # authentic: written by this user's cache code
        except FileNotFoundError:
            existed = False
        except Exception:  # unreadable, a link, a special file, or authentic but unloadable  # noqa: BLE001
            pass
    if (isinstance(entry, dict) and entry.get("key") == key and entry.get("name") == name
            and isinstance(entry.get("value"), expected)):
        stats.hits += 1
        return entry["value"]
    stats.misses += 1
    if existed:
        stats.rejected += 1
    value = _checked(name, compute(), expected)
    payload = {"key": key, "name": name, "value": value if store is None else store(value)}
    body = pickle.dumps(payload, protocol=pickle.HIGHEST_PROTOCOL)
    if secret is None or not _atomic_bytes(path, _seal(secret, body)):
        stats.write_failures += 1
    return value


def _checked(name: str, value: Any, expected: type) -> Any:
    if not isinstance(value, expected):
        raise CacheValueError(f"{name}: computed {type(value).__name__}, not a {expected.__name__}")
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
    for what, text in (("kind", kind), ("label", label), ("key", key)):
        if not isinstance(text, str) or not text:
            raise CacheValueError(f"cached_value: {what} must be a non-empty str, got {text!r}")
    if not isinstance(expected, type):
        raise CacheValueError(f"cached_value: expected must be a type, got {expected!r}")

    def full_key() -> str:  # the versions too: a value may hold objects of those packages
        return hashlib.sha256(f"{kind}\0{label}\0{key}\0{versions()}".encode()).hexdigest()

    return _through_cache(f"{kind}.{label}", full_key, compute, expected, VALUE_STATS, directory)


def clear(directory: Path | str | None = None) -> int:
    """Remove every cache entry (``*.pickle``) and the imports index in the cache directory;
    returns how many entries.  The key is kept (leftover temporary files of a killed writer
    are the atomic writer's to remove)."""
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
