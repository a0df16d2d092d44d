"""Lazy public APIs (PEP 562): a package names its exports; the module behind a name loads on first use.

This keeps `morphlab --help` and `import morphlab.stimuli` free of the numeric stack until it is needed.
"""

from __future__ import annotations

import importlib


def lazy_api(package: str, exports: dict[str, str]):
    """`__getattr__` and `__dir__` for a package whose public `name` lives in module `exports[name]`."""

    def __getattr__(name: str):
        if name not in exports:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        module = importlib.import_module(exports[name], package)
        value = getattr(module, name)
        globals_ = importlib.import_module(package).__dict__
        globals_[name] = value  # later lookups skip __getattr__
        return value

    def __dir__():
        return sorted(set(importlib.import_module(package).__dict__) | set(exports))

    return __getattr__, __dir__
