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
# # mu-synthesis: uncertainty from FRFs, D-K iteration (seed 001)
#
# Seed 001 designs a 2-DOF (z, theta_x) controller for the TCN-25 by mu-synthesis and
# recommends taking the nominal model and the uncertainty weight from a *set* of FRFs.
# Here we (1) build such a set by perturbing the rig parameters (plus a flexible mode the
# model lacks), (2) cover it with `ucover` (nominal + stable minimum-phase weights that
# bound the deviation at every frequency point), and (3) run the D-K iteration `musyn`
# on the textbook distillation example of Skogestad & Postlethwaite (Sec. 8.12).
# The full TCN-25 design is `avis-design design tcn25 mu` (`derivations/designs/tcn25_mu.py`).

# %%
import os
from pathlib import Path

import matplotlib

matplotlib.use(os.environ.get("MPLBACKEND", "Agg"))
import matplotlib.pyplot as plt
import numpy as np

from avis_design import rigs
from derivations.designs import tcn25_mu
from avis_design.robust.musyn import distillation_rp_plant, musyn
from avis_design.robust.mussv import mussv
from avis_design.robust.uncertainty import freqresp, parametric_lft, check_parametric, ucover
from avis_design.synthesis import lft_lower
from derivations import tcn25 as d

OUT = Path(os.environ.get("AVIS_NOTEBOOK_OUT", "out/notebook"))
OUT.mkdir(parents=True, exist_ok=True)

# %% [markdown]
# ## Parametric uncertainty as an exact LFT
# Isolator-1 vertical stiffness +-20 % and the payload mass +-10 %: the model is affine in
# each, the dependence has rank one in the 2-DOF model, so each is a real scalar block.

# %%
rig = rigs.load("tcn25")
red = d.reduced_model(rig.derive("kane"))
lft = parametric_lft(red, {"k13": 0.2, "m": 0.1}, outputs=["z_dot", "phi_dot"])
w = np.logspace(-1, 3, 80)
err = check_parametric(lft, red, {"k13": 0.7, "m": -1.0}, w, outputs=["z_dot", "phi_dot"])
print(lft.blk, f"LFT vs re-evaluated model: max relative error {err:.2e}")
assert err < 1e-9

# %% [markdown]
# ## FRF set and `ucover`
# Parameter spread -> inverse input-multiplicative weight W1 (dynamic-stiffness
# perturbation); flexible mode -> input-multiplicative weight W2 (deviation of each FRF
# from its own rigid-body model).

# %%
data = tcn25_mu.frf_set(red, n_frf=6)
G0 = tcn25_mu.logical_2dof(red)
cov1 = ucover(data.omega, data.rigid, nominal=G0, kind="inverse_input", weight_order=4)
cov2 = ucover(data.omega, data.measured, nominal=G0, kind="input", weight_order=4, reference=data.rigid)
for c in (cov1, cov2):
    assert np.all(c.weight_magnitude >= c.deviation)
f = data.omega / (2 * np.pi)
fig, ax = plt.subplots(1, 2, figsize=(11, 4))
for i in range(data.rigid.shape[0]):
    ax[0].loglog(f, np.abs(data.measured[i, :, 0, 0]), color="0.7", lw=0.8)
ax[0].loglog(f, np.abs(freqresp(G0, data.omega)[:, 0, 0]), "k", lw=2, label="nominal")
ax[0].set(xlabel="frequency [Hz]", ylabel="|z' / F_z| [m/s/N]", title="FRF set (z)")
ax[0].legend()
ax[1].loglog(f, cov1.deviation, "C0.", ms=3, label="parameter spread (inverse mult.)")
ax[1].loglog(f, cov1.weight_magnitude, "C0", label="|W1|")
ax[1].loglog(f, np.maximum(cov2.deviation, 1e-6), "C1.", ms=3, label="flexible mode (input mult.)")
ax[1].loglog(f, cov2.weight_magnitude, "C1", label="|W2|")
ax[1].set(xlabel="frequency [Hz]", ylabel="relative deviation", title="ucover weights", ylim=(1e-4, 1e2))
ax[1].legend(fontsize=8)
fig.tight_layout()
fig.savefig(OUT / "ucover.png", dpi=120)

# %% [markdown]
# ## D-K iteration on the textbook example
# Iteration 1 is the pure H-infinity design (D = I); the book reports mu ~ 1.18 there and
# ~0.97 after several iterations with 4th-order fits.

# %%
P, blk = distillation_rp_plant()
omega = np.logspace(-3, 2, 16)
res = musyn(P, blk, 2, 2, omega=omega, max_iter=2, fit_order=2, dense_factor=2, verbose=True)
assert res.mu < res.history[0].mu_peak

# %%
from avis_design.synthesis import hinfsyn

K1 = hinfsyn(P, 2, 2).K
wd = res.omega_dense
mu1 = mussv(freqresp(lft_lower(P, K1, 2, 2), wd), blk, method="osborne", compute_lower=False)
fig, ax = plt.subplots(figsize=(6, 4))
ax.semilogx(wd, mu1.upper, label="H-infinity (iteration 1)")
ax.semilogx(wd, res.mu_dense.upper, label=f"D-K result (mu = {res.mu:.3f})")
ax.axhline(1.0, color="k", lw=0.5)
ax.set(xlabel="frequency [rad/s]", ylabel="mu upper bound (RP)", title="distillation column, RP")
ax.legend()
fig.tight_layout()
fig.savefig(OUT / "musyn.png", dpi=120)

# %% [markdown]
# ## tcn25: mu against the decoupling PID and H-infinity designs
#
# Peak transmissibility from floor to payload near the suspension resonance, each design's
# controller alone in the loop (seed 001 reports about 20 dB reduction with mu).

# %%
from avis_design.frequency import compare_designs, frequency_curves

tcn = rigs.load("tcn25")
f_band = np.linspace(1.5, 4.0, 126)
table = compare_designs(tcn, ("pid", "hinf", "mu"), f_band, pairs=[("z0", "z"), ("phi0", "phi")])
for name, row in table.items():
    print(f"{name:8s} " + "  ".join(f"{p[0]}->{p[1]}: {v:6.1f} dB" for p, v in row.items()))

from avis_design import designs as _designs

tcn_model = tcn.derive()
f_wide = np.logspace(-0.5, 1.5, 300)
fig, ax = plt.subplots(figsize=(6, 4))
ax.loglog(f_wide, frequency_curves(tcn_model, f_wide, pairs=[("z0", "z")], compliance=[])["transmissibility"][("z0", "z")],
          "k--", label="passive")
for kind in ("pid", "hinf", "mu"):
    c = _designs.design(tcn, kind).controller
    t = frequency_curves(tcn_model, f_wide, [c], pairs=[("z0", "z")], compliance=[])["transmissibility"][("z0", "z")]
    ax.loglog(f_wide, t, label=kind)
ax.set(xlabel="frequency [Hz]", ylabel="|T| z0 -> z", title="tcn25: transmissibility by design")
ax.legend()
fig.tight_layout()
fig.savefig(OUT / "tcn25_designs.png", dpi=110)

# %% [markdown]
# ## Monte Carlo against the mu guarantee
#
# tcn25 with its H-infinity controller; the motor constant `tau1` (nominal -10 N/V) anywhere
# in [-120, -2] N/V: one real scalar block of an exact LFT (`robust/montecarlo.py`), so mu's
# Delta set *is* the sampled box.  mu certifies stability for `|delta| < 1/mu_upper`; the
# worst-case transmissibility z0 -> z is bounded on the certified ball.  400 uniform samples
# of the same box are evaluated exactly: none inside the certified radius is unstable, and
# none beats the worst-case bound (the sampled worst is printed as a fraction of it).  One
# motor of eight hardly moves the transmissibility (its peak sits at the grid's low end,
# 0.1 Hz), so the samples crowd at the bound; the stability side is where tau1 bites.

# %%
from avis_design import designs as _designs_mc
from avis_design.robust import montecarlo as mc

tcn_hinf = _designs_mc.design(tcn, "hinf").controller
box = {"tau1": (-120.0, -2.0)}
loop = mc.parametric_loop(tcn_model, tcn_hinf, box)
w_mc = np.unique(np.concatenate([[0.0], 2 * np.pi * np.logspace(-1, 2.5, 6),
                                 [wc for _, wc in mc.crossing_frequencies(loop)]]))
mcr = mc.monte_carlo_mu(tcn_model, tcn_hinf, box, 400, loop=loop, omega=w_mc, mu_method="osborne", seed=0)
print(mcr)
assert mcr.consistent
fig_mc = mcr.figures
print(f"sampled worst {fig_mc['sampled_over_guarantee']:.3f} of the guarantee; smallest unstable |delta| "
      f"{fig_mc['sampled_unstable_min_radius']:.4f} vs certified {fig_mc['certified_radius']:.4f}")

fig, ax = plt.subplots(1, 2, figsize=(11, 4))
ball = mcr.covered & (mcr.delta_norm <= mcr.perf_radius)
ax[0].hist(mcr.peak[ball], bins=30, color="0.6", label=f"samples, |delta| <= {mcr.perf_radius:.3f}")
ax[0].axvline(mcr.wcg.peak_upper, color="C3", label="mu: guaranteed worst case (upper)")
ax[0].axvline(mcr.wcg.peak_lower, color="C0", ls="--", label="mu: lower bound (a real delta)")
ax[0].set(xlabel="peak |T| z0 -> z on the grid", ylabel="samples", title="peak transmissibility")
ax[0].legend(fontsize=8)
d1 = mcr.delta[:, 0]
ax[1].plot(d1[mcr.stable], -mcr.spectral_abscissa[mcr.stable], "C2.", ms=4, label="stable")
ax[1].plot(d1[~mcr.stable], -mcr.spectral_abscissa[~mcr.stable], "C3x", ms=4, label="unstable")
for s in (-1, 1):
    ax[1].axvline(s * mcr.certified_radius, color="k", lw=0.8)
ax[1].axhline(0, color="0.5", lw=0.5)
ax[1].set(xlabel="delta (tau1 normalised)", ylabel="stability margin -max Re p [1/s]",
          title="certified |delta| < 1/mu (black)")
ax[1].legend(fontsize=8)
fig.tight_layout()
fig.savefig(OUT / "robust_mc.png", dpi=110)
