"""Time and peak memory of reading keyframe files: CSV, JSON records and JSON columns, up to 1e6 rows.

Each measurement runs ``riemcubic.keyframe_files.read_keyframes`` in a fresh Python process on a
file written beforehand (columns t,qw,qx,qy,qz,wx,wy,wz, every number as the shortest text of its
double) and reports the wall time of the read and the rise of the peak resident set during it.

    python benchmarks/readers.py                       # 1e4, 1e5, 1e6 keyframes: about a minute
    python benchmarks/readers.py --sizes 1e4 --formats csv,json-records
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile

import numpy as np

FORMATS = ("csv", "json-records", "json-columns")
COLUMNS = ("t", "qw", "qx", "qy", "qz", "wx", "wy", "wz")

# Run in the child: reset the peak resident set (Linux: writing 5 to clear_refs), read once.
CHILD = r"""
import json, sys, time
from riemcubic.keyframe_files import read_keyframes

def status(name):
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith(name + ":"))

with open("/proc/self/clear_refs", "w") as f:
    f.write("5")
before = status("VmRSS")
start = time.perf_counter()
keys = read_keyframes(sys.argv[1])
seconds = time.perf_counter() - start
assert keys.times.size == int(sys.argv[2])
print(json.dumps({"seconds": seconds, "peak_rise_kib": status("VmHWM") - before}))
"""


def keyframe_values(n: int, seed: int) -> np.ndarray:
    """``n`` rows of t, a unit quaternion (w first) and an angular velocity."""
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.5, 1.5, n))
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1)[:, None]
    return np.column_stack([t, q, rng.normal(size=(n, 3))])


def write_file(path: str, kind: str, values: np.ndarray) -> None:
    rows = values.tolist()
    with open(path, "w") as f:
        if kind == "csv":
            f.write(",".join(COLUMNS) + "\n")
            f.writelines(",".join(map(repr, row)) + "\n" for row in rows)
        elif kind == "json-records":
            f.write("[\n" + ",\n".join(json.dumps(dict(zip(COLUMNS, row))) for row in rows) + "\n]\n")
        else:
            json.dump({name: values[:, k].tolist() for k, name in enumerate(COLUMNS)}, f)


def measure(path: str, n: int, timeout: float) -> dict | None:
    try:
        run = subprocess.run([sys.executable, "-c", CHILD, path, str(n)], capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return None
    if run.returncode != 0:
        raise RuntimeError(f"reading {path} failed:\n{run.stderr}")
    return json.loads(run.stdout)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", default="1e4,1e5,1e6", help="comma-separated keyframe counts (default 1e4,1e5,1e6)")
    parser.add_argument("--formats", default=",".join(FORMATS), help=f"comma-separated, of {', '.join(FORMATS)}")
    parser.add_argument("--timeout", type=float, default=600.0, help="seconds before one read counts as not finished")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    sizes = [int(float(s)) for s in args.sizes.split(",")]
    formats = args.formats.split(",")
    unknown = set(formats) - set(FORMATS)
    if unknown:
        parser.error(f"unknown formats {sorted(unknown)}")
    print(f"# {platform.python_implementation()} {platform.python_version()}, numpy {np.__version__}, {platform.machine()}")
    print("| format       |         N |  file (MB) |   time (s) | us/keyframe | peak rise (MB) | peak / file |")
    print("|------------- |----------:|-----------:|-----------:|------------:|---------------:|------------:|")
    with tempfile.TemporaryDirectory() as folder:
        for n in sizes:
            values = keyframe_values(n, args.seed)
            for kind in formats:
                path = os.path.join(folder, f"keys_{n}.{kind.partition('-')[0]}")
                write_file(path, kind, values)
                size_mb = os.path.getsize(path) / 1e6
                result = measure(path, n, args.timeout)
                if result is None:
                    print(f"| {kind:12} | {n:9} | {size_mb:10.1f} | > {args.timeout:8.0f} |             |                |             |", flush=True)
                    continue
                peak_mb = result["peak_rise_kib"] * 1024 / 1e6
                print(
                    f"| {kind:12} | {n:9} | {size_mb:10.1f} | {result['seconds']:10.3f} | {result['seconds'] / n * 1e6:11.2f} "
                    f"| {peak_mb:14.1f} | {peak_mb / size_mb:11.2f} |",
                    flush=True,
                )
                os.unlink(path)


if __name__ == "__main__":
    main()
