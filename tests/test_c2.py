"""C2 Riemannian cubic splines from keyframes alone: natural, clamped and periodic ends."""

import re

import numpy as np
import pytest
from conftest import angle_about_z, random_keyframes
from energies import phi
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation
from scipy.spatial.transform import RotationSpline as ScipyRotationSpline
from spline_conditions import check_spline
from stationarity import relative_first_variation

from riemcubic import RotationSpline, SolverError


def fixed_axis_keyframes(rng, n, periodic=False):
    times = np.cumsum(np.concatenate([[0.0], rng.uniform(0.2, 2.0, n - 1)]))
    angles = np.cumsum(rng.uniform(-2.0, 2.0, n))
    if periodic:
        angles[-1] = angles[0]
    return times, angles, Rotation.from_rotvec(np.outer(angles, [0, 0, 1]))


@pytest.mark.parametrize("bc", ["natural", "clamped", "periodic"])
def test_fixed_axis_angle_is_scipys_cubic_spline(rng, bc):
    knots, angles, rotations = fixed_axis_keyframes(rng, 9, periodic=bc == "periodic")
    if bc == "clamped":
        v0, vn = 0.7, -1.3
        reference = CubicSpline(knots, angles, bc_type=((1, v0), (1, vn)))
        spline = RotationSpline(knots, rotations, bc="clamped", end_angular_velocities=[[0, 0, v0], [0, 0, vn]])
    else:
        reference = CubicSpline(knots, angles, bc_type=bc)
        spline = RotationSpline(knots, rotations, bc=bc)
    t = np.linspace(knots[0], knots[-1], 3001)
    np.testing.assert_allclose(angle_about_z(spline, t, knots, angles), reference(t), rtol=0, atol=1e-10)
    np.testing.assert_allclose(spline(t, 1), np.outer(reference(t, 1), [0, 0, 1]), rtol=0, atol=1e-10)
    np.testing.assert_allclose(spline(t, 2), np.outer(reference(t, 2), [0, 0, 1]), rtol=0, atol=1e-9)


@pytest.mark.parametrize("bc", ["natural", "clamped", "periodic"])
def test_covariant_acceleration_is_continuous_at_every_knot(rng, bc):
    times, rotations = random_keyframes(rng, 15, 2.0)
    kwargs = {"bc": bc}
    if bc == "periodic":
        rotations = Rotation.concatenate([rotations[:-1], rotations[:1]])
    if bc == "clamped":
        kwargs["end_angular_velocities"] = rng.normal(size=(2, 3))
    spline = RotationSpline(times, rotations, **kwargs)
    assert (rotations.inv() * spline(times)).magnitude().max() < 1e-12
    right = spline.angular_acceleration(times[1:-1])
    # One ulp before the knot: the interval that ends there (its change over an ulp is ~1e-15).
    left = spline.angular_acceleration(np.nextafter(times[1:-1], -np.inf))
    np.testing.assert_allclose(left, right, rtol=0, atol=1e-9)
    np.testing.assert_allclose(
        spline.angular_velocity(np.nextafter(times[1:-1], -np.inf)), spline.angular_velocity(times[1:-1]), atol=1e-12
    )
    ends = spline.angular_acceleration(times[[0, -1]])
    if bc == "natural":
        np.testing.assert_allclose(ends, 0.0, atol=1e-9)
    if bc == "clamped":
        np.testing.assert_allclose(spline.angular_velocity(times[[0, -1]]), kwargs["end_angular_velocities"], atol=1e-10)
    if bc == "periodic":
        np.testing.assert_allclose(ends[0], ends[1], atol=1e-9)
        np.testing.assert_allclose(*spline.angular_velocity(times[[0, -1]]), atol=1e-10)


def test_natural_spline_is_stationary_on_every_interval(rng):
    times, rotations = random_keyframes(rng, 5, 2.0)
    spline = RotationSpline(times, rotations)
    for k in range(4):
        variation = relative_first_variation(spline, times[k], times[k + 1], rng)
        assert variation < 1e-5, f"interval {k}: relative first variation {variation:.2e}"


def test_natural_and_clamped_never_exceed_scipys_phi(rng):
    natural_ratios, clamped_ratios = [], []
    for _ in range(50):
        n = rng.integers(4, 12)
        times, rotations = random_keyframes(rng, n, np.radians(120))
        peer = ScipyRotationSpline(times, rotations)
        peer_phi = phi(lambda t: peer(t, 2), times)
        natural = RotationSpline(times, rotations)
        ends = peer(times[[0, -1]], 1)
        clamped = RotationSpline(times, rotations, bc="clamped", end_angular_velocities=ends)
        natural_ratios.append(natural.energy() / peer_phi)
        clamped_ratios.append(clamped.energy() / peer_phi)
    natural_ratios, clamped_ratios = np.array(natural_ratios), np.array(clamped_ratios)
    print("Phi(natural)/Phi(scipy) quartiles:", np.percentile(natural_ratios, [0, 25, 50, 75, 100]))
    print("Phi(clamped)/Phi(scipy) quartiles:", np.percentile(clamped_ratios, [0, 25, 50, 75, 100]))
    assert natural_ratios.max() <= 1.0
    assert clamped_ratios.max() <= 1.0


@pytest.mark.parametrize("bc", ["natural", "periodic"])
def test_hard_data_converges_or_names_the_knot(bc):
    """Consecutive keyframes up to 170 degrees apart: either every condition holds, or the
    SolverError names a knot or interval."""
    rng = np.random.default_rng(170)
    solved = 0
    for _ in range(8):
        times, rotations = random_keyframes(rng, 12, np.radians(170))
        if bc == "periodic":
            rotations = Rotation.concatenate([rotations[:-1], rotations[:1]])
        try:
            spline = RotationSpline(times, rotations, bc=bc)
        except SolverError as error:
            assert re.search(r"(knot|interval) \d+ .*residual", str(error)), error
            continue
        solved += 1
        assert (rotations.inv() * spline(times)).magnitude().max() < 1e-12
        left = np.nextafter(times[1:-1], -np.inf)
        scale = 1 + np.abs(spline.angular_acceleration(times[1:-1])).max()
        assert np.abs(spline.angular_acceleration(left) - spline.angular_acceleration(times[1:-1])).max() < 1e-9 * scale
        t = np.linspace(times[0], times[-1], 2000)
        assert np.all(np.isfinite(spline(t, 2)))
    print(f"{bc}: {solved} of 8 hard keyframe sets solved")


def large_random_steps(rng, n, degrees):
    """`n` keyframes 0.5 to 1.5 s apart, each a body-frame step of up to `degrees` about a
    random axis."""
    times = np.r_[0.0, np.cumsum(rng.uniform(0.5, 1.5, n - 1))]
    axes = rng.normal(size=(n - 1, 3))
    axes /= np.linalg.norm(axes, axis=1)[:, None]
    steps = Rotation.from_rotvec(axes * rng.uniform(0, np.radians(degrees), n - 1)[:, None])
    quats = [Rotation.identity()]
    for step in steps:
        quats.append(quats[-1] * step)
    return times, Rotation.concatenate(quats)


def test_long_hard_spline_converges_where_its_windows_do():
    """1000 keyframes with steps up to 170 degrees: the joint iteration on the whole stalls on a
    few hard intervals, yet every window of the spline solves; the whole must then solve too."""
    times, rotations = large_random_steps(np.random.default_rng(0), 1000, 170)
    spline = RotationSpline(times, rotations)
    check_spline(spline, times, rotations)


@pytest.mark.parametrize("bc", ["natural", "periodic"])
@pytest.mark.parametrize("c", [1e-6, 1e6])
def test_time_scaling_gives_the_same_curve(rng, bc, c):
    """Times scaled by c: the same rotations at the scaled times, knot velocities divided by c,
    and every condition met to the same relative accuracy (convergence is judged against each
    interval's own acceleration scale, not a floor of 1 rad/s^2)."""
    times, rotations = random_keyframes(rng, 8, 1.0)
    if bc == "periodic":
        rotations = Rotation.concatenate([rotations[:-1], rotations[:1]])
    base = RotationSpline(times, rotations, bc=bc)
    scaled = RotationSpline(times * c, rotations, bc=bc)
    w = base.knot_angular_velocities()
    assert np.abs(scaled.knot_angular_velocities() * c - w).max() < 1e-12 * np.abs(w).max()
    check_spline(scaled, times * c, rotations, bc=bc)
