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
