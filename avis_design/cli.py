"""The ``avis-design`` command line: rigs, derive, check, design, export, frf, identify, verify, sweep, report, demo.

Wherever a command takes a rig, it takes a built-in rig id or the path of a rig file
(``docs/rig_file.md``); the rig is loaded once and the loaded rig is what the command
works on.  ``--trust-derivation`` lets a rig file name its own Python derivation module
(otherwise only the project's ``derivations`` package is accepted).

Exit codes: 0 success; 1 the work ran but its verdict is negative (a check failed, a
design is unstable or was refused, a design failed numerically: no H-infinity controller,
a solver failure, a diverged adaptation, an error raised inside numpy/scipy/python-control
during the design; verification failed); 2 bad input (unknown rig, a
rig or controller file that cannot be read or is invalid -- the message names the file --,
bad option, a design not applicable to the rig, a broken design plug-in); 3 internal error
(a bug: the message says so, ``--debug`` shows the traceback).
Errors print one line without a traceback unless ``--debug`` is given.
click parses; the work is done by the library functions this module calls.
"""

from __future__ import annotations

import functools
import json
import sys
import time
from pathlib import Path

import click

from avis_design.atomic import atomic_write

EXIT_OK, EXIT_VERDICT, EXIT_INPUT, EXIT_INTERNAL = 0, 1, 2, 3

#: refusals of an argument by the library (exit 2), checked first: e.g. a SynthesisError
#: that is also an InputError is bad input
_INPUT_REFUSALS = (("avis_design.validate", "InputError"),)
#: numerical failures of a design or an export (exit 1), as (module, class): matched only
#: if that module is loaded (an exception of a class never imported cannot occur)
_NUMERICAL_FAILURES = (
    ("avis_design.synthesis.hinfinity", "SynthesisError"),
    ("avis_design.synthesis.lmi", "LMIError"),
    ("avis_design.adaptive.fxlms", "DivergenceError"),
    ("avis_design.adaptive.feaf", "FeAFDiverged"),
    ("avis_design.runtime.adaptive", "AdaptationDiverged"),
    ("avis_design.export.writer", "UnstableControllerError"),
    ("numpy.linalg", "LinAlgError"),
)
#: bad input that is not a ValueError or OSError (exit 2)
_INPUT_FAILURES = (("avis_design.designs", "DesignPluginError"),)


class VerdictError(Exception):
    """The command ran but the result is negative (exit code 1)."""


class InputError(Exception):
    """Bad input found by the CLI, e.g. a file that cannot be read (exit code 2); names the file."""


class DesignFailure(Exception):
    """A design that failed inside the numerical libraries it calls (exit code 1)."""


def _raised_in_project(exc: BaseException, also: tuple[str, ...] = ()) -> bool:
    """True if ``exc`` was raised by this project's code (avis_design, derivations) or by the
    modules ``also`` (a plug-in's design, a rig's own derivation), not by a library they
    call: the innermost frame of the traceback decides."""
    if exc.__traceback__ is None:
        return True
    origin = _origin(exc)
    return origin.split(".")[0] in ("avis_design", "derivations") or origin in also


def _origin(exc: BaseException) -> str:
    """The module in which ``exc`` was raised (innermost traceback frame)."""
    tb = exc.__traceback__
    while tb is not None and tb.tb_next is not None:
        tb = tb.tb_next
    return str(tb.tb_frame.f_globals.get("__name__", "?")) if tb is not None else "?"


def _loaded_classes(names) -> tuple[type, ...]:
    out = []
    for module, name in names:
        cls = getattr(sys.modules.get(module), name, None)
        if isinstance(cls, type):
            out.append(cls)
    return tuple(out)


def _file_message(path, exc: BaseException) -> str:
    """``"<path>: <what is wrong>"`` for a file that could not be loaded."""
    if isinstance(exc, UnicodeDecodeError):
        detail = f"not UTF-8 text (byte {exc.start}: {exc.reason})"
    elif isinstance(exc, RecursionError):
        detail = "nested too deeply to read"
    elif isinstance(exc, OSError):
        detail = f"cannot read: {exc.strerror or exc}"
    else:
        detail = str(exc)
        if str(path) in detail:
            return detail
    return f"{path}: {detail}"


def _progress(msg: str) -> "_Step":
    return _Step(msg)


class _Step:
    """Prints 'msg ...' then 'done (x.x s)' on stderr: progress for steps that take time."""

    def __init__(self, msg: str):
        self.msg = msg

    def __enter__(self):
        self.t0 = time.perf_counter()
        click.echo(f"  {self.msg} ...", err=True, nl=False)
        return self

    def __exit__(self, exc_type, *exc):
        dt = time.perf_counter() - self.t0
        click.echo(" failed" if exc_type else f" done ({dt:.1f} s)", err=True)
        return False


def _handle_errors(fn):
    """Exit codes of the module docstring; one line per error, tracebacks with ``--debug``."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        ctx = click.get_current_context()
        debug = ctx.find_root().params.get("debug", False)
        try:
            return fn(*args, **kwargs)
        except VerdictError as exc:
            click.echo(f"avis-design: {exc}", err=True)
            ctx.exit(EXIT_VERDICT)
        except click.exceptions.Exit:
            raise
        except Exception as exc:
            if debug:
                raise
            if isinstance(exc, _loaded_classes(_INPUT_REFUSALS)):
                click.echo(f"avis-design: error: {exc}", err=True)
                ctx.exit(EXIT_INPUT)
            if isinstance(exc, (DesignFailure,) + _loaded_classes(_NUMERICAL_FAILURES)):
                click.echo(f"avis-design: failed: {exc.__class__.__name__}: {exc}", err=True)
                ctx.exit(EXIT_VERDICT)
            if isinstance(exc, (InputError, ValueError, OSError) + _loaded_classes(_INPUT_FAILURES)):
                click.echo(f"avis-design: error: {exc}", err=True)
                ctx.exit(EXIT_INPUT)
            click.echo(f"avis-design: internal error: {exc.__class__.__name__}: {exc} (a bug; rerun with --debug "
                       "for the traceback)", err=True)
            ctx.exit(EXIT_INTERNAL)
    return wrapper


def _load_rig(spec: str):
    """The rig ``spec`` names (a rig id or a rig-file path), loaded once for the command.

    Any refusal is bad input naming the file: the loader's own errors, and a file that
    cannot be read (OSError, not UTF-8, nested too deeply).
    """
    from avis_design import rigs

    trust = click.get_current_context().find_root().params.get("trust_derivation", False)
    try:
        return rigs.load(spec, trust_derivation=trust)
    except (ValueError, OSError, RecursionError) as exc:
        raise InputError(_file_message(spec, exc)) from exc


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.option("--debug", is_flag=True, help="Show full tracebacks on errors.")
@click.option("--trust-derivation", "trust_derivation", is_flag=True,
              help="allow the rig file's own Python derivation module beside it to run")
@click.version_option(package_name="avis_design")
def main(debug: bool, trust_derivation: bool) -> None:
    """Active vibration isolation: derive, check, design and export controllers."""


@main.command("rigs")
@_handle_errors
def rigs_cmd() -> None:
    """List the built-in rigs."""
    from avis_design import rigs

    for name in rigs.names():
        rig = _load_rig(name)
        click.echo(f"{rig.id:20s} {rig.title}")


def _echo_designs(rig, kinds) -> None:
    from avis_design import designs, rigs

    if isinstance(rig, str):  # loaded once for every kind's applicability check
        rig = rigs.load(rig)
    for kind in kinds:
        source = designs.design_source(rig, kind)
        tag = "[generic] " if source == "generic" else ""
        click.echo(f"  {kind:14s} {tag}{designs.summary(rig, kind)}")
        reason = designs.applicability(rig, kind)
        if reason:
            click.echo(f"  {'':14s} not applicable: {reason}")
            continue
        opts = [f"{name}={default!r}" for name, default in designs.design_options(rig, kind).items()
                if name != "model"]  # model: a programmatic hook, not a CLI option
        if opts:
            click.echo(f"  {'':14s} options: {', '.join(opts)}")


@main.command("designs")
@click.argument("rig", required=False)
@_handle_errors
def designs_cmd(rig: str | None) -> None:
    """List the ready designs (of RIG, a rig id or a rig file; or of every rig, and the generic
    ones) with their options and defaults."""
    from avis_design import designs

    if rig is not None:
        r = _load_rig(rig)
        click.echo(r.id)
        _echo_designs(r, designs.available(r))
        return
    for rig_id, kinds in designs.available().items():
        click.echo(rig_id)
        _echo_designs(rig_id, kinds)
    generic = designs.generic_kinds()
    if generic:
        click.echo("generic (any rig; refused with the reason where the rig lacks what they need)")
        for kind in generic:
            click.echo(f"  {kind:14s} {designs.summary(None, kind)}")


#: the "conventions" entry of the JSON model document (``derive --format json``, ``demo``)
MODEL_JSON_CONVENTIONS = {
    "equation": "M q'' + D q' + K q = B F + K0 x0 + D0 x0'",
    "sensors": "y = Cq q + Cv q' + Ca q'' + C0q x0 + C0v x0' per sensor; Cq, Cv, Ca: one entry per "
               "coordinate, C0q, C0v: one entry per floor input (relative sensors); every row is written, "
               "a row the sensor does not have as zeros",
    "entries": "sympy expressions as strings in the rig's parameter symbols (values: 'parameters', SI)",
}


def model_document(model) -> dict:
    """The JSON-ready description of a derived model: :meth:`MechanicalModel.to_dict` (every
    sensor's five rows) and the ``conventions`` entry :data:`MODEL_JSON_CONVENTIONS`."""
    doc = model.to_dict()
    doc["conventions"] = dict(MODEL_JSON_CONVENTIONS)
    return doc


@main.command()
@click.argument("rig")
@click.option("--method", type=click.Choice(["kane", "newton"]), default="kane", show_default=True)
@click.option("--format", "fmt", type=click.Choice(["text", "latex", "json"]), default="text", show_default=True)
@_handle_errors
def derive(rig: str, method: str, fmt: str) -> None:
    """Derive the linear model M, D, K, B, K0, D0 of RIG (a rig id or a rig file).

    ``--format json``: matrices, coordinates, inputs, parameter values and every sensor's rows
    y = Cq q + Cv q' + Ca q'' + C0q x0 + C0v x0' (the document's ``conventions`` entry says so).
    """
    r = _load_rig(rig)
    with _progress(f"deriving {r.id} ({method})"):
        model = r.derive(method)
    if fmt == "text":
        click.echo(model.to_text())
    elif fmt == "latex":
        click.echo(model.to_latex())
    else:
        click.echo(json.dumps(model_document(model), indent=2))


def _check_reports(r):
    """(snapshot, controllability, observability) of the rig's Kane model at its values.

    The numpy-only snapshot is cached on disk (keyed on the rig file, the derivation sources
    and the package versions), so a warm ``check`` imports neither sympy nor the derivation.
    """
    from avis_design.analysis import controllability, observability

    snap = r.snapshot("kane")
    sys_ = snap.state_space_arrays(outputs=list(snap.measurements), floor=None)
    return snap, controllability(sys_), observability(sys_)


@main.command()
@click.argument("rig")
@_handle_errors
def check(rig: str) -> None:
    """Controllability (actuators) and observability (sensors) of RIG, mode by mode."""
    r = _load_rig(rig)
    with _progress(f"checking {r.id}"):
        model, ctrb, obsv = _check_reports(r)
    click.echo(f"{r.id}: inputs {list(model.inputs)}")
    click.echo(str(ctrb))
    click.echo("")
    click.echo(str(obsv))
    verdict = _mode_verdict(r, model, ctrb, obsv)
    if verdict.hidden or verdict.declared_but_reached:
        click.echo("")
        click.echo("modes by dominant coordinate:")
        for line in verdict.lines():
            click.echo(line)
    if not verdict.ok:
        raise VerdictError(f"{r.id}: not controllable and observable from the actuators and sensors")


def _mode_verdict(r, snap, ctrb, obsv):
    """Hidden modes named by their dominant coordinate, the rig's ``[rig] uncontrolled`` accepted."""
    from avis_design.analysis import dominant_coordinates, mode_verdict

    declared = r.meta.get("uncontrolled", [])
    if not (isinstance(declared, list) and all(isinstance(c, str) for c in declared)):
        raise ValueError(f"{r.path}: field 'rig.uncontrolled' must be a list of coordinate names")
    unknown = [c for c in declared if c not in snap.coordinates]
    if unknown:
        raise ValueError(f"{r.path}: field 'rig.uncontrolled' names {unknown}, not coordinates of the rig "
                         f"{list(snap.coordinates)}")
    arr = snap.state_space_arrays(outputs=list(snap.measurements), floor=None)
    M = snap.numbers.M
    names_c = dominant_coordinates(arr.A, M, snap.coordinates, ctrb.modes)
    names_o = dominant_coordinates(arr.A, M, snap.coordinates, obsv.modes)
    return mode_verdict(ctrb, obsv, names_c, names_o, declared)


def _sampled_data(r, result, fs: float, method: str, delay: int, allow_unstable: str | None = None):
    """The loop as it will run (ZOH plant, discretised controller, computation delay) on the
    loaded rig R; refuse if unstable."""
    from avis_design.discrete_check import sampled_data_check

    check = sampled_data_check(r.derive("kane"), [result.controller], fs, method=method, delay_samples=delay)
    click.echo(check.line())
    if not check.stable and allow_unstable is None:
        raise VerdictError(f"{result.controller.kind} on {r.id} is unstable as a sampled-data loop at {fs:g} Hz "
                           f"with a {delay}-sample delay; raise --fs, or lower the design's gain; nothing written")
    return check


def _loop_margin_lines(r, result) -> list[str]:
    """The loop-margin lines of the report.  The inputs were accepted when the design was
    built, so a ValueError here is a numerical failure of the margin computation on our
    own design (exit 1), not bad input."""
    from avis_design.margins import rig_loop_margins
    from avis_design.validate import InputError as LibraryInputError

    try:
        lm = rig_loop_margins(r.derive("kane"), result.controller)
    except LibraryInputError:
        raise
    except (ValueError, ArithmeticError) as exc:
        raise DesignFailure(f"loop margins of {result.controller.kind} on {r.id}: "
                            f"{exc.__class__.__name__} in {_origin(exc)}: {exc}") from exc
    return lm.lines() if lm is not None else ["margins: feedforward controller, no loop through the plant"]


def _write_design(result, out: Path, fs: float, method: str, force: bool, extra: list[str] = (), rig=None) -> dict:
    """Controller files, the text report and (given the rig) the design figures, into OUT."""
    from avis_design import export
    from avis_design.design_figures import figure_paths, write_design_figures

    if rig is not None and not force:  # refuse before anything is written
        taken = [p for p in figure_paths(result, out).values() if p.exists()]
        if taken:
            raise FileExistsError(f"{taken[0]} exists; use --force to overwrite")
    out.mkdir(parents=True, exist_ok=True)
    paths = export.write(result.controller, out, fs_hz=fs, method=method, force=force,
                         basename=f"{result.rig}_{result.controller.kind}")
    report = out / f"{result.rig}_{result.controller.kind}_report.txt"
    if report.exists() and not force:
        raise FileExistsError(f"{report} exists; use --force to overwrite")
    text = "\n".join([result.report(), *extra]) + "\n"
    atomic_write(report, lambda fh: fh.write(text), force=True)
    paths["report"] = report
    if rig is not None:
        paths.update({f"png_{k}": v for k, v in write_design_figures(result, rig, out, force=force).items()})
    return paths


def _build_design(r, kind: str, fs: float | None, options) -> tuple:
    """Design KIND for the loaded rig R with the CLI's options; returns (result, sample rate in Hz).

    A ValueError raised inside a library the design calls (numpy, scipy, python-control...)
    is a numerical failure of the design (:class:`DesignFailure`, exit 1); one raised by the
    project's code, the design's own module or the rig's derivation is a refusal of the
    input (exit 2).

    The rate: ``--fs`` if given (and passed on to designs that take ``fs_hz``), else the
    design's own rate (its ``fs_hz`` default), else its ``min_sample_rate_hz`` figure, else
    10 kHz.
    """
    from avis_design import designs

    opts = designs.parse_options(r, kind, options)
    own = designs.sample_rate_hz(r, kind, opts)
    if fs is not None and own is not None:
        if "fs_hz" in opts and float(opts["fs_hz"]) != fs:
            raise ValueError(f"--fs {fs:g} and --option fs_hz={opts['fs_hz']} disagree; give one")
        opts["fs_hz"] = fs
    with _progress(f"designing {kind} for {r.id}"):
        try:
            result = designs.design(r, kind, **opts)
        except ValueError as exc:  # the project's ValueErrors are refusals; a library's, numerical failures
            fn = designs.design_function(r, kind)
            modules = (getattr(getattr(fn, "generic", fn), "__module__", ""), r.derivation)
            if _raised_in_project(exc, modules):
                raise
            raise DesignFailure(f"{kind} on {r.id}: {exc.__class__.__name__} in {_origin(exc)}: {exc}") from exc
    if fs is None:
        fs = own or float(result.figures.get("min_sample_rate_hz", designs.DEFAULT_SAMPLE_RATE_HZ))
    return result, fs


_FS_HELP = "Sample rate of the export [Hz]; default: the design's own rate, else 10 kHz."
_FRF_HELP = ("Measured FRF file (.csv, .mat, .npz, .uff; docs/frf_files.md): overlay model and measurement, "
             "and check the loop with the measured plant in place of the model.")


def _read_measurement(path: Path | None):
    """The measured FRF of ``--frf``, read before any design work (a bad file is refused first)."""
    if path is None:
        return None
    from avis_design.measured import read_frf

    return read_frf(path)


def _reduced(r, result, order: int | None):
    """``--reduce N``: the design with its controller reduced to N states (balanced
    truncation, :func:`avis_design.synthesis.reduce_wired_controller`), the closed loop
    re-checked on the rig's model; the change of the loop's four-block norm is printed."""
    if order is None:
        return result
    import dataclasses

    from avis_design.closed_loop import close_loop, pole_summary
    from avis_design.synthesis import reduce_wired_controller
    from avis_design.validate import integer

    order = integer(order, "--reduce", minimum=1)
    ctrl = result.controller
    outputs = [y[2:] if y.startswith("e_") else y for y in ctrl.input_names]
    plant = r.derive("kane").to_statespace(outputs=outputs, floor=None)
    with _progress(f"reducing the controller from {ctrl.sys.nstates} to {order} states"):
        reduced, red = reduce_wired_controller(plant, ctrl, order)
    click.echo(red.summary())
    ol = pole_summary(plant)
    return dataclasses.replace(result, controller=reduced, open_loop=ol,
                               closed_loop=pole_summary(close_loop(plant, [reduced]), passive=ol),
                               figures={**result.figures, **{k: v for k, v in reduced.figures.items()
                                                             if k.startswith("reduc")}})


def _measured_loop_lines(r, result, measured) -> list[str]:
    """The loop closed on the measured plant, compared with the model (``--frf``)."""
    if measured is None:
        return []
    from avis_design.measured.frd_check import frd_loop_check

    with _progress("checking the loop on the measurement"):
        return frd_loop_check(result, measured, r.derive("kane")).lines()
_OPTION_HELP = "Design option NAME=VALUE (repeatable), e.g. -O zeta=0.4; see `avis-design designs`."


@main.command()
@click.argument("rig")
@click.option("--controller", "kind", required=True, help="Design to build (skyhook, pid, ...).")
@click.option("--fs", "fs", type=float, default=None, help=_FS_HELP)
@click.option("-O", "--option", "options", multiple=True, metavar="NAME=VALUE", help=_OPTION_HELP)
@click.option("--method", type=click.Choice(["tustin", "zoh", "matched"]), default="tustin", show_default=True)
@click.option("--delay", type=int, default=1, show_default=True, help="Computation delay [samples] of the sampled-data check.")
@click.option("-o", "--out", "out", type=click.Path(path_type=Path), required=True, help="Output directory.")
@click.option("--force", is_flag=True, help="Overwrite existing files.")
@click.option("--frf", "frf", type=click.Path(path_type=Path), default=None, help=_FRF_HELP)
@click.option("--reduce", "reduce_to", type=int, default=None, metavar="N",
              help="Reduce the controller to N states (balanced truncation) and re-check the loop.")
@_handle_errors
def design(rig: str, kind: str, fs: float | None, options, method: str, delay: int, out: Path, force: bool,
           frf: Path | None, reduce_to: int | None) -> None:
    """Design a controller for RIG, check it in closed loop and export it to OUT."""
    measured = _read_measurement(frf)
    r = _load_rig(rig)
    result, fs = _build_design(r, kind, fs, options)
    result = _reduced(r, result, reduce_to)
    click.echo(result.report())
    if not result.closed_loop.stable:
        raise VerdictError(f"{kind} design for {r.id} is unstable in closed loop; nothing written")
    check = _sampled_data(r, result, fs, method, delay)
    margins = _loop_margin_lines(r, result) + _measured_loop_lines(r, result, measured)
    click.echo("\n".join(margins))
    with _progress(f"exporting at {fs:g} Hz ({method})"):
        paths = _write_design(result, out, fs, method, force, [check.line(), *margins], rig=r)
    for fmt, path in paths.items():
        click.echo(f"wrote {fmt:6s} {path}")


@main.command()
@click.argument("rig")
@click.option("--controller", "kind", required=True, help="Design to export (see `design`).")
@click.option("--fs", "fs", type=float, default=None, help=_FS_HELP)
@click.option("-O", "--option", "options", multiple=True, metavar="NAME=VALUE", help=_OPTION_HELP)
@click.option("--method", type=click.Choice(["tustin", "zoh", "matched"]), default="tustin", show_default=True)
@click.option("--prewarp", "prewarp_hz", type=float, default=None, help="Tustin pre-warp frequency [Hz].")
@click.option("--realization", type=click.Choice(["ss", "sos"]), default="ss", show_default=True)
@click.option("--formats", default="json,h,mat,npz", show_default=True, help="Comma-separated: json, h, mat, npz.")
@click.option("--allow-unstable", "allow_unstable", default=None, metavar="REASON",
              help="Export an unstable controller (or loop); the reason is recorded in the file.")
@click.option("--delay", type=int, default=1, show_default=True, help="Computation delay [samples] of the sampled-data check.")
@click.option("-o", "--out", "out", type=click.Path(path_type=Path), required=True)
@click.option("--force", is_flag=True, help="Overwrite existing files.")
@click.option("--reduce", "reduce_to", type=int, default=None, metavar="N",
              help="Reduce the controller to N states (balanced truncation) and re-check the loop.")
@_handle_errors
def export(rig, kind, fs, options, method, prewarp_hz, realization, formats, allow_unstable, delay, out, force,
           reduce_to) -> None:
    """Design KIND for RIG and export it with full control over the file formats."""
    from avis_design import export as exporter

    r = _load_rig(rig)
    result, fs = _build_design(r, kind, fs, options)
    result = _reduced(r, result, reduce_to)
    if reduce_to is not None and not result.closed_loop.stable and allow_unstable is None:
        raise VerdictError(f"{kind} on {r.id} reduced to {reduce_to} states is unstable in closed loop; "
                           "keep more states; nothing written")
    fmts = tuple(x.strip() for x in formats.split(",") if x.strip())
    _sampled_data(r, result, fs, method, delay, allow_unstable)
    out.mkdir(parents=True, exist_ok=True)
    with _progress(f"exporting at {fs:g} Hz ({method}, {realization})"):
        paths = exporter.write(result.controller, out, fs_hz=fs, method=method, formats=fmts, realization=realization,
                               force=force, allow_unstable=allow_unstable, prewarp_hz=prewarp_hz)
    for fmt, path in paths.items():
        click.echo(f"wrote {fmt:6s} {path}")


@main.command("frf")
@click.argument("rig")
@click.option("-o", "--out", "out", type=click.Path(path_type=Path), required=True,
              help="Output file; the format follows the suffix (.csv, .mat, .npz, .uff) unless --format says.")
@click.option("--format", "fmt", type=click.Choice(["csv", "mat", "npz", "uff"]), default=None)
@click.option("--f-min", "f_min", type=float, default=1.0, show_default=True, help="Lowest frequency [Hz].")
@click.option("--f-max", "f_max", type=float, default=1000.0, show_default=True, help="Highest frequency [Hz].")
@click.option("--points", type=int, default=400, show_default=True, help="Log-spaced frequencies.")
@click.option("--input", "inputs", multiple=True, help="Input (actuator or floor input); default: every actuator.")
@click.option("--output", "outputs", multiple=True, help="Output; default: the rig's measured signals.")
@click.option("--force", is_flag=True, help="Overwrite an existing file.")
@_handle_errors
def frf_cmd(rig, out, fmt, f_min, f_max, points, inputs, outputs, force) -> None:
    """Write the model FRF of RIG (outputs per inputs, SI units) to OUT."""
    import numpy as np

    from avis_design.measured import frf_format, model_frf, write_frf
    from avis_design.validate import integer, real

    fmt = frf_format(out, fmt)  # a suffix that names no format is refused before any work
    f_min = real(f_min, "--f-min", positive=True)
    f_max = real(f_max, "--f-max", minimum=f_min)
    points = integer(points, "--points", minimum=2, maximum=100_000)
    r = _load_rig(rig)
    with _progress(f"computing the FRF of {r.id}"):
        frf = model_frf(r, np.geomspace(f_min, f_max, points), inputs=list(inputs) or None,
                        outputs=list(outputs) or None)
    path = write_frf(frf, out, format=fmt, force=force)
    click.echo(f"wrote {path}: {len(frf.outputs)} outputs x {len(frf.inputs)} inputs, {points} frequencies "
               f"{f_min:g} to {f_max:g} Hz")


@main.command("identify")
@click.argument("rig")
@click.option("--frf", "frf_path", type=click.Path(path_type=Path), required=True,
              help="Measured FRF file (.csv, .mat, .npz, .uff; docs/frf_files.md).")
@click.option("--param", "params", multiple=True, required=True, help="Rig parameter to fit (repeatable).")
@click.option("-o", "--out", "out", type=click.Path(path_type=Path), default=None,
              help="Write the rig file with the fitted values (source = 'identified: ...').")
@click.option("--fit", type=click.Choice(["logmag-phase", "complex"]), default="logmag-phase", show_default=True)
@click.option("--method", type=click.Choice(["gauss-newton", "ipopt"]), default="gauss-newton", show_default=True)
@click.option("--weights", type=click.Choice(["coherence"]), default=None, help="Weight by the file's coherence.")
@click.option("--no-bounds", "no_bounds", is_flag=True,
              help="Fit without the bounds the rig file's spreads give.")
@click.option("--allow-bound", "allow_bound", is_flag=True,
              help="Accept a fit that stops on a spread bound (written with source '... ended on spread bound ...').")
@click.option("--force", is_flag=True, help="Overwrite an existing output file.")
@_handle_errors
def identify_cmd(rig, frf_path, params, out, fit, method, weights, no_bounds, allow_bound, force) -> None:
    """Fit parameters of RIG to the measured FRF and (with -o) write the identified rig file.

    A fit that stops on a bound of a parameter's spread is not an estimate: exit 1 and nothing
    written, unless --allow-bound (--no-bounds fits without the spreads' bounds).
    """
    import warnings

    from avis_design.measured.identify import SpreadBoundError, identify_files

    trust = click.get_current_context().find_root().params.get("trust_derivation", False)
    if out is not None and out.exists() and not force:
        raise FileExistsError(f"{out} exists; use --force to overwrite")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with _progress(f"fitting {', '.join(params)}"):
            try:
                result = identify_files(rig, str(frf_path), list(params), None if out is None else str(out),
                                        fit=fit, method=method, weights=weights, force=force,
                                        trust_derivation=trust, bounds=not no_bounds, allow_bound=allow_bound)
            except SpreadBoundError as exc:
                result = exc.result
    click.echo(result.summary())  # carries the fit's own warnings
    for w in caught:
        if str(w.message) not in result.warnings:
            click.echo(f"warning: {w.message}", err=True)
    if result.at_bound and not allow_bound:
        names = ", ".join(result.at_bound)
        raise VerdictError(f"{names}: the fit stopped at the edge of the rig file's spread, so the value is a "
                           f"bound, not an estimate{'; nothing written' if out is not None else ''}. Widen the "
                           "spread, fit without bounds (--no-bounds), or accept it marked as a bound (--allow-bound)")
    if out is not None:
        click.echo(f"wrote {out}")


@main.command()
@click.argument("file", type=click.Path(path_type=Path))
@_handle_errors
def verify(file: Path) -> None:
    """Load FILE, validate it, replay an impulse and a chirp, compare with the design.

    A file that cannot be read or is not a valid controller file is bad input (exit 2).
    """
    from avis_design import runtime
    from avis_design.export.verify import verify as run_verify

    try:
        runtime.load(file)
    except (ValueError, OSError, RecursionError) as exc:
        raise InputError(_file_message(file, exc)) from exc
    with _progress(f"verifying {file}"):
        report = run_verify(file)
    click.echo(str(report))
    if not report.passed:
        raise VerdictError(f"{file}: verification failed")


@main.command()
@click.argument("rig")
@click.option("--param", "params", multiple=True, metavar="NAME=START:STOP:N [UNIT]",
              help="Parameter axis (repeatable); with --sample: NAME=uniform:LO:HI, NAME=normal:MEAN:STD, or a "
                   "bare NAME for the rig file's spread (no --param with --sample: every spread the file gives).")
@click.option("--quantity", required=True,
              help="modes, closed_loop, hinf_gamma, robust_mc, or one the rig's derivation adds.")
@click.option("-o", "--out", "out", type=click.Path(path_type=Path), required=True, help="Result file (.parquet or .csv).")
@click.option("--scheduler", default=None, help="Dask scheduler address, or 'serial'; default: a local cluster.")
@click.option("--workers", type=int, default=None, help="Workers of the local cluster.")
@click.option("--sample", type=int, default=None, help="Monte Carlo: N random points instead of a grid.")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--controller", default=None, help="Design whose closed loop the quantity evaluates.")
@click.option("--tie", "ties", multiple=True, metavar="A=B", help="Parameter A follows parameter B (repeatable).")
@click.option("--f-hz", "f_hz", default=None, metavar="START:STOP:STEP", help="Frequency grid [Hz] of frequency-domain quantities.")
@_handle_errors
def sweep(rig, params, quantity, out, scheduler, workers, sample, seed, controller, ties, f_hz) -> None:
    """Parameter sweep or Monte Carlo on RIG, on dask; resumable (done points are skipped)."""
    from avis_design.sweep import sweep_command

    if not params and sample is None:
        raise ValueError("give --param NAME=... (a grid), or --sample N (Monte Carlo over the rig file's spreads)")
    r = _load_rig(rig)
    result = sweep_command(r, list(params), quantity, out, scheduler=scheduler, workers=workers, sample=sample,
                           seed=seed, controller=controller, ties=list(ties), f_hz=f_hz, echo=click.echo)
    if getattr(result, "failed", None) is not None and len(result.failed):
        raise VerdictError(f"{len(result.failed)} point(s) failed; their errors are recorded in {out}")
    if quantity == "robust_mc":
        from avis_design.sweep import robust_mc_report

        if not robust_mc_report(result)[1]:
            raise VerdictError("Monte Carlo and mu disagree (a sample beat mu's guarantee or the certified set "
                               "held an unstable sample): see the table above")


@main.command()
@click.argument("rig")
@click.option("--controller", default=None, help="Design to include (closed loop, Bode, exports).")
@click.option("-o", "--out", "out", type=click.Path(path_type=Path), required=True, help="Output directory.")
@click.option("--fs", "fs", type=float, default=10_000.0, show_default=True)
@click.option("--method", type=click.Choice(["tustin", "zoh", "matched"]), default="tustin", show_default=True)
@click.option("--force", is_flag=True, help="Overwrite an existing report.")
@click.option("--frf", "frf", type=click.Path(path_type=Path), default=None, help=_FRF_HELP)
@_handle_errors
def report(rig, controller, out, fs, method, force, frf) -> None:
    """Write a self-contained HTML design report of RIG (and a design) to OUT."""
    from avis_design.report import report_command

    measured = _read_measurement(frf)
    r = _load_rig(rig)
    with _progress(f"building the report of {r.id}"):
        report_command(r, controller, out, fs_hz=fs, method=method, force=force, echo=lambda m: None,
                       frf=measured)
    click.echo(f"wrote {Path(out) / 'index.html'}")


def _default_rig() -> str:
    from avis_design.rigs import DEFAULT_RIG

    return DEFAULT_RIG  # the package constant, read when demo runs (keeps the CLI import light)


@main.command()
@click.argument("rig", default=_default_rig)
@click.option("-o", "--out", "out", type=click.Path(path_type=Path), default=Path("out"), show_default=True)
@click.option("--force", is_flag=True, help="Overwrite the files of an earlier run in OUT.")
@_handle_errors
def demo(rig: str, out: Path, force: bool) -> None:
    """The main job on RIG: derive twice and compare, check, design, simulate, export.

    The rig's own designs are built (registered for it or named in its rig file), else the
    generic ones; a design that does not apply to the rig is skipped with its reason.  Then
    the rig's demo extras run (scenarios registered with the rig's designs, e.g. seed 000's
    reaction-force cancellation).  RIG defaults to avis_design.rigs.DEFAULT_RIG.
    """
    from avis_design import designs
    from avis_design.mechanics.model import assert_symbolically_equal

    t0 = time.perf_counter()
    r = _load_rig(rig)
    out.mkdir(parents=True, exist_ok=True)
    earlier = sorted(out.glob(f"{r.id}_*"))
    if earlier and not force:
        raise FileExistsError(f"{out} already holds results of {r.id} ({earlier[0].name}, ...); use --force to overwrite")
    with _progress("deriving by Kane's method and by Lagrange"):
        kane, newton = r.derive("kane"), r.derive("newton")
        assert_symbolically_equal(kane, newton)
    model_text = json.dumps(model_document(kane), indent=2)
    atomic_write(out / f"{r.id}_model.json", lambda fh: fh.write(model_text), force=True)
    click.echo(f"derivation: Kane == Lagrange for M, D, K, B, K0, D0 ({kane.n} coordinates)")
    modes = kane.modes()
    click.echo("modes [Hz]: " + ", ".join(f"{f:.2f}" for f in modes.frequencies_hz))
    with _progress("controllability and observability"):
        _, ctrb, obsv = _check_reports(r)
    atomic_write(out / f"{r.id}_check.txt", lambda fh: fh.write(f"{ctrb}\n\n{obsv}\n"), force=True)
    click.echo(f"check: controllable={ctrb.controllable} observable={obsv.observable}")
    written = []
    kinds = designs.available(r)
    for kind in [k for k in kinds if designs.design_source(r, k) != "generic"] or kinds:
        try:
            result, fs = _build_design(r, kind, None, ())
        except designs.DesignNotApplicable as exc:
            click.echo(f"design {kind}: not applicable: {exc}")
            continue
        if not result.closed_loop.stable:
            raise VerdictError(f"{kind} design for {r.id} is unstable in closed loop")
        check = _sampled_data(r, result, fs, "tustin", 1)
        with _progress(f"exporting {kind} at {fs:g} Hz"):
            written += list(_write_design(result, out, fs, "tustin", force,
                                          [check.line(), *_loop_margin_lines(r, result)], rig=r).values())
        click.echo(f"design {kind}: " + ", ".join(f"{k}={v:.4g}" for k, v in result.figures.items() if isinstance(v, float)))
    from avis_design.designs.base import demo_extras

    for extra in demo_extras(r.id):  # registered by the rig's design modules (loaded by available())
        doc = (extra.__doc__ or "").strip().splitlines()
        with _progress(doc[0].rstrip(".") if doc else f"demo extra {extra.__name__}"):
            lines = list(extra(r, kane, out) or ())
        for line in lines:
            click.echo(line)
    click.echo(f"demo finished in {time.perf_counter() - t0:.1f} s; files in {out}/")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
