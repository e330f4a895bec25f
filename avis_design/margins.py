"""Stability margins of feedback loops: classical, disk, and multivariable margins.

Convention
----------
``L`` is the *loop transfer with negative feedback*: the loop is ``u = -L e`` closed
around a unit summing junction, ``S = (I + L)^-1``, ``T = L (I + L)^-1``.  With this
package's :class:`~avis_design.controller.Controller` (``u = K y``, the sign inside ``K``)
and a plant ``P`` (``y = P u``), the loop broken at the plant input is ``L = -K P`` and at
the plant output ``L = -P K`` (:func:`loop_transfer`).  Frequencies in rad/s, phases in
degrees, gains as absolute factors (not dB).

Continuous and discrete loops
-----------------------------
Every function takes a continuous loop (``dt = 0``) or a discrete one (``dt > 0`` in s;
``dt = True``, an unspecified sampling time, counts as ``dt = 1`` and its frequencies are in
rad/sample).  A discrete loop is evaluated at ``z = exp(j w dt)`` on ``0 < w <= pi/dt`` (the
Nyquist frequency; above it the response repeats, so a crossing there would be an alias),
``dt`` is kept by every loop built here (:func:`loop_at_a_time`, :func:`sensitivity`), and
the closed loop is stable when every pole of ``(I + L)^-1`` has ``|z| < 1`` (``Re p < 0``
in continuous time).  Stability is decided with a tolerance relative to the scale of the
closed-loop state matrix, ``tol = 1000 eps ||A||_1`` (discrete: ``1000 eps max(1, ||A||_1)``
around ``|z| = 1``): a pole within ``tol`` of the boundary is *marginal* (rounding could
flip the verdict) and is refused like an unstable one, with "marginal" in the message.

Phase-margin sign convention
----------------------------
:func:`classical_margins` reports ``phase_margin_deg = 180 - |arg L(j w_c)|`` with
``arg`` in (-180, 180], a distance in [0, 180] to the critical point.  MATLAB's
``margin``/``allmargin`` and python-control's ``stability_margins`` report the *signed*
``180 + arg L(j w_c)`` (python-control: ``mod(arg L, 360) - 180``, in [-180, 180)).  For the
usual phase lag (``arg L`` in (-180, 0]) the values agree; when ``L(j w_c)`` lies in the
upper half plane (``arg L`` in (0, 180)) theirs is negative and ours is its absolute value.
Neither is a stability test.  Phase crossovers include ``w = 0`` (``L(0)`` real negative;
MATLAB's ``margin`` reports these too) and, for a discrete loop, the Nyquist frequency
(``L(-1)`` real negative); a crossing reached only as ``w -> inf`` in continuous time (a
negative feedthrough) is not reported (the disk margins cover it).

Who does what
-------------
* Our own code: the crossover search (dense log grid + ``scipy.optimize.brentq``
  refinement of every sign change of ``|L| - 1`` and ``Im L``, so several crossings are
  all found), disk margins, loop-at-a-time breaking (``L_i = 1/S_ii - 1`` in state space)
  and the singular-value margins.  The loop of named controllers on a labelled plant
  (:func:`wired_loop_transfer`, :func:`rig_loop_transfer`, the wiring convention of
  :mod:`avis_design.closed_loop`) is the one loop every caller breaks: the margin functions,
  the design figures and the report's Bode plots per loop (``report.loop_gains`` evaluates
  :func:`loop_at_a_time` of it).
* :func:`avis_design.synthesis.hinf_norm` (our Hamiltonian iteration): the exact
  H-infinity norms in the disk margins.
* scipy: ``optimize.minimize`` (Nelder-Mead) for the D-scales of the multiloop margin.
* :func:`avis_design.robust.mussv` (our mu lower-bound power iteration): the destabilising
  perturbation that bounds the simultaneous input/output margin from above
  (:func:`disk_margin_io`); :func:`avis_design.robust.dfit.dfit` (our magnitude fit) for
  the dynamic D-scales, python-control ``c2d`` (Tustin) to carry them to a discrete loop.
* python-control: LTI containers, frequency responses, ``feedback``.

Disk margins (Seiler, Packard & Gahinet, "An introduction to disk margins",
IEEE Control Systems Magazine 40(5), 2020)
------------------------------------------------------------------------------
The loop tolerates every multiplicative perturbation ``f`` in the disk
``D(alpha, sigma) = { (1 + (1 - sigma)/2 delta) / (1 - (1 + sigma)/2 delta) : |delta| < alpha }``
iff ``alpha < alpha_max = 1 / || S + (sigma - 1)/2 I ||_inf``.  ``sigma`` is the skew:
``sigma = 0`` (default, symmetric/balanced) gives ``alpha_max = 1/||(S - T)/2||_inf``
and gain interval ``[(2 - alpha)/(2 + alpha), (2 + alpha)/(2 - alpha)]``, phase
``+-2 atan(alpha/2)``; ``sigma = 1`` is ``1/||S||`` (the modulus margin), ``sigma = -1``
is ``1/||T||``.  For MIMO loops ``"loop-at-a-time"`` perturbs one channel with the
others closed; ``"unstructured"`` uses the maximum singular value, i.e. the margin for a
full complex perturbation matrix, a conservative (lower) bound of the simultaneous
multiloop disk margin.  ``"multiloop"`` (:func:`disk_margin_multiloop`) is that
simultaneous margin for independent (diagonal) perturbations ``f_i`` in every channel:
``alpha = 1/mu_Delta(S + (sigma - 1)/2 I)`` with ``Delta`` diagonal complex.  We bound mu
from above by ``min_D ||D (S + (sigma-1)/2 I) D^-1||_inf`` over constant positive diagonal
``D`` (Osborne balancing at the peak frequency, repeated, then a short Nelder-Mead polish
on ``log D`` against a frequency grid; the exact norm for the D found): the returned
alpha is a guaranteed lower bound, and it is invariant under the units of the channels
(N vs N m), which the unstructured margin is not.  A constant D can be conservative when
the best scaling changes with frequency; ``dynamic_order > 0`` also tries a diagonal
``D(s)`` fitted to the frequency-wise Osborne scalings (stable, minimum phase, so it
commutes with the diagonal perturbation and the exact norm of ``D M D^-1`` is again a
guaranteed bound).

Simultaneous input and output margins (MATLAB ``diskmargin(P, C)``, "MMIO")
--------------------------------------------------------------------------
:func:`disk_margin_io` perturbs every plant input *and* every plant output at once, each
channel by its own ``f_k`` in ``D(alpha, sigma)``.  With ``C = -K`` (negative feedback) and
``Lb = [[0, C], [-P, 0]]`` (channels: the ``nu`` plant inputs, then the ``ny`` outputs),
``(I + Lb)^-1 = [[S_i, -S_i C], [S_o P, S_o]]`` (``S_i = (I + C P)^-1``,
``S_o = (I + P C)^-1``) and writing each ``f_k = 1 + delta_k (1 - (1 + sigma)/2 delta_k)^-1``
as a feedback around ``delta_k`` shows that the perturbed loop is the loop of
``M = (I + Lb)^-1 + (sigma - 1)/2 I`` with ``Delta = diag(delta_in, delta_out)`` (all
independent complex scalars).  So the margin is ``1/mu_Delta(M)``: the multiloop margin of
``Lb``, bounded below by a constant or fitted dynamic D-scaling (guaranteed) and above by
a perturbation that destabilises (mu lower bound, with its ``Delta`` as certificate).  The
scale between an input and an output channel is the ratio of controller and plant gains,
which changes with frequency: there the dynamic D matters (on the SISO loop of the tests
the constant D gives 0.22, the fitted D 0.791, mu 0.794).

Singular-value margins (Lehtomaki, Sandell & Athans, IEEE TAC 26(1), 1981)
--------------------------------------------------------------------------
If ``beta = min_w sigma_min(I + L(jw))`` then simultaneous, independent gain changes in
every channel within ``[1/(1 + beta), 1/(1 - beta)]``, or phase changes within
``+-2 asin(beta/2)``, keep the loop stable (for ``beta < 1``; the upper gain bound is
infinite for ``beta >= 1``).

Arguments
---------
Every public function checks its arguments on entry (:mod:`avis_design.validate`): loops and
plants are LTI systems with finite matrices (entries up to 1e150; transfer functions with
finite coefficients), frequency grids are finite, positive and strictly increasing, skews
finite, counts integers; a bad argument raises :class:`~avis_design.validate.InputError`
(a ``ValueError``) naming it.  So does an unstable or marginal loop given to a disk or sigma
margin, and a frequency above the Nyquist frequency of a discrete loop.  A numerical step of
our own that fails (non-finite eigenvalues or frequency response on a valid loop) raises
:class:`MarginComputationError`, a ``numpy.linalg.LinAlgError``, never an InputError; no
function here evaluates a frequency response at a non-finite frequency.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control
import numpy as np
from scipy.optimize import brentq

from avis_design import validate as _v
from avis_design.synthesis.norms import MAX_ENTRY, as_ss, hinf_norm

#: Largest frequency grid a margin search accepts (points).
MAX_GRID = 10_000_000


def _loop(L, name: str = "L") -> control.StateSpace:
    return _v.lti(L, name, max_abs=MAX_ENTRY)


def _sigma(sigma) -> float:
    return _v.real(sigma, "sigma")

__all__ = ["ClassicalMargins", "DiskMargin", "classical_margins", "classical_margins_loop_at_a_time",
           "disk_margin", "disk_margins_loop_at_a_time",
           "disk_margin_unstructured", "sigma_margins", "SigmaMargins", "loop_transfer", "loop_at_a_time",
           "sensitivity", "disk_gain_phase", "disk_margin_multiloop", "MultiloopDiskMargin",
           "LoopMargins", "rig_loop_margins", "rig_loop_transfer", "rig_controller_plant", "wired_loop_transfer",
           "closed_loop_stability", "STABILITY_RTOL", "MarginComputationError",
           "io_loop_transfer", "disk_margin_io", "IODiskMargin"]


class MarginComputationError(np.linalg.LinAlgError):
    """A numerical step of a margin computation failed on a valid loop (not bad input)."""


#: Relative tolerance of the stability verdicts (times the scale of the state matrix).
STABILITY_RTOL = 1e3 * np.finfo(float).eps


def _timebase(sys) -> tuple[bool, float]:
    """``(discrete, dt)``: dt in s for a discrete system (1.0 for ``dt = True``), 0.0 else."""
    dt = sys.dt
    if dt is None or dt is False or (dt is not True and dt == 0):
        return False, 0.0
    return True, 1.0 if dt is True else float(dt)


def _nyquist(sys) -> float | None:
    """Nyquist frequency ``pi/dt`` (rad/s) of a discrete system, None for continuous time."""
    discrete, dt = _timebase(sys)
    if not discrete:
        return None
    nyq = math.pi / dt
    while nyq * dt > math.pi:  # rounded down so that w * dt <= pi holds in floating point
        nyq = math.nextafter(nyq, 0.0)
    return nyq


def _grid(sys, n: int = 4000) -> np.ndarray:
    """Log grid from 1e-3 x the slowest to 1e3 x the fastest pole (rad/s); a discrete system's
    poles count as ``|log z| / dt`` and its grid ends exactly at the Nyquist frequency."""
    ss = as_ss(sys)
    p = np.linalg.eigvals(np.asarray(ss.A, dtype=float)) if ss.nstates else np.array([])
    nyq = _nyquist(ss)
    if nyq is not None:
        dt = math.pi / nyq
        with np.errstate(divide="ignore", invalid="ignore"):
            mags = np.abs(np.log(p[p != 0].astype(complex))) / dt
        mags = mags[np.isfinite(mags) & (mags > 0)]
        lo = min(mags.min() if mags.size else nyq, nyq) * 1e-3
        w = np.logspace(math.log10(lo), math.log10(nyq), n)
        w[-1] = nyq
        return w
    z = np.abs(p)
    z = z[np.isfinite(z) & (z > 0)]
    lo = (z.min() if z.size else 1.0) * 1e-3
    hi = (z.max() if z.size else 1.0) * 1e3
    return np.logspace(math.log10(lo), math.log10(hi), n)


def _check_grid(sys, w, name: str = "w") -> np.ndarray:
    """A user grid must stay at or below the Nyquist frequency of a discrete system."""
    nyq = _nyquist(sys)
    if nyq is not None and w[-1] > nyq * (1 + 1e-12):
        raise _v.InputError(f"{name}: {w[-1]:g} rad/s is above the Nyquist frequency pi/dt = {nyq:g} rad/s "
                            "of the discrete loop (the response there is an alias)", name)
    return w


def _resp(sys, w) -> np.ndarray:
    """SISO frequency response at ``w`` (rad/s, finite; a discrete system's ``w`` is clipped to
    ``pi/dt``, which a grid end or a root-finder step may pass by rounding)."""
    w = np.atleast_1d(np.asarray(w, dtype=float))
    if not np.all(np.isfinite(w)):
        raise MarginComputationError(f"frequency response requested at a non-finite frequency {w[~np.isfinite(w)][0]}")
    nyq = _nyquist(sys)
    if nyq is not None:
        w = np.minimum(w, nyq)
    return np.atleast_1d(np.squeeze(control.frequency_response(sys, w).complex))


def _value_at(sys, point: complex) -> complex | None:
    """SISO ``D + C (point I - A)^-1 B`` (``point`` = 0 in s or +-1 in z); None at a pole."""
    A, B, C, D = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C, sys.D))
    if A.size == 0:
        return complex(D[0, 0])
    X = point * np.eye(A.shape[0]) - A
    s = np.linalg.svd(X, compute_uv=False)
    if s[-1] <= STABILITY_RTOL * max(1.0, s[0]):
        return None
    return complex(D[0, 0] + (C @ np.linalg.solve(X, B))[0, 0])


@dataclass(frozen=True)
class ClassicalMargins:
    """Classical margins of a SISO loop ``L`` (negative feedback).

    gain_margin : smallest factor ``k > 1`` with ``1 + k L(jw) = 0`` at a phase crossover
        (``inf`` if none); gain_margin_low : largest ``k < 1`` (``0`` if none; a
        conditionally stable loop has one).
    phase_margin_deg : smallest phase change (either sign, deg) that puts ``L`` on -1 at a
        gain crossover, ``180 - |arg L|`` with ``arg L`` in (-180, 180]; ``inf`` if ``|L|``
        never crosses 1.  It is a distance, not a stability test: check closed-loop
        stability separately (the disk margins below refuse unstable loops).
    gain_crossovers, phase_crossovers : all crossings found, rad/s, increasing; the phase
        crossovers include ``0`` when ``L(0)`` is real negative and, discrete, ``pi/dt``
        when ``L(-1)`` is.
    """

    gain_margin: float
    gain_margin_low: float
    phase_margin_deg: float
    gain_crossovers: tuple
    phase_crossovers: tuple
    wgc: float  # crossover of the phase margin, rad/s (nan if none)
    wpc: float  # phase crossover of the gain margin, rad/s (nan if none)


def _crossings(fun, w):
    vals = fun(w)
    out = []
    ok = np.isfinite(vals[:-1]) & np.isfinite(vals[1:])
    for k in np.nonzero(ok & (np.sign(vals[:-1]) * np.sign(vals[1:]) < 0))[0]:
        a, b = math.log(w[k]), math.log(w[k + 1])
        f = lambda lw: float(fun(np.array([math.exp(lw)]))[0])  # noqa: E731
        fa, fb = f(a), f(b)
        if not (np.isfinite(fa) and np.isfinite(fb)) or fa * fb > 0:
            continue  # a pole on the axis between grid points, not a crossing
        x = math.exp(brentq(f, a, b, xtol=1e-13))
        if abs(fun(np.array([x]))[0]) < 1e-6 * (1 + abs(fa) + abs(fb)):
            out.append(x)
    return out


def _sampled_crossings(w, f):
    """Zero crossings of the sampled real ``f``, interpolated linearly in ``log w``: a list
    of ``(k, t, w_x)`` (segment, fraction in it, crossing frequency)."""
    out = []
    for k in np.nonzero(np.sign(f[:-1]) * np.sign(f[1:]) < 0)[0]:
        t = f[k] / (f[k] - f[k + 1])
        out.append((int(k), float(t), float(np.exp(np.log(w[k]) + t * (np.log(w[k + 1]) - np.log(w[k]))))))
    return out


def _margins_from_crossings(gcs, pcs) -> ClassicalMargins:
    """The margins of gain crossovers ``gcs`` and phase crossovers ``pcs`` (lists of
    ``(w, L(jw))``; ``pcs`` only the real negative ones), in the conventions of
    :class:`ClassicalMargins`."""
    pcs = sorted(pcs, key=lambda t: t[0])
    gm_hi, gm_lo, wpc = np.inf, 0.0, float("nan")
    for x, v in pcs:
        k = 1.0 / abs(v)
        if k > 1 and k < gm_hi:
            gm_hi, wpc = k, x
        if k < 1:
            gm_lo = max(gm_lo, k)
    pm, wgc = np.inf, float("nan")
    for x, v in gcs:
        ph = math.degrees(np.angle(v))
        m = 180.0 - abs((ph + 180.0) % 360.0 - 180.0)
        if m < pm:
            pm, wgc = m, x
    return ClassicalMargins(float(gm_hi), float(gm_lo), float(pm), tuple(float(x) for x, _ in gcs),
                            tuple(float(x) for x, _ in pcs), wgc, wpc)


def _classical_margins_sampled(L: control.FrequencyResponseData) -> ClassicalMargins:
    """:func:`classical_margins` of a SISO frequency response known at samples only: the
    crossings are interpolated linearly in ``log w`` (real part at a phase crossover,
    phase at a gain crossover), nothing outside the sampled band is seen."""
    if L.ninputs != 1 or L.noutputs != 1:
        raise _v.InputError(f"L: classical_margins needs a SISO loop, got {L.noutputs}x{L.ninputs}", "L")
    w = _v.frequencies(np.asarray(L.omega, float), "L.omega", min_points=2)
    v = np.asarray(L.frdata, complex).reshape(-1)
    if not np.all(np.isfinite(v)):
        raise _v.InputError("L: the frequency response has non-finite values", "L")
    pcs = []
    for k, t, x in _sampled_crossings(w, v.imag):
        re = v[k].real + t * (v[k + 1].real - v[k].real)
        if re < 0:
            pcs.append((x, complex(re)))
    gcs = []
    for k, t, x in _sampled_crossings(w, np.abs(v) - 1.0):
        ph = np.angle(v[k]) + t * np.angle(v[k + 1] / v[k])
        gcs.append((x, complex(np.exp(1j * ph))))
    return _margins_from_crossings(gcs, pcs)


def classical_margins(L, w: np.ndarray | None = None) -> ClassicalMargins:
    """Gain and phase margins of the SISO loop ``L`` (any python-control LTI, continuous or
    discrete, or a measured ``FrequencyResponseData``).

    ``w``: search grid, rad/s (default 4000 log points from 1e-3 x the slowest to 1e3 x
    the fastest pole, a discrete loop's ending at the Nyquist frequency ``pi/dt``; given:
    positive, strictly increasing, at least 2 points, not above ``pi/dt``).  Every crossing on
    the grid is refined to 1e-13 relative accuracy.  Phase crossovers at ``w = 0`` (``L(0)``
    real negative, no pole there) and, discrete, at ``pi/dt`` (``L(-1)`` real negative) are
    added from the exact values there.  A ``FrequencyResponseData`` loop is searched on its
    own samples (``w`` must be None), crossings interpolated linearly in ``log w``.  Phase sign
    convention: module docstring.
    """
    if isinstance(L, control.FrequencyResponseData):
        if w is not None:
            raise _v.InputError("w: a FrequencyResponseData loop is searched on its own frequencies; "
                                "give w = None", "w")
        return _classical_margins_sampled(L)
    Ls = _loop(L)
    if not isinstance(L, control.LTI):
        L = Ls
    if Ls.ninputs != 1 or Ls.noutputs != 1:
        raise _v.InputError(f"L: classical_margins needs a SISO loop, got {Ls.noutputs}x{Ls.ninputs}", "L")
    nyq = _nyquist(Ls)
    w = _grid(Ls) if w is None else _check_grid(Ls, _v.frequencies(w, "w", min_points=2, limit=MAX_GRID))

    def imag(x):
        v = _resp(L, x).imag
        # L(exp(j pi)) = L(-1) is real: pin the Nyquist end to 0 so that rounding there is no
        # crossing (the exact value is taken below)
        return np.where(x >= nyq * (1 - 1e-12), 0.0, v) if nyq is not None else v

    gcs = [(x, _resp(L, x)[0]) for x in _crossings(lambda x: np.abs(_resp(L, x)) - 1.0, w)]
    pcs = [(x, _resp(L, x)[0]) for x in _crossings(imag, w)]
    ends = [(0.0, _value_at(Ls, 1.0 if nyq is not None else 0.0))]
    if nyq is not None:
        ends.append((nyq, _value_at(Ls, -1.0)))
    pcs = [(x, v) for x, v in pcs if v.real < 0]
    pcs += [(x, complex(v.real)) for x, v in ends if v is not None and v.real < 0]
    return _margins_from_crossings(gcs, pcs)


def sensitivity(L) -> control.StateSpace:
    """``S = (I + L)^-1`` as a StateSpace (same size as ``L``, square, finite)."""
    L = _loop(L)
    if L.ninputs != L.noutputs:
        raise _v.InputError(f"L: loop transfer must be square, got {L.noutputs}x{L.ninputs}", "L")
    n = L.ninputs
    return control.feedback(control.ss(np.zeros((0, 0)), np.zeros((0, n)), np.zeros((n, 0)), np.eye(n)), L, sign=-1)


def loop_transfer(plant, K, *, at: str = "input") -> control.StateSpace:
    """Negative-feedback loop transfer of plant ``y = P u`` with controller ``u = K y``.

    ``at="input"``: ``L = -K P`` (broken at the actuators, size nu x nu);
    ``at="output"``: ``L = -P K`` (broken at the sensors, ny x ny).
    ``K`` may be a :class:`~avis_design.controller.Controller` (its ``sys`` is used).
    ``K`` must be ``nu x ny`` for a ``ny x nu`` plant (InputError otherwise).
    """
    at = _v.choice(at, "at", ("input", "output"))
    Ks = _loop(getattr(K, "sys", K), "K")
    P = _loop(plant, "plant")
    if Ks.ninputs != P.noutputs or Ks.noutputs != P.ninputs:
        raise _v.InputError(f"K: must be {P.ninputs}x{P.noutputs} for a {P.noutputs}x{P.ninputs} plant, "
                            f"got {Ks.noutputs}x{Ks.ninputs}", "K")
    if at == "input":
        return -1.0 * (Ks * P)
    return -1.0 * (P * Ks)


def closed_loop_stability(S) -> tuple[str, float, float]:
    """Stability verdict of the closed loop ``S`` (any LTI, continuous or discrete).

    Returns ``(verdict, rho, tol)``: ``rho`` is ``max Re p`` (continuous, 1/s) or ``max |p|``
    (discrete) over the poles of ``S``; ``tol = STABILITY_RTOL * ||A||_1`` (discrete: times
    ``max(1, ||A||_1)``).  ``verdict`` is ``"stable"`` (``rho < -tol``, resp. ``< 1 - tol``),
    ``"unstable"`` (``rho > tol``, resp. ``> 1 + tol``) or ``"marginal"`` (within ``tol`` of
    the boundary: rounding could flip it).  A system without states is stable (``rho`` -inf,
    resp. 0).  Non-finite eigenvalues raise :class:`MarginComputationError`.
    """
    S = _loop(S, "S")
    discrete, _ = _timebase(S)
    A = np.asarray(S.A, dtype=float)
    if A.size == 0:
        return "stable", (0.0 if discrete else -math.inf), 0.0
    try:
        p = np.linalg.eigvals(A)
    except np.linalg.LinAlgError as exc:
        raise MarginComputationError(f"closed-loop poles: eigenvalue computation failed ({exc})") from exc
    if not np.all(np.isfinite(p)):
        raise MarginComputationError("closed-loop poles: non-finite eigenvalues of a finite state matrix")
    scale = float(np.linalg.norm(A, 1))
    if discrete:
        rho, tol = float(np.max(np.abs(p))), STABILITY_RTOL * max(1.0, scale)
        gap = rho - 1.0
    else:
        rho, tol = float(np.max(p.real)), STABILITY_RTOL * scale
        gap = rho
    verdict = "stable" if gap < -tol else ("unstable" if gap > tol else "marginal")
    return verdict, rho, tol


def _check_stable_loop(S):
    verdict, rho, tol = closed_loop_stability(S)
    if verdict == "stable":
        return
    what = "max |z|" if _timebase(S)[0] else "max Re p"
    if verdict == "marginal":
        raise _v.InputError(f"L: the closed loop (I + L)^-1 is not stable (marginal: {what} = {rho:.6g} lies within "
                            f"the rounding tolerance {tol:.2g} of the stability boundary): margins are undefined", "L")
    raise _v.InputError(f"L: the closed loop (I + L)^-1 is not stable ({what} = {rho:.6g}): margins are undefined "
                        "(all zero)", "L")


@dataclass(frozen=True)
class DiskMargin:
    """Disk margin ``alpha`` with skew ``sigma``, its gain interval and phase margin.

    gain_interval : ``(g_min, g_max)`` factors; g_max may be inf.
    phase_margin_deg : largest phase change (either sign) inside the disk.
    frequency : rad/s where ``|S + (sigma - 1)/2|`` peaks (the critical frequency).
    """

    alpha: float
    sigma: float
    gain_interval: tuple
    phase_margin_deg: float
    frequency: float


def disk_gain_phase(alpha: float, sigma: float = 0.0) -> tuple[tuple[float, float], float]:
    """Gain interval and phase margin (deg) covered by the disk ``D(alpha, sigma)``.

    ``alpha`` >= 0 (inf allowed: a loop without a finite margin), ``sigma`` finite."""
    a = _v.real(alpha, "alpha", finite=False, nonnegative=True)
    s = _sigma(sigma)
    gmin = (2 - a * (1 - s)) / (2 + a * (1 + s))
    gmax = (2 + a * (1 - s)) / (2 - a * (1 + s)) if a * (1 + s) < 2 else np.inf
    gmin = max(gmin, 0.0) if a * (1 - s) <= 2 else 0.0
    if not np.isfinite(gmax):
        # disk is a half plane Re f > gmin (a(1+s) = 2) or the exterior of a disk: take the
        # half-plane / exterior crossing of the unit circle
        c = gmin
        pm = 180.0 if c <= -1 else math.degrees(math.acos(min(1.0, c)))
        return (gmin, gmax), pm
    c, r = 0.5 * (gmin + gmax), 0.5 * (gmax - gmin)
    if c <= 0:
        return (gmin, gmax), 180.0
    cosphi = (1 + c * c - r * r) / (2 * c)
    pm = 180.0 if cosphi <= -1 else (0.0 if cosphi >= 1 else math.degrees(math.acos(cosphi)))
    return (gmin, gmax), pm


def _freq_matrices(M, ws) -> np.ndarray:
    """``M(j w)`` stacked as ``(len(ws), p, m)``; ``w = inf`` (continuous: the feedthrough
    ``D``, where :func:`hinf_norm` reports a peak reached only as ``w -> inf``) allowed,
    NaN refused (MarginComputationError); the result is checked finite."""
    ws = np.atleast_1d(np.asarray(ws, dtype=float))
    if np.any(np.isnan(ws)) or (np.any(np.isinf(ws)) and _timebase(M)[0]):
        raise MarginComputationError(f"frequency response requested at a non-finite frequency ({ws})")
    out = np.empty((ws.size, M.noutputs, M.ninputs), dtype=complex)
    fin = np.isfinite(ws)
    if np.any(fin):
        r = np.asarray(control.frequency_response(M, ws[fin]).complex).reshape(M.noutputs, M.ninputs, -1)
        out[fin] = np.moveaxis(r, 2, 0)
    out[~fin] = np.asarray(M.D, dtype=float)
    if not np.all(np.isfinite(out)):
        raise MarginComputationError("the frequency response of a stable loop is not finite on the grid")
    return out


def _margin_on(M, w) -> tuple[float, float]:
    """``(alpha, w_peak)`` with ``alpha = 1/max_w sigma_max(M(j w))`` over the given ``w``."""
    g = np.linalg.norm(_freq_matrices(M, w), 2, axis=(1, 2))
    k = int(np.argmax(g))
    return (np.inf if g[k] == 0 else 1.0 / float(g[k])), float(w[k])


def _frequency_arg(S, w):
    return None if w is None else _check_grid(S, _v.frequencies(w, "w", limit=MAX_GRID))


def disk_margin(L, sigma: float = 0.0, *, w=None) -> DiskMargin:
    """Disk margin of a SISO loop, or the unstructured (max singular value) one of a MIMO loop.

    ``alpha = 1 / ||S + (sigma - 1)/2 I||_inf`` (exact, :func:`hinf_norm`); raises ValueError
    if the loop is unstable or marginal.  ``w`` (rad/s, optional, positive, increasing, not
    above ``pi/dt``): the smallest frequency-wise margin ``1/sigma_max(S(jw) + (sigma-1)/2 I)``
    over these frequencies only (an upper bound of the true margin; one frequency gives the
    margin at that frequency, Seiler et al. 2020, frequency-dependent disk margin).
    """
    sigma = _sigma(sigma)
    S = sensitivity(L)
    w = _frequency_arg(S, w)
    _check_stable_loop(S)
    n = S.ninputs
    M = S + (sigma - 1) / 2 * np.eye(n) if n > 1 else S + (sigma - 1) / 2
    if w is not None:
        alpha, wpk = _margin_on(M, w)
    else:
        peak, wpk = hinf_norm(M)
        alpha = np.inf if peak == 0 else 1.0 / peak
    gi, pm = disk_gain_phase(alpha, sigma)
    return DiskMargin(float(alpha), float(sigma), gi, pm, float(wpk))


disk_margin_unstructured = disk_margin


def loop_at_a_time(L) -> list[control.StateSpace]:
    """SISO loops ``L_i`` seen at channel ``i`` with every other channel closed.

    ``1/(1 + L_i) = S_ii``, so ``L_i = S_ii^-1 - 1``; computed in state space
    (``S_ii`` has feedthrough 1 for a proper ``L`` with ``D_L = 0``; in general
    ``D = (1 + D_L)^-1 _ii`` must be nonzero).  The loops keep the timebase of ``L``.
    """
    S = sensitivity(L)
    out = []
    for i in range(S.ninputs):
        Si = S[i, i]
        A, B, C, D = (np.asarray(m, dtype=float) for m in (Si.A, Si.B, Si.C, Si.D))
        d = float(D[0, 0])
        if abs(d) < 1e-12:
            raise _v.InputError(f"L: S[{i},{i}] has no feedthrough: the loop at channel {i} is improper", "L")
        out.append(control.ss(A - B @ C / d, B / d, -C / d, np.array([[1.0 / d - 1.0]]), S.dt))
    return out


def classical_margins_loop_at_a_time(L, w: np.ndarray | None = None) -> list[ClassicalMargins]:
    """Gain and phase margins of every channel of a MIMO loop, the others closed."""
    return [classical_margins(Li, w) for Li in loop_at_a_time(L)]


def disk_margins_loop_at_a_time(L, sigma: float = 0.0, *, w=None) -> list[DiskMargin]:
    """Disk margin of each channel with the others closed: ``1/||S_ii + (sigma-1)/2||``.

    ``w`` as in :func:`disk_margin`: the frequency-wise margins over these frequencies only."""
    sigma = _sigma(sigma)
    S = sensitivity(L)
    w = _frequency_arg(S, w)
    _check_stable_loop(S)
    res = []
    for i in range(S.ninputs):
        if w is not None:
            alpha, wpk = _margin_on(S[i, i] + (sigma - 1) / 2, w)
        else:
            peak, wpk = hinf_norm(S[i, i] + (sigma - 1) / 2)
            alpha = np.inf if peak == 0 else 1.0 / peak
        gi, pm = disk_gain_phase(alpha, sigma)
        res.append(DiskMargin(float(alpha), float(sigma), gi, pm, float(wpk)))
    return res


@dataclass(frozen=True)
class MultiloopDiskMargin:
    """Simultaneous (multiloop) disk margin: every channel ``i`` perturbed at once by its own
    ``f_i`` in ``D(alpha, sigma)``.  ``alpha`` is a lower bound (mu upper bound with the
    constant diagonal scaling ``d_scale``, normalised to ``d_scale[0] = 1``);
    ``alpha_unscaled`` is the unstructured bound ``1/||S + (sigma-1)/2 I||`` (D = I).
    ``d_dynamic``: when the frequency-dependent scaling (``dynamic_order > 0``) gave the
    better bound, its diagonal ``D_i(s)`` (SISO StateSpace, ``D_0 = 1``; ``d_scale`` is then
    the constant D it improved on), else ``()``."""

    alpha: float
    sigma: float
    gain_interval: tuple
    phase_margin_deg: float
    frequency: float  # rad/s of the peak of the scaled norm
    d_scale: tuple
    alpha_unscaled: float
    d_dynamic: tuple = ()


def _scaled(M: control.StateSpace, d: np.ndarray) -> control.StateSpace:
    D, Di = np.diag(d), np.diag(1.0 / d)
    return control.ss(M.A, np.asarray(M.B) @ Di, D @ np.asarray(M.C), D @ np.asarray(M.D) @ Di)


#: Bound on the log D-scales of the polish (a ratio up to e^30 ~ 1e13 between channels).
_LOG_D_MAX = 30.0


def _siso_inverse(G: control.StateSpace) -> control.StateSpace:
    """Inverse of a biproper SISO StateSpace (``D != 0``), same timebase."""
    A, B, C, D = (np.asarray(m, dtype=float) for m in (G.A, G.B, G.C, G.D))
    d = float(D[0, 0])
    return control.ss(A - B @ C / d, B / d, -C / d, np.array([[1.0 / d]]), G.dt)


def _dynamic_d(M: control.StateSpace, w: np.ndarray, order: int):
    """Diagonal ``D(s)`` (``D_0 = 1``) fitted to frequency-wise Osborne scalings of ``M`` on
    ``w``: each ``|d_i(w)|`` by a stable minimum-phase biproper fit
    (:func:`avis_design.robust.dfit.dfit`); a discrete ``M`` gets the fit on the prewarped
    axis ``(2/dt) tan(w dt/2)`` mapped by Tustin (exact on the unit circle).  Returns
    ``(Dsys, Dinv, blocks)`` or None when a fit fails (the constant D stands then)."""
    from avis_design.robust.dfit import dfit, is_stable_minimum_phase

    discrete, dt = _timebase(M)
    w = w[np.isfinite(w) & (w > 0)]
    if discrete:
        w = w[w < math.pi / dt * (1 - 1e-6)]
    if w.size < 2 * order + 2:
        return None
    ds = np.array([_osborne_d(X) for X in _freq_matrices(M, w)])
    wf = (2 / dt) * np.tan(w * dt / 2) if discrete else w
    one = control.ss(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.eye(1), M.dt)
    blocks, invs = [one], [one]
    for i in range(1, M.ninputs):
        mag = ds[:, i]
        if not (np.all(np.isfinite(mag)) and np.all(mag > 0)):
            return None
        try:
            Di = dfit(wf, mag, order)
        except (ValueError, np.linalg.LinAlgError, RuntimeError):
            return None
        if not is_stable_minimum_phase(Di):
            return None
        if discrete:
            Di = control.c2d(Di, dt, method="tustin")
        blocks.append(Di)
        invs.append(_siso_inverse(Di))
    return control.append(*blocks), control.append(*invs), tuple(blocks)


def _osborne_d(X: np.ndarray, iters: int = 100) -> np.ndarray:
    """Diagonal d with row/column norms of ``d_i |X_ij| / d_j`` balanced (Osborne 1960)."""
    A = np.abs(X).astype(float)
    np.fill_diagonal(A, 0.0)
    d = np.ones(len(A))
    for _ in range(iters):
        for i in range(len(A)):
            r = np.sum(A[i] / d) * d[i]  # row i of D A D^-1 without d_i: sum_j |x_ij| d_i / d_j
            c = np.sum(A[:, i] * d) / d[i]
            if r > 0 and c > 0:
                d[i] *= math.sqrt(c / r)
    return d / d[0]


def disk_margin_multiloop(L, sigma: float = 0.0, *, rounds: int = 3, polish_evals: int = 40,
                          dynamic_order: int = 0) -> MultiloopDiskMargin:
    """Simultaneous disk margin of a square MIMO loop (module docstring, ``"multiloop"``).

    ``alpha >= 1/ min_D ||D (S + (sigma-1)/2 I) D^-1||_inf`` is returned: stable for all
    independent ``f_i in D(alpha, sigma)`` at once.  It lies between the unstructured margin
    (D = I) and the smallest loop-at-a-time margin.  The search for D: ``rounds`` times
    Osborne balancing of ``M(j w_peak)`` at the current exact peak frequency, then a short
    Nelder-Mead polish of ``log D`` (``polish_evals`` x n evaluations) against the peak over
    a frequency grid that holds every peak frequency met.  The reported alpha is the exact
    norm for the best D found, so it is a valid bound whatever the search found.
    ``dynamic_order > 0`` also tries a frequency-dependent diagonal ``D(s)`` of that order
    per channel (:func:`_dynamic_d`: Osborne scalings on the grid, fitted stable and minimum
    phase): a diagonal LTI ``D(s)`` commutes with the diagonal perturbation, so
    ``1/||D M D^-1||_inf`` (exact norm) is again a guaranteed margin; the better of the two is
    returned.  Raises ValueError for an unstable or marginal loop.
    """
    from scipy.optimize import minimize

    sigma = _sigma(sigma)
    rounds = _v.integer(rounds, "rounds", minimum=0, maximum=1000)
    polish_evals = _v.integer(polish_evals, "polish_evals", minimum=0, maximum=100_000)
    dynamic_order = _v.integer(dynamic_order, "dynamic_order", minimum=0, maximum=20)
    S = sensitivity(L)
    _check_stable_loop(S)
    n = S.ninputs
    M = S + (sigma - 1) / 2 * np.eye(n)
    peak0, w0 = hinf_norm(M)
    best_d, best, wpk = np.ones(n), peak0, w0
    if n > 1:
        peaks_w, wk = [w0], w0
        for _ in range(rounds):  # Osborne at the peak of the current scaling
            d = _osborne_d(_freq_matrices(M, [wk])[0])
            pk, wk = hinf_norm(_scaled(M, d))
            peaks_w.append(wk)
            if pk < best * (1 - 1e-9):
                best, best_d, wpk = float(pk), d, float(wk)
            else:
                break
        if polish_evals > 0:
            # a peak at w = inf (continuous, reached only at the feedthrough) enters as M(j inf) = D
            w = np.unique(np.r_[_grid(M, 300), peaks_w])
            Mw = _freq_matrices(M, w)

            def cost(x):
                d = np.exp(np.r_[0.0, np.clip(x, -_LOG_D_MAX, _LOG_D_MAX)])
                return float(np.max(np.linalg.norm(d[None, :, None] * Mw / d[None, None, :], ord=2, axis=(1, 2))))

            x = minimize(cost, np.log(best_d[1:] / best_d[0]), method="Nelder-Mead",
                         options={"maxfev": polish_evals * n, "xatol": 1e-5, "fatol": 1e-9}).x
            d = np.exp(np.r_[0.0, np.clip(x, -_LOG_D_MAX, _LOG_D_MAX)])
            pk, wk = hinf_norm(_scaled(M, d))
            if pk < best:
                best, best_d, wpk = float(pk), d, float(wk)
        best_d = best_d / best_d[0]
    dyn = ()
    if n > 1 and dynamic_order > 0:
        fit = _dynamic_d(M, np.unique(np.r_[_grid(M, 200), [x for x in (w0, wpk) if np.isfinite(x) and x > 0]]),
                         dynamic_order)
        if fit is not None:
            Dsys, Dinv, blocks = fit
            try:
                pk, wk = hinf_norm(Dsys * M * Dinv)
            except ValueError:  # a fit with entries beyond hinf_norm's range: the constant D stands
                pk, wk = math.inf, math.nan
            if pk < best:
                best, wpk, dyn = float(pk), float(wk), blocks
    alpha = np.inf if best == 0 else 1.0 / best
    gi, pm = disk_gain_phase(alpha, sigma)
    return MultiloopDiskMargin(float(alpha), float(sigma), gi, pm, float(wpk), tuple(float(x) for x in best_d),
                               float(np.inf if peak0 == 0 else 1.0 / peak0), dyn)


def io_loop_transfer(plant, K) -> control.StateSpace:
    """Loop ``Lb = [[0, C], [-P, 0]]`` (``C = -K``, negative feedback) broken at every plant
    input and every plant output at once.

    Channels: the ``nu`` plant inputs first, then the ``ny`` plant outputs; ``(I + Lb)^-1 =
    [[S_i, -S_i C], [S_o P, S_o]]`` (module docstring).  ``plant``: ``y = P u``; ``K``:
    ``u = K y`` (a :class:`~avis_design.controller.Controller` or an LTI, ``nu x ny``, the
    plant's timebase).  InputError for sizes or timebases that do not fit.
    """
    Ks = _loop(getattr(K, "sys", K), "K")
    P = _loop(plant, "plant")
    nu, ny = P.ninputs, P.noutputs
    if Ks.ninputs != ny or Ks.noutputs != nu:
        raise _v.InputError(f"K: must be {nu}x{ny} for a {ny}x{nu} plant, got {Ks.noutputs}x{Ks.ninputs}", "K")
    try:
        G = control.append(-1.0 * Ks, -1.0 * P)  # inputs [y-channel, u-channel], outputs [u, y]
    except ValueError as exc:
        raise _v.InputError(f"K: sampling time {Ks.dt} does not fit the plant's {P.dt} ({exc})", "K") from None
    perm = list(range(ny, ny + nu)) + list(range(ny))
    return control.ss(G.A, np.asarray(G.B)[:, perm], G.C, np.asarray(G.D)[:, perm], G.dt)


@dataclass(frozen=True)
class IODiskMargin:
    """Simultaneous disk margin at the plant inputs and outputs (:func:`disk_margin_io`).

    ``alpha <= alpha_max <= alpha_upper``: every independent ``f_k in D(alpha, sigma)`` on
    all inputs and outputs at once keeps the loop stable (constant D-scaling ``d_scale``,
    inputs then outputs, ``d_scale[0] = 1``; ``frequency`` the peak of the scaled norm, rad/s,
    inf for a peak reached only as ``w -> inf``); the complex ``perturbation`` (``delta_k``,
    inputs then outputs, ``max |delta_k| = alpha_upper``) makes ``I - M(j w_c) Delta``
    singular at ``critical_frequency`` ``w_c`` (rad/s): a closed-loop pole on the stability
    boundary, so no margin above ``alpha_upper`` exists (``inf``/NaN/() if none was found).
    ``gain_interval`` and ``phase_margin_deg`` belong to the guaranteed ``alpha``;
    ``d_dynamic`` as in :class:`MultiloopDiskMargin`."""

    alpha: float
    alpha_upper: float
    sigma: float
    gain_interval: tuple
    phase_margin_deg: float
    frequency: float
    critical_frequency: float
    perturbation: tuple
    d_scale: tuple
    d_dynamic: tuple = ()


def disk_margin_io(plant, K, sigma: float = 0.0, *, rounds: int = 3, polish_evals: int = 40,
                   n_grid: int = 200, n_candidates: int = 4, n_starts: int = 4,
                   dynamic_order: int = 2) -> IODiskMargin:
    """Disk margin for simultaneous, independent perturbations at every plant input and output
    (MATLAB ``diskmargin(P, C)`` "MMIO"; module docstring for the derivation).

    Lower bound: :func:`disk_margin_multiloop` of :func:`io_loop_transfer` (exact H-infinity
    norm of the D-scaled ``M``; constant D and, ``dynamic_order > 0``, a fitted ``D(s)`` of
    that order per channel: the scale between an input and an output channel is the
    frequency-dependent ratio of controller and plant gains, so a constant D is usually far
    from mu there).  Upper bound: the largest mu lower bound of ``M(j w)``
    (:func:`avis_design.robust.mussv`, diagonal complex structure, power iteration) on
    ``n_grid`` log-spaced frequencies (to ``pi/dt`` for a discrete loop) plus the peak
    frequencies, with its destabilising ``Delta``: the frequency-wise Osborne upper bounds
    pick the ``n_candidates`` most critical grid points, where (and at the peak frequencies)
    the lower bound is searched from ``n_starts`` power-iteration starts.  ``plant``:
    ``y = P u``; ``K``: ``u = K y`` (sign inside ``K``).  Raises ValueError for an unstable or
    marginal loop; MarginComputationError if the mu computation fails or the bounds cross
    beyond the 2e-6 accuracy of the norms (a numerical failure, not bad input).
    """
    from avis_design.robust import mussv

    sigma = _sigma(sigma)
    n_grid = _v.integer(n_grid, "n_grid", minimum=2, maximum=100_000)
    n_candidates = _v.integer(n_candidates, "n_candidates", minimum=1, maximum=100_000)
    dynamic_order = _v.integer(dynamic_order, "dynamic_order", minimum=0, maximum=20)
    n_starts = _v.integer(n_starts, "n_starts", minimum=1, maximum=1000)
    Lb = io_loop_transfer(plant, K)
    m = disk_margin_multiloop(Lb, sigma, rounds=rounds, polish_evals=polish_evals, dynamic_order=dynamic_order)
    n = Lb.ninputs
    M = sensitivity(Lb) + (sigma - 1) / 2 * np.eye(n)
    peaks = [x for x in (m.frequency, hinf_norm(M)[1]) if np.isfinite(x) and x > 0]
    w = np.unique(np.r_[_grid(M, n_grid), peaks])
    nyq = _nyquist(M)
    if nyq is not None:
        w = w[w <= nyq]
    Mw = _freq_matrices(M, w)
    blk = [[1, 1]] * n
    # frequency-wise Osborne upper bounds of mu locate the candidates; the lower-bound search
    # (power iteration and local refinement) runs at the top few and at the peak frequencies
    try:  # M is ours (finite, checked): a failure inside mussv is numerical, not bad input
        ub = mussv(Mw, blk, method="osborne", compute_lower=False).upper
        top = np.unique(np.r_[np.argsort(ub)[-n_candidates:], np.flatnonzero(np.isin(w, peaks))])
        mu = mussv(Mw[top], blk, method="osborne", n_starts=n_starts, refine=True)
    except (RuntimeError, ValueError) as exc:
        raise MarginComputationError(f"disk_margin_io: mu bounds of M failed ({exc})") from exc
    j = int(np.argmax(mu.lower))
    if mu.lower[j] > 0:
        upper, wc = 1.0 / float(mu.lower[j]), float(w[top[j]])
        pert = tuple(complex(x) for x in np.diag(mu.delta[j]))
    else:
        upper, wc, pert = math.inf, float("nan"), ()
    if m.alpha > upper * (1 + 1e-5):
        raise MarginComputationError(f"disk_margin_io: guaranteed margin {m.alpha:.9g} above the destabilising "
                                     f"perturbation's size {upper:.9g}")
    return IODiskMargin(m.alpha, float(upper), m.sigma, m.gain_interval, m.phase_margin_deg, m.frequency, wc, pert,
                        m.d_scale, m.d_dynamic)


@dataclass(frozen=True)
class SigmaMargins:
    """``beta = min_w sigma_min(I + L(jw))`` and the simultaneous margins it guarantees."""

    beta: float
    frequency: float  # rad/s of the minimum
    gain_interval: tuple
    phase_margin_deg: float


def sigma_margins(L) -> SigmaMargins:
    """Multivariable margins from the minimum singular value of ``I + L``.

    ``beta = 1/||S||_inf`` computed exactly with :func:`hinf_norm` (a grid would only
    give an upper bound of beta); the frequency is the peak frequency of ``S``.
    """
    S = sensitivity(L)
    _check_stable_loop(S)
    peak, wpk = hinf_norm(S)
    beta = 1.0 / peak
    gmax = 1.0 / (1.0 - beta) if beta < 1 else np.inf
    pm = math.degrees(2 * math.asin(min(1.0, beta / 2)))
    return SigmaMargins(float(beta), float(wpk), (1.0 / (1.0 + beta), gmax), pm)


@dataclass(frozen=True)
class LoopMargins:
    """Margins of a rig's loop broken at the actuators: per loop and all loops at once."""

    actuators: tuple
    disk: tuple  # DiskMargin per actuator loop (others closed)
    sigma: SigmaMargins  # simultaneous, from sigma_min(I + L) (depends on the actuator units)
    multiloop: MultiloopDiskMargin | None = None  # simultaneous disk margin, D-scaled (unit invariant)

    def lines(self) -> list[str]:
        rows = ["margins at the plant input (loop broken at the actuators):"]
        for a, d in zip(self.actuators, self.disk):
            g0, g1 = d.gain_interval
            rows.append(f"  {a:10s} disk margin {d.alpha:.3f}: gain [{g0:.3f}, {g1:.3g}], phase +-{d.phase_margin_deg:.1f} deg")
        s = self.sigma
        rows.append(f"  all loops at once: sigma_min(I+L) = {s.beta:.3f}: gain [{s.gain_interval[0]:.3f}, "
                    f"{s.gain_interval[1]:.3g}], phase +-{s.phase_margin_deg:.1f} deg (in the actuator units)")
        m = self.multiloop
        if m is not None:
            rows.append(f"  all loops at once: multiloop disk margin >= {m.alpha:.3f} (D-scaled, unit invariant): "
                        f"gain [{m.gain_interval[0]:.3f}, {m.gain_interval[1]:.3g}], phase +-{m.phase_margin_deg:.1f} deg")
        return rows


def wired_loop_transfer(plant, controllers) -> control.StateSpace:
    """Loop of ``controllers`` on a labelled ``plant``, broken at the actuators they drive.

    The wiring is :func:`avis_design.closed_loop.close_loop`'s: a controller input named like
    a plant output reads it, an input ``e_<y>`` reads the tracking error ``r_y - y`` (``-y``
    at zero reference), and a plant input driven by several controllers takes the sum of
    their outputs.  ``u = K y`` is positive feedback in this wiring, so the returned loop
    (negative-feedback convention) is ``L = -K_w P_u``: ``P_u`` the plant restricted to the
    driven inputs, ``K_w`` the controllers stacked and wired (input selection and signs,
    output sums).  ``L`` is square, its inputs and outputs are labelled with the driven
    actuators in the order of first appearance in ``controllers``; ``(I + L)^-1`` is the
    closed-loop map from the feedforward inputs ``ff_<u>`` to the actuator signals ``u``.
    Continuous or discrete: the plant's timebase (a static controller fits either).

    Raises ValueError naming the controller and the signal for an output that is not a plant
    input, an input that is neither a plant output nor ``e_<output>``, or a timebase
    mismatch; InputError for an empty ``controllers``, a ``plant`` that is not a finite
    labelled StateSpace or a controller without ``sys``/``input_names``/``output_names``.
    """
    from scipy.linalg import block_diag

    from avis_design.closed_loop import controller_wiring

    if not isinstance(plant, control.StateSpace):
        raise _v.InputError(f"plant: must be a control.StateSpace with named signals, got {type(plant).__name__}",
                            "plant")
    _loop(plant, "plant")
    if isinstance(controllers, (str, bytes)) or not hasattr(controllers, "__iter__"):
        raise _v.InputError(f"controllers: must be a sequence of controllers, got {type(controllers).__name__}",
                            "controllers")
    controllers = list(controllers)
    if not controllers:
        raise _v.InputError("controllers: wired_loop_transfer needs at least one controller (no loop to break)",
                            "controllers")
    for k, c in enumerate(controllers):
        _check_controller(c, f"controllers[{k}]")
    plant_in, plant_out = list(plant.input_labels), list(plant.output_labels)
    acts = list(dict.fromkeys(u for c in controllers for u in c.output_names))
    dt = plant.dt
    sel, msum, blocks = [], [], []
    for c in controllers:
        E = np.zeros((len(c.input_names), len(plant_out)))
        for r, (y, sign) in enumerate(controller_wiring(plant, c)):  # e_y = r_y - y with r_y = 0: sign -1
            E[r, plant_out.index(y)] = sign
        M = np.zeros((len(acts), len(c.output_names)))
        M[[acts.index(u) for u in c.output_names], range(len(c.output_names))] = 1.0
        sel.append(E)
        msum.append(M)
        blocks.append(tuple(np.asarray(m, dtype=float) for m in (c.sys.A, c.sys.B, c.sys.C, c.sys.D)))
    E, M = np.vstack(sel), np.hstack(msum)
    cols = [plant_in.index(u) for u in acts]
    # selection and signs on the plant side, output sums on the controller side: for one
    # controller K_w = K, so L is the very -K P the margins were computed from before
    P = control.ss(plant.A, np.asarray(plant.B)[:, cols], E @ np.asarray(plant.C), E @ np.asarray(plant.D)[:, cols], dt)
    K = control.ss(block_diag(*[b[0] for b in blocks]), block_diag(*[b[1] for b in blocks]),
                   M @ block_diag(*[b[2] for b in blocks]), M @ block_diag(*[b[3] for b in blocks]), dt)
    L = loop_transfer(P, K, at="input")
    return control.ss(L.A, L.B, L.C, L.D, dt, inputs=acts, outputs=acts)


def _check_controller(c, name: str) -> None:
    """A controller-like object: ``sys`` (finite LTI) and lists of names matching its size."""
    sys = getattr(c, "sys", None)
    ins, outs = getattr(c, "input_names", None), getattr(c, "output_names", None)
    if sys is None or ins is None or outs is None:
        raise _v.InputError(f"{name}: must be a Controller (sys, input_names, output_names), got "
                            f"{type(c).__name__}", name)
    Ks = _loop(sys, f"{name}.sys")
    ins = _v.string_list(ins, f"{name}.input_names")
    outs = _v.string_list(outs, f"{name}.output_names")
    if (Ks.ninputs, Ks.noutputs) != (len(ins), len(outs)):
        raise _v.InputError(f"{name}: sys is {Ks.noutputs}x{Ks.ninputs} but names {len(outs)} outputs and "
                            f"{len(ins)} inputs", name)


def rig_controller_plant(model, controller) -> control.StateSpace | None:
    """``model`` (no floor input) from the actuators ``controller`` drives (its
    ``output_names``) to the signals it measures (its input names, ``e_<y>`` read as ``y``,
    each once); None for a pure feedforward controller (an input the model does not
    output).  InputError for a ``model`` without ``output_names``/``to_statespace`` or a
    malformed ``controller``."""
    if not (callable(getattr(model, "output_names", None)) and callable(getattr(model, "to_statespace", None))):
        raise _v.InputError(f"model: must be a MechanicalModel (output_names, to_statespace), got "
                            f"{type(model).__name__}", "model")
    _check_controller(controller, "controller")
    known = set(model.output_names())
    names = [n[2:] if n.startswith("e_") else n for n in controller.input_names]
    if not all(n in known for n in names):
        return None
    return model.to_statespace(outputs=list(dict.fromkeys(names)), floor=None, inputs=controller.output_names)


def rig_loop_transfer(model, controller) -> control.StateSpace | None:
    """Loop of ``controller`` on ``model`` (no floor input) broken at the actuators,
    negative-feedback convention (``L = -K P``, :func:`wired_loop_transfer`) on
    :func:`rig_controller_plant`; None for a pure feedforward controller (no input is
    measured on the plant).  A controller input ``e_<y>`` (tracking error) sees ``-y`` at
    zero reference.  Errors as :func:`rig_controller_plant`."""
    plant = rig_controller_plant(model, controller)
    return None if plant is None else wired_loop_transfer(plant, [controller])


def rig_loop_margins(model, controller) -> LoopMargins | None:
    """Loop-at-a-time disk margins, the multivariable sigma margin and (several actuators) the
    multiloop disk margin of ``controller`` on ``model``, broken at the actuators
    (:func:`rig_loop_transfer`); None for a pure feedforward controller."""
    L = rig_loop_transfer(model, controller)
    if L is None:
        return None
    multi = disk_margin_multiloop(L) if L.ninputs > 1 else None
    return LoopMargins(tuple(controller.output_names), tuple(disk_margins_loop_at_a_time(L)), sigma_margins(L), multi)
