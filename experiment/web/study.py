"""What the browser session's server does, without HTTP: participants begin or resume, each step of the session,
every answer stored, by the lab session's own pieces.

One `Study` is one protocol with its stimulus sets and one session database. The protocol is read by
`read_protocol`, the sets by `open_stimuli` (each checked by its manifest), a new participant's trials planned by
`assign_list` / `plan_trials` (the list by the participant id: a participant gets the lab's order), ids and fields
checked by `experiment.participant`, resume by `session.check_resume`, the text screens around each showing chosen
by `session.screens`, a showing's timing flagged by `session.timing_flag`, and every answer stored by
`SessionDB.answer` (the lab's tables; ``morphlab analyze`` and ``session export`` read them as a lab session's).

The page asks for one step at a time (`next_step`): the first showing not done, with the screens before and after
it; it reports the movie's showing (`movie`), each answer (`answer`) and the end of the rating page (`done`). Only
the current showing takes reports, only after its movie was shown, and every report carries the page's id of it
(showing, answer): the same report sent again is stored once, and one for another participant's or another
trial's showing, or a trial already done, is refused (`Refused`). Web sessions are marked ``front_end = web`` in
``sessions.software``; the lab's sessions are not resumed here.
"""

from __future__ import annotations

import json
import math
import platform
import re
import socket
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import morphlab
from morphlab.errors import InputError
from morphlab.experiment import participant as pt
from morphlab.experiment.database import SessionDB, TrialRow
from morphlab.experiment.protocol import Protocol, read_protocol
from morphlab.experiment.session import (
    answer_base,
    break_due,
    check_resume,
    check_study,
    screen_text,
    screens,
    session_record,
    timing_flag,
    timing_summary,
)
from morphlab.experiment.stimuli import SessionStimuli, open_stimuli
from morphlab.experiment.timing import FrameStats
from morphlab.experiment.trials import assign_list, plan_trials
from morphlab.manifest import Entry
from morphlab.responses import FREE_REPORT, SCALE_POINTS

FRONT_END = "web"
REQUEST_ID = re.compile(r"[A-Za-z0-9-]{8,64}")  # the page's ids of runs, showings and answers
MAX_TEXT = 10_000  # characters of one free report
MAX_PARAMS = 32  # query parameters of a link
MAX_FIELD = 200  # characters of a query parameter's value or a participant field
MAX_AGENT = 512  # characters of a user agent kept
MAX_INTERVALS = 100_000  # frame intervals one showing may report


class Refused(Exception):
    """A request the session cannot take: `status` (400 bad input, 404 no such session, 409 not now), the message
    for the participant, and more fields for the page."""

    def __init__(self, status: int, message: str, **extra):
        super().__init__(message)
        self.status, self.message, self.extra = status, message, extra


def _text(body: dict, key: str, limit: int) -> str:
    value = body.get(key)
    if not isinstance(value, str) or len(value) > limit:
        raise Refused(400, f"expected {key} as a text of at most {limit} characters")
    return value


def _number(body: dict, key: str, low: float, high: float, *, whole: bool = False, required: bool = True):
    value = body.get(key)
    if value is None and not required:
        return None
    kinds = (int,) if whole else (int, float)
    if isinstance(value, bool) or not isinstance(value, kinds) or not math.isfinite(value) or not low <= value <= high:
        raise Refused(400, f"expected {key} as a {'whole ' if whole else ''}number from {low:g} to {high:g}")
    return value


def _request_id(body: dict, key: str) -> str:
    value = body.get(key)
    if not isinstance(value, str) or not REQUEST_ID.fullmatch(value):
        raise Refused(400, f"expected {key} as 8 to 64 letters, digits or -")
    return value


@dataclass(frozen=True)
class Movie:
    """A movie the server hands out: its entry, the URL name (id and suffix) and its MIME type for the page."""

    entry: Entry
    name: str
    type: str


class Study:
    """The browser session of one protocol, its stimulus sets and one session database.

    Parameters
    ----------
    protocol, stimuli, db
        The protocol TOML, the set folders, the SQLite file (created when missing).
    test : bool
        Sessions begun here are tests of the setup (``test = yes``; analyze leaves them out).

    Raises
    ------
    InputError
        For a bad protocol or set, a database that cannot be used or holds another study.
    """

    def __init__(self, protocol: str | Path, stimuli, db: str | Path, test: bool = False):
        self.protocol: Protocol = read_protocol(protocol)
        self.stimuli: SessionStimuli = open_stimuli(stimuli, verify=True)
        plan_trials(self.protocol, self.stimuli, assign_list(self.protocol, ""))  # unknown ids, wrong blocks
        self.test = test
        self.db = SessionDB(db, tuple(f.column for f in self.protocol.fields))
        try:
            check_study(self.db, self.protocol)
        except BaseException:
            self.db.close()
            raise
        self.movies = {}
        for entry in self.stimuli.stimuli.values():
            name = entry.id + entry.path.suffix.lower()
            self.movies[name] = Movie(entry, name, movie_type(entry.path))
        self.by_id = {m.entry.id: m for m in self.movies.values()}

    def close(self) -> None:
        self.db.close()

    # --- what the page shows ----------------------------------------------------------------------------------
    def config(self) -> dict:
        """The protocol as the page needs it: fields, texts, scales, the [web] settings, the movies' types."""
        p, web = self.protocol, self.protocol.web
        return {
            "name": p.name,
            "participant_param": web.participant_param,
            "id_label": pt.ID_LABEL,
            "id_hint": pt.id_hint(p),
            "fields": [
                {
                    "name": f.name,
                    "label": f.label,
                    "kind": f.kind,
                    "choices": list(f.choices),
                    "min": f.low,
                    "max": f.high,
                    "required": f.required,
                }
                for f in p.fields
            ],  # fmt: skip
            "texts": {
                "continue_label": p.texts.continue_label,
                "missing": p.texts.missing,
                "advance_key": p.texts.advance_key,
                "progress": p.texts.progress,
                "practice_label": p.texts.practice_label,
                "connection_lost": web.connection_lost,
                "window_too_small": web.window_too_small,
                "browser_refused": web.browser_refused,
                "fullscreen": web.fullscreen_text,
            },
            "points": SCALE_POINTS,
            "blocks": {
                b.id: {
                    "scales": [
                        {
                            "scale": s.scale,
                            "part": s.part,
                            "question": s.question,
                            "low": s.low,
                            "high": s.high,
                            "required": s.required,
                        }
                        for s in b.scales
                    ],  # fmt: skip
                    "free_report": {"prompt": b.free_report.prompt, "required": b.free_report.required},
                }
                for b in p.blocks
            },
            "min_window": list(web.min_window),
            "fullscreen": web.fullscreen,
            "movie_types": sorted({m.type for m in self.movies.values()}),
            "colors": {"background": p.display.background, "foreground": p.display.foreground},
            "font": p.display.font,
            "max_text": MAX_TEXT,
        }

    def participant_of(self, body: dict) -> str:
        """The participant id a request names (``participant``), checked by the protocol's pattern."""
        who = _text(body, "participant", MAX_FIELD)
        try:
            return pt.check_id(self.protocol, who, "participant")
        except InputError as exc:
            raise Refused(400, exc.detail) from None

    def _session(self, participant: str) -> dict:
        stored = self.db.session_of(participant)
        if stored is None or json.loads(stored["software"]).get("front_end") != FRONT_END:
            raise Refused(404, f"no browser session of participant {participant!r}")
        return stored

    def _completion(self) -> dict:
        web = self.protocol.web
        return {"code": web.completion_code, "line": web.completion_line(), "url": web.completion_url}

    # --- begin or resume ---------------------------------------------------------------------------------------
    def begin(self, body: dict) -> dict:
        """A page load: the link's parameters (``params``), the page's ``run`` id, its ``environment`` and, for a
        new participant, the form's ``participant`` and ``info``.

        Returns the state: ``new`` (show the form; ``ask_id`` where the link has no id), ``completed`` (the
        participant cannot start again) or ``running`` with the opening screens.
        """
        web = self.protocol.web
        params = body.get("params", {})
        if not isinstance(params, dict) or len(params) > MAX_PARAMS:
            raise Refused(400, f"expected params as an object of at most {MAX_PARAMS} query parameters")
        for key, value in params.items():
            if not isinstance(value, str) or len(key) > MAX_FIELD or len(value) > MAX_FIELD:
                raise Refused(400, f"expected query parameters of at most {MAX_FIELD} characters")
        run = _request_id(body, "run")
        linked = params.get(web.participant_param)
        who = linked if linked is not None else body.get("participant")
        if who is None:
            return {"state": "new", "ask_id": True, "participant": ""}
        participant = self.participant_of({"participant": who})
        stored = self.db.session_of(participant)
        if stored is not None:
            return self._resume(participant, stored, run, params, body)
        info = body.get("info")
        if info is None:
            return {"state": "new", "ask_id": linked is None, "participant": participant}
        if not isinstance(info, dict) or not all(isinstance(v, str) and len(v) <= MAX_FIELD for v in info.values()):
            raise Refused(400, f"expected info as an object of texts of at most {MAX_FIELD} characters")
        values = {f.name: info.get(f.name, "") for f in self.protocol.fields}
        problems = pt.dialog_problems(self.protocol, participant, values)
        if problems:
            raise Refused(400, "; ".join(problems), problems=problems)
        checked = pt.check_info(self.protocol, values, "participant form")
        index = assign_list(self.protocol, participant)
        trials = plan_trials(self.protocol, self.stimuli, index)
        record = session_record(self.protocol, self.stimuli, index, trials, self.test, front_end=FRONT_END)
        try:
            sid = self.db.create_session(participant, checked, _automated(body), record, trials)
        except InputError:  # created since it was looked up (the same form sent again): go on with it
            return self._resume(participant, self._session(participant), run, params, body)
        self.db.begin_run(sid, run, self._environment(body, params))
        return self._running(participant, resumed=False)

    def _resume(self, participant: str, stored: dict, run: str, params: dict, body: dict) -> dict:
        if json.loads(stored["software"]).get("front_end") != FRONT_END:
            raise Refused(409, f"participant {participant!r} has a lab session in this study; ask the experimenter")
        if stored["status"] == "completed":
            return {"state": "completed", "text": self.protocol.web.already_completed, **self._completion()}
        if bool(stored["test"]) != self.test:
            raise Refused(409, f"the session of {participant!r} was begun {'with' if stored['test'] else 'without'} "
                          "--test; serve it the same way")  # fmt: skip
        try:
            check_resume(self.db, stored, self.protocol, self.stimuli, True)
        except InputError as exc:
            raise Refused(409, f"this study changed since your session began ({exc.detail}); please tell the "
                          "researcher") from None  # fmt: skip
        self.db.begin_run(stored["session"], run, self._environment(body, params))
        return self._running(participant, resumed=self._session(participant)["runs"] > 1)

    def _running(self, participant: str, resumed: bool) -> dict:
        names = (["resume"] if resumed else []) + ["instructions"]
        return {
            "state": "running",
            "participant": participant,
            "resumed": resumed,
            "opening": [{"name": n, "text": screen_text(self.protocol, n)} for n in names],
        }

    def _environment(self, body: dict, params: dict) -> dict:
        """The run's environment as a lab run's (`experiment.environment.describe`'s keys) where the browser knows
        them, and the browser's own: user agent, device pixel ratio, the panel's study and session ids."""
        env = body.get("environment") or {}
        if not isinstance(env, dict):
            raise Refused(400, "expected environment as an object")

        def number(key: str, high: float, where: dict = env):
            try:
                return _number(where, key, 0, high, required=False)
            except Refused:  # what the browser said of itself is kept where it makes sense, else left out
                return None

        def size(key: str) -> list[int] | None:
            value = env.get(key)
            if not (isinstance(value, list) and len(value) == 2):
                return None
            sides = [int(v) for v in (number("v", 100_000, {"v": v}) for v in value) if v is not None]
            return sides if len(sides) == 2 else None

        def text(key: str):
            value = env.get(key)
            return value[:MAX_AGENT] if isinstance(value, str) else None

        web = self.protocol.web
        panel = {k: params.get(getattr(web, f"{k}_param")) for k in ("study", "session") if getattr(web, f"{k}_param")}
        return {
            "front_end": FRONT_END,
            "screen_px": size("screen_px"),
            "window_px": size("window_px"),
            "device_pixel_ratio": number("device_pixel_ratio", 100),
            "fullscreen": env.get("fullscreen") is True,
            "refresh_hz": number("refresh_hz", 1000),
            "paced": False,
            "geometry": None,
            "pixels_per_degree": None,
            "user_agent": text("user_agent"),
            "browser": text("browser"),
            "browser_version": text("browser_version"),
            "os": text("os"),
            "mobile": env.get("mobile") is True,
            "automated": _automated(body),
            "panel": panel,
            "server": socket.gethostname(),
            "python": platform.python_version(),
            "morphlab": morphlab.__version__,
            "protocol_sha256": self.protocol.sha256,
        }

    # --- the session's steps --------------------------------------------------------------------------------------
    def _current(self, sid: int) -> tuple[list[TrialRow], int | None]:
        rows = self.db.trials(sid)
        return rows, next((i for i, r in enumerate(rows) if r.done is None), None)

    def next_step(self, body: dict) -> dict:
        """The first showing not done with the screens before and after it, or the end of the session.

        ``first``: the seq of this run's first showing (None at the run's start: a resume begins as a fresh
        start), ``since``: rated showings since the run's last break, ``elapsed_s``: seconds since it (the page's
        clock), for `session.break_due`.
        """
        participant = self.participant_of(body)
        stored = self._session(participant)
        sid = stored["session"]
        rows, i = self._current(sid)
        if i is None:
            if stored["status"] != "completed":
                self.db.end_session(sid, "completed")
                timing_summary(self.db, sid)
            return {"finished": True, "end": screen_text(self.protocol, "end"), **self._completion()}
        if stored["status"] == "completed":
            raise Refused(409, self.protocol.web.already_completed)
        first = _number(body, "first", 1, len(rows), whole=True, required=False)
        since = _number(body, "since", 0, 10**6, whole=True)
        elapsed = _number(body, "elapsed_s", 0, 10**8)
        row = rows[i]
        start = next((k for k, r in enumerate(rows) if r.seq == first), None)
        before = rows[i - 1] if start is not None and i > start else None
        after = rows[i + 1] if i + 1 < len(rows) else None
        pre, post = screens(self.protocol, before, row, after, break_due(self.protocol, since, elapsed))
        answers = self.db.answers(sid, row)
        movie = self.by_id[row.stimulus]
        rated = sum(not r.practice for r in rows)
        return {
            "finished": False,
            "trial": {
                "seq": row.seq,
                "trial": row.trial,
                "practice": row.practice,
                "block": row.block,
                "repetition": row.repetition,
                "movie": f"movies/{movie.name}",
                "type": movie.type,
                "fps": movie.entry.fps,
                "frames": movie.entry.frames,
                "width": movie.entry.width,
                "height": movie.entry.height,
                "shown": row.movie_end is not None,
                "progress": None
                if row.practice or not self.protocol.texts.progress
                else self.protocol.texts.progress.format(k=row.trial, n=rated),
                "answers": {f"{s}/{p}": v for (s, p), (v, _) in answers.items() if s != FREE_REPORT},
                "text": (answers.get((FREE_REPORT, "whole")) or (None, None))[1],
            },
            "before": [{"name": n, "text": screen_text(self.protocol, n, row.block)} for n in pre],
            "after": [{"name": n, "text": screen_text(self.protocol, n, row.block)} for n in post],
        }

    def _showing(self, body: dict) -> tuple[dict, TrialRow, bool]:
        """The participant's session, the trial a report names (``seq``) and whether it is the current one."""
        stored = self._session(self.participant_of(body))
        rows, i = self._current(stored["session"])
        seq = _number(body, "seq", 1, 10**9, whole=True)
        row = next((r for r in rows if r.seq == seq), None)
        if row is None:
            raise Refused(409, f"the session has no trial {seq}")
        return stored, row, i is not None and rows[i].seq == seq

    def movie(self, body: dict) -> dict:
        """The movie of the current showing was shown: its timing (``presented`` frames, ``dropped`` frames,
        ``intervals``: seconds from each presented frame to the next, the last to the movie's end, so that they sum
        to its duration; ``refresh_hz``) and the window (``window_px``, ``device_pixel_ratio``, ``user_agent``),
        flagged by the protocol's thresholds as a lab showing is."""
        stored, row, current = self._showing(body)
        sid, showing = stored["session"], _request_id(body, "showing")
        if self.db.showing_of(sid, row.seq) == showing:
            return {"stored": False}
        if not current or stored["status"] == "completed":
            raise Refused(409, f"trial {row.seq} is not the session's current trial")
        if row.movie_end is not None:
            raise Refused(409, f"the movie of trial {row.seq} was shown already")
        entry = self.by_id[row.stimulus].entry
        presented = _number(body, "presented", 0, 10 * entry.frames + 10, whole=True)
        dropped = _number(body, "dropped", 0, 10**7, whole=True)
        refresh = _number(body, "refresh_hz", 1, 1000, required=False) or self.protocol.display.refresh_hz
        intervals = body.get("intervals")
        if not isinstance(intervals, list) or not 1 <= len(intervals) <= MAX_INTERVALS:
            raise Refused(400, f"expected intervals as a list of 1 to {MAX_INTERVALS} numbers")
        for value in intervals:
            _number({"intervals": value}, "intervals", 0, 86_400)
        window = body.get("window_px")
        if not (isinstance(window, list) and len(window) == 2):
            raise Refused(400, "expected window_px as [width, height]")
        width, height = (_number({"v": v}, "v", 0, 100_000, whole=True) for v in window)
        ratio = _number(body, "device_pixel_ratio", 0.01, 100)
        agent = _text(body, "user_agent", 4096)[:MAX_AGENT]
        started = _text(body, "started", 40)
        shown = min(presented, entry.frames)
        stats = FrameStats(refresh, False, entry.fps, entry.frames, shown, np.array(intervals, dtype=float))
        row_stats = {
            "refresh_hz": refresh,
            "paced": 0,
            "movie_fps": entry.fps,
            "movie_frames": entry.frames,
            "frames_shown": shown,
            "dropped": dropped,
            "intended_s": stats.intended_s,
            "duration_s": stats.duration_s,
            "skipped": stats.skipped,
            "flip_intervals": json.dumps([round(float(v), 6) for v in intervals]),
            "timing_flag": timing_flag(self.protocol, stats),
            "window_px": f"{width}x{height}",
            "device_pixel_ratio": ratio,
            "user_agent": agent,
        }
        self.db.movie_shown(sid, row.seq, showing, started, row_stats)
        return {"stored": True, "timing_flag": row_stats["timing_flag"]}

    def answer(self, body: dict) -> dict:
        """One answer of the current showing's rating page: a rating (``scale``, ``part``, ``value``) or the free
        report (``scale`` = free_report, ``text``, stored verbatim), with its ``rt_s`` and the page's ``answer``
        id."""
        stored, row, current = self._showing(body)
        sid, answer_id = stored["session"], _request_id(body, "answer")
        owner = self.db.answer_session(answer_id)
        if owner is not None:
            if owner != sid:
                raise Refused(409, "this answer belongs to another session")
            return {"stored": False}
        if not current or stored["status"] == "completed":
            raise Refused(409, f"trial {row.seq} is not the session's current trial")
        if row.movie_end is None:
            raise Refused(409, f"the movie of trial {row.seq} was not shown yet")
        block = self.protocol.block(row.block)
        scale, part = _text(body, "scale", 64), _text(body, "part", 64)
        rt = _number(body, "rt_s", 0, 86_400, required=False)
        if (scale, part) == (FREE_REPORT, "whole"):
            value, text = None, _text(body, "text", MAX_TEXT)
        elif (scale, part) in {(s.scale, s.part) for s in block.scales}:
            value, text = _number(body, "value", 1, SCALE_POINTS, whole=True), None
        else:
            known = ", ".join(f"{s.scale}/{s.part}" for s in block.scales)
            raise Refused(400, f"expected a scale of block {block.id} ({known}) or {FREE_REPORT}/whole")
        return {"stored": self.db.answer(self._base(stored, row), part, scale, value, rt, text, answer_id)}

    def _base(self, stored: dict, row: TrialRow) -> dict:
        """What every answer row of this showing carries (`answer_base`); a participant whose browser was driven by
        automation (Playwright, Selenium: navigator.webdriver) is a simulated observer, as the lab's are."""
        who = stored["participant"]
        info = self.db.participant_info(who)
        return answer_base(self.protocol, who, info, stored["session"], row, self.db.is_simulated(who), self.test)

    def done(self, body: dict) -> dict:
        """The rating page of the current showing was left: every required scale (and a required free report)
        answered; an unanswered free report is stored empty, as the lab stores one report row per showing."""
        stored, row, current = self._showing(body)
        if row.done is not None:
            return {"stored": False}
        if not current or stored["status"] == "completed":
            raise Refused(409, f"trial {row.seq} is not the session's current trial")
        if row.movie_end is None:
            raise Refused(409, f"the movie of trial {row.seq} was not shown yet")
        block, sid = self.protocol.block(row.block), stored["session"]
        answers = self.db.answers(sid, row)
        lacking = [f"{s.scale}/{s.part}" for s in block.scales if s.required and (s.scale, s.part) not in answers]
        report = (answers.get((FREE_REPORT, "whole")) or (None, None))[1]
        if block.free_report.required and not (report or "").strip():
            lacking.append(FREE_REPORT)
        if lacking:
            raise Refused(409, self.protocol.texts.missing, lacking=lacking)
        if (FREE_REPORT, "whole") not in answers:
            self.db.answer(self._base(stored, row), "whole", FREE_REPORT, None, None, "")
        self.db.trial_done(sid, row.seq)
        return {"stored": True}


def _automated(body: dict) -> bool:
    """Whether the page said its browser is driven by automation (navigator.webdriver)."""
    env = body.get("environment")
    return isinstance(env, dict) and env.get("automated") is True


def movie_type(path: Path) -> str:
    """The MIME type of a movie for the browser's ``canPlayType``: an mp4's H.264 profile and level read from its
    avcC box (``video/mp4; codecs="avc1.64001e"``), else the container's type alone."""
    suffix = path.suffix.lower()
    if suffix == ".webm":
        return "video/webm"
    if suffix not in (".mp4", ".m4v"):
        return "video/mp4" if suffix == ".mov" else f"video/{suffix.lstrip('.') or 'mp4'}"
    codec = _avc_codec(path)
    return f'video/mp4; codecs="{codec}"' if codec else "video/mp4"


def _avc_codec(path: Path) -> str | None:
    """``avc1.PPCCLL`` from the mp4's moov/trak/mdia/minf/stbl/stsd/avc1/avcC box, or None."""
    with open(path, "rb") as fh:
        moov = None
        while moov is None:
            head = fh.read(8)
            if len(head) < 8:
                return None
            size, kind = int.from_bytes(head[:4], "big"), head[4:]
            header = 8
            if size == 1:
                size, header = int.from_bytes(fh.read(8), "big"), 16
            if kind == b"moov":
                moov = fh.read(max(0, size - header) if size else -1)
            elif size == 0 or size < header:
                return None
            else:
                fh.seek(size - header, 1)
    for path_ in (b"trak", b"mdia", b"minf", b"stbl", b"stsd"):
        moov = _child(moov, path_)
        if moov is None:
            return None
    entries = moov[8:]  # version, flags, entry count
    avc = _child(entries, b"avc1") or _child(entries, b"avc3")
    config = _child(avc[78:], b"avcC") if avc is not None else None  # the visual sample entry's fields first
    if config is None or len(config) < 4:
        return None
    return f"avc1.{config[1]:02x}{config[2]:02x}{config[3]:02x}"


def _child(data: bytes, kind: bytes) -> bytes | None:
    """The body of the first box of this kind among the boxes in data."""
    pos = 0
    while pos + 8 <= len(data):
        size = int.from_bytes(data[pos : pos + 4], "big")
        if size < 8:
            return None
        if data[pos + 4 : pos + 8] == kind:
            return data[pos + 8 : pos + size]
        pos += size
    return None
