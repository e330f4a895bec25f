"""What a ready design returns, and the registries the CLI reads.

A design is a function ``(rig, **options) -> DesignResult``; its keyword parameters after
the rig are its options.  It is registered for a rig id and a controller kind with
:func:`register` (:data:`REGISTRY`), or for every rig with :func:`register_generic`
(:data:`GENERIC`).  Each rig's designs live in their own module of this package
(``avis_design/designs/<rig>.py``, more modules per rig allowed); the package imports them
all on first use, and the look-up order (rig-specific, rig file, generic) is
:mod:`avis_design.designs`'.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

from avis_design.closed_loop import PoleSummary
from avis_design.controller import Controller

REGISTRY: dict[str, dict[str, Callable]] = {}
#: designs that work on any rig from its declared actuators and sensors: {kind: fn}
GENERIC: dict[str, Callable] = {}
#: applicability checks of the generic designs: {kind: check(rig, **options)}, raising
#: :class:`DesignNotApplicable` with the reason (the checks the design itself raises on)
CHECKS: dict[str, Callable] = {}


def register(rig_id: str, kind: str):
    """Decorator: register ``fn(rig, **options) -> DesignResult`` as design ``kind`` of ``rig_id``."""

    def deco(fn):
        table = REGISTRY.setdefault(rig_id, {})
        if kind in table and table[kind] is not fn:
            raise ValueError(f"design '{kind}' for rig '{rig_id}' is registered twice")
        table[kind] = fn
        return fn

    return deco


def register_generic(kind: str, *, check: Callable | None = None):
    """Decorator: register ``fn(rig, **options) -> DesignResult`` as design ``kind`` of every rig.

    A generic design reads only what the rig declares (actuators, sensors, modes, spreads)
    and raises :class:`DesignNotApplicable` with the reason where it cannot apply.  A rig's
    own design of the same kind takes precedence.  ``check(rig, **options)``: the part of
    the design's refusals that needs no design work, the very function the design calls
    (one rule), raising :class:`DesignNotApplicable`; it takes the design's options (and
    ignores those it does not use) and is what the design listings ask
    (:data:`CHECKS`, :func:`avis_design.designs.applicability`).
    """

    def deco(fn):
        if kind in GENERIC and GENERIC[kind] is not fn:
            raise ValueError(f"generic design '{kind}' is registered twice")
        GENERIC[kind] = fn
        if check is not None:
            CHECKS[kind] = check
        return fn

    return deco


#: per-rig extras of ``avis-design demo``: {rig id: [fn(rig, model, out_dir) -> lines]}
DEMO_EXTRAS: dict[str, list[Callable]] = {}


def register_demo_extra(rig_id: str):
    """Decorator: register ``fn(rig, model, out_dir) -> list[str]`` as a demo extra of ``rig_id``.

    After the designs, ``avis-design demo`` calls each extra of the rig (in registration
    order) with the loaded rig, its derived model (Kane) and the output directory; the extra
    writes its files there (named ``<rig id>_*``) and returns the lines to print.  The first
    line of its docstring is the progress message.  Rig-specific scenarios (simulations,
    plots) live with the rig's designs, not in the CLI.
    """

    def deco(fn):
        table = DEMO_EXTRAS.setdefault(rig_id, [])
        name = (fn.__module__, fn.__qualname__)
        same = [i for i, f in enumerate(table) if (f.__module__, f.__qualname__) == name]
        if same:  # a re-imported module: the new function replaces the old one in place
            table[same[0]] = fn
        else:
            table.append(fn)
        return fn

    return deco


def demo_extras(rig_id: str) -> list[Callable]:
    """The demo extras registered for ``rig_id`` (none: an empty list)."""
    return list(DEMO_EXTRAS.get(rig_id, ()))


class DesignNotApplicable(ValueError):
    """A design that cannot be built for this rig: the message says why and what to try."""


@dataclass
class DesignResult:
    """A designed controller with its closed-loop check (done independently of the synthesis).

    ``figures``: scalar design figures (units in the keys), printed in the report and written
    to the controller file.  ``curves``: frequency-domain results too long for ``figures``,
    for plots only, e.g. ``curves["mu"] = {"f_hz": ..., "upper": ..., "lower": ...}`` (the
    structured singular value bounds of the robust-performance analysis).
    """

    rig: str
    controller: Controller
    open_loop: PoleSummary
    closed_loop: PoleSummary
    figures: dict = field(default_factory=dict)
    curves: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        # every design's verdict also compares the closed-loop damping with the passive rig's
        if self.open_loop is not None and self.closed_loop is not None and hasattr(self.closed_loop, "with_reference"):
            self.closed_loop = self.closed_loop.with_reference(self.open_loop)

    def _verdict_line(self) -> str:
        cl = self.closed_loop
        if hasattr(cl, "verdict_line"):
            return cl.verdict_line()
        return f"{cl.verdict} (margin {cl.stability_margin:.4g} 1/s)"

    def report(self) -> str:
        lines = [f"design: {self.controller.kind} on {self.rig}",
                 f"  controller: {self.controller.sys.nstates} states, inputs {self.controller.input_names}, "
                 f"outputs {self.controller.output_names}",
                 "  figures:"]
        lines += [f"    {k}: {v:.6g}" if isinstance(v, float) else f"    {k}: {v}" for k, v in self.figures.items()]
        lines += ["  open-loop poles:", self.open_loop.table(),
                  f"  closed loop: {self._verdict_line()}",
                  "  closed-loop poles:", self.closed_loop.table()]
        return "\n".join(lines)
