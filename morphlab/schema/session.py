"""The session protocol's schema (protocols/session_*.toml; read by morphlab.experiment.protocol.read_protocol):
[session], [display], [participant] with [[participant.fields]], [texts], [[blocks]] with [[blocks.scales]] and
[blocks.free_report], and the browser session's [web].

The models hold every rule within the file (types, ranges, choices, ids once, the geometry that sizes in degrees
need, the {code} and {k}/{n} placeholders) and every default; the reader builds the session's dataclasses from
them. The stimulus ids are checked against the sets by experiment/trials.py.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Annotated, Any

from pydantic import AfterValidator, Field, field_validator, model_validator
from pydantic_core import core_schema

from morphlab.responses import FREE_REPORT, SCALE_POINTS
from morphlab.schema.core import ArrayOfTables, Distinct, Expect, OneOf, Range, Table, Text, fail

ORDERS = ("fixed", "random", "latin")  # of the movies in a block (experiment/trials.py)
BLOCK_ORDERS = ("fixed", "latin")
DEPRECATED_ORDERS = {"counterbalanced": "latin"}  # was a row per session in the database, now one per participant
PARTS = ("whole", "beginning", "end")
MOVIE_SIZES = ("native", "fullscreen")
TIMINGS = ("keep-duration", "refuse-nonmultiple")  # [display] timing: see experiment/timing.py
FIELD_KINDS = ("choice", "int", "text")
MAX_REPEATS = 100  # showings of one movie to one participant
GEOMETRY = {"screen_width_cm": (1.0, 2000.0), "viewing_distance_cm": (5.0, 5000.0)}  # bounds of a lab setup
DEGREES = {"movie_width_deg": (0.1, 170.0), "text_height_deg": (0.05, 20.0)}
WINDOW_SIDE = (100, 16384)  # pixels: a window side outside these is no lab display (nor a texture a GPU takes)
QUERY_PARAM = r"[A-Za-z_][A-Za-z0-9_]{0,63}"  # a link's query parameter name ([web] *_param)
COMPLETION_CODE = r"[A-Za-z0-9_-]{1,64}"
# the response columns (morphlab.responses): a participant field may not fill one; other fields become extra
# participant columns
RESERVED_COLUMNS = ("participant", "block", "trial", "stimulus", "method", "part", "scale", "value", "rt_s", "text")
LOWER_NAME = r"^[a-z][a-z0-9_]*$"


@dataclass(frozen=True)
class AtLeastOne:
    """A list annotation: refused when empty, as "expected at least one <what>" (the JSON Schema's minItems)."""

    what: str

    def __get_pydantic_core_schema__(self, source: Any, handler: Any) -> core_schema.CoreSchema:
        def check(values: list[Any]) -> list[Any]:
            if not values:
                fail(f"expected at least one {self.what}, found an empty list")
            return values

        return core_schema.no_info_after_validator_function(check, handler(source))

    def __get_pydantic_json_schema__(self, schema: core_schema.CoreSchema, handler: Any) -> dict[str, Any]:
        return {**handler(schema), "minItems": 1}


def _successor(order: str) -> str:
    """An order as read: a deprecated name is its successor, so that a protocol and its unfinished sessions keep
    working (a resumed session reads its stored order back)."""
    return DEPRECATED_ORDERS.get(order, order)


def _geometry(key: str) -> Range:
    return Range(*GEOMETRY[key], what="centimetres") if key in GEOMETRY else Range(*DEGREES[key], what="degrees")


Side = Annotated[int, Range(*WINDOW_SIDE)]
WindowSize = Annotated[
    list[Side],
    Field(min_length=2, max_length=2),
    Expect(f"[width, height] in pixels, each {WINDOW_SIDE[0]}..{WINDOW_SIDE[1]}"),
]
StimulusId = Annotated[str, Field(pattern=r"\S"), Expect("a stimulus id")]
Code = Annotated[str, Field(pattern=f"^({COMPLETION_CODE})?$"), Expect("1..64 letters, digits, _ or -")]
Param = Annotated[
    str, Field(pattern=f"^({QUERY_PARAM})?$"), Expect("a query parameter name (letters, digits, _; e.g. STUDY_ID)")
]
# an order: one of the allowed names, or a deprecated one (read as its successor)
Order = Annotated[str, OneOf((*ORDERS, *DEPRECATED_ORDERS)), AfterValidator(_successor)]
BlockOrder = Annotated[str, OneOf((*BLOCK_ORDERS, *DEPRECATED_ORDERS)), AfterValidator(_successor)]


class SessionTable(Table):
    """[session]: the session's name, the orders of movies and blocks, their seed, showings and breaks."""

    name: Text
    order: Order = Field(
        "fixed", description="of the movies within a block (counterbalanced: the former name of latin, read as latin)"
    )
    block_order: BlockOrder = "fixed"
    seed: int = 0
    repeats: Annotated[int, Range(1, MAX_REPEATS, what="showings of each movie")] = 1
    break_every_trials: Annotated[int, Range(0, 10**6, what="rated showings")] = 0
    break_every_minutes: Annotated[float, Range(0, 24 * 60, what="minutes")] = 0.0


class FieldTable(Table):
    """[[participant.fields]]: one thing asked of the participant before the session (a tidy column)."""

    name: Annotated[str, Field(pattern=LOWER_NAME), Expect("a lower-case identifier")]
    label: Text
    kind: Annotated[str, OneOf(FIELD_KINDS)]
    choices: list[Text] = []
    min: int = 0
    max: int = 150
    required: bool = True
    column: str | None = Field(None, description="the tidy column (default: the name)")

    @model_validator(mode="after")
    def _kind(self) -> FieldTable:
        if self.kind == "choice" and not self.choices:
            fail("expected a list of non-empty texts for a choice field", "choices")
        if self.tidy_column in RESERVED_COLUMNS:
            fail(f"expected a participant column, found the response column {self.tidy_column!r}", "column")
        if self.kind == "int" and self.min > self.max:
            fail(f"expected max >= min ({self.min}), found {self.max}", "max")
        return self

    @property
    def tidy_column(self) -> str:
        """The column the answer fills: ``column``, else the name."""
        return self.name if self.column is None else self.column


class ParticipantTable(Table):
    """[participant]: the pseudonymous id's pattern and the fields asked."""

    id_pattern: str = r"^[A-Za-z]{0,4}[0-9]{1,6}$"
    id_hint: str = Field("", description="the pattern in words, for the participant dialog")
    fields: Annotated[list[FieldTable], ArrayOfTables("field")] = []

    @field_validator("id_pattern")
    @classmethod
    def _regex(cls, value: str) -> str:
        try:
            re.compile(value)
        except re.error as exc:
            fail(f"expected a regular expression, found {value!r} ({exc})")
        return value

    @model_validator(mode="after")
    def _fields(self) -> ParticipantTable:
        names = [f.name for f in self.fields]
        for i, name in enumerate(names):
            if name in names[:i]:
                fail(f"field {name!r} appears twice", "fields", i, "name")
        if "group" not in [f.tidy_column for f in self.fields]:
            fail("expected a field for the tidy column 'group' (e.g. naive / expert)", "fields")
        return self


class DisplayTable(Table):
    """[display]: the window, the movies' size and timing, colours and font, the screen's geometry."""

    fullscreen: bool = True
    size: WindowSize = [1280, 1024]
    movie_size: Annotated[str, OneOf(MOVIE_SIZES)] = "native"
    refresh_hz: Annotated[float, Range(20, 500, what="a refresh rate in Hz")] = 60.0
    background: str = "black"
    foreground: str = "white"
    font: str = "DejaVu Sans"
    timing: Annotated[str, OneOf(TIMINGS)] = Field(
        "keep-duration", description="refuse-nonmultiple: no session when a movie's rate does not divide refresh_hz"
    )
    max_duration_error_ms: Annotated[float, Range(0, 10_000, what="milliseconds")] | None = Field(
        None, description="a showing off by more is flagged (default: one refresh period)"
    )
    max_dropped_frames: Annotated[int, Range(0, what="a number of frames")] = Field(
        1, description="a showing that skips more movie frames is flagged"
    )
    screen_width_cm: Annotated[float, _geometry("screen_width_cm")] | None = None
    viewing_distance_cm: Annotated[float, _geometry("viewing_distance_cm")] | None = None
    monitor: str = Field("", description="a PsychoPy Monitor Center profile (instead of the width and distance)")
    movie_width_deg: Annotated[float, _geometry("movie_width_deg")] | None = None
    text_height_deg: Annotated[float, _geometry("text_height_deg")] | None = None

    @model_validator(mode="after")
    def _geometry_given(self) -> DisplayTable:
        sizes = [k for k in GEOMETRY if getattr(self, k) is not None]
        degrees = [k for k in DEGREES if getattr(self, k) is not None]
        monitor = self.monitor.strip()
        if len(sizes) == 1 and not monitor:
            lack = next(k for k in GEOMETRY if k not in sizes)
            fail(f"missing field: {sizes[0]} is given, sizes on the screen need both {' and '.join(GEOMETRY)}", lack)
        if degrees and not (len(sizes) == 2 or monitor):
            fail(
                f"sizes in degrees need the geometry: expected {' and '.join(GEOMETRY)} (or a PsychoPy monitor "
                "profile name in 'monitor') in [display]",
                degrees[0],
            )
        if self.movie_width_deg is not None and "movie_size" in self.model_fields_set:
            fail("expected either movie_size or movie_width_deg, found both", "movie_size")
        return self


class TextsTable(Table):
    """[texts]: every text the lab session shows, and its keys."""

    instructions: Text
    practice_intro: str = "Practice"
    practice_end: str = "End of practice."
    resume: str = "The session continues where it stopped."
    block_break: Text = Field(alias="break")
    end: Text
    escape_confirm: Text
    continue_label: Text
    missing: Text = Field(description="shown when Continue is pressed with required scales unanswered")
    advance_key: str = "space"
    confirm_yes_key: str = "y"
    confirm_no_key: str = "n"
    progress: str = Field("Movie {k} of {n}", description='on the rating page, with {k} and {n}; "" shows none')
    practice_label: str = Field("Practice", description="marks the practice movies' rating page")

    @field_validator("progress")
    @classmethod
    def _placeholders(cls, value: str) -> str:
        try:
            value.format(k=1, n=1)
        except (KeyError, IndexError, ValueError):
            fail(f"expected a text with {{k}} and {{n}} (e.g. 'Movie {{k}} of {{n}}') or '', found {value!r}")
        return value


class ScaleTable(Table):
    """[[blocks.scales]]: one rating scale, its question and the labels of its ends."""

    scale: Annotated[str, Field(pattern=LOWER_NAME), Expect(f"a lower-case scale name other than {FREE_REPORT!r}")]
    part: Annotated[str, OneOf(PARTS)] = "whole"
    question: Text
    low: Text = Field(description=f"the label of 1 (every scale labels both ends, 1 and {SCALE_POINTS})")
    high: Text = Field(description=f"the label of {SCALE_POINTS} (every scale labels both ends, 1 and {SCALE_POINTS})")
    required: bool = True

    @model_validator(mode="after")
    def _name(self) -> ScaleTable:
        if self.scale == FREE_REPORT:
            fail(f"expected a lower-case scale name other than {FREE_REPORT!r}, found {self.scale!r}", "scale")
        return self


class FreeReportTable(Table):
    """[blocks.free_report]: the prompt of the free-text box."""

    prompt: Text
    required: bool = False


class BlockTable(Table):
    """[[blocks]]: one block: its movies (and practice movies), scales and free-report prompt."""

    id: Text
    intro: str = ""
    stimuli: Annotated[list[StimulusId], AtLeastOne("stimulus id (a block without trials)"), Distinct()]
    practice: list[StimulusId] = []
    scales: Annotated[list[ScaleTable], ArrayOfTables("scale"), AtLeastOne("[[blocks.scales]] table")]
    free_report: FreeReportTable

    @model_validator(mode="after")
    def _scales(self) -> BlockTable:
        keys = [(s.scale, s.part) for s in self.scales]
        for i, (scale, part) in enumerate(keys):
            if (scale, part) in keys[:i]:
                fail(f"scale {scale!r} with part {part!r} appears twice", "scales", i)
        return self


class WebTable(Table):
    """[web]: the browser session's settings (the lab session ignores them)."""

    participant_param: Annotated[
        str,
        Field(pattern=f"^{QUERY_PARAM}$"),
        Expect("a query parameter name (letters, digits, _; e.g. participant or PROLIFIC_PID)"),
    ] = Field("participant", description="the link's query parameter holding the id (Prolific: PROLIFIC_PID)")
    study_param: Param = Field("", description="recorded with the session (Prolific: STUDY_ID)")
    session_param: Param = Field("", description="recorded with the session (Prolific: SESSION_ID)")
    completion_code: Code = Field("", description="shown on the completion page")
    completion_url: Annotated[
        str, Field(pattern=r"^(https://[^\s\"'<>\\]{1,2000})?$"), Expect("an https:// address without spaces or quotes")
    ] = Field("", description="where the completion page sends the browser ({code}: the code)")
    min_window: Annotated[
        list[Side],
        Field(min_length=2, max_length=2),
        Expect(f"[width, height] in CSS pixels, each {WINDOW_SIDE[0]}..{WINDOW_SIDE[1]}"),
    ] = Field([800, 600], description="a smaller window is asked to grow, else refused")
    fullscreen: bool = Field(False, description="ask for full screen before the session")
    connection_lost: Text = (
        "The connection to the server is lost. Your answers so far are saved; the page keeps trying. Please do not "
        "close it."
    )
    window_too_small: Text = (
        "Your browser window is too small for this study. Please enlarge it (or use a larger screen)."
    )
    browser_refused: Text = (
        "This browser cannot play the study's movies. Please open the link in a current Chrome, Edge, Firefox or "
        "Safari."
    )
    already_completed: Text = "You have already completed this study. Thank you!"
    completion: Text = Field("Your completion code is {code}.", description="the completion page's line with the code")
    fullscreen_text: Text = "The study runs in full screen. Press the button to switch to it."

    @model_validator(mode="after")
    def _links(self) -> WebTable:
        named = [self.participant_param, self.study_param, self.session_param]
        for i, key in enumerate(("participant_param", "study_param", "session_param")):
            if named[i] and named[i] in named[:i]:
                fail(f"the parameter {named[i]!r} is named twice in [web]: each one names one thing", key)
        if "{code}" in self.completion_url and not self.completion_code:
            fail("the address has {code} but [web] has no completion_code", "completion_url")
        if self.completion_code and "{code}" not in self.completion:
            fail(f"expected a text with {{code}} (where the code goes), found {self.completion!r}", "completion")
        return self


class SessionDocument(Table):
    """A session protocol (morphlab session run / serve): what a participant sees and is asked, in which order."""

    session: SessionTable
    display: DisplayTable | None = None
    participant: ParticipantTable
    texts: TextsTable
    blocks: Annotated[list[BlockTable], ArrayOfTables("block"), AtLeastOne("[[blocks]] table")]
    web: WebTable | None = None

    @model_validator(mode="after")
    def _blocks(self) -> SessionDocument:
        ids = [b.id for b in self.blocks]
        for i, bid in enumerate(ids):
            if bid in ids[:i]:
                fail(f"block {bid!r} appears twice", "blocks", i, "id")
        return self
