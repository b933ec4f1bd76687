"""Many files at once: `interpolate_files` locally and on a Dask cluster writes, for each input,
the bytes `riemcubic interpolate` writes for it alone; a bad file is a result, not a stop; and
splines shipped to Dask workers evaluate bit for bit as here."""

import os

import numpy as np
import pytest
from cli_files import POSITIONS, ROTATIONS, TIMES, W, write_keyframes
from scipy.spatial.transform import Rotation

from riemcubic import RotationSpline, interpolate_files
from riemcubic.batch_files import FileResult, expand_inputs, output_path
from riemcubic.cli import main


@pytest.fixture
def inputs(tmp_path):
    """Four keyframe files of different kinds and a bad one (a keyframe time out of order)."""
    folder = tmp_path / "keys"
    folder.mkdir()
    write_keyframes(folder / "a.csv")
    write_keyframes(folder / "b.csv", w=W)
    write_keyframes(folder / "c.csv", positions=POSITIONS)
    write_keyframes(folder / "bad.csv", times=TIMES[[0, 2, 1, 3, 4]])
    write_keyframes(folder / "d.csv", rotations=Rotation.from_rotvec(ROTATIONS.as_rotvec() * 1.5))
    return [str(folder / f"{name}.csv") for name in ("a", "bad", "b", "c", "d")]


def single_file_output(tmp_path, keyframes, *options, ext="csv"):
    """What ``riemcubic interpolate`` writes for one file alone."""
    out = tmp_path / "alone" / f"{os.path.splitext(os.path.basename(keyframes))[0]}.{ext}"
    out.parent.mkdir(exist_ok=True)
    assert main(["interpolate", keyframes, "-o", str(out), *options]) == 0
    return out.read_bytes()


def test_each_output_is_the_single_file_commands_bytes_and_a_bad_file_stops_nothing(tmp_path, inputs):
    results = interpolate_files(inputs, tmp_path / "out", rate=40.0)
    assert [r.input for r in results] == inputs
    assert [r.ok for r in results] == [True, False, True, True, True]
    bad = results[1]
    assert bad.output is None and "bad.csv" in bad.error and "\n" not in bad.error
    assert sorted(os.listdir(tmp_path / "out")) == ["a.csv", "b.csv", "c.csv", "d.csv"]  # nothing of the bad one
    for result in results:
        if result.ok:
            assert result.output == str(tmp_path / "out" / os.path.basename(result.input))
            assert open(result.output, "rb").read() == single_file_output(tmp_path, result.input, "--rate", "40")


def test_options_and_format_reach_every_file(tmp_path):
    closed = Rotation.concatenate([ROTATIONS[:-1], ROTATIONS[:1]])
    good = [write_keyframes(tmp_path / "loop.csv", rotations=closed), write_keyframes(tmp_path / "turn.csv", rotations=closed * ROTATIONS[1])]
    results = interpolate_files(good, tmp_path / "out", samples=17, bc="periodic", frame="spatial", format="json")
    assert all(r.ok for r in results), results
    for result in results:
        assert result.output.endswith(".json")
        expected = single_file_output(tmp_path, result.input, "--samples", "17", "--bc", "periodic", "--frame", "spatial", ext="json")
        assert open(result.output, "rb").read() == expected


def test_worker_processes_write_the_same_bytes(tmp_path, inputs):
    serial = interpolate_files(inputs, tmp_path / "one", rate=25.0)
    parallel = interpolate_files(inputs, tmp_path / "two", rate=25.0, workers=2)
    assert [r.error for r in serial] == [r.error for r in parallel]
    for a, b in zip(serial, parallel):
        if a.ok:
            assert open(a.output, "rb").read() == open(b.output, "rb").read()


def test_folders_and_patterns_expand_in_order(tmp_path, inputs):
    folder = os.path.dirname(inputs[0])
    (tmp_path / "keys" / "notes.txt").write_text("not keyframes")
    assert expand_inputs(folder) == [(os.path.join(folder, name), None) for name in ("a.csv", "b.csv", "bad.csv", "c.csv", "d.csv")]
    assert expand_inputs([os.path.join(folder, "[ab].csv")]) == [(inputs[0], None), (inputs[2], None)]
    (path, error), = expand_inputs(os.path.join(folder, "*.json"))
    assert "no file matches" in error
    (tmp_path / "empty").mkdir()
    results = interpolate_files([tmp_path / "empty", inputs[0]], tmp_path / "out", rate=10.0)
    assert "no .csv or .json files" in results[0].error and results[1].ok


def test_inputs_that_cannot_run_are_results(tmp_path, inputs):
    other = tmp_path / "other"
    other.mkdir()
    twin = write_keyframes(other / "a.csv")
    (tmp_path / "keys.txt").write_text("t\n")
    results = interpolate_files([inputs[0], twin, tmp_path / "keys.txt", tmp_path / "missing.csv"], tmp_path / "out", rate=10.0)
    assert results[0].ok
    assert results[1] == FileResult(twin, None, f"{twin}: its output {tmp_path / 'out' / 'a.csv'} would also be that of {inputs[0]}; give the inputs different names")
    assert "cannot tell the output format" in results[2].error
    assert interpolate_files([inputs[0], inputs[0]], tmp_path / "out", rate=10.0)[1].error == f"{inputs[0]}: given twice (also as {inputs[0]})"
    assert results[3].error.startswith(str(tmp_path / "missing.csv"))
    # An output that would replace its input is refused, and the input is left as it was.
    before = open(inputs[0], "rb").read()
    (result,) = interpolate_files([inputs[0]], os.path.dirname(inputs[0]), rate=10.0)
    assert not result.ok and "keyframe file" in result.error and open(inputs[0], "rb").read() == before


@pytest.mark.parametrize(
    "options, message",
    [
        ({}, "exactly one of rate, samples and at"),
        ({"rate": 10.0, "samples": 5}, "exactly one"),
        ({"rate": -1.0}, "rate: must be a positive number"),
        ({"samples": 1}, "samples: need at least 2"),
        ({"samples": 2.5}, "samples must be a whole number"),
        ({"rate": 1.0, "euler": "ZYZY"}, "euler: 'ZYZY'"),
        ({"rate": 1.0, "bc": "free"}, "bc must be"),
        ({"rate": 1.0, "frame": "world"}, "frame must be"),
        ({"rate": 1.0, "format": "xml"}, "format must be"),
        ({"rate": 1.0, "workers": 0}, "workers must be"),
    ],
)
def test_bad_options_raise_before_any_file_is_read(tmp_path, inputs, options, message):
    with pytest.raises(ValueError, match=message):
        interpolate_files(inputs, tmp_path / "out", **options)
    assert not (tmp_path / "out").exists()


def test_output_path_takes_the_stem():
    assert output_path("clips/walk.v2.JSON", "out") == os.path.join("out", "walk.v2.json")
    assert output_path("clips/walk.csv", "out", "json") == os.path.join("out", "walk.json")


# Dask: one cluster of two worker processes for the module.


@pytest.fixture(scope="module")
def client():
    distributed = pytest.importorskip("distributed", reason="Dask is not installed: pip install 'riemcubic[dask]'")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            yield client


def test_dask_workers_write_the_local_bytes(tmp_path, inputs, client):
    local = interpolate_files(inputs, tmp_path / "local", rate=30.0, format="json")
    remote = interpolate_files(inputs, tmp_path / "dask", rate=30.0, format="json", client=client)
    assert [r.error for r in remote] == [r.error for r in local]
    assert [r.input for r in remote] == inputs
    workers = {pid for pid in client.run(os.getpid).values()}
    assert os.getpid() not in workers and len(workers) == 2
    for a, b in zip(local, remote):
        if a.ok:
            assert open(a.output, "rb").read() == open(b.output, "rb").read()


def _evaluate(spline, times):
    return spline(times).as_quat(), spline.angular_velocity(times), spline.angular_acceleration(times, "spatial")


def test_splines_shipped_to_dask_workers_evaluate_bit_for_bit(client):
    splines = [RotationSpline(TIMES, ROTATIONS), RotationSpline(TIMES, ROTATIONS, W), RotationSpline(TIMES, ROTATIONS, bc="clamped", end_angular_velocities=W[[0, -1]])]
    times = np.linspace(-0.5, 3.6, 57)
    remote = client.gather(client.map(_evaluate, splines, times=times, pure=False))
    energy = client.submit(lambda s: s.energy(), splines[0], pure=False).result()
    assert energy == splines[0].energy()
    for spline, values in zip(splines, remote):
        for here, there in zip(_evaluate(spline, times), values):
            assert here.tobytes() == there.tobytes()
