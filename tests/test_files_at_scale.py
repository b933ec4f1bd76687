"""Files at scale and at the edges: linear readers, large absolute times, huge outputs, signals, warnings.

No test here is timed: reading speed is measured by ``benchmarks/readers.py``. What is tested is
what makes the readers linear (one pass over the file, positions worked out only for an error,
memory a small multiple of the file's size) and what the command does at the edges.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
import tracemalloc
import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cli_files import ROTATIONS, csv_text, keyframe_columns, read_output, write_keyframes
from riemcubic import keyframe_files, output_files
from riemcubic.cli import main
from riemcubic.keyframe_files import InputError, read_keyframes


def many_keyframes(n: int, seed: int = 1) -> dict:
    rng = np.random.default_rng(seed)
    return keyframe_columns(rotations=Rotation.random(n, random_state=rng), times=np.cumsum(rng.uniform(0.5, 1.5, n)), w=rng.normal(size=(n, 3)))


def write_form(path, columns: dict, form: str) -> str:
    """The keyframes as CSV, JSON records (one per line) or a JSON object of lists."""
    if form == "csv":
        path.write_text(csv_text(columns))
    elif form == "records":
        n = len(columns["t"])
        path.write_text("[\n" + ",\n".join(json.dumps({k: float(v[i]) for k, v in columns.items()}) for i in range(n)) + "\n]\n")
    else:
        path.write_text(json.dumps({k: [float(x) for x in v] for k, v in columns.items()}))
    return str(path)


FORMS = [("csv", ".csv"), ("records", ".json"), ("columns", ".json")]


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("riemcubic: error: "), err
    return lines[0][len("riemcubic: error: ") :]


# 1. Reading is linear in the file's size.


class CountingPositions(keyframe_files._TextPositions):
    calls = 0

    def __call__(self, offset):
        CountingPositions.calls += 1
        return super().__call__(offset)


@pytest.mark.parametrize("form, ext", FORMS)
def test_positions_are_worked_out_only_for_an_error(tmp_path, monkeypatch, form, ext):
    """A reader that found every cell's line as it went (the quadratic JSON reader did) fails this."""
    passes = []
    lines = keyframe_files._lines
    monkeypatch.setattr(keyframe_files, "_lines", lambda path: passes.append(path) or lines(path))
    monkeypatch.setattr(keyframe_files, "_TextPositions", CountingPositions)
    columns = many_keyframes(3000)
    CountingPositions.calls = 0
    keys = read_keyframes(write_form(tmp_path / f"k{ext}", columns, form))
    assert np.array_equal(keys.times, columns["t"])
    assert CountingPositions.calls == 0 and len(passes) == (form == "csv")
    columns["wy"] = np.array([*columns["wy"][:-1], np.inf])
    path = write_form(tmp_path / f"bad{ext}", columns, form)
    passes.clear()
    with pytest.raises(InputError, match="column 'wy': (inf|Infinity) is not finite"):
        read_keyframes(path)
    # One pass to read, and for the message at most one more (CSV) or one bisection (JSON).
    assert CountingPositions.calls <= 1 and len(passes) <= 2 * (form == "csv")


@pytest.mark.parametrize("form, ext", FORMS)
def test_reading_takes_memory_a_small_multiple_of_the_file(tmp_path, form, ext):
    path = write_form(tmp_path / f"k{ext}", many_keyframes(8000), form)
    tracemalloc.start()
    try:
        read_keyframes(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    # A Python object per cell (the readers before held several) takes over ten times the file.
    assert peak < 3 * os.path.getsize(path), (peak, os.path.getsize(path))


# 2. Large absolute times.


def test_sample_spacing_below_the_doubles_is_refused(tmp_path, capsys):
    keys = write_keyframes(tmp_path / "k.csv", times=np.array([1e16, 1e16 + 2, 1e16 + 4, 1e16 + 6, 1e16 + 8]))
    out = tmp_path / "out.csv"
    assert main(["interpolate", keys, "-o", str(out), "--rate", "10"]) == 2
    message = one_error_line(capsys)
    assert "samples 0.1 s apart" in message and "doubles are 2.0 s apart" in message, message
    assert main(["interpolate", keys, "-o", str(out), "--samples", "9"]) == 2
    assert "doubles are 2.0 s apart" in one_error_line(capsys)
    assert not out.exists()
    assert main(["interpolate", keys, "-o", str(out), "--rate", "0.5"]) == 0
    assert read_output(out)["t"].tolist() == [1e16 + 2 * k for k in range(5)]


def test_microsecond_timestamps_give_distinct_increasing_times_or_an_error(tmp_path, capsys):
    keys = write_keyframes(tmp_path / "k.csv", times=1.7e15 + np.array([0.0, 1.0, 2.5, 3.0, 4.0]))
    out = tmp_path / "out.csv"
    assert main(["interpolate", keys, "-o", str(out), "--rate", "10"]) == 2
    assert "doubles are 0.25 s apart" in one_error_line(capsys)
    assert main(["interpolate", keys, "-o", str(out), "--rate", "4"]) == 0
    t = read_output(out)["t"]
    assert np.array_equal(t, 1.7e15 + np.arange(17) / 4)


def test_rounding_that_repeats_a_time_is_refused_while_writing(tmp_path, capsys):
    """Samples exactly one double spacing apart, from an odd time below 2^53: the sums round to even, twice to the same double."""
    start = 2.0**53 - 1
    keys = write_keyframes(tmp_path / "k.csv", times=np.array([start, start + 21, start + 41, start + 61, start + 101]))
    out = tmp_path / "out.csv"
    assert main(["interpolate", keys, "-o", str(out), "--rate", "0.5"]) == 2
    assert "the sample times would repeat" in one_error_line(capsys)
    assert sorted(os.listdir(tmp_path)) == ["k.csv"]


def test_splines_run_in_time_from_the_first_keyframe(tmp_path):
    """Keyframes shifted by a Unix time give the same motion, bit for bit.

    The shifted keyframe times are exact (multiples of 2^-22 under 2^32), but the written sample
    times 2^31 + k/10 are rounded by up to 1.2e-7 s: splines in absolute time, evaluated there,
    differ from the unshifted ones by about 1e-8.
    """
    shift = 2.0**31
    times = np.array([0.0, 0.75, 1.5, 2.0, 3.125])
    base = write_keyframes(tmp_path / "base.csv", times=times)
    shifted = write_keyframes(tmp_path / "shifted.csv", times=times + shift)
    assert main(["interpolate", base, "-o", str(tmp_path / "a.csv"), "--rate", "10"]) == 0
    assert main(["interpolate", shifted, "-o", str(tmp_path / "b.csv"), "--rate", "10"]) == 0
    a, b = read_output(tmp_path / "a.csv"), read_output(tmp_path / "b.csv")
    assert np.array_equal(b["t"], shift + np.arange(a["t"].size) / 10.0)
    for name in ("qw", "qx", "qy", "qz", "wx", "wy", "wz", "ax", "ay", "az"):
        assert np.array_equal(a[name], b[name]), name


def test_times_that_read_as_the_same_double_say_so(tmp_path):
    path = tmp_path / "k.csv"
    path.write_text("t,rx,ry,rz\n1700000000000000.0,0,0,0\n1700000000000000.1,0,0,0\n")
    with pytest.raises(InputError) as error:
        read_keyframes(str(path))
    assert str(error.value).startswith(f"{path}:3:1: ") and "doubles near 1700000000000000.0 are 0.25 apart" in str(error.value)


# 3. The size of the output is estimated first.


def test_a_huge_output_is_refused_with_its_estimate(tmp_path, capsys):
    keys = write_keyframes(tmp_path / "k.csv")
    out = tmp_path / "out.csv"
    assert main(["interpolate", keys, "-o", str(out), "--rate", "1e9"]) == 2
    message = one_error_line(capsys)
    assert re.search(r"3\.1e\+09 rows \(about \d+ GB\), more than 1e\+09; add --force", message), message
    assert sorted(os.listdir(tmp_path)) == ["k.csv"]


def test_the_row_bound_yields_to_force(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(output_files, "MAX_ROWS", 100)
    keys = write_keyframes(tmp_path / "k.csv")
    out = tmp_path / "out.json"
    assert main(["interpolate", keys, "-o", str(out), "--samples", "101"]) == 2
    assert "101 rows" in one_error_line(capsys) and not out.exists()
    assert main(["interpolate", keys, "-o", str(out), "--samples", "101", "--force"]) == 0
    assert read_output(out)["t"].size == 101


def test_an_output_beyond_the_free_space_is_refused(tmp_path, capsys, monkeypatch):
    real = os.statvfs

    class Full:
        f_bavail, f_frsize = 10, 4096

    monkeypatch.setattr(output_files.os, "statvfs", lambda path: Full if os.path.samefile(path, tmp_path) else real(path))
    keys = write_keyframes(tmp_path / "k.csv")
    assert main(["interpolate", keys, "-o", str(tmp_path / "out.csv"), "--samples", "1000"]) == 2
    assert "more than the 41 kB free there" in one_error_line(capsys)
    assert main(["interpolate", keys, "-o", str(tmp_path / "out.csv"), "--samples", "100"]) == 0


@pytest.mark.parametrize("ext", [".csv", ".json"])
def test_the_size_estimate_is_close(tmp_path, ext):
    keys = write_keyframes(tmp_path / "k.csv", positions=np.random.default_rng(3).normal(size=(5, 3)))
    out = tmp_path / f"out{ext}"
    assert main(["interpolate", keys, "-o", str(out), "--samples", "5000"]) == 0
    rows = np.column_stack(list(read_output(out).values()))
    estimate = output_files.estimated_size(tuple(read_output(out)), ext[1:], rows[::400], len(rows))
    assert abs(estimate / os.path.getsize(out) - 1) < 0.05, (estimate, os.path.getsize(out))


# 4. SIGTERM and SIGHUP clean up as Ctrl-C does.


@pytest.mark.parametrize("number", [signal.SIGTERM, signal.SIGHUP])
def test_terminating_signals_leave_no_temporary_file(tmp_path, capsys, number):
    keys = write_keyframes(tmp_path / "k.csv")
    stop = threading.Event()

    def signal_once_writing():
        while not stop.is_set():
            if any(name.endswith(".part.csv") for name in os.listdir(tmp_path)):
                os.kill(os.getpid(), number)
                return
            time.sleep(0.005)

    killer = threading.Thread(target=signal_once_writing)
    killer.start()
    try:
        # Millions of rows: writing lasts far longer than the killer takes to see the file.
        code = main(["interpolate", keys, "-o", str(tmp_path / "out.csv"), "--samples", "5000000"])
    finally:
        stop.set()
        killer.join()
    assert code == 128 + number
    assert capsys.readouterr().err == f"riemcubic: stopped by {signal.Signals(number).name}\n"
    assert sorted(os.listdir(tmp_path)) == ["k.csv"]
    assert signal.getsignal(number) is signal.SIG_DFL  # the handlers are put back


# 5. Warnings of numerical libraries never reach the user.


OVERFLOWING = {
    "positions.csv": "t,qw,qx,qy,qz,px,py,pz\n0,1,0,0,0,0,0,0\n1,1,0,0,0,1.7e308,0,0\n2,1,0,0,0,-1.7e308,0,0\n",
    "natural.csv": "t,qw,qx,qy,qz,px,py,pz\n0,1,0,0,0,0,0,0\n1,1,0,0,0,1e308,0,0\n2,1,0,0,0,1e308,0,0\n",
    "quaternion.csv": "t,qw,qx,qy,qz\n0,1,0,0,0\n1,1.7e308,1.7e308,0,0\n",
    "rotvec.csv": "t,rx,ry,rz\n0,0,0,0\n1,1e155,0,0\n",
    "spatial.csv": "t,qw,qx,qy,qz,wx,wy,wz\n0,0.9238795325112867,0,0,0.3826834323650898,1.7e308,1.7e308,0\n1,1,0,0,0,0,0,0\n",
}
EXPECTED = {"positions.csv": "3:11:", "natural.csv": "3:11:", "quaternion.csv": "3:3:", "rotvec.csv": "3:3:", "spatial.csv": "2:45:"}


@pytest.mark.parametrize("name", sorted(OVERFLOWING))
def test_values_near_the_largest_doubles_give_one_error_naming_the_cell(tmp_path, capsys, name):
    (tmp_path / name).write_text(OVERFLOWING[name])
    options = ["--frame", "spatial"] if name == "spatial.csv" else []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert main(["interpolate", str(tmp_path / name), "-o", str(tmp_path / "out.csv"), "--rate", "2", *options]) == 2
    assert one_error_line(capsys).startswith(f"{tmp_path / name}:{EXPECTED[name]}")
    assert [str(w.message) for w in caught] == []
    assert not (tmp_path / "out.csv").exists()


def test_the_command_prints_no_warning_lines(tmp_path):
    (tmp_path / "p.csv").write_text(OVERFLOWING["positions.csv"])
    run = subprocess.run(
        [sys.executable, "-W", "always", "-m", "riemcubic", "interpolate", str(tmp_path / "p.csv"), "-o", str(tmp_path / "o.csv"), "--rate", "2"],
        capture_output=True,
        text=True,
    )
    assert run.returncode == 2 and len(run.stderr.splitlines()) == 1, run.stderr


# 6. Numbers by the format's grammar, keys once, no internal offsets, -o not an input.


@pytest.mark.parametrize("cell", ["1_0", "\u0661", "\uff11", "1e", "0x10", "+-1", "1.2.3", "\u00bd"])
def test_csv_numbers_follow_the_grammar_not_float(tmp_path, cell):
    path = tmp_path / "k.csv"
    path.write_text(f"t,rx,ry,rz\n0,0,0,0\n1,0,{cell},0\n")
    with pytest.raises(InputError) as error:
        read_keyframes(str(path))
    assert str(error.value) == f"{path}:3:5: column 'ry': {cell!r} is not a number"


@pytest.mark.parametrize("cell", ["1", "-1.5", "+2.", ".5", "1E-3", " 0.7 ", '"3"'])
def test_csv_numbers_in_every_form_of_the_grammar(tmp_path, cell):
    path = tmp_path / "k.csv"
    path.write_text(f"t,rx,ry,rz\n0,0,0,0\n1,0,{cell},0\n")
    assert read_keyframes(str(path)).rotations[1].as_rotvec()[1] == pytest.approx(float(cell.strip().strip('"')))


@pytest.mark.parametrize(
    "text, token, key",
    [
        ('[{"t": 0, "rx": 0, "ry": 0, "rz": 0},\n {"t": 1, "rx": 0, "ry": 0, "rz": 0, "rx": 1}]', '"rx": 1', "rx"),
        ('{"t": [0, 1], "rx": [0, 0], "ry": [0, 0], "rz": [0, 0],\n "t": [2, 3]}', '"t": [2', "t"),
        ('[{"t": 0, "rx": 0, "ry": 0, "rz": 0, "x": {"a": 1,\n "a": 2}},\n {"t": 1, "rx": 0, "ry": 0, "rz": 0}]', '"a": 2', "a"),
    ],
)
def test_duplicate_json_keys_are_an_error_naming_the_key(tmp_path, text, token, key):
    path = tmp_path / "k.json"
    path.write_text(text)
    with pytest.raises(InputError) as error:
        read_keyframes(str(path))
    offset = text.index(token)
    line, column = text.count("\n", 0, offset) + 1, offset - (text.rfind("\n", 0, offset) + 1) + 1
    assert str(error.value) == f"{path}:{line}:{column}: duplicate key {key!r}"


@pytest.mark.parametrize("value, shown", [("[1]", "[1]"), ('{"a": [2, 3]}', '{"a": [2, 3]}'), ("true", "true")])
def test_json_errors_show_the_value_not_internal_offsets(tmp_path, value, shown):
    path = tmp_path / "k.json"
    path.write_text(f'[{{"t": 0, "qw": {value}, "qx": 0, "qy": 0, "qz": 0}}, {{"t": 1, "qw": 1, "qx": 0, "qy": 0, "qz": 0}}]')
    with pytest.raises(InputError) as error:
        read_keyframes(str(path))
    assert str(error.value) == f"{path}:1:17: column 'qw': expected a number, got {shown}"


def test_output_naming_an_input_is_refused(tmp_path, capsys):
    keys = write_keyframes(tmp_path / "k.csv")
    before = (tmp_path / "k.csv").read_text()
    (tmp_path / "at.csv").write_text("t\n0.5\n")
    os.symlink(tmp_path / "k.csv", tmp_path / "link.csv")
    for out, option in ((keys, "--rate"), (str(tmp_path / "." / "link.csv"), "--rate"), (str(tmp_path / "at.csv"), "--at")):
        value = str(tmp_path / "at.csv") if option == "--at" else "5"
        assert main(["interpolate", keys, "-o", out, option, value]) == 2
        assert "is the keyframe file" in one_error_line(capsys) or option == "--at"
    assert (tmp_path / "k.csv").read_text() == before and (tmp_path / "at.csv").read_text() == "t\n0.5\n"


def test_interval_errors_of_the_core_name_the_line(tmp_path, capsys):
    keys = write_keyframes(tmp_path / "k.csv", rotations=ROTATIONS[:2], times=np.array([0.0, 1e-300]))
    assert main(["interpolate", keys, "-o", str(tmp_path / "out.csv"), "--samples", "3"]) == 2
    assert one_error_line(capsys).startswith(f"{keys}:3:1: `times[1] - times[0]`")


def test_an_empty_angular_velocity_stays_an_error_at_its_cell(tmp_path):
    columns = keyframe_columns(w=np.ones((5, 3)))
    columns["wz"] = [None if i == 3 else x for i, x in enumerate(columns["wz"])]
    (tmp_path / "k.json").write_text(json.dumps({k: [None if x is None else float(x) for x in v] for k, v in columns.items()}))
    keys = read_keyframes(str(tmp_path / "k.json"))
    assert np.isnan(keys.angular_velocities[3, 2])
    assert keys.first_missing(keys.angular_velocities, ("wx", "wy", "wz"), range(5)).startswith(f"{tmp_path / 'k.json'}:1:")


class _Hangup(BaseException):
    pass


def test_a_stop_as_the_temporary_file_is_made_leaves_nothing_behind(tmp_path, monkeypatch):
    """A stop signal arriving just after the temporary file exists, before the block that removes
    it on unwinding is entered (a worker stopped as it starts writing), still unwinds through
    that block."""
    made = os.open

    def made_then_stopped(*args, **kwargs):
        result = made(*args, **kwargs)
        os.kill(os.getpid(), signal.SIGHUP)
        return result

    def hang_up(signum, frame):
        raise _Hangup()

    previous = signal.signal(signal.SIGHUP, hang_up)
    monkeypatch.setattr(output_files.os, "open", made_then_stopped)
    try:
        with pytest.raises(_Hangup):
            with output_files.atomic_output(str(tmp_path / "out.csv")) as temporary:
                with open(temporary, "w") as stream:
                    stream.write("t\n")
    finally:
        signal.signal(signal.SIGHUP, previous)
    assert os.listdir(tmp_path) == []
