"""Simulated observers for scripted sessions: they fill in the participant fields and answer every page.

Response model (deliberately plain; the session knows nothing of the stimuli): each observer has an
offset drawn from N(0, 0.6) scale points; each rating is 3 + offset + N(0, 1) rounded and clipped to 1..5.
Free reports are an empty report or one of a few fixed phrases. Everything they answer is stored with
``simulated = yes``, so reports label it SIMULATED DATA.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from typing import Literal
from typing import Protocol as Interface

import numpy as np

from morphlab.experiment.protocol import Block, Field
from morphlab.responses import SCALE_POINTS

# What an observer does on a rating page, at seconds after its onset: rate (scale row, value) by a click or by the
# lab's digit key (key; the browser participant's answer sources), type a report, continue
Action = (
    tuple[float, Literal["rate", "key"], tuple[int, int]]
    | tuple[float, Literal["text"], str]
    | tuple[float, Literal["continue"], None]
)


class HasFields(Interface):
    """What `SimulatedObserver.info` reads of a protocol (an `experiment.protocol.Protocol`, or the fields a served
    page names): its participant fields."""

    @property
    def fields(self) -> Sequence[Field]: ...


REPORTS = ("", "", "the feet seem to slide", "arms pass through the body", "movement looks jerky at times")


class SimulatedObserver:
    """One simulated participant, reproducible from the participant id and a seed.

    Parameters
    ----------
    participant : str
    seed : int
    step_s : float
        Seconds between two answers on a page (and to read a text screen).
    """

    def __init__(self, participant: str, seed: int = 0, step_s: float = 0.15):
        digest = hashlib.sha256(f"{seed}:{participant}".encode()).digest()
        self.rng = np.random.default_rng(int.from_bytes(digest[:8], "little"))
        self.offset = self.rng.normal(0, 0.6)
        self.step_s = self.read_s = step_s

    def info(self, protocol: HasFields, given: dict[str, str]) -> dict[str, str]:
        """Participant fields: the given values, the others drawn from the allowed values."""
        out = dict(given)
        for f in protocol.fields:
            if str(out.get(f.name, "")).strip():
                continue
            if f.kind == "choice":
                out[f.name] = str(self.rng.choice(f.choices))
            elif f.kind == "int":
                out[f.name] = str(int(self.rng.integers(f.low, min(f.high, f.low + 40) + 1)))
            else:
                out[f.name] = "simulated"
        return out

    def plan(self, block: Block, values: dict[int, int], text: str) -> list[Action]:
        """Timed actions for one rating page: (seconds after onset, "rate"|"text"|"continue", argument)."""
        actions: list[Action] = []
        t = self.step_s
        for row in range(len(block.scales)):
            if row not in values:
                v = int(np.clip(np.rint(3 + self.offset + self.rng.normal()), 1, SCALE_POINTS))
                actions.append((t, "rate", (row, v)))
                t += self.step_s
        report = text or str(self.rng.choice(REPORTS))
        if block.free_report.required and not report:
            report = REPORTS[-1]
        if report != text:
            actions.append((t, "text", report))
            t += self.step_s
        actions.append((t, "continue", None))
        return actions
