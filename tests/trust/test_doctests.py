"""The docstring examples of the trust package run."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = ["features", "network", "gate"]


@pytest.mark.parametrize("name", MODULES)
def test_doctests(name):
    module = importlib.import_module(f"tracs_plugins.trust.{name}")
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0
