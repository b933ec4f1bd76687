"""The peers (SQUAD, SLERP) against their defining properties, and the sample-only curve metrics."""

import numpy as np
import pytest
from conftest import random_keyframes
from scipy.integrate import quad
from scipy.spatial.transform import Rotation
from scipy.spatial.transform import RotationSpline as ScipyRotationSpline
from scipy.spatial.transform import Slerp

from riemcubic import RotationSpline
from riemcubic.comparison import compare
from riemcubic.curve_metrics import measure
from riemcubic.peers import Squad


def test_squad_meets_its_keyframes_whatever_the_quaternion_signs(rng):
    times, rotations = random_keyframes(rng, 7, 2.0)
    squad = Squad(times, rotations)
    assert np.max((squad(times).inv() * rotations).magnitude()) < 1e-14
    signs = np.where(rng.random(7) < 0.5, -1.0, 1.0)[:, None]
    flipped = Squad(times, Rotation.from_quat(rotations.as_quat() * signs))
    t = np.linspace(times[0], times[-1], 301)
    assert np.max((squad(t).inv() * flipped(t)).magnitude()) < 1e-13


def test_squad_about_one_axis_is_shoemakes_scalar_construction():
    """On one axis every slerp is linear in the angle: squad is the scalar formula of its definition."""
    times = np.array([0.0, 1.0, 2.5, 3.0, 4.5])
    angles = np.array([0.0, 0.8, 0.3, 1.9, 2.2])
    axis = np.array([1.0, 2.0, -2.0]) / 3.0
    squad = Squad(times, Rotation.from_rotvec(angles[:, None] * axis))
    controls = angles.copy()
    controls[1:-1] = angles[1:-1] - ((angles[2:] - angles[1:-1]) + (angles[:-2] - angles[1:-1])) / 4

    def lerp(a, b, u):
        return a + u * (b - a)

    t = np.linspace(0.0, 4.5, 451)
    i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, 3)
    u = (t - times[i]) / (times[i + 1] - times[i])
    expected = lerp(lerp(angles[i], angles[i + 1], u), lerp(controls[i], controls[i + 1], u), 2 * u * (1 - u))
    assert np.allclose(squad(t).as_rotvec() @ axis, expected, atol=1e-13)


def test_squad_is_c1_in_its_interval_parameter(rng):
    """Shoemake's control points make d/du continuous: w_left h_left = w_right h_right at every knot."""
    times, rotations = random_keyframes(rng, 8, 1.5)
    h = np.diff(times)
    squad = Squad(times, rotations)
    eps = 1e-6
    for k in range(1, 7):
        left = (squad(times[k] - eps).inv() * squad(times[k])).as_rotvec() / eps
        right = (squad(times[k]).inv() * squad(times[k] + eps)).as_rotvec() / eps
        assert np.allclose(left * h[k - 1], right * h[k], atol=1e-5)
        assert not np.allclose(left, right, atol=1e-3)  # non-uniform knots: w itself jumps


def test_slerp_turns_at_constant_body_rate_inside_each_interval(rng):
    times, rotations = random_keyframes(rng, 6, 2.5)
    m = measure(Slerp(times, rotations), times)
    chords = np.linalg.norm((rotations[:-1].inv() * rotations[1:]).as_rotvec(), axis=1) / np.diff(times)
    assert m.phi < 1e-12 and m.peak_acceleration < 1e-6
    speeds = m.speed.reshape(5, -1)
    assert np.allclose(speeds, chords[:, None], rtol=1e-9)
    # In the body frame w = r_k / h_k on interval k (r_k the chord's rotation vector), on both sides of a knot.
    rates = (rotations[:-1].inv() * rotations[1:]).as_rotvec() / np.diff(times)[:, None]
    assert np.allclose(m.knot_jumps, np.linalg.norm(np.diff(rates, axis=0), axis=1), atol=1e-8)


def test_metrics_recover_the_energy_of_a_rotation_about_one_axis():
    """theta(t) = t^3 about a fixed axis: w' = 6t, Phi over [0, 2] = 12 * 8 = 96, peak 12."""
    axis = np.array([0.0, 0.6, 0.8])
    times = np.array([0.0, 0.5, 2.0])
    m = measure(lambda t: Rotation.from_rotvec((np.asarray(t) ** 3)[:, None] * axis), times)
    assert m.phi == pytest.approx(96.0, rel=1e-12)
    assert m.peak_acceleration == pytest.approx(12.0, rel=1e-9)  # twice-differentiated samples: ~n^4 eps
    assert np.all(m.knot_jumps < 1e-10)


def test_metrics_agree_with_riemcubics_own_energy_and_scipys_order_2(rng):
    times, rotations = random_keyframes(rng, 6, 1.8)
    spline = RotationSpline(times, rotations)
    m = measure(spline, times)
    assert np.allclose(m.interval_phi, spline.interval_energies(), rtol=1e-9)
    scipy_spline = ScipyRotationSpline(times, rotations)
    for k in range(5):
        exact = quad(lambda t: np.sum(scipy_spline(t, 2) ** 2), times[k], times[k + 1], epsabs=0, epsrel=1e-12)[0]
        assert measure(scipy_spline, times).interval_phi[k] == pytest.approx(exact, rel=1e-9)


def test_natural_spline_has_the_least_phi_of_the_smooth_peers(rng):
    for _ in range(5):
        times, rotations = random_keyframes(rng, 6, 1.5)
        entries = {e.name: e for e in compare(RotationSpline(times, rotations), rotations)}
        ours = entries["riemcubic (natural)"]
        assert ours.smooth and entries["scipy RotationSpline"].smooth
        assert not entries["SLERP (piecewise)"].smooth
        for name in ("scipy RotationSpline", "SQUAD"):
            assert ours.metrics.phi <= entries[name].metrics.phi * (1 + 1e-9)
