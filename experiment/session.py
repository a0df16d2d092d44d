"""One lab session: checks first, then the window: instructions, practice, blocks, breaks, end.

The movies may come from several stimulus sets (`experiment.stimuli`), each checked by its own manifest.
``repeats`` shows every rated movie in as many passes (`trials`), each showing with its own answers; breaks
come between blocks and, within one, after every ``break_every_trials`` rated showings or once
``break_every_minutes`` passed since the last break. A ``--test`` session is marked (``sessions.test``,
``test = yes`` on its answers) and resumes only as one. Each run stores its environment (screen, refresh,
pixels per degree, OS, versions: `experiment.environment`).

Everything that can be wrong with the input (protocol, stimulus set, participant id and fields, a used
id, a changed stimulus set on resume, a database of another study) is found by `prepare`, before a window
opens. The stimulus set is read through the contract `morphlab.manifest.read_set`: every movie's sha256, size,
frame count and rate checked when the set is opened; the set hash stored with the session covers every movie's
sha256 and renderer, so a resume with any movie changed is refused, naming it. `run` then shows the trials
from the first one not yet done; every answer is in the database the moment it is given. Each movie is checked
again just before it is shown (its sha256) and while it plays (the decoded size and frame count); a movie that
is not its manifest entry, or a database that can no longer be written (full disk), stops the session with one
line: its status is left resumable and every answer given is kept. A trial whose movie was interrupted shows
the movie again (its ``showings`` count says so); a trial whose movie ended resumes at its rating page with the
answers given so far. A resumed session shows the resume text, then the instructions again, then the intro of
the block it stopped in and, when it stopped in practice, the practice intro, as a new start would.

Movies keep their duration at any refresh rate (`screens.movie`, `timing`); with ``display.timing =
"refuse-nonmultiple"`` a movie whose rate does not divide the refresh rate is refused before any window opens.
Each trial stores its movie's timing and a ``timing_flag`` where its duration is off by more than
``display.max_duration_error_ms`` (default one refresh period) or it skipped more than
``display.max_dropped_frames`` frames; a completed or escaped session prints a timing summary on stderr and
stores it as a ``timing`` event.

One database holds one study: a new session whose protocol ``name`` differs from that of the sessions stored is
refused. One process runs a session at a time: it holds ``<db>.session-<N>.lock`` (N the session number; the file
says which process, host and since when) from `prepare` to `Prepared.close`, and a second run or resume of the
participant meanwhile is refused naming that process; the lock of a killed process is taken over.
"""

from __future__ import annotations

import contextlib
import json
import os
import platform
import socket
import sys
import time
import typing
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from morphlab import manifest
from morphlab.errors import InputError
from morphlab.experiment import environment, geometry
from morphlab.experiment import participant as pt
from morphlab.experiment.database import SessionDB, TrialRow, now
from morphlab.experiment.protocol import Protocol, read_protocol
from morphlab.experiment.simulate import SimulatedObserver
from morphlab.experiment.stimuli import SessionStimuli, open_stimuli
from morphlab.experiment.timing import FrameStats, flips_per_frame, rate_warnings
from morphlab.experiment.trials import PlannedTrial, assign_list, plan_trials
from morphlab.output import Lock, os_errors
from morphlab.responses import FREE_REPORT

NO_VSYNC = 1.5  # a measured rate above this many times the nominal one means flips do not wait for vsync


@dataclass
class Prepared:
    protocol: Protocol
    stimuli: SessionStimuli
    db: SessionDB
    participant: str
    info: dict[str, str]
    session: int
    resumed: bool
    observer: SimulatedObserver | None
    simulated: bool  # the session's answers are marked simulated = yes
    test: bool  # a --test session: its answers are marked test = yes
    lock: Lock  # held while this process runs the session

    def close(self) -> None:
        """Close the database and let another process run the session."""
        self.db.close()
        self.lock.release()


def check_display() -> None:
    """A session needs a window: on Linux an X (or Wayland) display, without which PsychoPy stops with a traceback
    deep in pyglet. Checked after the input and before anything is stored, so that no session is begun (or resumed)
    that cannot be shown."""
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise InputError(
            "display",
            None,
            "expected a display for the session window, found none (DISPLAY is not set); on a headless machine run "
            'it under xvfb-run -a -s "-screen 0 1280x1024x24"',
        )


def check_window(protocol: Protocol, stimuli: SessionStimuli) -> None:
    """A window can be shown (`check_display`) and the protocol's sizes in degrees fit it (`geometry`): checked
    before a session is stored, so that a refused protocol uses up no participant id."""
    check_display()
    geometry.check_session(protocol, stimuli)


def prepare(
    protocol_path: str | Path,
    stimuli: str | Path | list[str | Path],
    db_path: str | Path,
    participant: str | None,
    info: Sequence[str] = (),
    resume: bool = False,
    simulate: bool = False,
    seed: int = 0,
    order_list: int | None = None,
    test: bool = False,
) -> Prepared | None:
    """Check everything and open (or create) the participant's session, locked for this process; None when the
    dialog was cancelled. Call ``close()`` on the result when the session ends. `stimuli`: one set folder or a
    list of them (`experiment.stimuli`); `test`: a test of the setup, marked so that analyze leaves it out.

    Raises
    ------
    InputError
        For a bad protocol, stimulus set, database, id or field; a used id without ``resume``; ``resume`` without
        a session; a finished session; a session another process runs; a protocol or stimulus set that changed
        since the session began; a new session of another protocol than the database's sessions.
    """
    protocol = read_protocol(protocol_path)
    opened = open_stimuli(stimuli, verify=True)
    plan_trials(protocol, opened, assign_list(protocol, "", order_list))  # unknown ids, wrong blocks, --list
    check_rates(protocol, opened, protocol.display.refresh_hz, "display.refresh_hz")
    values = pt.parse_info(protocol, list(info))
    if participant is not None:
        participant = pt.check_id(protocol, participant)
    observer = None
    if simulate:
        if participant is None:
            raise InputError("--participant", None, "expected a participant id for a simulated session")
        observer = SimulatedObserver(participant, seed)
    if resume and not Path(db_path).exists():  # nothing to resume: refused before a database file is made
        detail = f"no session of participant {participant!r} in {str(db_path)!r} (no such file)"
        raise InputError("--resume", None, detail)
    db = SessionDB(db_path, tuple(f.column for f in protocol.fields))
    try:
        return _open(protocol, opened, db, participant, values, resume, simulate, observer, order_list, test)
    except BaseException:
        db.close()
        raise


def _open(
    protocol: Protocol,
    stimuli: SessionStimuli,
    db: SessionDB,
    participant: str | None,
    values: dict[str, str],
    resume: bool,
    simulate: bool,
    observer: SimulatedObserver | None,
    order_list: int | None,
    test: bool,
) -> Prepared | None:
    stored = db.session_of(participant) if participant is not None else None
    if participant is not None and stored is not None:
        sid = stored["session"]
        lock = _lock(db, sid, participant, "--resume" if resume else "--participant")
        try:
            check_resume(db, stored, protocol, stimuli, resume)
            if json.loads(stored["software"] or "{}").get("front_end") == "web":
                raise InputError(
                    "--resume",
                    None,
                    f"the session of {participant!r} was begun in the browser (session serve); it continues there "
                    "when the participant opens the link again",
                )
            for flag, given, stored_as in (("--simulate", simulate, db.is_simulated(participant)),
                                           ("--test", test, bool(stored["test"]))):  # fmt: skip
                if given != stored_as:
                    raise InputError(
                        flag,
                        None,
                        f"the session of {participant!r} was begun {'with' if stored_as else 'without'} {flag}; "
                        "resume it the same way",
                    )
            if order_list is not None and order_list != stored["order_index"]:
                raise InputError(
                    "--list",
                    None,
                    f"the session of {participant!r} was begun with list {stored['order_index']}, not {order_list}; "
                    "resume it without --list (its stored order is kept)",
                )
            check_window(protocol, stimuli)
            db.resume_session(sid)
            info = db.participant_info(participant)
        except BaseException:
            lock.release()
            raise
        return Prepared(protocol, stimuli, db, participant, info, sid, True, observer, simulate, test, lock)
    if resume:
        raise InputError("--resume", None, f"no session of participant {participant!r} in {str(db.path)!r}")
    check_study(db, protocol)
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
    index = assign_list(protocol, participant, order_list)  # by the participant, never by the sessions stored
    trials = plan_trials(protocol, stimuli, index)
    session = session_record(protocol, stimuli, index, trials, test)
    check_window(protocol, stimuli)
    sid = db.create_session(participant, checked, simulate, session, trials)
    lock = _lock(db, sid, participant, "--participant")
    return Prepared(protocol, stimuli, db, participant, checked, sid, False, observer, simulate, test, lock)


def session_record(
    protocol: Protocol, stimuli: SessionStimuli, index: int, trials: list[PlannedTrial], test: bool, **software
) -> dict:
    """The sessions row of a new session (`SessionDB.create_session`): protocol, sets, list and trial order;
    `software`: more of what ran it (the browser session's ``front_end``)."""
    return {
        "protocol_name": protocol.name,
        "protocol_file": str(protocol.path.resolve()),
        "protocol_sha256": protocol.sha256,
        "protocol_text": protocol.path.read_text(encoding="utf-8"),
        "stimuli_dir": str(stimuli.sets[0].folder),
        "stimuli": stimuli.record(),
        "manifest_hash": stimuli.content_hash,
        "test": int(test),
        "order_mode": protocol.order,
        "block_order": protocol.block_order,
        "seed": protocol.seed,
        "order_index": index,
        "trial_order": json.dumps([t.stimulus.id for t in trials]),
        "software": json.dumps({"python": platform.python_version(), "platform": platform.platform(), **software}),
    }


def check_rates(protocol: Protocol, stimuli: SessionStimuli, refresh_hz: float, found: str) -> None:
    """With ``display.timing = "refuse-nonmultiple"``: InputError naming the first movie of the protocol whose rate
    does not divide the refresh rate (`found` says where that rate comes from). Keep-duration plays any rate."""
    if protocol.display.timing != "refuse-nonmultiple":
        return
    for block in protocol.blocks:
        for sid in (*block.practice, *block.stimuli):
            fps = stimuli.stimuli[sid].fps
            if flips_per_frame(fps, refresh_hz) is None:
                raise InputError(
                    protocol.path,
                    "display.timing",
                    f"refuse-nonmultiple: movie {sid} is {fps:g} fps and the display refreshes at {refresh_hz:g} "
                    f"Hz ({found}), not a multiple of {fps:g}; use a display at a multiple of the movie rate, or "
                    'timing = "keep-duration" (frames held or skipped to keep each movie\'s duration)',
                )


def lock_path(db_path: Path, session: int) -> Path:
    """The lock file of one session: beside the database, ``<db>.session-<N>.lock``."""
    return db_path.with_name(f"{db_path.name}.session-{session}.lock")


def _lock(db: SessionDB, session: int, who: str, where: str) -> Lock:
    """The session's lock, taken for this process, its file saying which process holds it; InputError naming the
    process that holds it."""
    lock = Lock(lock_path(db.path, session))
    with os_errors(lock.path, "lock the session"):
        if not lock.acquire():
            holder = ""
            with contextlib.suppress(OSError, UnicodeDecodeError):
                holder = lock.path.read_text(encoding="utf-8").strip()
            raise InputError(
                where,
                None,
                f"the session of {who!r} in {str(db.path)!r} is running in another process "
                f"({holder or 'just starting'}); wait until it ends, or end it, before running it again",
            )
        try:  # the same file (no rename): the lock stays on it
            with open(lock.path, "w", encoding="utf-8") as fh:
                fh.write(f"pid {os.getpid()} on {socket.gethostname()} since {now()}\n")
        except BaseException:
            lock.release()
            raise
    return lock


def check_study(db: SessionDB, protocol: Protocol) -> None:
    """One database, one study: a new session's protocol has the name of the sessions stored."""
    other = [name for name in db.protocol_names() if name != protocol.name]
    if other:
        raise InputError(
            "--db",
            None,
            f"{str(db.path)!r} holds the sessions of the study {other[0]!r}, the protocol {str(protocol.path)!r} "
            f"is {protocol.name!r}: one database holds one study; choose another --db for this protocol",
        )


def check_resume(db: SessionDB, stored: dict, protocol: Protocol, stimuli: SessionStimuli, resume: bool) -> None:
    """A stored session may go on: asked to (`resume`), not complete, of the same protocol and stimulus sets.

    Raises
    ------
    InputError
        Saying which of these does not hold (the changed movies named).
    """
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
    if stored["manifest_hash"] != stimuli.content_hash:
        changed = [
            f"{t.stimulus} ({'missing' if t.stimulus not in stimuli.stimuli else 'movie changed'})"
            for t in db.trials(stored["session"])
            if t.stimulus not in stimuli.stimuli or stimuli.stimuli[t.stimulus].sha256 != t.sha256
        ]
        raise InputError(
            stimuli.manifests,
            "content_hash",
            f"the stimulus set changed since the session of {who!r} began: content_hash was "
            f"{stored['manifest_hash'][:16]}..., now {stimuli.content_hash[:16]}...; "
            + (f"changed stimuli: {', '.join(changed)}" if changed else "the movies are the same but the set is not")
            + "; resume with the set the session began with",
        )


def run(prep: Prepared) -> str:
    """Show the session in a PsychoPy window; the final status (completed, escaped).

    A crash leaves the status ``running``: the session resumes with ``--resume``.

    Raises
    ------
    InputError
        When a movie is not the one its manifest entry describes, or the database cannot be written: the
        session stops (status ``stopped`` where the database still takes it), every answer given is kept.
    """
    from morphlab.experiment.screens.ui import Escaped, Screen

    protocol, db, sid = prep.protocol, prep.db, prep.session
    screen = Screen(protocol.display, protocol.texts, prep.observer, source=protocol.path)

    def show(name: str, text: str, seq: int | None = None) -> None:
        db.event(sid, "screen", name, seq)  # the audit trail says what was on screen when
        screen.message(text)

    try:
        refresh, paced = _refresh(screen, protocol, db, sid)
        db.set_environment(sid, environment.describe(screen, protocol, refresh, paced))
        check_rates(protocol, prep.stimuli, refresh, "measured" if not paced else "display.refresh_hz")
        rows = db.trials(sid)
        todo = [r for r in rows if r.done is None]
        for w in rate_warnings(refresh, [prep.stimuli.stimuli[r.stimulus].fps for r in todo]):
            _warn(db, sid, w)
        if prep.resumed:  # then the instructions again, and the intros of where it stopped (below)
            show("resume", protocol.texts.resume)
        show("instructions", protocol.texts.instructions)
        first = rows.index(todo[0]) if todo else len(rows)
        rated = sum(not r.practice for r in rows)  # "movie k of n" counts the rated movies
        since, rest = 0, time.monotonic()  # rated showings and the clock since the last break (or the start)
        for i in range(first, len(rows)):
            row, before = rows[i], rows[i - 1] if i > first else None  # a resume begins as a fresh start
            after = rows[i + 1] if i + 1 < len(rows) else None
            pre, post = screens(protocol, before, row, after, break_due(protocol, since, time.monotonic() - rest))
            for name in pre:
                show(name, screen_text(protocol, name, row.block), row.seq)
                if name == "break":
                    since, rest = 0, time.monotonic()
            _trial(prep, screen, row, refresh, paced, rated)
            since += not row.practice
            for name in post:
                show(name, screen_text(protocol, name, row.block), row.seq)
        db.end_session(sid, "completed")
        timing_summary(db, sid)
        show("end", protocol.texts.end)
        return "completed"
    except Escaped:
        db.event(sid, "escape", "the participant ended the session")
        db.end_session(sid, "escaped")
        timing_summary(db, sid)
        return "escaped"
    except InputError as exc:
        with contextlib.suppress(InputError):  # the database itself may be what failed
            db.event(sid, "error", str(exc))
            db.end_session(sid, "stopped")
        kept = "the session stopped, every answer stored before is kept (--resume continues it)"
        raise InputError(exc.source, exc.where, f"{exc.detail}; {kept}") from None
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


def break_due(protocol: Protocol, since: int, elapsed_s: float) -> bool:
    """Whether a break is due within a block: after every ``break_every_trials`` rated showings (`since` the last
    break), or once ``break_every_minutes`` passed (`elapsed_s` seconds since the last break, or the start)."""
    every, minutes = protocol.break_every_trials, protocol.break_every_minutes
    return bool(every and since >= every) or bool(minutes and elapsed_s >= 60 * minutes)


class Showing(typing.Protocol):
    """What `screens` reads of a showing: a stored TrialRow, or a PlannedTrial (the browser study plans them)."""

    @property
    def block(self) -> str: ...

    @property
    def practice(self) -> bool: ...


def screens(
    protocol: Protocol, before: Showing | None, row: Showing, after: Showing | None, due: bool
) -> tuple[list[str], list[str]]:
    """The text screens around one showing: (before it, after it), as names for `screen_text`.

    `before`: the showing shown just before in this run (None at the run's start: a resume begins as a fresh
    start); `after`: the next one; `due`: whether a break is due within the block (`break_due`). Before: a
    ``break`` between blocks or when due within a block (not next to practice), the block's ``intro`` where a
    block begins, ``practice`` where its practice begins; after: ``practice_end`` where it ends.
    """
    pre, post = [], []
    within = before is not None and before.block == row.block and not (row.practice or before.practice)
    if (before is not None and before.block != row.block) or (within and due):
        pre.append("break")
    if (before is None or before.block != row.block) and protocol.block(row.block).intro:
        pre.append("intro")
    if row.practice and (before is None or not before.practice):
        pre.append("practice")
    if row.practice and (after is None or not after.practice or after.block != row.block):
        post.append("practice_end")
    return pre, post


def screen_text(protocol: Protocol, name: str, block: str | None = None) -> str:
    """The text of a screen by its name (`screens`; also ``resume``, ``instructions``, ``end``); `block`: the
    block whose ``intro`` it is."""
    texts = protocol.texts
    if name == "intro":
        if block is None:
            raise ValueError("screen_text: the intro screen is a block's: give the block")
        return protocol.block(block).intro
    return {
        "break": texts.block_break,
        "practice": texts.practice_intro,
        "practice_end": texts.practice_end,
        "resume": texts.resume,
        "instructions": texts.instructions,
        "end": texts.end,
    }[name]


def timing_flag(protocol: Protocol, stats: FrameStats) -> str | None:
    """Why a showing's timing is off by the protocol's thresholds (``[display]`` max_duration_error_ms, default one
    refresh period, and max_dropped_frames), or None."""
    display = protocol.display
    limit = None if display.max_duration_error_ms is None else display.max_duration_error_ms / 1000
    return stats.flag(limit, display.max_dropped_frames)


def timing_summary(db: SessionDB, sid: int) -> None:
    """The movie timing of the session's trials so far, on stderr and as a ``timing`` event."""
    rows = db.timing(sid)
    if not rows:
        return
    flagged = [f"trial {seq} {stim}: {flag}" for seq, stim, _, _, flag in rows if flag]
    worst = max(rows, key=lambda r: abs(r[3] - r[2]))
    error = (worst[3] - worst[2]) * 1000
    summary = (
        f"{len(rows)} trials, {len(flagged)} flagged, worst duration error {error:+.1f} ms (trial {worst[0]} "
        f"{worst[1]})" + "".join(f"; {f}" for f in flagged)
    )
    print(f"morphlab session: timing: {summary}", file=sys.stderr)
    db.event(sid, "timing", summary)


def _warn(db: SessionDB, sid: int, message: str) -> None:
    print(f"morphlab session: warning: {message}", file=sys.stderr)
    db.event(sid, "warning", message)


def answer_base(
    protocol: Protocol, participant: str, info: dict[str, str], session: int, row: TrialRow, simulated: bool, test: bool
) -> dict[str, Any]:
    """What every answer of one showing stores besides the answer (`SessionDB.answer`'s `base`): the participant
    and their columns, the showing, the session, the marks."""
    base: dict[str, Any] = {f.column: info.get(f.name) or None for f in protocol.fields}
    base.update(
        participant=participant,
        block=row.block,
        trial=row.trial,
        stimulus=row.stimulus,
        repetition=row.repetition,
        method=row.method,
        simulated="yes" if simulated else "no",
        test="yes" if test else "no",
        session=session,
        practice=row.practice,
    )
    return base


def _trial(prep: Prepared, screen, row: TrialRow, refresh: float, paced: bool, rated: int) -> None:
    from morphlab.experiment.screens.movie import play
    from morphlab.experiment.screens.rating import RatingPage

    db, sid, block = prep.db, prep.session, prep.protocol.block(row.block)
    stim = prep.stimuli.stimuli[row.stimulus]
    while row.movie_end is None:
        manifest.check_movie(prep.stimuli.set_of(stim.id), stim)  # the file is still the one the session recorded
        db.movie_started(sid, row.seq)
        db.event(sid, "movie", row.stimulus, row.seq)
        stats = play(screen, prep.stimuli.set_of(stim.id), stim, refresh, paced, prep.protocol.display.movie_size)
        if stats is not None:
            db.movie_done(sid, row.seq, {**stats.as_row(), "timing_flag": timing_flag(prep.protocol, stats)})
            break
        screen.confirm_escape()  # no: the interrupted movie is shown again
    base = answer_base(prep.protocol, prep.participant, prep.info, sid, row, prep.simulated, prep.test)
    stored = db.answers(sid, row)
    values = {i: stored[(s.scale, s.part)][0] for i, s in enumerate(block.scales) if (s.scale, s.part) in stored}
    text = (stored.get((FREE_REPORT, "whole")) or (None, ""))[1] or ""
    progress = None if row.practice or row.trial is None else (row.trial, rated)  # a practice row has no trial
    page = RatingPage(screen, block, values, text, progress=progress, practice=row.practice)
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
