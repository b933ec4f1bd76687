"""One version number: the Cargo workspace's, in the package metadata, ``__version__`` and the CLI."""

import importlib.metadata
import re
import subprocess
import sys
from pathlib import Path

from packaging.version import Version

import riemcubic

ROOT = Path(__file__).resolve().parent.parent

try:
    import tomllib
except ImportError:  # Python < 3.11
    tomllib = None


def workspace_version() -> str:
    """``[workspace.package] version`` of the top-level Cargo.toml."""
    text = (ROOT / "Cargo.toml").read_text(encoding="utf-8")
    if tomllib is not None:
        return tomllib.loads(text)["workspace"]["package"]["version"]
    section = re.search(r"^\[workspace\.package\]\s*$(.*?)(?=^\[|\Z)", text, re.M | re.S)
    assert section, "Cargo.toml has no [workspace.package] table"
    found = re.search(r'^version\s*=\s*"([^"]+)"', section[1], re.M)
    assert found, "[workspace.package] in Cargo.toml has no version"
    return found[1]


def project_table() -> str:
    """The text of pyproject.toml's ``[project]`` table."""
    text = (ROOT / "pyproject.toml").read_text(encoding="utf-8")
    section = re.search(r"^\[project\]\s*$(.*?)(?=^\[|\Z)", text, re.M | re.S)
    assert section, "pyproject.toml has no [project] table"
    return section[1]


def test_version_is_the_cargo_workspace_version():
    cargo = workspace_version()
    metadata = importlib.metadata.version("riemcubic")
    # maturin writes a Cargo pre-release such as 0.2.0-rc.1 in its PEP 440 form, 0.2.0rc1.
    assert Version(riemcubic.__version__) == Version(metadata) == Version(cargo)
    assert riemcubic.__version__ == metadata


def test_pyproject_takes_its_version_from_cargo():
    project = project_table()
    assert not re.search(r"^version\s*=", project, re.M), "pyproject.toml must not set a version of its own"
    dynamic = re.search(r"^dynamic\s*=\s*\[([^\]]*)\]", project, re.M)
    assert dynamic and '"version"' in dynamic[1]


def test_command_line_prints_the_version():
    done = subprocess.run([sys.executable, "-m", "riemcubic", "--version"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout == f"riemcubic {riemcubic.__version__}\n"
    assert done.stderr == ""
