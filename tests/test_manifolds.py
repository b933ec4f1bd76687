"""Riemannian cubic splines on spheres, hyperbolic space and Euclidean space."""

import numpy as np
import pytest
from embedded_stationarity import exp, hermite_envelope, inner, knot_envelope, project, relative_first_variation
from scipy.interpolate import CubicHermiteSpline, CubicSpline
from scipy.spatial.transform import Rotation

from riemcubic import Euclidean, Hyperbolic, ManifoldSpline, RotationSpline, Sphere

SPACES = {"S2": Sphere(2), "S3": Sphere(3), "H2": Hyperbolic(2)}


def kind_of(manifold):
    return type(manifold).__name__.lower()


def random_points(rng, manifold, n, step=0.9):
    """n points, consecutive ones about ``step`` apart (a random walk by geodesic steps)."""
    kind, m = kind_of(manifold), manifold.ambient_dimension
    x = np.zeros((1, m))
    x[0, 0] = 1.0
    points = [x]
    for _ in range(n - 1):
        v = project(kind, points[-1], rng.normal(size=(1, m)))
        v *= step * rng.uniform(0.5, 1.0) / np.sqrt(inner(kind, v, v))[:, None]
        points.append(exp(kind, points[-1], v))
    return np.concatenate(points)


def random_tangents(rng, manifold, points, size=1.0):
    return project(kind_of(manifold), points, rng.normal(size=points.shape) * size)


def random_times(rng, n):
    return np.concatenate([[0.0], np.cumsum(rng.uniform(0.5, 1.5, n - 1))])


def projected_hermite_cubic(manifold, times, points, velocities):
    """The negative control: the ambient Hermite cubic pushed radially back onto the manifold.

    It meets the points and velocities at the knots (the radial projection fixes the manifold
    and its tangent spaces to first order) but is not a Riemannian cubic.
    """
    ambient = CubicHermiteSpline(times, points, velocities)
    kind = kind_of(manifold)

    def curve(t):
        x = ambient(t)
        if kind == "sphere":
            return x / np.linalg.norm(x, axis=1, keepdims=True)
        return x / np.sqrt(-inner(kind, x, x))[:, None]

    return curve


@pytest.mark.parametrize("name", SPACES)
def test_hermite_spline_is_stationary_chart_free(rng, name):
    manifold = SPACES[name]
    kind = kind_of(manifold)
    times = random_times(rng, 4)
    points = random_points(rng, manifold, 4)
    velocities = random_tangents(rng, manifold, points)
    spline = ManifoldSpline(manifold, times, points, velocities)
    wrong = projected_hermite_cubic(manifold, times, points, velocities)
    for k in range(3):
        right = relative_first_variation(kind, spline, times[k], times[k + 1], rng)
        assert right < 1e-5, f"interval {k}: relative first variation {right:.2e}"
        control = relative_first_variation(kind, wrong, times[k], times[k + 1], rng)
        assert control > 1e-2, f"interval {k}: the negative control gave {control:.2e}"


@pytest.mark.parametrize("name", SPACES)
def test_natural_spline_is_stationary_among_curves_through_the_points(rng, name):
    """Variations that fix only the points (velocities free, ends too): zero first variation.

    The negative control is the Hermite spline through the same points with slightly wrong knot
    velocities: a Riemannian cubic on every interval, but not C2 or not natural.
    """
    manifold = SPACES[name]
    kind = kind_of(manifold)
    times = random_times(rng, 5)
    points = random_points(rng, manifold, 5)
    spline = ManifoldSpline(manifold, times, points)
    envelope = knot_envelope(times)
    right = relative_first_variation(kind, spline, times[0], times[-1], rng, envelope=envelope, samples=4001)
    assert right < 1e-5, f"relative first variation {right:.2e}"
    off = spline.knot_velocities() + random_tangents(rng, manifold, points, 0.1)
    wrong = ManifoldSpline(manifold, times, points, off)
    control = relative_first_variation(kind, wrong, times[0], times[-1], rng, envelope=envelope, samples=4001)
    assert control > 1e-2, f"the negative control gave {control:.2e}"


def great_circle(theta, a, b):
    return np.cos(theta)[:, None] * a + np.sin(theta)[:, None] * b


@pytest.mark.parametrize("bc", ["natural", "clamped", "periodic"])
def test_great_circle_angle_is_the_scalar_cubic_spline(rng, bc):
    a, b = np.linalg.qr(rng.normal(size=(3, 2)))[0].T
    times = random_times(rng, 7)
    theta = np.cumsum(rng.uniform(-1.5, 1.5, 7))
    kwargs, bc_type = {}, bc
    if bc == "clamped":
        rates = rng.uniform(-1.0, 1.0, 2)
        tangent = -np.sin(theta[[0, -1]])[:, None] * a + np.cos(theta[[0, -1]])[:, None] * b
        kwargs = dict(end_velocities=rates[:, None] * tangent)
        bc_type = ((1, rates[0]), (1, rates[1]))
    if bc == "periodic":
        theta[-1] = theta[0]
    points = great_circle(theta, a, b)
    if bc == "periodic":
        points[-1] = points[0]
    spline = ManifoldSpline(Sphere(2), times, points, bc=bc, **kwargs)
    t = np.linspace(times[0], times[-1], 4001)
    x = spline(t)
    normal = np.cross(a, b)
    assert np.abs(x @ normal).max() < 1e-12
    angle = theta[0] + np.unwrap(np.arctan2(x @ b, x @ a) - theta[0])
    reference = CubicSpline(times, theta, bc_type=bc_type)
    np.testing.assert_allclose(angle, reference(t), rtol=0, atol=1e-10)
    speed = np.einsum("ij,ij->i", spline.velocity(t), great_circle(reference(t) + np.pi / 2, a, b))
    np.testing.assert_allclose(speed, reference(t, 1), rtol=0, atol=1e-10)


def test_euclidean_hermite_spline_is_scipys_cubic_hermite_spline(rng):
    times = random_times(rng, 8)
    points, velocities = rng.normal(size=(8, 4)), rng.normal(size=(8, 4))
    spline = ManifoldSpline(Euclidean(4), times, points, velocities)
    reference = CubicHermiteSpline(times, points, velocities)
    t = np.linspace(times[0], times[-1], 1001)
    np.testing.assert_allclose(spline(t), reference(t), rtol=0, atol=1e-10)
    np.testing.assert_allclose(spline.velocity(t), reference(t, 1), rtol=0, atol=1e-10)
    np.testing.assert_allclose(spline.acceleration(t), reference(t, 2), rtol=0, atol=1e-10)


@pytest.mark.parametrize("bc", ["natural", "clamped", "periodic"])
def test_euclidean_spline_is_scipys_cubic_spline(rng, bc):
    times = random_times(rng, 9)
    points = rng.normal(size=(9, 3)) * 3
    kwargs, bc_type = {}, bc
    if bc == "clamped":
        ends = rng.normal(size=(2, 3))
        kwargs, bc_type = dict(end_velocities=ends), ((1, ends[0]), (1, ends[1]))
    if bc == "periodic":
        points[-1] = points[0]
    spline = ManifoldSpline(Euclidean(3), times, points, bc=bc, **kwargs)
    reference = CubicSpline(times, points, bc_type=bc_type)
    t = np.linspace(times[0], times[-1], 1001)
    np.testing.assert_allclose(spline(t), reference(t), rtol=0, atol=1e-10)
    np.testing.assert_allclose(spline.velocity(t), reference(t, 1), rtol=0, atol=1e-10)
    np.testing.assert_allclose(spline.acceleration(t), reference(t, 2), rtol=0, atol=1e-10)
    # Phi: Gauss-Legendre with 3 nodes is exact for the squared second derivative.
    nodes, weights = np.polynomial.legendre.leggauss(3)
    h = np.diff(times)
    s = times[:-1, None] + h[:, None] * (nodes + 1) / 2
    phi = np.sum(weights[None, :, None] * reference(s, 2) ** 2 * h[:, None, None] / 2)
    assert spline.energy() == pytest.approx(phi, rel=1e-11)


def quaternion_product(p, q):
    """Row-wise product of quaternions stored (x, y, z, w), as scipy does."""
    pv, pw, qv, qw = p[:, :3], p[:, 3:], q[:, :3], q[:, 3:]
    vector = pw * qv + qw * pv + np.cross(pv, qv)
    scalar = pw * qw - np.sum(pv * qv, axis=1, keepdims=True)
    return np.concatenate([vector, scalar], axis=1)


def body_velocity(q, dq):
    """w with dq = q (w, 0) / 2: w = 2 Im(conj(q) dq)."""
    conj = q * np.array([-1, -1, -1, 1.0])
    return 2 * quaternion_product(conj, dq)[:, :3]


def consistent_quaternions(rotations):
    q = rotations.as_quat()
    for k in range(1, len(q)):
        if q[k] @ q[k - 1] < 0:
            q[k] = -q[k]
    return q


@pytest.mark.parametrize("hermite", [True, False])
def test_unit_quaternion_cubics_are_the_so3_cubics(rng, hermite):
    """S^3 with the round metric is SO(3) with a quarter of its metric: same cubics, Phi / 4.

    A unit-quaternion curve q with body angular velocity w has q' = q (w, 0) / 2, |q'| = |w| / 2.
    """
    times = random_times(rng, 6)
    steps = Rotation.from_rotvec(rng.normal(size=(5, 3)))
    rotations = [Rotation.random(random_state=rng)]
    for step in steps:
        rotations.append(rotations[-1] * step)
    rotations = Rotation.concatenate(rotations)
    q = consistent_quaternions(rotations)
    if hermite:
        w = rng.normal(size=(6, 3))
        dq = quaternion_product(q, np.concatenate([w, np.zeros((6, 1))], axis=1)) / 2
        quaternion = ManifoldSpline(Sphere(3), times, q, dq)
        rotation = RotationSpline(times, rotations, w)
    else:
        quaternion = ManifoldSpline(Sphere(3), times, q)
        rotation = RotationSpline(times, rotations)
    t = np.linspace(times[0], times[-1], 801)
    x = quaternion(t)
    assert (Rotation.from_quat(x).inv() * rotation(t)).magnitude().max() < 1e-10
    np.testing.assert_allclose(body_velocity(x, quaternion.velocity(t)), rotation.angular_velocity(t), atol=1e-9)
    assert quaternion.energy() == pytest.approx(rotation.energy() / 4, rel=1e-10)


@pytest.mark.parametrize("name", ["S2", "H2"])
@pytest.mark.parametrize("bc", ["natural", "clamped", "periodic"])
def test_interpolates_and_is_c2_at_the_knots(rng, name, bc):
    manifold = SPACES[name]
    times = random_times(rng, 6)
    points = random_points(rng, manifold, 6)
    kwargs = {}
    if bc == "clamped":
        kwargs = dict(end_velocities=random_tangents(rng, manifold, points[[0, -1]]))
    if bc == "periodic":
        points[-1] = points[0]
    spline = ManifoldSpline(manifold, times, points, bc=bc, **kwargs)
    left = np.nextafter(times[1:], -np.inf)
    np.testing.assert_allclose(spline(times), points, rtol=0, atol=1e-12)
    np.testing.assert_allclose(spline(left), points[1:], rtol=0, atol=1e-12)
    scale = max(1.0, np.abs(spline.velocity(times)).max())
    for quantity, tolerance in [(spline.velocity, 1e-10), (spline.acceleration, 1e-9)]:
        jump = quantity(left[:-1]) - quantity(times[1:-1])
        assert np.abs(jump).max() < tolerance * scale
    if bc == "natural":
        assert np.abs(spline.acceleration(times[[0, -1]])).max() < 1e-9 * scale
    if bc == "clamped":
        np.testing.assert_allclose(spline.velocity(times[[0, -1]]), kwargs["end_velocities"], atol=1e-10)
    if bc == "periodic":
        for quantity in (spline.velocity, spline.acceleration):
            assert np.abs(quantity(times[0]) - quantity(left[-1])).max() < 1e-9 * scale
    # The samples lie on the manifold and the derivatives in its tangent spaces.
    kind = kind_of(manifold)
    t = np.linspace(times[0], times[-1], 500)
    x = spline(t)
    sign = -1.0 if kind == "hyperbolic" else 1.0
    assert np.abs(inner(kind, x, x) - sign).max() < 1e-12
    for quantity in (spline.velocity, spline.acceleration, spline.jerk):
        v = quantity(t)
        assert np.abs(inner(kind, x, v)).max() < 1e-10 * max(1.0, np.abs(v).max())


@pytest.mark.parametrize("name", ["S2", "H2"])
def test_geodesic_data_give_the_geodesic(rng, name):
    manifold = SPACES[name]
    kind = kind_of(manifold)
    x0 = random_points(rng, manifold, 1)[0]
    v = random_tangents(rng, manifold, x0[None])[0]
    speed = 1.2
    v *= speed / np.sqrt(inner(kind, v, v))
    times = np.array([0.0, 0.7, 1.5, 2.0])
    t = np.linspace(0, 2.0, 201)
    # The geodesic exp(x0, t v) and its velocity.
    if kind == "sphere":
        c, s, ds = np.cos(speed * t), np.sin(speed * t), -np.sin(speed * t) * speed
    else:
        c, s, ds = np.cosh(speed * t), np.sinh(speed * t), np.sinh(speed * t) * speed
    geodesic = c[:, None] * x0 + (s / speed)[:, None] * v
    velocity = ds[:, None] * x0 + c[:, None] * v
    at_knots = np.searchsorted(t, times)
    spline = ManifoldSpline(manifold, times, geodesic[at_knots], velocity[at_knots], project=True)
    np.testing.assert_allclose(spline(t), geodesic, rtol=0, atol=1e-12)
    assert spline.energy() < 1e-20


S2_TIMES = np.array([0.0, 1.0, 2.0, 3.0])
S2_POINTS = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0.6, 0.8], [-0.6, 0, 0.8]])


def off_sphere(index, by):
    points = S2_POINTS.copy()
    points[index] *= 1 + by
    return points


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(points=off_sphere(2, 2e-9)), r"`points\[2\]` is not on the manifold"),
        (dict(points=S2_POINTS[:, :2]), r"`points` must have shape \(4, 3\)"),
        (dict(points=np.where(np.eye(4, 3) > 0, np.nan, S2_POINTS)), r"`points\[0\]` is not finite"),
        (dict(velocities=[[0, 1, 0], [0, 0.1, 1], [1, 0, 0], [0, 0, 0]]), r"`velocities\[1\]` is not tangent"),
        (dict(velocities=np.zeros((4, 2))), r"`velocities` must have shape \(4, 3\)"),
        (dict(bc="clamped", end_velocities=[[0, 1, 0], [0, 0, 1]]), r"`end_velocities\[1\]` is not tangent"),
        (dict(bc="clamped"), "needs `end_velocities"),
        (dict(bc="natural", end_velocities=[[0, 1, 0], [0, 0, 1]]), "apply only to bc='clamped'"),
        (dict(bc="periodic"), r"periodic ends need points\[0\] == points\[-1\]"),
        (dict(bc="free"), "`bc` must be one of"),
        (dict(velocities=np.zeros((4, 3)), bc="clamped"), "do not apply"),
        (dict(times=[0.0, 1.0, 1.0, 3.0]), r"times\[2\] = 1.0 <= times\[1\]"),
        (dict(manifold="sphere"), "`manifold` must be riemcubic.Euclidean, Sphere or Hyperbolic"),
    ],
)
def test_bad_input_names_the_argument_and_index(kwargs, message):
    args = dict(manifold=Sphere(2), times=S2_TIMES, points=S2_POINTS)
    args.update(kwargs)
    with pytest.raises(ValueError, match=message):
        ManifoldSpline(**args)


def test_small_defects_pass_and_projection_is_asked_for():
    ManifoldSpline(Sphere(2), S2_TIMES, off_sphere(2, 5e-10))
    spline = ManifoldSpline(Sphere(2), S2_TIMES, off_sphere(2, 1e-3), project=True)
    np.testing.assert_allclose(spline(S2_TIMES[2]), S2_POINTS[2], atol=1e-15)
    velocities = [[0, 1, 0], [0, 0.1, 1], [1, 0, 0], [0, 0, 0]]
    spline = ManifoldSpline(Sphere(2), S2_TIMES, S2_POINTS, velocities, project=True)
    np.testing.assert_allclose(spline.velocity(S2_TIMES[1]), [0, 0, 1], atol=1e-12)


def test_bad_hyperboloid_points_and_spaces():
    lower = np.array([[1.0, 0, 0], [-1.0, 0, 0]])
    with pytest.raises(ValueError, match=r"`points\[1\]` is not on the manifold"):
        ManifoldSpline(Hyperbolic(2), [0.0, 1.0], lower)
    with pytest.raises(ValueError, match=r"`points\[1\]` is not on the manifold"):
        ManifoldSpline(Hyperbolic(2), [0.0, 1.0], lower, project=True)
    for space, n in [(Sphere, 1), (Hyperbolic, 1), (Euclidean, 0), (Sphere, 2.5), (Euclidean, True)]:
        with pytest.raises(ValueError, match=r"needs an integer n >="):
            space(n)


def test_bad_query_times():
    spline = ManifoldSpline(Sphere(2), S2_TIMES, S2_POINTS, extrapolate="raise")
    with pytest.raises(ValueError, match=r"`t\[1\]` = 3.5 is outside"):
        spline([1.0, 3.5])
    with pytest.raises(ValueError, match=r"`t\[0\]` is not finite"):
        spline.velocity([np.nan])
