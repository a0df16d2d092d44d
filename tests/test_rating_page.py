"""The rating page in a real PsychoPy window under Xvfb: six or more scales laid out on any window without a
label reaching a neighbour or the next row (asserted on the texts' bounding boxes and on screenshots), the
practice mark and the progress, and the "please answer every scale" warning gone once the gap is filled."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from itertools import combinations
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from morphlab.experiment.screens.layout import layout
from tests.session_harness import REPO, xdisplay  # noqa: F401  (a fixture)

pytestmark = pytest.mark.slow  # rating pages in PsychoPy windows (not in the quick lane)

PAPER = REPO / "protocols" / "session_paper.toml"

PAGE = """
import json, sys
from dataclasses import replace
from morphlab.experiment.protocol import Scale, read_protocol
from morphlab.experiment.screens.rating import RatingPage
from morphlab.experiment.screens.ui import Screen

path, width, height, variant, shot = sys.argv[1:]
protocol = read_protocol(path)
block = protocol.block("kata")  # six scales
if variant == "long":  # eight scales, long questions and end labels, one word longer than its column
    block = replace(block, scales=tuple(
        Scale(f"s{i}", "whole", "How much did the arms and the legs move like a person's? " * (i % 3 + 1),
              "not at all, like a puppet on strings", "Hollywood-stuntperson-motion-capture-quality")
        for i in range(8)))
screen = Screen(replace(protocol.display, fullscreen=False, size=(int(width), int(height))), protocol.texts)
page = RatingPage(screen, block, {0: 4, 2: 2}, "rutscht", progress=(3, 12), practice=True)
page.draw()
screen.win.getMovieFrame(buffer="back")
screen.win.saveMovieFrames(shot)
print(json.dumps({**page.text_boxes(), "labels": [s.text for s in page.header]}))
screen.close()
"""

SIZES = [(1280, 1024), (1680, 1050), (1024, 1024), (800, 600), (1920, 1080)]


def _keep(shot: Path, name: str) -> None:
    keep = os.environ.get("MORPHLAB_SCREENSHOT_DIR")  # to look at it
    if keep:
        Path(keep).mkdir(parents=True, exist_ok=True)
        (Path(keep) / name).write_bytes(shot.read_bytes())


def _overlap(a, b) -> bool:
    return min(a[2], b[2]) > max(a[0], b[0]) and min(a[3], b[3]) > max(a[1], b[1])


@pytest.mark.parametrize("variant", ["kata", "long"])
@pytest.mark.parametrize("size", SIZES, ids=[f"{w}x{h}" for w, h in SIZES])
def test_scales_fit_any_window(xdisplay, tmp_path, size, variant):  # noqa: F811
    """Every question and end label inside its own column and row: no two texts overlap, a label never reaches
    the boxes or the next row, nothing leaves the window; the screenshot has each text where its bounding box
    says and nothing between a label and its boxes."""
    w, h = size
    shot = tmp_path / "page.png"
    done = subprocess.run(
        [sys.executable, "-c", PAGE, str(PAPER), str(w), str(h), variant, str(shot)],
        env=xdisplay,
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    _keep(shot, f"rating_{variant}_{w}x{h}.png")
    boxes = json.loads(done.stdout.strip().splitlines()[-1])
    aspect = w / h
    n = 8 if variant == "long" else 6
    lay = layout(n, aspect)
    texts = boxes["questions"] + boxes["ends"] + boxes["header"]
    assert len(boxes["questions"]) == n and len(boxes["ends"]) == 2 * n and len(boxes["header"]) == 2
    assert boxes["labels"] == ["Practice", "Movie 3 of 12"]
    for a, b in combinations(texts, 2):
        assert not _overlap(a, b), f"texts overlap: {a} {b}"
    for x0, y0, x1, y1 in texts:
        assert -aspect / 2 <= x0 and x1 <= aspect / 2 and -0.5 <= y0 and y1 <= 0.5, "a text leaves the window"
    half = lay.box_size / 2
    boxes_left, boxes_right = lay.boxes_x[0] - half, lay.boxes_x[-1] + half
    for r, y in enumerate(lay.rows):
        low, high = boxes["ends"][2 * r], boxes["ends"][2 * r + 1]
        question = boxes["questions"][r]
        assert low[2] < boxes_left and high[0] > boxes_right, f"an end label of scale {r} reaches the boxes"
        for _, y0, _, y1 in (low, high, question):
            assert y - lay.row_height / 2 <= y0 and y1 <= y + lay.row_height / 2, f"a text leaves row {r}"
            if r + 1 < n:
                assert y0 > lay.rows[r + 1] + half, f"a text of scale {r} reaches the next row's boxes"
    if size == (1680, 1050):  # the right third of the screen holds the boxes' right half and the high labels
        assert lay.right > aspect / 2 - 0.06 and lay.question_x == -lay.right
        assert all(high[0] > aspect / 6 for high in boxes["ends"][1::2])

    img = np.asarray(Image.open(shot).convert("RGB"), dtype=float)
    bright = img.mean(axis=2) > 100

    def region(x0, y0, x1, y1):
        """Pixels of a box in height units (PsychoPy: origin at the centre, y up)."""
        a, b = round(w / 2 + x0 * h), round(h / 2 - y1 * h)
        c, d = round(w / 2 + x1 * h), round(h / 2 - y0 * h)
        return slice(max(b, 0), d), slice(max(a, 0), c)

    for r, y in enumerate(lay.rows):
        low, high = boxes["ends"][2 * r], boxes["ends"][2 * r + 1]
        for x0, y0, x1, y1 in (low, high, boxes["questions"][r]):
            assert bright[region(x0, y0, x1, y1)].mean() > 0.01, f"text of scale {r} not drawn where it is said"
        # between each label and its boxes: nothing (the label's drawn glyphs stay inside its bounding box)
        assert not bright[region(low[2] + 0.003, y - 0.01, boxes_left - 0.003, y + 0.01)].any()
        assert not bright[region(boxes_right + 0.003, y - 0.01, high[0] - 0.003, y + 0.01)].any()
        for v in range(1, 6):
            x = lay.boxes_x[v - 1]
            edge = bright[region(x - half - 0.003, y - half, x - half + 0.003, y + half)].mean()
            assert edge > 0.15, f"box {v} of scale {r} not drawn"
    practice, progress = boxes["header"]
    pix = img[region(*practice)]
    gold = (pix[..., 0] > 180) & (pix[..., 1] > 140) & (pix[..., 2] < 90)
    assert gold.mean() > 0.02, "the practice mark is not drawn (in the highlight colour)"
    assert bright[region(*progress)].mean() > 0.02, "the progress is not drawn"


WARNING = """
import json, sys
from dataclasses import replace
from morphlab.experiment.protocol import read_protocol
from morphlab.experiment.screens.rating import RatingPage
from morphlab.experiment.screens.ui import Screen
import numpy as np

path, shot = sys.argv[1:]
protocol = read_protocol(path)
block = protocol.block("kata")


class Observer:  # answers scale 0 and presses Continue (refused), then fills scales 1..5 one by one, Continue
    def plan(self, block, values, text):
        steps = [(0.1, "rate", (0, 4)), (0.3, "continue", None)]
        steps += [(0.6 + 0.3 * i, "rate", (i, 3)) for i in range(1, len(block.scales))]
        return steps + [(0.6 + 0.3 * len(block.scales), "continue", None)]


screen = Screen(replace(protocol.display, fullscreen=False, size=(1280, 1024)), protocol.texts, Observer())
page = RatingPage(screen, block)
states, flip = [], screen.flip


def watched():  # each frame as drawn: the page's state and the warning's red pixels
    screen.win.getMovieFrame(buffer="back")
    frame = screen.win.movieFrames.pop()
    rgb = np.asarray(frame.convert("RGB"), dtype=int)
    red = int(((rgb[..., 0] > 200) & (rgb[..., 1] < 140) & (rgb[..., 2] < 120)).sum())
    state = (page.warning(), len(page.gaps()), red > 0)
    if not states or states[-1][:3] != state:
        states.append((*state, red))
        if state[0] and len(states) < 4:
            frame.save(shot)
    return flip()


screen.flip = watched
page.run(lambda *a: None, lambda *a: None)
print(json.dumps(states))
screen.close()
"""


def test_missing_warning_clears_when_the_gap_is_filled(xdisplay, tmp_path):  # noqa: F811
    """A Continue with five scales open shows the red warning; it stays while any scale is open and is gone
    (state and pixels) on the first frame after the last one is answered."""
    shot = tmp_path / "warning.png"
    done = subprocess.run(
        [sys.executable, "-c", WARNING, str(PAPER), str(shot)], env=xdisplay, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr[-3000:]
    _keep(shot, "rating_warning.png")
    states = [tuple(s[:3]) for s in json.loads(done.stdout.strip().splitlines()[-1])]
    # (warning shown, open scales, red pixels on screen)
    assert states[0] == (False, 6, False) and (False, 5, False) in states
    shown = [s for s in states if s[0]]
    assert shown == [(True, k, True) for k in (5, 4, 3, 2, 1)], states
    assert states[-1] == (False, 0, False), states
