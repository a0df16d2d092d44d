"""What a session ran on, stored with each session (``sessions.environment``) and each run (an event): the
screen, its refresh, the OS and host, the software versions and the protocol's hash, so that a lab can say
afterwards on which display and with which software every answer was given."""

from __future__ import annotations

import platform
import socket

from morphlab.experiment.protocol import Protocol


def describe(screen, protocol: Protocol, refresh_hz: float, paced: bool) -> dict:
    """The environment of a run in an open session window (`screens.ui.Screen`)."""
    import psychopy

    import morphlab

    width, height = (int(v) for v in screen.win.size)
    return {
        "window_px": [width, height],
        "fullscreen": bool(protocol.display.fullscreen),
        "refresh_hz": round(float(refresh_hz), 3),
        "paced": bool(paced),  # flips paced by the clock (no vsync), not locked to the display
        "os": platform.platform(),
        "host": socket.gethostname(),
        "python": platform.python_version(),
        "psychopy": psychopy.__version__,
        "morphlab": morphlab.__version__,
        "protocol_sha256": protocol.sha256,
    }
