"""Helpers of the browser session's tests: the demo protocol and a set of its movies, a participant who answers
through the session's HTTP API as the page does (no browser), the answers it gave, and the database's rows."""

from __future__ import annotations

import hashlib
import itertools
import json
import socket
import sqlite3
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from tests.session_harness import REPO
from tests.stimset import PAPER_IDS

DEMO = REPO / "protocols" / "session_demo.toml"
DEMO_IDS = [i for i in PAPER_IDS if i[1] == "locomotion"]
INFO = {"group": "naive", "martial_arts": "no", "martial_arts_years": "0", "age": "30", "sex": "female",
        "vision": "normal"}  # fmt: skip
# free text as participants type it: commas, quotes, umlauts, a newline, markup
TEXTS = ('feet slide, "a lot"', "Füße rutschen;\nÄrme 'zittern'", "<script>window.__xss = 1</script> & <b>x</b>", "")
MARKUP = '<img src="x-loaded" onerror="window.__xss = 2"> sliding'  # would load x-loaded and run, were it markup


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def value(participant: str, seq: int, scale: str, attempt: int = 0) -> int:
    """The rating a scripted participant gives (1..5), reproducible from who, which showing and which scale."""
    digest = hashlib.sha256(f"{participant}:{seq}:{scale}:{attempt}".encode()).digest()
    return 1 + digest[0] % 5


class ApiParticipant:
    """One participant answering through the API: `post(path, body) -> (status, json)`.

    `given` holds every answer accepted, by (seq, scale, part): the value or text last given.

    With `check_order` (a new participant), every step is checked to be the right trial: the one after the last
    trial whose done was confirmed, or after the one whose done was sent when its answer was lost (committed
    before the server went away). `steps` holds each step's (seq, movie).
    """

    def __init__(self, post, participant: str, info: dict | None = None, params: dict | None = None,
                 check_order: bool = False):  # fmt: skip
        self.post, self.participant, self.check_order = post, participant, check_order
        self.info = dict(INFO if info is None else info)
        self.params = {"participant": participant} if params is None else params
        self.given: dict[tuple[int, str, str], object] = {}
        self.first, self.run = None, None
        self.config = None
        self.steps: list[tuple[int, str]] = []
        self.confirmed = self.sent = 0  # the seq of the last done confirmed, and of the last done sent

    def ok(self, path: str, body: dict) -> dict:
        status, answer = self.post(path, body)
        assert status == 200, (path, status, answer)
        return answer

    def begin(self, run: str) -> dict:
        """A page load: begin, the form when new."""
        self.run, self.first = run, None
        answer = self.ok("/api/begin", {"params": self.params, "run": run, "environment": {"window_px": [1280, 900]}})
        if answer["state"] == "new":
            body = {"params": self.params, "run": run, "info": self.info, "participant": self.participant}
            answer = self.ok("/api/begin", body)
        return answer

    def step(self) -> dict:
        answer = self.ok("/api/next", {"participant": self.participant, "first": self.first, "since": 0,
                                       "elapsed_s": 0.0})  # fmt: skip
        if not answer["finished"]:
            seq = answer["trial"]["seq"]
            assert not self.check_order or seq in (self.confirmed + 1, self.sent + 1), (seq, self.confirmed, self.sent)
            self.steps.append((seq, answer["trial"]["movie"]))
            self.confirmed = self.sent = seq - 1  # the server's word: the trials before it are done
            if self.first is None:
                self.first = seq
        return answer

    def movie(self, trial: dict, showing: str, *, intervals=None, presented=None) -> dict:
        frames, fps = trial["frames"], trial["fps"]
        body = {
            "participant": self.participant,
            "seq": trial["seq"],
            "showing": showing,
            "presented": frames if presented is None else presented,
            "dropped": 0,
            "intervals": [1 / fps] * frames if intervals is None else intervals,
            "refresh_hz": 60.0,
            "window_px": [1280, 900],
            "device_pixel_ratio": 1.0,
            "user_agent": "scripted participant",
            "started": "2026-12-01T10:00:00.000Z",
        }
        return self.ok("/api/movie", body)

    def answer_body(self, trial: dict, scale: str, part: str, answer_id: str, attempt: int = 0) -> dict:
        body = {"participant": self.participant, "seq": trial["seq"], "answer": answer_id, "scale": scale,
                "part": part, "rt_s": 1.25}  # fmt: skip
        if scale == "free_report":
            body["text"] = TEXTS[(trial["seq"] + attempt) % len(TEXTS)]
        else:
            body["value"] = value(self.participant, trial["seq"], scale, attempt)
        return body

    def answer(self, trial: dict, scale: str, part: str, answer_id: str, attempt: int = 0) -> dict:
        body = self.answer_body(trial, scale, part, answer_id, attempt)
        answer = self.ok("/api/answer", body)
        self.given[(trial["seq"], scale, part)] = body.get("value", body.get("text"))
        return answer

    def scales(self, trial: dict) -> list[tuple[str, str]]:
        if self.config is None:
            status, self.config = self.post("/api/protocol", None)
            assert status == 200
        block = self.config["blocks"][trial["block"]]
        return [(s["scale"], s["part"]) for s in block["scales"]]

    def rate(self, trial: dict, tag: str = "") -> None:
        """Every scale, then the free report (the page sends it when not empty), then done."""
        for k, (scale, part) in enumerate(self.scales(trial)):
            self.answer(trial, scale, part, f"answer-{self.participant}-{trial['seq']}-{k}{tag}")
        body = self.answer_body(trial, "free_report", "whole", f"answer-{self.participant}-{trial['seq']}-text{tag}")
        if body["text"]:
            self.answer(trial, "free_report", "whole", body["answer"])
        else:
            self.given[(trial["seq"], "free_report", "whole")] = ""  # stored empty on done, as the lab does
        self.sent = trial["seq"]
        self.ok("/api/done", {"participant": self.participant, "seq": trial["seq"]})
        self.confirmed = trial["seq"]

    def complete(self, run: str = "run-0001", stop_after: int | None = None) -> dict:
        """Begin (or resume) and answer every showing (`stop_after` showings at most); the last step."""
        self.begin(run)
        shown = 0
        while True:
            step = self.step()
            if step["finished"] or (stop_after is not None and shown >= stop_after):
                return step
            trial = step["trial"]
            if not trial["shown"]:
                self.movie(trial, f"showing-{self.participant}-{trial['seq']}")
            self.rate(trial)
            shown += 1


def client_post(client):
    """`post(path, body)` of a Starlette TestClient (body None: a GET)."""

    def post(path: str, body):
        response = client.get(path) if body is None else client.post(path, json=body)
        try:
            return response.status_code, response.json()
        except ValueError:
            return response.status_code, response.text

    return post


def stored_answers(db: Path, participant: str) -> dict[tuple[int, str, str], object]:
    """The participant's stored answers (rated and practice) by (seq, scale, part): value, or text for reports."""
    out = {}
    with sqlite3.connect(db) as con:
        seqs = {(r[0], r[1]): r[2] for r in con.execute(
            "SELECT stimulus, repetition, seq FROM trials JOIN sessions USING (session) WHERE participant = ? "
            "AND practice = ?", (participant, 0))}  # fmt: skip
        practice = {(r[0], r[1]): r[2] for r in con.execute(
            "SELECT stimulus, repetition, seq FROM trials JOIN sessions USING (session) WHERE participant = ? "
            "AND practice = 1", (participant,))}  # fmt: skip
        for table, by in (("responses", seqs), ("practice_responses", practice)):
            for stim, rep, scale, part, val, text in con.execute(
                f"SELECT stimulus, repetition, scale, part, value, text FROM {table} WHERE participant = ?",
                (participant,),
            ):
                out[(by[(stim, rep)], scale, part)] = text if scale == "free_report" else val
    return out


def lost_and_duplicated(db: Path, participants: list[ApiParticipant]) -> tuple[int, int]:
    """Answers given but not stored as given (or stored but never given), and answers stored more than once (rows
    of the answer history beyond one per answer sent with its id; an empty report is stored on done, without
    one)."""
    lost = 0
    for p in participants:
        stored = stored_answers(db, p.participant)
        lost += sum(stored.get(key, object()) != v for key, v in p.given.items()) + len(stored.keys() - p.given.keys())
    sent = sum(1 for p in participants for (_, s, _), v in p.given.items() if s != "free_report" or v)
    who = [p.participant for p in participants]
    with sqlite3.connect(db) as con:
        rows = con.execute(
            f"SELECT COUNT(*) FROM answer_history JOIN sessions USING (session) WHERE answer_id IS NOT NULL AND "
            f"participant IN "
            f"({', '.join('?' * len(who))})", who).fetchone()[0]  # fmt: skip
    return lost, rows - sent


def study_post(study):
    """`post(path, body)` calling a `study.Study` in this process (no HTTP): as the app does, a refusal is
    (its status, {"error": ...})."""
    from morphlab.experiment.web.study import Refused

    methods = {"/api/begin": study.begin, "/api/next": study.next_step, "/api/movie": study.movie,
               "/api/answer": study.answer, "/api/done": study.done}  # fmt: skip

    def post(path: str, body):
        if body is None:
            return 200, study.config()
        try:
            return 200, methods[path](body)
        except Refused as exc:
            return exc.status, {"error": exc.message, **exc.extra}

    return post


def count(db: Path, sql: str, params: tuple = ()) -> int:
    with sqlite3.connect(db) as con:
        return con.execute(sql, params).fetchone()[0]


class Server:
    """`morphlab session serve` in a process of its own (SIGKILL-able), on a free loopback port."""

    def __init__(self, stimuli: Path, db: Path, *extra: str, protocol: Path = DEMO):
        self.cmd = [sys.executable, "-m", "morphlab.cli", "session", "serve", str(protocol), "--stimuli", str(stimuli),
                    "--db", str(db), *extra]  # fmt: skip
        self.port = free_port()
        self.proc = None

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self, timeout: float = 60) -> Server:
        import httpx

        self.proc = subprocess.Popen([*self.cmd, "--port", str(self.port)], cwd=REPO, stderr=subprocess.PIPE)
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.proc.poll() is not None:
                raise AssertionError(f"the server ended: {self.proc.stderr.read().decode()}")
            try:
                if httpx.get(f"{self.url}/api/protocol", timeout=2).status_code == 200:
                    return self
            except httpx.HTTPError:
                time.sleep(0.1)
        raise AssertionError("the server did not answer in time")

    def kill(self) -> None:
        self.proc.kill()
        self.proc.wait(30)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            self.proc.wait(30)


class ConnectionLost(Exception):
    """The server went away during a request (`http_post` with ``reopen``): the participant reopens the link."""


def http_post(base: str, retry_s: float = 60, pause_s: float = 0.0, reopen: bool = False, timed: list | None = None):
    """`post(path, body)` over HTTP that tries again while the server is away (as the page does), or with `reopen`
    raises ConnectionLost at once (as a participant who reloads the page); `pause_s` before each request (a
    participant's pace); `timed` collects (path, seconds) of each request answered."""
    import httpx

    client = httpx.Client(base_url=base, timeout=10)  # one connection kept, as a browser keeps one

    def post(path: str, body):
        time.sleep(pause_s)
        end = time.monotonic() + retry_s
        while True:
            began = time.perf_counter()
            try:
                if body is None:
                    response = client.get(path)
                else:
                    response = client.post(path, content=json.dumps(body), headers={"content-type": "application/json"})
                if response.status_code < 500:
                    if timed is not None:
                        timed.append((path, time.perf_counter() - began))
                    return response.status_code, response.json()
            except httpx.HTTPError:
                pass
            if reopen:
                raise ConnectionLost(path)
            if time.monotonic() > end:
                raise AssertionError(f"no answer to {path} in {retry_s} s")
            time.sleep(0.05)

    return post


def complete_reopening(p: ApiParticipant, run: str, within_s: float = 120) -> dict:
    """`p.complete`, the link opened again (a new run) each time the connection is lost, until the session ends."""
    end = time.monotonic() + within_s
    for k in itertools.count():
        try:
            return p.complete(f"{run}-{k}")
        except ConnectionLost:
            assert time.monotonic() < end, f"{p.participant} did not finish in {within_s} s"
            time.sleep(0.1)


@dataclass
class Concurrent:
    """What `answer_concurrently` saw: the participants (each with what it gave), the seconds of each answer's
    POST (sent until the server confirmed its commit), of every request, the wall time, errors raised."""

    participants: list[ApiParticipant]
    answer_s: list[float]
    request_s: list[float]
    wall_s: float
    errors: list[BaseException]


def answer_concurrently(base: str, names: list[str], pause_s: float = 0.0, within_s: float = 600) -> Concurrent:
    """Each participant in a thread of its own with its own connection, all at once, through the whole session."""
    timed: list[list] = [[] for _ in names]
    participants = [ApiParticipant(http_post(base, pause_s=pause_s, timed=timed[k]), who, check_order=True)
                    for k, who in enumerate(names)]  # fmt: skip
    errors: list[BaseException] = []
    start = threading.Barrier(len(names) + 1)

    def run(p: ApiParticipant) -> None:
        start.wait()
        try:
            assert p.complete(f"run-of-{p.participant}")["finished"]
        except BaseException as exc:  # noqa: BLE001  (reported to the caller)
            errors.append(exc)

    threads = [threading.Thread(target=run, args=(p,)) for p in participants]
    for t in threads:
        t.start()
    start.wait()
    began = time.perf_counter()
    for t in threads:
        t.join(within_s)
    wall = time.perf_counter() - began
    if any(t.is_alive() for t in threads):
        errors.append(AssertionError(f"participants still answering after {within_s} s"))
    flat = [entry for log in timed for entry in log]
    return Concurrent(participants, [s for path, s in flat if path == "/api/answer"], [s for _, s in flat], wall,
                      errors)  # fmt: skip
