"""The interpolation and continuity conditions a returned spline must meet, measured from outside.

Tolerances are relative where magnitudes demand it. On an interval of length ``h`` with knot
velocities ``w0, w1`` the velocity scale is ``V = max(1, h|w0|, h|w1|) / h`` (the solver's own
scale, taken back from scaled to unscaled time) and the acceleration scale is ``V / h``.
Velocities must match to ``TOLERANCE * V``; covariant accelerations to ``TOLERANCE`` times the
largest of the accelerations and acceleration scales on both sides of the knot; rotations to
``TOLERANCE`` rad.

A one-sided limit at a knot ``t_k`` from the left is the value of interval ``k - 1`` at its end.
The spline evaluates a knot on the interval starting there, so the limit is taken at the largest
float below ``t_k`` and carried across that rounding gap by the equation every Riemannian cubic
on SO(3) obeys, ``x' = x hat(w)``, ``w''' = w'' x w``. Where times are large and intervals short
(``t = 1e6``, ``h = 1e-6``) the gap is a sizeable fraction of the interval, so it matters.
"""

from __future__ import annotations

import re

import numpy as np
from scipy.spatial.transform import Rotation

TOLERANCE = 1e-9
SOLVER_ERROR = re.compile(
    r"^the Hermite solve on interval (?P<interval>\d+) did not converge \(residual \S+\)$"
    r"|^the C2 conditions did not converge at knot (?P<knot>\d+) \(residual \S+\)$"
    r"|^interval (?P<reach>\d+) would need \|w\| h = \S+ rad at a knot, beyond the \S+ rad \(five turns\) .+$"
)
INTERIOR = np.array([1e-3, 0.1, 0.37, 0.5, 0.81, 0.999])
FLOW_STEPS = 16


def check_solver_error(error: Exception, n_knots: int) -> str:
    """The message names an interval or knot that exists; returns which."""
    message = str(error)
    match = SOLVER_ERROR.match(message)
    assert match, f"SolverError message not in the documented form: {message!r}"
    interval = match["interval"] or match["reach"]
    if interval is not None:
        assert int(interval) < n_knots - 1, message
        return "interval"
    assert int(match["knot"]) < n_knots, message
    return "knot"


def _quat_mul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton products of (x, y, z, w) quaternions, row by row."""
    pv, pw = p[:, :3], p[:, 3:]
    qv, qw = q[:, :3], q[:, 3:]
    return np.hstack([pw * qv + qw * pv + np.cross(pv, qv), pw * qw - np.sum(pv * qv, axis=1, keepdims=True)])


def _derivative(state):
    q, w, a, b = state
    return (0.5 * _quat_mul(q, np.hstack([w, np.zeros((len(w), 1))])), a, b, np.cross(b, w))


def flow(q, w, a, b, gaps):
    """Carry (rotation, w, w', w'') of Riemannian cubics forward by ``gaps`` (RK4)."""
    step = (gaps / FLOW_STEPS)[:, None]
    state = (q, w, a, b)
    for _ in range(FLOW_STEPS):
        k1 = _derivative(state)
        k2 = _derivative(tuple(s + 0.5 * step * k for s, k in zip(state, k1)))
        k3 = _derivative(tuple(s + 0.5 * step * k for s, k in zip(state, k2)))
        k4 = _derivative(tuple(s + step * k for s, k in zip(state, k3)))
        state = tuple(s + step / 6 * (d1 + 2 * d2 + 2 * d3 + d4) for s, d1, d2, d3, d4 in zip(state, k1, k2, k3, k4))
    q = state[0] / np.linalg.norm(state[0], axis=1, keepdims=True)
    return (Rotation.from_quat(q), *state[1:])


def _state(spline, t):
    w = spline.angular_velocity(t)
    a = spline.angular_acceleration(t)
    b = spline.angular_jerk(t) - 0.5 * np.cross(w, a)  # w'' from the covariant jerk
    return spline(t), w, a, b


def left_limits(spline, times: np.ndarray):
    """Rotation, w and w' at ``times[1:]`` as limits from the left."""
    knots = times[1:]
    before = np.nextafter(knots, -np.inf)
    rot, w, a, b = _state(spline, before)
    return flow(rot.as_quat(), w, a, b, knots - before)[:3]


def right_values(spline, times: np.ndarray):
    """Rotation, w and w' at ``times[:-1]``: values of the interval starting there."""
    knots = times[:-1]
    return spline(knots), spline.angular_velocity(knots), spline.angular_acceleration(knots)


def _angles(a: Rotation, b: Rotation) -> np.ndarray:
    return (a.inv() * b).magnitude()


def _within(what: str, error: np.ndarray, bound: np.ndarray) -> None:
    bad = np.flatnonzero(~(error <= bound))
    assert bad.size == 0, f"{what}: at index {bad[0]} error {error[bad[0]]!r} > bound {bound[bad[0]]!r}"


def check_spline(
    spline, times, rotations: Rotation, angular_velocities=None, bc="natural", end_velocities=None, tolerance=TOLERANCE
) -> None:
    """Assert every interpolation and continuity condition to ``tolerance`` (relative, as above), and
    finite values inside every interval."""
    t = np.asarray(times, dtype=float)
    h = np.diff(t)
    w_knots = spline.knot_angular_velocities()
    assert w_knots.shape == (t.size, 3) and np.all(np.isfinite(w_knots))
    if angular_velocities is not None:
        _within("knot velocities as given", np.abs(w_knots - angular_velocities).max(axis=1), np.zeros(t.size))
    # Velocity and acceleration scales of each interval, unscaled.
    speed = np.maximum(np.abs(w_knots[:-1]).max(axis=1), np.abs(w_knots[1:]).max(axis=1))
    velocity_scale = np.maximum(1.0, h * speed) / h
    acceleration_scale = velocity_scale / h

    rot_right, w_right, a_right = right_values(spline, t)
    rot_left, w_left, a_left = left_limits(spline, t)
    _within("rotation at knot (right side)", _angles(rot_right, rotations[:-1]), np.full(h.size, tolerance))
    _within("rotation at knot (left side)", _angles(rot_left, rotations[1:]), np.full(h.size, tolerance))
    _within("velocity at knot (right side)", np.linalg.norm(w_right - w_knots[:-1], axis=1), tolerance * velocity_scale)
    _within("velocity at knot (left side)", np.linalg.norm(w_left - w_knots[1:], axis=1), tolerance * velocity_scale)

    if bc != "hermite":
        # C2: the covariant acceleration is continuous at the interior knots (and across the wrap).
        left, right = a_left[:-1], a_right[1:]
        scale_left, scale_right = acceleration_scale[:-1], acceleration_scale[1:]
        if bc == "periodic":
            left, right = a_left, np.vstack([a_right[1:], a_right[:1]])
            scale_left, scale_right = acceleration_scale, np.roll(acceleration_scale, -1)
            _within("periodic velocity across the wrap", np.linalg.norm(w_knots[-1] - w_knots[0])[None], tolerance * velocity_scale[[0]])
        scale = np.maximum.reduce([np.abs(left).max(axis=1, initial=0), np.abs(right).max(axis=1, initial=0), scale_left, scale_right])
        _within("C2 jump of the covariant acceleration", np.abs(left - right).max(axis=1, initial=0), tolerance * scale)
        if bc == "natural":
            ends = np.vstack([a_right[0], a_left[-1]])
            _within("natural end acceleration", np.linalg.norm(ends, axis=1), tolerance * acceleration_scale[[0, -1]])
        if bc == "clamped":
            _within("clamped end velocities", np.linalg.norm(w_knots[[0, -1]] - end_velocities, axis=1), tolerance * velocity_scale[[0, -1]])

    inside = (t[:-1, None] + INTERIOR[None, :] * h[:, None]).ravel()
    inside = np.clip(inside, t[0], t[-1])
    quats = spline(inside).as_quat()
    assert np.all(np.isfinite(quats))
    for quantity in (spline.angular_velocity, spline.angular_acceleration, spline.angular_jerk):
        values = quantity(inside)
        assert np.all(np.isfinite(values)), f"{quantity.__name__} not finite inside an interval"
    assert np.isfinite(spline.energy())
