"""Reading keyframe files (CSV or JSON) and lists of times, with errors that name file, line and column.

Columns are found by header name, never by position: ``t``; the orientation as ``qw,qx,qy,qz``
(any order), a rotation vector ``rx,ry,rz`` or Euler angles ``e1,e2,e3`` (with an axis
sequence); optional angular velocities ``wx,wy,wz``; optional positions ``px,py,pz`` and linear
velocities ``vx,vy,vz``. Other columns are ignored.
"""

from __future__ import annotations

import json
import json.decoder
import json.scanner
import math
import os
import re
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from scipy.spatial.transform import Rotation

QUATERNION = ("qw", "qx", "qy", "qz")
ROTATION_VECTOR = ("rx", "ry", "rz")
EULER = ("e1", "e2", "e3")
ANGULAR_VELOCITY = ("wx", "wy", "wz")
POSITION = ("px", "py", "pz")
LINEAR_VELOCITY = ("vx", "vy", "vz")
QUATERNION_NORM_TOLERANCE = 1e-3
LINE_BREAK = re.compile(r"\r\n|\r|\n")


class InputError(ValueError):
    """Bad content in an input file; the message starts with ``file:line:column:`` where it applies."""


class Cell(NamedTuple):
    """One value as read from a file, where it stands (1-based line and column)."""

    raw: Any
    line: int
    column: int


@dataclass
class Table:
    """The cells of a file by column name, one list entry per data row."""

    path: str
    columns: dict[str, list[Cell]]
    row_starts: list[Cell]
    kind: str
    """``"csv"`` (cells hold text) or ``"json"`` (cells hold parsed values)."""

    def where(self, name: str, row: int) -> str:
        """``file:line:column`` of a cell (of the row's start when the column is absent)."""
        cell = self.columns[name][row] if name in self.columns else self.row_starts[row]
        return f"{self.path}:{cell.line}:{cell.column}"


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


def _read_text(path: str) -> str:
    try:
        with open(path, encoding="utf-8-sig") as f:
            return f.read()
    except UnicodeDecodeError as error:
        raise InputError(f"{path}: not UTF-8 text ({error.reason} at byte {error.start})") from None
    except OSError as error:
        raise InputError(f"{path}: {error.strerror}") from None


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


def read_csv_table(path: str, text: str) -> Table:
    """A CSV table: the first non-blank line not starting with ``#`` is the header."""
    header: list[tuple[str, int]] | None = None
    columns: dict[str, list[Cell]] = {}
    row_starts: list[Cell] = []
    # Only CR, LF and CRLF end lines, as in editors; str.splitlines would also split at
    # form feeds and Unicode separators and so misnumber the lines.
    for number, line in enumerate(LINE_BREAK.split(text), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        fields = _csv_fields(line)
        if header is None:
            header = fields
            for name, column in header:
                if not name:
                    raise InputError(f"{path}:{number}:{column}: empty column name in the header")
                if name in columns:
                    raise InputError(f"{path}:{number}:{column}: column {name!r} appears twice")
                columns[name] = []
            continue
        if len(fields) != len(header):
            raise InputError(f"{path}:{number}:1: {len(fields)} fields, but the header has {len(header)}")
        row_starts.append(Cell(None, number, 1))
        for (name, _), (raw, column) in zip(header, fields):
            columns[name].append(Cell(raw, number, column))
    if header is None:
        raise InputError(f"{path}: no header line (an empty file?)")
    return Table(path, columns, row_starts, "csv")


class _Located(NamedTuple):
    value: Any
    offset: int


def _load_json_located(text: str):
    """Parse JSON, wrapping every value as ``_Located(value, offset)`` to report positions."""
    decoder = json.JSONDecoder()

    def located(string, index):
        value, end = scan(string, index)
        return _Located(value, index), end

    decoder.parse_object = lambda s_end, strict, _scan, hook, pairs, memo: json.decoder.JSONObject(
        s_end, strict, located, hook, pairs, memo
    )
    decoder.parse_array = lambda s_end, _scan: json.decoder.JSONArray(s_end, located)
    scan = json.scanner.py_make_scanner(decoder)
    start = json.decoder.WHITESPACE.match(text, 0).end()
    try:
        value, end = located(text, start)
    except StopIteration as stop:
        raise json.JSONDecodeError("Expecting value", text, stop.value) from None
    end = json.decoder.WHITESPACE.match(text, end).end()
    if end != len(text):
        raise json.JSONDecodeError("Extra data", text, end)
    return value


def _position(text: str, offset: int) -> tuple[int, int]:
    line = text.count("\n", 0, offset) + 1
    return line, offset - (text.rfind("\n", 0, offset) + 1) + 1


def _parse_json(path: str, text: str):
    """The located JSON root, or an ``InputError`` naming the file (and line and column)."""
    try:
        return _load_json_located(text)
    except json.JSONDecodeError as error:
        raise InputError(f"{path}:{error.lineno}:{error.colno}: invalid JSON: {error.msg}") from None
    except RecursionError:
        raise InputError(f"{path}: invalid JSON: nested too deeply") from None
    except ValueError as error:  # an integer literal longer than Python converts
        raise InputError(f"{path}: invalid JSON: {str(error).partition(';')[0]}") from None


def read_json_table(path: str, text: str) -> Table:
    """A JSON table: a list of objects (one per keyframe), or an object of equal-length lists."""
    root = _parse_json(path, text)

    def cell(item: _Located) -> Cell:
        return Cell(item.value, *_position(text, item.offset))

    columns: dict[str, list[Cell]] = {}
    row_starts: list[Cell] = []
    if isinstance(root.value, list):
        records = root.value
        for record in records:
            if not isinstance(record.value, dict):
                raise InputError(f"{path}:{cell(record).line}:{cell(record).column}: expected an object per keyframe")
            for name in record.value:
                columns.setdefault(name, [])
        for record in records:
            start = cell(record)
            row_starts.append(start)
            for name, items in columns.items():
                item = record.value.get(name)
                items.append(cell(item) if item is not None else Cell(None, start.line, start.column))
    elif isinstance(root.value, dict):
        lengths = set()
        for name, item in root.value.items():
            if not isinstance(item.value, list):
                where = cell(item)
                raise InputError(f"{path}:{where.line}:{where.column}: column {name!r} must be a list of numbers")
            columns[name] = [cell(v) for v in item.value]
            lengths.add(len(item.value))
        if len(lengths) > 1:
            where = cell(root)
            raise InputError(f"{path}:{where.line}:{where.column}: the column lists differ in length {sorted(lengths)}")
        n = lengths.pop() if lengths else 0
        row_starts = [columns[name][i] for name in list(columns)[:1] for i in range(n)]
    else:
        where = cell(root)
        raise InputError(f"{path}:{where.line}:{where.column}: expected a list of keyframe objects or an object of columns")
    return Table(path, columns, row_starts, "json")


def read_table(path: str, purpose: str = "a keyframe file") -> Table:
    """The cells of a CSV or JSON file (by extension), with their positions."""
    kind = file_kind(path, purpose)
    text = _read_text(path)
    return read_csv_table(path, text) if kind == "csv" else read_json_table(path, text)


def _number(table: Table, cell: Cell, name: str, required: bool) -> float:
    raw = cell.raw
    where = f"{table.path}:{cell.line}:{cell.column}"
    if raw is None or raw == "":
        if required:
            raise InputError(f"{where}: column {name!r}: missing value")
        return math.nan
    if isinstance(raw, str):
        if table.kind == "json":
            raise InputError(f"{where}: column {name!r}: expected a number, got the string {raw!r}")
        try:
            value = float(raw)
        except ValueError:
            raise InputError(f"{where}: column {name!r}: {raw!r} is not a number") from None
    elif isinstance(raw, (int, float)) and not isinstance(raw, bool):
        try:
            value = float(raw)
        except OverflowError:  # an integer beyond the range of doubles
            value = math.inf
    else:
        raise InputError(f"{where}: column {name!r}: expected a number, got {json.dumps(raw)[:40]}")
    if not math.isfinite(value):
        raise InputError(f"{where}: column {name!r}: {value!r} is not finite")
    return value


def _columns(table: Table, names: tuple[str, ...], required: bool) -> np.ndarray:
    return np.array(
        [[_number(table, table.columns[name][row], name, required) for name in names] for row in range(len(table.row_starts))],
        dtype=float,
    ).reshape(len(table.row_starts), len(names))


def _group(table: Table, names: tuple[str, ...], what: str) -> bool:
    """Whether the file has the column group ``names``; an error if it has only part of it."""
    present = [name for name in names if name in table.columns]
    if present and len(present) != len(names):
        missing = [name for name in names if name not in table.columns]
        raise InputError(f"{table.path}: {what} need columns {','.join(names)}; missing {','.join(missing)}")
    return bool(present)


def _orientation(table: Table, euler: str | None, degrees: bool) -> Rotation:
    forms = {
        "qw,qx,qy,qz": _group(table, QUATERNION, "quaternions"),
        "rx,ry,rz": _group(table, ROTATION_VECTOR, "rotation vectors"),
        "e1,e2,e3": _group(table, EULER, "Euler angles"),
    }
    found = [name for name, present in forms.items() if present]
    if len(found) > 1:
        raise InputError(f"{table.path}: the orientation is given twice ({' and '.join(found)}); keep one")
    if not found:
        raise InputError(f"{table.path}: no orientation columns: need qw,qx,qy,qz or rx,ry,rz or e1,e2,e3 (with --euler)")
    if forms["e1,e2,e3"] != (euler is not None):
        if euler is None:
            raise InputError(f"{table.path}: Euler angle columns e1,e2,e3 need --euler SEQ (for example --euler ZYX)")
        raise InputError(f"{table.path}: --euler {euler} needs columns e1,e2,e3")
    if forms["qw,qx,qy,qz"]:
        q = _columns(table, QUATERNION, required=True)
        norms = np.linalg.norm(q, axis=1)
        for row in np.flatnonzero(np.abs(norms - 1.0) > QUATERNION_NORM_TOLERANCE)[:1]:
            raise InputError(
                f"{table.where('qw', row)}: the quaternion has norm {float(norms[row])!r}, not 1 "
                f"(tolerance {QUATERNION_NORM_TOLERANCE}); are the columns right?"
            )
        return Rotation.from_quat(q[:, [1, 2, 3, 0]])
    if forms["rx,ry,rz"]:
        return Rotation.from_rotvec(_columns(table, ROTATION_VECTOR, required=True), degrees=degrees)
    return Rotation.from_euler(euler, _columns(table, EULER, required=True), degrees=degrees)


def _times(table: Table) -> np.ndarray:
    if "t" not in table.columns:
        raise InputError(f"{table.path}: no 't' column (columns: {', '.join(map(repr, table.columns)) or 'none'})")
    t = _columns(table, ("t",), required=True)[:, 0]
    for row in np.flatnonzero(np.diff(t) <= 0)[:1] + 1:
        raise InputError(
            f"{table.where('t', row)}: t = {float(t[row])!r} is not after the previous time {float(t[row - 1])!r} "
            "(times must increase strictly)"
        )
    return t


def read_keyframes(path: str, euler: str | None = None, degrees: bool = False, frame: str = "body") -> Keyframes:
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
    rotations = _orientation(table, euler, degrees)
    w = _columns(table, ANGULAR_VELOCITY, required=False) if _group(table, ANGULAR_VELOCITY, "angular velocities") else None
    if w is not None and frame == "spatial":
        w = rotations.inv().apply(w)
    has_position = _group(table, POSITION, "positions")
    has_velocity = _group(table, LINEAR_VELOCITY, "linear velocities")
    if has_velocity and not has_position:
        raise InputError(f"{path}: linear velocities vx,vy,vz need positions px,py,pz")
    positions = _columns(table, POSITION, required=True) if has_position else None
    v = _columns(table, LINEAR_VELOCITY, required=False) if has_velocity else None
    return Keyframes(table, times, rotations, w, positions, v)


def read_times(path: str, start: float, end: float) -> np.ndarray:
    """Sample times in ``[start, end]`` from a CSV or JSON file with a ``t`` column.

    A JSON file may also hold a plain list of numbers. The times may come in any order.
    """
    kind = file_kind(path, "a times file")
    text = _read_text(path)
    if kind == "csv":
        table = read_csv_table(path, text)
    else:
        root = _parse_json(path, text)
        if isinstance(root.value, list) and not any(isinstance(item.value, dict) for item in root.value):
            cells = [Cell(item.value, *_position(text, item.offset)) for item in root.value]
            table = Table(path, {"t": cells}, cells, "json")
        else:
            table = read_json_table(path, text)
    if "t" not in table.columns:
        raise InputError(f"{path}: no 't' column (columns: {', '.join(map(repr, table.columns)) or 'none'})")
    times = _columns(table, ("t",), required=True)[:, 0]
    if times.size == 0:
        raise InputError(f"{path}: no times")
    for row in np.flatnonzero((times < start) | (times > end))[:1]:
        raise InputError(f"{table.where('t', row)}: t = {float(times[row])!r} is outside the keyframes' [{start!r}, {end!r}]")
    return times
