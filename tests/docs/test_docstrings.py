"""Every docstring example runs, so examples cannot rot."""

import doctest
import importlib

import pytest
from conftest import ROOT

MODULES = sorted(
    "flowtrack." + ".".join(p.relative_to(ROOT).with_suffix("").parts)
    for d in ("planner", "sim")
    for p in (ROOT / d).rglob("*.py")
    if p.stem != "__init__" and ">>> " in p.read_text()
)


def test_there_are_examples():
    assert MODULES


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0, result
