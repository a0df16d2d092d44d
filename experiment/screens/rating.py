"""The rating page: the block's 5-point scales with labelled ends, a free-text box, a Continue button.

Mouse: click a box, click into the text box, click Continue. Keyboard: 1-5 (or Left/Right) rate the
highlighted scale, Up/Down/Tab/Enter move the highlight, Tab leaves the text box (Enter there is a new
line), Enter or Space on Continue goes on. Continue works only when every required scale (and a
required report) is answered; otherwise the page says so and highlights the first gap. Every answer is
handed to the callbacks the moment it is given, with its response time from the page's first frame.

With ``display.text_height_deg`` every text of the page (questions, end labels, header, prompt, text box, button,
warning) has that letter height and the layout keeps its proportions (`layout.layout`); a word longer than its
column, or more lines than its row holds, is made smaller there as at any size.
"""

from __future__ import annotations

from collections.abc import Callable

from psychopy import core, visual

from morphlab.experiment.protocol import Block
from morphlab.experiment.screens.layout import BOX, layout
from morphlab.experiment.screens.ui import Screen
from morphlab.responses import SCALE_POINTS

HIGHLIGHT = "gold"


class RatingPage:
    """One movie's questionnaire.

    Parameters
    ----------
    screen : Screen
    block : Block
        Its scales (order, question, end labels) and free-report prompt.
    values : dict
        Ratings given earlier (scale index -> value), e.g. before a crash.
    text : str
        The free report typed earlier.
    progress : (k, n) or None
        This is movie k of n: shown (top right) with the protocol's ``texts.progress``; None shows none.
    practice : bool
        A practice movie's page: marked with ``texts.practice_label`` (top left).
    """

    def __init__(
        self,
        screen: Screen,
        block: Block,
        values: dict[int, int] | None = None,
        text: str = "",
        progress: tuple[int, int] | None = None,
        practice: bool = False,
    ):
        self.screen, self.block = screen, block
        self.values: dict[int, int] = dict(values or {})
        win, texts = screen.win, screen.texts
        self.layout = lay = layout(len(block.scales), win.size[0] / win.size[1], screen.text_height)
        fg, bg = screen.display.foreground, screen.display.background
        box, size = lay.box_size, lay.row_height

        def fitted(text, pos, height, width, anchor, color=None):
            return _fit(screen.text(text, pos, lay.letter(height), wrap=width, anchor=anchor, color=color), width, size)

        self.questions = [
            fitted(s.question, (lay.question_x, y), 0.024, lay.question_wrap, "left")
            for s, y in zip(block.scales, lay.rows, strict=True)
        ]
        self.ends = [
            stim
            for s, y in zip(block.scales, lay.rows, strict=True)
            for stim in (
                fitted(s.low, (lay.low_x, y), 0.017, lay.label_width, "right"),
                fitted(s.high, (lay.high_x, y), 0.017, lay.label_width, "left"),
            )
        ]
        self.header = []  # the practice mark (top left) and the progress (top right)
        header = {"height": lay.letter(0.022), "wrap": lay.right - 0.02}  # each in its half of the width
        if practice:
            pos = (lay.question_x, lay.header_y)
            self.header.append(screen.text(texts.practice_label, pos, color=HIGHLIGHT, anchor="left", **header))
        if progress is not None and texts.progress:
            label = texts.progress.format(k=progress[0], n=progress[1])
            self.header.append(screen.text(label, (lay.right, lay.header_y), anchor="right", **header))
        boxes = [
            visual.Rect(win, width=box, height=box, pos=lay.box(r, v), lineColor=fg, fillColor=None, lineWidth=2)
            for r in range(len(block.scales))
            for v in range(1, SCALE_POINTS + 1)
        ]
        digit = 0.026 * box / BOX
        digits = [
            screen.text(str(v), lay.box(r, v), digit)
            for r in range(len(block.scales))
            for v in range(1, SCALE_POINTS + 1)
        ]
        self.chosen = visual.Rect(win, width=box, height=box, lineColor=fg, fillColor=fg)
        self.chosen_digits = [screen.text(str(v), height=digit, color=bg) for v in range(1, SCALE_POINTS + 1)]
        self.frame = visual.Rect(win, lineColor=HIGHLIGHT, lineWidth=2, fillColor=None)
        prompt = block.free_report.prompt
        self.prompt = screen.text(
            prompt, (lay.question_x, lay.prompt_y), lay.letter(0.022), lay.text_size[0], anchor="left"
        )
        self.textbox = visual.TextBox2(
            win,
            text=text,
            font=screen.display.font,
            pos=lay.text_pos,
            size=lay.text_size,
            letterHeight=lay.letter(0.022),
            color=fg,
            borderColor=fg,
            fillColor=None,
            editable=False,
            padding=0.01,
            alignment="top-left",
        )
        self.button = visual.Rect(win, width=lay.button_size[0], height=lay.button_size[1], pos=lay.button_pos)
        self.button_label = screen.text(texts.continue_label, lay.button_pos, lay.letter(0.026))
        self.missing = screen.text(texts.missing, (0, lay.missing_y), lay.letter(0.02), color="tomato")
        self.show_missing = False  # set by a Continue with gaps, cleared when the last gap is filled
        self.focus = 0  # 0..n-1 scales, n text box, n+1 Continue
        # the unchanging part drawn once into one texture: text rendering is slow (llvmpipe: ~150 ms a page)
        self.static = visual.BufferImageStim(
            win, stim=[*self.header, *self.questions, *self.ends, *boxes, *digits, self.prompt]
        )
        self._style: tuple | None = None

    # --- drawing -------------------------------------------------------------------------------------------
    def draw(self) -> None:
        lay, n = self.layout, len(self.block.scales)
        self.static.draw()
        for r, v in self.values.items():
            self.chosen.pos = self.chosen_digits[v - 1].pos = lay.box(r, v)
            self.chosen.draw()
            self.chosen_digits[v - 1].draw()
        style = (self.focus, self.complete())
        if style != self._style:  # colours and frames change only with the state (setting them is slow)
            self._restyle(*style)
        if self.focus < n:
            self.frame.draw()
        self.textbox.draw()
        self.button.draw()
        self.button_label.draw()
        if self.warning():
            self.missing.draw()

    def _restyle(self, focus: int, ready: bool) -> None:
        lay, n = self.layout, len(self.block.scales)
        fg, bg = self.screen.display.foreground, self.screen.display.background
        self._style = (focus, ready)
        if focus < n:
            self.frame.pos = ((lay.question_x + lay.right) / 2, lay.rows[focus])
            self.frame.size = (lay.right - lay.question_x + 0.02, lay.row_height + 0.004)
        self.textbox.borderColor = HIGHLIGHT if focus == n else fg
        self.button.fillColor = fg if ready else None
        self.button.lineColor = HIGHLIGHT if focus == n + 1 else fg
        self.button_label.color = bg if ready else fg

    # --- state ---------------------------------------------------------------------------------------------
    def gaps(self) -> list[int]:
        """Indices of required items still open (a scale index, or n for a required report)."""
        n = len(self.block.scales)
        out = [i for i, s in enumerate(self.block.scales) if s.required and i not in self.values]
        if self.block.free_report.required and not self.textbox.text.strip():
            out.append(n)
        return out

    def complete(self) -> bool:
        return not self.gaps()

    def warning(self) -> bool:
        """Whether the "please answer every scale" warning shows: after a Continue with gaps, until none is left."""
        if self.show_missing and self.complete():
            self.show_missing = False  # gone for good: a later gap (a required report emptied) waits for Continue
        return self.show_missing

    def text_boxes(self) -> dict[str, list[tuple[float, float, float, float]]]:
        """Where the page's texts are drawn, (x0, y0, x1, y1) in height units: questions, end labels (low, high
        of each scale in turn) and the header."""
        return {"questions": [_extent(s) for s in self.questions], "ends": [_extent(s) for s in self.ends],
                "header": [_extent(s) for s in self.header]}  # fmt: skip

    def _set_focus(self, focus: int) -> None:
        n = len(self.block.scales)
        self.focus = focus % (n + 2)
        self.textbox.editable = self.focus == n  # typed keys reach the text box only while it is highlighted
        if self.focus == n:
            self.textbox.hasFocus = True
        elif self.screen.win.currentEditable is self.textbox:
            # PsychoPy 2026.2's removeEditable leaves a sole editable current: it would still get the keys
            self.screen.win._currentEditableRef = None

    def _try_continue(self) -> bool:
        gaps = self.gaps()
        if gaps:
            self.show_missing = True
            self._set_focus(gaps[0])
        return not gaps

    # --- the loop ------------------------------------------------------------------------------------------
    def run(self, on_rate: Callable[[int, int, float], None], on_text: Callable[[str, float], None]) -> None:
        """Show the page until Continue; on_rate(scale index, value, rt_s) and on_text(text, rt_s) at once.

        Raises
        ------
        Escaped
            When the participant ends the session with Escape (after confirming).
        """
        screen, n = self.screen, len(self.block.scales)

        def tab(key: str) -> bool:
            """Tab leaves the text box before the next key event is dispatched (else Enter types a newline)."""
            if key == "tab" and self.focus == n:
                self._set_focus(n + 1)
                return True
            return False

        screen.on_key = tab
        try:
            self._loop(on_rate, on_text)
        finally:
            screen.on_key = None

    def _loop(self, on_rate, on_text) -> None:
        screen, n = self.screen, len(self.block.scales)
        open_scales = [g for g in self.gaps() if g < n]
        self._set_focus(open_scales[0] if open_scales else 0)
        last_text = self.textbox.text
        screen.clear_input()
        self.draw()
        onset = screen.flip()
        plan = screen.observer.plan(self.block, self.values, last_text) if screen.observer else []

        def rate(row: int, value: int, t: float) -> None:
            self.values[row] = value
            on_rate(row, value, max(t - onset, 0.0))

        def sync_text() -> None:
            nonlocal last_text
            if self.textbox.text != last_text:  # saved as typed: a crash loses no part of a report
                last_text = self.textbox.text
                on_text(last_text, max(core.getTime() - onset, 0.0))

        while True:
            now = core.getTime()
            while plan and now - onset >= plan[0][0]:
                action = plan.pop(0)
                if action[1] == "rate":
                    rate(*action[2], now)
                elif action[1] == "text":
                    self.textbox.text = action[2]
                elif self._try_continue():
                    return sync_text()
            for event in screen.take_inputs():
                t = event[0]
                if event[1] == "press":
                    x, y = event[2]
                    hit = self.layout.hit(x, y)
                    if hit is not None:
                        rate(hit[0], hit[1], t)
                        self._set_focus(hit[0])
                    elif self._inside(self.textbox.pos, self.textbox.size, x, y):
                        self._set_focus(n)
                    elif self._inside(self.button.pos, self.button.size, x, y):
                        self._set_focus(n + 1)
                        if self._try_continue():
                            return sync_text()
                    continue
                key = event[2]  # a key's name
                if key == "escape":
                    screen.confirm_escape()
                    screen.clear_input()
                elif self.focus == n:
                    continue  # typing: the text box has the keys (Tab is taken at once by tab())
                elif key in [str(v) for v in range(1, SCALE_POINTS + 1)] and self.focus < n:
                    rate(self.focus, int(key), t)
                elif key in ("left", "right") and self.focus < n:
                    old = self.values.get(self.focus, (SCALE_POINTS + 1) // 2 + (1 if key == "left" else -1))
                    rate(self.focus, min(max(old + (1 if key == "right" else -1), 1), SCALE_POINTS), t)
                elif key == "up":
                    self._set_focus(self.focus - 1)
                elif key in ("down", "tab") or (key == "return" and self.focus < n):
                    self._set_focus(self.focus + 1)
                elif key in ("return", "space") and self.focus == n + 1 and self._try_continue():
                    return sync_text()
            sync_text()
            self.draw()
            screen.flip()

    @staticmethod
    def _inside(pos, size, x: float, y: float) -> bool:
        return abs(x - pos[0]) <= size[0] / 2 and abs(y - pos[1]) <= size[1] / 2


def _extent(stim: visual.TextStim) -> tuple[float, float, float, float]:
    """(x0, y0, x1, y1) of a text as laid out, in height units (anchored left, right or centre; centred
    vertically)."""
    w, h = (v / stim.win.size[1] for v in stim.boundingBox)  # pixels, whatever the stim's units
    x, y = stim.pos
    x0 = {"left": x, "right": x - w}.get(stim.anchorHoriz, x - w / 2)
    return x0, y - h / 2, x0 + w, y + h / 2


def _fit(stim: visual.TextStim, width: float, height: float) -> visual.TextStim:
    """The text made smaller until it fits its column (a word longer than the column) and its row (too many
    lines): it never reaches a neighbour."""
    for _ in range(12):
        x0, y0, x1, y1 = _extent(stim)
        if x1 - x0 <= width and y1 - y0 <= height:
            break
        stim.height = stim.height * max(0.7, 0.97 * min(width / (x1 - x0), height / (y1 - y0)))
        stim.setText(log=False)  # lay it out again now (PsychoPy would on the next draw)
    return stim
