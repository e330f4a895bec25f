"""Ready designs for ``tcn25`` (seed 001): modal-decoupled velocity feedback, and H-infinity.

* ``pid``: seed 001's recommendation (:mod:`derivations.designs.modal`) -- modal decoupling (mass-normalised modes of the
  6-DOF payload), then one SISO loop per mode: velocity feedback (a P term on the modal
  velocity from the six geophones, i.e. skyhook damping) with the gain
  ``kp_i = 2 (zeta - zeta_i) w_i`` that puts the modal damping at ``zeta`` (exact up to the
  residual, non-proportional damping coupling, ~5 %).
  :mod:`avis_design.controllers.decoupling`.
* ``hinf``: generalized plant from :func:`avis_design.synthesis.plants.avis_plant`
  (floor displacement on all six floor axes -> weighted payload displacement, control
  effort on the eight motors, geophone noise), a configuration of the shared H-infinity
  body :func:`avis_design.designs.generic.hinf_design` (gamma iteration, the norm
  recomputed by the Hamiltonian iteration and a frequency sweep, margins, peaks).

Both controllers map the six geophone signals (velocity-calibrated, m/s; rig outputs
``sy1 ... sz3``) to the eight motor drive signals (V; ``ay1 ... az4``), ``u = K y``.
The closed loop is checked independently (poles of :func:`close_loop`) and the
transmissibility floor -> payload is compared with the passive rig per axis.
"""

from __future__ import annotations

import numpy as np

from avis_design.designs.base import DesignResult, register
from avis_design.designs.generic import HinfSpec, hinf_design, hinf_spec_plant, static_compliance_scales
from derivations.designs.modal import modal_velocity_design
from avis_design.rigs import Rig
from avis_design.synthesis import makeweight


@register("tcn25", "pid")
def tcn25_pid(rig: Rig, *, zeta: float = 0.7) -> DesignResult:
    """Modal decoupling + per-mode velocity feedback (geophones -> motors), target damping ``zeta``."""
    return modal_velocity_design(rig, [s.name for s in rig.derive("kane").sensors], zeta=zeta)


def hinf_spec(rig: Rig, *, transmissibility_bound: float = 2.0, effort_scale_v_per_m: float = 2e4,
              noise_m_s: float = 1e-3, gamma_tol: float = 1e-3, model=None) -> HinfSpec:
    """The ``hinf`` design as a :class:`~avis_design.designs.generic.HinfSpec` (see :func:`tcn25_hinf`)."""
    if not (transmissibility_bound > 0 and effort_scale_v_per_m > 0 and noise_m_s > 0):
        raise ValueError("transmissibility_bound, effort_scale_v_per_m and noise_m_s must be positive")
    model = model or rig.derive("kane")
    ws = 2 * np.pi * 2.5
    geophones = tuple(s.name for s in model.sensors)
    return HinfSpec(payload=tuple(model.coordinates), measurements=geophones, controls=tuple(model.inputs),
                    performance_weight=1.0 / transmissibility_bound,
                    effort_weight=makeweight(0.2, 10 * ws, 10.0) * (1.0 / effort_scale_v_per_m),
                    floor_weight=1.0, noise_weight=noise_m_s * ws, gamma_tol=gamma_tol,
                    pairs=tuple(zip(model.floor_inputs, model.coordinates)),
                    compliance=static_compliance_scales(model, model.inputs), effort_rolloff_hz=10 * ws / (2 * np.pi),
                    f_hz=np.logspace(-1, 2, 600),
                    options={"transmissibility_bound": transmissibility_bound,
                             "effort_scale_v_per_m": effort_scale_v_per_m, "noise_m_s": noise_m_s})


def hinf_plant(rig: Rig, *, transmissibility_bound: float = 2.0, effort_scale_v_per_m: float = 2e4,
               noise_m_s: float = 1e-3):
    """The generalized plant of the ``hinf`` design (a :class:`GeneralizedPlant`); see there."""
    model = rig.derive("kane")
    return hinf_spec_plant(model, hinf_spec(rig, transmissibility_bound=transmissibility_bound,
                                            effort_scale_v_per_m=effort_scale_v_per_m, noise_m_s=noise_m_s,
                                            model=model))


@register("tcn25", "hinf")
def tcn25_hinf(rig: Rig, *, transmissibility_bound: float = 2.0, effort_scale_v_per_m: float = 2e4,
               noise_m_s: float = 1e-3, gamma_tol: float = 1e-3) -> DesignResult:
    """H-infinity: |T| below ``transmissibility_bound`` on every axis (performance weight
    1/bound on the payload displacement per unit floor displacement), control effort
    weighted ``makeweight(0.2, 10 w_s, 10) / effort_scale`` (V per m of floor motion,
    w_s = 2 pi 2.5 Hz the vertical suspension mode), geophone noise ``noise_m_s * w_s``
    (m/s per unit); the shared body :func:`~avis_design.designs.generic.hinf_design`."""
    model = rig.derive("kane")
    spec = hinf_spec(rig, transmissibility_bound=transmissibility_bound, effort_scale_v_per_m=effort_scale_v_per_m,
                     noise_m_s=noise_m_s, gamma_tol=gamma_tol, model=model)
    return hinf_design(rig, model, spec)
