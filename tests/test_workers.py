"""Threads change nothing but the speed: results are bit-identical for every thread count."""

import numpy as np
import pytest
from conftest import random_keyframes

from riemcubic import RotationSpline


@pytest.mark.parametrize("angular_velocities", [False, True])
def test_results_do_not_depend_on_the_number_of_threads(rng, angular_velocities):
    times, rotations = random_keyframes(rng, 300, 1.0)
    w = rng.normal(size=(300, 3)) if angular_velocities else None
    splines = [RotationSpline(times, rotations, w, workers=n) for n in (1, 2, -1)]
    t = np.sort(rng.uniform(times[0], times[-1], 20000))  # long enough to be split into chunks
    reference = splines[0]
    for other in splines[1:]:
        assert np.array_equal(other(t).as_quat(), reference(t).as_quat())
        assert np.array_equal(other(t, 1), reference(t, 1))
        assert np.array_equal(other.angular_jerk(t, frame="spatial"), reference.angular_jerk(t, frame="spatial"))
        assert other.energy() == reference.energy()
        assert np.array_equal(other.knot_angular_velocities(), reference.knot_angular_velocities())


def test_unsorted_queries_give_the_same_values_as_sorted(rng):
    times, rotations = random_keyframes(rng, 50, 1.0)
    spline = RotationSpline(times, rotations, workers=2)
    t = rng.uniform(times[0], times[-1], 10000)
    order = np.argsort(t)
    assert np.array_equal(spline(t, 1)[order], spline(t[order], 1))
