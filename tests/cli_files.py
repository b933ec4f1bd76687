"""Keyframe files for the CLI tests, written and read back independently of riemcubic's readers, and
checks of what the command writes against the Python API."""

import json

import numpy as np
from scipy.spatial.transform import Rotation

TIMES = np.array([0.0, 0.7, 1.5, 2.0, 3.1])
ROTATIONS = Rotation.from_rotvec([[0, 0, 0], [0.6, 0.2, 0], [0.4, 1.4, -0.3], [0, 1.2, 0.9], [-0.5, 0.3, 1.4]])
W = np.array([[0.5, 0, 0], [0.3, 1.0, -0.2], [0.0, 0.4, 0.9], [-0.4, 0.2, 1.1], [0, 0, 0.3]])
POSITIONS = np.array([[0, 0, 0], [1, 0.5, 0], [2, 0.2, 1], [2.5, -1, 1], [3, 0, 0.0]])
V = np.array([[1, 0, 0], [1, 0.2, 0.5], [0.5, -1, 0.5], [0.5, 0, -1], [0, 1, 0.0]])


def csv_text(columns: dict) -> str:
    names = list(columns)
    rows = zip(*[columns[name] for name in names])
    return ",".join(names) + "\n" + "".join(",".join("" if x is None else repr(float(x)) for x in row) + "\n" for row in rows)


def keyframe_columns(rotations=ROTATIONS, times=TIMES, w=None, positions=None, v=None) -> dict:
    q = rotations.as_quat()
    columns = {"t": times, "qw": q[:, 3], "qx": q[:, 0], "qy": q[:, 1], "qz": q[:, 2]}
    for names, values in (("wx wy wz", w), ("px py pz", positions), ("vx vy vz", v)):
        if values is not None:
            columns.update({name: values[:, k] for k, name in enumerate(names.split())})
    return columns


def write_keyframes(path, **kwargs):
    path.write_text(csv_text(keyframe_columns(**kwargs)))
    return str(path)


def read_output(path):
    """The output file as a dict of column arrays, parsed independently of riemcubic."""
    text = open(path).read()
    if str(path).endswith(".json"):
        records = json.loads(text)
        return {name: np.array([r[name] for r in records]) for name in records[0]}
    lines = text.splitlines()
    names = lines[0].split(",")
    values = np.array([[float(x) for x in line.split(",")] for line in lines[1:]])
    return {name: values[:, k] for k, name in enumerate(names)}


def quaternions(out):
    """The output's orientations as scipy's (x, y, z, w) quaternions."""
    return np.column_stack([out["qx"], out["qy"], out["qz"], out["qw"]])


def vectors(out, names):
    return np.column_stack([out[name] for name in names.split()])


def assert_matches_spline(out, spline, frame="body"):
    """The output's rotations, angular velocities and accelerations are ``spline``'s at its times."""
    t = out["t"]
    assert np.max((spline(t).inv() * Rotation.from_quat(quaternions(out))).magnitude()) < 1e-14
    assert np.allclose(vectors(out, "wx wy wz"), spline.angular_velocity(t, frame), rtol=0, atol=1e-13)
    assert np.allclose(vectors(out, "ax ay az"), spline.angular_acceleration(t, frame), rtol=0, atol=1e-13)
