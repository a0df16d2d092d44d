"""The project's errors: every bad file, field or argument a user can fix is reported as an InputError.

One hierarchy, so that callers catch one class (the command line turns it into one line on stderr and exit
code 2): InputError (a ValueError) for bad input in general, with subclasses where the kind helps:
ArgumentError for a bad argument of a Python function (source = the function, where = the argument), and
morphlab.stimuli.core.motion.MotionFormatError for a bad motion file. This module imports nothing of the
project, so that every module can use it.
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path


class InputError(ValueError):
    """Bad input: names the source (file), where in it (line number or field), and what was wrong.

    The message should say what was expected and what was found.
    """

    def __init__(self, source: str | Path, where: str | int | None, message: str):
        self.source, self.where, self.detail = str(source), where, message
        if where is None:
            loc = self.source
        elif isinstance(where, int):
            loc = f"{self.source}, line {where}"
        else:
            loc = f"{self.source}, {where}"
        super().__init__(f"{loc}: {message}")


class ArgumentError(InputError, TypeError):
    """A bad argument of a public Python function: names the function, the argument, what was expected and found.

    It is a TypeError as well as a ValueError, so callers that caught either before still catch it.
    """

    def __init__(self, function: str, argument: str, message: str):
        super().__init__(function, argument, message)


def load_toml(path: str | Path) -> dict:
    """Read a TOML study file; syntax errors come back as InputError with the line, a folder or a file that
    cannot be read as InputError too."""
    path = Path(path)
    if path.is_dir():
        raise InputError(path, None, "expected a TOML file, found a folder")
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise InputError(path, None, "file not found") from None
    except UnicodeDecodeError:
        raise InputError(path, None, "not valid TOML: not UTF-8 text") from None
    except OSError as exc:
        raise InputError(path, None, f"cannot read: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        # Python 3.11 keeps the position only in the message: "... (at line 3, column 5)"
        found = re.search(r"\(at line (\d+), column \d+\)", str(exc))
        line = int(found.group(1)) if found else None
        raise InputError(path, line, f"not valid TOML: {str(exc).split(' (at line')[0]}") from None
