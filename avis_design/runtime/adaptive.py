"""On-line adaptation in the Python runtime: FeAF (seed 000 eqs. 22-28) and FxLMS (seed 004).

``avis_design.runtime.load(path)`` returns one of these when the controller file has an
``adaptation`` section (docs/controller_file.md); both share the interface

* ``step(u, e=None)``: output from the current weights for input ``u`` (the file's inputs, in
  their units); with the error inputs ``e`` one adaptation update follows;
* ``run(U, E=None)``: the same over records (n_samples x ninputs / x nerrors);
* ``weights`` (physical units), ``reset()`` (initial weights, zero filter states),
  ``adapting`` (set False to freeze the weights; outputs continue);
* divergence (non-finite error or weights, or the weights leave the bound): the update that
  diverged is discarded, ``adapting`` becomes False, ``diverged_at`` holds the sample index and
  :class:`AdaptationDiverged` is raised (``on_divergence="raise"``) or a ``RuntimeWarning``
  issued (``"stop"``, default) -- never NaN weights or outputs.

FeAF (:class:`FeAFRuntime`, own code, numpy only).  Per sample k, exactly as
:func:`avis_design.adaptive.feaf.adapt` does it:

1. psi(k) = C_b x_b + D_b u(k), x_b <- A_b x_b + B_b u(k) (basis filters, weak integrators
   of eq. 17 and the reference terms); per loop g scaled: psi_s = psi[basis_g] / scale_g;
2. y_g(k) = W_g psi_s (W_g in scaled units = initial weights x scale);
3. with e: eps_raw = C_e x_e + D_e e(k), x_e <- A_e x_e + B_e e(k) (S^-1 models, eqs. 24/28);
   eps_g = sign_g eps_raw[outputs_g]; modified error (Bjarnason): eps_g += W_g psi_f(k-1) -
   H_g(y_g)(k-1), H_g the regressor filter (W or L of feaf);
4. H_g(y_g) advances with y_g(k);
5. from sample ``warmup_samples`` on, per output row j over its adapted basis ix:
   W_g[j, ix] -= eps_g[j] * gain(psi_f(k-1)[ix]) -- eps(k) holds u(k-1) (one-sample delay);
   gain: NLMS mu psi / (delta + psi.psi), delta = len(ix); RLS / Kalman -- the simulation's own
   code (:mod:`avis_design.adaptive.gain_laws`);
6. psi_f(k) = H_g(psi_s) (direct form II transposed, the order of ``scipy.signal.lfilter``).

Divergence bound: sum_g |W_g - W_g(0)|_F > divergence_factor (sum_g |W_g(0)|_F + 1), scaled units.

FxLMS (:class:`FxLMSRuntime`): wraps :meth:`avis_design.adaptive.fxlms.FxLMS.from_state_dict`
(numpy); ``step(u, e)`` = ``command(u)`` + ``update(e)``: the controller W adapts and, with
``aux_std > 0``, the secondary-path model V (and the tone filter H, ``n_h`` taps) is identified
on line from the probe noise of :mod:`avis_design.adaptive.probe_noise`, which continues from
the file's ``probe_state`` (files without it: from ``seed``) -- the sequence ``avis_fxlms_step``
(``avis_fxlms_init_ident`` or ``avis_fxlms_init_ident_packed``) of ``avis_adaptive.h`` draws
too.  ``step(u)`` without an error sample is the frozen FIR (no probe noise, the generator does
not advance, no update), so replaying the file without sensors gives the exported filter exactly.
Divergence: non-finite error or weights (W, V or H): the sample's update is undone (all three).
"""

from __future__ import annotations

import warnings

import numpy as np

from avis_design.adaptive.gain_laws import GainLaw
from avis_design.export.formats import fxlms_ident_header  # the C tables live with the exporter

__all__ = ["AdaptationDiverged", "FeAFRuntime", "FxLMSRuntime", "fxlms_ident_header", "make"]


class AdaptationDiverged(RuntimeError):
    """The on-line adaptation diverged at sample ``sample`` (weights kept at their last finite values)."""

    def __init__(self, message: str, sample: int):
        super().__init__(message)
        self.sample = sample


def _ss(d: dict):
    nx = int(d["nx"])
    A = np.asarray(d["A"], dtype=float).reshape(nx, nx)
    D = np.atleast_2d(np.asarray(d["D"], dtype=float))
    B = np.asarray(d["B"], dtype=float).reshape(nx, D.shape[1])
    C = np.asarray(d["C"], dtype=float).reshape(D.shape[0], nx)
    return A, B, C, D


class _Group:
    def __init__(self, g: dict, law: str, lp: dict):
        self.name = g["name"]
        self.outputs = np.asarray(g["outputs"], dtype=int)
        self.basis = np.asarray(g["basis"], dtype=int)
        self.scale = np.asarray(g["basis_scale"], dtype=float)
        self.W_init = np.asarray(g["initial_weights"], dtype=float).reshape(len(self.outputs), len(self.basis))
        self.mask = np.asarray(g["adapt_mask"], dtype=bool).reshape(self.W_init.shape)
        self.sign = float(g["error_sign"])
        self.mu = float(g["mu"])
        b = np.zeros(3)
        a = np.zeros(3)
        fb, fa = g["regressor_filter"]["b"], g["regressor_filter"]["a"]
        b[:len(fb)], a[:len(fa)] = fb, fa
        self.hb, self.ha = b, a
        self.rows = [np.flatnonzero(self.mask[j]) for j in range(self.mask.shape[0])]
        self.laws = [GainLaw(law, len(ix), mu=self.mu, lam=lp["lam"], p0=lp["p0"], q=lp["q"], r=lp["r"],
                              delta=float(len(ix))) if len(ix) else None
                     for ix in self.rows]

    def reset(self) -> None:
        self.Ws = self.W_init * self.scale  # same product as feaf.adapt: bitwise the same start
        self.Ws0 = self.Ws.copy()
        npsi, ny = len(self.basis), len(self.outputs)
        self.pz1, self.pz2, self.pf = np.zeros(npsi), np.zeros(npsi), np.zeros(npsi)
        self.hz1, self.hz2, self.hu = np.zeros(ny), np.zeros(ny), np.zeros(ny)
        for law in self.laws:
            if law is not None:
                law.reset()


class _AdaptiveRuntime:
    """What both adaptive runtimes read from the file: signals, rate, the section, the policy."""

    def __init__(self, file, section: dict | None, on_divergence: str):
        if on_divergence not in ("stop", "raise"):
            raise ValueError(f"on_divergence must be 'stop' or 'raise', got {on_divergence!r}")
        self.file = file
        self.section = file.adaptation if section is None else section
        self.on_divergence = on_divergence
        md = file.metadata
        self.fs_hz, self.dt = float(file.fs_hz), float(file.dt)
        self.input_names = [s["name"] for s in md["inputs"]]
        self.output_names = [s["name"] for s in md["outputs"]]
        self.input_units = [s["unit"] for s in md["inputs"]]
        self.output_units = [s["unit"] for s in md["outputs"]]
        self.error_names, self.error_units = list(self.section["error_names"]), list(self.section["error_units"])
        self.ninputs, self.noutputs, self.nerrors = len(self.input_names), len(self.output_names), len(self.error_names)


class FeAFRuntime(_AdaptiveRuntime):
    """FeAF adaptive feedforward loaded from a controller file (see the module docstring)."""

    kind = "feaf"

    def __init__(self, file, section: dict | None = None, *, on_divergence: str = "stop"):
        super().__init__(file, section, on_divergence)
        sec = self.section
        self.law = sec["law"]
        lp = {k: float(sec["law_parameters"][k]) for k in ("lam", "p0", "q", "r")}  # other keys are not read
        self.modified = bool(sec["modified_error"])
        self.warmup = int(sec["warmup_samples"])
        self.divergence_factor = float(sec["divergence_factor"])
        self._Ab, self._Bb, self._Cb, self._Db = _ss(sec["basis_filter"])
        self._Ae, self._Be, self._Ce, self._De = _ss(sec["error_filter"])
        self.groups = [_Group(g, self.law, lp) for g in sec["groups"]]
        self.reset()

    # -- state -------------------------------------------------------------------------------
    def reset(self) -> None:
        """Initial weights from the file, all filter states zero, sample counter 0, adapting on."""
        self._xb = np.zeros(self._Ab.shape[0])
        self._xe = np.zeros(self._Ae.shape[0])
        for g in self.groups:
            g.reset()
        self._bound = self.divergence_factor * (sum(np.linalg.norm(g.Ws0) for g in self.groups) + 1.0)
        self.k = 0
        self.adapting = True
        self.diverged_at: int | None = None

    @property
    def weights(self) -> dict[str, np.ndarray]:
        """Current weights per loop in physical units (output x basis function)."""
        return {g.name: g.Ws / g.scale for g in self.groups}

    @property
    def weights_scaled(self) -> dict[str, np.ndarray]:
        return {g.name: g.Ws.copy() for g in self.groups}

    def _vec(self, x, n, what, names):
        x = np.asarray(x, dtype=np.float64)
        if x.ndim == 0 and n == 1:
            x = x.reshape(1)
        if x.shape != (n,):
            raise ValueError(f"step expects {n} {what} {names}, got shape {x.shape}")
        return x

    # -- one sample --------------------------------------------------------------------------
    def step(self, u, e=None) -> np.ndarray:
        """Output y(k) (noutputs,) for inputs u(k); with error inputs e(k) one adaptation update."""
        u = self._vec(u, self.ninputs, "inputs", self.input_names)
        psi = self._Cb @ self._xb + self._Db @ u
        self._xb = self._Ab @ self._xb + self._Bb @ u
        y = np.zeros(self.noutputs)
        psis = []
        for g in self.groups:
            ps = psi[g.basis] / g.scale
            psis.append(ps)
            y[g.outputs] = g.Ws @ ps
        if e is not None:
            e = self._vec(e, self.nerrors, "error inputs", self.error_names)
            with np.errstate(invalid="ignore", over="ignore"):  # a non-finite e is caught below
                eps_raw = self._Ce @ self._xe + self._De @ e
                self._xe = self._Ae @ self._xe + self._Be @ e
        k = self.k
        update = e is not None and self.adapting and k >= self.warmup and k >= 1
        new, eps_all = [], []
        for g in self.groups:
            yg = y[g.outputs]
            if e is not None:
                eps = g.sign * eps_raw[g.outputs]
                if self.modified and k:
                    eps = eps + (g.Ws @ g.pf - g.hu)
                eps_all.append(eps)
            hy = g.hb[0] * yg + g.hz1  # regressor filter on the output actually sent
            g.hz1 = g.hb[1] * yg - g.ha[1] * hy + g.hz2
            g.hz2 = g.hb[2] * yg - g.ha[2] * hy
            g.hu = hy
            if update:
                Wn = g.Ws.copy()
                for j, ix in enumerate(g.rows):
                    if g.laws[j] is not None:
                        Wn[j, ix] -= eps[j] * g.laws[j].gain(g.pf[ix])
                new.append(Wn)
        if update:
            dev = sum(np.linalg.norm(Wn - g.Ws0) for Wn, g in zip(new, self.groups))
            finite = all(np.isfinite(x).all() for x in (*new, *eps_all))
            if not finite or dev > self._bound:
                self._diverge(k, finite, dev)
            else:
                for Wn, g in zip(new, self.groups):
                    g.Ws = Wn
        for g, ps in zip(self.groups, psis):  # psi_f(k), used by the update at k+1
            x = ps
            yf = g.pz1 + g.hb[0] * x
            g.pz1 = g.pz2 + x * g.hb[1] - yf * g.ha[1]
            g.pz2 = x * g.hb[2] - yf * g.ha[2]
            g.pf = yf
        self.k = k + 1
        return y

    def _diverge(self, k, finite, dev):
        self.adapting = False
        self.diverged_at = k
        why = "a weight or the filtered error is not finite" if not finite else \
            f"the weight change {dev:.4g} exceeds the bound {self._bound:.4g} (divergence_factor {self.divergence_factor:g})"
        msg = (f"{self.file.path.name}: FeAF ({self.law}) diverged at sample {k} (t = {k * self.dt:.4f} s): {why}; "
               f"adaptation stopped, weights kept at their last finite values")
        if self.on_divergence == "raise":
            raise AdaptationDiverged(msg, k)
        warnings.warn(msg, RuntimeWarning, stacklevel=3)

    def run(self, U, E=None, *, reset: bool = True, history: bool = False):
        """Run records U (n, ninputs) and E (n, nerrors) or None -> Y (n, noutputs).

        With ``history=True`` returns (Y, {loop: (n, outputs, basis) weights in physical units
        *before* each sample's update}).
        """
        U = np.asarray(U, dtype=np.float64)
        if U.ndim != 2 or U.shape[1] != self.ninputs:
            raise ValueError(f"run expects U of shape (n_samples, {self.ninputs}), got {U.shape}")
        if E is not None:
            E = np.asarray(E, dtype=np.float64)
            if E.shape != (U.shape[0], self.nerrors):
                raise ValueError(f"run expects E of shape ({U.shape[0]}, {self.nerrors}), got {E.shape}")
        if reset:
            self.reset()
        n = U.shape[0]
        Y = np.zeros((n, self.noutputs))
        hist = {g.name: np.zeros((n, *g.Ws.shape)) for g in self.groups} if history else None
        for k in range(n):
            if history:
                for g in self.groups:
                    hist[g.name][k] = g.Ws / g.scale
            Y[k] = self.step(U[k], None if E is None else E[k])
        return (Y, hist) if history else Y

    def __repr__(self) -> str:
        return (f"FeAFRuntime({self.file.path.name!r}, law={self.law!r}, {self.noutputs}x{self.ninputs}, "
                f"{self.nerrors} error inputs, fs={self.fs_hz:g} Hz)")


class FxLMSRuntime(_AdaptiveRuntime):
    """FxLMS restored from the file's ``adaptation`` entry (:meth:`FxLMS.from_state_dict`)."""

    kind = "fxlms"

    def __init__(self, file, section: dict | None = None, *, on_divergence: str = "stop"):
        super().__init__(file, section, on_divergence)
        self.reset()

    def reset(self) -> None:
        from avis_design.adaptive.fxlms import FxLMS

        self.filter = FxLMS.from_state_dict(self.section)
        self.k = 0
        self.diverged_at: int | None = None

    @property
    def adapting(self) -> bool:
        return self.filter.adapting

    @adapting.setter
    def adapting(self, value: bool) -> None:
        self.filter.adapting = self.filter.identifying = bool(value)

    @property
    def weights(self) -> dict[str, np.ndarray]:
        return {"W": self.filter.W.copy(), "V": self.filter.V.copy(), "H": self.filter.H.copy()}

    @property
    def probe_state(self) -> int:
        """Position of the probe generator (the next unused value), as ``avis_fxlms_t.probe`` in C."""
        return self.filter.probe.state

    def step(self, u, e=None) -> np.ndarray:
        u = np.asarray(u, dtype=np.float64).reshape(-1)
        if u.shape != (self.ninputs,):
            raise ValueError(f"step expects {self.ninputs} inputs {self.input_names}, got shape {u.shape}")
        y = self.filter.command(u, probe=e is not None)
        if e is not None:
            e = np.asarray(e, dtype=np.float64).reshape(-1)
            if e.shape != (self.nerrors,):
                raise ValueError(f"step expects {self.nerrors} error inputs {self.error_names}, got shape {e.shape}")
            W, V, H = self.filter.W.copy(), self.filter.V.copy(), self.filter.H.copy()
            with np.errstate(invalid="ignore", over="ignore"):  # a non-finite e is caught below
                eps = self.filter.update(e)
            if self.filter.adapting or self.filter.identifying:
                if not (self.filter.healthy() and np.isfinite(self.filter.H).all() and np.isfinite(eps).all()):
                    self.filter.W[...] = W  # in place: the filter's matrix views stay valid
                    self.filter.V[...] = V
                    self.filter.H[...] = H
                    self.adapting = False
                    self.diverged_at = self.k
                    msg = (f"{self.file.path.name}: FxLMS diverged at sample {self.k}: non-finite weights or error; "
                           "adaptation stopped, weights kept at their last finite values")
                    if self.on_divergence == "raise":
                        raise AdaptationDiverged(msg, self.k)
                    warnings.warn(msg, RuntimeWarning, stacklevel=2)
        self.k += 1
        return y

    def run(self, U, E=None, *, reset: bool = True) -> np.ndarray:
        U = np.asarray(U, dtype=np.float64)
        U = U[:, None] if U.ndim == 1 else U
        if reset:
            self.reset()
        Y = np.zeros((U.shape[0], self.noutputs))
        for k in range(U.shape[0]):
            Y[k] = self.step(U[k], None if E is None else E[k])
        return Y

    def __repr__(self) -> str:
        return f"FxLMSRuntime({self.file.path.name!r}, {self.noutputs}x{self.ninputs}, fs={self.fs_hz:g} Hz)"


def make(file, **options):
    """The adaptive runtime for a loaded :class:`~avis_design.export.jsonfile.ControllerFile`.

    A set-up the runtime cannot build (e.g. :meth:`FxLMS.from_state_dict` or a gain law
    refusing a value the file validator let through) raises
    :class:`~avis_design.export.jsonfile.ControllerFileError` for the field ``adaptation``.
    """
    from avis_design.export.jsonfile import ControllerFileError

    kind = file.adaptation["kind"]
    cls = {"feaf": FeAFRuntime, "fxlms": FxLMSRuntime}[kind]
    try:
        return cls(file, **options)
    except ControllerFileError:
        raise
    except ValueError as exc:
        if "on_divergence" in options and options["on_divergence"] not in ("stop", "raise"):
            raise  # the caller's argument, not the file
        raise ControllerFileError(file.path, "adaptation", f"cannot set up the {kind} runtime: {exc}") from None
