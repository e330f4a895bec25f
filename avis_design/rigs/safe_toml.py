"""Reading untrusted rig files: bounded in size, time and shape, every refusal a RigError.

:func:`load_toml` turns the bytes of a rig file into a dict, or raises
:class:`~avis_design.rigs.RigError` naming the file and the place.  Steps, in order:

1. size: more than :data:`MAX_BYTES` bytes is refused before anything else looks at them;
2. UTF-8: a bad byte is reported with its byte offset, line, column and the field it is in;
   an empty (or whitespace-only) file, and one that starts with a byte order mark, are refused;
3. a pre-scan of the text with strings and comments blanked out (:func:`_prescan`, regular
   expressions only) refusing what makes :mod:`tomllib` slow or recursive: more than
   :data:`MAX_ITEMS` keys, array items and tables (tomllib's time is about linear in them),
   brackets nested deeper than :data:`MAX_DEPTH`, dotted keys and table headers of more than
   :data:`MAX_DEPTH` parts (tomllib's cost grows with the square of the parts), bare values
   (numbers, dates) longer than :data:`MAX_BARE_LENGTH` (big integers cost quadratic time);
4. :func:`tomllib.loads`; the line and column of its error are mapped back to the field by
   :func:`_scan` (a tokenizer run only on this error path, which also finds a key given twice,
   for which tomllib names no place);
5. an iterative walk over the result (:func:`_walk`) refusing: nesting deeper than
   :data:`MAX_DEPTH` (path length: ``parameters.k_x.value`` is 3), keys that are blank, longer
   than :data:`MAX_KEY_LENGTH` or hold control characters, strings longer than
   :data:`MAX_STRING_LENGTH` (:data:`MAX_NAME_LENGTH` for the fields in :data:`RIG_NAME_FIELDS`,
   which must also be non-empty, without tab or surrounding spaces), control characters in any
   string (C0 except tab, DEL, C1), non-finite floats (TOML's ``inf``, ``nan``) and integers
   beyond :data:`MAX_INTEGER` in magnitude (not exactly representable as a float, which is what
   the loader turns them into).

Fields are named as dotted paths: table keys joined by ``.``, array indices as ``[i]``, keys
that are not bare TOML keys in double quotes (``parameters."k x".value``).

Cost: steps 1 to 3 and 5 are linear in the file size and run mostly in C; tomllib is linear in
the items once the pre-scan passed.  The worst case (:data:`MAX_ITEMS` one-character array
items or keys, or :data:`MAX_BYTES` = 64 KiB of strings) takes under 0.1 s on an idle core,
0.25 s measured on two cores loaded threefold; the built-in rig files are 2 to 11 KB.
"""

from __future__ import annotations

import math
import os
import re
import stat
import tomllib
from itertools import accumulate, islice
from pathlib import Path
from typing import Any

#: largest rig file read, in bytes (the built-in ones are under 11 KB)
MAX_BYTES = 64 * 1024
#: deepest nesting of tables/arrays (path length of a value; ``parameters.k_x.value`` is 3)
MAX_DEPTH = 8
#: longest string value, in characters (free text: titles, sources)
MAX_STRING_LENGTH = 4096
#: longest key, in characters
MAX_KEY_LENGTH = 128
#: longest value of a name field (:data:`RIG_NAME_FIELDS`), in characters
MAX_NAME_LENGTH = 128
#: largest integer magnitude: every integer up to 2**53 is exactly a float, beyond not all are
MAX_INTEGER = 2**53
#: longest bare (unquoted) token: numbers, dates and booleans are far shorter
MAX_BARE_LENGTH = 256
#: most keys, array items and tables (the ``=``, ``,``, ``[`` and ``{`` outside strings and
#: comments): what tomllib's time grows with; the built-in rig files have 100 to 650
MAX_ITEMS = 4096
#: dotted paths of the string fields that are names (ids), not free text
RIG_NAME_FIELDS = frozenset({"rig.id", "rig.derivation"})

_CONTROL = re.compile("[\x00-\x08\x0a-\x1f\x7f-\x9f]")  # C0 except tab, DEL, C1
_CONTROL_OR_TAB = re.compile("[\x00-\x1f\x7f-\x9f]")
_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")
_POSITION = re.compile(r"\s*\(at (?:line (\d+), column (\d+)|end of document)\)$")


def _error(message: str) -> Exception:
    from avis_design.rigs import RigError  # the package imports this module

    return RigError(message)


def shown(path: Any, limit: int = 160) -> str:
    """``path`` as error messages show it: as is if printable and short, else its repr, cut."""
    text = str(path)
    if len(text) <= limit and text.isprintable():
        return text
    text = repr(text)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def brief(value: Any, limit: int = 80) -> str:
    """``repr(value)`` cut to ``limit`` characters (messages quoting an untrusted value)."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def read_file(path: Path) -> bytes:
    """The bytes of the rig file ``path``, at most ``MAX_BYTES + 1`` of them (:func:`load_toml`
    refuses a longer file).  Opened without blocking (a FIFO or device is refused, never waited
    on); an unusable path (too long, not UTF-8, a directory, unreadable) is a RigError naming it."""
    where = shown(path)
    try:
        str(path).encode("utf-8")  # the cache key and the messages are UTF-8 text
    except UnicodeEncodeError:
        raise _error(f"{where}: the file name is not valid UTF-8 (rename the file)") from None
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except FileNotFoundError:
        raise _error(f"{where}: no such rig file") from None
    except IsADirectoryError:
        raise _error(f"{where}: no such rig file (it is a directory)") from None
    except (OSError, ValueError) as exc:
        raise _error(f"{where}: cannot open the rig file ({getattr(exc, 'strerror', None) or exc})") from None
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            what = "it is a directory" if stat.S_ISDIR(mode) else "not a regular file"
            raise _error(f"{where}: no such rig file ({what})")
        with os.fdopen(fd, "rb") as fh:
            fd = -1  # closed with fh
            return fh.read(MAX_BYTES + 1)
    except OSError as exc:
        raise _error(f"{where}: cannot read the rig file ({exc.strerror or exc})") from None
    finally:
        if fd >= 0:
            os.close(fd)


def dotted(parts) -> str:
    """The dotted path of key/index parts (ints are array indices), as messages show it."""
    out = ""
    for part in parts:
        if isinstance(part, int):
            out += f"[{part}]"
            continue
        if not (_BARE_KEY.fullmatch(part) or part == "..."):
            part = '"' + part.encode("unicode_escape").decode("ascii") + '"'
        out += ("." if out else "") + (part if len(part) <= 64 else part[:60] + '..."')
    return out


def load_toml(data: bytes, path: Any, names=RIG_NAME_FIELDS) -> dict:
    """The TOML document in ``data`` (the bytes of the file ``path``), checked as the module
    docstring lists; ``names``: dotted paths of the string fields held to the name rules.
    Raises RigError naming ``path`` and the field (or line and column) of the first problem."""
    if not isinstance(data, (bytes, bytearray)):
        raise TypeError(f"load_toml takes the file's bytes, got {type(data).__name__}")
    if len(data) > MAX_BYTES:
        raise _error(f"{path}: the rig file is larger than {MAX_BYTES} bytes (the limit for a rig file)")
    try:
        text = bytes(data).decode("utf-8")
    except UnicodeDecodeError as exc:
        raise _error(_bad_utf8(data, exc, path)) from None
    if not text.strip():
        raise _error(f"{path}: the rig file is empty")
    if text.startswith("\ufeff"):
        raise _error(f"{path}: the rig file starts with a byte order mark (save it as UTF-8 without BOM)")
    _prescan(text, path)
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise _error(_toml_message(text, str(exc), path)) from None
    except (RecursionError, ValueError, OverflowError) as exc:  # not expected after the pre-scan
        raise _error(f"{path}: not valid TOML ({exc.__class__.__name__}: {str(exc)[:120]})") from None
    _walk(doc, path, {tuple(name.split(".")) for name in names})
    return doc


def _line_col(text: str, pos: int) -> tuple[int, int]:
    return text.count("\n", 0, pos) + 1, pos - (text.rfind("\n", 0, pos) + 1) + 1


def _bad_utf8(data: bytes, exc: UnicodeDecodeError, path: Any) -> str:
    prefix = data[: exc.start].decode("utf-8")  # everything before the first bad byte decodes
    line, col = _line_col(prefix, len(prefix))
    found = _scan(prefix, stop=len(prefix)).at_stop
    where = f", in field '{found}'" if found else ""
    return (f"{path}: not UTF-8 text: byte 0x{data[exc.start]:02x} at byte offset {exc.start} "
            f"(line {line}, column {col}{where}) cannot be decoded ({exc.reason})")


def _toml_message(text: str, message: str, path: Any) -> str:
    match = _POSITION.search(message)
    reason = message[: match.start()] if match else message
    if match and match.group(1):
        line, col = int(match.group(1)), int(match.group(2))
        starts = [0] + [m.end() for m in re.finditer("\n", text)]
        pos = starts[min(line, len(starts)) - 1] + col - 1
        found = _scan(text, stop=pos).at_stop
        return f"{path}: not valid TOML: {reason} (line {line}, column {col}" + (
            f", in field '{found}')" if found else ")")
    scan = _scan(text)  # at the end of the document: a key given twice, or something left open
    if scan.duplicate:
        field, first, again = scan.duplicate
        return f"{path}: not valid TOML: field '{field}' is given twice (lines {first} and {again})"
    last = text.count("\n") + (0 if text.endswith("\n") else 1)  # where tomllib gave up
    return f"{path}: not valid TOML: {reason} (at the end of the file, line {max(last, 1)}" + (
        f", in field '{scan.open}')" if scan.open else "; something opened earlier is not closed)")


# ------------------------------------------------------------------------------- the pre-scan
# Strings and comments (the leftmost match wins, as in a TOML lexer); kept at their length.
_QUOTED = re.compile("|".join([
    r'"""(?:[^"\\]|\\.|"(?!""))*"""(?:"{1,2})?', r"'''(?:[^']|'(?!''))*'''(?:'{1,2})?",
    r'"(?:[^"\\\n]|\\.)*"', r"'[^'\n]*'", r"#[^\n]*",
]), re.S)
_BRACKET = re.compile(r"[\[\]{}]")
_ITEM = re.compile(r"[=,\[{]")
_DEPTH_STEP = {"[": 1, "{": 1, "]": -1, "}": -1}
# a bare key part or a blanked quoted one; possessive, and tried only where a run starts: linear
_PART = r"(?:[A-Za-z0-9_-]++|\x00++)"
_LONG_KEY = re.compile(rf"(?<![A-Za-z0-9_\x00-]){_PART}(?:[ \t]*+\.[ \t]*+{_PART}){{{MAX_DEPTH},}}")
_LONG_BARE = re.compile(rf"(?<![^\s\x00\[\]{{}}=,])[^\s\x00\[\]{{}}=,]{{{MAX_BARE_LENGTH + 1},}}")


def _blank(m: re.Match) -> str:
    s = m.group()
    if s[0] == "#":
        return " " * len(s)
    return "\x00" * len(s) if "\n" not in s else re.sub(r"[^\n]", "\x00", s)


def _prescan(text: str, path: Any) -> None:
    """Step 3 of the module docstring: RigError naming line and field, or nothing."""
    code = _QUOTED.sub(_blank, text)  # same length: offsets are those of ``text``

    def fail(pos: int, message: str) -> None:
        found = _scan(text, stop=pos).at_stop
        line, col = _line_col(text, pos)
        raise _error(f"{path}: line {line}, column {col}: " + (f"field '{found}': " if found else "") + message)

    brackets = _BRACKET.findall(code)
    if brackets and max(accumulate(_DEPTH_STEP[b] for b in brackets)) > MAX_DEPTH:
        depth = 0
        for m in _BRACKET.finditer(code):
            depth += _DEPTH_STEP[m.group()]
            if depth > MAX_DEPTH:
                fail(m.start(), f"arrays and inline tables nested deeper than {MAX_DEPTH}")
    m = _LONG_KEY.search(code)
    if m:
        fail(m.start(), f"a dotted key or table header of more than {MAX_DEPTH} parts")
    m = _LONG_BARE.search(code)
    if m:
        fail(m.start(), f"an unquoted key or value of {len(m.group())} characters (at most "
                        f"{MAX_BARE_LENGTH}; quote text)")
    items = code.count("=") + code.count(",") + code.count("[") + code.count("{")
    if items > MAX_ITEMS:  # named where the count passes the limit
        m = next(islice(_ITEM.finditer(code), MAX_ITEMS, None))
        fail(m.start(), f"more than {MAX_ITEMS} keys, array items and tables by here (a rig file has a few "
                        "hundred)")


# ------------------------------------------------------------------ locating (error path only)
_TOKEN = re.compile("|".join([
    r"(?P<ws>[ \t]+)", r"(?P<nl>\r?\n)", r"(?P<comment>#[^\n]*)",
    r'(?P<mlb>""")', r"(?P<mll>''')", r'(?P<basic>"(?:[^"\\\n]|\\.)*")', r"(?P<literal>'[^'\n]*')",
    r"(?P<open>[\[{])", r"(?P<close>[\]}])", r"(?P<eq>=)", r"(?P<comma>,)",
    r"""(?P<word>[^\s#"'\[\]{}=,]+)""",
]))
_MLB_REST = re.compile(r'(?:[^"\\]|\\.|"(?!""))*"""(?:"{1,2})?', re.S)
_MLL_END = re.compile(r"'''(?:'{1,2})?")


class _Frame:
    """A context of the scan: the root (statements), a [header], an inline table or an array.

    ``parts``/``ids``: the key being read, as shown and as identified (a quoted part without
    escapes is the same key as the bare one); ``base``/``base_ids``: the path of the frame."""

    __slots__ = ("kind", "base", "base_ids", "parts", "ids", "dot", "in_value", "index")

    def __init__(self, kind: str, base: list, base_ids: list):
        self.kind, self.base, self.base_ids = kind, base, base_ids
        self.parts: list = []
        self.ids: list = []
        self.dot = True  # the next key token starts a new part
        self.in_value = False  # after '=' (for a header: it is a [[...]])
        self.index = 0

    def path(self) -> list:
        return self.base + ([self.index] if self.kind == "array" else self.parts)

    def path_ids(self) -> list:
        return self.base_ids + ([self.index] if self.kind == "array" else self.ids)

    def reset(self) -> None:
        self.parts, self.ids, self.dot, self.in_value = [], [], True, False

    def key_token(self, kind: str, tok: str) -> None:
        """Add a key token: a bare word (maybe dotted, ``a.b``, or a lone ``.``) or a quoted part."""
        if kind == "string":
            pieces = [(tok[1:-1], tok if tok[0] == '"' and "\\" in tok else tok[1:-1])]
        else:
            pieces = []
            split = tok.split(".", MAX_DEPTH + 1)
            if len(split) > MAX_DEPTH + 1:  # far too many parts: the rest is not shown
                split[-1] = "..."
            for i, piece in enumerate(split):
                if i:
                    pieces.append(None)
                if piece:
                    pieces.append((piece, piece))
        for piece in pieces:
            if piece is None:
                self.dot = True
            elif self.dot or not self.parts:
                self.parts.append(piece[0])
                self.ids.append(piece[1])
                self.dot = False
            else:  # two parts without a dot: not TOML, tomllib says so
                self.parts[-1] += piece[0]
                self.ids[-1] += piece[1]


class _Scan:
    """What :func:`_scan` found: the field at the stop offset, the field left unfinished at the
    end (innermost open string, array, table, header or statement), the first key given twice
    (field, first line, second line)."""

    __slots__ = ("at_stop", "open", "duplicate")

    def __init__(self):
        self.at_stop, self.open, self.duplicate = "", "", None


def _scan(text: str, stop: int | None = None) -> _Scan:
    """Tokenize the TOML ``text`` up to offset ``stop`` (default: the end) following keys,
    tables, inline tables and arrays; used only to say where an error is.

    ``at_stop`` is the dotted field at ``stop`` (a key there is read to its end) or "" at the
    top level.  Text that cannot be tokenised (an unterminated string...) ends the scan there.
    """
    end = len(text) if stop is None else stop
    result = _Scan()
    root = _Frame("root", [], [])
    stack = [root]
    header: _Frame | None = None  # while reading a [header] or [[header]]
    aot: dict[tuple, int] = {}  # [[array of tables]] headers seen, by key identity: count
    seen: dict[tuple, int] = {}  # keys assigned at the root level, by identity: line
    line, pos, beyond = 1, 0, 0  # beyond: brackets open deeper than the frames followed

    def push(bracket: str, frame: _Frame) -> None:
        nonlocal beyond
        if len(stack) > MAX_DEPTH + 1:  # deeper is not followed (its paths would cost quadratic time)
            beyond += 1
        else:
            stack.append(_Frame("array" if bracket == "[" else "table", frame.path(), frame.path_ids()))

    def pop() -> None:
        nonlocal beyond
        if beyond:
            beyond -= 1
        elif len(stack) > 1:
            stack.pop()

    def end_header(h: _Frame) -> None:
        parts, ids = [], []
        for i, (part, ident) in enumerate(zip(h.parts, h.ids)):
            parts.append(part)
            ids.append(ident)
            count = aot.get(tuple(h.ids[: i + 1]))
            if count is not None and i < len(h.parts) - 1:  # inside the last [[...]] element
                parts.append(count - 1)
                ids.append(count - 1)
        if h.in_value:
            key = tuple(h.ids)
            aot[key] = aot.get(key, 0) + 1
            parts.append(aot[key] - 1)
            ids.append(aot[key] - 1)
        root.base, root.base_ids = parts, ids

    def finish() -> _Scan:
        top = stack[-1]
        result.at_stop = dotted(header.parts if header is not None else top.path())
        unfinished = top is not root or header is not None or root.parts
        result.open = result.at_stop if unfinished else ""
        return result

    while pos < len(text):
        top = stack[-1]
        m = _TOKEN.match(text, pos)
        if m is None:  # not tokenisable here (tomllib says why): this is the place
            finish()
            result.open = result.at_stop
            return result
        kind, tok, start = m.lastgroup, m.group(), pos
        pos = m.end()
        if kind == "mlb" or kind == "mll":
            rest = _MLB_REST.match(text, pos) if kind == "mlb" else _MLL_END.search(text, pos)
            if rest is None:
                finish()
                result.open = result.at_stop
                return result
            line += text.count("\n", pos, rest.end())
            pos, kind = rest.end(), "string"
        elif kind in ("basic", "literal"):
            kind = "string"
        if kind in ("ws", "comment"):
            continue
        in_key = kind in ("word", "string") and (header is not None or (top.kind != "array" and not top.in_value))
        if start >= end and not in_key:
            break
        if kind == "nl":
            line += 1
            if top is root and header is None:
                root.reset()
            continue
        if header is not None:
            if kind == "open" and tok == "[" and not header.parts and not header.in_value:
                header.in_value = True  # [[
            elif kind in ("word", "string"):
                header.key_token(kind, tok)
            elif kind == "close":
                if header.in_value and text.startswith("]", pos):
                    pos += 1
                end_header(header)
                header = None
            continue
        if top.kind == "array":
            if kind == "comma":
                top.index += 1
            elif kind == "open":
                push(tok, top)
            elif kind == "close":
                pop()
            continue
        if not top.in_value:  # root or inline table, reading a key
            if kind in ("word", "string"):
                top.key_token(kind, tok)
            elif kind == "eq":
                if top is root:
                    ident = tuple(root.path_ids())
                    if ident in seen and result.duplicate is None:
                        result.duplicate = (dotted(root.path()), seen[ident], line)
                    seen.setdefault(ident, line)
                top.in_value = True
            elif kind == "open" and tok == "[" and top is root and not top.parts:
                header = _Frame("header", [], [])
            elif kind == "close" and top is not root:
                pop()
            elif kind == "comma" and top is not root:
                top.reset()
            continue
        if kind == "open":  # in a value
            push(tok, top)
        elif kind == "close" and top is not root:
            pop()
        elif kind == "comma" and top is not root:
            top.reset()
    return finish()


# ----------------------------------------------------------------------------------- the walk
def _walk(doc: dict, path: Any, names: set[tuple]) -> None:
    """Step 5 of the module docstring, without recursion: a container's scalars are checked when
    it is visited, its containers are visited next (depth first); ``names``: the name fields as
    tuples of keys.  Paths are formatted only for a message."""
    stack: list[tuple[tuple, Any]] = [((), doc)]
    while stack:
        where, node = stack.pop()
        if len(where) >= MAX_DEPTH and node:
            first = next(iter(node)) if isinstance(node, dict) else 0
            raise _error(f"{path}: field '{dotted(where + (first,))}': nested deeper than {MAX_DEPTH} levels")
        items = node.items() if isinstance(node, dict) else enumerate(node)
        inner = []
        for key, value in items:
            if type(key) is not int and (not isinstance(key, str) or len(key) > MAX_KEY_LENGTH
                                         or not key.strip() or _CONTROL_OR_TAB.search(key)):
                _bad_key(key, where, path)
            if isinstance(value, (dict, list)):
                inner.append((where + (key,), value))
            else:
                _check_scalar(value, where, key, path, names)
        stack.extend(reversed(inner))


def _check_scalar(value: Any, where: tuple, key: Any, path: Any, names: set[tuple]) -> None:
    if isinstance(value, str):
        if len(value) > 64 or _CONTROL_OR_TAB.search(value) or (where + (key,)) in names:
            _check_string(value, where + (key,), path, (where + (key,)) in names)
    elif isinstance(value, bool):
        return
    elif isinstance(value, int):
        if abs(value) > MAX_INTEGER:
            raise _error(f"{path}: field '{dotted(where + (key,))}': an integer of {len(str(abs(value)))} digits, "
                         "beyond 2**53: not representable exactly as a float")
    elif isinstance(value, float) and not math.isfinite(value):
        raise _error(f"{path}: field '{dotted(where + (key,))}' must be a finite number, got {value}")


def _bad_key(key: Any, where: tuple, path: Any) -> None:
    field = dotted(where + (str(key),))
    if not isinstance(key, str):
        raise _error(f"{path}: field '{field}': a key must be a string")
    if not key.strip():
        raise _error(f"{path}: field '{field}': a key must not be empty or blank")
    if len(key) > MAX_KEY_LENGTH:
        raise _error(f"{path}: field '{field}': a key of {len(key)} characters (at most {MAX_KEY_LENGTH})")
    bad = _CONTROL_OR_TAB.search(key)
    raise _error(f"{path}: field '{field}': control character U+{ord(bad.group()):04X} in a key")


def _check_string(value: str, where: tuple, path: Any, is_name: bool) -> None:
    limit = MAX_NAME_LENGTH if is_name else MAX_STRING_LENGTH
    if len(value) > limit:
        raise _error(f"{path}: field '{dotted(where)}': a string of {len(value)} characters "
                     f"(at most {limit}{' for a name' if is_name else ''})")
    bad = (_CONTROL_OR_TAB if is_name else _CONTROL).search(value)
    if bad:
        raise _error(f"{path}: field '{dotted(where)}': control character U+{ord(bad.group()):04X} "
                     f"at position {bad.start()}")
    if is_name and (not value or value != value.strip()):
        raise _error(f"{path}: field '{dotted(where)}' must be a non-empty name without surrounding spaces, "
                     f"got {value!r}")
