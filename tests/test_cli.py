"""End to end: the ``riemcubic`` command on real files, against the Python API, and every error."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from scipy.interpolate import CubicHermiteSpline, CubicSpline
from scipy.spatial.transform import Rotation

from cli_files import (
    POSITIONS,
    ROTATIONS,
    TIMES,
    V,
    W,
    assert_matches_spline,
    csv_text,
    keyframe_columns,
    quaternions,
    read_output,
    vectors,
    write_keyframes,
)

from riemcubic import RotationSpline, SolverError
from riemcubic.cli import main

def run(*argv):
    return main([str(a) for a in argv])


def test_natural_spline_sampled_at_a_rate(tmp_path):
    keys = write_keyframes(tmp_path / "k.csv")
    assert run("interpolate", keys, "-o", tmp_path / "out.csv", "--rate", 7) == 0
    out = read_output(tmp_path / "out.csv")
    assert list(out)[:11] == ["t", "qw", "qx", "qy", "qz", "wx", "wy", "wz", "ax", "ay", "az"] and len(out) == 11
    k = np.arange(out["t"].size)
    assert np.array_equal(out["t"], TIMES[0] + k / 7.0)
    assert out["t"][-1] <= TIMES[-1] < TIMES[0] + k.size / 7.0
    assert_matches_spline(out, RotationSpline(TIMES, ROTATIONS))
    assert np.allclose(vectors(out, "ax ay az")[0], 0, atol=1e-9)  # natural end


def test_rate_reaches_the_last_keyframe_when_it_is_on_the_grid(tmp_path):
    keys = write_keyframes(tmp_path / "k.csv", times=np.array([0.0, 0.5, 1.0, 2.0, 3.0]))
    assert run("interpolate", keys, "-o", tmp_path / "out.csv", "--rate", 4) == 0
    assert read_output(tmp_path / "out.csv")["t"].tolist() == [k / 4 for k in range(13)]


def test_hermite_spline_from_angular_velocities_in_either_frame(tmp_path):
    body = write_keyframes(tmp_path / "b.csv", w=W)
    assert run("interpolate", body, "-o", tmp_path / "b_out.csv", "--samples", 50) == 0
    out = read_output(tmp_path / "b_out.csv")
    assert np.array_equal(out["t"], np.linspace(TIMES[0], TIMES[-1], 50))
    hermite = RotationSpline(TIMES, ROTATIONS, W)
    assert_matches_spline(out, hermite)
    spatial = write_keyframes(tmp_path / "s.csv", w=ROTATIONS.apply(W))
    assert run("interpolate", spatial, "-o", tmp_path / "s_out.csv", "--samples", 50, "--frame", "spatial") == 0
    assert_matches_spline(read_output(tmp_path / "s_out.csv"), hermite, frame="spatial")


def test_every_orientation_form_gives_the_same_motion(tmp_path):
    reference = tmp_path / "q.csv"
    write_keyframes(reference)
    rotvec = {"t": TIMES, **dict(zip(("rx", "ry", "rz"), ROTATIONS.as_rotvec(degrees=True).T))}
    (tmp_path / "r.csv").write_text(csv_text(rotvec))
    euler = {"t": TIMES, **dict(zip(("e1", "e2", "e3"), ROTATIONS.as_euler("ZYX").T))}
    (tmp_path / "e.json").write_text(json.dumps({name: list(map(float, values)) for name, values in euler.items()}))
    flipped = keyframe_columns()
    for name in ("qw", "qx", "qy", "qz"):
        flipped[name] = flipped[name] * np.array([1, -1, 1, -1, -1])
    (tmp_path / "f.csv").write_text(csv_text(flipped))
    runs = [
        (reference, ()),
        (tmp_path / "r.csv", ("--degrees",)),
        (tmp_path / "e.json", ("--euler", "ZYX")),
        (tmp_path / "f.csv", ()),
    ]
    outputs = []
    for path, options in runs:
        target = tmp_path / f"{path.stem}_out.csv"
        assert run("interpolate", path, "-o", target, "--samples", 40, *options) == 0
        outputs.append(read_output(target))
    for out in outputs[1:]:
        assert np.max((Rotation.from_quat(quaternions(out)).inv() * Rotation.from_quat(quaternions(outputs[0]))).magnitude()) < 1e-9
        assert np.allclose(vectors(out, "wx wy wz"), vectors(outputs[0], "wx wy wz"), atol=1e-8)
    # Input signs alternate; output quaternions still move continuously.
    q = np.column_stack([outputs[3][name] for name in ("qw", "qx", "qy", "qz")])
    assert np.all(np.einsum("ij,ij->i", q[1:], q[:-1]) > 0)


def test_clamped_and_periodic_ends(tmp_path):
    ends = np.full((5, 3), np.nan)
    ends[0], ends[-1] = [0.2, 0.0, 0.1], [0.0, -0.3, 0.4]
    columns = keyframe_columns(w=ends)
    for name in ("wx", "wy", "wz"):
        columns[name] = [None if np.isnan(x) else x for x in columns[name]]
    (tmp_path / "c.csv").write_text(csv_text(columns))
    assert run("interpolate", tmp_path / "c.csv", "-o", tmp_path / "c_out.json", "--samples", 30, "--bc", "clamped") == 0
    clamped = RotationSpline(TIMES, ROTATIONS, bc="clamped", end_angular_velocities=(ends[0], ends[-1]))
    out = read_output(tmp_path / "c_out.json")
    assert_matches_spline(out, clamped)
    assert np.allclose(vectors(out, "wx wy wz")[[0, -1]], ends[[0, -1]], atol=1e-10)
    closed = Rotation.concatenate([ROTATIONS[:4], ROTATIONS[:1]])
    keys = write_keyframes(tmp_path / "p.csv", rotations=closed)
    assert run("interpolate", keys, "-o", tmp_path / "p_out.csv", "--samples", 30, "--bc", "periodic") == 0
    assert_matches_spline(read_output(tmp_path / "p_out.csv"), RotationSpline(TIMES, closed, bc="periodic"))


def test_poses_decouple_into_a_riemannian_and_a_euclidean_cubic(tmp_path):
    keys = write_keyframes(tmp_path / "pose.csv", positions=POSITIONS)
    assert run("interpolate", keys, "-o", tmp_path / "out.csv", "--rate", 20) == 0
    out = read_output(tmp_path / "out.csv")
    assert list(out)[11:] == ["px", "py", "pz", "vx", "vy", "vz", "dvx", "dvy", "dvz"]
    assert_matches_spline(out, RotationSpline(TIMES, ROTATIONS))
    position = CubicSpline(TIMES, POSITIONS, bc_type="natural")
    for nu, names in enumerate(("px py pz", "vx vy vz", "dvx dvy dvz")):
        assert np.allclose(vectors(out, names), position(out["t"], nu), rtol=0, atol=1e-12)
    keys = write_keyframes(tmp_path / "hermite.csv", w=W, positions=POSITIONS, v=V)
    assert run("interpolate", keys, "-o", tmp_path / "h_out.json", "--rate", 20) == 0
    out = read_output(tmp_path / "h_out.json")
    assert_matches_spline(out, RotationSpline(TIMES, ROTATIONS, W))
    assert np.allclose(vectors(out, "px py pz"), CubicHermiteSpline(TIMES, POSITIONS, V)(out["t"]), rtol=0, atol=1e-12)
    assert np.allclose(vectors(out, "vx vy vz")[[0, -1]], V[[0, -1]], atol=1e-12)


def test_times_from_a_file(tmp_path):
    keys = write_keyframes(tmp_path / "k.csv")
    wanted = [3.1, 0.0, 1.234, 0.7]
    (tmp_path / "at.json").write_text(json.dumps(wanted))
    (tmp_path / "at.csv").write_text("t\n" + "\n".join(map(repr, wanted)) + "\n")
    for times_file in ("at.json", "at.csv"):
        target = tmp_path / f"out_{times_file}.csv"
        assert run("interpolate", keys, "-o", target, "--at", tmp_path / times_file) == 0
        out = read_output(target)
        assert out["t"].tolist() == wanted
        assert_matches_spline(out, RotationSpline(TIMES, ROTATIONS))


def test_output_reads_back_as_hermite_keyframes(tmp_path):
    keys = write_keyframes(tmp_path / "k.csv")
    assert run("interpolate", keys, "-o", tmp_path / "dense.json", "--samples", 200) == 0
    assert run("interpolate", tmp_path / "dense.json", "-o", tmp_path / "again.csv", "--at", tmp_path / "dense.json") == 0
    first, second = read_output(tmp_path / "dense.json"), read_output(tmp_path / "again.csv")
    assert np.array_equal(first["t"], second["t"])
    # The Hermite spline through the samples meets them (issue 2: 1e-12 rad, 1e-10 rad/s).
    assert np.max((Rotation.from_quat(quaternions(first)).inv() * Rotation.from_quat(quaternions(second))).magnitude()) < 1e-12
    assert np.allclose(vectors(first, "wx wy wz"), vectors(second, "wx wy wz"), rtol=0, atol=1e-10)


@pytest.mark.parametrize("ext", [".csv", ".json"])
def test_memory_stays_flat_for_many_samples(tmp_path, ext):
    keys = write_keyframes(tmp_path / "k.csv")
    script = (
        "import resource, sys; from riemcubic.cli import main; "
        "assert main(sys.argv[1:]) == 0; print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)"
    )

    def peak_kib(samples):
        args = ["interpolate", keys, "-o", str(tmp_path / f"{samples}{ext}"), "--samples", str(samples)]
        return int(subprocess.run([sys.executable, "-c", script, *args], capture_output=True, text=True, check=True).stdout)

    few, many = peak_kib(2000), peak_kib(300000)
    # 300000 rows held at once would take more than 25 MB as doubles and several times that as text.
    assert many - few < 20000, (few, many)
    assert os.path.getsize(tmp_path / f"300000{ext}") > 300000 * 100


def one_error_line(capsys) -> str:
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("riemcubic: error: ")
    return lines[0][len("riemcubic: error: ") :]


@pytest.fixture
def files(tmp_path):
    """Valid and broken inputs, and an output that must stay untouched."""
    write_keyframes(tmp_path / "good.csv")
    write_keyframes(tmp_path / "good_w.csv", w=W)
    (tmp_path / "bad_cell.csv").write_text("t,rx,ry,rz\n0,0,0,0\n1,0,zero,0\n")
    (tmp_path / "bad.json").write_text('[{"t": 0, "rx": 0, "ry": 0, "rz": 0}\n {"t": 1}]')
    missing_w = keyframe_columns(w=W)
    missing_w["wy"] = [x if i != 2 else None for i, x in enumerate(missing_w["wy"])]
    (tmp_path / "missing_w.csv").write_text(csv_text(missing_w))
    (tmp_path / "times.csv").write_text("t\n0.5\n9\n")
    (tmp_path / "existing.csv").write_text("keep me")
    return tmp_path


@pytest.mark.parametrize(
    "argv, expected",
    [
        (["interpolate", "{d}/bad_cell.csv", "-o", "{out}", "--rate", "10"], "{d}/bad_cell.csv:3:5: column 'ry': 'zero' is not a number"),
        (["interpolate", "{d}/bad.json", "-o", "{out}", "--rate", "10"], "{d}/bad.json:2:2: invalid JSON: Expecting ',' delimiter"),
        (["interpolate", "{d}/missing_w.csv", "-o", "{out}", "--rate", "10"], "{d}/missing_w.csv:4:"),
        (["interpolate", "{d}/good.csv", "-o", "{out}", "--at", "{d}/times.csv"], "{d}/times.csv:3:1: t = 9.0 is outside"),
        (["interpolate", "{d}/nothere.csv", "-o", "{out}", "--rate", "10"], "{d}/nothere.csv: No such file or directory"),
        (["interpolate", "{d}/good.csv", "-o", "{d}/out.txt", "--rate", "10"], "{d}/out.txt: cannot tell the output format"),
        (["interpolate", "{d}/good.csv", "-o", "{d}/no/out.csv", "--rate", "10"], "cannot write {d}/no/out.csv"),
        (["interpolate", "{d}/good.csv", "-o", "{out}"], "interpolate: one of the arguments --rate --samples --at is required"),
        (["interpolate", "{d}/good.csv", "-o", "{out}", "--rate", "0"], "interpolate: argument --rate: must be a positive number"),
        (["interpolate", "{d}/good.csv", "-o", "{out}", "--rate", "1", "--samples", "3"], "not allowed with argument"),
        (["interpolate", "{d}/good.csv", "-o", "{out}", "--samples", "1"], "need at least 2 samples"),
        (["interpolate", "{d}/good.csv", "-o", "{out}", "--rate", "1", "--euler", "abc"], "is not an axis sequence"),
        (["interpolate", "{d}/good.csv", "-o", "{out}", "--rate", "1", "--bc", "clamped"], "--bc clamped needs angular velocities"),
        (["interpolate", "{d}/good_w.csv", "-o", "{out}", "--rate", "1", "--bc", "natural"], "does not use the wx,wy,wz columns"),
        (["interpolate", "{d}/good.csv", "-o", "{out}", "--rate", "1", "--bc", "periodic"], "{d}/good.csv: periodic ends need"),
        (["plot", "{d}/good.csv", "-o", "{d}/p.jpg"], "{d}/p.jpg: cannot tell the picture format"),
        (["compare", "{d}/good.csv", "--plot", "{d}/p.jpg"], "{d}/p.jpg: cannot tell the picture format"),
        (["compare", "{d}/bad_cell.csv"], "{d}/bad_cell.csv:3:5:"),
        (["frobnicate"], "argument COMMAND: invalid choice"),
    ],
)
def test_errors_exit_2_with_one_line_and_write_nothing(files, capsys, argv, expected):
    out = files / "existing.csv"
    before = sorted(os.listdir(files))
    argv = [a.format(d=files, out=out) for a in argv]
    assert main(argv) == 2
    message = one_error_line(capsys)
    assert message.startswith(expected.format(d=files)) or expected.format(d=files) in message, message
    assert sorted(os.listdir(files)) == before
    assert out.read_text() == "keep me"


def test_solver_error_names_the_file_and_lines(files, capsys, monkeypatch):
    # The solver converges on any data a test can cheaply make, so the failure is simulated:
    # what is tested is how the CLI reports it.
    import riemcubic.trajectory

    def failing(*args, **kwargs):
        raise SolverError("the Hermite solve on interval 1 did not converge (residual 1e-3)")

    monkeypatch.setattr(riemcubic.trajectory, "RotationSpline", failing)
    out = files / "existing.csv"
    assert main(["interpolate", str(files / "good_w.csv"), "-o", str(out), "--rate", "1"]) == 2
    message = one_error_line(capsys)
    assert message.startswith(f"{files}/good_w.csv (keyframes on line 3 and 4): the Hermite solve on interval 1"), message
    assert out.read_text() == "keep me"


def test_html_without_plotly_is_a_clean_error(files, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "plotly", None)
    assert main(["plot", str(files / "good.csv"), "-o", str(files / "p.html")]) == 2
    assert "pip install 'riemcubic[html]'" in one_error_line(capsys)
    assert not (files / "p.html").exists()


@pytest.mark.parametrize("command", ["interpolate", "compare", "plot", "demo"])
def test_every_subcommand_help_shows_an_example(command, capsys):
    with pytest.raises(SystemExit) as done:
        main([command, "--help"])
    assert done.value.code == 0
    text = capsys.readouterr().out
    assert "example" in text and f"riemcubic {command}" in text.split("example", 1)[1]


def test_python_m_and_the_console_script_agree(tmp_path):
    keys = write_keyframes(tmp_path / "k.csv", w=W)
    script = os.path.join(os.path.dirname(sys.executable), "riemcubic")
    if not os.path.exists(script):
        pytest.skip("the riemcubic console script is not installed beside this Python")
    args = ["interpolate", keys, "-o"]
    first = subprocess.run([sys.executable, "-m", "riemcubic", *args, str(tmp_path / "a.csv"), "--rate", "5"], capture_output=True, text=True)
    second = subprocess.run([script, *args, str(tmp_path / "b.csv"), "--rate", "5"], capture_output=True, text=True)
    assert first.returncode == second.returncode == 0 and first.stderr == second.stderr == ""
    assert (tmp_path / "a.csv").read_text() == (tmp_path / "b.csv").read_text()
    bad = [sys.executable, "-m", "riemcubic", "interpolate", str(tmp_path / "none.csv"), "-o", str(tmp_path / "c.csv"), "--rate", "5"]
    failed = subprocess.run(bad, capture_output=True, text=True)
    assert failed.returncode == 2 and failed.stderr == f"riemcubic: error: {tmp_path / 'none.csv'}: No such file or directory\n"
    assert "Traceback" not in failed.stderr and not (tmp_path / "c.csv").exists()


def test_compare_prints_every_method(files, capsys):
    assert main(["compare", str(files / "good.csv"), "--plot", str(files / "cmp.svg")]) == 0
    out = capsys.readouterr().out
    for name in ("riemcubic (natural)", "scipy RotationSpline", "SLERP (piecewise)", "SQUAD"):
        assert name in out
    assert (files / "cmp.svg").stat().st_size > 1000
    assert main(["compare", str(files / "good_w.csv")]) == 0
    assert "riemcubic (hermite)" in capsys.readouterr().out
