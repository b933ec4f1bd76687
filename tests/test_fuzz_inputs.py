"""Fuzzing the keyframe readers and the CLI: every input gives a result or one clear error line.

Inputs are random bytes, random text, and valid keyframe files with random damage (cells
replaced by hostile values, rows cut, bytes flipped), in CSV and JSON; files of thousands of
keyframes with one damaged line; keyframes at large absolute times (timestamps); and the command
stopped by a signal at a random moment. The readers must return
keyframes or raise ``ValueError`` (``InputError``) with a one-line message naming the file; the
CLI must exit 0 or 2, print exactly one ``riemcubic: error:`` line on error, and leave no output
file (nor a temporary one) behind. ``RIEMCUBIC_PROPERTIES=slow`` runs many more cases.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cli_files import csv_text, keyframe_columns
from riemcubic.cli import main
from riemcubic.keyframe_files import read_keyframes, read_times

SLOW = os.environ.get("RIEMCUBIC_PROPERTIES", "fast") == "slow"
profile = settings(
    max_examples=int(os.environ.get("RIEMCUBIC_SLOW_FUZZ_EXAMPLES", "5000")) if SLOW else 150,
    deadline=None,
    derandomize=not SLOW,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

HOSTILE_CELLS = [
    "", " ", "nan", "NaN", "inf", "-inf", "1e400", "-1e400", "1e-400", "0x10", "1_0", "١", "½", "--1", "1e", ".",
    "true", "null", '"1"', "9" * 400, "9" * 5000, "\x00", "\u2028", "1,2", "\r", "#", "t", "qw",
]
HOSTILE_JSON = [
    "null", "true", '"1.0"', "[]", "{}", "[1]", "1e400", "-1e400", "9" * 400, "9" * 5000, "NaN", "Infinity",
    "-Infinity", '"\\n"', "[" * 2000 + "]" * 2000, '{"a": 1}', "0", "-0", "1E-400",
]
COLUMN_NAMES = ["t", "qw", "qx", "qy", "qz", "rx", "ry", "rz", "e1", "e2", "e3", "wx", "wy", "wz", "px", "py", "pz",
                "vx", "vy", "vz", "", " t", "t\n", "q w", "\x00"]


def valid_columns(rng: np.random.Generator, n: int) -> dict:
    from scipy.spatial.transform import Rotation

    times = np.cumsum(rng.uniform(0.1, 1.0, n))
    rotations = Rotation.from_rotvec(rng.normal(size=(n, 3)))
    w = rng.normal(size=(n, 3)) if rng.random() < 0.5 else None
    p = rng.normal(size=(n, 3)) if rng.random() < 0.3 else None
    return keyframe_columns(rotations=rotations, times=times, w=w, positions=p)


@st.composite
def damaged_csv(draw) -> bytes:
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    columns = valid_columns(rng, draw(st.integers(0, 6)))
    lines = csv_text(columns).splitlines()
    for _ in range(draw(st.integers(0, 3))):
        kind = draw(st.sampled_from(["cell", "header", "drop", "duplicate", "truncate", "comment"]))
        if not lines:
            break
        row = draw(st.integers(0, len(lines) - 1))
        fields = lines[row].split(",")
        if kind in ("cell", "header"):
            row = 0 if kind == "header" else row
            fields = lines[row].split(",")
            fields[draw(st.integers(0, len(fields) - 1))] = draw(
                st.sampled_from(COLUMN_NAMES if kind == "header" else HOSTILE_CELLS)
            )
            lines[row] = ",".join(fields)
        elif kind == "drop":
            del fields[draw(st.integers(0, len(fields) - 1))]
            lines[row] = ",".join(fields)
        elif kind == "duplicate":
            lines.insert(row, lines[row])
        elif kind == "truncate":
            lines[row] = lines[row][: draw(st.integers(0, len(lines[row])))]
        else:
            lines.insert(row, "# " + lines[row])
    data = bytearray("\n".join(lines).encode())
    if data and draw(st.booleans()):
        data[draw(st.integers(0, len(data) - 1))] = draw(st.integers(0, 255))
    return bytes(data)


@st.composite
def damaged_json(draw) -> bytes:
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    columns = valid_columns(rng, draw(st.integers(0, 6)))
    n = len(columns["t"])
    records = [{name: float(values[i]) for name, values in columns.items()} for i in range(n)]
    root = records if draw(st.booleans()) else {name: [float(x) for x in v] for name, v in columns.items()}
    text = json.dumps(root)
    # Replace one number literal by something hostile, or cut the text, or flip a byte.
    kind = draw(st.sampled_from(["value", "cut", "byte", "none"]))
    if kind == "value" and n:
        literal = json.dumps(float(columns["t"][draw(st.integers(0, n - 1))]))
        text = text.replace(literal, draw(st.sampled_from(HOSTILE_JSON)), 1)
    elif kind == "cut":
        text = text[: draw(st.integers(0, len(text)))]
    data = bytearray(text.encode())
    if kind == "byte" and data:
        data[draw(st.integers(0, len(data) - 1))] = draw(st.integers(0, 255))
    return bytes(data)


def file_inputs():
    return st.one_of(
        st.tuples(st.sampled_from([".csv", ".json"]), st.binary(max_size=300)),
        st.tuples(st.sampled_from([".csv", ".json"]), st.text(max_size=300).map(str.encode)),
        st.tuples(st.just(".csv"), damaged_csv()),
        st.tuples(st.just(".json"), damaged_json()),
    )


def write(folder: str, ext: str, data: bytes) -> str:
    path = os.path.join(folder, "keys" + ext)
    with open(path, "wb") as f:
        f.write(data)
    return path


def assert_clear(error: ValueError) -> None:
    message = str(error)
    assert message and "\n" not in message and "\r" not in message, repr(message)


@profile
@given(file_inputs(), st.sampled_from([None, "ZYX"]), st.booleans(), st.sampled_from(["body", "spatial"]))
def test_readers_give_keyframes_or_a_one_line_value_error(entry, euler, degrees, frame):
    ext, data = entry
    with tempfile.TemporaryDirectory() as folder:
        path = write(folder, ext, data)
        try:
            keyframes = read_keyframes(path, euler=euler, degrees=degrees, frame=frame)
        except ValueError as error:
            assert_clear(error)
            assert str(error).startswith(path), str(error)
        else:
            assert keyframes.times.size >= 2 and np.all(np.diff(keyframes.times) > 0)
            assert len(keyframes.rotations) == keyframes.times.size
        try:
            times = read_times(path, 0.0, 10.0)
        except ValueError as error:
            assert_clear(error)
        else:
            assert np.all((times >= 0) & (times <= 10))


CLI_OPTIONS = [
    ["--rate", "7"], ["--samples", "5"], ["--rate", "1e300"], ["--samples", "1"], ["--rate", "nan"], ["--bc", "periodic", "--samples", "3"],
    ["--bc", "clamped", "--samples", "3"], ["--euler", "ZYX", "--samples", "3"], ["--frame", "spatial", "--samples", "3"],
]


def run_cli(folder: str, argv: list[str], capsys) -> None:
    out = os.path.join(folder, "out" + (".json" if "json" in argv[-1] else ".csv"))
    code = main(["interpolate", argv[0], "-o", out, *argv[1:-1]])
    err = capsys.readouterr().err
    assert code in (0, 2)
    left = sorted(set(os.listdir(folder)) - {os.path.basename(argv[0])})
    if code == 2:
        lines = err.splitlines()
        assert len(lines) == 1 and lines[0].startswith("riemcubic: error: "), err
        assert left == [], left  # nothing written, no temporary file left
    else:
        assert left == [os.path.basename(out)]


@settings(profile, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(entry=file_inputs(), options=st.sampled_from(CLI_OPTIONS), out_ext=st.sampled_from([".csv", ".json"]))
def test_cli_exits_0_or_2_with_one_error_line_and_no_partial_output(capsys, entry, options, out_ext):
    ext, data = entry
    with tempfile.TemporaryDirectory() as folder:
        path = write(folder, ext, data)
        run_cli(folder, [path, *options, out_ext], capsys)


def test_cli_process_never_exits_1_on_broken_files(tmp_path):
    """The console entry point itself, as a user runs it, on a few broken files."""
    broken = {
        "a.csv": b"t,qw,qx,qy,qz\n0,1,0,0,0\n1,1,0,0,\xff\n",
        "b.json": b'{"t": [0, 1], "qw": [1, 1e999], "qx": [0, 0], "qy": [0, 0], "qz": [0, 0]}',
        "c.json": b"[" * 100_000,
        "d.csv": b"",
        "e.json": b'{"t": [0, 1], "qw": [1, ' + b"9" * 400 + b'], "qx": [0, 0], "qy": [0, 0], "qz": [0, 0]}',
        "f.json": b'{"t": [0, ' + b"9" * 5000 + b'], "qw": [1, 1], "qx": [0, 0], "qy": [0, 0], "qz": [0, 0]}',
        "g.json": b'{"t\\n": [0, 1], "qw": [1, 1], "qx": [0, 0], "qy": [0, 0], "qz": [0, 0]}',
    }
    for name, data in broken.items():
        (tmp_path / name).write_bytes(data)
        run = subprocess.run(
            [sys.executable, "-m", "riemcubic", "interpolate", str(tmp_path / name), "-o", str(tmp_path / "o.csv"), "--rate", "2"],
            capture_output=True,
            text=True,
        )
        assert run.returncode == 2, (name, run.stderr)
        assert len(run.stderr.splitlines()) == 1 and run.stderr.startswith("riemcubic: error: "), run.stderr
        assert name in run.stderr, run.stderr
        assert not (tmp_path / "o.csv").exists()


def test_absurd_sample_counts_are_refused_before_writing(tmp_path, capsys):
    keys = tmp_path / "k.csv"
    keys.write_text(csv_text(keyframe_columns()))
    for options in (["--rate", "1e300"], ["--samples", str(10**13)]):
        run_cli(str(tmp_path), [str(keys), *options, ".csv"], capsys)
    assert not (tmp_path / "out.csv").exists()


@st.composite
def large_absolute_times(draw):
    """Keyframes far from t = 0 (timestamps), with steps that the doubles there may or may not resolve."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    start = draw(st.sampled_from([1e6, 1.7e9, 2.0**52, 1.7e15, 1e16, 1e17])) * draw(st.sampled_from([1, -1]))
    steps = 10.0 ** rng.uniform(-3, 2, draw(st.integers(1, 5)))
    columns = valid_columns(rng, steps.size + 1)
    columns["t"] = start + np.concatenate([[0.0], np.cumsum(steps)])
    options = draw(st.sampled_from([["--rate", "10"], ["--rate", "0.25"], ["--rate", "1e4"], ["--samples", "7"], ["--samples", "2000"]]))
    return columns, options


@settings(profile, max_examples=60 if not SLOW else profile.max_examples, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(case=large_absolute_times())
def test_large_absolute_times_give_distinct_increasing_times_or_one_error(capsys, case):
    columns, options = case
    with tempfile.TemporaryDirectory() as folder:
        path = os.path.join(folder, "keys.csv")
        with open(path, "w") as f:
            f.write(csv_text(columns))
        run_cli(folder, [path, *options, "--force", ".csv"], capsys)
        out = os.path.join(folder, "out.csv")
        if os.path.exists(out):
            with open(out) as f:
                t = np.array([float(line.partition(",")[0]) for line in f.read().splitlines()[1:]])
            assert np.all(np.diff(t) > 0) and t[0] == columns["t"][0] and t[-1] <= columns["t"][-1], t


@st.composite
def large_damaged_file(draw) -> tuple[str, bytes, int | None]:
    """A file of thousands of keyframes, one line per keyframe, with at most one damaged data line.

    Returns the extension, the bytes and the damaged line (1-based), which any error must name.
    """
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    n = draw(st.integers(1000, 4000))
    columns = valid_columns(rng, n)
    ext = draw(st.sampled_from([".csv", ".json"]))
    if ext == ".csv":
        lines = csv_text(columns).splitlines()
        first_data = 2
    else:
        lines = ["["] + [json.dumps({name: float(v[i]) for name, v in columns.items()}) + "," for i in range(n)] + ["]"]
        lines[-2] = lines[-2][:-1]
        first_data = 2
    damaged = None
    if draw(st.booleans()):
        row = draw(st.integers(0, n - 1))
        line = lines[row + first_data - 1]
        hostile = draw(st.sampled_from(HOSTILE_CELLS if ext == ".csv" else HOSTILE_JSON))
        if ext == ".csv":
            fields = line.split(",")
            fields[draw(st.integers(0, len(fields) - 1))] = hostile
            line = ",".join(fields)
        else:
            literal = json.dumps(float(columns["t"][row]))
            line = line.replace(literal, hostile, 1)
        lines[row + first_data - 1] = line
        damaged = row + first_data
    return ext, ("\n".join(lines) + "\n").encode(), damaged


@settings(profile, max_examples=40 if not SLOW else profile.max_examples)
@given(entry=large_damaged_file())
def test_large_files_read_or_name_the_damaged_line(entry):
    ext, data, damaged = entry
    with tempfile.TemporaryDirectory() as folder:
        path = write(folder, ext, data)
        try:
            keyframes = read_keyframes(path)
        except ValueError as error:
            assert_clear(error)
            message = str(error)
            assert damaged is not None, message
            # A damaged time can also be caught as out of order, on the line after it.
            assert message.startswith(f"{path}:{damaged}:") or message.startswith(f"{path}:{damaged + 1}:"), (damaged, message)
        else:
            assert np.all(np.diff(keyframes.times) > 0)


SIGNAL_JOB = ["--samples", "2000000"]


@settings(profile, max_examples=3 if not SLOW else 30)
@given(number=st.sampled_from([signal.SIGTERM, signal.SIGHUP, signal.SIGINT]), delay=st.floats(0.0, 1.5))
def test_signals_at_any_moment_leave_the_output_whole_or_absent(number, delay):
    """The command run as users run it, stopped at a random moment: no temporary file survives."""
    with tempfile.TemporaryDirectory() as folder:
        keys = os.path.join(folder, "keys.csv")
        with open(keys, "w") as f:
            f.write(csv_text(keyframe_columns()))
        out = os.path.join(folder, "out.csv")
        process = subprocess.Popen(
            [sys.executable, "-m", "riemcubic", "interpolate", keys, "-o", out, *SIGNAL_JOB],
            stderr=subprocess.PIPE,
            text=True,
        )
        time.sleep(delay)
        process.send_signal(number)
        _, err = process.communicate(timeout=120)
        # Before Python installs its handlers the signal's default action ends the process (-number).
        assert process.returncode in (128 + number, -number, 130 if number == signal.SIGINT else None, 0), (process.returncode, err)
        assert sorted(os.listdir(folder)) == (["keys.csv", "out.csv"] if process.returncode == 0 else ["keys.csv"]), err
        if process.returncode > 0:
            assert len(err.splitlines()) == 1, err
