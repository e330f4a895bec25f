"""Argument checks for the public library functions: small, pure, and naming the argument.

Every checker takes the value, the argument's name as the caller spells it (``"nmeas"``,
``"omega"``, ``"parameter 'k_x'"``) and optionally ``error``, the exception class to raise
(a subclass of :class:`InputError`, e.g. ``SweepError``); it returns the value converted
(``int``, ``float``, ``ndarray``, ``control.StateSpace``) or raises ``error`` with a message
that starts with the name and sets ``.argument`` to it.

Conventions
-----------
* Counts are Python or numpy integers; ``bool`` and every float (also ``2.0``) are refused.
* Real numbers: ``int``/``float``/numpy reals, ``bool`` refused; finite unless said otherwise.
* Arrays are converted with numpy, object/str dtypes refused, finite unless said otherwise.
* Frequency grids: 1-D, non-empty, finite, positive (or >= 0 when ``allow_zero``), strictly
  increasing (unless ``increasing=False``), at most ``limit`` points.
* Grid sizes are multiplied as Python integers (no overflow) and compared with the limit
  *before* anything of that size is allocated.
* LTI systems: ``control.StateSpace``, ``control.TransferFunction`` or a static gain array;
  transfer-function coefficients are checked finite *before* conversion (slycot's ``td04ad``
  never returns on a NaN coefficient), state-space matrices after.
"""

from __future__ import annotations

import math
import numbers
from typing import Iterable, Sequence

import numpy as np

__all__ = ["InputError", "integer", "real", "boolean", "choice", "array", "frequencies", "grid_size",
           "lti", "string_list"]


class InputError(ValueError):
    """A public function was given an argument it cannot use; ``argument`` names it."""

    def __init__(self, message: str, argument: str | None = None):
        super().__init__(message)
        self.argument = argument


def _fail(error, name: str, text: str):
    exc = error(f"{name}: {text}")
    try:
        exc.argument = name
    except AttributeError:  # pragma: no cover - an error class with slots
        pass
    return exc


def _shown(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def integer(value, name: str, *, minimum: int | None = None, maximum: int | None = None,
            error: type[Exception] = InputError) -> int:
    """``value`` as ``int``; refuses bool, floats (also integral ones), strings, None."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (numbers.Integral, np.integer)):
        raise _fail(error, name, f"must be an integer, got {_shown(value)} ({type(value).__name__})")
    v = int(value)
    if minimum is not None and v < minimum:
        raise _fail(error, name, f"must be >= {minimum}, got {v}")
    if maximum is not None and v > maximum:
        raise _fail(error, name, f"must be <= {maximum}, got {v}")
    return v


def real(value, name: str, *, finite: bool = True, positive: bool = False, nonnegative: bool = False,
         minimum: float | None = None, maximum: float | None = None,
         error: type[Exception] = InputError) -> float:
    """``value`` as ``float``.  ``finite`` (default) refuses inf and NaN (NaN is always
    refused); ``positive``: > 0; ``nonnegative``: >= 0; ``minimum``/``maximum`` inclusive."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (numbers.Real, np.floating, np.integer)):
        raise _fail(error, name, f"must be a real number, got {_shown(value)} ({type(value).__name__})")
    v = float(value)
    if math.isnan(v):
        raise _fail(error, name, "must be a number, got nan")
    if finite and math.isinf(v):
        raise _fail(error, name, f"must be finite, got {v}")
    if positive and not v > 0:
        raise _fail(error, name, f"must be > 0, got {v:g}")
    if nonnegative and not v >= 0:
        raise _fail(error, name, f"must be >= 0, got {v:g}")
    if minimum is not None and v < minimum:
        raise _fail(error, name, f"must be >= {minimum:g}, got {v:g}")
    if maximum is not None and v > maximum:
        raise _fail(error, name, f"must be <= {maximum:g}, got {v:g}")
    return v


def boolean(value, name: str, *, error: type[Exception] = InputError) -> bool:
    """``value`` as ``bool``; only ``True``/``False`` (and numpy bools) are accepted."""
    if not isinstance(value, (bool, np.bool_)):
        raise _fail(error, name, f"must be True or False, got {_shown(value)} ({type(value).__name__})")
    return bool(value)


def choice(value, name: str, options: Sequence, *, error: type[Exception] = InputError):
    """``value`` if it is one of ``options`` (==, and of the option's type: ``1`` is not ``"1"``,
    ``True`` not ``1``)."""
    for o in options:
        if isinstance(value, type(o)) and isinstance(o, bool) == isinstance(value, bool) and value == o:
            return value
    raise _fail(error, name, f"must be one of {list(options)}, got {_shown(value)}")


def string_list(value, name: str, *, allow_empty: bool = True, error: type[Exception] = InputError) -> list[str]:
    """A list of strings from a sequence of strings; a bare ``str`` is refused (it would
    iterate over its characters)."""
    if isinstance(value, (str, bytes)) or not isinstance(value, Iterable):
        raise _fail(error, name, f"must be a sequence of names, got {_shown(value)} ({type(value).__name__})")
    out = list(value)
    bad = [v for v in out if not isinstance(v, str)]
    if bad:
        raise _fail(error, name, f"entries must be strings, got {_shown(bad[0])} ({type(bad[0]).__name__})")
    if not allow_empty and not out:
        raise _fail(error, name, "must not be empty")
    return out


def array(value, name: str, *, ndim: int | Sequence[int] | None = None, shape: Sequence[int | None] | None = None,
          complex_ok: bool = False, finite: bool = True, min_size: int = 0, max_abs: float | None = None,
          error: type[Exception] = InputError) -> np.ndarray:
    """``value`` as a float (or, with ``complex_ok``, complex) ndarray.

    ``ndim``: required number of dimensions (or a tuple of allowed ones); ``shape``: required
    shape, ``None`` entries free; ``finite``: no inf/NaN; ``min_size``: at least that many
    entries; ``max_abs``: largest allowed ``max(|Re|, |Im|)``.
    """
    if isinstance(value, (str, bytes)) or value is None:
        raise _fail(error, name, f"must be a numeric array, got {_shown(value)}")
    try:
        arr = np.asarray(value)
    except (ValueError, TypeError) as exc:  # ragged nested lists
        raise _fail(error, name, f"must be a numeric array ({exc})") from None
    if arr.dtype == bool or arr.dtype.kind not in "iufc":
        raise _fail(error, name, f"must be a numeric array, got dtype {arr.dtype}")
    if arr.dtype.kind == "c":
        if not complex_ok:
            raise _fail(error, name, "must be real, got complex entries")
        arr = arr.astype(complex)
    else:
        arr = arr.astype(float)
    if ndim is not None:
        allowed = (ndim,) if isinstance(ndim, int) else tuple(ndim)
        if arr.ndim not in allowed:
            want = allowed[0] if len(allowed) == 1 else " or ".join(str(a) for a in allowed)
            raise _fail(error, name, f"must have {want} dimension(s), got shape {arr.shape}")
    if shape is not None:
        if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape)):
            want = "(" + ", ".join("any" if s is None else str(s) for s in shape) + ")"
            raise _fail(error, name, f"must have shape {want}, got {arr.shape}")
    if arr.size < min_size:
        raise _fail(error, name, f"needs at least {min_size} entries, got {arr.size}")
    if finite and arr.size and not np.all(np.isfinite(arr)):
        bad = int(np.size(arr) - np.count_nonzero(np.isfinite(arr)))
        raise _fail(error, name, f"contains {bad} non-finite entries (inf/nan)")
    if max_abs is not None and arr.size:
        big = float(max(np.max(np.abs(arr.real)), np.max(np.abs(arr.imag)) if arr.dtype.kind == "c" else 0.0))
        if big > max_abs:
            raise _fail(error, name, f"has entries of magnitude {big:.3g} > {max_abs:.3g}")
    return arr


def frequencies(value, name: str, *, allow_zero: bool = False, increasing: bool = True, min_points: int = 1,
                limit: int | None = None, error: type[Exception] = InputError) -> np.ndarray:
    """A 1-D frequency grid (scalars become one point): finite, positive (``allow_zero``:
    >= 0), strictly increasing (unless ``increasing=False``), ``min_points`` to ``limit``
    points."""
    arr = array(value, name, ndim=(0, 1), error=error)
    arr = np.atleast_1d(arr)
    if arr.size < min_points:
        raise _fail(error, name, f"needs at least {min_points} frequencies, got {arr.size}")
    if limit is not None and arr.size > limit:
        raise _fail(error, name, f"has {arr.size} frequencies, more than the limit {limit}")
    if allow_zero and np.any(arr < 0):
        raise _fail(error, name, f"frequencies must be >= 0, got {arr.min():g}")
    if not allow_zero and np.any(arr <= 0):
        raise _fail(error, name, f"frequencies must be > 0, got {arr.min():g}")
    if increasing and arr.size > 1 and np.any(np.diff(arr) <= 0):
        k = int(np.flatnonzero(np.diff(arr) <= 0)[0])
        raise _fail(error, name, f"must be strictly increasing, got {arr[k]:g} then {arr[k + 1]:g} "
                                 f"(points {k}, {k + 1})")
    return arr


def grid_size(counts: Iterable[int], name: str, limit: int, *, error: type[Exception] = InputError) -> int:
    """The product of ``counts`` (exact Python integers), refused if above ``limit``."""
    total = 1
    for c in counts:
        total *= int(c)
    if total > limit:
        raise _fail(error, name, f"{total:.4g} points exceed the limit of {limit:.4g}; "
                                 "refused before allocating anything")
    return total


def lti(sys, name: str, *, finite: bool = True, continuous: bool = False, max_abs: float | None = None,
        error: type[Exception] = InputError):
    """``sys`` as ``control.StateSpace``: a StateSpace, a TransferFunction (coefficients
    checked finite before the conversion) or a static gain (number or 2-D array).

    ``finite``: state-space matrices without inf/NaN; ``continuous``: refuse discrete time;
    ``max_abs``: largest allowed matrix entry.
    """
    import control

    if isinstance(sys, control.TransferFunction):
        for i in range(sys.noutputs):
            for j in range(sys.ninputs):
                num, den = np.atleast_1d(sys.num[i][j]), np.atleast_1d(sys.den[i][j])
                if not (np.all(np.isfinite(num)) and np.all(np.isfinite(den))):
                    raise _fail(error, name, f"transfer function [{i},{j}] has non-finite coefficients (inf/nan)")
                if not np.any(den != 0):
                    raise _fail(error, name, f"transfer function [{i},{j}] has a zero denominator")
        try:
            ss = control.tf2ss(sys)
        except ValueError as exc:  # improper transfer functions
            raise _fail(error, name, f"cannot be realised in state space ({exc})") from None
    elif isinstance(sys, control.StateSpace):
        ss = sys
    elif isinstance(sys, control.LTI):
        raise _fail(error, name, f"must be a StateSpace or TransferFunction, got {type(sys).__name__}")
    else:
        arr = array(sys, name, ndim=(0, 1, 2), finite=finite, error=error)
        arr = np.atleast_2d(arr)
        ss = control.ss(np.zeros((0, 0)), np.zeros((0, arr.shape[1])), np.zeros((arr.shape[0], 0)), arr)
    if continuous and ss.dt not in (0, None) and ss.dt is not False:
        raise _fail(error, name, f"must be continuous time, got sampling time {ss.dt}")
    if finite or max_abs is not None:
        for label, M in (("A", ss.A), ("B", ss.B), ("C", ss.C), ("D", ss.D)):
            M = np.asarray(M)
            if M.size == 0:
                continue
            if finite and not np.all(np.isfinite(M)):
                raise _fail(error, name, f"state-space matrix {label} contains inf/nan")
            if max_abs is not None and np.max(np.abs(M)) > max_abs:
                raise _fail(error, name, f"state-space matrix {label} has entries of magnitude "
                                         f"{np.max(np.abs(M)):.3g} > {max_abs:.3g}; rescale the signals")
    return ss
