"""The GIL is released while a spline is built and evaluated: other Python threads keep running."""

import threading
import time

import numpy as np
import pytest
from conftest import random_keyframes

from riemcubic import RotationSpline


def longest_pause(call) -> tuple[float, float]:
    """Runs ``call`` on another thread while this one stamps the clock as fast as it can; returns
    the call's duration and the longest gap between consecutive stamps while it ran.

    A call that held the GIL would stop this thread for its whole duration: Python hands the GIL
    over every 5 ms, but only between bytecodes, never in the middle of an extension's call."""
    done = threading.Event()
    span = []

    def work():
        start = time.perf_counter()
        call()
        span.extend([start, time.perf_counter()])
        done.set()

    stamps = []
    worker = threading.Thread(target=work)
    worker.start()
    while not done.is_set():
        stamps.append(time.perf_counter())
    worker.join()
    start, end = span
    inside = np.array([s for s in stamps if start <= s <= end] or [start])
    gaps = np.diff(np.concatenate([[start], inside, [end]]))
    return end - start, gaps.max()


def long_call(rng, kind):
    """A call of about a tenth of a second here: a construction of 2e4 keyframes, or the
    angular velocities of such a spline at 2e6 times."""
    n = 20000
    times, rotations = random_keyframes(rng, n, 0.5)
    w = rng.normal(size=(n, 3)) * 0.3
    if kind == "natural":
        return lambda: RotationSpline(times, rotations)
    if kind == "hermite":
        return lambda: RotationSpline(times, rotations, w)
    spline = RotationSpline(times, rotations, w)
    t = np.sort(rng.uniform(times[0], times[-1], 2_000_000))
    return lambda: spline(t, 1)


@pytest.mark.parametrize("kind", ["natural", "hermite", "evaluation"])
def test_other_threads_run_during_a_long_call(rng, kind):
    # Held, the GIL would stop this thread for the whole call (checked: `sorted` of a long list,
    # which holds it, gives a pause of 96 % of its duration; `time.sleep`, which does not, 0.2 %).
    duration, pause = longest_pause(long_call(rng, kind))
    assert pause < 0.5 * duration, f"this thread stopped for {pause:.3f} s of a {duration:.3f} s call"
