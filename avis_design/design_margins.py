"""The stability margins a design report shows, for a controller on a rig model.

:func:`design_margins` gathers, for one controller wired to the rig (the wiring rule of
:func:`avis_design.closed_loop.controller_wiring`: an input named like a model output reads
it, ``e_<y>`` reads ``-y`` at zero reference):

* the loop-at-a-time disk margins, the sigma margin and (several actuators) the multiloop
  disk margin at the plant input, :func:`avis_design.margins.rig_loop_margins`;
* the simultaneous input *and* output disk margin, :func:`avis_design.margins.disk_margin_io`
  (Seiler, Packard & Gahinet 2020; MATLAB ``diskmargin(P, C)``): every actuator channel and
  every controller input channel perturbed at once by its own ``f_k`` in the disk
  ``D(alpha, sigma)`` (balanced, ``sigma = 0``: gain ``[(2 - alpha)/(2 + alpha),
  (2 + alpha)/(2 - alpha)]``, phase ``+-2 atan(alpha/2)``).  The output channels are the
  controller's inputs as it reads them (:func:`rig_io_plant`), so a measurement the
  controller reads twice (as ``y`` and as ``e_y``) is two channels.

Library and ours: the margins are :mod:`avis_design.margins` (our code on python-control
containers); this module only builds the plant the controller sees and says why a margin is
not available.

Availability: a controller that reads a signal the rig model does not output (floor
accelerometers of a feedforward, references) has no loop through the plant (None, as
:func:`~avis_design.margins.rig_loop_margins`); a discrete controller on the continuous rig
model and a loop that is not stable have no margins (the errors of ``rig_loop_margins``); an
input/output margin that ``disk_margin_io`` refuses is left out with the reason in
``io_note``.
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np

from avis_design import validate as _v

__all__ = ["DesignMargins", "rig_io_plant", "rig_io_disk_margin", "design_margins"]


def rig_io_plant(model, controller) -> control.StateSpace | None:
    """The plant ``controller`` sees on ``model`` (no floor input): the rig plant of
    :func:`~avis_design.margins.rig_controller_plant` (inputs the actuators the controller
    drives, its ``output_names``) with outputs its input channels with the wiring's
    sign (``+y`` for an input named ``y``, ``-y`` for ``e_y``), so that ``u = K y_c`` closes
    the loop and ``-K P`` is :func:`~avis_design.margins.rig_loop_transfer`.  None when the
    controller reads a signal the model does not output.  InputError for a ``model``
    without ``output_names``/``to_statespace``; ValueError naming the controller for a
    signal the wiring refuses."""
    from avis_design.closed_loop import controller_wiring
    from avis_design.margins import rig_controller_plant

    plant = rig_controller_plant(model, controller)
    if plant is None:
        return None
    rows = list(plant.output_labels)
    E = np.zeros((len(controller.input_names), len(rows)))
    for i, (y, sign) in enumerate(controller_wiring(plant, controller)):
        E[i, rows.index(y)] = sign
    return control.ss(plant.A, plant.B, E @ np.asarray(plant.C), E @ np.asarray(plant.D), plant.dt,
                      inputs=list(controller.output_names), outputs=list(controller.input_names))


def rig_io_disk_margin(model, controller, sigma: float = 0.0):
    """:func:`~avis_design.margins.disk_margin_io` of ``controller`` on ``model`` at every
    actuator and every controller input at once (:func:`rig_io_plant`); None for a controller
    with no loop through the plant.  Errors as ``disk_margin_io`` (InputError for a timebase
    that does not fit, ValueError for an unstable or marginal loop)."""
    from avis_design.margins import disk_margin_io

    P = rig_io_plant(model, controller)
    if P is None:
        return None
    return disk_margin_io(P, controller.sys, sigma)


@dataclass(frozen=True)
class DesignMargins:
    """Margins of a design (module docstring): ``loops`` the
    :class:`~avis_design.margins.LoopMargins` at the plant input, ``io`` the
    :class:`~avis_design.margins.IODiskMargin` at the inputs and outputs at once (None with
    the reason in ``io_note``), ``outputs`` the controller input channels it perturbs."""

    loops: object
    io: object | None
    io_note: str
    actuators: tuple
    outputs: tuple

    def io_line(self) -> str:
        m = self.io
        if m is None:
            return f"  inputs and outputs at once: not available ({self.io_note})"
        g0, g1 = m.gain_interval
        return (f"  inputs and outputs at once ({len(self.actuators)} actuators, {len(self.outputs)} measurements): "
                f"disk margin {m.alpha:.3f} (destabilising at {m.alpha_upper:.3f}): gain [{g0:.3f}, {g1:.3g}], "
                f"phase +-{m.phase_margin_deg:.1f} deg")

    def lines(self) -> list[str]:
        return [*self.loops.lines(), self.io_line()]


def design_margins(model, controller, *, io: bool = True) -> DesignMargins | None:
    """:class:`DesignMargins` of ``controller`` on ``model``; None for a pure feedforward
    controller (no loop through the plant).  ``io=False`` leaves the input/output margin out
    (``io_note`` says so).  An input/output margin that ``disk_margin_io`` refuses with an
    InputError is left out (``io`` None, the reason in ``io_note``).  The errors of
    :func:`~avis_design.margins.rig_loop_margins` propagate: ValueError for a controller on
    another timebase than the model (a discrete controller on the continuous rig),
    InputError for a loop that is not stable; so does a numerical failure
    (:class:`~avis_design.margins.MarginComputationError`)."""
    from avis_design.margins import rig_loop_margins

    loops = rig_loop_margins(model, controller)
    if loops is None:
        return None
    note, m = "", None
    if not io:
        note = "not computed (io=False)"
    else:
        try:
            m = rig_io_disk_margin(model, controller)
        except _v.InputError as exc:  # disk_margin_io refuses this loop: say why
            note = str(exc)
    return DesignMargins(loops, m, note, tuple(controller.output_names), tuple(controller.input_names))
