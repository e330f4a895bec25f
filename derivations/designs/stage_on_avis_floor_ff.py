"""Design ``floor-ff`` for ``stage-on-avis``: the model's floor feedforward (seed 000 eqs. 10, 17, 29-30).

The controller is :func:`avis_design.controllers.floor_feedforward.floor_feedforward`: measured
floor accelerations -> AVIS forces (or, with an actuator pole, voltages through the inverse
actuator dynamics of eq. 30), realised with weak integrators of corner ``weak_integrator_hz``
(eq. 17).  It runs next to the skyhook feedback (zeta ~ 1, seed), which is the loop the
closed-loop check closes (the feedforward adds no loop, only its own stable weak-integrator
poles).

Figures: the floor -> payload transmissibility per axis (x, z, theta) at a few frequencies,
passive / skyhook / skyhook + feedforward (:func:`floor_transmissibility`), the median
reduction the feedforward adds over 10-100 Hz, and the drift the weak integrators cost
(:func:`avis_design.adaptive.feaf.weak_integrator_drift`, for the default accelerometer
noise): the corner trades the cancellation (residual ~ 2 w_wi / omega) against the drift
(~ w_wi^-1.5).  Our code on python-control frequency responses.  The closed-loop check:
skyhook + the stage PID around the plant.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from avis_design.closed_loop import close_loop, pole_summary
from avis_design.controllers import skyhook
from avis_design.controllers.floor_feedforward import (ActuatorModel, floor_feedforward, floor_transmissibility,
                                                       weak_integrator_drift_rms)
from avis_design.design_figures import design_panels
from avis_design.designs.base import DesignResult, register
from derivations.designs.stage_on_avis import _stage_plant, stage_pid
from avis_design.rigs import Rig

REPORT_HZ = (2.0, 5.0, 10.0, 24.0, 50.0, 100.0)


@register("stage-on-avis", "floor-ff")
def stage_floor_ff(rig: Rig, *, weak_integrator_hz: float = 0.03, zeta: float = 1.0,
                   actuator_pole_hz: float | None = None, actuator_k_m: float = 1.0) -> DesignResult:
    """Floor feedforward eq. (10) with weak integrators (eq. 17); with ``actuator_pole_hz`` the
    outputs are voltages of voice coils F = k_m w_a / (s + w_a) V (eq. 29), inverted (eq. 30)."""
    from avis_design.adaptive.feaf import Noise

    if actuator_pole_hz is not None and not (np.isfinite(actuator_pole_hz) and actuator_pole_hz > 0):
        raise ValueError(f"actuator_pole_hz must be a positive frequency (Hz) or None, got {actuator_pole_hz!r}")
    model, plant = _stage_plant(rig)
    act = None if actuator_pole_hz is None else ActuatorModel(actuator_k_m, actuator_pole_hz)
    ff = floor_feedforward(model, weak_integrator_hz=weak_integrator_hz, actuator=act)
    # one evaluation for the printed points, the 10-100 Hz band and the plotted curves
    rep, band, plot = (slice(0, len(REPORT_HZ)), slice(len(REPORT_HZ), len(REPORT_HZ) + 41),
                       slice(len(REPORT_HZ) + 41, None))
    f_all = np.concatenate([np.asarray(REPORT_HZ), np.logspace(1, 2, 41), np.logspace(-0.5, 2.5, 300)])
    T = floor_transmissibility(model, f_all, weak_integrator_hz=weak_integrator_hz, zeta=zeta, actuator=act)
    trans = {case: {f"{a}->{b}": [float(v) for v in mag[rep]] for (a, b), mag in T[case].items()}
             for case in T}
    reduction = {f"{a}->{b}": float(np.median(T["skyhook"][(a, b)][band] / T["skyhook+ff"][(a, b)][band]))
                 for (a, b) in T["skyhook"]}
    dens = Noise().floor_accel_density  # the default accelerometers of the FeAF scenario
    drift = dict(zip(model.floor_inputs, weak_integrator_drift_rms(dens, weak_integrator_hz)[1].tolist()))
    figures = {**ff.figures, "zeta": zeta, "transmissibility_f_hz": list(REPORT_HZ),
               "transmissibility": trans, "feedforward_reduction_10_100_hz": reduction,
               "position_drift_from_floor_sensor_noise": drift,
               "floor_sensor_noise_density": list(dens)}
    ctrl = dataclasses.replace(ff, figures=figures)
    sky = skyhook(model, axes=("x1", "z1", "theta"), actuators=("F_x", "F_z", "M"), zeta=zeta)
    cl = close_loop(plant, [sky, stage_pid(rig).controller])  # the stage runs its PID meanwhile
    summary = {"weak_integrator_hz": weak_integrator_hz, "feedforward_reduction_10_100_hz": reduction,
               "position_drift_from_floor_sensor_noise": drift}
    panels = [{"f_hz": f_all[plot], "title": f"{a} -> {b}", "ylabel": "transmissibility |a_payload / a_floor| [-]",
               "dashed": ["passive"], "series": {case: T[case][(a, b)][plot] for case in ("passive", "skyhook", "skyhook+ff")}}
              for (a, b) in T["passive"]]
    curves = {"design": design_panels(f"floor feedforward, weak integrators at {weak_integrator_hz:g} Hz", panels)}
    return DesignResult(rig.id, ctrl, pole_summary(plant), pole_summary(cl), summary, curves)
