"""Determinism: the same input gives bit-identical output across runs, processes and threads."""

from __future__ import annotations

import os
import stat
import subprocess
import sys
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from cli_files import W, write_keyframes
from conftest import random_keyframes
from riemcubic import RotationSpline
from riemcubic.cli import main


def test_cli_output_is_byte_identical_across_processes(tmp_path):
    outputs = []
    for keys in (write_keyframes(tmp_path / "k.csv"), write_keyframes(tmp_path / "kw.csv", w=W)):
        for run in range(2):
            out = tmp_path / f"{os.path.basename(keys)}.{run}.json"
            subprocess.run(
                [sys.executable, "-m", "riemcubic", "interpolate", keys, "-o", str(out), "--rate", "37"],
                check=True,
                capture_output=True,
            )
            outputs.append(out.read_bytes())
    assert outputs[0] == outputs[1] and outputs[2] == outputs[3]
    assert outputs[0] != outputs[2]  # the two files really are different motions


def test_evaluation_is_bit_identical_across_builds_and_threads(rng):
    times, rotations = random_keyframes(rng, 30, 2.5)
    queries = np.sort(rng.uniform(times[0], times[-1], 20000))
    splines = [RotationSpline(times, rotations) for _ in range(2)]
    assert np.array_equal(splines[0].knot_angular_velocities(), splines[1].knot_angular_velocities())
    serial = [s.angular_acceleration(queries) for s in splines]
    assert np.array_equal(serial[0], serial[1])
    # Evaluation releases the GIL: four threads on one spline agree with the serial result bit for bit.
    with ThreadPoolExecutor(4) as pool:
        parallel = list(pool.map(lambda q: splines[0].angular_acceleration(q), np.array_split(queries, 8)))
    assert np.array_equal(np.vstack(parallel), serial[0])
    with ThreadPoolExecutor(2) as pool:
        built = list(pool.map(lambda _: RotationSpline(times, rotations).energy(), range(4)))
    assert len({float(e).hex() for e in built}) == 1


def test_output_to_a_pipe_or_device_is_written_in_place(tmp_path):
    """Atomic rename is for regular files: it must not replace a FIFO (or /dev/null) by a file."""
    fifo = tmp_path / "out.csv"
    os.mkfifo(fifo)
    received = []
    reader = threading.Thread(target=lambda: received.append(open(fifo, "rb").read()))
    reader.start()
    assert main(["interpolate", write_keyframes(tmp_path / "k.csv"), "-o", str(fifo), "--samples", "11"]) == 0
    reader.join(10)
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
    assert received and received[0].count(b"\n") == 12
    assert sorted(os.listdir(tmp_path)) == ["k.csv", "out.csv"]
