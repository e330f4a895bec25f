"""The controller data type shared by synthesis, analysis and export.

A :class:`Controller` is a continuous-time (or already discrete) LTI controller with
named, unit-carrying input and output signals and a small dict of design figures
(gamma, crossover, damping, ...).  Synthesis functions return one; the exporter
(:mod:`avis_design.export`) discretises and writes it; the runtimes run it.

Sign convention: the controller maps its inputs (measurements) to its outputs
(actuator commands) *as it is wired*, i.e. any negative-feedback sign is inside
``sys``.  Closing the loop is always ``u = sys * y`` (positive interconnection).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import control
import numpy as np


@dataclass(frozen=True)
class Signal:
    """A named signal with its SI unit (e.g. ``Signal("F_x", "N")``)."""

    name: str
    unit: str
    description: str = ""


@dataclass(frozen=True)
class Controller:
    """An LTI controller with named signals.

    Attributes
    ----------
    sys : control.StateSpace
        The controller, u = sys * y.  ``sys.dt`` is 0 (continuous) or the sample time in s.
    kind : str
        Short name of the design method (``"skyhook"``, ``"pid"``, ``"hinf"``...).
    rig : str
        The rig id the controller was designed for.
    inputs, outputs : tuple of Signal
        Measurements fed to the controller and the commands it produces, in ``sys`` order.
    figures : dict
        Design figures with units in their keys (``"crossover_hz"``, ``"gamma"``...).
    adaptation : dict or None
        For adaptive feedforward designs: the JSON-able set-up the runtime needs to keep
        adapting on line (kind, step sizes, filters, initial weights, limits); ``sys`` is
        then the frozen (fixed-weight) filter.  Written to the controller file's
        ``adaptation`` section; None for fixed controllers.
    """

    sys: control.StateSpace
    kind: str
    rig: str
    inputs: tuple[Signal, ...]
    outputs: tuple[Signal, ...]
    figures: dict[str, Any] = field(default_factory=dict)
    adaptation: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.sys, control.StateSpace):
            raise TypeError(f"Controller.sys must be a control.StateSpace, got {type(self.sys).__name__}")
        if len(self.inputs) != self.sys.ninputs:
            raise ValueError(
                f"controller '{self.kind}' has {self.sys.ninputs} inputs but {len(self.inputs)} input signals were named"
            )
        if len(self.outputs) != self.sys.noutputs:
            raise ValueError(
                f"controller '{self.kind}' has {self.sys.noutputs} outputs but {len(self.outputs)} output signals were named"
            )
        for mat_name in ("A", "B", "C", "D"):
            mat = np.asarray(getattr(self.sys, mat_name), dtype=float)
            if mat.size and not np.all(np.isfinite(mat)):
                raise ValueError(f"controller '{self.kind}': matrix {mat_name} holds NaN or Inf")

    @property
    def input_names(self) -> list[str]:
        return [s.name for s in self.inputs]

    @property
    def output_names(self) -> list[str]:
        return [s.name for s in self.outputs]

    @property
    def is_discrete(self) -> bool:
        return bool(self.sys.dt) and self.sys.dt is not True
