"""PNG figures of a ready design (what ``avis-design design RIG --controller K -o DIR`` writes).

:func:`write_design_figures` draws, for a :class:`~avis_design.designs.DesignResult`:

* ``<rig>_<kind>_frequency.png`` -- seed 000 Fig. 1 style: transmissibility (floor ->
  payload, velocity ratio, -) and compliance (actuator force -> payload displacement,
  m/N or rad/(N m)), passive dashed and closed loop solid, from
  :func:`avis_design.frequency.frequency_curves`.  A rig without floor inputs (seed 003's
  fixed frame) shows instead the displacement response to each input the controller does
  not drive (e.g. w_1 -> coordinates, m/N).  A controller that reads signals the rig model
  does not output (floor accelerometers of a floor feedforward, references of an adaptive
  filter) has no closed loop to draw here: only the passive curves, with a note.
* ``<rig>_<kind>_loops.png`` -- per loop, broken at the actuators with the other loops
  closed (:func:`avis_design.margins.loop_at_a_time`): |L_i|, |S_i| = |1/(1 + L_i)| and the
  phase of L_i (deg), with the loop-at-a-time disk margin in the legend.  Left out for a
  pure feedforward controller (no loop through the plant).
* ``<rig>_<kind>_poles.png`` -- pole map: open-loop, closed-loop and controller poles in
  the s-plane (symlog axes, 1/s) and as frequency (Hz) vs damping ratio.
* ``<rig>_<kind>_design.png`` -- only for a design that carries its own frequency-domain
  result in ``DesignResult.curves["design"]`` (what the generic figures cannot show: the
  noisy payload PSDs of ``feaf``, seed Fig. 8; the floor transmissibility of ``floor-ff``):
  ``{"title": str, "panels": [{"f_hz", "ylabel", "title", "series": {label: values},
  "dashed": [labels]}]}``, drawn log-log, one panel per entry (:func:`design_panels`).

Frequencies in Hz on the plots; the grid spans 0.1x the lowest to 10x the highest
undamped mode of the rig (800 log points).  Files are written atomically (temporary file
in the same folder, then ``os.replace``: :mod:`avis_design.atomic`); existing files are refused without
``force=True`` before anything is written.

Library use: matplotlib (Agg) draws; python-control evaluates frequency responses;
:mod:`avis_design.frequency` and :mod:`avis_design.margins` (our code) give the curves.
"""

from __future__ import annotations

from pathlib import Path

import control
import numpy as np

from avis_design.frequency import aligned_input, floor_pairs, frequency_curves, loop_response
from avis_design.margins import disk_margins_loop_at_a_time, loop_at_a_time, rig_loop_transfer

__all__ = ["write_design_figures", "design_curves", "design_panels", "figure_paths"]

NAMES = ("frequency", "loops", "poles", "design")


def _grid(model, n: int = 800) -> np.ndarray:
    f = model.modes().frequencies_hz
    f = f[f > 0]
    lo, hi = (0.1 * f.min(), 10 * f.max()) if f.size else (0.1, 1000.0)
    return np.logspace(np.log10(lo), np.log10(hi), n)


def _aligned_coordinate(model, actuator: str) -> str:
    """The coordinate ``actuator`` drives most, relative to the coordinate's other inputs."""
    B = np.asarray(model.numeric().B, dtype=float)
    j = model.inputs.index(actuator)
    score = np.abs(B[:, j]) / np.maximum(np.linalg.norm(B, axis=1), 1e-300)
    return model.coordinates[int(np.argmax(score))]


def design_curves(result, rig, f_hz: np.ndarray | None = None) -> dict:
    """The data behind the figures (magnitudes, complex loop gains) -- what the PNGs show.

    Returns ``{"f_hz", "kind": "floor"|"disturbance", "open": {...}, "closed": {...},
    "loops": {actuator: {"L", "S", "disk_margin"}} or {}, "poles": {"open", "closed",
    "controller"}, "closable": bool}``; ``open``/``closed`` map ``"transmissibility"`` and
    ``"compliance"`` to ``{(input, coordinate): |H|}``; ``closed`` is None when the
    controller reads signals the rig model does not output.
    """
    if result.rig != rig.id:
        raise ValueError(f"design result is for rig '{result.rig}', but rig '{rig.id}' was given")
    model = rig.derive("kane")
    f = _grid(model) if f_hz is None else np.asarray(f_hz, dtype=float)
    ctrl = result.controller
    driven = [u for u in ctrl.output_names if u in model.inputs]
    comp = [(u, _aligned_coordinate(model, u)) for u in driven]
    if not comp:  # nothing driven that is a rig force (should not happen): one per payload axis
        comp = [(aligned_input(model, c), c) for c in model.coordinates[:1]]
    known = set(model.output_names())
    closable = all((n[2:] if n.startswith("e_") else n) in known for n in ctrl.input_names)
    out = {"f_hz": f, "closable": closable}
    if model.floor_inputs:
        pairs = list(floor_pairs(model))
        out["kind"] = "floor"
        out["open"] = frequency_curves(model, f, (), pairs=pairs, compliance=comp)
        out["closed"] = frequency_curves(model, f, [ctrl], pairs=pairs, compliance=comp) if closable else None
    else:
        out["kind"] = "disturbance"
        dist = [u for u in model.inputs if u not in driven]
        curves = {}
        for label, ctrls in (("open", []), ("closed", [ctrl]) if closable else ()):
            H, ins, ous = loop_response(model, ctrls, f, floor=None)
            name = (lambda u: f"ff_{u}") if ctrls else (lambda u: u)
            curves[label] = {
                "transmissibility": {(u, c): np.abs(H[ous.index(c), ins.index(name(u))]) for u in dist
                                     for c in model.coordinates},
                "compliance": {(u, c): np.abs(H[ous.index(c), ins.index(name(u))]) for u, c in comp}}
        out.update({"closed": None, **curves})
    L = rig_loop_transfer(model, ctrl)
    out["loops"] = {}
    if L is not None:
        w = 2 * np.pi * f
        dms = disk_margins_loop_at_a_time(L) if result.closed_loop.stable else [None] * L.ninputs
        for u, Li, dm in zip(ctrl.output_names, loop_at_a_time(L), dms):
            Lw = np.squeeze(control.frequency_response(Li, w).complex)
            out["loops"][u] = {"L": Lw, "S": 1.0 / (1.0 + Lw), "disk_margin": None if dm is None else dm.alpha}
    out["poles"] = {"open": np.asarray(result.open_loop.poles), "closed": np.asarray(result.closed_loop.poles),
                    "controller": np.asarray(ctrl.sys.poles()) if ctrl.sys.nstates else np.zeros(0, complex)}
    return out


def figure_paths(result, out_dir) -> dict[str, Path]:
    """Where :func:`write_design_figures` writes (``loops`` also for feedforward designs; ``design``
    only for a design with ``curves["design"]``)."""
    base = f"{result.rig}_{result.controller.kind}"
    return {n: Path(out_dir) / f"{base}_{n}.png" for n in NAMES if n != "design" or "design" in result.curves}


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _frequency_figure(plt, d: dict, title: str):
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    f = d["f_hz"]
    left = "transmissibility |T| [-]" if d["kind"] == "floor" else "disturbance response [m/N, rad/N]"
    for ax, key, ylabel in ((axes[0], "transmissibility", left), (axes[1], "compliance", "compliance [m/N, rad/(N m)]")):
        for pair, mag in d["open"][key].items():
            line, = ax.loglog(f, mag, "--", lw=1.0, label=f"{pair[0]} -> {pair[1]} passive")
            if d["closed"] is not None:
                ax.loglog(f, d["closed"][key][pair], "-", color=line.get_color(),
                          label=f"{pair[0]} -> {pair[1]} active")
        ax.set_xlabel("frequency [Hz]")
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)  # major only: minor log grids cost seconds per figure
        ax.legend(fontsize=7)
    if d["closed"] is None:
        title += " (controller reads signals outside the rig model: passive curves only)"
    fig.suptitle(title)
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.13, top=0.88, wspace=0.28)
    return fig


def _loops_figure(plt, d: dict, title: str):
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    f = d["f_hz"]
    for u, lp in d["loops"].items():
        dm = lp["disk_margin"]
        tag = f"{u} (disk margin {dm:.3g})" if dm is not None else u
        line, = ax1.loglog(f, np.abs(lp["L"]), label=f"|L| {tag}")
        ax1.loglog(f, np.abs(lp["S"]), ":", color=line.get_color(), label=f"|S| {u}")
        ax2.semilogx(f, np.degrees(np.unwrap(np.angle(lp["L"]))), color=line.get_color(), label=u)
    ax1.axhline(1.0, color="k", lw=0.6)
    ax1.set_ylabel("|L_i|, |S_i| [-]")
    ax2.set_ylabel("phase L_i [deg]")
    ax2.set_xlabel("frequency [Hz]")
    for ax in (ax1, ax2):
        ax.grid(True, alpha=0.3)  # major only: minor log grids cost seconds per figure
    ax1.legend(fontsize=7, ncol=2)
    ax1.set_title(title + ": loop at a time, broken at each actuator")
    fig.subplots_adjust(left=0.1, right=0.98, bottom=0.09, top=0.93, hspace=0.1)
    return fig


def _poles_figure(plt, d: dict, title: str):
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.5))
    style = {"open": ("x", "C0", "open loop"), "closed": ("o", "C3", "closed loop"), "controller": ("+", "C2", "controller")}
    for key, (m, c, lab) in style.items():
        p = d["poles"][key]
        if not p.size:
            continue
        mfc = "none" if m == "o" else c
        ax1.plot(p.real, p.imag, m, color=c, mfc=mfc, label=lab)
        w = np.abs(p)
        with np.errstate(divide="ignore", invalid="ignore"):
            zeta = np.where(w > 0, -p.real / w, 1.0)
        keep = p.imag >= 0
        ax2.semilogx(np.maximum(w[keep], 1e-9) / (2 * np.pi), zeta[keep], m, color=c, mfc=mfc, label=lab)
    ax1.set_xscale("symlog", linthresh=1.0)
    ax1.set_yscale("symlog", linthresh=1.0)
    ax1.axvline(0.0, color="k", lw=0.6)
    ax1.set_xlabel("Re p [1/s]")
    ax1.set_ylabel("Im p [1/s]")
    ax2.set_xlabel("|p| / 2 pi [Hz]")
    ax2.set_ylabel("damping ratio [-]")
    for ax in (ax1, ax2):
        ax.grid(True, alpha=0.3)  # major only: minor log grids cost seconds per figure
        ax.legend(fontsize=8)
    fig.suptitle(title)
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.13, top=0.88, wspace=0.25)
    return fig


def design_panels(title: str, panels: list[dict]) -> dict:
    """Validated ``DesignResult.curves["design"]`` (see the module docstring): every panel needs
    ``f_hz`` and at least one series of the same length, positive frequencies."""
    if not isinstance(title, str) or not panels:
        raise ValueError("design panels need a title and at least one panel")
    out = []
    for i, pnl in enumerate(panels):
        f = np.asarray(pnl.get("f_hz", ()), dtype=float)
        series = {str(k): np.asarray(v, dtype=float) for k, v in dict(pnl.get("series", {})).items()}
        if f.ndim != 1 or f.size < 2 or np.any(f <= 0) or not series:
            raise ValueError(f"design panel {i}: needs f_hz (>= 2 positive frequencies) and at least one series")
        bad = [k for k, v in series.items() if v.shape != f.shape]
        if bad:
            raise ValueError(f"design panel {i}: series {bad} do not have the length of f_hz ({f.size})")
        out.append({"f_hz": f, "series": series, "ylabel": str(pnl.get("ylabel", "")),
                    "title": str(pnl.get("title", "")), "dashed": [str(x) for x in pnl.get("dashed", ())]})
    return {"title": title, "panels": out}


def _design_figure(plt, spec: dict, title: str):
    n = len(spec["panels"])
    fig, axes = plt.subplots(1, n, figsize=(max(8.0, 5.5 * n), 4.2), squeeze=False)
    for ax, pnl in zip(axes[0], spec["panels"]):
        for label, v in pnl["series"].items():
            ax.loglog(pnl["f_hz"], np.maximum(v, 1e-300), "--" if label in pnl["dashed"] else "-", lw=1.0, label=label)
        ax.set_xlabel("frequency [Hz]")
        ax.set_ylabel(pnl["ylabel"])
        ax.set_title(pnl["title"], fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"{title}: {spec['title']}")
    fig.subplots_adjust(left=0.07, right=0.98, bottom=0.13, top=0.86, wspace=0.28)
    return fig


def _save_atomic(fig, path: Path) -> None:
    from avis_design.atomic import atomic_write

    atomic_write(path, lambda fh: fig.savefig(fh, format="png", dpi=100), force=True, binary=True)


def write_design_figures(result, rig, out_dir, *, force: bool = False) -> dict[str, Path]:
    """Write the design's PNGs (module docstring) to ``out_dir``; returns ``{name: path}``.

    Raises FileExistsError (naming the file) if a figure exists and ``force`` is False,
    NotADirectoryError if ``out_dir`` is a file, ValueError if ``result`` is not a design of
    ``rig``.
    """
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise NotADirectoryError(f"output directory {out_dir} is a file")
    targets = figure_paths(result, out_dir)
    if not force:
        for p in targets.values():
            if p.exists():
                raise FileExistsError(f"{p} exists; use --force to overwrite")
    d = design_curves(result, rig)
    out_dir.mkdir(parents=True, exist_ok=True)
    plt = _plt()
    title = f"{result.controller.kind} on {result.rig}"
    figs = {"frequency": _frequency_figure(plt, d, title), "poles": _poles_figure(plt, d, title)}
    if d["loops"]:
        figs["loops"] = _loops_figure(plt, d, title)
    if "design" in result.curves:
        figs["design"] = _design_figure(plt, result.curves["design"], title)
    written = {}
    try:
        for name, fig in figs.items():
            _save_atomic(fig, targets[name])
            written[name] = targets[name]
    finally:
        for fig in figs.values():
            plt.close(fig)
    return dict(sorted(written.items(), key=lambda kv: NAMES.index(kv[0])))
