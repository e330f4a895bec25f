"""Design ``feaf`` for ``stage-on-avis``: the converged FeAF feedforward as a fixed filter set.

Runs the filtered-error adaptive feedforward (:mod:`avis_design.adaptive.feaf`, seed 000
eqs. 18-28) on the simulated rig with the seed-test mismatch (AVIS actuator constant
-10 %, stage mass +5 %), floor and sensor noise, then freezes the weights (averaged over
the second half of the run) into a :class:`~avis_design.controller.Controller`: inputs floor
accelerations and the reference (r, r', r''), outputs the feedforward forces
F_x, F_z, M, F_a.  The Controller carries the on-line adaptation set-up
(:func:`avis_design.adaptive.feaf.adaptation_section`: basis filters, S^-1 models, step
sizes, law, basis scaling, limits, initial weights = the converged ones) in
``Controller.adaptation``, which the exporter writes to the controller file's validated
``adaptation`` section (format version 2) for the Python and C runtimes to keep adapting;
a summary of the set-up stays in ``figures``.  The closed-loop check is the skyhook + PID loop the feedforward runs on (the
feedforward itself adds no poles besides its weak integrators).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from avis_design.closed_loop import close_loop, pole_summary
from avis_design.controllers import skyhook
from avis_design.design_figures import design_panels
from avis_design.designs.base import DesignResult, register
from derivations.designs.stage_on_avis import _stage_plant, stage_pid
from avis_design.rigs import Rig


@register("stage-on-avis", "feaf")
def stage_feaf(rig: Rig, *, fs_hz: float = 5000.0, duration_s: float = 8.0, law: str = "nlms", mu: float = 0.02,
               seed: int = 0, spectra_s: float = 8.0, average_s: float | None = None, weak_integrator_hz: float = 0.03,
               error_corner_hz: float = 5.0, **adapt_options) -> DesignResult:
    """Adapt FeAF for ``duration_s`` (simulated s) and return the converged feedforward.

    Reported: ``theta_ddot_attenuation``, the exact amplitude ratio passive/active of the
    reference harmonics (noise-free steady state), and ``theta_ddot_psd_attenuation``, seed
    Table 1's measure (PSD peak heights, a power ratio) of a noisy ``spectra_s`` record at
    ``psd_resolution_hz``.  The frozen weights are the average over the last ``average_s``
    (default: the second half of the run): the NLMS weights fluctuate about their stationary
    point with the floor and sensor noise, and averaging the second half measured 2-5x higher
    attenuation than the last second alone (noise seeds 1, 4).  ``weak_integrator_hz`` and
    ``error_corner_hz``: the two corners of :func:`avis_design.adaptive.feaf.build_setup`
    (trade-off of floor-feedforward accuracy against drift, reported as
    ``floor_estimate_drift``: see the feaf module docstring)."""
    if not np.isfinite(spectra_s) or spectra_s < 2.0:
        raise ValueError(f"spectra_s must be at least 2 s (1 s of transient is dropped), got {spectra_s!r}")
    from avis_design.adaptive import feaf

    setup = feaf.build_setup(rig, fs_hz=fs_hz, weak_integrator_hz=weak_integrator_hz, error_corner_hz=error_corner_hz)
    average_s = duration_s / 2 if average_s is None else average_s
    run = feaf.adapt(setup, duration_s=duration_s, law=law, mu=mu, seed=seed, average_s=average_s, **adapt_options)
    ev = feaf.evaluate(setup, run.W_converged, run.wa_converged)
    ev0 = feaf.evaluate(setup, setup.W0, setup.wa0)
    # seed Table 1's own measure: PSD peak heights of a noisy record with the frozen weights
    spectra = feaf.noisy_spectra(setup, run.W_converged, run.wa_converged, duration_s=spectra_s, seed=seed + 1)
    figures = {
        "adaptation": {**run.settings, "fs_hz": fs_hz},
        "setup": setup.describe(),
        "converged_weights": run.W_converged.tolist(),
        "converged_stage_weights": run.wa_converged.tolist(),
        "harmonics_hz": ev.harmonics_hz.tolist(),
        "theta_ddot_attenuation": ev.attenuation.tolist(),
        "theta_ddot_attenuation_initial_weights": ev0.attenuation.tolist(),
        "theta_ddot_psd_attenuation": spectra["psd_attenuation"].tolist(),
        "psd_resolution_hz": spectra["resolution_hz"],
        "seed_table1_psd_attenuation": [feaf.SEED_TABLE1[f] for f in ev.harmonics_hz.tolist()],
        "theta_ddot_over_output_noise_10_100_hz": spectra["over_output_noise"],
        "floor_estimate_drift": feaf.weak_integrator_drift(setup),
        "stage_error_rms_m": ev.stage_error_rms_m,
        # with floor and sensor noise, frozen weights (seed Fig. 9: within +-180 nm on the rig)
        "stage_error_noisy_rms_m": spectra["active"]["stage_error_rms_m"],
        "stage_error_noisy_peak_m": spectra["active"]["stage_error_peak_m"],
        "filtered_error_rms_first_s": run.eps_rms["first_s"].tolist(),
        "filtered_error_rms_last_s": run.eps_rms["last_s"].tolist(),
    }
    ctrl = feaf.converged_controller(setup, run.W_converged, run.wa_converged, rig.id, figures)
    ctrl = dataclasses.replace(ctrl, adaptation=feaf.adaptation_section(setup, run))
    model, plant = _stage_plant(rig)
    sky = skyhook(model, axes=("x1", "z1", "theta"), actuators=("F_x", "F_z", "M"))
    pid = stage_pid(rig).controller
    cl = close_loop(plant, [sky, pid])
    summary = {k: v for k, v in figures.items() if k in ("harmonics_hz", "theta_ddot_attenuation", "theta_ddot_psd_attenuation",
                                                    "psd_resolution_hz", "seed_table1_psd_attenuation",
                                                    "theta_ddot_over_output_noise_10_100_hz", "stage_error_rms_m",
                                                    "stage_error_noisy_peak_m")}
    summary["feedforward_poles_hz"] = sorted({float(f) for f in np.round(np.abs(np.linalg.eigvals(ctrl.sys.A)) / (2 * np.pi), 9)})
    f = spectra["f_hz"]
    keep = (f >= 1.0) & (f <= 1000.0)
    panels = [{"f_hz": f[keep], "title": key, "ylabel": f"PSD [({unit})^2/Hz]", "dashed": ["output noise", "floor"],
               "series": {"floor": spectra["floor"][floor_key][keep], "passive": spectra["passive"][key][keep],
                          "active (FeAF converged)": spectra["active"][key][keep],
                          "output noise": spectra["noise_only"][key][keep]}}
              for key, floor_key, unit in (("z1_ddot", "z0_ddot", "m/s^2"), ("theta_ddot", "theta0_ddot", "rad/s^2"))]
    curves = {"design": design_panels("payload acceleration PSD, seed Fig. 8 style "
                                      f"({spectra['resolution_hz']:g} Hz bins)", panels)}
    return DesignResult(rig.id, ctrl, pole_summary(plant), pole_summary(cl), summary, curves)
