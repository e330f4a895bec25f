"""Ready designs for ``stage-on-avis`` (seed 000): skyhook on the AVIS, PID on the stage.

Each is checked in closed loop (poles of the interconnection), independently of how the
controller was tuned.

Also the rig's seed scenario and its ``avis-design demo`` extra
(:func:`~avis_design.designs.base.register_demo_extra`):
:func:`reaction_force_cancellation` reproduces seed 000's headline mechanism on the
nominal model: the stage follows the cubic reference
(:func:`avis_design.trajectory.cubic_point_to_point`) with PID feedback and the
plant-inversion feedforward (eq. 11); the AVIS runs skyhook; with the cancellation of
eq. (14) switched on, the payload acceleration caused by the stage motion drops by
orders of magnitude.  The loop is integrated exactly
(:func:`avis_design.simulation.simulate_piecewise_cubic`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from avis_design.closed_loop import close_loop, pole_summary
from avis_design.controller import Controller, Signal
from avis_design.controllers import pid_for_crossover, skyhook, stage_feedforward
from avis_design.designs.base import DesignResult, register, register_demo_extra
from avis_design.rigs import Rig
from avis_design.simulation import simulate_piecewise_cubic
from avis_design.trajectory import Reference, cubic_point_to_point, cubic_point_to_point_breakpoints

#: the payload axes of the AVIS and the actuators of the skyhook on them (seed 000)
SKYHOOK_AXES = ("x1", "z1", "theta")
SKYHOOK_ACTUATORS = ("F_x", "F_z", "M")


def _stage_plant(rig: Rig, model=None):
    model = model or rig.derive("kane")
    outputs = ["x1_ddot", "z1_ddot", "theta_ddot", "x1_dot", "z1_dot", "theta_dot", "delta_x"]
    return model, model.to_statespace(outputs=outputs, floor=None)


@register("stage-on-avis", "skyhook")
def stage_skyhook(rig: Rig, *, zeta: float = 1.0, sensor: str = "acceleration") -> DesignResult:
    """Modal skyhook on x1, z1, theta of ``stage-on-avis`` (seed 000: zeta ~ 1)."""
    model, plant = _stage_plant(rig)
    ctrl = skyhook(model, axes=SKYHOOK_AXES, actuators=SKYHOOK_ACTUATORS, zeta=zeta, sensor=sensor)
    cl = close_loop(plant, [ctrl])
    ol_p, cl_p = pole_summary(plant), pole_summary(cl)
    susp = suspension_damping(cl_p, model)
    figures = {"zeta_design": zeta, "suspension_modes_hz": [float(f) for f in model.modes().frequencies_hz],
               "closed_loop_min_suspension_damping": susp}
    return DesignResult(rig.id, Controller(ctrl.sys, ctrl.kind, rig.id, ctrl.inputs, ctrl.outputs,
                                           {**ctrl.figures, **figures}), ol_p, cl_p, figures)


def suspension_damping(cl: PoleSummary, model, band=(0.3, 3.0)) -> float:
    """Smallest damping ratio among closed-loop poles near the payload suspension modes."""
    f = model.modes().frequencies_hz
    lo, hi = band[0] * f[1], band[1] * f[-1]  # f[0] is the stage mode
    sel = (cl.frequencies_hz >= lo) & (cl.frequencies_hz <= hi)
    return float(np.min(cl.damping[sel])) if np.any(sel) else float("nan")


@register("stage-on-avis", "pid")
def stage_pid(rig: Rig, *, fc_hz: float = 120.0) -> DesignResult:
    """Motion-stage PID on delta_x with the seed's 120 Hz crossover, skyhook closed."""
    model, plant = _stage_plant(rig)
    sky = skyhook(model, axes=SKYHOOK_AXES, actuators=SKYHOOK_ACTUATORS)
    with_sky = close_loop(plant, [sky])
    siso = with_sky[with_sky.output_labels.index("delta_x"), with_sky.input_labels.index("ff_F_a")]
    pid = pid_for_crossover(siso, fc_hz, input_signal=Signal("e_delta_x", "m", "r - delta_x"),
                            output_signal=Signal("F_a", "N"), rig=rig.id)
    cl = close_loop(plant, [sky, pid])
    figures = {k: v for k, v in pid.figures.items()}
    return DesignResult(rig.id, pid, pole_summary(plant), pole_summary(cl), figures)


# ------------------------------------------------------------------ seed 000 scenario


@dataclass(frozen=True)
class CancellationResult:
    reference: Reference
    outputs: dict  # name -> {"off": array, "on": array}
    rms_off: dict
    rms_on: dict

    def attenuation(self, name: str) -> float:
        """RMS(off) / RMS(on) of an output over the last simulated period."""
        return self.rms_off[name] / self.rms_on[name]

    def summary(self) -> str:
        rows = ["  output          RMS off        RMS on      attenuation"]
        for k in self.rms_off:
            rows.append(f"  {k:12s} {self.rms_off[k]:12.4g}  {self.rms_on[k]:12.4g}  {self.attenuation(k):12.4g}")
        return "\n".join(rows)


def reaction_force_cancellation(rig: Rig, *, periods: int = 3, sample_hz: float = 2_000.0,
                                pid_crossover_hz: float = 120.0, plant_overrides: dict | None = None) -> CancellationResult:
    """Simulate ``stage-on-avis`` with and without the eq. (14) cancellation.

    Controllers and feedforward come from the nominal rig values; ``plant_overrides``
    (SI values by parameter name) perturb the simulated plant only, to show what a
    parameter mismatch leaves for adaptive feedforward to remove.
    """
    model = rig.derive("kane")
    outputs = ["x1_ddot", "z1_ddot", "theta_ddot", "x1_dot", "z1_dot", "theta_dot", "delta_x"]
    plant = model.to_statespace(outputs=outputs, floor=None, **(plant_overrides or {}))
    pid = stage_pid(rig, fc_hz=pid_crossover_hz).controller
    sky = skyhook(model, axes=SKYHOOK_AXES, actuators=SKYHOOK_ACTUATORS)
    watch = ["x1_ddot", "z1_ddot", "theta_ddot", "delta_x"]
    cl = close_loop(plant, [sky, pid], outputs=watch)
    t = np.arange(0, periods * 0.2, 1 / sample_hz)
    ref = cubic_point_to_point(t)
    breakpoints = cubic_point_to_point_breakpoints(t[-1])
    ff = stage_feedforward(model)
    out: dict = {k: {} for k in watch + ["tracking_error"]}
    for label, cancel in (("off", False), ("on", True)):
        def inputs(tt, cancel=cancel):
            rr = cubic_point_to_point(tt)
            F = ff.forces(model.values, rr.r, rr.r_dot, rr.r_ddot, cancel_reaction=cancel, stage_input="F_a")
            U = np.zeros((cl.ninputs, tt.size))
            for j, name in enumerate(model.inputs):
                U[cl.input_labels.index(f"ff_{name}")] = F[:, j]
            U[cl.input_labels.index("r_delta_x")] = rr.r
            return U

        Y = simulate_piecewise_cubic(cl, inputs, breakpoints, t)
        for i, name in enumerate(watch):
            out[name][label] = Y[i]
        out["tracking_error"][label] = ref.r - Y[watch.index("delta_x")]
    last = ref.t >= (periods - 1) * ref.period_s
    rms = {lab: {k: float(np.sqrt(np.mean(v[lab][last] ** 2))) for k, v in out.items() if k != "delta_x"}
           for lab in ("off", "on")}
    return CancellationResult(ref, out, rms["off"], rms["on"])


@register_demo_extra("stage-on-avis")
def demo_cancellation_and_frequency(rig: Rig, model, out_dir: Path) -> list[str]:
    """simulating reaction-force cancellation (exact, 3 periods) and plotting transmissibility and compliance"""
    from avis_design.frequency import frequency_curves, plot_curves

    out_dir = Path(out_dir)
    sim = reaction_force_cancellation(rig)
    from avis_design.atomic import atomic_write

    atomic_write(out_dir / f"{rig.id}_cancellation.txt", lambda fh: fh.write(sim.summary() + "\n"), force=True)
    f = np.logspace(0, 3, 400)
    sky = skyhook(model, axes=SKYHOOK_AXES, actuators=SKYHOOK_ACTUATORS)
    plot_curves(f, frequency_curves(model, f), frequency_curves(model, f, [sky]), out_dir / f"{rig.id}_frequency.png")
    return ["reaction-force cancellation (RMS payload acceleration, stage motion only):", sim.summary()]
