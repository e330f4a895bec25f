"""Filtered-error adaptive feedforward (FeAF) for ``stage-on-avis`` (seed 000 eqs. 18-28).

Discrete time, sample time T = 1/fs.  Two feedforward laws, both linear in the weights,
adapted simultaneously (seed: "the two update laws of eqs. 22 and 26 can be applied
simultaneously"):

* AVIS (eqs. 18-22): u_ff,i(k) = W Psi(k), W (3 x n_psi) a full matrix (eq. 21: one copy of
  the basis per actuator, so cross terms/rotations are learnt too).
* Stage (eqs. 25-26): u_ff,a(k) = w_a^T Psi_a(k), w_a = [m_a, d_a, k_a].

Sign convention: the seed writes u = -Psi w; here u = +Psi w (the minus is in the weights),
so the initial weights are the model's feedforward gains (eqs. 10, 11, 14) directly.

Basis functions (built from the model, :func:`build_basis`)
----------------------------------------------------------
* floor velocity / position estimates from the *measured* floor acceleration by discrete
  (Tustin) weak integrators 1/(s + w_wi) and 1/(s + w_wi)^2 (eq. 17) -- included when
  D0 (resp. K0) has a non-zero payload row;
* reference terms r'', r', r: every derivative order with a non-zero entry in the exact
  stage feedforward F = G2 r'' + G1 r' + G0 r (:func:`~avis_design.controllers.stage_feedforward`).
  The print's AVIS basis has r'' and r only (eq. 20); the stage row holds d_a r', whose
  reaction reaches the payload, and r' also absorbs the half-sample offset of the guide
  spring under zero-order hold, so it is kept (an extension, documented).
* The reference is known ahead (a design choice, seed below eq. 20), so its basis terms
  are the *averages over the hold interval* [t_k, t_k + T] (exact for r'', r' from r', r),
  not the values at t_k: a zero-order-held force with the interval-average acceleration
  transfers exactly the right momentum, removing the ZOH half-sample delay that no weight
  could represent.

Filtered error (eqs. 23-24, 27-28)
----------------------------------
The process sensitivity PS of a loop (feedforward force -> measurement, feedback closed)
is inverted so that the error is mapped back to the actuator input, where it is linear in
the weights without dynamics: eps = PS^-1 y = u_ff + d (d the equivalent disturbance).
With positive feedback u_fb = C y, PS^-1 = P^-1 - C, and C y is the feedback controller's
own output, so we realise eps = P^-1 y - u_fb (P the plant with the *other* loop closed):

* AVIS: y = payload accelerations (relative degree 0: P^-1 is proper), but P^-1 holds
  two integrators per axis (F = M a + D v + K x).  Weak integration (eq. 17) makes it
  stable: G~ = (s + w)^2 P_x, realised exactly as the outputs a + 2 w v + w^2 x of the
  nominal plant (stage PID closed), is inverted (D invertible); G~^-1 a = W(s) P^-1 a with
  W = s^2/(s + w)^2 ~ 1 above the corner.  eps_i = G~^-1 a1 - W u_sky.
* Stage: y = delta_x (relative degree 2), PS_a = P_a/(1 + C P_a) (eq. 28).  With the
  error e = r - delta_x, PS_a^-1 e = P_a^-1 e + u_pid; the improper P_a^-1 is low-passed:
  G~_a = (s + w_L)^2 P_a (outputs delta'' + 2 w_L delta' + w_L^2 delta, skyhook closed)
  inverted, eps_a = w_L^2 G~_a^-1 e + L u_pid, L = w_L^2/(s + w_L)^2.
  (Inverting the closed loop PS_a directly would put the PID integrator's pole z = 1 in
  the filter; the split form avoids it.)
* The same filter (W or L) is applied to the regressors (filtered regressor), so that
  eps ~ H(Psi) (w - w*) with one common H: the gradient is exact up to the model error.
* All models are discretised consistently with the simulation: plant ZOH, feedback
  controllers Tustin; the inverses are built in discrete time.  Accelerometer samples are
  interval averages (v(t_k) - v(t_{k-1}))/T (:func:`sampled_sensors`), so the discrete
  W and L have closed forms (:func:`weak_double_filter`) and the nominal map
  u_ff -> eps equals z^-1 W (AVIS) and -z^-1 L (stage) to 1e-4 (test).  The measurements
  are strictly proper, hence eps(k) holds u(k-1): the update pairs eps(k) with Psi(k-1).
* Two corners: ``weak_integrator_hz`` (default 0.03 Hz) for the floor basis,
  ``error_corner_hz`` (default 5 Hz) for the W filter of S^-1.  W = s^2/(s + w)^2 filters
  both the error and the regressors, so |W|^2 is the frequency weighting of what FeAF
  minimises: with the corner at 5 Hz the weighting leaves out the band below the reference
  fundamental and the floor shakers, where the weakly integrated sensor noise drifts and
  the weak integrators' basis error (~ w_wi / omega) is largest; the low weak-integrator
  corner then makes the basis exact further down.  Measured (NLMS mu = 0.02, 8 s, noise
  seeds 0 and 1; median theta'' PSD over the output-noise PSD on 10-100 Hz / amplitude
  attenuation at 5 Hz): corners (0.1, 1) Hz 80-120x / 2e3-3.4e3; (0.1, 5) 49-61x;
  (0.05, 5) 13-18x; (0.03, 5) 6-8x / 2.4e3-9e3; (0.01, 5) 2.7-2.8x / 3e3-5.5e3.  The price
  of a low weak-integrator corner is drift (:func:`weak_integrator_drift`): the position
  estimate's RMS error from the floor sensors' noise, which the payload follows
  quasi-statically, 0.7 / 4.3 / 22 um at 0.1 / 0.03 / 0.01 Hz for 1e-6 m/s^2/sqrt(Hz).
  With one slow corner for both (0.1 Hz) the NLMS loop has to be slower than the W filter's
  memory (1.6 s) or it goes unstable on the low-frequency content of the weakly integrated
  accelerometer noise (measured).

Gain laws Gamma(k) (eq. 22 "NLMS, RLS and Kalman filtering")
-----------------------------------------------------------
The basis is scaled to unit RMS (over the first ``scale_window_s``) before adaptation.
* ``nlms``: W <- W - mu eps psi^T / (delta + psi^T psi), per actuator row over its adapted
  basis functions, delta = the number of them (their expected power after scaling; an
  unregularised step explodes when |psi| passes near zero).  Theory (exact model): stable
  for 0 < mu < 2.  Verified here with the seed-test mismatch and noise (modified error):
  mu = 0.002-1.9 bounded (tests: 0.02, 0.3, 1.5); mu = 2.5 and 4 diverge and are caught.
  Floor weights adapt only where the model couples them (:func:`structure_mask`,
  ``structure="model"``); ``"full"`` is eq. (21) literally.
* ``rls``: exponentially weighted RLS with forgetting ``lam``, one covariance per actuator row,
  trace bounded by its initial value ``p0 n`` (anti-windup guard).
* ``kalman`` with ``q`` = 1e-5, ``r`` = 1 (scaled units) behaves like NLMS mu ~ 0.02.

Modified filtered error (``modified=True``, default): eps(k) reflects the weights of the
past (through H = W or L and the one-sample delay), so a large step corrects the same error
again on the next samples.  We add H(Psi) w(k) - H(u_ff) (the filter run on the
feedforward actually sent): the error as if the current weights had always been used
(the modified filtered-x idea of Bjarnason).  Measured (NLMS, seed-test mismatch, 2 s):
plain FeAF is stable for mu = 0.5 and diverges for mu >= 1.0; the modified error is stable
up to mu = 1.9 and diverges at 2.5, i.e. it restores the theoretical NLMS range (0, 2).
At the working steps (mu ~ 0.02) both reach the same attenuation.  The first
``warmup_s`` (0.4 s) are not adapted on: the loops start from rest with the reference at
-1 mm, and RLS (large initial gain) adapting on that transient ended with biased stage
weights (measured k_a 155 instead of 148 N/m).
* ``kalman``: weights as a random walk (covariance ``q`` per sample) observed through
  eps = psi^T (w - w*) + v, var(v) = ``r``.

Divergence: when any weight or filtered error is not finite, or the weight change from
the initial weights exceeds ``divergence_factor`` times the initial weight norm (+1 in
scaled units), the run stops: :class:`FeAFDiverged` is raised (``on_divergence="raise"``)
or the result carries ``diverged=True`` and ``stopped_at`` (``"stop"``); no NaN is
returned in either case.

Evaluation (:func:`evaluate`): with frozen weights the loop is LTI and the reference is
periodic, so the steady-state harmonic content of theta'' is computed *exactly* from the
discrete frequency responses (no noise, no transients): passive (AVIS controllers off,
stage feedforward converged and PID on, seed Fig. 8 'passive') vs active (skyhook + the
converged AVIS feedforward).  The noisy PSDs (Welch) and the output-noise limit (the
response of the measurement to the sensor noises alone = the part uncorrelated with a0 and
r) are simulated separately.

Seed Table 1 is a ratio of PSD peak heights (Fig. 8, "the attenuation of the peak height"),
so a *power* ratio: :func:`noisy_spectra` measures it the same way (:func:`psd_peak_attenuation`,
Welch, 1 Hz bins) and :func:`table1` sets it next to the exact amplitude ratio of
:func:`evaluate` and the seed.  Measured (``design stage-on-avis --controller feaf``: NLMS, 8 s,
weights averaged over the last 4 s, 8 s record; noise seeds 0-5): PSD peak ratios 3.1e5-9.7e5 /
5.4e8-1.7e9 / 1.2e8-2.4e8 / 9.5e6-1.5e7 at 5/15/25/35 Hz against the seed's 45 / 1.3e5 /
2.4e6 / 1.0e4 -- above every entry, by 50x at least (25 Hz); the real rig's unmodelled
dynamics (the seed's remaining stage-error structure, hysteresis) are not in the model.
The exact amplitude ratios are 1.1e3-9.4e3 / 2.6e4-5.8e5 / 2.8e4-7.1e4 / 5.4e3-3.0e4.  Where
the active PSD has reached its broadband floor the PSD ratio depends on the resolution (a
tone's PSD peak grows with the segment length): quote it with the resolution.

What limits the attenuation (measured, ``tests/test_feaf.py``): without noise the 5 kHz
loop reaches ~1.5e5 / 4.7e5 / 4.2e4 / 1.4e4 (amplitude) at 5/15/25/35 Hz, and the 25/35 Hz ceiling
rises with the sample rate (25 Hz: 1.5e4 / 4.1e4 / 1.1e5 at 2.5 / 5 / 10 kHz) -- the
feedforward force is zero-order held while the reaction force m r''(t) is continuous, a
residual that no weight removes (the basis already uses hold-interval averages). It grows
about as fs^1.5; the simple hold estimate 24 / (omega T)^2 gives its order of magnitude.
With the floor excitation the weights carry an estimation error that scales with the floor
level and shrinks slowly with the record.

Broadband (seed Fig. 8: active "almost equal to the output noise after 10 Hz"): the
converged FeAF leaves theta'' at a median 6-10x the output-noise PSD over 10-100 Hz (design,
seeds 0-5; with the old corners 0.1 / 1 Hz it was 80-120x, most of it at the 20-30 Hz
suspension band).  :func:`least_squares_weights` -- the frozen weights that minimise the
*true payload accelerations*, fitted by simulation, an independent reference -- reaches 1.9x
with the same basis, and recovers the mismatch to 0.1 %.  The rest is the criterion: FeAF's
stationary point minimises the filtered error eps = PS^-1 y, a force-level residual
weighted by |W|^2, and where the basis cannot represent everything (weak integrators, hold)
that weighs frequencies differently from the output.  Going further to that stationary
point is no better on the output (RLS, lam = 1, 40 s: 13x).  An output-weighted criterion
(filtered-x through the nominal PS) would close the gap at the cost of the delay-free
gradient that motivates FeAF: not done here.

On line (controller file): :func:`adaptation_section` writes the set-up -- the basis filters
as one discrete state space (:func:`basis_filter_ss`), the S^-1 models as one discrete state
space of the measured signals (:func:`error_filter_ss`: accelerations, e = r - delta_x and the
feedback commands, :data:`ERROR_INPUTS`), scales, masks, step sizes, law, limits, initial
weights -- for :mod:`avis_design.runtime.adaptive` and ``avis_adaptive.h``.
``adapt(record=True)`` stores exactly those runtime inputs and error inputs; replayed through
the runtime loaded from the file they give the simulated weight trajectory (measured: 1e-11
of the weights' range after 1.5 s, ``tests/test_runtime_adaptive.py``).

Libraries: python-control (interconnect, sampling), scipy.signal (lfilter, welch, dlsim),
numpy.  The FeAF algorithm, basis construction and inversions are our own code.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Sequence

import control
import numpy as np
import scipy.signal

from avis_design.adaptive.gain_laws import GainLaw
from avis_design.controller import Controller
from avis_design.controllers import skyhook, stage_feedforward
from avis_design.mechanics.model import MechanicalModel
from avis_design.trajectory import cubic_point_to_point

AVIS_INPUTS = ("F_x", "F_z", "M")
STAGE_INPUT = "F_a"
PAYLOAD = ("x1", "z1", "theta")
MEAS = ("x1_ddot", "z1_ddot", "theta_ddot", "delta_x")


class FeAFDiverged(RuntimeError):
    """The adaptation diverged at sample ``sample``; ``result`` is the run up to that sample."""

    def __init__(self, message: str, sample: int, result: "FeAFRun | None" = None):
        super().__init__(message)
        self.sample = sample
        self.result = result


# --------------------------------------------------------------------------------------
# discrete helpers
# --------------------------------------------------------------------------------------
def _ss(A, B, C, D, dt, inputs, outputs, name):
    A, B, C, D = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (A, B, C, D))
    if A.size == 0:
        A, B, C = np.zeros((0, 0)), np.zeros((0, D.shape[1])), np.zeros((D.shape[0], 0))
    return control.ss(A, B, C, D, dt, inputs=list(inputs), outputs=list(outputs), name=name)


def invert(sys: control.StateSpace, inputs, outputs, name) -> control.StateSpace:
    """Inverse of a square system with invertible D: (A - B D^-1 C, B D^-1, -D^-1 C, D^-1)."""
    A, B, C, D = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C, sys.D))
    Di = np.linalg.inv(D)
    return _ss(A - B @ Di @ C, B @ Di, -Di @ C, Di, sys.dt, inputs, outputs, name)


def sampled_sensors(A, B, C_pos, C_vel, C_acc_vel, T):
    """Sensor samples of a ZOH-discretised mechanical plant x[k+1] = A x + B u.

    Positions/velocities are sampled at t_k (``C_pos x[k]``, ``C_vel x[k]``); an
    accelerometer sample is the *average* acceleration over the last hold interval,
    (v(t_k) - v(t_{k-1}))/T with v = ``C_acc_vel x`` (an integrate-and-dump / anti-aliased
    accelerometer).  The point sample a(t_k^+-) would pick up the jump D (u[k] - u[k-1]) of
    the held force, which below a suspension resonance is far larger than the acceleration
    itself (measured: 6 % phase error at 5 Hz at 5 kHz); the average has no such artefact.
    Returns (A', B', C', 0) with outputs [acc..., pos..., vel...]: strictly proper, so a
    digital controller on it has no algebraic loop.
    """
    A, B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
    n, m = A.shape[0], B.shape[1]
    Cav = np.atleast_2d(np.asarray(C_acc_vel, dtype=float)).reshape(-1, n)
    Cp = np.asarray(C_pos, dtype=float).reshape(-1, n)
    Cv = np.asarray(C_vel, dtype=float).reshape(-1, n)
    p = Cav.shape[0]
    Aa = np.block([[A, np.zeros((n, p))], [Cav, np.zeros((p, p))]])  # s[k+1] = v[k]
    Ba = np.vstack([B, np.zeros((p, m))])
    Ca = np.vstack([np.hstack([Cav / T, -np.eye(p) / T]), np.hstack([Cp, np.zeros((Cp.shape[0], p))]),
                    np.hstack([Cv, np.zeros((Cv.shape[0], p))])])
    return Aa, Ba, Ca, np.zeros((Ca.shape[0], m))


def weak_double_filter(w: float, T: float) -> tuple[np.ndarray, np.ndarray]:
    """Denominator (1 - z^-1)^2 + 2 w T (1 - z^-1) + w^2 T^2 (1 + z^-1)/2, normalised: the discrete
    (s + w)^2 matching averaged accelerations (v = T/(1 - z^-1) a) and trapezoidal positions."""
    wT = w * T
    a = np.array([1 + 2 * wT + wT**2 / 2, -2 - 2 * wT + wT**2 / 2, 1.0])
    return a / a[0], a[0]


def advance(sys: control.StateSpace) -> control.StateSpace:
    """z G(z) for a strictly proper G = (A, B, C, 0): (A, B, C A, C B)."""
    A, B, C = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C))
    return _ss(A, B, C @ A, C @ B, sys.dt, sys.input_labels, sys.output_labels, f"{sys.name}_adv")


def spectral_radius(sys: control.StateSpace) -> float:
    A = np.asarray(sys.A, dtype=float)
    return float(np.max(np.abs(np.linalg.eigvals(A)))) if A.size else 0.0


def _tustin_tf(num, den, T):
    """Tustin of num(s)/den(s) (coefficients, highest power first) -> (b, a) in z^-1, a[0] = 1."""
    b, a = scipy.signal.bilinear(np.asarray(num, dtype=float), np.asarray(den, dtype=float), fs=1.0 / T)
    b, a = np.ravel(b) / a[0], np.ravel(a) / a[0]
    b = np.r_[np.zeros(len(a) - len(b)), b] if len(b) < len(a) else b
    return b, a


def _tustin(ctrl: Controller, T: float, outputs=None, inputs=None, name=None) -> control.StateSpace:
    d = control.sample_system(ctrl.sys, T, method="tustin")
    return _ss(d.A, d.B, d.C, d.D, T, inputs or ctrl.input_names, outputs or ctrl.output_names, name or ctrl.kind)


def _diag_filter_ss(b, a, n, T, inputs, outputs, name):
    """n identical SISO filters b/a (z^-1 polynomials) as one diagonal state space."""
    m = max(len(b), len(a))  # tf2ss reads descending powers: equal lengths make z^-1 form exact
    b, a = np.r_[b, np.zeros(m - len(b))], np.r_[a, np.zeros(m - len(a))]
    with warnings.catch_warnings():  # leading zeros of a delayed numerator are intended
        warnings.simplefilter("ignore", scipy.signal.BadCoefficients)
        A1, B1, C1, D1 = scipy.signal.tf2ss(b, a)
    I = np.eye(n)
    return _ss(np.kron(I, A1), np.kron(I, B1), np.kron(I, C1), np.kron(I, D1), T, inputs, outputs, name)


# --------------------------------------------------------------------------------------
# set-up: basis, plants, filtered-error models
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Mismatch:
    """What the real plant has that the model does not (the adaptation must remove it).

    ``actuator_gain``: factor on the AVIS actuator constants (seed: voltage-driven VCAs
    drift with coil temperature); ``overrides``: true parameter values (SI).
    """

    actuator_gain: float = 1.0
    overrides: dict = field(default_factory=dict)

    @staticmethod
    def seed_test(model: MechanicalModel) -> "Mismatch":
        """Actuator constant -10 %, stage mass +5 % (the scenario of the brief)."""
        return Mismatch(0.9, {"m_a": 1.05 * model.values["m_a"]})


@dataclass(frozen=True)
class Noise:
    """Disturbances (white per sample, densities one-sided): floor acceleration RMS
    (band-limited 5-200 Hz: floor shakers, seed Fig. 4) per floor axis, accelerometer noise densities (payload and
    floor; per axis, m/s^2/sqrt(Hz) or rad/s^2/sqrt(Hz)) and the stage sensor noise
    density (m/sqrt(Hz))."""

    floor_rms: tuple = (5e-3, 5e-3, 5e-2)
    floor_band_hz: tuple = (5.0, 200.0)
    accel_density: tuple = (1e-6, 1e-6, 7e-6)
    floor_accel_density: tuple = (1e-6, 1e-6, 7e-6)
    stage_density: float = 5e-11

    def scaled(self, floor: float = 1.0, sensors: float = 1.0) -> "Noise":
        return Noise(tuple(floor * v for v in self.floor_rms), self.floor_band_hz,
                     tuple(sensors * v for v in self.accel_density),
                     tuple(sensors * v for v in self.floor_accel_density), sensors * self.stage_density)


@dataclass
class FeAFSetup:
    """Everything FeAF needs, derived from the rig model (nominal values)."""

    model: MechanicalModel
    fs_hz: float
    weak_integrator_hz: float   # basis: floor velocity/position estimates (eq. 17)
    error_corner_hz: float      # S^-1: weak double integration in the filtered error (W filter)
    stage_filter_hz: float
    basis_names: tuple          # AVIS basis, Psi(k)
    stage_basis_names: tuple    # Psi_a(k)
    W0: np.ndarray              # (3, n_psi) initial AVIS weights (model values, physical units)
    wa0: np.ndarray             # (3,) initial stage weights [m_a, d_a, k_a]
    sky: Controller
    pid: Controller
    sky_d: control.StateSpace
    pid_d: control.StateSpace
    Gi_inv: control.StateSpace  # AVIS filtered-error model  a1 -> G~_i^-1 a1
    Ga_inv: control.StateSpace  # stage filtered-error model e -> G~_a^-1 e
    W_filter: tuple             # (b, a) of W(z): s^2/(s+w)^2 matched to the sampled sensors
    L_filter: tuple             # (b, a) of L(z): w_L^2/(s+w_L)^2 matched to the sampled sensors
    wi_filter: tuple            # (b, a) of the weak integrator 1/(s+w_wi) (Tustin)

    @property
    def T(self) -> float:
        return 1.0 / self.fs_hz

    def describe(self) -> dict:
        """JSON-ready description of the adaptation set-up (for controller-file metadata)."""
        def ss_dict(s):
            return {"nx": int(np.asarray(s.A).shape[0]), "A": np.asarray(s.A).tolist(), "B": np.asarray(s.B).tolist(),
                    "C": np.asarray(s.C).tolist(), "D": np.asarray(s.D).tolist(), "dt_s": float(s.dt),
                    "inputs": list(s.input_labels), "outputs": list(s.output_labels),
                    "spectral_radius": spectral_radius(s)}
        return {
            "fs_hz": self.fs_hz, "weak_integrator_hz": self.weak_integrator_hz,
            "error_corner_hz": self.error_corner_hz,
            "stage_filter_hz": self.stage_filter_hz,
            "basis": list(self.basis_names), "stage_basis": list(self.stage_basis_names),
            "initial_weights": self.W0.tolist(), "initial_stage_weights": self.wa0.tolist(),
            "S_inv_avis": ss_dict(self.Gi_inv), "S_inv_stage": ss_dict(self.Ga_inv),
            "W_filter": {"b": list(map(float, self.W_filter[0])), "a": list(map(float, self.W_filter[1]))},
            "L_filter": {"b": list(map(float, self.L_filter[0])), "a": list(map(float, self.L_filter[1]))},
        }


def _nonzero(x, tol=1e-14):
    return bool(np.any(np.abs(np.asarray(x, dtype=float)) > tol))


def build_basis(model: MechanicalModel) -> tuple[tuple, np.ndarray, tuple, np.ndarray]:
    """Basis names and the model's weights (eqs. 10, 11, 14, 20, 25) for the AVIS and the stage.

    Returns (names, W0 (3 x n), stage_names, wa0).  u_ff,i = W0 Psi reproduces eq. (10)
    with eq. (14); u_ff,a = wa0 . Psi_a reproduces eq. (11).
    """
    num = model.numeric()
    act = [model.inputs.index(a) for a in AVIS_INPUTS]
    ia = model.inputs.index(STAGE_INPUT)
    G = np.linalg.pinv(num.B[:, act])
    ff = stage_feedforward(model)
    g2, g1, g0 = ff.numeric(model.values)
    names, cols = [], []
    for kind, mat in (("v0", num.D0), ("x0", num.K0)):  # floor velocity, position (eq. 10)
        gain = -G @ mat
        for j, f in enumerate(model.floor_inputs):
            if _nonzero(mat[:, j]):
                names.append(f"{f}_{'dot_hat' if kind == 'v0' else 'hat'}")
                cols.append(gain[:, j])
    stage_names, wa0 = [], []
    for label, g in (("r_ddot", g2), ("r_dot", g1), ("r", g0)):
        if _nonzero(g):
            names.append(label)
            cols.append(g[act])  # eq. (14)
            stage_names.append(label)
            wa0.append(g[ia])  # eq. (11)
    return tuple(names), np.column_stack(cols), tuple(stage_names), np.asarray(wa0, dtype=float)


def structure_mask(setup_or_W0, structure: str = "model") -> np.ndarray:
    """Which AVIS weights adapt: ``"full"`` (eq. 21: every actuator gets every basis function)
    or ``"model"`` (default): the floor terms the model couples to each actuator (non-zero
    K0/D0 gains) and the reference terms for actuators that carry a reaction force at all.
    The model structure keeps the weakly excited, nearly collinear floor cross terms out
    of the adaptation (with them, NLMS drifts in those directions on this rig: measured)."""
    W0 = setup_or_W0.W0 if hasattr(setup_or_W0, "W0") else np.asarray(setup_or_W0)
    names = setup_or_W0.basis_names if hasattr(setup_or_W0, "basis_names") else None
    if structure == "full":
        return np.ones(W0.shape, dtype=bool)
    if structure != "model":
        raise ValueError(f"structure must be 'model' or 'full', got {structure!r}")
    mask = np.abs(W0) > 0
    if names is not None:
        ref = np.array([not n.endswith("_hat") for n in names])
        rows = np.any(mask[:, ref], axis=1)
        mask[np.ix_(rows, ref)] = True
    return mask


def _plant(model, outputs, *, mismatch: Mismatch | None = None, floor=None):
    mm = mismatch or Mismatch()
    P = model.to_statespace(outputs=list(outputs), floor=floor, **mm.overrides)
    B, D = np.array(P.B, dtype=float), np.array(P.D, dtype=float)
    for a in AVIS_INPUTS:
        j = list(P.input_labels).index(a)
        B[:, j] *= mm.actuator_gain
        D[:, j] *= mm.actuator_gain
    return control.ss(P.A, B, P.C, D, inputs=list(P.input_labels), outputs=list(outputs), name="plant")


def _discrete_mechanics(model, mismatch, floor, T):
    """ZOH discretisation of the (mismatched) plant: (A, B, C_q, C_v) with x = [q, q', floor states]."""
    q = list(model.coordinates)
    P = _plant(model, [*q, *(f"{c}_dot" for c in q)], mismatch=mismatch, floor=floor)
    Pd = control.sample_system(P, T, method="zoh")
    C = np.asarray(Pd.C, dtype=float)
    if np.any(np.asarray(Pd.D) != 0):
        raise ValueError("positions and velocities must not feed through from the inputs")
    n = len(q)
    return np.asarray(Pd.A, dtype=float), np.asarray(Pd.B, dtype=float), C[:n], C[n:2 * n]


def build_setup(rig, *, fs_hz: float = 5000.0, weak_integrator_hz: float = 0.03, error_corner_hz: float = 5.0,
                stage_filter_hz: float = 300.0,
                zeta: float = 1.0, pid_crossover_hz: float = 120.0) -> FeAFSetup:
    """Derive the FeAF set-up of ``stage-on-avis`` from the rig model (nominal values)."""
    from avis_design import designs  # the rig's own stage PID, through the design registry

    stage_pid = designs.design_function(rig, "pid")

    fs_hz = float(fs_hz)
    if not np.isfinite(fs_hz) or fs_hz < 10 * pid_crossover_hz:
        raise ValueError(f"fs_hz must be at least 10x the stage crossover ({10 * pid_crossover_hz:g} Hz), got {fs_hz!r}")
    for name, v in (("weak_integrator_hz", weak_integrator_hz), ("error_corner_hz", error_corner_hz),
                    ("stage_filter_hz", stage_filter_hz)):
        if not np.isfinite(v) or not 0 < v < fs_hz / 4:
            raise ValueError(f"{name} must be in (0, fs/4), got {v!r}")
    T = 1.0 / fs_hz
    model = rig.derive("kane")
    names, W0, stage_names, wa0 = build_basis(model)
    sky = skyhook(model, axes=PAYLOAD, actuators=AVIS_INPUTS, zeta=zeta, sensor="acceleration")
    pid = stage_pid(rig, fc_hz=pid_crossover_hz).controller
    sky_d = _tustin(sky, T, outputs=[f"{a}_fb" for a in AVIS_INPUTS], name="sky")
    pid_d = _tustin(pid, T, outputs=["F_a_fb"], name="pid")
    num = model.numeric()
    Cd = num.sensors_q[[s.name for s in model.sensors].index("delta_x")]  # delta_x = Cd q
    q = list(model.coordinates)
    ip = [q.index(c) for c in PAYLOAD]
    w = 2 * np.pi * error_corner_hz
    wl = 2 * np.pi * stage_filter_hz
    Ad, Bd, Xq, Vq = _discrete_mechanics(model, None, None, T)
    # basic samples: payload accelerations (averaged), delta'' (averaged), payload x, v, delta, delta'
    Aa, Ba, Ca, _ = sampled_sensors(Ad, Bd, np.vstack([Xq[ip], Cd @ Xq]), np.vstack([Vq[ip], Cd @ Vq]),
                                    np.vstack([Vq[ip], Cd @ Vq]), T)
    acc_p, acc_d, x_p, x_d, v_p, v_d = Ca[0:3], Ca[3:4], Ca[4:7], Ca[7:8], Ca[8:11], Ca[11:12]
    C_all = np.vstack([acc_p, x_d, acc_p + 2 * w * v_p + w**2 * x_p, acc_d + 2 * wl * v_d + wl**2 * x_d])
    outs_all = [*MEAS, "ci_x1", "ci_z1", "ci_theta", "ca"]
    Pd_all = _ss(Aa, Ba, C_all, np.zeros((C_all.shape[0], Ba.shape[1])), T, list(model.inputs), outs_all,
                 "plant_nominal_d")
    # AVIS: F_avis -> combination with the stage PID closed (skyhook open)
    err = control.summing_junction(["r_delta_x", "-delta_x"], "e_delta_x", dt=T)
    sum_a = control.summing_junction(["F_a_fb", "ff_F_a"], "F_a", dt=T)
    pid_c = _ss(pid_d.A, pid_d.B, pid_d.C, pid_d.D, T, ["e_delta_x"], ["F_a_fb"], "pid_c")
    Gi = control.interconnect([Pd_all, pid_c, err, sum_a], inplist=list(AVIS_INPUTS),
                              outlist=["ci_x1", "ci_z1", "ci_theta"], inputs=list(AVIS_INPUTS),
                              outputs=["ci_x1", "ci_z1", "ci_theta"], check_unused=False, dt=T)
    Gi_inv = invert(advance(Gi), ["x1_ddot", "z1_ddot", "theta_ddot"], ["eps_i_x", "eps_i_z", "eps_i_M"], "S_inv_avis")
    # stage: F_a -> combination with the skyhook closed (PID open)
    sky_c = _ss(sky_d.A, sky_d.B, sky_d.C, sky_d.D, T, ["x1_ddot", "z1_ddot", "theta_ddot"],
                [f"{a}_fb" for a in AVIS_INPUTS], "sky_c")
    sums = [control.summing_junction([f"{a}_fb", f"ff_{a}"], a, dt=T) for a in AVIS_INPUTS]
    Ga = control.interconnect([Pd_all, sky_c, *sums], inplist=["F_a"], outlist=["ca"], inputs=["F_a"],
                              outputs=["ca"], check_unused=False, dt=T)
    Ga_inv = invert(advance(Ga), ["e_delta_x"], ["eps_a_raw"], "S_inv_stage")
    Ga_inv = _ss(Ga_inv.A, Ga_inv.B, wl**2 * np.asarray(Ga_inv.C), wl**2 * np.asarray(Ga_inv.D), T,
                 ["e_delta_x"], ["eps_a_raw"], "S_inv_stage")  # w_L^2 G~_a^-1 = L P_a^-1
    for s in (Gi_inv, Ga_inv):
        rho = spectral_radius(s)
        if rho >= 1 - 1e-9:
            raise ValueError(f"{s.name}: the inverse process-sensitivity model is unstable (spectral radius {rho:.9f}); "
                             "the plant has a non-minimum-phase zero at this sample rate")
    aw, _ = weak_double_filter(w, T)
    al, a0l = weak_double_filter(wl, T)
    W_filter = (np.array([1.0, -2.0, 1.0]) / weak_double_filter(w, T)[1], aw)  # s^2/(s+w)^2, matched
    L_filter = (np.array([1.0, 1.0]) * (wl * T) ** 2 / 2 / a0l, al)             # w_L^2/(s+w_L)^2, matched
    wi_filter = _tustin_tf([1.0], [1.0, 2 * np.pi * weak_integrator_hz], T)
    return FeAFSetup(model=model, fs_hz=fs_hz, weak_integrator_hz=float(weak_integrator_hz),
                     error_corner_hz=float(error_corner_hz),
                     stage_filter_hz=float(stage_filter_hz), basis_names=names, stage_basis_names=stage_names,
                     W0=W0, wa0=wa0, sky=sky, pid=pid, sky_d=sky_d, pid_d=pid_d, Gi_inv=Gi_inv, Ga_inv=Ga_inv,
                     W_filter=W_filter, L_filter=L_filter, wi_filter=wi_filter)


# --------------------------------------------------------------------------------------
# the simulated rig (discrete, exact ZOH) and its closed loops
# --------------------------------------------------------------------------------------
def closed_loop(setup: FeAFSetup, mismatch: Mismatch | None = None, *, avis_feedback: bool = True,
                with_filtered_error: bool = True, feedback_outputs: bool = False) -> control.StateSpace:
    """Discrete closed loop of the true plant.

    Inputs: ``ff_F_x, ff_F_z, ff_M, ff_F_a, r, a0_x0, a0_z0, a0_theta0, n_x1_ddot, n_z1_ddot,
    n_theta_ddot, n_delta_x`` (feedforward forces, reference, floor acceleration
    (zero-order held), sensor noises).  Outputs: the true ``<y>_true`` and measured ``<y>``
    signals of :data:`MEAS`, ``e_true`` (= r - delta_x), and with ``with_filtered_error``
    ``epsi_x, epsi_z, epsi_M, eps_a``; with ``feedback_outputs`` (and ``avis_feedback``) last
    the feedback commands ``F_x_fb, F_z_fb, M_fb, F_a_fb`` (what the on-line runtime's
    filtered-error model needs besides the measurements).
    """
    T = setup.T
    model = setup.model
    a0_names = [f"a0_{f}" for f in model.floor_inputs]
    Ad, Bd, Xq, Vq = _discrete_mechanics(model, mismatch, "acceleration", T)
    q = list(model.coordinates)
    ip = [q.index(c) for c in PAYLOAD]
    Cd = model.numeric(**(mismatch.overrides if mismatch else {})).sensors_q[
        [s_.name for s_ in model.sensors].index("delta_x")]
    Aa, Ba, Ca, Da = sampled_sensors(Ad, Bd, Cd @ Xq, np.zeros((0, Ad.shape[0])), Vq[ip], T)
    Pd = _ss(Aa, Ba, Ca, Da, T, [*model.inputs, *a0_names], [f"{y}_true" for y in MEAS], "plant_true_d")
    systems = [Pd]
    for y in MEAS:
        systems.append(control.summing_junction([f"{y}_true", f"n_{y}"], y, dt=T))
    systems.append(control.summing_junction(["r", "-delta_x"], "e_delta_x", dt=T))
    systems.append(control.summing_junction(["r", "-delta_x_true"], "e_true", dt=T))
    systems.append(_ss(setup.pid_d.A, setup.pid_d.B, setup.pid_d.C, setup.pid_d.D, T, ["e_delta_x"], ["F_a_fb"], "pid"))
    systems.append(control.summing_junction(["F_a_fb", "ff_F_a"], "F_a", dt=T))
    if avis_feedback:
        systems.append(_ss(setup.sky_d.A, setup.sky_d.B, setup.sky_d.C, setup.sky_d.D, T,
                           ["x1_ddot", "z1_ddot", "theta_ddot"], [f"{a}_fb" for a in AVIS_INPUTS], "sky"))
        for a in AVIS_INPUTS:
            systems.append(control.summing_junction([f"{a}_fb", f"ff_{a}"], a, dt=T))
    else:
        for a in AVIS_INPUTS:
            systems.append(control.summing_junction([f"ff_{a}"], a, dt=T))
    outputs = [*(f"{y}_true" for y in MEAS), *MEAS, "e_true"]
    if with_filtered_error:
        systems.append(setup.Gi_inv)
        systems.append(setup.Ga_inv)
        b, a = setup.W_filter
        fb_names = [f"{x}_fb" for x in AVIS_INPUTS] if avis_feedback else []
        if avis_feedback:
            systems.append(_diag_filter_ss(np.r_[0.0, b], np.r_[a, 0.0], 3, T, fb_names, [f"W_{x}" for x in AVIS_INPUTS], "W_sky"))
            for k, x in zip(("x", "z", "M"), AVIS_INPUTS):
                systems.append(control.summing_junction([f"eps_i_{k}", f"-W_{x}"], f"epsi_{k}", dt=T))
        else:
            for k in ("x", "z", "M"):
                systems.append(control.summing_junction([f"eps_i_{k}"], f"epsi_{k}", dt=T))
        bl, al = setup.L_filter
        systems.append(_diag_filter_ss(np.r_[0.0, bl], np.r_[al, 0.0], 1, T, ["F_a_fb"], ["L_pid"], "L_pid"))
        systems.append(control.summing_junction(["eps_a_raw", "L_pid"], "eps_a", dt=T))
        outputs += ["epsi_x", "epsi_z", "epsi_M", "eps_a"]
    if feedback_outputs:
        if not avis_feedback:
            raise ValueError("feedback_outputs needs avis_feedback=True (the skyhook commands)")
        outputs += [f"{a}_fb" for a in AVIS_INPUTS] + ["F_a_fb"]
    inputs = [*(f"ff_{u}" for u in model.inputs), "r", *a0_names, *(f"n_{y}" for y in MEAS)]
    cl = control.interconnect(systems, inplist=inputs, outlist=outputs, inputs=inputs, outputs=outputs,
                              check_unused=False, dt=T)
    return cl


# --------------------------------------------------------------------------------------
# signals
# --------------------------------------------------------------------------------------
def reference_samples(t: np.ndarray, T: float) -> dict:
    """r(t_k) (for the PID) and the hold-interval averages of r'', r', r (the basis)."""
    ref0 = cubic_point_to_point(t)
    ref1 = cubic_point_to_point(t + T)
    r_mid = cubic_point_to_point(t + 0.5 * T).r
    r_avg = (ref0.r + 4 * r_mid + ref1.r) / 6  # Simpson: exact on a cubic piece (the breakpoints sit on samples)
    return {"r": ref0.r, "r_ddot": (ref1.r_dot - ref0.r_dot) / T, "r_dot": (ref1.r - ref0.r) / T, "r_avg": r_avg}


def floor_signal(n: int, fs_hz: float, noise: Noise, rng: np.random.Generator, fade_s: float = 0.2) -> np.ndarray:
    """Band-limited random floor acceleration, shape (n, 3), RMS ``noise.floor_rms``.

    Built as the second difference of a band-limited floor *displacement* that fades in
    from rest (half-cosine over ``fade_s``): the plant's floor states (double integrators of
    the held acceleration) then stay bounded.  A stationary acceleration record switched
    on at t = 0 would give the floor a constant velocity offset, i.e. a ramp in position
    whose start-up transient dominates the low-frequency filtered error (measured)."""
    lo, hi = noise.floor_band_hz
    T = 1.0 / fs_hz
    sos = scipy.signal.butter(4, [lo, min(hi, 0.45 * fs_hz)], btype="bandpass", fs=fs_hz, output="sos")
    white = rng.standard_normal((n + 4000, 3))
    a_shape = scipy.signal.sosfilt(sos, white, axis=0)[2000:]
    # displacement whose second difference is the band-limited acceleration shape
    x = np.cumsum(np.cumsum(a_shape, axis=0), axis=0) * T**2
    x = scipy.signal.sosfilt(scipy.signal.butter(2, lo / 4, btype="highpass", fs=fs_hz, output="sos"), x, axis=0)
    x = x[-(n + 2):]
    m = max(1, min(n, int(fade_s * fs_hz)))
    x[:m] *= (0.5 - 0.5 * np.cos(np.pi * np.arange(m) / m))[:, None]
    x[0] = 0.0
    a0 = (x[2:] - 2 * x[1:-1] + x[:-2]) / T**2
    a0 /= np.sqrt(np.mean(a0[m if m < n else 0:] ** 2, axis=0)) + 1e-300
    return a0 * np.asarray(noise.floor_rms)


def _white(n, density, fs_hz, rng):
    return rng.standard_normal((n, np.size(density))) * (np.atleast_1d(density) * np.sqrt(fs_hz / 2))


def weak_integrator_drift(setup: FeAFSetup, noise: Noise | None = None) -> dict:
    """RMS random error of the floor velocity and position estimates from the floor sensors'
    white noise (eq. 17): v0_hat = n / (s + w), x0_hat = n / (s + w)^2, w = 2 pi
    ``weak_integrator_hz``.  Closed form for a one-sided density N: var(v0_hat) = N^2 / (4 w),
    var(x0_hat) = N^2 / (8 w^3).  It sits at frequencies around the corner; through the floor
    feedforward (F = K0 x0_hat + D0 v0_hat on a payload held by K) the payload follows it
    quasi-statically, so x0_hat's RMS is the payload drift the weak integrators cost.  A lower
    corner makes the basis exact further down (relative error ~ w / omega) and the drift
    larger (~ w^-1.5): the trade-off of eq. 17.  Returns ``{floor axis: {"velocity", "position"}}``
    in m/s, m (rad/s, rad for rotations)."""
    from avis_design.controllers.floor_feedforward import weak_integrator_drift_rms

    noise = Noise() if noise is None else noise
    dens = np.broadcast_to(np.atleast_1d(noise.floor_accel_density), (len(setup.model.floor_inputs),))
    v, x = weak_integrator_drift_rms(dens, setup.weak_integrator_hz)
    return {f: {"velocity": float(vi), "position": float(xi)} for f, vi, xi in zip(setup.model.floor_inputs, v, x)}


def basis_signals(setup: FeAFSetup, ref: dict, a0_meas: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Psi (n x n_psi) and Psi_a (n x 3) from the reference and the measured floor acceleration."""
    b, a = setup.wi_filter
    v0 = scipy.signal.lfilter(b, a, a0_meas, axis=0)
    x0 = scipy.signal.lfilter(b, a, v0, axis=0)
    floor = setup.model.floor_inputs
    cols = []
    for name in setup.basis_names:
        if name.endswith("_dot_hat"):
            cols.append(v0[:, floor.index(name[:-8])])
        elif name.endswith("_hat"):
            cols.append(x0[:, floor.index(name[:-4])])
        else:
            cols.append(ref["r_avg"] if name == "r" else ref[name])
    Psi = np.column_stack(cols)
    Psi_a = np.column_stack([ref["r_avg"] if nm == "r" else ref[nm] for nm in setup.stage_basis_names])
    return Psi, Psi_a


# --------------------------------------------------------------------------------------
# gain laws
# --------------------------------------------------------------------------------------
@dataclass
class FeAFRun:
    """Result of :func:`adapt`.  Weights in physical units (W: AVIS, w_a: stage)."""

    t: np.ndarray
    W_history: np.ndarray       # (n_saved, 3, n_psi), every ``save_every`` samples
    wa_history: np.ndarray      # (n_saved, 3)
    t_history: np.ndarray
    W_final: np.ndarray
    wa_final: np.ndarray
    W_converged: np.ndarray     # average over the last ``average_s`` of the run
    wa_converged: np.ndarray
    eps_rms: dict               # first / last second RMS of the filtered errors
    outputs: dict               # name -> sampled array (decimated by ``save_every``)
    diverged: bool = False
    stopped_at: int | None = None
    law: str = "nlms"
    settings: dict = field(default_factory=dict)
    # with ``adapt(record=True)``: what an on-line runtime sees, sample by sample --
    # "inputs" (n, 6): measured floor accelerations x0'', z0'', theta0'' and the reference basis
    # r (hold-interval average), r', r''; "errors" (n, 8): measured x1'', z1'', theta'',
    # e_delta_x = r - delta_x, and the feedback commands F_x_fb, F_z_fb, M_fb, F_a_fb
    recorded: dict | None = None


def _scenario_signals(setup, duration_s: float, seed: int, noise):
    """The seeded test scenario shared by :func:`adapt` and :func:`noisy_spectra`: sample
    grid, reference, floor acceleration (true; measured with sensor noise), sensor noises
    and the basis functions of the measured floor.  Returns
    ``(T, fs, n, t, ref, a0, nse, Psi, Psi_a, a0_meas)``."""
    T, fs = setup.T, setup.fs_hz
    n = int(round(duration_s * fs))
    rng = np.random.default_rng(seed)
    t = np.arange(n) * T
    ref = reference_samples(t, T)
    a0 = floor_signal(n, fs, noise, rng)
    a0_meas = a0 + _white(n, noise.floor_accel_density, fs, rng)
    nse = np.hstack([_white(n, noise.accel_density, fs, rng), _white(n, noise.stage_density, fs, rng)])
    Psi, Psi_a = basis_signals(setup, ref, a0_meas)
    return T, fs, n, t, ref, a0, nse, Psi, Psi_a, a0_meas


def adapt(setup: FeAFSetup, *, duration_s: float = 10.0, law: str = "nlms", mu: float = 0.05, mu_stage: float | None = None,
          lam: float = 0.9999, p0: float = 1.0, q: float = 1e-8, r: float = 1.0, mismatch: Mismatch | None = None,
          noise: Noise | None = None, seed: int = 0, W0: np.ndarray | None = None, wa0: np.ndarray | None = None,
          adapt_avis: bool = True, adapt_stage: bool = True, average_s: float = 1.0, save_every: int = 50,
          divergence_factor: float = 1e3, on_divergence: str = "raise", scale_window_s: float = 1.0,
          structure: str = "model", warmup_s: float = 0.4, modified: bool = True, record: bool = False) -> FeAFRun:
    """Run FeAF on the (mismatched) rig: both update laws (eqs. 22 and 26) at every sample.

    ``law``: ``"nlms"`` (``mu``, ``mu_stage`` default ``mu``), ``"rls"`` (forgetting ``lam``,
    initial covariance ``p0``), ``"kalman"`` (random-walk ``q``, measurement variance ``r``,
    ``p0``); all on unit-RMS-scaled regressors.  Returns a :class:`FeAFRun`.

    ``record=True`` also stores the runtime's input and error-input signals
    (:attr:`FeAFRun.recorded`): fed to :mod:`avis_design.runtime.adaptive` loaded from
    :func:`adaptation_section` they reproduce the weight trajectory (the replay test).
    """
    if on_divergence not in ("raise", "stop"):
        raise ValueError(f"on_divergence must be 'raise' or 'stop', got {on_divergence!r}")
    if not (np.isfinite(duration_s) and duration_s > 0):
        raise ValueError(f"duration_s must be positive, got {duration_s!r}")
    GainLaw(law, 1, mu=mu, lam=lam, p0=p0, q=q, r=r, delta=1.0)  # validate the gain-law settings first
    if mu_stage is not None:
        GainLaw(law, 1, mu=mu_stage, lam=lam, p0=p0, q=q, r=r, delta=1.0)
    structure_mask(setup, structure)
    mismatch = Mismatch.seed_test(setup.model) if mismatch is None else mismatch
    noise = Noise() if noise is None else noise
    T, fs, n, t, ref, a0, nse, Psi, Psi_a, a0_meas = _scenario_signals(setup, duration_s, seed, noise)
    nw = max(1, min(n, int(scale_window_s * fs)))
    scale = np.sqrt(np.mean(Psi[:nw] ** 2, axis=0)) + 1e-300
    scale_a = np.sqrt(np.mean(Psi_a[:nw] ** 2, axis=0)) + 1e-300
    bW, aW = setup.W_filter
    bL, aL = setup.L_filter
    Psi_f = scipy.signal.lfilter(bW, aW, Psi / scale, axis=0)
    Psi_af = scipy.signal.lfilter(bL, aL, Psi_a / scale_a, axis=0)
    Psi_s, Psi_as = Psi / scale, Psi_a / scale_a
    cl = closed_loop(setup, mismatch, feedback_outputs=record)
    A, B, C, D = (np.asarray(m, dtype=float) for m in (cl.A, cl.B, cl.C, cl.D))
    ins = list(cl.input_labels)
    outs = list(cl.output_labels)
    i_ff = [ins.index(f"ff_{u}") for u in (*AVIS_INPUTS, STAGE_INPUT)]
    i_ex = [ins.index(x) for x in ins if not x.startswith("ff_")]
    exo = np.column_stack([ref["r"], a0, nse])  # order: r, a0 (3), noise (4) == input order
    assert [ins[j] for j in i_ex][0] == "r"
    Bff, Bex = B[:, i_ff], B[:, i_ex]
    Dff, Dex = D[:, i_ff], D[:, i_ex]
    o_eps = [outs.index(x) for x in ("epsi_x", "epsi_z", "epsi_M")]
    o_epa = outs.index("eps_a")
    o_rep = [outs.index(x) for x in ("theta_ddot_true", "x1_ddot_true", "z1_ddot_true", "theta_ddot", "e_true")]
    # weights in scaled units: u = W_s psi_s with W_s = W * scale
    W_init = setup.W0 if W0 is None else np.asarray(W0, dtype=float)
    wa_init = setup.wa0 if wa0 is None else np.asarray(wa0, dtype=float)
    Ws = W_init * scale
    was = wa_init * scale_a
    Ws0, was0 = Ws.copy(), was.copy()
    bound = divergence_factor * (np.linalg.norm(Ws0) + np.linalg.norm(was0) + 1.0)
    mask = structure_mask(setup, structure)
    rows = [np.flatnonzero(mask[j]) for j in range(mask.shape[0])]
    # NLMS regularised by the expected regressor power (unit RMS per scaled basis function):
    # with few regressors |psi|^2 passes near zero and an unregularised step explodes (measured)
    laws_i = [GainLaw(law, len(ix), mu=mu, lam=lam, p0=p0, q=q, r=r, delta=float(len(ix))) if len(ix) else None
              for ix in rows]
    law_a = GainLaw(law, Psi_a.shape[1], mu=mu if mu_stage is None else mu_stage, lam=lam, p0=p0, q=q, r=r,
                 delta=float(Psi_a.shape[1]))
    # exogenous contributions, vectorised: state driven by exogenous inputs is simulated in the loop
    # together (one state), only the input products are precomputed.
    BexU = exo @ Bex.T
    DexU = exo @ Dex.T
    nsave = (n + save_every - 1) // save_every
    W_hist = np.zeros((nsave, *Ws.shape))
    wa_hist = np.zeros((nsave, was.size))
    rep = np.zeros((nsave, len(o_rep)))
    x = np.zeros(A.shape[0])
    navg = max(1, int(average_s * fs))
    n_warm = max(1, int(round(warmup_s * fs)))
    W_sum = np.zeros_like(Ws)
    wa_sum = np.zeros_like(was)
    n_sum = 0
    eps_log = np.zeros((n, 4))
    Ceps = C[o_eps + [o_epa]]
    Deps_ff, Deps_ex = Dff[o_eps + [o_epa]], DexU[:, o_eps + [o_epa]]
    Crep, Drep_ff = C[o_rep], Dff[o_rep]
    if record:
        o_rec = [outs.index(x) for x in (*MEAS, *(f"{a}_fb" for a in AVIS_INPUTS), "F_a_fb")]
        Crec, Drec_ff = C[o_rec], Dff[o_rec]
        rec = np.zeros((n, len(o_rec)))
    diverged, stopped = False, None
    u = np.zeros(4)
    # modified filtered error: H (W or L) applied to the feedforward actually sent, so that the
    # error can be restated as if the current weights had been used all along
    hb = np.zeros((4, 3))
    ha = np.zeros((4, 3))
    for c in range(4):
        bb, aa = (setup.W_filter if c < 3 else setup.L_filter)
        hb[c, :len(bb)], ha[c, :len(aa)] = bb, aa
    hz1, hz2, hu_prev = np.zeros(4), np.zeros(4), np.zeros(4)
    for k in range(n):
        u[:3] = Ws @ Psi_s[k]
        u[3] = was @ Psi_as[k]
        eps = Ceps @ x + Deps_ff @ u + Deps_ex[k]
        eps_log[k] = eps
        if record:
            rec[k] = Crec @ x + Drec_ff @ u + DexU[k, o_rec]
        if modified and k:
            eps = eps.copy()
            eps[:3] += Ws @ Psi_f[k - 1] - hu_prev[:3]
            eps[3] += hu_prev[3] - was @ Psi_af[k - 1]
        hy = hb[:, 0] * u + hz1
        hz1 = hb[:, 1] * u - ha[:, 1] * hy + hz2
        hz2 = hb[:, 2] * u - ha[:, 2] * hy
        hu_prev = hy
        if k % save_every == 0:
            j = k // save_every
            W_hist[j], wa_hist[j] = Ws, was
            rep[j] = Crep @ x + Drep_ff @ u + DexU[k, o_rep]
        if k < n_warm:
            pass  # loops settle from rest (the reference starts at -1 mm): no adaptation on that transient
        elif adapt_avis:
            pf = Psi_f[k - 1]  # eps(k) holds u(k-1): one-sample delay
            for j, ix in enumerate(rows):
                if laws_i[j] is not None:
                    Ws[j, ix] -= eps[j] * laws_i[j].gain(pf[ix])
        if adapt_stage and k >= n_warm:
            was += eps[3] * law_a.gain(Psi_af[k - 1])  # e = r - delta: the sign flips (eq. 26 with u = +Psi w)
        if k >= n - navg:
            W_sum += Ws
            wa_sum += was
            n_sum += 1
        if not (np.all(np.isfinite(eps)) and np.isfinite(Ws).all() and np.isfinite(was).all()) or \
                np.linalg.norm(Ws - Ws0) + np.linalg.norm(was - was0) > bound:
            diverged, stopped = True, k
            break
        x = A @ x + Bff @ u + BexU[k]
    last = stopped if diverged else n
    keep = (last + save_every - 1) // save_every if diverged else nsave
    if diverged:
        # roll back to the last finite weights on record
        Ws, was = W_hist[max(keep - 1, 0)].copy(), wa_hist[max(keep - 1, 0)].copy()
    W_conv = (W_sum / n_sum) if (n_sum and not diverged) else Ws
    wa_conv = (wa_sum / n_sum) if (n_sum and not diverged) else was
    sec = min(last, int(fs))
    e_first = np.sqrt(np.mean(eps_log[:sec] ** 2, axis=0))
    e_last = np.sqrt(np.mean(eps_log[max(0, last - sec):last] ** 2, axis=0)) if last else e_first
    names = ["theta_ddot_true", "x1_ddot_true", "z1_ddot_true", "theta_ddot", "e_true"]
    recorded = None
    if record:
        errors = rec[:last].copy()
        errors[:, 3] = ref["r"][:last] - errors[:, 3]  # the PID's input e = r - delta_x (measured)
        recorded = {"inputs": np.column_stack([a0_meas, ref["r_avg"], ref["r_dot"], ref["r_ddot"]])[:last],
                    "errors": errors, "basis_scale": scale.copy(), "stage_basis_scale": scale_a.copy()}
    run = FeAFRun(
        t=t[:last], W_history=W_hist[:keep] / scale, wa_history=wa_hist[:keep] / scale_a,
        t_history=t[::save_every][:keep], W_final=Ws / scale, wa_final=was / scale_a,
        W_converged=W_conv / scale, wa_converged=wa_conv / scale_a,
        eps_rms={"first_s": e_first, "last_s": e_last},
        outputs={**{nm: rep[:keep, i] for i, nm in enumerate(names)},
                 **{f"eps_{c}": eps_log[:last:save_every, i] for i, c in enumerate(("x", "z", "M", "a"))}},
        diverged=diverged, stopped_at=stopped, law=law, recorded=recorded,
        settings={"law": law, "structure": structure, "warmup_s": warmup_s, "modified": modified, "mu": mu, "mu_stage": mu if mu_stage is None else mu_stage, "lam": lam, "p0": p0,
                  "q": q, "r": r, "duration_s": duration_s, "seed": seed, "divergence_factor": divergence_factor,
                  "basis_scale": scale.tolist(), "stage_basis_scale": scale_a.tolist(),
                  "mismatch": {"actuator_gain": mismatch.actuator_gain, **mismatch.overrides}},
    )
    if diverged and on_divergence == "raise":
        raise FeAFDiverged(f"FeAF ({law}) diverged at sample {stopped} (t = {stopped * T:.4f} s): weights left the "
                           f"bound {divergence_factor:g} x |w0| or the error is not finite; lower the step size "
                           f"(mu = {mu:g})", stopped, run)
    return run


# --------------------------------------------------------------------------------------
# evaluation
# --------------------------------------------------------------------------------------
# Seed 000 Table 1: "attenuation of the peak height" of the theta_x'' PSD (Fig. 8) at the
# reference harmonics, passive / active, measured.  A ratio of PSD peaks is a *power* ratio.
SEED_TABLE1 = {5.0: 45.0, 15.0: 1.3e5, 25.0: 2.4e6, 35.0: 1.0e4}
HARMONICS_HZ = tuple(SEED_TABLE1)  # the reference fundamental and the odd harmonics Table 1 lists
BROADBAND_HZ = (10.0, 100.0)       # seed Fig. 8: "almost equal to the output noise after 10 Hz"

@dataclass
class Evaluation:
    harmonics_hz: np.ndarray
    theta_passive: np.ndarray       # |theta''| harmonic amplitudes, rad/s^2 (exact, steady state)
    theta_active: np.ndarray
    attenuation: np.ndarray
    stage_error_rms_m: float        # deterministic steady-state stage error (reference only)
    stage_error_peak_m: float

    def table(self) -> str:
        """Amplitudes, their ratio and its square (the power ratio, Table 1's kind of number)."""
        rows = ["  f [Hz]   passive [rad/s^2]   active [rad/s^2]   amplitude ratio   power ratio   seed Table 1"]
        for f, p, a, at in zip(self.harmonics_hz, self.theta_passive, self.theta_active, self.attenuation):
            s = SEED_TABLE1.get(float(f))
            rows.append(f"  {f:6.1f}   {p:16.4g}   {a:16.4g}   {at:15.4g}   {at**2:11.4g}   {f'{s:.3g}' if s else '-':>10}")
        return "\n".join(rows)


def _periodic_response(cl: control.StateSpace, U: np.ndarray, out_idx: Sequence[int], T: float,
                       harmonics: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Steady-state response of a stable discrete system to one period of a periodic input
    sequence U (N x m): returns (Y (N x len(out_idx)) time samples, complex Fourier coefficients)."""
    N = U.shape[0]
    Uf = np.fft.rfft(U, axis=0)  # (N/2+1, m)
    k = np.arange(Uf.shape[0])
    z = np.exp(2j * np.pi * k / N)
    A, B, C, D = (np.asarray(m, dtype=float) for m in (cl.A, cl.B, cl.C, cl.D))
    Cs, Ds = C[out_idx], D[out_idx]
    n = A.shape[0]
    Yf = np.zeros((Uf.shape[0], len(out_idx)), dtype=complex)
    # H(z) = C (zI - A)^-1 B + D, evaluated by solving per frequency
    I = np.eye(n)
    if np.max(np.abs(Uf[0])) > 1e-9 * max(1e-300, np.max(np.abs(Uf))) * N:
        raise ValueError("periodic inputs must have zero mean (the loop holds integrators: z = 1 is a pole)")
    for i, zi in enumerate(z):
        if i == 0:
            continue  # zero-mean inputs: no DC response (and z = 1 may be a pole of the floor states)
        X = np.linalg.solve(zi * I - A, B @ Uf[i])
        Yf[i] = Cs @ X + Ds @ Uf[i]
    Y = np.fft.irfft(Yf, n=N, axis=0)
    return Y, Yf


def evaluate(setup: FeAFSetup, W: np.ndarray, wa: np.ndarray, *, mismatch: Mismatch | None = None,
             harmonics_hz: Sequence[float] = HARMONICS_HZ, wa_passive: np.ndarray | None = None) -> Evaluation:
    """Exact steady-state harmonic attenuation of theta'' (seed Table 1), frozen weights.

    Passive: AVIS feedback and feedforward off, stage feedforward ``wa_passive`` (default
    ``wa``: converged) with PID.  Active: skyhook + ``W`` + ``wa``.  Reference only (the
    floor and noise add random content, see :func:`noisy_spectra`).
    """
    mismatch = Mismatch.seed_test(setup.model) if mismatch is None else mismatch
    T, fs = setup.T, setup.fs_hz
    period = 0.2
    N = int(round(period * fs))
    if abs(N * T - period) > 1e-9:
        raise ValueError(f"fs_hz = {fs} does not give an integer number of samples per reference period")
    t = np.arange(N) * T
    ref = reference_samples(t, T)
    Psi, Psi_a = basis_signals(setup, ref, np.zeros((N, len(setup.model.floor_inputs))))
    wa_p = wa if wa_passive is None else wa_passive
    res = {}
    for label, fb, Wuse, wuse in (("passive", False, np.zeros_like(W), wa_p), ("active", True, W, wa)):
        cl = closed_loop(setup, mismatch, avis_feedback=fb, with_filtered_error=False)
        ins, outs = list(cl.input_labels), list(cl.output_labels)
        U = np.zeros((N, cl.ninputs))
        U[:, [ins.index(f"ff_{a}") for a in AVIS_INPUTS]] = Psi @ Wuse.T
        U[:, ins.index("ff_F_a")] = Psi_a @ wuse
        U[:, ins.index("r")] = ref["r"]
        Y, Yf = _periodic_response(cl, U, [outs.index("theta_ddot_true"), outs.index("e_true")], T)
        res[label] = (Y, Yf)
    hk = np.array([int(round(f * period)) for f in harmonics_hz])
    amp = {lab: 2 * np.abs(res[lab][1][hk, 0]) / N for lab in res}
    e = res["active"][0][:, 1]
    return Evaluation(np.asarray(harmonics_hz, dtype=float), amp["passive"], amp["active"],
                      amp["passive"] / amp["active"], float(np.sqrt(np.mean(e**2))), float(np.max(np.abs(e))))


def psd_peak_attenuation(f_hz: np.ndarray, S_passive: np.ndarray, S_active: np.ndarray,
                         harmonics_hz: Sequence[float] = HARMONICS_HZ, half_width_bins: int = 1) -> np.ndarray:
    """Seed Table 1's measure: passive / active ratio of the PSD *peak heights* at each harmonic.

    The peak height is the largest PSD value within ``half_width_bins`` bins of the harmonic
    (Welch bins need not fall on it).  PSDs are powers, so this is a power ratio: the square
    of the amplitude ratio where both spectra are tone-dominated.  Where the active spectrum
    has reached its broadband floor (seed: "almost equal to the output noise after 10 Hz")
    the ratio depends on the resolution (a tone's PSD peak grows with the segment length, a
    broadband floor does not): quote it with the resolution.
    """
    f = np.asarray(f_hz, dtype=float)
    Sp, Sa = np.asarray(S_passive, dtype=float), np.asarray(S_active, dtype=float)
    if not (f.shape == Sp.shape == Sa.shape) or f.ndim != 1 or f.size < 3:
        raise ValueError(f"f_hz, S_passive and S_active must be 1-D of one length, got {f.shape}, {Sp.shape}, {Sa.shape}")
    if half_width_bins < 0:
        raise ValueError(f"half_width_bins must be >= 0, got {half_width_bins!r}")
    out = []
    for h in harmonics_hz:
        if not f[0] <= h <= f[-1]:
            raise ValueError(f"harmonic {h} Hz is outside the PSD's frequency range [{f[0]:g}, {f[-1]:g}] Hz")
        k = int(np.argmin(np.abs(f - h)))
        sl = slice(max(0, k - half_width_bins), k + half_width_bins + 1)
        out.append(np.max(Sp[sl]) / max(np.max(Sa[sl]), 1e-300))
    return np.asarray(out)


def table1(ev: Evaluation, spectra: dict) -> str:
    """Seed Table 1 next to ours: the exact amplitude ratio (noise-free steady state), its square,
    and the seed's own measure, the PSD peak-height ratio of the noisy record (:func:`noisy_spectra`)."""
    res = spectra["resolution_hz"]
    att = spectra["psd_attenuation"]
    rows = [f"  f [Hz]   amplitude ratio   its square   PSD peak ratio ({res:g} Hz bins)   seed Table 1 (PSD peaks)"]
    for f, a, p in zip(ev.harmonics_hz, ev.attenuation, att):
        s = SEED_TABLE1.get(float(f))
        rows.append(f"  {f:6.1f}   {a:15.3g}   {a**2:10.3g}   {p:27.3g}   {f'{s:.3g}' if s else '-':>24}")
    return "\n".join(rows)


def least_squares_weights(setup: FeAFSetup, *, mismatch: Mismatch | None = None, noise: Noise | None = None,
                          duration_s: float = 8.0, seed: int = 0, structure: str = "model",
                          skip_s: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """The best frozen weights this basis allows on the *true* (mismatched) plant, by least
    squares: an independent reference for what :func:`adapt` converges to.

    The frozen loop is linear in the weights, so every output is the W = 0 response plus one
    simulated response per adapted weight (mask of :func:`structure_mask`).  First the stage
    weights w_a minimise the true stage error e = r - delta_x (with the model's AVIS weights),
    then the AVIS weights minimise the true payload accelerations x1'', z1'', theta'' (each
    axis scaled by its W = 0 RMS, so the criterion has no units).  Same scenario signals as
    :func:`adapt` (floor, reference, sensor noise through the measured floor basis); the
    first ``skip_s`` are dropped (start-up).  This minimises the *output*; FeAF minimises the
    filtered error eps = PS^-1 y, the force-level residual, which weighs frequencies
    differently where the basis cannot represent everything.  Returns ``(W, w_a)``.
    """
    mismatch = Mismatch.seed_test(setup.model) if mismatch is None else mismatch
    noise = Noise() if noise is None else noise
    if not np.isfinite(duration_s) or not 0 <= skip_s < duration_s - 1.0:
        raise ValueError(f"need duration_s > skip_s + 1 s and skip_s >= 0, got {duration_s!r}, {skip_s!r}")
    T, fs, n, t, ref, a0, nse, Psi, Psi_a, _ = _scenario_signals(setup, duration_s, seed, noise)
    cl = closed_loop(setup, mismatch, avis_feedback=True, with_filtered_error=False)
    ins, outs = list(cl.input_labels), list(cl.output_labels)
    sel = [outs.index(o) for o in ("x1_ddot_true", "z1_ddot_true", "theta_ddot_true", "e_true")]
    A, B, C, D = (np.asarray(m, dtype=float) for m in (cl.A, cl.B, cl.C, cl.D))
    k0 = int(round(skip_s * fs))

    def response(U):
        return scipy.signal.dlsim((A, B, C[sel], D[sel], T), U)[1][k0:]

    def solve(cols, target):
        M = np.stack(cols, axis=1)
        sc = np.linalg.norm(M, axis=0) + 1e-300
        w, *_ = np.linalg.lstsq(M / sc, -target, rcond=None)
        return w / sc

    U_dist = np.zeros((n, cl.ninputs))
    U_dist[:, ins.index("r")] = ref["r"]
    U_dist[:, [ins.index(f"a0_{f}") for f in setup.model.floor_inputs]] = a0
    U_dist[:, [ins.index(f"n_{y}") for y in MEAS]] = nse
    avis = [ins.index(f"ff_{a}") for a in AVIS_INPUTS]
    # stage weights on the stage error, the AVIS on the model's weights
    U0 = U_dist.copy()
    U0[:, avis] = Psi @ setup.W0.T
    base = response(U0)[:, 3]
    cols = []
    for j in range(Psi_a.shape[1]):
        U = np.zeros((n, cl.ninputs))
        U[:, ins.index("ff_F_a")] = Psi_a[:, j]
        cols.append(response(U)[:, 3])
    wa = solve(cols, base)
    # AVIS weights on the payload accelerations
    U0 = U_dist.copy()
    U0[:, ins.index("ff_F_a")] = Psi_a @ wa
    base = response(U0)[:, :3]
    scale = np.sqrt(np.mean(base**2, axis=0)) + 1e-300
    mask = structure_mask(setup, structure)
    idx, cols = [], []
    for i, col in enumerate(avis):
        for j in range(Psi.shape[1]):
            if mask[i, j]:
                U = np.zeros((n, cl.ninputs))
                U[:, col] = Psi[:, j]
                cols.append((response(U)[:, :3] / scale).ravel())
                idx.append((i, j))
    w = solve(cols, (base / scale).ravel())
    W = np.zeros_like(setup.W0)
    for (i, j), v in zip(idx, w):
        W[i, j] = v
    return W, wa


def noisy_spectra(setup: FeAFSetup, W: np.ndarray, wa: np.ndarray, *, mismatch: Mismatch | None = None,
                  noise: Noise | None = None, duration_s: float = 8.0, seed: int = 1,
                  nperseg: int | None = None) -> dict:
    """Fig. 8 style: Welch PSDs of the measured theta'' and z1'' with floor and sensor noise,
    passive vs active (frozen weights), the floor PSD, and the output-noise limit (the
    measurement's response to the sensor noises alone).  Also the harmonic amplitudes of
    the measured theta'' estimated by synchronous averaging over whole periods (with the
    floor of that estimate), the stage error statistics, seed Table 1's measure
    ``psd_attenuation`` (:func:`psd_peak_attenuation` of theta'' at 5/15/25/35 Hz) with its
    ``resolution_hz`` (Welch, Hann window, ``nperseg`` samples, default 1 s), and seed Fig. 8's
    ``over_output_noise``: the median of active / output-noise theta'' PSD over
    :data:`BROADBAND_HZ`."""
    mismatch = Mismatch.seed_test(setup.model) if mismatch is None else mismatch
    noise = Noise() if noise is None else noise
    T, fs, n, t, ref, a0, nse, Psi, Psi_a, _ = _scenario_signals(setup, duration_s, seed, noise)
    nperseg = nperseg or int(fs)  # 1 Hz resolution
    out = {}
    for label, fb, Wuse in (("passive", False, np.zeros_like(W)), ("active", True, W), ("noise_only", True, W)):
        cl = closed_loop(setup, mismatch, avis_feedback=fb, with_filtered_error=False)
        ins, outs = list(cl.input_labels), list(cl.output_labels)
        U = np.zeros((n, cl.ninputs))
        if label != "noise_only":
            U[:, [ins.index(f"ff_{a}") for a in AVIS_INPUTS]] = Psi @ Wuse.T
            U[:, ins.index("ff_F_a")] = Psi_a @ wa
            U[:, ins.index("r")] = ref["r"]
            U[:, [ins.index(f"a0_{f}") for f in setup.model.floor_inputs]] = a0
        U[:, [ins.index(f"n_{y}") for y in MEAS]] = nse
        sel = [outs.index("theta_ddot"), outs.index("z1_ddot"), outs.index("e_true")]
        Cs = _ss(cl.A, cl.B, np.asarray(cl.C)[sel], np.asarray(cl.D)[sel], T, ins, ["th", "z", "e"], "sel")
        _, Y, _ = scipy.signal.dlsim((Cs.A, Cs.B, Cs.C, Cs.D, T), U)
        skip = int(fs)  # drop the first second (transients)
        Y = Y[skip:]
        f, S = scipy.signal.welch(Y[:, :2], fs=fs, nperseg=nperseg, axis=0)
        out[label] = {"theta_ddot": S[:, 0], "z1_ddot": S[:, 1]}
        if label != "noise_only":
            Np = int(round(0.2 * fs))
            m = (Y.shape[0] // Np) * Np
            per = Y[:m, 0].reshape(-1, Np)
            spec = np.fft.rfft(per, axis=1) * 2 / Np  # per-period harmonic estimates
            hk = [int(round(h * 0.2)) for h in HARMONICS_HZ]
            mean = spec[:, hk].mean(axis=0)
            floor_est = spec[:, hk].std(axis=0) / np.sqrt(per.shape[0])
            out[label]["harmonics"] = np.abs(mean)
            out[label]["harmonic_floor"] = np.abs(floor_est)
            e = Y[:, 2]
            out[label]["stage_error_rms_m"] = float(np.sqrt(np.mean(e**2)))
            out[label]["stage_error_peak_m"] = float(np.max(np.abs(e)))
    fa, Sa = scipy.signal.welch(a0[int(fs):], fs=fs, nperseg=nperseg, axis=0)
    out["floor"] = {"x0_ddot": Sa[:, 0], "z0_ddot": Sa[:, 1], "theta0_ddot": Sa[:, 2]}
    out["f_hz"] = f
    out["resolution_hz"] = fs / nperseg
    out["harmonics_hz"] = list(HARMONICS_HZ)
    out["psd_attenuation"] = psd_peak_attenuation(f, out["passive"]["theta_ddot"], out["active"]["theta_ddot"],
                                                  out["harmonics_hz"])
    band = (f > BROADBAND_HZ[0]) & (f < BROADBAND_HZ[1])
    out["over_output_noise"] = float(np.median(out["active"]["theta_ddot"][band] / out["noise_only"]["theta_ddot"][band]))
    return out


def converged_controller(setup: FeAFSetup, W: np.ndarray, wa: np.ndarray, rig_id: str = "stage-on-avis",
                         figures: dict | None = None) -> Controller:
    """The converged, fixed feedforward filter set as a continuous :class:`Controller`.

    Inputs: floor accelerations (m/s^2, rad/s^2) and the reference r, r', r'' (m, m/s,
    m/s^2); outputs: feedforward forces F_x, F_z, M, F_a (N, N m).  The floor branch is
    the weak-integrator realisation of eq. (17) with the learnt gains; the reference
    branch is static (W and w_a).  Exporting with Tustin reproduces the discrete basis
    filters used during adaptation.
    """
    from avis_design.controller import Signal

    model = setup.model
    floor = model.floor_inputs
    nf = len(floor)
    w = 2 * np.pi * setup.weak_integrator_hz
    I, Z = np.eye(nf), np.zeros((nf, nf))
    A = np.block([[-w * I, Z], [I, -w * I]])  # [v_hat, x_hat]
    ref_names = ("r", "r_dot", "r_ddot")
    B = np.hstack([np.vstack([I, Z]), np.zeros((2 * nf, 3))])
    C = np.zeros((4, 2 * nf))
    Dm = np.zeros((4, nf + 3))
    for j, name in enumerate(setup.basis_names):
        if name.endswith("_dot_hat"):
            C[:3, floor.index(name[:-8])] += W[:, j]
        elif name.endswith("_hat"):
            C[:3, nf + floor.index(name[:-4])] += W[:, j]
        else:
            Dm[:3, nf + ref_names.index(name)] += W[:, j]
    for j, name in enumerate(setup.stage_basis_names):
        Dm[3, nf + ref_names.index(name)] += wa[j]
    in_names = [f"{f}_ddot" for f in floor] + list(ref_names)
    in_units = [f"{u}/s^2" for u in model.floor_units] + ["m", "m/s", "m/s^2"]
    out_names = [*AVIS_INPUTS, STAGE_INPUT]
    out_units = [model.input_units[model.inputs.index(o)] for o in out_names]
    sys = control.ss(A, B, C, Dm, inputs=in_names, outputs=out_names, name="feaf")
    return Controller(sys=sys, kind="feaf", rig=rig_id,
                      inputs=tuple(Signal(nm, u) for nm, u in zip(in_names, in_units)),
                      outputs=tuple(Signal(nm, u) for nm, u in zip(out_names, out_units)),
                      figures=dict(figures or {}))


# --------------------------------------------------------------------------------------
# the controller file's adaptation section (run on line by avis_design.runtime.adaptive)
# --------------------------------------------------------------------------------------
ERROR_INPUTS = ("x1_ddot", "z1_ddot", "theta_ddot", "e_delta_x", "F_x_fb", "F_z_fb", "M_fb", "F_a_fb")


def _ss_section(A, B, C, D) -> dict:
    A, B, C, D = (np.asarray(m, dtype=float) for m in (A, B, C, D))
    nx = A.shape[0]
    return {"nx": int(nx), "A": A.reshape(nx, nx).tolist(), "B": B.reshape(nx, -1).tolist(),
            "C": C.reshape(-1, nx).tolist(), "D": D.tolist()}


def basis_filter_ss(setup: FeAFSetup) -> tuple[np.ndarray, ...]:
    """The basis functions as one discrete state space (A, B, C, D): inputs the measured floor
    accelerations and r (hold-interval average), r', r''; outputs Psi (``basis_names``) then
    Psi_a (``stage_basis_names``).  Per floor axis the two weak integrators of eq. (17)
    (``wi_filter``, Tustin) in cascade, realised in direct form II transposed like
    ``scipy.signal.lfilter``: states s1 (v-hat filter), s2 (x-hat filter)."""
    (b0, b1), (_, a1) = (np.asarray(c, dtype=float) for c in setup.wi_filter)
    floor = setup.model.floor_inputs
    nf = len(floor)
    ref_names = ("r", "r_dot", "r_ddot")
    g = b1 - a1 * b0
    A1 = np.array([[-a1, 0.0], [g, -a1]])       # v = s1 + b0 a;  x = b0 v + s2
    B1 = np.array([[g], [b0 * g]])
    Cv, Dv = np.array([1.0, 0.0]), b0
    Cx, Dx = np.array([b0, 1.0]), b0 * b0
    A = np.kron(np.eye(nf), A1)
    B = np.hstack([np.kron(np.eye(nf), B1), np.zeros((2 * nf, 3))])
    names = [*setup.basis_names, *setup.stage_basis_names]
    C = np.zeros((len(names), 2 * nf))
    D = np.zeros((len(names), nf + 3))
    for i, name in enumerate(names):
        if name.endswith("_dot_hat"):
            j = floor.index(name[:-8])
            C[i, 2 * j:2 * j + 2], D[i, j] = Cv, Dv
        elif name.endswith("_hat"):
            j = floor.index(name[:-4])
            C[i, 2 * j:2 * j + 2], D[i, j] = Cx, Dx
        else:
            D[i, nf + ref_names.index(name)] = 1.0
    return A, B, C, D


def error_filter_ss(setup: FeAFSetup) -> tuple[np.ndarray, ...]:
    """The filtered-error models S^-1 (eqs. 24, 28) as one discrete state space: inputs
    :data:`ERROR_INPUTS` (measured accelerations, e = r - delta_x, skyhook and PID commands),
    outputs the raw filtered errors [eps_x, eps_z, eps_M, eps_a] = [G~_i^-1 a - z^-1 W u_sky,
    w_L^2 G~_a^-1 e + z^-1 L u_pid] -- the signals :func:`closed_loop` outputs as
    ``epsi_*``/``eps_a``, here as a stand-alone filter of measured signals."""
    T = setup.T
    Wd = _diag_filter_ss(np.r_[0.0, setup.W_filter[0]], np.r_[setup.W_filter[1], 0.0], 3, T, list("abc"), list("abc"), "W")
    Ld = _diag_filter_ss(np.r_[0.0, setup.L_filter[0]], np.r_[setup.L_filter[1], 0.0], 1, T, ["a"], ["a"], "L")
    blocks = [(setup.Gi_inv, 1.0, 0), (setup.Ga_inv, 1.0, 3), (Wd, -1.0, 0), (Ld, 1.0, 3)]
    mats = [tuple(np.asarray(m, dtype=float) for m in (s.A, s.B, s.C, s.D)) for s, _, _ in blocks]
    # W and L in observable (transposed) form, i.e. direct form II transposed: the controllable
    # form's states are the input through 1/a(z) (two poles near z = 1: 1e3 x the output), and
    # the filtered error would be a small difference of large terms (measured: 70x cancellation)
    mats[2:] = [(A_.T, C_.T, B_.T, D_.T) for A_, B_, C_, D_ in mats[2:]]
    nx = sum(m[0].shape[0] for m in mats)
    A, B = np.zeros((nx, nx)), np.zeros((nx, 8))
    C, D = np.zeros((4, nx)), np.zeros((4, 8))
    ox, ou = 0, 0
    for (Ab, Bb, Cb, Db), (_, sign, oy) in zip(mats, blocks):
        n, m, p = Ab.shape[0], Bb.shape[1], Cb.shape[0]
        A[ox:ox + n, ox:ox + n] = Ab
        B[ox:ox + n, ou:ou + m] = Bb
        C[oy:oy + p, ox:ox + n] = sign * Cb
        D[oy:oy + p, ou:ou + m] = sign * Db
        ox, ou = ox + n, ou + m
    return A, B, C, D


def adaptation_section(setup: FeAFSetup, run: FeAFRun, W_init: np.ndarray | None = None,
                       wa_init: np.ndarray | None = None) -> dict:
    """The controller file's ``adaptation`` entry (kind ``"feaf"``) for continuing ``run`` on line.

    Holds the basis filters (:func:`basis_filter_ss`), the S^-1 models
    (:func:`error_filter_ss`), per loop ("avis": outputs F_x, F_z, M over Psi; "stage": F_a
    over Psi_a) the basis scaling of ``run``, the initial weights (physical units; default
    the converged weights of ``run``), the adapted-weight mask, the regressor filter (W or L),
    the error sign (the stage error e = r - delta enters with -1, eq. 26 with u = +Psi w) and
    the step size; plus the gain law and its parameters, warm-up, modified error and the
    divergence bound, all as :func:`adapt` used them.  Schema: docs/controller_file.md.
    """
    st = run.settings
    W = run.W_converged if W_init is None else np.asarray(W_init, dtype=float)
    wa = run.wa_converged if wa_init is None else np.asarray(wa_init, dtype=float)
    model = setup.model
    n_psi = len(setup.basis_names)
    mask = structure_mask(setup, st["structure"])
    units = {a: model.input_units[model.inputs.index(a)] for a in (*AVIS_INPUTS, STAGE_INPUT)}
    err_units = ["m/s^2", "m/s^2", "rad/s^2", "m", *(units[a] for a in AVIS_INPUTS), units[STAGE_INPUT]]
    filt = lambda ba: {"b": [float(x) for x in ba[0]], "a": [float(x) for x in ba[1]]}  # noqa: E731
    groups = [
        {"name": "avis", "outputs": [0, 1, 2], "basis": list(range(n_psi)), "basis_names": list(setup.basis_names),
         "basis_scale": [float(x) for x in st["basis_scale"]], "initial_weights": W.tolist(),
         "adapt_mask": mask.tolist(), "error_sign": 1.0, "regressor_filter": filt(setup.W_filter),
         "mu": float(st["mu"])},
        {"name": "stage", "outputs": [3], "basis": list(range(n_psi, n_psi + len(setup.stage_basis_names))),
         "basis_names": list(setup.stage_basis_names), "basis_scale": [float(x) for x in st["stage_basis_scale"]],
         "initial_weights": [wa.tolist()], "adapt_mask": [[True] * len(setup.stage_basis_names)],
         "error_sign": -1.0, "regressor_filter": filt(setup.L_filter), "mu": float(st["mu_stage"])},
    ]
    return {
        "kind": "feaf",
        "fs_hz": float(setup.fs_hz),
        "law": st["law"],
        "law_parameters": {"lam": float(st["lam"]), "p0": float(st["p0"]), "q": float(st["q"]), "r": float(st["r"])},
        "modified_error": bool(st["modified"]),
        "warmup_samples": max(1, int(round(st["warmup_s"] * setup.fs_hz))),
        "divergence_factor": float(st["divergence_factor"]),
        "error_names": list(ERROR_INPUTS),
        "error_units": err_units,
        "basis_filter": _ss_section(*basis_filter_ss(setup)),
        "error_filter": _ss_section(*error_filter_ss(setup)),
        "groups": groups,
    }
