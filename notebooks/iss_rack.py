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
# # iss-rack: a space-station rack on a parallel mechanism (seed 002)
#
# The science platform hangs on the cabin through 8 lever/slider voice-coil actuators:
# 17 bodies, 48 joint coordinates, 42 closure constraints, 6 independent coordinates.
# We derive the linear model twice (Kane with dependent coordinates, eliminated at rest;
# linearise-first from the body Jacobians and the hinge potential), look at the modes and
# the frequency responses, check controllability/observability (eqs. 65-66), and design
# the seed's two controllers: decoupled double-loop PID (eq. 67) and H-infinity state
# feedback (eqs. 68-75).

# %%
import os
from pathlib import Path

import matplotlib

matplotlib.use(os.environ.get("MPLBACKEND", "Agg"))
import control
import matplotlib.pyplot as plt
import numpy as np
import sympy as sp

from avis_design import rigs
from avis_design.analysis import controllability, observability
from avis_design.closed_loop import close_loop
from derivations.designs import iss_rack as designs
from derivations import iss_rack

OUT = Path(os.environ.get("AVIS_NOTEBOOK_OUT", "out/notebook"))
OUT.mkdir(parents=True, exist_ok=True)

# %% [markdown]
# ## Derivation: Kane (dependent coordinates) == linearise first

# %%
rig = rigs.load("iss-rack")
kane, newton = rig.derive("kane"), rig.derive("newton")
for key in ("M", "D", "K", "B"):
    assert (getattr(kane, key) - getattr(newton, key)).applyfunc(sp.cancel).is_zero_matrix, key
print("Kane == linearise-first for M, D, K, B; Grubler mobility:", iss_rack.grubler())
kane.K[0, 0]

# %% [markdown]
# Corrections to the print (each documented in the derivation):

# %%
for c in iss_rack.CORRECTIONS:
    print(f"{c.where}: {c.used}")

# %% [markdown]
# ## Modes and mode shapes

# %%
modes = kane.modes()
print("natural frequencies [Hz]:", np.round(modes.frequencies_hz, 4))
print("modal damping ratios:    ", np.round(modes.damping_ratios, 3))
fig, ax = plt.subplots(figsize=(8, 4))
shapes = modes.shapes / np.max(np.abs(modes.shapes), axis=0)
width = 0.13
for k in range(6):
    ax.bar(np.arange(6) + (k - 2.5) * width, shapes[:, k], width, label=f"{modes.frequencies_hz[k]:.3f} Hz")
ax.set_xticks(range(6), kane.coordinates)
ax.set_ylabel("normalised mode shape")
ax.legend(fontsize=7)
fig.savefig(OUT / "modes.png", dpi=100)

# %% [markdown]
# ## Frequency responses: disturbance force/torque -> platform pose (compliance)

# %%
plant = designs.full_plant(kane)
f = np.logspace(-3, 1, 400)
resp = plant.frequency_response(2 * np.pi * f).complex
fig, ax = plt.subplots(figsize=(8, 4))
for j, (c, d) in enumerate(zip(kane.coordinates, iss_rack.DISTURBANCES)):
    i_out, i_in = list(plant.output_labels).index(c), list(plant.input_labels).index(d)
    ax.loglog(f, np.abs(resp[i_out, i_in]), label=f"{d} -> {c}")
ax.set_xlabel("f [Hz]")
ax.set_ylabel("|compliance| [m/N, rad/(N m)]")
ax.legend(fontsize=7)
fig.savefig(OUT / "frf.png", dpi=100)

# %% [markdown]
# ## Controllability and observability (eqs. 65-66) with the seed's sensors (pose and acceleration)

# %%
sys_ = kane.to_statespace(outputs=list(iss_rack.MEASUREMENTS), floor=None, inputs=list(iss_rack.ACTUATORS))
ctrb, obsv = controllability(sys_), observability(sys_)
print(ctrb)
print(obsv)
assert ctrb.rank == 12 and obsv.rank == 12

# %% [markdown]
# ## Designs: H-infinity state feedback (seed weights) and decoupled double-loop PID

# %%
hinf = designs.iss_hinf_sf(rig, model=kane)
pid = designs.iss_pid(rig, model=kane)
print(hinf.report())
print(pid.report())
assert hinf.closed_loop.stable and pid.closed_loop.stable

# %% [markdown]
# ## Unit step disturbance (seed Figs. 6-9, 13-16): force d_Fy on the platform, and torque d_Mx

# %%
t = np.linspace(0, 120, 2401)
fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
for ax, (d, c) in zip(axes, (("d_Fy", "y"), ("d_Mx", "phi"))):
    for label, sys_cl in (("open loop", plant), ("PID", close_loop(plant, [pid.controller], exogenous=list(iss_rack.DISTURBANCES))),
                          ("H-inf SF", close_loop(plant, [hinf.controller], exogenous=list(iss_rack.DISTURBANCES)))):
        siso = sys_cl[list(sys_cl.output_labels).index(c), list(sys_cl.input_labels).index(d)]
        ax.plot(t, np.squeeze(control.step_response(siso, T=t).outputs), label=label)
    ax.set_ylabel(f"{c} per unit {d}")
    ax.legend()
axes[-1].set_xlabel("t [s]")
fig.savefig(OUT / "steps.png", dpi=100)
for c in kane.coordinates:
    print(f"{c:6s} peak open {hinf.figures[f'step_peak_{c}_open']:.3e}  PID {pid.figures[f'step_peak_{c}_closed']:.3e}  "
          f"H-inf {hinf.figures[f'step_peak_{c}_closed']:.3e}")
