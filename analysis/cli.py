"""`morphlab analyze PLAN --data FILE --out DIR`: run an analysis plan on tidy responses, write tables and report."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from morphlab.errors import InputError


def register(jobs) -> None:
    p = jobs.add_parser(
        "analyze",
        help="run the ANOVAs of an analysis plan on response data",
        description="Run every analysis of a plan on tidy response data (CSV or SQLite, "
        "format in analysis/README.md) and write CSV tables, tables.txt, "
        "figures and a self-contained report.html.",
        epilog="example: morphlab analyze protocols/paper_analysis.toml --data responses.csv --out results/\n"
        "example: morphlab analyze protocols/paper_analysis.toml --simulate --out sim/ --power 10000",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("plan", help="analysis plan TOML (e.g. protocols/paper_analysis.toml)")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--data", help="tidy responses: .csv, or .db/.sqlite with a 'responses' table")
    src.add_argument(
        "--simulate",
        action="store_true",
        help="simulate observers in the paper's design (labelled SIMULATED) and analyse them",
    )
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--coding", help="manual coding CSV of the free reports (compared with the keyword coding)")
    p.add_argument("--metrics", help="per-stimulus metrics CSV (stimulus column + numeric metric columns)")
    p.add_argument(
        "--power",
        type=int,
        default=0,
        metavar="N",
        help="also estimate the power of every test from N simulated studies (e.g. 10000)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of --simulate and --power (default 0)")
    p.set_defaults(run=_run)


def _run(args) -> int:
    from morphlab.analysis.run import analyze
    from morphlab.analysis.simulate import simulate_study, write_study

    try:
        data, coding, metrics = args.data, args.coding, args.metrics
        if args.simulate:
            paths = write_study(simulate_study(args.seed), Path(args.out) / "data")
            data, coding, metrics = paths["responses"], coding or paths["coding"], metrics or paths["metrics"]
        path = analyze(args.plan, data, args.out, coding=coding, metrics=metrics, power_sims=args.power, seed=args.seed)
    except InputError as exc:
        print(f"morphlab analyze: {exc}", file=sys.stderr)
        return 2
    print(f"report: {path}")
    return 0
