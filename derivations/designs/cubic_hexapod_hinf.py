"""H-infinity design for ``cubic-hexapod`` (seed 004): the six leg actuators F_1 ... F_6.

Generalized plant (:func:`avis_design.synthesis.plants.avis_plant`):

* w: floor displacement on all six base axes x0 ... psi0 (m, rad; transmissibility) and a
  force disturbance on every leg actuator (compliance), scaled ``force_scale * k_leg``
  (N per unit w; k_leg = mean leg stiffness, so a unit w is ``force_scale`` m of
  equivalent leg elongation);
* z: payload x ... psi weighted 1/``bound`` (|T| and the weighted compliance below
  ``bound``) and every leg force weighted ``makeweight(0.2, 10 w_s, 10) / k_leg``
  (w_s = 2 pi f_1, the lowest suspension mode, ~55 Hz): the effort weight rises by 50x
  above ~10 w_s, so the controller rolls off there and has no poles far above the loop
  bandwidth (its fastest pole is reported as ``controller_fastest_pole_hz``);
* y: the rig's ``MEASUREMENTS`` (v_top_1 ... v_top_6, absolute velocity of each platform
  joint along its leg, m/s) with noise ``noise_m_s * w_s`` per unit.

The shared H-infinity body :func:`avis_design.designs.generic.hinf_design` gives the
controller (gamma recomputed from the closed loop, checked by a frequency sweep); the
closed loop is re-checked with :func:`~avis_design.closed_loop.close_loop`
and the transmissibility / compliance peaks are compared with the passive rig
(0.5-2000 Hz).  ``u = K y``: leg velocities (m/s) -> leg forces (N).
"""

from __future__ import annotations

import numpy as np

from avis_design.controller import Controller, Signal
from avis_design.designs.base import DesignResult, register
from avis_design.designs.generic import HinfSpec, hinf_design, hinf_spec_plant
from avis_design.designs.generic import peaks as generic_peaks
from avis_design.rigs import Rig
from avis_design.synthesis import makeweight


def _legs(model):
    v = model.values
    return float(np.mean([v[f"k_{i}"] for i in range(1, 7)]))


def _f_hz():
    return np.logspace(np.log10(0.5), np.log10(2000.0), 1200)


def _compliance(model) -> dict:
    k_leg = _legs(model)
    return {c: (list(model.inputs), k_leg) for c in model.coordinates}


def hinf_spec(rig: Rig, *, bound: float = 2.0, noise_m_s: float = 1e-3, force_scale: float = 0.1,
              gamma_tol: float = 1e-3, model=None) -> HinfSpec:
    """The ``hinf`` design as a :class:`~avis_design.designs.generic.HinfSpec` (module docstring)."""
    from derivations import cubic_hexapod as ch

    if not (bound > 0 and noise_m_s > 0 and force_scale > 0):
        raise ValueError(f"bound, noise_m_s and force_scale must be positive, got {bound}, {noise_m_s}, {force_scale}")
    model = model or rig.derive("kane")
    k_leg = _legs(model)
    f1 = float(model.modes().frequencies_hz[0])
    ws = 2 * np.pi * f1
    sensors = tuple(ch.MEASUREMENTS)
    return HinfSpec(payload=tuple(model.coordinates), measurements=sensors, controls=tuple(model.inputs),
                    performance_weight=1.0 / bound, effort_weight=makeweight(0.2, 10 * ws, 10.0) * (1.0 / k_leg),
                    floor_weight=1.0, force_weight=force_scale * k_leg, noise_weight=noise_m_s * ws,
                    gamma_tol=gamma_tol, pairs=tuple(zip(model.floor_inputs, model.coordinates)),
                    compliance=_compliance(model), effort_rolloff_hz=10 * f1, f_hz=_f_hz(),
                    inputs=tuple(Signal(s, "m/s", f"absolute velocity of platform joint {s[-1]} along leg {s[-1]}")
                                 for s in sensors),
                    outputs=tuple(Signal(u, "N", f"axial force of leg {u[-1]}") for u in model.inputs),
                    options={"bound": bound, "noise_m_s": noise_m_s, "force_scale": force_scale})


def hinf_plant(rig: Rig, *, bound: float = 2.0, noise_m_s: float = 1e-3, force_scale: float = 0.1, model=None):
    """The generalized plant of the ``hinf`` design (module docstring)."""
    model = model or rig.derive("kane")
    return hinf_spec_plant(model, hinf_spec(rig, bound=bound, noise_m_s=noise_m_s, force_scale=force_scale,
                                            model=model))


def peaks(model, controller: Controller | None, f_hz: np.ndarray | None = None) -> dict:
    """Per payload axis: peak |q_i / q0_i| (transmissibility) and peak over legs of
    |k_leg q_i / F_j| (leg-force compliance, normalised), 0.5-2000 Hz."""
    return generic_peaks(model, controller, _f_hz() if f_hz is None else f_hz,
                         pairs=list(zip(model.floor_inputs, model.coordinates)), compliance=_compliance(model))


@register("cubic-hexapod", "hinf")
def hexapod_hinf(rig: Rig, *, bound: float = 2.0, noise_m_s: float = 1e-3, force_scale: float = 0.1,
                 gamma_tol: float = 1e-3) -> DesignResult:
    """H-infinity leg controller: |T| and weighted compliance below ``bound``, rolled-off effort."""
    model = rig.derive("kane")
    spec = hinf_spec(rig, bound=bound, noise_m_s=noise_m_s, force_scale=force_scale, gamma_tol=gamma_tol,
                     model=model)
    return hinf_design(rig, model, spec)
