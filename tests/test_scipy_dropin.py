"""riemcubic's RotationSpline where a user swaps it in for scipy's: the same argument names and
attributes, and the same kinds of errors."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from scipy.spatial.transform import RotationSpline as ScipyRotationSpline

from riemcubic import PoseSpline, RotationSpline

TIMES = np.array([0.0, 1.0, 2.5, 3.0])
ROTATIONS = Rotation.from_rotvec([[0, 0, 0], [0.5, 0.2, 0], [0.4, 1.0, -0.3], [0, 1.2, 0.2]])


def test_call_takes_scipys_keywords():
    spline, peer = RotationSpline(TIMES, ROTATIONS), ScipyRotationSpline(TIMES, ROTATIONS)
    t = np.linspace(0, 3, 7)
    np.testing.assert_array_equal(spline(times=t, order=1), spline(t, 1))
    assert spline(times=t).as_quat().shape == peer(times=t).as_quat().shape
    assert spline(times=t, order=2).shape == peer(times=t, order=2).shape


def test_times_and_rotations_are_the_keyframes():
    spline = RotationSpline(TIMES, ROTATIONS)
    np.testing.assert_array_equal(spline.times, TIMES)
    np.testing.assert_array_equal(spline.rotations.as_quat(), ROTATIONS.as_quat())


def test_a_stack_of_rotations_of_two_dimensions_is_a_value_error():
    quats = np.tile(ROTATIONS[:2].as_quat(), (2, 1, 1))
    with pytest.raises(ValueError, match=r"one-dimensional stack of rotations, got shape \(2, 2\)"):
        RotationSpline([0.0, 1.0], Rotation.from_quat(quats))


@pytest.mark.parametrize("t", [-1e-300, 3.0 + 1e-12])
def test_a_time_outside_the_span_is_named_briefly(t):
    spline = RotationSpline(TIMES, ROTATIONS, extrapolate="raise")
    with pytest.raises(ValueError, match=r"outside the spline's span \[0\.0, 3\.0\]") as error:
        spline(t)
    assert len(str(error.value)) < 100, str(error.value)


def test_a_poses_orientation_has_its_keyframe_rotations():
    positions = np.arange(12.0).reshape(4, 3) ** 0.5
    pose = PoseSpline(TIMES, positions, ROTATIONS)
    angles = (ROTATIONS.inv() * pose.orientation_spline.rotations).magnitude()
    assert angles.max() < 1e-12


SCIPY_IMPORT = "from scipy.spatial.transform import Rotation, RotationSpline\n"

# scipy's test suite supplies the array-API fixture and marker its tests use; numpy stands in.
SCIPY_CONFTEST = '''
import numpy
import pytest


def pytest_configure(config):
    config.addinivalue_line("markers", "skip_xp_backends: scipy's array-API backends marker")


@pytest.fixture
def xp():
    return numpy
'''


def test_scipys_own_rotation_spline_tests_pass_with_only_the_import_changed(tmp_path):
    """scipy's test file for RotationSpline, read from the installed scipy, run on riemcubic's class.

    One assertion cannot hold for an exact natural spline and is the one failure allowed:
    ``test_spline_properties`` compares the angular acceleration at each knot with its value
    1e-8 s either side to a relative 1e-7. scipy's natural ends have a nonzero acceleration;
    riemcubic's are exactly natural (zero there, O(1e-11) at 1e-8 s away), so the relative
    comparison of the end rows fails although the curve is smooth across the ends.
    `test_the_knot_properties_of_scipys_test_hold_with_natural_ends_zero` checks the same
    property with that in mind.
    """
    import subprocess
    import sys
    from pathlib import Path

    import scipy.spatial.transform

    source = Path(scipy.spatial.transform.__file__).parent / "tests" / "test_rotation_spline.py"
    if not source.is_file():
        pytest.skip(f"the installed scipy ships no {source.name}")
    text = source.read_text()
    assert text.count(SCIPY_IMPORT) == 1, "scipy's test file no longer imports the class this way"
    swapped = text.replace(
        SCIPY_IMPORT, "from scipy.spatial.transform import Rotation\nfrom riemcubic import RotationSpline\n"
    )
    (tmp_path / "test_rotation_spline_on_riemcubic.py").write_text(swapped)
    (tmp_path / "conftest.py").write_text(SCIPY_CONFTEST)
    run = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--tb=line", "-rfs", str(tmp_path)],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    report = run.stdout[-3000:] + run.stderr[-1000:]
    failed = [line for line in run.stdout.splitlines() if line.startswith("FAILED")]
    assert [line.split()[1].split("::")[1] for line in failed] == ["test_spline_properties"], report
    natural_ends_line = next(i for i, line in enumerate(swapped.splitlines(), 1) if "assert_allclose(a0, am" in line)
    assert f"test_rotation_spline_on_riemcubic.py:{natural_ends_line}:" in run.stdout, report
    assert "skipped" not in run.stdout and " passed" in run.stdout, report


def test_the_knot_properties_of_scipys_test_hold_with_natural_ends_zero():
    """scipy's ``test_spline_properties`` on its data, with the natural ends' zero acceleration."""
    times = np.array([0, 5, 15, 27])
    angles = [[-5, 10, 27], [3, 5, 38], [-12, 10, 25], [-15, 20, 11]]
    spline = RotationSpline(times, Rotation.from_euler("xyz", angles, degrees=True))
    h = 1e-8
    a0, am, ap = spline(times, 2), spline(times - h, 2), spline(times + h, 2)
    np.testing.assert_allclose(a0[1:3], am[1:3], rtol=1e-7)
    np.testing.assert_allclose(a0[1:3], ap[1:3], rtol=1e-7)
    # Natural ends: zero at the knot; smooth across it, so of order h times the jerk beside it.
    jerk = np.abs(spline.angular_jerk(times[[0, -1]])).max()
    assert np.abs(a0[[0, 3]]).max() < 1e-15
    assert np.abs(am[[0, 3]]).max() < 2 * h * jerk and np.abs(ap[[0, 3]]).max() < 2 * h * jerk
    np.testing.assert_allclose(am[[0, 3]], -ap[[0, 3]], rtol=0, atol=1e-3 * h * jerk)
