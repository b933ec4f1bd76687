"""The examples in the docstrings and the README run, and the docs quote what the examples print."""

import doctest
import inspect
import re
import subprocess
import sys
from pathlib import Path

import pytest

import riemcubic
import riemcubic._manifold_spline
import riemcubic._pose_spline
import riemcubic._reduced
import riemcubic._rotation_spline


@pytest.mark.parametrize(
    "module",
    [riemcubic._rotation_spline, riemcubic._reduced, riemcubic._manifold_spline, riemcubic._pose_spline],
)
def test_docstring_examples(module):
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0
    assert result.failed == 0


ROOT = Path(__file__).resolve().parent.parent


def python_snippets(markdown: str) -> list[str]:
    return re.findall(r"```python\n(.*?)```", markdown, flags=re.DOTALL)


SNIPPET_PAGES = ["README.md", "docs/smoothing.md"]


@pytest.mark.parametrize(
    "page, index",
    [(page, i) for page in SNIPPET_PAGES for i in range(len(python_snippets((ROOT / page).read_text())))],
)
def test_each_snippet_runs_on_its_own(page, index):
    snippet = python_snippets((ROOT / page).read_text())[index]
    exec(compile(snippet, f"{page} snippet {index}", "exec"), {"__name__": f"snippet_{index}"})


NUMBER = re.compile(r"-?\d+(?:\.\d+)?(?:e[-+]?\d+)?")


@pytest.mark.parametrize(
    "page, example, before",
    [
        ("reduced-equation.md", "reduced_equation.py", "which prints"),
        ("smoothing.md", "smoothing_demo.py", "at 4001\ntimes:"),
    ],
)
def test_the_docs_quote_what_their_examples_print(page, example, before):
    """The same lines with the same numbers; values at rounding level (below 1e-9) need only
    stay there, since their last digits depend on the machine's libraries."""
    text = (ROOT / "docs" / page).read_text()
    quoted = re.search(re.escape(before) + r"\n\n((?:    .*\n)+)", text).group(1)
    quoted_lines = [line[4:] for line in quoted.splitlines()]
    run = subprocess.run([sys.executable, str(ROOT / "examples" / example)], capture_output=True, text=True, check=True)
    printed_lines = run.stdout.splitlines()
    assert [NUMBER.sub("#", line) for line in printed_lines] == [NUMBER.sub("#", line) for line in quoted_lines]
    for printed, quoted in zip(printed_lines, quoted_lines):
        for a, b in zip(NUMBER.findall(printed), NUMBER.findall(quoted)):
            a, b = float(a), float(b)
            if abs(b) < 1e-9:
                assert abs(a) < 1e-9, (printed, quoted)
            else:
                assert abs(a - b) <= 1e-6 * abs(b), (printed, quoted)


def plain_signature(function) -> str:
    """``name(a, b=1, *, c=None)`` as the README writes it: no annotations, strings in double quotes."""
    parts, starred = [], False
    for p in inspect.signature(function).parameters.values():
        if p.name == "self":
            continue
        if p.kind is p.KEYWORD_ONLY and not starred:
            parts.append("*")
            starred = True
        default = "" if p.default is p.empty else "=" + repr(p.default).replace("'", '"')
        parts.append(p.name + default)
    return f"{function.__name__}({', '.join(parts)})"


@pytest.mark.parametrize("cls", [riemcubic.RotationSpline, riemcubic.ManifoldSpline, riemcubic.PoseSpline])
def test_the_readme_gives_each_constructor_its_signature(cls):
    readme = " ".join((ROOT / "README.md").read_text().split())
    written = re.search(rf"- `({cls.__name__}\(.*?\))`", readme).group(1)
    assert written == plain_signature(cls.__init__).replace("__init__", cls.__name__)
