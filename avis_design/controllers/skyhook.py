"""Skyhook damping: a force proportional to the payload's absolute velocity.

Modal skyhook: the damping matrix C_sky = M_p Phi diag(2 zeta w_i) Phi^T M_p puts a
relative damping ``zeta`` on every suspension mode of the payload block (M_p, K_p) of
the model (seed 000: "a skyhook damper tuned such that zeta ~ 1").  The force is
u = -B_p^-1 C_sky v with v the payload's absolute velocity.  With accelerometers
(seed 000's sensors) the velocity comes from weak integrators 1/(s + w_wi), which
behave as 1/s above the corner w_wi and keep the DC gain finite (no drift).

numpy/scipy for the eigenproblem; the controller is a python-control StateSpace.
"""

from __future__ import annotations

import control
import numpy as np
import scipy.linalg

from avis_design.controller import Controller, Signal
from avis_design.mechanics.model import MechanicalModel


def skyhook_damping_matrix(M_p: np.ndarray, K_p: np.ndarray, zeta: float) -> np.ndarray:
    """C = M Phi diag(2 zeta w) Phi^T M for mass-normalised modes Phi of (M_p, K_p); N s/m."""
    w2, phi = scipy.linalg.eigh(K_p, M_p)
    if np.any(w2 <= 0):
        raise ValueError("skyhook: the payload block has a non-positive stiffness mode; skyhook needs a suspension")
    return M_p @ phi @ np.diag(2 * zeta * np.sqrt(w2)) @ phi.T @ M_p


def skyhook(
    model: MechanicalModel,
    *,
    axes: tuple[str, ...] | None = None,
    actuators: tuple[str, ...] | None = None,
    zeta: float = 1.0,
    sensor: str = "acceleration",
    weak_integrator_hz: float = 0.5,
) -> Controller:
    """Modal skyhook controller for the payload coordinates ``axes``.

    ``axes`` default: the coordinates driven by the actuators that act on them alone (an
    actuator whose B column has one non-zero entry).  ``sensor``: "velocity"
    (static gain on q_dot, N per m/s) or "acceleration" (q_ddot through weak integrators
    with corner ``weak_integrator_hz``).  Returns a :class:`Controller` whose outputs are
    the actuator forces.
    """
    if not 0 < zeta <= 5:
        raise ValueError(f"skyhook: zeta must be in (0, 5], got {zeta}")
    if sensor not in ("velocity", "acceleration"):
        raise ValueError(f"skyhook: sensor must be 'velocity' or 'acceleration', got {sensor!r}")
    axes = tuple(axes or model.coordinates[: len(model.coordinates) - 1])
    actuators = tuple(actuators or model.inputs[: len(axes)])
    idx = [model.coordinates.index(a) for a in axes]
    act = [model.inputs.index(a) for a in actuators]
    num = model.numeric()
    M_p = num.M[np.ix_(idx, idx)]
    K_p = num.K[np.ix_(idx, idx)]
    B_p = num.B[np.ix_(idx, act)]
    if np.linalg.matrix_rank(B_p) < len(idx):
        raise ValueError(f"skyhook: actuators {actuators} cannot act independently on {axes}")
    C_sky = skyhook_damping_matrix(M_p, K_p, zeta)
    gain = -np.linalg.solve(B_p, C_sky)  # forces per unit velocity
    n = len(idx)
    if sensor == "velocity":
        sys = control.ss(np.zeros((0, 0)), np.zeros((0, n)), np.zeros((n, 0)), gain)
        names = [f"{a}_dot" for a in axes]
        units = [f"{u}/s" for u in (model.coordinate_units[i] for i in idx)]
    else:
        wi = 2 * np.pi * weak_integrator_hz
        sys = control.ss(-wi * np.eye(n), np.eye(n), gain, np.zeros((n, n)))
        names = [f"{a}_ddot" for a in axes]
        units = [f"{u}/s^2" for u in (model.coordinate_units[i] for i in idx)]
    sys = control.ss(sys.A, sys.B, sys.C, sys.D, inputs=names, outputs=list(actuators), name="skyhook")
    return Controller(
        sys=sys, kind="skyhook", rig=model.rig,
        inputs=tuple(Signal(n_, u) for n_, u in zip(names, units)),
        outputs=tuple(Signal(a, model.input_units[model.inputs.index(a)]) for a in actuators),
        figures={"zeta_design": zeta, "sensor": sensor,
                 "weak_integrator_hz": weak_integrator_hz if sensor == "acceleration" else None},
    )
