"""Where the rating page puts things, in PsychoPy height units (no PsychoPy import: tests click by it)."""

from __future__ import annotations

from dataclasses import dataclass

from morphlab.analysis.responses import SCALE_POINTS

BOX = 0.055  # side of one answer box


@dataclass(frozen=True)
class Layout:
    rows: tuple[float, ...]  # y of each scale row
    boxes_x: tuple[float, ...]  # x of the answer boxes 1..SCALE_POINTS
    question_x: float  # left edge of the questions
    question_wrap: float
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
                if abs(x - bx) <= BOX / 2 and abs(y - ry) <= BOX / 2:
                    return r, v
        return None


def layout(n_scales: int, aspect: float) -> Layout:
    """The rating page for `n_scales` scales on a window of width/height `aspect` (>= 1.2)."""
    top, bottom = 0.36, -0.06
    step = min(0.11, (top - bottom) / max(n_scales - 1, 1))
    left = -aspect / 2 + 0.04
    return Layout(
        rows=tuple(top - i * step for i in range(n_scales)),
        boxes_x=tuple(0.08 + i * 0.075 for i in range(SCALE_POINTS)),
        question_x=left,
        question_wrap=0.08 - BOX - left,
        prompt_y=-0.15,
        text_pos=(0.0, -0.27),
        text_size=(min(aspect - 0.1, 1.2), 0.14),
        button_pos=(0.0, -0.425),
        button_size=(0.3, 0.06),
    )
