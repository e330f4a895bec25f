"""Design ``fxlms`` for ``cubic-hexapod``: the seed's adaptive experiment, frozen into a FIR.

Runs the multichannel filtered-x LMS with on-line secondary-path modelling
(:mod:`avis_design.adaptive.fxlms`, seed 004 eqs. 4.4, 4.13, 4.17, 4.18 with the
auxiliary-noise correction documented there) on the seed's section V experiment
(:func:`derivations.designs.cubic_hexapod.fxlms_scenario`: ZOH plant at ``fs_hz`` with one
sample of computation delay, base-acceleration tone at 62.4 Hz plus broadband noise, a
payload-mass step half-way), then freezes the final weights W into a **discrete**
state-space FIR (``sys.dt = 1/fs_hz``)::

    F_m(k) = sum_j W[m, 0, j] u(k - j)                 (4.4)

input ``u_ref`` (the tone reference, dimensionless: the unit-amplitude function-generator
signal that drives the shaker), outputs the axial leg forces ``F_i`` (N) of the selected
channels.  State x(k) = [u(k-1), ..., u(k-n_w+1)]: A is the shift matrix, B = e_1,
C = W[:, 0, 1:], D = W[:, 0, 0] -- all poles at z = 0 (a FIR is always stable).

``Controller.adaptation`` holds :meth:`FxLMS.state_dict` (step sizes, W, V, H, flags) plus
``kind``, ``fs_hz``, ``reference_names``, ``error_names`` (the top accelerometers
``a_top_i``), ``error_units`` (m/s^2) and ``actuator_names``, so a runtime can keep
adapting from the converged state (its tap histories start at zero).

Figures (tone attenuation on the error without the probe's own response,
:attr:`SimulationResult.e_quiet`; "before" is the uncontrolled part of the record):
``attenuation_db`` over the last second before the mass step, ``attenuation_after_step_db``
over the last second of the record, the same per channel, ``samples_to_converge`` (from
switching control on to the first 0.1 s window within 3 dB of ``attenuation_db``), the
raw-error attenuation, filter lengths and step sizes.  The open- and closed-loop pole
summaries are both the plant's: feedforward from an external reference closes no loop.

Channel counts: the default is the seed's two-channel Fig. 7 run (legs 1, 2);
``channels=6`` (or any tuple of leg indices 0..5) runs the 6x6 problem, whose
secondary path at the tone is worse conditioned (singular values 0.79 x3, 0.28 x2, 0.21).
:data:`TUNING` was found by measurement (attenuation per channel over noise seeds):

* the uncontrolled tone in V's error inflates V along the direction it excites (6x6: V at
  the tone 1.5-1.7 x |P2| there after 6 s of identification); a two-tap third filter H
  (``n_h=2, mu_h=0.01``; its notch, ~0.3 Hz wide, is far below V's resolution fs/n_v)
  removes it: relative error of V at the tone 0.4, of which 0.27 is the 128-tap
  truncation.  Without H the 2x2 run depends on the noise and probe sequences:
  run_fxlms's values (mu_w 0.001, mu_v 0.03, no H) give 31 dB with seed 1, 2-20 dB with
  seeds 2-5, 8, 10 and an *amplified* tone (-7 to -13 dB) with seeds 6, 7, 9; with H and
  mu_w 0.003, mu_v 0.1, over noise seeds 1-30: channel norm 36-53 dB before and 41-57 dB
  after the step, every channel >= 32 / 37 dB, none diverged;
* V identifies M/2 times slower in 6x6 than in 2x2 (time constant M n_v / (2 mu_v)
  samples): control is switched on at 6 s.  Switched on at 4 s, W adapted on a V that
  was not yet good enough for some probe sequences and diverged (noise seeds 2 and 3 of
  1-6 with the SplitMix64 probe, caught by the divergence check);
* a larger probe (aux_std 1 N) identifies faster, but its unmodelled part (the truncated
  tail of the lightly damped path) stays in W's error and limits the attenuation to
  10-15 dB even with the exact truncated V; aux_std = 0.1 N (the control force ~0.1 N);
* 6x6 with that V: mu_w = 0.01; the step at 15 s (30 s record).  Measured over noise
  seeds 1-30: channel norm 33-43 dB before and 42-49 dB after the step, worst channel
  24.5-38 dB before and 33-47 dB after, none diverged (seed 1: 33.5 / 49.3 dB, worst
  channel 30.6 / 47.0 dB); tests/test_fxlms_design.py.  The seed reports ~30 dB.

Library use: numpy (arrays), python-control (``control.ss`` for the discrete FIR and the
plant's poles), scipy via :func:`fxlms.discretize`; the tuning, FIR realisation and
convergence measure are our code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control
import numpy as np

from avis_design.adaptive import fxlms
from avis_design.closed_loop import pole_summary
from avis_design.controller import Controller, Signal
from avis_design.designs.base import DesignResult, register
from derivations.designs.cubic_hexapod import TONE_HZ, _plant, fxlms_scenario
from avis_design.rigs import Rig

# Tuning at fs = 2 kHz (n_v scales with fs to keep the model's length in seconds).
# "small" (1-2 channels), "mimo" (> 2 channels): measured over noise seeds, see the module doc.
TUNING = {
    "small": dict(n_w=8, n_v=128, mu_w=0.003, mu_v=0.1, aux_std=0.1, n_h=2, mu_h=0.01, control_on_s=1.5),
    "mimo": dict(n_w=8, n_v=128, mu_w=0.01, mu_v=0.1, aux_std=0.1, n_h=2, mu_h=0.01, control_on_s=6.0),
}
DEFAULT_DURATION_S = {"small": 14.0, "mimo": 30.0}  # the mass step is half-way
REFERENCE = Signal("u_ref", "1", "tone reference: unit-amplitude function-generator signal driving the shaker")


def parse_channels(channels) -> tuple[int, ...]:
    """``int`` n -> legs 0..n-1; a sequence -> those leg indices (0-based, unique, in 0..5)."""
    if isinstance(channels, bool):
        raise ValueError(f"fxlms: channels must be an int 1..6 or a tuple of leg indices 0..5, got {channels!r}")
    if isinstance(channels, (int, np.integer)):
        if not 1 <= int(channels) <= 6:
            raise ValueError(f"fxlms: channels must be 1..6 when given as a count, got {channels}")
        return tuple(range(int(channels)))
    try:
        ch = tuple(channels)
    except TypeError:
        raise ValueError(f"fxlms: channels must be an int 1..6 or a tuple of leg indices 0..5, got {channels!r}") from None
    if not ch or any(isinstance(c, bool) or not isinstance(c, (int, np.integer)) or not 0 <= c <= 5 for c in ch):
        raise ValueError(f"fxlms: channels must be leg indices 0..5, got {channels!r}")
    if len(set(ch)) != len(ch):
        raise ValueError(f"fxlms: channels has repeated legs: {channels!r}")
    return tuple(int(c) for c in ch)


def fir_statespace(W: np.ndarray, dt: float, inputs, outputs, name: str = "fxlms_fir") -> control.StateSpace:
    """Discrete state space of the FIR bank f = W^T U (W: n_act x n_ref x n_w), own code.

    States per reference r: u_r(k-1) .. u_r(k-n_w+1); f(k) = D u(k) + C x(k)."""
    W = np.asarray(W, float)
    M, R, N = W.shape
    D = W[:, :, 0]
    if N == 1:
        return control.ss(np.zeros((0, 0)), np.zeros((0, R)), np.zeros((M, 0)), D, dt,
                          inputs=list(inputs), outputs=list(outputs), name=name)
    n = N - 1
    A = np.zeros((R * n, R * n))
    B = np.zeros((R * n, R))
    C = np.zeros((M, R * n))
    for r in range(R):
        s = r * n
        A[s + 1: s + n, s: s + n - 1] = np.eye(n - 1)  # shift the delay line
        B[s, r] = 1.0
        C[:, s: s + n] = W[:, r, 1:]
    return control.ss(A, B, C, D, dt, inputs=list(inputs), outputs=list(outputs), name=name)


def convergence_samples(res: fxlms.SimulationResult, f_hz: float, control_on: int, stop: int,
                        target_db: float, before: tuple[float, float], window_s: float = 0.1) -> int | None:
    """Samples from ``control_on`` to the end of the first window (length ``window_s``, hop
    1/10 of it) in [control_on, stop) whose tone attenuation (channel norm, quiet error)
    reaches ``target_db``; None if none does.  Lock-in by cumulative sums (own code)."""
    a0 = np.linalg.norm(res.tone_amplitude(f_hz, *before))
    x = res.e_quiet
    L = max(int(round(window_s * res.fs)), 1)
    ph = np.exp(-2j * np.pi * f_hz / res.fs * np.arange(x.shape[0]))
    cs = np.vstack([np.zeros((1, x.shape[1])), np.cumsum(ph[:, None] * x, axis=0)])
    hop = max(L // 10, 1)
    for start in range(control_on, stop - L + 1, hop):
        amp = np.abs(2 * (cs[start + L] - cs[start]) / L)
        if 20 * np.log10(a0 / max(np.linalg.norm(amp), 1e-300)) >= target_db:
            return start + L - control_on
    return None


def _check_number(name: str, value, lo: float, hi: float = math.inf, lo_open: bool = True) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"fxlms: {name} must be a number, got {value!r}") from None
    if not math.isfinite(v) or v < lo or (lo_open and v == lo) or v > hi:
        raise ValueError(f"fxlms: {name} must be in {'(' if lo_open else '['}{lo:g}, {hi:g}], got {value!r}")
    return v


@dataclass(frozen=True)
class FxLMSRun:
    """One adaptation run: the scenario, the simulation record (with the final filter) and figures."""

    scenario: object
    result: fxlms.SimulationResult
    figures: dict

    @property
    def filter(self) -> fxlms.FxLMS:
        return self.result.controller


def adapt(rig: Rig, *, channels=(0, 1), fs_hz: float = 2000.0, duration_s: float | None = None,
          mass_step: float | None = 0.2, seed: int = 1, track_every: int | None = None, **tuning) -> FxLMSRun:
    """Validate the options, build the scenario, run the adaptation and measure it (see the module doc).

    ``track_every``: record V at the tone every that many samples (for plots), or None."""
    ch = parse_channels(channels)
    fs = _check_number("fs_hz", fs_hz, 4 * TONE_HZ, 1e6, lo_open=False)
    small = len(ch) <= 2
    base = dict(TUNING["small" if small else "mimo"])
    unknown = sorted(set(tuning) - set(base))
    if unknown:
        raise ValueError(f"fxlms: unknown option(s) {unknown}; tuning options are {sorted(base)}")
    n_v_given = "n_v" in tuning
    base.update(tuning)
    if not n_v_given:
        base["n_v"] = max(int(round(base["n_v"] * fs / 2000.0)), 1)
    default_duration = DEFAULT_DURATION_S["small" if small else "mimo"]
    duration = _check_number("duration_s", duration_s if duration_s is not None else default_duration, 0.0, 3600.0)
    control_on_s = _check_number("control_on_s", base.pop("control_on_s"), 0.0, duration, lo_open=False)
    if mass_step is not None:
        mass_step = _check_number("mass_step", mass_step, -0.9, 10.0)
    step_s = duration / 2
    if mass_step is not None and not control_on_s + 1.0 <= step_s <= duration - 1.0:
        raise ValueError(f"fxlms: duration_s = {duration:g} s too short: the mass step at {step_s:g} s needs at least "
                         f"1 s of control before it (control on at {control_on_s:g} s) and 1 s after it")
    if mass_step is None and duration < control_on_s + 1.0:
        raise ValueError(f"fxlms: duration_s = {duration:g} s must exceed control_on_s + 1 s = {control_on_s + 1:g} s")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise ValueError(f"fxlms: seed must be an int, got {seed!r}")

    sc = fxlms_scenario(rig, fs=fs, duration_s=duration, channels=ch, mass_step=mass_step,
                        step_s=step_s if mass_step is not None else None, control_on_s=control_on_s, seed=int(seed))
    fx = fxlms.FxLMS(1, len(ch), len(ch), seed=int(seed) + 1, **base)
    res = fxlms.simulate(sc.plants, fx, sc.reference, sc.disturbance, control_on=sc.control_on,
                         track_hz=TONE_HZ if track_every else None, track_every=int(track_every or 1))

    n = sc.reference.shape[0]
    before, pre, post = _windows(sc, n, fs, control_on_s)
    att = res.attenuation_db(TONE_HZ, before, pre)
    a0 = res.tone_amplitude(TONE_HZ, *before)
    figures = {
        "tone_hz": TONE_HZ,
        "channels": [int(c) for c in ch],
        "attenuation_db": att,
        "attenuation_per_channel_db": (20 * np.log10(a0 / res.tone_amplitude(TONE_HZ, *pre))).tolist(),
        "attenuation_raw_db": res.attenuation_db(TONE_HZ, before, pre, quiet=False),
        "samples_to_converge": convergence_samples(res, TONE_HZ, sc.control_on,
                                                   sc.step_sample if sc.step_sample is not None else n, att - 3.0, before),
        "n_w": fx.n_w, "n_v": fx.n_v, "n_h": fx.n_h,
        "mu_w": fx.mu_w, "mu_v": fx.mu_v, "mu_h": fx.mu_h, "aux_std_N": fx.aux_std,
        "fs_hz": fs, "duration_s": duration, "control_on_s": control_on_s, "mass_step": mass_step,
    }
    if mass_step is not None:
        figures["attenuation_after_step_db"] = res.attenuation_db(TONE_HZ, before, post)
        figures["attenuation_after_step_per_channel_db"] = (
            20 * np.log10(a0 / res.tone_amplitude(TONE_HZ, *post))).tolist()
        figures["attenuation_after_step_raw_db"] = res.attenuation_db(TONE_HZ, before, post, quiet=False)
    return FxLMSRun(sc, res, figures)


def _windows(sc, n: int, fs: float, control_on_s: float) -> tuple[tuple[float, float], ...]:
    """The measurement windows (s): uncontrolled (all before control), converged (the last
    second before the mass step, or of the record) and after the step (the last second)."""
    end_pre = (sc.step_sample if sc.step_sample is not None else n) / fs
    return (0.0, control_on_s), (end_pre - 1.0, end_pre), (n / fs - 1.0, n / fs)


@register("cubic-hexapod", "fxlms")
def hexapod_fxlms(rig: Rig, *, channels=(0, 1), fs_hz: float = 2000.0, duration_s: float | None = None,
                  mass_step: float | None = 0.2, seed: int = 1, **tuning) -> DesignResult:
    """Adapt FxLMS on the seed 004 section V scenario and return the converged W as a discrete FIR.

    ``channels``: leg indices (0-based) or a count (``6`` = all legs); ``fs_hz``: loop rate (Hz);
    ``duration_s``: simulated record (default :data:`DEFAULT_DURATION_S`), the mass step
    (``mass_step``, relative, None for none) half-way; ``seed``: the disturbance noise (the
    probe noise uses seed + 1).  ``tuning`` overrides entries of :data:`TUNING`
    (n_w, n_v, mu_w, mu_v, aux_std, n_h, mu_h, control_on_s).
    """
    run = adapt(rig, channels=channels, fs_hz=fs_hz, duration_s=duration_s, mass_step=mass_step, seed=seed, **tuning)
    fx, figures, fs = run.filter, run.figures, run.figures["fs_hz"]
    model, plant = _plant(rig)
    legs = [model.inputs[c] for c in figures["channels"]]
    outs = tuple(Signal(u, "N", f"axial force command of leg {u[-1]}") for u in legs)
    errs = [f"a_top_{c + 1}" for c in figures["channels"]]
    sys = fir_statespace(fx.W, 1.0 / fs, [REFERENCE.name], [s.name for s in outs])
    adaptation = {**fx.state_dict(), "kind": "fxlms", "fs_hz": fs, "reference_names": [REFERENCE.name],
                  "error_names": errs, "error_units": ["m/s^2"] * len(errs), "actuator_names": legs}
    ctrl = Controller(sys, "fxlms", rig.id, (REFERENCE,), outs, dict(figures), adaptation)
    summary = pole_summary(plant)
    return DesignResult(rig.id, ctrl, summary, summary, dict(figures), {"design": error_spectra(run)})


def error_spectra(run: FxLMSRun, segment_s: float = 0.5) -> dict:
    """Design-figure panels: the error PSD (summed over the channels, without the probe's own
    response) with control off, converged before the mass step and at the end, Welch with
    ``segment_s`` segments (Hann) over the same 1 s windows the attenuation figures use."""
    import scipy.signal

    from avis_design.design_figures import design_panels

    f, res, fs = run.figures, run.result, run.figures["fs_hz"]
    e = res.e_quiet
    before, pre, post = _windows(run.scenario, e.shape[0], fs, f["control_on_s"])
    windows = {"control off": (max(before[0], before[1] - 1.0), before[1]), "converged (before the step)": pre}
    if f.get("mass_step") is not None:
        windows["after the mass step"] = post
    series, freq = {}, None
    for label, (a, b) in windows.items():
        seg = e[int(round(a * fs)):int(round(b * fs))]
        freq, S = scipy.signal.welch(seg, fs=fs, nperseg=min(int(segment_s * fs), seg.shape[0]), axis=0)
        series[label] = S.sum(axis=1)
    keep = freq > 0
    return design_panels(f"tone {f['tone_hz']:g} Hz: {f['attenuation_db']:.1f} dB before, "
                         f"{f.get('attenuation_after_step_db', float('nan')):.1f} dB after the step",
                         [{"f_hz": freq[keep], "ylabel": "error PSD, sum over channels [(m/s^2)^2/Hz]",
                           "title": f"channels {[c + 1 for c in f['channels']]}", "dashed": ["control off"],
                           "series": {k: v[keep] for k, v in series.items()}}])
