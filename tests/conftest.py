import os
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

sys.path.insert(0, os.path.dirname(__file__))


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)


def random_keyframes(rng, n, max_angle, min_step=0.3, max_step=1.5):
    """n keyframes with non-uniform times and consecutive rotations up to max_angle apart."""
    times = np.concatenate([[0.0], np.cumsum(rng.uniform(min_step, max_step, n - 1))])
    axes = rng.normal(size=(n - 1, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    steps = Rotation.from_rotvec(axes * rng.uniform(0.0, max_angle, (n - 1, 1)))
    rotations = [Rotation.random(random_state=rng)]
    for step in steps:
        rotations.append(rotations[-1] * step)
    return times, Rotation.concatenate(rotations)


def angle_about_z(spline, times, knots, angles):
    """Unwrapped angle about z of the spline at ``times``, from the knot angles."""
    k = np.clip(np.searchsorted(knots, times, side="right") - 1, 0, len(knots) - 2)
    relative = Rotation.from_rotvec(np.outer(angles[k], [0, 0, 1])).inv() * spline(times)
    rotvec = relative.as_rotvec()
    assert np.abs(rotvec[:, :2]).max() < 1e-12
    return angles[k] + rotvec[:, 2]
