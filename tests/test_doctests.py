"""Every ``Examples`` section in the package's docstrings runs and gives its output."""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

import retro_lmi

MODULES = sorted(m.name for m in pkgutil.walk_packages(retro_lmi.__path__, "retro_lmi.")
                 if not m.name.endswith("__main__"))


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name: str) -> None:
    try:
        mod = importlib.import_module(name)
    except ImportError as exc:  # optional dependency missing
        pytest.skip(f"{name}: {exc}")
    finder = doctest.DocTestFinder(exclude_empty=True)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    for test in finder.find(mod, name):  # globals: a copy of the module's namespace
        test.globs.setdefault("np", importlib.import_module("numpy"))
        runner.run(test)
    res = runner.summarize(verbose=False)
    assert res.failed == 0, f"{res.failed} docstring example(s) failed in {name}"
