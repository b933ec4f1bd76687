"""Reading keyframe files (CSV or JSON) and lists of times, with errors that name file, line and column.

Columns are found by header name, never by position: ``t``; the orientation as ``qw,qx,qy,qz``
(any order), a rotation vector ``rx,ry,rz`` or Euler angles ``e1,e2,e3`` (with an axis
sequence); optional angular velocities ``wx,wy,wz``; optional positions ``px,py,pz`` and linear
velocities ``vx,vy,vz``. Other columns are ignored.

Both readers take time and memory linear in the file's size: cells become columns of doubles as
they are read, and the line and column of a cell are worked out only for an error message.
"""

from __future__ import annotations

import bisect
import difflib
import itertools
import json
import json.decoder
import math
import os
import re
from array import array
from dataclasses import dataclass, field
from typing import Callable, Iterator

import numpy as np
from scipy.spatial.transform import Rotation

QUATERNION = ("qw", "qx", "qy", "qz")
ROTATION_VECTOR = ("rx", "ry", "rz")
EULER = ("e1", "e2", "e3")
ANGULAR_VELOCITY = ("wx", "wy", "wz")
POSITION = ("px", "py", "pz")
LINEAR_VELOCITY = ("vx", "vy", "vz")
QUATERNION_NORM_TOLERANCE = 1e-3
CSV_NUMBER = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
"""A number in a CSV cell: decimal, ASCII digits, no underscores (``float`` alone takes ``1_0`` and ``١``)."""
CSV_NOT_FINITE = re.compile(r"[+-]?(?:nan|inf|infinity)", re.IGNORECASE)
BLOCK = 4096
"""CSV rows converted to an array at a time."""


class InputError(ValueError):
    """Bad content in an input file; the message starts with ``file:line:column:`` where it applies."""


@dataclass
class Table:
    """The cells of a file as columns of doubles, with where each cell stands.

    A column holds NaN where its cell is empty or not a number; ``problems`` keeps, per column,
    the first cell that is not a number and what is wrong with it, an error only if the column
    is used. ``locate(row, name)`` gives the 1-based line and column of a cell (of the row's
    start for ``name=None`` or a column the file lacks).
    """

    path: str
    columns: dict[str, np.ndarray]
    rows: int
    locate: Callable[[int, str | None], tuple[int, int]]
    problems: dict[str, tuple[int, str]] = field(default_factory=dict)

    def where(self, name: str | None, row: int) -> str:
        """``file:line:column`` of a cell (of the row's start when the column is absent)."""
        line, column = self.locate(int(row), name if name in self.columns else None)
        return f"{self.path}:{line}:{column}"

    def line(self, row: int) -> int:
        """The line a data row starts on."""
        return self.locate(int(row), None)[0]


@dataclass
class Keyframes:
    """Keyframes read from a file. Vectors are NaN where a cell was left empty."""

    table: Table
    times: np.ndarray
    rotations: Rotation
    angular_velocities: np.ndarray | None
    """Body frame (rad/s), shape (N, 3), or None without ``wx,wy,wz`` columns."""
    positions: np.ndarray | None
    linear_velocities: np.ndarray | None
    orientation_columns: tuple[str, ...] = QUATERNION
    """The columns the orientation was read from."""

    @property
    def path(self) -> str:
        """The file the keyframes came from."""
        return self.table.path

    def first_missing(self, values: np.ndarray, names: tuple[str, ...], rows) -> str | None:
        """``file:line:col`` of the first empty cell of ``names`` among ``rows``, or None."""
        for row in rows:
            for k, name in enumerate(names):
                if np.isnan(values[row, k]):
                    return self.table.where(name, row)
        return None


def file_kind(path: str, purpose: str) -> str:
    """``"csv"`` or ``"json"`` from the extension of ``path``."""
    ext = os.path.splitext(path)[1].lower()
    if ext in (".csv", ".json"):
        return ext[1:]
    raise InputError(f"{path}: cannot tell the format of {purpose} from extension {ext or '(none)'!r}; use .csv or .json")


def _os_error(path: str, error: OSError) -> InputError:
    return InputError(f"{path}: {error.strerror}")


def _decode_error(path: str) -> InputError:
    """The error for a file that is not UTF-8, with the byte where decoding fails."""
    with open(path, "rb") as f:
        data = f.read()
    try:
        data.decode("utf-8-sig")
    except UnicodeDecodeError as error:
        return InputError(f"{path}: not UTF-8 text ({error.reason} at byte {error.start})")
    return InputError(f"{path}: not UTF-8 text")  # it changed between the two reads


def _read_text(path: str) -> str:
    try:
        with open(path, encoding="utf-8-sig") as f:
            return f.read()
    except UnicodeDecodeError:
        raise _decode_error(path) from None
    except OSError as error:
        raise _os_error(path, error) from None


def _lines(path: str) -> Iterator[str]:
    """The lines of a text file without their ends, streamed.

    Only CR, LF and CRLF end lines, as in editors (``newline=""``); ``str.splitlines`` would also
    split at form feeds and Unicode separators and so misnumber the lines.
    """
    try:
        with open(path, encoding="utf-8-sig", newline="") as f:
            for line in f:
                yield line.rstrip("\r\n")
    except UnicodeDecodeError:
        raise _decode_error(path) from None
    except OSError as error:
        raise _os_error(path, error) from None


def _csv_fields(line: str) -> list[tuple[str, int]]:
    """Fields of a CSV line (no quoted commas in numeric files) and their 1-based columns."""
    fields, start = [], 0
    for piece in line.split(","):
        stripped = piece.strip()
        column = start + (len(piece) - len(piece.lstrip()) if stripped else 0) + 1
        if len(stripped) >= 2 and stripped[0] == stripped[-1] == '"':
            stripped = stripped[1:-1].strip()
        fields.append((stripped, column))
        start += len(piece) + 1
    return fields


def _skipped(line: str) -> bool:
    return not line.strip() or line.lstrip().startswith("#")


def _csv_cell(raw: str) -> tuple[float, str | None]:
    """The value of a CSV cell and, if it is not a number, what is wrong (NaN for an empty cell)."""
    if CSV_NUMBER.fullmatch(raw):
        return float(raw), None
    if raw == "":
        return math.nan, None
    if CSV_NOT_FINITE.fullmatch(raw):
        value = float(raw)  # inf is refused with the other infinite values, nan would read as empty
        return value, "nan is not finite" if math.isnan(value) else None
    return math.nan, f"{raw!r} is not a number"


def _plain_numbers(line: str, width: int) -> list[float] | None:
    """The values of a line of ``width`` plain numbers, or None for any other line.

    Most lines are such: ``float`` reads them at C speed, and on a line without non-ASCII
    characters, underscores or an n (nan, inf) it takes exactly the cells `CSV_NUMBER` matches.
    """
    if not line.isascii() or "_" in line or "n" in line or "N" in line:
        return None
    cells = line.split(",")
    if len(cells) != width:
        return None
    try:
        return list(map(float, cells))
    except ValueError:
        return None


SEPARATORS = {";": "semicolons", "\t": "tabs", "|": "vertical bars"}
"""Column separators of other CSV dialects, named in the error for a header that uses one."""


def _comma_separated(path: str, number: int, header: list[tuple[str, int]]) -> None:
    """An error naming the separator of a header that is not separated by commas (``t;qw;qx;qy;qz``)."""
    if len(header) != 1:
        return
    for separator, name in SEPARATORS.items():
        if separator in header[0][0]:
            raise InputError(
                f"{path}:{number}:1: the header is separated by {name} ({header[0][0]!r}); riemcubic reads "
                "comma-separated files: replace the separators by commas (and any decimal commas by points)"
            )


def read_csv_table(path: str) -> Table:
    """A CSV table: the first non-blank line not starting with ``#`` is the header."""
    header: list[tuple[str, int]] | None = None
    lines = array("q")  # the line of each data row
    blocks: list[np.ndarray] = []
    block: list[list[float]] = []
    problems: dict[str, tuple[int, str]] = {}
    for number, line in enumerate(_lines(path), start=1):
        if header is None:
            if _skipped(line):
                continue
            header = _csv_fields(line)
            _comma_separated(path, number, header)
            names = []
            for name, column in header:
                if not name:
                    raise InputError(f"{path}:{number}:{column}: empty column name in the header")
                if name in names:
                    raise InputError(f"{path}:{number}:{column}: column {name!r} appears twice")
                names.append(name)
            continue
        values = _plain_numbers(line, len(names))
        if values is None:
            if _skipped(line):
                continue
            fields = _csv_fields(line)
            if len(fields) != len(names):
                raise InputError(f"{path}:{number}:1: {len(fields)} fields, but the header has {len(names)}")
            values = []
            for name, (raw, _) in zip(names, fields):
                value, problem = _csv_cell(raw)
                if problem is not None and name not in problems:
                    problems[name] = (len(lines), problem)
                values.append(value)
        block.append(values)
        lines.append(number)
        if len(block) == BLOCK:
            blocks.append(np.array(block, dtype=float))
            block = []
    if header is None:
        raise InputError(f"{path}: no header line (an empty file?)")
    table = np.concatenate(blocks + [np.array(block, dtype=float).reshape(-1, len(names))])
    line_of_row = np.frombuffer(lines, dtype=np.int64)

    def locate(row: int, name: str | None) -> tuple[int, int]:
        line = int(line_of_row[row])
        if name is None:
            return line, 1
        text = next(itertools.islice(_lines(path), line - 1, None))
        return line, _csv_fields(text)[names.index(name)][1]

    return Table(path, {name: table[:, k] for k, name in enumerate(names)}, len(line_of_row), locate, problems)


class _NonFinite(str):
    """A JSON ``NaN``, ``Infinity`` or ``-Infinity``, kept apart from the NaN of an empty cell."""


class _DuplicateKey(Exception):
    """A key that appears twice in one JSON object, and its offset once known."""

    def __init__(self, key: str, offset: int | None = None):
        super().__init__(key)
        self.key = key
        self.offset = offset


def _unique_keys(pairs: list) -> dict:
    if len({key for key, _ in pairs}) != len(pairs):
        seen = set()
        raise _DuplicateKey(next(key for key, _ in pairs if key in seen or seen.add(key)))
    return dict(pairs)


def _integer(text: str) -> int | float:
    """A JSON integer: beyond 308 digits (past the doubles) read as a double, as int() refuses over 4300."""
    return int(text) if len(text) <= 308 else float(text)


_DECODER = json.JSONDecoder(object_pairs_hook=_unique_keys, parse_constant=_NonFinite, parse_int=_integer)
_SPACE = json.decoder.WHITESPACE.match


def _skip(text: str, index: int) -> int:
    return _SPACE(text, index).end()


def _value(text: str, index: int):
    """The JSON value at ``index`` (parsed by json's C scanner) and where it ends."""
    try:
        return _DECODER.scan_once(text, index)
    except StopIteration as stop:
        raise json.JSONDecodeError("Expecting value", text, stop.value) from None
    except _DuplicateKey as duplicate:
        # The C scanner does not say where; walking the value again finds the key's offset.
        if duplicate.offset is None:
            duplicate.offset = index
            if text.startswith("{", index):
                _each_member(text, index, lambda *_: None)
            else:
                _each_element(text, index, lambda *_: None)
        raise


def _next(text: str, end: int, closer: str) -> tuple[int, bool]:
    """After a member ending at ``end``: the container's end and True, or the next member's start and False."""
    index = _skip(text, end)
    if text.startswith(closer, index):
        return index + 1, True
    if not text.startswith(",", index):
        raise json.JSONDecodeError("Expecting ',' delimiter", text, index)
    return _skip(text, index + 1), False


def _each_element(text: str, index: int, each: Callable[[object, int], None]) -> int:
    """Call ``each(value, offset)`` for the elements of the JSON array at ``index``; its end."""
    index = _skip(text, index + 1)
    if text.startswith("]", index):
        return index + 1
    while True:
        value, end = _value(text, index)
        each(value, index)
        index, closed = _next(text, end, "]")
        if closed:
            return index


def _each_member(text: str, index: int, each: Callable[[str, int, object, int], None]) -> int:
    """Call ``each(key, key offset, value, value offset)`` for the JSON object at ``index``; its end."""
    index = _skip(text, index + 1)
    if text.startswith("}", index):
        return index + 1
    keys = set()
    while True:
        if not text.startswith('"', index):
            raise json.JSONDecodeError("Expecting property name enclosed in double quotes", text, index)
        key, end = json.decoder.scanstring(text, index + 1)
        if key in keys:
            raise _DuplicateKey(key, index)
        keys.add(key)
        start = _skip(text, end)
        if not text.startswith(":", start):
            raise json.JSONDecodeError("Expecting ':' delimiter", text, start)
        start = _skip(text, start + 1)
        value, end = _value(text, start)
        each(key, index, value, start)
        index, closed = _next(text, end, "}")
        if closed:
            return index


class _JsonColumns:
    """Columns of doubles built from JSON values as they are parsed."""

    def __init__(self, path: str):
        self.path = path
        self.columns: dict[str, array] = {}
        self.problems: dict[str, tuple[int, str]] = {}

    def column(self, name: str, rows: int) -> array:
        """The column ``name``, created with ``rows`` empty cells if new."""
        if name not in self.columns:
            self.columns[name] = array("d", [math.nan]) * rows
        return self.columns[name]

    def cell(self, name: str, value, row: int) -> float:
        """A value as a double; NaN (and the problem noted) when it is not a number."""
        if type(value) is float:
            return value
        if type(value) is int:
            return float(value)
        if value is None:
            return math.nan
        if name not in self.problems:
            if isinstance(value, _NonFinite):
                problem = f"{value} is not finite"
            elif isinstance(value, str):
                problem = f"expected a number, got the string {value!r}"
            else:
                problem = f"expected a number, got {json.dumps(value)[:40]}"
            self.problems[name] = (row, problem)
        return math.nan

    def extend(self, name: str, values: list) -> None:
        """A whole column at once (the object-of-lists form)."""
        if all(type(value) is float for value in values):  # the common case, at C speed
            self.columns[name] = array("d", values)
        else:
            self.columns[name] = array("d", (self.cell(name, value, row) for row, value in enumerate(values)))

    def arrays(self) -> dict[str, np.ndarray]:
        return {name: np.frombuffer(column, dtype=float) for name, column in self.columns.items()}


class _TextPositions:
    """Line and column of offsets in a text: the newlines found once, then a bisection per offset."""

    def __init__(self, text: str):
        self._text = text
        self._newlines: array | None = None

    def __call__(self, offset: int) -> tuple[int, int]:
        if self._newlines is None:
            self._newlines = array("q", (match.start() for match in re.finditer("\n", self._text)))
        line = bisect.bisect_left(self._newlines, offset)
        return line + 1, offset - (self._newlines[line - 1] + 1 if line else 0) + 1


def _parse_json(path: str, read: Callable[[], Table]) -> Table:
    """Run a JSON reader, turning syntax errors into an ``InputError`` naming file, line and column."""
    try:
        return read()
    except json.JSONDecodeError as error:
        raise InputError(f"{path}:{error.lineno}:{error.colno}: invalid JSON: {error.msg}") from None
    except RecursionError:
        raise InputError(f"{path}: invalid JSON: nested too deeply") from None


def _member_offsets(text: str, start: int) -> dict[str, int]:
    """Offsets of the values of the JSON object at ``start``, by key."""
    offsets: dict[str, int] = {}
    _each_member(text, start, lambda key, _, __, offset: offsets.__setitem__(key, offset))
    return offsets


def _element_offset(text: str, start: int, row: int) -> int:
    """Offset of element ``row`` of the JSON array at ``start``."""
    offsets = array("q")
    _each_element(text, start, lambda _, offset: offsets.append(offset))
    return offsets[row]


def read_json_table(path: str, text: str, numbers: bool = False) -> Table:
    """A JSON table: a list of objects (one per keyframe), or an object of equal-length lists.

    With ``numbers``, a list of plain values is a table with one column ``t`` (a times file).
    """
    position = _TextPositions(text)

    def fail(offset: int, message: str) -> InputError:
        line, column = position(offset)
        return InputError(f"{path}:{line}:{column}: {message}")

    def read() -> Table:
        start = _skip(text, 0)
        built = _JsonColumns(path)
        starts = array("q")
        if text.startswith("[", start):
            end = _records(start, built, starts)
            if numbers and not starts:
                built.column("t", 0)  # an empty list of times
            table = _records_table(built, starts)
        elif text.startswith("{", start):
            end, table = _lists(start, built)
        else:
            _, end = _value(text, start)
            raise fail(start, "expected a list of keyframe objects or an object of columns")
        if _skip(text, end) != len(text):
            raise json.JSONDecodeError("Extra data", text, _skip(text, end))
        return table

    def _records(start: int, built: _JsonColumns, starts: array) -> int:
        plain = []  # a times file's list of numbers: decided by its first element

        def add(record, offset: int) -> None:
            row = len(starts)
            if not starts:
                plain.append(numbers and type(record) is not dict)
            if plain[0]:
                built.column("t", row).append(built.cell("t", record, row))
                starts.append(offset)
                return
            if type(record) is not dict:
                raise fail(offset, "expected an object per keyframe")
            starts.append(offset)
            for name, value in record.items():
                built.column(name, row).append(built.cell(name, value, row))
            if len(record) != len(built.columns):
                for column in built.columns.values():
                    if len(column) == row:
                        column.append(math.nan)

        return _each_element(text, start, add)

    def _records_table(built: _JsonColumns, starts: array) -> Table:
        columns = built.arrays()

        def locate(row: int, name: str | None) -> tuple[int, int]:
            offset = starts[row]
            if name is not None and text.startswith("{", offset):
                offset = _member_offsets(text, offset).get(name, offset)
            return position(offset)

        return Table(path, columns, len(starts), locate, built.problems)

    def _lists(start: int, built: _JsonColumns) -> tuple[int, Table]:
        lists: dict[str, int] = {}

        def add(name: str, _: int, values, offset: int) -> None:
            if not isinstance(values, list):
                raise fail(offset, f"column {name!r} must be a list of numbers")
            lists[name] = offset
            built.extend(name, values)

        end = _each_member(text, start, add)
        lengths = sorted({len(column) for column in built.columns.values()})
        if len(lengths) > 1:
            raise fail(start, f"the column lists differ in length {lengths}")
        columns = built.arrays()
        first = next(iter(lists), None)

        def locate(row: int, name: str | None) -> tuple[int, int]:
            return position(_element_offset(text, lists[name or first], row))

        return end, Table(path, columns, lengths[0] if lengths else 0, locate, built.problems)

    try:
        return _parse_json(path, read)
    except _DuplicateKey as duplicate:
        raise fail(duplicate.offset, f"duplicate key {duplicate.key!r}") from None



def read_table(path: str, purpose: str = "a keyframe file") -> Table:
    """The cells of a CSV or JSON file (by extension), with their positions."""
    if file_kind(path, purpose) == "csv":
        return read_csv_table(path)
    return read_json_table(path, _read_text(path))


def _columns(table: Table, names: tuple[str, ...], required: bool) -> np.ndarray:
    """The columns ``names`` as an (N, len(names)) array; an error at the first bad cell, row by row.

    A cell is bad if it is not a number or not finite, or, if ``required``, empty.
    """
    values = np.column_stack([table.columns[name] for name in names]).reshape(table.rows, len(names))
    bad = np.isinf(values) | (np.isnan(values) if required else False)
    for name in names:
        if name in table.problems:
            bad[table.problems[name][0], names.index(name)] = True
    flat = np.flatnonzero(bad)
    if flat.size == 0:
        return values
    row, k = divmod(int(flat[0]), len(names))
    name = names[k]
    problem = table.problems.get(name)
    if problem is not None and problem[0] == row:
        message = problem[1]
    elif np.isinf(values[row, k]):
        message = f"{float(values[row, k])!r} is not finite"
    else:
        message = "missing value"
    raise InputError(f"{table.where(name, row)}: column {name!r}: {message}")


def _columns_found(table: Table) -> str:
    """The file's column names, for an error about missing ones."""
    return f"columns: {', '.join(map(repr, table.columns)) or 'none'}"


def _group(table: Table, names: tuple[str, ...], what: str) -> bool:
    """Whether the file has the column group ``names``; an error if it has only part of it."""
    present = [name for name in names if name in table.columns]
    if present and len(present) != len(names):
        missing = [name for name in names if name not in table.columns]
        others = [name for name in table.columns if name not in names]
        guesses = [match for name in missing for match in difflib.get_close_matches(name, others, n=1, cutoff=0.5)]
        guess = f"; is {', '.join(map(repr, guesses))} meant?" if guesses else ""
        raise InputError(f"{table.path}: {what} need columns {','.join(names)}; missing {','.join(missing)} ({_columns_found(table)}){guess}")
    return bool(present)


def _angles_in_radians(table: Table, names: tuple[str, ...], values: np.ndarray) -> None:
    """An error if an angle read as radians is above 2 pi, which only degrees make likely.

    The angle of a rotation vector is its norm; Euler angles are each an angle.
    """
    angles = np.linalg.norm(values, axis=1, keepdims=True) if names == ROTATION_VECTOR else np.abs(values)
    for row, k in np.argwhere(angles > 2 * math.pi)[:1]:
        what = f"the rotation vector's angle |({','.join(names)})|" if names == ROTATION_VECTOR else f"the Euler angle {names[k]}"
        raise InputError(
            f"{table.where(names[k], row)}: {what} = {float(angles[row, k]):.4g} is above 2 pi: are the angles in degrees? "
            "Add --degrees (or --radians if they are radians)"
        )


def _orientation(table: Table, euler: str | None, degrees: bool, radians: bool = False) -> tuple[Rotation, tuple[str, ...]]:
    """The keyframes' rotations and the columns they come from; ``radians`` allows angles above 2 pi."""
    forms = {
        "qw,qx,qy,qz": _group(table, QUATERNION, "quaternions"),
        "rx,ry,rz": _group(table, ROTATION_VECTOR, "rotation vectors"),
        "e1,e2,e3": _group(table, EULER, "Euler angles"),
    }
    found = [name for name, present in forms.items() if present]
    if len(found) > 1:
        raise InputError(f"{table.path}: the orientation is given twice ({' and '.join(found)}); keep one")
    if not found:
        raise InputError(f"{table.path}: no orientation columns: need qw,qx,qy,qz or rx,ry,rz or e1,e2,e3 (with --euler) ({_columns_found(table)})")
    if forms["e1,e2,e3"] != (euler is not None):
        if euler is None:
            raise InputError(f"{table.path}: Euler angle columns e1,e2,e3 need --euler SEQ (for example --euler ZYX)")
        raise InputError(f"{table.path}: --euler {euler} needs columns e1,e2,e3")
    if forms["qw,qx,qy,qz"]:
        q = _columns(table, QUATERNION, required=True)
        with np.errstate(over="ignore"):  # a norm beyond the doubles is inf, and refused below
            norms = np.linalg.norm(q, axis=1)
        for row in np.flatnonzero(~(np.abs(norms - 1.0) <= QUATERNION_NORM_TOLERANCE))[:1]:
            raise InputError(
                f"{table.where('qw', row)}: the quaternion has norm {float(norms[row])!r}, not 1 "
                f"(tolerance {QUATERNION_NORM_TOLERANCE}); are the columns right?"
            )
        return Rotation.from_quat(q[:, [1, 2, 3, 0]]), QUATERNION
    names = ROTATION_VECTOR if forms["rx,ry,rz"] else EULER
    values = _columns(table, names, required=True)
    with np.errstate(over="ignore", invalid="ignore"):
        if names == ROTATION_VECTOR:
            rotations = Rotation.from_rotvec(values, degrees=degrees)
        else:
            rotations = Rotation.from_euler(euler, values, degrees=degrees)
    # A rotation vector whose norm overflows gives NaN quaternions.
    for row in np.flatnonzero(~np.isfinite(rotations.as_quat()).all(axis=1))[:1]:
        raise InputError(f"{table.where(names[0], row)}: columns {','.join(names)}: too large to give a rotation in double precision")
    if not (degrees or radians):
        _angles_in_radians(table, names, values)
    return rotations, names


def _times(table: Table) -> np.ndarray:
    if "t" not in table.columns:
        raise InputError(f"{table.path}: no 't' column ({_columns_found(table)})")
    t = _columns(table, ("t",), required=True)[:, 0]
    for row in np.flatnonzero(np.diff(t) <= 0)[:1] + 1:
        # Times written with more digits than a double holds can read as the same double.
        resolution = f"; doubles near {float(t[row])!r} are {float(np.spacing(abs(t[row])))!r} apart" if t[row] == t[row - 1] else ""
        raise InputError(
            f"{table.where('t', row)}: t = {float(t[row])!r} is not after the previous time {float(t[row - 1])!r} "
            f"(times must increase strictly{resolution})"
        )
    return t


def read_keyframes(path: str, euler: str | None = None, degrees: bool = False, frame: str = "body", radians: bool = False) -> Keyframes:
    """Read keyframes from a CSV or JSON file.

    Parameters
    ----------
    path : str
        A ``.csv`` file with a header line (lines starting with ``#`` are comments), or a
        ``.json`` file holding a list of objects or an object of equal-length lists.
    euler : str, optional
        Axis sequence of the ``e1,e2,e3`` columns, as scipy's ``Rotation.from_euler``.
    degrees : bool, optional
        Euler angles and rotation vectors in degrees.
    frame : {"body", "spatial"}, optional
        Frame of the ``wx,wy,wz`` columns; they are returned in the body frame.
    radians : bool, optional
        Euler angles and rotation vectors in radians even above 2 pi. Without it or ``degrees``,
        an angle above 2 pi is an error: degrees read as radians give a wrong motion silently.

    Returns
    -------
    Keyframes

    Raises
    ------
    InputError
        Naming the file, and the line and column where that applies.
    """
    table = read_table(path)
    times = _times(table)
    if times.size < 2:
        raise InputError(f"{path}: need at least 2 keyframes, found {times.size}")
    rotations, orientation_columns = _orientation(table, euler, degrees, radians)
    w = _columns(table, ANGULAR_VELOCITY, required=False) if _group(table, ANGULAR_VELOCITY, "angular velocities") else None
    if w is not None and frame == "spatial":
        with np.errstate(over="ignore", invalid="ignore"):
            body = rotations.inv().apply(w)
        for row in np.flatnonzero(np.isnan(body).any(axis=1) & ~np.isnan(w).any(axis=1) | np.isinf(body).any(axis=1))[:1]:
            raise InputError(f"{table.where('wx', row)}: columns wx,wy,wz: too large to turn into the body frame in double precision")
        w = body
    has_position = _group(table, POSITION, "positions")
    has_velocity = _group(table, LINEAR_VELOCITY, "linear velocities")
    if has_velocity and not has_position:
        raise InputError(f"{path}: linear velocities vx,vy,vz need positions px,py,pz")
    positions = _columns(table, POSITION, required=True) if has_position else None
    v = _columns(table, LINEAR_VELOCITY, required=False) if has_velocity else None
    return Keyframes(table, times, rotations, w, positions, v, orientation_columns)


def read_times(path: str, start: float, end: float) -> np.ndarray:
    """Sample times in ``[start, end]`` from a CSV or JSON file with a ``t`` column.

    A JSON file may also hold a plain list of numbers. The times may come in any order.
    """
    if file_kind(path, "a times file") == "csv":
        table = read_csv_table(path)
    else:
        table = read_json_table(path, _read_text(path), numbers=True)
    if "t" not in table.columns:
        raise InputError(f"{path}: no 't' column (columns: {', '.join(map(repr, table.columns)) or 'none'})")
    times = _columns(table, ("t",), required=True)[:, 0]
    if times.size == 0:
        raise InputError(f"{path}: no times")
    for row in np.flatnonzero((times < start) | (times > end))[:1]:
        raise InputError(f"{table.where('t', row)}: t = {float(times[row])!r} is outside the keyframes' [{start!r}, {end!r}]")
    return times
