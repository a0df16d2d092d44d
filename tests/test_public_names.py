"""The public names of morphlab.stimuli and its submodules do not shadow each other, in whatever order a user
touches them: each lazily exported name is the object its table names (never a module), and each submodule
imports and is its package's attribute. Every order runs in a fresh interpreter, since the first use of a name
or a module changes the package for the rest of the process."""

import json
import pkgutil
import subprocess
import sys

import pytest

import morphlab.stimuli as ms

pytestmark = pytest.mark.slow  # fresh interpreters importing in every order (not in the quick lane)

# argv: the order (a JSON list of ["name", x] / ["module", x] steps) and the table; all checks after all steps
SCRIPT = r"""
import importlib, json, sys, types

steps, table = json.loads(sys.argv[1]), json.loads(sys.argv[2])
import morphlab.stimuli as ms

for kind, item in steps:
    if kind == "name":
        getattr(ms, item)
    else:  # the statement, not importlib: `import a.b.c as m` reads a.b, then its attribute c
        exec(f"import {item} as imported")

wrong = []
for name, module in table.items():
    value = getattr(ms, name)
    expected = getattr(importlib.import_module(module, "morphlab.stimuli"), name)
    if value is not expected or isinstance(value, types.ModuleType):
        wrong.append(f"morphlab.stimuli.{name} is {value!r}, expected {expected!r} from {module}")
for kind, item in steps:
    if kind == "module":
        parent, _, leaf = item.rpartition(".")
        if getattr(sys.modules[parent], leaf, None) is not sys.modules[item]:
            wrong.append(f"{parent}.{leaf} is {getattr(sys.modules[parent], leaf, None)!r}, not the module {item}")
print("\n".join(wrong) or "ok")
"""


def _submodules() -> list[str]:
    """Every module and package under morphlab.stimuli (walk_packages imports the packages, not the modules)."""

    def failed(name):
        raise AssertionError(f"{name} does not import")

    return sorted(m.name for m in pkgutil.walk_packages(ms.__path__, "morphlab.stimuli.", onerror=failed))


MODULES = _submodules()
NAMES = sorted(ms._EXPORTS)


def _interleaved(first: list, second: list) -> list:
    """first[0], second[0], first[1], second[1], ... and then the rest of the longer one."""
    steps = [s for pair in zip(first, second, strict=False) for s in pair]
    return steps + first[len(second) :] + second[len(first) :]


NAME_STEPS = [("name", n) for n in NAMES]
MODULE_STEPS = [("module", m) for m in MODULES]
ORDERS = {
    "names first": NAME_STEPS + MODULE_STEPS,
    "modules first": MODULE_STEPS + NAME_STEPS,
    "interleaved, a name first": _interleaved(NAME_STEPS, MODULE_STEPS),
    "interleaved backwards, a module first": _interleaved(MODULE_STEPS[::-1], NAME_STEPS[::-1]),
}


def test_the_walk_finds_every_layer():
    # so that the orders below cover the submodules where the collision was (morph) and the deepest ones
    assert {"morphlab.stimuli.morph", "morphlab.stimuli.morph.methods", "morphlab.stimuli.morph.model"} <= set(MODULES)
    assert {"morphlab.stimuli.core.motion", "morphlab.stimuli.render.build", "morphlab.stimuli.cli"} <= set(MODULES)
    assert {"build_model", "synthesize", "morph_prototypes", "MorphModel"} <= set(NAMES)


def test_no_public_name_is_also_a_submodule():
    # a lazily exported name equal to a submodule's is the module after that submodule is imported
    children = {m.rpartition(".")[2] for m in MODULES if m.count(".") == 2}
    assert not children & set(NAMES), children & set(NAMES)


@pytest.mark.parametrize("order", ORDERS)
def test_public_names_and_submodules_in_any_order(order):
    steps = ORDERS[order]
    assert (
        sorted(i for k, i in steps if k == "name") == NAMES and sorted(i for k, i in steps if k == "module") == MODULES
    )
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT, json.dumps(steps), json.dumps(ms._EXPORTS)],
        capture_output=True,
        text=True,
        cwd="/",
        timeout=300,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip() == "ok", out.stdout
