"""`morphlab session import-jatos`: the results of a study made by ``session export-web`` (`jatos`) into the session
database, stored as ``session serve`` stores its requests.

Input: what JATOS exports of the study's results, either the result data as text ("Export Results", data only:
each component result's data in turn, each ending in a line break) or a JATOS results archive (``.jrzip``, a zip:
``study_result_N/comp_result_M/data.txt``, read in the order of N, then M). The study page appends one JSON record
a line (`jatos.RECORD`): ``begin`` (a page load: the link's parameters, the page's run id, its environment, the
participant form's answers, the list and trial order), ``movie`` (a showing's timing, with the stimulus and its
sha256), ``answer`` (a rating or the free report, with the page's answer id), ``done`` (a rating page left) and
``end``; each carries the protocol's sha256 and the JATOS ids of its run (worker, study result, component result).
Records are read as a stream of JSON values, so that several on a line or one over several lines also read.

First the whole file is checked, before anything is stored: each record is a morphlab record of this protocol (its
sha256), of a participant id of its pattern with the lab session's trial order (`trials.plan_trials`), whose movies
have the sets' sha256; then it is replayed on a copy of the database. Only when every record goes through is it
replayed on the database itself, in the file's order, through `study.Study` (the server's checks and its tables:
each answer one transaction, idempotent by the page's ids of runs, showings and answers). So importing a file again
adds nothing, a killed import leaves every record stored so far (each in its own transaction) and a rerun stores the
rest, and a file with a bad record is refused with nothing stored: one line naming the file, the record's line and
the JATOS worker and participant. Refused: another protocol, a movie whose sha256 is not the set's (naming both), a
conflicting duplicate (an answer id stored with another answer, a second session of one participant id: a form with
other answers, reports for trials the first session did), and whatever ``session serve`` refuses. A movie shown
again before its rating page (the page reopened while its report was sent) keeps the first showing, with a warning.
Each run is noted as a ``jatos`` event (its JATOS ids and the file's name).
"""

from __future__ import annotations

import contextlib
import io
import json
import re
import sqlite3
import tempfile
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, NoReturn

from morphlab.errors import InputError
from morphlab.experiment import participant as pt
from morphlab.experiment.trials import assign_list, plan_trials
from morphlab.experiment.web.jatos import RECORD
from morphlab.experiment.web.study import FRONT_END, Refused, Study
from morphlab.output import connect_sqlite, os_errors, sqlite_errors
from morphlab.responses import FREE_REPORT

if TYPE_CHECKING:
    from morphlab.experiment.database import SessionDB
    from morphlab.experiment.protocol import Protocol
    from morphlab.experiment.stimuli import SessionStimuli

KINDS = ("begin", "movie", "answer", "done", "end")
MAX_ARCHIVE = 1 << 30  # bytes of result data an archive may unpack to
_DATA = re.compile(r"(?:^|/)study_result_(\d+)/comp_result_(\d+)/data\.txt$")
_INK = re.compile(r"\S")  # where the next JSON value begins


@dataclass(frozen=True)
class Record:
    """One record of the results: where it is (a line, or the archive's member and line) and its fields."""

    where: int | str
    data: dict

    def who(self) -> str:
        """The record's run for messages: its JATOS worker and participant."""
        worker, who = _jatos_ids(self.data).get("worker"), self.data.get("participant")
        return f"JATOS worker {str(worker)[:40]!r} (participant {str(who)[:80]!r})"


def _jatos_ids(data: dict) -> dict:
    """A record's JATOS ids (worker, study result, component result); empty where it has none."""
    ids = data.get("jatos")
    return ids if isinstance(ids, dict) else {}


def read_results(path: str | Path) -> list[Record]:
    """The records of JATOS's exported result data (a text file or a results archive).

    Raises
    ------
    InputError
        For a missing file, a folder, a broken archive, text that is not UTF-8 or not JSON (naming the line), a
        value that is not an object, a file without records.
    """
    path = Path(path)
    if path.is_dir():
        raise InputError(path, None, "expected JATOS's exported result data (a text file or a .jrzip), found a folder")
    if not path.is_file():
        raise InputError(path, None, "file not found")
    with os_errors(path, "read"):
        raw = path.read_bytes()
    parts = _archive(path) if raw.startswith(b"PK\x03\x04") else [("", raw)]
    records = [r for name, data in parts for r in _parse(path, name, data)]
    if not records:
        raise InputError(path, None, "expected the result data of a study made by session export-web, found none")
    return records


def _archive(path: Path) -> list[tuple[str, bytes]]:
    """The component results' data of a JATOS results archive, in the order of their study and component results."""
    try:
        with zipfile.ZipFile(path) as zf:
            members = sorted(
                ((int(m[1]), int(m[2])), info) for info in zf.infolist() if (m := _DATA.search(info.filename))
            )
            if sum(info.file_size for _, info in members) > MAX_ARCHIVE:
                raise InputError(path, None, f"the archive unpacks to more than {MAX_ARCHIVE} bytes of result data")
            return [(info.filename, zf.read(info)) for _, info in members]
    except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, EOFError) as exc:
        raise InputError(path, None, f"expected a JATOS results archive (zip), found a broken one: {exc}") from None


def _parse(path: Path, name: str, raw: bytes) -> list[Record]:
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(path, name or None, f"expected UTF-8 text, found byte {exc.object[exc.start]:#04x} at "
                         f"offset {exc.start}") from None  # fmt: skip
    decoder, pos, line, counted = json.JSONDecoder(), 0, 1, 0
    out: list[Record] = []
    while True:
        ink = _INK.search(text, pos)
        if ink is None:
            return out
        pos = ink.start()
        line += text.count("\n", counted, pos)
        counted = pos
        where = f"{name}, line {line}" if name else line
        try:
            value, pos = decoder.raw_decode(text, pos)
        except ValueError as exc:  # a JSONDecodeError, or Python's limit on the digits of an integer
            found, why = text[counted : counted + 40], exc.msg if isinstance(exc, json.JSONDecodeError) else exc
            raise InputError(
                path, where, f"expected a JSON record of the study page, found {found!r} ({why})"
            ) from None
        if not isinstance(value, dict):
            raise InputError(
                path, where, f"expected a JSON object (a record of the study page), found {type(value).__name__}"
            )
        out.append(Record(where, value))


def check_records(path: Path, records: list[Record], protocol: Protocol, stimuli: SessionStimuli) -> None:
    """Each record is of this protocol and the sets (see the module docstring), before anything is stored.

    Raises
    ------
    InputError
        For the first record that is not, naming `path`, the record's place and run.
    """
    plans: dict[str, dict[int, str]] = {}
    param = protocol.web.participant_param
    for rec in records:
        d = rec.data

        def fail(detail: str) -> NoReturn:
            raise InputError(path, rec.where, f"{rec.who()}: {detail}")

        found = d.get("morphlab")
        if found != RECORD:
            fail(
                "not a record of a morphlab study page (no 'morphlab' field; the data of another component? export the "
                "results of the morphlab component alone)"
                if found is None
                else f"a record of the format {str(found)[:40]!r}, this morphlab reads {RECORD!r}"
            )
        if d.get("protocol_sha256") != protocol.sha256:
            fail(
                f"a result of another protocol (sha256 {str(d.get('protocol_sha256'))[:64]}) than "
                f"{str(protocol.path)!r} (sha256 {protocol.sha256}); import it with the protocol the study was "
                "exported from"
            )
        if d.get("kind") not in KINDS:
            fail(f"expected kind one of {', '.join(KINDS)}, found {str(d.get('kind'))[:40]!r}")
        who = d.get("participant")
        if not isinstance(who, str) or len(who) > 200:
            fail("expected the participant id as a text")
        try:
            who = pt.check_id(protocol, who, str(path))
        except InputError as exc:
            fail(exc.detail)
        if who not in plans:
            trials = plan_trials(protocol, stimuli, assign_list(protocol, who))
            plans[who] = {t.seq: t.stimulus.id for t in trials}
        if d["kind"] == "begin":
            params = d.get("params")
            linked = params.get(param) if isinstance(params, dict) else None
            if isinstance(linked, str) and linked.strip() != who:
                fail(f"the link's {param} is {linked[:80]!r}, the record's participant {who!r}")
            if d.get("order") != list(plans[who].values()):
                fail(
                    "the trial order differs from the lab session's for this participant (a study exported from "
                    "another protocol or set?)"
                )
        elif d["kind"] == "movie":
            seq, stimulus = d.get("seq"), d.get("stimulus")
            seq = seq if type(seq) is int else None  # (a list or a bool is no trial's number)
            shows = None if seq is None else plans[who].get(seq)
            if shows != stimulus or stimulus is None:
                fail(
                    f"trial {str(seq)[:20]} of this participant shows {shows!r}, the record says {str(stimulus)[:80]!r}"
                )
            entry = stimuli.stimuli[stimulus]
            if d.get("sha256") != entry.sha256:
                fail(
                    f"stimulus {stimulus}: the result's movie has sha256 {str(d.get('sha256'))[:64]}, the set's "
                    f"{entry.sha256} ({stimuli.manifests}); import it with the set the study was exported from"
                )


def _runs(db: SessionDB, session: int) -> set[str]:
    """The page's run ids of a session's page loads (``web-run`` events)."""
    with sqlite_errors(db.path):
        rows = db.con.execute("SELECT detail FROM events WHERE session = ? AND kind = 'web-run'", (session,))
        return {r[0] for r in rows}


def _stored_answer(db: SessionDB, answer_id: str) -> tuple | None:
    """The answer stored under the page's answer id: (session, stimulus, repetition, scale, part, value, text)."""
    with sqlite_errors(db.path):
        return db.con.execute(
            "SELECT session, stimulus, repetition, scale, part, value, text FROM answer_history WHERE answer_id = ?",
            (answer_id,),
        ).fetchone()


def _apply(study: Study, d: dict, results: Path, warn: Callable[[str], None]) -> bool:
    """One record through the server's study logic; whether it stored anything new."""
    db, who = study.db, d["participant"].strip()
    stored = db.session_of(who)
    kind = d["kind"]
    if kind == "begin":
        web = stored if stored is not None and json.loads(stored["software"]).get("front_end") == FRONT_END else None
        info = d.get("info")
        if web is not None and isinstance(info, dict):
            try:
                given = pt.check_info(study.protocol, {k: str(v) for k, v in info.items()}, "participant form")
            except InputError as exc:
                raise Refused(400, exc.detail) from None
            if given != db.participant_info(who):
                raise Refused(
                    409,
                    f"participant {who!r} has a session whose participant form has other answers: a "
                    "second session of one id (a conflicting duplicate)",
                )
        before = _runs(db, web["session"]) if web is not None else set()
        state = study.begin(d)
        if state["state"] == "new":
            raise Refused(409, "a page load of a participant without a session and without the form's answers")
        new = state["state"] == "running" and d.get("run") not in before
        if new:
            ids, begun = _jatos_ids(d), db.session_of(who)
            assert begun is not None  # the begin ran: the participant has a session
            note = {k: str(ids.get(k))[:64] for k in ("worker", "study_result", "component_result")}
            db.event(begun["session"], "jatos", json.dumps({**note, "results": results.name}))
        return new
    if stored is None:
        raise Refused(404, f"no session of participant {who!r} (its page load is not in the results)")
    sid = stored["session"]
    if kind == "movie":
        row = next((r for r in db.trials(sid) if r.seq == d.get("seq")), None)
        if (
            row is not None
            and row.movie_end is not None
            and row.done is None
            and db.showing_of(sid, row.seq) != d.get("showing")
        ):
            warn(
                f"participant {who!r}, trial {row.seq}: its movie was shown again before its rating page (the page "
                "was reopened while its report was sent); the first showing is kept"
            )
            return False
        return study.movie(d)["stored"]
    if kind == "answer":
        answer_id = d.get("answer")
        known = _stored_answer(db, answer_id) if isinstance(answer_id, str) else None
        if known is not None:
            row = next((r for r in db.trials(sid) if r.seq == d.get("seq")), None)
            scale = d.get("scale")
            sent = (
                sid,
                row and row.stimulus,
                row and row.repetition,
                scale,
                d.get("part"),
                None if scale == FREE_REPORT else d.get("value"),
                d.get("text") if scale == FREE_REPORT else None,
            )
            if tuple(known) != sent:
                raise Refused(
                    409, f"the answer id {answer_id!r} is stored with another answer (a conflicting duplicate)"
                )
        return study.answer(d)["stored"]
    if kind == "done":
        return study.done(d)["stored"]
    finished = stored["status"] == "completed"
    step = study.next_step({"participant": who, "first": None, "since": 0, "elapsed_s": 0})
    if not step["finished"]:
        raise Refused(409, f"the page ended the session, but trial {step['trial']['seq']} of it is not done")
    return not finished


def _replay(study: Study, records: list[Record], results: Path, warn: Callable[[str], None]) -> int:
    """Every record through `_apply`, in order; how many stored something new."""
    new = 0
    for rec in records:
        where = f"{results}, {rec.where}"
        try:
            new += _apply(study, rec.data, results, lambda text: warn(f"{where}: {text}"))
        except Refused as exc:
            raise InputError(results, rec.where, f"{rec.who()}: {exc.message}") from None
    return new


def _copy(db: Path, to: Path) -> None:
    """A consistent copy of the database (its committed state) for the dry run; nothing when it does not exist."""
    if not db.exists():
        return
    con = connect_sqlite(db, "--db", readonly=True)
    try:
        with sqlite_errors(db), contextlib.closing(sqlite3.connect(to)) as out:
            con.backup(out)
    finally:
        con.close()


def import_jatos(
    results: str | Path, protocol: str | Path, stimuli, db: str | Path, log: Callable[[str], None] = lambda s: None
) -> str:
    """Store the records of JATOS's exported results in the session database (see the module docstring).

    Parameters
    ----------
    results
        JATOS's exported result data (text) or results archive (.jrzip).
    protocol, stimuli
        The protocol TOML and the set folder(s) the study was exported from.
    db
        The session database (created when missing; the tables of ``session serve``).
    log
        Receives warnings (a movie shown twice) as lines.

    Returns
    -------
    str
        A one-line summary: records read and stored, participants, completed sessions.

    Raises
    ------
    InputError
        For a bad protocol, set or database (or one of another study), a results file that cannot be read, a record
        that is refused (see the module docstring); nothing is stored then.
    """
    results, db = Path(results), Path(db)
    records = read_results(results)
    with tempfile.TemporaryDirectory(prefix="morphlab-import-jatos-") as scratch:
        trial_db = Path(scratch) / "dry-run.db"
        _copy(db, trial_db)
        dry = Study(protocol, stimuli, trial_db)
        try:
            check_records(results, records, dry.protocol, dry.stimuli)
            with contextlib.redirect_stderr(io.StringIO()):  # its timing summaries come again, from the import
                _replay(dry, records, results, lambda text: None)
        except InputError as exc:  # said of the copy: said of the database
            named = lambda text: str(text).replace(str(trial_db), str(db))  # noqa: E731
            raise InputError(named(exc.source), exc.where, named(exc.detail)) from None
        finally:
            dry.close()
    study = Study(protocol, stimuli, db)
    try:
        new = _replay(study, records, results, log)
        people = {r.data["participant"].strip() for r in records}
        done = sum((study.db.session_of(p) or {}).get("status") == "completed" for p in people)
    finally:
        study.close()
    return (
        f"{len(records)} records of {len(people)} participants read from {results}, {new} stored anew in {db} "
        f"({len(records) - new} already there); {done} of the {len(people)} sessions complete"
    )
