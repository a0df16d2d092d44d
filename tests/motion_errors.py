"""The check every bad-input test makes: a MotionFormatError naming the file, the line or field, and what was wrong."""

from __future__ import annotations

from contextlib import contextmanager

import pytest

from morphlab.stimuli.core.motion import MotionFormatError


@contextmanager
def format_error(source, where, *words: str):
    """Expect the block to raise MotionFormatError for source at where (line number or field), saying words."""
    with pytest.raises(MotionFormatError) as info:
        yield info
    err, text = info.value, str(info.value)
    assert (err.source, err.where) == (str(source), where), text
    assert text.startswith(str(source)) and all(w in text for w in words), text


def assert_reported(read, path, text: str, where, *words: str) -> None:
    """Write text to path and read it with read(path): a MotionFormatError for path at where, saying words."""
    path.write_text(text)
    with format_error(path, where, *words):
        read(path)
