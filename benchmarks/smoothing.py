"""Construction time of the smoothing spline against the interpolating spline, same run.

N noisy keyframes sampled at 100 Hz from a smooth tumbling motion with 1e-3 rad noise; the
ratio of the best of ``REPEATS`` constructions of ``RotationSpline(t, q, smoothing=LAM)`` to
that of ``RotationSpline(t, q)``. Run: ``python benchmarks/smoothing.py``.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.spatial.transform import Rotation

from riemcubic import RotationSpline

LAM = 1e-5
REPEATS = 3


def keyframes(n: int):
    rng = np.random.default_rng(0)
    t = np.arange(n) * 0.01
    truth = np.stack([0.8 * t, np.sin(1.3 * t), 0.3 * np.cos(0.7 * t)], axis=1)
    return t, Rotation.from_rotvec(truth) * Rotation.from_rotvec(1e-3 * rng.normal(size=(n, 3)))


def best(build) -> float:
    times = []
    for _ in range(REPEATS):
        start = time.perf_counter()
        build()
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> None:
    print(f"{'N':>7} {'interpolate (s)':>16} {'smoothing (s)':>14} {'ratio':>6}")
    for n in (1000, 10000, 100000):
        t, q = keyframes(n)
        interpolate = best(lambda: RotationSpline(t, q))
        smooth = best(lambda: RotationSpline(t, q, smoothing=LAM))
        print(f"{n:>7} {interpolate:>16.4f} {smooth:>14.4f} {smooth / interpolate:>6.1f}")


if __name__ == "__main__":
    main()
