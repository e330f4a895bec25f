"""``verify``: prove that a controller file runs and does what its design promised.

Steps, each reported pass/fail:

1. load: schema and checksum validated (:func:`avis_design.runtime.load`);
2. impulse: the runtime's impulse response per input equals the file's discrete state
   space simulated independently by ``scipy.signal.dlsim`` (relative 1e-9);
3. chirp: a logarithmic chirp from fs/1e4 to fs/20 per input, run through the runtime,
   compared with the continuous design (stored in the file) simulated from rest by
   python-control's ``forced_response``: relative RMS error below ``chirp_tol``
   (Tustin/ZOH differences below fs/20 are a few per cent); skipped (and said so) for a
   controller given already discrete or an unstable continuous design;
4. sines: the same comparison for sines at six frequencies from fs/2000 to fs/20, one
   input at a time (both responses from rest, so transients, lightly damped controller
   modes and integrators are in both);
5. input size: a wrong-sized input is refused by the runtime;
6. adaptation (files with an ``adaptation`` section only): the adaptive runtime fed no
   error samples gives exactly the fixed coefficients' output (relative 1e-12: the
   section's initial weights are the exported filter); fed a random error record (std 1 in
   the error units, not a plant's response: a stress test) its outputs and weights stay
   finite -- a divergence is stopped with the sample reported, never a NaN.

A diverging simulation never passes: every comparison is NaN-aware (a NaN or Inf in the
runtime's output or in a reference makes the deviation infinite, and the step fails, saying
at which sample the output stopped being finite), and a step whose simulation raises
(``ValueError``, ``ArithmeticError``, ``LinAlgError``) fails with that message.  The load step
reports the reader's stability verdict (``ControllerFile.validation``).

scipy and python-control simulate; the comparison and report are ours.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import control
import numpy as np
import scipy.signal


@dataclass
class VerifyReport:
    path: Path
    steps: list = field(default_factory=list)  # (name, passed: bool | None, detail)

    @property
    def passed(self) -> bool:
        return all(p is not False for _, p, _ in self.steps)

    def add(self, name: str, passed: bool | None, detail: str) -> None:
        self.steps.append((name, passed, detail))

    def __str__(self) -> str:
        word = {True: "PASS", False: "FAIL", None: "SKIP"}
        rows = [f"verify {self.path}"]
        rows += [f"  [{word[p]}] {name}: {detail}" for name, p, detail in self.steps]
        rows.append(f"  result: {'PASS' if self.passed else 'FAIL'}")
        return "\n".join(rows)


_SIM_ERRORS = (ValueError, ArithmeticError, np.linalg.LinAlgError)


def _nonfinite(*arrays) -> int | None:
    """First sample (row) at which any of the records holds a NaN or Inf, else None."""
    first = None
    for a in arrays:
        a = np.asarray(a, dtype=float)
        if a.size == 0:
            continue
        a = a.reshape(a.shape[0], -1) if a.ndim else a.reshape(1, 1)
        bad = np.flatnonzero(~np.isfinite(a).all(axis=1))
        if bad.size and (first is None or bad[0] < first):
            first = int(bad[0])
    return first


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    """max|a - b| / max|b|; inf when either record holds a NaN or Inf (a diverged simulation)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if _nonfinite(a, b) is not None:
        return math.inf
    scale = max(float(np.max(np.abs(b), initial=0.0)), 1e-300)
    return float(np.max(np.abs(a - b), initial=0.0) / scale)


def _rms_rel(Y: np.ndarray, Yc: np.ndarray) -> float:
    """RMS(Y - Yc) / RMS(Yc); inf for a non-finite record."""
    if _nonfinite(Y, Yc) is not None:
        return math.inf
    peak = float(max(np.max(np.abs(Y), initial=0.0), np.max(np.abs(Yc), initial=0.0)))
    if peak == 0.0:
        return 0.0
    Y, Yc = Y / peak, Yc / peak  # squares of huge (finite) outputs must not overflow to inf/inf
    scale = max(float(np.sqrt(np.mean(Yc ** 2))), 1e-300)
    return float(np.sqrt(np.mean((Y - Yc) ** 2)) / scale)


def _worse(worst: float, dev: float) -> float:
    """The larger deviation, NaN counting as infinitely large (the built-in max() would drop it)."""
    return math.inf if math.isnan(dev) or math.isnan(worst) else max(worst, dev)


def _diverged(where: str, k: int) -> str:
    return f"simulation diverged: {where} is not finite from sample {k} on"


def verify(path, *, n_samples: int = 4000, chirp_tol: float = 0.05) -> VerifyReport:
    """Run the checks above on the controller file at ``path``; never raises on a bad file."""
    from avis_design import runtime

    report = VerifyReport(Path(path))
    try:
        rt = runtime.load(path)
    except (ValueError, OSError, RecursionError, MemoryError) as exc:
        report.add("load", False, str(exc))
        return report
    f = rt.file
    stab = (f.validation or {}).get("stability", {}).get("state_space") or {}
    verdict = (f"; stability: {stab['status']} (max|z| = {stab['max_abs_pole']:.12g})" if stab else "")
    if stab.get("status") not in (None, "stable", "marginal"):
        verdict += f", exported with allow_unstable: {f.metadata.get('allow_unstable')}"
    report.add("load", True, f"format v{f.format_version}, sha256 {f.sha256[:12]}..., {rt.ninputs} in, {rt.noutputs} out, "
                             f"fs {f.fs_hz:g} Hz, realization {f.realization}{verdict}")
    with np.errstate(all="ignore"):  # overflow in a diverging replay is reported by the steps, not warned
        for name, step in (("impulse", _impulse_step), ("chirp/sines", _continuous_steps)):
            try:
                step(report, rt, n_samples, chirp_tol)
            except _SIM_ERRORS as exc:
                report.add(name, False, f"simulation failed: {type(exc).__name__}: {exc}")
        if f.adaptation is not None:
            try:
                _adaptation_check(report, path, rt, n_samples)
            except _SIM_ERRORS as exc:
                report.add("adaptation", False, f"simulation failed: {type(exc).__name__}: {exc}")
    try:
        rt.reset()
        rt.step(np.zeros(rt.ninputs + 1))
        report.add("input size", False, "a wrong-sized input vector was accepted")
    except ValueError as exc:
        report.add("input size", True, f"wrong-sized input refused ({exc})")
    rt.reset()
    return report


def _impulse_step(report: VerifyReport, rt, n_samples: int, chirp_tol: float) -> None:
    """Step 2: the runtime's impulse responses against scipy's dlsim of the file's state space."""
    f = rt.file
    nx = f.A.shape[0]
    dsys = (f.A, f.B, f.C, f.D, f.dt) if nx else (np.zeros((1, 1)), np.zeros((1, rt.ninputs)), np.zeros((rt.noutputs, 1)), f.D, f.dt)
    def impulse(U, j):
        U[0, j] = 1.0

    worst, bad = _per_input(rt, n_samples, impulse, lambda U: scipy.signal.dlsim(dsys, U)[1], _rel)
    if bad is not None:
        report.add("impulse", False, _diverged(f"the impulse response from input {bad[0]}", bad[1]))
        return
    report.add("impulse", worst <= 1e-9, f"runtime vs dlsim of the file's state space: worst relative deviation {worst:.2e}")


def _per_input(rt, n_samples: int, excite, reference, deviation):
    """Drive the runtime one input at a time (``excite(U, j)`` fills column j of a zero
    ``n_samples`` x inputs signal) and compare with ``reference(U)``: (worst ``deviation``,
    (input, first non-finite sample) of the first input whose response is not finite, or None)."""
    worst, bad = 0.0, None
    for j in range(rt.ninputs):
        U = np.zeros((n_samples, rt.ninputs))
        excite(U, j)
        Y, Yref = rt.run(U), reference(U)
        k = _nonfinite(Y, Yref)
        if k is not None and bad is None:
            bad = (j, k)
        worst = _worse(worst, deviation(Y, Yref))
    return worst, bad


def _continuous_steps(report: VerifyReport, rt, n_samples: int, chirp_tol: float) -> None:
    """Steps 3 and 4: chirp and sines against the continuous design stored in the file."""
    f = rt.file
    cont = f.continuous_sys()
    unstable = cont is not None and bool(cont.nstates) and not bool(np.max(np.real(cont.poles())) <= 1e-9)
    if cont is None:
        report.add("chirp", None, "the controller was given discrete: no continuous design to compare with")
        return
    if unstable:
        report.add("chirp", None, "continuous design is unstable: its response to a chirp grows without bound")
        return
    t = np.arange(n_samples) * f.dt
    f0, f1 = f.fs_hz / 1e4, f.fs_hz / 20
    chirp = scipy.signal.chirp(t, f0=f0, t1=t[-1], f1=f1, method="logarithmic")
    def sweep(U, j):
        U[:, j] = chirp

    worst, bad = _per_input(rt, n_samples, sweep,
                            lambda U: np.atleast_2d(control.forced_response(cont, t, U.T).outputs).T, _rms_rel)
    if bad is not None:
        report.add("chirp", False, _diverged(f"the chirp response from input {bad[0]}", bad[1]))
    else:
        report.add("chirp", worst <= chirp_tol,
                   f"runtime vs continuous design, log chirp {f0:g}-{f1:g} Hz: relative RMS error {worst:.3e} (tol {chirp_tol:g})")
    worst, at = _sine_check(rt, cont)
    report.add("sines", worst <= chirp_tol,
               f"sine responses vs continuous design, fs/2000..fs/20: worst relative RMS deviation "
               f"{worst:.3e} at {at:.4g} Hz (tol {chirp_tol:g})" + (" (a response is not finite)" if math.isinf(worst) else ""))


def _sine_check(rt, cont, *, n_freq: int = 6, periods: int = 4) -> tuple[float, float]:
    """Worst relative deviation of the runtime's response to sines from the continuous design's.

    Both start from rest and are compared sample by sample (the continuous one simulated by
    python-control), so transients, slow poles and integrators are in both and need no
    settling time; the error is the RMS difference over the RMS of the design's output.
    """
    fs = rt.file.fs_hz
    freqs = np.logspace(np.log10(fs / 2000), np.log10(fs / 20), n_freq)
    worst, at = 0.0, float(freqs[0])
    for f in freqs:
        n = int(round(periods * fs / f))
        t = np.arange(n) / fs
        for j in range(rt.ninputs):
            U = np.zeros((n, rt.ninputs))
            U[:, j] = np.sin(2 * np.pi * f * t)
            Y = rt.run(U)
            Yc = np.atleast_2d(control.forced_response(cont, t, U.T).outputs).T
            if _nonfinite(Y, Yc) is None and float(np.max(np.abs(Yc), initial=0.0)) == 0.0:
                continue  # no response to compare with (an input the design does not use)
            dev = _rms_rel(Y, Yc)
            if not dev <= worst:  # also takes NaN/inf: a diverged replay is the worst case
                worst, at = _worse(worst, dev), float(f)
    return worst, at


def _adaptation_check(report: VerifyReport, path, rt, n_samples: int) -> None:
    """Step 6 of the module docstring, on the adaptive runtime ``rt`` of the file at ``path``."""
    from avis_design import runtime

    rng = np.random.default_rng(0)
    U = rng.standard_normal((n_samples, rt.ninputs))
    fixed = runtime.load(path, adaptive=False).run(U)
    dev = _rel(rt.run(U), fixed)
    report.add("adaptation: frozen", dev <= 1e-12,
               f"{rt.kind} runtime without error samples vs the fixed coefficients: relative deviation {dev:.2e}")
    E = rng.standard_normal((n_samples, rt.nerrors))
    with warnings.catch_warnings():  # the divergence stop is reported below, not warned about
        warnings.simplefilter("ignore", RuntimeWarning)
        Y = rt.run(U, E)
    finite = bool(np.all(np.isfinite(Y)) and all(np.all(np.isfinite(w)) for w in rt.weights.values()))
    stopped = getattr(rt, "diverged_at", None)
    report.add("adaptation: bounded", finite,
               f"{n_samples} samples with a random error record ({', '.join(rt.error_names)}): outputs and weights "
               f"finite: {finite}; " + (f"divergence stopped at sample {stopped}" if stopped is not None
                                       else "no divergence"))
    rt.reset()
