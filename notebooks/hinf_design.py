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
# # H-infinity AVIS designs: stage-on-avis and tcn25
#
# Generalized plants from the rig state space (`avis_design.synthesis.plants`): floor
# displacement and force disturbances in, weighted payload displacement and control effort
# out, noisy velocity measurements.  `avis_design.synthesis.hinfsyn` synthesises the
# controller and recomputes gamma; the closed loop is checked independently, and the disk
# margins at the plant input (`avis_design.margins`) are reported.  The stage-on-avis
# design is the re-weighted one of issue 4 (second-order effort weight, sensor noise 2e-2,
# central controller at 1.1 gamma_opt); the old weighting is rebuilt below for comparison.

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
from avis_design.designs import design

OUT = Path(os.environ.get("AVIS_NOTEBOOK_OUT", "out/notebook"))
OUT.mkdir(parents=True, exist_ok=True)

# %% [markdown]
# ## stage-on-avis: AVIS actuators F_x, F_z, M; the stage force is a disturbance

# %%
stage = rigs.load("stage-on-avis")
res_stage = design(stage, "hinf")
print(res_stage.report())
assert res_stage.closed_loop.stable

# %% [markdown]
# ## tcn25: six geophones -> eight motors

# %%
tcn = rigs.load("tcn25")
res_tcn = design(tcn, "hinf")
print(f"gamma = {res_tcn.figures['gamma']:.4g}, controller states: {res_tcn.controller.sys.nstates}")
print("peak transmissibility passive:", {k: round(v, 2) for k, v in res_tcn.figures["passive_peak_transmissibility"].items()})
print("peak transmissibility hinf:   ", {k: round(v, 2) for k, v in res_tcn.figures["active_peak_transmissibility"].items()})
assert res_tcn.closed_loop.stable

# %% [markdown]
# ## Margins at the plant input (loop-at-a-time and multiloop disk margins, sigma_min(I + L))
#
# sigma_min(I + L) depends on the actuator units (N next to N m on stage-on-avis); the
# multiloop disk margin (constant D-scaling, `margins.disk_margin_multiloop`) does not.

# %%
for res, rig in ((res_stage, stage), (res_tcn, tcn)):
    lm = margins.rig_loop_margins(rig.derive("kane"), res.controller)
    print(rig.id)
    print("\n".join(lm.lines()))
    assert min(d.alpha for d in lm.disk) > 0 and lm.multiloop.alpha > 0

# %% [markdown]
# ## Re-weighting of the stage-on-avis design (issue 4): before and after

# %%
old = design(stage, "hinf", noise=1e-3, effort_order=1, gamma_relax=1.0)
for label, r in (("before", old), ("after", res_stage)):
    fg = r.figures
    print(f"{label:6s}: gamma {fg['gamma']:.3f} (opt {fg['gamma_opt']:.3f}), fastest controller pole "
          f"{fg['controller_fastest_pole_hz']:.0f} Hz, multiloop disk margin {fg['multiloop_disk_margin']:.3f}, "
          f"sigma_min(I+L) {fg['sigma_min_I_plus_L']:.3f}, peak |T| "
          f"{ {k: round(v['transmissibility'], 2) for k, v in fg['active_peaks'].items()} }")
assert old.figures["controller_fastest_pole_hz"] > 5000 > 1500 > res_stage.figures["controller_fastest_pole_hz"]
assert res_stage.figures["multiloop_disk_margin"] >= 0.3

# %% [markdown]
# ## Transmissibility, passive vs H-infinity

# %%
f = np.logspace(-1, 3, 500)
fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
for ax, res, rig, pairs in ((axes[0], res_stage, stage, [("x0", "x1"), ("z0", "z1"), ("theta0", "theta")]),
                            (axes[1], res_tcn, tcn, [("z0", "z"), ("phi0", "phi"), ("x0", "x")])):
    model = rig.derive("kane")
    outs = list(dict.fromkeys([c for _, c in pairs] + res.controller.input_names))
    plant = model.to_statespace(outputs=outs, floor="displacement")
    cl = close_loop(plant, [res.controller], exogenous=list(model.floor_inputs))
    for f0, c in pairs:
        po = np.abs(control.frequency_response(plant[list(plant.output_labels).index(c), list(plant.input_labels).index(f0)],
                                               2 * np.pi * f).complex).ravel()
        pc = np.abs(control.frequency_response(cl[list(cl.output_labels).index(c), list(cl.input_labels).index(f0)],
                                               2 * np.pi * f).complex).ravel()
        line, = ax.loglog(f, po, "--", label=f"{f0}->{c} passive")
        ax.loglog(f, pc, "-", color=line.get_color(), label=f"{f0}->{c} hinf")
    ax.set_title(rig.id)
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("|T|")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
fig.tight_layout()
fig.savefig(OUT / "hinf_transmissibility.png", dpi=100)
