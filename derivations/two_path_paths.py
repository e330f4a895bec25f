"""Seed 003 (rigs ``two-path``, ``two-path-symmetric``): insertion losses, control forces,
transitional values and the viscous time-domain model, over one small API.

Liette, Dreyer & Singh, JSV 333 (2014) 2369-2385.  The maths lives in
:mod:`derivations.two_path_analysis` (phase-matched control, eqs. 18-25; transitional
values, Sec. 6) and :mod:`derivations.two_path` (model, complex stiffness, eq. 6); this
module only selects, names and combines (rig-specific, so it lives next to the rig's
derivation; moved from ``avis_design.paths``):

* :func:`insertion_loss` -- L1 and L2 (dB) of the phase-matched control forces (eq. 23);
* :func:`control_forces` -- F3, F4 (eq. 23), phi3, phi4 (eqs. 18-19);
* :func:`transitional_value` -- where a feature of L2 disappears (Sec. 6);
* :func:`viscous_model`, :func:`simulate_viscous` -- the Kelvin-Voigt equivalent of
  eq. (6), c = eta k / omega at a design frequency, as a
  :class:`~avis_design.mechanics.MechanicalModel` and simulated with python-control.

L1 (seed Sec. 7, Table 3)
-------------------------
L1 is the insertion loss of the left source-mount motion xi_1 = xi_m1_g1 (the seed's
a_z1 = xi_1''), L1 = 20 log10(|xi_1 before| / |xi_1 after|), the analogue of eq. (25)
for xi_1.  The phase-matched forces (22)-(23) cancel xi_1 *exactly* (eq. 20), so in the
model L1 is infinite: :func:`insertion_loss` returns ``inf`` where the residual is at
rounding level (below ``CANCELLED_RTOL`` times the size of the terms that cancel).  The
seed's "predicted 40 dB" of Table 3 is the noise floor of its time-domain simulation
("band-limited white noise is added", level not printed), not a property of the model;
``noise_rms`` (m) adds such a floor to both the before and the after RMS,
L = 20 log10(Psi_b / Psi_a) with Psi = sqrt(|Xi|^2 / 2 + noise_rms^2) (Sec. 7), which
also applies to L2.

Rig arguments
-------------
Every function takes ``rig`` as a rig id (``"two-path"``), a loaded
:class:`~avis_design.rigs.Rig`, or a two-path :class:`~avis_design.mechanics.MechanicalModel`
holding values (``rig.derive()``); ``overrides`` are rig parameters in SI
(``eta_m3=0.5, eta_m4=0.5``, ``d=0.041``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Callable, Mapping

import control
import numpy as np
import sympy as sp

from avis_design import rigs
from avis_design.mechanics.model import MechanicalModel
from derivations import two_path as _d
from derivations import two_path_analysis as _tp

#: A residual |xi_1 after| below this fraction of |Xi11| + |H13 F3| + |H14 F4| is a
#: cancellation to rounding: L1 = inf.
CANCELLED_RTOL = 1e-9

#: The source-mount motions of the seed: xi_1 = xi_m1_g1, xi_2 = xi_m2_g1 (Sec. 5).
XI_1, XI_2 = "xi_m1_g1", "xi_m2_g1"


def model(rig, method: str = "newton") -> MechanicalModel:
    """The two-path model with values: from a rig id, a :class:`~avis_design.rigs.Rig` or a model."""
    if isinstance(rig, MechanicalModel):
        if not rig.values:
            raise ValueError("the model holds no parameter values: use rigs.load(...).derive()")
        return rig
    r = rigs.load(rig) if isinstance(rig, str) else rig
    if r.derivation != _d.__name__:
        raise ValueError(f"rig '{r.id}' is not a two-path rig (derivation {r.derivation}, expected {_d.__name__})")
    return r.derive(method)


def _grid(f_hz) -> np.ndarray:
    f = np.atleast_1d(np.asarray(f_hz, dtype=float))
    if f.ndim != 1 or not np.all(f > 0):
        raise ValueError("f_hz must be positive frequencies (Hz), a scalar or a 1-D array")
    return f


# --- frequency domain: eqs. (18)-(25) ----------------------------------------------------------
def control_forces(rig, f_hz, W: float = 1.0, **overrides: float) -> dict[str, np.ndarray]:
    """Phase-matched control forces for a disturbance amplitude ``W`` (N) on ``f_hz``.

    Returns arrays (one value per frequency): ``F3``, ``F4`` (N, eq. 23; real, a negative
    amplitude is a phase of pi), ``phi3``, ``phi4`` (rad, eqs. 18-19), the complex
    amplitudes ``f3`` = F3 e^{i phi3}, ``f4`` (eq. 8-9), and ``denominator``
    |H13||H24| - |H14||H23| of eq. (23) (zero crossings: the L2 valleys).
    """
    c = _tp.phase_matched_control(model(rig), _grid(f_hz), W=W, **overrides)
    return {"f_hz": c.f_hz, "F3": c.F3, "F4": c.F4, "phi3": c.phi3, "phi4": c.phi4,
            "f3": c.f3, "f4": c.f4, "denominator": c.denominator}


def _loss(before: np.ndarray, after: np.ndarray, scale: np.ndarray, noise_rms: float) -> np.ndarray:
    if noise_rms:
        psi_b = np.sqrt(np.abs(before) ** 2 / 2 + noise_rms ** 2)
        psi_a = np.sqrt(np.abs(after) ** 2 / 2 + noise_rms ** 2)
        return 20 * np.log10(psi_b / psi_a)
    cancelled = np.abs(after) <= CANCELLED_RTOL * scale
    with np.errstate(divide="ignore"):
        out = 20 * np.log10(np.abs(before) / np.abs(after))
    return np.where(cancelled, np.inf, out)


def insertion_loss(rig, f_hz, W: float = 1.0, noise_rms: float = 0.0, **overrides: float) -> dict[str, np.ndarray]:
    """L1 and L2 (dB) of the phase-matched control (eqs. 18-25) on ``f_hz``.

    ``L2`` is eq. (25) (of :func:`derivations.two_path_analysis.phase_matched_control`), ``L1``
    the same for xi_1 (``inf`` where cancelled to rounding, see the module docstring);
    also ``chi1``, ``chi2`` (eq. 24: after / before) and the complex amplitudes
    ``xi1_before``, ``xi1_after``, ``xi2_before``, ``xi2_after`` (m).  ``noise_rms`` (m):
    a noise floor added to both RMS values (seed Sec. 7).
    """
    if noise_rms < 0:
        raise ValueError(f"noise_rms must be >= 0, got {noise_rms}")
    c = _tp.phase_matched_control(model(rig), _grid(f_hz), W=W, **overrides)
    scale1 = np.abs(c.Xi11) + np.abs(c.H13 * c.f3) + np.abs(c.H14 * c.f4)
    scale2 = np.abs(c.Xi21) + np.abs(c.H23 * c.f3) + np.abs(c.H24 * c.f4)
    L2 = c.L2 if not noise_rms else _loss(c.Xi21, c.xi2_after, scale2, noise_rms)
    return {"f_hz": c.f_hz, "L1": _loss(c.Xi11, c.xi1_after, scale1, noise_rms), "L2": L2,
            "chi1": np.abs(c.xi1_after) / np.abs(c.Xi11), "chi2": c.chi2,
            "xi1_before": c.Xi11, "xi1_after": c.xi1_after, "xi2_before": c.Xi21, "xi2_after": c.xi2_after}


# --- transitional values (Sec. 6) ------------------------------------------------------------
@dataclass(frozen=True)
class Feature:
    """A feature of L2 that disappears at a transitional parameter value (seed Sec. 6)."""

    name: str
    description: str
    solver: Callable
    seed_value: float  # as printed in seed Sec. 6 (for comparison only)
    seed_f_hz: float


FEATURES: dict[str, Feature] = {
    "second_peak": Feature("second_peak", "(eta_m3)_t = (eta_m4)_t: the zero of det(kappa') H'_23 reaches the "
                           "real axis (eqs. 28-29, Sec. 6.1)", _tp.second_peak_transition, 0.6803, 300.71),
    "first_peak": Feature("first_peak", "(eta_m3)_t = (eta_m4)_t: the zero of det(kappa') (H'_11 + d H'_15) "
                          "reaches the real axis (eq. 32, Sec. 6.2)", _tp.first_peak_transition, 1.468, 200.8),
    "first_peak_moment_arm": Feature("first_peak_moment_arm", "normalised moment arm d_t = d / l_s for the first "
                                     "peak (Sec. 6.2)", _tp.moment_arm_transition, 0.410, 173.9),
    "valleys": Feature("valleys", "(eta_m3)_t = (eta_m4)_t above which the denominator of eq. (23) no longer "
                       "crosses zero: both valleys vanish (Sec. 6.3)", _tp.valley_transition, 0.434, 104.1),
}


def transitional_value(rig, feature: str, guess: tuple[float, float] | None = None,
                       **overrides: float) -> _tp.Transition:
    """Parameter value and frequency where ``feature`` of L2 disappears (seed Sec. 6).

    ``feature``: one of :data:`FEATURES` (``second_peak``, ``first_peak``,
    ``first_peak_moment_arm``, ``valleys``).  ``guess``: (value, f_hz) starting point for
    the peak features (default: the solver's), or the (low, high) loss-factor bracket for
    ``valleys``.  The seed's values are for ``two-path-symmetric``.
    """
    if feature not in FEATURES:
        raise ValueError(f"unknown L2 feature '{feature}'; choose from {sorted(FEATURES)}")
    solver = FEATURES[feature].solver
    kwargs = {}
    if guess is not None:
        kwargs["bracket" if feature == "valleys" else "guess"] = tuple(guess)
    return solver(model(rig), **kwargs, **overrides)


# --- time domain: viscous equivalent, eq. (6) ----------------------------------------------------
def viscous_model(rig, f_hz_design: float) -> MechanicalModel:
    """The two-path model with Kelvin-Voigt damping D = H / omega_d (eq. 6, c = eta k / omega_d).

    H is the symbolic loss matrix (:func:`derivations.two_path.loss_matrix`), so D is a
    matrix in the parameters (the loss factors included) and overrides still apply.  At
    f = f_hz_design, K + i omega D = K + i H: the viscous and structural models coincide.
    """
    base = model(rig)
    omega_d = 2 * np.pi * float(f_hz_design)
    if not omega_d > 0:
        raise ValueError(f"viscous equivalent needs a positive design frequency, got {f_hz_design} Hz")
    D = _d.loss_matrix(base) / sp.Float(omega_d, 17)
    return dataclasses.replace(base, D=D, method=f"{base.method}+viscous@{float(f_hz_design):g}Hz",
                               notes=base.notes + (f"eq. (6): D = H / omega at {float(f_hz_design):g} Hz",))


@dataclass(frozen=True)
class Simulation:
    """Outputs of :func:`simulate_viscous`: ``y[name]`` over ``t`` (s)."""

    t: np.ndarray
    y: dict[str, np.ndarray]
    inputs: dict[str, np.ndarray]
    f_hz_design: float

    def steady_amplitude(self, name: str, f_hz: float, periods: int = 10) -> complex:
        """Complex amplitude X of y = Re(X e^{i omega t}) fitted over the last ``periods`` periods."""
        T = periods / f_hz
        sel = self.t >= self.t[-1] - T
        if sel.sum() < 8 or self.t[-1] - self.t[0] < T:
            raise ValueError(f"simulation shorter than {periods} periods of {f_hz} Hz")
        w = 2 * np.pi * f_hz
        A = np.column_stack([np.cos(w * self.t[sel]), -np.sin(w * self.t[sel])])
        (a, b), *_ = np.linalg.lstsq(A, self.y[name][sel], rcond=None)
        return complex(a, b)

    def rms(self, name: str, periods: int = 10, f_hz: float | None = None) -> float:
        """RMS of ``y[name]`` over the last ``periods`` periods of ``f_hz`` (default: design f)."""
        f = f_hz or self.f_hz_design
        sel = self.t >= self.t[-1] - periods / f
        return float(np.sqrt(np.mean(self.y[name][sel] ** 2)))


def simulate_viscous(rig, f_hz_design: float, t, force, outputs=(XI_1, XI_2, "xi_m2_g2"),
                     **overrides: float) -> Simulation:
    """Time response of the viscous equivalent (eq. 6) at ``f_hz_design``, from rest.

    ``force``: a mapping input name (``w_1``, ``f_3``, ``f_4``, N) -> samples on ``t``
    (missing inputs are zero), or an array of shape (3, len(t)) in that order.
    ``outputs``: names of :meth:`MechanicalModel.output_names` (default the three
    mount-point motions the seed measures, m).  python-control ``forced_response``
    (linear interpolation of the input between samples).
    """
    vm = viscous_model(rig, f_hz_design)
    t = np.asarray(t, dtype=float)
    if isinstance(force, Mapping):
        unknown = [k for k in force if k not in vm.inputs]
        if unknown:
            raise ValueError(f"unknown inputs {unknown}; the model has {list(vm.inputs)}")
        U = np.vstack([np.broadcast_to(np.asarray(force.get(k, 0.0), dtype=float), t.shape) for k in vm.inputs])
    else:
        U = np.asarray(force, dtype=float)
        if U.shape != (len(vm.inputs), t.size):
            raise ValueError(f"force must have shape ({len(vm.inputs)}, {t.size}), got {U.shape}")
    sys_ = vm.to_statespace(outputs=list(outputs), floor=None, **overrides)
    res = control.forced_response(sys_, T=t, U=U)
    Y = np.atleast_2d(res.outputs)
    return Simulation(t, {name: Y[i] for i, name in enumerate(outputs)},
                      dict(zip(vm.inputs, U)), float(f_hz_design))


def harmonic_forces(rig, f_hz: float, t, W: float = 1.0, controlled: bool = True,
                    **overrides: float) -> dict[str, np.ndarray]:
    """w_1 = W cos(omega t) and (if ``controlled``) the phase-matched f_3, f_4 at ``f_hz``:
    f_n = F_n cos(omega t + phi_n), i.e. Re of the complex amplitudes of eqs. (7)-(9)."""
    t = np.asarray(t, dtype=float)
    w = 2 * np.pi * float(f_hz)
    out = {"w_1": W * np.cos(w * t)}
    if controlled:
        c = control_forces(rig, [f_hz], W=W, **overrides)
        out["f_3"] = c["F3"][0] * np.cos(w * t + c["phi3"][0])
        out["f_4"] = c["F4"][0] * np.cos(w * t + c["phi4"][0])
    return out


def frf(rig, f_hz, output: str = XI_1, **overrides: float) -> np.ndarray:
    """Complex-stiffness FRF from w_1 (at its moment arm d) to a mount coordinate (m/N).

    ``output``: a name of :data:`derivations.two_path.MOUNT_COORDINATES`; the response
    is (H'_{i1} + d H'_{i5}) (Sec. 5).
    """
    if output not in _d.MOUNT_COORDINATES:
        raise ValueError(f"unknown mount coordinate '{output}'; choose from {_d.MOUNT_COORDINATES}")
    m = model(rig)
    i = _d.MOUNT_COORDINATES.index(output)
    H = _tp.mount_compliance(m, _grid(f_hz), **overrides)
    dd = float({**m.values, **overrides}["d"])
    return H[:, i, 0] + dd * H[:, i, 4]
