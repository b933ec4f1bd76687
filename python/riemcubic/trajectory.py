"""From keyframes to a sampled trajectory: which spline the file asks for, sample times, output rows."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Iterator

import numpy as np
from scipy.interpolate import CubicHermiteSpline, CubicSpline

from riemcubic import RotationSpline, SolverError
from riemcubic.keyframe_files import ANGULAR_VELOCITY, LINEAR_VELOCITY, InputError, Keyframes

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
    """Run a spline constructor, naming the keyframe file (and the lines of a failed interval) in its errors."""
    try:
        return build()
    except ValueError as error:
        raise InputError(f"{keyframes.path}: {error}") from None
    except SolverError as error:
        found = re.search(r"(interval|knot) (\d+)", str(error))
        rows = keyframes.table.row_starts
        where = keyframes.path
        if found and int(found[2]) < len(rows):
            k = int(found[2])
            lines = [rows[k].line] + ([rows[k + 1].line] if found[1] == "interval" and k + 1 < len(rows) else [])
            where += f" (keyframes on line {' and '.join(map(str, lines))})"
        raise SolverError(f"{where}: {error}") from None


def rotation_spline(keyframes: Keyframes, bc: str | None = None) -> RotationSpline:
    """The Riemannian cubic spline the keyframes ask for.

    With ``wx,wy,wz`` in every row and no ``bc``: the Hermite spline through them. With ``bc``
    ``"clamped"``: the C2 spline with the first and last rows' angular velocities. Otherwise the
    C2 spline with ``bc`` (natural by default).
    """
    kind, w = _ends(keyframes, keyframes.angular_velocities, ANGULAR_VELOCITY, bc, "angular velocities")
    t, rotations = keyframes.times, keyframes.rotations
    if kind == "hermite":
        return _in_file(keyframes, lambda: RotationSpline(t, rotations, w))
    if kind == "clamped":
        return _in_file(keyframes, lambda: RotationSpline(t, rotations, bc="clamped", end_angular_velocities=w))
    return _in_file(keyframes, lambda: RotationSpline(t, rotations, bc=kind))


def pose_path_with_scipy_positions(keyframes: Keyframes, bc: str | None = None):
    """The pose motion through keyframes with positions: ``(rotation spline, position spline)``.

    On R^3 x SO(3) with the product metric the Riemannian cubic decouples into a Riemannian cubic
    of the orientation and a Euclidean cubic of the position, so this is exact: the orientation is
    `rotation_spline`, the position scipy's ``CubicHermiteSpline`` (with ``vx,vy,vz`` in every row)
    or ``CubicSpline`` with the same end conditions. The position spline is a scipy ``PPoly``:
    ``p(t, nu)`` is its ``nu``-th derivative.

    This is the one place to switch to ``riemcubic.PoseSpline`` once it exists.
    """
    orientation = rotation_spline(keyframes, bc)
    kind, v = _ends(keyframes, keyframes.linear_velocities, LINEAR_VELOCITY, bc, "linear velocities")
    t, p = keyframes.times, keyframes.positions
    if kind == "hermite":
        position = _in_file(keyframes, lambda: CubicHermiteSpline(t, p, v))
    elif kind == "clamped":
        position = _in_file(keyframes, lambda: CubicSpline(t, p, bc_type=((1, v[0]), (1, v[1]))))
    else:
        position = _in_file(keyframes, lambda: CubicSpline(t, p, bc_type=kind))
    return orientation, position


@dataclass
class Trajectory:
    """A motion through keyframes, sampled into rows of ``columns``."""

    orientation: RotationSpline
    position: object | None
    frame: str = "body"

    @property
    def columns(self) -> tuple[str, ...]:
        """Names of the output columns, in order."""
        return ROTATION_COLUMNS + (POSE_COLUMNS if self.position is not None else ())

    def rows(self, t: np.ndarray, previous_quaternion: np.ndarray | None = None) -> np.ndarray:
        """Rows at times ``t``; quaternion signs continue from ``previous_quaternion`` (w, x, y, z)."""
        q = self.orientation(t).as_quat()[:, [3, 0, 1, 2]]
        q = continuous_signs(q, previous_quaternion)
        parts = [
            t[:, None],
            q,
            self.orientation.angular_velocity(t, self.frame),
            self.orientation.angular_acceleration(t, self.frame),
        ]
        if self.position is not None:
            parts += [self.position(t), self.position(t, 1), self.position(t, 2)]
        return np.hstack(parts)


def continuous_signs(q: np.ndarray, previous: np.ndarray | None = None) -> np.ndarray:
    """Flip quaternions (rows) so that each is on the same side as the one before it."""
    if len(q) == 0:
        return q
    before = np.vstack([q[:1] if previous is None else previous[None, :], q[:-1]])
    flips = np.cumprod(np.where(np.einsum("ij,ij->i", before, q) < 0, -1.0, 1.0))
    return q * flips[:, None]


def trajectory(keyframes: Keyframes, bc: str | None = None, frame: str = "body") -> Trajectory:
    """The trajectory a keyframe file asks for: a pose path when it has positions."""
    if keyframes.positions is not None:
        orientation, position = pose_path_with_scipy_positions(keyframes, bc)
        return Trajectory(orientation, position, frame)
    return Trajectory(rotation_spline(keyframes, bc), None, frame)


MAX_SAMPLES = 10**12
"""More samples than anyone can store: an error, not hours of writing."""


def check_sample_count(count: float, option: str) -> None:
    """A ``ValueError`` naming ``option`` if it asks for more than `MAX_SAMPLES` samples."""
    if not count <= MAX_SAMPLES:
        raise ValueError(f"{option} asks for {count:.3g} samples, more than {MAX_SAMPLES:.0e}")


def rate_count(start: float, end: float, rate: float) -> int:
    """Number of times ``start + k / rate`` not after ``end``."""
    check_sample_count((end - start) * rate + 1, f"--rate {rate!r}")
    k = math.floor((end - start) * rate)
    while start + (k + 1) / rate <= end:
        k += 1
    while k > 0 and start + k / rate > end:
        k -= 1
    return k + 1


def rate_times(start: float, end: float, rate: float) -> tuple[int, Iterator[np.ndarray]]:
    """Times ``start + k / rate`` up to ``end``, in chunks."""
    count = rate_count(start, end, rate)

    def chunks():
        for first in range(0, count, CHUNK):
            yield start + np.arange(first, min(first + CHUNK, count)) / rate

    return count, chunks()


def evenly_spaced_times(start: float, end: float, count: int) -> tuple[int, Iterator[np.ndarray]]:
    """``count >= 2`` evenly spaced times from ``start`` to ``end`` (both included), in chunks."""

    def chunks():
        for first in range(0, count, CHUNK):
            k = np.arange(first, min(first + CHUNK, count))
            t = k * ((end - start) / (count - 1)) + start  # as numpy.linspace
            if k[-1] == count - 1:
                t[-1] = end
            yield t

    return count, chunks()


def given_times(times: np.ndarray) -> tuple[int, Iterator[np.ndarray]]:
    """Times read from a file, in chunks, in their order."""
    return times.size, (times[first : first + CHUNK] for first in range(0, times.size, CHUNK))
