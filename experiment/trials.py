"""The trial list of one session: the protocol's blocks and movies, checked against the stimulus set, in order.

Orders: ``fixed`` (as written, the paper's), ``random`` (shuffled within each block, seeded by the
protocol's seed and the participant id, so the same participant always gets the same order) and
``counterbalanced`` (row ``k mod n`` of a balanced Latin square for the k-th session in the database).
``block_order = "counterbalanced"`` rotates the blocks the same way. The order used is stored with the
session; a resumed session reads it back and never re-draws it.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from morphlab.errors import InputError
from morphlab.experiment.protocol import Protocol
from morphlab.manifest import MANIFEST, Entry, StimulusSet


@dataclass(frozen=True)
class PlannedTrial:
    seq: int  # position among all showings, practice included (1-based)
    trial: int | None  # tidy `trial`: position among the rated movies (1-based); None for practice
    block: str
    stimulus: Entry
    practice: bool


def check_stimuli(protocol: Protocol, stimset: StimulusSet) -> None:
    """Every stimulus id of the protocol exists in the set, in the block the protocol puts it.

    Raises
    ------
    InputError
        Naming the protocol file and field (``blocks[0].stimuli[2]``) with the set's ids.
    """
    for b, block in enumerate(protocol.blocks):
        for key, ids in (("stimuli", block.stimuli), ("practice", block.practice)):
            for i, sid in enumerate(ids):
                where = f"blocks[{b}].{key}[{i}]"
                stim = stimset.stimuli.get(sid)
                if stim is None:
                    known = ", ".join(sorted(stimset.stimuli))
                    raise InputError(
                        protocol.path,
                        where,
                        f"unknown stimulus id {sid!r}: {stimset.folder / MANIFEST} has {known}",
                    )
                if key == "stimuli" and stim.block != block.id:
                    raise InputError(
                        protocol.path,
                        where,
                        f"stimulus {sid!r} belongs to block {stim.block!r} in the manifest, not {block.id!r}",
                    )


def balanced_latin_square_row(n: int, row: int) -> list[int]:
    """Row `row` (mod n; mod 2n for odd n, whose square needs its mirror) of a balanced Latin square.

    >>> balanced_latin_square_row(4, 0), balanced_latin_square_row(4, 1)
    ([0, 1, 3, 2], [1, 2, 0, 3])
    """
    rows = n if n % 2 == 0 else 2 * n
    r = row % rows
    seq, j, k = [], 0, 0
    for i in range(n):
        if i < 2 or i % 2 != 0:
            value, j = j, j + 1
        else:
            value, k = n - k - 1, k + 1
        seq.append((value + r) % n)
    return seq[::-1] if r >= n else seq


def plan_trials(protocol: Protocol, stimset: StimulusSet, participant: str, index: int) -> list[PlannedTrial]:
    """The session's showings in order: per block its practice movies, then its rated movies.

    Parameters
    ----------
    protocol, stimset
        Checked with `check_stimuli` first.
    participant : str
        The participant id (seeds the random order).
    index : int
        How many sessions the database held before this one (row of the counterbalancing square).
    """
    check_stimuli(protocol, stimset)
    blocks = list(protocol.blocks)
    if protocol.block_order == "counterbalanced":
        blocks = [blocks[i] for i in balanced_latin_square_row(len(blocks), index)]
    digest = hashlib.sha256(f"{protocol.seed}:{participant}".encode()).digest()
    rng = np.random.default_rng(int.from_bytes(digest[:8], "little"))
    out: list[PlannedTrial] = []
    rated = 0
    for block in blocks:
        ids = list(block.stimuli)
        if protocol.order == "random":
            ids = [ids[i] for i in rng.permutation(len(ids))]
        elif protocol.order == "counterbalanced":
            ids = [ids[i] for i in balanced_latin_square_row(len(ids), index)]
        for sid in block.practice:
            out.append(PlannedTrial(len(out) + 1, None, block.id, stimset.stimuli[sid], True))
        for sid in ids:
            rated += 1
            out.append(PlannedTrial(len(out) + 1, rated, block.id, stimset.stimuli[sid], False))
    return out
