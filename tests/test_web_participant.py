"""`morphlab session web-participant URL --simulate`: the lab's simulated observer through the real session page in
headless Chromium against a real `session serve` (its own process, a real SQLite database); the database holds
exactly what the observer model gives; hostile links and ids refused in one line with nothing stored; the command
SIGKILLed mid-session and run again; and the served pages photographed at three window sizes and pixel ratios,
their layout checked from the DOM's boxes."""

from __future__ import annotations

import http.server
import json
import os
import re
import signal
import sqlite3
import struct
import subprocess
import sys
import threading
import time

import pytest

from morphlab.cli import main
from morphlab.experiment.protocol import read_protocol
from morphlab.experiment.simulate import SimulatedObserver
from morphlab.experiment.web import participant as wp
from morphlab.experiment.web import vendor
from tests.session_harness import REPO
from tests.stimset import make_set
from tests.web_browser import BrowserParticipant, chromium
from tests.web_harness import DEMO, DEMO_IDS, INFO, ApiParticipant, Server, count, free_port, http_post, stored_answers

pytestmark = pytest.mark.slow  # headless Chromium sessions (not in the quick lane)

pytest.importorskip("playwright.sync_api")
pytest.importorskip("httpx")
if not vendor.DEFAULT_NPM.joinpath("node_modules", "jspsych").is_dir():
    pytest.skip(f"jsPsych not installed in {vendor.DEFAULT_NPM} (run scripts/setup.sh)", allow_module_level=True)

TABLES = ("participants", "sessions", "trials", "events", "answer_history", "responses", "practice_responses")


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    """One server on the demo protocol and a set of its movies (64x48, 6 frames); (url, db)."""
    folder = tmp_path_factory.mktemp("served")
    stimuli = make_set(folder / "set", ids=DEMO_IDS, frames=6)
    server = Server(stimuli, folder / "web.db").start()
    yield server.url, folder / "web.db"
    server.stop()


def _rows(db) -> dict[str, int]:
    return {t: count(db, f"SELECT COUNT(*) FROM {t}") for t in TABLES}


def _one_line(capsys, says: str) -> str:
    err = capsys.readouterr().err
    assert says in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert err.startswith("morphlab session web-participant: "), err
    return err


def _expected(participant: str, seed: int, db) -> tuple[dict, dict]:
    """What the lab's simulated observer (participant, seed) answers on the protocol itself (not the page's
    copy of it): the form's values, and by (seq, scale, part) the ratings and reports, one page after another."""
    protocol = read_protocol(DEMO)
    observer = SimulatedObserver(participant, seed)
    info = observer.info(protocol, {})
    with sqlite3.connect(db) as con:
        trials = con.execute("SELECT seq, block FROM trials JOIN sessions USING (session) WHERE participant = ? "
                             "ORDER BY seq", (participant,)).fetchall()  # fmt: skip
    answers = {}
    for seq, block_id in trials:
        block = protocol.block(block_id)
        answers[(seq, "free_report", "whole")] = ""
        for _, kind, arg in observer.plan(block, {}, ""):
            if kind == "rate":
                row, value = arg
                answers[(seq, block.scales[row].scale, block.scales[row].part)] = value
            elif kind == "text":
                answers[(seq, "free_report", "whole")] = arg
    return info, answers


def test_the_simulated_observer_completes_the_session_in_chromium(served, capsys):
    """The whole demo session through the real page; the database holds what the observer model gives for this
    participant and seed (form, every rating, every report), the session is complete, the summary line says so."""
    url, db = served
    assert main(["session", "web-participant", f"{url}/?participant=P801", "--simulate", "--seed", "3"]) == 0
    out = capsys.readouterr().out
    n = count(db, "SELECT COUNT(*) FROM trials JOIN sessions USING (session) WHERE participant = 'P801'")
    assert n == 8
    assert len(out.splitlines()) == 1
    assert re.fullmatch(rf"web participant P801: session complete, {n} trials answered in \d+\.\d s\n", out)
    info, answers = _expected("P801", 3, db)
    assert stored_answers(db, "P801") == answers
    with sqlite3.connect(db) as con:
        stored_info = json.loads(con.execute("SELECT info FROM participants WHERE participant = 'P801'").fetchone()[0])
        status, runs = con.execute("SELECT status, runs FROM sessions WHERE participant = 'P801'").fetchone()
        agents = {r[0] for r in con.execute("SELECT user_agent FROM trials JOIN sessions USING (session) "
                                             "WHERE participant = 'P801'")}  # fmt: skip
        marks = {r[0] for r in con.execute("SELECT simulated FROM responses WHERE participant = 'P801'")}
        marks |= {r[0] for r in con.execute("SELECT simulated FROM participants WHERE participant = 'P801'")}
    assert stored_info == info and (status, runs) == ("completed", 1)
    assert marks == {"yes"}  # a browser driven by automation is a simulated observer, as in the lab
    assert len(agents) == 1 and "Chrome" in agents.pop()  # every movie shown by the browser, its timing stored


def test_a_completed_participant_is_refused_in_one_line(served, capsys):
    url, db = served
    ApiParticipant(http_post(url), "P802").complete("run-of-P802")
    before = _rows(db)
    assert main(["session", "web-participant", f"{url}/?participant=P802", "--simulate"]) == 2
    _one_line(capsys, "participant 'P802' completed this session already; a completed participant cannot start again")
    assert _rows(db) == before and count(db, "SELECT runs FROM sessions WHERE participant = 'P802'") == 1


PLAIN = {"/": b"<html><body>hello</body></html>", "/api/protocol": b"not json", "/json/": b"<html></html>",
         "/json/api/protocol": b'{"name": "x"}'}  # fmt: skip


class _Plain(http.server.SimpleHTTPRequestHandler):
    """A web server that is not a morphlab session: a page, and api/protocol as plain text or JSON of another
    kind."""

    def do_GET(self):  # noqa: N802  (http.server's name)
        body = PLAIN.get(self.path.split("?")[0])
        self.send_response(404 if body is None else 200)
        self.end_headers()
        self.wfile.write(body or b"")

    def log_message(self, *args):
        pass


@pytest.fixture(scope="module")
def plain():
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), _Plain)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_address[1]}"
    server.shutdown()


LINKS = [
    ("not a link", "expected the http:// or https:// address"),
    ("", "expected the http:// or https:// address"),
    ("ftp://127.0.0.1/", "expected the http:// or https:// address"),
    ("file:///etc/passwd", "expected the http:// or https:// address"),
    ("{tmp}", "expected the http:// or https:// address"),  # a folder
    ("http://[::1", "expected the http:// or https:// address"),
    ("http://127.0.0.1:{closed}/?participant=P07", "cannot reach the server: "),
    ("{plain}/?participant=P07", "not a morphlab session page"),
    ("{plain}/json/?participant=P07", "is not a session protocol"),
    ("{plain}/nothing/?participant=P07", "the server answered 404"),
    ("{url}/movies/loco_walk.mp4?participant=P07", "not a morphlab session page"),
    ("{url}/F\u00fc\u00dfe%20x/?participant=P07", "the server answered 404"),
    ("{url}/?participant=P07%27;%20DROP%20TABLE%20sessions;--", "the page refused: expected a pseudonymous id"),
    ("{url}/?participant=%2541", "the page refused: expected a pseudonymous id"),
]


@pytest.mark.parametrize(("link", "says"), LINKS, ids=[f"link{i}" for i in range(len(LINKS))])
def test_a_bad_link_is_one_line_and_stores_nothing(served, plain, tmp_path, capsys, link, says):
    url, db = served
    before = _rows(db)
    link = link.format(url=url, plain=plain, tmp=tmp_path, closed=free_port())
    assert main(["session", "web-participant", link, "--simulate"]) == 2
    _one_line(capsys, says)
    assert _rows(db) == before


ARGS = [
    (["--participant", "P\u00d6 07"], "--participant: the page refused the form: expected a pseudonymous id"),
    ([], "expected --participant ID or a link with ?participant=ID"),
    (["--participant", "P07", "--link-names", "P08"], "the link names participant 'P08' (participant=), --participant"),
    (["--no-simulate"], "--simulate: expected --simulate"),
]


@pytest.mark.parametrize(("args", "says"), ARGS, ids=[f"args{i}" for i in range(len(ARGS))])
def test_bad_arguments_are_one_line_and_store_nothing(served, capsys, args, says):
    url, db = served
    before = _rows(db)
    link = f"{url}/"
    if "--link-names" in args:
        link += "?participant=" + args[args.index("--link-names") + 1]
        args = args[: args.index("--link-names")]
    simulate = [] if "--no-simulate" in args else ["--simulate"]
    args = [a for a in args if a != "--no-simulate"]
    assert main(["session", "web-participant", link, *simulate, *args]) == 2
    _one_line(capsys, says)
    assert _rows(db) == before


def test_missing_chromium_or_playwright_says_how_to_install(served, capsys, monkeypatch):
    url, _ = served
    with monkeypatch.context() as m:
        m.setattr(wp.shutil, "which", lambda name: None)
        assert main(["session", "web-participant", f"{url}/?participant=P803", "--simulate"]) == 2
        _one_line(capsys, "chromium: not found on PATH; install the system's Chromium (Debian: apt-get install")
    with monkeypatch.context() as m:
        m.setitem(sys.modules, "playwright.sync_api", None)  # import fails as where it is not installed
        assert main(["session", "web-participant", f"{url}/?participant=P803", "--simulate"]) == 2
        _one_line(capsys, "playwright: the Python package is not installed here; install it with: pip install")
    with monkeypatch.context() as m:
        m.delenv("DISPLAY", raising=False)
        m.delenv("WAYLAND_DISPLAY", raising=False)
        assert main(["session", "web-participant", f"{url}/?participant=P803", "--simulate", "--headed"]) == 2
        _one_line(capsys, "Chromium did not start (--headed needs a display: run it under xvfb-run -a)")


@pytest.mark.slow  # two browser sessions and a process start: about 30-50 s on the shared machine
def test_killed_mid_session_the_database_is_consistent_and_a_rerun_completes(served, capsys):
    """SIGKILL of the command (and so of its browser) after two rating pages; the server's database holds whole
    answers only (every trial done has all its answers, no answer of a trial not shown, integrity ok); run again
    with the same participant (now in the link) it resumes at the first trial not done and completes; what was
    stored before the kill stays as it was. The command writes no file of its own."""
    url, db = served
    cmd = [sys.executable, "-m", "morphlab.cli", "session", "web-participant", f"{url}/", "--simulate",
           "--participant", "P804", "--seed", "5"]  # fmt: skip
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    done_sql = "SELECT COUNT(done) FROM trials JOIN sessions USING (session) WHERE participant = 'P804'"
    try:
        end = time.monotonic() + 120
        while time.monotonic() < end and proc.poll() is None:
            if os.path.exists(db) and count(db, done_sql) >= 2:
                break
            time.sleep(0.05)
        assert proc.poll() is None, proc.communicate()
        proc.kill()
        proc.wait(30)
    finally:
        _end_group(proc)
    with sqlite3.connect(db) as con:
        assert con.execute("PRAGMA integrity_check").fetchone() == ("ok",)
        trials = con.execute("SELECT seq, practice, movie_end IS NOT NULL, done IS NOT NULL FROM trials JOIN sessions "
                             "USING (session) WHERE participant = 'P804' ORDER BY seq").fetchall()  # fmt: skip
    before = stored_answers(db, "P804")
    finished = [seq for seq, _, _, done in trials if done]
    assert finished == list(range(1, len(finished) + 1)) and len(finished) >= 2  # in order, none skipped
    for seq, _, shown, done in trials:
        got = {k for k in before if k[0] == seq}
        if done:  # three ratings and the report
            assert {k[1] for k in got} == {"naturalness", "quality", "walk_limp", "free_report"}, seq
        assert shown or not got, seq  # no answer before its movie
    left = len(trials) - len(finished)
    assert main(["session", "web-participant", f"{url}/?participant=P804", "--simulate", "--seed", "5"]) == 0
    assert f"web participant P804: session complete, {left} trials answered in " in capsys.readouterr().out
    after = stored_answers(db, "P804")
    assert {k: v for k, v in after.items() if k[0] in finished} == {k: v for k, v in before.items() if k[0] in finished}
    with sqlite3.connect(db) as con:
        status, runs = con.execute("SELECT status, runs FROM sessions WHERE participant = 'P804'").fetchone()
        undone = con.execute("SELECT COUNT(*) FROM trials JOIN sessions USING (session) WHERE participant = 'P804' "
                             "AND done IS NULL").fetchone()[0]  # fmt: skip
    assert (status, runs, undone) == ("completed", 2, 0)
    assert len(after) == 4 * len(trials)


def _end_group(proc: subprocess.Popen) -> None:
    """The command's browser ends with it; whatever of its process group is left after 10 s is ended."""
    end = time.monotonic() + 10
    while time.monotonic() < end:
        try:
            os.killpg(proc.pid, 0)
        except ProcessLookupError:
            return
        time.sleep(0.1)
    os.killpg(proc.pid, signal.SIGKILL)
    raise AssertionError("the browser outlived the killed command by 10 s")


# --- the served pages, photographed --------------------------------------------------------------------------------

LAYOUT = """() => {
  const vw = window.innerWidth, vh = window.innerHeight;
  const doc = document.documentElement;
  const shown = (el) => {
    const s = getComputedStyle(el), r = el.getBoundingClientRect();
    return s.visibility !== 'hidden' && r.width > 0 && r.height > 0 && !el.closest('[hidden]');
  };
  const own = (el) => Array.from(el.childNodes).filter((n) => n.nodeType === 3 && n.textContent.trim());
  const boxy = ['INPUT', 'SELECT', 'TEXTAREA', 'BUTTON', 'VIDEO'];
  const atoms = Array.from(document.querySelectorAll('body *')).filter((el) => shown(el) && (own(el).length ||
    boxy.includes(el.tagName)));
  const name = (el) => el.tagName.toLowerCase() + (el.id ? '#' + el.id : '') +
    (typeof el.className === 'string' && el.className.trim() ? '.' + el.className.trim().split(/\\s+/).join('.') : '') +
    (own(el).length ? ' "' + el.textContent.trim().slice(0, 25) + '"' : '');
  const box = (r) => ({ l: r.left + scrollX, t: r.top + scrollY, r: r.right + scrollX, b: r.bottom + scrollY });
  const parts = atoms.map((el) => {
    let rect = el.getBoundingClientRect();
    const texts = own(el);
    if (texts.length) {  // the text's own extent: where its glyphs are
      const range = document.createRange();
      range.setStartBefore(texts[0]);
      range.setEndAfter(texts[texts.length - 1]);
      rect = range.getBoundingClientRect();
    }
    return { el, name: name(el), ...box(rect), outer: box(el.getBoundingClientRect()) };
  });
  const outside = parts.filter((p) => p.l < -0.5 || p.r > vw + 0.5 || p.t < -0.5).map((p) => p.name);
  const below = parts.filter((p) => p.b > vh + 0.5).map((p) => p.name);
  const overlaps = [];
  parts.forEach((a, i) => parts.slice(i + 1).forEach((b) => {
    if (a.el.contains(b.el) || b.el.contains(a.el)) return;
    const w = Math.min(a.r, b.r) - Math.max(a.l, b.l), h = Math.min(a.b, b.b) - Math.max(a.t, b.t);
    if (w > 0.5 && h > 0.5) overlaps.push([a.name, b.name]);
  }));
  const clipped = [];
  for (const p of parts) {
    const el = p.el, s = getComputedStyle(el);
    if (p.l < p.outer.l - 1 || p.r > p.outer.r + 1 || p.t < p.outer.t - 1 || p.b > p.outer.b + 1) clipped.push(p.name);
    else if (s.overflow !== 'visible' && el.clientWidth > 0 && !boxy.includes(el.tagName) &&
             (el.scrollWidth > el.clientWidth + 1 || el.scrollHeight > el.clientHeight + 1)) clipped.push(p.name);
    for (let up = el.parentElement; up; up = up.parentElement) {  // an ancestor that cuts it off
      const u = getComputedStyle(up);
      if (u.overflow === 'visible' || up === doc || up === document.body) continue;
      const r = box(up.getBoundingClientRect());
      if (p.l < r.l - 1 || p.r > r.r + 1 || p.t < r.t - 1 || p.b > r.b + 1) clipped.push(p.name + ' in ' + name(up));
    }
  }
  const video = document.querySelector('video');
  const v = video ? video.getBoundingClientRect() : null;
  return { outside, below, overlaps, clipped, scroll: [doc.scrollWidth, doc.scrollHeight], window: [vw, vh],
           video: v ? [v.width, v.height, v.left, v.right] : null, ratio: window.devicePixelRatio };
}"""

WINDOWS = {"1280x800": ((1280, 800), 1.0), "800x600": ((800, 600), 1.0), "1280x800@2x": ((1280, 800), 2.0)}


class _Enough(Exception):
    pass


class Camera(BrowserParticipant):
    """A participant who photographs each kind of page once before answering it (`shots`: name -> (png path,
    layout)), the rating page also with the connection lost, and stops after the first rating page unless it
    resumes near the end."""

    def __init__(self, browser, url: str, folder, window: str):
        self.folder, self.window, self.shots = folder, window, {}
        size, scale = WINDOWS[window]
        super().__init__(browser, url, INFO, viewport=size, scale=scale)

    def shoot(self, name: str) -> None:
        if name in self.shots:
            return
        path = self.folder / f"{self.window}-{name}.png"
        self.page.screenshot(path=path, full_page=True)
        self.shots[name] = (path, self.page.evaluate(LAYOUT))

    def _form(self) -> None:
        self.shoot("form")
        super()._form()

    def _text(self) -> None:
        text = self.page.inner_text(".jspsych-content .ml-text")
        if text.startswith("You will see"):
            self.shoot("instructions")
        super()._text()

    def _screen(self) -> tuple:
        now = super()._screen()
        if now[0] == "movie" and "movie" not in self.shots:
            self.wait_until("document.querySelector('video')?.currentTime > 0.2", "the movie did not play")
            self.shoot("movie")
            self.movie = self.state("state.step.trial")
        return now

    def _rate(self, first_only: bool = False) -> bool:
        self.shoot("rating")
        if "banner" not in self.shots:
            self.page.route("**/api/answer", lambda route: route.abort())  # the server out of reach
            self.page.check('input[name="s0"][value="3"]')
            self.page.wait_for_selector("#ml-banner:not([hidden])", timeout=30_000)
            self.banner = self.page.inner_text("#ml-banner")
            self.shoot("banner")
            self.page.unroute("**/api/answer")
            self.page.wait_for_selector("#ml-banner", state="hidden", timeout=30_000)  # the retry got through
            raise _Enough
        return super()._rate(first_only)


def _png_size(path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", head[16:24])


@pytest.fixture(scope="module")
def photographed(tmp_path_factory):
    """A server on a set of 640x480 movies of 1.5 s, one browser: (url, db, folder for the pictures)."""
    folder = tmp_path_factory.mktemp("pictures")
    stimuli = make_set(folder / "set", ids=DEMO_IDS, frames=90, size=(640, 480))
    server = Server(stimuli, folder / "web.db").start()
    with chromium() as browser:
        yield server.url, folder / "web.db", folder, browser
    server.stop()


@pytest.mark.parametrize("window", list(WINDOWS))
def test_the_served_pages_photographed_are_laid_out_whole(photographed, window):
    """The participant form, the instructions, a movie, a rating page (three scales, the report box), the
    connection-lost banner over it and the completion page, at 1280x800, 800x600 and 1280x800 at device pixel
    ratio 2: no text or control outside the window's width or under another, no text cut off by its box, the
    movie at its size in CSS pixels (the protocol's movie_size native), nothing below the window's bottom at
    1280x800; each picture the window's size times the pixel ratio."""
    url, db, folder, browser = photographed
    k = list(WINDOWS).index(window)
    first = Camera(browser, f"{url}/?participant=P9{k}0", folder, window)
    with pytest.raises(_Enough):
        first.run()
    first.close()
    nearly = ApiParticipant(http_post(url), f"P9{k}1")
    trial = nearly.complete(f"run-of-P9{k}1", stop_after=7)["trial"]
    nearly.movie(trial, f"showing-P9{k}1-last")  # the last movie shown: the browser resumes at its rating page
    last = Camera(browser, f"{url}/?participant=P9{k}1", folder, window)
    last.shots["banner"] = None  # no banner this time
    end = last.run()
    last.shoot("completion")
    last.close()
    assert "The session is complete" in end
    shots = {**first.shots, **{n: s for n, s in last.shots.items() if n == "completion"}}
    assert set(shots) == {"form", "instructions", "movie", "rating", "banner", "completion"}
    (width, height), scale = WINDOWS[window]
    for name, (path, layout) in shots.items():
        where = f"{window} {name}"
        assert layout["ratio"] == scale and layout["window"] == [width, height], where
        assert layout["outside"] == [] and layout["overlaps"] == [] and layout["clipped"] == [], (where, layout)
        assert layout["scroll"][0] <= width, (where, layout["scroll"])  # no sideways scrolling
        if height >= 800:
            assert layout["below"] == [], (where, layout["below"])
        shot_w, shot_h = _png_size(path)
        assert shot_w == width * scale and shot_h == max(height, layout["scroll"][1]) * scale, where
    video_w, video_h, left, right = shots["movie"][1]["video"]
    assert (video_w, video_h) == (first.movie["width"], first.movie["height"]) == (640, 480)
    assert abs(left - (width - right)) <= 1  # centred
    assert first.banner == read_protocol(DEMO).web.connection_lost
