"""Realisations of a discrete controller for export: real-Schur state space and second-order sections.

Library use
-----------
* ``scipy.linalg.schur`` (real Schur form), ``scipy.signal.zpk2sos`` (pairing poles and
  zeros into biquads), python-control / slycot ``StateSpace.zeros`` (invariant zeros) and
  ``control.minreal`` (only to drop the states of the other channels of a decoupled MIMO
  controller), ``numpy.linalg.eigvals`` (poles).
* Our own: the choice of form, the SISO gain fit (:func:`siso_zpk`), the diagonal (decoupling) test, the delay correction after
  ``zpk2sos`` (which pads missing zeros with zeros at the origin and so would drop the
  relative-degree delay), the frequency responses and the float32 quantisation.

State-space form: real Schur
----------------------------
``A_s = Q^T A Q``, ``B_s = Q^T B``, ``C_s = C Q`` with ``Q`` orthogonal, ``A_s`` quasi upper
triangular (1x1 and standardised 2x2 blocks on the diagonal hold the poles).  Chosen because

* the transformation is orthogonal (condition number 1): it adds no error of its own;
* it exists for every A, including integrators and repeated poles, where a balanced
  realisation (needs an asymptotically stable, minimal system for its Gramians) or a
  block-diagonal modal form (ill-conditioned for close or repeated poles) fail;
* the poles can be read from the diagonal blocks, and rounding the coefficients to float32
  perturbs them by O(eps32 * |A_s|) times their eigenvalue condition numbers only.

No minimal-realisation step is applied: the exported system has exactly the states of the
discretised controller.

SOS
---
Coefficient rows are ``[b0, b1, b2, a0, a1, a2]`` (``a0 == 1``), the section transfer function
is ``(b0 + b1 z^-1 + b2 z^-2) / (1 + a1 z^-1 + a2 z^-2)``, as in ``scipy.signal.sosfilt``.
For a SISO controller there is one cascade; for a square MIMO controller whose off-diagonal
transfer functions are identically zero (decoupled) there is one cascade per channel ``i``,
from input ``i`` to output ``i``.  SOS for a coupled MIMO controller is refused.

Acceptance of a cascade: one function, :func:`sos_vs_ss`, decides, both in
:func:`sos_realization` (refusal) and in the ``sos_vs_ss`` export check: the H-infinity-relative
:func:`sos_deviation` of the cascade from the *real-Schur* realisation :func:`ss_realization`
(the realisation the file carries).  Measuring against any other realisation of the system
(e.g. a companion form) would mix in its own rounding, which for ill-conditioned
6th/7th-order controllers is at the 1e-6 level.
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np
import scipy.linalg
import scipy.signal

#: Name of the state-space form written to the controller file.
SS_FORM = "real_schur"


def _as2d(m, rows: int, cols: int) -> np.ndarray:
    a = np.asarray(m, dtype=np.float64)
    if a.size == 0:
        return np.zeros((rows, cols))
    return a.reshape(rows, cols)


def _quantize(a: np.ndarray, dtype) -> np.ndarray:
    """Round to ``dtype`` and back to float64; values beyond its range become +-inf."""
    with np.errstate(over="ignore"):
        return np.asarray(a, dtype=np.float64).astype(dtype).astype(np.float64)


@dataclass(frozen=True)
class StateSpaceRealization:
    """x[k+1] = A x[k] + B u[k], y[k] = C x[k] + D u[k]; float64 arrays, ``dt`` in s."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float
    form: str = SS_FORM

    @property
    def nx(self) -> int:
        return int(self.A.shape[0])

    @property
    def nu(self) -> int:
        return int(self.D.shape[1])

    @property
    def ny(self) -> int:
        return int(self.D.shape[0])

    def poles(self) -> np.ndarray:
        return np.linalg.eigvals(self.A) if self.nx else np.zeros(0, dtype=complex)

    def freqresp(self, f_hz) -> np.ndarray:
        """H(exp(j 2 pi f dt)) for f in Hz, shape (nf, ny, nu).  Own code (numpy)."""
        z = np.exp(2j * np.pi * np.asarray(f_hz, dtype=float) * self.dt)
        out = np.empty((z.size, self.ny, self.nu), dtype=complex)
        eye = np.eye(self.nx)
        for i, zi in enumerate(z):
            out[i] = self.D + (self.C @ np.linalg.solve(zi * eye - self.A, self.B) if self.nx else 0.0)
        return out

    def quantized(self, dtype=np.float32) -> "StateSpaceRealization":
        """The same realisation with every coefficient rounded to ``dtype`` (returned as float64)."""
        return StateSpaceRealization(*(_quantize(m, dtype) for m in (self.A, self.B, self.C, self.D)), self.dt, self.form)

    def arrays(self) -> dict[str, np.ndarray]:
        return {"A": self.A, "B": self.B, "C": self.C, "D": self.D}

    def is_finite(self) -> bool:
        return all(bool(np.all(np.isfinite(m))) for m in (self.A, self.B, self.C, self.D))


@dataclass(frozen=True)
class SOSChannel:
    """One biquad cascade from controller input ``input`` to output ``output``; ``sos`` is (nsec, 6)."""

    input: int
    output: int
    sos: np.ndarray


@dataclass(frozen=True)
class SOSRealization:
    """Per-channel SOS cascades (direct form II transposed in the runtimes); ``dt`` in s."""

    channels: tuple[SOSChannel, ...]
    nu: int
    ny: int
    dt: float

    def poles(self) -> np.ndarray:
        roots = [np.roots(row[3:]) for ch in self.channels for row in ch.sos]
        return np.concatenate(roots) if roots else np.zeros(0, dtype=complex)

    def freqresp(self, f_hz) -> np.ndarray:
        """H(exp(j 2 pi f dt)), shape (nf, ny, nu), zero off the channels.  Own code (numpy)."""
        w = np.exp(-2j * np.pi * np.asarray(f_hz, dtype=float) * self.dt)
        out = np.zeros((w.size, self.ny, self.nu), dtype=complex)
        for ch in self.channels:
            out[:, ch.output, ch.input] = sos_response(ch.sos, w)
        return out

    def is_finite(self) -> bool:
        return all(bool(np.all(np.isfinite(c.sos))) for c in self.channels)

    def quantized(self, dtype=np.float32) -> "SOSRealization":
        return SOSRealization(
            tuple(SOSChannel(c.input, c.output, _quantize(c.sos, dtype)) for c in self.channels), self.nu, self.ny, self.dt
        )


def sos_response(sos: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Product over sections of (b0 + b1 w + b2 w^2)/(a0 + a1 w + a2 w^2) at w = z^-1.  Own code."""
    h = np.ones_like(w, dtype=complex)
    for b0, b1, b2, a0, a1, a2 in np.asarray(sos, dtype=float):
        h = h * (b0 + w * (b1 + w * b2)) / (a0 + w * (a1 + w * a2))
    return h


def _system_arrays(sys: control.StateSpace):
    if not sys.dt or sys.dt is True:
        raise ValueError("a realisation for export needs a discrete system with a numeric dt (call discretize first)")
    n, m, p = sys.nstates, sys.ninputs, sys.noutputs
    return _as2d(sys.A, n, n), _as2d(sys.B, n, m), _as2d(sys.C, p, n), _as2d(sys.D, p, m), float(sys.dt)


def ss_realization(sys: control.StateSpace) -> StateSpaceRealization:
    """Real-Schur realisation of a discrete ``control.StateSpace`` (see module docstring)."""
    A, B, C, D, dt = _system_arrays(sys)
    if A.shape[0] == 0:
        return StateSpaceRealization(A, B, C, D, dt)
    T, Q = scipy.linalg.schur(A, output="real")
    return StateSpaceRealization(np.ascontiguousarray(T), Q.T @ B, C @ Q, D.copy(), dt)


def offdiagonal_coupling(sys: control.StateSpace) -> float:
    """Largest relative size of an off-diagonal transfer function of a square system.

    H_ij == 0 exactly iff D_ij == 0 and C_i A^k B_j == 0 for k = 0..n-1 (Cayley-Hamilton).
    Each Markov parameter is measured relative to ``|C_i| |A^k B_j|`` (and D_ij to max|D|);
    the function returns the largest such ratio (0 for a SISO or exactly diagonal system).
    """
    A, B, C, D = (np.asarray(sys.A, float), np.asarray(sys.B, float), np.asarray(sys.C, float), np.asarray(sys.D, float))
    p, m = D.shape
    if p != m:
        return np.inf
    worst = 0.0
    dscale = float(np.max(np.abs(D), initial=0.0))
    n = sys.nstates
    for j in range(m):
        kry = []
        v = B[:, j] if n else np.zeros(0)
        for _ in range(n):
            kry.append(v)
            v = A @ v
        for i in range(p):
            if i == j:
                continue
            if D[i, j] != 0.0:
                worst = max(worst, abs(D[i, j]) / dscale)
            ci = C[i, :] if n else np.zeros(0)
            cn = float(np.linalg.norm(ci))
            for v in kry:
                scale = cn * float(np.linalg.norm(v))
                if scale > 0.0:
                    worst = max(worst, abs(float(ci @ v)) / scale)
    return worst


def _delay_shift(sos: np.ndarray, delays: int) -> np.ndarray:
    """Multiply a cascade by z^-delays by shifting numerators [b0,b1,b2] -> [0,b0,b1] where b2 == 0."""
    sos = np.array(sos, dtype=float)
    for _ in range(delays):
        for row in sos:
            if row[2] == 0.0:
                row[0], row[1], row[2] = 0.0, row[0], row[1]
                break
        else:  # cannot happen: zpk2sos padded one zero at the origin per missing zero
            raise RuntimeError("internal error: no section with a zero at the origin to absorb a delay")
    return sos


def siso_zpk(A, B, C, D) -> tuple[np.ndarray, np.ndarray, float]:
    """Zeros, poles and gain of a discrete SISO state space, H(z) = k prod(z - z_i) / prod(z - p_i).

    Poles: ``numpy.linalg.eigvals(A)``.  Zeros: for a clearly bi-proper system
    (|D| > 1e-8 |C| |B|) the eigenvalues of ``A - B C / D`` (all n of them); otherwise the invariant zeros from
    python-control (``StateSpace.zeros``, slycot AB08ND).  Both stay accurate when the poles
    cluster near z = 1 (a fast sample rate) where the polynomial route of
    ``scipy.signal.ss2zpk`` loses digits.  A cluster of m equal zeros or poles is only known
    to ~eps^(1/m) member by member, but the cascade only needs their symmetric functions.
    What a state space cannot give accurately (e.g. the 6-fold zero at z = -1 of a Tustin
    6th-order all-pole lowpass with a tiny D) is caught by :func:`sos_realization`'s
    consistency check.  Gain (own): least-squares fit of the real k to H(z) evaluated from the state
    space at 16 points on the circle |z| = 2 max(1, |p|, |z|), away from all poles and zeros.
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float).reshape(-1, 1)
    C = np.asarray(C, dtype=float).reshape(1, -1)
    Dm = np.asarray(D, dtype=float).reshape(1, 1)
    n = A.shape[0]
    p = np.linalg.eigvals(A)
    if n and abs(Dm[0, 0]) > 1e-8 * float(np.linalg.norm(C) * np.linalg.norm(B)):
        # bi-proper: all n zeros are the eigenvalues of A - B D^-1 C (keeps every member of a
        # cluster such as Tustin's n-fold zero at z = -1, which rank decisions would drop)
        z = np.linalg.eigvals(A - B @ C / Dm[0, 0])
    else:
        z = np.asarray(control.ss(A, B, C, Dm, True).zeros(), dtype=complex)
        z = z[np.isfinite(z)]
    radius = 2.0 * max(1.0, float(np.max(np.abs(np.concatenate([p, z])), initial=0.0)))
    pts = radius * np.exp(2j * np.pi * (np.arange(16) + 0.5) / 16)
    h = np.array([(C @ np.linalg.solve(q * np.eye(n) - A, B))[0, 0] + Dm[0, 0] for q in pts])
    g = np.array([np.prod(q - z) / np.prod(q - p) for q in pts])
    k = float(np.real(np.vdot(g, h)) / np.real(np.vdot(g, g)))
    if np.max(np.abs(h)) <= 1e-14 * (np.linalg.norm(C) * np.linalg.norm(B) / radius + abs(Dm[0, 0])):
        k = 0.0
    return z, p, k


def siso_sos(A, B, C, D) -> np.ndarray:
    """SOS (nsec, 6) of a discrete SISO state space (own zpk, scipy zpk2sos, own delay correction)."""
    A = np.asarray(A, dtype=float)
    D = float(np.asarray(D, dtype=float).reshape(-1)[0])
    if A.shape[0] == 0:
        return np.array([[D, 0.0, 0.0, 1.0, 0.0, 0.0]])
    z, p, k = siso_zpk(A, B, C, D)
    if k == 0.0:
        return np.array([[0.0, 0.0, 0.0, 1.0, 0.0, 0.0]])
    sos = scipy.signal.zpk2sos(z, p, k, pairing="nearest")
    return _delay_shift(sos, len(p) - len(z))


def sos_realization(sys: control.StateSpace, *, coupling_tol: float = 1e-9, sos_tol: float | None = None) -> SOSRealization:
    """Second-order sections per channel of a discrete SISO or decoupled square MIMO system.

    Raises ``ValueError`` for a MIMO system whose off-diagonal transfer functions are not all
    zero (relative size above ``coupling_tol``, see :func:`offdiagonal_coupling`), and for a
    cascade that fails :func:`sos_vs_ss` with tolerance ``sos_tol`` (default :data:`SOS_TOL`)
    against ``ss_realization(sys)``: the refusal is exactly ``sos_deviation(sos_realization(sys,
    sos_tol=np.inf), ss_realization(sys)) > sos_tol`` (the message quotes that number).
    """
    sos_tol = SOS_TOL if sos_tol is None else float(sos_tol)
    A, B, C, D, dt = _system_arrays(sys)
    p, m = D.shape
    if p == 1 and m == 1:
        return _consistent(SOSRealization((SOSChannel(0, 0, siso_sos(A, B, C, D)),), 1, 1, dt), sys, sos_tol)
    if p != m:
        raise ValueError(
            f"SOS realisation needs a SISO or square decoupled (diagonal) controller; this one is {p}x{m} "
            "(outputs x inputs): export it with realization='ss'"
        )
    coupling = offdiagonal_coupling(sys)
    if coupling > coupling_tol:
        raise ValueError(
            f"SOS realisation refused: the {p}x{m} controller is not diagonal (coupled channels, relative "
            f"off-diagonal size {coupling:.3g} > {coupling_tol:g}); export it with realization='ss'"
        )
    channels = []
    for i in range(m):
        sub = control.ss(A, B[:, [i]], C[[i], :], D[[i], :][:, [i]], dt) if A.shape[0] else None
        if sub is not None:
            sub = control.minreal(sub, verbose=False)
            Ai, Bi, Ci, Di = sub.A, sub.B, sub.C, sub.D
        else:
            Ai, Bi, Ci, Di = np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), D[[i], :][:, [i]]
        channels.append(SOSChannel(i, i, siso_sos(Ai, Bi, Ci, Di)))
    return _consistent(SOSRealization(tuple(channels), m, p, dt), sys, sos_tol)


#: Largest accepted H-infinity-relative deviation of the SOS cascade from the state space.
SOS_TOL = 1e-6


def sos_deviation(sos: SOSRealization, ss: StateSpaceRealization) -> float:
    """max_f ||H_sos - H_ss||_2 / max_f ||H_ss||_2 on 400 log-spaced frequencies up to 0.49 fs.

    An H-infinity-relative measure: it bounds the l2 norm of the output difference by this
    number times ||H_ss||_inf ||u||_2 (up to the frequency grid).
    """
    fs = 1.0 / ss.dt
    f = np.logspace(np.log10(0.49 * fs) - 5.0, np.log10(0.49 * fs), 400)
    hs, hr = sos.freqresp(f), ss.freqresp(f)
    ref = float(np.max(np.linalg.norm(hr, ord=2, axis=(1, 2))))
    dev = float(np.max(np.linalg.norm(hs - hr, ord=2, axis=(1, 2))))
    return dev / ref if ref > 0 else dev


def sos_vs_ss(sos: SOSRealization, ss: StateSpaceRealization, tol: float = SOS_TOL) -> dict:
    """The SOS acceptance criterion: ``{"hinf_relative_deviation", "tolerance", "passed"}``.

    ``passed`` is ``sos_deviation(sos, ss) <= tol`` (false for NaN).  This one function is both
    the refusal criterion of :func:`sos_realization` (with ``ss = ss_realization(sys)``, the
    exported real-Schur state space) and the ``sos_vs_ss`` check of
    :func:`avis_design.export.checks.check_realization`, so the two cannot disagree.
    """
    dev = sos_deviation(sos, ss)
    return {"hinf_relative_deviation": dev, "tolerance": float(tol), "passed": bool(dev <= tol)}


def _consistent(sos: SOSRealization, sys: control.StateSpace, tol: float) -> SOSRealization:
    # measured against the exported real-Schur realisation, not sys's own (possibly companion,
    # badly conditioned) one: that is what the runtime's state space and the checks use
    crit = sos_vs_ss(sos, ss_realization(sys), tol)
    if not crit["passed"]:
        raise ValueError(
            f"SOS realisation refused: the cascade deviates from the state space by {crit['hinf_relative_deviation']!r} "
            f"(H-infinity relative, sos_deviation against the real-Schur realisation, tolerance {tol:g}); its "
            "poles/zeros cannot be computed accurately from the state space (clustered poles or zeros, e.g. the "
            "n-fold zero at z = -1 of a Tustin all-pole lowpass); export it with realization='ss'"
        )
    return sos
