"""The reduced equation (4.2) on its own, and its link to the splines."""

import numpy as np
from conftest import random_keyframes
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from riemcubic import RotationSpline, integrate_reduced


def test_matches_an_independent_integration_forward_and_backward():
    w0, dw0, c = np.array([1.0, -2.0, 0.5]), np.array([3.0, 1.0, -2.0]), np.array([-4.0, 2.0, 6.0])

    def rhs(_, y):
        w, dw = y[:3], y[3:]
        return np.concatenate([dw, np.cross(dw, w) + c])

    t = np.array([-1.5, -0.2, 0.0, 0.4, 2.0])
    sol = integrate_reduced(w0, dw0, c, t)
    for direction in (-1.5, 2.0):
        ref = solve_ivp(rhs, (0, direction), np.concatenate([w0, dw0]), method="DOP853", rtol=1e-13, atol=1e-13,
                        dense_output=True)
        mask = (t / direction) >= 0
        np.testing.assert_allclose(sol.w[mask], ref.sol(t[mask])[:3].T, atol=1e-9)
        np.testing.assert_allclose(sol.dw[mask], ref.sol(t[mask])[3:].T, atol=1e-9)
    assert sol.rotations[2].magnitude() == 0.0


def test_invariants_along_a_solution():
    w0, dw0, c = np.array([2.0, -1.0, 3.0]), np.array([5.0, 4.0, -7.0]), np.array([-10.0, 20.0, 5.0])
    t = np.linspace(-1, 1, 41)
    sol = integrate_reduced(w0, dw0, c, t)
    ddw = np.cross(sol.dw, sol.w) + c
    np.testing.assert_allclose(np.linalg.norm(ddw, axis=1), np.linalg.norm(ddw[20]), rtol=1e-11)
    spatial = sol.rotations.apply(ddw)
    np.testing.assert_allclose(spatial, np.tile(spatial[20], (41, 1)), atol=1e-9)
    energy = 0.5 * np.sum(sol.dw**2, axis=1) - sol.w @ c
    np.testing.assert_allclose(energy, energy[20], rtol=1e-11)


def test_each_spline_interval_is_a_rotated_reduced_solution(rng):
    times, rotations = random_keyframes(rng, 5, 1.5)
    spline = RotationSpline(times, rotations)
    k = 2
    w0 = spline.angular_velocity(times[k])
    dw0 = spline.angular_acceleration(times[k])
    # c = w'' - w' x w, with w'' from the covariant jerk w'' + w x w' / 2.
    ddw = spline.angular_jerk(times[k]) - 0.5 * np.cross(w0, dw0)
    c = ddw - np.cross(dw0, w0)
    t = np.linspace(times[k], times[k + 1], 50)
    sol = integrate_reduced(w0, dw0, c, t - times[k])
    assert (spline(t).inv() * rotations[k] * sol.rotations).magnitude().max() < 1e-10
    np.testing.assert_allclose(spline.angular_velocity(t), sol.w, atol=1e-9)


def test_scalar_and_vector_queries_share_one_api(rng):
    times, rotations = random_keyframes(rng, 4, 1.0)
    spline = RotationSpline(times, rotations)
    assert spline(1.0).single
    assert len(spline([1.0, 1.1])) == 2
    assert spline(1.0, 1).shape == (3,)
    assert spline([1.0], 2).shape == (1, 3)
    assert spline.angular_jerk([1.0, 1.2], frame="spatial").shape == (2, 3)
    np.testing.assert_allclose(
        spline.angular_velocity(1.3, frame="spatial"), spline(1.3).apply(spline.angular_velocity(1.3)), atol=1e-15
    )
    assert isinstance(spline(1.0), Rotation)
