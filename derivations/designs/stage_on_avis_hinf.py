"""H-infinity design for ``stage-on-avis`` (seed 000): the AVIS actuators F_x, F_z, M.

Generalized plant (:func:`avis_design.synthesis.plants.avis_plant`):
* w: floor displacement x0, z0, theta0 (m, rad; transmissibility), force disturbances
  on F_x, F_z, M (compliance) and the stage force F_a (its reaction force), each force
  scaled by the suspension stiffness of its axis, ``k_ii`` (N per unit w, so that
  ``k C`` is the normalised compliance, 1 at DC), F_a by ``0.01 k_x``;
* z: payload x1, z1, theta weighted 1/``bound`` (|T|, |k C| below ``bound``) and the
  three forces weighted ``makeweight(0.2, 10 w_s, 10, order=effort_order) / k_ii``
  (w_s = 2 pi 24 Hz; second order by default: |K S| must fall as 1/f^2 between ~240 Hz
  and the weight's poles at 765 Hz);
* y: absolute payload velocities x1_dot, z1_dot, theta_dot (m/s, rad/s; the skyhook
  design's velocity signals) with noise ``noise w_s`` per unit (noise = 2e-2).
The shared H-infinity body :func:`avis_design.designs.generic.hinf_design` gives gamma_opt
(bisection, verified) and then the central controller at ``gamma_relax * gamma_opt``
(default 1.1; its norm recomputed independently again, ``gamma``, and checked by a frequency
sweep): the near-optimal central controller is needlessly high-gain.  The closed loop is
re-checked with :func:`~avis_design.closed_loop.close_loop`.
The controller maps the three velocities to F_x, F_z, M (N, N, N m), ``u = K y``.

Weighting.  The sensor-noise weight is 2e-2, not smaller: the fast controller poles belong to
the estimator and are set by the sensor noise (at 1e-3 they sit at 1.7 and 7.0 kHz and do not
move with the effort weight or gamma); at 2e-2 they are at 1.2 kHz, with the loop's own
dynamics ending at the 108 Hz closed-loop poles and the effort weight's poles at 765 Hz.
Robustness is judged by the unit-invariant simultaneous disk margin
(:func:`avis_design.margins.disk_margin_multiloop`), 0.60 (loop at a time 0.69-0.96), not by
sigma_min(I + L) at the plant input, which mixes N and N m (k_theta/k_x ~ 4e-3).  Peak |T|
0.74 / 0.74 / 0.59, peak |k C| 0.52 / 0.74 / 0.59 for x1 / z1 / theta; gamma 3.31 at
gamma_opt 3.05 (tests/test_designs_hinf.py).

Library use: python-control (interconnection, containers); synthesis and norms are ours
(:mod:`avis_design.synthesis`).
"""

from __future__ import annotations

import numpy as np

from avis_design.controller import Controller, Signal
from avis_design.designs.base import DesignResult, register
from avis_design.designs.generic import HinfSpec, hinf_design, hinf_spec_plant
from avis_design.designs.generic import peaks as generic_peaks
from avis_design.rigs import Rig
from avis_design.synthesis import makeweight

AXES = ("x1", "z1", "theta")
ACTUATORS = ("F_x", "F_z", "M")
SENSORS = ("x1_dot", "z1_dot", "theta_dot")
PAIRS = (("x0", "x1"), ("z0", "z1"), ("theta0", "theta"))


def _f_hz():
    return np.logspace(np.log10(0.5), np.log10(500), 800)


def _compliance(model) -> dict:
    num = model.numeric()
    return {c: ([a], float(num.K[model.coordinates.index(c), model.coordinates.index(c)]))
            for a, c in zip(ACTUATORS, AXES)}


def peaks(model, controller: Controller | None, f_hz: np.ndarray | None = None) -> dict:
    """Peak transmissibility |q/q0| and normalised compliance |k_ii q/F| per axis (0.5-500 Hz)."""
    return generic_peaks(model, controller, _f_hz() if f_hz is None else f_hz, pairs=PAIRS,
                         compliance=_compliance(model))


def hinf_spec(rig: Rig, *, bound: float = 2.0, noise: float = 2e-2, effort_order: int = 2, gamma_relax: float = 1.1,
              gamma_tol: float = 1e-3, model=None) -> HinfSpec:
    """The ``hinf`` design as a :class:`~avis_design.designs.generic.HinfSpec` (module docstring)."""
    if not bound > 0 or not noise > 0:
        raise ValueError(f"bound and noise must be positive, got bound={bound}, noise={noise}")
    if effort_order not in (1, 2, 3):
        raise ValueError(f"effort_order must be 1, 2 or 3, got {effort_order!r}")
    model = model or rig.derive("kane")
    num = model.numeric()
    k = {c: float(num.K[model.coordinates.index(c), model.coordinates.index(c)]) for c in AXES}
    ws = 2 * np.pi * 24.0
    force = {a: k[c] for a, c in zip(ACTUATORS, AXES)} | {"F_a": 0.01 * k["x1"]}
    effort = makeweight(0.2, 10 * ws, 10.0, order=effort_order)
    units = [model.output_unit(s) for s in SENSORS]
    return HinfSpec(payload=AXES, measurements=SENSORS, controls=ACTUATORS, performance_weight=1.0 / bound,
                    effort_weight={a: effort * (1.0 / k[c]) for a, c in zip(ACTUATORS, AXES)},
                    floor_weight=1.0, force_weight=force, noise_weight=noise * ws, gamma_relax=gamma_relax,
                    gamma_tol=gamma_tol, pairs=PAIRS, compliance=_compliance(model),
                    effort_rolloff_hz=10 * ws / (2 * np.pi), f_hz=_f_hz(),
                    inputs=tuple(Signal(s, u) for s, u in zip(SENSORS, units)),
                    options={"bound": bound, "noise": noise, "effort_order": effort_order})


def hinf_plant(rig: Rig, *, bound: float = 2.0, noise: float = 2e-2, effort_order: int = 2):
    """The generalized plant of the ``hinf`` design (module docstring)."""
    model = rig.derive("kane")
    return hinf_spec_plant(model, hinf_spec(rig, bound=bound, noise=noise, effort_order=effort_order, model=model))


@register("stage-on-avis", "hinf")
def stage_hinf(rig: Rig, *, bound: float = 2.0, noise: float = 2e-2, effort_order: int = 2,
               gamma_relax: float = 1.1, gamma_tol: float = 1e-3) -> DesignResult:
    """H-infinity AVIS controller: |T| and |k C| below ``bound`` with bounded effort."""
    if not gamma_relax >= 1.0:
        raise ValueError(f"gamma_relax must be >= 1 (a factor on gamma_opt), got {gamma_relax!r}")
    model = rig.derive("kane")
    spec = hinf_spec(rig, bound=bound, noise=noise, effort_order=effort_order, gamma_relax=gamma_relax,
                     gamma_tol=gamma_tol, model=model)
    return hinf_design(rig, model, spec)
