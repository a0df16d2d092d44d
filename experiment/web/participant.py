"""A scripted participant in a real browser: the served session page driven in Chromium through Playwright.

`PageParticipant` opens a session link in a Chromium page and answers every page the way a participant does: the
participant form (typed and chosen), the text screens (the advance key), the movies (watched to their end), the
rating pages (clicks on the scales or the lab's digit keys, typing in the report box, Continue) until the
completion page. What to answer comes from an answer source (`Answers`): `ObserverAnswers` is the lab's simulated
observer (`experiment.simulate.SimulatedObserver`, its response model and its pace) on the protocol the page
serves. `simulate` is ``morphlab session web-participant URL --simulate``.

The page is read through its DOM and ``window.morphlab`` (``{state, config}``, which session.js publishes for
scripted participants): ``state.step.trial`` names the showing of a rating page, ``state.finished`` and
``state.end`` the end. Every request the page makes is noted (`requests`), those to another host apart
(`foreign`), and its script errors (`errors`).

Chromium is the system's (``chromium`` on PATH; Debian's package, which scripts/setup.sh installs), driven
through the Python package playwright (pip) with ``executable_path``: Playwright's own browser download is not
needed.
"""

from __future__ import annotations

import contextlib
import json
import shutil
import time
import urllib.error
import urllib.parse
import urllib.request
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal, overload
from typing import Protocol as Interface

from morphlab.errors import InputError
from morphlab.experiment.protocol import Block, Field, FreeReport, Scale
from morphlab.experiment.simulate import Action, SimulatedObserver

if TYPE_CHECKING:  # playwright is imported where a browser is launched: the module loads without it
    from playwright.sync_api import Browser, BrowserContext, ElementHandle, Page, Request

ADVANCE_KEYS = {"space": " ", "return": "Enter", "enter": "Enter"}  # PsychoPy key names -> the browser's
PROBE_TIMEOUT_S = 10
VIEWPORT = (1280, 900)


class Answers(Interface):
    """What a scripted participant answers. ``read_s``: seconds before leaving a text screen."""

    read_s: float

    def form(self, fields: list[dict]) -> dict[str, str]:
        """The participant form's values by field name (the page's ``config.fields``)."""

    def rating(self, trial: dict, scales: list[dict], values: dict[int, int], text: str) -> Sequence[Action]:
        """Timed actions for one rating page: ``rate``/``key`` (scale row, value) by a click or the digit key,
        ``text`` (the report typed), ``continue``. `values`: rows answered already (a resumed page), `text`: the
        report in the box."""


@dataclass(frozen=True)
class PageFields:
    """The participant fields a served page names: what `SimulatedObserver.info` reads of a protocol."""

    fields: tuple[Field, ...]


class ObserverAnswers:
    """The lab's simulated observer answering the page's protocol (its ``config``: fields and blocks).

    Parameters
    ----------
    participant : str
    seed : int
        As for ``session run --simulate``: the same participant and seed draw the same observer.
    config : dict
        The page's ``api/protocol``.
    """

    def __init__(self, participant: str, seed: int, config: dict):
        self.observer = SimulatedObserver(participant, seed)
        self.read_s = self.observer.read_s
        fields = tuple(
            Field(name=f["name"], label=f["label"], kind=f["kind"], choices=tuple(f["choices"]), low=f["min"],
                  high=f["max"], required=f["required"])
            for f in config["fields"]
        )  # fmt: skip
        self.protocol = PageFields(fields)
        self.blocks = {
            name: Block(
                id=name,
                intro="",
                stimuli=(),
                scales=tuple(Scale(scale=s["scale"], part=s["part"], question=s["question"], low=s["low"],
                                   high=s["high"], required=s["required"]) for s in b["scales"]),
                free_report=FreeReport(prompt=b["free_report"]["prompt"], required=b["free_report"]["required"]),
            )
            for name, b in config["blocks"].items()
        }  # fmt: skip

    def form(self, fields: list[dict]) -> dict[str, str]:
        return self.observer.info(self.protocol, {})

    def rating(self, trial: dict, scales: list[dict], values: dict[int, int], text: str) -> Sequence[Action]:
        return self.observer.plan(self.blocks[trial["block"]], values, text)


@dataclass(frozen=True)
class Outcome:
    """One run of a scripted participant: who, rating pages sent in this run, seconds, the end page's text."""

    participant: str
    rated: int
    seconds: float
    end: str

    def summary(self) -> str:
        done = f"session complete, {self.rated} trials answered in {self.seconds:.1f} s"
        return f"web participant {self.participant}: {done}"


def probe(url: str) -> dict:
    """Check that `url` is a morphlab session page and read its protocol (``api/protocol`` beside the page).

    Raises
    ------
    InputError
        For an address that is not http(s), a server that cannot be reached or answers with an error, a page that
        is not a morphlab session's.
    """
    try:
        parts = urllib.parse.urlsplit(url)
        ok = parts.scheme in ("http", "https") and bool(parts.hostname)
    except ValueError:  # e.g. an unclosed [ of an IPv6 address
        ok = False
    if not ok:
        raise InputError(url, None, "expected the http:// or https:// address of a morphlab session page, e.g. "
                         "http://127.0.0.1:8000/?participant=P07")  # fmt: skip
    page_url = urllib.parse.quote(url, safe=":/?#[]@!$&'()*+,;=%")  # spaces and non-ASCII escaped, as a browser does
    config_url = urllib.parse.urljoin(page_url, "api/protocol")
    for address, what in ((page_url, "page"), (config_url, "protocol")):
        try:
            with urllib.request.urlopen(address, timeout=PROBE_TIMEOUT_S) as response:
                body = response.read(4 * 1024 * 1024)
        except urllib.error.HTTPError as exc:
            if what == "page":
                raise InputError(url, None, f"the server answered {exc.code} {exc.reason} for the page") from None
            raise InputError(url, None, f"not a morphlab session page ({config_url} answered {exc.code})") from None
        except (urllib.error.URLError, OSError, ValueError) as exc:
            reason = getattr(exc, "reason", None) or exc
            reason = getattr(reason, "strerror", None) or reason
            raise InputError(url, None, f"cannot reach the server: {reason}") from None
    try:
        config = json.loads(body)
    except (ValueError, UnicodeDecodeError):
        config = None
    if not (isinstance(config, dict) and {"blocks", "fields", "participant_param", "texts"} <= config.keys()):
        raise InputError(url, None, f"not a morphlab session page ({config_url} is not a session protocol)")
    return config


def chromium_executable() -> str:
    """The system's Chromium (``chromium`` on PATH).

    Raises
    ------
    InputError
        When there is none, saying how to install it.
    """
    found = shutil.which("chromium")
    if found is None:
        raise InputError("chromium", None, "not found on PATH; install the system's Chromium (Debian: apt-get install "
                         "chromium; scripts/setup.sh installs it)")  # fmt: skip
    return found


@contextlib.contextmanager
def launch(headed: bool = False) -> Iterator[Browser]:
    """A launched Chromium (Playwright's Browser), closed at the end.

    Raises
    ------
    InputError
        When the playwright package or Chromium is missing (saying how to install them), or Chromium cannot start
        (e.g. headed without a display).
    """
    try:
        from playwright.sync_api import Error as PlaywrightError
        from playwright.sync_api import sync_playwright
    except ImportError:
        raise InputError(
            "playwright",
            None,
            "the Python package is not installed here; install it with: pip "
            "install 'playwright>=1.40' (the system's Chromium is used: no browser download)",
        ) from None
    executable = chromium_executable()
    with sync_playwright() as driver:
        try:
            browser = driver.chromium.launch(executable_path=executable, headless=not headed)
        except PlaywrightError as exc:
            hint = " (--headed needs a display: run it under xvfb-run -a)" if headed else ""
            raise InputError(executable, None, f"Chromium did not start{hint}: {_first_line(exc)}") from None
        try:
            yield browser
        finally:
            browser.close()


def _first_line(exc: Exception) -> str:
    return (str(exc).strip().splitlines() or [type(exc).__name__])[0]


class PageParticipant:
    """One participant on the session page at `url`, answering by `answers`.

    Parameters
    ----------
    browser
        A Playwright Browser (`launch`).
    url : str
        The session link.
    answers : Answers
    participant : str, optional
        Typed into the form where the page asks for the id (a link without one).
    viewport : (int, int)
        The window's CSS size; `scale` its device pixel ratio.
    patience_s : float
        Seconds the page may show the same thing (a movie playing, the server away) before the run gives up.

    Attributes
    ----------
    given : dict
        Every answer on the rating pages sent, by (seq, scale, part): the value, or the report's text.
    requests, foreign, errors : list of str
        Every URL the page asked for, those to anywhere but the page's server (``blob:`` and ``data:`` are the
        page's own), the page's script errors.
    """

    def __init__(self, browser: Browser, url: str, answers: Answers, participant: str | None = None, *,
                 viewport: tuple[int, int] = VIEWPORT, scale: float = 1.0, patience_s: float = 60):  # fmt: skip
        self.browser, self.url, self.answers, self.participant = browser, url, answers, participant
        self.viewport, self.scale, self.patience_s = viewport, scale, patience_s
        parts = urllib.parse.urlsplit(url)
        self.origin = f"{parts.scheme}://{parts.netloc}"
        self.given: dict[tuple[int, str, str], object] = {}
        self.requests: list[str] = []
        self.foreign: list[str] = []
        self.errors: list[str] = []
        self.context: BrowserContext | None = None
        self._page: Page | None = None

    @property
    def page(self) -> Page:
        """The open window's page (`open`)."""
        if self._page is None:
            raise RuntimeError("the participant's window is not open: call open() first")
        return self._page

    # --- the tab ---------------------------------------------------------------------------------------------------
    def open(self) -> PageParticipant:
        """Open the link in a new window (a browser context of its own: nothing kept from another)."""
        from playwright.sync_api import Error as PlaywrightError

        width, height = self.viewport
        self.context = self.browser.new_context(viewport={"width": width, "height": height},
                                                device_scale_factor=self.scale)  # fmt: skip
        self._page = self.context.new_page()
        self.page.on("request", self._request)
        self.page.on("pageerror", lambda exc: self.errors.append(str(exc)))
        try:
            self.page.goto(self.url, timeout=self.patience_s * 1000)
        except PlaywrightError as exc:
            raise InputError(self.url, None, f"the page did not open: {_first_line(exc)}") from None
        self.wait_until(
            "window.morphlab !== undefined", "not a morphlab session page (its session script did not start)"
        )
        return self

    def wait_until(self, expression: str, why: str) -> None:
        """Poll `expression` on the page until it is true; InputError saying `why` after `patience_s`. (From here:
        Playwright's own waiting evaluates in the page, which the session's Content-Security-Policy forbids.)"""
        end = time.monotonic() + self.patience_s
        while not self.page.evaluate(expression):
            if time.monotonic() > end:
                raise InputError(self.url, None, why)
            time.sleep(0.05)

    def close(self) -> None:
        if self.context is not None:
            self.context.close()
            self.context, self._page = None, None

    def reopen(self) -> None:
        """Close the window and open the link again (a participant coming back)."""
        self.close()
        self.open()

    def _request(self, request: Request) -> None:
        url = request.url
        self.requests.append(url)
        if not (url.startswith(self.origin + "/") or url.startswith(("blob:", "data:"))):
            self.foreign.append(url)

    def state(self, expression: str) -> Any:
        """`expression` over the page's ``{state, config}`` (None before the page published them)."""
        return self.page.evaluate(f"window.morphlab ? (({{state, config}}) => ({expression}))(window.morphlab) : null")

    # --- answering -------------------------------------------------------------------------------------------------
    @overload
    def run(self, stop_after: None = None) -> Outcome: ...
    @overload
    def run(self, stop_after: int) -> Outcome | None: ...

    def run(self, stop_after: int | None = None) -> Outcome | None:
        """Answer every page to the completion page.

        With `stop_after`, stop once that many rating pages were sent and the next one's first answer is stored
        (None returned): the window stays as it is, for a test to close or reopen.

        Raises
        ------
        InputError
            When the page refuses (its message), the participant completed the session already, the form is
            refused (its problems), or the page shows the same thing for `patience_s`.
        """
        if self._page is None:
            self.open()
        page, rated, began = self.page, 0, time.monotonic()
        seen, since = None, time.monotonic()
        while True:
            now = self._screen()
            if now != seen:
                seen, since = now, time.monotonic()
            elif time.monotonic() - since > self.patience_s:
                raise InputError(self.url, None, f"the page did not go on for {self.patience_s:g} s ({self._why()})")
            kind = now[0]
            if kind == "error":
                raise InputError(self.url, None, f"the page refused: {' '.join(page.inner_text('.ml-error').split())}")
            if kind == "small":  # this window keeps its size
                width, height = self.viewport
                raise InputError(self.url, None, f"the page finds the window ({width}x{height}) too small")
            if kind == "end":
                end = self.state("state.end")
                who = self.state("state.participant") or self.participant
                if end.get("state") == "completed":
                    raise InputError(self.url, None, f"participant {who!r} completed this session already; a "
                                     "completed participant cannot start again")  # fmt: skip
                return Outcome(str(who), rated, time.monotonic() - began, page.inner_text(".ml-text").strip())
            if kind == "form":
                self._form()
            elif kind == "fullscreen":
                page.click("#jspsych-fullscreen-btn")
            elif kind == "text":
                self._text()
            elif kind == "rating":
                if stop_after is not None and rated >= stop_after:
                    self._rate(first_only=True)
                    return None
                if self._rate():
                    rated += 1
            else:
                time.sleep(0.05)

    def _screen(self) -> list[Any]:
        """What the page shows now: (kind, something that changes with each page)."""
        return self.page.evaluate(
            """() => {
              const m = window.morphlab, q = (s) => document.querySelector(s);
              const step = m && m.state.step && m.state.step.trial ? m.state.step.trial.seq : null;
              if (q('.ml-error')) return ['error', null];
              if (m && m.state.finished && q('.ml-text')) return ['end', null];
              if (q('.ml-form')) return ['form', q('.ml-problems') ? q('.ml-problems').innerText : ''];
              if (q('.ml-rating')) return ['rating', step, m.state.problem];
              if (q('#jspsych-fullscreen-btn')) return ['fullscreen', null];
              if (q('#browser-check-min-width')) return ['small', null];
              if (q('video')) return ['movie', step];
              const text = q('.jspsych-content .ml-text');
              if (text) return ['text', text.innerText];
              return ['wait', step];
            }"""
        )

    def _why(self) -> str:
        banner = self.page.query_selector("#ml-banner:not([hidden])")
        if banner:
            return f"it says: {' '.join(banner.inner_text().split())}"
        return "still at " + str(self._screen()[0])

    def _form(self) -> None:
        problems = self.page.query_selector(".ml-problems")
        if problems:
            source = "--participant" if self.page.query_selector('input[name="participant"]') else self.url
            said = "; ".join(problems.inner_text().splitlines())
            raise InputError(source, None, f"the page refused the form: {said}")
        fields = self.state("config.fields")
        if self.page.query_selector('input[name="participant"]'):
            if self.participant is None:
                raise InputError(self.url, None, "the link names no participant and the page asks for one: give "
                                 "--participant ID")  # fmt: skip
            self.page.fill('input[name="participant"]', self.participant)
        values = self.answers.form(fields)
        for i, f in enumerate(fields):
            if f["kind"] == "choice":
                self.page.select_option(f'select[name="f{i}"]', index=f["choices"].index(values[f["name"]]) + 1)
            else:
                self.page.fill(f'input[name="f{i}"]', str(values[f["name"]]))
        form = self._element(".ml-form")
        self.page.click("#jspsych-survey-html-form-next")
        form.wait_for_element_state("hidden", timeout=self.patience_s * 1000)  # replaced by the next page

    def _text(self) -> None:
        from playwright.sync_api import TimeoutError as PlaywrightTimeout

        text = self._element(".jspsych-content .ml-text")
        time.sleep(self.answers.read_s)
        key = self.state("config.texts.advance_key")
        self.page.keyboard.press(ADVANCE_KEYS.get(key.lower(), key))
        with contextlib.suppress(PlaywrightTimeout):  # a key pressed before the page listened: pressed again
            text.wait_for_element_state("hidden", timeout=3_000)

    def _rate(self, first_only: bool = False) -> bool:
        """Answer the rating page by the answer source's plan; True when the page was sent and taken."""
        page, shown = self.page, time.monotonic()
        trial = self.state("state.step.trial")
        scales = self.state(f"config.blocks[{json.dumps(trial['block'])}].scales")
        checked = {i: value for i in range(len(scales)) if (value := self._checked(i)) is not None}
        area = self._element("textarea")
        for action in self.answers.rating(trial, scales, checked, area.input_value()):
            time.sleep(max(0.0, shown + action[0] - time.monotonic()))
            match action:
                case (_, "rate" | "key" as kind, arg):
                    self._answer(kind, *arg)
                    if first_only:
                        return False
                case (_, "text", report):
                    area.fill(str(report))
        for i, s in enumerate(scales):
            if (value := self._checked(i)) is not None:
                self.given[(trial["seq"], s["scale"], s["part"])] = value
        self.given[(trial["seq"], "free_report", "whole")] = area.input_value()
        form = self._element(".ml-rating")
        with page.expect_response(lambda r: r.url.endswith("/api/done"), timeout=self.patience_s * 1000) as done:
            page.click("#jspsych-survey-html-form-next")
        form.wait_for_element_state("hidden", timeout=self.patience_s * 1000)  # the next page, or this one again
        return done.value.ok

    def _element(self, selector: str) -> ElementHandle:
        """The element at `selector` of the page shown now (`_screen` saw it)."""
        found = self.page.query_selector(selector)
        if found is None:  # the page went on between looking and answering
            raise InputError(self.url, None, f"the page changed while it was answered (no {selector} any more)")
        return found

    def _checked(self, row: int) -> int | None:
        """The value checked on scale `row` of the rating page, None while none is."""
        found = self.page.query_selector(f'input[name="s{row}"]:checked')
        value = found.get_attribute("value") if found else None
        return None if value is None else int(value)

    def _answer(self, kind: Literal["rate", "key"], row: int, value: int) -> None:
        """One scale answered by a click, or by the digit key (the marked scale moved to `row` with Up/Down);
        returns once the server stored it."""
        page = self.page
        with page.expect_response(lambda r: r.url.endswith("/api/answer") and r.ok, timeout=self.patience_s * 1000):
            if kind == "key":
                sets = page.query_selector_all(".ml-scale")
                current = next(i for i, s in enumerate(sets) if "ml-current" in (s.get_attribute("class") or ""))
                for _ in range(abs(row - current)):
                    page.keyboard.press("ArrowDown" if row > current else "ArrowUp")
                page.keyboard.press(str(value))
            else:
                page.check(f'input[name="s{row}"][value="{value}"]')


def simulate(url: str, participant: str | None = None, seed: int = 0, headed: bool = False) -> Outcome:
    """``morphlab session web-participant URL --simulate``: the lab's simulated observer through the whole session
    at `url` in Chromium, to the completion page.

    The participant is the link's (the protocol's ``[web] participant_param``) or `participant`, typed into the
    form where the link names none; the observer is drawn from the participant id and `seed`.

    Raises
    ------
    InputError
        For a URL that cannot be reached or is not a morphlab session page, a participant given twice
        differently or not at all, a participant who completed the session, a page that refuses, Playwright or
        Chromium missing.
    """
    config = probe(url)
    param = config["participant_param"]
    linked = urllib.parse.parse_qs(urllib.parse.urlsplit(url).query).get(param)
    if linked and participant is not None and linked[0] != participant:
        raise InputError("--participant", None, f"the link names participant {linked[0]!r} ({param}=), --participant "
                         f"{participant!r}: give one of them")  # fmt: skip
    who = linked[0] if linked else participant
    if who is None:
        raise InputError("--participant", None, f"expected --participant ID or a link with ?{param}=ID")
    with launch(headed) as browser:
        driver = PageParticipant(browser, url, ObserverAnswers(who, seed, config), who)
        try:
            return driver.run()
        finally:
            driver.close()
