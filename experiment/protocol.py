"""Session protocol: a TOML file (protocols/session_*.toml) -> typed, checked objects.

The protocol holds everything a participant sees or is asked: display, participant fields and their
allowed values, every text, the blocks with their movies, scales (labelled ends) and free-report prompt,
and the order of presentation. The format, its rules and defaults are the schema's (morphlab.schema.session):
every bad field is an InputError naming the file and the field (``blocks[1].scales[0].low``) before any window
opens.

One protocol serves both front ends: the lab session (PsychoPy) and the browser session (`experiment.web`). Fields
one front end alone uses are named as such: ``[display]`` size, fullscreen, refresh_hz, movie_size, timing, the
geometry and the sizes in degrees, and the texts' keys (advance, confirm) and ``escape_confirm`` are the lab's (the
browser uses ``advance_key`` too); the optional ``[web]`` table is the browser's alone and the lab session ignores
it. Both flag a movie's timing by ``[display]`` max_duration_error_ms and max_dropped_frames.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from morphlab.errors import InputError, load_toml
from morphlab.manifest import sha256_file
from morphlab.schema.core import validate
from morphlab.schema.session import (
    BlockTable,
    DisplayTable,
    FieldTable,
    SessionDocument,
    WebTable,
)

_DISPLAY, _WEB = DisplayTable(), WebTable()  # the defaults of [display] and [web], as the schema gives them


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
    timing: str = _DISPLAY.timing  # or refuse-nonmultiple: no session when a movie rate does not divide refresh_hz
    max_duration_error_ms: float | None = None  # a showing off by more is flagged; None: one refresh period
    max_dropped_frames: int = _DISPLAY.max_dropped_frames  # a showing that skips more movie frames is flagged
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
    """The browser session's settings (``[web]``; the lab session ignores them). Defaults: the schema's."""

    participant_param: str = _WEB.participant_param  # the link's query parameter holding the id
    study_param: str = _WEB.study_param  # query parameters recorded with the session
    session_param: str = _WEB.session_param
    completion_code: str = _WEB.completion_code  # shown on the completion page
    completion_url: str = _WEB.completion_url  # https:// address the completion page sends the browser to
    min_window: tuple[int, int] = (_WEB.min_window[0], _WEB.min_window[1])  # CSS pixels
    fullscreen: bool = _WEB.fullscreen  # ask for full screen before the session
    connection_lost: str = _WEB.connection_lost
    window_too_small: str = _WEB.window_too_small
    browser_refused: str = _WEB.browser_refused
    already_completed: str = _WEB.already_completed
    completion: str = _WEB.completion  # the completion page's line with the code
    fullscreen_text: str = _WEB.fullscreen_text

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


def read_protocol(path: str | Path) -> Protocol:
    """Read and check a session protocol (schema: morphlab.schema.session).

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
    spec = validate(SessionDocument, load_toml(path), path)
    session, participant = spec.session, spec.participant
    return Protocol(
        path=path,
        sha256=sha256_file(path),
        name=session.name,
        order=session.order,
        block_order=session.block_order,
        seed=session.seed,
        id_pattern=participant.id_pattern,
        id_hint=participant.id_hint.strip(),
        fields=tuple(_field(f) for f in participant.fields),
        display=_display(spec.display or _DISPLAY),
        texts=Texts(**spec.texts.model_dump()),
        blocks=tuple(_block(b) for b in spec.blocks),
        repeats=session.repeats,
        break_every_trials=session.break_every_trials,
        break_every_minutes=session.break_every_minutes,
        web=_web(spec.web or _WEB),
    )


def _field(f: FieldTable) -> Field:
    return Field(
        name=f.name,
        label=f.label,
        kind=f.kind,
        choices=tuple(f.choices),
        low=f.min,
        high=f.max,
        required=f.required,
        column=f.tidy_column,
    )


def _display(d: DisplayTable) -> Display:
    return Display(**{**d.model_dump(), "size": (d.size[0], d.size[1]), "monitor": d.monitor.strip()})


def _block(b: BlockTable) -> Block:
    return Block(
        id=b.id,
        intro=b.intro,
        stimuli=tuple(b.stimuli),
        scales=tuple(Scale(**s.model_dump()) for s in b.scales),
        free_report=FreeReport(**b.free_report.model_dump()),
        practice=tuple(b.practice),
    )


def _web(w: WebTable) -> Web:
    """The browser's settings; ``{code}`` in the completion address is the completion code."""
    url = w.completion_url.replace("{code}", w.completion_code)
    return Web(**{**w.model_dump(), "completion_url": url, "min_window": (w.min_window[0], w.min_window[1])})
