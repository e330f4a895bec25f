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
# # cubic-hexapod: a cubic Stewart platform for 6-DOF isolation (seed 004)
#
# Six legs on the edges of a cube (Geng & Haynes 1994): geometry and Jacobian
# (eqs. 2.1-2.2), uniformity of control authority (Appendix I), the linear model by
# Kane's method and by direct assembly, modes and FRFs, a decentralised leg-damping
# design, and the filtered-x LMS with on-line secondary-path modelling (eqs. 4.1-4.18)
# on the seed's 62.4 Hz tone, including a sudden payload-mass change.

# %%
import os
from pathlib import Path

import matplotlib

matplotlib.use(os.environ.get("MPLBACKEND", "Agg"))
import matplotlib.pyplot as plt
import numpy as np

from avis_design import designs, hexapod, rigs
from derivations.designs import cubic_hexapod as hex_designs
from avis_design.mechanics.model import assert_symbolically_equal
from derivations import cubic_hexapod

OUT = Path(os.environ.get("AVIS_NOTEBOOK_OUT", "out/notebook"))
OUT.mkdir(parents=True, exist_ok=True)

# %% [markdown]
# ## Geometry: adjacent legs orthogonal, uniformity 1

# %%
rig = rigs.load("cubic-hexapod")
L = rig.values["L"]
geo = hexapod.cubic(L)
e = geo.directions
print("leg lengths [m]:", np.round(geo.lengths, 4))
print("e_i . e_(i+1):", np.round([e[i] @ e[(i + 1) % 6] for i in range(6)], 12))
flat = hexapod.general(0.5, 0.3, 0.35, [-10, 10, 110, 130, 230, 250], [-50, 50, 70, 170, 190, 290])
print(f"uniformity: cubic {hexapod.uniformity(geo):.4f}, a conventional hexapod {hexapod.uniformity(flat):.4f}")
assert abs(hexapod.uniformity(geo) - 1) < 1e-12 and hexapod.uniformity(flat) < 0.9

fig = plt.figure(figsize=(10, 4.5))
ax = fig.add_subplot(1, 2, 1, projection="3d")
for i, (b, t) in enumerate(zip(geo.base, geo.top), start=1):
    ax.plot(*np.c_[b, t], "o-", lw=2)
    ax.text(*(0.5 * (b + t)), f"L{i}")
for pts, name in ((geo.base, "base"), (geo.top, "mobile")):
    loop = np.vstack([pts, pts[:1]])
    ax.plot(*loop.T, "k:", lw=0.8)
ax.set_title("cubic configuration (model frame, z up)")
ax.set_xlabel("x [m]"), ax.set_ylabel("y [m]"), ax.set_zlabel("z [m]")
ax2 = fig.add_subplot(1, 2, 2)
th = np.linspace(-np.pi / 2, np.pi / 2, 401)
ax2.plot(np.degrees(th), hexapod.uniformity_two_actuators(th))
ax2.set_xlabel("angle between two actuators [deg]"), ax2.set_ylabel("R_f = f_min / f_max")
ax2.set_title("seed Appendix I (2-D): maximal at 90 deg")
fig.tight_layout()
fig.savefig(OUT / "geometry.png", dpi=110)

# %% [markdown]
# ## Model: Kane == direct assembly, K = J^-T diag(k) J^-1

# %%
kane, newton = rig.derive("kane"), rig.derive("newton")
assert_symbolically_equal(kane, newton)
num = kane.numeric()
Ji = cubic_hexapod.leg_matrix(kane)
assert np.allclose(num.K, geo.stiffness(rig.values["k_1"]))
print("K (diagonal with the CoM at the cube centre) [N/m, N m/rad]:", np.round(np.diag(num.K), 1))
modes = kane.modes()
print("natural frequencies [Hz]:", np.round(modes.frequencies_hz, 2))
print("seed 004's observed resonances [Hz]: 13.7, 24.5, 35.8, 40.2, 56.2, 62.4, 79.1 (with the test stand)")
print("modal damping:", np.round(modes.damping_ratios, 4))

# %% [markdown]
# ## Design: decentralised leg velocity feedback (exportable), and its FRF

# %%
sky = designs.design(rig, "skyhook", zeta=0.5)
print(sky.report())
assert sky.closed_loop.stable

import control  # noqa: E402

from avis_design.closed_loop import close_loop  # noqa: E402

plant = kane.to_statespace(outputs=list(cubic_hexapod.MEASUREMENTS) + ["z_ddot", "phi_ddot"], floor="acceleration")
cl = close_loop(plant, [sky.controller], exogenous=[f"{c}0_ddot" for c in kane.coordinates],
                outputs=["z_ddot", "phi_ddot"])
f = np.logspace(0, np.log10(500), 600)
w = 2 * np.pi * f
fig, ax = plt.subplots(1, 2, figsize=(11, 4))
for sysx, label in ((plant, "passive"), (cl, "leg skyhook")):
    for j, (out, inp) in enumerate((("z_ddot", "z0_ddot"), ("phi_ddot", "phi0_ddot"))):
        H = sysx[sysx.output_labels.index(out), sysx.input_labels.index(inp)]
        mag = np.abs(H(1j * w))
        ax[j].loglog(f, mag, label=label)
        ax[j].set_title(f"transmissibility {inp} -> {out}")
        ax[j].set_xlabel("f [Hz]")
for a in ax:
    a.axvline(62.4, color="k", lw=0.5, ls=":")
    a.legend()
fig.tight_layout()
fig.savefig(OUT / "frf.png", dpi=110)

# %% [markdown]
# ## Filtered-x LMS with on-line secondary-path modelling (seed Fig. 5, Fig. 7)
#
# Two channels (legs 1 and 2 as actuator / top-accelerometer pairs, as the seed's
# two-channel run), 2 kHz loop, tone 62.4 Hz (the translational modes) plus broadband
# noise as base acceleration, reference = the tone.  V is identified on line with an
# auxiliary white noise from t = 0; W is switched on at 1.5 s (the seed: after 500
# samples); at 7 s the payload mass and inertia jump by +20 %.

# %%
sc = hex_designs.fxlms_scenario(rig, channels=(0, 1), duration_s=14.0, control_on_s=1.5, mass_step=0.2, step_s=7.0)
res = hex_designs.run_fxlms(sc)
tone = hex_designs.TONE_HZ
att_1 = res.attenuation_db(tone, (0, 1.5), (6, 7))
att_2 = res.attenuation_db(tone, (0, 1.5), (12, 13))
att_raw = res.attenuation_db(tone, (0, 1.5), (12, 13), quiet=False)
print(f"attenuation at {tone} Hz: {att_1:.1f} dB before the mass step, {att_2:.1f} dB after recovery "
      f"({att_raw:.1f} dB including the probe noise); seed 004: about 30 dB")
assert att_1 > 30 and att_2 > 30

fig, ax = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
ax[0].plot(res.t, res.e[:, 0], lw=0.4, label="e_1 (measured)")
ax[0].plot(res.t, res.e_quiet[:, 0], lw=0.4, label="e_1 without the probe-noise response")
ax[0].set_ylabel("a_top_1 [m/s^2]")
ax[0].legend(loc="upper right")
win = 0.25
starts = np.arange(0, res.t[-1] - win, win)
amp = [np.linalg.norm(res.tone_amplitude(tone, s, s + win)) for s in starts]
ax[1].semilogy(starts + win / 2, amp)
ax[1].set_ylabel(f"tone amplitude at {tone} Hz")
ax[2].plot(res.t, res.w_norm)
ax[2].set_ylabel("||W||")
ax[2].set_xlabel("t [s]")
for a in ax:
    a.axvline(sc.control_on / sc.fs, color="g", lw=0.8, ls="--")
    a.axvline(sc.step_sample / sc.fs, color="r", lw=0.8, ls="--")
fig.suptitle("FxLMS with on-line secondary-path modelling: control on (green), payload +20 % (red)")
fig.tight_layout()
fig.savefig(OUT / "fxlms.png", dpi=110)
