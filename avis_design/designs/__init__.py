"""Ready designs per rig: what the CLI's ``design`` and ``demo`` commands build.

``design(rig, kind)`` looks the design up in the registry (:mod:`.base`), filled by the
modules of this package, one or more per rig.
"""

from __future__ import annotations

import ast
import importlib
import inspect
import pkgutil

from avis_design.designs.base import REGISTRY, DesignResult, register

__all__ = ["DesignResult", "register", "design", "available", "REGISTRY", "design_function", "design_options",
           "parse_options", "sample_rate_hz", "DEFAULT_SAMPLE_RATE_HZ"]

DEFAULT_SAMPLE_RATE_HZ = 10_000.0  # for designs that run continuous-time and state no rate of their own

_loaded = False


def _load_all() -> None:
    global _loaded
    if _loaded:
        return
    for info in pkgutil.iter_modules(__path__):
        if info.name != "base":
            importlib.import_module(f"{__name__}.{info.name}")
    _loaded = True


def available(rig_id: str | None = None) -> dict:
    """{rig id: sorted design kinds}, or the kinds of one rig."""
    _load_all()
    if rig_id is not None:
        return sorted(REGISTRY.get(rig_id, {}))
    return {k: sorted(v) for k, v in REGISTRY.items()}


def design_function(rig_id: str, controller: str):
    """The registered design function of ``controller`` on ``rig_id`` (clear error if none)."""
    _load_all()
    table = REGISTRY.get(rig_id)
    if table is None:
        raise ValueError(f"no ready design for rig '{rig_id}' yet; rigs with designs: {sorted(REGISTRY)}")
    if controller not in table:
        raise ValueError(f"rig '{rig_id}' has no '{controller}' design; choose from {sorted(table)}")
    return table[controller]


def _keyword_parameters(fn) -> tuple[dict, bool]:
    params = list(inspect.signature(fn).parameters.values())[1:]  # after the rig
    named = {p.name: p for p in params if p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)}
    return named, any(p.kind == p.VAR_KEYWORD for p in params)


def design_options(rig_id: str, controller: str) -> dict:
    """``{option: default}`` of a design (its keyword parameters after the rig that have a default)."""
    named, _ = _keyword_parameters(design_function(rig_id, controller))
    return {name: p.default for name, p in named.items() if p.default is not p.empty}


def parse_options(rig_id: str, controller: str, items) -> dict:
    """``["zeta=0.4", "channels=(0, 1)"]`` -> ``{"zeta": 0.4, "channels": (0, 1)}`` for a design.

    Values are Python literals (numbers, tuples, strings, True/False/None); anything else is
    taken as a plain string.  A name the design function does not take is refused with the
    list of the ones it does (unless it forwards ``**options``).
    """
    named, open_ended = _keyword_parameters(design_function(rig_id, controller))
    out = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key.isidentifier():
            raise ValueError(f"design option '{item}': expected NAME=VALUE")
        if key not in named and not open_ended:
            raise ValueError(f"design '{controller}' of '{rig_id}' has no option '{key}'; "
                             f"its options: {', '.join(sorted(named)) or 'none'}")
        try:
            out[key] = ast.literal_eval(text.strip())
        except (ValueError, SyntaxError):
            out[key] = text.strip()
    return out


def sample_rate_hz(rig_id: str, controller: str, options: dict | None = None) -> float | None:
    """The sample rate a design runs at by itself, in Hz, or None if it states none.

    A design that takes ``fs_hz`` (adaptive and discrete-time designs, and designs whose
    delay model depends on the rate) runs at ``options["fs_hz"]`` or that parameter's default.
    """
    named, _ = _keyword_parameters(design_function(rig_id, controller))
    if (options or {}).get("fs_hz") is not None:
        return float(options["fs_hz"])
    p = named.get("fs_hz")
    if p is not None and isinstance(p.default, (int, float)):
        return float(p.default)
    return None


def design(rig, controller: str, **options) -> DesignResult:
    """Build design ``controller`` for ``rig`` (a loaded :class:`~avis_design.rigs.Rig`)."""
    return design_function(rig.id, controller)(rig, **options)
