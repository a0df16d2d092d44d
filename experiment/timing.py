"""Frame timing of movie playback: per-flip intervals, dropped frames against the refresh rate, rate checks.

A flip interval longer than 1.5 refresh periods means the display showed the previous image again:
``round(interval / period) - 1`` frames were dropped there. A flip is on time when no frame was dropped
before it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

LATE = 1.5  # an interval above LATE periods dropped at least one frame


@dataclass(frozen=True)
class FrameStats:
    refresh_hz: float  # the rate the frames were counted against
    paced: bool  # frames paced by the session's clock (no vsync, e.g. Xvfb) rather than by the display
    movie_fps: float
    movie_frames: int
    frames_shown: int  # distinct movie frames put on screen
    intervals: np.ndarray  # seconds between consecutive flips

    @property
    def flips(self) -> int:
        return len(self.intervals) + 1

    @property
    def dropped(self) -> int:
        period = 1.0 / self.refresh_hz
        late = self.intervals[self.intervals > LATE * period]
        return int(np.sum(np.maximum(np.rint(late / period) - 1, 1)))

    @property
    def on_time_share(self) -> float:
        """Share of flips that came one period after the previous one (the first flip counts as on time)."""
        if self.flips == 0:
            return 1.0
        late = int(np.sum(self.intervals > LATE / self.refresh_hz))
        return (self.flips - late) / self.flips

    @property
    def duration_s(self) -> float:
        return float(np.sum(self.intervals) + 1.0 / self.refresh_hz)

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
            "duration_s": self.duration_s,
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
    """One warning per movie frame rate that does not divide the refresh rate (frames would judder)."""
    return [
        f"movie frame rate {fps:g} fps does not divide the display's {refresh_hz:.2f} Hz: frames will be shown "
        "for unequal durations (judder); use a display rate that is a multiple of the movie rate"
        for fps in sorted(set(movie_fps))
        if flips_per_frame(fps, refresh_hz) is None
    ]
