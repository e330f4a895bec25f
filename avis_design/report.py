"""A self-contained HTML report of a rig and (optionally) a designed controller.

``report_command(rig, controller=None, out_dir)`` writes ``<out_dir>/index.html`` with
every figure embedded as a base64 PNG (the PNGs are also written next to it, in
``<out_dir>/figures/``), and, with a controller, the exported controller files in
``<out_dir>/export/``.  Sections:

1. rig summary (derivation, coordinates, inputs, floor inputs, sensors) and the parameter
   table (file value, SI value, meaning, source);
2. undamped modal frequencies, modal damping and mass-normalised mode shapes;
3. controllability (actuators) and observability (the rig's measurements) per mode
   (:mod:`avis_design.analysis`);
4. open- (and closed-) loop transmissibility and compliance (:mod:`avis_design.frequency`;
   rigs without floor inputs: compliance from every actuator to every measurement);
5. Bode plot per loop: the loop gain broken at each actuator with the other loops closed,
   ``L_i = 1/S_i - 1`` with ``S_i`` the closed-loop map ``ff_u_i -> u_i`` (negative-
   feedback convention; :func:`loop_gains`, computed by :mod:`avis_design.margins` like the
   margins and the design figures), with crossover and phase margin read from the grid; the
   closed-loop verdict with its relative margin (:class:`avis_design.closed_loop.PoleSummary`);
   the disk margins (:func:`disk_margin_section`): loop at a time, all actuators at once and
   every actuator and controller input at once (:mod:`avis_design.design_margins`);
6. time responses: step of each actuator force to the coordinates, open and closed loop;
7. exported files with their sha256 (and the controller file's payload checksum);
8. with ``frf=`` (a ``MeasuredFRF``, a ``control.FrequencyResponseData`` with named channels,
   or a file :func:`avis_design.measured.frf_io.read_frf` reads): model and measurement overlaid
   (magnitude and phase per channel, and the largest difference of every channel on the
   measured band), and with a controller the loop closed on the measurement
   (:func:`avis_design.measured.frd_check.frd_loop_check`: Nyquist stability with the model's
   open-loop RHP poles, margins and transmissibility from the data, next to the model's, with
   the flags where they disagree by more than 3 dB or 20 %).

Library use: matplotlib (Agg, headless) draws, python-control evaluates frequency and step
responses; the figures come from our modules (analysis, frequency, margins, closed_loop).
The page carries no external resources; a small inline script records JavaScript errors
and how many images decoded in ``data-js-errors`` / ``data-images-loaded`` attributes of
``<body>`` (the Chromium test reads them).
"""

from __future__ import annotations

import base64
import hashlib
import html
import io
import time
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from avis_design import rigs as _rigs
from avis_design.atomic import atomic_write

__all__ = ["build_report", "report_command", "loop_gains", "measurement_section", "load_frf", "disk_margin_section",
           "disk_margin_rows"]

#: channels overlaid in the measurement figure (all are in its table)
MAX_OVERLAY_CHANNELS = 6
#: a channel whose measurement differs from the model by more than this on the band is flagged
CHANNEL_TOL_DB = 3.0

_STYLE = """
body{font-family:system-ui,Helvetica,Arial,sans-serif;margin:1.5em auto;max-width:1150px;color:#222}
h1{font-size:1.6em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.6em}
table{border-collapse:collapse;margin:.6em 0;font-size:.88em}
td,th{border:1px solid #ccc;padding:.25em .5em;text-align:left;vertical-align:top}
th{background:#f3f3f3}td.num{text-align:right;font-family:monospace}
img{max-width:100%;border:1px solid #eee;margin:.4em 0}
pre{background:#f7f7f7;padding:.6em;overflow-x:auto;font-size:.82em}
.ok{color:#176b17}.bad{color:#a31515}
"""

_SCRIPT = """
(function(){
  var errors=[];
  window.addEventListener('error',function(e){errors.push(String(e.message||e));
    document.body.setAttribute('data-js-errors',errors.join(' | '));},true);
  window.addEventListener('load',function(){
    var imgs=document.images,ok=0;
    for(var i=0;i<imgs.length;i++){if(imgs[i].complete&&imgs[i].naturalWidth>0){ok++;}}
    document.body.setAttribute('data-images-loaded',String(ok));
    document.body.setAttribute('data-images-total',String(imgs.length));
    document.body.setAttribute('data-js-errors',errors.join(' | '));
  });
})();
"""


def _esc(x) -> str:
    return html.escape(str(x))


def _fmt(x, digits: int = 6) -> str:
    if isinstance(x, (bool, np.bool_)):
        return str(bool(x))
    try:
        v = float(x)
    except (TypeError, ValueError):
        return _esc(x)
    if not np.isfinite(v):
        return str(v)
    return f"{v:.{digits}g}"


def _table(header: Sequence[str], rows: Sequence[Sequence], numeric: Sequence[bool] | None = None,
           cls: str = "") -> str:
    numeric = list(numeric) if numeric is not None else [False] * len(header)
    out = [f'<table class="{cls}"><thead><tr>' + "".join(f"<th>{_esc(h)}</th>" for h in header) + "</tr></thead><tbody>"]
    for row in rows:
        cells = []
        for value, num in zip(row, numeric):
            cells.append(f'<td class="num">{_fmt(value)}</td>' if num else f"<td>{_esc(value)}</td>")
        out.append("<tr>" + "".join(cells) + "</tr>")
    out.append("</tbody></table>")
    return "\n".join(out)


class _Figures:
    """Saves each figure as a PNG next to the page and returns an embedded <img>."""

    def __init__(self, folder: Path):
        self.folder = folder
        folder.mkdir(parents=True, exist_ok=True)
        self.names: list[str] = []

    def add(self, fig, name: str, alt: str) -> str:
        import matplotlib.pyplot as plt

        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=90)
        plt.close(fig)
        data = buf.getvalue()
        atomic_write(self.folder / f"{name}.png", lambda fh: fh.write(data), force=True, binary=True)
        self.names.append(name)
        b64 = base64.b64encode(data).decode("ascii")
        return f'<img id="fig-{_esc(name)}" alt="{_esc(alt)}" src="data:image/png;base64,{b64}">'


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _finish(fig) -> None:
    """Fixed margins (tight_layout costs seconds on log axes)."""
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.17, top=0.9, wspace=0.32, hspace=0.45)


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 16), b""):
            h.update(block)
    return h.hexdigest()


def loop_gains(plant, controllers, f_hz: np.ndarray) -> dict[str, np.ndarray]:
    """Complex loop gain ``L_i(j 2 pi f)`` per actuator driven by ``controllers``, broken at
    that actuator with the other loops closed, negative-feedback convention:
    ``1/(1 + L_i) = S_i``, the closed-loop map ``ff_u_i -> u_i`` of
    :func:`avis_design.closed_loop.close_loop`.

    ``plant``: labelled StateSpace (signals by name, as ``close_loop`` wires them); ``f_hz``:
    grid in Hz.  Keys in the order the controllers first drive the actuators.  One route with
    the margins and the design figures: the frequency responses of
    :func:`avis_design.margins.loop_at_a_time` of
    :func:`avis_design.margins.wired_loop_transfer` (python-control evaluates them).
    """
    import control

    from avis_design.margins import loop_at_a_time, wired_loop_transfer

    L = wired_loop_transfer(plant, controllers)
    w = 2 * np.pi * np.asarray(f_hz, dtype=float)
    return {u: np.asarray(control.frequency_response(Li, w, squeeze=False).complex)[0, 0]
            for u, Li in zip(L.input_labels, loop_at_a_time(L))}


def _crossover(f: np.ndarray, L: np.ndarray) -> tuple[float, float]:
    """Highest |L| = 1 crossing (linear interpolation in log f) and its phase margin (deg)."""
    mag = np.abs(L)
    above = mag >= 1.0
    idx = np.flatnonzero(above[:-1] & ~above[1:])
    if idx.size == 0:
        return float("nan"), float("nan")
    i = int(idx[-1])
    lf_a, lf_b = np.log(f[i]), np.log(f[i + 1])  # log f and log |L| either side of the crossing
    lm_a, lm_b = np.log(mag[i]), np.log(mag[i + 1])
    x = lf_a + (0 - lm_a) * (lf_b - lf_a) / (lm_b - lm_a)
    fc = float(np.exp(x))
    phase = np.degrees(np.unwrap(np.angle(L)))
    ph = float(np.interp(x, [lf_a, lf_b], [phase[i], phase[i + 1]]))
    pm = ((ph + 180.0) + 180.0) % 360.0 - 180.0
    return fc, pm


def disk_margin_rows(margins) -> list[tuple]:
    """Rows ``(what, channels, alpha, destabilising alpha, gain low, gain high, phase [deg])`` of
    a :class:`~avis_design.design_margins.DesignMargins`: the loop-at-a-time disk margin per
    actuator, the sigma margin and (several actuators) the multiloop disk margin at the plant
    input, and the simultaneous input/output disk margin (NaN where a column does not apply;
    a "not available" row with the reason when the input/output margin is missing)."""
    nan = float("nan")
    lm = margins.loops
    rows = [("loop at a time", a, d.alpha, d.alpha, d.gain_interval[0], d.gain_interval[1], d.phase_margin_deg)
            for a, d in zip(lm.actuators, lm.disk)]
    s = lm.sigma
    rows.append(("all actuators at once: sigma_min(I + L) (actuator units)", ", ".join(lm.actuators), s.beta, nan,
                 s.gain_interval[0], s.gain_interval[1], s.phase_margin_deg))
    if lm.multiloop is not None:
        m = lm.multiloop
        rows.append(("all actuators at once: multiloop disk margin (D-scaled)", ", ".join(lm.actuators), m.alpha, nan,
                     m.gain_interval[0], m.gain_interval[1], m.phase_margin_deg))
    io = margins.io
    chans = ", ".join([*margins.actuators, *margins.outputs])
    if io is None:
        rows.append((f"inputs and outputs at once: not available ({margins.io_note})", chans, nan, nan, nan, nan, nan))
    else:
        rows.append(("inputs and outputs at once: disk margin", chans, io.alpha, io.alpha_upper,
                     io.gain_interval[0], io.gain_interval[1], io.phase_margin_deg))
    return rows


def disk_margin_section(model, controller) -> str:
    """HTML of the disk margins of ``controller`` on ``model``
    (:func:`avis_design.design_margins.design_margins`, balanced disks, sigma = 0): table
    class ``disk-margins``, rows of :func:`disk_margin_rows`; a line for a feedforward
    controller (no loop through the plant)."""
    from avis_design.design_margins import design_margins

    margins = design_margins(model, controller)
    if margins is None:
        return "<p>Disk margins: feedforward controller, no loop through the plant.</p>"
    return ("<p>Disk margins (balanced disk, sigma = 0: every perturbation f in D(alpha) keeps the loop stable; "
            "gain range and phase +- that it guarantees). The input/output margin perturbs every actuator and "
            "every controller input at once; its alpha is guaranteed, the destabilising alpha is the size of a "
            "perturbation that reaches the stability boundary.</p>"
            + _table(["perturbed", "channels", "alpha", "destabilising alpha", "gain low", "gain high",
                      "phase [deg]"], disk_margin_rows(margins), [False, False, True, True, True, True, True],
                     cls="disk-margins"))


def mu_section(mu: dict, figs: "_Figures") -> str:
    """HTML of the mu bounds (``{"f_hz", "upper", "lower"[, "what"]}``) of a design's analysis.

    Robust performance holds on the grid if max upper < 1; the lower bound shows how tight the
    certificate is (a perturbation with that mu exists).
    """
    plt = _plt()
    f = np.asarray(mu["f_hz"], dtype=float)
    up = np.asarray(mu["upper"], dtype=float)
    lo = np.asarray(mu.get("lower", np.zeros_like(up)), dtype=float)
    if not (f.shape == up.shape == lo.shape and f.ndim == 1 and f.size > 1):
        raise ValueError(f"mu curve: f_hz, upper and lower must be 1-D of one length, got {f.shape}, {up.shape}, {lo.shape}")
    fig, ax = plt.subplots(figsize=(7.5, 3.6))
    ax.semilogx(f, up, label="upper bound")
    if np.any(lo > 0):
        ax.semilogx(f, lo, "--", label="lower bound")
    ax.axhline(1.0, color="k", lw=0.6)
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("mu")
    ax.set_title(mu.get("what", "structured singular value"), fontsize=9)
    ax.grid(True, which="major", alpha=0.3)
    ax.legend(fontsize=8)
    _finish(fig)
    k = int(np.argmax(up))
    verdict = "holds" if up[k] < 1 else "is not shown"
    rows = [("peak upper bound", up[k]), ("at [Hz]", f[k]), ("peak lower bound", float(lo.max()))]
    return ('<section id="mu"><h2>mu bounds</h2>'
            f'<p>robust performance {verdict} on the grid ({f.size} points, '
            f'{f.min():.3g}-{f.max():.3g} Hz): peak upper bound {up[k]:.4g}.</p>'
            + _table(["", ""], rows, [False, True], cls="mu") + figs.add(fig, "mu_bounds", "mu bounds")
            + "</section>")


def load_frf(frf):
    """A measurement for the report: a ``MeasuredFRF`` or ``control.FrequencyResponseData`` as
    given, a path (str or Path) read by :func:`avis_design.measured.frf_io.read_frf`."""
    import control

    if isinstance(frf, (str, Path)):
        from avis_design.measured.frf_io import read_frf

        return read_frf(frf)
    if isinstance(getattr(frf, "frd", frf), control.FrequencyResponseData):
        return frf
    from avis_design.validate import InputError

    raise InputError(f"frf: must be a MeasuredFRF, a control.FrequencyResponseData or a file path, got "
                     f"{type(frf).__name__}", "frf")


def measurement_section(model, frf, result, figs: "_Figures") -> str:
    """HTML of section 8 (module docstring): model vs measurement per channel, and with a design
    ``result`` the loop closed on the measurement.  Channels the model does not have are listed
    and skipped; zero frequency is skipped."""
    import control

    from avis_design.measured.frd_check import frd_loop_check, model_on_channels

    plt = _plt()
    frd = getattr(frf, "frd", frf)
    w_all = np.asarray(frd.omega, dtype=float)
    keep = w_all > 0
    w, f = w_all[keep], w_all[keep] / (2 * np.pi)
    H = np.asarray(frd.frdata)[:, :, keep]
    outs, ins = list(frd.output_labels), list(frd.input_labels)
    known_out = set(model.output_names())
    known_in = set(model.inputs) | set(model.floor_inputs)
    mo = [y for y in outs if y in known_out]
    mi = [u for u in ins if u in known_in]
    skipped = [y for y in outs if y not in known_out] + [u for u in ins if u not in known_in]
    parts = [f"<p>Measurement: {_esc(getattr(frf, 'source', '') or 'given FRD')}, {len(outs)} outputs x {len(ins)} "
             f"inputs, {w.size} frequencies {f.min():.4g}-{f.max():.4g} Hz.</p>"]
    if skipped:
        parts.append(f"<p>Not in the model (skipped): {_esc(', '.join(skipped))}.</p>")
    if not mo or not mi:
        parts.append("<p>No measured channel is a model channel: nothing to compare.</p>")
        return '<section id="measurement"><h2>Measurement and model</h2>' + "".join(parts) + "</section>"
    try:
        Pm = model_on_channels(model, mo, mi)
    except ValueError as exc:  # e.g. accelerations with floor displacement inputs are improper
        parts.append(f"<p>The model cannot be evaluated on the measured channels: {_esc(exc)}</p>")
        return '<section id="measurement"><h2>Measurement and model</h2>' + "".join(parts) + "</section>"
    Hm = np.moveaxis(np.asarray(control.frequency_response(Pm, w, squeeze=False).complex)
                     .reshape(len(mo), len(mi), -1), 2, 0)
    rows, chans = [], []
    for a, y in enumerate(mo):
        for b, u in enumerate(mi):
            meas = H[outs.index(y), ins.index(u)]
            mod = Hm[:, a, b]
            floor = 1e-9 * max(float(np.max(np.abs(mod))), 1e-300)
            d = 20 * np.log10(np.maximum(np.abs(meas), floor) / np.maximum(np.abs(mod), floor))
            k = int(np.argmax(np.abs(d)))
            flag = "FLAG" if abs(d[k]) > CHANNEL_TOL_DB else ""
            rows.append((f"{y} / {u}", d[k], f[k], float(np.sqrt(np.mean(d ** 2))), flag))
            chans.append((abs(d[k]), y, u, meas, mod))
    shown = sorted(chans, key=lambda c: -c[0])[:MAX_OVERLAY_CHANNELS]
    fig, axes = plt.subplots(2, len(shown), figsize=(3.3 * len(shown), 5.0), squeeze=False, sharex=True)
    for j, (_, y, u, meas, mod) in enumerate(shown):
        axes[0, j].loglog(f, np.abs(meas), ".", ms=2.5, label="measured")
        axes[0, j].loglog(f, np.abs(mod), "-", lw=0.9, label="model")
        axes[0, j].set_title(f"{y} / {u}", fontsize=8)
        axes[1, j].semilogx(f, np.degrees(np.angle(meas)), ".", ms=2.5)
        axes[1, j].semilogx(f, np.degrees(np.angle(mod)), "-", lw=0.9)
        axes[1, j].set_xlabel("frequency [Hz]")
        for ax in axes[:, j]:
            ax.grid(True, which="major", alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    axes[0, 0].set_ylabel("magnitude [SI]")
    axes[1, 0].set_ylabel("phase [deg]")
    _finish(fig)
    parts.append(f"<p>Largest difference |measured| / |model| per channel on the measured band "
                 f"(FLAG above {CHANNEL_TOL_DB:g} dB); the {len(shown)} channels that differ most are plotted.</p>"
                 + _table(["channel", "max difference [dB]", "at [Hz]", "rms difference [dB]", ""], rows,
                          [False, True, True, True, False], cls="measured-channels")
                 + figs.add(fig, "measurement_overlay", "measured and model frequency responses"))
    if result is not None:
        from avis_design.validate import InputError

        try:
            chk = frd_loop_check(result, frf, model)
        except InputError as exc:
            parts.append(f"<p>Loop on the measurement not checked: {_esc(exc)}</p>")
        else:
            m, r = chk.measured, chk.model
            verdict = "stable" if m.stable else f"unstable ({m.unstable_poles} closed-loop RHP poles)"
            cls = "ok" if m.stable and not m.marginal else "bad"
            parts.append(f'<p>Loop closed on the measurement (broken at the actuators): <b class="{cls}">{verdict}'
                         f"</b> by the Nyquist criterion (open-loop RHP poles of the model loop P = "
                         f"{chk.open_loop_rhp}, encirclements N = {m.encirclements:.3g}"
                         + ("; marginal: the grid is coarse or det(I+L) passes near 0" if m.marginal else "")
                         + "). Margins from the data are upper bounds (grid peaks).</p>")
            lrows = [(a, m.disk_alpha[k], r.disk_alpha[k], m.gain_margin[k], r.gain_margin[k],
                      m.phase_margin_deg[k], r.phase_margin_deg[k]) for k, a in enumerate(m.actuators)]
            lrows.append(("all loops (disk)", m.disk_alpha_all, r.disk_alpha_all, "", "", "", ""))
            parts.append(_table(["actuator", "disk margin measured", "model", "gain margin measured", "model",
                                 "phase margin [deg] measured", "model"], lrows,
                                [False, True, True, True, True, True, True], cls="frd-margins"))
            trows = [(f"{d} -> {y}", float(To.max()), float(Tc.max()), float(r.transmissibility[(d, y)][1].max()))
                     for (d, y), (To, Tc) in m.transmissibility.items()]
            if trows:
                parts.append(_table(["transmissibility", "peak open (measured)", "peak closed (measured)",
                                     "peak closed (model)"], trows, [False, True, True, True], cls="frd-trans"))
            flags = chk.flags or ["measurement and model agree within 3 dB and 20 %"]
            parts.append('<ul class="frd-flags">' + "".join(f"<li>{_esc(x)}</li>" for x in flags) + "</ul>")
            fig, ax = plt.subplots(figsize=(7.5, 3.6))
            for k, a in enumerate(m.actuators):
                line, = ax.loglog(f, np.abs(m.S_diag[:, k]), ".", ms=2, label=f"{a} measured")
                ax.loglog(f, np.abs(r.S_diag[:, k]), "-", lw=0.8, color=line.get_color())
            ax.axhline(1.0, color="k", lw=0.6)
            ax.set_xlabel("frequency [Hz]")
            ax.set_ylabel("|S_ii| (dots: measured, lines: model)")
            ax.grid(True, which="major", alpha=0.3)
            ax.legend(fontsize=6, ncol=2)
            _finish(fig)
            parts.append(figs.add(fig, "frd_sensitivity", "sensitivity per loop on the measurement"))
    return '<section id="measurement"><h2>Measurement and model</h2>' + "".join(parts) + "</section>"


def build_report(rig, controller: str | None = None, out_dir=".", *, fs_hz: float = 10_000.0,
                 method: str = "tustin", f_hz: np.ndarray | None = None, force: bool = False, frf=None) -> dict:
    """Write the report; returns ``{"html": path, "figures": [...], "exports": {fmt: (path, sha256)},
    "modes_hz": array, "seconds": float}``.  ``frf``: a measurement (see :func:`load_frf`) for
    section 8."""
    import control

    from avis_design import designs
    from avis_design.analysis import controllability, observability
    from avis_design.closed_loop import MARGIN_RTOL, close_loop, pole_summary
    from avis_design.frequency import floor_pairs, frequency_curves

    t0 = time.perf_counter()
    plt = _plt()
    rig = rig if isinstance(rig, _rigs.Rig) else _rigs.load(rig)
    out_dir = Path(out_dir)
    page = out_dir / "index.html"
    if page.exists() and not force:
        raise FileExistsError(f"{page} exists; pass force=True (--force) to overwrite")
    out_dir.mkdir(parents=True, exist_ok=True)
    figs = _Figures(out_dir / "figures")
    model = rig.derive("kane")
    modes = model.modes()
    fmin = float(np.min(modes.frequencies_hz[modes.frequencies_hz > 0])) if np.any(modes.frequencies_hz > 0) else 1.0
    fmax = float(np.max(modes.frequencies_hz))
    if f_hz is None:
        f_hz = np.logspace(np.log10(fmin / 20), np.log10(fmax * 20), 800)
    f_hz = np.asarray(f_hz, dtype=float)
    measured_frf = load_frf(frf) if frf is not None else None
    result = designs.design(rig, controller) if controller is not None else None
    ctrls = [result.controller] if result is not None else []
    sections: list[str] = []

    # 1. summary and parameters ------------------------------------------------------
    summary = [("rig", rig.id), ("title", rig.title), ("seed", rig.meta.get("seed", "")), ("rig file", rig.path.name),
               ("derivation", f"{rig.derivation} (Kane)"),
               ("coordinates", ", ".join(f"{c} [{u}]" for c, u in zip(model.coordinates, model.coordinate_units))),
               ("actuator inputs", ", ".join(f"{c} [{u}]" for c, u in zip(model.inputs, model.input_units))),
               ("floor inputs", ", ".join(model.floor_inputs) or "none"),
               ("sensors", ", ".join(f"{s.name} [{s.unit}]" for s in model.sensors) or "none")]
    if result is not None:
        summary.append(("controller", f"{result.controller.kind}: {result.controller.sys.nstates} states, "
                                      f"inputs {result.controller.input_names}, outputs {result.controller.output_names}"))
    sections.append('<section id="summary"><h2>Rig</h2>' + _table(["", ""], summary) + "</section>")
    prow = [(p.name, p.given, p.value, p.unit, p.description, p.source) for p in rig.parameters.values()]
    sections.append('<section id="parameters"><h2>Parameters</h2>'
                    + _table(["name", "rig file", "SI value", "SI unit", "meaning", "source"], prow,
                             [False, False, True, False, False, False], cls="parameters") + "</section>")

    # 2. modes ------------------------------------------------------------------------
    mrows = [(k + 1, f, z) for k, (f, z) in enumerate(zip(modes.frequencies_hz, modes.damping_ratios))]
    n = model.n
    ncol = min(n, 4)
    nrow = int(np.ceil(n / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(2.9 * ncol, 2.4 * nrow), squeeze=False)
    for k in range(nrow * ncol):
        ax = axes.flat[k]
        if k >= n:
            ax.axis("off")
            continue
        shape = modes.shapes[:, k]
        shape = shape / np.max(np.abs(shape))
        ax.bar(range(n), shape, color="tab:blue")
        ax.set_xticks(range(n), model.coordinates, rotation=60, fontsize=7)
        ax.set_ylim(-1.1, 1.1)
        ax.set_title(f"mode {k + 1}: {modes.frequencies_hz[k]:.4g} Hz", fontsize=9)
    _finish(fig)
    sections.append('<section id="modes"><h2>Modes</h2>'
                    + _table(["mode", "f [Hz]", "modal damping zeta"], mrows, [True, True, True], cls="modes")
                    + "<p>Mode shapes (mass-normalised, scaled to a largest entry of 1; mixed units m and rad).</p>"
                    + figs.add(fig, "mode_shapes", "mode shapes") + "</section>")

    # 3. controllability / observability ---------------------------------------------
    measured = list(getattr(rig.derivation_module(), "MEASUREMENTS", model.coordinates))
    sys_ = model.to_statespace(outputs=measured, floor=None)
    ctrb, obsv = controllability(sys_), observability(sys_)
    crow = []
    for mc, mo in zip(ctrb.modes, obsv.modes):
        crow.append((mc.freq_hz, mc.damping, mc.pbh_margin, mc.status, mo.pbh_margin, mo.status))
    verdict = (f'<p>controllable from {", ".join(model.inputs)}: <b class="{"ok" if ctrb.controllable else "bad"}">'
               f"{ctrb.controllable}</b> (rank {ctrb.rank} of {ctrb.n_states}); observable from "
               f'{", ".join(measured)}: <b class="{"ok" if obsv.observable else "bad"}">{obsv.observable}</b> '
               f"(rank {obsv.rank} of {obsv.n_states}).</p>")
    sections.append('<section id="structure"><h2>Controllability and observability</h2>' + verdict
                    + _table(["f [Hz]", "zeta", "PBH margin (actuators)", "controllability",
                              "PBH margin (sensors)", "observability"], crow,
                             [True, True, True, False, True, False], cls="structure") + "</section>")

    # 4. frequency responses ------------------------------------------------------------
    fr_html = []
    if model.floor_inputs:
        pairs = floor_pairs(model, rig.derivation_module())
        open_c = frequency_curves(model, f_hz, pairs=pairs)
        closed_c = frequency_curves(model, f_hz, ctrls, pairs=pairs) if ctrls else None
        fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
        rows = []
        for ax, key, ylabel in ((axes[0], "transmissibility", "|T| [-]"), (axes[1], "compliance", "|C| [m/N, rad/(N m)]")):
            for pair, mag in open_c[key].items():
                line, = ax.loglog(f_hz, mag, "--", label=f"{pair[0]} -> {pair[1]} open loop")
                row = [key, f"{pair[0]} -> {pair[1]}", mag.max(), f_hz[np.argmax(mag)]]
                if closed_c is not None:
                    cm = closed_c[key][pair]
                    ax.loglog(f_hz, cm, "-", color=line.get_color(), label=f"{pair[0]} -> {pair[1]} closed loop")
                    row += [cm.max(), f_hz[np.argmax(cm)]]
                rows.append(row)
            ax.set_xlabel("frequency [Hz]")
            ax.set_ylabel(ylabel)
            ax.set_title(key)
            ax.grid(True, which="major", alpha=0.3)
            ax.legend(fontsize=7)
        _finish(fig)
        head = ["curve", "pair", "peak open", "at [Hz]"] + (["peak closed", "at [Hz]"] if closed_c else [])
        fr_html.append(_table(head, rows, [False, False, True, True, True, True][:len(head)], cls="peaks"))
        fr_html.append(figs.add(fig, "transmissibility_compliance", "transmissibility and compliance"))
    else:
        ol = model.to_statespace(outputs=measured, floor=None)
        # squeeze=False: (outputs, inputs, frequencies) also for one actuator or one measurement
        resp = np.abs(control.frequency_response(ol, 2 * np.pi * f_hz, squeeze=False).complex)
        fig, axes = plt.subplots(1, len(model.inputs), figsize=(4 * len(model.inputs), 3.6), squeeze=False)
        for j, u in enumerate(model.inputs):
            ax = axes[0, j]
            for i, y in enumerate(measured):
                ax.loglog(f_hz, resp[i, j], label=y)
            ax.set_title(f"compliance from {u}")
            ax.set_xlabel("frequency [Hz]")
            ax.grid(True, which="major", alpha=0.3)
            ax.legend(fontsize=7)
        axes[0, 0].set_ylabel("|C| [m/N]")
        _finish(fig)
        fr_html.append("<p>No floor inputs: open-loop compliance from each actuator to each measurement.</p>")
        fr_html.append(figs.add(fig, "compliance", "open-loop compliance"))
    sections.append('<section id="frequency"><h2>Transmissibility and compliance</h2>' + "".join(fr_html) + "</section>")

    exports: dict[str, tuple[str, str]] = {}
    if result is not None:
        # 5. Bode per loop ------------------------------------------------------------
        plant = model.to_statespace(outputs=model.output_names(), floor=None)
        gains = loop_gains(plant, ctrls, f_hz)
        fig, axes = plt.subplots(2, len(gains), figsize=(4.2 * len(gains), 5.4), squeeze=False, sharex=True)
        lrows = []
        for j, (u, L) in enumerate(gains.items()):
            fc, pm = _crossover(f_hz, L)
            S = 1.0 / (1.0 + L)
            lrows.append((u, fc, pm, np.abs(L).max(), np.abs(S).max()))
            axes[0, j].loglog(f_hz, np.abs(L), label="|L|")
            axes[0, j].loglog(f_hz, np.abs(S), label="|S| = |1/(1+L)|")
            axes[0, j].legend(fontsize=7)
            axes[0, j].axhline(1.0, color="k", lw=0.6)
            axes[0, j].set_title(f"loop at {u}", fontsize=9)
            axes[1, j].semilogx(f_hz, np.degrees(np.unwrap(np.angle(L))))
            axes[1, j].set_xlabel("frequency [Hz]")
            for ax in axes[:, j]:
                ax.grid(True, which="major", alpha=0.3)
                if np.isfinite(fc):
                    ax.axvline(fc, color="tab:red", lw=0.6)
        axes[0, 0].set_ylabel("|L|, |S|")
        axes[1, 0].set_ylabel("phase L [deg]")
        _finish(fig)
        cl = close_loop(plant, ctrls)
        ps = pole_summary(cl, passive=result.open_loop)
        rel = ""
        if ps.margin_verdict:
            rel = (f", {ps.relative_margin:.2g} of the slowest passive rate {ps.scale:.4g} 1/s: relative margin "
                   f'<b class="{"bad" if ps.margin_verdict == "marginal" else "ok"}">{ps.margin_verdict}</b> '
                   f"(marginal below {MARGIN_RTOL:g})")
        sections.append('<section id="bode"><h2>Sensitivity and Bode plots per loop</h2>'
                        "<p>Loop gain broken at each actuator with the other loops closed (L = 1/S - 1), "
                        "and that loop's sensitivity S; 1/max|S| is the distance of L to -1.</p>"
                        + _table(["actuator", "crossover [Hz]", "phase margin [deg]", "max |L|", "max |S|"], lrows,
                                 [False, True, True, True, True], cls="loops")
                        + f'<p>closed loop stable: <b class="{"ok" if ps.stable else "bad"}">{ps.stable}</b>, '
                          f"stability margin {ps.stability_margin:.4g} 1/s{rel}</p>"
                        + (disk_margin_section(model, result.controller) if ps.stable else "")
                        + figs.add(fig, "bode_loops", "Bode plots per loop")
                        + f"<pre>{_esc(result.report())}</pre></section>")

        mu = result.curves.get("mu")
        if mu is not None:
            sections.append(mu_section(mu, figs))

        # 6. time responses ----------------------------------------------------------
        t_end = 8.0 / fmin
        t = np.linspace(0.0, t_end, 1500)
        acts = [u for u in model.inputs if f"ff_{u}" in cl.input_labels]
        fig, axes = plt.subplots(1, len(acts), figsize=(4.2 * len(acts), 3.4), squeeze=False)
        for j, u in enumerate(acts):
            ax = axes[0, j]
            # squeeze=False: outputs (coordinates, 1 input, time) also for a single coordinate
            r_open = control.step_response(plant[[plant.output_labels.index(c) for c in model.coordinates],
                                                 [plant.input_labels.index(u)]], t, squeeze=False)
            r_cl = control.step_response(cl[[cl.output_labels.index(c) for c in model.coordinates],
                                            [cl.input_labels.index(f"ff_{u}")]], t, squeeze=False)
            for i, c in enumerate(model.coordinates):
                line, = ax.plot(t, r_open.outputs[i, 0], "--", lw=0.8)
                ax.plot(t, r_cl.outputs[i, 0], "-", color=line.get_color(), label=c)
            ax.set_title(f"unit step of {u} (dashed: open loop)", fontsize=9)
            ax.set_xlabel("t [s]")
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=7)
        _finish(fig)
        sections.append('<section id="time"><h2>Time responses</h2>' + figs.add(fig, "step_responses", "step responses")
                        + "</section>")

        # 7. exports -------------------------------------------------------------------
        from avis_design import export

        paths = export.write(result.controller, out_dir / "export", fs_hz=fs_hz, method=method, force=force,
                             basename=f"{result.rig}_{result.controller.kind}")
        erows = []
        for fmt, path in paths.items():
            digest = _sha256(path)
            exports[fmt] = (str(path), digest)
            erows.append((fmt, f"export/{path.name}", path.stat().st_size, digest))
        payload = export.read_json(paths["json"]).document.get("sha256", "") if "json" in paths else ""
        sections.append('<section id="exports"><h2>Exported files</h2>'
                        f"<p>Discretised at {fs_hz:g} Hz ({_esc(method)}); sha256 of each file as written. "
                        f"Controller file payload sha256: <code>{_esc(payload)}</code></p>"
                        + _table(["format", "file", "bytes", "sha256"], erows, [False, False, True, False],
                                 cls="exports") + "</section>")
    else:
        sections.append('<section id="exports"><h2>Exported files</h2><p>No controller given: nothing exported.</p>'
                        "</section>")

    if measured_frf is not None:
        sections.append(measurement_section(model, measured_frf, result, figs))

    title = f"avis_design report: {rig.id}" + (f" with {controller}" if controller else "")
    from avis_design.export import toolkit_version

    doc = ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
           f"<title>{_esc(title)}</title><style>{_STYLE}</style><script>{_SCRIPT}</script></head>\n<body>"
           f"<h1>{_esc(title)}</h1><p>avis_design {_esc(toolkit_version())}, generated "
           f"{time.strftime('%Y-%m-%d %H:%M:%S %Z')}.</p>\n" + "\n".join(sections) + "\n</body></html>\n")
    from avis_design.atomic import atomic_write

    atomic_write(page, lambda fh: fh.write(doc), force=True)
    return {"html": page, "figures": [out_dir / "figures" / f"{n}.png" for n in figs.names], "exports": exports,
            "modes_hz": modes.frequencies_hz, "seconds": time.perf_counter() - t0}


def report_command(rig: str, controller: str | None = None, out_dir=".", *, fs_hz: float = 10_000.0,
                   method: str = "tustin", force: bool = False, echo: Callable[[str], None] = print,
                   frf=None) -> Path:
    """``avis-design report RIG [--controller KIND] -o OUT_DIR [--fs HZ] [--method M] [--force] [--frf FILE]``."""
    res = build_report(rig, controller, out_dir, fs_hz=fs_hz, method=method, force=force, frf=frf)
    echo(f"report: {res['html']} ({len(res['figures'])} figures, {len(res['exports'])} exported files, "
         f"{res['seconds']:.1f} s)")
    for fmt, (path, digest) in res["exports"].items():
        echo(f"  {fmt:4s} {path}  sha256 {digest}")
    return res["html"]
