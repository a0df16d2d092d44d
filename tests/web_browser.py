"""Browser participants of the tests: `experiment.web.participant` (the real page in headless Chromium through
Playwright, the Debian chromium) with answers the tests know in advance (`FixedAnswers`), and a launch that skips
where Playwright or chromium is missing."""

from __future__ import annotations

import contextlib
import shutil

import pytest

from morphlab.experiment.web.participant import PageParticipant, launch
from tests.web_harness import TEXTS, value


def chromium():
    """A context manager giving a launched headless Chromium; skips when Playwright or chromium is missing."""
    pytest.importorskip("playwright.sync_api")
    if shutil.which("chromium") is None:
        pytest.skip("chromium not installed (scripts/setup.sh installs it)")
    return launch()


class FixedAnswers:
    """The answers `tests.web_harness.value` and `TEXTS` give (rating ``value("P", seq, scale)``, report
    ``TEXTS[seq % 4]`` unless one is in the box), every scale clicked except on the second showing, which is
    answered with the lab's digit keys; no pauses."""

    read_s = 0.0

    def __init__(self, info: dict[str, str]):
        self.info = info

    def form(self, fields: list[dict]) -> dict[str, str]:
        return self.info

    def rating(self, trial: dict, scales: list[dict], values: dict[int, int], text: str) -> list:
        how = "key" if trial["seq"] == 2 else "rate"
        actions = [
            (0.0, how, (i, value("P", trial["seq"], s["scale"]))) for i, s in enumerate(scales) if i not in values
        ]
        if text == "":  # not put back from a stored report
            actions.append((0.0, "text", TEXTS[trial["seq"] % len(TEXTS)]))
        return [*actions, (0.0, "continue", None)]


class BrowserParticipant(PageParticipant):
    """A participant with `FixedAnswers` on the page at `url`, opened at once; `xss` holds ``window.__xss`` if a
    report's markup ever ran."""

    def __init__(self, browser, url: str, info: dict, **options):
        super().__init__(browser, url, FixedAnswers(info), **options)
        self.xss = None
        self.open()

    def check_xss(self) -> None:
        with contextlib.suppress(Exception):  # a page navigating away has no window to ask
            found = self.page.evaluate("window.__xss ?? null")
            self.xss = self.xss if found is None else found

    def reopen(self) -> None:
        self.check_xss()
        super().reopen()

    def run(self, stop_after: int | None = None) -> str:
        """The end page's text, or "" where `stop_after` stopped it."""
        outcome = super().run(stop_after)
        self.check_xss()
        return "" if outcome is None else outcome.end
