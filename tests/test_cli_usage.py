"""The command line as a person meets it: many files at once, standard output, usage, the same
options on every command, numbers people read, angles that can only be degrees, and readers'
errors that show what the file has."""

import os
import re
import shutil
import signal
import subprocess
import sys
import time

import pytest
from cli_files import ROTATIONS, TIMES, W, csv_text, keyframe_columns, write_keyframes
from scipy.spatial.transform import Rotation
from test_plots import load_in_chromium

from riemcubic.cli import main


def one_error_line(capsys) -> str:
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("riemcubic: error: "), lines
    return lines[0][len("riemcubic: error: ") :]


def run(argv) -> int:
    return main([str(a) for a in argv])


def alone(tmp_path, keyframes, *options, ext="csv") -> bytes:
    """What ``riemcubic interpolate`` writes for one file to a file."""
    out = tmp_path / "alone" / f"{os.path.splitext(os.path.basename(keyframes))[0]}.{ext}"
    out.parent.mkdir(exist_ok=True)
    assert run(["interpolate", keyframes, "-o", out, *options]) == 0
    return out.read_bytes()


@pytest.fixture
def clips(tmp_path):
    folder = tmp_path / "clips"
    folder.mkdir()
    good = [write_keyframes(folder / "walk.csv"), write_keyframes(folder / "wave.csv", w=W)]
    bad = folder / "broken.csv"
    bad.write_text("t,qw,qx,qy,qz\n0,1,0,0,0\n1,1,zero,0,0\n")
    return good, str(bad)


def test_many_files_one_output_each_and_one_line_per_failure(tmp_path, clips, capsys):
    (walk, wave), bad = clips
    out = tmp_path / "out"
    assert run(["interpolate", walk, bad, wave, "-o", f"{out}/", "--rate", "20", "--workers", "2"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.splitlines() == [f"riemcubic: error: {bad}:3:5: column 'qx': 'zero' is not a number"]
    assert sorted(os.listdir(out)) == ["walk.csv", "wave.csv"]
    for path in (walk, wave):
        assert (out / os.path.basename(path)).read_bytes() == alone(tmp_path, path, "--rate", "20")


def test_a_folder_or_a_pattern_is_many_files(tmp_path, clips, capsys):
    (walk, wave), bad = clips
    os.remove(bad)
    folder = os.path.dirname(walk)
    assert run(["interpolate", folder, "-o", tmp_path / "a", "--samples", "9", "--format", "json"]) == 0
    assert run(["interpolate", os.path.join(folder, "wa*.csv"), "-o", tmp_path / "b", "--samples", "9", "--format", "json"]) == 0
    assert capsys.readouterr().err == ""
    for name in ("walk.json", "wave.json"):
        expected = alone(tmp_path, os.path.join(folder, name.replace("json", "csv")), "--samples", "9", ext="json")
        assert (tmp_path / "a" / name).read_bytes() == expected == (tmp_path / "b" / name).read_bytes()
    assert run(["interpolate", os.path.join(folder, "*.json"), "-o", tmp_path / "c", "--rate", "1"]) == 2
    assert "no file matches" in one_error_line(capsys)


def test_standard_output_takes_csv_or_json(tmp_path, clips, capsys):
    (walk, _), _ = clips
    for ext, options in (("csv", []), ("json", ["--format", "json"])):
        assert run(["interpolate", walk, "-o", "-", "--rate", "10", *options]) == 0
        captured = capsys.readouterr()
        assert captured.err == "" and captured.out.encode() == alone(tmp_path, walk, "--rate", "10", ext=ext)


@pytest.mark.parametrize(
    "argv, expected",
    [
        (["interpolate", "{walk}", "{wave}", "-o", "-", "--rate", "1"], "interpolate: several inputs need a folder"),
        (["interpolate", "{walk}", "-o", "{d}/m.csv", "--rate", "1", "--format", "json"], "interpolate: --format json, but -o {d}/m.csv names a .csv file"),
        (["interpolate", "{walk}", "-o", "{d}/m.csv", "--rate", "1", "--degrees", "--radians"], "not allowed with argument"),
        (["interpolate", "{walk}", "{wave}", "-o", "{walk}", "--rate", "1"], "{walk}: cannot make the output folder"),
        (["interpolate", "{walk}", "-o", "{d}/m/", "--rate", "1", "--workers", "0"], "argument --workers: must be a positive whole number or -1"),
    ],
)
def test_usage_errors_are_one_line(tmp_path, clips, capsys, argv, expected):
    (walk, wave), _ = clips
    names = {"walk": walk, "wave": wave, "d": tmp_path}
    assert run([a.format(**names) for a in argv]) == 2
    assert expected.format(**names) in one_error_line(capsys)
    assert not os.path.exists(tmp_path / "m.csv") and not os.path.exists(tmp_path / "m")


def test_a_reader_that_leaves_early_ends_the_command_quietly(tmp_path, clips):
    (walk, _), _ = clips
    command = [sys.executable, "-m", "riemcubic", "interpolate", walk, "-o", "-", "--samples", "300000"]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert process.stdout.readline().startswith(b"t,qw,qx,qy,qz")
    process.stdout.close()
    assert process.wait(timeout=60) == 141 and process.stderr.read() == b""


def test_no_command_prints_the_usage_on_stderr(capsys):
    assert main([]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.startswith("usage: riemcubic") and all(name in captured.err for name in ("interpolate", "compare", "plot", "demo"))


@pytest.mark.parametrize("command", ["interpolate", "compare", "plot"])
def test_every_keyframe_command_takes_the_same_reading_options(command, capsys):
    with pytest.raises(SystemExit):
        main([command, "--help"])
    text = capsys.readouterr().out
    for option in ("--bc", "--euler", "--degrees", "--radians", "--frame"):
        assert option in text


def test_compare_takes_the_end_conditions_and_prints_four_digits(tmp_path, capsys):
    closed = Rotation.concatenate([ROTATIONS[:-1], ROTATIONS[:1]])
    keys = write_keyframes(tmp_path / "loop.csv", rotations=closed, times=TIMES * 1.23456789)
    assert run(["compare", keys, "--bc", "periodic"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == f"{keys}: 5 keyframes on [0, 3.827] s"
    riemcubic_row = next(line for line in lines if line.startswith("riemcubic"))
    assert "periodic" in riemcubic_row
    numbers = [cell for line in lines[3:7] for cell in re.findall(r"\d[\d.e+-]*", line.split("  ", 1)[1])]
    assert numbers and all(len(re.sub(r"e.*|\D", "", number).lstrip("0")) <= 4 for number in numbers), lines


ANGLES = {
    "e.csv": ("t,e1,e2,e3\n0,0,0,0\n1,3,120,1\n", ["--euler", "ZYX"], "3:5: the Euler angle e2 = 120"),
    "r.csv": ("t,rx,ry,rz\n0,0,0,0\n1,5,-4,3\n", [], "3:3: the rotation vector's angle |(rx,ry,rz)| = 7.071"),
}


@pytest.mark.parametrize("name", sorted(ANGLES))
def test_angles_only_degrees_can_be_need_degrees_or_radians(tmp_path, capsys, name):
    text, options, expected = ANGLES[name]
    keys = tmp_path / name
    keys.write_text(text)
    out = tmp_path / "out.csv"
    assert run(["interpolate", keys, "-o", out, "--rate", "2", *options]) == 2
    message = one_error_line(capsys)
    assert message.startswith(f"{keys}:{expected}") and "--degrees" in message and "--radians" in message, message
    assert not out.exists()
    for units in ("--degrees", "--radians"):
        assert run(["interpolate", keys, "-o", out, "--rate", "2", *options, units]) == 0
    # Angles up to 2 pi read as radians as before.
    keys.write_text(text.replace("120", "6.2").replace("5,-4,3", "5,-3,2"))
    assert run(["interpolate", keys, "-o", out, "--rate", "2", *options]) == 0


def test_a_header_typo_lists_the_columns_found(tmp_path, capsys):
    columns = keyframe_columns()
    columns["qzz"] = columns.pop("qz")
    keys = tmp_path / "typo.csv"
    keys.write_text(csv_text(columns))
    assert run(["interpolate", keys, "-o", tmp_path / "out.csv", "--rate", "2"]) == 2
    assert one_error_line(capsys) == (
        f"{keys}: quaternions need columns qw,qx,qy,qz; missing qz (columns: 't', 'qw', 'qx', 'qy', 'qzz'); is 'qzz' meant?"
    )
    keys.write_text("t,quat_w,quat_x\n0,1,0\n1,1,0\n")
    assert run(["compare", keys]) == 2
    assert one_error_line(capsys).endswith("(columns: 't', 'quat_w', 'quat_x')")


@pytest.mark.parametrize("separator, name", [(";", "semicolons"), ("\t", "tabs")])
def test_a_file_separated_otherwise_is_named_as_such(tmp_path, capsys, separator, name):
    keys = tmp_path / "keys.csv"
    keys.write_text(csv_text(keyframe_columns()).replace(",", separator))
    assert run(["plot", keys, "-o", tmp_path / "p.png"]) == 2
    message = one_error_line(capsys)
    assert message.startswith(f"{keys}:1:1: the header is separated by {name}") and "comma-separated" in message
    assert not (tmp_path / "p.png").exists()


def test_the_cores_numbers_print_to_four_digits(tmp_path, capsys, monkeypatch):
    import riemcubic.trajectory
    from riemcubic import SolverError

    def failing(*args, **kwargs):  # the solver converges on any cheap data: its failure is simulated
        raise SolverError("the Hermite solve on interval 1 did not converge (residual 1.7579564172570166e0)")

    monkeypatch.setattr(riemcubic.trajectory, "RotationSpline", failing)
    keys = write_keyframes(tmp_path / "1e3.csv", w=W)
    assert run(["interpolate", keys, "-o", tmp_path / "out.csv", "--rate", "1"]) == 2
    assert one_error_line(capsys).endswith("1e3.csv (keyframes on line 3 and 4): the Hermite solve on interval 1 did not converge (residual 1.758)")
    assert run(["interpolate", keys, "-o", f"{tmp_path}/out/", "--rate", "1"]) == 2
    assert one_error_line(capsys) == f"{keys} (keyframes on line 3 and 4): the Hermite solve on interval 1 did not converge (residual 1.758)"


def test_table_numbers_take_more_digits_only_to_tell_values_apart():
    from riemcubic.comparison import _digits_that_tell_apart

    assert _digits_that_tell_apart([20.5166, 20.5186, 23.8798, 1e-15]) == ["20.517", "20.519", "23.88", "< 1e-12"]
    assert _digits_that_tell_apart([2.43199, 2.40472, 2.43199]) == ["2.432", "2.405", "2.432"]


@pytest.mark.parametrize("number, to", [(signal.SIGINT, "group"), (signal.SIGTERM, "command")])
def test_stopping_many_files_leaves_no_temporary_file(tmp_path, clips, number, to):
    (walk, wave), bad = clips
    out = tmp_path / "out"
    command = [sys.executable, "-m", "riemcubic", "interpolate", walk, wave, "-o", f"{out}/", "--samples", "5000000", "--workers", "2"]
    # A process group of its own, to signal the workers with the command as a terminal or a service manager does.
    process = subprocess.Popen(command, stderr=subprocess.PIPE, start_new_session=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        # Millions of rows: writing lasts far longer than this loop takes to see the files.
        while not (out.exists() and any(name.endswith(".part.csv") for name in os.listdir(out))):
            assert process.poll() is None, process.stderr.read()
            time.sleep(0.01)
        os.killpg(process.pid, number) if to == "group" else process.send_signal(number)
        assert process.wait(timeout=60) == (130 if number == signal.SIGINT else 128 + number)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
    stopped = "interrupted" if number == signal.SIGINT else f"stopped by {signal.Signals(number).name}"
    assert process.stderr.read().decode() == f"riemcubic: {stopped}\n"
    assert os.listdir(out) == []


def test_compare_draws_an_interactive_page_that_loads(tmp_path, capsys):
    pytest.importorskip("plotly")
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    keys = write_keyframes(tmp_path / "keys.csv")
    page = tmp_path / "compare.html"
    assert run(["compare", keys, "--plot", page]) == 0
    assert "SLERP (piecewise): impulse in w'" in page.read_text()
    if browser is None:
        pytest.skip("headless Chromium is not installed (Debian package 'chromium')")
    errors, plots, svgs, _ = load_in_chromium(browser, page, tmp_path)
    assert errors == [] and plots == 1 and svgs >= 1
