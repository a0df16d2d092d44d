"""`morphlab protocol`: check study files (`check`) and print a format's JSON Schema (`schema`).

The command spans every stage's files, so it lives with the schema layer rather than with one stage; like the
other commands, only its parser loads with `morphlab --help`.
"""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

from morphlab.schema import KINDS  # the models load when a command runs

if TYPE_CHECKING:
    from argparse import _SubParsersAction

    from morphlab.cli import Parser


def register(jobs: _SubParsersAction[Parser]) -> None:
    p = jobs.add_parser(
        "protocol",
        help="check study files against their schema and what they point at; print a format's JSON Schema",
        description="Study files (morph and stimulus-set protocols, session protocols, analysis plans, "
        "segmentation files) checked against their schema and what they point at, and their JSON Schemas.",
        epilog="example: morphlab protocol check protocols/session_paper.toml --stimuli sets/kata",
    )
    sub = p.add_subparsers(dest="protocol_job", metavar="ACTION", required=True)
    c = sub.add_parser(
        "check",
        help="validate files: their fields, and the files, stimuli and data they name",
        description="Recognise each file's kind by its tables, validate it, and check what it points at: "
        "prototype and segmentation files exist and match (frames, rates, primitive counts), a session's "
        "stimulus ids exist in the sets given with --stimuli, a plan's columns, blocks, scales and levels exist "
        "in the data given with --data. One line per file: what was checked (stdout) or the first problem "
        "(stderr); exit code 2 if any file has one.",
        epilog="example: morphlab protocol check protocols/*.toml --stimuli sets/kata --stimuli sets/locomotion",
    )
    c.add_argument("files", nargs="+", metavar="FILE", help="study files (.toml)")
    c.add_argument(
        "--stimuli",
        action="append",
        default=[],
        metavar="SET",
        help="a built stimulus set whose ids a session protocol names (repeatable)",
    )
    c.add_argument("--data", metavar="FILE", help="tidy responses (CSV or session database) for an analysis plan")
    c.set_defaults(run=_check)
    s = sub.add_parser(
        "schema",
        help="print the JSON Schema of a format",
        description="Print the JSON Schema (draft 2020-12) of a study file format, as protocols/schemas/ holds "
        "it for editors with TOML schema support (Taplo / Even Better TOML: a '#:schema' line names it).",
        epilog="example: morphlab protocol schema plan > plan.schema.json",
    )
    s.add_argument("kind", choices=list(KINDS), metavar="KIND", help=f"one of {', '.join(KINDS)}")
    s.set_defaults(run=_schema)


def _check(args: argparse.Namespace) -> int:
    from morphlab.errors import InputError
    from morphlab.schema.check import check_file

    failed = False
    kinds = set()
    for name in args.files:
        try:
            checked = check_file(name, tuple(args.stimuli), args.data)
        except InputError as exc:
            print(f"{args.command}: {exc}", file=sys.stderr)
            failed = True
            continue
        kinds.add(checked.kind)
        print(f"{checked.path}: {checked.summary}")
    for option, value, kind, what in (("--stimuli", args.stimuli, "session", "session protocol"),
                                      ("--data", args.data, "plan", "analysis plan")):  # fmt: skip
        if value and kind not in kinds and not failed:
            print(f"{args.command}: {option}: given, but no file checked is a {what}", file=sys.stderr)
            failed = True
    return 2 if failed else 0


def _schema(args: argparse.Namespace) -> int:
    from morphlab.schema import schema_text

    sys.stdout.write(schema_text(args.kind))
    return 0
