"""Rigid-body pose splines: they decouple into a position cubic spline and an orientation spline."""

import numpy as np
import pytest
from conftest import random_keyframes
from scipy.interpolate import CubicHermiteSpline, CubicSpline
from scipy.spatial.transform import Rotation, RigidTransform

from riemcubic import PoseSpline, RotationSpline


def position_phi(reference, times):
    """integral |p''|^2 dt of a scipy cubic spline (3-node Gauss-Legendre, exact)."""
    nodes, weights = np.polynomial.legendre.leggauss(3)
    h = np.diff(times)
    s = times[:-1, None] + h[:, None] * (nodes + 1) / 2
    return float(np.sum(weights[None, :, None] * reference(s, 2) ** 2 * h[:, None, None] / 2))


@pytest.mark.parametrize("bc", ["natural", "clamped", "periodic", "hermite"])
def test_pose_spline_is_the_position_spline_and_the_rotation_spline(rng, bc):
    times, rotations = random_keyframes(rng, 7, 1.5)
    positions = rng.normal(size=(7, 3)) * 2
    length_scale = 0.7
    kwargs, bc_type = {}, bc
    if bc == "periodic":
        positions[-1] = positions[0]
        rotations = Rotation.concatenate([rotations[:-1], rotations[:1]])
    if bc == "clamped":
        v, w = rng.normal(size=(2, 3)), rng.normal(size=(2, 3))
        kwargs = dict(bc=bc, end_linear_velocities=v, end_angular_velocities=w)
        bc_type = ((1, v[0]), (1, v[1]))
        orientation = RotationSpline(times, rotations, bc=bc, end_angular_velocities=w)
    elif bc == "hermite":
        v, w = rng.normal(size=(7, 3)), rng.normal(size=(7, 3))
        kwargs = dict(linear_velocities=v, angular_velocities=w)
        orientation = RotationSpline(times, rotations, w)
    else:
        kwargs = dict(bc=bc)
        orientation = RotationSpline(times, rotations, bc=bc)
    position = CubicHermiteSpline(times, positions, v) if bc == "hermite" else CubicSpline(times, positions, bc_type=bc_type)
    spline = PoseSpline(times, positions, rotations, length_scale=length_scale, **kwargs)
    t = np.linspace(times[0], times[-1], 777)
    p, r = spline(t)
    np.testing.assert_allclose(p, position(t), rtol=0, atol=1e-10)
    np.testing.assert_allclose(spline.linear_velocity(t), position(t, 1), rtol=0, atol=1e-10)
    np.testing.assert_allclose(spline.linear_acceleration(t), position(t, 2), rtol=0, atol=1e-10)
    assert (r.inv() * orientation(t)).magnitude().max() < 1e-12
    np.testing.assert_allclose(spline.angular_velocity(t), orientation.angular_velocity(t), atol=1e-12)
    # Phi = Phi_rotation + Phi_position / L^2, the position part from scipy's spline.
    expected = orientation.energy() + position_phi(position, times) / length_scale**2
    assert spline.energy() == pytest.approx(expected, rel=1e-10)
    assert spline.interval_energies().sum() == pytest.approx(expected, rel=1e-10)


def test_length_scale_weighs_the_energy_but_not_the_curve(rng):
    times, rotations = random_keyframes(rng, 5, 1.0)
    positions = rng.normal(size=(5, 3))
    a = PoseSpline(times, positions, rotations, length_scale=1.0)
    b = PoseSpline(times, positions, rotations, length_scale=3.0)
    t = np.linspace(times[0], times[-1], 101)
    np.testing.assert_array_equal(a(t)[0], b(t)[0])
    rotation_part = a.orientation_spline.energy()
    position_part = a.energy() - rotation_part
    assert position_part > 0
    assert b.energy() == pytest.approx(rotation_part + position_part / 9, rel=1e-12)
    assert b.length_scale == 3.0


def test_rigid_transforms_in_and_out(rng):
    times, rotations = random_keyframes(rng, 4, 1.0)
    positions = rng.normal(size=(4, 3))
    transforms = RigidTransform.from_components(positions, rotations)
    a = PoseSpline(times, transforms)
    # The same keyframes as components (a rotation's round trip through RigidTransform moves it
    # by up to a few 1e-16 rad, which the solve may amplify a few times).
    b = PoseSpline(times, transforms.translation, transforms.rotation)
    t = np.linspace(times[0], times[-1], 50)
    out = a.transform(t)
    assert isinstance(out, RigidTransform)
    np.testing.assert_array_equal(out.translation, b(t)[0])
    assert (out.rotation.inv() * b(t)[1]).magnitude().max() < 1e-15
    np.testing.assert_allclose(a.transform(times).translation, positions, atol=1e-12)


TIMES = np.array([0.0, 1.0, 2.0])
POSITIONS = np.zeros((3, 3))
ROTATIONS = Rotation.from_rotvec([[0, 0, 0], [0.3, 0, 0], [0.3, 0.4, 0]])


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(length_scale=0.0), "`length_scale` must be positive"),
        (dict(length_scale=np.inf), "`length_scale` must be positive"),
        (dict(positions=np.zeros((2, 3))), r"`positions` must have shape \(3, 3\)"),
        (dict(positions=[[0, 0, 0], [0, np.nan, 0], [0, 0, 0]]), r"`positions\[1\]` is not finite"),
        (dict(linear_velocities=np.zeros((3, 3))), "both `linear_velocities` and `angular_velocities`"),
        (dict(bc="clamped"), "needs `end_linear_velocities`"),
        (dict(bc="free"), "`bc` must be one of"),
        (dict(bc="periodic"), r"periodic ends need rotations\[0\] == rotations\[-1\]"),
        (dict(positions=RigidTransform.identity(3)), "`rotations` must be None"),
    ],
)
def test_bad_pose_input_names_the_argument(kwargs, message):
    args = dict(times=TIMES, positions=POSITIONS, rotations=ROTATIONS)
    args.update(kwargs)
    with pytest.raises(ValueError, match=message):
        PoseSpline(**args)
