"""The pictures are real, non-empty images; the HTML page loads in headless Chromium without errors."""

import json
import re
import shutil
import struct
import subprocess
import xml.etree.ElementTree as ElementTree

import numpy as np
import pytest
from matplotlib.image import imread
from cli_files import W, write_keyframes

from riemcubic.cli import main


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


def test_demo_writes_its_picture_and_keyframes(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["demo"]) == 0
    out = capsys.readouterr().out
    assert_png(tmp_path / "demo.png", min_side=600)
    lines = (tmp_path / "demo.csv").read_text().splitlines()
    assert lines[0] == "t,qw,qx,qy,qz,wx,wy,wz"
    values = np.array([[float(x) for x in line.split(",")] for line in lines[1:]])
    assert np.allclose(np.linalg.norm(values[:, 1:5], axis=1), 1.0, atol=1e-12)
    for name in ("ground truth", "riemcubic Hermite", "riemcubic natural", "scipy RotationSpline", "SLERP", "SQUAD"):
        assert name in out
    assert main(["compare", "demo.csv"]) == 0
