"""``--smooth`` on the command line: the smoothing spline sampled, its lam and residuals reported,
checked against the Python API and against residuals measured here with scipy's Rotation."""

import os
import re
import subprocess
import sys

import numpy as np
import pytest
from scipy.interpolate import make_smoothing_spline
from scipy.spatial.transform import Rotation

from cli_files import POSITIONS, ROTATIONS, TIMES, V, W, assert_matches_spline, csv_text, keyframe_columns, read_output, vectors, write_keyframes

from riemcubic import PoseSpline, RotationSpline, interpolate_files
from riemcubic.cli import main

# A smooth motion sampled with noise, for GCV to have something to find.
NOISY_TIMES = np.linspace(0.0, 4.0, 15)
_noise = np.random.default_rng(3).normal(scale=0.05, size=(2, 15, 3))
NOISY_ROTATIONS = Rotation.from_rotvec(np.column_stack([np.sin(NOISY_TIMES), 0.5 * NOISY_TIMES, 0.3 * np.cos(2 * NOISY_TIMES)])) * Rotation.from_rotvec(_noise[0])
NOISY_POSITIONS = np.column_stack([NOISY_TIMES, np.sin(NOISY_TIMES), NOISY_TIMES**2 / 4]) + _noise[1]


def run(*argv):
    return main([str(a) for a in argv])


def report(capsys) -> str:
    """The one line ``interpolate --smooth`` prints on stderr."""
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith("riemcubic: ")
    return lines[0]


def reported_lam(line: str) -> float:
    return float(re.search(r"lam = ([^;: ]+)", line)[1])


def reported_statistics(line: str, quantity: str) -> tuple[float, float]:
    found = re.search(quantity + r" max (\S+?)(?: rad)?, RMS (\S+?)(?: rad)?(?:;|$)", line)
    return float(found[1]), float(found[2])


def angles_to(curve_rotations: Rotation, keyframes: Rotation) -> np.ndarray:
    """Rotation angle from each of the curve's rotations to its keyframe, by scipy (rad)."""
    return (curve_rotations.inv() * keyframes).magnitude()


def assert_statistics(reported: tuple[float, float], values: np.ndarray) -> None:
    """The reported (max, RMS), printed to 4 significant digits, are those of ``values``."""
    assert reported == pytest.approx((values.max(), np.sqrt(np.mean(values**2))), rel=1e-3)


def test_the_smoothing_spline_is_sampled_and_its_residuals_written(tmp_path, capsys):
    keys = write_keyframes(tmp_path / "k.csv")
    for residuals in ("r.csv", "r.json"):
        assert run("interpolate", keys, "-o", tmp_path / "out.csv", "--samples", 40, "--smooth", 0.1, "--residuals", tmp_path / residuals) == 0
        spline = RotationSpline(TIMES, ROTATIONS, smoothing=0.1)
        assert_matches_spline(read_output(tmp_path / "out.csv"), spline)
        table = read_output(tmp_path / residuals)
        assert list(table) == ["t", "angle"]
        assert np.array_equal(table["t"], TIMES)
        expected = angles_to(spline(TIMES), ROTATIONS)
        assert expected.min() > 0.05  # the curve passes by the keyframes, not through them
        assert np.allclose(table["angle"], expected, rtol=0, atol=1e-12)
        line = report(capsys)
        assert line.startswith(f"riemcubic: {keys}: smoothing lam = 0.1;")
        assert_statistics(reported_statistics(line, "angle"), expected)


def test_a_larger_lam_is_smoother_and_further_from_the_keyframes(tmp_path, capsys):
    keys = write_keyframes(tmp_path / "k.csv")
    phi, largest = [], []
    for lam in (0.01, 1.0):
        assert run("interpolate", keys, "-o", tmp_path / f"{lam}.csv", "--samples", 5, "--smooth", lam) == 0
        largest.append(reported_statistics(report(capsys), "angle")[0])
        phi.append(RotationSpline(TIMES, ROTATIONS, smoothing=lam).energy())
    assert phi[1] < phi[0] and largest[1] > largest[0]


def test_poses_are_smoothed_with_one_lam_and_report_both_residuals(tmp_path, capsys):
    keys = write_keyframes(tmp_path / "pose.csv", positions=POSITIONS)
    assert run("interpolate", keys, "-o", tmp_path / "out.json", "--rate", 20, "--smooth", 0.1, "--residuals", tmp_path / "r.csv") == 0
    out = read_output(tmp_path / "out.json")
    assert_matches_spline(out, RotationSpline(TIMES, ROTATIONS, smoothing=0.1))
    # The position part is scipy's make_smoothing_spline with the same lam, per coordinate.
    position = [make_smoothing_spline(TIMES, POSITIONS[:, k], lam=0.1) for k in range(3)]
    for nu, names in enumerate(("px py pz", "vx vy vz", "dvx dvy dvz")):
        expected = np.column_stack([part(out["t"], nu) for part in position])
        assert np.allclose(vectors(out, names), expected, rtol=0, atol=1e-9)
    table = read_output(tmp_path / "r.csv")
    assert list(table) == ["t", "angle", "distance"]
    distances = np.linalg.norm(np.column_stack([part(TIMES) for part in position]) - POSITIONS, axis=1)
    angles = angles_to(RotationSpline(TIMES, ROTATIONS, smoothing=0.1)(TIMES), ROTATIONS)
    assert np.allclose(table["distance"], distances, rtol=0, atol=1e-9)
    assert np.allclose(table["angle"], angles, rtol=0, atol=1e-12)
    line = report(capsys)
    assert_statistics(reported_statistics(line, "angle"), angles)
    assert_statistics(reported_statistics(line, "position"), distances)


@pytest.mark.parametrize("pose", [False, True])
def test_gcv_reports_the_python_apis_lam_in_full(tmp_path, capsys, pose):
    positions = NOISY_POSITIONS if pose else None
    keys = write_keyframes(tmp_path / "noisy.csv", times=NOISY_TIMES, rotations=NOISY_ROTATIONS, positions=positions)
    assert run("interpolate", keys, "-o", tmp_path / "gcv.csv", "--samples", 60, "--smooth", "gcv") == 0
    line = report(capsys)
    assert "(chosen by generalised cross-validation)" in line
    if pose:
        api = PoseSpline(NOISY_TIMES, NOISY_POSITIONS, NOISY_ROTATIONS, smoothing="gcv")
        orientation = api.orientation_spline
    else:
        api = orientation = RotationSpline(NOISY_TIMES, NOISY_ROTATIONS, smoothing="gcv")
    assert reported_lam(line) == api.smoothing
    gcv = read_output(tmp_path / "gcv.csv")
    assert_matches_spline(gcv, orientation)
    # The lam printed, given back, is the same curve.
    assert run("interpolate", keys, "-o", tmp_path / "again.csv", "--samples", 60, "--smooth", reported_lam(line)) == 0
    assert reported_lam(report(capsys)) == api.smoothing
    again = read_output(tmp_path / "again.csv")
    for name in gcv:
        assert np.allclose(again[name], gcv[name], rtol=0, atol=1e-12), name


@pytest.mark.parametrize("positions", [None, POSITIONS])
def test_smooth_0_is_the_interpolating_output(tmp_path, capsys, positions):
    keys = write_keyframes(tmp_path / "k.csv", positions=positions)
    assert run("interpolate", keys, "-o", tmp_path / "plain.csv", "--rate", 10) == 0
    assert capsys.readouterr().err == ""
    assert run("interpolate", keys, "-o", tmp_path / "zero.csv", "--rate", 10, "--smooth", 0, "--residuals", tmp_path / "r.csv") == 0
    line = report(capsys)
    assert reported_lam(line) == 0.0 and "natural interpolating spline" in line
    plain, zero = read_output(tmp_path / "plain.csv"), read_output(tmp_path / "zero.csv")
    assert list(plain) == list(zero)
    for name in plain:
        assert np.allclose(zero[name], plain[name], rtol=0, atol=1e-12), name
    # And the interpolating curve is at distance 0 from the keyframes, as the file says.
    residuals = read_output(tmp_path / "r.csv")
    assert np.all(residuals["angle"] == 0)
    at_keys = RotationSpline(TIMES, ROTATIONS)(TIMES)
    assert angles_to(at_keys, ROTATIONS).max() < 1e-12


def test_several_inputs_are_smoothed_as_each_alone(tmp_path, capsys):
    walk = write_keyframes(tmp_path / "walk.csv")
    pose = write_keyframes(tmp_path / "pose.csv", positions=POSITIONS)
    alone = {}
    for path in (walk, pose):
        assert run("interpolate", path, "-o", tmp_path / f"alone_{os.path.basename(path)}", "--samples", 30, "--smooth", 0.2) == 0
        alone[path] = report(capsys)
    assert run("interpolate", walk, pose, "-o", f"{tmp_path}/out/", "--samples", 30, "--smooth", 0.2, "--workers", 2) == 0
    lines = capsys.readouterr().err.splitlines()
    assert lines == [alone[walk], alone[pose]]
    for path in (walk, pose):
        name = os.path.basename(path)
        assert (tmp_path / "out" / name).read_text() == (tmp_path / f"alone_{name}").read_text()
    results = interpolate_files([walk, pose], tmp_path / "api", samples=30, smoothing=0.2)
    assert [f"riemcubic: {result.report}" for result in results] == lines
    assert interpolate_files([walk], tmp_path / "plain", samples=30)[0].report is None


def table_rows(text: str) -> dict[str, list[str]]:
    """The compare table's cells by method."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("method"))
    rows = {}
    for line in lines[start + 2 :]:
        cells = re.split(r"\s{2,}", line.strip())
        if len(cells) > 3:
            rows[cells[0]] = cells[1:]
    return rows


def test_compare_uses_the_smoothing_spline_and_reports_its_residuals(tmp_path, capsys):
    keys = write_keyframes(tmp_path / "k.csv")
    assert run("compare", keys) == 0
    plain = table_rows(capsys.readouterr().out)
    assert run("compare", keys, "--smooth", 0.1, "--plot", tmp_path / "cmp.svg") == 0
    out = capsys.readouterr().out
    assert "lam = 0.1" in out
    smooth = table_rows(out)
    spline = RotationSpline(TIMES, ROTATIONS, smoothing=0.1)
    angles = angles_to(spline(TIMES), ROTATIONS)
    largest, rms, phi = smooth["riemcubic (smoothing)"][:3]
    assert_statistics((float(largest), float(rms)), angles)
    assert float(phi) == pytest.approx(spline.energy(), rel=1e-3)
    assert float(phi) < float(plain["riemcubic (natural)"][0])
    for peer in ("scipy RotationSpline", "SLERP (piecewise)", "SQUAD"):
        assert smooth[peer][:2] == ["< 1e-12", "< 1e-12"]  # the peers still interpolate
        assert smooth[peer][2:] == plain[peer]
    assert (tmp_path / "cmp.svg").stat().st_size > 1000


def test_compare_gcv_prints_the_python_apis_lam(tmp_path, capsys):
    keys = write_keyframes(tmp_path / "noisy.csv", times=NOISY_TIMES, rotations=NOISY_ROTATIONS)
    assert run("compare", keys, "--smooth", "gcv") == 0
    out = capsys.readouterr().out
    assert reported_lam(out) == RotationSpline(NOISY_TIMES, NOISY_ROTATIONS, smoothing="gcv").smoothing
    assert "riemcubic (smoothing)" in table_rows(out)


def one_error_line(capsys) -> str:
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("riemcubic: error: ")
    return lines[0]


@pytest.fixture
def files(tmp_path):
    write_keyframes(tmp_path / "good.csv")
    write_keyframes(tmp_path / "good_w.csv", w=W)
    write_keyframes(tmp_path / "pose_v.csv", positions=POSITIONS, v=V)
    ends = keyframe_columns(w=np.where(np.arange(5)[:, None] % 4 == 0, W, np.nan))
    for name in ("wx", "wy", "wz"):
        ends[name] = [None if np.isnan(x) else x for x in ends[name]]
    (tmp_path / "ends_w.csv").write_text(csv_text(ends))
    (tmp_path / "existing.csv").write_text("keep me")
    return tmp_path


BAD_VALUES = ["-1", "-0.5", "nan", "inf", "-inf", "1e999", "GCV", "abc", "", "0x1"]


@pytest.mark.parametrize("command", ["interpolate", "compare"])
@pytest.mark.parametrize("value", BAD_VALUES)
def test_bad_smoothing_values_exit_2_with_one_line_and_write_nothing(files, capsys, command, value):
    before = sorted(os.listdir(files))
    outputs = ["-o", str(files / "existing.csv"), "--rate", "5", "--residuals", str(files / "r.csv")] if command == "interpolate" else ["--plot", str(files / "c.png")]
    for form in (["--smooth", value], [f"--smooth={value}"]):
        assert main([command, str(files / "good.csv"), *outputs, *form]) == 2
        assert "--smooth" in one_error_line(capsys)
        assert sorted(os.listdir(files)) == before
        assert (files / "existing.csv").read_text() == "keep me"


@pytest.mark.parametrize(
    "argv, names",
    [
        (["interpolate", "{d}/good.csv", "-o", "{out}", "--rate", "5", "--smooth", "1", "--bc", "periodic"], ["--smooth", "--bc periodic"]),
        (["interpolate", "{d}/ends_w.csv", "-o", "{out}", "--rate", "5", "--smooth", "1", "--bc", "clamped"], ["--smooth", "--bc clamped"]),
        (["interpolate", "{d}/good_w.csv", "-o", "{out}", "--rate", "5", "--smooth", "gcv"], ["{d}/good_w.csv", "--smooth", "wx,wy,wz"]),
        (["interpolate", "{d}/good_w.csv", "-o", "{out}", "--rate", "5", "--smooth", "0"], ["--smooth", "wx,wy,wz"]),
        (["interpolate", "{d}/pose_v.csv", "-o", "{out}", "--rate", "5", "--smooth", "1"], ["--smooth", "vx,vy,vz"]),
        (["interpolate", "{d}/good.csv", "-o", "{out}", "--rate", "5", "--residuals", "{d}/r.csv"], ["--residuals", "--smooth"]),
        (["interpolate", "{d}/good.csv", "{d}/good_w.csv", "-o", "{d}/many/", "--rate", "5", "--smooth", "1", "--residuals", "{d}/r.csv"], ["--residuals", "one input"]),
        (["interpolate", "{d}/good.csv", "-o", "{d}/out.csv", "--rate", "5", "--smooth", "1", "--residuals", "{d}/out.csv"], ["--residuals", "-o"]),
        (["interpolate", "{d}/good.csv", "-o", "{d}/out.csv", "--rate", "5", "--smooth", "1", "--residuals", "{d}/good.csv"], ["--residuals", "keyframe file"]),
        (["interpolate", "{d}/good.csv", "-o", "{d}/out.csv", "--rate", "5", "--smooth", "1", "--residuals", "{d}/r.txt"], ["{d}/r.txt", "output format"]),
        # The table cannot be written: the residuals are not written either.
        (["interpolate", "{d}/good.csv", "-o", "{d}/no/out.csv", "--rate", "5", "--smooth", "1", "--residuals", "{d}/r.csv"], ["cannot write {d}/no/out.csv"]),
        (["compare", "{d}/good.csv", "--smooth", "1", "--bc", "periodic"], ["--smooth", "--bc periodic"]),
        (["compare", "{d}/good_w.csv", "--smooth", "1"], ["--smooth", "wx,wy,wz"]),
    ],
)
def test_what_smoothing_cannot_do_is_refused_in_one_line(files, capsys, argv, names):
    out = files / "existing.csv"
    before = sorted(os.listdir(files))
    assert main([a.format(d=files, out=out) for a in argv]) == 2
    message = one_error_line(capsys)
    for name in names:
        assert name.format(d=files) in message, message
    assert sorted(os.listdir(files)) == before
    assert out.read_text() == "keep me"


def test_interpolate_files_refuses_bad_smoothing_before_reading(files):
    for smoothing, bc in ((-1.0, None), ("GCV", None), (True, None), (float("nan"), None), (1.0, "periodic")):
        with pytest.raises(ValueError, match="smooth"):
            interpolate_files([files / "good.csv"], files / "out", samples=5, smoothing=smoothing, bc=bc)
    assert not (files / "out").exists()


def test_the_installed_command_reports_and_fails_cleanly(tmp_path):
    keys = write_keyframes(tmp_path / "k.csv")
    command = [sys.executable, "-m", "riemcubic", "interpolate", keys, "-o", "-", "--samples", "5"]
    done = subprocess.run([*command, "--smooth", "0.1"], capture_output=True, text=True)
    assert done.returncode == 0
    assert done.stderr.startswith(f"riemcubic: {keys}: smoothing lam = 0.1;") and done.stderr.count("\n") == 1
    rows = [line.split(",") for line in done.stdout.splitlines()]
    assert rows[0][:5] == ["t", "qw", "qx", "qy", "qz"] and len(rows) == 6
    q = np.array([[float(x) for x in row[1:5]] for row in rows[1:]])
    at = np.array([float(row[0]) for row in rows[1:]])
    expected = RotationSpline(TIMES, ROTATIONS, smoothing=0.1)(at)
    assert angles_to(expected, Rotation.from_quat(q[:, [1, 2, 3, 0]])).max() < 1e-14
    failed = subprocess.run([*command, "--smooth", "-1"], capture_output=True, text=True)
    assert failed.returncode == 2 and failed.stdout == ""
    assert failed.stderr == "riemcubic: error: interpolate: argument --smooth: must be gcv or a number >= 0, got -1\n"


@pytest.mark.parametrize("command", ["interpolate", "compare"])
def test_help_describes_smooth(command, capsys):
    with pytest.raises(SystemExit):
        main([command, "--help"])
    text = capsys.readouterr().out
    assert "--smooth LAM|gcv" in text and "generalised cross-validation" in text
