"""The paper's problem: Hermite Riemannian cubics on SO(3) (rotations and velocities given)."""

import numpy as np
import pytest
from conftest import angle_about_z, random_keyframes
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicHermiteSpline
from scipy.spatial.transform import Rotation
from stationarity import relative_first_variation

from riemcubic import RotationSpline, integrate_reduced


def test_fixed_axis_angle_is_the_scalar_hermite_cubic(rng):
    knots = np.cumsum(np.concatenate([[0.0], rng.uniform(0.2, 2.0, 7)]))
    angles = np.cumsum(rng.uniform(-2.5, 2.5, 8))
    rates = rng.uniform(-2.0, 2.0, 8)
    spline = RotationSpline(knots, Rotation.from_rotvec(np.outer(angles, [0, 0, 1])), np.outer(rates, [0, 0, 1]))
    t = np.linspace(knots[0], knots[-1], 2001)
    reference = CubicHermiteSpline(knots, angles, rates)
    np.testing.assert_allclose(angle_about_z(spline, t, knots, angles), reference(t), rtol=0, atol=1e-10)
    np.testing.assert_allclose(spline(t, 1)[:, 2], reference(t, 1), rtol=0, atol=1e-10)
    np.testing.assert_allclose(spline(t, 2)[:, 2], reference(t, 2), rtol=0, atol=1e-9)
    # Phi is the integral of the squared second derivative of the scalar cubic (Gauss-Legendre,
    # exact for the quadratic integrand on each interval).
    nodes, weights = np.polynomial.legendre.leggauss(3)
    h = np.diff(knots)
    s = knots[:-1, None] + h[:, None] * (nodes + 1) / 2
    phi = np.sum(weights * reference(s, 2) ** 2 * h[:, None] / 2, axis=1)
    np.testing.assert_allclose(spline.interval_energies(), phi, rtol=1e-11)


def test_constant_body_velocity_gives_the_geodesic():
    w = np.array([0.7, -1.1, 0.4])
    knots = np.array([0.0, 0.5, 1.7, 2.0, 3.5])
    start = Rotation.from_rotvec([0.3, 0.2, -1.0])
    rotations = start * Rotation.from_rotvec(np.outer(knots, w))
    spline = RotationSpline(knots, rotations, np.tile(w, (5, 1)))
    assert abs(spline.energy()) < 1e-12
    t = np.linspace(0, 3.5, 301)
    geodesic = start * Rotation.from_rotvec(np.outer(t, w))
    assert (geodesic.inv() * spline(t)).magnitude().max() < 1e-12
    np.testing.assert_allclose(spline.angular_velocity(t), np.tile(w, (301, 1)), atol=1e-12)


def test_interpolates_rotations_and_velocities_from_both_sides(rng):
    times, rotations = random_keyframes(rng, 12, 2.0)
    w = rng.normal(size=(12, 3)) * 1.5
    spline = RotationSpline(times, rotations, w)
    left = np.nextafter(times[1:], -np.inf)
    # Right-hand values at every knot but the last, left-hand values at every knot but the first.
    assert (rotations[:-1].inv() * spline(times[:-1])).magnitude().max() < 1e-12
    assert (rotations[1:].inv() * spline(left)).magnitude().max() < 1e-12
    assert (rotations[-1].inv() * spline(times[-1])).magnitude() < 1e-12
    np.testing.assert_allclose(spline(times[:-1], 1), w[:-1], rtol=0, atol=1e-10)
    np.testing.assert_allclose(spline(left, 1), w[1:], rtol=0, atol=1e-10)


def test_knot_spacing_from_1e_minus_3_to_1e3_in_one_spline(rng):
    steps = np.array([1e-3, 1.0, 1e3, 1e-2, 100.0, 1e-3])
    times = np.concatenate([[0.0], np.cumsum(steps)])
    rotations = Rotation.random(7, random_state=rng)
    # Velocities of modest |w| h on both neighbouring intervals.
    reach = np.maximum(np.concatenate([[steps[0]], steps]), np.concatenate([steps, [steps[-1]]]))
    w = rng.normal(size=(7, 3)) / reach[:, None]
    spline = RotationSpline(times, rotations, w)
    assert (rotations[:-1].inv() * spline(times[:-1])).magnitude().max() < 1e-12
    # Left limits: one ulp before each knot, corrected to first order for that ulp (at |w| ~ 1e3
    # rad/s an ulp of t ~ 1e3 s is a rotation of 2e-10 rad).
    left = np.nextafter(times[1:], -np.inf)
    gap = (times[1:] - left)[:, None]
    back = rotations[1:] * Rotation.from_rotvec(-gap * spline(left, 1))
    assert (back.inv() * spline(left)).magnitude().max() < 1e-12
    scale = np.maximum(np.abs(w).max(axis=1, keepdims=True), 1.0)
    assert (np.abs(spline(times[:-1], 1) - w[:-1]) / scale[:-1]).max() < 1e-10
    left_velocity = spline(left, 1) + gap * spline(left, 2)
    assert (np.abs(left_velocity - w[1:]) / scale[1:]).max() < 1e-10


def test_quaternion_sign_does_not_change_the_curve(rng):
    times, rotations = random_keyframes(rng, 8, 2.5)
    w = rng.normal(size=(8, 3))
    # Rotation.from_quat keeps the sign it is given, so every other keyframe reaches the core as -q.
    signs = np.where(np.arange(8) % 2 == 0, -1.0, 1.0)[:, None]
    flipped = Rotation.from_quat(rotations.as_quat() * signs)
    a = RotationSpline(times, rotations, w)
    b = RotationSpline(times, flipped, w)
    t = np.linspace(times[0], times[-1], 500)
    assert (a(t).inv() * b(t)).magnitude().max() < 1e-13
    assert a.energy() == pytest.approx(b.energy(), rel=1e-13)


def test_hermite_spline_is_stationary_chart_free(rng):
    times, rotations = random_keyframes(rng, 4, 2.0)
    w = rng.normal(size=(4, 3))
    spline = RotationSpline(times, rotations, w)
    for k in range(3):
        variation = relative_first_variation(spline, times[k], times[k + 1], rng)
        assert variation < 1e-5, f"interval {k}: relative first variation {variation:.2e}"


def misread_curve(w0, dw0, c, duration):
    """The negative control: (4.2) read in the spatial frame, x' = hat(w) x."""

    def rhs(_, y):
        w, dw = y[4:7], y[7:10]
        v, s = y[:3], y[3]
        # The quaternion (v, s) moves as (0, w) (s, v) / 2 = (-w.v, s w + w x v) / 2.
        dq = 0.5 * np.concatenate([s * w + np.cross(w, v), [-w @ v]])
        return np.concatenate([dq, dw, np.cross(dw, w) + c])

    y0 = np.concatenate([[0, 0, 0, 1.0], w0, dw0])
    sol = solve_ivp(rhs, (0.0, duration), y0, method="DOP853", rtol=1e-13, atol=1e-13, dense_output=True)
    return lambda t: Rotation.from_quat(sol.sol(t)[:4].T)


def test_spatial_frame_misreading_is_not_stationary(rng):
    """The same check must fail on (4.2) read in the spatial frame: it has teeth."""
    w0, dw0, c = np.array([1.0, -0.5, 0.8]), np.array([0.7, 1.2, -0.4]), np.array([-1.5, 0.6, 2.0])
    wrong = relative_first_variation(misread_curve(w0, dw0, c, 1.0), 0.0, 1.0, rng)
    assert wrong > 1e-2
    right = relative_first_variation(lambda t: integrate_reduced(w0, dw0, c, t).rotations, 0.0, 1.0, rng)
    assert right < 1e-5
