"""A participant in headless Chromium (Playwright with the Debian chromium, ../shared/SETUP.md): opens the link, fills
in the form, reads every text, watches the movies and answers the rating pages of the real page, noting what it
gave; every request the page makes is checked to go to the server."""

from __future__ import annotations

import contextlib
import shutil
import time

import pytest

from tests.web_harness import TEXTS, value

CHROMIUM = "/usr/bin/chromium"


def chromium():
    """A context manager giving a launched headless Chromium; skips when Playwright or chromium is missing."""
    playwright = pytest.importorskip("playwright.sync_api")
    if shutil.which(CHROMIUM) is None:
        pytest.skip(f"{CHROMIUM} not installed (scripts/setup.sh installs chromium)")

    class Launched:
        def __enter__(self):
            self.manager = playwright.sync_playwright().start()
            self.browser = self.manager.chromium.launch(executable_path=CHROMIUM)
            return self.browser

        def __exit__(self, *exc):
            self.browser.close()
            self.manager.stop()

    return Launched()


def playwright_errors() -> type[Exception]:
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    return PlaywrightTimeout


class BrowserParticipant:
    """One participant on the page at `url`; `given`: the answers it gave by (seq, scale, part)."""

    def __init__(self, browser, url: str, info: dict, timeout_s: float = 120):
        self.browser, self.url, self.info, self.timeout_s = browser, url, info, timeout_s
        self.origin = url.split("/?")[0]
        self.given: dict[tuple[int, str, str], object] = {}
        self.requests: list[str] = []  # every URL the page asked for
        self.foreign: list[str] = []  # requests to anywhere but the server (blob: and data: are the page's own)
        self.errors: list[str] = []  # script errors on the page
        self.xss = None
        self.page = None
        self.open()

    def open(self) -> None:
        self.page = self.browser.new_page(viewport={"width": 1280, "height": 900})
        self.page.on("request", self._request)
        self.page.on("pageerror", lambda exc: self.errors.append(str(exc)))
        self.page.goto(self.url)

    def _request(self, request) -> None:
        url = request.url
        self.requests.append(url)
        if not (url.startswith(self.origin + "/") or url.startswith(("blob:", "data:"))):
            self.foreign.append(url)

    def reopen(self) -> None:
        """Close the tab and open the link again."""
        self._check_xss()
        self.page.close()
        self.open()

    def _check_xss(self) -> None:
        found = self.page.evaluate("window.__xss ?? null")
        self.xss = self.xss if found is None else found

    def state(self, expression: str):
        return self.page.evaluate(f"window.morphlab ? (({{state, config}}) => ({expression}))(window.morphlab) : null")

    def run(self, stop_after: int | None = None) -> str:
        """Answer every page until the end (its text returned) or, with `stop_after`, until that many rating pages
        were sent and the next one's first scale is answered (then it returns "")."""
        rated, end = 0, time.monotonic() + self.timeout_s
        page = self.page
        while time.monotonic() < end:
            if page.query_selector(".ml-error"):
                raise AssertionError(f"the page refused: {page.inner_text('.ml-error')}")
            if page.query_selector(".ml-form"):
                self._form()
            elif page.query_selector(".ml-rating"):
                if stop_after is not None and rated >= stop_after:
                    self._first_scale()
                    return ""
                self._rate()
                rated += 1
            elif self.state("state.finished") and page.query_selector(".ml-text"):
                self._check_xss()
                return page.inner_text(".ml-text")
            elif page.query_selector(".jspsych-content .ml-text") and not page.query_selector("video"):
                text = page.query_selector(".jspsych-content .ml-text")
                page.keyboard.press(" ")
                with contextlib.suppress(playwright_errors()):  # a key pressed before the page listened: again
                    text.wait_for_element_state("hidden", timeout=3_000)
            else:
                time.sleep(0.05)
        raise AssertionError("the session did not end in time")

    def _form(self) -> None:
        fields = self.state("config.fields")
        for i, f in enumerate(fields):
            if f["kind"] == "choice":
                self.page.select_option(f'select[name="f{i}"]', index=f["choices"].index(self.info[f["name"]]) + 1)
            else:
                self.page.fill(f'input[name="f{i}"]', self.info[f["name"]])
        self.page.click("#jspsych-survey-html-form-next")
        self.page.wait_for_selector(".ml-form", state="detached", timeout=10_000)

    def _trial(self) -> tuple[dict, list[dict]]:
        trial = self.state("state.step.trial")
        return trial, self.state(f"config.blocks[{trial['block']!r}].scales")

    def _click(self, trial: dict, i: int, scale: dict) -> None:
        """Answer scale i: with a click, or on the second showing with the lab's keys (a digit answers the
        current scale, the one after the last answered)."""
        given = value("P", trial["seq"], scale["scale"])
        with self.page.expect_response(lambda r: r.url.endswith("/api/answer") and r.ok):
            if trial["seq"] == 2:
                self.page.keyboard.press(str(given))
            else:
                self.page.check(f'input[name="s{i}"][value="{given}"]')

    def _first_scale(self) -> None:
        trial, scales = self._trial()
        self._click(trial, 0, scales[0])

    def _rate(self) -> None:
        trial, scales = self._trial()
        for i, scale in enumerate(scales):
            if not self.page.query_selector(f'input[name="s{i}"]:checked'):
                self._click(trial, i, scale)
            checked = self.page.query_selector(f'input[name="s{i}"]:checked').get_attribute("value")
            self.given[(trial["seq"], scale["scale"], scale["part"])] = int(checked)
        area = self.page.query_selector("textarea")
        if area.input_value() == "":  # not prefilled from a stored report
            area.fill(TEXTS[trial["seq"] % len(TEXTS)])
        self.given[(trial["seq"], "free_report", "whole")] = area.input_value()
        with self.page.expect_response(lambda r: r.url.endswith("/api/done") and r.ok, timeout=10_000):
            self.page.click("#jspsych-survey-html-form-next")
