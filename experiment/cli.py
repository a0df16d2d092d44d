"""`morphlab session run|export`: run a lab session from a protocol and a built stimulus set; export its data."""

from __future__ import annotations

import argparse
import sys


def register(jobs) -> None:
    p = jobs.add_parser(
        "session",
        help="run a lab session (PsychoPy): ratings and free reports",
        description="Run a lab session from a protocol and a built stimulus set; every answer goes to "
        "SQLite the moment it is given. Export the database as tidy and wide CSV.",
        epilog="example: morphlab session run protocols/session_paper.toml --stimuli stimset/ --participant P01\n"
        "example: morphlab session export sessions.db --out export/",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = p.add_subparsers(dest="session_command", metavar="COMMAND", required=True)
    r = sub.add_parser(
        "run",
        help="run (or resume) one participant's session",
        description="Participant information comes from --info options or, where a required field is "
        "missing, from a dialog. Escape asks whether to end; a session that ended early or crashed "
        "continues at the first unanswered trial with --resume.",
        epilog="example: morphlab session run protocols/session_paper.toml --stimuli stimset/ --participant P01 "
        "--info group=naive --info age=27\n"
        "example (no participant, simulated answers): xvfb-run -a morphlab session run "
        "protocols/session_demo.toml --stimuli demo_out/stimuli --participant SIM01 --simulate",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    r.add_argument("protocol", help="session protocol TOML (e.g. protocols/session_paper.toml)")
    r.add_argument("--stimuli", required=True, help="stimulus set folder (holds manifest.json)")
    r.add_argument("--db", default="sessions.db", help="session database (SQLite; default: sessions.db)")
    r.add_argument("--participant", help="pseudonymous participant id (asked in a dialog when absent)")
    r.add_argument(
        "--info", action="append", default=[], metavar="NAME=VALUE", help="a participant field, e.g. group=expert"
    )
    r.add_argument("--resume", action="store_true", help="continue the participant's unfinished session")
    r.add_argument(
        "--simulate",
        action="store_true",
        help="a simulated observer answers (scripted run; data marked simulated = yes)",
    )
    r.add_argument("--seed", type=int, default=0, help="seed of the simulated observer (default 0)")
    r.set_defaults(run=_run)
    e = sub.add_parser(
        "export",
        help="write a session database as tidy CSV and one wide CSV per session",
        epilog="example: morphlab session export sessions.db --out export/",
    )
    e.add_argument("db", help="session database (read only)")
    e.add_argument("--out", required=True, help="output folder (new, empty, or of an earlier export)")
    e.add_argument("--force", action="store_true", help="replace other files in the output folder (never the database)")
    e.set_defaults(run=_export)


def _run(args) -> int:
    import shlex

    from morphlab.experiment.session import prepare, run

    prep = prepare(
        args.protocol, args.stimuli, args.db, args.participant, args.info, args.resume, args.simulate, args.seed
    )
    if prep is None:
        print("morphlab session: cancelled in the participant dialog; nothing stored", file=sys.stderr)
        return 1
    try:
        status = run(prep)
        rows = prep.db.trials(prep.session)
    finally:
        prep.close()  # the database closed, the session's lock released (also when the session stopped)
    done = sum(r.done is not None for r in rows)
    print(f"session of {prep.participant}: {status}, {done} of {len(rows)} trials done, data in {prep.db.path}")
    if status != "completed":
        again = ["morphlab", "session", "run", args.protocol, "--stimuli", args.stimuli, "--db", args.db]
        again += ["--participant", prep.participant, "--resume"]
        again += ["--simulate", "--seed", str(args.seed)] if args.simulate else []
        print(f"continue with: {shlex.join(again)}")
    return 0


def _export(args) -> int:
    from morphlab.experiment.export import export

    paths = export(
        args.db, args.out, args.force, log=lambda line: print(f"morphlab session export: {line}", file=sys.stderr)
    )
    for p in paths:
        print(p)
    return 0
