"""Closing loops around a rig plant, and the closed-loop figures we report.

Wiring convention: a controller input named like a plant output is fed by it; a
controller input named ``e_<y>`` is fed by the tracking error ``r_<y> - y``; every plant
input ``u`` is the sum of the controller outputs named ``u`` and an external
feedforward input ``ff_<u>``.  python-control's ``interconnect`` does the algebra;
the naming scheme is ours.  Continuous and discrete loops work alike (every block takes the
plant's timebase).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import control
import numpy as np

from avis_design.controller import Controller


def controller_wiring(plant: control.StateSpace, ctrl: Controller) -> list[tuple[str, float]]:
    """How ``ctrl`` is wired to ``plant`` (the rule of this module, shared with
    :func:`avis_design.margins.wired_loop_transfer`): per controller input, the plant output
    it reads and the sign, +1 for an input named like the output, -1 for ``e_<y>`` (the
    tracking error r_y - y at zero reference).  Checks that every output drives a plant
    input and the timebases agree (a static controller fits either); ValueError naming
    the controller and the signal otherwise."""
    plant_in, plant_out = list(plant.input_labels), list(plant.output_labels)
    for u in ctrl.output_names:
        if u not in plant_in:
            raise ValueError(f"controller '{ctrl.kind}' output '{u}' is not a plant input {plant_in}")
    wiring = []
    for name in ctrl.input_names:
        if name in plant_out:
            wiring.append((name, 1.0))
        elif name.startswith("e_") and name[2:] in plant_out:
            wiring.append((name[2:], -1.0))
        else:
            raise ValueError(f"controller '{ctrl.kind}' input '{name}' is neither a plant output nor e_<output> "
                             f"of {plant_out}")
    if (ctrl.sys.dt or 0) != (plant.dt or 0) and ctrl.sys.nstates != 0:
        raise ValueError(f"controller '{ctrl.kind}' has sample time {ctrl.sys.dt}, the plant {plant.dt}: "
                         "discretise one of them")
    return wiring


def close_loop(plant: control.StateSpace, controllers: Sequence[Controller], *, outputs: Sequence[str] | None = None,
               exogenous: Sequence[str] = ()) -> control.StateSpace:
    """Closed loop with inputs ``ff_<u>`` for every actuator, ``r_<y>`` per tracked output,
    the plant inputs listed in ``exogenous`` (e.g. floor motion), and ``outputs`` (default
    all plant outputs)."""
    dt = plant.dt  # continuous (0) or discrete: every block of the loop shares the plant's timebase
    plant_in = list(plant.input_labels)
    plant_out = list(plant.output_labels)
    systems, inputs = [plant], []
    actuated: dict[str, list[str]] = {}
    for k, ctrl in enumerate(controllers):
        wiring = controller_wiring(plant, ctrl)
        renamed_out = [f"{y}__c{k}" for y in ctrl.output_names]
        for y, r in zip(ctrl.output_names, renamed_out):
            actuated.setdefault(y, []).append(r)
        for name, (y, sign) in zip(ctrl.input_names, wiring):
            if sign < 0:
                systems.append(control.summing_junction([f"r_{y}", f"-{y}"], name, name=f"err_{y}", dt=dt))
                inputs.append(f"r_{y}")
        sys = ctrl.sys
        systems.append(control.ss(sys.A, sys.B, sys.C, sys.D, dt, inputs=list(ctrl.input_names), outputs=renamed_out,
                                  name=f"c{k}_{ctrl.kind}"))
    for u in plant_in:
        if u in exogenous:
            inputs.append(u)
            continue
        parts = actuated.get(u, [])
        systems.append(control.summing_junction([*parts, f"ff_{u}"], u, name=f"sum_{u}", dt=dt))
        inputs.append(f"ff_{u}")
    outputs = list(outputs) if outputs is not None else plant_out
    for u in exogenous:
        if u not in plant_in:
            raise ValueError(f"exogenous input '{u}' is not a plant input {plant_in}")
    cl = control.interconnect(systems, inplist=list(dict.fromkeys(inputs)), outlist=outputs,
                              inputs=list(dict.fromkeys(inputs)), outputs=outputs, check_unused=False)
    return cl


@dataclass(frozen=True)
class PoleSummary:
    poles: np.ndarray
    frequencies_hz: np.ndarray
    damping: np.ndarray
    stable: bool
    stability_margin: float  # -max Re(p), 1/s

    def table(self) -> str:
        rows = ["   f [Hz]     zeta      Re(p) [1/s]"]
        for p, f, z in sorted(zip(self.poles, self.frequencies_hz, self.damping), key=lambda x: x[1]):
            if p.imag < 0:
                continue
            rows.append(f"  {f:8.3f}  {z:8.4f}   {p.real:12.4g}")
        return "\n".join(rows)


def pole_summary(sys: control.LTI) -> PoleSummary:
    p = np.asarray(sys.poles(), dtype=complex)
    w = np.abs(p)
    with np.errstate(divide="ignore", invalid="ignore"):
        zeta = np.where(w > 0, -p.real / w, 1.0)
    margin = float(-np.max(p.real)) if p.size else np.inf
    return PoleSummary(p, w / (2 * np.pi), zeta, bool(margin > 0), margin)
