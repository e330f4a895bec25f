"""Closing loops around a rig plant, and the closed-loop figures we report.

Wiring convention: a controller input named like a plant output is fed by it; a
controller input named ``e_<y>`` is fed by the tracking error ``r_<y> - y``; every plant
input ``u`` is the sum of the controller outputs named ``u`` and an external
feedforward input ``ff_<u>``.  python-control's ``interconnect`` does the algebra;
the naming scheme is ours.  Continuous and discrete loops work alike (every block takes the
plant's timebase).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Sequence

import control
import numpy as np

from avis_design.controller import Controller


def controller_wiring(plant: control.StateSpace, ctrl: Controller) -> list[tuple[str, float]]:
    """How ``ctrl`` is wired to ``plant`` (the rule of this module, shared with
    :func:`avis_design.margins.wired_loop_transfer`): per controller input, the plant output
    it reads and the sign, +1 for an input named like the output, -1 for ``e_<y>`` (the
    tracking error r_y - y at zero reference).  Checks that every output drives a plant
    input and the timebases agree (a static controller fits either); ValueError naming
    the controller and the signal otherwise."""
    plant_in, plant_out = list(plant.input_labels), list(plant.output_labels)
    for u in ctrl.output_names:
        if u not in plant_in:
            raise ValueError(f"controller '{ctrl.kind}' output '{u}' is not a plant input {plant_in}")
    wiring = []
    for name in ctrl.input_names:
        if name in plant_out:
            wiring.append((name, 1.0))
        elif name.startswith("e_") and name[2:] in plant_out:
            wiring.append((name[2:], -1.0))
        else:
            raise ValueError(f"controller '{ctrl.kind}' input '{name}' is neither a plant output nor e_<output> "
                             f"of {plant_out}")
    if (ctrl.sys.dt or 0) != (plant.dt or 0) and ctrl.sys.nstates != 0:
        raise ValueError(f"controller '{ctrl.kind}' has sample time {ctrl.sys.dt}, the plant {plant.dt}: "
                         "discretise one of them")
    return wiring


def close_loop(plant: control.StateSpace, controllers: Sequence[Controller], *, outputs: Sequence[str] | None = None,
               exogenous: Sequence[str] = ()) -> control.StateSpace:
    """Closed loop with inputs ``ff_<u>`` for every actuator, ``r_<y>`` per tracked output,
    the plant inputs listed in ``exogenous`` (e.g. floor motion), and ``outputs`` (default
    all plant outputs)."""
    dt = plant.dt  # continuous (0) or discrete: every block of the loop shares the plant's timebase
    plant_in = list(plant.input_labels)
    plant_out = list(plant.output_labels)
    systems, inputs = [plant], []
    actuated: dict[str, list[str]] = {}
    for k, ctrl in enumerate(controllers):
        wiring = controller_wiring(plant, ctrl)
        renamed_out = [f"{y}__c{k}" for y in ctrl.output_names]
        for y, r in zip(ctrl.output_names, renamed_out):
            actuated.setdefault(y, []).append(r)
        for name, (y, sign) in zip(ctrl.input_names, wiring):
            if sign < 0:
                systems.append(control.summing_junction([f"r_{y}", f"-{y}"], name, name=f"err_{y}", dt=dt))
                inputs.append(f"r_{y}")
        sys = ctrl.sys
        systems.append(control.ss(sys.A, sys.B, sys.C, sys.D, dt, inputs=list(ctrl.input_names), outputs=renamed_out,
                                  name=f"c{k}_{ctrl.kind}"))
    for u in plant_in:
        if u in exogenous:
            inputs.append(u)
            continue
        parts = actuated.get(u, [])
        systems.append(control.summing_junction([*parts, f"ff_{u}"], u, name=f"sum_{u}", dt=dt))
        inputs.append(f"ff_{u}")
    outputs = list(outputs) if outputs is not None else plant_out
    for u in exogenous:
        if u not in plant_in:
            raise ValueError(f"exogenous input '{u}' is not a plant input {plant_in}")
    cl = control.interconnect(systems, inplist=list(dict.fromkeys(inputs)), outlist=outputs,
                              inputs=list(dict.fromkeys(inputs)), outputs=outputs, check_unused=False)
    return cl


#: relative part of the stability tolerance: poles within rtol * max|p| of the boundary are marginal
STABILITY_RTOL = 1e-9
#: closed-loop poles less damped than this are reported (a warning, not a verdict)
ZETA_FLOOR = 0.01
#: a stable loop whose stability margin is below this fraction of the passive reference's slowest
#: rate (smallest nonzero |p|) has a "marginal" relative margin (:class:`PoleSummary`)
MARGIN_RTOL = 1e-4


@dataclass(frozen=True)
class PoleSummary:
    """The poles of a system with frequencies (Hz), damping ratios and a stability verdict.

    ``verdict`` is "stable", "marginal" or "unstable": a pole counts as on the boundary
    when ``|Re p| <= tolerance``, the tolerance per pole being
    ``STABILITY_RTOL * max|p| + kappa_i * n * eps * ||A||_1`` (``kappa_i`` the condition
    number of eigenvalue i, so a defective or ill-conditioned pole gets the spread that
    rounding of A's entries gives it).  Discrete systems: the same on ``|z| - 1``, poles and
    tolerance reported in 1/s through ``s = log(z) / dt``.  ``stable`` is ``verdict == "stable"``.
    ``stability_margin`` is ``-max Re(p)`` in 1/s (discrete: of ``log(z)/dt``).
    ``warnings``: marginal poles, poles with ``zeta < ZETA_FLOOR`` and, when built with a
    passive reference, poles less damped than the least-damped passive pole, and a marginal
    relative margin.

    Relative margin (only with a passive reference, e.g. the open-loop rig): ``scale`` is the
    passive system's slowest rate, the smallest ``|p|`` (1/s) of its poles off the origin
    (``|p|`` above the pole's rounding tolerance: rigid-body poles at 0 do not count), and
    ``relative_margin = stability_margin / scale``.  ``margin_verdict`` is "marginal" for a
    stable loop with ``relative_margin < MARGIN_RTOL`` (1e-4), "clear" for a stable loop above
    it, "" without a reference or for a loop that is not stable.  The tolerance: a rig
    parameter stated to four significant digits is rounded by up to 5e-5..5e-4 of its value
    (rig files state three or four), and a relative change of that size in the plant's rates
    moves even a well-conditioned pole by about that fraction of its rate; a margin below
    1e-4 of the slowest passive rate is not established by the model (its sign could flip
    within the precision of the data).  A marginal relative margin is reported (verdict line,
    warning), not refused: ``stable`` and ``verdict`` keep their rounding meaning.
    """

    poles: np.ndarray
    frequencies_hz: np.ndarray
    damping: np.ndarray
    stable: bool
    stability_margin: float  # -max Re(p), 1/s
    verdict: str = ""
    tolerance: np.ndarray | None = None  # per pole, 1/s
    warnings: tuple[str, ...] = ()
    scale: float = float("nan")  # 1/s, the passive reference's slowest rate (NaN without one)
    relative_margin: float = float("nan")  # stability_margin / scale
    margin_verdict: str = ""  # "clear", "marginal" or "" (see the class docstring)

    def verdict_line(self) -> str:
        """``stable (margin 0.007 1/s, 0.00075 of the slowest passive rate 9.36 1/s)``, with
        "; relative margin marginal (< 1e-4)" when it is."""
        text = f"{self.verdict} (margin {self.stability_margin:.4g} 1/s"
        if np.isfinite(self.relative_margin):
            text += f", {self.relative_margin:.2g} of the slowest passive rate {self.scale:.4g} 1/s"
        text += ")"
        if self.margin_verdict == "marginal":
            text += f"; relative margin marginal (< {MARGIN_RTOL:g})"
        return text

    def table(self) -> str:
        rows = ["   f [Hz]     zeta      Re(p) [1/s]"]
        for p, f, z in sorted(zip(self.poles, self.frequencies_hz, self.damping), key=lambda x: x[1]):
            if p.imag < 0:
                continue
            rows.append(f"  {f:8.3f}  {z:8.4f}   {p.real:12.4g}")
        if self.verdict:
            rows.append(f"  verdict: {self.verdict}")
        rows += [f"  warning: {w}" for w in self.warnings]
        return "\n".join(rows)

    def with_reference(self, passive: "PoleSummary", zeta_floor: float = ZETA_FLOOR) -> "PoleSummary":
        """A copy whose warnings also compare the damping with the ``passive`` poles, with the
        relative margin against them (class docstring)."""
        return _referenced(self, passive, zeta_floor)


def _eig_tolerance(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues of A and the rounding tolerance of each (class docstring): the first-order
    bound ``kappa_i * ||E||`` for a perturbation ``||E|| = n eps ||A||_1`` of the entries."""
    import scipy.linalg

    n = A.shape[0]
    ev, vl, vr = scipy.linalg.eig(A, left=True, right=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        kappa = (np.linalg.norm(vl, axis=0) * np.linalg.norm(vr, axis=0)
                 / np.abs(np.sum(vl.conj() * vr, axis=0)))
    kappa = np.where(np.isfinite(kappa), kappa, 1.0 / np.finfo(float).eps)
    return ev, kappa * n * np.finfo(float).eps * np.linalg.norm(A, 1)


def pole_summary(sys, *, passive: PoleSummary | None = None, zeta_floor: float = ZETA_FLOOR) -> PoleSummary:
    """Poles, damping and the tolerance-aware verdict of ``sys`` (a state space or LTI).

    ``passive``: the open-loop (passive rig) summary to compare the damping with (see
    :class:`PoleSummary`).  Discrete systems (``dt > 0``) are judged on ``|z|`` and reported
    through ``s = log(z) / dt``.
    """
    A = getattr(sys, "A", None)
    dt = getattr(sys, "dt", 0) or 0
    dt = 1.0 if dt is True else float(dt)  # True: discrete, unspecified period (one sample)
    if A is not None and np.asarray(A).size:
        p, kappa_tol = _eig_tolerance(np.asarray(A, dtype=float))
    elif A is not None:
        p, kappa_tol = np.zeros(0, complex), np.zeros(0)
    else:
        p = np.asarray(sys.poles(), dtype=complex)
        kappa_tol = np.zeros(p.size)
    p = np.asarray(p, dtype=complex)
    tol = STABILITY_RTOL * (float(np.max(np.abs(p))) if p.size else 0.0) + kappa_tol
    if dt > 0:  # judged on s = log(z)/dt with the tolerance on |z| mapped alike (1/s)
        with np.errstate(divide="ignore"):
            s = np.log(p.astype(complex)) / dt
        tol = np.log1p(tol) / dt
    else:
        s = p
    dist = s.real
    w = np.abs(s)
    with np.errstate(divide="ignore", invalid="ignore"):
        zeta = np.where((w > 0) & np.isfinite(w), -s.real / w, 1.0)  # z = 0: s = -inf, zeta 1
    if np.any(~np.isfinite(p)) or np.any(dist > tol):
        verdict = "unstable"
    elif np.any(np.abs(dist) <= tol):
        verdict = "marginal"
    else:
        verdict = "stable"
    margin = float(-np.max(s.real)) if s.size else np.inf
    out = PoleSummary(s, w / (2 * np.pi), zeta, verdict == "stable", margin, verdict, tol)
    return _referenced(out, passive, zeta_floor)


def _referenced(ps: PoleSummary, passive: PoleSummary | None, zeta_floor: float) -> PoleSummary:
    """``ps`` with its relative margin against ``passive`` and its warnings (None: no reference)."""
    out = dataclasses.replace(ps, **_relative_margin(ps, passive))
    return dataclasses.replace(out, warnings=_warnings(out, passive, zeta_floor))


def passive_scale(passive: PoleSummary) -> float:
    """Slowest rate of ``passive`` (1/s): the smallest ``|p|`` of its poles that are not at the
    origin within their rounding tolerance; NaN if there is none."""
    p = np.asarray(passive.poles, dtype=complex)
    tol = passive.tolerance if passive.tolerance is not None and passive.tolerance.size == p.size \
        else np.zeros(p.size)
    mag = np.abs(p)
    keep = np.isfinite(mag) & (mag > tol)
    return float(np.min(mag[keep])) if np.any(keep) else float("nan")


def _relative_margin(ps: PoleSummary, passive: PoleSummary | None) -> dict:
    """``scale``, ``relative_margin`` and ``margin_verdict`` of ``ps`` against ``passive``."""
    if passive is None:
        return {"scale": float("nan"), "relative_margin": float("nan"), "margin_verdict": ""}
    scale = passive_scale(passive)
    rel = ps.stability_margin / scale if np.isfinite(scale) and scale > 0 else float("nan")
    verdict = ""
    if ps.verdict == "stable" and np.isfinite(rel):
        verdict = "marginal" if rel < MARGIN_RTOL else "clear"
    elif ps.verdict == "stable" and ps.stability_margin == np.inf:
        verdict = "clear"
    return {"scale": scale, "relative_margin": float(rel), "margin_verdict": verdict}


def _warnings(ps: PoleSummary, passive: PoleSummary | None, zeta_floor: float) -> tuple[str, ...]:
    out = []
    boundary = np.abs(ps.poles.real) <= ps.tolerance if ps.tolerance is not None and ps.tolerance.size \
        else np.zeros(ps.poles.size, bool)
    if ps.verdict == "marginal":
        on = ps.poles[boundary & (ps.poles.imag >= 0)]
        out.append(f"{int(np.sum(boundary))} pole(s) on the stability boundary within rounding "
                   f"(|Re p| <= {float(np.max(ps.tolerance[boundary])):.3g} 1/s), e.g. "
                   + ", ".join(f"{q:.4g}" for q in on[:3]) + ": marginal, not asymptotically stable")
    if ps.margin_verdict == "marginal":
        slow = ps.poles[(ps.poles.imag >= 0) & (-ps.poles.real < MARGIN_RTOL * ps.scale)]
        out.append(f"stable by {ps.stability_margin:.3g} 1/s only, {ps.relative_margin:.2g} of the slowest passive "
                   f"rate {ps.scale:.4g} 1/s (< {MARGIN_RTOL:g}): relative margin marginal, e.g. pole(s) "
                   + ", ".join(f"{q:.4g}" for q in slow[:3]))
    upper = (ps.poles.imag >= 0) & ~boundary & (ps.frequencies_hz > 0)
    low = upper & (ps.damping < zeta_floor)
    if np.any(low):
        out.append(f"{int(np.sum(low))} pole(s) with zeta < {zeta_floor:g}: "
                   + ", ".join(f"{f:.4g} Hz (zeta {z:.3g})" for f, z in
                               sorted(zip(ps.frequencies_hz[low], ps.damping[low]))[:6]))
    if passive is not None and passive.poles.size:
        keep = (passive.frequencies_hz > 0) & (passive.poles.imag >= 0)
        if passive.tolerance is not None and passive.tolerance.size:
            keep &= np.abs(passive.poles.real) > passive.tolerance
        if np.any(keep):
            k = int(np.argmin(np.where(keep, passive.damping, np.inf)))
            zp, fp = float(passive.damping[k]), float(passive.frequencies_hz[k])
            worse = upper & (ps.damping < zp * (1 - 1e-6) - 1e-12)
            if np.any(worse):
                out.append(f"{int(np.sum(worse))} pole(s) less damped than the least-damped passive pole "
                           f"(zeta {zp:.4g} at {fp:.4g} Hz): "
                           + ", ".join(f"{f:.4g} Hz (zeta {z:.3g})" for f, z in
                                       sorted(zip(ps.frequencies_hz[worse], ps.damping[worse]))[:6]))
    return tuple(out)
