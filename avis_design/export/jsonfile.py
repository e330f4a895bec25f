"""The JSON controller file (schema versions 1 and 2, see docs/controller_file.md): checksum, atomic write, loader.

Version 2 adds the optional ``adaptation`` section (on-line adaptive feedforward: kinds
``"feaf"`` and ``"fxlms"``, validated by :func:`validate_adaptation`); the writer stamps 2 only
on files that carry one, so fixed controllers stay version-1 files that older readers load.

Standard library (json, hashlib, re; atomic writes by :mod:`avis_design.atomic`), numpy, and
``scipy.linalg`` for the semantic checks (eigenvalues, Schur form); the pole classification is
the writer's own :func:`avis_design.export.checks.stability`.  :mod:`avis_design.runtime`
loads files through this module.

* ``sha256`` is the hex SHA-256 of the UTF-8 bytes of
  ``json.dumps(payload, sort_keys=True, separators=(",", ":"), allow_nan=False)`` where
  ``payload`` is the whole document without its ``"sha256"`` key.  Floats round-trip
  exactly through ``json`` (shortest repr), so the loader recomputes the same bytes.
* Writes are atomic: a temporary file in the target directory, flushed and fsync'ed, then
  moved into place (``os.link``, which cannot overwrite, or ``os.replace`` with ``force``).
  A failure at any point leaves the target untouched and removes the temporary file.

Reading is bounded before any work that scales with a size the file *claims*: the byte size
(:data:`MAX_FILE_BYTES`) before parsing; nesting depth and container count
(:data:`MAX_NESTING`, :data:`MAX_CONTAINERS`) by a scan of the text without recursion; integer
literals by their digit count (:data:`MAX_INT_DIGITS`) before conversion; declared sizes
(:data:`MAX_STATES`, :data:`MAX_SIGNALS`, :data:`MAX_SECTIONS`, :data:`MAX_TAPS`,
:data:`MAX_ADAPTIVE_WORK`) against the limits and against the actual list lengths before any
numpy array is allocated.  The semantic checks (stability, SOS against state space) cost
O(n^3) once plus a bounded number of frequency points.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import stat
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

#: Largest file the reader parses (bytes).  A 400-state controller written with ``indent=1`` is ~5 MB.
MAX_FILE_BYTES = 8 * 2**20
#: Deepest nesting of JSON arrays/objects (written files: 7).
MAX_NESTING = 32
#: Most JSON arrays + objects in one file (written files: a few hundred; 400 states: ~1300).
MAX_CONTAINERS = 200_000
#: Most values (array elements and object members, counted by their commas) in one file; a
#: 400-state, 128-input file needs about 600 000.
MAX_VALUES = 1_000_000
#: Most digits of an integer literal (2**64, the probe seed range, has 20).
MAX_INT_DIGITS = 20
#: Largest |x| of any numeric field: products of up to three coefficients (frequency responses,
#: the runtimes' updates) stay far inside the float64 range (1.8e308).
MAX_MAGNITUDE = 1e100
#: Most states of any state space (``coefficients.state_space``, ``continuous``, adaptation filters).
MAX_STATES = 400
#: Most signals in one list (controller inputs, outputs, error inputs, FeAF basis functions).
MAX_SIGNALS = 128
#: Most second-order sections over all SOS channels together.
MAX_SECTIONS = 512
#: Most FIR taps of an FxLMS filter (``n_w``, ``n_v``, ``n_h``).
MAX_TAPS = 8192
#: Largest FxLMS working array, n_err * n_act * n_ref * n_w doubles (the filtered-reference history).
MAX_ADAPTIVE_WORK = 2**22
#: Frequency points of the SOS-vs-state-space comparison: those of the writer's measure
#: (:func:`avis_design.export.realization.sos_deviation`), fewer for very large systems (see
#: :data:`SOS_CHECK_BUDGET`).
SOS_CHECK_POINTS = 400
#: Work budget of that comparison, n^2 * nu * points (about 1 s); beyond it every k-th point of
#: the grid is used, at least :data:`SOS_CHECK_MIN_POINTS`.
SOS_CHECK_BUDGET = 2e7
SOS_CHECK_MIN_POINTS = 20
#: Largest n^2 * nu of a file with SOS sections (e.g. 400 states with 13 inputs): bounds the
#: comparison's cost.  SOS files are SISO or decoupled, so real ones are far below it.
MAX_SOS_WORK = 2**21
#: Rounding tolerance above which a pole near the unit circle cannot be classified in float64:
#: such a file is refused as undecidable (unless ``allow_unstable``).
MAX_ROUNDING_TOL = 1e-6
_EPS = float(np.finfo(float).eps)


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
    """Validate ``document`` (must carry a correct ``sha256``) and write it atomically as JSON.

    The text to be written is first validated exactly as :func:`read_json` validates a file
    (:func:`parse_document`), so a file the reader would refuse is never written: that raises
    :class:`ControllerFileError` naming the field, and nothing is written.
    """
    if document.get("sha256") != payload_sha256(document):
        raise ValueError("document sha256 does not match its payload")
    parse_document(json.dumps(document, indent=1, allow_nan=False) + "\n", path)

    def dump(fh):  # the same text as validated above
        json.dump(document, fh, indent=1, allow_nan=False)
        fh.write("\n")

    return atomic_write(path, dump, force=force)


# --------------------------------------------------------------------------------------
# loader
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ControllerFile:
    """A validated controller file.  Arrays are float64; ``dt`` in s, ``fs_hz`` in Hz.

    ``validation`` is the reader's own semantic verdict: ``{"stability": {"state_space": ...,
    "sos": ... or None}, "sos_vs_ss": ... or None}`` with the pole summaries of
    :func:`avis_design.export.checks.stability` plus ``tolerance`` (``status`` ``"stable"``,
    ``"marginal"``, or -- only with ``allow_unstable`` -- ``"unstable"`` / ``"undecided"``) and
    the SOS deviation ``{"hinf_relative_deviation", "tolerance", "n_points", "passed"}``.
    """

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
    validation: dict | None = None  # the reader's stability and SOS-vs-SS verdict (see above)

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


# -- parsing ---------------------------------------------------------------------------

class _Refused:
    """A JSON value a parse hook refused (non-finite or too long number); the field is named later."""

    __slots__ = ("reason",)

    def __init__(self, reason: str):
        self.reason = reason


class _DuplicateKeys(dict):
    """An object that holds a key more than once (``key``: the first repeated one)."""

    __slots__ = ("key",)


_STRING_RE = re.compile(r'"[^"\\]*(?:\\.[^"\\]*)*"')
_NOT_BRACKET_RE = re.compile(r"[^\[\]{}]+")
# outside strings: a run of more than MAX_INT_DIGITS digits, or a 3-digit exponent -- the only
# literals that can be over-long integers or overflow float64 (the parse hooks run only then)
_SUSPECT_NUMBER_RE = re.compile(r"\d{%d,}|[eE][+-]?\d{3,}" % (MAX_INT_DIGITS + 1))


def _read_text(path: Path, v: "_Validator") -> str:
    try:
        st = os.stat(path)
        if not stat.S_ISREG(st.st_mode):  # a FIFO would block, a device never end
            v.fail("(file)", "not a regular file")
        if st.st_size > MAX_FILE_BYTES:
            v.fail("(file)", f"larger than {MAX_FILE_BYTES} bytes (MAX_FILE_BYTES): not a controller file this reader loads")
        with open(path, "rb") as fh:
            raw = fh.read(MAX_FILE_BYTES + 1)  # never more: the file may have grown since
    except FileNotFoundError:
        raise
    except OSError as exc:
        v.fail("(file)", f"cannot read: {exc}")
    if len(raw) > MAX_FILE_BYTES:
        v.fail("(file)", f"larger than {MAX_FILE_BYTES} bytes (MAX_FILE_BYTES): not a controller file this reader loads")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        v.fail("(file)", f"not UTF-8 text: {exc}")


def _check_structure(bare: str, v: "_Validator") -> None:
    """Nesting depth, container and value counts of ``bare`` (the text with its strings
    removed) from its brackets and commas, without recursion."""
    if bare.count(",") > MAX_VALUES:
        v.fail("(json)", f"more than {MAX_VALUES} values (MAX_VALUES)")
    skeleton = _NOT_BRACKET_RE.sub("", bare)
    opened = skeleton.count("[") + skeleton.count("{")
    if opened > MAX_CONTAINERS or len(skeleton) > 2 * MAX_CONTAINERS:
        v.fail("(json)", f"more than {MAX_CONTAINERS} arrays/objects (MAX_CONTAINERS)")
    if skeleton:
        b = np.frombuffer(skeleton.encode("ascii"), dtype=np.uint8)
        depth = np.cumsum(np.where((b == 91) | (b == 123), 1, -1).astype(np.int32))  # '[' '{' open
        deepest = int(depth.max())
        if deepest > MAX_NESTING:
            v.fail("(json)", f"nested {deepest} levels deep, at most {MAX_NESTING} allowed (MAX_NESTING)")


def _parse(text: str, v: "_Validator"):
    """json.loads with refusing hooks; a refused value or duplicate key is reported with its field."""
    flagged = []

    def on_int(s: str):
        digits = len(s) - (s[0] == "-")
        if digits > MAX_INT_DIGITS:  # before int(): its cost grows with the digits
            flagged.append(True)
            return _Refused(f"integer literal of {digits} digits, at most {MAX_INT_DIGITS} allowed (MAX_INT_DIGITS)")
        return int(s)

    def on_float(s: str):
        x = float(s)
        if math.isinf(x):
            flagged.append(True)
            return _Refused(f"number {s[:40]} is not finite in float64 (out of range)")
        return x

    def on_constant(c: str):
        flagged.append(True)
        return _Refused(f"non-finite number {c} is not allowed")

    def on_object(pairs):
        d = dict(pairs)
        if len(d) != len(pairs):
            seen: set = set()
            dup = next(k for k, _ in pairs if k in seen or seen.add(k))
            d = _DuplicateKeys(d)
            d.key = dup
            flagged.append(True)
        return d

    bare = _STRING_RE.sub('""', text)
    _check_structure(bare, v)
    # the number hooks cost a Python call per number: only when a suspect literal is present
    numbers = {"parse_int": on_int, "parse_float": on_float} if _SUSPECT_NUMBER_RE.search(bare) else {}
    try:
        doc = json.loads(text, parse_constant=on_constant, object_pairs_hook=on_object, **numbers)
    except json.JSONDecodeError as exc:
        v.fail("(json)", f"not valid JSON: {exc}")
    if flagged:
        _report_refused(doc, v)
    return doc


def _report_refused(doc, v: "_Validator") -> None:
    stack = [(doc, "")]
    while stack:  # depth-first, in document order, without recursion
        node, where = stack.pop()
        if isinstance(node, _Refused):
            v.fail(where or "(root)", node.reason)
        if isinstance(node, _DuplicateKeys):
            name = f"{where}.{node.key}" if where else node.key
            v.fail(name, "duplicate key: the object holds it more than once (readers differ in which value counts)")
        if isinstance(node, dict):
            stack.extend(reversed([(x, f"{where}.{k}" if where else k) for k, x in node.items()]))
        elif isinstance(node, list):
            stack.extend(reversed([(x, f"{where}[{i}]") for i, x in enumerate(node)]))


# -- field validation ------------------------------------------------------------------

_NUMBER_TYPES = (int, float)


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

    def integer(self, obj: dict, key: str, where: str, lo: int, hi: int, limit: str = "") -> int:
        """An int field in [lo, hi]; ``limit`` names the constant behind ``hi``."""
        name = f"{where}.{key}" if where else key
        x = self.get(obj, key, where, int, "an integer")
        if x < lo:
            self.fail(name, f"must be >= {lo}, got {x}")
        if x > hi:
            self.fail(name, f"must be <= {hi}{f' ({limit})' if limit else ''}, got {x}")
        return x

    def number(self, value, name: str) -> float:
        if isinstance(value, bool) or not isinstance(value, _NUMBER_TYPES):
            self.fail(name, f"must be a number, got {type(value).__name__}")
        x = float(value)  # ints have at most MAX_INT_DIGITS digits: always representable
        if not math.isfinite(x):
            self.fail(name, "must be finite")
        if abs(x) > MAX_MAGNITUDE:
            self.fail(name, f"|{x!r}| exceeds {MAX_MAGNITUDE:g} (MAX_MAGNITUDE)")
        return x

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
        if len(lst) > MAX_SIGNALS:
            self.fail(f"{where}.{key}", f"holds {len(lst)} names, at most {MAX_SIGNALS} allowed (MAX_SIGNALS)")
        return lst

    def indices(self, obj: dict, key: str, where: str, limit: int) -> list:
        lst = self.get(obj, key, where, list, "a list of integers")
        if not lst:
            self.fail(f"{where}.{key}", "must not be empty")
        if len(lst) > limit:
            self.fail(f"{where}.{key}", f"holds {len(lst)} indices, more than the {limit} distinct ones in range")
        for i, x in enumerate(lst):
            if isinstance(x, bool) or not isinstance(x, int) or not 0 <= x < limit:
                self.fail(f"{where}.{key}[{i}]", f"must be an integer in 0..{limit - 1}, got {x!r}")
        if len(set(lst)) != len(lst):
            self.fail(f"{where}.{key}", "indices must be distinct")
        return lst

    def tensor(self, value, name: str, shape: tuple) -> np.ndarray:
        """Nested lists of finite numbers of exactly ``shape`` (lengths checked before allocation)."""
        if not shape:
            return np.asarray(self.number(value, name))
        if not isinstance(value, list) or len(value) != shape[0]:
            got = len(value) if isinstance(value, list) else type(value).__name__
            self.fail(name, f"must be a list of {shape[0]} entries (shape {shape}), got {got}")
        if len(shape) == 2:
            return self.matrix(value, name, shape[0], shape[1])
        return np.array([self.tensor(x, f"{name}[{i}]", shape[1:]) for i, x in enumerate(value)]).reshape(shape)

    def statespace(self, obj: dict, key: str, where: str, nu: int, ny: int | None) -> tuple:
        """A discrete state space {nx, A, B, C, D}; ``ny=None``: any number of outputs (1..MAX_SIGNALS)."""
        where = f"{where}.{key}"
        ss = self.get(obj, key, where.rsplit(".", 1)[0], dict, "an object")
        nx = self.integer(ss, "nx", where, 0, MAX_STATES, "MAX_STATES")
        if ny is None:
            D = self.get(ss, "D", where, list, "a list")
            ny = len(D)
            if ny < 1:
                self.fail(f"{where}.D", "must have at least one row")
            if ny > MAX_SIGNALS:
                self.fail(f"{where}.D", f"has {ny} rows (outputs), at most {MAX_SIGNALS} allowed (MAX_SIGNALS)")
        shapes = {"A": (nx, nx), "B": (nx, nu), "C": (ny, nx), "D": (ny, nu)}
        return tuple(self.matrix(self.get(ss, k, where, list, "a list"), f"{where}.{k}", r, c)
                     for k, (r, c) in shapes.items())

    def matrix(self, value, name: str, rows: int, cols: int) -> np.ndarray:
        """A rows x cols list of rows of numbers; every length is checked before the array exists."""
        if not isinstance(value, list) or len(value) != rows:
            got = len(value) if isinstance(value, list) else type(value).__name__
            self.fail(name, f"must be a list of {rows} rows, got {got}")
        for i, row in enumerate(value):
            if not isinstance(row, list) or len(row) != cols:
                got = len(row) if isinstance(row, list) else type(row).__name__
                self.fail(f"{name}[{i}]", f"must be a row of {cols} numbers, got {got}")
        if rows * cols == 0:
            return np.zeros((rows, cols))
        # fast path: exact int/float entries (type() excludes bool and refused values) as one array
        if all(type(x) is float or type(x) is int for row in value for x in row):
            out = np.array(value, dtype=np.float64).reshape(rows, cols)
            bad = np.argwhere(~(np.abs(out) <= MAX_MAGNITUDE))
            if not bad.size:
                return out
            i, j = (int(t) for t in bad[0])
            self.number(value[i][j], f"{name}[{i}][{j}]")  # raises with the reason
        out = np.empty((rows, cols))
        for i, row in enumerate(value):
            for j, x in enumerate(row):
                out[i, j] = self.number(x, f"{name}[{i}][{j}]")
        return out


def _tuple(types) -> tuple:
    return types if isinstance(types, tuple) else (types,)


# -- semantic checks -------------------------------------------------------------------


def _classify(poles: np.ndarray, tol: float) -> dict:
    """The writer's classification (:func:`checks.stability`) with the unit-circle band ``tol``.

    ``tol`` is at least the writer's ``UNIT_TOL``; where a pole lies within a band wider than
    :data:`MAX_ROUNDING_TOL` float64 rounding could decide, and the status is ``"undecided"``.
    """
    from avis_design.export.checks import stability

    rep = stability(poles, unit_tol=tol)
    rep["tolerance"] = float(tol)
    if poles.size and tol > MAX_ROUNDING_TOL and bool(np.any(np.abs(np.abs(poles) - 1.0) <= tol)):
        rep["status"] = "undecided"
    return rep


def matrix_stability(A: np.ndarray) -> dict:
    """Poles of a discrete ``A`` classified with a tolerance relative to its scale.

    Eigenvalues by LAPACK (``numpy.linalg.eigvals``, which balances A); their backward error is
    about eps * ||balanced A||_F, so the unit-circle band is ``max(UNIT_TOL, 4 sqrt(n) eps
    ||A_bal||_F)`` (:func:`scipy.linalg.matrix_balance`): a pole within the band is "marginal"
    (or "undecided" when the band exceeds :data:`MAX_ROUNDING_TOL`), beyond it "unstable".
    """
    import scipy.linalg

    from avis_design.export.checks import UNIT_TOL

    n = A.shape[0]
    if n == 0:
        return _classify(np.zeros(0, dtype=complex), UNIT_TOL)
    balanced = scipy.linalg.matrix_balance(A, permute=True, separate=False)[0]
    with np.errstate(over="ignore", invalid="ignore"):
        scale = float(np.linalg.norm(balanced))
    tol = max(UNIT_TOL, 4.0 * math.sqrt(n) * _EPS * scale) if math.isfinite(scale) else math.inf
    return _classify(np.linalg.eigvals(A), tol)


def section_poles(a1, a2) -> np.ndarray:
    """Both roots of z^2 + a1 z + a2 per section (cancellation-free form of the quadratic formula)."""
    a1, a2 = np.asarray(a1, dtype=float), np.asarray(a2, dtype=float)
    root = np.sqrt((a1 * a1 - 4.0 * a2).astype(complex))
    q = -0.5 * (a1 + np.where(a1 >= 0.0, 1.0, -1.0) * root)
    nz = q != 0  # q == 0 only for a1 == a2 == 0: both roots 0
    other = np.where(nz, a2 / np.where(nz, q, 1.0), 0.0)
    return np.concatenate([q, other])


def sections_stability(sections: np.ndarray) -> dict:
    """Poles of SOS rows [b0, b1, b2, 1, a1, a2] classified like :func:`matrix_stability`
    (band ``max(UNIT_TOL, 8 eps max(1 + |a1| + |a2|))``)."""
    from avis_design.export.checks import UNIT_TOL

    sections = np.asarray(sections, dtype=float).reshape(-1, 6)
    if not sections.shape[0]:
        return _classify(np.zeros(0, dtype=complex), UNIT_TOL)
    a1, a2 = sections[:, 4], sections[:, 5]
    tol = max(UNIT_TOL, 8.0 * _EPS * float(np.max(1.0 + np.abs(a1) + np.abs(a2))))
    return _classify(section_poles(a1, a2), tol)


def _ss_response(A, B, C, D, z) -> np.ndarray:
    """D + C (zI - A)^-1 B at each z, shape (nz, ny, nu).

    Complex Schur form A = Z T Z^H once (``scipy.linalg.schur``), then back substitution
    through the upper-triangular zI - T for all points at once, row by row (O(n^2 nu) per
    point, backward stable).  A point on an eigenvalue gives inf/NaN (caught by the caller).
    """
    import scipy.linalg

    n = A.shape[0]
    if n == 0:
        return np.broadcast_to(D.astype(complex), (z.size, *D.shape)).copy()
    T, Z = scipy.linalg.schur(A, output="complex")
    Bt, Ct = Z.conj().T @ B, C @ Z
    nz, nu = z.size, B.shape[1]
    X = np.empty((n, nz * nu), dtype=complex)  # row i: x_i at every point, point-major
    rhs = np.tile(Bt, (1, nz))  # [i, k nu + m] = Bt[i, m]
    with np.errstate(all="ignore"):
        den = np.repeat(z, nu)  # matches the point-major layout
        for i in range(n - 1, -1, -1):  # x_i = (Bt_i + sum_{j>i} T_ij x_j) / (z - T_ii)
            # elementwise, not a BLAS product: n small multithreaded calls stall on a busy machine
            X[i] = (rhs[i] + (T[i, i + 1:, None] * X[i + 1:]).sum(axis=0)) / (den - T[i, i])
        return D[None, :, :] + (Ct @ X).reshape(D.shape[0], nz, nu).transpose(1, 0, 2)


def sos_response(sections: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Product over the rows of (b0 + b1 w + b2 w^2)/(1 + a1 w + a2 w^2) at w = z^-1."""
    h = np.ones_like(w, dtype=complex)
    with np.errstate(all="ignore"):
        for b0, b1, b2, a0, a1, a2 in sections:
            h = h * (b0 + w * (b1 + w * b2)) / (a0 + w * (a1 + w * a2))
    return h


def sos_vs_ss_deviation(A, B, C, D, channels, dt: float) -> dict:
    """H-infinity-relative deviation of the SOS channels from the state space (reader's check).

    The measure of :func:`avis_design.export.realization.sos_deviation` -- max_f ||H_sos -
    H_ss||_2 / max_f ||H_ss||_2 over 400 log-spaced frequencies from 0.49 fs / 1e5 to 0.49 fs
    -- evaluated on every k-th of those points when n^2 nu exceeds the budget
    (:data:`SOS_CHECK_BUDGET`, at least :data:`SOS_CHECK_MIN_POINTS` points): a subset of the
    writer's grid, so the reader's number does not exceed the writer's (up to rounding in the
    two computations of H_ss, ~1e-11 relative).  A non-finite response gives a NaN deviation
    (fails).  Returns ``{"hinf_relative_deviation", "worst_at_hz", "n_points"}``.
    """
    n, nu = A.shape[0], D.shape[1]
    fs = 1.0 / dt
    grid = np.logspace(math.log10(0.49 * fs) - 5.0, math.log10(0.49 * fs), SOS_CHECK_POINTS)
    per_point = max(1, n * n * nu)
    k = int(min(SOS_CHECK_POINTS, max(SOS_CHECK_MIN_POINTS, SOS_CHECK_BUDGET // per_point)))
    f = grid[np.unique(np.round(np.linspace(0, SOS_CHECK_POINTS - 1, k)).astype(int))]
    z = np.exp(2j * np.pi * f * dt)
    hr = _ss_response(A, B, C, D, z)
    hs = np.zeros_like(hr)
    for ch in channels:
        hs[:, ch["output"], ch["input"]] = sos_response(ch["sections"], 1.0 / z)
    out = {"hinf_relative_deviation": math.nan, "worst_at_hz": math.nan, "n_points": int(f.size)}
    finite = np.isfinite(hr).all(axis=(1, 2)) & np.isfinite(hs).all(axis=(1, 2))
    if not finite.all():
        out["worst_at_hz"] = float(f[np.argmin(finite)])
        return out
    with np.errstate(over="ignore", invalid="ignore"):
        num = np.linalg.norm(hs - hr, ord=2, axis=(1, 2))
        den = np.linalg.norm(hr, ord=2, axis=(1, 2))
    ref = float(np.max(den))
    i = int(np.argmax(num))
    out["hinf_relative_deviation"] = float(num[i] / ref) if ref > 0 else float(num[i])
    out["worst_at_hz"] = float(f[i])
    return out


def _require_stable(v: "_Validator", rep: dict, name: str, allowed: bool) -> None:
    if allowed or rep["status"] in ("stable", "marginal"):
        return
    if rep["status"] == "undecided":
        v.fail(name, f"stability cannot be decided in float64: a pole lies within the rounding band "
                     f"{rep['tolerance']:.3g} of the unit circle (max|z| = {rep['max_abs_pole']:.12g}); "
                     "metadata.allow_unstable is null")
    v.fail(name, f"unstable: max|z| = {rep['max_abs_pole']:.12g} (spectral radius > 1 + {rep['tolerance']:.3g}, or a "
                 "repeated pole on the unit circle) and metadata.allow_unstable is null")


def _semantic_checks(v: "_Validator", mats: dict, sos, dt: float, allowed: bool) -> dict:
    """Stability of the state space and the sections, and SOS == state space (see read_json)."""
    try:
        ss_stab = matrix_stability(mats["A"])
    except np.linalg.LinAlgError as exc:
        v.fail("coefficients.state_space.A", f"eigenvalues cannot be computed: {exc}")
    _require_stable(v, ss_stab, "coefficients.state_space.A", allowed)
    sos_stab, dev = None, None
    if sos is not None:
        for c, ch in enumerate(sos):
            _require_stable(v, sections_stability(ch["sections"]), f"coefficients.sos[{c}].sections", allowed)
        # all channels together, as the writer classifies them (a unit-circle pole in two channels repeats)
        sos_stab = sections_stability(np.vstack([ch["sections"] for ch in sos]))
        _require_stable(v, sos_stab, "coefficients.sos", allowed)
        from avis_design.export.realization import SOS_TOL

        try:
            dev = sos_vs_ss_deviation(mats["A"], mats["B"], mats["C"], mats["D"], sos, dt)
        except np.linalg.LinAlgError as exc:
            v.fail("coefficients.sos", f"the cascade's response cannot be compared with the state space: {exc}")
        dev["tolerance"] = SOS_TOL
        dev["passed"] = bool(dev["hinf_relative_deviation"] <= SOS_TOL)
        if not dev["passed"]:
            v.fail("coefficients.sos", f"the cascade differs from coefficients.state_space: H-infinity relative "
                                       f"deviation {dev['hinf_relative_deviation']:.3g} at {dev['worst_at_hz']:.6g} Hz "
                                       f"(tolerance {SOS_TOL:g}, {dev['n_points']} frequencies)")
    return {"stability": {"state_space": ss_stab, "sos": sos_stab}, "sos_vs_ss": dev}


def read_json(path) -> ControllerFile:
    """Load and validate the controller file at ``path`` (see :func:`parse_document`).

    At most :data:`MAX_FILE_BYTES` are read, and only from a regular file; a missing file
    raises ``FileNotFoundError``, everything else :class:`ControllerFileError`.
    """
    path = Path(path)
    return parse_document(_read_text(path, _Validator(path)), path)


def parse_document(text: str, path) -> ControllerFile:
    """Validate the text of a controller file; ``path`` is where it is (or will be) stored.

    Checks, in order: the byte size, nesting depth, container and value counts (text scan), JSON
    syntax with refused NaN/Infinity, out-of-range numbers, over-long integers and duplicate
    keys (each named by its field); ``format``, ``format_version``; every required field and
    its type; declared sizes against the limits (``MAX_*``) and the actual list lengths, before
    any array is allocated; matrix shapes against the signal lists; finite numbers with
    |x| <= :data:`MAX_MAGNITUDE`; SOS rows (6 numbers, a0 == 1, channel indices in range,
    distinct outputs, at most :data:`MAX_SECTIONS`); the ``adaptation`` section; the
    ``sha256``; then the semantics: the state space and every SOS cascade stable or marginal
    (:func:`matrix_stability`, :func:`sections_stability`) unless ``metadata.allow_unstable``
    gives a reason, and the cascade equal to the state space (:func:`sos_vs_ss_deviation` <=
    ``SOS_TOL`` = 1e-6).  Any failure raises :class:`ControllerFileError` naming the file and
    the field.
    """
    path = Path(path)
    v = _Validator(path)
    if len(text) > MAX_FILE_BYTES or len(text.encode("utf-8", "surrogatepass")) > MAX_FILE_BYTES:
        v.fail("(file)", f"larger than {MAX_FILE_BYTES} bytes (MAX_FILE_BYTES): not a controller file this reader loads")
    doc = _parse(text, v)
    if not isinstance(doc, dict):
        v.fail("(root)", "must be a JSON object")
    fmt = v.get(doc, "format", "", str, "a string")
    if fmt != FORMAT:
        v.fail("format", f"expected {FORMAT!r}, got {fmt[:80]!r}")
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
        v.fail("metadata.realization", f"must be one of {REALIZATIONS}, got {realization[:40]!r}")
    disc = v.get(md, "discretization", "metadata", dict, "an object")
    v.get(disc, "method", "metadata.discretization", str, "a string")
    tk = v.get(md, "toolkit", "metadata", dict, "an object")
    v.get(tk, "version", "metadata.toolkit", str, "a string")
    allow = md.get("allow_unstable")
    if allow is not None and (not isinstance(allow, str) or not allow.strip()):
        v.fail("metadata.allow_unstable", "must be null or a non-empty reason (string)")
    sigs = {}
    for key in ("inputs", "outputs"):
        lst = v.get(md, key, "metadata", list, "a list")
        if not lst:
            v.fail(f"metadata.{key}", "must not be empty")
        if len(lst) > MAX_SIGNALS:
            v.fail(f"metadata.{key}", f"holds {len(lst)} signals, at most {MAX_SIGNALS} allowed (MAX_SIGNALS)")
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
    nx = v.integer(ss, "nx", "coefficients.state_space", 0, MAX_STATES, "MAX_STATES")
    mats = {}
    for name, (r, c) in {"A": (nx, nx), "B": (nx, nu), "C": (ny, nx), "D": (ny, nu)}.items():
        mats[name] = v.matrix(v.get(ss, name, "coefficients.state_space", list, "a list"), f"coefficients.state_space.{name}", r, c)

    continuous = None
    raw_cont = coeffs.get("continuous")
    if raw_cont is not None:
        where = "coefficients.continuous"
        if not isinstance(raw_cont, dict):
            v.fail(where, "must be an object or null")
        nxc = v.integer(raw_cont, "nx", where, 0, MAX_STATES, "MAX_STATES")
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
        if len(raw_sos) > ny:
            v.fail("coefficients.sos", f"holds {len(raw_sos)} channels but the controller has {ny} outputs "
                                       "(no two channels may drive the same output)")
        total = 0
        for c, ch in enumerate(raw_sos):  # the count first: the rows are converted only below the limit
            where = f"coefficients.sos[{c}]"
            if not isinstance(ch, dict):
                v.fail(where, "must be an object")
            total += len(v.get(ch, "sections", where, list, "a list"))
            if total > MAX_SECTIONS:
                v.fail(f"{where}.sections", f"more than {MAX_SECTIONS} sections in all channels (MAX_SECTIONS)")
        channels = []
        for c, ch in enumerate(raw_sos):
            where = f"coefficients.sos[{c}]"
            i = v.get(ch, "input", where, int, "an integer")
            o = v.get(ch, "output", where, int, "an integer")
            if not 0 <= i < nu:
                v.fail(f"{where}.input", f"must be in 0..{nu - 1}, got {i}")
            if not 0 <= o < ny:
                v.fail(f"{where}.output", f"must be in 0..{ny - 1}, got {o}")
            sections = ch["sections"]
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
        if nx * nx * nu > MAX_SOS_WORK:
            v.fail("coefficients.sos", f"nx^2 * inputs = {nx * nx * nu} exceeds {MAX_SOS_WORK} (MAX_SOS_WORK): too large "
                                       "to compare the cascade with the state space; use realization 'ss'")
        sos = tuple(channels)

    checks = v.get(doc, "checks", "", dict, "an object")
    v.get(checks, "stability", "checks", dict, "an object")

    adaptation = doc.get("adaptation")
    if adaptation is not None:
        if version < 2:
            v.fail("adaptation", f"needs format_version 2, the file says {version}")
        validate_adaptation(adaptation, nu=nu, ny=ny, fs_hz=fs, path=path, allow_unstable=allow is not None)

    actual = payload_sha256(doc)
    if sha.lower() != actual:
        v.fail("sha256", f"checksum mismatch: file says {sha[:80]}, content hashes to {actual} (file modified or corrupted)")
    validation = _semantic_checks(v, mats, sos, 1.0 / fs, allow is not None)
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
        validation=validation,
    )


def validate_adaptation(section, *, nu: int, ny: int, fs_hz: float, path="(adaptation)",
                        allow_unstable: bool = False) -> dict:
    """Check an ``adaptation`` section against the controller's nu inputs, ny outputs and fs.

    ``"feaf"``: gain law and parameters, basis filter (nu inputs -> n_basis), error filter
    (n_err error inputs -> ny raw filtered errors), both stable or marginal
    (:func:`matrix_stability`), loops (outputs, basis indices, positive scales, initial
    weights and mask shapes, error sign +-1, regressor filter with a0 = 1 and stable or
    marginal poles, step size mu > 0).  ``"fxlms"``: the :meth:`FxLMS.state_dict` keys with
    shapes W (n_act, n_ref, n_w), V (n_err, n_act, n_v), H (n_err, n_ref, n_h), n_ref = nu,
    n_act = ny, taps <= :data:`MAX_TAPS`, working array <= :data:`MAX_ADAPTIVE_WORK`, the
    signal-name lists.  All numbers finite with |x| <= :data:`MAX_MAGNITUDE`; unstable filters
    pass only with ``allow_unstable``.  Raises :class:`ControllerFileError` naming the field
    (``adaptation.groups[1].mu``).  Returns ``section`` unchanged.
    """
    v = _Validator(Path(path))
    w = "adaptation"
    if not isinstance(section, dict):
        v.fail(w, "must be an object or null")
    kind = v.get(section, "kind", w, str, "a string")
    if kind not in ADAPTATION_KINDS:
        v.fail(f"{w}.kind", f"unknown adaptation kind {kind[:40]!r}; one of {ADAPTATION_KINDS}")
    fs = v.positive(section, "fs_hz", w)
    if not math.isclose(fs, fs_hz, rel_tol=1e-12):
        v.fail(f"{w}.fs_hz", f"{fs!r} differs from metadata.sample_rate_hz = {fs_hz!r}")
    if kind == "fxlms":
        _validate_fxlms(v, section, nu, ny)
        return section
    law = v.get(section, "law", w, str, "a string")
    if law not in FEAF_LAWS:
        v.fail(f"{w}.law", f"unknown gain law {law[:40]!r}; one of {FEAF_LAWS}")
    lp = v.get(section, "law_parameters", w, dict, "an object")
    lam = v.positive(lp, "lam", f"{w}.law_parameters")
    if lam > 1:
        v.fail(f"{w}.law_parameters.lam", f"forgetting factor must be in (0, 1], got {lam!r}")
    v.positive(lp, "p0", f"{w}.law_parameters")
    v.positive(lp, "q", f"{w}.law_parameters", allow_zero=True)
    v.positive(lp, "r", f"{w}.law_parameters")
    v.get(section, "modified_error", w, bool, "a boolean")
    v.integer(section, "warmup_samples", w, 0, 2**63 - 1, "a 64-bit sample counter")
    v.positive(section, "divergence_factor", w)
    err = v.names(section, "error_names", w)
    v.names(section, "error_units", w, len(err))
    basis = v.statespace(section, "basis_filter", w, nu, None)
    nb = basis[3].shape[0]
    errf = v.statespace(section, "error_filter", w, len(err), ny)
    for key, A in (("basis_filter", basis[0]), ("error_filter", errf[0])):
        try:
            rep = matrix_stability(A)
        except np.linalg.LinAlgError as exc:
            v.fail(f"{w}.{key}.A", f"eigenvalues cannot be computed: {exc}")
        _require_stable(v, rep, f"{w}.{key}.A", allow_unstable)
    groups = v.get(section, "groups", w, list, "a list")
    if not groups:
        v.fail(f"{w}.groups", "must hold at least one loop")
    if len(groups) > ny:
        v.fail(f"{w}.groups", f"holds {len(groups)} loops but the controller has {ny} outputs (loops drive distinct outputs)")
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
            if key == "a":
                if c[0] != 1.0:
                    v.fail(f"{gw}.regressor_filter.a[0]", f"must be 1, got {c[0]!r}")
                a = np.zeros(3)
                a[:c.size] = c
                row = np.array([[1.0, 0.0, 0.0, 1.0, a[1], a[2]]])
                _require_stable(v, sections_stability(row), f"{gw}.regressor_filter.a", allow_unstable)
        v.positive(g, "mu", gw)
    return section


def _validate_fxlms(v: _Validator, d: dict, nu: int, ny: int) -> None:
    w = "adaptation"
    hi = {"n_ref": MAX_SIGNALS, "n_act": MAX_SIGNALS, "n_err": MAX_SIGNALS, "n_w": MAX_TAPS, "n_v": MAX_TAPS, "n_h": MAX_TAPS}
    n = {key: v.integer(d, key, w, 0 if key == "n_h" else 1, top, "MAX_SIGNALS" if top == MAX_SIGNALS else "MAX_TAPS")
         for key, top in hi.items()}
    if n["n_ref"] != nu:
        v.fail(f"{w}.n_ref", f"is {n['n_ref']} but the controller has {nu} inputs (the references)")
    if n["n_act"] != ny:
        v.fail(f"{w}.n_act", f"is {n['n_act']} but the controller has {ny} outputs (the actuators)")
    work = n["n_err"] * n["n_act"] * n["n_ref"] * n["n_w"]
    if work > MAX_ADAPTIVE_WORK:
        v.fail(f"{w}.n_w", f"the filtered-reference history n_err*n_act*n_ref*n_w = {work} exceeds "
                           f"{MAX_ADAPTIVE_WORK} (MAX_ADAPTIVE_WORK)")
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
        except (ValueError, TypeError):
            v.fail(f"{w}.probe_state", f"must be 16 hex digits (the probe generator's position), got {str(ps)[:40]!r}")
    v.tensor(v.get(d, "W", w, list, "a list"), f"{w}.W", (n["n_act"], n["n_ref"], n["n_w"]))
    v.tensor(v.get(d, "V", w, list, "a list"), f"{w}.V", (n["n_err"], n["n_act"], n["n_v"]))
    H = v.get(d, "H", w, list, "a list")
    if n["n_h"] or H:
        v.tensor(H, f"{w}.H", (n["n_err"], n["n_ref"], n["n_h"]))
    v.names(d, "reference_names", w, n["n_ref"])
    v.names(d, "actuator_names", w, n["n_act"])
    v.names(d, "error_names", w, n["n_err"])
    v.names(d, "error_units", w, n["n_err"])
