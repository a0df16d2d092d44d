"""`morphlab session export` on session databases of 1,000 and 10,000 sessions, vs pandas.

Each synthetic session is one participant of the demo protocol (protocols/session_demo.toml): one practice movie
and seven rated movies, three scales and a free report each, so 32 answers and 8 trials per session. As a real
session writes it, the answer history holds every answer given (each movie's first rating given twice, the free
report once per character typed: 8 x 30 rows per session), the events table a screen, movie and rating event per
trial, and the session its environment (JSON). The database is made with SessionDB's schema (SessionDB creates
the tables; the rows go in by the same INSERTs, one transaction per database instead of one per answer). Printed:
the export's time per session at both sizes (equal times per session = linear) and its ratio to the peer,
pandas.read_sql_query + DataFrame.to_csv of the six tables the export writes as tidy files (no wide files, no
codebook, no first answer times).

    .venv/bin/python benchmarks/bench_export.py [--sessions 1000 10000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import shutil
import sqlite3
import tempfile
from pathlib import Path

import pandas as pd
from timing import best_of

from morphlab.experiment.database import HISTORY_TABLE, PRACTICE_TABLE, SessionDB, now
from morphlab.experiment.export import export
from morphlab.resources import protocol_file
from morphlab.responses import TABLE

FIELDS = ("group", "martial_arts", "martial_arts_years", "age", "sex", "vision")
STIMULI = ("loco_walk", "loco_limp", "loco_hstmm-constant", "loco_hstmm-constant-notw", "loco_hstmm-continuous",
           "loco_hstmm-continuous-notw", "loco_pca")  # fmt: skip
SCALES = ("naturalness", "quality", "walk_limp")
ENVIRONMENT = json.dumps({"screen_px": [1920, 1080], "window_px": [1280, 1024], "fullscreen": False,
                          "refresh_hz": 60.0, "paced": True, "geometry": None, "pixels_per_degree": None,
                          "os": "Linux-6.1-x86_64", "host": "lab1", "python": "3.11.7", "psychopy": "2024.2.4",
                          "morphlab": "0.9", "protocol_sha256": "x"}, sort_keys=True)  # fmt: skip


def make_db(path: Path, sessions: int) -> Path:
    """A session database of ``sessions`` participants (the schema of SessionDB, its rows)."""
    SessionDB(path, FIELDS).close()
    text = protocol_file("session_demo.toml").read_text(encoding="utf-8")
    info = dict(group="naive", martial_arts="no", martial_arts_years=0, age=30, sex="male", vision="normal")
    con = sqlite3.connect(path)
    cols = ["participant", *FIELDS, "block", "trial", "stimulus", "method", "part", "scale", "value", "rt_s", "text",
            "simulated", "session", "answered_at"]  # fmt: skip
    names = ", ".join(f'"{c}"' for c in cols)
    insert = f"INSERT INTO {{}} ({names}) VALUES ({', '.join('?' * len(cols))})"
    with con:
        for s in range(1, sessions + 1):
            p = f"P{s:05d}"
            con.execute("INSERT INTO participants VALUES (?, ?, 'no', ?)", (p, json.dumps(info), now()))
            con.execute(
                "INSERT INTO sessions (session, participant, protocol_name, protocol_file, protocol_sha256, "
                "protocol_text, stimuli_dir, manifest_hash, order_mode, block_order, seed, order_index, trial_order, "
                "status, started, ended, runs, software, environment) VALUES (?, ?, 'demo', 'session_demo.toml', 'x', "
                "?, 'set', 'h', 'random', 'fixed', 7, ?, '[]', 'completed', ?, ?, 1, '{}', ?)",
                (s, p, text, s - 1, now(), now(), ENVIRONMENT),
            )
            movies = [(0, STIMULI[0], True)] + [(k + 1, m, False) for k, m in enumerate(STIMULI)]
            con.executemany(
                "INSERT INTO trials (session, seq, trial, practice, block, stimulus, method, file, sha256, "
                "content_hash, manifest_hash, showings, flips, dropped, on_time_share) "
                "VALUES (?, ?, ?, ?, 'locomotion', ?, 'm', 'f.mp4', 'a', 'b', 'h', 1, 120, 0, 1.0)",
                [(s, seq + 1, None if practice else seq, int(practice), m) for seq, m, practice in movies],
            )
            for seq, m, practice in movies:
                rows = [
                    (p, *info.values(), "locomotion", seq or None, m, "m", "whole", scale, (s + seq + j) % 5 + 1,
                     0.8 + j, None, "no", s, now())
                    for j, scale in enumerate(SCALES)
                ] + [(p, *info.values(), "locomotion", seq or None, m, "m", "whole", "free_report", None, None,
                      f'=feet slide, "oddly" ({s})', "no", s, now())]  # fmt: skip
                con.executemany(insert.format(PRACTICE_TABLE if practice else TABLE), rows)
                report = rows[-1][cols.index("text")]
                given = [(scale, (s + seq) % 5 + 1, None) for scale in (SCALES[0], *SCALES)]  # the first changed
                given += [("free_report", None, report[:k]) for k in range(1, len(report) + 1)]  # as typed
                con.executemany(
                    f"INSERT INTO {HISTORY_TABLE} (session, practice, block, stimulus, repetition, part, scale, value, "
                    "text, rt_s, answered_at) VALUES (?, ?, 'locomotion', ?, 1, 'whole', ?, ?, ?, 0.9, ?)",
                    [(s, int(practice), m, scale, value, typed, now()) for scale, value, typed in given],
                )
                con.executemany(
                    "INSERT INTO events (session, time, seq, kind, detail) VALUES (?, ?, ?, ?, ?)",
                    [(s, now(), seq + 1, kind, m) for kind in ("screen", "movie", "rating")],
                )
    con.close()
    return path


def peer(db: Path, out: Path) -> None:
    """pandas: the six tables the export writes as tidy files, read and written as CSV."""
    out.mkdir(exist_ok=True)
    with sqlite3.connect(db) as con:
        for table in (TABLE, PRACTICE_TABLE, "trials", "sessions", "events", HISTORY_TABLE):
            pd.read_sql_query(f"SELECT * FROM {table}", con).to_csv(out / f"{table}.csv", index=False)
    con.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sessions", type=int, nargs="+", default=[1000, 10_000], help="sessions per database")
    ap.add_argument("--repeat", type=int, default=3, help="runs per timing (the best counts)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        print(f"{'sessions':>9} {'answers':>9} {'export s':>9} {'ms/session':>11} {'pandas s':>9} {'ratio':>7}")
        for n in args.sessions:
            db = make_db(tmp / f"s{n}.db", n)
            with sqlite3.connect(db) as con:
                answers = con.execute(f"SELECT COUNT(*) FROM {TABLE}").fetchone()[0]
            con.close()
            out = tmp / f"out{n}"
            t_export = best_of(lambda: export(db, out), args.repeat)  # a re-export replaces its own files
            assert len(list((out / "wide").glob("*.csv"))) == n + 1 and (out / "wide.csv").is_file()
            t_peer = best_of(lambda: peer(db, tmp / f"peer{n}"), args.repeat)
            print(f"{n:>9,} {answers:>9,} {t_export:>9.2f} {1000 * t_export / n:>11.3f} {t_peer:>9.2f} "
                  f"{t_export / t_peer:>7.1f}")  # fmt: skip
            shutil.rmtree(out)


if __name__ == "__main__":
    main()
