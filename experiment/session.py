"""One lab session: checks first, then the window: instructions, practice, blocks, breaks, end.

Everything that can be wrong with the input (protocol, stimulus set, participant id and fields, a used
id, a changed stimulus set on resume) is found by `prepare`, before a window opens. `run` then shows
the trials from the first one not yet done; every answer is in the database the moment it is given.
A trial whose movie was interrupted shows the movie again (its ``showings`` count says so); a trial whose
movie ended resumes at its rating page with the answers given so far.
"""

from __future__ import annotations

import json
import platform
import sys
from dataclasses import dataclass
from pathlib import Path

from morphlab.analysis.responses import FREE_REPORT
from morphlab.errors import InputError
from morphlab.experiment import participant as pt
from morphlab.experiment.database import SessionDB, TrialRow
from morphlab.experiment.protocol import Protocol, load_protocol
from morphlab.experiment.simulate import SimulatedObserver
from morphlab.experiment.stimset import MANIFEST, StimulusSet, load_stimulus_set
from morphlab.experiment.timing import rate_warnings
from morphlab.experiment.trials import plan_trials

NO_VSYNC = 1.5  # a measured rate above this many times the nominal one means flips do not wait for vsync


@dataclass
class Prepared:
    protocol: Protocol
    stimset: StimulusSet
    db: SessionDB
    participant: str
    info: dict[str, str]
    session: int
    resumed: bool
    observer: SimulatedObserver | None
    simulated: bool  # the session's answers are marked simulated = yes


def prepare(
    protocol_path: str | Path,
    stimuli: str | Path,
    db_path: str | Path,
    participant: str | None,
    info: list[str] = (),
    resume: bool = False,
    simulate: bool = False,
    seed: int = 0,
) -> Prepared | None:
    """Check everything and open (or create) the participant's session; None when the dialog was cancelled.

    Raises
    ------
    InputError
        For a bad protocol, stimulus set, id or field; a used id without ``resume``; ``resume`` without a
        session; a finished session; a protocol or stimulus set that changed since the session began.
    """
    protocol = load_protocol(protocol_path)
    stimset = load_stimulus_set(stimuli)
    plan_trials(protocol, stimset, "check", 0)  # unknown ids, wrong blocks
    values = pt.parse_info(protocol, list(info))
    if participant is not None:
        participant = pt.check_id(protocol, participant)
    observer = None
    if simulate:
        if participant is None:
            raise InputError("--participant", None, "expected a participant id for a simulated session")
        observer = SimulatedObserver(participant, seed)
    db_path = Path(db_path)
    if not db_path.parent.is_dir():
        raise InputError("--db", None, f"expected a file in an existing folder, found {str(db_path)!r}")
    db = SessionDB(db_path, tuple(f.column for f in protocol.fields))
    stored = db.session_of(participant) if participant is not None else None
    if stored is not None:
        _check_resume(db, stored, protocol, stimset, resume)
        if db.is_simulated(participant) != simulate:
            raise InputError(
                "--simulate",
                None,
                f"the session of {participant!r} was begun "
                f"{'with' if not simulate else 'without'} --simulate; resume it the same way",
            )
        db.resume_session(stored["session"])
        info = db.participant_info(participant)
        return Prepared(protocol, stimset, db, participant, info, stored["session"], True, observer, simulate)
    if resume:
        raise InputError("--resume", None, f"no session of participant {participant!r} in {str(db_path)!r}")
    if observer is not None:
        values = observer.info(protocol, values)
    if participant is None or pt.missing(protocol, values):
        asked = pt.ask(protocol, participant or "", values)
        if asked is None:
            return None
        participant, values = asked
        if db.session_of(participant) is not None:
            raise InputError(
                "participant dialog",
                None,
                f"participant {participant!r} already has a session; "
                "to continue it run again with --participant and --resume",
            )
    checked = pt.check_info(protocol, values)
    index = db.count_sessions()
    trials = plan_trials(protocol, stimset, participant, index)
    session = {
        "protocol_name": protocol.name,
        "protocol_file": str(protocol.path.resolve()),
        "protocol_sha256": protocol.sha256,
        "protocol_text": protocol.path.read_text(encoding="utf-8"),
        "stimuli_dir": str(stimset.folder),
        "manifest_hash": stimset.content_hash,
        "order_mode": protocol.order,
        "block_order": protocol.block_order,
        "seed": protocol.seed,
        "order_index": index,
        "trial_order": json.dumps([t.stimulus.id for t in trials]),
        "software": json.dumps({"python": platform.python_version(), "platform": platform.platform()}),
    }
    sid = db.create_session(participant, checked, simulate, session, trials)
    return Prepared(protocol, stimset, db, participant, checked, sid, False, observer, simulate)


def _check_resume(db: SessionDB, stored: dict, protocol: Protocol, stimset: StimulusSet, resume: bool) -> None:
    who = stored["participant"]
    if not resume:
        raise InputError(
            "--participant",
            None,
            f"participant {who!r} already has a session in {str(db.path)!r} (status {stored['status']}); "
            "pass --resume to continue it, or choose a new id",
        )
    if stored["status"] == "completed":
        raise InputError("--resume", None, f"the session of participant {who!r} is already complete")
    if stored["protocol_sha256"] != protocol.sha256:
        raise InputError(
            protocol.path, None, f"the protocol changed since the session of {who!r} began ({stored['protocol_file']})"
        )
    if stored["manifest_hash"] != stimset.content_hash:
        changed = [
            f"{t.stimulus} ({'missing' if t.stimulus not in stimset.stimuli else 'movie changed'})"
            for t in db.trials(stored["session"])
            if t.stimulus not in stimset.stimuli or stimset.stimuli[t.stimulus].sha256 != t.sha256
        ]
        raise InputError(
            stimset.folder / MANIFEST,
            "content_hash",
            f"the stimulus set changed since the session of {who!r} began: content_hash was "
            f"{stored['manifest_hash'][:16]}..., now {stimset.content_hash[:16]}...; "
            + (f"changed stimuli: {', '.join(changed)}" if changed else "the movies are the same but the set is not")
            + "; resume with the set the session began with",
        )


def run(prep: Prepared) -> str:
    """Show the session in a PsychoPy window; the final status (completed, escaped).

    A crash leaves the status ``running``: the session resumes with ``--resume``.
    """
    from morphlab.experiment.screens.ui import Escaped, Screen

    protocol, db, sid = prep.protocol, prep.db, prep.session
    screen = Screen(protocol.display, protocol.texts, prep.observer)

    def show(name: str, text: str, seq: int | None = None) -> None:
        db.event(sid, "screen", name, seq)  # the audit trail says what was on screen when
        screen.message(text)

    try:
        refresh, paced = _refresh(screen, protocol, db, sid)
        rows = db.trials(sid)
        todo = [r for r in rows if r.done is None]
        for w in rate_warnings(refresh, [prep.stimset.stimuli[r.stimulus].fps for r in todo]):
            _warn(db, sid, w)
        show(
            "resume" if prep.resumed else "instructions",
            protocol.texts.resume if prep.resumed else protocol.texts.instructions,
        )
        first = rows.index(todo[0]) if todo else len(rows)
        for i in range(first, len(rows)):
            row, before = rows[i], rows[i - 1] if i else None
            after = rows[i + 1] if i + 1 < len(rows) else None
            block = protocol.block(row.block)
            if i != first and before.block != row.block:
                show("break", protocol.texts.block_break, row.seq)
            if (i != first or not prep.resumed) and (before is None or before.block != row.block) and block.intro:
                show("intro", block.intro, row.seq)
            if row.practice and (i != first or not prep.resumed) and (before is None or not before.practice):
                show("practice", protocol.texts.practice_intro, row.seq)
            _trial(prep, screen, row, refresh, paced)
            if row.practice and (after is None or not after.practice or after.block != row.block):
                show("practice_end", protocol.texts.practice_end, row.seq)
        db.end_session(sid, "completed")
        show("end", protocol.texts.end)
        return "completed"
    except Escaped:
        db.event(sid, "escape", "the participant ended the session")
        db.end_session(sid, "escaped")
        return "escaped"
    finally:
        screen.close()


def _refresh(screen, protocol: Protocol, db: SessionDB, sid: int) -> tuple[float, bool]:
    """The rate frames are counted against, and whether the session paces flips itself (no vsync)."""
    nominal = protocol.display.refresh_hz
    measured = screen.measure_refresh()
    if measured is None or measured > NO_VSYNC * nominal:
        found = "irregular flips" if measured is None else f"{measured:.0f} Hz"
        _warn(
            db,
            sid,
            f"flips do not wait for the display's refresh ({found}; no vsync, e.g. Xvfb): frames are "
            f"paced by the clock at the protocol's {nominal:g} Hz, not locked to a display",
        )
        return nominal, True
    if abs(measured - nominal) > 0.02 * nominal:
        _warn(db, sid, f"the display refreshes at {measured:.2f} Hz, the protocol expects {nominal:g} Hz")
    db.event(sid, "refresh", f"{measured:.3f} Hz")
    return measured, False


def _warn(db: SessionDB, sid: int, message: str) -> None:
    print(f"morphlab session: warning: {message}", file=sys.stderr)
    db.event(sid, "warning", message)


def _trial(prep: Prepared, screen, row: TrialRow, refresh: float, paced: bool) -> None:
    from morphlab.experiment.screens.movie import play
    from morphlab.experiment.screens.rating import RatingPage

    db, sid, block = prep.db, prep.session, prep.protocol.block(row.block)
    stim = prep.stimset.stimuli[row.stimulus]
    while row.movie_end is None:
        db.movie_started(sid, row.seq)
        db.event(sid, "movie", row.stimulus, row.seq)
        stats = play(screen, stim, refresh, paced, prep.protocol.display.movie_size)
        if stats is not None:
            db.movie_done(sid, row.seq, stats.as_row())
            break
        screen.confirm_escape()  # no: the interrupted movie is shown again
    base = {f.column: prep.info[f.name] or None for f in prep.protocol.fields}
    base.update(
        participant=prep.participant,
        block=row.block,
        trial=row.trial,
        stimulus=row.stimulus,
        method=row.method,
        simulated="yes" if prep.simulated else "no",
        session=sid,
        practice=row.practice,
    )
    stored = db.answers(sid, row.block, row.stimulus, row.practice)
    values = {i: stored[(s.scale, s.part)][0] for i, s in enumerate(block.scales) if (s.scale, s.part) in stored}
    text = (stored.get((FREE_REPORT, "whole")) or (None, ""))[1] or ""
    page = RatingPage(screen, block, values, text)
    db.rating_shown(sid, row.seq)
    db.event(sid, "rating", row.stimulus, row.seq)

    def on_rate(i: int, value: int, rt: float) -> None:
        db.answer(base, block.scales[i].part, block.scales[i].scale, value, rt, None)

    def on_text(typed: str, rt: float) -> None:
        db.answer(base, "whole", FREE_REPORT, None, rt, typed)

    page.run(on_rate, on_text)
    if (FREE_REPORT, "whole") not in stored and not page.textbox.text:
        db.answer(base, "whole", FREE_REPORT, None, None, "")  # one report row per movie, empty if none
    db.trial_done(sid, row.seq)
