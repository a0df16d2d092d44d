"""The browser page's jsPsych files: where they are installed (npm, by scripts/setup.sh, at the versions
package.json pins), which the page loads, and their bytes as served or exported (source-map comments removed, so
that nothing points to another host). Free of the web server's libraries: `session export-web` uses it too."""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

from morphlab.errors import InputError

HERE = Path(__file__).resolve().parent
PACKAGE_JSON = HERE / "package.json"
DEFAULT_NPM = HERE.parents[1] / ".web"  # the checkout's .web/, where scripts/setup.sh installs jsPsych
_SOURCE_MAP = re.compile(rb"\n?//# sourceMappingURL=\S*\s*$")


def npm_folder(npm: str | Path | None) -> Path:
    """The npm folder holding jsPsych: `npm` if given, else ``MORPHLAB_JSPSYCH``, else the checkout's ``.web``."""
    return Path(npm) if npm is not None else Path(os.environ.get("MORPHLAB_JSPSYCH", DEFAULT_NPM))


def vendor_files(npm: Path) -> dict[str, Path]:
    """The jsPsych files the page loads (``/lib/NAME`` -> file in `npm`/node_modules), from package.json."""
    packages = json.loads(PACKAGE_JSON.read_text(encoding="utf-8"))["dependencies"]
    modules = npm / "node_modules"
    files = {
        "jspsych.js": modules / "jspsych/dist/index.browser.min.js",
        "jspsych.css": modules / "jspsych/css/jspsych.css",
    }
    for name in packages:
        if name.startswith("@jspsych/"):
            files[name.removeprefix("@jspsych/") + ".js"] = modules / name / "dist/index.browser.min.js"
    return files


def install_command(npm: Path) -> str:
    """The npm command that installs the pinned jsPsych packages into `npm`."""
    packages = json.loads(PACKAGE_JSON.read_text(encoding="utf-8"))["dependencies"]
    return f"npm install --prefix {npm} " + " ".join(f"{k}@{v}" for k, v in packages.items())


def check_vendor(npm: Path) -> dict[str, bytes]:
    """Read the jsPsych files (source-map comments removed: nothing points to another host).

    Raises
    ------
    InputError
        When the folder lacks a file or holds another version than package.json pins, saying how to install it.
    """
    packages = json.loads(PACKAGE_JSON.read_text(encoding="utf-8"))["dependencies"]
    how = f"run scripts/setup.sh, or: {install_command(npm)}"
    out = {}
    for name, path in vendor_files(npm).items():
        if not path.is_file():
            raise InputError(npm, None, f"jsPsych 8 is not installed there ({path.relative_to(npm)} missing); {how}")
        out[name] = _SOURCE_MAP.sub(b"\n", path.read_bytes())
    for package, version in packages.items():
        meta = npm / "node_modules" / package / "package.json"
        found = json.loads(meta.read_text(encoding="utf-8")).get("version") if meta.is_file() else None
        if found != version:
            raise InputError(npm, None, f"{package} is {found or 'missing'}, the session needs {version}; {how}")
    return out
