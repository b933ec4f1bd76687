"""The examples in the docstrings run and print what they say."""

import doctest

import pytest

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
