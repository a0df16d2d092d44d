"""Load on the browser session's server: concurrent scripted participants over HTTP on loopback, each through a
whole session of the demo protocol (protocols/session_demo.toml: one practice movie and seven rated ones, three
scales and a free report each), against `morphlab session serve` in a process of its own.

Each participant is a thread with one HTTP connection (httpx) answering as the page does (tests/web_harness.py
`ApiParticipant`: begin with the form, then per showing next, movie, three ratings, the report when not empty,
done), twice: without pauses (the server at its capacity: latency is mostly waiting in line) and with a pause
before each request (--pause-s: a participant who answers fast). The server stores every answer in its own
transaction (WAL, synchronous=FULL) before it answers the POST, so an answer's round trip is the latency of its
commit as a participant waits for it. Printed per run: p50/p99 of those round trips and of all requests, answers
per second over the whole run (all requests of the sessions included), and 0 lost / 0 duplicated, checked against
the database (the script fails otherwise).

Peer: the same sessions through `study.Study` in this process, one participant after the other (the same
validation, SessionDB and transactions with the same pragmas; no HTTP, no JSON, no threads): what the storage
costs alone on this disk. The ratio says what serving over HTTP to many at once keeps of it.

    .venv/bin/python benchmarks/bench_web_load.py [--participants 50] [--pause-s 0.5] [--stimuli DIR]

Without --stimuli a set of the demo's movie ids is made here (64x48, 6 frames: the movies' size does not enter
an answer's commit). The server's per-client request bound is lifted (--rate): all participants come from one
loopback address.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

from morphlab.experiment.web.study import Study  # noqa: E402
from tests.stimset import make_set  # noqa: E402
from tests.web_harness import (  # noqa: E402
    DEMO,
    DEMO_IDS,
    ApiParticipant,
    Server,
    answer_concurrently,
    lost_and_duplicated,
    study_post,
)


def peer(stimuli: Path, db: Path, names: list[str]) -> tuple[list[float], float]:
    """The sessions through Study in this process, one after the other: (seconds of each answer, wall seconds)."""
    study = Study(DEMO, [stimuli], db)
    post = study_post(study)
    answer_s: list[float] = []

    def timed(path: str, body):
        began = time.perf_counter()
        out = post(path, body)
        if path == "/api/answer":
            answer_s.append(time.perf_counter() - began)
        return out

    try:
        began = time.perf_counter()
        participants = [ApiParticipant(timed, who) for who in names]
        for p in participants:
            assert p.complete(f"run-of-{p.participant}")["finished"]
        wall = time.perf_counter() - began
    finally:
        study.close()
    lost, duplicated = lost_and_duplicated(db, participants)
    assert (lost, duplicated) == (0, 0), (lost, duplicated)
    return answer_s, wall


def ms(values: list[float], q: float) -> float:
    return 1000 * float(np.percentile(values, q))


def served(stimuli: Path, db: Path, names: list[str], pause_s: float) -> tuple[str, float]:
    """One run over HTTP: its printed line and answers per second."""
    server = Server(stimuli, db, "--rate", "1000000").start()
    try:
        run = answer_concurrently(server.url, names, pause_s=pause_s)
    finally:
        server.stop()
    if run.errors:
        raise SystemExit(f"bench_web_load: {len(run.errors)} participants failed; first: {run.errors[0]!r}")
    lost, duplicated = lost_and_duplicated(db, run.participants)
    if (lost, duplicated) != (0, 0):
        raise SystemExit(f"bench_web_load: {lost} answers lost, {duplicated} duplicated")
    rate = len(run.answer_s) / run.wall_s
    line = (f"answer commit p50 {ms(run.answer_s, 50):.1f} ms, p99 {ms(run.answer_s, 99):.1f} ms; all requests p50 "
            f"{ms(run.request_s, 50):.1f} ms, p99 {ms(run.request_s, 99):.1f} ms; {rate:.0f} answers/s "
            f"({len(run.answer_s)} answers, {len(run.request_s)} requests, {run.wall_s:.1f} s); lost 0, duplicated 0 "
            "(checked against the database)")  # fmt: skip
    return line, rate


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--participants", type=int, default=50)
    parser.add_argument("--pause-s", type=float, default=0.5, help="the paced run's pause before each request")
    parser.add_argument("--stimuli", type=Path, help="a built set with the demo's movies (default: made here)")
    args = parser.parse_args()
    names = [f"P{k:03d}" for k in range(args.participants)]
    with tempfile.TemporaryDirectory(prefix="bench-web-") as tmp:
        folder = Path(tmp)
        stimuli = args.stimuli or make_set(folder / "set", ids=DEMO_IDS, frames=6)
        at_capacity, rate = served(stimuli, folder / "capacity.db", names, 0.0)
        paced, _ = served(stimuli, folder / "paced.db", names, args.pause_s)
        with contextlib.redirect_stderr(io.StringIO()):  # the sessions' timing lines
            peer_s, peer_wall = peer(stimuli, folder / "peer.db", names)
    peer_rate = len(peer_s) / peer_wall
    load = " ".join(f"{v:.1f}" for v in os.getloadavg())
    print(f"bench_web_load: {args.participants} concurrent participants over HTTP on loopback through the demo "
          f"session; {os.cpu_count()} CPUs shared with the client threads, load average {load}")  # fmt: skip
    print(f"  session serve (uvicorn, one DB thread, WAL synchronous=FULL), no pauses (at capacity): {at_capacity}")
    print(f"  the same, each participant pausing {args.pause_s:g} s before a request: {paced}")
    print(f"  peer, Study in-process, one caller (same code and pragmas, no HTTP): answer p50 {ms(peer_s, 50):.1f} ms, "
          f"p99 {ms(peer_s, 99):.1f} ms; {peer_rate:.0f} answers/s ({peer_wall:.1f} s)")  # fmt: skip
    print(f"  ratio at capacity / peer: {rate / peer_rate:.2f}x answers/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
