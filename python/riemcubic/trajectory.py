"""From keyframes to a sampled trajectory: which spline the file asks for, sample times, output rows."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Iterator

import numpy as np
from scipy.interpolate import CubicHermiteSpline, CubicSpline

from riemcubic import PoseSpline, RotationSpline, SolverError
from riemcubic.keyframe_files import ANGULAR_VELOCITY, LINEAR_VELOCITY, InputError, Keyframes
from riemcubic.smoothing_report import Fit

ROTATION_COLUMNS = ("t", "qw", "qx", "qy", "qz", "wx", "wy", "wz", "ax", "ay", "az")
"""Time, unit quaternion, angular velocity (rad/s) and covariant angular acceleration (rad/s^2)."""
POSE_COLUMNS = ("px", "py", "pz", "vx", "vy", "vz", "dvx", "dvy", "dvz")
"""Position, linear velocity and linear acceleration, in the fixed (world) frame."""
CHUNK = 8192
"""Samples computed and written at a time: memory stays flat for any sample count."""


def _ends(keyframes: Keyframes, values: np.ndarray | None, names: tuple[str, ...], bc: str | None, what: str):
    """How one part of the motion is interpolated: ``("hermite", v)``, ``("clamped", v)`` or ``(bc, None)``."""
    if values is None:
        if bc == "clamped":
            raise InputError(f"{keyframes.path}: --bc clamped needs {what} {','.join(names)} in the first and last rows")
        return (bc or "natural", None)
    if bc is None:
        missing = keyframes.first_missing(values, names, range(len(values)))
        if missing:
            raise InputError(f"{missing}: missing {what}: a Hermite spline needs {','.join(names)} in every row")
        return ("hermite", values)
    if bc != "clamped":
        raise InputError(
            f"{keyframes.path}: --bc {bc} does not use the {','.join(names)} columns; "
            "drop --bc for the Hermite spline through them, or use --bc clamped for end velocities"
        )
    missing = keyframes.first_missing(values, names, (0, len(values) - 1))
    if missing:
        raise InputError(f"{missing}: --bc clamped needs {what} in the first and last rows")
    return ("clamped", values[[0, -1]])


def _in_file(keyframes: Keyframes, build):
    """Run a spline constructor, naming the keyframe file (and the cell or lines at fault) in its errors."""
    try:
        return build()
    except ValueError as error:
        # A message naming an argument and index (`rotations[3]`) names a row of the file.
        found = re.search(r"`(\w+)\[(\d+)\]", str(error))
        columns = {"times": "t", "rotations": keyframes.orientation_columns[0], "angular_velocities": "wx"}
        if found and found[1] in columns and int(found[2]) < keyframes.table.rows:
            raise InputError(f"{keyframes.table.where(columns[found[1]], int(found[2]))}: {error}") from None
        raise InputError(f"{keyframes.path}: {error}") from None
    except SolverError as error:
        found = re.search(r"(interval|knot) (\d+)", str(error))
        rows = keyframes.table.rows
        where = keyframes.path
        if found and int(found[2]) < rows:
            k = int(found[2])
            lines = [keyframes.table.line(k)] + ([keyframes.table.line(k + 1)] if found[1] == "interval" and k + 1 < rows else [])
            where += f" (keyframes on line {' and '.join(map(str, lines))})"
        raise SolverError(f"{where}: {error}") from None


def _not_smoothed(keyframes: Keyframes, values: np.ndarray | None, names: tuple[str, ...]) -> None:
    """Refuse velocity columns with ``--smooth``: the smoothing spline fits positions and orientations only."""
    if values is not None:
        raise InputError(
            f"{keyframes.path}: --smooth does not use the {','.join(names)} columns (a smoothing spline fits the "
            "orientations and positions alone, with natural ends); remove those columns, or drop --smooth"
        )


def rotation_spline(keyframes: Keyframes, bc: str | None = None, origin: float = 0.0, smoothing=None) -> RotationSpline:
    """The Riemannian cubic spline the keyframes ask for, in time measured from ``origin``.

    With ``smoothing`` (``--smooth``: a lam > 0 or ``"gcv"``): the smoothing spline of the
    orientations; lam 0, its limit, is the natural interpolating spline. Otherwise, with
    ``wx,wy,wz`` in every row and no ``bc``: the Hermite spline through them. With ``bc``
    ``"clamped"``: the C2 spline with the first and last rows' angular velocities. Otherwise the
    C2 spline with ``bc`` (natural by default).
    """
    t, rotations = keyframes.times - origin, keyframes.rotations
    if smoothing is not None:
        _not_smoothed(keyframes, keyframes.angular_velocities, ANGULAR_VELOCITY)
        if smoothing != 0:
            return _in_file(keyframes, lambda: RotationSpline(t, rotations, smoothing=smoothing))
    kind, w = _ends(keyframes, keyframes.angular_velocities, ANGULAR_VELOCITY, bc, "angular velocities")
    if kind == "hermite":
        return _in_file(keyframes, lambda: RotationSpline(t, rotations, w))
    if kind == "clamped":
        return _in_file(keyframes, lambda: RotationSpline(t, rotations, bc="clamped", end_angular_velocities=w))
    return _in_file(keyframes, lambda: RotationSpline(t, rotations, bc=kind))


def pose_path_with_scipy_positions(keyframes: Keyframes, bc: str | None = None, origin: float = 0.0):
    """The pose motion through keyframes with positions: ``(rotation spline, position spline)``.

    On R^3 x SO(3) with the product metric the Riemannian cubic decouples into a Riemannian cubic
    of the orientation and a Euclidean cubic of the position, so this is exact: the orientation is
    `rotation_spline`, the position scipy's ``CubicHermiteSpline`` (with ``vx,vy,vz`` in every row)
    or ``CubicSpline`` with the same end conditions. The position spline is a scipy ``PPoly``:
    ``p(t, nu)`` is its ``nu``-th derivative.

    (`smoothed_pose_path` is the smoothing spline of poses, with ``riemcubic.PoseSpline``.)
    """
    orientation = rotation_spline(keyframes, bc, origin)
    kind, v = _ends(keyframes, keyframes.linear_velocities, LINEAR_VELOCITY, bc, "linear velocities")
    t, p = keyframes.times - origin, keyframes.positions
    # Overflow (positions near the largest doubles) shows as slopes or coefficients that are not
    # finite, refused naming the interval.
    with np.errstate(all="ignore"):
        _finite_intervals(keyframes, np.diff(p, axis=0) / np.diff(t)[:, None])
        try:
            if kind == "hermite":
                position = CubicHermiteSpline(t, p, v)
            elif kind == "clamped":
                position = CubicSpline(t, p, bc_type=((1, v[0]), (1, v[1])))
            else:
                position = CubicSpline(t, p, bc_type=kind)
        except ValueError as error:  # the data are finite and checked: scipy's solve overflowed
            row = int(np.argmax(np.abs(p).max(axis=1)))
            raise InputError(f"{keyframes.table.where('px', row)}: the positions are too large for a cubic spline in double precision ({error})") from None
    _finite_intervals(keyframes, position.c.transpose(1, 0, 2))
    return orientation, position


def _finite_intervals(keyframes: Keyframes, values: np.ndarray) -> None:
    """An error at the first knot interval (first axis of ``values``) of the positions with a value that is not finite."""
    for k in np.flatnonzero(~np.isfinite(values.reshape(len(values), -1)).all(axis=1))[:1]:
        table = keyframes.table
        raise InputError(
            f"{table.where('px', k)}: the positions of the keyframes on lines {table.line(k)} and {table.line(k + 1)} "
            "are too large: their cubic overflows double precision"
        )


class _PosePosition:
    """The position part of a `PoseSpline`, called as scipy's ``PPoly``: ``p(t, nu)`` is its ``nu``-th derivative."""

    def __init__(self, pose: PoseSpline):
        self._part = pose.position_spline

    def __call__(self, t, nu: int = 0) -> np.ndarray:
        part = self._part
        return (part, part.velocity, part.acceleration)[nu](t)


def smoothed_pose_path(keyframes: Keyframes, smoothing, origin: float = 0.0):
    """The smoothing spline of keyframes with positions: ``(rotation spline, position spline, Fit)``.

    ``PoseSpline`` with length scale 1: one lam for both parts (the file's length unit weighs
    positions against radians when GCV chooses it); lam 0, its limit, is the natural
    interpolating spline of `pose_path_with_scipy_positions`. The position spline is called as
    there.
    """
    _not_smoothed(keyframes, keyframes.linear_velocities, LINEAR_VELOCITY)
    _not_smoothed(keyframes, keyframes.angular_velocities, ANGULAR_VELOCITY)
    if smoothing == 0:
        orientation, position = pose_path_with_scipy_positions(keyframes, "natural", origin)
        zero = np.zeros(keyframes.times.size)
        return orientation, position, Fit(smoothing, 0.0, keyframes.times, zero, zero)
    t = keyframes.times - origin
    pose = _in_file(keyframes, lambda: PoseSpline(t, keyframes.positions, keyframes.rotations, smoothing=smoothing))
    distances, angles = pose.residuals()
    return pose.orientation_spline, _PosePosition(pose), Fit(smoothing, pose.smoothing, keyframes.times, angles, distances)


@dataclass
class Trajectory:
    """A motion through keyframes, sampled into rows of ``columns``.

    The splines run in time measured from ``origin`` (the first keyframe's time), so that large
    absolute times, such as Unix timestamps, lose no precision inside the splines. ``fit`` is
    the smoothing spline's distance to the keyframes, None for an interpolating one.
    """

    keyframes: Keyframes
    orientation: RotationSpline
    position: object | None
    frame: str = "body"
    origin: float = 0.0
    fit: Fit | None = None

    @property
    def columns(self) -> tuple[str, ...]:
        """Names of the output columns, in order."""
        return ROTATION_COLUMNS + (POSE_COLUMNS if self.position is not None else ())

    def rows(self, times: SampleTimes, previous_quaternion: np.ndarray | None = None) -> np.ndarray:
        """Rows at ``times``; quaternion signs continue from ``previous_quaternion`` (w, x, y, z).

        An error if a value is not finite (keyframes too large for double precision), naming the
        keyframes around the first such time.
        """
        t = times.relative
        with np.errstate(all="ignore"):  # overflow is caught below, by the finite check
            q = self.orientation(t).as_quat()[:, [3, 0, 1, 2]]
            q = continuous_signs(q, previous_quaternion)
            parts = [
                times.absolute[:, None],
                q,
                self.orientation.angular_velocity(t, self.frame),
                self.orientation.angular_acceleration(t, self.frame),
            ]
            if self.position is not None:
                parts += [self.position(t), self.position(t, 1), self.position(t, 2)]
        rows = np.hstack(parts)
        for i, j in np.argwhere(~np.isfinite(rows))[:1]:
            table = self.keyframes.table
            k = int(np.clip(np.searchsorted(self.orientation.times, t[i], side="right") - 1, 0, table.rows - 2))
            name = "px" if self.columns[j] in POSE_COLUMNS else self.keyframes.orientation_columns[0]
            raise InputError(
                f"{table.where(name, k)}: column {self.columns[j]!r} at t = {float(times.absolute[i])!r} overflows double "
                f"precision (keyframes on lines {table.line(k)} and {table.line(k + 1)})"
            )
        return rows


def continuous_signs(q: np.ndarray, previous: np.ndarray | None = None) -> np.ndarray:
    """Flip quaternions (rows) so that each is on the same side as the one before it."""
    if len(q) == 0:
        return q
    before = np.vstack([q[:1] if previous is None else previous[None, :], q[:-1]])
    flips = np.cumprod(np.where(np.einsum("ij,ij->i", before, q) < 0, -1.0, 1.0))
    return q * flips[:, None]


def trajectory(keyframes: Keyframes, bc: str | None = None, frame: str = "body", smoothing=None) -> Trajectory:
    """The trajectory a keyframe file asks for (a pose path when it has positions), in time from its first keyframe.

    With ``smoothing`` (``--smooth``: lam >= 0 or ``"gcv"``; ``bc`` None or natural), the
    smoothing spline and its `Fit`; lam 0 is the natural interpolating spline, at distance 0.
    """
    origin = float(keyframes.times[0])
    if keyframes.positions is None:
        orientation = rotation_spline(keyframes, bc, origin, smoothing)
        fit = None if smoothing is None else Fit(smoothing, orientation.smoothing or 0.0, keyframes.times, orientation.residuals())
        return Trajectory(keyframes, orientation, None, frame, origin, fit)
    if smoothing is None:
        orientation, position = pose_path_with_scipy_positions(keyframes, bc, origin)
        return Trajectory(keyframes, orientation, position, frame, origin)
    orientation, position, fit = smoothed_pose_path(keyframes, smoothing, origin)
    return Trajectory(keyframes, orientation, position, frame, origin, fit)


MAX_SAMPLES = 10**12
"""More samples than anyone can store: an error, not hours of writing, even with ``--force``."""


@dataclass
class SampleTimes:
    """Sample times as written (``absolute``) and from the first keyframe (``relative``), for the splines."""

    absolute: np.ndarray
    relative: np.ndarray


def check_sample_count(count: float, option: str) -> None:
    """A ``ValueError`` naming ``option`` if it asks for more than `MAX_SAMPLES` samples."""
    if not count <= MAX_SAMPLES:
        raise ValueError(f"{option} asks for {count:.3g} samples, more than {MAX_SAMPLES:.0e}")


def _unresolved(option: str, spacing: float, at: float) -> ValueError:
    return ValueError(
        f"{option} asks for samples {spacing:.3g} s apart, but near t = {at!r} doubles are "
        f"{float(np.spacing(abs(at)))!r} s apart: the sample times would repeat; ask for fewer samples"
    )


def _resolved(start: float, end: float, spacing: float, option: str) -> None:
    """A ``ValueError`` if samples ``spacing`` apart in ``[start, end]`` are finer than doubles there."""
    at = max(start, end, key=abs)
    if spacing < np.spacing(abs(at)):
        raise _unresolved(option, spacing, at)


def _increasing(chunks: Iterator[SampleTimes], spacing: float, option: str) -> Iterator[SampleTimes]:
    """The chunks, checked to give strictly increasing written times.

    `_resolved` refuses spacings below that of doubles; at spacings close to it, rounding can
    still make two neighbouring times the same double.
    """
    last = -math.inf
    for chunk in chunks:
        t = chunk.absolute
        steps = np.diff(t, prepend=last)
        for i in np.flatnonzero(steps <= 0)[:1]:
            raise _unresolved(option, spacing, float(t[i]))
        last = t[-1]
        yield chunk


def rate_count(start: float, end: float, rate: float) -> int:
    """Number of times ``start + k / rate`` not after ``end``."""
    check_sample_count((end - start) * rate + 1, f"--rate {rate!r}")
    k = math.floor((end - start) * rate)
    while start + (k + 1) / rate <= end:
        k += 1
    while k > 0 and start + k / rate > end:
        k -= 1
    return k + 1


def rate_times(start: float, end: float, rate: float) -> tuple[int, Iterator[SampleTimes]]:
    """Times ``start + k / rate`` up to ``end``, in chunks."""
    option = f"--rate {rate!r}"
    _resolved(start, end, 1 / rate, option)  # first: rate_count's search steps by 1 / rate
    count = rate_count(start, end, rate)

    def chunks():
        for first in range(0, count, CHUNK):
            relative = np.arange(first, min(first + CHUNK, count)) / rate
            yield SampleTimes(start + relative, relative)

    return count, _increasing(chunks(), 1 / rate, option)


def evenly_spaced_times(start: float, end: float, count: int) -> tuple[int, Iterator[SampleTimes]]:
    """``count >= 2`` evenly spaced times from ``start`` to ``end`` (both included), in chunks."""
    option = f"--samples {count}"
    step = (end - start) / (count - 1)
    _resolved(start, end, step, option)

    def chunks():
        for first in range(0, count, CHUNK):
            k = np.arange(first, min(first + CHUNK, count))
            relative = k * step
            absolute = relative + start  # as numpy.linspace
            if k[-1] == count - 1:
                absolute[-1], relative[-1] = end, end - start
            yield SampleTimes(absolute, relative)

    return count, _increasing(chunks(), step, option)


def given_times(times: np.ndarray, start: float) -> tuple[int, Iterator[SampleTimes]]:
    """Times read from a file, in chunks, in their order; ``start`` is the first keyframe's time."""
    return times.size, (SampleTimes(t, t - start) for t in (times[first : first + CHUNK] for first in range(0, times.size, CHUNK)))
