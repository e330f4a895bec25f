"""Pre-export checks of a discrete realisation, and the float32 error bound of the runtimes.

Everything here is our own code on top of numpy (frequency responses, norms) and
``scipy.signal.dlsim`` / ``scipy.signal.sosfilt`` (used only inside
:func:`float32_error_bound` to get the double-precision trajectories and impulse responses).

Checks (all stored in the controller file under ``"checks"``)
--------------------------------------------------------------
``stability``
    Poles of the exported realisation (eigenvalues of A, or roots of each section's
    denominator): ``max_abs_pole``, ``margin = 1 - max|z|`` and ``status``:
    ``"stable"`` (all |z| < 1 - unit_tol), ``"marginal"`` (simple poles on the unit circle
    within ``unit_tol``, e.g. an integrator at z = 1; bounded for bounded-duration inputs,
    accepted for export) or ``"unstable"`` (some |z| > 1 + unit_tol, or a repeated pole on the
    unit circle: poles closer than ``cluster_tol`` to each other).
``response``
    Worst relative deviation ``||H_d(e^{j w T}) - H_c(j w)||_2 / ||H_c(j w)||_2`` (spectral
    norm over the MIMO matrix, |.| for SISO) on 200 log-spaced frequencies from
    ``f_max/1e4`` to ``f_max = fs/10``; passes when below ``tolerance`` (default 0.10).
    Expected magnitudes: Tustin warps frequency by (w T)^2/12 = 3.3 % at fs/10, so the
    deviation there is about 3.3 % times the log-log slope of |H| (n-th order roll-off:
    n * 3.3 %; the default accepts up to third order at fs/10); ZOH adds a half-sample
    delay, |1 - exp(-j w T/2)| ~ w T/2 = 0.31 at fs/10, which the default flags.
``sos_vs_ss`` (SOS only)
    H-infinity-relative deviation of the cascade from the real-Schur state space of the same
    discrete controller, computed by :func:`avis_design.export.realization.sos_vs_ss`, the very
    function whose failure makes ``sos_realization`` refuse the SOS export (above 1e-6).
``float32``
    The same realisation with every coefficient rounded to float32: its stability (as
    above) and the worst relative deviation of its response from the float64 one on 200
    log-spaced frequencies from ``0.45 fs/1e4`` to ``0.45 fs``, passing below ``tolerance``
    (default 1e-3).  ``representable`` is false (and the check fails) when a coefficient
    exceeds the float32 range.

The denominators of relative deviations are floored at ``1e-9 * max_f ||H(f)||`` so that
deep notches do not produce meaningless ratios.
"""

from __future__ import annotations

import math

import control
import numpy as np
import scipy.signal

from avis_design.export.discretize import continuous_freqresp
from avis_design.export.realization import SOS_TOL, SOSRealization, StateSpaceRealization, sos_vs_ss

UNIT_TOL = 1e-10
CLUSTER_TOL = 1e-6
RESPONSE_TOL = 0.10
FLOAT32_TOL = 1e-3
N_POINTS = 200
EPS32 = 2.0**-24  # unit roundoff of IEEE binary32
EPS64 = 2.0**-53  # unit roundoff of IEEE binary64


def stability(poles, *, unit_tol: float = UNIT_TOL, cluster_tol: float = CLUSTER_TOL) -> dict:
    """Stability summary of discrete poles (see module docstring).

    The reader classifies a loaded file with this same function
    (:func:`avis_design.export.jsonfile.matrix_stability`), with ``unit_tol`` widened to the
    rounding error of the computed eigenvalues where that exceeds :data:`UNIT_TOL`.
    """
    poles = np.asarray(poles, dtype=complex).reshape(-1)
    if poles.size == 0:
        return {"n_poles": 0, "max_abs_pole": 0.0, "margin": 1.0, "status": "stable"}
    mags = np.abs(poles)
    max_abs = float(np.max(mags))
    on_circle = poles[np.abs(mags - 1.0) <= unit_tol]
    repeated = any(np.sum(np.abs(on_circle - q) <= cluster_tol) > 1 for q in on_circle)
    if max_abs > 1.0 + unit_tol or repeated:
        status = "unstable"
    elif on_circle.size:
        status = "marginal"
    else:
        status = "stable"
    return {"n_poles": int(poles.size), "max_abs_pole": max_abs, "margin": 1.0 - max_abs, "status": status}


def _relative_deviation(H: np.ndarray, Href: np.ndarray) -> np.ndarray:
    num = np.linalg.norm(H - Href, ord=2, axis=(1, 2))
    den = np.linalg.norm(Href, ord=2, axis=(1, 2))
    floor = 1e-9 * float(np.max(den, initial=0.0))
    return num / np.maximum(den, floor if floor > 0 else 1e-300)


def _grid(f_max: float) -> np.ndarray:
    return np.logspace(math.log10(f_max) - 4.0, math.log10(f_max), N_POINTS)


def _worst(dev: np.ndarray, f: np.ndarray) -> tuple[float, float]:
    i = int(np.argmax(dev))
    return float(dev[i]), float(f[i])


def check_realization(
    realization: StateSpaceRealization | SOSRealization,
    reference: control.StateSpace | None,
    *,
    response_tol: float = RESPONSE_TOL,
    float32_tol: float = FLOAT32_TOL,
    state_space: StateSpaceRealization | None = None,
) -> dict:
    """Run the checks of the module docstring; return the JSON-ready report.

    ``reference`` is the continuous controller the realisation was discretised from, or
    ``None`` (controller given already discrete): the response comparison is then skipped
    and says so.  ``report["passed"]`` is true when every check passed (marginal stability
    counts as passed); ``report["warnings"]`` lists the failures in words.  For an SOS
    realisation, ``state_space`` (the same discrete controller) adds ``sos_vs_ss``: the
    H-infinity-relative deviation of the cascade from it (see
    :func:`avis_design.export.realization.sos_deviation`).
    """
    fs = 1.0 / realization.dt
    warnings_: list[str] = []
    stab = stability(realization.poles())
    stab["unit_tol"] = UNIT_TOL
    if stab["status"] == "unstable":
        warnings_.append(f"unstable: max|pole| = {stab['max_abs_pole']:.12g}")

    if reference is None:
        resp = {"reference": None, "reason": "controller was given already discrete; no continuous reference", "passed": True}
    else:
        f = _grid(fs / 10.0)
        dev = _relative_deviation(realization.freqresp(f), continuous_freqresp(reference, f))
        worst, at = _worst(dev, f)
        resp = {
            "reference": "continuous",
            "f_min_hz": float(f[0]),
            "f_max_hz": float(f[-1]),
            "n_points": int(f.size),
            "worst_relative_deviation": worst,
            "worst_at_hz": at,
            "tolerance": float(response_tol),
            "passed": bool(worst <= response_tol),
        }
        if not resp["passed"]:
            warnings_.append(
                f"discrete response deviates from the continuous one by {worst:.3g} (> {response_tol:g}) at {at:.4g} Hz"
            )

    q = realization.quantized(np.float32)
    if not q.is_finite():
        f32 = {"representable": False, "reason": "a coefficient exceeds the float32 range", "passed": False}
        warnings_.append("float32: a coefficient exceeds the float32 range; use the double runtime")
    else:
        qstab = stability(q.poles())
        f = _grid(0.45 * fs)
        qdev = _relative_deviation(q.freqresp(f), realization.freqresp(f))
        qworst, qat = _worst(qdev, f)
        f32 = {
            "representable": True,
            "stability": qstab,
            "f_min_hz": float(f[0]),
            "f_max_hz": float(f[-1]),
            "n_points": int(f.size),
            "worst_relative_deviation": qworst,
            "worst_at_hz": qat,
            "tolerance": float(float32_tol),
            "passed": bool(qworst <= float32_tol and qstab["status"] != "unstable"),
        }
        if qstab["status"] == "unstable":
            warnings_.append(f"float32 coefficients make the controller unstable (max|pole| = {qstab['max_abs_pole']:.9g})")
        if qworst > float32_tol:
            warnings_.append(f"float32 coefficients change the response by {qworst:.3g} (> {float32_tol:g}) at {qat:.4g} Hz")
    report = {
        "stability": stab,
        "response": resp,
        "float32": f32,
        "passed": bool(stab["status"] != "unstable" and resp["passed"] and f32["passed"]),
        "warnings": warnings_,
    }
    if isinstance(realization, SOSRealization) and state_space is not None:
        crit = sos_vs_ss(realization, state_space, SOS_TOL)  # the same criterion sos_realization refuses by
        report["sos_vs_ss"] = crit
        if not crit["passed"]:
            warnings_.append(f"SOS cascade deviates from the state space by {crit['hinf_relative_deviation']:.3g} (> {SOS_TOL:g})")
            report["passed"] = False
    return report


# --------------------------------------------------------------------------------------
# Rounding-error bound of the runtimes
# --------------------------------------------------------------------------------------


def _gamma(k: int, eps: float) -> float:
    return k * eps / (1.0 - k * eps)


def float32_error_bound(realization: StateSpaceRealization | SOSRealization, U, *, eps: float = EPS32) -> np.ndarray:
    """First-order a-priori bound on |y_float - y_exact| per output for the input ``U``.

    ``U`` has shape (n_samples, nu).  The bound holds for the runtimes of this package run in
    a precision with unit roundoff ``eps`` (2^-24 for float32, the default), with coefficients
    and inputs rounded to that precision, zero initial state, no FMA needed; O(eps^2) terms
    are dropped.  Derivation (standard forward error analysis, ``gamma_k = k eps/(1 - k eps)``):

    *State space* (n states, m inputs).  Each computed entry of ``A x + B u`` and
    ``C x + D u`` is a sum of n + m products; with coefficient and input rounding every term
    carries a relative error <= gamma_{n+m+2}.  So the computed state obeys
    ``x^[k+1] = A x^[k] + B u[k] + w[k]`` with ``|w_l| <= W_l = gamma (|A||x| + |B||u|)_l``
    (max over k) and ``y^ = C x^ + D u + v`` with ``|v_i| <= V_i = gamma (|C||x| + |D||u|)_i``.
    The state error obeys ``e[k+1] = A e[k] + w[k]``, hence
    ``|y^_i - y_i| <= sum_l G_il W_l + V_i`` with ``G = sum_{j<N} |C A^j|`` (elementwise):
    the l1 norm of the impulse responses from a state perturbation to the outputs, i.e. the
    noise gain of the realisation; it is what the realisation's conditioning enters through.

    *SOS* (direct form II transposed: ``y = b0 x + s1; s1 = b1 x - a1 y + s2; s2 = b2 x - a2 y``).
    The local errors of one section (each term relative error <= gamma_5: coefficient,
    input, product, two sums) enter as ``(delta_y + z^-1 delta_s1 + z^-2 delta_s2) / A_s(z)``
    and then pass through the later sections, so section s contributes
    ``||g_s||_1 * gamma_5 max_k(|b0 x| + |s1| + |b1 x| + |a1 y| + |s2| + |b2 x| + |a2 y|)``
    with ``g_s`` the impulse response of ``(1/A_s) prod_{t>s} H_t`` (N samples).

    The magnitudes are taken from the exact (float64) trajectory.
    """
    U = np.asarray(U, dtype=np.float64)
    if U.ndim == 1:
        U = U[:, None]
    N = U.shape[0]
    if isinstance(realization, StateSpaceRealization):
        A, B, C, D = realization.A, realization.B, realization.C, realization.D
        n, m = B.shape
        g = _gamma(n + m + 2, eps)
        absU = np.abs(U)
        if n == 0:
            return g * np.max(absU @ np.abs(D).T, axis=0)
        _, _, X = scipy.signal.dlsim((A, B, C, D, realization.dt), U)
        X = np.atleast_2d(X).reshape(N, n)
        absX = np.abs(X)
        W = g * np.max(absX @ np.abs(A).T + absU @ np.abs(B).T, axis=0)
        V = g * np.max(absX @ np.abs(C).T + absU @ np.abs(D).T, axis=0)
        G = np.zeros_like(C)
        M = C.copy()
        for _ in range(N):
            G += np.abs(M)
            M = M @ A
            mx = float(np.max(np.abs(M)))
            if mx == 0.0 or mx < 1e-18 * float(np.max(G)):
                break  # remaining tail below 1e-18 relative per step: negligible
        return G @ W + V
    bound = np.zeros(realization.ny)
    g = _gamma(5, eps)
    impulse = np.zeros(N)
    impulse[0] = 1.0
    for ch in realization.channels:
        sos = ch.sos
        x = U[:, ch.input]
        total = 0.0
        for s, (b0, b1, b2, a0, a1, a2) in enumerate(sos):
            y = scipy.signal.sosfilt(sos[s : s + 1], x)
            s2 = np.concatenate([[0.0], b2 * x[:-1] - a2 * y[:-1]])
            s1 = np.concatenate([[0.0], b1 * x[:-1] - a1 * y[:-1] + s2[:-1]])
            local = g * float(
                np.max(
                    np.abs(b0 * x) + np.abs(s1) + np.abs(b1 * x) + np.abs(a1 * y) + np.abs(s2) + np.abs(b2 * x) + np.abs(a2 * y)
                )
            )
            chain = np.vstack([[[1.0, 0.0, 0.0, 1.0, a1, a2]], sos[s + 1 :]])
            total += float(np.sum(np.abs(scipy.signal.sosfilt(chain, impulse)))) * local
            x = y
        bound[ch.output] += total
    return bound
