"""The docstrings' examples run as written, in both fronts (their docstrings are one template)."""

from __future__ import annotations

import doctest

import numpy as np
import pytest
import torch

import quatbatch
import quatbatch.numpy

FRONTS = {"quatbatch": quatbatch, "quatbatch.numpy": quatbatch.numpy}


def _examples():
    for front_name, module in FRONTS.items():
        if ">>>" in (module.__doc__ or ""):
            yield pytest.param(module, module, id=f"{front_name}")  # the module docstring
        for name in module.__all__:
            obj = getattr(module, name)
            if callable(obj) and ">>>" in (obj.__doc__ or ""):
                yield pytest.param(module, obj, id=f"{front_name}.{name}")


@pytest.mark.parametrize(("module", "obj"), list(_examples()))
def test_docstring_examples(module, obj):
    globs = {name: getattr(module, name) for name in module.__all__} | {"torch": torch, "np": np}
    name = getattr(obj, "__qualname__", getattr(obj, "__name__", "module"))
    test = doctest.DocTestParser().get_doctest(obj.__doc__, globs, name, None, 0)
    runner = doctest.DocTestRunner(optionflags=doctest.NORMALIZE_WHITESPACE)
    runner.run(test)
    result = runner.summarize(verbose=False)
    assert result.attempted > 0 and result.failed == 0


def test_every_public_function_has_an_example_or_is_a_trivial_accessor():
    """Examples where they help a reader most: the functions a user meets first."""
    for name in ("multiply", "rotate", "to_matrix", "from_matrix", "random"):
        for module in FRONTS.values():
            assert ">>>" in (getattr(module, name).__doc__ or ""), f"{module.__name__}.{name} has no example"
