"""Session protocol: a TOML file (protocols/session_*.toml) -> typed, checked objects.

The protocol holds everything a participant sees or is asked: display, participant fields and their
allowed values, every text, the blocks with their movies, scales (labelled ends) and free-report prompt,
and the order of presentation. Every bad field is an InputError naming the file and the field
(``blocks[1].scales[0].low``) before any window opens.

One protocol serves both front ends: the lab session (PsychoPy) and the browser session (`experiment.web`). Fields
one front end alone uses are named as such: ``[display]`` size, fullscreen, refresh_hz, movie_size, timing, the
geometry and the sizes in degrees, and the texts' keys (advance, confirm) and ``escape_confirm`` are the lab's (the
browser uses ``advance_key`` too); the optional ``[web]`` table is the browser's alone and the lab session ignores
it. Both flag a movie's timing by ``[display]`` max_duration_error_ms and max_dropped_frames.
"""

from __future__ import annotations

import difflib
import hashlib
import re
from dataclasses import dataclass
from pathlib import Path

from morphlab.analysis.responses import FREE_REPORT, SCALE_POINTS
from morphlab.errors import InputError, load_toml

ORDERS = ("fixed", "random", "latin")  # of the movies in a block; blocks: fixed or latin (experiment/trials.py)
DEPRECATED_ORDERS = {"counterbalanced": "latin"}  # was a row per session in the database, now one per participant
PARTS = ("whole", "beginning", "end")
MOVIE_SIZES = ("native", "fullscreen")
TIMINGS = ("keep-duration", "refuse-nonmultiple")  # [display] timing: see experiment/timing.py
FIELD_KINDS = ("choice", "int", "text")
MAX_REPEATS = 100  # showings of one movie to one participant
GEOMETRY = {"screen_width_cm": (1.0, 2000.0), "viewing_distance_cm": (5.0, 5000.0)}  # bounds of a lab setup
DEGREES = {"movie_width_deg": (0.1, 170.0), "text_height_deg": (0.05, 20.0)}
WINDOW_SIDE = (100, 16384)  # pixels: a window side outside these is no lab display (nor a texture a GPU takes)
# tidy columns a participant field may fill; others become extra participant columns
QUERY_PARAM = r"[A-Za-z_][A-Za-z0-9_]{0,63}"  # a link's query parameter name ([web] *_param)
COMPLETION_CODE = r"[A-Za-z0-9_-]{1,64}"
RESERVED_COLUMNS = ("participant", "block", "trial", "stimulus", "method", "part", "scale", "value", "rt_s", "text")


@dataclass(frozen=True)
class Scale:
    scale: str  # tidy `scale` column, e.g. "skill"
    part: str  # tidy `part` column: whole, beginning, end
    question: str
    low: str  # label of 1
    high: str  # label of SCALE_POINTS
    required: bool = True


@dataclass(frozen=True)
class FreeReport:
    prompt: str
    required: bool = False


@dataclass(frozen=True)
class Block:
    id: str  # tidy `block` column; must equal the manifest's block of every stimulus
    intro: str
    stimuli: tuple[str, ...]
    scales: tuple[Scale, ...]
    free_report: FreeReport
    practice: tuple[str, ...] = ()


@dataclass(frozen=True)
class Field:
    name: str  # command-line name (--info NAME=VALUE) and, unless `column` says otherwise, the tidy column
    label: str
    kind: str  # choice, int, text
    choices: tuple[str, ...] = ()
    low: int = 0
    high: int = 0
    required: bool = True
    column: str = ""

    def check(self, value: str, source: str) -> str:
        """The value as stored (stripped), or InputError naming `source` and the field."""
        value = str(value).strip()
        if value == "":
            if self.required:
                raise InputError(source, self.name, f"expected a value ({self.label})")
            return ""
        if self.kind == "choice" and value not in self.choices:
            raise InputError(source, self.name, f"expected one of {', '.join(self.choices)}, found {value!r}")
        if self.kind == "int" and not (re.fullmatch(r"\d+", value) and self.low <= int(value) <= self.high):
            raise InputError(source, self.name, f"expected a whole number {self.low}..{self.high}, found {value!r}")
        return value


@dataclass(frozen=True)
class Display:
    fullscreen: bool
    size: tuple[int, int]  # window size in pixels when not full screen
    movie_size: str  # native or fullscreen
    refresh_hz: float  # the lab display's nominal refresh rate (frames are paced at it without vsync)
    background: str
    foreground: str
    font: str
    timing: str = "keep-duration"  # or refuse-nonmultiple: no session when a movie rate does not divide refresh_hz
    max_duration_error_ms: float | None = None  # a showing off by more is flagged; None: one refresh period
    max_dropped_frames: int = 1  # a showing that skips more movie frames is flagged
    # geometry (experiment/geometry.py): the screen's visible width and the eye's distance, or a PsychoPy Monitor
    # Center profile (explicit width and distance override the profile's); needed for sizes in degrees
    screen_width_cm: float | None = None
    viewing_distance_cm: float | None = None
    monitor: str = ""
    movie_width_deg: float | None = None  # the movie's width in degrees of visual angle (instead of movie_size)
    text_height_deg: float | None = None  # the texts' letter height in degrees (None: the window's own scale)

    @property
    def in_degrees(self) -> bool:
        """Whether any size is given in degrees of visual angle."""
        return self.movie_width_deg is not None or self.text_height_deg is not None


@dataclass(frozen=True)
class Texts:
    instructions: str
    practice_intro: str
    practice_end: str
    resume: str
    block_break: str
    end: str
    escape_confirm: str
    continue_label: str
    missing: str  # shown when Continue is pressed with required scales unanswered
    advance_key: str
    confirm_yes_key: str
    confirm_no_key: str
    progress: str  # on the rating page, with {k} and {n} ("Movie 3 of 12"); "" shows none
    practice_label: str  # marks the practice movies' rating page


@dataclass(frozen=True)
class Web:
    """The browser session's settings (``[web]``; the lab session ignores them)."""

    participant_param: str = "participant"  # the link's query parameter holding the id (Prolific: PROLIFIC_PID)
    study_param: str = ""  # query parameters recorded with the session (Prolific: STUDY_ID, SESSION_ID)
    session_param: str = ""
    completion_code: str = ""  # shown on the completion page
    completion_url: str = ""  # https:// address the completion page sends the browser to ({code}: the code)
    min_window: tuple[int, int] = (800, 600)  # CSS pixels: a smaller window is asked to grow, else refused
    fullscreen: bool = False  # ask for full screen before the session
    connection_lost: str = (
        "The connection to the server is lost. Your answers so far are saved; the page keeps trying. Please do not "
        "close it."
    )
    window_too_small: str = (
        "Your browser window is too small for this study. Please enlarge it (or use a larger screen)."
    )
    browser_refused: str = (
        "This browser cannot play the study's movies. Please open the link in a current Chrome, Edge, Firefox or "
        "Safari."
    )
    already_completed: str = "You have already completed this study. Thank you!"
    completion: str = "Your completion code is {code}."  # the completion page's line with the code
    fullscreen_text: str = "The study runs in full screen. Press the button to switch to it."

    def completion_line(self) -> str:
        """The completion page's line with the code, "" without a code."""
        return self.completion.replace("{code}", self.completion_code) if self.completion_code else ""


@dataclass(frozen=True)
class Protocol:
    path: Path
    sha256: str  # of the file as read: a resumed session must run the same protocol
    name: str
    order: str  # order of the movies within a block
    block_order: str  # fixed or latin
    seed: int
    id_pattern: str  # pseudonymous ids only: no names
    id_hint: str  # the pattern in words for the participant dialog ("" -> described from id_pattern)
    fields: tuple[Field, ...]
    display: Display
    texts: Texts
    blocks: tuple[Block, ...]
    repeats: int = 1  # showings of every rated movie, each with its own answers (repetition 1..repeats)
    break_every_trials: int = 0  # a break after every N rated showings within a block (0: between blocks only)
    break_every_minutes: float = 0  # a break when N minutes passed since the last one (0: none)
    web: Web = Web()  # the browser session's settings ([web]); the lab session ignores them

    def block(self, block_id: str) -> Block:
        return next(b for b in self.blocks if b.id == block_id)


class _Table:
    """One TOML table with its place in the file, for field-level messages."""

    def __init__(self, path: Path, data, where: str):
        if not isinstance(data, dict):
            raise InputError(path, where or "top level", f"expected a table, found {type(data).__name__}")
        self.path, self.data, self.where = path, data, where

    def name(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def fail(self, key: str, message: str):
        raise InputError(self.path, self.name(key), message)

    def only(self, *allowed: str) -> None:
        for key in self.data:
            if key not in allowed:
                near = difflib.get_close_matches(key, allowed, n=1)
                hint = f" (did you mean {near[0]!r}?)" if near else f"; known fields: {', '.join(allowed)}"
                self.fail(key, f"unknown field{hint}")

    def get(self, key: str, kind: type | tuple, default=...):
        if key not in self.data:
            if default is ...:
                self.fail(key, "missing field")
            return default
        value = self.data[key]
        kinds = kind if isinstance(kind, tuple) else (kind,)
        if not isinstance(value, kind) or (isinstance(value, bool) and bool not in kinds):
            names = " or ".join(k.__name__ for k in (kind if isinstance(kind, tuple) else (kind,)))
            self.fail(key, f"expected {names}, found {value!r}")
        return value

    def text(self, key: str, default=...) -> str:
        value = self.get(key, str, default)
        if default is ... and not value.strip():
            self.fail(key, "expected a non-empty text")
        return value

    def choice(self, key: str, allowed: tuple[str, ...], default=...) -> str:
        value = self.get(key, str, default)
        if value not in allowed:
            self.fail(key, f"expected one of {', '.join(allowed)}, found {value!r}")
        return value

    def sub(self, key: str, default=...) -> _Table:
        return _Table(self.path, self.get(key, dict, {} if default is ... else default), self.name(key))

    def subs(self, key: str) -> list[_Table]:
        items = self.get(key, list, [])
        return [_Table(self.path, item, f"{self.name(key)}[{i}]") for i, item in enumerate(items)]

    def ids(self, key: str, default=...) -> tuple[str, ...]:
        items = self.get(key, list, default)
        for i, item in enumerate(items):
            if not isinstance(item, str) or not item.strip():
                raise InputError(self.path, f"{self.name(key)}[{i}]", f"expected a stimulus id, found {item!r}")
        return tuple(items)


def load_protocol(path: str | Path) -> Protocol:
    """Read and check a session protocol.

    Parameters
    ----------
    path : str or Path
        The protocol TOML file.

    Returns
    -------
    Protocol
        Typed protocol; every text and scale comes from the file.

    Raises
    ------
    InputError
        Naming the file and the field, for any missing, unknown or bad field.
    """
    path = Path(path)
    top = _Table(path, load_toml(path), "")
    top.only("session", "display", "participant", "texts", "blocks", "web")
    session = top.sub("session")
    session.only("name", "order", "block_order", "seed", "repeats", "break_every_trials", "break_every_minutes")
    participant = top.sub("participant")
    participant.only("id_pattern", "id_hint", "fields")
    id_pattern = participant.get("id_pattern", str, r"^[A-Za-z]{0,4}[0-9]{1,6}$")
    try:
        re.compile(id_pattern)
    except re.error as exc:
        participant.fail("id_pattern", f"expected a regular expression, found {id_pattern!r} ({exc})")
    blocks = tuple(_block(t) for t in top.subs("blocks"))
    if not blocks:
        top.fail("blocks", "expected at least one [[blocks]] table")
    seen = [b.id for b in blocks]
    for i, b in enumerate(blocks):
        if seen.index(b.id) != i:
            raise InputError(path, f"blocks[{i}].id", f"block {b.id!r} appears twice")
    return Protocol(
        path=path,
        sha256=hashlib.sha256(path.read_bytes()).hexdigest(),
        name=session.text("name"),
        order=_order(session, "order", ORDERS),
        block_order=_order(session, "block_order", ("fixed", "latin")),
        seed=session.get("seed", int, 0),
        id_pattern=id_pattern,
        id_hint=participant.get("id_hint", str, "").strip(),
        fields=_fields(participant),
        display=_display(top.sub("display")),
        texts=_texts(top.sub("texts")),
        blocks=blocks,
        repeats=_bounded(session, "repeats", int, 1, (1, MAX_REPEATS), "showings of each movie"),
        break_every_trials=_bounded(session, "break_every_trials", int, 0, (0, 10**6), "rated showings"),
        break_every_minutes=float(_bounded(session, "break_every_minutes", (int, float), 0, (0, 24 * 60), "minutes")),
        web=_web(top.sub("web")),
    )


def _web(t: _Table) -> Web:
    """The ``[web]`` table: link parameters, completion, window minimum, full screen, the browser's own texts."""
    texts = ("connection_lost", "window_too_small", "browser_refused", "already_completed", "completion",
             "fullscreen_text")  # fmt: skip
    t.only("participant_param", "study_param", "session_param", "completion_code", "completion_url", "min_window",
           "fullscreen", *texts)  # fmt: skip
    params = {}
    for key, default in (("participant_param", "participant"), ("study_param", ""), ("session_param", "")):
        value = t.get(key, str, default)
        if value and not re.fullmatch(QUERY_PARAM, value):
            t.fail(key, f"expected a query parameter name (letters, digits, _; e.g. PROLIFIC_PID), found {value!r}")
        params[key] = value
    if not params["participant_param"]:
        t.fail("participant_param", "expected a query parameter name (e.g. participant or PROLIFIC_PID), found ''")
    named = list(params.values())
    for i, (key, value) in enumerate(params.items()):
        if value and value in named[:i]:
            t.fail(key, f"the parameter {value!r} is named twice in [web]: each one names one thing")
    code = t.get("completion_code", str, "")
    if code and not re.fullmatch(COMPLETION_CODE, code):
        t.fail("completion_code", f"expected 1..64 letters, digits, _ or -, found {code!r}")
    url = t.get("completion_url", str, "")
    if url and not re.fullmatch(r"https://[^\s\"'<>\\]{1,2000}", url):
        t.fail("completion_url", f"expected an https:// address without spaces or quotes, found {url!r}")
    if "{code}" in url and not code:
        t.fail("completion_url", "the address has {code} but [web] has no completion_code")
    size = t.get("min_window", list, [800, 600])
    lo, hi = WINDOW_SIDE
    if len(size) != 2 or not all(type(v) is int and lo <= v <= hi for v in size):
        t.fail("min_window", f"expected [width, height] in CSS pixels, each {lo}..{hi}, found {size!r}")
    defaults = Web()
    said = {k: t.text(k, getattr(defaults, k)) for k in texts}
    for key, value in said.items():
        if not value.strip():
            t.fail(key, "expected a non-empty text")
    if code and "{code}" not in said["completion"]:
        t.fail("completion", f"expected a text with {{code}} (where the code goes), found {said['completion']!r}")
    return Web(
        **params,
        completion_code=code,
        completion_url=url.replace("{code}", code),
        min_window=(size[0], size[1]),
        fullscreen=t.get("fullscreen", bool, False),
        **said,
    )


def _bounded(t: _Table, key: str, kind, default, bounds: tuple, what: str):
    """A number field within bounds (inclusive)."""
    value = t.get(key, kind, default)
    lo, hi = bounds
    if not lo <= value <= hi:
        t.fail(key, f"expected {what} from {lo:g} to {hi:g}, found {value!r}")
    return value


def _order(t: _Table, key: str, allowed: tuple[str, ...]) -> str:
    """An order field; a deprecated name reads as its successor, so that a protocol and its unfinished sessions
    keep working (a resumed session reads its stored order back)."""
    value = t.get(key, str, "fixed")
    return DEPRECATED_ORDERS[value] if value in DEPRECATED_ORDERS else t.choice(key, allowed, "fixed")


def _fields(participant: _Table) -> tuple[Field, ...]:
    fields = []
    for t in participant.subs("fields"):
        t.only("name", "label", "kind", "choices", "min", "max", "required", "column")
        name = t.text("name")
        if not re.fullmatch(r"[a-z][a-z0-9_]*", name):
            t.fail("name", f"expected a lower-case identifier, found {name!r}")
        kind = t.choice("kind", FIELD_KINDS)
        choices = tuple(t.get("choices", list, []))
        if kind == "choice" and (not choices or not all(isinstance(c, str) and c for c in choices)):
            t.fail("choices", "expected a list of non-empty texts for a choice field")
        column = t.get("column", str, name)
        if column in RESERVED_COLUMNS or column == "participant":
            t.fail("column", f"expected a participant column, found the response column {column!r}")
        low, high = t.get("min", int, 0), t.get("max", int, 150)
        if kind == "int" and low > high:
            t.fail("max", f"expected max >= min ({low}), found {high}")
        fields.append(Field(name, t.text("label"), kind, choices, low, high, t.get("required", bool, True), column))
    names = [f.name for f in fields]
    for i, f in enumerate(fields):
        if names.index(f.name) != i:
            raise InputError(participant.path, f"participant.fields[{i}].name", f"field {f.name!r} appears twice")
    if "group" not in [f.column for f in fields]:
        participant.fail("fields", "expected a field for the tidy column 'group' (e.g. naive / expert)")
    return tuple(fields)


def _display(t: _Table) -> Display:
    t.only(
        "fullscreen", "size", "movie_size", "refresh_hz", "background", "foreground", "font",
        "timing", "max_duration_error_ms", "max_dropped_frames",
        "screen_width_cm", "viewing_distance_cm", "monitor", "movie_width_deg", "text_height_deg",
    )  # fmt: skip
    size = t.get("size", list, [1280, 1024])
    lo, hi = WINDOW_SIDE
    if len(size) != 2 or not all(type(v) is int and lo <= v <= hi for v in size):
        t.fail("size", f"expected [width, height] in pixels, each {lo}..{hi}, found {size!r}")
    refresh = float(t.get("refresh_hz", (int, float), 60))
    if not 20 <= refresh <= 500:
        t.fail("refresh_hz", f"expected a refresh rate 20..500 Hz, found {refresh:g}")
    max_error = t.get("max_duration_error_ms", (int, float), None)
    if max_error is not None and not 0 <= max_error <= 10_000:
        t.fail("max_duration_error_ms", f"expected milliseconds 0..10000, found {max_error!r}")
    max_dropped = t.get("max_dropped_frames", int, 1)
    if max_dropped < 0:
        t.fail("max_dropped_frames", f"expected a number of frames >= 0, found {max_dropped}")
    sizes = {k: _bounded(t, k, (int, float), None, b, "centimetres") for k, b in GEOMETRY.items() if k in t.data}
    degrees = {k: _bounded(t, k, (int, float), None, b, "degrees") for k, b in DEGREES.items() if k in t.data}
    monitor = t.get("monitor", str, "").strip()
    if len(sizes) == 1:
        have, lack = next(iter(sizes)), next(k for k in GEOMETRY if k not in sizes)
        if not monitor:
            t.fail(lack, f"missing field: {have} is given, sizes on the screen need both {' and '.join(GEOMETRY)}")
    if degrees and not (len(sizes) == 2 or monitor):
        t.fail(
            next(iter(degrees)),
            f"sizes in degrees need the geometry: expected {' and '.join(GEOMETRY)} (or a PsychoPy monitor profile "
            "name in 'monitor') in [display]",
        )
    if "movie_width_deg" in degrees and "movie_size" in t.data:
        t.fail("movie_size", "expected either movie_size or movie_width_deg, found both")
    return Display(
        fullscreen=t.get("fullscreen", bool, True),
        size=(size[0], size[1]),
        movie_size=t.choice("movie_size", MOVIE_SIZES, "native"),
        refresh_hz=refresh,
        background=t.get("background", str, "black"),
        foreground=t.get("foreground", str, "white"),
        font=t.get("font", str, "DejaVu Sans"),
        timing=t.choice("timing", TIMINGS, "keep-duration"),
        max_duration_error_ms=None if max_error is None else float(max_error),
        max_dropped_frames=max_dropped,
        screen_width_cm=None if "screen_width_cm" not in sizes else float(sizes["screen_width_cm"]),
        viewing_distance_cm=None if "viewing_distance_cm" not in sizes else float(sizes["viewing_distance_cm"]),
        monitor=monitor,
        movie_width_deg=None if "movie_width_deg" not in degrees else float(degrees["movie_width_deg"]),
        text_height_deg=None if "text_height_deg" not in degrees else float(degrees["text_height_deg"]),
    )


def _texts(t: _Table) -> Texts:
    t.only(
        "instructions",
        "practice_intro",
        "practice_end",
        "resume",
        "break",
        "end",
        "escape_confirm",
        "continue_label",
        "missing",
        "advance_key",
        "confirm_yes_key",
        "confirm_no_key",
        "progress",
        "practice_label",
    )
    return Texts(
        instructions=t.text("instructions"),
        practice_intro=t.text("practice_intro", "Practice"),
        practice_end=t.text("practice_end", "End of practice."),
        resume=t.text("resume", "The session continues where it stopped."),
        block_break=t.text("break"),
        end=t.text("end"),
        escape_confirm=t.text("escape_confirm"),
        continue_label=t.text("continue_label"),
        missing=t.text("missing"),
        advance_key=t.get("advance_key", str, "space"),
        confirm_yes_key=t.get("confirm_yes_key", str, "y"),
        confirm_no_key=t.get("confirm_no_key", str, "n"),
        progress=_progress(t),
        practice_label=t.text("practice_label", "Practice"),
    )


def _progress(t: _Table) -> str:
    progress = t.get("progress", str, "Movie {k} of {n}")
    try:
        progress.format(k=1, n=1)
    except (KeyError, IndexError, ValueError):
        t.fail(
            "progress", f"expected a text with {{k}} and {{n}} (e.g. 'Movie {{k}} of {{n}}') or '', found {progress!r}"
        )
    return progress


def _block(t: _Table) -> Block:
    t.only("id", "intro", "stimuli", "practice", "scales", "free_report")
    stimuli = t.ids("stimuli", ())
    if not stimuli:
        t.fail("stimuli", "expected at least one stimulus id (a block without trials)")
    for i, s in enumerate(stimuli):
        if stimuli.index(s) != i:
            raise InputError(t.path, f"{t.name('stimuli')}[{i}]", f"stimulus {s!r} appears twice (each movie once)")
    scales = tuple(_scale(s) for s in t.subs("scales"))
    if not scales:
        t.fail("scales", "expected at least one [[blocks.scales]] table")
    keys = [(s.scale, s.part) for s in scales]
    for i, k in enumerate(keys):
        if keys.index(k) != i:
            raise InputError(t.path, f"{t.name('scales')}[{i}]", f"scale {k[0]!r} with part {k[1]!r} appears twice")
    report = t.sub("free_report")
    report.only("prompt", "required")
    return Block(
        id=t.text("id"),
        intro=t.get("intro", str, ""),
        stimuli=stimuli,
        scales=scales,
        free_report=FreeReport(report.text("prompt"), report.get("required", bool, False)),
        practice=t.ids("practice", ()),
    )


def _scale(t: _Table) -> Scale:
    t.only("scale", "part", "question", "low", "high", "required")
    scale = t.text("scale")
    if scale == FREE_REPORT or not re.fullmatch(r"[a-z][a-z0-9_]*", scale):
        t.fail("scale", f"expected a lower-case scale name other than {FREE_REPORT!r}, found {scale!r}")
    for end in ("low", "high"):
        if end not in t.data:
            t.fail(end, f"missing field: every scale labels both ends (1 and {SCALE_POINTS})")
    return Scale(
        scale=scale,
        part=t.choice("part", PARTS, "whole"),
        question=t.text("question"),
        low=t.text("low"),
        high=t.text("high"),
        required=t.get("required", bool, True),
    )
