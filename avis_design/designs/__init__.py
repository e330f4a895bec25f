"""Ready designs: what the CLI's ``design``, ``export``, ``report`` and ``demo`` commands build.

Where a design comes from, in the order a lookup tries them:

1. **rig-specific**: registered for the rig's id with :func:`~.base.register` (the modules
   of this package, one or more per rig);
2. **rig file**: the ``[designs]`` table of the rig's file (:func:`rig_designs`): named
   configurations of generic kinds, e.g.
   ``[designs.quiet]`` ``kind = "hinf"`` ``options = { bandwidth_hz = 30 }``;
3. **generic**: registered for every rig with :func:`~.base.register_generic`; they
   raise :class:`~.base.DesignNotApplicable` where the rig lacks what they need, and
   :func:`applicability` asks the check they were registered with (the same refusals,
   before any design work) why one would not run on a rig.

Designs from outside the package are registered by the entry points of group
:data:`ENTRY_POINT_GROUP` (``avis_design.designs``): each names a module (importing it
registers) or a callable (called with no arguments, it registers), loaded on first use.

Every lookup function takes ``rig`` as a loaded :class:`~avis_design.rigs.Rig` (all three
sources) or a rig id (rig-specific and generic designs only: an id has no file); the
look-ups of one design (:func:`design_function`, :func:`summary`, ...) also take ``None``
for the generic designs alone.  The
rig-file table is read from ``rig.meta["designs"]`` at lookup time, so it is the same for
a rig loaded fresh and one from the on-disk rig cache.
"""

from __future__ import annotations

import ast
import dataclasses
import difflib
import importlib
import importlib.metadata
import inspect
import pkgutil
import re
import types
from dataclasses import dataclass
from typing import Any, Callable

from avis_design.designs.base import (CHECKS, GENERIC, REGISTRY, DesignNotApplicable, DesignResult, register,
                                      register_generic)

__all__ = ["DesignResult", "register", "register_generic", "DesignNotApplicable", "DesignPluginError", "design",
           "available", "generic_kinds", "REGISTRY", "GENERIC", "design_function", "design_options",
           "design_source", "summary", "parse_options", "sample_rate_hz", "rig_designs", "ConfiguredDesign",
           "load_plugins", "ENTRY_POINT_GROUP", "DEFAULT_SAMPLE_RATE_HZ", "applicability", "CHECKS"]

DEFAULT_SAMPLE_RATE_HZ = 10_000.0  # for designs that run continuous-time and state no rate of their own
ENTRY_POINT_GROUP = "avis_design.designs"

_modules_loaded = False
_plugins_scanned = False
_plugins_loaded: set[tuple[str, str]] = set()  # (name, value) of entry points loaded without error


class DesignPluginError(RuntimeError):
    """An entry point of group ``avis_design.designs`` that failed to load or to register."""


def _load_modules() -> None:
    global _modules_loaded
    if _modules_loaded:
        return
    for info in pkgutil.iter_modules(__path__):
        if info.name != "base":
            importlib.import_module(f"{__name__}.{info.name}")
    _modules_loaded = True


def load_plugins() -> list[str]:
    """Load the entry points of :data:`ENTRY_POINT_GROUP` not loaded yet; returns their names.

    An entry point's object is a module (registered by being imported) or a callable
    (called with no arguments).  Any failure raises :class:`DesignPluginError` naming the
    entry point and its distribution; a failed entry point is tried again on the next call.
    """
    global _plugins_scanned
    _load_modules()  # a plug-in may extend or reuse the package's designs
    loaded = []
    for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        key = (ep.name, ep.value)
        if key in _plugins_loaded:
            continue
        dist = getattr(ep, "dist", None)
        where = f"entry point '{ep.name} = {ep.value}' (group {ENTRY_POINT_GROUP}" + (
            f", distribution {dist.name})" if dist is not None else ")")
        try:
            obj = ep.load()
            if not isinstance(obj, types.ModuleType):
                if not callable(obj):
                    raise TypeError(f"{type(obj).__name__} {obj!r} is neither a module nor a callable")
                obj()
        except Exception as exc:  # a plug-in's failure, reported as the plug-in's
            raise DesignPluginError(f"{where}: {type(exc).__name__}: {exc}") from exc
        _plugins_loaded.add(key)
        loaded.append(ep.name)
    _plugins_scanned = True
    return loaded


def _load_all() -> None:
    _load_modules()
    if not _plugins_scanned:
        load_plugins()


def _rig_id(rig) -> str:
    return rig if isinstance(rig, str) else rig.id


# --------------------------------------------------------------------------------------
# the rig file's [designs] table
# --------------------------------------------------------------------------------------

_DESIGN_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_-]*")
_DESIGN_KEYS = ("kind", "options")


@dataclass(frozen=True)
class ConfiguredDesign:
    """Design ``name`` of a rig file: generic design ``kind`` with ``options`` as its defaults.

    Called like any design, ``(rig, **options)``; options given at the call override the
    file's.  Its signature is the generic function's with the file's values as defaults
    (so :func:`design_options`, :func:`parse_options` and :func:`sample_rate_hz` read it
    like any design's).
    """

    name: str
    kind: str
    options: dict
    generic: Callable

    def __call__(self, rig, **options) -> DesignResult:
        return self.generic(rig, **{**self.options, **options})

    @property
    def __signature__(self) -> inspect.Signature:
        sig = inspect.signature(self.generic)
        params = list(sig.parameters.values())
        out, var_kw = params[:1], []
        for p in params[1:]:
            if p.kind == p.VAR_KEYWORD:
                var_kw.append(p)
            elif p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY):
                default = self.options.get(p.name, p.default)
                out.append(p.replace(kind=p.KEYWORD_ONLY, default=default))
        named = {p.name for p in out}
        out += [inspect.Parameter(k, inspect.Parameter.KEYWORD_ONLY, default=v)
                for k, v in self.options.items() if k not in named]  # taken by the generic's **options
        return sig.replace(parameters=out + var_kw)


def _rig_error(message: str):
    from avis_design.rigs import RigError

    return RigError(message)


def _literal(value, where: str, path) -> Any:
    """A TOML option value as a design takes it: numbers, strings, booleans; arrays -> tuples."""
    if isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, list):
        return tuple(_literal(v, f"{where}[{i}]", path) for i, v in enumerate(value))
    raise _rig_error(f"{path}: field '{where}' must be a number, a string, a boolean or an array of them, "
                     f"got {type(value).__name__} {value!r}")


def rig_designs(rig) -> dict[str, ConfiguredDesign]:
    """The designs of the rig file's ``[designs]`` table (``rig.meta["designs"]``), validated.

    Each entry ``[designs.NAME]`` has ``kind`` (a generic design, :func:`generic_kinds`)
    and optionally ``options`` (a table of values the generic function takes as keyword
    parameters, unless it forwards ``**options``).  ``NAME`` must not be a design
    registered for the rig's id; it may be a generic kind's name (the file then sets that
    design's defaults).  Errors are :class:`~avis_design.rigs.RigError` naming the rig file
    and the field ``designs.NAME.KEY``.  A rig id (no file) has no table: ``{}``.
    """
    if rig is None or isinstance(rig, str):
        return {}
    table = rig.meta.get("designs", {})
    path = rig.path
    if not isinstance(table, dict):
        raise _rig_error(f"{path}: field 'designs' must be a table of design tables, got {type(table).__name__}")
    if not table:
        return {}
    _load_all()
    own = REGISTRY.get(rig.id, {})
    out = {}
    for name, entry in table.items():
        where = f"designs.{name}"
        if not isinstance(name, str) or not _DESIGN_NAME.fullmatch(name):
            raise _rig_error(f"{path}: field '{where}': a design name starts with a letter and holds only "
                             f"letters, digits, '-' and '_'")
        if name in own:
            raise _rig_error(f"{path}: field '{where}': rig '{rig.id}' already has a design '{name}' of its own; "
                             f"choose another name")
        if not isinstance(entry, dict):
            raise _rig_error(f"{path}: field '{where}' must be a table {{ kind, options }}, got {entry!r}")
        for key in entry:
            if key not in _DESIGN_KEYS:
                raise _rig_error(f"{path}: unknown key '{where}.{key}' (expected kind, optional options)")
        if "kind" not in entry:
            raise _rig_error(f"{path}: missing field '{where}.kind' (a generic design: {', '.join(sorted(GENERIC))})")
        kind = entry["kind"]
        if not isinstance(kind, str):
            raise _rig_error(f"{path}: field '{where}.kind' must be a string, got {type(kind).__name__} {kind!r}")
        if kind not in GENERIC:
            close = difflib.get_close_matches(kind, list(GENERIC), n=1)
            hint = f"; did you mean '{close[0]}'?" if close else ""
            raise _rig_error(f"{path}: field '{where}.kind': '{kind}' is not a generic design; generic designs: "
                             f"{', '.join(sorted(GENERIC)) or 'none'}{hint}")
        fn = GENERIC[kind]
        given = entry.get("options", {})
        if not isinstance(given, dict):
            raise _rig_error(f"{path}: field '{where}.options' must be a table of option values, got {given!r}")
        named, open_ended = _keyword_parameters(fn)
        rig_param = next(iter(inspect.signature(fn).parameters))
        options = {}
        for key, value in given.items():
            if (key not in named and not open_ended) or key == rig_param:
                close = difflib.get_close_matches(key, list(named), n=1)
                hint = f"; did you mean '{close[0]}'?" if close else ""
                raise _rig_error(f"{path}: unknown option '{where}.options.{key}' of generic design '{kind}'; its "
                                 f"options: {', '.join(sorted(named)) or 'none'}{hint}")
            value = _literal(value, f"{where}.options.{key}", path)
            problem = _type_problem(named.get(key), value)
            if problem:
                raise _rig_error(f"{path}: field '{where}.options.{key}': {problem}")
            options[key] = value
        out[name] = ConfiguredDesign(name, kind, options, fn)
    return out


# --------------------------------------------------------------------------------------
# lookup
# --------------------------------------------------------------------------------------

def generic_kinds() -> list[str]:
    """The generic design kinds (designs registered for every rig), sorted."""
    _load_all()
    return sorted(GENERIC)


def available(rig=None):
    """The design kinds of ``rig``: rig-specific, then the rig file's, then generic ones (each
    group sorted, a kind listed once, where it is looked up).  Without ``rig``:
    ``{rig id: sorted rig-specific kinds}`` of every rig that has designs of its own."""
    _load_all()
    if rig is None:
        return {k: sorted(v) for k, v in REGISTRY.items()}
    own = sorted(REGISTRY.get(_rig_id(rig), {}))
    configured = sorted(set(rig_designs(rig)) - set(own))
    return own + configured + sorted(set(GENERIC) - set(own) - set(configured))


def _lookup(rig, controller: str) -> tuple[Callable, str]:
    _load_all()
    if rig is None:  # the generic designs only
        if controller in GENERIC:
            return GENERIC[controller], "generic"
        raise ValueError(f"no generic design '{controller}'; generic designs: {generic_kinds()}")
    rig_id = _rig_id(rig)
    configured = rig_designs(rig)  # validated on every look-up: a bad table is refused whatever is asked
    own = REGISTRY.get(rig_id, {})
    if controller in own:
        return own[controller], "rig"
    if controller in configured:
        return configured[controller], "rig file"
    if controller in GENERIC:
        return GENERIC[controller], "generic"
    kinds = available(rig)
    if not kinds:
        raise ValueError(f"rig '{rig_id}' has no '{controller}' design, nor any other: no design is registered for "
                         "it, its rig file has no [designs] table and there are no generic designs")
    close = difflib.get_close_matches(controller, kinds, n=1)
    hint = f"; did you mean '{close[0]}'?" if close else ""
    raise ValueError(f"rig '{rig_id}' has no '{controller}' design; choose from {kinds}{hint}")


def design_function(rig, controller: str) -> Callable:
    """The design function of ``controller`` for ``rig`` (rig-specific, rig file, generic)."""
    return _lookup(rig, controller)[0]


def design_source(rig, controller: str) -> str:
    """Where ``controller`` of ``rig`` comes from: ``"rig"``, ``"rig file"`` or ``"generic"``."""
    return _lookup(rig, controller)[1]


def summary(rig, controller: str) -> str:
    """One line on a design: its docstring's first line; for a rig-file design, its kind and options."""
    fn = design_function(rig, controller)
    if isinstance(fn, ConfiguredDesign):
        opts = ", ".join(f"{k}={v!r}" for k, v in fn.options.items())
        head = (inspect.getdoc(fn.generic) or "").split("\n")[0]
        return f"[rig file] {fn.kind}" + (f" with {opts}" if opts else "") + (f": {head}" if head else "")
    return (inspect.getdoc(fn) or "").split("\n")[0]


def applicability(rig, controller: str, **options) -> str | None:
    """Why design ``controller`` cannot run on ``rig`` (the :class:`DesignNotApplicable`
    message of its check), or None as far as the check tells.

    A generic design (and a rig-file design of a generic kind, with the file's options under
    ``options``) is asked through the check it was registered with
    (:func:`~.base.register_generic`, :data:`CHECKS`): the refusals the design itself raises
    before any design work, so a design listed without a reason may still be refused by a
    check that needs the design (e.g. ``mu``'s exact-LFT test of the spreads).  A rig's own
    designs and generic designs without a check: None.  ``rig``: a loaded
    :class:`~avis_design.rigs.Rig` or a built-in rig id.  Errors other than
    DesignNotApplicable (bad options, a bad rig file) propagate.
    """
    fn = design_function(rig, controller)
    if isinstance(fn, ConfiguredDesign):
        kind, options = fn.kind, {**fn.options, **options}
    elif design_source(rig, controller) == "generic":
        kind = controller
    else:
        return None
    check = CHECKS.get(kind)
    if check is None:
        return None
    if isinstance(rig, str):
        from avis_design import rigs

        rig = rigs.load(rig)
    try:
        check(rig, **options)
    except DesignNotApplicable as exc:
        return str(exc)
    return None


def _type_problem(param: inspect.Parameter | None, value) -> str | None:
    """Why ``value`` cannot stand for ``param`` judged by its default's type, or None.

    A numeric default (int or float) takes numbers, a boolean default booleans; None is
    always passed on (some options take None for "off"); other defaults are not judged
    (the design checks them).
    """
    if param is None or value is None or param.default is param.empty:
        return None
    default = param.default
    if isinstance(default, bool):
        ok = isinstance(value, bool)
        expected = "True or False"
    elif isinstance(default, (int, float)):
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        expected = "a number"
    else:
        return None
    return None if ok else f"expected {expected} (the default is {default!r}), got {value!r}"


def _keyword_parameters(fn) -> tuple[dict, bool]:
    params = list(inspect.signature(fn).parameters.values())[1:]  # after the rig
    named = {p.name: p for p in params if p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)}
    return named, any(p.kind == p.VAR_KEYWORD for p in params)


def design_options(rig, controller: str) -> dict:
    """``{option: default}`` of a design (its keyword parameters after the rig that have a default)."""
    named, _ = _keyword_parameters(design_function(rig, controller))
    return {name: p.default for name, p in named.items() if p.default is not p.empty}


def parse_options(rig, controller: str, items) -> dict:
    """``["zeta=0.4", "channels=(0, 1)"]`` -> ``{"zeta": 0.4, "channels": (0, 1)}`` for a design.

    Values are Python literals (numbers, tuples, strings, True/False/None); anything else is
    taken as a plain string.  A name the design function does not take is refused with the
    list of the ones it does (unless it forwards ``**options``), and so is a value of the
    wrong type for the option's default (a number for a numeric option, True/False for a
    boolean one).
    """
    named, open_ended = _keyword_parameters(design_function(rig, controller))
    out = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key.isidentifier():
            raise ValueError(f"design option '{item}': expected NAME=VALUE")
        if key not in named and not open_ended:
            raise ValueError(f"design '{controller}' of '{_rig_id(rig)}' has no option '{key}'; "
                             f"its options: {', '.join(sorted(named)) or 'none'}")
        try:
            value = ast.literal_eval(text.strip())
        except (ValueError, SyntaxError):
            value = text.strip()
        except (RecursionError, MemoryError):
            raise ValueError(f"design option '{key}': value nested too deeply to read") from None
        problem = _type_problem(named.get(key), value)
        if problem:
            raise ValueError(f"design option '{key}' of '{controller}': {problem}")
        out[key] = value
    return out


def sample_rate_hz(rig, controller: str, options: dict | None = None) -> float | None:
    """The sample rate a design runs at by itself, in Hz, or None if it states none.

    A design that takes ``fs_hz`` (adaptive and discrete-time designs, and designs whose
    delay model depends on the rate) runs at ``options["fs_hz"]`` or that parameter's default
    (for a rig-file design: the file's ``fs_hz`` option, if it gives one).
    """
    named, _ = _keyword_parameters(design_function(rig, controller))
    if (options or {}).get("fs_hz") is not None:
        return float(options["fs_hz"])
    p = named.get("fs_hz")
    if p is not None and isinstance(p.default, (int, float)) and not isinstance(p.default, bool):
        return float(p.default)
    return None


def design(rig, controller: str, **options) -> DesignResult:
    """Build design ``controller`` for ``rig`` (a loaded :class:`~avis_design.rigs.Rig`).

    A rig-file design's controller is named after the design (``kind`` = the table's name,
    so files and figures are ``<rig>_<name>...``); its figures record the generic kind and
    the options it ran with under ``"rig_file_design"``.
    """
    fn = design_function(rig, controller)
    result = fn(rig, **options)
    if not isinstance(fn, ConfiguredDesign):
        return result
    record = {"rig_file_design": {"kind": fn.kind, "options": {**fn.options, **options}}}
    ctrl = dataclasses.replace(result.controller, kind=fn.name, figures={**result.controller.figures, **record})
    return dataclasses.replace(result, controller=ctrl, figures={**result.figures, **record})
