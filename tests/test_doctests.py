"""The examples in the docstrings run: every morphlab module with a `>>>` example is doctested."""

import doctest
import importlib

import pytest

from tests.test_packaging import MODULES

WITH_EXAMPLES = sorted(name for name, path in MODULES.items() if ">>> " in path.read_text(encoding="utf-8"))


def test_the_public_api_has_examples():
    assert {"morphlab.stimuli", "morphlab.analysis"} <= set(WITH_EXAMPLES)


@pytest.mark.parametrize("name", WITH_EXAMPLES)
def test_docstring_examples(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE, verbose=False)
    assert result.attempted > 0
    assert result.failed == 0
