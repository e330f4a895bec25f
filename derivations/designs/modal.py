"""Modal-decoupled velocity feedback for rigid payloads on mounts (seed 001's recommendation),
shared by the rigs that measure absolute or leg velocities (tcn25, cubic-hexapod).

Modal decoupling (mass-normalised modes, :func:`~avis_design.controllers.decoupling.modal_decoupling`)
and one velocity loop per mode with the gain ``kp_i = 2 zeta w_i - c_i`` that puts the modal
damping at ``zeta`` (exact up to the residual non-proportional coupling), folded into one
controller from the velocity sensors to the actuators
(:func:`~avis_design.controllers.decoupling.decoupled_controller`).  The closed loop is
checked independently (poles of :func:`~avis_design.closed_loop.close_loop`) and the peak
floor -> payload transmissibility is compared with the passive rig per axis.
"""

from __future__ import annotations

import numpy as np

from avis_design.closed_loop import close_loop, pole_summary
from avis_design.controller import Controller
from avis_design.controllers.decoupling import AxisLoop, decoupled_controller, modal_decoupling
from avis_design.designs.base import DesignResult, register
from avis_design.frequency import loop_response
from avis_design.rigs import Rig


def transmissibility_peaks(model, controller: Controller | None, f_hz: np.ndarray | None = None) -> dict:
    """Peak |payload q_i / floor q0_i| (m/m, rad/rad) per axis over ``f_hz`` (default 0.1-100 Hz)."""
    f_hz = np.logspace(-1, 2, 600) if f_hz is None else f_hz
    resp, ins, ous = loop_response(model, [controller] if controller else [], f_hz)
    out = {}
    for c, f0 in zip(model.coordinates, model.floor_inputs):
        mag = np.abs(resp[ous.index(c), ins.index(f0)])
        out[c] = (float(mag.max()), float(f_hz[mag.argmax()]))
    return out


def design_result(rig: Rig, model, ctrl: Controller, figures: dict, f_hz: np.ndarray | None = None) -> DesignResult:
    """Closed-loop check and passive/active peak transmissibility figures of ``ctrl``."""
    plant = model.to_statespace(outputs=ctrl.input_names, floor=None)
    cl = close_loop(plant, [ctrl])
    passive = transmissibility_peaks(model, None, f_hz)
    active = transmissibility_peaks(model, ctrl, f_hz)
    figures = {**figures,
               "passive_peak_transmissibility": {k: v[0] for k, v in passive.items()},
               "active_peak_transmissibility": {k: v[0] for k, v in active.items()},
               "suspension_modes_hz": [float(f) for f in model.modes().frequencies_hz]}
    ctrl = Controller(ctrl.sys, ctrl.kind, rig.id, ctrl.inputs, ctrl.outputs, {**ctrl.figures, **figures})
    ol = pole_summary(plant)
    return DesignResult(rig.id, ctrl, ol, pole_summary(cl, passive=ol), figures)


def modal_velocity_design(rig: Rig, sensors, *, zeta: float, kind: str = "pid",
                          f_hz: np.ndarray | None = None) -> DesignResult:
    """Modal decoupling + per-mode velocity feedback from ``sensors`` (velocity sensors of the
    model), target modal damping ``zeta``."""
    if not 0 < zeta < 2:
        raise ValueError(f"zeta must be in (0, 2), got {zeta}")
    model = rig.derive("kane")
    num = model.numeric()
    dec = modal_decoupling(num.M, num.D, num.K, num.B, axes=[f"mode{i + 1}" for i in range(model.n)])
    loops = [AxisLoop(inner="velocity", inner_gain=float(2 * zeta * np.sqrt(w2) - c)) for w2, c in zip(dec.wn2, dec.c)]
    if any(lp.inner_gain <= 0 for lp in loops):
        raise ValueError(f"zeta = {zeta} is below the passive modal damping {dec.c / (2 * np.sqrt(dec.wn2))}")
    ctrl = decoupled_controller(model, dec, loops, velocity_sensors=list(sensors), kind=kind)
    return design_result(rig, model, ctrl, {"zeta_design": zeta, "decoupling": "modal",
                                            "residual_modal_coupling": dec.residual_coupling}, f_hz)


@register("cubic-hexapod", "pid")
def cubic_hexapod_pid(rig: Rig, *, zeta: float = 0.5) -> DesignResult:
    """Modal-decoupled velocity feedback from the six leg velocity sensors to the leg actuators."""
    sensors = list(rig.derivation_module().MEASUREMENTS)
    return modal_velocity_design(rig, sensors, zeta=zeta, f_hz=np.logspace(0, np.log10(2000.0), 800))
