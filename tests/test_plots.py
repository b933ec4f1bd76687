"""The pictures are real, non-empty images that a person can read; the HTML page loads in headless Chromium without errors.

Readable means, checked on the figures themselves: every axis names its quantity and unit,
keyframes are marked on every plotted component, no legend covers a plotting area, the ground
truth is drawn distinctly, and curves whose angular velocity jumps at keyframes show those
jumps (the impulses of their w') at the right heights.
"""

import contextlib
import io
import json
import re
import shutil
import struct
import subprocess
import xml.etree.ElementTree as ElementTree

import numpy as np
import pytest
from matplotlib.image import imread
from matplotlib.colors import to_rgba
from matplotlib.container import StemContainer
from scipy.spatial.transform import Rotation, Slerp
from cli_files import ROTATIONS, TIMES, W, write_keyframes

from riemcubic import RotationSpline, plots, rigid_body_demo
from riemcubic.cli import main
from riemcubic.comparison import compare


def assert_png(path, min_side=300):
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
    width, height = struct.unpack(">II", data[16:24])
    assert width >= min_side and height >= min_side
    pixels = imread(str(path))
    assert pixels.shape[:2] == (height, width)
    assert pixels[..., :3].std() > 0.05  # not a blank canvas


def assert_svg(path):
    root = ElementTree.parse(path).getroot()
    assert root.tag == "{http://www.w3.org/2000/svg}svg"
    assert len(root.findall(".//{http://www.w3.org/2000/svg}path")) > 50


@pytest.fixture
def keys(tmp_path):
    return write_keyframes(tmp_path / "k.csv", w=W)


def test_plot_png_and_svg(tmp_path, keys):
    assert main(["plot", keys, "-o", str(tmp_path / "m.png")]) == 0
    assert_png(tmp_path / "m.png")
    assert main(["plot", keys, "-o", str(tmp_path / "m.svg"), "--frame", "spatial"]) == 0
    assert_svg(tmp_path / "m.svg")


def test_compare_plot_png(tmp_path, keys):
    assert main(["compare", keys, "--plot", str(tmp_path / "c.png")]) == 0
    assert_png(tmp_path / "c.png")


CAPTURE = """<script>
window.capturedErrors = [];
window.addEventListener("error", (e) => window.capturedErrors.push("uncaught: " + e.message));
window.addEventListener("unhandledrejection", (e) => window.capturedErrors.push("rejection: " + e.reason));
const consoleError = console.error;
console.error = (...args) => { window.capturedErrors.push("console.error: " + args.join(" ")); consoleError(...args); };
window.addEventListener("load", () => setTimeout(() => {
  const report = document.createElement("pre");
  report.id = "captured";
  report.dataset.plots = document.querySelectorAll(".js-plotly-plot").length;
  report.dataset.svgs = document.querySelectorAll(".main-svg").length;
  report.dataset.scenes = document.querySelectorAll(".gl-container canvas").length;
  report.textContent = JSON.stringify(window.capturedErrors);
  document.body.appendChild(report);
}, 2000));
</script>"""


def load_in_chromium(chromium, page, tmp_path):
    """Load a copy of ``page`` with an error catcher in front; what it caught and what rendered."""
    html = page.read_text()
    probe = tmp_path / f"probe-{page.name}"
    head = html.find("<head>")
    probe.write_text(html[: head + 6] + CAPTURE + html[head + 6 :] if head >= 0 else CAPTURE + html)
    command = [
        chromium,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--enable-unsafe-swiftshader",
        f"--user-data-dir={tmp_path / 'profile'}",
        "--enable-logging=stderr",
        "--v=0",
        "--virtual-time-budget=15000",
        "--dump-dom",
        probe.as_uri(),
    ]
    done = subprocess.run(command, capture_output=True, text=True, timeout=120)
    found = re.search(r'<pre id="captured" data-plots="(\d+)" data-svgs="(\d+)" data-scenes="(\d+)">(.*?)</pre>', done.stdout, re.S)
    assert found, done.stderr[-2000:]
    uncaught = [line for line in done.stderr.splitlines() if "CONSOLE" in line and "Uncaught" in line]
    errors = json.loads(found[4].replace("&quot;", '"').replace("&amp;", "&").replace("&lt;", "<").replace("&gt;", ">"))
    return errors + uncaught, int(found[1]), int(found[2]), int(found[3])


@pytest.fixture
def chromium():
    path = shutil.which("chromium") or shutil.which("chromium-browser")
    if path is None:
        pytest.skip("headless Chromium is not installed (Debian package 'chromium')")
    return path


def test_html_page_loads_in_headless_chromium_without_errors(tmp_path, keys, chromium):
    pytest.importorskip("plotly")
    page = tmp_path / "m.html"
    assert main(["plot", keys, "-o", str(page)]) == 0
    text = page.read_text()
    assert not re.search(r"<script[^>]+src=", text), "the page must not fetch scripts from the network"
    errors, plots, svgs, scenes = load_in_chromium(chromium, page, tmp_path)
    assert errors == []
    assert plots == 1 and svgs >= 1 and scenes >= 1  # the 2-D panels and the 3-D sphere rendered


def test_the_chromium_check_catches_errors(tmp_path, chromium):
    """Negative control: a page with a broken script is reported."""
    page = tmp_path / "broken.html"
    page.write_text("<html><head></head><body><script>console.error('bad'); notDefined();</script></body></html>")
    errors, plots, _, _ = load_in_chromium(chromium, page, tmp_path)
    assert plots == 0
    assert any("console.error: bad" in e for e in errors) and any("notDefined" in e for e in errors)


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """One run of ``riemcubic demo``: its folder, what it printed, and the figure it saved."""
    folder = tmp_path_factory.mktemp("demo")
    saved = []

    def keep(figure, path):
        saved.append(figure)
        save_figure(figure, path)

    save_figure = rigid_body_demo.save_figure
    out = io.StringIO()
    with pytest.MonkeyPatch.context() as patch, contextlib.redirect_stdout(out):
        patch.chdir(folder)
        patch.setattr(rigid_body_demo, "save_figure", keep)
        assert main(["demo"]) == 0
        assert main(["compare", "demo.csv"]) == 0
    (figure,) = saved
    return folder, out.getvalue(), figure


def test_demo_writes_its_picture_and_keyframes(demo):
    folder, out, _ = demo
    assert_png(folder / "demo.png", min_side=600)
    lines = (folder / "demo.csv").read_text().splitlines()
    assert lines[0] == "t,qw,qx,qy,qz,wx,wy,wz"
    values = np.array([[float(x) for x in line.split(",")] for line in lines[1:]])
    assert np.allclose(np.linalg.norm(values[:, 1:5], axis=1), 1.0, atol=1e-12)
    for name in ("ground truth", "riemcubic Hermite", "riemcubic natural", "scipy RotationSpline", "SLERP", "SQUAD"):
        assert name in out


def demo_keyframes(folder):
    """The demo's keyframes from its CSV: times, rotations, body angular velocities."""
    values = np.loadtxt(folder / "demo.csv", delimiter=",", skiprows=1)
    return values[:, 0], Rotation.from_quat(values[:, [2, 3, 4, 1]]), values[:, 5:]


SPLINE = RotationSpline(TIMES, ROTATIONS, W)


@pytest.fixture(scope="module")
def figures(demo):
    """Every matplotlib figure the commands draw, by name."""
    return {
        "plot": plots.motion_figure(plots.MotionSamples(SPLINE), "plot"),
        "plot, spatial frame": plots.motion_figure(plots.MotionSamples(SPLINE, "spatial"), "plot"),
        # Unequal knot spacing: SQUAD's w jumps at the knots as well as SLERP's.
        "compare": plots.comparison_figure(compare(RotationSpline(TIMES, ROTATIONS), ROTATIONS), TIMES, "compare"),
        "demo": demo[2],
    }


UNIT = re.compile(r"\((rad/s|rad/s\$\^2\$|deg|s)\)$")


def has_unit(label):
    """Whether an axis label names a quantity and ends in a unit in parentheses."""
    found = UNIT.search(label)
    return bool(found) and len(label[: found.start()].strip()) >= 3


def test_the_unit_check_rejects_labels_without_units():
    """Negative control: the old labels of the demo's top panel and bare symbols fail."""
    assert has_unit("angular speed\n|w| (rad/s)") and has_unit("time t (s)")
    assert not has_unit("axis . (angular momentum)")
    assert not has_unit("|w|") and not has_unit("(rad/s)")


def plotting_axes(figure):
    return [axes for axes in figure.axes if axes.name != "3d"]


@pytest.mark.parametrize("name", ["plot", "plot, spatial frame", "compare", "demo"])
def test_every_axis_names_its_quantity_and_unit(figures, name):
    figure = figures[name]
    panels = plotting_axes(figure)
    assert len(panels) >= 2
    for axes in panels:
        assert has_unit(axes.get_ylabel()), axes.get_ylabel()
    lowest = min(panels, key=lambda axes: axes.get_position().y0)
    assert lowest.get_xlabel() == "time t (s)"
    for axes in figure.axes:
        if axes.name == "3d":
            assert [axes.get_xlabel(), axes.get_ylabel(), axes.get_zlabel()] == ["fixed x", "fixed y", "fixed z"]


def overlapping_legends(figure):
    """Legends whose box overlaps some axes' plotting area, as drawn."""
    figure.canvas.draw()
    legends = [axes.get_legend() for axes in figure.axes if axes.get_legend() is not None] + list(figure.legends)
    assert legends
    return [
        legend
        for legend in legends
        if any(legend.get_window_extent().overlaps(axes.get_window_extent()) for axes in figure.axes)
    ]


def test_the_legend_check_catches_a_legend_over_the_data():
    """Negative control: a legend at matplotlib's usual place inside the axes is reported."""
    figure = plots.pyplot().figure()
    axes = figure.add_subplot()
    axes.plot([0, 1], [0, 1], label="a curve")
    axes.legend(loc="upper right")
    assert len(overlapping_legends(figure)) == 1


@pytest.mark.parametrize("name", ["plot", "compare", "demo"])
def test_no_legend_covers_a_plotting_area(figures, name):
    assert overlapping_legends(figures[name]) == []


def marker_rows(axes):
    """The (x, y) data of the markers-only lines of ``axes``."""
    return [(line.get_xdata(), line.get_ydata()) for line in axes.get_lines() if line.get_linestyle() == "None" and len(line.get_xdata())]


def assert_marked(axes, knots, expected):
    """Each column of ``expected`` (values at ``knots``) is drawn as markers at the knots."""
    rows = marker_rows(axes)
    for k in range(expected.shape[1]):
        assert any(np.array_equal(x, knots) and np.allclose(y, expected[:, k], atol=1e-9) for x, y in rows), f"component {k}"


def test_the_keyframes_are_marked_on_every_component_of_the_motion(figures):
    velocity, acceleration = plotting_axes(figures["plot"])
    w = SPLINE.angular_velocity(TIMES)
    dw = SPLINE.angular_acceleration(TIMES)
    for axes, values in ((velocity, w), (acceleration, dw)):
        assert_marked(axes, TIMES, np.column_stack([values, np.linalg.norm(values, axis=1)]))
    with pytest.raises(AssertionError):  # negative control: the velocities are not where the accelerations are
        assert_marked(acceleration, TIMES, w)


def test_the_demo_marks_the_keyframes_on_every_body_axis(demo):
    """The flip panel's dots, against angles computed from the keyframe file alone."""
    folder, _, figure = demo
    times, rotations, w = demo_keyframes(folder)
    momentum = rotations[0].apply(rigid_body_demo.INERTIA * w[0])  # fixed in space: no torque
    cosines = np.einsum("tik,i->tk", rotations.as_matrix(), momentum / np.linalg.norm(momentum))
    flip = plotting_axes(figure)[0]
    assert_marked(flip, times, np.degrees(np.arccos(np.clip(cosines, -1, 1))))


def test_the_ground_truth_is_a_grey_band_under_the_methods(demo):
    acceleration = plotting_axes(demo[2])[2]
    lines = {line.get_label(): line for line in acceleration.get_lines() if not line.get_label().startswith("_")}
    truth = lines.pop("ground truth (solve_ivp)")
    red, green, blue, _ = to_rgba(truth.get_color())
    assert red == green == blue
    assert len(lines) == 5
    assert all(truth.get_linewidth() >= 3 * line.get_linewidth() and truth.get_zorder() < line.get_zorder() for line in lines.values())


def stems(figure):
    """Stem plots of the figure by label: (knot times, heights)."""
    return {
        container.get_label(): (container.markerline.get_xdata(), container.markerline.get_ydata())
        for axes in figure.axes
        for container in axes.containers
        if isinstance(container, StemContainer)
    }


def one_sided_jumps(curve, knots, step=1e-6):
    """|w(t_k+) - w(t_k-)| at the interior knots, from the curve's rotations just either side."""
    inner = knots[1:-1]
    at = curve(inner)
    after = (at.inv() * curve(inner + step)).as_rotvec() / step
    before = (curve(inner - step).inv() * at).as_rotvec() / step
    return np.linalg.norm(after - before, axis=1)


def test_the_impulses_drawn_are_the_jumps_of_w(figures):
    """Stems for exactly the curves whose w jumps (SLERP, and SQUAD on unequal spacing), at the jumps' sizes."""
    curves = {"SLERP (piecewise)": Slerp(TIMES, ROTATIONS), "SQUAD": compare(SPLINE, ROTATIONS)[-1].curve}
    drawn = stems(figures["compare"])
    assert sorted(drawn) == [f"{name}: impulse in w'" for name in curves]
    for name, curve in curves.items():
        x, heights = drawn[f"{name}: impulse in w'"]
        assert np.array_equal(x, TIMES[1:-1])
        expected = one_sided_jumps(curve, TIMES)
        assert expected.min() > 1e-3  # jumps the check can see
        assert np.allclose(heights, expected, rtol=1e-4, atol=1e-6)


def test_the_demo_draws_slerps_impulses_at_their_size(demo):
    folder, _, figure = demo
    times, rotations, _ = demo_keyframes(folder)
    ((label, (x, heights)),) = stems(figure).items()
    assert label.startswith("SLERP")
    assert np.array_equal(x, times[1:-1])
    assert np.allclose(heights, one_sided_jumps(Slerp(times, rotations), times), rtol=1e-4, atol=1e-6)
