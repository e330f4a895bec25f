# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # cubic-hexapod: multichannel filtered-x LMS (seed 004, eqs. 4.1-4.18, section V)
#
# The seed's experiment on the model: the shaker's tone at 62.4 Hz (the seed's mode No. 6)
# plus broadband noise enters as base acceleration; the reference is the function-generator
# signal; the top accelerometers along the legs are the errors; the legs' forces cancel.
# Two adaptive FIR filters run at every sample: W (the controller, eq. 4.18, on the
# filtered reference g = V * u, eq. 4.13) and V (the secondary-path model, eq. 4.17,
# identified on line with an auxiliary probe noise -- the correction documented in
# ``avis_design/adaptive/fxlms.py``).  The seed identifies for 500 samples before control;
# half-way through every run the payload mass (and inertia) steps by +20 % ("we
# deliberately changed the system parameters such as mass").
#
# Runs: SISO (leg 1), the seed's two-channel run (legs 1, 2, Fig. 7) and the full 6x6.
# The attenuation is of the error without the probe noise's own response (superposition).
#
# Environment: ``AVIS_NOTEBOOK_OUT`` (output folder), ``AVIS_FXLMS_DURATION_S`` and
# ``AVIS_FXLMS_DURATION_6X6_S`` (simulated record lengths; defaults those of the design).

# %%
import os
from pathlib import Path

import matplotlib

matplotlib.use(os.environ.get("MPLBACKEND", "Agg"))
import matplotlib.pyplot as plt
import numpy as np

from avis_design import rigs
from derivations.designs import cubic_hexapod_fxlms as fxd

OUT = Path(os.environ.get("AVIS_NOTEBOOK_OUT", "out/notebook"))
OUT.mkdir(parents=True, exist_ok=True)
DUR = float(os.environ.get("AVIS_FXLMS_DURATION_S", fxd.DEFAULT_DURATION_S["small"]))
DUR6 = float(os.environ.get("AVIS_FXLMS_DURATION_6X6_S", fxd.DEFAULT_DURATION_S["mimo"]))
TONE = fxd.TONE_HZ
rig = rigs.load("cubic-hexapod")

# %% [markdown]
# ## The three runs
# Tuning (``fxd.TUNING``, reasons and measurements in the docstring of
# ``derivations/designs/cubic_hexapod_fxlms.py``): a two-tap third filter H removes the tone
# from V's error (the tone otherwise distorts V along the direction it excites); the 6x6 run
# identifies V longer (6 s) before control and adapts W three times faster than 2x2 does.

# %%
runs = {
    "SISO (leg 1)": fxd.adapt(rig, channels=(0,), duration_s=DUR, track_every=100),
    "2x2 (legs 1, 2)": fxd.adapt(rig, channels=(0, 1), duration_s=DUR, track_every=100),
    "6x6": fxd.adapt(rig, channels=6, duration_s=DUR6, track_every=100),
}
for name, run in runs.items():
    f = run.figures
    print(f"{name:16s} n_w={f['n_w']} n_v={f['n_v']} n_h={f['n_h']} mu_w={f['mu_w']} mu_v={f['mu_v']} "
          f"aux={f['aux_std_N']} N: {f['attenuation_db']:.1f} dB before the step, "
          f"{f['attenuation_after_step_db']:.1f} dB after, converged in {f['samples_to_converge']} samples")

# %% [markdown]
# ## Error before / after (probe response removed)

# %%
fig, axes = plt.subplots(len(runs), 2, figsize=(11, 2.6 * len(runs)), sharey="row")
for row, (name, run) in zip(axes, runs.items()):
    res, sc = run.result, run.scenario
    t, e = res.t, res.e_quiet
    t_on = sc.control_on / sc.fs
    for ax, (t0, t1), what in ((row[0], (t_on - 15 / TONE, t_on), "uncontrolled (before control on)"),
                                (row[1], (t[-1] - 15 / TONE, t[-1]), "end of the run (after the step)")):
        sel = (t >= t0) & (t <= t1)
        for c in range(min(e.shape[1], 3)):
            ax.plot(t[sel], e[sel, c], lw=0.8, label=f"a_top_{run.figures['channels'][c] + 1}")
        ax.set_title(f"{name}: {what}", fontsize=9)
        ax.set_xlabel("t [s]")
    row[0].set_ylabel("error [m/s^2]")
    row[0].legend(fontsize=7, loc="upper right")
fig.tight_layout()
fig.savefig(OUT / "fxlms_error.png", dpi=100)

fig, axes = plt.subplots(len(runs), 1, figsize=(10, 2.4 * len(runs)))
for ax, (name, run) in zip(axes, runs.items()):
    res, sc = run.result, run.scenario
    ax.plot(res.t, res.e_quiet, lw=0.4)
    ax.axvline(sc.control_on / sc.fs, color="k", ls="--", lw=0.8)
    if sc.step_sample is not None:
        ax.axvline(sc.step_sample / sc.fs, color="r", ls=":", lw=1.0)
    ax.set_title(f"{name}: error without the probe response (control on --, mass step :)", fontsize=9)
    ax.set_ylabel("m/s^2")
axes[-1].set_xlabel("t [s]")
fig.tight_layout()
fig.savefig(OUT / "fxlms_error_history.png", dpi=100)

# %% [markdown]
# ## Convergence: weights W and the secondary-path model V at the tone
# V is compared with the true P2(e^{jw}) of the plant active at that time (it changes at the
# mass step): relative Frobenius error (its floor, ~0.25, is mostly the FIR truncation of
# the lightly damped path: 128 taps = 64 ms), and the smallest real part of the eigenvalues of
# V^H P2 over those of P2^H P2 (positive: W's gradient descends in every direction).

# %%
fig, axes = plt.subplots(1, 3, figsize=(14, 3.6))
for name, run in runs.items():
    res, sc = run.result, run.scenario
    axes[0].semilogy(res.t, np.maximum(res.w_norm, 1e-12), lw=0.9, label=name)
    tk = res.track_k / sc.fs
    rel = np.linalg.norm(res.track_V - res.track_P, axis=(1, 2)) / np.linalg.norm(res.track_P, axis=(1, 2))
    axes[1].plot(tk, rel, lw=0.9, label=name)
    ratio = [np.linalg.eigvals(V.conj().T @ P).real.min() / np.linalg.eigvalsh(P.conj().T @ P).min()
             for V, P in zip(res.track_V, res.track_P)]
    axes[2].plot(tk, ratio, lw=0.9, label=name)
axes[0].set_title("||W|| (N per unit reference)")
axes[1].set_title("|V - P2|_F / |P2|_F at 62.4 Hz")
axes[2].set_title("min Re eig(V^H P2) / min eig(P2^H P2)")
axes[1].set_ylim(0, 2)
axes[2].axhline(0, color="k", lw=0.6)
for ax in axes:
    ax.set_xlabel("t [s]")
    ax.legend(fontsize=7)
fig.tight_layout()
fig.savefig(OUT / "fxlms_convergence.png", dpi=100)

# %% [markdown]
# ## Attenuation per channel at 62.4 Hz
# Seed Fig. 7 (two channels): 0.0641 -> 0.00563 m/s^2 (21 dB) and 0.0645 -> 0.00226 m/s^2
# (29 dB), "about 30 dB".

# %%
rows = []
for name, run in runs.items():
    f = run.figures
    for c, a, b in zip(f["channels"], f["attenuation_per_channel_db"], f["attenuation_after_step_per_channel_db"]):
        rows.append((name, f"a_top_{c + 1}", a, b))
print(f"{'run':16s} {'error':8s} {'before step [dB]':>17s} {'after step [dB]':>16s}")
for r in rows:
    print(f"{r[0]:16s} {r[1]:8s} {r[2]:17.1f} {r[3]:16.1f}")

fig, ax = plt.subplots(figsize=(10, 3.8))
x = np.arange(len(rows))
ax.bar(x - 0.2, [r[2] for r in rows], 0.4, label="before the mass step")
ax.bar(x + 0.2, [r[3] for r in rows], 0.4, label="after the +20 % mass step")
ax.axhline(25, color="k", ls=":", lw=0.8)
ax.set_xticks(x)
ax.set_xticklabels([f"{r[0].split(' ')[0]}\n{r[1]}" for r in rows], fontsize=7)
ax.set_ylabel("attenuation at 62.4 Hz [dB]")
ax.legend(fontsize=8)
fig.tight_layout()
fig.savefig(OUT / "fxlms_attenuation.png", dpi=100)
