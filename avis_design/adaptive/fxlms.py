"""Filtered-x LMS with on-line secondary-path modelling (seed 004, eqs. 4.1-4.18).

Two adaptive FIR filters run at every sample k (seed Fig. 5):

* **W** (filter 1, the controller, eqs. 4.4, 4.18): f(k) = W^T U(k) from the reference
  u (the measured vibration source), adapted on the error e with the filtered reference
  g = V * u (eq. 4.13): ``W <- W - 2 mu_w e(k) G(k)``;
* **V** (filter 2, the secondary-path model P2, eqs. 4.6, 4.10, 4.17).

Correction to eqs. 4.10/4.17 (the print adapts V on the *total* error e with the control
command f as input): f = W^T U is correlated with the primary disturbance P1 u, so that
gradient is biased and V does not converge to P2 while the controller works.  We add an
auxiliary white noise xi (std ``aux_std``) to every actuator command and identify V on
the *modelling* error eps = e - V * xi with xi as input (Eriksson & Allie's on-line
modelling, the standard form of the seed's idea):  ``V <- V + 2 mu_v eps(k) Xi(k)``
(same gradient as 4.10 with the sign of eps = -(model - measurement)).  With
``remove_aux=True`` (default) W also adapts on eps, i.e. the known noise response is
taken out of its error.

Multichannel (R references, M actuators, K error sensors; the seed writes the SISO
case and says "the same idea applies to multiple channel systems")::

    f_m(k)      = sum_r sum_j W[m, r, j] u_r(k - j)                       (4.4)
    g_{imr}(k)  = sum_j V[i, m, j] u_r(k - j)                            (4.13)
    W[m, r, j] -= 2 mu_w sum_i e_i(k) g_{imr}(k - j)                      (4.18)
    eps_i(k)    = e_i(k) - sum_m sum_j V[i, m, j] xi_m(k - j)
    V[i, m, j] += 2 mu_v eps_i(k) xi_m(k - j)                             (4.17, corrected)

With ``normalized=True`` (default) both steps are normalised (NLMS): mu_w by the
power of the filtered-reference vector sum(G^2) and mu_v by M n_v aux_std^2, so the
step sizes are dimensionless and plant-gain independent; ``normalized=False`` is the
seed's plain LMS (mu in physical units).

Probe noise and the tone (measured on the hexapod model, see tests/test_fxlms.py): the
primary tone left in eps does not bias V on average but its LMS fluctuation concentrates
*at the tone frequency*, about sqrt(mu_v n_v / 2) * (tone amplitude in e) / aux_std -- so
V is identified before W is switched on (as the seed does for its first 500 samples) and
aux_std must not be small against the force that cancels the tone.  ``n_h > 0`` adds a
third LMS filter H on the reference that removes the tone from V's error (Zhang et al.
2001); it also absorbs the probe response in a band around the tone that widens with
``mu_h`` (measured: with mu_h = 0.2, |V| at the tone shrinks to 3-30 %), so it is off by
default.  The tone attenuation is reported on the error without the probe's own response
(:attr:`SimulationResult.e_quiet`, by superposition), and on the raw error.

Divergence: the controller raises :class:`DivergenceError` (``on_divergence="raise"``)
or stops adapting and flags the result (``"stop"``) when the error power (exponential
average) exceeds ``divergence_factor`` times its uncontrolled level (the first
``baseline_samples``) or any weight is not finite -- never NaNs in the output.

Probe noise: xi_m(k) = z_m(k) aux_std with z from :class:`~avis_design.adaptive.probe_noise.ProbeNoise`
(SplitMix64 integers, an Irwin-Hall sum of four uniforms scaled to unit variance; specified in
that module and reproduced bit for bit by ``avis_fxlms_step`` in
``avis_design/runtime/avis_adaptive.h``), seeded from ``seed`` (an int in [0, 2**64), or None
for OS entropy).  The C runtime therefore runs the identifying FxLMS on the same probe.

Persistence: :meth:`FxLMS.state_dict` / :meth:`FxLMS.from_state_dict` (JSON-able weights,
settings and the probe generator's position, no tap histories; the runtime restores a filter
from the controller file's ``adaptation`` entry and continues the probe sequence);
``command(u, probe=False)`` is the frozen FIR output (no aux noise), for running a restored
filter without identification.

Library use: numpy for the arrays, scipy.signal.cont2discrete for the ZOH discretisation; the
probe generator, the filters, the update laws, the simulation loop and the lock-in are our code.

Timing: every quantity of one sample is one numpy matrix operation over all channels
and taps (no Python loop over taps or channels); the loop over samples is inherent
(each update depends on the previous one).  ``benchmarks/adaptive.py`` measures it
against a plain per-sample Python loop (:func:`reference_step_python`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from avis_design.adaptive.probe_noise import ProbeNoise, state_from_hex, state_to_hex


class DivergenceError(RuntimeError):
    """The adaptation diverged; ``sample`` is where it was caught, ``result`` the partial run."""

    def __init__(self, message: str, sample: int, result: "SimulationResult | None" = None):
        super().__init__(message)
        self.sample = sample
        self.result = result


def _short(value) -> str:
    """repr of a value for an error message, cut to 60 characters (repr of a huge int can fail)."""
    try:
        text = repr(value)
    except ValueError:  # an int beyond sys.get_int_max_str_digits()
        digits = int(value.bit_length() * 0.30103) if isinstance(value, int) else "?"
        return f"an int of about {digits} digits"
    return text if len(text) <= 60 else text[:57] + "..."


@dataclass
class FxLMS:
    """Multichannel filtered-x LMS with on-line secondary-path modelling (state + one step)."""

    n_ref: int
    n_act: int
    n_err: int
    n_w: int = 16
    n_v: int = 64
    mu_w: float = 0.01
    mu_v: float = 0.01
    aux_std: float = 0.1
    normalized: bool = True
    remove_aux: bool = True
    seed: int | None = 0
    leak: float = 0.0
    n_h: int = 0
    mu_h: float = 0.2
    eps: float = 1e-12
    W: np.ndarray = field(init=False, repr=False)
    V: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        for name in ("n_ref", "n_act", "n_err", "n_w", "n_v"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"FxLMS: {name} must be >= 1, got {getattr(self, name)}")
        if self.mu_w < 0 or self.mu_v < 0 or self.aux_std < 0:
            raise ValueError("FxLMS: step sizes and aux_std must be >= 0")
        if not 0 <= self.leak < 1:
            raise ValueError(f"FxLMS: leak must be in [0, 1), got {self.leak}")
        try:  # the probe: a generator the C runtime reproduces bit for bit (probe_noise.py)
            self.probe = ProbeNoise(self.n_act, self.seed)
        except ValueError as exc:
            raise ValueError(f"FxLMS: {exc}") from None
        self.W = np.zeros((self.n_act, self.n_ref, self.n_w))
        self.V = np.zeros((self.n_err, self.n_act, self.n_v))
        self._nu = max(self.n_w, self.n_v)
        self.u_hist = np.zeros((self.n_ref, self._nu))
        self.xi_hist = np.zeros((self.n_act, self.n_v))
        self.g_hist = np.zeros((self.n_err, self.n_act, self.n_ref, self.n_w))
        self._g_power = 0.0
        self._W2 = self.W.reshape(self.n_act, -1)  # views: one matrix product per sample
        self._V2 = self.V.reshape(self.n_err, -1)
        self.H = np.zeros((self.n_err, self.n_ref, max(self.n_h, 0)))
        if self.n_h > self._nu:
            raise ValueError(f"FxLMS: n_h ({self.n_h}) must not exceed max(n_w, n_v) = {self._nu}")
        self.adapting = True  # W and V adapt
        self.identifying = True  # V adapts (also while W is held, e.g. before control is switched on)

    # -- one sample ------------------------------------------------------------------------
    def _noise(self) -> np.ndarray:
        # xi = z * aux_std, z unit variance: the same product, in the same order, as avis_fxlms_step
        return self.probe.next() * self.aux_std

    def command(self, u: np.ndarray, probe: bool = True) -> np.ndarray:
        """Push the reference sample u(k) (n_ref,) and return the actuator command f(k) + xi(k).

        ``probe=False``: no aux noise this sample (xi(k) = 0 enters the history, the probe generator
        does not advance), i.e. exactly the frozen FIR output W^T U(k) -- for running without identification.
        """
        uh = self.u_hist
        uh[:, 1:] = uh[:, :-1]
        uh[:, 0] = u
        f = self._W2 @ uh[:, : self.n_w].reshape(-1)
        xi = self._noise() if (probe and self.aux_std > 0) else np.zeros(self.n_act)
        xh = self.xi_hist
        xh[:, 1:] = xh[:, :-1]
        xh[:, 0] = xi
        self._f = f
        return f + xi

    def update(self, e: np.ndarray) -> np.ndarray:
        """Adapt V and W on the measured error e(k) (n_err,); returns the modelling error eps(k)."""
        V, xh = self.V, self.xi_hist
        xflat = xh.reshape(-1)
        eps = e - self._V2 @ xflat
        # filtered reference with the current model, pushed into its tap history
        g = V @ self.u_hist[:, : self.n_v].T  # (n_err, n_act, n_ref)
        gh = self.g_hist
        old = gh[..., -1].reshape(-1).copy()  # a view: the shift below would overwrite it
        gh[..., 1:] = gh[..., :-1]
        gh[..., 0] = g
        gf = g.reshape(-1)
        self._g_power += float(gf @ gf - old @ old)
        if self.identifying and self.aux_std > 0 and self.mu_v > 0:
            eps_v = eps
            if self.n_h:
                # third filter H: predicts the part of eps correlated with the reference (the residual
                # tone) and removes it from V's error (Zhang et al.); it also absorbs the aux response
                # in a band around the tone whose width grows with mu_h, so keep mu_h small
                uh = self.u_hist[:, : self.n_h]
                uf = uh.reshape(-1)
                H2 = self.H.reshape(self.n_err, -1)
                eps_v = eps - H2 @ uf
                step_h = self.mu_h / (float(uf @ uf) + self.eps) if self.normalized else self.mu_h
                H2 += (2 * step_h) * np.outer(eps_v, uf)
            step_v = self.mu_v / (self.n_act * self.n_v * self.aux_std ** 2) if self.normalized else self.mu_v
            self._V2 += (2 * step_v) * np.outer(eps_v, xflat)
        if not self.adapting:
            return eps
        err = eps if self.remove_aux else e
        step_w = self.mu_w / (max(self._g_power, 0.0) + self.eps) if self.normalized else self.mu_w
        if self.leak:
            self.W *= 1 - self.leak
        self._W2 -= (2 * step_w) * (err @ gh.reshape(self.n_err, -1)).reshape(self.n_act, -1)
        return eps

    # -- persistence (the runtime loads a filter from the controller file) ---------------------
    _INT_FIELDS = ("n_ref", "n_act", "n_err", "n_w", "n_v", "n_h")
    _FLOAT_FIELDS = ("mu_w", "mu_v", "aux_std", "leak", "mu_h", "eps")
    _BOOL_FIELDS = ("normalized", "remove_aux", "adapting", "identifying")

    def state_dict(self) -> dict:
        """JSON-able state: every constructor field, the weights and the two mode flags.

        Keys: ``n_ref, n_act, n_err, n_w, n_v, n_h`` (int), ``mu_w, mu_v, aux_std, leak,
        mu_h, eps`` (float), ``normalized, remove_aux`` (bool), ``seed`` (int or None),
        ``W`` (n_act x n_ref x n_w nested lists; N per reference unit), ``V``
        (n_err x n_act x n_v; error unit per N), ``H`` (n_err x n_ref x n_h; empty
        innermost lists when n_h = 0), ``adapting``, ``identifying`` (bool), ``probe_state``
        (the probe generator's position, 16 hex digits: a 64-bit integer is not JSON-safe
        for every reader).  Not stored: the tap histories (u, xi, filtered reference, its
        power) -- :meth:`from_state_dict` gives a filter with zero histories whose probe
        continues where this one stands.  Floats go through ``tolist`` (exact in JSON).
        """
        d = {k: int(getattr(self, k)) for k in self._INT_FIELDS}
        d.update({k: float(getattr(self, k)) for k in self._FLOAT_FIELDS})
        d.update({k: bool(getattr(self, k)) for k in ("normalized", "remove_aux")})
        d["seed"] = None if self.seed is None else int(self.seed)
        d["W"], d["V"], d["H"] = self.W.tolist(), self.V.tolist(), self.H.tolist()
        d["adapting"], d["identifying"] = bool(self.adapting), bool(self.identifying)
        d["probe_state"] = state_to_hex(self.probe.state)
        return d

    @classmethod
    def from_state_dict(cls, d: dict, *, strict: bool = False) -> "FxLMS":
        """Rebuild a filter from :meth:`state_dict` (weights set, histories zero).

        ``probe_state`` (optional: files written before it existed restart the probe from
        ``seed``) sets the probe generator's position, so the probe sequence continues.
        Raises ``ValueError`` naming the key on a missing key, a wrong type, a number that is
        not finite in float64 (also an int too large for it) or a weight array of the wrong
        shape / with non-finite entries; the declared sizes are compared with the given
        arrays before any array of the declared size is allocated.  Extra keys (e.g. the controller file's
        ``kind``, ``fs_hz``, signal names) are ignored unless ``strict``; a ``kind`` other than
        ``"fxlms"`` is an error.
        """
        if not isinstance(d, dict):
            raise ValueError(f"FxLMS state: expected a dict, got {type(d).__name__}")
        known = set(cls._INT_FIELDS + cls._FLOAT_FIELDS + cls._BOOL_FIELDS) | {"seed", "W", "V", "H"}
        missing = sorted(known - set(d))
        if missing:
            raise ValueError(f"FxLMS state: missing key(s) {missing}")
        if "kind" in d and d["kind"] != "fxlms":
            raise ValueError(f"FxLMS state: key 'kind' is {d['kind']!r}, expected 'fxlms'")
        if strict and set(d) - known - {"probe_state"}:
            raise ValueError(f"FxLMS state: unknown key(s) {sorted(set(d) - known - {'probe_state'})}")
        kw = {}
        for k in cls._INT_FIELDS:
            v = d[k]
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)):
                raise ValueError(f"FxLMS state: key {k!r} must be an int, got {_short(v)}")
            kw[k] = int(v)
        for k in cls._FLOAT_FIELDS:
            v = d[k]
            x = math.nan
            if not isinstance(v, (bool, np.bool_)) and isinstance(v, (int, float, np.integer, np.floating)):
                try:  # float() first: np.isfinite refuses ints beyond int64, float() overflows only past 1e308
                    x = float(v)
                except OverflowError:
                    pass
            if not math.isfinite(x):
                raise ValueError(f"FxLMS state: key {k!r} must be a finite number, got {_short(v)}")
            kw[k] = x
        for k in cls._BOOL_FIELDS:
            if not isinstance(d[k], (bool, np.bool_)):
                raise ValueError(f"FxLMS state: key {k!r} must be a bool, got {_short(d[k])}")
        seed = d["seed"]
        if seed is not None and (isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer))):
            raise ValueError(f"FxLMS state: key 'seed' must be an int or None, got {_short(seed)}")
        probe_state = None
        if "probe_state" in d:
            try:
                probe_state = state_from_hex(d["probe_state"])
            except (TypeError, ValueError):
                raise ValueError(f"FxLMS state: key 'probe_state' must be 16 hex digits, "
                                 f"got {_short(d['probe_state'])}") from None
        given = {}
        for k in ("W", "V", "H"):  # the given arrays: their size is what the state really holds
            try:
                given[k] = np.asarray(d[k], dtype=float)
            except (TypeError, ValueError, OverflowError):
                raise ValueError(f"FxLMS state: key {k!r} is not a numeric array") from None
        if min(kw[k] for k in ("n_ref", "n_act", "n_err", "n_w", "n_v")) >= 1:
            # declared sizes against the given arrays before the constructor allocates by them
            # (sizes below 1 are left to the constructor's own message)
            n_h = max(kw["n_h"], 0)
            for k, want in (("W", (kw["n_act"], kw["n_ref"], kw["n_w"])), ("V", (kw["n_err"], kw["n_act"], kw["n_v"])),
                            ("H", (kw["n_err"], kw["n_ref"], n_h))):
                if given[k].shape != want and not (k == "H" and n_h == 0 and given[k].size == 0):
                    raise ValueError(f"FxLMS state: key {k!r} has shape {given[k].shape}, expected {want}")
        try:
            fx = cls(**kw, normalized=bool(d["normalized"]), remove_aux=bool(d["remove_aux"]),
                     seed=None if seed is None else int(seed))
        except ValueError as exc:
            raise ValueError(f"FxLMS state: {exc}") from None
        if probe_state is not None:
            fx.probe = ProbeNoise(fx.n_act, state=probe_state)
        for k, arr in (("W", fx.W), ("V", fx.V), ("H", fx.H)):
            a = given[k]
            if arr.size == 0 and a.size == 0:
                continue  # H with n_h = 0: [[[]]] or [] both fine
            if a.shape != arr.shape:
                raise ValueError(f"FxLMS state: key {k!r} has shape {a.shape}, expected {arr.shape}")
            if not np.isfinite(a).all():
                raise ValueError(f"FxLMS state: key {k!r} has non-finite entries")
            arr[...] = a  # in place: _W2/_V2 are views of W/V
        fx.adapting, fx.identifying = bool(d["adapting"]), bool(d["identifying"])
        return fx

    def healthy(self) -> bool:
        return bool(np.isfinite(self.W).all() and np.isfinite(self.V).all())

    def model_response(self, f_hz: float, fs: float) -> np.ndarray:
        """Frequency response of the secondary-path model V at f_hz (n_err x n_act)."""
        z = np.exp(-2j * np.pi * f_hz / fs * np.arange(self.n_v))
        return self.V @ z


# -- the plant ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class DiscretePlant:
    """x(k+1) = A x + Bu a(k-delay) + Bd d(k);  e(k) = C x + Du a(k-delay) + Dd d(k).

    ``a`` actuator commands (M), ``d`` disturbance inputs, ``e`` error sensors (K).
    """

    A: np.ndarray
    Bu: np.ndarray
    Bd: np.ndarray
    C: np.ndarray
    Du: np.ndarray
    Dd: np.ndarray
    fs: float
    delay: int = 1

    @property
    def n_act(self) -> int:
        return self.Bu.shape[1]

    @property
    def n_err(self) -> int:
        return self.C.shape[0]

    def frequency_response(self, f_hz: float) -> np.ndarray:
        """Secondary path P2(e^{jw}) including the delay (K x M)."""
        z = np.exp(2j * np.pi * f_hz / self.fs)
        n = self.A.shape[0]
        H = self.C @ np.linalg.solve(z * np.eye(n) - self.A, self.Bu) + self.Du
        return H * z ** (-self.delay)


def discretize(sys, fs: float, n_act: int, delay: int = 1) -> DiscretePlant:
    """ZOH discretisation of a continuous python-control StateSpace whose first ``n_act``
    inputs are actuators and the rest disturbances; ``delay`` whole samples of computation."""
    import scipy.signal

    A, B, C, D = (np.asarray(getattr(sys, x), float) for x in ("A", "B", "C", "D"))
    Ad, Bd_, Cd, Dd_, _ = scipy.signal.cont2discrete((A, B, C, D), 1.0 / fs, method="zoh")
    return DiscretePlant(Ad, Bd_[:, :n_act], Bd_[:, n_act:], Cd, Dd_[:, :n_act], Dd_[:, n_act:], float(fs), int(delay))


@dataclass
class SimulationResult:
    fs: float
    e: np.ndarray  # (N, K) measured error
    a: np.ndarray  # (N, M) actuator commands (incl. aux noise)
    w_norm: np.ndarray  # (N,) ||W||
    e_injection: np.ndarray | None = None  # (N, K) the plant's true response to the aux noise alone
    diverged: bool = False
    stopped_at: int | None = None
    controller: FxLMS | None = None
    track_k: np.ndarray | None = None  # (n_track,) samples at which V was recorded (``track_hz``)
    track_V: np.ndarray | None = None  # (n_track, K, M) V's response at track_hz after sample track_k
    track_P: np.ndarray | None = None  # (n_track, K, M) the true secondary path (active plant) at track_hz

    @property
    def t(self) -> np.ndarray:
        return np.arange(self.e.shape[0]) / self.fs

    @property
    def e_quiet(self) -> np.ndarray:
        """The error without the aux noise's own contribution (superposition; the plant is linear)."""
        return self.e if self.e_injection is None else self.e - self.e_injection

    def tone_amplitude(self, f_hz: float, start_s: float, stop_s: float, quiet: bool = True) -> np.ndarray:
        """Amplitude of the tone f_hz in each error channel over [start_s, stop_s) (lock-in).

        ``quiet``: of :attr:`e_quiet` (default; the injected probe noise is a known
        test signal, its response at f_hz would otherwise set the measurement floor), or of e.
        """
        return tone_amplitude(self.e_quiet if quiet else self.e, self.fs, f_hz, start_s, stop_s)

    def attenuation_db(self, f_hz: float, before: tuple[float, float], after: tuple[float, float],
                       quiet: bool = True) -> float:
        """20 log10 of the tone amplitude (vector norm over channels) before / after."""
        a0 = np.linalg.norm(self.tone_amplitude(f_hz, *before, quiet=quiet))
        a1 = np.linalg.norm(self.tone_amplitude(f_hz, *after, quiet=quiet))
        return float(20 * np.log10(a0 / a1))


def tone_amplitude(x: np.ndarray, fs: float, f_hz: float, start_s: float, stop_s: float) -> np.ndarray:
    x = np.asarray(x, float)
    x = x[:, None] if x.ndim == 1 else x
    i0, i1 = int(round(start_s * fs)), int(round(stop_s * fs))
    if not 0 <= i0 < i1 <= x.shape[0]:
        raise ValueError(f"window [{start_s}, {stop_s}) s outside the record of {x.shape[0] / fs} s")
    n = np.arange(i0, i1)
    ph = np.exp(-2j * np.pi * f_hz / fs * n)
    return np.abs(2 * (ph @ x[i0:i1]) / (i1 - i0))


def simulate(
    plants: DiscretePlant | Sequence[tuple[int, DiscretePlant]],
    controller: FxLMS,
    reference: np.ndarray,
    disturbance: np.ndarray,
    *,
    control_on: int = 0,
    divergence_factor: float = 1e3,
    baseline_samples: int | None = None,
    on_divergence: str = "raise",
    track_hz: float | None = None,
    track_every: int = 100,
) -> SimulationResult:
    """Run plant and controller sample by sample.

    ``plants``: one plant, or [(start_sample, plant), ...] switching plants at those
    samples (a sudden plant change, e.g. a payload mass step; the state carries over).
    ``reference``: (N, R) (or (N,)) reference samples u(k); ``disturbance``: (N, nd)
    inputs of the disturbance path.  The controller outputs nothing and does not adapt
    before ``control_on`` (the seed switches control on after 500 samples); the aux
    noise identification of V runs from the start.  ``track_hz``: every ``track_every``
    samples record V's response and the true secondary path at that frequency
    (:attr:`SimulationResult.track_V`, ``track_P``), for convergence plots.
    """
    if on_divergence not in ("raise", "stop"):
        raise ValueError(f"on_divergence must be 'raise' or 'stop', got {on_divergence!r}")
    segments = [(0, plants)] if isinstance(plants, DiscretePlant) else sorted(list(plants), key=lambda s: s[0])
    if segments[0][0] != 0:
        raise ValueError("the first plant must start at sample 0")
    ref = np.asarray(reference, float)
    ref = ref[:, None] if ref.ndim == 1 else ref
    dist = np.asarray(disturbance, float)
    dist = dist[:, None] if dist.ndim == 1 else dist
    N = ref.shape[0]
    if dist.shape[0] != N:
        raise ValueError("reference and disturbance must have the same length")
    p0 = segments[0][1]
    if p0.n_act != controller.n_act or p0.n_err != controller.n_err or ref.shape[1] != controller.n_ref:
        raise ValueError("controller channel counts do not match the plant / reference")
    delay = p0.delay
    baseline_samples = baseline_samples or max(int(0.1 * p0.fs), 1)
    if track_hz is not None and (int(track_every) < 1 or not 0 <= float(track_hz) < p0.fs / 2):
        raise ValueError(f"track_hz must be in [0, fs/2) and track_every >= 1, got {track_hz}, {track_every}")
    tk, tV, tP, tP_seg, P_seg = [], [], [], -1, None

    e_out = np.zeros((N, p0.n_err))
    a_out = np.zeros((N, p0.n_act))
    w_norm = np.zeros(N)
    e_inj = np.zeros((N, p0.n_err))
    x = np.zeros(p0.A.shape[0])
    x_inj = np.zeros(p0.A.shape[0])  # the same plant driven by the aux noise alone
    pending = [np.zeros(p0.n_act) for _ in range(delay)]
    pending_xi = [np.zeros(p0.n_act) for _ in range(delay)]
    starts = [s for s, _ in segments] + [N]
    alpha = 1.0 / max(int(0.05 * p0.fs), 1)  # error-power average over ~50 ms
    ema, base = 0.0, 0.0
    diverged, stopped = False, None
    k = 0
    for seg, (s0, plant) in enumerate(segments):
        A, Bu, Bd, C, Du, Dd = plant.A, plant.Bu, plant.Bd, plant.C, plant.Du, plant.Dd
        for k in range(s0, starts[seg + 1]):
            a_applied = pending.pop(0) if delay else None
            active = k >= control_on
            controller.adapting = active and not diverged
            controller.identifying = not diverged
            a = controller.command(ref[k])
            if not active or diverged:
                a = a - controller._f  # keep the aux noise, no control output
            xi = controller.xi_hist[:, 0]
            if delay:
                pending.append(a)
                pending_xi.append(xi.copy())
                xi_applied = pending_xi.pop(0)
            else:
                a_applied, xi_applied = a, xi
            e = C @ x + Du @ a_applied + Dd @ dist[k]
            x = A @ x + Bu @ a_applied + Bd @ dist[k]
            e_inj[k] = C @ x_inj + Du @ xi_applied
            x_inj = A @ x_inj + Bu @ xi_applied
            controller.update(e)
            e_out[k], a_out[k] = e, a
            p = float(e @ e)
            if k < baseline_samples:
                base += p / baseline_samples
                ema = base if k == baseline_samples - 1 else ema
            else:
                ema += alpha * (p - ema)
                wn = float(np.sqrt(controller._W2.reshape(-1) @ controller._W2.reshape(-1)))
                if not diverged and (ema > divergence_factor * base or not np.isfinite(wn) or not np.isfinite(p)):
                    diverged, stopped = True, k
                    controller.adapting = controller.identifying = False
                    if on_divergence == "raise":
                        res = SimulationResult(p0.fs, e_out[: k + 1], a_out[: k + 1], w_norm[: k + 1], e_inj[: k + 1],
                                               True, k, controller)
                        raise DivergenceError(
                            f"FxLMS diverged at sample {k} ({k / p0.fs:.3f} s): error power {ema:.3g} > "
                            f"{divergence_factor:g} x uncontrolled {base:.3g}; lower mu_w/mu_v", k, res)
                    controller.W[:] = 0.0  # stop: controller off, the record stays finite
            w_norm[k] = np.sqrt(controller._W2.reshape(-1) @ controller._W2.reshape(-1))
            if track_hz is not None and (k + 1) % int(track_every) == 0:
                if tP_seg != seg:
                    P_seg, tP_seg = plant.frequency_response(float(track_hz)), seg
                tk.append(k)
                tV.append(controller.model_response(float(track_hz), p0.fs))
                tP.append(P_seg)
    res = SimulationResult(p0.fs, e_out, a_out, w_norm, e_inj, diverged, stopped, controller)
    if track_hz is not None:
        res.track_k, res.track_V, res.track_P = np.array(tk, int), np.array(tV), np.array(tP)
    return res


# -- the plain loop the benchmark compares against ------------------------------------------------
def reference_step_python(W, V, u_hist, xi_hist, g_hist, e, mu_w, mu_v):
    """One FxLMS update written as plain nested Python loops over lists (benchmark baseline).

    Same algebra as :meth:`FxLMS.command` + :meth:`FxLMS.update` with plain LMS steps,
    no noise generation: W[m][r][j], V[i][m][j], u_hist[r][j], xi_hist[m][j],
    g_hist[i][m][r][j] nested lists, updated in place; returns f.
    """
    M, R, Nw = len(W), len(W[0]), len(W[0][0])
    K, Nv = len(V), len(V[0][0])
    f = [sum(W[m][r][j] * u_hist[r][j] for r in range(R) for j in range(Nw)) for m in range(M)]
    eps = [e[i] - sum(V[i][m][j] * xi_hist[m][j] for m in range(M) for j in range(Nv)) for i in range(K)]
    for i in range(K):
        for m in range(M):
            for r in range(R):
                g = sum(V[i][m][j] * u_hist[r][j] for j in range(Nv))
                row = g_hist[i][m][r]
                row.pop()
                row.insert(0, g)
    for i in range(K):
        for m in range(M):
            for j in range(Nv):
                V[i][m][j] += 2 * mu_v * eps[i] * xi_hist[m][j]
    for m in range(M):
        for r in range(R):
            for j in range(Nw):
                W[m][r][j] -= 2 * mu_w * sum(eps[i] * g_hist[i][m][r][j] for i in range(K))
    return f
