"""The packages' docstring examples, run on the installed ``varload.*`` modules (not on the
repository's folders as top-level packages: that would import each module a second time under
another name). Every module of these packages is imported, examples or not."""

import doctest
import importlib
import io
import pkgutil

import pytest

PACKAGES = ("plants", "machines", "controllers", "cosim", "study")


def modules() -> list[str]:
    names = []
    for package in PACKAGES:
        pkg = importlib.import_module(f"varload.{package}")
        names.append(pkg.__name__)
        names += [m.name for m in pkgutil.walk_packages(pkg.__path__, prefix=f"{pkg.__name__}.")]
    return sorted(names)


@pytest.mark.parametrize("name", modules())
def test_docstring_examples(name):
    module = importlib.import_module(name)
    out = io.StringIO()
    runner = doctest.DocTestRunner()
    for test in doctest.DocTestFinder().find(module, name):
        runner.run(test, out=out.write)
    assert runner.failures == 0, out.getvalue()[-4000:]


def test_the_examples_are_found():
    """The finder sees the examples the modules have (a few known ones), so a pass means they ran."""
    found = {
        t.name
        for name in ("varload.controllers.prefilter.design", "varload.study.vertices")
        for t in doctest.DocTestFinder().find(importlib.import_module(name), name)
        if t.examples
    }
    assert "varload.controllers.prefilter.design" in found and "varload.study.vertices.sample" in found
