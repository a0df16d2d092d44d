"""`morphlab session run|orders|export|merge|status|serve|web-participant|export-web|import-jatos`: run a lab session
from a protocol and a built stimulus set, print the participants' planned orders, export, merge and list the data,
serve the session to browsers, answer a served session as a scripted browser participant, export it as a JATOS
study and import the JATOS study's results."""

from __future__ import annotations

import argparse
import sys

LIST_HELP = (
    "the list (row of the protocol's orders) to use, 0 .. lists - 1; default: a stable hash of the participant id, "
    "so every lab computer gives a participant the same list"
)


def register(jobs) -> None:
    p = jobs.add_parser(
        "session",
        help="run a lab session (PsychoPy): ratings and free reports",
        description="Run a lab session from a protocol and a built stimulus set, or serve it to participants' "
        "browsers; every answer goes to SQLite the moment it is given. Export the database as tidy and wide CSV.",
        epilog="example: morphlab session run protocols/session_paper.toml --stimuli stimset/ --participant P01\n"
        "example: morphlab session orders protocols/session_paper.toml --stimuli stimset/ --participants P01 P02\n"
        "example: morphlab session export sessions.db --out export/\n"
        "example (participants' browsers): morphlab session serve protocols/session_demo.toml --stimuli stimset/ "
        "--db web.db",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = p.add_subparsers(dest="session_command", metavar="COMMAND", required=True)
    r = sub.add_parser(
        "run",
        help="run (or resume) one participant's session",
        description="Participant information comes from --info options or, where a required field is "
        "missing, from a dialog. Escape asks whether to end; a session that ended early or crashed "
        "continues at the first unanswered trial with --resume (the command to continue it is printed). The order "
        "(the protocol's list for the participant) depends on the participant id alone, or on --list.\n\n"
        "exit status: 0 completed; 1 cancelled in the participant dialog, nothing stored; 2 bad input, or a session "
        "stopped by an error (one line on stderr; resumable); 3 ended early by the participant (Escape), resumable "
        "with --resume",
        epilog="example: morphlab session run protocols/session_paper.toml --stimuli stimset/ --participant P01 "
        "--info group=naive --info age=27\n"
        "example (no participant, simulated answers): xvfb-run -a morphlab session run "
        "protocols/session_demo.toml --stimuli demo_out/stimuli --participant SIM01 --simulate",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    r.add_argument("protocol", help="session protocol TOML (e.g. protocols/session_paper.toml)")
    r.add_argument(
        "--stimuli",
        required=True,
        action="append",
        metavar="SET",
        help="stimulus set folder (holds manifest.json); once per set where the protocol's movies come from several",
    )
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
    r.add_argument("--list", type=int, metavar="N", help=LIST_HELP)
    r.add_argument(
        "--test",
        action="store_true",
        help="a test of the setup, not a participant: the session and its answers are marked test = yes, and "
        "analyze leaves them out",
    )
    r.set_defaults(run=_run)
    o = sub.add_parser(
        "orders",
        help="print the order each participant's session would have (reads only)",
        description="Print each participant's list (the row of the protocol's Latin squares, or the random draw) "
        "and trial list, practice movies marked (p), as run would plan them; nothing is written.",
        epilog="example: morphlab session orders protocols/session_paper.toml --stimuli stimset/ --participants "
        "P01 P02 P03 --csv",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    o.add_argument("protocol", help="session protocol TOML")
    o.add_argument("--stimuli", required=True, action="append", metavar="SET", help="stimulus set folder, once per set")
    o.add_argument("--participants", required=True, nargs="+", metavar="ID", help="participant ids")
    o.add_argument("--list", type=int, metavar="N", help=LIST_HELP)
    o.add_argument("--csv", action="store_true", help="CSV, one row per showing, instead of a table")
    o.set_defaults(run=_orders)
    e = sub.add_parser(
        "export",
        help="write session databases as tidy CSV, one wide CSV, the sessions, events and a codebook",
        epilog="example: morphlab session export sessions.db --out export/\n"
        "example (two lab computers): morphlab session export labA.db labB.db --out export/",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    e.add_argument("db", nargs="+", help="session database(s) (read only); several are merged as by 'session merge'")
    e.add_argument("--out", required=True, help="output folder (new, empty, or of an earlier export)")
    e.add_argument("--force", action="store_true", help="replace other files in the output folder (never the database)")
    e.set_defaults(run=_export)
    m = sub.add_parser(
        "merge",
        help="merge the session databases of several lab computers into one",
        description="Copy every session of the databases into a new one: sessions numbered anew in the order "
        "given, each keeping its origin (database and session number); a participant found in two databases is "
        "refused unless it is the same session (then the copy with more trials done, then more answers, is kept), "
        "and databases of different studies (protocol names) or of other stimulus sets for the same protocol are "
        "refused. The inputs are only read.",
        epilog="example: morphlab session merge labA.db labB.db --out study.db",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    m.add_argument("db", nargs="+", help="session databases (read only)")
    m.add_argument("--out", required=True, help="the merged database (a new file; --force replaces one)")
    m.add_argument("--force", action="store_true", help="replace an existing --out database (never an input)")
    m.set_defaults(run=_merge)
    st = sub.add_parser(
        "status",
        help="list a database's participants, their sessions' state and flagged trials (reads only)",
        epilog="example: morphlab session status sessions.db",
    )
    st.add_argument("db", nargs="+", help="session database(s) (read only)")
    st.add_argument("--csv", action="store_true", help="CSV, one row per session, instead of a table")
    st.set_defaults(run=_status)
    w = sub.add_parser(
        "serve",
        help="serve the session to participants' browsers (jsPsych; online studies on the lab's own server)",
        description="Serve the protocol's session as a web page: participants open http://HOST:PORT/?participant=ID "
        "(or the protocol's [web] participant_param, e.g. PROLIFIC_PID). The same protocol, sets, trial orders and "
        "database tables as 'session run'; every answer is committed before the next page shows, reopening the link "
        "resumes, a completed participant cannot start again. jsPsych 8 comes from npm (scripts/setup.sh installs it "
        "into .web/). Listens on loopback by default: on the internet put it behind a reverse proxy with TLS.\n\n"
        "exit status: 0 stopped (Ctrl-C); 2 bad input (one line on stderr)",
        epilog="example: morphlab session serve protocols/session_demo.toml --stimuli demo_out/stimuli --db web.db\n"
        "example (behind a proxy on this host): morphlab session serve protocols/session_paper.toml --stimuli kata/ "
        "--stimuli loco/ --db study.db --port 8000 --forwarded-allow-ips 127.0.0.1 --admin-token-file token.txt",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    w.add_argument("protocol", help="session protocol TOML")
    w.add_argument("--stimuli", required=True, action="append", metavar="SET", help="stimulus set folder, once per set")
    w.add_argument("--db", default="sessions.db", help="session database (SQLite; default: sessions.db)")
    w.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1: this computer only)")
    w.add_argument("--port", type=int, default=8000, help="port (default 8000)")
    w.add_argument("--jspsych", metavar="DIR", help="npm folder holding jsPsych (default: the checkout's .web)")
    w.add_argument(
        "--admin-token-file",
        metavar="FILE",
        help="enables /admin/status and /admin/db for requests with 'Authorization: Bearer TOKEN' (the file's "
        "first line, at least 16 characters)",
    )
    w.add_argument("--test", action="store_true", help="sessions begun are tests of the setup (marked test = yes)")
    w.add_argument("--max-body", type=int, metavar="BYTES", help="largest request body (default 65536)")
    w.add_argument("--rate", type=int, metavar="N", help="requests per client and minute (default 600)")
    w.add_argument(
        "--forwarded-allow-ips",
        metavar="IPS",
        help="the reverse proxy's addresses, comma-separated: its X-Forwarded-For names the client",
    )
    w.set_defaults(run=_serve)
    j = sub.add_parser(
        "export-web",
        help="write the browser session as a static study folder for JATOS (jsPsych, jatos.js)",
        description="Write the protocol's browser session as a JATOS study component: a new folder with the page, "
        "jsPsych, the sets' movies and the study plan (the lab session's trial lists of the participants). "
        "Participants open the JATOS study link with ?participant=ID (or the protocol's [web] participant_param); "
        "results come back with 'session import-jatos'. --participants N issues N ids and prints them; without "
        "participants the page takes any id of the protocol's pattern (fixed or Latin orders only).\n\n"
        "exit status: 0 written; 2 bad input (one line on stderr)",
        epilog="example: morphlab session export-web protocols/session_demo.toml --stimuli demo_out/stimuli "
        "--out jatos_study --participants 40 --jzip jatos_study.jzip > ids.txt",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    j.add_argument("protocol", help="session protocol TOML")
    j.add_argument("--stimuli", required=True, action="append", metavar="SET", help="stimulus set folder, once per set")
    j.add_argument("--out", required=True, help="the study folder to make (must not exist)")
    who = j.add_mutually_exclusive_group()
    who.add_argument("--participants", type=int, metavar="N", help="issue N participant ids (printed, one a line)")
    who.add_argument("--participant-ids", metavar="FILE", help="the participants' ids, one a line")
    j.add_argument("--jzip", metavar="FILE", help="also write JATOS's study archive (.jzip) to import in JATOS")
    j.add_argument("--jspsych", metavar="DIR", help="npm folder holding jsPsych (default: the checkout's .web)")
    j.set_defaults(run=_export_web)
    ij = sub.add_parser(
        "import-jatos",
        help="store the results of a JATOS study (session export-web) in a session database",
        description="Read JATOS's exported result data (text, or a .jrzip results archive) of a study made by "
        "'session export-web' and store it in the session database as 'session serve' stores its answers. Checked "
        "first, nothing stored when refused: another protocol, movies whose sha256 is not the set's, conflicting "
        "duplicates. Importing a file again adds nothing.\n\n"
        "exit status: 0 imported; 2 bad input (one line on stderr)",
        epilog="example: morphlab session import-jatos jatos_results.txt --protocol protocols/session_demo.toml "
        "--stimuli demo_out/stimuli --db web.db",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ij.add_argument("results", help="JATOS's exported result data (.txt) or results archive (.jrzip)")
    ij.add_argument("--protocol", required=True, help="the session protocol TOML the study was exported from")
    ij.add_argument(
        "--stimuli", required=True, action="append", metavar="SET", help="stimulus set folder, once per set"
    )
    ij.add_argument("--db", default="sessions.db", help="session database (SQLite; default: sessions.db)")
    ij.set_defaults(run=_import_jatos)
    wp = sub.add_parser(
        "web-participant",
        help="a scripted participant in headless Chromium answering a served session (tests and demos)",
        description="Open the session link in Chromium (Playwright with the system's chromium) and answer every "
        "page of the real page to its completion page: the participant form, the texts, the movies, the rating "
        "scales and free reports, as the lab's simulated observer ('session run --simulate') answers. Prints one "
        "line: the participant, the trials answered and the seconds. A participant stopped part-way continues "
        "where it stopped when run again. The browser tells the page it is automated (navigator.webdriver), so "
        "the server marks the participant simulated (simulated = yes), as the lab marks its simulated observers.\n\n"
        "exit status: 0 the session complete; 2 bad input (one line on stderr): the server cannot be reached, the "
        "page is not a morphlab session, the participant completed it already, the page refused",
        epilog="example: morphlab session web-participant 'http://127.0.0.1:8000/?participant=SIM01' --simulate\n"
        "example (a link without an id; watch it): xvfb-run -a morphlab session web-participant "
        "http://127.0.0.1:8000/ --simulate --participant SIM02 --seed 3 --headed",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    wp.add_argument("url", help="the session link, e.g. 'http://127.0.0.1:8000/?participant=SIM01'")
    wp.add_argument("--simulate", action="store_true", help="the lab's simulated observer answers (required)")
    wp.add_argument("--participant", help="the participant id where the link names none (typed into the form)")
    wp.add_argument("--seed", type=int, default=0, help="seed of the simulated observer (default 0)")
    wp.add_argument("--headed", action="store_true", help="show the browser window (default: headless)")
    wp.set_defaults(run=_web_participant)


def _run(args) -> int:
    import shlex

    from morphlab.experiment.session import prepare, run
    from morphlab.extras import require

    require("session", "a lab session")

    prep = prepare(
        args.protocol,
        args.stimuli,
        args.db,
        args.participant,
        args.info,
        args.resume,
        args.simulate,
        args.seed,
        args.list,
        args.test,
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
        again = ["morphlab", "session", "run", args.protocol, *(a for s in args.stimuli for a in ("--stimuli", s))]
        again += ["--db", args.db, "--participant", prep.participant, "--resume"]
        again += ["--test"] if args.test else []
        again += ["--simulate", "--seed", str(args.seed)] if args.simulate else []
        again += ["--list", str(args.list)] if args.list is not None else []
        print(f"continue with: {shlex.join(again)}")
    return 0 if status == "completed" else 3  # escaped: ended early by the participant, resumable


def _orders(args) -> int:
    import csv
    import io
    import os

    from morphlab.experiment.participant import check_id
    from morphlab.experiment.protocol import read_protocol
    from morphlab.experiment.stimuli import open_stimuli
    from morphlab.experiment.trials import assign_list, plan_trials
    from morphlab.output import spreadsheet_safe

    protocol = read_protocol(args.protocol)
    stimset = open_stimuli(args.stimuli, verify=False)  # the plan needs ids and blocks; run checks the movies
    ids = [check_id(protocol, p, "--participants") for p in args.participants]
    rows = [assign_list(protocol, p, args.list) for p in ids]
    plans = [(p, row, plan_trials(protocol, stimset, row)) for p, row in zip(ids, rows, strict=True)]
    out = io.StringIO()
    if args.csv:
        writer = csv.writer(out, lineterminator="\r\n")
        writer.writerow(["participant", "list", "seq", "block", "trial", "stimulus", "repetition", "practice"])
        for p, row, trials in plans:
            for t in trials:
                trial = "" if t.trial is None else t.trial
                cells = [p, row, t.seq, t.block, trial, t.stimulus.id, t.repetition, int(t.practice)]
                writer.writerow([spreadsheet_safe(c) for c in cells])
    else:
        width = max(len("participant"), *(len(p) for p in ids))
        out.write(f"{'participant':<{width}}  {'list':>7}  order ((p): practice, #k: k-th showing)\n")
        for p, row, trials in plans:
            blocks: dict[str, list[str]] = {}
            for t in trials:
                mark = "(p)" if t.practice else f"#{t.repetition}" if t.repetition > 1 else ""
                blocks.setdefault(t.block, []).append(t.stimulus.id + mark)
            order = " | ".join(f"{b}: {' '.join(movies)}" for b, movies in blocks.items())
            out.write(f"{p:<{width}}  {row:>7}  {order}\n")
    try:
        sys.stdout.write(out.getvalue())
        sys.stdout.flush()
    except BrokenPipeError:  # e.g. piped into head: the reader has what it wanted
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return 0


def _export(args) -> int:
    from morphlab.experiment.export import export

    paths = export(
        args.db, args.out, args.force, log=lambda line: print(f"morphlab session export: {line}", file=sys.stderr)
    )
    for p in paths:
        print(p)
    return 0


def _merge(args) -> int:
    from morphlab.experiment.merge import merge

    summary = merge(
        args.db, args.out, args.force, log=lambda line: print(f"morphlab session merge: {line}", file=sys.stderr)
    )
    print(summary)
    return 0


def _status(args) -> int:
    from morphlab.experiment.status import status

    sys.stdout.write(status(args.db, csv=args.csv))
    return 0


def _serve(args) -> int:
    from morphlab.extras import require

    require("web", "the browser session")
    from morphlab.experiment.web.serve import serve

    serve(
        args.protocol,
        args.stimuli,
        args.db,
        host=args.host,
        port=args.port,
        npm=args.jspsych,
        admin_token_file=args.admin_token_file,
        test=args.test,
        max_body=args.max_body,
        rate=args.rate,
        forwarded_allow_ips=args.forwarded_allow_ips,
    )
    return 0


def _web_participant(args) -> int:
    from morphlab.errors import InputError
    from morphlab.experiment.web.participant import simulate

    if not args.simulate:
        raise InputError("--simulate", None, "expected --simulate: the scripted participant answers as the lab's "
                         "simulated observer (the only kind there is)")  # fmt: skip
    print(simulate(args.url, args.participant, args.seed, args.headed).summary())
    return 0


def _export_web(args) -> int:
    from morphlab.experiment.web.jatos import export_web

    done = export_web(
        args.protocol,
        args.stimuli,
        args.out,
        participants=args.participants,
        participant_ids=args.participant_ids,
        jzip=args.jzip,
        npm=args.jspsych,
        log=lambda line: print(f"morphlab session export-web: {line}", file=sys.stderr),
    )
    for participant in done.issued:
        print(participant)
    return 0


def _import_jatos(args) -> int:
    from morphlab.experiment.web.jatos_results import import_jatos

    summary = import_jatos(
        args.results,
        args.protocol,
        args.stimuli,
        args.db,
        log=lambda line: print(f"morphlab session import-jatos: warning: {line}", file=sys.stderr),
    )
    print(f"morphlab session import-jatos: {summary}", file=sys.stderr)
    return 0
