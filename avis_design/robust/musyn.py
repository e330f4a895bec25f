"""mu-synthesis by D-K iteration, as three pluggable steps composed by a driver.

* **K-step** (:func:`k_step`): ``hinfsyn`` on the D-scaled plant
  ``blkdiag(D_z, I) P blkdiag(D_w^-1, I)`` (its gamma is verified by ``hinfsyn``);
* **mu-step** (:func:`mu_step`): ``mussv`` (upper bound with D-scalings) of the
  *unscaled* closed loop ``F_l(P, K)`` on the iteration grid;
* **D-fit** (:func:`d_fit_step`): per uncertainty block, a stable minimum-phase fit
  (:func:`avis_design.robust.dfit.fit_magnitude`) of ``sqrt(d_i / d_perf)``.

:func:`musyn` runs them (dkpy ``DkIterListOrder``-style: steps are objects passed in,
the defaults are the three functions above), keeps the controller with the smallest
peak mu upper bound among those with a stable closed loop, stops when the peak mu
does not improve by ``rel_tol`` (or at ``max_iter``, or when the K-step fails) and
recomputes the robust-performance mu of the returned controller with ``mussv`` on a
denser grid than the iteration grid.

Block structure ``blk`` (MATLAB ``mussv``/dkpy convention) describes ``Delta`` for
*all* of ``P``'s exogenous channels, the performance block last: ``P`` has inputs
``[w (sum r_i); u (ncon)]`` and outputs ``[z (sum c_i); y (nmeas)]``.  All MATLAB
block kinds are accepted; the iteration scales with :func:`iteration_structure`: real
scalars as complex (D-only scalings, no G fit) and repeated scalars ``[r, 0]``/``[-r, 0]``
as full r x r blocks (scalar D instead of the allowed matrix D) -- both conservative; the
final ``.mu`` uses the true (mixed, repeated) structure.

Entry checks (:mod:`avis_design.validate`): ``P`` a continuous LTI system with finite
matrices, ``blk`` a valid structure whose size matches ``P`` with ``nmeas``/``ncon``
(integers >= 1), ``omega`` positive and strictly increasing, counts and tolerances in
range, option dicts with known keys, step functions callable; a bad argument raises
:class:`~avis_design.synthesis.hinfinity.SynthesisInputError` naming it.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Optional

import inspect

import control
import numpy as np

from avis_design import validate as _v
from avis_design.synthesis import hinfsyn, is_stable, lft_lower
from avis_design.synthesis.hinfinity import SynthesisError, SynthesisInputError
from avis_design.synthesis.norms import MAX_ENTRY

from .blocks import Block, BlockStructure
from .dfit import fit_magnitude
from .mussv import MuResult, _block_structure, mussv
from .uncertainty import freqresp

__all__ = ["MusynIteration", "MusynResult", "k_step", "mu_step", "d_fit_step", "scale_plant",
           "musyn", "default_omega", "distillation_rp_plant"]


@dataclass
class MusynIteration:
    iteration: int
    gamma: float  # H-inf norm of the D-scaled closed loop (verified by hinfsyn)
    mu_peak: float  # peak mu upper bound on the iteration grid
    fit_orders: tuple  # D-scale orders used for this K-step (0 = constant 1 in iteration 1)
    controller_states: int
    stable: bool
    seconds: float


@dataclass
class MusynResult:
    K: control.StateSpace
    mu: float  # peak mu upper bound on the dense grid (robust performance)
    CL: control.StateSpace
    history: list
    best_iteration: int
    omega: np.ndarray
    omega_dense: np.ndarray
    mu_dense: MuResult
    dscales: list = field(default_factory=list)  # the D-scales (SISO ss) that produced K

    def table(self) -> str:
        return _table(self.history)


def _table(history) -> str:
    lines = [f"{'iter':>4} {'gamma':>10} {'peak mu':>10} {'fit orders':>12} {'K states':>8} {'stable':>6} {'s':>6}"]
    for h in history:
        lines.append(_row(h))
    return "\n".join(lines)


def _row(h: MusynIteration) -> str:
    return (f"{h.iteration:>4d} {h.gamma:>10.5g} {h.mu_peak:>10.5g} {str(list(h.fit_orders)):>12} "
            f"{h.controller_states:>8d} {str(h.stable):>6} {h.seconds:>6.2f}")


#: Largest iteration grid (points) musyn accepts.
MAX_OMEGA = 100_000


def _E(value, name, **kw):
    """Shorthands raising SynthesisInputError."""
    return _v.integer(value, name, error=SynthesisInputError, **kw)


def _plant(P, name="P") -> control.StateSpace:
    return _v.lti(P, name, continuous=True, max_abs=MAX_ENTRY, error=SynthesisInputError)


def _blk(blk):
    try:
        return _block_structure(blk)
    except _v.InputError as exc:
        raise SynthesisInputError(str(exc), "blk") from None


def _grid(omega, name="omega", min_points=1):
    return _v.frequencies(omega, name, min_points=min_points, limit=MAX_OMEGA, error=SynthesisInputError)


def default_omega(P, n: int = 60) -> np.ndarray:
    """Log grid two decades around the plant's pole magnitudes (rad/s); ``n`` points
    (integer 2 .. 100000)."""
    P = _plant(P)
    n = _E(n, "n", minimum=2, maximum=MAX_OMEGA)
    p = np.abs(np.linalg.eigvals(np.asarray(control.ss(P).A, float))) if control.ss(P).nstates else np.array([1.0])
    p = p[p > 1e-6] if np.any(p > 1e-6) else np.array([1.0])
    return np.logspace(np.log10(p.min()) - 2, np.log10(p.max()) + 2, n)


def _check_blk(bs: BlockStructure):
    for i, b in enumerate(bs.blocks):
        if b.is_scalar and b.rows > 1:
            raise NotImplementedError(f"block {i} {b.blk_row}: repeated scalar blocks need matrix D-scales "
                                      "(not supported by this D-K iteration)")


def iteration_structure(bs: BlockStructure) -> BlockStructure:
    """The structure the D-K iteration scales with: real scalars become complex scalars
    (no G-scalings in the K-step) and a repeated scalar block (real or complex, r > 1)
    becomes a full r x r complex block, whose D-scale is one scalar d I_r.  Both are
    subsets of the scalings the true structure allows, so every iteration's mu is an upper
    bound of the true one; the returned ``.mu`` is computed with the true structure."""
    out = []
    for b in bs.blocks:
        if b.is_scalar and b.rows > 1:
            out.append(Block("full", b.rows, b.rows))
        elif b.is_real:
            out.append(Block("complex", b.rows, b.cols))
        else:
            out.append(b)
    return BlockStructure.from_blocks(out)


# ------------------------------------------------------------------------------- steps
def scale_plant(P, blk, dscales, nmeas: int, ncon: int) -> control.StateSpace:
    """``blkdiag(D_z, I_y) P blkdiag(D_w^-1, I_u)`` with ``dscales[i]`` (SISO, stable,
    minimum phase) on block ``i``'s ``c_i`` outputs and its inverse on its ``r_i`` inputs;
    the performance (last) block has scale 1 (``dscales`` has ``n_blocks - 1`` entries)."""
    bs = _blk(blk)
    P = _plant(P)
    nmeas, ncon = _E(nmeas, "nmeas", minimum=1), _E(ncon, "ncon", minimum=1)
    _check_size(P, bs, nmeas, ncon)
    if isinstance(dscales, (str, bytes)) or not hasattr(dscales, "__len__") or len(dscales) != bs.n_blocks - 1:
        raise SynthesisInputError(f"dscales: need one SISO D-scale per uncertainty block ({bs.n_blocks - 1}), "
                                  f"got {dscales!r:.60}", "dscales")
    left, right = [], []
    for i, (b, d) in enumerate(zip(bs.blocks[:-1], dscales)):
        d = _plant(d, f"dscales[{i}]")
        if d.ninputs != 1 or d.noutputs != 1:
            raise SynthesisInputError(f"dscales[{i}]: must be SISO, got {d.noutputs}x{d.ninputs}", "dscales")
        Dd = float(np.asarray(d.D)[0, 0])
        if Dd == 0:
            raise SynthesisInputError(f"dscales[{i}]: needs a nonzero feedthrough (it is inverted)", "dscales")
        dinv = control.ss(d.A - d.B @ d.C / Dd, d.B / Dd, -d.C / Dd, 1.0 / Dd)
        left += [d] * b.cols
        right += [dinv] * b.rows
    last = bs.blocks[-1]
    one = control.ss([], [], [], [[1.0]])
    left += [one] * (last.cols + nmeas)
    right += [one] * (last.rows + ncon)
    L = control.append(*left)
    R = control.append(*right)
    S = control.series(R, P, L)  # L * P * R
    return control.ss(S.A, S.B, S.C, S.D)


def k_step(Ps, nmeas: int, ncon: int, **options):
    """H-infinity K-step: :func:`avis_design.synthesis.hinfsyn` on the scaled plant
    (``options``: hinfsyn's keyword arguments; hinfsyn checks them)."""
    return hinfsyn(Ps, nmeas, ncon, **options)


def mu_step(CL, blk, omega, **options) -> MuResult:
    """mu upper bound (with D-scalings) of the closed loop ``CL`` (``w -> z``) over ``omega``
    (finite, positive, strictly increasing)."""
    CL = _plant(CL, "CL")
    omega = _grid(omega)
    Mf = freqresp(CL, omega)
    return mussv(Mf, blk, omega=omega, **options)


def d_fit_step(mu_res: MuResult, blk, omega, order: int, *, method: str = "ls") -> tuple[list, tuple]:
    """Fitted D-scales ``sqrt(d_i / d_perf)`` (one SISO ss per non-performance block)
    from the ``D_left`` of a :class:`MuResult`; returns ``(scales, orders)``.
    ``order``: integer >= 0, below the number of frequencies; ``method``: "ls" or "sb10yd"."""
    if not isinstance(mu_res, MuResult):
        raise SynthesisInputError(f"mu_res: must be a MuResult, got {type(mu_res).__name__}", "mu_res")
    bs = _blk(blk)
    omega = _grid(omega, min_points=2)
    if len(omega) != len(mu_res.upper):
        raise SynthesisInputError(f"omega: has {len(omega)} points, mu_res {len(mu_res.upper)}", "omega")
    if mu_res.D_left.shape[1:] != (bs.m_shape[0],) * 2:
        raise SynthesisInputError(f"blk: {bs.blk.tolist()} does not match mu_res's D scalings "
                                  f"{mu_res.D_left.shape[1:]}", "blk")
    order = _E(order, "order", minimum=0, maximum=len(omega) - 1)
    method = _v.choice(method, "method", ("ls", "sb10yd"), error=SynthesisInputError)
    DL = mu_res.D_left
    perf = bs.m_rows(bs.n_blocks - 1)
    dp = np.real(DL[:, perf, perf][:, 0, 0])
    scales, orders = [], []
    for i in range(bs.n_blocks - 1):
        sl = bs.m_rows(i)
        di = np.real(DL[:, sl, sl][:, 0, 0])
        mag = np.sqrt(np.maximum(di, 1e-300) / np.maximum(dp, 1e-300))
        mag = np.clip(mag, 1e-8, 1e8)
        fit = fit_magnitude(omega, mag, order, method=method)
        scales.append(fit.sys)
        orders.append(fit.order)
    return scales, tuple(orders)


# ------------------------------------------------------------------------------ driver
def musyn(P, blk, nmeas: int, ncon: int, *, omega=None, max_iter: int = 10, fit_order: int = 4,
          verbose: bool = False, rel_tol: float = 1e-3, dense_factor: int = 4,
          fit_method: str = "ls", hinf_options: Optional[dict] = None,
          mussv_options: Optional[dict] = None, steps: Optional[dict] = None) -> MusynResult:
    """D-K iteration.

    Parameters
    ----------
    P : generalized plant, inputs ``[w; u]``, outputs ``[z; y]`` (continuous StateSpace).
    blk : block structure of ``Delta`` for ``w = Delta z``, performance block last.
    nmeas, ncon : numbers of measurements ``y`` and controls ``u`` (last outputs/inputs).
    omega : iteration grid (rad/s); default :func:`default_omega`.
    max_iter : number of K-steps at most (the first is pure H-infinity, D = I).
    fit_order : order of each D-scale fit.
    verbose : print the history table while running.
    rel_tol : stop when the peak mu does not decrease by this fraction of the best.
    dense_factor : the final mu is recomputed on ``dense_factor * len(omega)`` log-spaced
        points over the range of ``omega`` (plus the iteration points themselves).
    steps : optional ``{"k": fn, "mu": fn, "dfit": fn}`` replacing :func:`k_step`,
        :func:`mu_step`, :func:`d_fit_step` (same signatures).

    Returns
    -------
    MusynResult -- never a controller with an unstable closed loop (raises
    ``SynthesisError`` if no K-step gave one).  A bad argument raises
    :class:`SynthesisInputError` naming it (module docstring).
    """
    bs = _blk(blk)
    P = _plant(P)
    nmeas, ncon = _E(nmeas, "nmeas", minimum=1), _E(ncon, "ncon", minimum=1)
    _check_size(P, bs, nmeas, ncon)
    omega = default_omega(P) if omega is None else _grid(omega, min_points=2)
    max_iter = _E(max_iter, "max_iter", minimum=1, maximum=1000)
    fit_order = _E(fit_order, "fit_order", minimum=0, maximum=len(omega) - 1)
    _v.boolean(verbose, "verbose", error=SynthesisInputError)
    rel_tol = _v.real(rel_tol, "rel_tol", nonnegative=True, maximum=1.0, error=SynthesisInputError)
    dense_factor = _E(dense_factor, "dense_factor", minimum=1, maximum=max(1, MAX_OMEGA // len(omega)))
    fit_method = _v.choice(fit_method, "fit_method", ("ls", "sb10yd"), error=SynthesisInputError)
    hinf_options = _options(hinf_options, "hinf_options", hinfsyn, ("P", "nmeas", "ncon"))
    mussv_options = _options(mussv_options, "mussv_options", mussv, ("M", "blk", "omega"))
    if steps is not None:
        if not isinstance(steps, dict) or set(steps) - {"k", "mu", "dfit"}:
            raise SynthesisInputError(f"steps: must be a dict with keys among 'k', 'mu', 'dfit', got {steps!r:.80}",
                                      "steps")
        for key, fn in steps.items():
            if not callable(fn):
                raise SynthesisInputError(f"steps['{key}']: must be callable, got {type(fn).__name__}", "steps")
    steps = {"k": k_step, "mu": mu_step, "dfit": d_fit_step, **(steps or {})}
    mussv_options = {"compute_lower": True, **mussv_options}
    bs_iter = iteration_structure(bs)
    history: list[MusynIteration] = []
    best = None  # (mu, K, CL, it, dscales)
    dscales: list = []
    orders: tuple = tuple(0 for _ in range(bs.n_blocks - 1))
    if verbose:
        print(_table([]))
    for it in range(1, max_iter + 1):
        t0 = time.perf_counter()
        Ps = scale_plant(P, bs_iter, dscales, nmeas, ncon) if dscales else P
        try:
            res = steps["k"](Ps, nmeas, ncon, **hinf_options)
        except (SynthesisError, np.linalg.LinAlgError, ValueError) as exc:
            if verbose:
                print(f"{it:>4d}  K-step failed: {exc}")
            break
        K = res.K
        CL = lft_lower(P, K, nmeas, ncon)
        stable = is_stable(CL)
        mres = steps["mu"](CL, bs_iter, omega, **mussv_options)
        mu_peak = float(np.max(mres.upper))
        h = MusynIteration(it, float(res.gamma), mu_peak, orders, K.nstates, stable,
                           time.perf_counter() - t0)
        history.append(h)
        if verbose:
            print(_row(h))
        improved = best is None or mu_peak < best[0] * (1 - rel_tol)
        if stable and (best is None or mu_peak < best[0]):
            best = (mu_peak, K, CL, it, list(dscales))
        if it > 1 and not improved:
            break
        if it == max_iter:
            break
        try:
            dscales, orders = steps["dfit"](mres, bs_iter, omega, fit_order, method=fit_method)
        except ValueError as exc:
            if verbose:
                print(f"{it:>4d}  D-fit failed: {exc}")
            break
    if best is None:
        raise SynthesisError("no D-K iteration produced a stabilising controller")
    mu_best, K, CL, it_best, ds = best
    wd = np.unique(np.concatenate([omega, np.logspace(np.log10(omega[0]), np.log10(omega[-1]),
                                                       dense_factor * len(omega))]))
    mdense = mussv(freqresp(CL, wd), bs, omega=wd, **mussv_options)
    mu = float(np.max(mdense.upper))
    if verbose:
        print(f"best: iteration {it_best}, peak mu {mu_best:.5g} (iteration grid), "
              f"{mu:.5g} on {len(wd)} points; K has {K.nstates} states")
    return MusynResult(K=K, mu=mu, CL=CL, history=history, best_iteration=it_best, omega=omega,
                       omega_dense=wd, mu_dense=mdense, dscales=ds)


def _check_size(P, bs: BlockStructure, nmeas: int, ncon: int) -> None:
    nz, nw = bs.m_shape
    if P.noutputs != nz + nmeas or P.ninputs != nw + ncon:
        raise SynthesisInputError(f"P: is {P.noutputs}x{P.ninputs}; blk {bs.blk.tolist()} with nmeas={nmeas}, "
                                  f"ncon={ncon} needs {nz + nmeas}x{nw + ncon}", "P")


def _options(options, name: str, fn, fixed: tuple) -> dict:
    """``options`` (None or a dict of ``fn``'s keyword arguments other than ``fixed``) as a dict."""
    if options is None:
        return {}
    if not isinstance(options, dict):
        raise SynthesisInputError(f"{name}: must be a dict or None, got {type(options).__name__}", name)
    known = [p for p in inspect.signature(fn).parameters if p not in fixed]
    bad = [k for k in options if k not in known]
    if bad:
        raise SynthesisInputError(f"{name}: unknown option(s) {bad}; {fn.__name__} takes {known}", name)
    return dict(options)


# ---------------------------------------------------------------------- textbook example
def distillation_rp_plant() -> tuple[control.StateSpace, list]:
    """Skogestad & Postlethwaite, Multivariable Feedback Control, Sec. 8.12.4 (DK-iteration
    for the distillation process): ``G = 1/(75 s + 1) [[87.8, -86.4], [108.2, -109.6]]``,
    diagonal input uncertainty ``w_I = (s + 0.2)/(0.5 s + 1)`` (two complex scalars),
    performance ``w_P = (s/2 + 0.05)/s`` on ``S`` (the integrator moved to ``-1e-4``
    so that ``hinfsyn`` applies).  Returns ``(P, blk)``: inputs
    ``[w_I1, w_I2, d1, d2, u1, u2]``, outputs ``[z_I1, z_I2, e1, e2, y1, y2]`` with
    ``y = -(G (u + w_I) + d)``, ``blk = [[1, 1], [1, 1], [2, 2]]``.  The book's
    DK-iteration ends at ``mu ~ 0.97`` (Table 8.2, iteration 1 mu ~ 1.18).
    """
    Gm = np.array([[87.8, -86.4], [108.2, -109.6]])
    g = control.tf([1.0], [75.0, 1.0])
    G = control.ss(control.append(control.tf2ss(g), control.tf2ss(g)))
    G = control.ss(G.A, G.B, Gm @ G.C, Gm @ G.D)
    wI = control.tf2ss(control.tf([1.0, 0.2], [0.5, 1.0]))
    wP = control.tf2ss(control.tf([0.5, 0.05], [1.0, 1e-4]))
    WI = control.append(wI, wI)
    WP = control.append(wP, wP)
    I2, Z2 = np.eye(2), np.zeros((2, 2))
    # signals: v = G (u + wI) + d
    # P = [[0, 0, WI], [WP G, WP, WP G], [-G, -I, -G]]
    Gr = control.ss(G.A, np.hstack([G.B, np.zeros((G.nstates, 2)), G.B]), G.C,
                    np.hstack([G.D, I2, G.D]))  # v from [wI, d, u]
    WPv = control.series(Gr, WP)
    zI = control.series(control.ss([], [], [], np.hstack([Z2, Z2, I2])), WI)
    # stack outputs zI, WP v, -v sharing inputs
    parts = [zI, WPv, control.ss(Gr.A, Gr.B, -Gr.C, -Gr.D)]
    app = control.append(*parts)
    Spl = np.vstack([np.eye(6)] * 3)
    P = control.ss(app.A, app.B @ Spl, app.C, app.D @ Spl)
    P = control.minreal(P, verbose=False)
    return P, [[1, 1], [1, 1], [2, 2]]
