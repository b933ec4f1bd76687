"""Many keyframe files interpolated at once: in worker processes here, or on a Dask cluster.

Each file goes through exactly the code of ``riemcubic interpolate`` for one file, so an output
written here is byte for byte the one that command writes. A file that fails gives its error as
a value and never stops the others.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import contextlib
import glob
import multiprocessing
import operator
import os
import signal
import threading
from dataclasses import dataclass
from typing import Iterable, Iterator, Sequence, Union

from riemcubic._core import SolverError
from riemcubic.output_files import STOP_SIGNALS

PathLike = Union[str, "os.PathLike[str]"]
KEYFRAME_EXTENSIONS = (".csv", ".json")
"""What a folder given as input contributes: its files with these extensions."""
_GLOB_CHARACTERS = frozenset("*?[")


@dataclass(frozen=True)
class FileResult:
    """What became of one input file.

    Attributes
    ----------
    input : str
        The keyframe file, as given (or as found in a folder or by a pattern).
    output : str or None
        The file written, or None if this input failed.
    error : str or None
        One line naming the input and what is wrong, or None if the output was written.
    report : str or None
        For a smoothing spline, the line ``riemcubic interpolate --smooth`` prints for the file:
        the lam used and the largest and RMS residuals at the keyframes; else None.
    """

    input: str
    output: str | None
    error: str | None
    report: str | None = None

    @property
    def ok(self) -> bool:
        """Whether the output was written."""
        return self.error is None


@dataclass(frozen=True)
class _Job:
    """One file's work, picklable so that it can be sent to a worker process or a Dask worker."""

    input: str
    output: str
    options: dict


def expand_inputs(inputs: PathLike | Iterable[PathLike]) -> list[tuple[str, str | None]]:
    """The keyframe files named by ``inputs``: ``(path, error)`` pairs in order.

    Each entry is a file, a folder (its ``.csv`` and ``.json`` files, sorted by name) or a glob
    pattern (its matches, sorted). A folder or pattern that names no file gives one pair whose
    error says so, so that it is reported as a failed input.
    """
    if isinstance(inputs, (str, os.PathLike)):
        inputs = [inputs]
    found: list[tuple[str, str | None]] = []
    for entry in map(os.fspath, inputs):
        if os.path.isdir(entry):
            names = sorted(name for name in os.listdir(entry) if name.lower().endswith(KEYFRAME_EXTENSIONS))
            files = [os.path.join(entry, name) for name in names if os.path.isfile(os.path.join(entry, name))]
            found += [(path, None) for path in files] or [(entry, f"{entry}: no .csv or .json files in this folder")]
        elif not os.path.exists(entry) and _GLOB_CHARACTERS & set(entry):
            matches = sorted(glob.glob(entry))
            found += [(path, None) for path in matches] or [(entry, f"{entry}: no file matches this pattern")]
        else:
            found.append((entry, None))
    return found


def output_path(input: PathLike, output_dir: PathLike, format: str | None = None) -> str:
    """Where the output of ``input`` goes: ``output_dir/STEM.FORMAT``, the input's format by default.

    Raises
    ------
    ValueError
        If ``format`` is None and the input's extension is neither ``.csv`` nor ``.json``.
    """
    stem, ext = os.path.splitext(os.path.basename(os.fspath(input)))
    if format is None:
        format = ext[1:].lower()
        if format not in ("csv", "json"):
            raise ValueError(f"{os.fspath(input)}: cannot tell the output format from extension {ext or '(none)'!r}; use .csv or .json, or give a format")
    return os.path.join(os.fspath(output_dir), f"{stem}.{format}")


def _checked_options(rate, samples, at, bc, euler, degrees, radians, frame, force, smoothing) -> dict:
    """The options of ``riemcubic interpolate``, checked as its command line checks them."""
    from riemcubic.cli import _count, _euler_sequence, _positive_float, _smoothing
    from riemcubic.smoothing_report import check_smoothing

    if sum(option is not None for option in (rate, samples, at)) != 1:
        raise ValueError("give exactly one of rate, samples and at")
    checks = {"rate": _positive_float, "samples": _count, "euler": _euler_sequence, "smoothing": _smoothing}
    options = {"rate": rate, "samples": samples, "euler": euler, "smoothing": smoothing}
    for name, check in checks.items():
        if options[name] is not None:
            try:
                if name == "samples" and isinstance(samples, bool):
                    raise TypeError
                text = str(operator.index(samples)) if name == "samples" else str(options[name])
                options[name] = check(text)
            except TypeError:
                raise ValueError(f"samples must be a whole number, got {samples!r}") from None
            except argparse.ArgumentTypeError as error:
                raise ValueError(f"{name}: {error}") from None
    if bc not in (None, "natural", "clamped", "periodic"):
        raise ValueError(f"bc must be None, 'natural', 'clamped' or 'periodic', got {bc!r}")
    if degrees and radians:
        raise ValueError("give degrees or radians, not both")
    if frame not in ("body", "spatial"):
        raise ValueError(f"frame must be 'body' or 'spatial', got {frame!r}")
    check_smoothing(smoothing, bc)
    at = None if at is None else os.fspath(at)
    # format: each job's output path already has its extension; the command's --residuals takes one input.
    smooth = options.pop("smoothing")
    return dict(options, at=at, bc=bc, degrees=bool(degrees), radians=bool(radians), frame=frame, force=bool(force), format=None, smooth=smooth, residuals=None)


def _planned(inputs, output_dir: str, format: str | None, options: dict) -> tuple[list[_Job | None], list[FileResult | None]]:
    """One job per input, or its result already where the input cannot be run (not found, clashing outputs)."""
    jobs: list[_Job | None] = []
    results: list[FileResult | None] = []
    claimed: dict[str, str] = {}
    for path, error in expand_inputs(inputs):
        output = None
        if error is None:
            try:
                output = output_path(path, output_dir, format)
            except ValueError as problem:
                error = str(problem)
        if output is not None:
            key = os.path.normcase(os.path.abspath(output))
            if key in claimed and os.path.realpath(path) == os.path.realpath(claimed[key]):
                error = f"{path}: given twice (also as {claimed[key]})"
            elif key in claimed:
                error = f"{path}: its output {output} would also be that of {claimed[key]}; give the inputs different names"
            claimed.setdefault(key, path)
        if error is not None:
            jobs.append(None)
            results.append(FileResult(path, None, error))
        else:
            jobs.append(_Job(path, output, options))
            results.append(None)
    return jobs, results


def _run(job: _Job) -> FileResult:
    """Interpolate one file as ``riemcubic interpolate`` does; its error, if any, as a value."""
    from riemcubic.cli import UsageError, interpolate_file, readable

    args = argparse.Namespace(keyframes=job.input, output=job.output, **job.options)
    try:
        report = interpolate_file(args, progress=False)
    except (UsageError, ValueError, SolverError, OSError) as error:
        message = readable(str(error))
        return FileResult(job.input, None, message if job.input in message else f"{job.input}: {message}")
    except Exception as error:  # a defect in riemcubic must not cost the other files their outputs
        return FileResult(job.input, None, f"{job.input}: unexpected {type(error).__name__}: {error}")
    return FileResult(job.input, job.output, None, report)


_writing = False
"""In a worker process: whether a file is being interpolated."""
_stopping = False
"""In a worker process: whether a stop signal has come."""


class _Stopped(BaseException):
    """A stop signal in a worker process, raised where it is so that it unwinds."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def _stop_worker(signum, frame):
    global _stopping
    # A second signal (Ctrl-C reaches the worker, then the command stops it) must not interrupt
    # the clean-up. Not by SIG_IGN: a signal already caught would then raise OSError anywhere.
    if _stopping:
        return
    _stopping = True
    if _writing:
        raise _Stopped(signum)  # unwinds through atomic_output, which removes the partial file
    os._exit(128 + signum)


def _start_worker() -> None:
    # One spline first, so that the core has imported numpy's C API: a stop raised while it
    # does (in numpy's Python code) would reach the core's import of it, which cannot fail
    # gracefully. Until the handlers below, SIGINT is ignored (_workers_spawned_deaf_to_ctrl_c).
    from scipy.spatial.transform import Rotation

    from riemcubic import RotationSpline

    RotationSpline([0.0, 1.0], Rotation.identity(2))
    # Ctrl-C reaches a worker with the command; SIGTERM and SIGHUP come from a service manager
    # or from the command itself.
    for number in STOP_SIGNALS:
        signal.signal(number, _stop_worker)


@contextlib.contextmanager
def _workers_spawned_deaf_to_ctrl_c() -> Iterator[None]:
    """Worker processes spawned inside start with SIGINT ignored (an ignored signal stays ignored
    across exec, and Python then installs no KeyboardInterrupt handler) until `_start_worker`
    installs theirs: Ctrl-C while a worker is still importing would print its traceback. Only
    the main thread can set handlers; elsewhere the workers start as they are."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _run_in_worker(job: _Job) -> FileResult:
    """`_run` in a worker process, which a stop ends quietly, without a traceback or a partial file.

    The command that waits for the worker reports the stop; the pool's own loop would print a
    traceback for a KeyboardInterrupt.
    """
    global _writing
    try:
        _writing = True
        return _run(job)
    except _Stopped as stop:
        os._exit(128 + stop.signum)
    finally:
        _writing = False


def _worker_lost(job: _Job) -> FileResult:
    return FileResult(job.input, None, f"{job.input}: the worker process interpolating it ended unexpectedly (killed, or out of memory?)")


def _completed_locally(jobs: Sequence[_Job], workers: int) -> Iterator[tuple[int, FileResult]]:
    if workers == 1 or len(jobs) <= 1:
        for index, job in enumerate(jobs):
            yield index, _run(job)
        return
    # Worker processes: the rows are formatted as text in Python, with the GIL held, so threads
    # would take turns. Spawned rather than forked, so that no worker inherits a lock held by
    # another thread of this process (the Rust core's thread pool, a caller's threads).
    context = multiprocessing.get_context("spawn")
    executor = concurrent.futures.ProcessPoolExecutor(min(workers, len(jobs)), mp_context=context, initializer=_start_worker)
    try:
        # Submitting spawns the workers.
        with _workers_spawned_deaf_to_ctrl_c():
            futures = {executor.submit(_run_in_worker, job): index for index, job in enumerate(jobs)}
        for future in concurrent.futures.as_completed(futures):
            index = futures[future]
            try:
                result = future.result()
            except concurrent.futures.process.BrokenProcessPool:
                result = _worker_lost(jobs[index])
            yield index, result
    except BaseException:
        # Stopped (Ctrl-C, SIGTERM, an error here): the workers stop too, each removing the
        # file it was writing, rather than finishing files nobody waits for.
        processes = getattr(executor, "_processes", None) or {}  # the pool's own: it has no public way to stop them
        for process in list(processes.values()):
            process.terminate()
        raise
    finally:
        executor.shutdown(wait=True, cancel_futures=True)


def _completed_on(client, jobs: Sequence[_Job]) -> Iterator[tuple[int, FileResult]]:
    from distributed import as_completed

    # pure=False: the same file interpolated again (after it changed) must run again.
    futures = client.map(_run, jobs, pure=False)
    index = {future.key: i for i, future in enumerate(futures)}
    try:
        for future in as_completed(futures):
            yield index[future.key], future.result()
    finally:
        client.cancel(futures)


def interpolate_files(
    inputs: PathLike | Iterable[PathLike],
    output_dir: PathLike,
    *,
    rate: float | None = None,
    samples: int | None = None,
    at: PathLike | None = None,
    bc: str | None = None,
    euler: str | None = None,
    degrees: bool = False,
    radians: bool = False,
    frame: str = "body",
    format: str | None = None,
    force: bool = False,
    smoothing=None,
    workers: int = 1,
    client=None,
    progress: bool = False,
) -> list[FileResult]:
    """Interpolate many keyframe files, one output each, as ``riemcubic interpolate`` does one.

    Each output is ``output_dir/STEM.csv`` or ``.json``, with the stem of its input, byte for
    byte what ``riemcubic interpolate INPUT -o OUTPUT`` with the same options writes. Every file
    is written whole or not at all; a file that fails is reported in its result and does not
    stop the others.

    Parameters
    ----------
    inputs : path or iterable of paths
        Keyframe files, folders (their ``.csv`` and ``.json`` files) or glob patterns.
    output_dir : path
        The folder for the outputs; made if missing.
    rate, samples, at
        Exactly one: sample at ``t0 + k / rate``; at ``samples`` evenly spaced times; or at the
        times in the file ``at`` (the same for every input).
    bc : {None, "natural", "clamped", "periodic"}
        End conditions for keyframes without angular velocities (None: natural).
    euler : str, optional
        The axis sequence of Euler angle columns ``e1,e2,e3`` (scipy's convention).
    degrees : bool
        Euler angles and rotation vectors are in degrees.
    radians : bool
        They are in radians even where an angle is above 2 pi; without this or ``degrees``, such
        a file fails, its error suggesting degrees.
    frame : {"body", "spatial"}
        Frame of the angular velocities, in the inputs and the outputs.
    format : {None, "csv", "json"}
        Format of every output; None: each input's own.
    force : bool
        Write outputs even above 1e9 rows or beyond the free space.
    smoothing : None, float or "gcv"
        The smoothing spline instead of the interpolating one, as ``--smooth``: lam >= 0 (0
        interpolates) or ``"gcv"``; natural ends, so ``bc`` None or "natural", and files with
        velocity columns fail. Each result's ``report`` gives the lam used and the residuals.
    workers : int
        Processes interpolating files side by side (-1: one per CPU). Ignored with ``client``.
    client : dask.distributed.Client, optional
        Interpolate on the cluster's workers instead; every path (inputs, ``at``,
        ``output_dir``) must name the same file there as here, on a shared file system.
    progress : bool
        Show a progress bar of the files done on stderr (a terminal only).

    Returns
    -------
    list of FileResult
        One per input file, in the order of ``inputs`` (folders and patterns expanded in
        place): the output written, or the error.

    Raises
    ------
    ValueError
        For bad options (not for bad files, which are reported in the results).
    OSError
        If ``output_dir`` cannot be made.
    """
    from riemcubic.progress import ProgressBar

    from riemcubic.output_files import OutputError

    options = _checked_options(rate, samples, at, bc, euler, degrees, radians, frame, force, smoothing)
    if format not in (None, "csv", "json"):
        raise ValueError(f"format must be None, 'csv' or 'json', got {format!r}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers == 0 or workers < -1:
        raise ValueError(f"workers must be a positive whole number or -1, got {workers!r}")
    if workers == -1:
        workers = os.cpu_count() or 1
    output_dir = os.fspath(output_dir)
    try:
        os.makedirs(output_dir, exist_ok=True)
    except OSError as error:
        raise OutputError(f"{output_dir}: cannot make the output folder: {error.strerror}") from None
    jobs, results = _planned(inputs, output_dir, format, options)
    runnable = [job for job in jobs if job is not None]
    places = [i for i, job in enumerate(jobs) if job is not None]
    with ProgressBar(len(results) if progress else 0, "interpolate") as bar:  # total 0 draws nothing
        bar.advance(len(results) - len(runnable))
        completed = _completed_locally(runnable, workers) if client is None else _completed_on(client, runnable)
        for index, result in completed:
            results[places[index]] = result
            bar.advance(1)
    return results
