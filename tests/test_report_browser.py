"""The HTML report in a real headless browser (Debian chromium via Playwright): loads without console
errors or network requests, and shows every table and figure; simulated data carry the label."""

import re
from pathlib import Path

import pytest

from morphlab.analysis import responses as rsp
from morphlab.analysis.run import analyze
from morphlab.analysis.simulate import simulate_study, write_study
from morphlab.resources import protocol_file

pytestmark = pytest.mark.slow  # reports rendered in Chromium (not in the quick lane)

PAPER_PLAN = protocol_file("paper_analysis.toml")

CHROMIUM = Path("/usr/bin/chromium")
ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
N_ANOVAS = 8
# figures: one per ANOVA, free-report shares, ratings vs metrics
N_FIGURES = N_ANOVAS + 2
# tables: ANOVA + cell means per analysis, post hoc, free-report shares, by method, kappa, metrics, power
N_TABLES = 2 * N_ANOVAS + 1 + 3 + 1 + 1


@pytest.fixture(scope="module")
def reports(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    paths = write_study(simulate_study(seed=5), out / "data")
    simulated = analyze(
        PAPER_PLAN, paths["responses"], out / "sim", coding=paths["coding"], metrics=paths["metrics"], power_sims=500
    )
    real = rsp.read_responses(paths["responses"]).drop(columns="simulated")
    rsp.write_responses(real, out / "real.csv")
    plain = analyze(PAPER_PLAN, out / "real.csv", out / "plain")
    return simulated, plain


@pytest.fixture(scope="module")
def browser():
    if not CHROMIUM.exists():
        pytest.skip(f"{CHROMIUM} not found: install Debian's chromium (apt-get install chromium) for the browser test")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=str(CHROMIUM), args=ARGS)
        yield b
        b.close()


def _load(browser, path: Path):
    page = browser.new_page()
    problems, requests = [], []
    page.on("console", lambda m: problems.append(f"{m.type}: {m.text}") if m.type in ("error", "warning") else None)
    page.on("pageerror", lambda e: problems.append(f"pageerror: {e}"))
    page.on("request", lambda r: requests.append(r.url))
    page.goto(path.resolve().as_uri())
    page.wait_for_load_state("load")
    return page, problems, requests


def test_report_is_self_contained(reports):
    text = reports[0].read_text(encoding="utf-8")
    assert not re.search(r"""(src|href)=["'](?!data:|#)""", text)  # nothing but data: URIs
    assert "<script" not in text


def test_simulated_report_shows_every_table_and_figure(reports, browser):
    page, problems, requests = _load(browser, reports[0])
    assert problems == []
    assert [u for u in requests if not u.startswith(("file:", "data:"))] == []
    images = page.evaluate(
        "Array.from(document.images).map(i => [i.alt, i.complete, i.naturalWidth, i.getBoundingClientRect().width])"
    )
    assert len(images) == N_FIGURES
    for alt, complete, natural, shown in images:
        assert complete and natural > 0 and shown > 0, alt
    tables = page.evaluate(
        "Array.from(document.querySelectorAll('table')).map(t => [t.id, "
        "t.tBodies[0].rows.length, t.tHead.rows[0].cells.length, t.getBoundingClientRect().height])"
    )
    assert len(tables) == N_TABLES
    for table_id, rows, cols, height in tables:
        assert rows > 0 and cols > 0 and height > 0, table_id
    ids = {t[0] for t in tables}
    assert {
        "table-posthoc-kata_naturalness_continuous_vs_others",
        "table-free-shares",
        "table-free-kappa",
        "table-metrics",
        "table-power",
    } <= ids
    banner = page.locator("#simulated-banner")
    assert banner.is_visible() and "SIMULATED DATA" in banner.inner_text()
    body = page.inner_text("body")
    assert "F(4, 68) = " in body and "F(6, 102) = " in body and "Sphericity" in body
    page.close()


def test_report_of_real_data_has_no_simulated_label(reports, browser):
    page, problems, _ = _load(browser, reports[1])
    assert problems == []
    assert page.locator("#simulated-banner").count() == 0 and "SIMULATED" not in page.inner_text("body")
    # without coding, metrics and power: ANOVA tables, post hoc, free-report shares and counts
    assert page.locator("table").count() == 2 * N_ANOVAS + 1 + 2
    assert page.evaluate("Array.from(document.images).every(i => i.naturalWidth > 0)")
    page.close()
