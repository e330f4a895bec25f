"""The JSON controller file (schema versions 1 and 2, see docs/controller_file.md): checksum, atomic write, loader.

Version 2 adds the optional ``adaptation`` section (on-line adaptive feedforward: kinds
``"feaf"`` and ``"fxlms"``, validated by :func:`validate_adaptation`); the writer stamps 2 only
on files that carry one, so fixed controllers stay version-1 files that older readers load.

Only the standard library (json, hashlib; atomic writes by :mod:`avis_design.atomic`) and numpy are used here; this module
is also what :mod:`avis_design.runtime` loads files through.

* ``sha256`` is the hex SHA-256 of the UTF-8 bytes of
  ``json.dumps(payload, sort_keys=True, separators=(",", ":"), allow_nan=False)`` where
  ``payload`` is the whole document without its ``"sha256"`` key.  Floats round-trip
  exactly through ``json`` (shortest repr), so the loader recomputes the same bytes.
* Writes are atomic: a temporary file in the target directory, flushed and fsync'ed, then
  moved into place (``os.link``, which cannot overwrite, or ``os.replace`` with ``force``).
  A failure at any point leaves the target untouched and removes the temporary file.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from avis_design.adaptive.gain_laws import LAWS as FEAF_LAWS
from avis_design.adaptive.probe_noise import state_from_hex
from avis_design.atomic import atomic_write, overwrite_message  # noqa: F401  (re-exported: the export API)

FORMAT = "avis_design.controller"
FORMAT_VERSION = 2            # newest schema this module writes and reads
READ_VERSIONS = (1, 2)        # version 1: no adaptation section
REALIZATIONS = ("ss", "sos")
ADAPTATION_KINDS = ("feaf", "fxlms")


class ControllerFileError(ValueError):
    """A controller file that is not a valid controller file; names the file and the field."""

    def __init__(self, path, field: str, message: str):
        self.path = Path(path)
        self.field = field
        super().__init__(f"{self.path}: field '{field}': {message}")


# --------------------------------------------------------------------------------------
# checksum
# --------------------------------------------------------------------------------------


def canonical_json(payload: dict) -> str:
    """The canonical serialisation the checksum is computed over."""
    return json.dumps(payload, sort_keys=True, separators=(",", ":"), allow_nan=False)


def payload_sha256(document: dict) -> str:
    """Hex SHA-256 of the canonical JSON of ``document`` without its ``"sha256"`` key."""
    payload = {k: v for k, v in document.items() if k != "sha256"}
    return hashlib.sha256(canonical_json(payload).encode("utf-8")).hexdigest()


# --------------------------------------------------------------------------------------
# atomic write
# --------------------------------------------------------------------------------------




def write_document(document: dict, path, *, force: bool = False) -> Path:
    """Validate ``document`` (must carry a correct ``sha256``) and write it atomically as JSON."""
    if document.get("sha256") != payload_sha256(document):
        raise ValueError("document sha256 does not match its payload")

    def dump(fh):
        json.dump(document, fh, indent=1, allow_nan=False)
        fh.write("\n")

    return atomic_write(path, dump, force=force)


# --------------------------------------------------------------------------------------
# loader
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ControllerFile:
    """A validated controller file.  Arrays are float64; ``dt`` in s, ``fs_hz`` in Hz."""

    path: Path
    format_version: int
    sha256: str
    metadata: dict
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    sos: tuple[dict, ...] | None  # ({"input": i, "output": o, "sections": (nsec, 6) array}, ...)
    checks: dict
    document: dict = field(repr=False)
    continuous: tuple | None = None  # (A, B, C, D) of the design before discretisation, if known
    adaptation: dict | None = None  # the validated adaptation section (JSON values), version 2 only

    def continuous_sys(self):
        """The continuous design as a control.StateSpace, or None (controller given discrete)."""
        import control

        if self.continuous is None:
            return None
        A, B, C, D = self.continuous
        return control.ss(A, B, C, D) if A.shape[0] else control.ss([], [], [], D)

    @property
    def realization(self) -> str:
        return self.metadata["realization"]

    @property
    def fs_hz(self) -> float:
        return float(self.metadata["sample_rate_hz"])

    @property
    def dt(self) -> float:
        return 1.0 / self.fs_hz

    @property
    def input_names(self) -> list[str]:
        return [s["name"] for s in self.metadata["inputs"]]

    @property
    def output_names(self) -> list[str]:
        return [s["name"] for s in self.metadata["outputs"]]

    def controller(self):
        """The file's discrete state space as a :class:`~avis_design.controller.Controller`."""
        import control

        from avis_design.controller import Controller, Signal

        md = self.metadata
        if self.A.shape[0]:
            sys = control.ss(self.A, self.B, self.C, self.D, self.dt)
        else:
            sys = control.ss([], [], [], self.D, self.dt)
        sig = lambda d: Signal(d["name"], d["unit"], d.get("description", ""))  # noqa: E731
        return Controller(
            sys=sys,
            kind=md["kind"],
            rig=md["rig"],
            inputs=tuple(sig(d) for d in md["inputs"]),
            outputs=tuple(sig(d) for d in md["outputs"]),
            figures=dict(md["figures"]),
            adaptation=None if self.adaptation is None else json.loads(json.dumps(self.adaptation)),
        )


class _Validator:
    def __init__(self, path: Path):
        self.path = path

    def fail(self, field_: str, message: str):
        raise ControllerFileError(self.path, field_, message)

    def get(self, obj: dict, key: str, where: str, types, what: str):
        name = f"{where}.{key}" if where else key
        if not isinstance(obj, dict) or key not in obj:
            self.fail(name, "required field is missing")
        value = obj[key]
        if not isinstance(value, types) or (isinstance(value, bool) and bool not in _tuple(types)):
            self.fail(name, f"must be {what}, got {type(value).__name__}")
        return value

    def number(self, value, name: str) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(name, f"must be a number, got {type(value).__name__}")
        if not math.isfinite(value):
            self.fail(name, "must be finite")
        return float(value)

    def positive(self, obj: dict, key: str, where: str, *, allow_zero: bool = False) -> float:
        name = f"{where}.{key}"
        x = self.number(self.get(obj, key, where, (int, float), "a number"), name)
        if x < 0 or (x == 0 and not allow_zero):
            self.fail(name, f"must be {'>= 0' if allow_zero else 'positive'}, got {x!r}")
        return x

    def names(self, obj: dict, key: str, where: str, n: int | None = None) -> list:
        lst = self.get(obj, key, where, list, "a list of strings")
        if not lst or not all(isinstance(x, str) for x in lst):
            self.fail(f"{where}.{key}", "must be a non-empty list of strings")
        if n is not None and len(lst) != n:
            self.fail(f"{where}.{key}", f"must hold {n} names, got {len(lst)}")
        return lst

    def indices(self, obj: dict, key: str, where: str, limit: int) -> list:
        lst = self.get(obj, key, where, list, "a list of integers")
        if not lst:
            self.fail(f"{where}.{key}", "must not be empty")
        for i, x in enumerate(lst):
            if isinstance(x, bool) or not isinstance(x, int) or not 0 <= x < limit:
                self.fail(f"{where}.{key}[{i}]", f"must be an integer in 0..{limit - 1}, got {x!r}")
        if len(set(lst)) != len(lst):
            self.fail(f"{where}.{key}", "indices must be distinct")
        return lst

    def tensor(self, value, name: str, shape: tuple) -> np.ndarray:
        """Nested lists of finite numbers of exactly ``shape``."""
        if not shape:
            return np.asarray(self.number(value, name))
        if not isinstance(value, list) or len(value) != shape[0]:
            got = len(value) if isinstance(value, list) else type(value).__name__
            self.fail(name, f"must be a list of {shape[0]} entries (shape {shape}), got {got}")
        return np.array([self.tensor(x, f"{name}[{i}]", shape[1:]) for i, x in enumerate(value)]).reshape(shape)

    def statespace(self, obj: dict, key: str, where: str, nu: int, ny: int | None) -> tuple:
        """A discrete state space {nx, A, B, C, D}; ``ny=None``: any number of outputs (>= 1)."""
        where = f"{where}.{key}"
        ss = self.get(obj, key, where.rsplit(".", 1)[0], dict, "an object")
        nx = self.get(ss, "nx", where, int, "an integer")
        if nx < 0:
            self.fail(f"{where}.nx", "must be >= 0")
        if ny is None:
            D = self.get(ss, "D", where, list, "a list")
            ny = len(D)
            if ny < 1:
                self.fail(f"{where}.D", "must have at least one row")
        shapes = {"A": (nx, nx), "B": (nx, nu), "C": (ny, nx), "D": (ny, nu)}
        return tuple(self.matrix(self.get(ss, k, where, list, "a list"), f"{where}.{k}", r, c)
                     for k, (r, c) in shapes.items())

    def matrix(self, value, name: str, rows: int, cols: int) -> np.ndarray:
        if not isinstance(value, list) or len(value) != rows:
            got = len(value) if isinstance(value, list) else type(value).__name__
            self.fail(name, f"must be a list of {rows} rows, got {got}")
        out = np.zeros((rows, cols))
        for i, row in enumerate(value):
            if not isinstance(row, list) or len(row) != cols:
                got = len(row) if isinstance(row, list) else type(row).__name__
                self.fail(f"{name}[{i}]", f"must be a row of {cols} numbers, got {got}")
            for j, v in enumerate(row):
                out[i, j] = self.number(v, f"{name}[{i}][{j}]")
        return out


def _tuple(types) -> tuple:
    return types if isinstance(types, tuple) else (types,)


def read_json(path) -> ControllerFile:
    """Load and validate a controller file.

    Checks, in order: JSON syntax, ``format``, ``format_version``, every required field and
    its type, matrix shapes against the signal lists, finiteness, SOS rows (6 numbers,
    a0 == 1, channel indices in range), then the ``sha256``.  Any failure raises
    :class:`ControllerFileError` naming the file and the field.
    """
    path = Path(path)
    v = _Validator(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise
    except (OSError, UnicodeDecodeError) as exc:
        v.fail("(file)", f"cannot read: {exc}")
    try:
        doc = json.loads(text, parse_constant=lambda c: v.fail("(json)", f"non-finite number {c} is not allowed"))
    except json.JSONDecodeError as exc:
        v.fail("(json)", f"not valid JSON: {exc}")
    if not isinstance(doc, dict):
        v.fail("(root)", "must be a JSON object")
    fmt = v.get(doc, "format", "", str, "a string")
    if fmt != FORMAT:
        v.fail("format", f"expected {FORMAT!r}, got {fmt!r}")
    version = v.get(doc, "format_version", "", int, "an integer")
    if version not in READ_VERSIONS:
        newer = " (written by a newer avis_design?)" if version > FORMAT_VERSION else ""
        v.fail("format_version", f"unsupported version {version}{newer}; this reader understands {READ_VERSIONS}")
    sha = v.get(doc, "sha256", "", str, "a hex string")

    md = v.get(doc, "metadata", "", dict, "an object")
    for key in ("rig", "kind", "created_utc", "state_space_form"):
        v.get(md, key, "metadata", str, "a string")
    v.get(md, "figures", "metadata", dict, "an object")
    fs = v.number(v.get(md, "sample_rate_hz", "metadata", (int, float), "a number"), "metadata.sample_rate_hz")
    if fs <= 0:
        v.fail("metadata.sample_rate_hz", "must be positive")
    dt = v.number(v.get(md, "dt_s", "metadata", (int, float), "a number"), "metadata.dt_s")
    if not math.isclose(dt, 1.0 / fs, rel_tol=1e-12):
        v.fail("metadata.dt_s", f"{dt!r} is not 1/sample_rate_hz = {1.0 / fs!r}")
    realization = v.get(md, "realization", "metadata", str, "a string")
    if realization not in REALIZATIONS:
        v.fail("metadata.realization", f"must be one of {REALIZATIONS}, got {realization!r}")
    disc = v.get(md, "discretization", "metadata", dict, "an object")
    v.get(disc, "method", "metadata.discretization", str, "a string")
    tk = v.get(md, "toolkit", "metadata", dict, "an object")
    v.get(tk, "version", "metadata.toolkit", str, "a string")
    if "allow_unstable" in md and md["allow_unstable"] is not None and not isinstance(md["allow_unstable"], str):
        v.fail("metadata.allow_unstable", "must be null or a string")
    sigs = {}
    for key in ("inputs", "outputs"):
        lst = v.get(md, key, "metadata", list, "a list")
        if not lst:
            v.fail(f"metadata.{key}", "must not be empty")
        for i, s in enumerate(lst):
            where = f"metadata.{key}[{i}]"
            if not isinstance(s, dict):
                v.fail(where, "must be an object")
            v.get(s, "name", where, str, "a string")
            v.get(s, "unit", where, str, "a string")
            idx = v.get(s, "index", where, int, "an integer")
            if idx != i:
                v.fail(f"{where}.index", f"must be {i} (signals are listed in order), got {idx}")
        sigs[key] = len(lst)
    nu, ny = sigs["inputs"], sigs["outputs"]

    coeffs = v.get(doc, "coefficients", "", dict, "an object")
    ss = v.get(coeffs, "state_space", "coefficients", dict, "an object")
    nx = v.get(ss, "nx", "coefficients.state_space", int, "an integer")
    if nx < 0:
        v.fail("coefficients.state_space.nx", "must be >= 0")
    mats = {}
    for name, (r, c) in {"A": (nx, nx), "B": (nx, nu), "C": (ny, nx), "D": (ny, nu)}.items():
        mats[name] = v.matrix(v.get(ss, name, "coefficients.state_space", list, "a list"), f"coefficients.state_space.{name}", r, c)

    continuous = None
    raw_cont = coeffs.get("continuous")
    if raw_cont is not None:
        where = "coefficients.continuous"
        if not isinstance(raw_cont, dict):
            v.fail(where, "must be an object or null")
        nxc = v.get(raw_cont, "nx", where, int, "an integer")
        if nxc < 0:
            v.fail(f"{where}.nx", "must be >= 0")
        shapes_c = {"A": (nxc, nxc), "B": (nxc, nu), "C": (ny, nxc), "D": (ny, nu)}
        continuous = tuple(v.matrix(v.get(raw_cont, k, where, list, "a list"), f"{where}.{k}", r, c)
                           for k, (r, c) in shapes_c.items())

    sos = None
    raw_sos = coeffs.get("sos")
    if realization == "sos" and raw_sos is None:
        v.fail("coefficients.sos", "required field is missing (metadata.realization is 'sos')")
    if raw_sos is not None:
        if not isinstance(raw_sos, list) or not raw_sos:
            v.fail("coefficients.sos", "must be a non-empty list of channels")
        channels = []
        for c, ch in enumerate(raw_sos):
            where = f"coefficients.sos[{c}]"
            if not isinstance(ch, dict):
                v.fail(where, "must be an object")
            i = v.get(ch, "input", where, int, "an integer")
            o = v.get(ch, "output", where, int, "an integer")
            if not 0 <= i < nu:
                v.fail(f"{where}.input", f"must be in 0..{nu - 1}, got {i}")
            if not 0 <= o < ny:
                v.fail(f"{where}.output", f"must be in 0..{ny - 1}, got {o}")
            sections = v.get(ch, "sections", where, list, "a list")
            if not sections:
                v.fail(f"{where}.sections", "must hold at least one section")
            arr = v.matrix(sections, f"{where}.sections", len(sections), 6)
            for s, row in enumerate(arr):
                if row[3] != 1.0:
                    v.fail(f"{where}.sections[{s}][3]", f"a0 must be 1, got {row[3]!r}")
            channels.append({"input": i, "output": o, "sections": arr})
        outs = [ch["output"] for ch in channels]
        if len(set(outs)) != len(outs):
            v.fail("coefficients.sos", "two channels drive the same output")
        sos = tuple(channels)

    checks = v.get(doc, "checks", "", dict, "an object")
    v.get(checks, "stability", "checks", dict, "an object")

    adaptation = doc.get("adaptation")
    if adaptation is not None:
        if version < 2:
            v.fail("adaptation", f"needs format_version 2, the file says {version}")
        validate_adaptation(adaptation, nu=nu, ny=ny, fs_hz=fs, path=path)

    actual = payload_sha256(doc)
    if sha.lower() != actual:
        v.fail("sha256", f"checksum mismatch: file says {sha}, content hashes to {actual} (file modified or corrupted)")
    return ControllerFile(
        path=path,
        format_version=version,
        sha256=actual,
        metadata=md,
        A=mats["A"],
        B=mats["B"],
        C=mats["C"],
        D=mats["D"],
        sos=sos,
        checks=checks,
        document=doc,
        continuous=continuous,
        adaptation=adaptation,
    )


def validate_adaptation(section, *, nu: int, ny: int, fs_hz: float, path="(adaptation)") -> dict:
    """Check an ``adaptation`` section against the controller's nu inputs, ny outputs and fs.

    ``"feaf"``: gain law and parameters, basis filter (nu inputs -> n_basis), error filter
    (n_err error inputs -> ny raw filtered errors), loops (outputs, basis indices, positive
    scales, initial weights and mask shapes, error sign +-1, regressor filter with a0 = 1,
    step size mu > 0).  ``"fxlms"``: the :meth:`FxLMS.state_dict` keys with shapes
    W (n_act, n_ref, n_w), V (n_err, n_act, n_v), H (n_err, n_ref, n_h), n_ref = nu,
    n_act = ny, the signal-name lists.  All numbers finite.  Raises
    :class:`ControllerFileError` naming the field (``adaptation.groups[1].mu``).
    Returns ``section`` unchanged.
    """
    v = _Validator(Path(path))
    w = "adaptation"
    if not isinstance(section, dict):
        v.fail(w, "must be an object or null")
    kind = v.get(section, "kind", w, str, "a string")
    if kind not in ADAPTATION_KINDS:
        v.fail(f"{w}.kind", f"unknown adaptation kind {kind!r}; one of {ADAPTATION_KINDS}")
    fs = v.positive(section, "fs_hz", w)
    if not math.isclose(fs, fs_hz, rel_tol=1e-12):
        v.fail(f"{w}.fs_hz", f"{fs!r} differs from metadata.sample_rate_hz = {fs_hz!r}")
    if kind == "fxlms":
        _validate_fxlms(v, section, nu, ny)
        return section
    law = v.get(section, "law", w, str, "a string")
    if law not in FEAF_LAWS:
        v.fail(f"{w}.law", f"unknown gain law {law!r}; one of {FEAF_LAWS}")
    lp = v.get(section, "law_parameters", w, dict, "an object")
    lam = v.positive(lp, "lam", f"{w}.law_parameters")
    if lam > 1:
        v.fail(f"{w}.law_parameters.lam", f"forgetting factor must be in (0, 1], got {lam!r}")
    v.positive(lp, "p0", f"{w}.law_parameters")
    v.positive(lp, "q", f"{w}.law_parameters", allow_zero=True)
    v.positive(lp, "r", f"{w}.law_parameters")
    v.get(section, "modified_error", w, bool, "a boolean")
    if v.get(section, "warmup_samples", w, int, "an integer") < 0:
        v.fail(f"{w}.warmup_samples", "must be >= 0")
    v.positive(section, "divergence_factor", w)
    err = v.names(section, "error_names", w)
    v.names(section, "error_units", w, len(err))
    basis = v.statespace(section, "basis_filter", w, nu, None)
    nb = basis[3].shape[0]
    v.statespace(section, "error_filter", w, len(err), ny)
    groups = v.get(section, "groups", w, list, "a list")
    if not groups:
        v.fail(f"{w}.groups", "must hold at least one loop")
    used: set = set()
    for i, g in enumerate(groups):
        gw = f"{w}.groups[{i}]"
        if not isinstance(g, dict):
            v.fail(gw, "must be an object")
        v.get(g, "name", gw, str, "a string")
        outs = v.indices(g, "outputs", gw, ny)
        if used & set(outs):
            v.fail(f"{gw}.outputs", f"output(s) {sorted(used & set(outs))} already driven by another loop")
        used |= set(outs)
        bas = v.indices(g, "basis", gw, nb)
        if "basis_names" in g:
            v.names(g, "basis_names", gw, len(bas))
        scale = v.tensor(v.get(g, "basis_scale", gw, list, "a list"), f"{gw}.basis_scale", (len(bas),))
        if np.any(scale <= 0):
            v.fail(f"{gw}.basis_scale", "must be positive")
        v.tensor(v.get(g, "initial_weights", gw, list, "a list"), f"{gw}.initial_weights", (len(outs), len(bas)))
        mask = v.get(g, "adapt_mask", gw, list, "a list")
        if len(mask) != len(outs) or any(not isinstance(r, list) or len(r) != len(bas) for r in mask):
            v.fail(f"{gw}.adapt_mask", f"must be {len(outs)} rows of {len(bas)} booleans")
        if not all(isinstance(x, bool) for r in mask for x in r):
            v.fail(f"{gw}.adapt_mask", "entries must be booleans")
        sign = v.number(v.get(g, "error_sign", gw, (int, float), "a number"), f"{gw}.error_sign")
        if sign not in (1.0, -1.0):
            v.fail(f"{gw}.error_sign", f"must be 1 or -1, got {sign!r}")
        rf = v.get(g, "regressor_filter", gw, dict, "an object")
        for key in ("b", "a"):
            c = v.get(rf, key, f"{gw}.regressor_filter", list, "a list")
            if not 1 <= len(c) <= 3:
                v.fail(f"{gw}.regressor_filter.{key}", f"must hold 1 to 3 coefficients (a biquad), got {len(c)}")
            c = v.tensor(c, f"{gw}.regressor_filter.{key}", (len(c),))
            if key == "a" and c[0] != 1.0:
                v.fail(f"{gw}.regressor_filter.a[0]", f"must be 1, got {c[0]!r}")
        v.positive(g, "mu", gw)
    return section


def _validate_fxlms(v: _Validator, d: dict, nu: int, ny: int) -> None:
    w = "adaptation"
    n = {}
    for key in ("n_ref", "n_act", "n_err", "n_w", "n_v", "n_h"):
        n[key] = v.get(d, key, w, int, "an integer")
        if n[key] < (0 if key == "n_h" else 1):
            v.fail(f"{w}.{key}", f"must be >= {0 if key == 'n_h' else 1}, got {n[key]}")
    if n["n_ref"] != nu:
        v.fail(f"{w}.n_ref", f"is {n['n_ref']} but the controller has {nu} inputs (the references)")
    if n["n_act"] != ny:
        v.fail(f"{w}.n_act", f"is {n['n_act']} but the controller has {ny} outputs (the actuators)")
    for key in ("mu_w", "mu_v", "aux_std", "leak", "mu_h", "eps"):
        v.positive(d, key, w, allow_zero=True)
    if d["leak"] >= 1:
        v.fail(f"{w}.leak", f"must be in [0, 1), got {d['leak']!r}")
    for key in ("normalized", "remove_aux", "adapting", "identifying"):
        v.get(d, key, w, bool, "a boolean")
    if "seed" not in d:
        v.fail(f"{w}.seed", "required field is missing")
    if d["seed"] is not None and (isinstance(d["seed"], bool) or not isinstance(d["seed"], int)):
        v.fail(f"{w}.seed", f"must be an integer or null, got {type(d['seed']).__name__}")
    if d["seed"] is not None and not 0 <= d["seed"] < 2**64:
        v.fail(f"{w}.seed", f"must be in [0, 2**64) (the probe generator's seed), got {d['seed']}")
    if n["n_h"] > max(n["n_w"], n["n_v"]):
        v.fail(f"{w}.n_h", f"must not exceed max(n_w, n_v) = {max(n['n_w'], n['n_v'])}, got {n['n_h']}")
    if "probe_state" in d:  # optional (older files restart the probe from seed): SplitMix64 position
        ps = d["probe_state"]
        try:
            state_from_hex(ps)
        except ValueError:
            v.fail(f"{w}.probe_state", f"must be 16 hex digits (the probe generator's position), got {ps!r}")
    v.tensor(v.get(d, "W", w, list, "a list"), f"{w}.W", (n["n_act"], n["n_ref"], n["n_w"]))
    v.tensor(v.get(d, "V", w, list, "a list"), f"{w}.V", (n["n_err"], n["n_act"], n["n_v"]))
    H = v.get(d, "H", w, list, "a list")
    if n["n_h"] or H:
        v.tensor(H, f"{w}.H", (n["n_err"], n["n_ref"], n["n_h"]))
    v.names(d, "reference_names", w, n["n_ref"])
    v.names(d, "actuator_names", w, n["n_act"])
    v.names(d, "error_names", w, n["n_err"])
    v.names(d, "error_units", w, n["n_err"])
