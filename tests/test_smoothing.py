"""Smoothing splines, checked from outside the solver: scipy on R, stationarity of J from
samples, the limits lam -> 0 and lam -> infinity, bad input, pickling."""

from __future__ import annotations

import pickle
from unittest import mock

import numpy as np
import pytest
from scipy.interpolate import make_smoothing_spline
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

from riemcubic import Euclidean, Hyperbolic, ManifoldSpline, PoseSpline, RotationSpline, Sphere
from stationarity import phi_from_samples

RNG_SEED = 27


def noisy_rotations(n: int, noise: float, seed: int = RNG_SEED):
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 2.0, n)
    truth = np.stack([0.8 * t, np.sin(1.3 * t), 0.3 * t**2], axis=1)
    return t, Rotation.from_rotvec(truth) * Rotation.from_rotvec(noise * rng.normal(size=(n, 3)))


@pytest.mark.parametrize("weighted", [False, True])
def test_euclidean_is_scipys_make_smoothing_spline(weighted):
    rng = np.random.default_rng(RNG_SEED)
    t = np.linspace(0, 3, 40) + rng.uniform(-0.02, 0.02, 40)  # unequal, none tiny
    y = np.stack([np.sin(t), np.cos(2 * t), t**2 / 3], axis=1) + 0.1 * rng.normal(size=(40, 3))
    w = rng.uniform(0.2, 2.0, 40) if weighted else None
    lam = 0.01
    ours = ManifoldSpline(Euclidean(3), t, y, smoothing=lam, weights=w)
    s = np.linspace(t[0], t[-1], 301)
    theirs = np.stack([make_smoothing_spline(t, y[:, j], w=w, lam=lam)(s) for j in range(3)], axis=1)
    assert np.max(np.abs(ours(s) - theirs)) < 1e-10
    fitted = np.stack([make_smoothing_spline(t, y[:, j], w=w, lam=lam)(t) for j in range(3)], axis=1)
    assert np.allclose(ours.residuals(), np.linalg.norm(fitted - y, axis=1), rtol=1e-9, atol=1e-12)
    assert ours.smoothing == lam and ours.kind == "smoothing"


def test_negative_control_other_lam_differs_from_scipy():
    t = np.linspace(0, 3, 20)
    y = np.sin(t)[:, None] + 0.1 * np.cos(7 * t)[:, None]
    ours = ManifoldSpline(Euclidean(1), t, y, smoothing=0.02)
    theirs = make_smoothing_spline(t, y[:, 0], lam=0.01)
    assert np.max(np.abs(ours(t)[:, 0] - theirs(t))) > 1e-4


def _objective(matrices, dt, stride, targets, weights, lam):
    """J from samples: the data term at the knot samples (every ``stride``) plus lam Phi."""
    at = matrices[::stride]
    angles = Rotation.from_matrix(np.einsum("nji,njk->nik", at, targets)).magnitude()
    return float(np.sum(weights * angles**2) + lam * phi_from_samples(matrices, dt))


def _first_variation(spline, t, targets, weights, lam, eta, per_interval):
    """dJ/deps of ``x exp(eps eta)``: central differences with a Richardson step in eps and one
    between grids; also the size of the Phi part alone, the scale it is measured against."""

    def derivative(m):
        grid = np.linspace(t[0], t[-1], m * (t.size - 1) + 1)
        base = spline(grid).as_matrix()
        dt = grid[1] - grid[0]
        field = eta((grid - t[0]) / (t[-1] - t[0]))

        def j(eps, lam_data=1.0):
            moved = base @ Rotation.from_rotvec(eps * field).as_matrix()
            return _objective(moved, dt, m, targets, weights * lam_data, lam)

        def central(eps, **kw):
            return (j(eps, **kw) - j(-eps, **kw)) / (2 * eps)

        def richardson(**kw):
            return (4 * central(5e-4, **kw) - central(1e-3, **kw)) / 3

        return richardson(), richardson(lam_data=0.0)

    (a, pa), (b, pb) = derivative(per_interval), derivative(2 * per_interval)
    return (4 * b - a) / 3, abs((4 * pb - pa) / 3)


def _eta(seed):
    rng = np.random.default_rng(seed)
    c = rng.normal(size=(4, 3))
    k = np.arange(1, 5)[:, None]
    # Smooth, and nonzero at the ends and at every knot: the knot points move too.
    return lambda s: np.cos(np.pi * k * s[None, :]).T @ c + 0.5


@pytest.mark.parametrize("lam", [3e-3, 0.1])
def test_rotation_smoothing_is_stationary_along_variations_that_move_the_knots(lam):
    t, q = noisy_rotations(9, 0.1)
    spline = RotationSpline(t, q, smoothing=lam)
    targets = q.as_matrix()
    weights = np.ones(t.size)
    control = RotationSpline(t, q, smoothing=2 * lam)
    for seed in (1, 2):
        eta = _eta(seed)
        dj, scale = _first_variation(spline, t, targets, weights, lam, eta, 40)
        assert abs(dj) < 1e-5 * scale, (dj, scale)
        wrong, wrong_scale = _first_variation(control, t, targets, weights, lam, eta, 40)
        assert abs(wrong) > 1e-2 * wrong_scale


def test_small_lam_gives_the_interpolating_natural_spline():
    t, q = noisy_rotations(8, 0.1)
    natural = RotationSpline(t, q)
    s = np.linspace(t[0], t[-1], 101)
    gaps = []
    for lam in (1e-6, 1e-8):
        smooth = RotationSpline(t, q, smoothing=lam)
        gaps.append(np.max(np.linalg.norm(smooth.angular_velocity(s) - natural.angular_velocity(s), axis=1)))
    # The gap is of order lam: a hundredth for a hundredth of lam.
    assert 0.005 < gaps[1] / gaps[0] < 0.02, gaps


def _least_squares_geodesic(t, q):
    """The geodesic x0 exp((t - tm) xi) minimising sum angle^2, by a generic optimiser."""
    tm = t.mean()

    def cost(p):
        x = Rotation.from_rotvec(p[:3]) * Rotation.from_rotvec(np.outer(t - tm, p[3:]))
        return float(np.sum((x.inv() * q).magnitude() ** 2))

    start = np.concatenate([q[t.size // 2].as_rotvec(), np.zeros(3)])
    best = minimize(cost, start, method="BFGS", options={"gtol": 1e-12})
    return Rotation.from_rotvec(best.x[:3]), best.x[3:], tm


def test_large_lam_gives_the_least_squares_geodesic():
    t, q = noisy_rotations(10, 0.1)
    x0, xi, tm = _least_squares_geodesic(t, q)
    s = np.linspace(t[0], t[-1], 41)
    geodesic = x0 * Rotation.from_rotvec(np.outer(s - tm, xi))
    gaps = [np.max((RotationSpline(t, q, smoothing=lam)(s).inv() * geodesic).magnitude()) for lam in (1e2, 1e4)]
    assert gaps[1] < 1e-4 and gaps[1] < 0.03 * gaps[0]


def test_sphere_large_lam_gives_the_least_squares_great_circle():
    rng = np.random.default_rng(RNG_SEED)
    t = np.linspace(0, 1, 9)
    angle = 1.2 * t
    points = np.stack([np.cos(angle), np.sin(angle), 0.1 * rng.normal(size=9)], axis=1)
    points /= np.linalg.norm(points, axis=1, keepdims=True)

    def cost(p):
        x0 = p[:3] / np.linalg.norm(p[:3])
        v = p[3:] - (p[3:] @ x0) * x0
        speed = np.linalg.norm(v)
        arc = np.outer(np.cos(speed * (t - 0.5)), x0) + np.outer(np.sin(speed * (t - 0.5)) / speed, v)
        return float(np.sum(np.arccos(np.clip(np.sum(arc * points, axis=1), -1, 1)) ** 2))

    best = minimize(cost, [np.cos(0.6), np.sin(0.6), 0, -np.sin(0.6), np.cos(0.6), 0], method="BFGS")
    spline = ManifoldSpline(Sphere(2), t, points, smoothing=1e5)
    assert abs(np.sum(spline.residuals() ** 2) - best.fun) < 1e-4 * best.fun


def test_every_evaluation_and_pickling_work():
    t, q = noisy_rotations(12, 0.05)
    spline = RotationSpline(t, q, smoothing=0.01, weights=np.linspace(1, 2, 12))
    s = np.linspace(-0.1, 2.1, 7)
    for method in (spline.angular_velocity, spline.angular_acceleration, spline.angular_jerk):
        assert method(s).shape == (7, 3)
    assert spline(s).as_quat().shape == (7, 4)
    back = pickle.loads(pickle.dumps(spline))
    assert back.smoothing == 0.01 and np.array_equal(back.residuals(), spline.residuals())
    assert np.array_equal(back(s).as_quat(), spline(s).as_quat())
    # residuals from outside: the angle from the curve at each knot to its keyframe
    assert np.allclose(spline.residuals(), (spline(t).inv() * q).magnitude(), atol=1e-12)
    pose = PoseSpline(t, np.sin(t)[:, None] * [1, 2, 3], q, smoothing=0.01, length_scale=0.3)
    distances, angles = pose.residuals()
    assert np.allclose(angles, RotationSpline(t, q, smoothing=0.01).residuals(), atol=1e-13)
    expected = make_smoothing_spline(t, 2 * np.sin(t), lam=0.01)(t)
    assert np.allclose(pose.position_spline(t)[:, 1], expected, atol=1e-10)
    assert distances.shape == (12,) and pickle.loads(pickle.dumps(pose)).smoothing == 0.01
    sphere = ManifoldSpline(Sphere(2), t, Rotation.from_rotvec(q.as_rotvec() * 0.3).apply([0, 0, 1]), smoothing=0.1)
    assert pickle.loads(pickle.dumps(sphere)).residuals().shape == (12,)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"smoothing": -1.0}, "smoothing"),
        ({"smoothing": float("nan")}, "smoothing"),
        ({"smoothing": float("inf")}, "smoothing"),
        ({"smoothing": "often"}, "smoothing"),
        ({"smoothing": 1.0, "weights": [1.0] * 3}, "weights"),
        ({"smoothing": 1.0, "weights": [1.0, -1.0] + [1.0] * 4}, r"weights\[1\]"),
        ({"smoothing": 1.0, "weights": [1.0, np.nan] + [1.0] * 4}, r"weights\[1\]"),
        ({"smoothing": 1.0, "weights": [0.0] * 6}, "weights"),
        ({"weights": [1.0] * 6}, "weights"),
        ({"smoothing": 1.0, "bc": "periodic"}, "bc"),
    ],
)
def test_bad_input_names_the_argument(kwargs, match):
    t, q = noisy_rotations(6, 0.05)
    with pytest.raises(ValueError, match=match):
        RotationSpline(t, q, **kwargs)
    points = q.apply([0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match=match):
        ManifoldSpline(Sphere(2), t, points, **kwargs)


def _scipys_gcv_lam(t, y, w):
    """The lam scipy's make_smoothing_spline(lam=None) chooses (its GCV search, spied on)."""
    import scipy.interpolate._bsplines as bsplines

    search = bsplines._compute_optimal_gcv_parameter
    chosen = []
    with mock.patch.object(bsplines, "_compute_optimal_gcv_parameter", lambda *a: chosen.append(search(*a)) or chosen[-1]):
        make_smoothing_spline(t, y, w=w)
    return float(chosen[0])


@pytest.mark.parametrize("weighted", [False, True])
def test_gcv_chooses_scipys_lam_on_the_line_and_on_scaled_copies_in_r3(weighted):
    rng = np.random.default_rng(RNG_SEED)
    t = np.sort(rng.uniform(0, 3, 40))
    y = np.sin(2 * t) + 0.2 * rng.normal(size=40)
    w = rng.uniform(0.2, 2.0, 40) if weighted else None
    theirs = _scipys_gcv_lam(t, y, w)
    xatol = 1e-5  # minimize_scalar's bounded search tolerance, scipy's default
    line = ManifoldSpline(Euclidean(1), t, y[:, None], smoothing="gcv", weights=w)
    assert abs(line.smoothing - theirs) < xatol, (line.smoothing, theirs)
    # One lam for R^3: the coordinates' scores summed over a common tr(A) / (N d), whose
    # minimiser for copies of one signal at any scale is that signal's.
    space = ManifoldSpline(Euclidean(3), t, np.outer(y, [1.0, -2.0, 0.5]), smoothing="gcv", weights=w)
    assert abs(space.smoothing - theirs) < xatol, (space.smoothing, theirs)
    # Negative control: another signal chooses another lam.
    other = ManifoldSpline(Euclidean(1), t, (y + np.sin(9 * t))[:, None], smoothing="gcv", weights=w)
    assert abs(other.smoothing - theirs) > 100 * xatol


def test_gcv_on_so3_beats_interpolation_on_a_smooth_noisy_motion():
    n = 30
    t = np.linspace(0.0, 2.0, n)
    rng = np.random.default_rng(RNG_SEED)
    truth = lambda s: Rotation.from_rotvec(np.stack([0.8 * s, np.sin(1.3 * s), 0.3 * s**2], axis=1))
    q = truth(t) * Rotation.from_rotvec(0.05 * rng.normal(size=(n, 3)))
    spline = RotationSpline(t, q, smoothing="gcv")
    assert np.isfinite(spline.smoothing) and 0 < spline.smoothing < n
    s = np.linspace(t[0], t[-1], 801)
    error = lambda curve: np.sqrt(np.mean((curve(s).inv() * truth(s)).magnitude() ** 2))
    smoothed, interpolated = error(spline), error(RotationSpline(t, q))
    assert smoothed < 0.7 * interpolated, (smoothed, interpolated)
    assert spline.kind == "smoothing" and np.allclose(
        spline.residuals(), RotationSpline(t, q, smoothing=spline.smoothing).residuals(), atol=1e-12
    )


def test_gcv_finds_a_lam_that_solves_on_a_far_turning_motion():
    # A tumbling body sampled once a second for 20 s: at scipy's first trial lam, 0.38 N, the
    # spline does not solve (its curve would be near one geodesic through the tumbling), which
    # made smoothing="gcv" raise; the search now climbs from small lam and stays where it solves.
    from riemcubic.rigid_body_demo import GroundTruth

    t = np.arange(0.0, 20.5, 1.0)
    rng = np.random.default_rng(0)
    q = GroundTruth()(t) * Rotation.from_rotvec(0.01 * rng.normal(size=(t.size, 3)))
    spline = RotationSpline(t, q, smoothing="gcv")
    assert 0 < spline.smoothing < t.size and spline.kind == "smoothing"
    again = RotationSpline(t, q, smoothing=spline.smoothing)
    assert np.allclose(again.residuals(), spline.residuals(), rtol=0, atol=1e-12)


def test_gcv_names_the_situation_when_no_lam_solves():
    from riemcubic._core import SolverError
    from riemcubic._smoothing import fit

    tried = []

    def never(lam, influence):
        tried.append(lam)
        raise SolverError("did not converge at knot 3")

    with pytest.raises(SolverError, match="solves at none of the lam it tries.*knot 3"):
        fit(never, "gcv", 10, 3)
    assert tried == [pytest.approx(10 * 1e-9)]  # the smallest first, and nothing after it


def test_only_gcv_asks_for_the_influence_trace():
    from riemcubic._core import RotationSplineCore
    from riemcubic._smoothing import fit

    t, q = noisy_rotations(12, 0.05)
    quats = np.ascontiguousarray(q.as_quat())
    assert RotationSplineCore.smooth(t, quats, 1e-3, influence=False)[2] is None
    assert RotationSplineCore.smooth(t, quats, 1e-3)[2] > 0
    asked = []

    def build(lam, influence):
        asked.append(influence)
        return RotationSplineCore.smooth(t, quats, lam, influence=influence)

    fit(build, 1e-3, t.size, 3)
    assert asked == [False]
    fit(build, "gcv", t.size, 3)
    # Every lam the search scores asks for it; only a rebuild at the chosen lam does not.
    assert asked[1] and False not in asked[1:-1]


def test_pose_gcv_positions_are_scipys_smoothing_spline_at_the_lam_chosen():
    rng = np.random.default_rng(RNG_SEED)
    n = 30
    t = np.linspace(0.0, 3.0, n)
    p = np.stack([np.sin(t), np.cos(2 * t), t], axis=1) + 0.05 * rng.normal(size=(n, 3))
    still = Rotation.from_rotvec(np.tile([0.3, -0.2, 0.1], (n, 1)))
    pose = PoseSpline(t, p, still, smoothing="gcv")
    lam = pose.smoothing
    assert 0 < lam < n and pose.kind == "smoothing"
    s = np.linspace(t[0], t[-1], 201)
    theirs = [make_smoothing_spline(t, p[:, j], lam=lam) for j in range(3)]
    assert np.max(np.abs(pose.position_spline(s) - np.stack([f(s) for f in theirs], axis=1))) < 1e-9
    distances, angles = pose.residuals()
    fitted = np.stack([f(t) for f in theirs], axis=1)
    assert np.allclose(distances, np.linalg.norm(fitted - p, axis=1), rtol=1e-8, atol=1e-12)
    assert np.max(angles) < 1e-12
    assert np.max((pose.orientation_spline(s).inv() * still[0]).magnitude()) < 1e-12
    # The lam is chosen from the data: noisier positions choose a larger one.
    noisier = PoseSpline(t, p + 0.2 * rng.normal(size=(n, 3)), still, smoothing="gcv")
    assert noisier.smoothing > 2 * lam


def _hyperbolic_keyframes(n=9):
    """Noisy points on the hyperboloid x0^2 - x1^2 - x2^2 = 1 (Hyperbolic(2))."""
    rng = np.random.default_rng(RNG_SEED)
    t = np.linspace(0, 1, n)
    u = np.stack([1.2 * t, 0.4 * np.sin(2 * t)], axis=1) + 0.1 * rng.normal(size=(n, 2))
    return t, np.column_stack([np.sqrt(1 + np.sum(u**2, axis=1)), u])


def test_hyperbolic_small_lam_gives_the_interpolating_natural_spline():
    t, x = _hyperbolic_keyframes()
    natural = ManifoldSpline(Hyperbolic(2), t, x)
    s = np.linspace(t[0], t[-1], 101)
    gaps = [np.max(np.abs(ManifoldSpline(Hyperbolic(2), t, x, smoothing=lam)(s) - natural(s))) for lam in (1e-6, 1e-8)]
    # The gap is of order lam: a hundredth for a hundredth of lam.
    assert 0.005 < gaps[1] / gaps[0] < 0.02, gaps


def test_hyperbolic_large_lam_gives_the_least_squares_geodesic():
    t, x = _hyperbolic_keyframes()

    def minkowski(a, b):
        return -a[..., 0] * b[..., 0] + np.sum(a[..., 1:] * b[..., 1:], axis=-1)

    def cost(p):
        x0 = np.r_[np.sqrt(1 + p[:2] @ p[:2]), p[:2]]
        v = np.r_[0.0, p[2:]]
        v = v + minkowski(x0, v) * x0  # tangent at x0: <x0, v> = 0
        speed = np.sqrt(max(minkowski(v, v), 1e-300))
        line = np.outer(np.cosh(speed * (t - 0.5)), x0) + np.outer(np.sinh(speed * (t - 0.5)) / speed, v)
        return float(np.sum(np.arccosh(np.maximum(-minkowski(line, x), 1.0)) ** 2))

    best = minimize(cost, [0.6, 0.0, 1.2, 0.0], method="BFGS", options={"gtol": 1e-10})
    spline = ManifoldSpline(Hyperbolic(2), t, x, smoothing=1e5)
    assert abs(np.sum(spline.residuals() ** 2) - best.fun) < 1e-4 * best.fun
