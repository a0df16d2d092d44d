"""`morphlab analyze PLAN --data FILE --out DIR`: run an analysis plan on tidy responses, write tables and report."""

from __future__ import annotations

import argparse
import sys

MAX_POWER = 1_000_000  # = analysis.power.MAX_SIMS (not imported: `morphlab --help` stays free of numpy)
INCLUDE = ("test", "simulated", "flagged")  # = analysis.exclusions.INCLUDE (not imported, as above)


def _count(text: str) -> int:
    """--power: a whole number of simulated studies 0..MAX_POWER."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number of simulated studies, found {text!r}") from None
    if not 0 <= n <= MAX_POWER:
        raise argparse.ArgumentTypeError(f"expected 0..{MAX_POWER:,} simulated studies, found {n}")
    return n


def _seed(text: str) -> int:
    """--seed: a whole number >= 0 (numpy's generators take no negative seeds)."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 0, found {text!r}") from None
    if n < 0:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 0, found {n}")
    return n


def _include(text: str) -> frozenset[str]:
    """--include: a comma list of what is left out by default but analysed here."""
    names = [n.strip() for n in text.split(",")]
    bad = [n for n in names if n not in INCLUDE]
    if bad:
        raise argparse.ArgumentTypeError(f"expected a comma list of {', '.join(INCLUDE)}, found {bad[0]!r}")
    return frozenset(names)


def register(jobs) -> None:
    p = jobs.add_parser(
        "analyze",
        help="run the analyses of a plan (ANOVAs, mixed models) on response data",
        description="Run every analysis of a plan on tidy response data (CSV or SQLite, "
        "format in analysis/README.md) and write CSV tables, tables.txt, "
        "figures and a self-contained report.html into an output folder of its own "
        "(a re-run replaces the earlier run's files; other files are refused without --force).",
        epilog="example: morphlab analyze protocols/paper_analysis.toml --data responses.csv --out results/\n"
        "example: morphlab analyze protocols/paper_analysis.toml --data labA.db --data labB.db --out results/\n"
        "example: morphlab analyze protocols/paper_analysis.toml --simulate --out sim/ --power 10000\n\n"
        "Left out by default (each named on stderr and in the report): participants of 'session run --test' "
        "sessions, simulated observers beside real participants, and what the plan's [exclude] table names; "
        "--include test,simulated,flagged analyses them.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("plan", help="analysis plan TOML (e.g. protocols/paper_analysis.toml)")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument(
        "--data",
        action="append",
        metavar="FILE",
        help="tidy responses: .csv, or .db/.sqlite with a 'responses' table; repeat it for several files analysed "
        "together (one per lab computer; a participant may be in one file only)",
    )
    src.add_argument(
        "--simulate",
        action="store_true",
        help="simulate observers in the paper's design (labelled SIMULATED) and analyse them",
    )
    p.add_argument("--out", required=True, help="output folder (new, empty, or of an earlier analyze run)")
    p.add_argument("--force", action="store_true", help="replace whatever the output folder holds")
    p.add_argument("--coding", help="manual coding CSV of the free reports (compared with the keyword coding)")
    p.add_argument(
        "--metrics",
        help="per-stimulus metrics: a CSV (stimulus column + numeric metric columns), or a built stimulus set "
        "(folder or manifest.json) whose stored metrics are read",
    )
    p.add_argument(
        "--power",
        type=_count,
        default=0,
        metavar="N",
        help=f"also estimate the power of every test from N simulated studies (e.g. 10000; at most {MAX_POWER:,})",
    )
    p.add_argument("--seed", type=_seed, default=0, help="seed (>= 0) of --simulate and --power (default 0)")
    p.add_argument(
        "--include",
        type=_include,
        action="append",
        default=[],
        metavar="WHAT",
        help="analyse what is left out by default, a comma list of: test (participants of --test sessions), "
        "simulated (simulated observers beside real participants), flagged (answers of flagged movie showings "
        "that the plan's exclude.flagged_trials leaves out)",
    )
    # one line on stderr for every usage error, like the InputErrors below (the usage is in --help)
    p.error = lambda message: p.exit(2, f"morphlab analyze: {message} (see morphlab analyze --help)\n")
    p.set_defaults(run=_run)


def _run(args) -> int:
    from morphlab.analysis.run import analyze
    from morphlab.analysis.simulate import simulate_study

    def note(line: str) -> None:
        print(f"morphlab analyze: {line}", file=sys.stderr)

    data = simulate_study(args.seed) if args.simulate else args.data
    path = analyze(
        args.plan,
        data,
        args.out,
        coding=args.coding,
        metrics=args.metrics,
        power_sims=args.power,
        seed=args.seed,
        force=args.force,
        include=frozenset().union(*args.include),
        log=note,
    )
    print(f"report: {path}")
    return 0
