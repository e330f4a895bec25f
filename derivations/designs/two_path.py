"""Ready design for ``two-path`` and ``two-path-symmetric`` (seed 003).

The seed's own control is a phase-matched harmonic feedforward (eqs. 18-23, see
:mod:`derivations.two_path_paths`), which has no LTI realisation to export.  The exportable design
here is active damping of the two structural paths: collocated velocity feedback of the
stack masses (eps_g3, eps_g4) to the path control forces (f_3, f_4), tuned as a modal
skyhook on the stack block (relative damping ``zeta`` on the stack modes).  Checked on the
viscous-free model (the real stiffness only): the closed loop must be stable, and the
closed-loop damping of the stack modes is read from the poles.
"""

from __future__ import annotations

import numpy as np

from avis_design.closed_loop import close_loop, pole_summary
from avis_design.controller import Controller
from avis_design.controllers import skyhook
from avis_design.designs.base import DesignResult, register
from avis_design.rigs import Rig

AXES = ("eps_g3", "eps_g4")
ACTUATORS = ("f_3", "f_4")


def path_damping(rig: Rig, *, zeta: float = 0.2) -> DesignResult:
    """Collocated path damping.  The stack modes sit at 1.1-1.6 kHz: as a sampled-data loop
    with a one-sample delay it needs fs >= 20 kHz (at 10 kHz it is unstable; measured by
    :mod:`avis_design.discrete_check`)."""
    model = rig.derive("kane")
    plant = model.to_statespace(outputs=[f"{a}_dot" for a in AXES] + list(model.coordinates), floor=None)
    ctrl = skyhook(model, axes=AXES, actuators=ACTUATORS, zeta=zeta, sensor="velocity")
    cl = close_loop(plant, [ctrl])
    ol, clp = pole_summary(plant), pole_summary(cl)
    f_stack = model.modes().frequencies_hz[-2:]
    near = [float(np.max(clp.damping[np.abs(clp.frequencies_hz - f) < 0.15 * f])) for f in f_stack]
    figures = {"zeta_design": zeta, "stack_modes_hz": [float(f) for f in f_stack], "min_sample_rate_hz": 20_000.0,
               "closed_loop_damping_near_stack_modes": near}
    controller = Controller(ctrl.sys, "path-damping", rig.id, ctrl.inputs, ctrl.outputs, {**ctrl.figures, **figures})
    return DesignResult(rig.id, controller, ol, clp, figures)


for _rig_id in ("two-path", "two-path-symmetric"):
    register(_rig_id, "path-damping")(path_damping)
