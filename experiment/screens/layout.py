"""Where the rating page puts things, in PsychoPy height units (no PsychoPy import: tests click by it).

One row per scale: the question, the low end's label, the five boxes, the high end's label, each in its own
column, so a label wraps (or shrinks) within its column and never reaches a neighbour or the next row. The
columns fill the window's width up to a comfortable reading width; rows share the height above the free
report, so six or more scales fit any window.

With a letter height given (``display.text_height_deg``, `layout`'s `text`) every text of the page has that
height and the page keeps the proportions it has at `QUESTION` letters: its widths scale with the letters (the
content DESIGN_WIDTH to MAX_WIDTH wide at QUESTION letters, as the window allows), and so do its heights where
the letters are smaller (the page made smaller about the window's centre); larger letters keep the page's
rows, which share the window's height. `needed_px` is the window such a page needs.
"""

from __future__ import annotations

from dataclasses import dataclass

from morphlab.responses import SCALE_POINTS

BOX = 0.055  # side of one answer box (at most: many scales or a narrow window make it smaller)
DESIGN_WIDTH = 1.17  # content width the sizes are made for (1280x1024); a narrower window scales them down
MAX_WIDTH = 1.5  # wider windows keep this reading width, centred
MARGIN = 0.04
ROWS_TOP, ROWS_BOTTOM = 0.42, -0.1  # the scales' band, between the page's header and the free report
QUESTION = 0.024  # letter height of the questions at DESIGN_WIDTH: the letter height the proportions are made for
TALLEST = 0.04  # letters at most this part of the window's height: the button and the header hold a line


@dataclass(frozen=True)
class Layout:
    rows: tuple[float, ...]  # y of each scale row (centre of its boxes)
    row_height: float  # the height each row's texts must fit in
    box_size: float  # side of one answer box
    boxes_x: tuple[float, ...]  # x of the answer boxes 1..SCALE_POINTS
    question_x: float  # left edge of the questions (and of the page's content)
    question_wrap: float  # width of the question column
    low_x: float  # right edge of the low-end labels
    high_x: float  # left edge of the high-end labels
    label_width: float  # width of each end label's column
    right: float  # right edge of the page's content
    scale: float  # text size factor (1 at DESIGN_WIDTH and wider)
    header_y: float  # the practice mark and the progress ("Movie 3 of 12")
    prompt_y: float  # free-report prompt
    text_pos: tuple[float, float]  # centre of the free-text box
    text_size: tuple[float, float]
    button_pos: tuple[float, float]  # the Continue button
    button_size: tuple[float, float]
    missing_y: float  # the "please answer every scale" warning, above the button
    text: float | None = None  # the letter height of every text, or None: each text its own size, times `scale`

    def letter(self, design: float) -> float:
        """The letter height of a text made `design` high at DESIGN_WIDTH."""
        return design * self.scale if self.text is None else self.text

    def box(self, row: int, value: int) -> tuple[float, float]:
        """Centre of the box of `value` (1-based) on scale `row` (0-based)."""
        return self.boxes_x[value - 1], self.rows[row]

    def hit(self, x: float, y: float) -> tuple[int, int] | None:
        """(row, value) of the box at a point, or None."""
        for r, ry in enumerate(self.rows):
            for v, bx in enumerate(self.boxes_x, start=1):
                if abs(x - bx) <= self.box_size / 2 and abs(y - ry) <= self.box_size / 2:
                    return r, v
        return None


def layout(n_scales: int, aspect: float, text: float | None = None) -> Layout:
    """The rating page for `n_scales` scales on a window of width/height `aspect`; `text`: the letter height of
    all its texts (height units), None for the page's own sizes."""
    if text is None:
        width = min(aspect - 2 * MARGIN, MAX_WIDTH)
        scale, tall = min(1.0, width / DESIGN_WIDTH), 1.0
    else:  # may leave the window: geometry.check_fits refuses such letters before a window opens (needed_px)
        scale = text / QUESTION
        width, tall = min(aspect - 2 * MARGIN, MAX_WIDTH * scale), min(scale, 1.0)
    left, gap, spacing = -width / 2, 0.02 * scale, 0.075 * scale
    step = tall * min(0.11, (ROWS_TOP - ROWS_BOTTOM) / max(n_scales, 1))
    box = min(BOX * scale, 0.7 * step)
    span = (SCALE_POINTS - 1) * spacing + box
    rest = width - span - 4 * gap  # question | gap gap | low | gap | boxes | gap | high
    question, label = 0.5 * rest, 0.25 * rest
    low_x = left + question + 2 * gap + label
    first = low_x + gap + box / 2
    return Layout(
        rows=tuple(ROWS_TOP * tall - (i + 0.5) * step for i in range(n_scales)),
        row_height=0.85 * step,
        box_size=box,
        boxes_x=tuple(first + i * spacing for i in range(SCALE_POINTS)),
        question_x=left,
        question_wrap=question,
        low_x=low_x,
        high_x=first + span - box / 2 + gap,
        label_width=label,
        right=-left,
        scale=scale,
        header_y=0.465 * tall,
        prompt_y=-0.15 * tall,
        text_pos=(0.0, -0.27 * tall),
        text_size=(width, 0.14 * tall),
        button_pos=(0.0, -0.425 * tall),
        button_size=(0.3 * scale, 0.06 * tall),
        missing_y=-0.37 * tall,
        text=text,
    )


def needed_px(letter_px: float, window_height_px: float) -> tuple[float, float]:
    """The window (width, height in pixels) a rating page with letters `letter_px` high needs: its proportions
    kept, the page's content (DESIGN_WIDTH at QUESTION) and margins fit its width, and letters of at most TALLEST
    its height.

    >>> [round(v) for v in needed_px(QUESTION * 1024, 1024)]  # the page made for 1280x1024
    [1280, 614]
    """
    return DESIGN_WIDTH * letter_px / QUESTION + 2 * MARGIN * window_height_px, letter_px / TALLEST
