"""What a session ran on, stored with each session (``sessions.environment``) and each run (an event): the
screen (its resolution, the window, the refresh), the display geometry (pixels per degree and what they came
from), the OS and host, the software versions and the protocol's hash, so that a lab can say afterwards on
which display and with which software every answer was given."""

from __future__ import annotations

import platform
import socket

from morphlab.experiment.protocol import Protocol


def describe(screen, protocol: Protocol, refresh_hz: float, paced: bool) -> dict:
    """The environment of a run in an open session window (`screens.ui.Screen`), as JSON types.

    ``geometry`` and ``pixels_per_degree`` are None where the protocol gives no geometry; ``movie_width_px`` and
    ``text_height_px`` are the sizes in degrees as drawn (None where not in degrees).
    """
    import psychopy

    import morphlab

    width, height = (int(v) for v in screen.win.size)
    geometry, display = screen.geometry, protocol.display
    return {
        "screen_px": list(screen.screen_px),  # the physical display's resolution (experiment.geometry)
        "window_px": [width, height],
        "fullscreen": bool(display.fullscreen),
        "refresh_hz": round(float(refresh_hz), 3),
        "paced": bool(paced),  # flips paced by the clock (no vsync), not locked to the display
        "geometry": None if geometry is None else geometry.as_dict(),
        "pixels_per_degree": None if geometry is None else round(geometry.pixels_per_degree, 4),
        "movie_width_deg": display.movie_width_deg,
        "movie_width_px": None if screen.movie_width_px is None else round(screen.movie_width_px, 2),
        "text_height_deg": display.text_height_deg,
        "text_height_px": None if screen.text_height is None else round(screen.text_height * height, 2),
        "os": platform.platform(),
        "host": socket.gethostname(),
        "python": platform.python_version(),
        "psychopy": psychopy.__version__,
        "morphlab": morphlab.__version__,
        "protocol_sha256": protocol.sha256,
    }
