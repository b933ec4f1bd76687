"""The progress bar draws on terminals only, and only for jobs that last."""

import io
import os
import pty
import subprocess
import sys

from cli_files import write_keyframes

from riemcubic.progress import ProgressBar


class Terminal(io.StringIO):
    def isatty(self):
        return True


def test_draws_on_a_terminal_and_ends_the_line():
    stream = Terminal()
    with ProgressBar(200, "interpolate", stream=stream, delay=0.0) as bar:
        for _ in range(4):
            bar.advance(50)
    text = stream.getvalue()
    assert text.startswith("\rinterpolate [") and text.endswith("100% (200/200)\n")


def test_silent_when_not_a_terminal_or_quick():
    pipe = io.StringIO()
    with ProgressBar(100, "x", stream=pipe, delay=0.0) as bar:
        bar.advance(100)
    quick = Terminal()
    with ProgressBar(100, "x", stream=quick, delay=60.0) as bar:
        bar.advance(100)
    assert pipe.getvalue() == "" and quick.getvalue() == ""


def test_interpolate_shows_progress_when_stderr_is_a_terminal(tmp_path):
    """A job of a few seconds, with stderr on a pseudo-terminal: the bar appears there and nowhere else."""
    keys = write_keyframes(tmp_path / "k.csv")
    leader, follower = pty.openpty()
    command = [sys.executable, "-m", "riemcubic", "interpolate", keys, "-o", str(tmp_path / "o.csv"), "--samples", "400000"]
    done = subprocess.run(command, stdout=subprocess.PIPE, stderr=follower, timeout=300)
    os.close(follower)
    seen = b""
    while True:
        try:
            chunk = os.read(leader, 65536)
        except OSError:
            break
        if not chunk:
            break
        seen += chunk
    os.close(leader)
    assert done.returncode == 0 and done.stdout == b""
    assert b"interpolate [" in seen and b"100% (400000/400000)" in seen
