"""Property-based tests on hard generated keyframes: every returned spline meets its conditions, or
``SolverError`` names the interval or knot.

The generated data mixes, within one spline: consecutive rotations up to ``pi - 1e-6`` apart and
repeated identical rotations; knot spacing from 1e-6 to 1e6 s; fast spin (``|w| h`` up to
``4 pi``) and tiny angular velocities; random quaternion signs. The conditions and their
tolerances are in ``spline_conditions``.

Profiles: the default ("fast") keeps the suite short and derandomised for CI. Set
``RIEMCUBIC_PROPERTIES=slow`` for the long run (random seeds, ``SLOW_EXAMPLES`` cases per test
and large N); ``pytest --hypothesis-show-statistics`` reports how many splines were solved and
how many raised ``SolverError``.
"""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from riemcubic import RotationSpline, SolverError
from spline_conditions import SOLVER_ERROR, check_solver_error, check_spline

SLOW = os.environ.get("RIEMCUBIC_PROPERTIES", "fast") == "slow"
SLOW_EXAMPLES = int(os.environ.get("RIEMCUBIC_SLOW_EXAMPLES", "12000"))
SLOW_C2_EXAMPLES = int(os.environ.get("RIEMCUBIC_SLOW_C2_EXAMPLES", "40"))
MAX_KNOTS = 40 if SLOW else 7
NEAR_PI = np.pi - 1e-6
FAST_SPIN = 4 * np.pi
# The C2 iteration can take minutes to give up on the hardest data (see docs/reliability.md), so
# the fast profile draws C2 data from a milder range and the slow one runs fewer C2 cases.
C2_MAX_ANGLE = NEAR_PI if SLOW else 1.5
C2_LOG_SPACING = 6.0 if SLOW else 0.3

profile = settings(
    max_examples=SLOW_EXAMPLES if SLOW else 60,
    deadline=None,
    derandomize=not SLOW,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
c2_profile = settings(profile, max_examples=SLOW_C2_EXAMPLES if SLOW else 25)

unit_floats = st.floats(0.0, 1.0)


def log_spacings(limit):
    return st.one_of(st.floats(-limit, limit), st.sampled_from([-limit, 0.0, limit]))


def step_angles(limit):
    return st.one_of(
        st.just(0.0),  # a repeated keyframe
        st.floats(0.0, limit),
        st.just(limit),
        st.floats(limit - 1e-3, limit),
    )

spin = st.one_of(st.just(0.0), st.floats(1e-12, 1e-9), st.floats(0.0, FAST_SPIN), st.just(FAST_SPIN))


def unit_vector(draw) -> np.ndarray:
    v = np.array([draw(st.floats(-1.0, 1.0)) for _ in range(3)])
    norm = np.linalg.norm(v)
    return np.array([0.0, 0.0, 1.0]) if norm < 1e-3 else v / norm


@st.composite
def keyframes(draw, min_knots=2, periodic=False, max_angle=NEAR_PI, log_spacing=6.0):
    """Times, rotations (with random quaternion signs) of hard data."""
    n = draw(st.integers(min_knots, MAX_KNOTS))
    h = 10.0 ** np.array([draw(log_spacings(log_spacing)) for _ in range(n - 1)])
    start = draw(st.sampled_from([0.0, -1e3, 1e5]))
    times = start + np.concatenate([[0.0], np.cumsum(h)])
    if np.any(np.diff(times) <= 0):  # a spacing lost to rounding at a large time
        times = start + np.concatenate([[0.0], np.cumsum(np.maximum(h, 1e-6 * (1 + abs(start))))])
    rotations = [Rotation.from_rotvec(np.pi * draw(unit_floats) * unit_vector(draw))]
    for _ in range(n - 1):
        rotations.append(rotations[-1] * Rotation.from_rotvec(draw(step_angles(max_angle)) * unit_vector(draw)))
    if periodic:
        rotations[-1] = rotations[0]
    quats = np.array([r.as_quat() for r in rotations])
    signs = np.array([draw(st.sampled_from([1.0, -1.0])) for _ in range(n)])
    return times, Rotation.from_quat(quats * signs[:, None])


def knot_velocity(draw, lengths) -> np.ndarray:
    """A body velocity with ``|w| h`` up to ``FAST_SPIN`` on every interval next to the knot."""
    return draw(spin) / max(lengths) * unit_vector(draw)


@st.composite
def hermite_data(draw):
    times, rotations = draw(keyframes())
    h = np.diff(times)
    lengths = [h[:1]] + [h[k - 1 : k + 1] for k in range(1, h.size)] + [h[-1:]]
    return times, rotations, np.array([knot_velocity(draw, ls) for ls in lengths])


def solve_or_named_error(make, n_knots: int, record=event):
    """The spline, or None after checking that its SolverError names an interval or knot."""
    try:
        spline = make()
    except SolverError as error:
        record(f"SolverError naming {check_solver_error(error, n_knots)}: {error}"[:60])
        return None
    record("solved")
    return spline


# The Hermite solver's documented guarantee (docs/reliability.md): it converges on every interval
# whose relative rotation is at most GUARANTEED_ANGLE and whose |w| h is at most GUARANTEED_SPIN.
GUARANTEED_ANGLE = 3.1
GUARANTEED_SPIN = 0.999 * 2 * np.pi


@profile
@given(hermite_data())
def test_hermite_meets_its_data_or_names_the_interval(data):
    times, rotations, w = data
    try:
        spline = RotationSpline(times, rotations, w)
    except SolverError as error:
        check_solver_error(error, times.size)
        named = SOLVER_ERROR.match(str(error))
        k = int(named["interval"] or named["reach"])
        angle = (rotations[k].inv() * rotations[k + 1]).magnitude()
        spin = max(np.linalg.norm(w[k]), np.linalg.norm(w[k + 1])) * (times[k + 1] - times[k])
        assert angle > GUARANTEED_ANGLE or spin > GUARANTEED_SPIN, f"{error} within the guarantee"
        event("SolverError outside the guarantee")
        return
    event("solved")
    check_spline(spline, times, rotations, w, bc="hermite")


c2_keyframes = keyframes(max_angle=C2_MAX_ANGLE, log_spacing=C2_LOG_SPACING)


@c2_profile
@given(c2_keyframes)
def test_natural_spline_is_c2_or_names_the_knot(data):
    times, rotations = data
    spline = solve_or_named_error(lambda: RotationSpline(times, rotations), times.size)
    if spline is not None:
        check_spline(spline, times, rotations, bc="natural")


@c2_profile
@given(c2_keyframes, st.data())
def test_clamped_spline_is_c2_or_names_the_knot(data, draw):
    times, rotations = data
    h = np.diff(times)
    ends = np.array([knot_velocity(draw.draw, h[:1]), knot_velocity(draw.draw, h[-1:])])
    spline = solve_or_named_error(
        lambda: RotationSpline(times, rotations, bc="clamped", end_angular_velocities=ends), times.size
    )
    if spline is not None:
        check_spline(spline, times, rotations, bc="clamped", end_velocities=ends)


@c2_profile
@given(keyframes(min_knots=3, periodic=True, max_angle=C2_MAX_ANGLE, log_spacing=C2_LOG_SPACING))
def test_periodic_spline_is_c2_across_the_wrap_or_names_the_knot(data):
    times, rotations = data
    spline = solve_or_named_error(lambda: RotationSpline(times, rotations, bc="periodic"), times.size)
    if spline is not None:
        check_spline(spline, times, rotations, bc="periodic")


@pytest.mark.skipif(not SLOW, reason="large N runs in the slow profile (RIEMCUBIC_PROPERTIES=slow)")
@pytest.mark.parametrize(
    "n, bc", [(10_000, "hermite"), (100_000, "hermite"), (1_000_000, "hermite"), (10_000, "natural"), (100_000, "natural")]
)
def test_large_splines_meet_their_conditions(n, bc):
    rng = np.random.default_rng(n)
    h = 10.0 ** rng.uniform(-3, 3, n - 1)
    times = np.concatenate([[0.0], np.cumsum(h)])
    steps = rng.normal(size=(n - 1, 3))
    steps *= (rng.uniform(0, 2.9, n - 1) / np.linalg.norm(steps, axis=1))[:, None]
    quats = [Rotation.identity()]
    for step in Rotation.from_rotvec(steps):
        quats.append(quats[-1] * step)
    signs = rng.choice([-1.0, 1.0], (n, 1))
    rotations = Rotation.from_quat(Rotation.concatenate(quats).as_quat() * signs)
    if bc == "hermite":
        w = rng.normal(size=(n, 3)) / np.maximum(np.r_[h, h[-1]], np.r_[h[0], h])[:, None]
        spline = solve_or_named_error(lambda: RotationSpline(times, rotations, w), n, print)
        if spline is not None:
            check_spline(spline, times, rotations, w, bc="hermite")
    else:
        spline = solve_or_named_error(lambda: RotationSpline(times, rotations), n, print)
        if spline is not None:
            check_spline(spline, times, rotations, bc="natural")
