"""Splines pickle and copy: a round trip evaluates bit for bit as the original, without solving,
and bytes that are not a saved spline of this version are a ValueError naming what is wrong."""

import copy
import pickle
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from riemcubic import Euclidean, Hyperbolic, ManifoldSpline, PoseSpline, RotationSpline, Sphere
from riemcubic._core import ManifoldSplineCore, PoseSplineCore, RotationSplineCore

TIMES = np.array([0.0, 0.7, 1.5, 2.0, 3.2])
ROTATIONS = Rotation.from_rotvec([[0, 0, 0], [0.5, 0.2, 0], [0.4, 1.0, -0.3], [0, 1.2, 0.2], [-0.3, 0.8, 0.9]])
QUERIES = np.linspace(-0.6, 3.9, 101)


def rotation_splines():
    rng = np.random.default_rng(3)
    closed = Rotation.concatenate([ROTATIONS[:-1], ROTATIONS[:1]])
    many = np.cumsum(rng.uniform(0.2, 1.0, 150))
    yield RotationSpline(TIMES, ROTATIONS)
    yield RotationSpline(TIMES, ROTATIONS, rng.normal(size=(5, 3)), extrapolate=False)
    yield RotationSpline(TIMES, closed, bc="periodic", workers=2)
    yield RotationSpline(many, Rotation.random(150, random_state=4), bc="clamped", end_angular_velocities=[[1, 0, 0], [0, 0, 1]])


def manifold_splines():
    sphere = np.array([[1, 0, 0], [0, 1, 0], [0, 0.6, 0.8], [-0.6, 0, 0.8], [-0.8, -0.6, 0.0]])
    v = np.array([0.1, 0.7, -0.3, 0.4, 0.2])
    hyperbolic = np.column_stack([np.sqrt(1 + v**2 + (v / 2) ** 2), v, v / 2])
    yield ManifoldSpline(Sphere(2), TIMES, sphere)
    yield ManifoldSpline(Hyperbolic(2), TIMES, hyperbolic, bc="clamped", end_velocities=np.zeros((2, 3)))
    yield ManifoldSpline(Euclidean(4), TIMES, np.arange(20.0).reshape(5, 4) ** 0.5, extrapolate="periodic")


def rotation_values(s):
    return [s(QUERIES, order).as_quat() if order == 0 else s(QUERIES, order) for order in (0, 1, 2)] + [
        s.angular_jerk(QUERIES, "spatial"),
        s.interval_energies(),
        s.knot_angular_velocities(),
        s.times,
    ]


def manifold_values(s):
    return [s(QUERIES), s.velocity(QUERIES), s.acceleration(QUERIES), s.jerk(QUERIES), s.knot_velocities(), s.times]


def same_bits(a, b):
    return all(x.shape == y.shape and x.tobytes() == y.tobytes() for x, y in zip(a, b, strict=True))


ROUND_TRIPS = {
    "pickle": lambda s: pickle.loads(pickle.dumps(s)),
    "pickle protocol 2": lambda s: pickle.loads(pickle.dumps(s, protocol=2)),
    "copy": copy.copy,
    "deepcopy": copy.deepcopy,
}


@pytest.mark.parametrize("how", ROUND_TRIPS)
def test_rotation_splines_round_trip_bit_for_bit(how):
    for s in rotation_splines():
        if s.extrapolate is False:
            continue  # its rotations outside the span raise; the next test has it
        back = ROUND_TRIPS[how](s)
        assert type(back) is RotationSpline and back.kind == s.kind and back.extrapolate == s.extrapolate
        assert same_bits(rotation_values(s), rotation_values(back))
        assert back.energy() == s.energy()
        np.testing.assert_array_equal(back.rotations.as_quat(), s.rotations.as_quat())


def test_the_extrapolation_choice_survives_a_round_trip():
    s = next(x for x in rotation_splines() if x.extrapolate is False)
    back = pickle.loads(pickle.dumps(s))
    assert back.extrapolate is False and np.isnan(back(QUERIES[:2], 1)).all()
    assert same_bits([s(QUERIES, 1)], [back(QUERIES, 1)])


@pytest.mark.parametrize("how", ROUND_TRIPS)
def test_manifold_and_pose_splines_round_trip_bit_for_bit(how):
    for s in manifold_splines():
        back = ROUND_TRIPS[how](s)
        assert back.manifold == s.manifold and back.kind == s.kind and back.extrapolate == s.extrapolate
        assert same_bits(manifold_values(s), manifold_values(back))
        assert back.energy() == s.energy()
    positions = np.arange(15.0).reshape(5, 3) ** 0.5
    pose = PoseSpline(TIMES, positions, ROTATIONS, length_scale=0.3)
    back = ROUND_TRIPS[how](pose)
    assert back.length_scale == 0.3 and back.energy() == pose.energy()
    p, r = pose(QUERIES)
    q, u = back(QUERIES)
    assert same_bits([p, r.as_quat(), pose.interval_energies()], [q, u.as_quat(), back.interval_energies()])


def evaluate_in_another_process(spline):
    return spline(QUERIES, 1)


def test_a_spline_ships_to_a_worker_process():
    s = RotationSpline(TIMES, ROTATIONS)
    with ProcessPoolExecutor(1, mp_context=get_context("spawn")) as pool:
        remote = pool.submit(evaluate_in_another_process, s).result(timeout=120)
    assert remote.tobytes() == s(QUERIES, 1).tobytes()


def fnv1a(data: bytes) -> bytes:
    h = 0xCBF29CE484222325
    for b in data:
        h = ((h ^ b) * 0x100000001B3) % 2**64
    return h.to_bytes(8, "little")


def test_corrupted_truncated_or_foreign_bytes_are_value_errors():
    data = RotationSpline(TIMES, ROTATIONS)._core.to_bytes()
    assert data.startswith(b"riemcubic")
    load = RotationSplineCore.from_bytes
    for bad, message in [
        (data[:-1], "checksum"),
        (data[:40], "checksum"),
        (data[:10], "header"),
        (b"", "header"),
        (b"not a spline at all, just bytes", "header"),
        (data[:100] + bytes([data[100] ^ 1]) + data[101:], "checksum"),
    ]:
        with pytest.raises(ValueError, match=f"not a riemcubic spline: .*{message}"):
            load(bad)
    # Another format version is named as such (read before the checksum).
    other = data[:9] + (2).to_bytes(4, "little") + data[13:]
    with pytest.raises(ValueError, match="format version 2, but this riemcubic reads version 1"):
        load(other)
    # A valid checksum over broken structure: a count made huge.
    body = bytearray(data[:-8])
    body[14:22] = (2**40).to_bytes(8, "little")
    with pytest.raises(ValueError, match="not a riemcubic spline"):
        load(bytes(body) + fnv1a(bytes(body)))
    pose = PoseSpline(TIMES, np.zeros((5, 3)), ROTATIONS)._core.to_bytes()
    with pytest.raises(ValueError, match="a PoseSpline, not a RotationSpline"):
        load(pose)
    with pytest.raises(ValueError, match="a RotationSpline, not a PoseSpline"):
        PoseSplineCore.from_bytes(data)
    sphere = next(manifold_splines())._core.to_bytes()
    with pytest.raises(ValueError, match=r"on Sphere\(2\), not on Hyperbolic\(2\)"):
        ManifoldSplineCore.from_bytes("hyperbolic", 2, sphere)


def test_a_corrupted_pickle_is_a_value_error():
    data = pickle.dumps(RotationSpline(TIMES, ROTATIONS))
    marker = data.index(b"riemcubic\x01\x00\x00\x00")  # the core's bytes: magic and version
    corrupted = data[: marker + 200] + bytes([data[marker + 200] ^ 0xFF]) + data[marker + 201 :]
    with pytest.raises(ValueError, match="not a riemcubic spline: the checksum does not match"):
        pickle.loads(corrupted)
