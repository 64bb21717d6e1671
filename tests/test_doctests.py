"""The docstrings' examples run and give what they show (numpydoc's Examples sections)."""

import doctest
import importlib
import importlib.util
from pathlib import Path

import pytest

import vitrail

PACKAGE = Path(vitrail.__file__).parent
# Found by their text, without importing anything at collection time.
WITH_EXAMPLES = sorted(
    ".".join(("vitrail", *path.relative_to(PACKAGE).with_suffix("").parts)).removesuffix(
        ".__init__"
    )
    for path in PACKAGE.rglob("*.py")
    if ">>>" in path.read_text(encoding="utf-8")
)


def test_the_package_docstring_has_examples():
    assert "vitrail" in WITH_EXAMPLES


@pytest.mark.parametrize("name", WITH_EXAMPLES)
def test_docstring_examples(name):
    if name.startswith("vitrail.gl") and importlib.util.find_spec("moderngl") is None:
        pytest.skip("moderngl is not installed")
    module = importlib.import_module(name)
    finder = doctest.DocTestFinder(exclude_empty=True)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    tests = finder.find(module, name)  # each with a copy of the module's globals
    if all(e.options.get(doctest.SKIP) for t in tests for e in t.examples):
        pytest.skip("its examples are all marked +SKIP (they need a running engine process)")
    attempted = failed = 0
    for test in tests:
        result = runner.run(test)
        attempted, failed = attempted + result.attempted, failed + result.failed
    assert attempted > 0, f"{name} has '>>>' but doctest found no example that runs"
    assert failed == 0, f"{failed} of {attempted} examples failed (see the output above)"
