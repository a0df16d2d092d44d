"""Where the rating page puts things, in PsychoPy height units (no PsychoPy import: tests click by it).

One row per scale: the question, the low end's label, the five boxes, the high end's label, each in its own
column, so a label wraps (or shrinks) within its column and never reaches a neighbour or the next row. The
columns fill the window's width up to a comfortable reading width; rows share the height above the free
report, so six or more scales fit any window.
"""

from __future__ import annotations

from dataclasses import dataclass

from morphlab.analysis.responses import SCALE_POINTS

BOX = 0.055  # side of one answer box (at most: many scales or a narrow window make it smaller)
DESIGN_WIDTH = 1.17  # content width the sizes are made for (1280x1024); a narrower window scales them down
MAX_WIDTH = 1.5  # wider windows keep this reading width, centred
MARGIN = 0.04
ROWS_TOP, ROWS_BOTTOM = 0.42, -0.1  # the scales' band, between the page's header and the free report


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


def layout(n_scales: int, aspect: float) -> Layout:
    """The rating page for `n_scales` scales on a window of width/height `aspect`."""
    width = min(aspect - 2 * MARGIN, MAX_WIDTH)
    scale = min(1.0, width / DESIGN_WIDTH)
    left, gap, spacing = -width / 2, 0.02 * scale, 0.075 * scale
    step = min(0.11, (ROWS_TOP - ROWS_BOTTOM) / max(n_scales, 1))
    box = min(BOX * scale, 0.7 * step)
    span = (SCALE_POINTS - 1) * spacing + box
    rest = width - span - 4 * gap  # question | gap gap | low | gap | boxes | gap | high
    question, label = 0.5 * rest, 0.25 * rest
    low_x = left + question + 2 * gap + label
    first = low_x + gap + box / 2
    return Layout(
        rows=tuple(ROWS_TOP - (i + 0.5) * step for i in range(n_scales)),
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
        header_y=0.465,
        prompt_y=-0.15,
        text_pos=(0.0, -0.27),
        text_size=(width, 0.14),
        button_pos=(0.0, -0.425),
        button_size=(0.3 * scale, 0.06),
    )
