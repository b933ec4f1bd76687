"""Bad input raises ValueError naming the offending argument and index."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from riemcubic import RotationSpline, integrate_reduced

TIMES = np.array([0.0, 1.0, 2.0, 3.0])
ROTATIONS = Rotation.from_rotvec([[0, 0, 0], [0.3, 0, 0], [0.3, 0.4, 0], [0, 0.4, 0.2]])
W = np.zeros((4, 3))


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(times=[0.0], rotations=ROTATIONS[:1]), "at least 2 keyframes"),
        (dict(times=TIMES[:3]), r"`rotations` must hold 3 rotations"),
        (dict(times=[0.0, 1.0, np.nan, 3.0]), r"`times\[2\]` is not finite"),
        (dict(times=[0.0, 1.0, 1.0, 3.0]), r"times\[2\] = 1.0 <= times\[1\]"),
        (dict(times=[0.0, 2.0, 1.0, 3.0]), r"times\[2\] = 1.0 <= times\[1\]"),
        (dict(times=[0.0, 1e-300, 1.0, 2.0]), r"`times\[1\] - times\[0\]` = 1e-300 s: interval lengths must lie in \[1e-100, 1e100\]"),
        (dict(times=[0.0, 1.0, 2.0, 1e200]), r"`times\[3\] - times\[2\]` = 1e200 s"),
        (dict(times=[-1e308, 0.0, 1e308, 1.5e308]), r"`times\[1\] - times\[0\]` = 1e308 s"),
        (dict(times=np.zeros((2, 2))), "one-dimensional"),
        (dict(rotations=np.eye(3)), "must be a scipy"),
        (dict(angular_velocities=np.zeros((3, 3))), r"`angular_velocities` must have shape \(4, 3\)"),
        (dict(angular_velocities=np.zeros((4, 4))), r"`angular_velocities` must have shape \(4, 3\)"),
        (dict(angular_velocities=np.array([[0, 0, 0], [0, 0, 0], [0, np.inf, 0], [0, 0, 0.0]])),
         r"`angular_velocities\[2\]` is not finite"),
        (dict(frame="world"), "`frame` must be 'body' or 'spatial'"),
        (dict(angular_velocities=W, bc="natural"), "do not apply"),
        (dict(bc="free"), "`bc` must be one of"),
        (dict(bc="clamped"), "needs `end_angular_velocities"),
        (dict(bc="clamped", end_angular_velocities=[[0, 0, 0]]), r"`end_angular_velocities` must have shape \(2, 3\)"),
        (dict(bc="natural", end_angular_velocities=[[0, 0, 0], [0, 0, 0]]), "apply only to bc='clamped'"),
        (dict(bc="periodic"), r"periodic ends need rotations\[0\] == rotations\[-1\]"),
    ],
)
def test_bad_construction_names_the_argument(kwargs, message):
    args = dict(times=TIMES, rotations=ROTATIONS)
    args.update(kwargs)
    with pytest.raises(ValueError, match=message):
        RotationSpline(args.pop("times"), args.pop("rotations"), **args)


@pytest.mark.parametrize("hermite", [False, True])
def test_bad_query_times(hermite):
    spline = RotationSpline(TIMES, ROTATIONS, W if hermite else None, extrapolate="raise")
    with pytest.raises(ValueError, match=r"`t\[1\]` is not finite"):
        spline([0.5, np.nan])
    with pytest.raises(ValueError, match=r"`t\[2\]` = 3.5 is outside the spline's span \[0\.0, 3\.0\]"):
        spline.angular_velocity([0.5, 1.0, 3.5])
    with pytest.raises(ValueError, match=r"`t\[0\]` = -1"):
        spline(-1.0)
    with pytest.raises(ValueError, match="`order` must be 0, 1 or 2"):
        spline(0.5, 3)
    with pytest.raises(ValueError, match="`frame`"):
        spline.angular_acceleration(0.5, frame="inertial")


def test_bad_reduced_input():
    with pytest.raises(ValueError, match=r"`w0` must have shape \(3,\)"):
        integrate_reduced([0, 0], [0, 0, 0], [0, 0, 0], [1.0])
    with pytest.raises(ValueError, match="`c` is not finite"):
        integrate_reduced([0, 0, 0], [0, 0, 0], [0, np.nan, 0], [1.0])
    with pytest.raises(ValueError, match=r"`t\[1\]` is not finite"):
        integrate_reduced([0, 0, 0], [0, 0, 0], [0, 0, 0], [1.0, np.inf])


def test_zero_quaternion_is_named_by_the_core():
    from riemcubic._core import RotationSplineCore

    quats = ROTATIONS.as_quat()
    quats[2] = 0.0
    with pytest.raises(ValueError, match=r"`rotations\[2\]` is a zero quaternion"):
        RotationSplineCore.interpolate(TIMES, quats, "natural")
    quats[2] = np.nan
    with pytest.raises(ValueError, match=r"`rotations\[2\]` is not finite"):
        RotationSplineCore.hermite(TIMES, quats, W)


@pytest.mark.parametrize("workers", [0, -2, 1.5, True, "2"])
def test_bad_workers(workers):
    with pytest.raises(ValueError, match="`workers` must be a positive integer or -1"):
        RotationSpline(TIMES, ROTATIONS, workers=workers)
