"""Type-check the morphlab package with mypy, configured by ``[tool.mypy]`` in pyproject.toml.

The package maps folders to import names (``[tool.setuptools] package-dir``: ``stimuli/`` is
``morphlab.stimuli`` and so on), a layout mypy cannot find modules in. This script builds the installed
layout as a tree of symbolic links in a temporary folder, runs ``mypy -p morphlab`` there, and prints each
message with the path of the file in the repository. Extra arguments go to mypy.

Exit status: mypy's (0 when no error is found, 1 when one is, 2 on a crash or bad option).

Usage: ``.venv/bin/python scripts/typecheck.py [MYPY_ARGS...]``
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = "morphlab"


def package_dirs(pyproject: Path) -> dict[str, str]:
    """Import name -> folder (relative to the repository) of each package that maps to its own folder."""
    with pyproject.open("rb") as f:
        mapping: dict[str, str] = tomllib.load(f)["tool"]["setuptools"]["package-dir"]
    return mapping


def build_tree(tree: Path, mapping: dict[str, str]) -> dict[str, str]:
    """Link the installed layout of ``PACKAGE`` under ``tree``; return tree prefix -> repository prefix.

    The top package's folder is linked entry by entry (so that its mapped subpackages can sit beside its own
    modules); each mapped subpackage is one link to its folder.
    """
    top = tree / PACKAGE
    top.mkdir()
    subpackages = {name: folder for name, folder in mapping.items() if name.startswith(PACKAGE + ".")}
    shadowed = {name.split(".", 1)[1] for name in subpackages}
    for entry in sorted((ROOT / mapping[PACKAGE]).iterdir()):
        if entry.name not in shadowed and entry.name != "__pycache__":
            (top / entry.name).symlink_to(entry)
    prefixes = {f"{PACKAGE}/": f"{mapping[PACKAGE]}/"}
    for name, folder in subpackages.items():
        sub = name.split(".", 1)[1]
        (top / sub).symlink_to(ROOT / folder, target_is_directory=True)
        prefixes[f"{PACKAGE}/{sub}/"] = f"{folder}/"
    return prefixes


def repository_path(line: str, prefixes: dict[str, str]) -> str:
    """``line`` with a leading tree path (``morphlab/stimuli/x.py:3: ...``) written as the repository path."""
    for tree_prefix in sorted(prefixes, key=len, reverse=True):
        if line.startswith(tree_prefix):
            return prefixes[tree_prefix] + line[len(tree_prefix) :]
    return line


def main(argv: list[str]) -> int:
    pyproject = ROOT / "pyproject.toml"
    with tempfile.TemporaryDirectory(prefix="morphlab-typecheck-") as tmp:
        prefixes = build_tree(Path(tmp), package_dirs(pyproject))
        command = [sys.executable, "-m", "mypy", "--config-file", str(pyproject)]
        # the cache stays in the repository between runs (mypy keeps it git-ignored); the tree is rebuilt each time
        command += ["--cache-dir", str(ROOT / ".mypy_cache"), "-p", PACKAGE, *argv]
        env = dict(os.environ, MYPY_FORCE_COLOR="0")
        result = subprocess.run(command, cwd=tmp, env=env, capture_output=True, text=True)
    location = re.compile(r"^[^\s:]+\.pyi?:\d+")
    for line in result.stdout.splitlines():
        print(repository_path(line, prefixes) if location.match(line) else line)
    sys.stderr.write(result.stderr)
    return result.returncode


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
