"""Fuzzing the BVH and ASF/AMC readers: mutated files give a Motion or MotionFormatError, nothing else (not even a
numpy RuntimeWarning)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from morphlab.stimuli.core.motion import Motion, MotionFormatError
from morphlab.stimuli.io import parse_amc, parse_asf, parse_bvh
from morphlab.stimuli.io.asf_amc import _fast_frames, _frames_line_by_line
from tests.test_io_asfamc import TOY_AMC, TOY_ASF
from tests.test_io_bvh import ODD_BVH
from tests.test_io_variants import figure_bvh

pytestmark = pytest.mark.slow  # fuzzed motion files (not in the quick lane)

# any channel order and position channels; a CRLF file with a byte-order mark, a root without positions,
# a joint without channels and scientific notation
BVH_BASES = [
    ODD_BVH,
    "\ufeff" + figure_bvh(root_position=False, still=("Spine",), number=lambda x: f"{x:.3e}").replace("\n", "\r\n"),
]

JUNK = [
    "{",
    "}",
    "JOINT",
    "End",
    "Site",
    "ROOT",
    "OFFSET",
    "CHANNELS",
    "MOTION",
    "Frames:",
    "Frame",
    "Time:",
    "6",
    "0",
    "-1",
    "1e308",
    "5e-324",
    "1e-320",
    "nan",
    "inf",
    "-0",
    "999999999",
    "Xrotation",
    "Zposition",
    "x",
    "\n",
    "\r",
    "\t",
    "",
    "é",
    "\x00",
    "root",
    "a",
    "b",
    "c",
    "1",
    "2",
    ":RADIANS",
    "#",
]


def mutate(text: str, data) -> str:
    """Delete, duplicate or replace tokens, insert junk, truncate: a few random edits of a valid file."""
    tokens = text.replace("\n", " \n ").split(" ")
    for _ in range(data.draw(st.integers(1, 4))):
        if not tokens:
            break
        i = data.draw(st.integers(0, len(tokens) - 1))
        op = data.draw(st.sampled_from(["delete", "duplicate", "replace", "insert", "truncate"]))
        if op == "delete":
            del tokens[i]
        elif op == "duplicate":
            tokens.insert(i, tokens[i])
        elif op == "replace":
            tokens[i] = data.draw(st.sampled_from(JUNK) | st.text(max_size=6))
        elif op == "insert":
            tokens.insert(i, data.draw(st.sampled_from(JUNK)))
        else:
            tokens = tokens[:i]
    return " ".join(tokens).replace(" \n ", "\n")


def reads_or_reports(parse) -> None:
    try:
        assert isinstance(parse(), Motion)
    except MotionFormatError:
        pass


@pytest.mark.filterwarnings("error::RuntimeWarning")
@settings(max_examples=1000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_mutated_bvh_gives_a_motion_or_a_motion_format_error(data):
    text = mutate(data.draw(st.sampled_from(BVH_BASES)), data)
    units = data.draw(st.sampled_from(["auto", "cm"]))
    reads_or_reports(lambda: parse_bvh(text, units=units))


ASF = parse_asf(TOY_ASF, units="cm")


@pytest.mark.filterwarnings("error::RuntimeWarning")
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_mutated_asf_and_amc_give_a_motion_or_a_motion_format_error(data):
    if data.draw(st.booleans()):
        reads_or_reports(lambda: parse_amc(mutate(TOY_AMC, data), ASF))
    else:
        text = mutate(TOY_ASF, data)
        reads_or_reports(lambda: parse_amc(TOY_AMC, parse_asf(text, units="auto")))


FIXED_ORDER_AMC = "\n".join(
    TOY_AMC.split("\n")[:8]
    + ["root -0.3 11 -0.2 21 -0.1 31", "a -0.5 0.2 -0.1 -0.2 -0.3", "b -0.4 0.5", "c -0.1 0.5 -0.3", ""]
)


@settings(max_examples=500, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_fast_amc_parser_accepts_only_what_the_line_reader_reads_the_same(data):
    text = mutate(FIXED_ORDER_AMC, data)
    lines = text.replace("\r\n", "\n").replace("\r", "\n").split("\n")
    start = next((i for i, line in enumerate(lines) if line.strip() and line.lstrip()[0] not in "#:"), None)
    if start is None:
        return
    dof_count = {"root": 6} | {b.name: len(b.dof) for b in ASF.bones}
    fast = _fast_frames("\n".join(lines), lines, start, dof_count)
    if fast is not None:
        slow = _frames_line_by_line(lines, start, dof_count, "fuzz")
        assert fast.keys() == slow.keys() and all(np.array_equal(fast[k], slow[k]) for k in slow)
