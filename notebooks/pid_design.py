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
# # Decoupled PID on tcn25 and relay auto-tuning of cascades
#
# Seed 001 recommends modal decoupling and SISO design; seed 002 uses static decoupling
# (eq. 67) with a double loop per axis.  Seed 004 (page 1) tunes cascade loops by relay
# feedback and reads the loop speed ratio from the ultimate frequencies.  Last, the per-path
# PID on seed 003's two-path rig: stiffness compensation of each stack plus collocated
# damping (`derivations.designs.two_path_pid`).

# %%
import os
from pathlib import Path

import matplotlib

matplotlib.use(os.environ.get("MPLBACKEND", "Agg"))
import control
import matplotlib.pyplot as plt
import numpy as np

from avis_design import margins, rigs
from avis_design.closed_loop import close_loop
from avis_design.controllers import decoupling as dc
from avis_design.controllers import relay
from avis_design.designs import design

OUT = Path(os.environ.get("AVIS_NOTEBOOK_OUT", "out/notebook"))
OUT.mkdir(parents=True, exist_ok=True)

# %% [markdown]
# ## Modal vs static decoupling of the tcn25 model

# %%
rig = rigs.load("tcn25")
model = rig.derive("kane")
num = model.numeric()
modal = dc.modal_decoupling(num.M, num.D, num.K, num.B)
static = dc.static_decoupling(num.M, num.D, num.K, num.B, axes=model.coordinates)
print("modal frequencies [Hz]:", np.round(np.sqrt(modal.wn2) / (2 * np.pi), 3))
print(f"residual coupling: modal {modal.residual_coupling:.3f}, static (eq. 67) {static.residual_coupling:.3f}")

# %% [markdown]
# ## The registered `pid` design: modal skyhook from the geophones, zeta = 0.7

# %%
res = design(rig, "pid", zeta=0.7)
print(res.report())
assert res.closed_loop.stable
P = model.to_statespace(outputs=res.controller.input_names, floor=None)
L = margins.loop_transfer(P, res.controller, at="output")
print("loop-at-a-time disk margins at the geophones:",
      [round(d.alpha, 3) for d in margins.disk_margins_loop_at_a_time(L)])

# %%
f = np.logspace(-1, 2, 500)
outs = list(dict.fromkeys([*model.coordinates, *res.controller.input_names]))
plant = model.to_statespace(outputs=outs, floor="displacement")
cl = close_loop(plant, [res.controller], exogenous=list(model.floor_inputs))
fig, ax = plt.subplots(figsize=(7, 4.2))
for f0, c in (("z0", "z"), ("x0", "x"), ("phi0", "phi")):
    po = np.abs(control.frequency_response(plant[outs.index(c), list(plant.input_labels).index(f0)], 2 * np.pi * f).complex).ravel()
    pc = np.abs(control.frequency_response(cl[list(cl.output_labels).index(c), list(cl.input_labels).index(f0)],
                                           2 * np.pi * f).complex).ravel()
    line, = ax.loglog(f, po, "--", label=f"{f0}->{c} passive")
    ax.loglog(f, pc, "-", color=line.get_color(), label=f"{f0}->{c} modal PID")
ax.set_xlabel("frequency [Hz]")
ax.set_ylabel("|T|")
ax.grid(True, which="both", alpha=0.3)
ax.legend(fontsize=8)
fig.tight_layout()
fig.savefig(OUT / "pid_transmissibility.png", dpi=100)

# %% [markdown]
# ## Relay auto-tuning: 1/(s+1)^3 (Ku = 8, wu = sqrt 3) and seed 004's cascade

# %%
G3 = control.tf(1, [1, 3, 3, 1])
r = relay.relay_experiment(G3, dt=1e-3, t_end=30.0)
print(f"relay: Ku = {r.Ku:.3f} (exact 8), wu = {r.wu:.4f} (exact {np.sqrt(3):.4f})")
print("ZN PID:", relay.tune(r, "zn", "PID"))
print("Tyreus-Luyben PID:", relay.tune(r, "tl", "PID"))

# %%
ratios = {}
fig, axes = plt.subplots(2, 1, figsize=(8, 5))
for alpha in (0.1, 0.8):
    c = relay.cascade_autotune(**relay.seed004_plant(alpha), dt=alpha / 50, t_end2=30 * alpha, t_end1=50.0)
    ratios[alpha] = c.speed_ratio
    axes[0].plot(c.secondary.t, c.secondary.y, label=f"secondary, alpha = {alpha}")
    axes[1].plot(c.primary.t, c.primary.y, label=f"primary (secondary closed), alpha = {alpha}")
print("speed ratio wu2/wu1:", {a: round(v, 2) for a, v in ratios.items()}, "(seed 004: 18.5 and 3.1)")
for ax in axes:
    ax.set_xlabel("t [s]")
    ax.legend(fontsize=8)
fig.tight_layout()
fig.savefig(OUT / "relay_cascade.png", dpi=100)
assert ratios[0.1] > ratios[0.8] > 1

# %% [markdown]
# ## two-path (seed 003): one loop per path, stiffness compensation + collocated damping
#
# f_i = g k_stack e_i - kd v_i with e_i the stack compression and v_i = B_i^T q_dot, both
# design-side rows of the model; performance on the structurally damped model K + iH.

# %%
from derivations.designs import two_path_pid as tp

tpr = rigs.load("two-path")
res_tp = design(tpr, "pid")
fg = res_tp.figures
print("gains:", fg["gains"])
print("disk margins loop at a time:", {k: round(v, 3) for k, v in fg["loop_at_a_time_disk_margins"].items()},
      f"multiloop {fg['multiloop_disk_margin']:.3f}", "gain margins:", {k: round(v, 2) for k, v in fg["gain_margins"].items()})
print("receiver peaks 50-400 Hz passive:", {k: round(v, 2) for k, v in fg["passive_peak_receiver_response"].items()},
      "active:", {k: round(v, 2) for k, v in fg["active_peak_receiver_response"].items()})
assert res_tp.closed_loop.stable and fg["multiloop_disk_margin"] > 0.4
assert all(fg["active_peak_receiver_response"][r] < 0.2 * fg["passive_peak_receiver_response"][r] for r in tp.RECEIVER)

# %%
tpm = tpr.derive("kane")
f = np.logspace(np.log10(20), np.log10(3000), 800)
passive, active = tp.response(tpm, None, f), tp.response(tpm, res_tp.controller, f)
fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
for r in tp.RECEIVER:
    line, = axes[0].loglog(f, passive["receiver"][r], "--", label=f"{r} passive")
    axes[0].loglog(f, active["receiver"][r], "-", color=line.get_color(), label=f"{r} per-path PID")
for a in ("f_3", "f_4"):
    line, = axes[1].loglog(f, passive["path_force"][a], "--", label=f"path {a} passive")
    axes[1].loglog(f, active["path_force"][a], "-", color=line.get_color(), label=f"path {a} per-path PID")
axes[0].set_ylabel("|xi / w_1| k_b [-]")
axes[1].set_ylabel("|path force / w_1| [N/N]")
for ax in axes:
    ax.set_xlabel("frequency [Hz]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
fig.tight_layout()
fig.savefig(OUT / "pid_two_path.png", dpi=100)
