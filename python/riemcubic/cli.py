"""The ``riemcubic`` command line."""

from __future__ import annotations

import argparse
import sys

import numpy as np
from scipy.spatial.transform import Rotation

from riemcubic import RotationSpline, SolverError


def _demo(args: argparse.Namespace) -> int:
    """Interpolate a few built-in keyframes and print a table."""
    times = np.array([0.0, 1.0, 2.5, 3.0, 4.2])
    rotations = Rotation.from_rotvec([[0, 0, 0], [0.6, 0.2, 0], [0.4, 1.4, -0.3], [0, 1.2, 0.9], [-0.5, 0.3, 1.4]])
    spline = RotationSpline(times, rotations)
    print("riemcubic demo: natural C2 Riemannian cubic through 5 keyframes")
    print(f"Phi = integral |w'|^2 dt = {spline.energy():.6f} rad^2/s^3")
    print(f"{'t':>6} {'qw':>9} {'qx':>9} {'qy':>9} {'qz':>9} {'|w|':>8} {'|dw/dt|':>8}")
    for t in np.linspace(times[0], times[-1], 9):
        x, y, z, w = spline(t).as_quat()
        speed = np.linalg.norm(spline.angular_velocity(t))
        accel = np.linalg.norm(spline.angular_acceleration(t))
        print(f"{t:6.3f} {w:9.5f} {x:9.5f} {y:9.5f} {z:9.5f} {speed:8.4f} {accel:8.4f}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="riemcubic",
        description="Exact Riemannian cubic splines through rotation keyframes.",
        epilog="example: riemcubic demo",
    )
    commands = parser.add_subparsers(dest="command", required=True)
    demo = commands.add_parser("demo", help="interpolate built-in keyframes", epilog="example: riemcubic demo")
    demo.set_defaults(run=_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except (ValueError, SolverError, OSError) as error:
        print(f"riemcubic: error: {error}", file=sys.stderr)
        return 2
