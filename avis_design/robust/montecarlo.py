"""Monte Carlo over rig parameter ranges, compared with what mu analysis guarantees.

The uncertainty set is a box of real rig parameters ``p_i in [lo_i, hi_i]``, normalised
``p_i = c_i + h_i delta_i`` (``c`` = centre, ``h`` = half range, ``|delta_i| <= 1``).
:func:`parametric_loop` closes a designed controller around the rig model written as an
*exact* LFT in ``delta`` (the construction of :func:`~avis_design.robust.uncertainty.parametric_lft`,
extended to the floor inputs): ``M, D, K, B, K0, D0`` must be affine in each parameter,
the dependence ``h_i [dK, dD, dM, -dB, -dK0, -dD0] = L_i R_i`` is factored by an SVD and
``delta_i`` becomes a repeated real scalar block ``[-r_i, 0]``.  So mu's ``Delta`` set is
exactly the sampled set: a sample with parameters ``p`` *is* the LFT closed with
``delta = (p - c) / h`` (tests re-evaluate the model at ``p`` to check this).

Performance channel: floor velocity ``<x0>_dot`` -> payload velocity ``<x>_dot`` (the
transmissibility ``x0 -> x``).  The floor position that ``K0`` multiplies is a *leaky*
integral of the floor velocity (pole at ``-leak_rad_s``, default ``2 pi 1e-3`` rad/s) so the
loop mu analyses is stable; both mu and the samples use that same loop, and against a pure
integrator the transmissibility differs by ``~(leak/omega)^2 / 2`` (5e-5 at 0.1 Hz).
Stability is judged on the floor-free loop (the floor states are not in any feedback path).

:func:`monte_carlo_mu` then

* runs mu analysis (:func:`~avis_design.robust.analysis.robust_stability`: certified radius
  ``1/mu_upper``, destabilising radius ``1/mu_lower`` with its perturbation;
  :func:`~avis_design.robust.analysis.worst_case_gain` of the transmissibility on the
  ball ``||delta||_inf <= rho``, ``rho = 1`` when the box is certified stable, else
  ``perf_fraction / mu_upper``),
* draws ``n`` samples (:class:`avis_design.sweep.Distribution`, uniform over the box unless
  other distributions are given) and evaluates each *exactly* (closed-loop matrices,
  eigenvalues, frequency response on the same grid),
* compares: (a) every sample with ``||delta||_inf < 1/mu_upper`` is stable; (b) no sample in
  the performance ball exceeds the certified worst-case gain at any grid frequency, and
  the mu lower-bound perturbations (real, so the sampler can evaluate them) reproduce
  ``lower`` and put a closed-loop pole on the imaginary axis.

Frequency gridding: mu is certified on the grid only, and real mu is discontinuous in
frequency (a real parameter moves a pole across the axis at one frequency, where
``M11(j omega)`` has a real eigenvalue; next to it real mu can be 0).  So the grid
(:func:`default_omega`) contains ``omega = 0``, a log grid, clusters around the nominal
poles and the *exact* crossing frequencies along the rays from the centre to every vertex
and along every axis (:func:`crossing_frequencies`).  For one parameter this makes the
certificate exact; for several, a destabilising direction between the rays could cross at
a frequency off the grid -- which check (a) below would then show.

Who does what: numpy for the linear algebra (SVD, eigenvalues, batched solves), sympy for
the derivatives (through ``uncertainty._affine_parts``), python-control/``closed_loop.close_loop``
to wire the controller, ``mussv`` (cvxpy) for the bounds; the LFT assembly, the sampling
comparison and the verdict are our own code.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Any

import control
import numpy as np
import pandas as pd

from .analysis import RobustResult, WorstCaseGainResult, robust_stability, worst_case_gain
from .blocks import BlockStructure
from .uncertainty import _affine_parts, low_rank_factors

__all__ = ["ParametricLoop", "parametric_loop", "MonteCarloMuResult", "monte_carlo_mu", "default_omega", "crossing_frequencies", "mu_bounds", "evaluate_samples",
           "CoverageError"]

LEAK_RAD_S = 2 * np.pi * 1e-3


class CoverageError(ValueError):
    """A sampling distribution reaches outside the uncertainty set mu analyses."""


# ============================================================================ the loop
@dataclass
class ParametricLoop:
    """A controller around a rig model with real parametric uncertainty, as an exact LFT.

    ``stab``: floor-free closed loop, inputs ``w_<p>_<i>`` (+ ``ff_<u>``...), outputs
    ``z_<p>_<i>`` + plant outputs; ``perf``: the same with the floor velocity inputs.
    ``p = centers + half_ranges * delta`` (SI), ``delta_i`` repeated ``ranks[i]`` times.
    """

    names: tuple[str, ...]
    centers: np.ndarray
    half_ranges: np.ndarray
    ranks: tuple[int, ...]
    stab: control.StateSpace
    perf: control.StateSpace
    delta_inputs: list[str]
    delta_outputs: list[str]
    perf_input: str
    perf_output: str
    leak_rad_s: float

    @property
    def blk(self) -> BlockStructure:
        return BlockStructure([[-r, 0] for r in self.ranks])

    @property
    def lo(self) -> np.ndarray:
        return self.centers - self.half_ranges

    @property
    def hi(self) -> np.ndarray:
        return self.centers + self.half_ranges

    def to_delta(self, values) -> np.ndarray:
        """Normalised ``delta`` (n_samples, n_params) of parameter values (SI), dict or array."""
        if isinstance(values, dict):
            values = np.column_stack([np.atleast_1d(np.asarray(values[n], float)) for n in self.names])
        return (np.atleast_2d(values) - self.centers) / self.half_ranges

    def to_values(self, delta) -> np.ndarray:
        return self.centers + self.half_ranges * np.atleast_2d(delta)

    def _Delta(self, delta) -> np.ndarray:
        return np.diag(np.repeat(np.asarray(delta, float), self.ranks))

    def _closed(self, sys, delta, inp=None, out=None):
        """``F_u`` of ``sys`` with the constant real ``Delta(delta)``; (A, B, C, D) of ``inp -> out``."""
        ins, outs = list(sys.input_labels), list(sys.output_labels)
        iw = [ins.index(n) for n in self.delta_inputs]
        iz = [outs.index(n) for n in self.delta_outputs]
        A, B, C, D = (np.asarray(m, float) for m in (sys.A, sys.B, sys.C, sys.D))
        Dl = self._Delta(delta)
        X = np.linalg.solve(np.eye(len(iz)) - D[np.ix_(iz, iw)] @ Dl, np.eye(len(iz)))
        G = B[:, iw] @ Dl @ X  # w = Delta X (C1 x + D1u u)
        Ac = A + G @ C[iz]
        if inp is None:
            return Ac
        ii, io = ins.index(inp), outs.index(out)
        H = D[io, iw] @ Dl @ X
        return Ac, B[:, ii] + G @ D[iz, ii], C[io] + H @ C[iz], D[io, ii] + H @ D[iz, ii]

    def poles(self, delta) -> np.ndarray:
        """Closed-loop poles (floor-free loop) at ``delta``."""
        return np.linalg.eigvals(self._closed(self.stab, delta))

    def spectral_abscissa(self, delta) -> float:
        p = self.poles(delta)
        return float(np.max(p.real)) if p.size else -np.inf

    def gain(self, delta, omega) -> np.ndarray:
        """``|T(j omega)|`` of the perturbed transmissibility on ``omega`` (rad/s)."""
        A, b, c, d = self._closed(self.perf, delta, self.perf_input, self.perf_output)
        n = A.shape[0]
        S = 1j * np.asarray(omega, float)[:, None, None] * np.eye(n) - A
        x = np.linalg.solve(S, np.broadcast_to(b[:, None], (len(omega), n, 1)))[..., 0]
        return np.abs(x @ c + d)


def _names(what: str, names, allowed) -> None:
    for nm in names:
        if nm not in allowed:
            raise ValueError(f"{what} '{nm}' is not one of {list(allowed)}")


def parametric_loop(model, controller, ranges: dict, *, pair: tuple[str, str] | None = None,
                    leak_rad_s: float = LEAK_RAD_S, rank_tol: float = 1e-10) -> ParametricLoop:
    """Exact LFT of ``controller`` (a :class:`~avis_design.controller.Controller`) around
    ``model`` with ``ranges = {name: (lo, hi)}`` (SI) or ``{name: rel}`` (``p0 (1 +- rel)``).

    ``pair = (floor input, coordinate)`` is the transmissibility (default: the first of
    ``("x0", "x1")``, ``("z0", "z")``, ``(floor_inputs[0], coordinates[0])`` the model has).
    """
    from avis_design.closed_loop import close_loop

    if not ranges:
        raise ValueError("ranges is empty: give {parameter: (lo, hi)} for at least one parameter")
    names = list(ranges)
    _names("uncertain parameter", names, model.values)
    vals = dict(model.values)
    centers, halves = [], []
    for nm in names:
        spec = ranges[nm]
        if np.ndim(spec) == 0:
            c, h = float(vals[nm]), abs(float(spec)) * abs(float(vals[nm]))
        else:
            lo, hi = (float(v) for v in spec)
            if not hi > lo:
                raise ValueError(f"range of '{nm}': need hi > lo, got ({lo}, {hi})")
            c, h = 0.5 * (lo + hi), 0.5 * (hi - lo)
        if not h > 0:
            raise ValueError(f"range of '{nm}' has zero width")
        centers.append(c)
        halves.append(h)
    if not model.floor_inputs:
        raise ValueError("the model has no floor inputs: no transmissibility to analyse")
    if pair is None:
        cands = [("x0", "x1"), ("z0", "z"), (model.floor_inputs[0], model.coordinates[0])]
        pair = next(p for p in cands if p[0] in model.floor_inputs and p[1] in model.coordinates)
    if pair[0] not in model.floor_inputs or pair[1] not in model.coordinates:
        raise ValueError(f"pair {pair}: need (floor input of {list(model.floor_inputs)}, "
                         f"coordinate of {list(model.coordinates)})")

    n, nu, nf = model.n, len(model.inputs), len(model.floor_inputs)
    at_c = {**vals, **dict(zip(names, centers))}
    num = model.numeric(**dict(zip(names, centers)))
    syms = [model.symbol(nm) for nm in names]
    subs = {model.symbol(k): v for k, v in at_c.items()}
    mats = [model.K, model.D, model.M, model.B, model.K0, model.D0]
    Ls, Rs, ranks = [], [], []
    for nm, sym, h in zip(names, syms, halves):
        others = [s for s in syms if s is not sym]
        dK, dD, dM, dB, dK0, dD0 = (np.array(m.subs(subs).evalf(), dtype=float).reshape(m.shape)
                                    for m in _affine_parts(mats, sym, others))
        N = h * np.hstack([dK, dD, dM, -dB, -dK0, -dD0])
        Li, Ri = low_rank_factors(N, rank_tol, nm)
        Ls.append(Li)
        Rs.append(Ri)
        ranks.append(Li.shape[1])
    L, R = np.hstack(Ls), np.vstack(Rs)
    nwd = L.shape[1]
    Rq, Rv, Ra, Ru, Rx, Rv0 = np.split(R, np.cumsum([n, n, n, nu, nf]), axis=1)
    Mi = np.linalg.inv(num.M)

    ctrl_in = [c[2:] if c.startswith("e_") else c for c in controller.input_names]
    outputs = list(dict.fromkeys([*ctrl_in, f"{pair[1]}_dot"]))
    sens = {s.name: k for k, s in enumerate(model.sensors)}
    for s_ in model.sensors:
        if s_.name in outputs and set(syms) & (s_.Cq.free_symbols | s_.Cv.free_symbols):
            raise ValueError(f"sensor '{s_.name}' depends on an uncertain parameter; not supported")
    w_names = [f"w_{nm}_{i}" for nm, r in zip(names, ranks) for i in range(r)]
    z_names = [f"z_{nm}_{i}" for nm, r in zip(names, ranks) for i in range(r)]
    qn = list(model.coordinates)

    def plant(floor: bool) -> control.StateSpace:
        kf = nf if floor else 0
        Z = np.zeros
        # q'' = Aqdd x + Bw w + Bu u + Bv v0,  x = [q; q'; x0f]
        Aqdd = Mi @ np.hstack([-num.K, -num.D, num.K0[:, :kf]])
        Bw, Bu, Bv = -Mi @ L, Mi @ num.B, Mi @ num.D0[:, :kf]
        A = np.block([[Z((n, n)), np.eye(n), Z((n, kf))], [Aqdd], [Z((kf, 2 * n)), -leak_rad_s * np.eye(kf)]])
        B = np.block([[Z((n, nwd + nu + kf))], [Bw, Bu, Bv], [Z((kf, nwd + nu)), np.eye(kf)]])
        Cz = np.hstack([Rq, Rv, Rx[:, :kf]]) + Ra @ Aqdd
        Dz = np.hstack([Ra @ Bw, Ra @ Bu + Ru, Ra @ Bv + Rv0[:, :kf]])
        Cy, Dy = np.zeros((len(outputs), 2 * n + kf)), np.zeros((len(outputs), nwd + nu + kf))
        for row, name in enumerate(outputs):
            if name in qn:
                Cy[row, qn.index(name)] = 1
            elif name.endswith("_ddot") and name[:-5] in qn:
                i = qn.index(name[:-5])
                Cy[row], Dy[row] = Aqdd[i], np.concatenate([Bw[i], Bu[i], Bv[i]])
            elif name.endswith("_dot") and name[:-4] in qn:
                Cy[row, n + qn.index(name[:-4])] = 1
            elif name in sens:
                Cy[row, :2 * n] = np.concatenate([num.sensors_q[sens[name]], num.sensors_v[sens[name]]])
            else:
                raise ValueError(f"controller input '{name}' is not an output of the model: {model.output_names()}")
        fl = [f"{f}_dot" for f in model.floor_inputs[:kf]]
        return control.ss(A, B, np.vstack([Cz, Cy]), np.vstack([Dz, Dy]),
                          inputs=w_names + list(model.inputs) + fl, outputs=z_names + outputs)

    stab = close_loop(plant(False), [controller], exogenous=w_names)
    perf = close_loop(plant(True), [controller], exogenous=w_names + [f"{f}_dot" for f in model.floor_inputs])
    return ParametricLoop(tuple(names), np.array(centers), np.array(halves), tuple(ranks), stab, perf, w_names,
                          z_names, f"{pair[0]}_dot", f"{pair[1]}_dot", float(leak_rad_s))


def crossing_frequencies(loop: ParametricLoop, t_max: float = 4.0, n_t: int = 81) -> list[tuple[float, float]]:
    """``(t, omega)`` where the loop first loses stability along the rays ``t d`` from the
    centre, ``d`` each vertex of the box (up to 2^8) and each axis direction: the first root
    of the spectral abscissa in ``0 < t <= t_max`` (scan, then ``brentq``), and ``|Im|`` of
    the pole that crosses."""
    import scipy.optimize as sopt

    k = len(loop.names)
    dirs = [np.array(v) for v in itertools.product((-1.0, 1.0), repeat=k)] if k <= 8 else []
    dirs += [s * e for e in np.eye(k) for s in (-1.0, 1.0)] if k > 1 else []
    ts = np.linspace(0.0, t_max, n_t)
    out = []
    for d in dirs:
        prev = loop.spectral_abscissa(0 * d)
        for a, b in zip(ts[:-1], ts[1:]):
            cur = loop.spectral_abscissa(b * d)
            if prev < 0 <= cur:
                t = sopt.brentq(lambda x: loop.spectral_abscissa(x * d), a, b, xtol=1e-14, rtol=1e-14)
                # the crossing pole: just beyond t (the root itself can sit either side of 0)
                p = loop.poles(min(b, t * (1 + 1e-9)) * d)
                out.append((float(t), float(abs(p[np.argmax(p.real)].imag))))
                break
            prev = cur
    return out


def default_omega(loop: ParametricLoop, f_hz=None, n_log: int = 120, n_cluster: int = 7) -> np.ndarray:
    """mu grid (rad/s): 0, a log grid over ``f_hz = (f_lo, f_hi)`` (default 0.1-1000 Hz),
    points within +-3 % of ``|Im p|`` of the nominal (centre) poles, and the exact crossing
    frequencies of :func:`crossing_frequencies` (real mu is discontinuous in frequency: a
    real parameter destabilises at one frequency only, which a grid must contain)."""
    f_lo, f_hi = (0.1, 1000.0) if f_hz is None else f_hz
    w = [np.zeros(1), 2 * np.pi * np.logspace(np.log10(f_lo), np.log10(f_hi), n_log)]
    p = loop.poles(np.zeros(len(loop.names)))
    for wi in np.unique(np.round(np.abs(p.imag[p.imag > 0]), 12)):
        if 2 * np.pi * f_lo <= wi <= 2 * np.pi * f_hi:
            w.append(wi * np.linspace(0.97, 1.03, n_cluster))
    w.append(np.array([wc for _, wc in crossing_frequencies(loop)]))
    return np.unique(np.concatenate(w))


# ============================================================================ result
@dataclass
class MonteCarloMuResult:
    """Samples against mu's guarantees; ``table`` summarises, ``consistent`` is the verdict.

    ``omega`` (rad/s) is the performance grid (``wcg.omega``: the mu grid without 0);
    ``rs.omega`` the robust-stability grid.

    Per sample (arrays of length ``n``): ``values`` (n, n_params, SI), ``delta``
    (normalised), ``delta_norm`` (``max |delta_i|``), ``covered`` (inside the box),
    ``spectral_abscissa`` (1/s), ``stable``, ``peak`` (max over ``omega`` of ``|T|``),
    ``peak_hz``, ``gain`` (n, n_omega).
    """

    loop: ParametricLoop
    omega: np.ndarray
    values: np.ndarray
    delta: np.ndarray
    delta_norm: np.ndarray
    covered: np.ndarray
    spectral_abscissa: np.ndarray
    stable: np.ndarray
    gain: np.ndarray
    rs: RobustResult
    wcg: WorstCaseGainResult
    perf_radius: float
    checks: dict = field(default_factory=dict)
    figures: dict = field(default_factory=dict)

    @property
    def peak(self) -> np.ndarray:
        return np.max(self.gain, axis=1)

    @property
    def peak_hz(self) -> np.ndarray:
        return self.omega[np.argmax(self.gain, axis=1)] / (2 * np.pi)

    @property
    def certified_radius(self) -> float:
        return float(self.rs.margin_lower)

    @property
    def guaranteed_peak(self) -> float:
        return float(self.wcg.peak_upper)

    @property
    def consistent(self) -> bool:
        return all(bool(v) for v in self.checks.values())

    @property
    def table(self) -> pd.DataFrame:
        f = self.figures
        rows = [(k, v, _NOTES.get(k, "")) for k, v in f.items()]
        rows += [(f"check: {k}", bool(v), "") for k, v in self.checks.items()]
        return pd.DataFrame(rows, columns=["quantity", "value", "note"])

    def __str__(self) -> str:
        with pd.option_context("display.width", 160, "display.max_colwidth", 70):
            return (self.table.to_string(index=False)
                    + f"\nverdict: {'consistent' if self.consistent else 'INCONSISTENT'}")


_NOTES = {
    "certified_radius": "1/max mu_upper: every ||delta||_inf below it is stable",
    "destabilising_radius": "1/max mu_lower: a real delta of this size puts a pole on the axis",
    "sampled_unstable_min_radius": "smallest ||delta||_inf of an unstable sample",
    "perf_radius": "ball ||delta||_inf <= rho of the worst-case gain",
    "guaranteed_peak": "worst_case_gain upper bound, max over the grid",
    "lower_bound_peak": "worst_case_gain lower bound (exact gain of a perturbation)",
    "sampled_worst_peak": "max over samples in the performance ball",
    "sampled_over_guarantee": "sampled worst / guaranteed",
    "sampled_over_lower": "sampled worst / mu lower bound",
}


# ============================================================================ the study
def _distributions(loop: ParametricLoop, distributions, allow_uncovered: bool):
    from avis_design.sweep import Distribution

    lo, hi = loop.lo, loop.hi
    if distributions is None:
        return [Distribution(nm, "uniform", float(a), float(b), "") for nm, a, b in zip(loop.names, lo, hi)]
    by = {d.name: d for d in distributions}
    extra = set(by) - set(loop.names)
    if extra:
        raise CoverageError(f"distributions for {sorted(extra)}, which are not in the uncertainty set {list(loop.names)}")
    out = []
    for nm, a, b in zip(loop.names, lo, hi):
        d = by.get(nm) or Distribution(nm, "uniform", float(a), float(b), "")
        tol = 1e-12 * max(abs(a), abs(b))
        inside = d.kind == "uniform" and d.a >= a - tol and d.b <= b + tol
        if not inside and not allow_uncovered:
            what = f"uniform:{d.a:g}:{d.b:g}" if d.kind == "uniform" else f"normal:{d.a:g}:{d.b:g} (unbounded)"
            raise CoverageError(f"distribution of '{nm}' ({what}) reaches outside the uncertainty set "
                                f"[{a:g}, {b:g}] that mu analyses; mu guarantees nothing there "
                                "(widen the range or pass allow_uncovered=True to flag those samples)")
        out.append(d)
    return out


def monte_carlo_mu(model, controller, ranges: dict, n: int = 500, *, distributions=None,
                   allow_uncovered: bool = False, pair=None, omega=None, seed: int = 0,
                   perf_fraction: float = 0.95, mu_method: str = "lmi", rtol: float = 1e-3,
                   leak_rad_s: float = LEAK_RAD_S, loop: ParametricLoop | None = None,
                   mu: tuple | None = None) -> MonteCarloMuResult:
    """Sample ``n`` perturbations of ``ranges`` and compare with mu (see the module docstring).

    ``model``: a :class:`~avis_design.mechanics.model.MechanicalModel`; ``controller``: a
    :class:`~avis_design.controller.Controller` designed for it; ``ranges``: the
    uncertainty set ``{name: (lo, hi)}`` (SI) or ``{name: rel}``.  ``distributions``:
    :class:`avis_design.sweep.Distribution` per parameter (default uniform on the box); one
    reaching outside the box raises :class:`CoverageError` unless ``allow_uncovered``
    (then such samples are flagged ``covered = False`` and left out of the comparison).
    ``omega`` (rad/s): default :func:`default_omega`.  ``mu``: ``(rs, wcg, rho)`` already
    computed for this loop and grid (the sweep quantity passes it).
    """
    if int(n) < 1:
        raise ValueError(f"n must be a positive number of samples, got {n}")
    loop = loop or parametric_loop(model, controller, ranges, pair=pair, leak_rad_s=leak_rad_s)
    dists = _distributions(loop, distributions, allow_uncovered)
    w = default_omega(loop) if omega is None else np.asarray(omega, float)
    rs, wcg, rho = mu if mu is not None else mu_bounds(loop, w, perf_fraction=perf_fraction,
                                                       mu_method=mu_method, rtol=rtol)
    rng = np.random.default_rng(seed)
    values = np.column_stack([d.draw(rng, int(n)) for d in dists])
    delta = loop.to_delta(values)
    ev = evaluate_samples(loop, delta, wcg.omega)
    res = MonteCarloMuResult(loop, wcg.omega, values, delta, ev["delta_norm"], ev["delta_norm"] <= 1 + 1e-12,
                             ev["spectral_abscissa"], ev["stable"], ev["gain"], rs, wcg, rho)
    _compare(res)
    return res


def mu_bounds(loop: ParametricLoop, omega, *, perf_fraction: float = 0.95, mu_method: str = "lmi",
              rtol: float = 1e-3) -> tuple[RobustResult, WorstCaseGainResult, float]:
    """mu robust stability of the floor-free loop and the worst-case transmissibility on
    ``||delta||_inf <= rho`` (``rho = 1`` if certified, else ``perf_fraction * margin_lower``)."""
    rs = robust_stability(loop.stab, delta_inputs=loop.delta_inputs, delta_outputs=loop.delta_outputs,
                          blk=loop.blk, omega=omega, method=mu_method)
    rho = 1.0 if rs.margin_lower > 1 else perf_fraction * float(rs.margin_lower)
    P = loop.perf
    iz = [list(P.output_labels).index(z) for z in loop.delta_outputs]
    C, D = np.array(P.C, float), np.array(P.D, float)
    C[iz] *= rho  # F_u(diag(rho I, I) M, Delta) = F_u(M, rho Delta)
    D[iz] *= rho
    Ps = control.ss(P.A, P.B, C, D, inputs=list(P.input_labels), outputs=list(P.output_labels))
    w = np.asarray(omega, float)
    # omega = 0 only for stability: the velocity transmissibility is 0 there (no gain to bound)
    wcg = worst_case_gain(Ps, delta_inputs=loop.delta_inputs, delta_outputs=loop.delta_outputs, blk=loop.blk,
                          perf_inputs=[loop.perf_input], perf_outputs=[loop.perf_output], omega=w[w > 0],
                          rtol=rtol, method=mu_method)
    return rs, wcg, rho


def evaluate_samples(loop: ParametricLoop, delta, omega) -> dict:
    """Exact spectral abscissa, stability and ``|T(j omega)|`` at each row of ``delta``."""
    delta = np.atleast_2d(np.asarray(delta, float))
    m = len(delta)
    sa, gain = np.empty(m), np.full((m, len(omega)), np.nan)
    for k, d in enumerate(delta):
        sa[k] = loop.spectral_abscissa(d)
        if sa[k] < 0:
            gain[k] = loop.gain(d, omega)
        else:
            gain[k] = np.inf  # unstable: the transmissibility is unbounded
    return {"delta_norm": np.max(np.abs(delta), axis=1), "spectral_abscissa": sa, "stable": sa < 0, "gain": gain}


def _block_delta(loop: ParametricLoop, D) -> np.ndarray | None:
    """Per-parameter ``delta`` of a structured (real-scalar-block) perturbation matrix."""
    if D is None or not np.all(np.isfinite(D)):
        return None
    idx = np.concatenate([[0], np.cumsum(loop.ranks)[:-1]])
    d = np.diag(D)[idx]
    if np.max(np.abs(d.imag), initial=0) > 1e-9 * max(1.0, np.max(np.abs(d))):
        return None  # not a real perturbation: the sampler cannot evaluate it
    return d.real


def _compare(res: MonteCarloMuResult) -> None:
    loop, w, rs, wcg, rho = res.loop, res.omega, res.rs, res.wcg, res.perf_radius
    assert np.array_equal(w, wcg.omega)
    cov = res.covered
    inside = cov & (res.delta_norm < rs.margin_lower)
    unstable = cov & ~res.stable
    f: dict[str, Any] = {
        "parameters": ", ".join(f"{n} in [{a:.4g}, {b:.4g}]" for n, a, b in zip(loop.names, loop.lo, loop.hi)),
        "blocks": str([[-r, 0] for r in loop.ranks]),
        "n_samples": int(len(cov)), "n_not_covered": int((~cov).sum()),
        "n_omega": int(len(rs.omega)),
        "mu_upper_peak": float(np.max(rs.mu.upper)), "mu_lower_peak": float(np.max(rs.mu.lower)),
        "certified_radius": float(rs.margin_lower), "destabilising_radius": float(rs.margin_upper),
        "n_inside_certified": int(inside.sum()), "n_unstable": int(unstable.sum()),
        "n_unstable_inside_certified": int((inside & ~res.stable).sum()),
        "sampled_unstable_min_radius": float(np.min(res.delta_norm[unstable])) if unstable.any() else np.inf,
    }
    checks = {"stable inside the certified radius": f["n_unstable_inside_certified"] == 0,
              "mu lower <= upper": bool(np.all(rs.mu.lower <= rs.mu.upper * (1 + 1e-9)))}
    # mu's destabilising perturbation, re-evaluated by the sampler: a pole on the axis
    dc = _block_delta(loop, rs.delta)
    if dc is not None and np.isfinite(rs.margin_upper):
        p = loop.poles(dc)
        scale = max(1.0, float(np.max(np.abs(p))))
        k = int(np.argmin(np.abs(p - 1j * rs.delta_frequency)))
        f["critical_delta"] = [float(x) for x in dc]
        f["critical_hz"] = float(rs.delta_frequency / (2 * np.pi))
        f["pole_distance_at_critical_delta"] = float(abs(p[k] - 1j * rs.delta_frequency))
        checks["mu lower-bound delta puts a pole at j omega"] = f["pole_distance_at_critical_delta"] < 1e-6 * scale
    # performance: samples in the ball ||delta|| <= rho, per frequency against the certified upper bound
    ball = cov & (res.delta_norm <= rho)
    f["perf_radius"] = float(rho)
    f["n_in_perf_ball"] = int(ball.sum())
    f["guaranteed_peak"] = float(wcg.peak_upper)
    f["lower_bound_peak"] = float(wcg.peak_lower)
    f["nominal_peak"] = float(np.max(wcg.nominal))
    if ball.any():
        g = res.gain[ball]
        ratio = g / wcg.upper[None, :]
        f["sampled_worst_peak"] = float(np.max(g))
        f["sampled_worst_hz"] = float(w[np.argmax(np.max(g, axis=0))] / (2 * np.pi))
        f["sampled_over_guarantee"] = float(np.max(g) / wcg.peak_upper)
        f["sampled_over_lower"] = float(np.max(g) / wcg.peak_lower)
        f["max_per_frequency_ratio"] = float(np.max(ratio))
        checks["samples in the ball stable"] = bool(np.all(res.stable[ball])) if rho < rs.margin_lower else True
        checks["sampled gain <= certified upper bound at every frequency"] = f["max_per_frequency_ratio"] <= 1 + 1e-9
        checks["sampled worst peak <= guaranteed peak"] = f["sampled_worst_peak"] <= wcg.peak_upper * (1 + 1e-9)
    # the worst-case lower-bound perturbation, evaluated by the sampler
    kbest = int(np.argmax(wcg.lower))
    dl = _block_delta(loop, wcg.delta[kbest])
    if dl is not None and np.isfinite(wcg.lower[kbest]):
        d_orig = rho * dl
        g_at = float(loop.gain(d_orig, w[kbest:kbest + 1])[0])
        f["worst_delta"] = [float(x) for x in d_orig]
        f["worst_delta_hz"] = float(w[kbest] / (2 * np.pi))
        f["gain_at_worst_delta"] = g_at
        f["worst_delta_peak_over_grid"] = float(np.max(loop.gain(d_orig, w)))
        checks["lower bound reproduced by the sampler"] = abs(g_at - wcg.lower[kbest]) <= 1e-6 * wcg.lower[kbest]
        checks["lower <= upper (worst-case gain)"] = bool(np.all(wcg.lower <= wcg.upper * (1 + 1e-9)))
    res.figures, res.checks = f, checks
