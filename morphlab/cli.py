"""The `morphlab` console command: one subcommand per job (stimuli, session, analyze), data, protocol and demo.

Only argument parsers live at this level; each command imports the numeric stack when it runs, so that
`morphlab --help` answers at once.
"""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING, Any, NoReturn

from morphlab.analysis import cli as analysis_cli
from morphlab.data import cli as data_cli
from morphlab.errors import InputError
from morphlab.experiment import cli as experiment_cli
from morphlab.schema import cli as schema_cli
from morphlab.stimuli import cli as stimuli_cli

if TYPE_CHECKING:
    from argparse import _SubParsersAction


def _register_demo(jobs: _SubParsersAction[Parser]) -> None:
    p = jobs.add_parser(
        "demo",
        help="run the whole chain on the built-in example (no external data)",
        description="Run morphlab on its built-in procedural walk and limp: BVH export checked "
        "by loading it back, the five morphing methods at equal weights, physical and "
        "artifact validation, and the paper's analysis plan on simulated observers "
        "(HTML report).",
        epilog="example: morphlab demo --out demo_out",
    )
    p.add_argument(
        "--out",
        default="demo_out",
        help="output folder: new, empty, or an earlier demo's, whose files it replaces (default: demo_out)",
    )
    p.add_argument("--force", action="store_true", help="replace whatever the output folder holds")
    p.set_defaults(run=_demo)


def _demo(args: argparse.Namespace) -> int:
    from morphlab.demo import run

    return run(args)


class Parser(argparse.ArgumentParser):
    """argparse with its usage errors on one line (exit code 2), like every other bad-input error of morphlab;
    the usage itself is one --help away. Subcommand parsers are of this class too (argparse copies it)."""

    def set_defaults(self, **kwargs: Any) -> None:
        if "run" in kwargs:  # the command's name, for its error messages (see main)
            kwargs.setdefault("command", self.prog)
        super().set_defaults(**kwargs)

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="morphlab",
        description="Psychophysics platform for synthesized human motion: regenerate stimuli, "
        "run lab sessions, analyse the results.",
        epilog="example: morphlab demo --out demo_out",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    jobs = parser.add_subparsers(dest="job", metavar="JOB", required=True)
    stimuli_cli.register(jobs)
    experiment_cli.register(jobs)
    analysis_cli.register(jobs)
    data_cli.register(jobs)
    schema_cli.register(jobs)
    _register_demo(jobs)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run one command; bad input anywhere in it (InputError) is one line on stderr and exit code 2."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except InputError as exc:
        print(f"{args.command}: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
