"""The C2 spline is the minimiser of Phi: on hard keyframes its energy is never above that of
scipy's `RotationSpline` curve through the same keyframes, and where it cannot be built it says
so at once.

Both energies are computed the same way here, from outside: Gauss-Legendre quadrature of the
squared angular acceleration on sub-panels of every interval (scipy's from its order-2 output,
riemcubic's from `angular_acceleration`). The norm of the angular acceleration is the same in
the body, the spatial and scipy's frame, since they differ by rotations constant in time or
turning with the body, whose derivative `w' = R^T (R w)'` leaves unchanged.
"""

from __future__ import annotations

import numpy as np
import pytest
from energies import phi
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation
from scipy.spatial.transform import RotationSpline as ScipyRotationSpline
from spline_conditions import check_solver_error, check_spline

from riemcubic import RotationSpline, SolverError

# Quadrature of the same integrand on finer panels changes Phi by less than this, relative.
QUADRATURE = 1e-9
# |w| h the SO(3) Hermite solver takes on (five turns): riemcubic.MAX_TURN in the Rust core.
MAX_TURN = 10 * np.pi


def scipy_curve(times, rotations):
    """scipy's curve and its Phi, or None where it does not meet its keyframes or overflows."""
    with np.errstate(all="ignore"):
        try:
            peer = ScipyRotationSpline(times, rotations)
            energy = phi(lambda t: peer(t, 2), times)
            missed = (rotations.inv() * peer(times)).magnitude().max()
        except (ValueError, FloatingPointError):
            return None
    if not np.isfinite(energy) or not missed < 1e-9:
        return None
    return peer, energy


def random_walk(seed, n=25, degrees=(86, 160)):
    """n keyframes 0.3 to 1.5 s apart, each a body-frame step of `degrees` about a random axis."""
    rng = np.random.default_rng(seed)
    times = np.r_[0.0, np.cumsum(rng.uniform(0.3, 1.5, n - 1))]
    axes = rng.normal(size=(n - 1, 3))
    axes /= np.linalg.norm(axes, axis=1)[:, None]
    steps = Rotation.from_rotvec(axes * np.radians(rng.uniform(*degrees, n - 1))[:, None])
    rotations = [Rotation.identity()]
    for step in steps:
        rotations.append(rotations[-1] * step)
    return times, Rotation.concatenate(rotations)


def assert_not_above(spline, times, peer_energy):
    energy = phi(spline.angular_acceleration, times)
    assert energy <= peer_energy * (1 + QUADRATURE), f"Phi {energy:.8g} above scipy's {peer_energy:.8g}"
    # The spline's own energy is the same integral.
    assert abs(spline.energy() - energy) <= QUADRATURE * energy
    return energy


def test_steps_of_96_to_153_degrees_give_less_than_half_scipys_energy():
    """The first failure the solver was known for: it raised; scipy's curve has Phi 183."""
    times = np.array([0.0, 0.57, 2.26, 2.7, 4.44])
    rotations = Rotation.from_rotvec(
        [[-2.39, -0.73, -0.04], [1.69, 1.83, -0.43], [2.16, -1.42, -1.6], [1.77, 1.36, -0.9], [-1.28, -1.79, 0.6]]
    )
    _, peer_energy = scipy_curve(times, rotations)
    spline = RotationSpline(times, rotations)
    check_spline(spline, times, rotations)
    assert assert_not_above(spline, times, peer_energy) < 0.5 * peer_energy


def uniformly_random(seed, n=30):
    """n uniformly random rotations 0.1 to 1 s apart: chords anywhere up to pi, and where a
    short interval has a large one the motion must spin fast through its neighbours."""
    rng = np.random.default_rng(seed)
    times = np.cumsum(rng.uniform(0.1, 1.0, n))
    return times, Rotation.random(n, random_state=rng)


# Uniformly random seeds 3, 17, 37 and 59 raised that the C2 conditions did not converge, and
# 23 ended above scipy's energy, before scipy's start was continued through its flattened shape
# and folded pieces were sought on other branches.
@pytest.mark.parametrize(
    "keyframes, seed",
    [(random_walk, seed) for seed in range(6)] + [(uniformly_random, seed) for seed in [*range(12), 17, 23, 37, 59]],
    ids=lambda value: getattr(value, "__name__", str(value)),
)
def test_hard_keyframes_stay_below_scipy(keyframes, seed):
    times, rotations = keyframes(seed)
    peer, peer_energy = scipy_curve(times, rotations)
    natural = RotationSpline(times, rotations)
    check_spline(natural, times, rotations)
    assert_not_above(natural, times, peer_energy)
    # Clamped with scipy's own end rates: the same comparison with the same ends.
    ends = peer(times[[0, -1]], 1)
    clamped = RotationSpline(times, rotations, bc="clamped", end_angular_velocities=ends)
    check_spline(clamped, times, rotations, bc="clamped", end_velocities=ends)
    assert_not_above(clamped, times, peer_energy)


def turning(seed, n=120):
    """Turning at 40 to 80 deg/s about a drifting axis, steps of 0.5 to 1.5 s: about one chord
    in ten beyond pi / 2, the rest mild."""
    rng = np.random.default_rng(seed)
    steps = rng.uniform(0.5, 1.5, n - 1)
    axis, increments = rng.normal(size=3), []
    for h in steps:
        axis /= np.linalg.norm(axis)
        increments.append(axis * np.radians(rng.uniform(40, 80)) * h)
        axis = axis + 0.3 * rng.normal(size=3)
    rotations = [Rotation.identity()]
    for step in Rotation.from_rotvec(increments):
        rotations.append(rotations[-1] * step)
    return np.r_[0.0, np.cumsum(steps)], Rotation.concatenate(rotations)


@pytest.mark.parametrize("seed", range(3))
def test_a_few_hard_chords_end_at_a_local_minimum_below_scipy(seed):
    """Hard chords among mild ones: the spline is a local minimum of Phi over the knot
    velocities (Hermite splines through the same keyframes with the knot velocities moved
    either way along random directions have more energy) and has no more than scipy's."""
    times, rotations = turning(seed)
    assert (rotations[:-1].inv() * rotations[1:]).magnitude().max() > np.pi / 2
    _, peer_energy = scipy_curve(times, rotations)
    spline = RotationSpline(times, rotations)
    check_spline(spline, times, rotations)
    energy = assert_not_above(spline, times, peer_energy)
    v = spline.knot_angular_velocities()
    rng = np.random.default_rng(seed)
    for _ in range(4):
        direction = rng.normal(size=v.shape) * np.linalg.norm(v, axis=1, keepdims=True)
        for sign in (1, -1):
            moved = RotationSpline(times, rotations, v + sign * 1e-3 * direction)
            raised = phi(moved.angular_acceleration, times) - energy
            assert raised > 1e-8 * energy, f"Phi changes by {raised:.3g} of {energy:.6g}"


def test_keyframes_too_close_for_their_rotation_raise_at_once():
    """A keyframe 1 ms after another and 0.1 rad from it: every C1 curve through them turns at
    about 100 rad/s there, so the neighbouring 1 s intervals turn through some 100 rad (scipy's
    curve: 100 rad), beyond the solver's five turns. It says so, naming an interval."""
    r = Rotation.from_rotvec([[0, 0, 0], [0.5236, 0, 0], [0.5236, 0.5236, 0], [0.5236, 0.5236, 0.5236], [0, 0.5236, 0.5236]])
    rotations = Rotation.concatenate([r[:2], r[1] * Rotation.from_rotvec([0, 0, 0.1]), r[2:]])
    times = np.array([0, 1, 1.001, 2, 3, 4.0])
    peer, _ = scipy_curve(times, rotations)
    assert np.max(np.linalg.norm(peer(times, 1), axis=1)[:-1] * np.r_[np.diff(times)]) > MAX_TURN
    with pytest.raises(SolverError, match="beyond") as error:
        RotationSpline(times, rotations)
    check_solver_error(error.value, times.size)


def hard_keyframes(rng, decades):
    """4 to 9 keyframes: steps up to 179 degrees, interval lengths spread over one of
    `decades`, and every other set a keyframe within 1e-3 of an interval's length of the last,
    a small turn away."""
    n = rng.integers(4, 10)
    spread = rng.choice(decades)
    h = 10.0 ** rng.uniform(-spread / 2, spread / 2, n - 1)
    degrees = np.radians(rng.uniform(0, 179, n - 1))
    if rng.random() < 0.5:
        k = rng.integers(0, n - 1)
        h[k] = 1e-3 * h[k]
        degrees[k] = rng.uniform(0, 1e-3 * np.pi)
    axes = rng.normal(size=(n - 1, 3))
    axes /= np.linalg.norm(axes, axis=1)[:, None]
    rotations = [Rotation.random(random_state=rng)]
    for step in Rotation.from_rotvec(axes * degrees[:, None]):
        rotations.append(rotations[-1] * step)
    return np.r_[0.0, np.cumsum(h)], Rotation.concatenate(rotations)


def natural_or_beyond_reach(times, rotations, peer):
    """The natural spline, checked; or None where it raised that it is beyond the solver's
    reach, which is only allowed where scipy's own curve turns through more than that."""
    try:
        spline = RotationSpline(times, rotations)
    except SolverError as error:
        assert "beyond" in str(error), str(error)
        check_solver_error(error, times.size)
        w = np.linalg.norm(peer(times, 1), axis=1)
        turns = np.maximum(w[:-1], w[1:]) * np.diff(times)
        assert turns.max() > MAX_TURN, f"raised where scipy's curve turns {turns.max():.3g} rad at most: {error}"
        return None
    check_spline(spline, times, rotations)
    return spline


def test_never_above_scipy_on_hard_keyframes():
    """Over 150 generated sets with spacings over up to a decade, where scipy's curve meets its
    keyframes: every natural C2 spline returned has no more energy than it. A set may raise
    that it is beyond the solver's reach only where scipy's curve turns through more than five
    turns on an interval; none may raise that its descent stalled."""
    rng = np.random.default_rng(25)
    compared, stalled = 0, []
    for _ in range(150):
        times, rotations = hard_keyframes(rng, decades=[0.0, 1.0])
        peer = scipy_curve(times, rotations)
        if peer is None:
            continue
        try:
            spline = natural_or_beyond_reach(times, rotations, peer[0])
        except AssertionError as error:
            if "C2 conditions did not converge" not in str(error):
                raise
            stalled.append(str(error))
            continue
        if spline is not None:
            assert_not_above(spline, times, peer[1])
            compared += 1
    assert compared > 140
    assert not stalled, stalled


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**32 - 1))
def test_spacings_over_six_decades_meet_every_condition_or_raise(seed):
    """Interval lengths over three and six decades: most need more than five turns on some
    interval and raise, naming it; those that return meet every condition and have no more
    energy than scipy's curve where it meets its keyframes within five turns on every interval
    (beyond, scipy's start is out of the solver's reach). Where it raises is not asserted
    against scipy's curve: some raise where scipy's curve stays within five turns (known gap:
    the descent's pieces would turn further than scipy's, or it stalls)."""
    times, rotations = hard_keyframes(np.random.default_rng(seed), decades=[3.0, 6.0])
    try:
        spline = RotationSpline(times, rotations)
    except SolverError as error:
        check_solver_error(error, times.size)
        return
    check_spline(spline, times, rotations)
    peer = scipy_curve(times, rotations)
    if peer is not None:
        w = np.linalg.norm(peer[0](times, 1), axis=1)
        if (np.maximum(w[:-1], w[1:]) * np.diff(times)).max() <= MAX_TURN:
            assert_not_above(spline, times, peer[1])


@pytest.mark.parametrize("turns", [2, 4])
def test_hermite_pieces_solve_up_to_four_turns(turns):
    """Relative rotations up to pi - 1e-9 and |w| h up to `turns` turns on every interval."""
    rng = np.random.default_rng(turns)
    n = 40
    times = np.r_[0.0, np.cumsum(rng.uniform(0.5, 2.0, n - 1))]
    axes = rng.normal(size=(n - 1, 3))
    axes /= np.linalg.norm(axes, axis=1)[:, None]
    angles = rng.uniform(0, np.pi - 1e-9, n - 1)
    angles[:3] = np.pi - 1e-9
    rotations = [Rotation.identity()]
    for step in Rotation.from_rotvec(axes * angles[:, None]):
        rotations.append(rotations[-1] * step)
    rotations = Rotation.concatenate(rotations)
    w = rng.normal(size=(n, 3))
    w /= np.linalg.norm(w, axis=1)[:, None]
    # Each knot's speed keeps |w| h within the bound on both of its intervals.
    h_max = np.maximum(np.r_[np.diff(times), 0], np.r_[0, np.diff(times)])
    w *= (2 * np.pi * turns * rng.uniform(0.5, 1.0, n) / h_max)[:, None]
    spline = RotationSpline(times, rotations, w)
    check_spline(spline, times, rotations, angular_velocities=w, bc="hermite")


def test_hermite_beyond_five_turns_raises_naming_the_interval():
    times = np.array([0.0, 1.0, 2.0])
    rotations = Rotation.from_rotvec([[0, 0, 0], [0.5, 0, 0], [0.5, 0.5, 0]])
    w = np.array([[0, 0, 0], [0, 0, 1.01 * MAX_TURN], [0, 0, 0]])
    with pytest.raises(SolverError, match=r"^interval 0 would need \|w\| h = 3\.17\de1 rad") as error:
        RotationSpline(times, rotations, w)
    check_solver_error(error.value, times.size)
