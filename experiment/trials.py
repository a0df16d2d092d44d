"""The trial list of one session: the protocol's blocks and movies, checked against the stimulus set, in order.

Orders of the movies within each block: ``fixed`` (as written, the paper's), ``latin`` (a row of a balanced
Latin square, Williams' design for first-order carry-over: for n movies n rows, for an odd n the square and its
mirror, 2n rows) and ``random`` (shuffled, seeded by the protocol's seed and the list). ``block_order = "latin"``
orders the blocks by a row of their square the same way. ``counterbalanced`` is read as ``latin`` (deprecated).

Which row (the *list*) a session uses depends on the participant alone, never on the database: the list is
given (``session run --list N``) or a stable hash of the participant id modulo the number of lists
(`list_count`), so two lab computers give a participant the same list, and test or escaped sessions use up
none. The list used is stored with the session (``order_index``); a resumed session reads its trial order back
and never re-draws it. ``session orders`` prints the lists a set of ids gets.

With ``repeats = N`` every rated movie of a block is shown N times, in N passes over the block: pass r (0-based)
uses list + r of a Latin order and its own random draw, so each showing (``repetition`` r + 1) has its own
answers. No movie follows itself: a block's last practice movie is never its first rated movie (a Latin row
that would begin with it has its first movie moved to its end, a random draw that would is drawn again, a fixed
order that does is refused), and a pass never begins with the movie that ended the pass before it (moved to
its end).
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass

import numpy as np

from morphlab.errors import InputError
from morphlab.experiment.protocol import Block, Protocol
from morphlab.experiment.stimuli import SessionStimuli, of_sets
from morphlab.manifest import Entry, StimulusSet

RANDOM_LISTS = 10**6  # draws a random order chooses among (times the rows of a Latin block order)


@dataclass(frozen=True)
class PlannedTrial:
    seq: int  # position among all showings, practice included (1-based)
    trial: int | None  # tidy `trial`: position among the rated movies (1-based); None for practice
    block: str
    stimulus: Entry
    practice: bool
    repetition: int = 1  # the movie's showing to the participant, 1-based


def check_stimuli(protocol: Protocol, stimuli: SessionStimuli) -> None:
    """Every stimulus id of the protocol exists in the session's sets; every rated one in the block the protocol
    puts it (practice movies may come from any block or set).

    Raises
    ------
    InputError
        Naming the protocol file and field (``blocks[0].stimuli[2]``) with the set's ids.
    """
    for b, block in enumerate(protocol.blocks):
        for key, ids in (("stimuli", block.stimuli), ("practice", block.practice)):
            for i, sid in enumerate(ids):
                where = f"blocks[{b}].{key}[{i}]"
                stim = stimuli.stimuli.get(sid)
                if stim is None:
                    known = ", ".join(sorted(stimuli.stimuli))
                    raise InputError(
                        protocol.path, where, f"unknown stimulus id {sid!r}: {stimuli.manifests} has {known}"
                    )
                if key == "stimuli" and stim.block != block.id:
                    raise InputError(
                        protocol.path,
                        where,
                        f"stimulus {sid!r} belongs to block {stim.block!r} in the manifest, not {block.id!r}",
                    )


def square_rows(n: int) -> int:
    """Rows of the balanced Latin square of n conditions: n, or 2n for an odd n (the square and its mirror)."""
    return n if n % 2 == 0 or n == 1 else 2 * n


def balanced_latin_square_row(n: int, row: int) -> list[int]:
    """Row `row` (mod `square_rows(n)`) of Williams' balanced Latin square; rows n.. of an odd n are the mirrors.

    >>> balanced_latin_square_row(4, 0), balanced_latin_square_row(4, 1)
    ([0, 1, 3, 2], [1, 2, 0, 3])
    """
    r = row % square_rows(n)
    seq, j, k = [], 0, 0
    for i in range(n):
        if i < 2 or i % 2 != 0:
            value, j = j, j + 1
        else:
            value, k = n - k - 1, k + 1
        seq.append((value + r) % n)
    return seq[::-1] if r >= n else seq


def list_count(protocol: Protocol) -> int:
    """How many lists the protocol's orders have: 1 when fixed; for Latin orders the least common multiple of the
    rows of every square used (the blocks', each block's movies'), so that list k uses row k mod rows of each;
    random orders `RANDOM_LISTS` draws as many times."""
    sizes = [len(protocol.blocks)] if protocol.block_order == "latin" else []
    sizes += [len(b.stimuli) for b in protocol.blocks] if protocol.order == "latin" else []
    count = math.lcm(*(square_rows(n) for n in sizes))
    return count * RANDOM_LISTS if protocol.order == "random" else count


def assign_list(protocol: Protocol, participant: str, chosen: int | None = None) -> int:
    """The list of a participant's session: `chosen` (``--list N``) when given, else a stable hash of the id.

    Raises
    ------
    InputError
        For a chosen list outside 0 .. list_count - 1.
    """
    count = list_count(protocol)
    if chosen is None:
        return int.from_bytes(hashlib.sha256(participant.encode()).digest()[:8], "big") % count
    if not 0 <= chosen < count:
        raise InputError(
            "--list",
            None,
            f"expected a list number from 0 to {count - 1} (the orders of {str(protocol.path)!r} have {count} "
            f"list{'s' if count > 1 else ''}), found {chosen}",
        )
    return chosen


def _movies(protocol: Protocol, b: int, block: Block, row: int, repetition: int, last: str | None) -> list[str]:
    """The block's rated movies of one pass (`repetition`, 0-based) in the list's order, never beginning with
    `last`, the movie shown just before (the block's last practice movie, or the previous pass's last)."""
    ids = list(block.stimuli)
    if protocol.order == "latin":
        ids = [ids[i] for i in balanced_latin_square_row(len(ids), row + repetition)]
        if ids[0] == last:  # the least change to the row's carry-over pairs: one pair replaced
            ids = ids[1:] + ids[:1]
    elif protocol.order == "random":
        draw = f"{protocol.seed}:{row}:{block.id}" + (f":{repetition}" if repetition else "")
        digest = hashlib.sha256(draw.encode()).digest()
        rng = np.random.default_rng(int.from_bytes(digest[:8], "little"))
        order = rng.permutation(len(ids))
        while ids[order[0]] == last and len(ids) > 1:  # drawn again from the same generator: deterministic
            order = rng.permutation(len(ids))
        ids = [ids[i] for i in order]
    if repetition and ids[0] == last and len(ids) > 1:
        ids = ids[1:] + ids[:1]
    if ids[0] == last and not repetition:
        why = "the block's only rated movie" if len(ids) == 1 else "the first rated movie of the fixed order"
        raise InputError(
            protocol.path,
            f"blocks[{b}].practice",
            f"the practice movie {last!r} is {why}: it would be shown twice in a row; practise on another movie"
            + ("" if len(ids) == 1 else ", or put another movie first"),
        )
    return ids


def plan_trials(protocol: Protocol, stimuli: SessionStimuli | StimulusSet, row: int) -> list[PlannedTrial]:
    """The session's showings in order: per block its practice movies, then its rated movies (``repeats``
    passes).

    Parameters
    ----------
    protocol, stimuli
        The session's stimuli (or one set), checked with `check_stimuli` first.
    row : int
        The session's list (`assign_list`): the row of every Latin square, the draw of a random order.

    Raises
    ------
    InputError
        For an id the set lacks or puts in another block, or a practice movie that the fixed order shows
        again at once.
    """
    stimuli = stimuli if isinstance(stimuli, SessionStimuli) else of_sets(stimuli)
    check_stimuli(protocol, stimuli)
    blocks = list(enumerate(protocol.blocks))
    if protocol.block_order == "latin":
        blocks = [blocks[i] for i in balanced_latin_square_row(len(blocks), row)]
    out: list[PlannedTrial] = []
    rated = 0
    for b, block in blocks:
        for sid in block.practice:
            out.append(PlannedTrial(len(out) + 1, None, block.id, stimuli.stimuli[sid], True))
        last = block.practice[-1] if block.practice else None
        for repetition in range(protocol.repeats):
            ids = _movies(protocol, b, block, row, repetition, last)
            for sid in ids:
                rated += 1
                out.append(PlannedTrial(len(out) + 1, rated, block.id, stimuli.stimuli[sid], False, repetition + 1))
            last = ids[-1]
    return out
