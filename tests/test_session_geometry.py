"""Display geometry: sizes in degrees of visual angle against PsychoPy's own conversion and a hand calculation,
Monitor Center profiles, the refusals of sizes a window cannot show (before any window, nothing stored), and real
sessions and rating pages under Xvfb: the stored environment, the movie's width on a screenshot, the page's
letter heights at 1280x1024 and 1680x1050."""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import shutil
import sqlite3
import subprocess
import sys
import time
from dataclasses import replace
from itertools import combinations
from pathlib import Path

import numpy as np
import pytest
from PIL import Image, ImageGrab

from morphlab.errors import InputError
from morphlab.experiment import geometry
from morphlab.experiment.protocol import read_protocol
from morphlab.experiment.screens.layout import DESIGN_WIDTH, MARGIN, QUESTION, TALLEST, layout, needed_px
from tests.session_harness import REPO, Events, session_command, xdisplay  # noqa: F401  (a fixture)
from tests.stimset import make_set

pytestmark = pytest.mark.slow  # sessions in PsychoPy windows (not in the quick lane)

DEMO = REPO / "protocols" / "session_demo.toml"
PAPER = REPO / "protocols" / "session_paper.toml"
SHOTS = Path("/tmp/morphlab_geometry_shots")  # the rating pages, to look at


def by_hand(degrees: float, width_cm: float, distance_cm: float, width_px: int) -> float:
    """Pixels of a centred extent: half of it is atan(x / d), so x = d * tan(deg / 2) on each side."""
    return 2 * distance_cm * math.tan(math.radians(degrees / 2)) * width_px / width_cm


def _protocol(base: Path, path: Path, drop=(), block=None, **display) -> Path:
    """A copy of `base` with [display] fields set (TOML values) or dropped; `block`: (practice, stimuli) lists
    of the first block."""
    text = base.read_text(encoding="utf-8")
    head, rest = text.split("\n[display]\n", 1)
    table, tail = rest.split("\n[", 1)
    lines = [ln for ln in table.splitlines() if ln.split("=")[0].strip() not in (*drop, *display)]
    lines = [f"{k} = {v}" for k, v in display.items()] + lines
    text = f"{head}\n[display]\n" + "\n".join(lines) + "\n\n[" + tail
    if block is not None:
        practice, stimuli = block
        text = re.sub(r"\npractice = \[[^\]]*\]", f"\npractice = {json.dumps(practice)}", text, count=1)
        text = re.sub(r"\nstimuli = \[[^\]]*\]", f"\nstimuli = {json.dumps(stimuli)}", text, count=1)
    path.write_text(text, encoding="utf-8")
    return path


def _python(script: str, env: dict, *args) -> str:
    """Run a script in its own process (its own HOME: PsychoPy's monitor folder); its stdout."""
    done = subprocess.run([sys.executable, "-c", script, *map(str, args)], env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-3000:]
    return done.stdout


# --- the numbers ----------------------------------------------------------------------------------------------

REFERENCE = """
import json, sys
from psychopy import logging
logging.console.setLevel(logging.ERROR)
from psychopy import monitors
from psychopy.tools.monitorunittools import deg2pix

out = []
for width, distance, px, deg in json.loads(sys.argv[1]):
    mon = monitors.Monitor("reference", width=width, distance=distance, verbose=False, autoLog=False)
    mon.setSizePix([px, 768])
    # PsychoPy's flat-screen correction gives the position of a point deg/2 from the centre: the half extent
    half = float(deg2pix([[deg / 2, 0]], mon, correctFlat=True)[0][0])
    one = 2 * float(deg2pix([[0.5, 0]], mon, correctFlat=True)[0][0])
    small = float(deg2pix(1, mon))  # its "size of 1 deg at screen centre": distance * 0.017455, i.e. tan(1 deg)
    out.append({"extent": 2 * half, "one": one, "per_degree": small, "small_angle": deg * small})
print(json.dumps(out))
"""

CASES = [(37.5, 57, 1280, 10), (47.4, 60, 1680, 0.6), (53.1, 70, 1920, 30), (30.0, 40, 1024, 60), (100, 300, 3840, 2)]


def test_pixels_against_psychopy_and_by_hand(tmp_path):
    """The exact extent equals twice PsychoPy's flat-corrected half extent and the hand formula; pixels per
    degree is that extent for one degree, within 1e-4 of PsychoPy's uncorrected deg2pix(1) (which takes tan(1 deg),
    a point 1 degree off centre); PsychoPy's uncorrected sizes (degrees times that) are short by 2.3 % at 30
    degrees and 9.3 % at 60, which the exact formula is not."""
    env = dict(os.environ, HOME=str(tmp_path))
    ref = json.loads(_python(REFERENCE, env, json.dumps(CASES)))
    for (width, distance, px, deg), r in zip(CASES, ref, strict=True):
        got = geometry.pixels(deg, width, distance, px)
        assert got == pytest.approx(r["extent"], rel=1e-12)
        assert got == pytest.approx(by_hand(deg, width, distance, px), rel=1e-12)
        ppd = geometry.pixels_per_degree(width, distance, px)
        assert ppd == pytest.approx(r["one"], rel=1e-12) and ppd == pytest.approx(r["per_degree"], rel=1e-4)
        short = 1 - r["small_angle"] / got
        assert short == pytest.approx(1 - math.radians(deg) / 2 / math.tan(math.radians(deg) / 2), abs=2e-4)
    # by hand: 10 degrees at 60 cm on a 40 cm, 1600 px screen: 2 * 60 * tan(5 deg) = 10.4986 cm, 40 px per cm
    assert geometry.pixels(10, 40, 60, 1600) == pytest.approx(2 * 60 * 0.0874886635 * 40, abs=1e-6)
    g = geometry.Geometry(40.0, 60.0, (1600, 1200))
    assert g.pixels(10) == pytest.approx(419.9456, abs=1e-4) and g.pixels_per_degree == pytest.approx(41.8890, abs=1e-4)
    assert json.loads(json.dumps(g.as_dict())) == g.as_dict()


PROFILES = """
import json, sys
from dataclasses import replace
from pathlib import Path
from psychopy import logging
logging.console.setLevel(logging.ERROR)
from psychopy import monitors
from morphlab.errors import InputError
from morphlab.experiment import geometry
from morphlab.experiment.protocol import read_protocol

lab = monitors.Monitor("lab_b", width=53.1, distance=70, verbose=False, autoLog=False)
lab.setSizePix([1920, 1080])
lab.save()
monitors.Monitor("no_distance", width=40, verbose=False, autoLog=False).save()
Path(monitors.calibTools.monitorFolder, "broken.json").write_text("{ not json")
Path(monitors.calibTools.monitorFolder, "folder.json").mkdir()
display = read_protocol(sys.argv[1]).display
out = {}
for name, changes in {
    "profile": dict(monitor="lab_b"),
    "override": dict(monitor="lab_b", viewing_distance_cm=57.0),
    "explicit": dict(screen_width_cm=30.0, viewing_distance_cm=50.0),
    "none": dict(),
    "unknown": dict(monitor="lab_c"),
    "path": dict(monitor="../monitors/lab_b"),
    "no_distance": dict(monitor="no_distance"),
    "no_distance_given": dict(monitor="no_distance", viewing_distance_cm=65.0),
    "broken": dict(monitor="broken"),
    "folder": dict(monitor="folder"),
    **{f"odd {i}": dict(monitor=name) for i, name in enumerate(["'; DROP TABLE x", "%41", "läb b", "lab_b.json"])},
}.items():
    try:
        g = geometry.resolve(replace(display, **changes), "p.toml", (1280, 1024))
        out[name] = None if g is None else g.as_dict()
    except InputError as exc:
        out[name] = {"error": str(exc), "where": exc.where}
print(json.dumps(out))
"""


def test_monitor_center_profiles(tmp_path):
    """A profile gives width and distance (the screen's resolution, not the profile's size, gives the pixels);
    protocol values override it; an unknown name (also a path, quotes, %41, unicode and spaces), a profile without
    a distance and an unreadable profile (not JSON, a folder) are InputErrors naming the file and display.monitor,
    the unknown one listing the known profiles."""
    env = dict(os.environ, HOME=str(tmp_path))
    out = json.loads(_python(PROFILES, env, DEMO))
    assert out["profile"] == {
        "screen_width_cm": 53.1,
        "viewing_distance_cm": 70.0,
        "screen_px": [1280, 1024],
        "monitor": "lab_b",
        "monitor_profile": {"width_cm": 53.1, "distance_cm": 70.0, "size_px": [1920, 1080]},
        "pixels_per_degree": round(by_hand(1, 53.1, 70, 1280), 4),
        "formula": geometry.EXACT,
    }
    assert out["override"]["viewing_distance_cm"] == 57.0 and out["override"]["screen_width_cm"] == 53.1
    assert out["explicit"]["pixels_per_degree"] == round(by_hand(1, 30, 50, 1280), 4)
    assert out["explicit"]["monitor_profile"] is None and out["none"] is None
    assert out["no_distance_given"]["viewing_distance_cm"] == 65.0
    odd = [f"odd {i}" for i in range(4)]
    for name in ("unknown", "path", "no_distance", "broken", "folder", *odd):
        assert out[name]["where"] == "display.monitor" and out[name]["error"].startswith("p.toml, display.monitor: ")
    for name in ("path", *odd):
        assert "expected the name of a PsychoPy Monitor Center profile" in out[name]["error"], name
    assert (
        "'lab_c'" in out["unknown"]["error"]
        and "are: broken, folder, lab_b, no_distance, testMonitor" in out["unknown"]["error"]
    )
    assert "'../monitors/lab_b'" in out["path"]["error"]
    assert "no screen distance" in out["no_distance"]["error"] and "viewing_distance_cm" in out["no_distance"]["error"]
    assert "cannot be read" in out["broken"]["error"] and "cannot be read" in out["folder"]["error"]


def test_fits_refuses_with_the_pixels_needed():
    """A movie in degrees wider or taller (its aspect ratio) than the window, and letters at which the page would
    not fit, are refused naming the field, with the pixels needed and the window's; at the limit they pass."""
    display = read_protocol(DEMO).display
    g = geometry.Geometry(37.5, 57.0, (1280, 1024))
    width = by_hand(10, 37.5, 57, 1280)  # 340.4 px
    movies = [("a", 64, 48), ("tall", 48, 64)]
    geometry.check_fits(replace(display, movie_width_deg=10.0), "p.toml", g, (341, 454), movies)
    with pytest.raises(InputError) as err:
        geometry.check_fits(replace(display, movie_width_deg=10.0), "p.toml", g, (341, 450), movies)
    assert err.value.where == "display.movie_width_deg"
    assert f"{round(width)}x{round(width * 64 / 48)} px" in str(err.value) and "movie tall, 48x64" in str(err.value)
    assert "the window is 341x450 px" in str(err.value)
    with pytest.raises(InputError, match=r"10 degrees is 340 px wide at 33\.96 px per degree; the window is 339x"):
        geometry.check_fits(replace(display, movie_width_deg=10.0), "p.toml", g, (339, 2000))
    # letters: the page of 1280x1024 at QUESTION letters is the widest that fits that window
    degrees = 2 * math.degrees(math.atan(QUESTION * 1024 / 2 * 37.5 / 1280 / 57))
    geometry.check_fits(replace(display, text_height_deg=degrees), "p.toml", g, (1280, 1024))
    with pytest.raises(InputError) as err:
        geometry.check_fits(replace(display, text_height_deg=degrees * 1.01), "p.toml", g, (1280, 1024))
    assert err.value.where == "display.text_height_deg" and "needs a window of 1292x" in str(err.value)
    letter = g.pixels(1.0)
    need = needed_px(letter, 1024)
    assert need == pytest.approx((DESIGN_WIDTH * letter / QUESTION + 2 * MARGIN * 1024, letter / TALLEST))
    geometry.check_fits(replace(display, text_height_deg=1.0), "p.toml", g, (round(need[0]), 1024))
    with pytest.raises(InputError, match=r"needs a window of \d+x\d+ px, the window is 1280x1024"):
        geometry.check_fits(replace(display, text_height_deg=1.0), "p.toml", g, (1280, 1024))


VERTICAL = ("header_y", "prompt_y", "missing_y", "row_height")


@pytest.mark.parametrize("aspect", [1.25, 1.6, 16 / 9])
@pytest.mark.parametrize("n", [3, 6, 8])
def test_layout_keeps_its_proportions(aspect, n):
    """Without letters the layout is the page's own. With them every text has that height; the boxes' spacing
    and the button's width scale with the letters, the content width lies between DESIGN_WIDTH and MAX_WIDTH of
    them as the window allows; smaller letters make the whole height of the page (rows, boxes, header, text box,
    button) smaller with them, larger ones keep the page's rows and heights and grow the boxes within them."""
    assert layout(n, aspect) == layout(n, aspect, None)
    own = layout(n, 1.25)  # the page made for 1280x1024, at QUESTION letters
    tried = 0
    for k in (0.5, 0.8, 1.0, 1.2, 1.5):
        need_w, need_h = needed_px(QUESTION * k, 1.0)
        if need_w > aspect or need_h > 1:
            continue
        tried += 1
        lay = layout(n, aspect, QUESTION * k)
        assert lay.letter(0.017) == lay.letter(0.026) == lay.text == QUESTION * k
        assert lay.boxes_x[1] - lay.boxes_x[0] == pytest.approx((own.boxes_x[1] - own.boxes_x[0]) * k)
        assert lay.button_size[0] == pytest.approx(own.button_size[0] * k)
        assert DESIGN_WIDTH * k - 1e-12 <= lay.right - lay.question_x <= min(aspect - 2 * MARGIN, 1.5 * k) + 1e-12
        tall = min(k, 1.0)
        for name in VERTICAL:
            assert getattr(lay, name) == pytest.approx(getattr(own, name) * tall), name
        assert lay.rows == pytest.approx([y * tall for y in own.rows])
        assert lay.text_size[1] == pytest.approx(own.text_size[1] * tall)
        assert lay.button_pos[1] == pytest.approx(own.button_pos[1] * tall)
        assert lay.button_size[1] == pytest.approx(own.button_size[1] * tall)
        assert lay.box_size == pytest.approx(
            own.box_size * k if k <= 1 else min(own.box_size * k, 0.7 * lay.row_height / 0.85)
        )
    assert tried >= 2
    k = (aspect - 2 * MARGIN) / DESIGN_WIDTH * 1.05  # letters 5 % larger than the window takes: refused by
    assert needed_px(QUESTION * k, 1.0)[0] > aspect  # check_fits, as the page would be squeezed out of proportion
    assert layout(n, aspect, QUESTION * k).right * 2 < DESIGN_WIDTH * k


# --- sessions under Xvfb ----------------------------------------------------------------------------------------


def _environment(db: Path) -> list[dict]:
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        return [json.loads(r[0]) for r in con.execute("SELECT environment FROM sessions") if r[0]]
    finally:
        con.close()


def _sessions(db: Path) -> int:
    if not db.exists():
        return 0
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        return con.execute("SELECT COUNT(*) FROM sessions").fetchone()[0]
    except sqlite3.OperationalError:  # no tables yet
        return 0
    finally:
        con.close()


MOVIE_GREY = 40  # the first test movie's background (tests/stimset.py; 39 once decoded)


def _movie_extent(img: Image.Image) -> tuple[int, int]:
    """Width and height in pixels of the movie on a screenshot: the rectangle of its grey on the black window."""
    grey = np.asarray(img.convert("L"), dtype=int) > MOVIE_GREY / 2
    rows, cols = np.flatnonzero(grey.any(axis=1)), np.flatnonzero(grey.any(axis=0))
    assert len(rows) and len(cols), "no movie on the screen"
    assert grey[rows[0] : rows[-1] + 1, cols[0] : cols[-1] + 1].mean() > 0.98, "more than the movie is lit"
    return int(cols[-1] - cols[0] + 1), int(rows[-1] - rows[0] + 1)


def test_session_in_degrees_refusals_then_the_run(xdisplay, tmp_path):  # noqa: F811
    """A protocol in degrees the window cannot show, or naming an unknown Monitor Center profile, is refused
    with one line on stderr and exit 2 before any window opens: nothing is stored, so the same participant then
    runs the fixed protocol. That run, in a 1000x800 window on the 1280x1024 screen, stores pixels per degree
    of the screen (not the window) and draws the movie at its width in degrees (+-2 px on a screenshot)."""
    stimuli = make_set(tmp_path / "set", ids=[("loco_walk", "locomotion", "prototype")], frames=90)
    db = tmp_path / "session.db"
    block = ([], ["loco_walk"])
    good = dict(
        fullscreen="false", size="[1000, 800]", screen_width_cm=37.5, viewing_distance_cm=57, movie_width_deg=10
    )
    wide = by_hand(40, 37.5, 57, 1280)
    movie = by_hand(10, 37.5, 57, 1280)  # 340.4 px; with the window's pixels per cm it would be 266
    refused = {
        "unknown profile": (dict(good, monitor='"lab_z"'), "display.monitor", ["'lab_z'", "testMonitor"]),
        "too wide": (dict(good, movie_width_deg=40), "display.movie_width_deg", [f"{round(wide)}", "1000x800"]),
        "too tall": (
            dict(good, size="[1000, 240]"),
            "display.movie_width_deg",
            [f"{round(movie)}x{round(movie * 48 / 64)} px", "movie loco_walk", "1000x240"],
        ),
        "letters": (dict(good, text_height_deg=2), "display.text_height_deg", ["needs a window of", "1000x800"]),
    }
    for name, (display, field, says) in refused.items():
        path = _protocol(DEMO, tmp_path / f"{name.replace(' ', '_')}.toml", ["movie_size"], block, **display)
        done = subprocess.run(
            session_command(path, stimuli, db, "P01", "--simulate"), env=xdisplay, capture_output=True, text=True
        )
        lines = done.stderr.strip().splitlines()
        assert done.returncode == 2 and len(lines) == 1, (name, done.stderr)
        assert lines[0].startswith(f"morphlab session run: {path}, {field}: "), (name, lines)
        assert all(s in lines[0] for s in says), (name, lines)
        assert _sessions(db) == 0, f"{name}: a session was stored"

    path = _protocol(DEMO, tmp_path / "good.toml", ["movie_size"], block, **good)
    log = tmp_path / "session.log"
    with open(log, "w") as fh:
        proc = subprocess.Popen(
            session_command(path, stimuli, db, "P01", "--simulate"), env=xdisplay, stdout=fh, stderr=fh
        )
    try:
        Events(db).wait("movie", 1, proc=proc)
        end = time.monotonic() + 5
        while time.monotonic() < end:  # the 1.5 s movie begins once its decoder has the first frames
            shot = ImageGrab.grab(xdisplay=xdisplay["DISPLAY"]).crop((0, 0, 1000, 800))  # the window, at (0, 0)
            if (abs(np.asarray(shot.convert("L"), dtype=int) - MOVIE_GREY) <= 8).sum() > 10_000:
                break
            time.sleep(0.05)
    finally:
        proc.wait(120)
    assert proc.returncode == 0, log.read_text()
    shot.save(tmp_path / "movie.png")
    w, h = _movie_extent(shot)
    assert abs(w - movie) <= 2 and abs(h - movie * 48 / 64) <= 2, (w, h, movie)

    [env] = _environment(db)
    assert env["screen_px"] == [1280, 1024] and env["window_px"] == [1000, 800]
    assert env["pixels_per_degree"] == pytest.approx(by_hand(1, 37.5, 57, 1280), abs=1e-4)
    assert env["geometry"]["screen_width_cm"] == 37.5 and env["geometry"]["viewing_distance_cm"] == 57
    assert env["geometry"]["screen_px"] == [1280, 1024] and env["geometry"]["monitor"] == ""
    assert env["movie_width_deg"] == 10 and env["movie_width_px"] == pytest.approx(movie, abs=0.01)
    assert env["text_height_deg"] is None and env["text_height_px"] is None
    assert env["protocol_sha256"] == read_protocol(path).sha256 and env["psychopy"] and env["morphlab"]


@contextlib.contextmanager
def _screen(size: tuple[int, int], home: Path):
    """An Xvfb server of its own size (the screen's resolution is what the geometry uses)."""
    if shutil.which("Xvfb") is None:
        pytest.skip("Xvfb not installed (scripts/setup.sh installs it)")
    read, write = os.pipe()
    proc = subprocess.Popen(
        ["Xvfb", "-displayfd", str(write), "-screen", "0", f"{size[0]}x{size[1]}x24", "-nolisten", "tcp"],
        pass_fds=(write,),
        stderr=subprocess.DEVNULL,
    )
    os.close(write)
    with os.fdopen(read) as fh:
        number = fh.readline().strip()
    try:
        yield dict(os.environ, DISPLAY=f":{number}", HOME=str(home))
    finally:
        proc.terminate()
        proc.wait(10)


PAGE = """
import json, sys
from morphlab.experiment.protocol import read_protocol
from morphlab.experiment.screens.rating import RatingPage
from morphlab.experiment.screens.ui import Screen

path, shot = sys.argv[1:]
protocol = read_protocol(path)
screen = Screen(protocol.display, protocol.texts, source=path)
page = RatingPage(screen, protocol.block("kata"), {0: 4, 2: 2}, "rutscht", progress=(3, 12), practice=True)
page.draw()
screen.win.getMovieFrame(buffer="back")
screen.win.saveMovieFrames(shot)
texts = [*page.questions, *page.ends, *page.header, page.prompt, page.button_label, page.missing]
print(json.dumps({
    **page.text_boxes(),
    "window": [int(v) for v in screen.win.size],
    "heights": [float(s.height) for s in [*texts, screen.text("a message")]] + [float(page.textbox.letterHeight)],
}))
screen.close()
"""

PAGES = {(1280, 1024): (37.5, 0.6), (1680, 1050): (47.4, 0.8)}  # screen width (cm), letter height (degrees)


@pytest.mark.parametrize("size", list(PAGES), ids=[f"{w}x{h}" for w, h in PAGES])
def test_rating_page_letters_in_degrees(tmp_path, size):
    """The paper's six-scale page full screen with letters in degrees (smaller than the page's own at
    1280x1024, larger at 1680x1050): every text, the text box and messages have the letter height the hand
    formula gives, no two texts overlap, none leaves the window, each is drawn where its box says, every
    answer box is drawn. Screenshots in /tmp/morphlab_geometry_shots."""
    width_cm, degrees = PAGES[size]
    path = _protocol(PAPER, tmp_path / "paper.toml", (), screen_width_cm=width_cm, viewing_distance_cm=57,
                     text_height_deg=degrees)  # fmt: skip
    shot = tmp_path / "page.png"
    with _screen(size, tmp_path) as env:
        out = json.loads(_python(PAGE, env, path, shot).strip().splitlines()[-1])
    SHOTS.mkdir(parents=True, exist_ok=True)
    (SHOTS / f"rating_{degrees:g}deg_{size[0]}x{size[1]}.png").write_bytes(shot.read_bytes())
    w, h = size
    assert out["window"] == [w, h]
    letter = by_hand(degrees, width_cm, 57, w)
    assert [v * h for v in out["heights"]] == pytest.approx([letter] * len(out["heights"]), abs=1e-6)
    texts = out["questions"] + out["ends"] + out["header"]
    for a, b in combinations(texts, 2):
        assert not (min(a[2], b[2]) > max(a[0], b[0]) and min(a[3], b[3]) > max(a[1], b[1])), (a, b)
    aspect = w / h
    for x0, y0, x1, y1 in texts:
        assert -aspect / 2 <= x0 and x1 <= aspect / 2 and -0.5 <= y0 and y1 <= 0.5
    lay = layout(6, aspect, letter / h)
    bright = np.asarray(Image.open(shot).convert("L"), dtype=float) > 100

    def region(x0, y0, x1, y1):
        return slice(round(h / 2 - y1 * h), round(h / 2 - y0 * h)), slice(round(w / 2 + x0 * h), round(w / 2 + x1 * h))

    for x0, y0, x1, y1 in texts:
        assert bright[region(x0, y0, x1, y1)].mean() > 0.01, "a text is not drawn where its box says"
    half = lay.box_size / 2
    for r, y in enumerate(lay.rows):
        for v in range(1, 6):
            x = lay.boxes_x[v - 1]
            assert bright[region(x - half - 0.003, y - half, x - half + 0.003, y + half)].mean() > 0.15, (r, v)
