"""Length units of motion files: explicit names, or 'auto' chosen by the figure's size.

'auto' measures the figure span: the longest path along the bones (sum of offset lengths) between
two leaves of the skeleton (end sites or childless joints). A root with one child is no leaf: in the
Bandai files its child's offset holds the take's start position, metres away. For a human the span runs
foot to hand or hand to hand: about 1.6-2.4 m for adults, down to about 1 m for a small child.
'auto' takes the unit that puts the span inside 0.8-3 m (a human), the one closest to 2 m if several do,
the one closest to that range if none does. Metres, millimetres and centimetres are then told apart for
any human; centimetres and inches (a factor of 2.54) overlap for spans of 80-118 raw units, where a child
in cm and a tall adult in inches look alike: 'auto' takes the adult, and the note says so. The note always
states the span and the unit assumed; pass units= for children, animals or partial skeletons.
"""

from __future__ import annotations

import numpy as np

from morphlab.errors import ArgumentError
from morphlab.stimuli.core.motion import MotionFormatError, Skeleton

METRES_PER_UNIT = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254}
UNIT_CHOICES = tuple(METRES_PER_UNIT) + ("auto",)
_SPELLINGS = {
    "meter": "m",
    "metre": "m",
    "centimeter": "cm",
    "centimetre": "cm",
    "millimeter": "mm",
    "millimetre": "mm",
    "inch": "in",
    "inches": "in",
}
HUMAN_SPAN_M = (0.8, 3.0)
_TYPICAL_SPAN_M = 2.0


def unit_named(text: str) -> str | None:
    """The unit a file names ('mm', 'MM', 'millimeters', 'metre' ...), or None if it is none of METRES_PER_UNIT."""
    word = text.strip().lower()
    word = _SPELLINGS.get(word.removesuffix("s"), word)
    return word if word in METRES_PER_UNIT else None


def check_units(units, function: str) -> str:
    """units if it is one of UNIT_CHOICES; ArgumentError naming the function's units= otherwise."""
    if not isinstance(units, str) or units not in UNIT_CHOICES:
        raise ArgumentError(function, "units", f"expected one of {', '.join(UNIT_CHOICES)}, found {units!r}")
    return units


def figure_span(skeleton: Skeleton) -> float:
    """Longest leaf-to-leaf bone path of the skeleton, in the skeleton's own length unit (inf if it overflows)."""
    n = skeleton.n_joints
    with np.errstate(over="ignore"):
        lengths = np.linalg.norm(skeleton.offsets, axis=1).tolist()
        end_lengths = np.linalg.norm(skeleton.end_offsets, axis=1).tolist()
    branches: list[list[float]] = [[] for _ in range(n)]
    for e, p in enumerate(skeleton.end_parents):
        branches[p].append(end_lengths[e])
    longest = 0.0
    for j in range(n - 1, -1, -1):  # children come after their parents
        top = sorted(branches[j], reverse=True)
        if len(top) >= 2:
            longest = max(longest, top[0] + top[1])
        height = top[0] if top else 0.0
        if j > 0:
            branches[skeleton.parents[j]].append(lengths[j] + height)
        elif len(top) == 1 and longest == 0.0:  # an unbranched chain: the root is one end of the path
            longest = height
    return longest


def resolve_units(units: str, skeleton: Skeleton, source) -> tuple[float, str]:
    """Metres per file unit and a note saying how the unit was chosen.

    skeleton is in the file's raw unit (only used for 'auto').
    """
    if units not in UNIT_CHOICES:
        raise MotionFormatError(source, "units", f"expected units one of {', '.join(UNIT_CHOICES)}, found {units!r}")
    if units != "auto":
        return METRES_PER_UNIT[units], f"lengths: {units} (given) -> m"
    span = figure_span(skeleton)
    if not np.isfinite(span):
        raise MotionFormatError(
            source, "units", "expected the bone lengths of a figure, found lengths too large to add up (overflow)"
        )
    if span == 0:
        return 1.0, "lengths: figure has no extent to judge the unit by; assumed m (load_motion(..., units=) sets it)"
    unit, others = _guess_unit(span)
    metres = span * METRES_PER_UNIT[unit]
    note = f"lengths: {unit} -> m (units='auto': figure span {span:.4g} file units = {metres:.3g} m"
    if others:
        note += "; as " + ", ".join(f"{u} it would be {span * METRES_PER_UNIT[u]:.3g} m" for u in others)
    elif not HUMAN_SPAN_M[0] <= metres <= HUMAN_SPAN_M[1]:
        note += f"; no unit gives a human span of {HUMAN_SPAN_M[0]:g}-{HUMAN_SPAN_M[1]:g} m"
    return METRES_PER_UNIT[unit], note + "; load_motion(..., units=) sets it if this is wrong)"


def _guess_unit(span: float) -> tuple[str, list[str]]:
    """The unit 'auto' takes for a figure span in file units, and the other units that give a human span too."""
    lo, hi = np.log(HUMAN_SPAN_M)

    def badness(unit: str) -> tuple[float, float]:
        log_m = np.log(span * METRES_PER_UNIT[unit])
        return max(lo - log_m, log_m - hi, 0.0), abs(log_m - np.log(_TYPICAL_SPAN_M))

    ranked = sorted(METRES_PER_UNIT, key=badness)
    return ranked[0], [u for u in ranked[1:] if badness(u)[0] == 0.0]
