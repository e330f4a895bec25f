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
# # two-path: interaction between two active structural paths (seed 003)
#
# A source bar on two paths (piezo stack in series with a rubber mount) over a receiver bar
# on compliant base mounts: 6 DOF with complex stiffnesses k (1 + i eta).  We compare the
# natural frequencies with Table 1, compute the insertion loss L2 of the phase-matched
# control forces (Fig. 5), the transitional values of Sec. 6, and the 400 Hz experiment of
# Sec. 7 (Table 3) in the time domain with the viscous equivalent of eq. (6).

# %%
import os
from pathlib import Path

import matplotlib

matplotlib.use(os.environ.get("MPLBACKEND", "Agg"))
import matplotlib.pyplot as plt
import numpy as np
from scipy.signal import find_peaks

from avis_design import rigs
from avis_design.mechanics.model import assert_symbolically_equal
from derivations import two_path
from derivations import two_path_analysis as tp
from derivations import two_path_paths as paths

OUT = Path(os.environ.get("AVIS_NOTEBOOK_OUT", "out/notebook"))
OUT.mkdir(parents=True, exist_ok=True)

# %% [markdown]
# ## Model: Kane == Newton, and Table 1

# %%
rig, sym_rig = rigs.load("two-path"), rigs.load("two-path-symmetric")
assert_symbolically_equal(rig.derive("kane"), rig.derive("newton"))
model, sym_model = rig.derive("newton"), sym_rig.derive("newton")
f_model = model.modes().frequencies_hz
f_sym = sym_model.modes().frequencies_hz
print(f"{'mode':>4s} {'model':>8s} {'Table 1':>8s} {'symmetric':>10s} {'Sec. 5':>7s}")
for i in range(6):
    print(f"{i + 1:4d} {f_model[i]:8.1f} {two_path.TABLE1_MODEL_HZ[i]:8.0f} {f_sym[i]:10.1f} "
          f"{two_path.SYMMETRIC_MODEL_HZ[i]:7.0f}")
assert np.allclose(f_model, two_path.TABLE1_MODEL_HZ, rtol=0.01)
assert np.allclose(f_sym, two_path.SYMMETRIC_MODEL_HZ, rtol=0.01)
for c in two_path.TABLE2_CORRECTIONS:
    print(f"Table 2 {c.parameter}: printed {c.printed}, used {c.used}")

# %% [markdown]
# ## Insertion loss L2 (eq. 25), symmetric system, like Fig. 5
#
# 20 to 1000 Hz in 0.1 Hz steps; the phase-matched forces cancel xi_1 (L1 infinite), and
# L2 says what they do to xi_2.

# %%
f = tp.frequency_grid()
il = paths.insertion_loss(sym_rig, f)
L2 = il["L2"]
peaks, _ = find_peaks(L2, prominence=20, height=20)
band = (f > 86) & (f < 119)
valleys = np.flatnonzero(band)[find_peaks(-L2[band], prominence=5)[0]]
print("peaks   [Hz]:", np.round(f[peaks], 1), " L2 =", np.round(L2[peaks], 1), "dB")
print("valleys [Hz]:", np.round(f[valleys], 1), " L2 =", np.round(L2[valleys], 1), "dB")
assert np.all(L2[f < f_sym[0]] > 0) and np.all(L2[f > f_sym[3]] < 0)
assert len(peaks) == 2 and abs(f[peaks[1]] - 280) < 5 and len(valleys) == 2

fig, ax = plt.subplots(figsize=(9, 4))
sel = f <= 500
ax.plot(f[sel], L2[sel], label="L2")
ax.axhline(0, color="k", ls="-.", lw=0.8)
for i, p in enumerate(peaks, 1):
    ax.annotate(f"peak #{i}", (f[p], min(L2[p], 60)), ha="center", va="bottom")
for i, v in enumerate(valleys, 1):
    ax.annotate(f"valley #{i}", (f[v], max(L2[v], -60)), ha="right" if i == 1 else "left", va="top")
for fm in f_sym[:4]:
    ax.axvline(fm, color="0.7", lw=0.6)
ax.set_ylim(-70, 70)
ax.set_xlabel("f [Hz]")
ax.set_ylabel("L2 [dB]")
ax.set_title("Insertion loss L2, symmetric system (seed 003 Fig. 5); grey: modes")
fig.savefig(OUT / "two_path_L2.png", dpi=100)

# %% [markdown]
# ## Control forces (eq. 23, Fig. 9): they diverge at the valleys

# %%
cf = paths.control_forces(sym_rig, f[sel])
fig, ax = plt.subplots(figsize=(9, 3.5))
ax.plot(f[sel], cf["F3"], label="F3")
ax.plot(f[sel], cf["F4"], label="F4")
ax.axhline(0, color="k", ls="-.", lw=0.8)
ax.set_ylim(-20, 20)
ax.set_xlabel("f [Hz]")
ax.set_ylabel("F / W")
ax.legend()
fig.savefig(OUT / "two_path_forces.png", dpi=100)

# %% [markdown]
# ## Transitional values (Sec. 6)

# %%
transitions = {}
print(f"{'feature':24s} {'value':>8s} {'seed':>7s} {'f [Hz]':>8s} {'seed':>7s}")
for name, feat in paths.FEATURES.items():
    t = paths.transitional_value(sym_rig, name)
    transitions[name] = t
    print(f"{name:24s} {t.value:8.4f} {feat.seed_value:7.4f} {t.f_hz:8.2f} {feat.seed_f_hz:7.2f}")
    assert abs(t.value / feat.seed_value - 1) < 0.02 and abs(t.f_hz / feat.seed_f_hz - 1) < 0.02

# Fig. 10 style: L2 just below and above each transitional value
cases = [("valleys", "eta", (85, 125)), ("first_peak", "eta", (150, 260)),
         ("first_peak_moment_arm", "d", (150, 200)), ("second_peak", "eta", (250, 330))]
fig, axes = plt.subplots(2, 2, figsize=(11, 6))
for ax, (name, kind, (lo, hi)) in zip(axes.ravel(), cases):
    t = transitions[name]
    ff = np.arange(lo, hi, 0.1)
    for delta, style in ((-0.01, "-"), (0.01, "--")):
        value = t.value * (1 + delta)
        ov = {"d": value * sym_rig.values["l_s1"]} if kind == "d" else {"eta_m3": value, "eta_m4": value}
        ax.plot(ff, paths.insertion_loss(sym_rig, ff, **ov)["L2"], style, label=f"{kind} = {value:.3f}")
    ax.axhline(0, color="k", ls="-.", lw=0.8)
    ax.set_title(f"{name}: transition {t.value:.4f} at {t.f_hz:.1f} Hz", fontsize=9)
    ax.set_ylim(-60, 60)
    ax.legend(fontsize=7)
fig.tight_layout()
fig.savefig(OUT / "two_path_transitions.png", dpi=100)

# %% [markdown]
# ## 400 Hz in the time domain with the viscous equivalent (eq. 6), Table 3
#
# c = eta k / omega at 400 Hz; w_1 = 27.1 cos(800 pi t) N (Sec. 7), with and without the
# phase-matched forces, from rest.  The frequency-domain L1 is infinite (exact
# cancellation); the seed's 40 dB is the noise floor of its simulation.

# %%
fd, W = 400.0, 27.1
t = np.arange(0.0, 0.5, 1 / 60_000)
before = paths.simulate_viscous(rig, fd, t, paths.harmonic_forces(rig, fd, t, W=W, controlled=False))
after = paths.simulate_viscous(rig, fd, t, paths.harmonic_forces(rig, fd, t, W=W))
X1 = W * paths.frf(rig, [fd], "xi_m1_g1")[0]
err = abs(before.steady_amplitude("xi_m1_g1", fd) / X1 - 1)
L1_t = 20 * np.log10(before.rms("xi_m1_g1") / after.rms("xi_m1_g1"))
L2_t = 20 * np.log10(before.rms("xi_m2_g1") / after.rms("xi_m2_g1"))
L2_f = paths.insertion_loss(rig, [fd])["L2"][0]
print(f"steady state vs complex-stiffness FRF: relative error {err:.1e}")
print(f"Table 3 (predicted L1 40, L2 -6 dB): time domain L1 = {L1_t:.0f} dB, L2 = {L2_t:.2f} dB; "
      f"frequency domain L2 = {L2_f:.2f} dB")
assert err < 1e-3 and abs(L2_t - L2_f) < 0.05 and abs(L2_f + 6) < 0.5

fig, ax = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
last = t >= t[-1] - 0.01
for a, name, label in ((ax[0], "xi_m1_g1", "xi_1"), (ax[1], "xi_m2_g1", "xi_2")):
    a.plot(t[last] * 1e3, before.y[name][last] * 1e6, label="without control")
    a.plot(t[last] * 1e3, after.y[name][last] * 1e6, label="with control")
    a.set_ylabel(f"{label} [um]")
    a.legend(fontsize=8)
ax[1].set_xlabel("t [ms]")
fig.savefig(OUT / "two_path_400hz.png", dpi=100)
