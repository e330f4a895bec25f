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
# # stage-on-avis: from physics to a controller (seed 000)
#
# A payload on an active vibration isolation system (AVIS) with an internal motion stage.
# We derive the linear model twice (Kane, Lagrange), compare it with the printed
# eqs. (3)-(8), check controllability and observability, design skyhook damping and the
# stage PID, and show what reaction-force cancellation (eq. 14) does.

# %%
import os
from pathlib import Path

import matplotlib

matplotlib.use(os.environ.get("MPLBACKEND", "Agg"))
import matplotlib.pyplot as plt
import numpy as np
import sympy as sp

from avis_design import rigs
from derivations.designs import stage_on_avis as stage_designs
from avis_design.analysis import controllability, observability
from avis_design.controllers import skyhook
from avis_design.frequency import frequency_curves, plot_curves
from avis_design.mechanics.model import assert_symbolically_equal
from derivations import stage_on_avis

OUT = Path(os.environ.get("AVIS_NOTEBOOK_OUT", "out/notebook"))
OUT.mkdir(parents=True, exist_ok=True)

# %% [markdown]
# ## Derivation: Kane == Lagrange

# %%
rig = rigs.load("stage-on-avis")
kane, newton = rig.derive("kane"), rig.derive("newton")
assert_symbolically_equal(kane, newton)
kane.K

# %% [markdown]
# The print differs from the physics in these entries (each documented in the derivation):

# %%
for c in stage_on_avis.CORRECTIONS:
    print(f"{c.matrix}({c.row},{c.col}): printed {c.printed}  ->  {c.derived}")

# %% [markdown]
# ## Modes, controllability and observability

# %%
modes = kane.modes()
print("natural frequencies [Hz]:", np.round(modes.frequencies_hz, 2))
plant = kane.to_statespace(outputs=list(stage_on_avis.MEASUREMENTS), floor=None)
print(controllability(plant))
print(observability(plant))

# %% [markdown]
# ## Skyhook (zeta ~ 1) and the 120 Hz stage PID

# %%
sky = stage_designs.stage_skyhook(rig)
pid = stage_designs.stage_pid(rig)
print(sky.report())
print(pid.report())
assert sky.closed_loop.stable and pid.closed_loop.stable

# %% [markdown]
# ## Transmissibility and compliance, passive vs active (seed 000 Fig. 1 style)

# %%
f = np.logspace(0, 3, 400)
ctrl = skyhook(kane, axes=("x1", "z1", "theta"), actuators=("F_x", "F_z", "M"))
passive, active = frequency_curves(kane, f), frequency_curves(kane, f, [ctrl])
fig = plot_curves(f, passive, active)
fig.savefig(OUT / "frequency.png", dpi=100)
peak_passive = passive["transmissibility"][("x0", "x1")].max()
peak_active = active["transmissibility"][("x0", "x1")].max()
print(f"peak transmissibility x0 -> x1: passive {peak_passive:.2f}, skyhook {peak_active:.2f}")
assert peak_active < peak_passive

# %% [markdown]
# ## Reaction-force cancellation (eqs. 11 and 14), nominal model

# %%
sim = stage_designs.reaction_force_cancellation(rig)
print(sim.summary())
fig, ax = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
t = sim.reference.t
ax[0].plot(t, sim.reference.r * 1e3)
ax[0].set_ylabel("r [mm]")
ax[1].semilogy(t, np.abs(sim.outputs["theta_ddot"]["off"]) + 1e-16, label="stage feedforward only")
ax[1].semilogy(t, np.abs(sim.outputs["theta_ddot"]["on"]) + 1e-16, label="with cancellation (eq. 14)")
ax[1].set_ylabel("|theta''| [rad/s^2]")
ax[1].set_xlabel("t [s]")
ax[1].legend()
fig.savefig(OUT / "cancellation.png", dpi=100)
assert sim.attenuation("theta_ddot") > 1e4
