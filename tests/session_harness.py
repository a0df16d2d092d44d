"""Helpers of the session tests: an Xvfb display started by the test, xdotool input, database polling.

Xvfb has no window manager: a full-screen PsychoPy window covers the screen from (0, 0), so a point in
PsychoPy height units maps to screen pixels as x_px = W/2 + x*H, y_px = H/2 - y*H.
"""

from __future__ import annotations

import os
import shutil
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SCREEN = (1280, 1024)
# a click makes the text box editable when the rating page takes the click, once per frame (a software-rendered
# page under load: up to ~0.2 s); a key pressed in the same frame reaches the box before that and is not typed
# (a person cannot click and type within one frame of a real display; a script can)
FOCUS_S = 0.3
KEY_GAP = 0.05  # >= 50 ms between synthetic key presses for the ptb keyboard backend (../shared/SETUP.md)


@pytest.fixture(scope="session")
def xdisplay(tmp_path_factory):
    """An Xvfb server for the session's tests; DISPLAY and a throwaway HOME (~/.psychopy3) set for children."""
    missing = [t for t in ("Xvfb", "xdotool") if shutil.which(t) is None]
    if missing:
        pytest.skip(f"{', '.join(missing)} not installed (scripts/setup.sh installs xvfb and xdotool)")
    read, write = os.pipe()
    proc = subprocess.Popen(
        ["Xvfb", "-displayfd", str(write), "-screen", "0", f"{SCREEN[0]}x{SCREEN[1]}x24", "-nolisten", "tcp"],
        pass_fds=(write,),
        stderr=subprocess.DEVNULL,
    )
    os.close(write)
    with os.fdopen(read) as fh:
        number = fh.readline().strip()
    home = tmp_path_factory.mktemp("home")
    env = dict(os.environ, DISPLAY=f":{number}", HOME=str(home))
    yield env
    proc.terminate()
    proc.wait(10)


@pytest.fixture
def display(xdisplay, monkeypatch):
    """This process on the Xvfb: `session.prepare` begins a session only where a window can be shown."""
    monkeypatch.setenv("DISPLAY", xdisplay["DISPLAY"])


def to_screen(x: float, y: float) -> tuple[int, int]:
    return round(SCREEN[0] / 2 + x * SCREEN[1]), round(SCREEN[1] / 2 - y * SCREEN[1])


class Input:
    """Synthetic mouse and keyboard on the test display (XTEST through xdotool)."""

    def __init__(self, env: dict):
        self.env = env

    def _xdo(self, *args: str) -> None:
        subprocess.run(["xdotool", *args], env=self.env, check=True)

    def click(self, x: float, y: float) -> None:
        """A click at a point in height units, held for 60 ms like a finger would."""
        px, py = to_screen(x, y)
        self._xdo("mousemove", str(px), str(py), "mousedown", "1", "sleep", "0.06", "mouseup", "1")
        time.sleep(KEY_GAP)

    def key(self, name: str) -> None:
        """A key held for 50 ms, like a finger would."""
        self._xdo("keydown", name, "sleep", "0.05", "keyup", name)
        time.sleep(KEY_GAP)

    def type(self, text: str) -> None:
        """Type text; a newline is the Return key (the text box makes it a line break)."""
        for i, line in enumerate(text.split("\n")):
            if i:
                self.key("Return")
            for ch in line:  # xdotool maps a key to a non-ASCII letter for a moment: keep it until it is read
                self._xdo("type", "--delay", "80" if ch.isascii() else "300", ch)


class Events:
    """Polls the session's events table (what the participant is being shown)."""

    def __init__(self, db: Path):
        self.db = db

    def rows(self) -> list[tuple]:
        if not self.db.exists():
            return []
        try:
            con = sqlite3.connect(f"file:{self.db}?mode=ro", uri=True, timeout=5)
            try:
                return con.execute("SELECT id, kind, seq, detail FROM events ORDER BY id").fetchall()
            finally:
                con.close()
        except sqlite3.OperationalError:  # tables not created yet
            return []

    def wait(self, kind: str, seq: int | None = None, after: int = 0, proc=None, timeout: float = 60) -> int:
        """Id of the first event of `kind` (and trial seq) after event id `after`; fails on timeout or exit."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for eid, k, s, _ in self.rows():
                if eid > after and k == kind and (seq is None or s == seq):
                    return eid
            if proc is not None and proc.poll() is not None:
                raise AssertionError(f"session exited ({proc.returncode}) waiting for {kind} {seq}")
            time.sleep(0.03)
        raise AssertionError(f"timeout waiting for event {kind} {seq}")


def session_command(protocol: Path, stimuli: Path, db: Path, participant: str, *extra: str) -> list[str]:
    return [
        sys.executable, "-m", "morphlab.cli", "session", "run", str(protocol), "--stimuli", str(stimuli),
        "--db", str(db), "--participant", participant, *extra,
    ]  # fmt: skip


class Page:
    """A scripted participant on one rating page: the answers it means to give and how (mouse or keys).

    plan: the intended value per scale, the input used per scale ('mouse', 'keys' or 'arrows') and the
    free report. `steps(stored, text)` gives the remaining actions as (kind, callable, what) after a resume,
    where `stored` maps the scales already answered to their values and `text` is the report already
    stored; `what` is the scale index of a "rate" step and the character of a "type" step.
    """

    def __init__(self, inp: Input, row: dict, keys, values, how, text: str, continue_by: str = "mouse"):
        from morphlab.experiment.screens.layout import layout

        self.inp, self.values, self.how, self.text, self.continue_by = inp, values, how, text, continue_by
        self.row, self.keys, self.n = row, list(keys), len(keys)
        self.lay = layout(self.n, SCREEN[0] / SCREEN[1])

    def stored(self, db: Path) -> tuple[dict[int, int], str]:
        """What the database holds for this page: scale index -> value, and the report typed so far."""
        con = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5)
        try:
            rows = con.execute(
                "SELECT scale, part, value, text FROM responses WHERE participant = ? AND stimulus = ?",
                (self.row["participant"], self.row["stimulus"]),
            ).fetchall()
        finally:
            con.close()
        values = {self.keys.index((s, p)): v for s, p, v, _ in rows if (s, p) in self.keys}
        text = next((t for s, _, _, t in rows if s == "free_report"), "") or ""
        return values, text

    def steps(self, stored: dict[int, int], text: str) -> list[tuple[str, object, object]]:
        inp, lay = self.inp, self.lay
        assert self.text.startswith(text), (self.text, text)
        todo = [i for i in range(self.n) if stored.get(i) != self.values[i]]
        focus = next((i for i in range(self.n) if i not in stored), 0)  # where the page puts the highlight
        out: list[tuple[str, object, object]] = []
        for i in todo:
            v = self.values[i]
            if self.how[i] == "mouse":
                out.append(("rate", lambda i=i, v=v: inp.click(*lay.box(i, v)), i))
                focus = i
                continue
            moves = ["Down"] * (i - focus)
            if self.how[i] == "keys":
                keys = [*moves, str(v)]
            else:  # arrows: the first Right gives the middle value, then step to v
                step = "Right" if v >= 3 else "Left"
                keys = [*moves, "Right", *[step] * abs(v - 3)]
            out.append(("rate", lambda keys=keys: [inp.key(k) for k in keys], i))
            focus = i
        rest = self.text[len(text) :]
        if rest:
            out.append(("nav", lambda: (inp.click(*lay.text_pos), time.sleep(FOCUS_S)), None))
            for ch in rest:  # one step per character: a kill can fall between any two
                out.append(("type", lambda ch=ch: inp.type(ch), ch))
        if self.continue_by == "mouse":
            out.append(("continue", lambda: inp.click(*lay.button_pos), None))
        else:  # to the text box (Down), out of it to the button (Tab), then Enter
            keys = ([] if rest else ["Down"] * (self.n - focus)) + ["Tab", "Return"]
            out.append(("continue", lambda: [inp.key(k) for k in keys], None))
        return out


def plan_pages(inp: Input, protocol, trials, participant: str, rng, texts: dict[int, str]) -> dict[int, Page]:
    """One scripted page per trial seq: random values, input by mouse / keys / arrows in turn, texts by seq."""
    pages = {}
    ways = ("mouse", "keys", "arrows")
    for k, (seq, block, stimulus) in enumerate(trials):
        keys = [(s.scale, s.part) for s in protocol.block(block).scales]
        values = [int(v) for v in rng.integers(1, 6, len(keys))]
        how = [ways[(k + i) % 3] for i in range(len(keys))]
        row = {"participant": participant, "stimulus": stimulus, "seq": seq}
        pages[seq] = Page(inp, row, keys, values, how, texts.get(seq, ""), "mouse" if k % 2 else "keys")
    return pages


def drive(
    inp: Input, events: Events, pages: dict[int, Page], db: Path, proc, after: int = 0, hook=None, quiet_s: float = 30
) -> int:
    """Answer every screen and page the session shows until it exits; the last event id seen.

    hook(kind, seq, step, step_kind, what) is called after every event and every page step (step -1 for
    the event itself); it may kill the session and raise to stop. Fails when nothing happens for quiet_s.
    """
    last_news = time.monotonic()
    while True:
        new = [r for r in events.rows() if r[0] > after]
        if new:
            last_news = time.monotonic()
        elif time.monotonic() - last_news > quiet_s:
            raise AssertionError(f"the session showed nothing new for {quiet_s} s after event {after}")
        for eid, kind, seq, _ in new:
            after = eid
            if hook:
                hook(kind, seq, -1, None, None)
            if kind == "screen":
                time.sleep(0.15)  # the text is on screen within a frame or two
                inp.key("space")
            elif kind == "rating":
                time.sleep(0.25)
                page = pages[seq]
                stored, text = page.stored(db)
                for i, (step_kind, act, what) in enumerate(page.steps(stored, text)):
                    act()
                    if hook:
                        hook(kind, seq, i, step_kind, what)
        if proc.poll() is not None:
            return after
        time.sleep(0.03)
