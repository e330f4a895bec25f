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
# # Seed 003: insertion loss maps over (eta_m3, f) and (d, f)
#
# Liette, Dreyer & Singh (JSV 2014) follow the peaks and valleys of the insertion loss
# L2 (eq. 25) as the rubber-mount loss factor eta_m3 (= eta_m4, symmetric system) and the
# moment arm d of the disturbance change (Sec. 6).  Here `avis_design.sweep` computes L2 on
# the seed's full 20-1000 Hz, 0.1 Hz grid at every parameter value, and the transitional
# values (solved directly by `derivations.two_path_analysis`) are marked on the maps.
#
# Environment: `AVIS_NOTEBOOK_OUT` (figures), `AVIS_SWEEP_SCHEDULER` (`serial` by default,
# or a dask scheduler address), `AVIS_SWEEP_N` (parameter values per map, default 57).

# %%
import json
import os
from pathlib import Path

import matplotlib

matplotlib.use(os.environ.get("MPLBACKEND", "Agg"))
import matplotlib.pyplot as plt
import numpy as np

from avis_design import rigs, sweep
from derivations import two_path_analysis as two_path

OUT = Path(os.environ.get("AVIS_NOTEBOOK_OUT", "out/notebook"))
OUT.mkdir(parents=True, exist_ok=True)
SCHEDULER = os.environ.get("AVIS_SWEEP_SCHEDULER", "serial")
N = int(os.environ.get("AVIS_SWEEP_N", "57"))

rig = rigs.load("two-path-symmetric")
model = rig.derive()
l_s = rig.values["l_s1"]

# %% [markdown]
# ## Transitional values (Sec. 6)
#
# Second peak: zero of det(kappa') H'_23 reaching the real axis; first peak: zero of
# det(kappa') (H'_11 + d H'_15); valleys: double root of the denominator of eq. (23).

# %%
transitions = {
    "eta_second_peak": two_path.second_peak_transition(model),
    "eta_first_peak": two_path.first_peak_transition(model),
    "eta_valleys": two_path.valley_transition(model),
    "d_first_peak": two_path.moment_arm_transition(model),
}
seed = {"eta_second_peak": (0.6803, 300.71), "eta_first_peak": (1.468, 200.8), "eta_valleys": (0.434, 104.1),
        "d_first_peak": (0.410, 173.9)}
for key, t in transitions.items():
    print(f"{key:16s} {t.parameter:14s} = {t.value:.4f} at {t.f_hz:7.2f} Hz   (seed: {seed[key][0]} at {seed[key][1]} Hz)")
    assert abs(t.value - seed[key][0]) < 2e-3 and abs(t.f_hz - seed[key][1]) < 0.5
(OUT / "transitions.json").write_text(json.dumps(
    {k: {"parameter": t.parameter, "value": t.value, "f_hz": t.f_hz} for k, t in transitions.items()}, indent=1))

# %% [markdown]
# ## The sweeps
#
# One task per chunk of parameter values; every point is one batched 6x6 solve over the
# 9801 frequencies.  On the symmetric rig the sweep imposes the seed's symmetry, so
# eta_m4 follows eta_m3.

# %%
eta_map = sweep.run_sweep(rig, [f"eta_m3=0.1:2.0:{N}"], "L2", scheduler=SCHEDULER)
d_map = sweep.run_sweep(rig, [f"d=0:{1.2 * l_s * 1e3:g}:{N} mm"], "L2", scheduler=SCHEDULER)
for res in (eta_map, d_map):
    assert len(res.failed) == 0, res.failed
L2_eta = eta_map.dataset()["L2_dB"]
L2_d = d_map.dataset()["L2_dB"]
print(L2_eta.shape, L2_d.shape, f"{eta_map.seconds:.2f} s + {d_map.seconds:.2f} s")
# the nominal (eta_m3 = 0.3 nearby) map row reproduces the seed's Fig. 5 shape
row = L2_eta.sel(eta_m3=0.3, method="nearest")
assert float(row.sel(f_hz=50.0)) > 15 and float(row.sel(f_hz=700.0)) < 0

# %% [markdown]
# ## L2 over (eta_m3, f)
#
# Dashed lines: the transitional loss factors; dots: where each feature disappears.

# %%
def show(L2, y, ylabel, marks, path):
    fig, ax = plt.subplots(figsize=(9, 4.8))
    mesh = ax.pcolormesh(L2["f_hz"].values, y, L2.values, shading="auto", cmap="RdBu_r", vmin=-25, vmax=25)
    fig.colorbar(mesh, ax=ax, label="L2 [dB]")
    ax.contour(L2["f_hz"].values, y, L2.values, levels=[0.0], colors="k", linewidths=0.6)
    for label, (value, f) in marks.items():
        ax.axhline(value, ls="--", lw=0.9, color="k")
        ax.plot([f], [value], "o", color="gold", mec="k")
        ax.annotate(f"{label}: {value:.3f} @ {f:.1f} Hz", (f, value), xytext=(6, 4), textcoords="offset points",
                    fontsize=8)
    ax.set_xscale("log")
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel(ylabel)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return fig


show(L2_eta, L2_eta["eta_m3"].values, "eta_m3 = eta_m4 [-]",
     {k.replace("eta_", ""): (transitions[k].value, transitions[k].f_hz)
      for k in ("eta_second_peak", "eta_first_peak", "eta_valleys")}, OUT / "L2_eta_m3.png")

# %% [markdown]
# ## L2 over (d / l_s, f)

# %%
show(L2_d, L2_d["d"].values / l_s, "d / l_s [-]",
     {"first peak": (transitions["d_first_peak"].value, transitions["d_first_peak"].f_hz)}, OUT / "L2_d.png")
plt.close("all")
