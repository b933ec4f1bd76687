"""``tol=``: a spline built with it meets its knot conditions to ``tol``, measured from outside;
``tol=None`` is the default construction, bit for bit; bad values raise naming ``tol``."""

import math
import pickle
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import random_keyframes
from scipy.spatial.transform import Rotation
from spline_conditions import check_spline

from riemcubic import ManifoldSpline, PoseSpline, RotationSpline, Sphere

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import keyframe_kinds  # noqa: E402  (the benchmark's kinds of keyframes)

TOLERANCES = [1e-4, 1e-6, 1e-8]


def sphere_walk(rng, n):
    """``n`` points on the unit sphere, each about 0.5 rad from the one before."""
    points = [np.array([0.0, 0.0, 1.0])]
    for _ in range(n - 1):
        step = points[-1] + 0.5 * rng.normal(size=3)
        points.append(step / np.linalg.norm(step))
    return np.array(points)


def keyframes(rng, bc, n=30, max_angle=1.5):
    """Times and rotations for ``bc`` (the last rotation the first if periodic), and the arguments
    that select it."""
    times, rotations = random_keyframes(rng, n, max_angle)
    if bc == "periodic":
        rotations = Rotation.concatenate([rotations[:-1], rotations[:1]])
    kwargs = {"bc": bc}
    if bc == "clamped":
        kwargs["end_angular_velocities"] = rng.normal(size=(2, 3))
    return times, rotations, kwargs


@pytest.mark.parametrize("tol", TOLERANCES)
@pytest.mark.parametrize("bc", ["natural", "clamped", "periodic", "hermite"])
def test_rotation_spline_meets_its_conditions_to_tol(rng, bc, tol):
    times, rotations, kwargs = keyframes(rng, bc)
    if bc == "hermite":
        rates = rng.normal(size=(times.size, 3))
        spline = RotationSpline(times, rotations, rates, tol=tol)
        check_spline(spline, times, rotations, rates, bc="hermite", tolerance=tol)
    else:
        spline = RotationSpline(times, rotations, **kwargs, tol=tol)
        check_spline(spline, times, rotations, bc=bc, end_velocities=kwargs.get("end_angular_velocities"), tolerance=tol)


@pytest.mark.parametrize("tol", TOLERANCES)
@pytest.mark.parametrize("kind", [k for k in keyframe_kinds.KINDS if "large" not in k])
def test_benchmark_keyframes_meet_their_conditions_to_tol(kind, tol):
    # The kinds of keyframes the speed-up is measured on, natural and Hermite through scipy's rates.
    times, rotations = keyframe_kinds.KINDS[kind](200, np.random.default_rng(3))
    check_spline(RotationSpline(times, rotations, tol=tol), times, rotations, tolerance=tol)
    rates = RotationSpline(times, rotations).knot_angular_velocities()
    spline = RotationSpline(times, rotations, rates, tol=tol)
    check_spline(spline, times, rotations, rates, bc="hermite", tolerance=tol)


@pytest.mark.parametrize("tol", TOLERANCES)
def test_sphere_spline_meets_its_conditions_to_tol(rng, tol):
    sphere = Sphere(2)
    points = sphere_walk(rng, 8)
    times = np.cumsum(rng.uniform(0.5, 1.5, 8))
    spline = ManifoldSpline(sphere, times, points, tol=tol)
    left = np.nextafter(times[1:], -np.inf)
    assert np.abs(spline(times) - points).max() <= tol
    assert np.abs(spline(left) - points[1:]).max() <= tol
    scale = max(1.0, np.abs(spline.velocity(times)).max())
    for quantity in (spline.velocity, spline.acceleration):
        assert np.abs(quantity(left[:-1]) - quantity(times[1:-1])).max() <= tol * scale
    assert np.abs(spline.acceleration(times[[0, -1]])).max() <= tol * scale


@pytest.mark.parametrize("tol", TOLERANCES)
@pytest.mark.parametrize("bc", ["natural", "hermite"])
def test_pose_spline_meets_its_conditions_to_tol(rng, bc, tol):
    times, rotations = random_keyframes(rng, 12, 1.5)
    positions = rng.normal(size=(12, 3))
    if bc == "hermite":
        rates = rng.normal(size=(12, 3))
        pose = PoseSpline(times, positions, rotations, rng.normal(size=(12, 3)), rates, tol=tol)
        check_spline(pose.orientation_spline, times, rotations, rates, bc="hermite", tolerance=tol)
    else:
        pose = PoseSpline(times, positions, rotations, tol=tol)
        check_spline(pose.orientation_spline, times, rotations, tolerance=tol)
    assert np.abs(pose.transform(times).translation - positions).max() <= tol * max(1.0, np.abs(positions).max())


def builds(rng):
    """Constructions of each spline, natural and Hermite, as functions of ``tol``."""
    times, rotations = random_keyframes(rng, 20, 1.5)
    rates, positions = rng.normal(size=(20, 3)), rng.normal(size=(20, 3))
    points = sphere_walk(rng, 20)
    periodic = Rotation.concatenate([rotations[:-1], rotations[:1]])
    return {
        "natural": lambda **tol: RotationSpline(times, rotations, **tol),
        "periodic": lambda **tol: RotationSpline(times, periodic, bc="periodic", **tol),
        "hermite": lambda **tol: RotationSpline(times, rotations, rates, **tol),
        "sphere": lambda **tol: ManifoldSpline(Sphere(2), times, points, **tol),
        "pose": lambda **tol: PoseSpline(times, positions, rotations, **tol),
        "pose hermite": lambda **tol: PoseSpline(times, positions, rotations, rates, rates, **tol),
    }


def test_tol_none_is_the_default_construction_bit_for_bit(rng):
    for name, build in builds(rng).items():
        assert pickle.dumps(build(tol=None)) == pickle.dumps(build()), name


def test_a_loose_tol_changes_the_rotation_splines(rng):
    # tol reaches the solver: at 1e-4 the knot velocities differ from the default's, within tol.
    # Mild steps: hard keyframes are descended at the default accuracy whatever tol is.
    times, rotations = random_keyframes(rng, 20, 0.5)
    periodic = Rotation.concatenate([rotations[:-1], rotations[:1]])
    for build in (
        lambda **tol: RotationSpline(times, rotations, **tol),
        lambda **tol: RotationSpline(times, periodic, bc="periodic", **tol),
    ):
        loose, default = build(tol=1e-4).knot_angular_velocities(), build().knot_angular_velocities()
        assert 0 < np.abs(loose - default).max() <= 1e-4 * max(1.0, np.abs(default).max())


@pytest.mark.parametrize("name", ["natural", "hermite", "sphere", "pose"])
def test_a_spline_built_with_tol_pickles(rng, name):
    spline = builds(rng)[name](tol=1e-6)
    again = pickle.loads(pickle.dumps(spline))
    t = np.linspace(spline.times[0], spline.times[-1], 101)
    values = {"sphere": lambda s: s(t), "pose": lambda s: s.transform(t).as_matrix()}.get(name, lambda s: s(t).as_quat())
    np.testing.assert_array_equal(values(again), values(spline))


BAD = [0.0, -1e-6, 1e-10, 0.011, math.nan, math.inf, -math.inf, "1e-6", True, [1e-6]]


@pytest.mark.parametrize("tol", BAD, ids=repr)
@pytest.mark.parametrize("name", ["natural", "hermite", "sphere", "pose", "pose hermite"])
def test_bad_tol_raises_naming_tol(rng, name, tol):
    with pytest.raises(ValueError, match="`tol`"):
        builds(rng)[name](tol=tol)


def test_tol_does_not_apply_with_smoothing(rng):
    times, rotations = random_keyframes(rng, 10, 1.0)
    with pytest.raises(ValueError, match="`tol` does not apply with `smoothing`"):
        RotationSpline(times, rotations, smoothing=0.1, tol=1e-6)
