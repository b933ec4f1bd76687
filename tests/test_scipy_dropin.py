"""riemcubic's RotationSpline where a user swaps it in for scipy's: the same argument names and
attributes, and the same kinds of errors."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from scipy.spatial.transform import RotationSpline as ScipyRotationSpline

from riemcubic import PoseSpline, RotationSpline

TIMES = np.array([0.0, 1.0, 2.5, 3.0])
ROTATIONS = Rotation.from_rotvec([[0, 0, 0], [0.5, 0.2, 0], [0.4, 1.0, -0.3], [0, 1.2, 0.2]])


def test_call_takes_scipys_keywords():
    spline, peer = RotationSpline(TIMES, ROTATIONS), ScipyRotationSpline(TIMES, ROTATIONS)
    t = np.linspace(0, 3, 7)
    np.testing.assert_array_equal(spline(times=t, order=1), spline(t, 1))
    assert spline(times=t).as_quat().shape == peer(times=t).as_quat().shape
    assert spline(times=t, order=2).shape == peer(times=t, order=2).shape


def test_times_and_rotations_are_the_keyframes():
    spline = RotationSpline(TIMES, ROTATIONS)
    np.testing.assert_array_equal(spline.times, TIMES)
    np.testing.assert_array_equal(spline.rotations.as_quat(), ROTATIONS.as_quat())


def test_a_stack_of_rotations_of_two_dimensions_is_a_value_error():
    quats = np.tile(ROTATIONS[:2].as_quat(), (2, 1, 1))
    with pytest.raises(ValueError, match=r"one-dimensional stack of rotations, got shape \(2, 2\)"):
        RotationSpline([0.0, 1.0], Rotation.from_quat(quats))


@pytest.mark.parametrize("t", [-1e-300, 3.0 + 1e-12])
def test_a_time_outside_the_span_is_named_briefly(t):
    spline = RotationSpline(TIMES, ROTATIONS)
    with pytest.raises(ValueError, match=r"outside the spline's span \[0\.0, 3\.0\]") as error:
        spline(t)
    assert len(str(error.value)) < 100, str(error.value)


def test_a_poses_orientation_has_its_keyframe_rotations():
    positions = np.arange(12.0).reshape(4, 3) ** 0.5
    pose = PoseSpline(TIMES, positions, ROTATIONS)
    angles = (ROTATIONS.inv() * pose.orientation_spline.rotations).magnitude()
    assert angles.max() < 1e-12
