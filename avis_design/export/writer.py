"""``write`` / ``write_json``: discretise, realise, check and write a controller (own code).

Pipeline: :func:`~avis_design.export.discretize.discretize` (python-control / scipy) ->
:func:`~avis_design.export.realization.ss_realization` (real Schur, scipy) and, for
``realization="sos"``, :func:`~avis_design.export.realization.sos_realization` ->
:func:`~avis_design.export.checks.check_realization` -> JSON document (+ sha256) -> the
requested formats, each written atomically.

``Controller.adaptation`` (on-line adaptive feedforward set-up) is converted to JSON values,
validated exactly as the reader does (:func:`~avis_design.export.jsonfile.validate_adaptation`,
so a bad section fails before anything is written) and stored as the document's
``adaptation`` section, covered by the sha256; such files are format version 2, all others 1.
Exported at another rate than the section's ``fs_hz``, the fixed filter is written without
the section (its filters are discrete at their rate): a ``UserWarning`` and an entry in
``checks.warnings`` say so.
"""

from __future__ import annotations

import datetime as _dt
import math
import re
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from avis_design.controller import Controller
from avis_design.export import formats as _formats
from avis_design.export.checks import FLOAT32_TOL, RESPONSE_TOL, check_realization
from avis_design.export.discretize import discretize
from avis_design.export.jsonfile import (
    FORMAT,
    REALIZATIONS,
    overwrite_message,
    payload_sha256,
    validate_adaptation,
    write_document,
)
from avis_design.export.realization import SOSRealization, StateSpaceRealization, sos_realization, ss_realization

FORMATS = {"json": "json", "h": "h", "mat": "mat", "npz": "npz"}  # format -> file extension


class UnstableControllerError(ValueError):
    """The discrete controller has a pole outside the unit circle (or a repeated one on it)."""


def toolkit_version() -> str:
    """``avis_design.__version__`` if defined, else the installed package metadata, else "unknown"."""
    import avis_design

    version = getattr(avis_design, "__version__", None)
    if isinstance(version, str) and version:
        return version
    try:
        from importlib.metadata import PackageNotFoundError, version as _v

        return _v("avis_design")
    except (ImportError, PackageNotFoundError):  # pragma: no cover - not installed
        return "unknown"


def _jsonable(value: Any, where: str) -> Any:
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, bool):
        return value
    if isinstance(value, int):
        return int(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"{where} is {value!r}: the controller file refuses NaN/Inf (store None or a finite value)")
        return float(value)
    if isinstance(value, dict):
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise TypeError(f"{where}: key {k!r} is not a string")
            out[k] = _jsonable(v, f"{where}[{k!r}]")
        return out
    if isinstance(value, (list, tuple)):
        return [_jsonable(v, f"{where}[{i}]") for i, v in enumerate(value)]
    raise TypeError(f"{where}: cannot store a {type(value).__name__} in the controller file")


def _matrix_list(name: str, m: np.ndarray) -> list:
    m = np.asarray(m, dtype=np.float64)
    bad = np.argwhere(~np.isfinite(m))
    if bad.size:
        i, j = (int(t) for t in bad[0])
        raise ValueError(f"coefficient {name}[{i}][{j}] is {float(m[i, j])!r}: NaN/Inf coefficients are refused")
    return [[float(x) for x in row] for row in m]


def default_basename(controller: Controller) -> str:
    return re.sub(r"[^0-9A-Za-z_.-]", "_", f"{controller.rig}_{controller.kind}").strip(".") or "controller"


@dataclass(frozen=True)
class Prepared:
    """Everything ``write`` derives before touching the disk."""

    discrete: Controller
    state_space: StateSpaceRealization
    sos: SOSRealization | None
    checks: dict
    document: dict


def prepare(
    controller: Controller,
    *,
    fs_hz: float,
    method: str = "tustin",
    realization: str = "ss",
    allow_unstable: str | None = None,
    prewarp_hz: float | None = None,
    response_tol: float = RESPONSE_TOL,
    float32_tol: float = FLOAT32_TOL,
) -> Prepared:
    """Discretise, realise and check ``controller``; build the checksummed JSON document.

    Raises ``ValueError`` for NaN/Inf coefficients or figures, an unknown realisation, SOS of
    a coupled MIMO controller, and :class:`UnstableControllerError` for an unstable discrete
    controller unless ``allow_unstable`` gives a (non-empty) reason, which is recorded.
    """
    if not isinstance(controller, Controller):
        raise TypeError(f"expected an avis_design Controller, got {type(controller).__name__}")
    if realization not in REALIZATIONS:
        raise ValueError(f"realization must be one of {REALIZATIONS}, got {realization!r}")
    if allow_unstable is not None and (not isinstance(allow_unstable, str) or not allow_unstable.strip()):
        raise ValueError("allow_unstable must be None or a non-empty reason text")
    if controller.sys.ninputs < 1 or controller.sys.noutputs < 1:
        raise ValueError("a controller needs at least one input and one output")
    figures = _jsonable(dict(controller.figures), "figures")
    reference = None if controller.is_discrete else controller.sys
    disc = discretize(controller, fs_hz, method=method, prewarp_hz=prewarp_hz)
    ssr = ss_realization(disc.sys)
    coeffs_ss = {
        "nx": ssr.nx,
        "A": _matrix_list("A", ssr.A),
        "B": _matrix_list("B", ssr.B),
        "C": _matrix_list("C", ssr.C),
        "D": _matrix_list("D", ssr.D),
    }
    sosr = sos_realization(disc.sys) if realization == "sos" else None
    coeffs_sos = None
    if sosr is not None:
        coeffs_sos = [
            {"input": ch.input, "output": ch.output, "sections": _matrix_list(f"sos[{c}]", ch.sos)}
            for c, ch in enumerate(sosr.channels)
        ]
    exported = sosr if sosr is not None else ssr
    report = check_realization(exported, reference, response_tol=response_tol, float32_tol=float32_tol, state_space=ssr)
    if report["stability"]["status"] == "unstable" and allow_unstable is None:
        raise UnstableControllerError(
            f"controller '{controller.kind}' for rig '{controller.rig}' is unstable after discretisation at "
            f"{float(fs_hz):g} Hz ({method}): max|pole| = {report['stability']['max_abs_pole']:.12g} "
            f"(margin {report['stability']['margin']:.3g}); pass allow_unstable='reason' to export it anyway"
        )
    fs = float(fs_hz)
    sig = lambda i, s: {"index": i, "name": s.name, "unit": s.unit, "description": s.description}  # noqa: E731
    metadata = {
        "rig": controller.rig,
        "kind": controller.kind,
        "figures": figures,
        "sample_rate_hz": fs,
        "dt_s": 1.0 / fs,
        "inputs": [sig(i, s) for i, s in enumerate(controller.inputs)],
        "outputs": [sig(i, s) for i, s in enumerate(controller.outputs)],
        "realization": realization,
        "state_space_form": ssr.form,
        "discretization": {
            "method": method if reference is not None else "given-discrete",
            "prewarp_hz": None if prewarp_hz is None else float(prewarp_hz),
        },
        "toolkit": {"name": "avis_design", "version": toolkit_version()},
        "created_utc": _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat().replace("+00:00", "Z"),
        "allow_unstable": allow_unstable,
    }
    continuous = None
    if reference is not None:  # the design before discretisation, for `avis-design verify`
        Ac, Bc, Cc, Dc = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (reference.A, reference.B, reference.C, reference.D))
        nxc = reference.nstates
        continuous = {"nx": nxc,
                      "A": _matrix_list("continuous.A", Ac.reshape(nxc, nxc)),
                      "B": _matrix_list("continuous.B", Bc.reshape(nxc, reference.ninputs)),
                      "C": _matrix_list("continuous.C", Cc.reshape(reference.noutputs, nxc)),
                      "D": _matrix_list("continuous.D", Dc.reshape(reference.noutputs, reference.ninputs))}
    adaptation = controller.adaptation
    if adaptation is not None and isinstance(adaptation, dict) and isinstance(adaptation.get("fs_hz"), (int, float)) \
            and not math.isclose(float(adaptation["fs_hz"]), fs, rel_tol=1e-12):
        # the section's filters are discrete at its own rate: never resampled; the fixed filter
        # is still exported (it is re-discretised), the omission is recorded in the file
        msg = (f"adaptation section not written: it was set up at {float(adaptation['fs_hz']):g} Hz and the "
               f"controller is exported at {fs:g} Hz (re-run the design with fs_hz={fs:g} to adapt on line)")
        warnings.warn(msg, UserWarning, stacklevel=3)
        report.setdefault("warnings", []).append(msg)
        adaptation = None
    document = {
        "format": FORMAT,
        "format_version": 1,
        "metadata": metadata,
        "coefficients": {"state_space": coeffs_ss, "sos": coeffs_sos, "continuous": continuous},
        "checks": _jsonable(report, "checks"),
    }
    if adaptation is not None:
        section = _jsonable(dict(adaptation), "adaptation")
        validate_adaptation(section, nu=controller.sys.ninputs, ny=controller.sys.noutputs, fs_hz=fs,
                            path=f"(controller {controller.rig}/{controller.kind} adaptation)")
        document["adaptation"] = section
        document["format_version"] = 2  # the first version with an adaptation section
    document["sha256"] = payload_sha256(document)
    return Prepared(disc, ssr, sosr, report, document)


def write_json(
    controller: Controller,
    path,
    *,
    fs_hz: float,
    method: str = "tustin",
    realization: str = "ss",
    force: bool = False,
    allow_unstable: str | None = None,
    prewarp_hz: float | None = None,
    response_tol: float = RESPONSE_TOL,
    float32_tol: float = FLOAT32_TOL,
) -> Path:
    """Write only the JSON controller file to ``path`` (see :func:`write`)."""
    path = Path(path)
    if not force and path.exists():
        raise FileExistsError(overwrite_message([path]))
    path.parent.mkdir(parents=True, exist_ok=True)
    prep = prepare(
        controller,
        fs_hz=fs_hz,
        method=method,
        realization=realization,
        allow_unstable=allow_unstable,
        prewarp_hz=prewarp_hz,
        response_tol=response_tol,
        float32_tol=float32_tol,
    )
    return write_document(prep.document, path, force=force)


def write(
    controller: Controller,
    out_dir,
    *,
    fs_hz: float,
    method: str = "tustin",
    formats=("json", "h", "mat", "npz"),
    realization: str = "ss",
    force: bool = False,
    allow_unstable: str | None = None,
    basename: str | None = None,
    prewarp_hz: float | None = None,
    response_tol: float = RESPONSE_TOL,
    float32_tol: float = FLOAT32_TOL,
) -> dict[str, Path]:
    """Discretise at ``fs_hz`` (Hz) with ``method``, check, and write ``formats`` to ``out_dir``.

    Files are ``<out_dir>/<basename>.<json|h|mat|npz>`` (basename defaults to
    ``<rig>_<kind>``; the C symbol prefix is its upper-case identifier form).  Existing
    files are refused (``FileExistsError``, nothing written) unless ``force``.  Each file is
    written atomically; if a later format fails, files this call created are removed.
    Returns ``{format: path}``.
    """
    fmts = tuple(formats)
    unknown = [f for f in fmts if f not in FORMATS]
    if unknown or not fmts:
        raise ValueError(f"unknown or no formats {unknown or fmts}; choose from {tuple(FORMATS)}")
    out_dir = Path(out_dir)
    base = basename if basename is not None else default_basename(controller)
    if not base or "/" in base or "\\" in base or base in (".", ".."):
        raise ValueError(f"invalid basename {base!r}")
    paths = {f: out_dir / f"{base}.{FORMATS[f]}" for f in fmts}
    existing = [p for p in paths.values() if p.exists()]
    if existing and not force:
        raise FileExistsError(overwrite_message(existing))
    prep = prepare(
        controller,
        fs_hz=fs_hz,
        method=method,
        realization=realization,
        allow_unstable=allow_unstable,
        prewarp_hz=prewarp_hz,
        response_tol=response_tol,
        float32_tol=float32_tol,
    )
    out_dir.mkdir(parents=True, exist_ok=True)
    created: list[Path] = []
    try:
        for fmt, path in paths.items():
            existed = path.exists()
            if fmt == "json":
                write_document(prep.document, path, force=force)
            elif fmt == "h":
                _formats.write_header(prep.document, path, prefix=base, force=force)
            elif fmt == "mat":
                _formats.write_mat(prep.document, path, force=force)
            else:
                _formats.write_npz(prep.document, path, force=force)
            if not existed:
                created.append(path)
    except BaseException:
        for p in created:
            p.unlink(missing_ok=True)
        raise
    return paths
