"""Unit handling for rig files: parse a (value, unit) pair and convert it to SI.

pint does the parsing and dimensional analysis; this module fixes the registry, checks every
unit string before pint sees it, and words the errors.

Why the check: pint evaluates a unit expression as arithmetic on its tokens, so
``"10**10**10"`` computes a number with ten billion digits (it never returns), ``"m**1e300"``
is accepted, and long or deeply nested strings cost quadratic time or exhaust the recursion
limit.  :func:`check_unit` therefore admits at most :data:`MAX_UNIT_LENGTH` characters from
:data:`UNIT_CHARACTERS` and, on the string as pint will evaluate it (after pint's own
preprocessing, :func:`pint.util.string_preprocessor`: ``^`` -> ``**``, ``m²`` -> ``m**(2)``,
``m squared`` -> ``m**2``, spaces between names -> ``*``), only this grammar::

    unit     := "" | product
    product  := factor (["*" | "/"] factor)*        (no operator: multiplication)
    factor   := atom ["**" exponent]                (one exponent: "m**2**3" is refused)
    atom     := NAME | "1" | "(" product ")"        (parentheses at most MAX_UNIT_NESTING deep)
    exponent := [sign] NUMBER | "(" [sign] NUMBER ["/" NUMBER] ")"

with NUMBER a plain decimal (``2``, ``0.5``) and the exponent's magnitude at most
:data:`MAX_UNIT_EXPONENT`.  Every pint error on a checked string, of any type, becomes a
:class:`UnitError`; a converted value must be finite.
"""

from __future__ import annotations

import math
import re
from functools import lru_cache
from numbers import Real

#: longest unit string accepted (the built-in rig files use at most 9 characters)
MAX_UNIT_LENGTH = 64
#: largest exponent magnitude in a unit (``A^2*s^4/(kg*m^3)`` needs 4)
MAX_UNIT_EXPONENT = 6
#: deepest nesting of parentheses in a unit
MAX_UNIT_NESTING = 3
#: the characters a unit string may hold: ASCII letters and digits, ``_ * / ^ ( ) . - +``,
#: space, and ``µ μ Ω Å ° ² ³ ⁻ ·``
UNIT_CHARACTERS = frozenset("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789"
                            "_*/^().-+ µμΩÅ°²³⁻·")

_TOKEN = re.compile(r"\s*(?:(?P<name>[^\W\d]\w*)|(?P<number>[\d.]\w*(?:\.\w*)*)|(?P<op>\*\*|[*/()+-]))")
_NUMBER = re.compile(r"\d+(?:\.\d+)?")


class UnitError(ValueError):
    """A unit string that is refused, cannot be parsed, has not the expected dimension, or a
    value that is not finite in SI.  ``part`` says which field of a (value, unit) pair is at
    fault: ``"unit"`` or ``"value"``."""

    def __init__(self, message: str, part: str = "unit"):
        super().__init__(message)
        self.part = part


@lru_cache(maxsize=1)
def registry():
    import pint  # imported on first use: a rig written in SI units never needs it

    return pint.UnitRegistry()


def _shown(unit: str) -> str:
    return repr(unit) if len(unit) <= 40 else repr(unit[:37]) + "..."


def check_unit(unit: str) -> None:
    """Raise :class:`UnitError` unless ``unit`` is short, made of :data:`UNIT_CHARACTERS` and,
    after pint's preprocessing, in the grammar of the module docstring."""
    if not isinstance(unit, str):
        raise UnitError(f"a unit must be a string, got {type(unit).__name__}")
    if len(unit) > MAX_UNIT_LENGTH:
        raise UnitError(f"unit {_shown(unit)} is longer than {MAX_UNIT_LENGTH} characters")
    bad = next((c for c in unit if c not in UNIT_CHARACTERS), None)
    if bad is not None:
        raise UnitError(f"unit {_shown(unit)} holds the character {bad!r} (U+{ord(bad):04X}), which a unit may not "
                        "(letters, digits, _ * / ^ ( ) . - + space)")
    from pint.util import string_preprocessor

    _Grammar(unit, string_preprocessor(unit)).check()


class _Grammar:
    """Recursive descent over the tokens of a preprocessed unit (at most MAX_UNIT_LENGTH
    characters and MAX_UNIT_NESTING parentheses deep: the recursion is bounded)."""

    def __init__(self, unit: str, text: str):
        self.unit, self.tokens, pos = unit, [], 0
        while pos < len(text):
            m = _TOKEN.match(text, pos)
            if m is None:
                if text[pos:].strip():
                    self.fail(f"cannot read it from {text[pos:pos + 10]!r}")
                break
            self.tokens.append((m.lastgroup, m.group(m.lastgroup)))
            pos = m.end()
        self.i = 0
        self.depth = 0

    def fail(self, why: str) -> None:
        raise UnitError(f"unit {_shown(self.unit)} is refused: {why}")

    def peek(self) -> tuple[str, str]:
        return self.tokens[self.i] if self.i < len(self.tokens) else ("end", "")

    def take(self) -> tuple[str, str]:
        tok = self.peek()
        self.i += 1
        return tok

    def check(self) -> None:
        if self.tokens:
            self.product()
        if self.peek()[0] != "end":
            self.fail(f"unexpected {self.peek()[1]!r}")

    def product(self) -> None:
        self.factor()
        while True:
            kind, tok = self.peek()
            if kind == "op" and tok in ("*", "/"):
                self.take()
                self.factor()
            elif kind in ("name", "number") or tok == "(":
                self.factor()
            else:
                return

    def factor(self) -> None:
        self.atom()
        if self.peek() == ("op", "**"):
            self.take()
            self.exponent()
            if self.peek() == ("op", "**"):
                self.fail("an exponent cannot itself have an exponent (write the product)")

    def atom(self) -> None:
        kind, tok = self.take()
        if kind == "name":
            return
        if kind == "number":
            if not tok[0].isdigit():
                self.fail(f"unexpected {tok!r}")
            if tok != "1":
                self.fail(f"a unit has no numeric factor ({tok!r}; only '1', as in '1/s')")
            return
        if tok == "(":
            self.depth += 1
            if self.depth > MAX_UNIT_NESTING:
                self.fail(f"parentheses nested deeper than {MAX_UNIT_NESTING}")
            self.product()
            if self.take() != ("op", ")"):
                self.fail("a '(' is not closed")
            self.depth -= 1
            return
        self.fail(f"expected a unit name, got {tok!r}" if tok else "it ends where a unit name is expected")

    def exponent(self) -> None:
        paren = self.peek() == ("op", "(")
        if paren:
            self.take()
        sign = self.take()[1] if self.peek() in (("op", "-"), ("op", "+")) else "+"
        value = self.number()
        if paren:
            if self.peek() == ("op", "/"):
                self.take()
                den = self.number()
                if den == 0:
                    self.fail("an exponent divides by zero")
                value /= den
            if self.take() != ("op", ")"):
                self.fail("the exponent's '(' is not closed")
        if abs(value) > MAX_UNIT_EXPONENT:
            self.fail(f"exponent {sign if sign == '-' else ''}{value:g} is beyond +-{MAX_UNIT_EXPONENT}")

    def number(self) -> float:
        kind, tok = self.take()
        if kind != "number" or not _NUMBER.fullmatch(tok):
            self.fail(f"an exponent must be a plain number, got {tok!r}")
        return float(tok)


@lru_cache(maxsize=512)
def _units(unit: str):
    """The pint unit of ``unit`` (checked first); UnitError for anything pint raises."""
    check_unit(unit)
    ureg = registry()
    try:
        return ureg.parse_units(unit)
    except Exception as exc:  # pint raises many unrelated types (also Recursion-, Overflow-, TypeError)
        raise UnitError(f"cannot parse unit '{unit}' ({exc.__class__.__name__})") from None


def to_si(value: float, unit: str, expected_si: str) -> float:
    """Convert ``value`` given in ``unit`` to the SI unit ``expected_si``.

    Raises :class:`UnitError` when ``value`` is not a finite real number (``part="value"``),
    when ``unit`` is refused by :func:`check_unit`, cannot be parsed or is not of the same
    dimension as ``expected_si`` (radians count as dimensionless, as in SI), or when the
    converted value is not finite (``part="value"``, e.g. 1e300 in ``"Gm^3"``).  A unit written
    exactly as the expected SI unit is taken as it is (no parsing needed).
    """
    if isinstance(value, bool) or not isinstance(value, Real):
        raise UnitError(f"the value must be a number, got {type(value).__name__}", "value")
    try:
        number = float(value)
    except (OverflowError, ValueError):
        raise UnitError("the value is too large for a float", "value") from None
    if not math.isfinite(number):
        raise UnitError(f"the value must be finite, got {number}", "value")
    if not isinstance(unit, str):
        raise UnitError(f"a unit must be a string, got {type(unit).__name__}")
    if unit.replace(" ", "") == expected_si.replace(" ", ""):
        return number
    given_unit, target = _units(unit), _units(expected_si)
    try:
        given = registry().Quantity(number, given_unit)
        if given.dimensionality != registry().Quantity(1.0, target).dimensionality:
            raise UnitError(
                f"unit '{unit}' has dimension {given.dimensionality}, expected a unit convertible to '{expected_si}'"
            )
        si = float(given.to(target).magnitude)
    except UnitError:
        raise
    except Exception as exc:  # offset units in products, overflow in the factor, ...
        raise UnitError(f"cannot convert {number:g} {unit} to {expected_si} ({exc.__class__.__name__})") from None
    if not math.isfinite(si):
        raise UnitError(f"{number:g} {unit} is not a finite number in {expected_si}", "value")
    return si
