"""Frequency weights and the mixed-sensitivity generalized plant.

Who does what
-------------
* Our own code: :func:`makeweight` (same semantics as MATLAB Robust Control
  Toolbox ``makeweight``: first-order closed form, higher orders with poles
  and zeros in a Butterworth pattern whose natural frequency is found by a
  scalar root search), the weight checks, and the state-space assembly of the
  S / KS / T generalized plant in :func:`mixsyn_plant`.
* scipy: ``scipy.optimize.brentq`` for the root search.
* python-control: ``TransferFunction`` / ``StateSpace`` containers and
  ``tf2ss`` conversion.  ``control.augw`` is *not* used (the tests compare
  against it).

Conventions and units
---------------------
* Continuous time, frequencies in rad/s, gains as absolute magnitudes (not dB).
* :func:`mixsyn_plant` uses the sign and ordering of ``control.augw`` /
  MATLAB ``augw``: inputs ``[w; u]`` (reference/disturbance ``w`` entering the
  error ``e = w - G u``), outputs ``[z1; z2; z3; e]`` with ``z1 = W1 e``
  (weighted sensitivity), ``z2 = W2 u`` (weighted control effort, KS),
  ``z3 = W3 G u`` (weighted complementary sensitivity); the controller closes
  ``u = K e``.
* Bad arguments raise :class:`WeightError` (an :class:`~avis_design.validate.InputError`)
  naming the argument: non-finite gains or coefficients (transfer functions are checked
  before any conversion), non-integer orders, discrete or unstable weights.
"""

from __future__ import annotations

import math

import control
import numpy as np
from scipy.optimize import brentq

from avis_design import validate as _v
from avis_design.validate import InputError

from .norms import MAX_ENTRY, _is_discrete, as_ss

__all__ = ["WeightError", "makeweight", "check_weight", "mixsyn_plant"]


class WeightError(InputError):
    """A weight is not a proper, stable, finite LTI system, or bad weight specs."""


def _butterworth_unit_roots(order: int) -> np.ndarray:
    """Roots of the normalised Butterworth polynomial (|r| = 1, Re r < 0)."""
    k = np.arange(order)
    r = np.exp(1j * math.pi * (2 * k + order + 1) / (2 * order))
    r = np.where(np.abs(r.imag) < 1e-14, r.real + 0j, r)
    return r


def _zpk_tf(z, p, k) -> control.TransferFunction:
    num = np.real_if_close(k * np.poly(z)) if len(z) else np.array([float(k)])
    den = np.real_if_close(np.poly(p))
    return control.tf(np.real(num).astype(float), np.real(den).astype(float))


def makeweight(dc_gain: float, crossover_rad_s: float, hf_gain: float,
               order: int = 1, *, mag: float = 1.0) -> control.TransferFunction:
    """Monotonic weight with ``|W(0)| = dc_gain``, ``|W(j inf)| = hf_gain`` and
    ``|W(j crossover_rad_s)| = mag`` (default 1), like MATLAB ``makeweight``.

    ``order = 1``: ``W(s) = (hf s + dc p) / (s + p)`` with
    ``p = wc sqrt(((hf/mag)^2 - 1) / (1 - (dc/mag)^2))``.
    ``order = N > 1``: poles ``wn * r_i`` and zeros ``wn |dc/hf|^(1/N) r_i``
    with ``r_i`` the unit Butterworth roots, gain ``hf``; ``wn`` is chosen so
    that the gain at ``crossover_rad_s`` equals ``mag``.  ``hf = 0`` gives a
    strictly proper low-pass weight, ``dc = 0`` a high-pass with zeros at 0.

    The gains must straddle ``mag``: ``dc > mag > hf`` (low-pass, e.g. a
    performance weight W1 on S) or ``dc < mag < hf`` (high-pass, e.g. a
    control-effort weight W2 or a robustness weight W3 on T); otherwise
    :class:`WeightError`.
    Gains must be finite and >= 0, ``crossover_rad_s`` > 0 (all finite real numbers),
    ``order`` an integer from 1 to 64 (bool and float refused).
    Returns a continuous-time ``control.TransferFunction``.
    """
    dc = _v.real(dc_gain, "dc_gain", nonnegative=True, error=WeightError)
    wc = _v.real(crossover_rad_s, "crossover_rad_s", positive=True, error=WeightError)
    hf = _v.real(hf_gain, "hf_gain", nonnegative=True, error=WeightError)
    mag = _v.real(mag, "mag", positive=True, error=WeightError)
    order = _v.integer(order, "order", minimum=1, maximum=64, error=WeightError)
    if (mag - dc) * (mag - hf) >= 0:
        raise WeightError(
            f"makeweight: gains must straddle the crossover magnitude {mag}: need "
            f"dc_gain > {mag} > hf_gain (low-pass) or dc_gain < {mag} < hf_gain "
            f"(high-pass); got dc_gain={dc}, hf_gain={hf}")
    if order == 1:
        p = wc * math.sqrt(((hf / mag) ** 2 - 1.0) / (1.0 - (dc / mag) ** 2))
        return control.tf([hf, dc * p], [1.0, p])

    r = _butterworth_unit_roots(order)

    def build(wn):
        p = wn * r
        if hf == 0.0:
            return np.array([]), p, dc * wn**order
        if dc == 0.0:
            return np.zeros(order), p, hf
        return wn * (dc / hf) ** (1.0 / order) * r, p, hf

    def log_gain_err(log_wn):
        z, p, k = build(math.exp(log_wn))
        s = 1j * wc
        g = abs(k * np.prod(s - z) / np.prod(s - p))
        return math.log(g / mag)

    # gain at wc is monotone in wn: -> hf as wn -> 0, -> dc as wn -> inf
    lo, hi = math.log(wc) - 2.0, math.log(wc) + 2.0
    for _ in range(200):
        flo, fhi = log_gain_err(lo), log_gain_err(hi)
        if flo * fhi < 0:
            break
        lo -= 2.0
        hi += 2.0
    else:  # pragma: no cover - gains straddle mag, so a bracket exists
        raise WeightError("makeweight: could not bracket the natural frequency")
    wn = math.exp(brentq(log_gain_err, lo, hi, xtol=1e-14, rtol=1e-14))
    return _zpk_tf(*build(wn))


def check_weight(W, name: str = "W") -> control.StateSpace:
    """Validate a weight for H-infinity design; return it as ``StateSpace``.

    Raises :class:`WeightError` if ``W`` is improper (a transfer function with
    numerator degree > denominator degree), discrete-time, has non-finite
    coefficients, or is not strictly stable (a pole with Re >= 0 -- e.g. a
    pure integrator; shift it to ``s + eps``).  Scalars and real arrays are accepted
    as static weights (bool refused); entries above 1e150 are refused.
    """
    if not isinstance(name, str):
        raise WeightError(f"name: must be a string, got {name!r}", "name")
    if isinstance(W, (bool, np.bool_)):
        raise WeightError(f"{name}: expected a number, TransferFunction or StateSpace, got a bool", name)
    if isinstance(W, (int, float, np.floating, np.integer)) or (
            isinstance(W, np.ndarray)):
        arr = np.atleast_2d(_v.array(W, name, ndim=(0, 1, 2), finite=False, error=WeightError))
        if not np.all(np.isfinite(arr)):
            raise WeightError(f"{name}: static weight contains inf/nan", name)
        if arr.size and np.max(np.abs(arr)) > MAX_ENTRY:
            raise WeightError(f"{name}: static weight entries above {MAX_ENTRY:g}", name)
        return as_ss(arr)
    if isinstance(W, control.TransferFunction):
        if _is_discrete(W):
            raise WeightError(f"{name}: discrete-time weights are not supported")
        for i in range(W.noutputs):
            for j in range(W.ninputs):
                num = np.trim_zeros(np.atleast_1d(W.num[i][j]), "f")
                den = np.trim_zeros(np.atleast_1d(W.den[i][j]), "f")
                if len(den) == 0:
                    raise WeightError(f"{name}[{i},{j}]: zero denominator")
                if not (np.all(np.isfinite(num)) and np.all(np.isfinite(den))):
                    raise WeightError(f"{name}[{i},{j}]: coefficients contain inf/nan")
                if len(num) > len(den):
                    raise WeightError(
                        f"{name}[{i},{j}] is improper (numerator degree {len(num) - 1} > "
                        f"denominator degree {len(den) - 1}): add high-frequency poles, "
                        "e.g. multiply by 1/(tau s + 1)^k with a fast tau")
        Wss = control.tf2ss(W)
    elif isinstance(W, control.StateSpace):
        if _is_discrete(W):
            raise WeightError(f"{name}: discrete-time weights are not supported")
        Wss = W
    else:
        raise WeightError(f"{name}: expected a number, TransferFunction or StateSpace, got {type(W)!r}")
    mats = [np.asarray(M, dtype=float) for M in (Wss.A, Wss.B, Wss.C, Wss.D)]
    if not all(np.all(np.isfinite(M)) for M in mats):
        raise WeightError(f"{name}: state-space matrices contain inf/nan", name)
    if any(M.size and np.max(np.abs(M)) > MAX_ENTRY for M in mats):
        raise WeightError(f"{name}: state-space entries above {MAX_ENTRY:g}; rescale the weight", name)
    A = mats[0]
    if A.size:
        ev = np.linalg.eigvals(A)
        # only poles that reach the input-output map matter; use a minimal realisation
        Wm = control.minreal(Wss, verbose=False) if A.shape[0] else Wss
        evm = np.linalg.eigvals(np.asarray(Wm.A, dtype=float)) if Wm.nstates else np.array([])
        bad = evm[evm.real >= -1e-12 * max(1.0, np.abs(ev).max())]
        if bad.size:
            raise WeightError(
                f"{name} is not stable: pole(s) {np.round(bad, 9).tolist()} with Re >= 0. "
                "Weights must be stable (their poles become uncontrollable/unobservable "
                "modes of the generalized plant); replace 1/s by 1/(s + eps)")
    return Wss


def _broadcast(Wss: control.StateSpace, n: int, name: str) -> control.StateSpace:
    if Wss.ninputs == n and Wss.noutputs == n:
        return Wss
    if Wss.ninputs == 1 and Wss.noutputs == 1:
        if n == 1:
            return Wss
        return control.append(*([Wss] * n))
    raise WeightError(f"{name} must be SISO or {n}x{n}, got {Wss.noutputs}x{Wss.ninputs}")


def mixsyn_plant(G, W1=None, W2=None, W3=None) -> control.StateSpace:
    """S / KS / T mixed-sensitivity generalized plant (like ``control.augw``).

    Parameters
    ----------
    G : plant (ny x nu), continuous time, proper.
    W1 : weight on the sensitivity S (ny x ny or SISO, broadcast to diagonal).
    W2 : weight on the control signal / KS (nu x nu or SISO).
    W3 : weight on the complementary sensitivity T (ny x ny or SISO); must be
        proper here (MATLAB allows improper W3, we do not).
    At least one weight must be given.

    Returns a ``control.StateSpace`` with inputs ``w[i]`` then ``u[i]`` and
    outputs ``z1[i]``, ``z2[i]``, ``z3[i]`` (for the weights given) then
    ``e[i]``; ``nmeas = ny``, ``ncon = nu`` for :func:`hinfsyn`.
    States are ordered ``[x_G, x_W1, x_W2, x_W3]``.
    """
    if W1 is None and W2 is None and W3 is None:
        raise WeightError("mixsyn_plant: give at least one of W1, W2, W3")
    if isinstance(G, control.TransferFunction):
        for i in range(G.noutputs):
            for j in range(G.ninputs):
                num = np.trim_zeros(np.atleast_1d(G.num[i][j]), "f")
                den = np.trim_zeros(np.atleast_1d(G.den[i][j]), "f")
                if len(num) > len(den) and np.all(np.isfinite(num)) and np.all(np.isfinite(den)):
                    raise WeightError(f"G[{i},{j}] is improper", "G")
    Gs = _v.lti(G, "G", max_abs=MAX_ENTRY, error=WeightError)  # coefficients checked before conversion
    if _is_discrete(Gs):
        raise WeightError("G: mixsyn_plant takes continuous-time G only", "G")
    ny, nu = Gs.noutputs, Gs.ninputs
    Ag, Bg, Cg, Dg = (np.asarray(M, dtype=float) for M in (Gs.A, Gs.B, Gs.C, Gs.D))
    ng = Ag.shape[0]
    blocks = []   # (name, StateSpace, driven-by: 'e' | 'u' | 'y')
    if W1 is not None:
        blocks.append(("z1", _broadcast(check_weight(W1, "W1"), ny, "W1"), "e"))
    if W2 is not None:
        blocks.append(("z2", _broadcast(check_weight(W2, "W2"), nu, "W2"), "u"))
    if W3 is not None:
        blocks.append(("z3", _broadcast(check_weight(W3, "W3"), ny, "W3"), "y"))

    # signals as linear maps of [x; w; u]:  e = w - y,  y = Cg xg + Dg u
    nw = ny
    nx = ng + sum(b[1].nstates for b in blocks)
    Z = lambda r, c: np.zeros((r, c))
    # rows giving [xg-part, w-part, u-part] of e, u, y
    sig = {
        "y": (Cg, Z(ny, nw), Dg),
        "e": (-Cg, np.eye(ny), -Dg),
        "u": (Z(nu, ng), Z(nu, nw), np.eye(nu)),
    }
    A = np.zeros((nx, nx))
    B = np.zeros((nx, nw + nu))
    A[:ng, :ng] = Ag
    B[:ng, nw:] = Bg
    Crows, Drows, out_names = [], [], []
    off = ng
    for zname, Wss, src in blocks:
        Aw, Bw, Cw, Dw = (np.asarray(M, dtype=float) for M in (Wss.A, Wss.B, Wss.C, Wss.D))
        k = Aw.shape[0]
        Sx, Sw, Su = sig[src]
        A[off:off + k, off:off + k] = Aw
        A[off:off + k, :ng] = Bw @ Sx
        B[off:off + k, :nw] = Bw @ Sw
        B[off:off + k, nw:] = Bw @ Su
        Crow = np.zeros((Cw.shape[0], nx))
        Crow[:, off:off + k] = Cw
        Crow[:, :ng] = Dw @ Sx
        Crows.append(Crow)
        Drows.append(np.hstack([Dw @ Sw, Dw @ Su]))
        out_names += [f"{zname}[{i}]" for i in range(Cw.shape[0])]
        off += k
    Ce = np.zeros((ny, nx))
    Ce[:, :ng] = -Cg
    Crows.append(Ce)
    Drows.append(np.hstack([np.eye(ny), -Dg]))
    out_names += [f"e[{i}]" for i in range(ny)]
    C = np.vstack(Crows)
    D = np.vstack(Drows)
    in_names = [f"w[{i}]" for i in range(nw)] + [f"u[{i}]" for i in range(nu)]
    return control.ss(A, B, C, D, inputs=in_names, outputs=out_names, name="mixsyn_plant")
