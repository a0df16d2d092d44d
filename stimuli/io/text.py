"""Shared text handling of the motion readers: file bytes to lines, and one finite-number test."""

from __future__ import annotations

import math
import re
from pathlib import Path

from morphlab.stimuli.core.motion import MotionFormatError


def read_text(path: Path) -> str:
    """The file's text (UTF-8 with or without a byte-order mark, else Latin-1, which decodes any bytes)."""
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise MotionFormatError(path, None, f"cannot read file: {exc.strerror or exc}") from None
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        return raw.decode("latin-1")


def normalise(text: str) -> str:
    """Text with LF line ends (from CRLF or old Mac CR files) and no byte-order mark, so line numbers match editors."""
    if "\r" in text:
        text = text.replace("\r\n", "\n").replace("\r", "\n")
    return text.removeprefix("\ufeff")


_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?", re.ASCII)


def finite(tok: str) -> float | None:
    """The token as a finite float if it is a plain ASCII decimal (as numpy reads them), else None.

    Stricter than float(), which also takes '1_0', non-ASCII digits, 'nan' and 'inf': the line-by-line
    passes that explain errors must reject what numpy's fast parse rejected.
    """
    if not _NUMBER.fullmatch(tok):
        return None
    value = float(tok)
    return value if math.isfinite(value) else None
