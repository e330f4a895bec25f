"""Ready designs for ``cubic-hexapod`` (seed 004), and the seed's adaptive experiment.

Feedback designs (exportable :class:`~avis_design.controller.Controller`, closed-loop
checked by the poles of the interconnection, independently of the tuning):

* ``skyhook`` -- decentralised direct velocity feedback per leg, F_i = -g v_top_i, with
  the collocated top-joint velocity (the seed's leg-aligned accelerometer, integrated).
  For identical legs B = J^-T and v_top = J^-1 q', so the loop adds the damping matrix
  g J^-T J^-1 = (g / k) K: stiffness-proportional damping, every mode keeps its shape and
  gets zeta_i = (c + g) w_i / (2 k).  g is chosen so the lowest mode gets ``zeta``.
  Collocated and dual: stable for every g > 0 with ideal sensors and actuators.
* ``modal-skyhook`` -- decoupled in Cartesian space through J: q' = J v_top, modal skyhook
  force (:func:`avis_design.controllers.skyhook`), leg forces f = J^T F (eq. 2.2) -- here
  B^-1 = J^T; zeta on every mode.

:func:`fxlms_scenario` builds the seed's section V experiment on the model: the plant
discretised at ``fs``, a tone at 62.4 Hz (the seed's resonance No. 6, in the model the
translational modes) plus broadband noise entering as base acceleration, the tonal
reference (the seed's function-generator signal driving the shaker) and a payload-mass
step (the seed: "we deliberately changed the system parameters such as mass").
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from avis_design.adaptive import fxlms
from avis_design.closed_loop import close_loop, pole_summary
from avis_design.controller import Controller, Signal
from avis_design.controllers import skyhook as modal_skyhook
from avis_design.designs.base import DesignResult, register
from avis_design.rigs import Rig

TONE_HZ = 62.4  # seed 004 section V: mode No. 6, the largest response of the mobile plate


def _plant(rig: Rig, model=None):
    from derivations import cubic_hexapod as ch

    model = model or rig.derive("kane")
    return model, model.to_statespace(outputs=list(ch.MEASUREMENTS), floor=None)


def _static(gain: np.ndarray, inputs, outputs, name: str):
    import control

    n_in, n_out = len(inputs), len(outputs)
    return control.ss(np.zeros((0, 0)), np.zeros((0, n_in)), np.zeros((n_out, 0)), gain,
                      inputs=list(inputs), outputs=list(outputs), name=name)


def _signals(model):
    from derivations import cubic_hexapod as ch

    ins = tuple(Signal(s, "m/s", f"absolute velocity of platform joint {s[-1]} along leg {s[-1]}") for s in ch.MEASUREMENTS)
    outs = tuple(Signal(u, "N", f"axial force of leg {u[-1]}") for u in model.inputs)
    return ins, outs


def leg_damping_gain(rig: Rig, zeta: float, model=None) -> float:
    """g (N s/m) of the decentralised loop that gives the lowest mode damping ``zeta``.

    Uses zeta_i = (c + g) w_i / (2 k) (identical legs: the mean k and c of the rig)."""
    model = model or rig.derive("kane")
    v = model.values
    kbar = np.mean([v[f"k_{i}"] for i in range(1, 7)])
    cbar = np.mean([v[f"c_{i}"] for i in range(1, 7)])
    w_min = 2 * np.pi * model.modes().frequencies_hz[0]
    g = 2 * zeta * kbar / w_min - cbar
    if g <= 0:
        raise ValueError(f"skyhook: passive damping already gives zeta >= {zeta} on the lowest mode")
    return float(g)


def predicted_damping(rig: Rig, gain: float, model=None) -> np.ndarray:
    """zeta_i = (c + g) w_i / (2 k) for every mode (identical legs)."""
    model = model or rig.derive("kane")
    v = model.values
    kbar = np.mean([v[f"k_{i}"] for i in range(1, 7)])
    cbar = np.mean([v[f"c_{i}"] for i in range(1, 7)])
    return (cbar + gain) * 2 * np.pi * model.modes().frequencies_hz / (2 * kbar)


@register("cubic-hexapod", "skyhook")
def hexapod_skyhook(rig: Rig, *, zeta: float = 0.5) -> DesignResult:
    """Decentralised leg velocity feedback F_i = -g v_top_i, lowest mode damped to ``zeta``."""
    if not 0 < zeta <= 5:
        raise ValueError(f"skyhook: zeta must be in (0, 5], got {zeta}")
    model, plant = _plant(rig)
    g = leg_damping_gain(rig, zeta, model)
    ins, outs = _signals(model)
    sys = _static(-g * np.eye(6), [s.name for s in ins], [s.name for s in outs], "leg_skyhook")
    figures = {"zeta_design": zeta, "leg_gain_Ns_per_m": g,
               "open_loop_modes_hz": [float(f) for f in model.modes().frequencies_hz],
               "predicted_zeta": [float(z) for z in predicted_damping(rig, g, model)]}
    ctrl = Controller(sys, "skyhook", rig.id, ins, outs, dict(figures))
    cl = close_loop(plant, [ctrl])
    cl_p = pole_summary(cl)
    figures["closed_loop_min_damping"] = float(np.min(cl_p.damping))
    return DesignResult(rig.id, ctrl, pole_summary(plant), cl_p, figures)


@register("cubic-hexapod", "modal-skyhook")
def hexapod_modal_skyhook(rig: Rig, *, zeta: float = 1.0) -> DesignResult:
    """Cartesian modal skyhook: q' = J v_top, F = -C_sky q', leg forces B^-1 F = J^T F."""
    from derivations import cubic_hexapod as ch

    model, plant = _plant(rig)
    sky = modal_skyhook(model, axes=tuple(model.coordinates), actuators=tuple(model.inputs), zeta=zeta,
                        sensor="velocity")
    J = np.linalg.inv(ch.leg_matrix(model))  # q' = J v_top
    gain = np.asarray(sky.sys.D) @ J
    ins, outs = _signals(model)
    sys = _static(gain, [s.name for s in ins], [s.name for s in outs], "modal_skyhook")
    figures = {"zeta_design": zeta, "open_loop_modes_hz": [float(f) for f in model.modes().frequencies_hz]}
    ctrl = Controller(sys, "modal-skyhook", rig.id, ins, outs, dict(figures))
    cl = close_loop(plant, [ctrl])
    cl_p = pole_summary(cl)
    figures["closed_loop_min_damping"] = float(np.min(cl_p.damping))
    return DesignResult(rig.id, ctrl, pole_summary(plant), cl_p, figures)


# -- the adaptive experiment (seed 004 section V) --------------------------------------------------
@dataclass(frozen=True)
class FxLMSScenario:
    """Plants (with the switch sample), reference, disturbance and channel selection."""

    plants: list
    reference: np.ndarray
    disturbance: np.ndarray
    fs: float
    tone_hz: float
    control_on: int
    step_sample: int | None
    channels: tuple[int, ...]


DEFAULT_FLOOR_DIRECTION = (0.3, -0.2, 1.0, 0.5, 0.3, 0.0)  # assumed: a shaker excites all six axes


def fxlms_scenario(
    rig: Rig,
    *,
    fs: float = 2000.0,
    duration_s: float = 8.0,
    tone_hz: float = TONE_HZ,
    tone_amplitude: float = 0.01,
    noise_rms: float = 5e-4,
    channels: tuple[int, ...] = (0, 1, 2, 3, 4, 5),
    mass_step: float | None = 0.2,
    step_s: float | None = None,
    control_on_s: float = 2.0,
    floor_direction=DEFAULT_FLOOR_DIRECTION,
    seed: int = 1,
) -> FxLMSScenario:
    """The seed's experiment on the model.

    ``fs``: 2 kHz by default -- the seed's loop ran asynchronously at ~877 Hz on a 386
    (its DAC could update at 5 kHz); 2 kHz gives 32 samples per period of 62.4 Hz and a
    Nyquist frequency far above the modes (55-78 Hz), with one sample of computation delay.
    Base acceleration: ``tone_amplitude`` (m/s^2) at ``tone_hz`` plus white noise of
    ``noise_rms`` along ``floor_direction``.  Reference: the tone itself (unit amplitude).
    ``channels``: the legs used as actuator / error-sensor pairs (the seed's Fig. 7 is a
    two-channel run).  ``mass_step``: relative payload mass (and inertia) increase at
    ``step_s`` (default: half-way), or None.
    """
    from derivations import cubic_hexapod as ch

    model = rig.derive("kane")
    ch_idx = list(channels)

    def plant(**ov):
        p = fxlms.discretize(ch.acceleration_plant(model, floor_direction, **ov), fs, 6)
        return replace(p, Bu=p.Bu[:, ch_idx], C=p.C[ch_idx], Du=p.Du[np.ix_(ch_idx, ch_idx)], Dd=p.Dd[ch_idx])

    n = int(round(duration_s * fs))
    plants = [(0, plant())]
    step = None
    if mass_step is not None:
        step = int(round((step_s if step_s is not None else duration_s / 2) * fs))
        v = model.values
        s = 1.0 + mass_step
        plants.append((step, plant(m=v["m"] * s, Ixx=v["Ixx"] * s, Iyy=v["Iyy"] * s, Izz=v["Izz"] * s)))
    t = np.arange(n) / fs
    ref = np.sin(2 * np.pi * tone_hz * t)
    rng = np.random.default_rng(seed)
    dist = tone_amplitude * ref + noise_rms * rng.standard_normal(n)
    return FxLMSScenario(plants, ref, dist, fs, tone_hz, int(round(control_on_s * fs)), step, tuple(channels))


def run_fxlms(scenario: FxLMSScenario, *, n_w: int = 8, n_v: int = 128, mu_w: float = 0.003, mu_v: float = 0.1,
              aux_std: float = 0.1, n_h: int = 2, mu_h: float = 0.01, normalized: bool = True, seed: int = 2, on_divergence: str = "raise", **kw) -> fxlms.SimulationResult:
    """Run :func:`avis_design.adaptive.fxlms.simulate` on a scenario (one reference).

    Defaults: the measured small-channel tuning of :mod:`.cubic_hexapod_fxlms` (``TUNING["small"]``:
    a two-tap H filter keeps the residual tone out of V's error; without it the result depends
    on the noise seed).
    """
    k = len(scenario.channels)
    ctrl = fxlms.FxLMS(1, k, k, n_w=n_w, n_v=n_v, mu_w=mu_w, mu_v=mu_v, aux_std=aux_std,
                       n_h=n_h, mu_h=mu_h, normalized=normalized, seed=seed)
    return fxlms.simulate(scenario.plants, ctrl, scenario.reference, scenario.disturbance,
                          control_on=scenario.control_on, on_divergence=on_divergence, **kw)
