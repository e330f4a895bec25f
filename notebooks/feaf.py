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
# # stage-on-avis: filtered-error adaptive feedforward (seed 000, eqs. 18-28)
#
# The stage reference (cubic point-to-point, +-1 mm, 0.2 s period) and the floor
# (shaker-driven, 5-200 Hz) disturb the payload.  The feedforward of eqs. (10), (11),
# (14) cancels both on the *model*; the real rig here has an AVIS actuator constant 10 %
# low and a stage 5 % heavier.  FeAF adapts the AVIS weights (eq. 22) and the stage
# weights (eq. 26) simultaneously, on the filtered errors through the inverse process
# sensitivities (eqs. 24, 28).  Everything runs in discrete time (5 kHz).
#
# Environment: ``AVIS_NOTEBOOK_OUT`` (output folder), ``AVIS_FEAF_DURATION_S`` (simulated
# adaptation time per phase, default 10 s).

# %%
import os
from pathlib import Path

import matplotlib

matplotlib.use(os.environ.get("MPLBACKEND", "Agg"))
import matplotlib.pyplot as plt
import numpy as np

from avis_design import rigs
from avis_design.adaptive import feaf

OUT = Path(os.environ.get("AVIS_NOTEBOOK_OUT", "out/notebook"))
OUT.mkdir(parents=True, exist_ok=True)
DURATION = float(os.environ.get("AVIS_FEAF_DURATION_S", "10"))

# %% [markdown]
# ## Fixed floor feedforward first: eq. (10) with weak integrators (17) and the actuator pole (29-30)
#
# The model-based floor feedforward (``design stage-on-avis --controller floor-ff``) next to
# the skyhook: the floor -> payload transmissibility of theta for several weak-integrator
# corners (the residual is ~ 2 w_wi / omega of the floor force), and with voltage-driven
# actuators (200 Hz pole) with and without the inverse actuator dynamics of eq. (30).

# %%
from avis_design.controllers.floor_feedforward import ActuatorModel, floor_transmissibility

rig = rigs.load("stage-on-avis")
model = rig.derive("kane")
f_tr = np.logspace(-0.5, 2.5, 300)
pair = ("theta0", "theta")
fig, axes = plt.subplots(1, 2, figsize=(11, 4))
T_ref = floor_transmissibility(model, f_tr, weak_integrator_hz=None)
for ax in axes:
    ax.loglog(f_tr, T_ref["passive"][pair], "k--", lw=1, label="passive")
    ax.loglog(f_tr, T_ref["skyhook"][pair], "k-", lw=1, label="skyhook")
for wi in (0.3, 0.1, 0.03, 0.01):
    T_wi = floor_transmissibility(model, f_tr, weak_integrator_hz=wi)
    axes[0].loglog(f_tr, T_wi["skyhook+ff"][pair], label=f"+ floor ff, corner {wi:g} Hz")
act = ActuatorModel(k_m=1.0, pole_hz=200.0)
for inv, style in ((True, "-"), (False, ":")):
    T_a = floor_transmissibility(model, f_tr, weak_integrator_hz=0.03, actuator=act, invert_actuator=inv)
    axes[1].loglog(f_tr, T_a["skyhook+ff"][pair], style,
                   label=f"+ floor ff, 200 Hz actuator pole {'inverted (eq. 30)' if inv else 'not inverted'}")
for ax, title in zip(axes, ("weak-integrator corner (eq. 17)", "actuator pole (eqs. 29-30)")):
    ax.set_xlabel("f [Hz]")
    ax.set_ylabel("|theta'' / theta0''| [-]")
    ax.set_title(title)
    ax.legend(fontsize=7)
fig.tight_layout()
fig.savefig(OUT / "feaf_floor_transmissibility.png", dpi=110)
band_tr = (f_tr > 10) & (f_tr < 100)
print("median skyhook / (skyhook + floor ff) over 10-100 Hz, corner 0.03 Hz:",
      np.median(T_ref["skyhook"][pair][band_tr] / floor_transmissibility(model, f_tr, weak_integrator_hz=0.03)["skyhook+ff"][pair][band_tr]))

# %% [markdown]
# ## Set-up from the model: basis functions and S^-1

# %%
setup = feaf.build_setup(rig, fs_hz=5000.0)
print("AVIS basis Psi(k):", setup.basis_names)
print("stage basis Psi_a(k):", setup.stage_basis_names)
print("initial AVIS weights (model):\n", np.array2string(setup.W0, precision=4))
print("initial stage weights [m_a, d_a, k_a]:", setup.wa0)
print("S^-1 spectral radii:", feaf.spectral_radius(setup.Gi_inv), feaf.spectral_radius(setup.Ga_inv))

# %% [markdown]
# ## Adaptation: NLMS (mu = 0.02), both laws at once, in two records
#
# The second record continues from the first and its weights are averaged over its second
# half.  A smaller step in the second record (a "fine phase") would converge further to
# FeAF's stationary point, which is *worse* on the measured output (module docstring).

# %%
run1 = feaf.adapt(setup, duration_s=DURATION, law="nlms", mu=0.02, seed=0)
run2 = feaf.adapt(setup, duration_s=DURATION, law="nlms", mu=0.02, seed=1,
                  W0=run1.W_final, wa0=run1.wa_final, average_s=min(DURATION / 2, 5.0))
W, wa = run2.W_converged, run2.wa_converged
m_a = setup.model.values["m_a"]
print("stage weights:", wa, " (true m_a = %.4f kg)" % (1.05 * m_a))
print("F_x r'' weight: %.5f (true %.5f)" % (W[0, 6], 1.05 * m_a / 0.9))
assert not run1.diverged and not run2.diverged
assert abs(wa[0] / (1.05 * m_a) - 1) < 0.02

# %% [markdown]
# ## Weight convergence

# %%
fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
t = np.concatenate([run1.t_history, DURATION + run2.t_history])
Wh = np.concatenate([run1.W_history, run2.W_history])
wah = np.concatenate([run1.wa_history, run2.wa_history])
axes[0].plot(t, wah[:, 0] / (1.05 * m_a), label="m_a / true")
axes[0].plot(t, Wh[:, 0, 6] / (1.05 * m_a / 0.9), label="F_x: r'' / true")
axes[0].plot(t, Wh[:, 2, 6] / (1.05 * m_a * setup.model.values["h_a"] / 0.9), label="M: r'' / true")
axes[0].set_ylabel("normalised weight")
axes[0].legend()
axes[1].plot(t, Wh[:, 1, 4] / (setup.W0[1, 4] / 0.9), label="F_z: z0 / true")
axes[1].plot(t, Wh[:, 0, 3] / (setup.W0[0, 3] / 0.9), label="F_x: x0 / true")
axes[1].set_ylabel("floor weights")
axes[1].legend()
th = np.concatenate([run1.outputs["theta_ddot_true"], run2.outputs["theta_ddot_true"]])
axes[2].semilogy(t, np.abs(th) + 1e-12)
axes[2].set_ylabel("|theta''| [rad/s^2]")
axes[2].set_xlabel("t [s]")
fig.tight_layout()
fig.savefig(OUT / "feaf_weights.png", dpi=110)

# %% [markdown]
# ## Harmonic attenuation of theta'' (seed Table 1)
#
# Exact steady state of the frozen loop (no noise): passive = AVIS controllers off, stage
# feedforward converged; active = skyhook + converged FeAF.

# %%
ev = feaf.evaluate(setup, W, wa)
ev0 = feaf.evaluate(setup, setup.W0, setup.wa0)
text = ("converged FeAF\n" + ev.table() + "\n\nmodel weights (no adaptation)\n" + ev0.table()
        + f"\n\nstage error (reference only): rms {ev.stage_error_rms_m:.3g} m, peak {ev.stage_error_peak_m:.3g} m")
print(text)
assert np.all(ev.attenuation > ev0.attenuation)

# %% [markdown]
# ## PSD of the payload acceleration (seed Fig. 8 style)

# %%
spec = feaf.noisy_spectra(setup, W, wa, duration_s=max(4.0, DURATION / 2), seed=7)
# the independent reference: frozen weights that minimise the true payload accelerations
W_ls, wa_ls = feaf.least_squares_weights(setup, duration_s=max(4.0, DURATION / 2), seed=3)
spec_ls = feaf.noisy_spectra(setup, W_ls, wa_ls, duration_s=max(4.0, DURATION / 2), seed=7)
f = spec["f_hz"]
fig, axes = plt.subplots(1, 2, figsize=(11, 4))
for ax, key, floor_key, unit in ((axes[0], "z1_ddot", "z0_ddot", "m/s^2"), (axes[1], "theta_ddot", "theta0_ddot", "rad/s^2")):
    ax.loglog(f[1:], spec["floor"][floor_key][1:], label="floor $S_{a_0a_0}$", color="0.6")
    ax.loglog(f[1:], spec["passive"][key][1:], label="passive")
    ax.loglog(f[1:], spec["active"][key][1:], label="active (FeAF converged)")
    ax.loglog(f[1:], spec_ls["active"][key][1:], lw=0.8, label="active, least-squares weights")
    ax.loglog(f[1:], spec["noise_only"][key][1:], "--", label="output noise")
    ax.set_xlim(1, 1000)
    ax.set_ylim(bottom=0.1 * np.min(spec["noise_only"][key][1:]))
    ax.set_xlabel("f [Hz]")
    ax.set_ylabel(f"PSD [({unit})^2/Hz]")
    ax.set_title(key)
    ax.legend(fontsize=8)
fig.tight_layout()
fig.savefig(OUT / "feaf_psd.png", dpi=110)

# %% [markdown]
# ## Seed Table 1, measured the seed's way
#
# Table 1 is "the attenuation of the peak height" in the PSDs of Fig. 8: a power ratio of
# the noisy record, at the stated resolution.  Next to it the exact amplitude ratio of the
# frozen loop (noise-free) and its square.  Over 10-100 Hz the FeAF result sits above the
# output noise (seed: "almost equal to the output noise after 10 Hz"); the least-squares
# weights show what this basis can do on the output: FeAF minimises the force-level
# filtered error, which weighs the suspension band less (see the module docstring).

# %%
t1 = feaf.table1(ev, spec)
over = {"FeAF": spec["over_output_noise"], "least squares": spec_ls["over_output_noise"]}
t1 += "\n\nmedian active / output-noise PSD of theta'' over 10-100 Hz: " + ", ".join(f"{k} {v:.3g}" for k, v in over.items())
print(t1)
(OUT / "feaf_attenuation.txt").write_text(text + "\n\nseed Table 1 measure\n" + t1 + "\n")
print("measured harmonics (synchronous average) passive:", spec["passive"]["harmonics"])
print("measured harmonics active:", spec["active"]["harmonics"], "estimate floor:", spec["active"]["harmonic_floor"])
print("stage error with noise: rms %.3g m, peak %.3g m" % (spec["active"]["stage_error_rms_m"],
                                                           spec["active"]["stage_error_peak_m"]))

# %% [markdown]
# ## The weak-integrator corner: accuracy against drift (eq. 17)
#
# A lower weak-integrator corner makes the floor basis exact further down and brings the
# active PSD to the output noise; the price is drift: the weakly integrated floor-sensor
# noise, which the payload follows quasi-statically.  The error corner (5 Hz) keeps that
# drift out of the adaptation's gradient.

# %%
rows = ["  weak integrator [Hz]   theta'' / output noise (10-100 Hz)   x0_hat drift [m]   theta0_hat drift [rad]"]
for wi in (0.1, 0.03, 0.01):
    s_wi = feaf.build_setup(rig, fs_hz=5000.0, weak_integrator_hz=wi)
    r_wi = feaf.adapt(s_wi, duration_s=DURATION, mu=0.02, seed=0, average_s=DURATION / 2)
    sp_wi = feaf.noisy_spectra(s_wi, r_wi.W_converged, r_wi.wa_converged, duration_s=max(4.0, DURATION / 2), seed=7)
    ratio = sp_wi["over_output_noise"]
    d = feaf.weak_integrator_drift(s_wi)
    rows.append(f"  {wi:20g}   {ratio:36.3g}   {d['x0']['position']:16.3g}   {d['theta0']['position']:22.3g}")
corner_table = "\n".join(rows)
print(corner_table)
with open(OUT / "feaf_attenuation.txt", "a") as fh:
    fh.write("\nweak-integrator corner trade-off\n" + corner_table + "\n")

# %% [markdown]
# ## What limits the attenuation: the zero-order hold
#
# Without noise the adaptation converges to what a sampled feedforward can do. The force is
# held constant over each sample while the reaction force m r''(t) is continuous, a residual
# that no weight removes. So the 25 and 35 Hz ceilings rise with the sample rate (measured:
# about fs^1.5). The simple hold estimate 24 / (omega T)^2 (dotted) gives their order of
# magnitude, not their slope.

# %%
from avis_design.adaptive.feaf import Noise

rates = (2500.0, 5000.0, 10000.0)
ceiling = []
for fs in rates:
    s_fs = feaf.build_setup(rig, fs_hz=fs)
    r_fs = feaf.adapt(s_fs, duration_s=6.0, mu=0.02, seed=0, noise=Noise().scaled(0.0, 0.0))
    ceiling.append(feaf.evaluate(s_fs, r_fs.W_converged, r_fs.wa_converged).attenuation)
ceiling = np.array(ceiling)
fig, ax = plt.subplots(figsize=(6.5, 4))
for j, fh in enumerate(ev.harmonics_hz):
    if fh < 20:  # 5 and 15 Hz are limited by convergence, far above the hold residual
        continue
    ax.loglog(rates, ceiling[:, j], "o-", label=f"{fh:g} Hz, noiseless")
    wT = 2 * np.pi * fh / np.array(rates)
    ax.loglog(rates, 24 / wT**2, ":", color=ax.lines[-1].get_color())
ax.set_xlabel("sample rate [Hz]")
ax.set_ylabel("attenuation of theta'' [-]")
ax.set_title("noiseless ceiling (dotted: 24 / (omega T)^2)")
ax.legend(fontsize=8)
fig.tight_layout()
fig.savefig(OUT / "feaf_hold_ceiling.png", dpi=110)
print("noiseless attenuation per rate (rows) and harmonic (columns):\n", np.array2string(ceiling, precision=3))
assert np.all(ceiling[-1, 2:] > ceiling[0, 2:])  # higher rate, higher ceiling at 25 and 35 Hz
