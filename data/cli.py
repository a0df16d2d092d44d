"""`morphlab data list|fetch`: the public motion-capture datasets the study protocols use, by name."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from argparse import _SubParsersAction

    from morphlab.cli import Parser

DEST_HELP = (
    "the folder to download into (default: the user's data folder, see 'morphlab data list'); mocap: paths look "
    "there when MORPHLAB_MOCAP_DIR names it"
)


def register(jobs: _SubParsersAction[Parser]) -> None:
    p = jobs.add_parser(
        "data",
        help="list and download the public motion capture the study protocols use",
        description="The public datasets behind the protocols' mocap:<dataset>/<file> paths (CMU subject 135, "
        "the Bandai-Namco walks, the Hachaj kata pairs, the c3d.org samples): each file at a pinned commit of its "
        "public repository, with its SHA-256. A path mocap:<dataset>/<file> is looked up in $MORPHLAB_MOCAP_DIR "
        "(if set), then in the folder 'data fetch' downloads into by default.",
        epilog="example: morphlab data list\n"
        "example: morphlab data fetch hachaj_kata_pairs bandai_namco --accept-terms",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = p.add_subparsers(dest="data_command", metavar="COMMAND", required=True)
    lst = sub.add_parser(
        "list",
        help="the datasets, their files, sizes, licences, and which are downloaded",
        description="Every dataset of the registry with its licence, source and files; each file's size and "
        "state in the folder: cached (there and verified by its SHA-256), missing, or changed (a file of that "
        "name that is not the registry's).",
        epilog="example: morphlab data list\nexample: morphlab data list --dest ~/mocap",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    lst.add_argument("--dest", metavar="DIR", help="the folder to look in (default: the download folder)")
    lst.set_defaults(run=_list)
    f = sub.add_parser(
        "fetch",
        help="download datasets by name, verified",
        description="Download the named datasets into DIR/<dataset>/<file>. Each dataset's licence and terms are "
        "shown first; those that are non-commercial or unclear (all four datasets) need --accept-terms. Every "
        "file is checked against its SHA-256 before it takes its name: a download that breaks off or differs is "
        "removed and refused, and a rerun continues with the files still missing. A file already there is "
        "verified and kept; one of that name that is not the registry's is refused, never replaced.",
        epilog="example: morphlab data fetch hachaj_kata_pairs --accept-terms\n"
        "example: morphlab data fetch cmu_asfamc bandai_namco hachaj_kata_pairs c3d_org_samples --accept-terms "
        "--dest ~/mocap   (then: export MORPHLAB_MOCAP_DIR=~/mocap)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    f.add_argument("names", nargs="+", metavar="NAME", help="a dataset (see 'morphlab data list')")
    f.add_argument("--dest", metavar="DIR", help=DEST_HELP)
    f.add_argument(
        "--accept-terms",
        action="store_true",
        help="accept the shown terms of datasets that are non-commercial or unclear",
    )
    f.set_defaults(run=_fetch)


def _list(args: argparse.Namespace) -> int:
    from pathlib import Path

    from morphlab.data.fetch import listing
    from morphlab.data.registry import cache_dir, load_registry

    print(listing(load_registry(), Path(args.dest) if args.dest is not None else cache_dir()), end="")
    return 0


def _fetch(args: argparse.Namespace) -> int:
    from morphlab.data.fetch import fetch

    fetch(args.names, args.dest, accept_terms=args.accept_terms)
    return 0
