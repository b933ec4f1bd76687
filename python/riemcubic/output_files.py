"""Writing output files whole or not at all, and trajectory tables streamed in chunks.

Every output goes to a temporary file beside its destination and is renamed over it only when
complete, so an error or an interrupt never leaves a half-written or empty file behind. Before a
table is written, its size is estimated, and a table too large to be meant is refused.
"""

from __future__ import annotations

import contextlib
import io
import os
import secrets
import signal
from typing import IO, Iterator

import numpy as np

from riemcubic.keyframe_files import InputError


MAX_ROWS = 10**9
"""Tables with more rows are written only when asked for with ``force``."""


class OutputError(OSError):
    """An output file could not be written; the message names it."""


def _in_place(path: str) -> bool:
    """Whether ``path`` is written in place: it exists and is not a regular file."""
    return os.path.exists(path) and not os.path.isfile(path)


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
"""Signals that stop the command or a worker by unwinding, which removes the temporary file."""


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_output(path: str) -> Iterator[str]:
    """Yield a temporary path to write; it becomes ``path`` only if the block succeeds.

    A path that exists and is not a regular file (``/dev/null``, a pipe) is written in place:
    renaming over it would replace the device or pipe by a file.
    """
    if _in_place(path):
        yield path
        return
    folder = os.path.dirname(os.path.abspath(path))
    base, ext = os.path.splitext(os.path.basename(path))
    temporary = ""
    try:
        # The name is known before the file exists, so a stop signal that unwinds from the
        # moment it is made (a worker stopped as it starts writing) still removes it.
        while True:
            temporary = os.path.join(folder, f".{base}.{secrets.token_hex(4)}.part{ext}")
            try:
                os.close(os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600))
                break
            except FileExistsError:
                continue
        yield temporary
        os.chmod(temporary, 0o666 & ~_umask())
        os.replace(temporary, path)
    except OSError as error:
        with contextlib.suppress(OSError):
            os.unlink(temporary)
        if isinstance(error, OutputError):
            raise
        raise OutputError(f"cannot write {path}: {error.strerror}") from None
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(temporary)
        raise


def output_kind(path: str) -> str:
    """``"csv"`` or ``"json"`` from the extension of an output table's path."""
    ext = os.path.splitext(path)[1].lower()
    if ext in (".csv", ".json"):
        return ext[1:]
    raise InputError(f"{path}: cannot tell the output format from extension {ext or '(none)'!r}; use .csv or .json")


def _rows(block: np.ndarray) -> Iterator[list[str]]:
    # repr of a Python float is the shortest string that reads back to the same double.
    for row in block.tolist():
        yield list(map(repr, row))


class TableWriter:
    """Writes rows of floats under named columns to an open text file, as CSV or as JSON records.

    JSON output is a list of objects, one per row, which ``read_keyframes`` reads back.
    """

    def __init__(self, stream: IO[str], columns: tuple[str, ...], kind: str):
        self._stream = stream
        self._columns = columns
        self._kind = kind
        self._rows_written = 0
        if kind == "csv":
            stream.write(",".join(columns) + "\n")
        else:
            stream.write("[")
            self._keys = [f'"{name}": ' for name in columns]

    def write(self, block: np.ndarray) -> None:
        """Append rows, shape (M, len(columns))."""
        if len(block) == 0:
            return
        if self._kind == "csv":
            self._stream.write("".join(",".join(row) + "\n" for row in _rows(block)))
        else:
            lead = ",\n" if self._rows_written else "\n"
            records = (
                "{" + ", ".join(key + value for key, value in zip(self._keys, row)) + "}" for row in _rows(block)
            )
            self._stream.write(lead + ",\n".join(records))
        self._rows_written += len(block)

    def close(self) -> None:
        """Finish the table (JSON: close the list); the stream stays open."""
        if self._kind == "json":
            self._stream.write("\n]\n")


def _size(size: float) -> str:
    for unit in ("bytes", "kB", "MB", "GB", "TB"):
        if size < 1000 or unit == "TB":
            return f"{size:.3g} {unit}"
        size /= 1000


def estimated_size(columns: tuple[str, ...], kind: str, sample: np.ndarray, rows: int) -> float:
    """Bytes of a table of ``rows`` rows written as ``sample``'s rows are (text per row from the sample)."""
    texts = []
    for block in (sample[:0], sample):
        stream = io.StringIO()
        writer = TableWriter(stream, columns, kind)
        writer.write(block)
        writer.close()
        texts.append(len(stream.getvalue()))
    empty, full = texts
    return empty + (full - empty) / len(sample) * rows


def check_room(path: str, rows: int, size: float, force: bool) -> None:
    """Refuse a table of more than `MAX_ROWS` rows, or larger than the free space where it goes, unless ``force``."""
    if force:
        return
    if rows > MAX_ROWS:
        raise OutputError(f"{path}: the output would have {rows:.3g} rows (about {_size(size)}), more than {MAX_ROWS:.0e}; add --force to write it")
    if _in_place(path):
        return
    try:
        stat = os.statvfs(os.path.dirname(os.path.abspath(path)))
    except OSError:
        return  # a folder that cannot be examined is reported when the file is written
    free = stat.f_bavail * stat.f_frsize
    if size > free:
        raise OutputError(f"{path}: the output would take about {_size(size)}, more than the {_size(free)} free there; add --force to try anyway")
