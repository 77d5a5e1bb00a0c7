"""The Examples sections of the library's docstrings run, and each package has some.

Reference: the expected outputs written in the docstrings themselves (doctest compares
the printed text exactly, so a changed default or formula fails here).
"""

import doctest
import importlib
import pkgutil

import pytest

import carfuse

MODULES = sorted(
    info.name
    for info in pkgutil.walk_packages(carfuse.__path__, prefix="carfuse.")
    if not info.name.split(".")[-1].startswith("_")
)

# Every package's public entry points carry a runnable example (issue 14 item 7).
PACKAGES_WITH_EXAMPLES = (
    "carfuse.model",
    "carfuse.logs",
    "carfuse.noise",
    "carfuse.sim",
    "carfuse.fusion",
    "carfuse.ident",
    "carfuse.plots",
    "carfuse.stages",
)


@pytest.mark.parametrize("name", MODULES)
def test_module_examples_pass(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples failed in {name}"


@pytest.mark.parametrize("package", PACKAGES_WITH_EXAMPLES)
def test_package_has_examples(package):
    finder = doctest.DocTestFinder()
    count = 0
    for name in MODULES:
        if name == package or name.startswith(package + "."):
            module = importlib.import_module(name)
            count += sum(len(t.examples) for t in finder.find(module))
    assert count >= 3, f"{package}: only {count} runnable examples in its docstrings"
