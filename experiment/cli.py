"""`morphlab session ...`: run a lab session from a protocol and a built stimulus set."""

from __future__ import annotations

import argparse
import sys


def register(jobs) -> None:
    p = jobs.add_parser(
        "session",
        help="run a lab session (PsychoPy): ratings and free reports",
        description="Run a lab session from a protocol and a built stimulus set; responses "
        "go to SQLite, one row per answer, written at once.",
        epilog="example: morphlab session protocols/kata.toml --stimuli stimset/ --participant P01",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.set_defaults(run=_run)


def _run(args) -> int:
    print("morphlab session: not implemented yet", file=sys.stderr)
    return 2
