"""Keyframe readers and table writers: every input form, positions in error messages, exact round trips."""

import io
import json
import os

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from riemcubic.keyframe_files import InputError, read_keyframes, read_times
from riemcubic.output_files import OutputError, TableWriter, atomic_output


def write(path, text):
    path.write_text(text)
    return str(path)


@pytest.fixture
def rotations(rng):
    return Rotation.random(4, random_state=rng)


def quaternion_csv(times, rotations, order=("qw", "qx", "qy", "qz")):
    xyzw = rotations.as_quat()
    index = {"qx": 0, "qy": 1, "qz": 2, "qw": 3}
    lines = ["t," + ",".join(order)]
    for t, q in zip(times, xyzw):
        lines.append(",".join([repr(float(t))] + [repr(float(q[index[name]])) for name in order]))
    return "\n".join(lines) + "\n"


def same_rotations(a, b, tol=1e-14):
    return np.max((a.inv() * b).magnitude()) < tol


def test_quaternion_columns_in_any_order(tmp_path, rotations):
    times = [0.0, 0.5, 1.25, 2.0]
    for order in [("qw", "qx", "qy", "qz"), ("qz", "qx", "qw", "qy")]:
        path = write(tmp_path / "k.csv", quaternion_csv(times, rotations, order))
        keys = read_keyframes(path)
        assert same_rotations(keys.rotations, rotations)
        assert keys.times.tolist() == times
        assert keys.angular_velocities is None and keys.positions is None


def test_csv_comments_blank_lines_spaces_quotes_and_extra_columns(tmp_path):
    text = '# a comment\n\n "t" , rx, ry ,rz, label\n0, 0,0,0, a\n\n# between\n1 , 0.5, 0, 0 ,b\n'
    keys = read_keyframes(write(tmp_path / "k.csv", text))
    assert keys.times.tolist() == [0.0, 1.0]
    assert np.allclose(keys.rotations.as_rotvec(), [[0, 0, 0], [0.5, 0, 0]], atol=1e-15)


def test_rotation_vectors_and_euler_angles_in_degrees(tmp_path):
    text = "t,rx,ry,rz\n0,0,0,90\n1,0,45,0\n"
    keys = read_keyframes(write(tmp_path / "r.csv", text), degrees=True)
    assert same_rotations(keys.rotations, Rotation.from_rotvec([[0, 0, np.pi / 2], [0, np.pi / 4, 0]]))
    text = "t,e1,e2,e3\n0,10,20,30\n1,-40,5,60\n"
    keys = read_keyframes(write(tmp_path / "e.csv", text), euler="ZYX", degrees=True)
    assert same_rotations(keys.rotations, Rotation.from_euler("ZYX", [[10, 20, 30], [-40, 5, 60]], degrees=True))


def test_spatial_angular_velocities_are_returned_in_the_body_frame(tmp_path, rotations):
    w_spatial = np.array([[1.0, 2, 3], [0, 0, 1], [0.5, -1, 0], [2, 0, 0]])
    lines = ["t,qw,qx,qy,qz,wx,wy,wz"]
    for t, q, w in zip(range(4), rotations.as_quat(), w_spatial):
        lines.append(",".join(repr(float(x)) for x in [t, q[3], q[0], q[1], q[2], *w]))
    path = write(tmp_path / "w.csv", "\n".join(lines))
    body = read_keyframes(path, frame="spatial").angular_velocities
    assert np.allclose(rotations.apply(body), w_spatial, atol=1e-14)
    assert np.array_equal(read_keyframes(path).angular_velocities, w_spatial)


def test_json_records_and_columns_give_the_same_keyframes(tmp_path, rotations):
    q = rotations.as_quat()
    records = [{"t": float(i), "qw": q[i, 3], "qx": q[i, 0], "qy": q[i, 1], "qz": q[i, 2], "px": i, "py": 0, "pz": -i} for i in range(4)]
    columns = {name: [r[name] for r in records] for name in records[0]}
    a = read_keyframes(write(tmp_path / "a.json", json.dumps(records, indent=1)))
    b = read_keyframes(write(tmp_path / "b.json", json.dumps(columns)))
    for keys in (a, b):
        assert same_rotations(keys.rotations, rotations)
        assert np.array_equal(keys.positions, [[i, 0, -i] for i in range(4)])


def where(path, line, column):
    return f"{path}:{line}:{column}: "


@pytest.mark.parametrize(
    "text, line, column, words",
    [
        ("t,rx,ry,rz\n0,0,0,0\n1,0,abc,0\n", 3, 5, "'abc' is not a number"),
        ("t,rx,ry,rz\n0,0,0,0\n1,0, ,0\n", 3, 5, "missing value"),
        ("t,rx,ry,rz\n0,0,0,0\n1,0,inf,0\n", 3, 5, "not finite"),
        ("t,rx,ry,rz\n0,0,0,0\n  0,0,0,0\n", 3, 3, "not after the previous time"),
        ("t,rx,ry,rz\n0,0,0,0\n1,0,0\n", 3, 1, "3 fields"),
        ("t,qw,qx,qy,qz\n0,1,0,0,0\n1,2,0,0,0\n", 3, 3, "norm"),
        ("t,rx,rx,rz\n", 1, 6, "appears twice"),
    ],
)
def test_csv_errors_name_line_and_column(tmp_path, text, line, column, words):
    path = write(tmp_path / "bad.csv", text)
    with pytest.raises(InputError) as error:
        read_keyframes(path)
    assert str(error.value).startswith(where(path, line, column))
    assert words in str(error.value)


def position_of(text, token):
    """1-based line and column of the last occurrence of ``token`` in ``text``."""
    offset = text.rindex(token)
    line = text.count("\n", 0, offset) + 1
    return line, offset - (text.rfind("\n", 0, offset) + 1) + 1


@pytest.mark.parametrize(
    "text, token, words",
    [
        ('[{"t": 0, "rx": 0, "ry": 0, "rz": 0},\n {"t": 1, "rx": 0, "ry": "x", "rz": 0}]', '"x"', "expected a number"),
        ('[{"t": 0, "rx": 0, "ry": 0, "rz": 0},\n {"t": 1, "rx": 0, "ry": 0, "rz": null}]', "null", "missing value"),
        ('[{"t": 0, "rx": 0, "ry": 0, "rz": 0},\n {"t": 1, "rx": 0, "ry": 0}]', '{"t": 1', "missing value"),
        ('[{"t": 0, "rx": 0, "ry": 0, "rz": 0},\n {"t": 1, "rx": 0, "ry": 0 "rz": 0}]', '"rz"', "invalid JSON"),
        ('{"t": [0, 1], "rx": [0, 0], "ry": [0, 0], "rz": [0, true]}', "true", "expected a number"),
        ('{"t": [0, 1], "rx": [0], "ry": [0, 0], "rz": [0, 0]}', '{"t"', "differ in length"),
        ('{"t": [0, -1], "rx": [0, 0], "ry": [0, 0], "rz": [0, 0]}', "-1", "not after"),
        ('[{"t": 0, "rx": 0, "ry": 0, "rz": 0},\n 5]', "5", "an object per keyframe"),
        ('[{"t": 0, "rx": 0, "ry": 0, "rz": 1e999}, {"t": 1, "rx": 0, "ry": 0, "rz": 0}]', "1e999", "not finite"),
    ],
)
def test_json_errors_name_line_and_column(tmp_path, text, token, words):
    path = write(tmp_path / "bad.json", text)
    with pytest.raises(InputError) as error:
        read_keyframes(path)
    assert str(error.value).startswith(where(path, *position_of(text, token))), str(error.value)
    assert words in str(error.value)


@pytest.mark.parametrize(
    "text, options, words",
    [
        ("x,rx,ry,rz\n0,0,0,0\n1,0,0,0\n", {}, "no 't' column"),
        ("t,rx,ry\n0,0,0\n1,0,0\n", {}, "missing rz"),
        ("t,rx,ry,rz,qw,qx,qy,qz\n0,0,0,0,1,0,0,0\n1,0,0,0,1,0,0,0\n", {}, "given twice"),
        ("t,a\n0,0\n1,0\n", {}, "no orientation columns"),
        ("t,e1,e2,e3\n0,0,0,0\n1,0,0,0\n", {}, "need --euler"),
        ("t,rx,ry,rz\n0,0,0,0\n1,0,0,0\n", {"euler": "xyz"}, "needs columns e1,e2,e3"),
        ("t,rx,ry,rz\n0,0,0,0\n", {}, "at least 2 keyframes"),
        ("t,rx,ry,rz,vx,vy,vz\n0,0,0,0,0,0,0\n1,0,0,0,0,0,0\n", {}, "need positions"),
        ("", {}, "no header"),
    ],
)
def test_file_level_errors_name_the_file(tmp_path, text, options, words):
    path = write(tmp_path / "bad.csv", text)
    with pytest.raises(InputError) as error:
        read_keyframes(path, **options)
    assert str(error.value).startswith(f"{path}: ") and words in str(error.value)


def test_unreadable_and_unknown_files(tmp_path):
    with pytest.raises(InputError, match="No such file"):
        read_keyframes(str(tmp_path / "missing.csv"))
    with pytest.raises(InputError, match="extension '.txt'"):
        read_keyframes(write(tmp_path / "k.txt", "t,rx,ry,rz\n"))
    (tmp_path / "binary.csv").write_bytes(b"t,rx\n\xff\xfe\n")
    with pytest.raises(InputError, match="not UTF-8"):
        read_keyframes(str(tmp_path / "binary.csv"))


def test_times_files(tmp_path):
    assert read_times(write(tmp_path / "a.json", "[0.5, 0, 2]"), 0.0, 2.0).tolist() == [0.5, 0.0, 2.0]
    assert read_times(write(tmp_path / "b.csv", "t\n1\n0.25\n"), 0.0, 2.0).tolist() == [1.0, 0.25]
    assert read_times(write(tmp_path / "c.json", '{"t": [1.5]}'), 0.0, 2.0).tolist() == [1.5]
    path = write(tmp_path / "d.csv", "t\n1\n2.5\n")
    with pytest.raises(InputError) as error:
        read_times(path, 0.0, 2.0)
    assert str(error.value).startswith(f"{path}:3:1: ") and "outside" in str(error.value)
    with pytest.raises(InputError, match="no times"):
        read_times(write(tmp_path / "e.json", "[]"), 0.0, 1.0)


def test_written_numbers_read_back_to_the_same_doubles(rng):
    block = np.vstack([rng.normal(size=(50, 3)) * 10.0 ** rng.integers(-300, 300, size=(50, 3)), [[0.1, 1 / 3, -2e-308]]])
    for kind in ("csv", "json"):
        stream = io.StringIO()
        writer = TableWriter(stream, ("a", "b", "c"), kind)
        writer.write(block[:20])
        writer.write(block[20:])
        writer.close()
        text = stream.getvalue()
        if kind == "csv":
            lines = text.splitlines()
            assert lines[0] == "a,b,c"
            back = np.array([[float(x) for x in line.split(",")] for line in lines[1:]])
        else:
            back = np.array([[r["a"], r["b"], r["c"]] for r in json.loads(text)])
        assert np.array_equal(back, block)


def test_atomic_output_leaves_nothing_on_error(tmp_path):
    target = tmp_path / "out.csv"
    with pytest.raises(RuntimeError):
        with atomic_output(str(target)) as temporary, open(temporary, "w") as f:
            f.write("half")
            raise RuntimeError("boom")
    assert os.listdir(tmp_path) == []
    target.write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_output(str(target)) as temporary:
            raise RuntimeError("boom")
    assert target.read_text() == "old" and os.listdir(tmp_path) == ["out.csv"]
    with atomic_output(str(target)) as temporary, open(temporary, "w") as f:
        f.write("new")
    assert target.read_text() == "new" and os.listdir(tmp_path) == ["out.csv"]
    with pytest.raises(OutputError, match="cannot write"):
        with atomic_output(str(tmp_path / "no" / "out.csv")):
            pass
