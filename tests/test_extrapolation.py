"""Evaluation outside the knot span: the end intervals' cubics continued, NaN, wrapped or refused.

The continued curve is checked from outside: on one axis against scipy's ``CubicSpline``
continuing its end polynomials, on Euclidean space likewise, and on curved spaces against a
Hermite spline solved on the end interval stretched to the query time.
"""

import numpy as np
import pytest
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

from riemcubic import Euclidean, ManifoldSpline, PoseSpline, RotationSpline, Sphere

TIMES = np.array([0.0, 0.7, 1.5, 2.0, 3.2])
ROTATIONS = Rotation.from_rotvec([[0, 0, 0], [0.5, 0.2, 0], [0.4, 1.0, -0.3], [0, 1.2, 0.2], [-0.3, 0.8, 0.9]])
OUTSIDE = np.array([-2.0, -0.3, -1e-9, 3.2 + 1e-9, 3.9, 6.0])


@pytest.mark.parametrize("bc", ["natural", "clamped"])
def test_about_one_axis_the_continued_spline_is_scipys_cubic_spline_of_the_angle(bc):
    angles = np.array([0.0, 0.8, -0.4, 1.9, 2.5])
    ends = {"natural": {}, "clamped": {"end_angular_velocities": [[0, 0, 0.3], [0, 0, -1.0]]}}[bc]
    spline = RotationSpline(TIMES, Rotation.from_rotvec(np.outer(angles, [0, 0, 1])), bc=bc, **ends)
    peer = CubicSpline(TIMES, angles, bc_type="natural" if bc == "natural" else ((1, 0.3), (1, -1.0)))
    rate, acceleration = spline(OUTSIDE, 1), spline(OUTSIDE, 2)
    np.testing.assert_allclose(rate[:, 2], peer(OUTSIDE, 1), atol=1e-9)
    np.testing.assert_allclose(acceleration[:, 2], peer(OUTSIDE, 2), atol=1e-9)
    assert np.abs(rate[:, :2]).max() < 1e-12
    relative = Rotation.from_rotvec(np.outer(peer(OUTSIDE), [0, 0, 1])).inv() * spline(OUTSIDE)
    assert relative.magnitude().max() < 1e-9


def test_on_euclidean_space_the_continued_spline_is_scipys():
    rng = np.random.default_rng(5)
    points = rng.normal(size=(TIMES.size, 3))
    spline = ManifoldSpline(Euclidean(3), TIMES, points)
    peer = CubicSpline(TIMES, points, bc_type="natural")
    np.testing.assert_allclose(spline(OUTSIDE), peer(OUTSIDE), atol=1e-9)
    np.testing.assert_allclose(spline.velocity(OUTSIDE), peer(OUTSIDE, 1), atol=1e-9)
    np.testing.assert_allclose(spline.acceleration(OUTSIDE), peer(OUTSIDE, 2), atol=1e-9)


@pytest.mark.parametrize("end", [3.9, 5.0])
def test_the_continued_rotation_curve_is_the_cubic_through_its_own_end_values(end):
    """Beyond t_N it is the Riemannian cubic of the last interval: the Hermite piece on
    [t_{N-1}, end] with the continued curve's values at both ends reproduces it."""
    spline = RotationSpline(TIMES, ROTATIONS)
    ends = np.array([TIMES[-2], end])
    piece = RotationSpline(ends, spline(ends), spline(ends, 1))
    t = np.linspace(TIMES[-1], end, 9)
    assert (piece(t).inv() * spline(t)).magnitude().max() < 1e-9
    np.testing.assert_allclose(piece(t, 2), spline(t, 2), atol=1e-8)


SPHERE_POINTS = np.array([[1, 0, 0], [0, 1, 0], [0, 0.6, 0.8], [-0.6, 0, 0.8], [-0.8, -0.6, 0.0]])


def test_the_continued_sphere_curve_is_the_cubic_through_its_own_end_values():
    spline = ManifoldSpline(Sphere(2), TIMES, SPHERE_POINTS)
    # Not stretched much further: near 3 rad of arc the Hermite data have other cubics too.
    starts = np.array([-0.5, TIMES[1]])
    piece = ManifoldSpline(Sphere(2), starts, spline(starts), spline.velocity(starts))
    t = np.linspace(-0.5, 0.0, 9)
    np.testing.assert_allclose(piece(t), spline(t), atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(spline(t), axis=1), 1.0, atol=1e-12)


def test_beyond_a_natural_end_on_the_sphere_the_cubic_is_its_mirror_image():
    """With zero covariant acceleration at x0 the cubic's data (x0, -V, 0, -J) backwards are
    the half-turn about x0 of its data forwards, so x(t0 - s) is that half-turn of x(t0 + s)."""
    spline = ManifoldSpline(Sphere(2), TIMES, SPHERE_POINTS)
    x0 = SPHERE_POINTS[0]
    half_turn = 2 * np.outer(x0, x0) - np.eye(3)
    s = np.linspace(0, 0.7, 8)
    np.testing.assert_allclose(spline(-s), spline(s) @ half_turn.T, atol=1e-9)


@pytest.mark.parametrize("knot", [0, -1])
def test_the_curve_is_smooth_across_the_ends(knot):
    spline = RotationSpline(TIMES, ROTATIONS, bc="clamped", end_angular_velocities=[[1, 0, 0], [0, 2, 0]])
    t, h = TIMES[knot], 1e-6
    for order in (1, 2):
        below, at, above = spline([t - h, t, t + h], order)
        np.testing.assert_allclose(at, (below + above) / 2, atol=1e-9)
    below, at, above = spline.angular_jerk([t - h, t, t + h])
    np.testing.assert_allclose(below, above, atol=1e-4)


def test_extrapolate_false_gives_nan_rows_only_outside():
    spline = RotationSpline(TIMES, ROTATIONS, extrapolate=False)
    t = np.array([-0.5, 0.0, 1.1, 3.2, 3.3])
    inside = RotationSpline(TIMES, ROTATIONS)(t[1:4], 1)
    for rates in (spline(t, 1), spline.angular_acceleration(t, "spatial")):
        assert np.isnan(rates[[0, 4]]).all() and not np.isnan(rates[1:4]).any()
    np.testing.assert_array_equal(spline(t, 1)[1:4], inside)
    assert not np.isnan(spline(t, 1, extrapolate=True)).any()
    assert np.isnan(ManifoldSpline(Sphere(2), TIMES, SPHERE_POINTS, extrapolate=False)(t)[[0, 4]]).all()


def test_rotations_outside_the_span_without_extrapolation_are_an_error():
    """scipy's Rotation holds no NaN: rather than make up a rotation, order 0 refuses."""
    spline = RotationSpline(TIMES, ROTATIONS, extrapolate=False)
    with pytest.raises(ValueError, match=r"`t\[1\]` = 3.3 is outside the spline's span \[0\.0, 3\.2\]"):
        spline([1.0, 3.3])
    np.testing.assert_array_equal(spline([0.0, 3.2]).as_quat(), RotationSpline(TIMES, ROTATIONS)([0.0, 3.2]).as_quat())


def test_inside_the_span_extrapolation_changes_nothing():
    t = np.linspace(0, 3.2, 41)
    values = [RotationSpline(TIMES, ROTATIONS, extrapolate=e)(t).as_quat() for e in (True, False, "periodic", "raise")]
    for other in values[1:]:
        np.testing.assert_array_equal(other, values[0])


def test_periodic_splines_wrap_by_default():
    closed = Rotation.concatenate([ROTATIONS[:-1], ROTATIONS[:1]])
    spline = RotationSpline(TIMES, closed, bc="periodic")
    assert spline.extrapolate == "periodic"
    period = TIMES[-1] - TIMES[0]
    t = np.linspace(0.1, 3.1, 13)
    for shift in (-period, period, 7 * period):
        assert (spline(t).inv() * spline(t + shift)).magnitude().max() < 1e-9
        np.testing.assert_allclose(spline(t + shift, 2), spline(t, 2), atol=1e-8)
    # Across the wrap the periodic spline is C2.
    h = 1e-6
    np.testing.assert_allclose(spline(TIMES[-1] + h, 2), spline(TIMES[0] + h, 2), atol=1e-8)


def test_a_pose_extrapolates_both_parts():
    positions = np.arange(15.0).reshape(5, 3) ** 0.5
    pose = PoseSpline(TIMES, positions, ROTATIONS)
    p, r = pose([-0.5, 4.0])
    np.testing.assert_allclose(p, CubicSpline(TIMES, positions, bc_type="natural")([-0.5, 4.0]), atol=1e-9)
    assert (r.inv() * RotationSpline(TIMES, ROTATIONS)([-0.5, 4.0])).magnitude().max() < 1e-12
    pose = PoseSpline(TIMES, positions, ROTATIONS, extrapolate=False)
    assert np.isnan(pose.linear_velocity(4.0)).all() and np.isnan(pose.angular_velocity(4.0)).all()


def test_a_time_too_far_beyond_the_span_is_an_error_naming_it():
    spline = RotationSpline(TIMES, ROTATIONS)
    with pytest.raises(ValueError, match=r"`t\[1\]` = 1000000000000.0 is too far outside the spline's span"):
        spline([1.0, 1e12])


@pytest.mark.parametrize("value", [1, "yes", None.__class__, "nan", 0.5])
def test_bad_extrapolate_values_are_named(value):
    with pytest.raises(ValueError, match=r"`extrapolate` must be True, False, 'periodic' or 'raise'"):
        RotationSpline(TIMES, ROTATIONS, extrapolate=value)
    with pytest.raises(ValueError, match=r"`extrapolate` must be"):
        ManifoldSpline(Euclidean(1), TIMES, TIMES[:, None], extrapolate=value)
    with pytest.raises(ValueError, match=r"`extrapolate` must be"):
        RotationSpline(TIMES, ROTATIONS)(1.0, extrapolate=value)
