"""Frame timing of movie playback: the schedule that keeps a movie's duration, and what each showing did.

Movie frame k is due from t0 + k/fps to t0 + (k+1)/fps (t0: the flip that showed frame 0); each refresh shows
the frame due for the larger part of its period, i.e. the frame whose due time is nearest the middle of the
refresh (`due_frame`). So a movie lasts its own duration at any refresh rate: on 75 Hz a 60 fps movie holds
every fourth frame for a second refresh, on 144 Hz frames alternate between two and three refreshes, and a
late flip is made up by skipping the frames whose time has passed. The blank after the movie is due at
t0 + frames/fps: a showing lasts the movie's duration within half a refresh period when no flip is late.

Counted per showing: frames shown, frames *skipped* (never on screen: shown + skipped = the movie's frames),
frames *held* (on screen for more refreshes than the schedule gave them), and flips that came late: an interval
longer than 1.5 refresh periods means the display showed the previous image again, ``round(interval / period)
- 1`` refreshes were missed there (``dropped``).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np

LATE = 1.5  # an interval above LATE periods missed at least one refresh
_TIE = 1e-6  # a refresh shared equally by two frames shows the earlier one (30 Hz: frames 0, 2, 4, ...)


def due_frame(refresh: int, fps: float, refresh_hz: float) -> int:
    """The movie frame due for the larger part of refresh number `refresh` (0: the first frame's); the frame
    count or more means the movie is over.

    >>> [due_frame(s, 60, 75) for s in range(6)], [due_frame(s, 60, 120) for s in range(5)]
    ([0, 1, 1, 2, 3, 4], [0, 0, 1, 1, 2])
    """
    return max(0, math.ceil((refresh + 0.5) * fps / refresh_hz - 1 - _TIE))


def planned_refreshes(frames: int, fps: float, refresh_hz: float) -> list[int]:
    """Refreshes the schedule gives each movie frame (0 for a frame it skips: a movie faster than the display).

    >>> planned_refreshes(8, 60, 75), sum(planned_refreshes(60, 60, 144)), planned_refreshes(4, 60, 30)
    ([1, 2, 1, 1, 1, 2, 1, 1], 144, [1, 0, 1, 0])
    """
    counts = [0] * frames
    refresh = 0
    while (k := due_frame(refresh, fps, refresh_hz)) < frames:
        counts[k] += 1
        refresh += 1
    return counts


def held_frames(shown: list[int], refreshes: list[int], frames: int, fps: float, refresh_hz: float) -> int:
    """Movie frames on screen for more refreshes than planned. shown: the frame of each flip; refreshes: the
    refresh number of each flip, one more for the blank after the movie."""
    actual = [0] * frames
    for k, start, end in zip(shown, refreshes, refreshes[1:], strict=False):
        actual[k] += end - start
    planned = planned_refreshes(frames, fps, refresh_hz)
    return sum(a > p for a, p in zip(actual, planned, strict=True) if a)


@dataclass(frozen=True)
class FrameStats:
    refresh_hz: float  # the rate the frames were counted against
    paced: bool  # frames paced by the session's clock (no vsync, e.g. Xvfb) rather than by the display
    movie_fps: float
    movie_frames: int
    frames_shown: int  # distinct movie frames put on screen
    intervals: np.ndarray  # seconds between consecutive flips, the last one ending at the blank after the movie
    held: int = 0  # frames on screen for more refreshes than planned

    @property
    def flips(self) -> int:
        return len(self.intervals) + 1

    @property
    def skipped(self) -> int:
        return self.movie_frames - self.frames_shown

    @property
    def dropped(self) -> int:
        period = 1.0 / self.refresh_hz
        late = self.intervals[self.intervals > LATE * period]
        return int(np.sum(np.maximum(np.rint(late / period) - 1, 1)))

    @property
    def on_time_share(self) -> float:
        """Share of flips that came one period after the previous one (the first flip counts as on time)."""
        late = int(np.sum(self.intervals > LATE / self.refresh_hz))
        return (self.flips - late) / self.flips

    @property
    def intended_s(self) -> float:
        return self.movie_frames / self.movie_fps

    @property
    def duration_s(self) -> float:
        """From the first frame's flip to the blank's."""
        return float(np.sum(self.intervals))

    def flag(self, max_error_s: float | None, max_skipped: int) -> str | None:
        """Why the showing's timing is off, or None. max_error_s None: one refresh period."""
        limit = 1.0 / self.refresh_hz if max_error_s is None else max_error_s
        error = self.duration_s - self.intended_s
        reasons = []
        if abs(error) > limit + 1e-9:
            reasons.append(
                f"lasted {self.duration_s:.4f} s, intended {self.intended_s:.4f} s "
                f"({error * 1000:+.1f} ms, more than {limit * 1000:.1f} ms)"
            )
        if self.skipped > max_skipped:
            reasons.append(f"{self.skipped} of {self.movie_frames} frames skipped (more than {max_skipped})")
        return "; ".join(reasons) or None

    def as_row(self) -> dict:
        """The trials-table columns of these statistics."""
        return {
            "refresh_hz": self.refresh_hz,
            "paced": int(self.paced),
            "movie_fps": self.movie_fps,
            "movie_frames": self.movie_frames,
            "frames_shown": self.frames_shown,
            "flips": self.flips,
            "dropped": self.dropped,
            "on_time_share": self.on_time_share,
            "intended_s": self.intended_s,
            "duration_s": self.duration_s,
            "held": self.held,
            "skipped": self.skipped,
            "flip_intervals": json.dumps([round(float(v), 6) for v in self.intervals]),
        }


def flips_per_frame(fps: float, refresh_hz: float) -> int | None:
    """Refresh periods per movie frame when the movie rate divides the refresh rate (within 1 %), else None.

    >>> flips_per_frame(30, 60), flips_per_frame(60, 59.95), flips_per_frame(25, 60)
    (2, 1, None)
    """
    ratio = refresh_hz / fps
    n = round(ratio)
    return n if n >= 1 and abs(ratio - n) <= 0.01 * n else None


def rate_warnings(refresh_hz: float, movie_fps: list[float]) -> list[str]:
    """One warning per movie frame rate that does not divide the refresh rate (frames held unequally)."""
    return [
        f"movie frame rate {fps:g} fps does not divide the display's {refresh_hz:.2f} Hz: the movies keep their "
        "duration, frames are shown for unequal numbers of refreshes (slight judder); a display rate that is a "
        "multiple of the movie rate shows every frame equally long"
        for fps in sorted(set(movie_fps))
        if flips_per_frame(fps, refresh_hz) is None
    ]
