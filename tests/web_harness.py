"""Helpers of the browser session's tests: the demo protocol and a set of its movies, a participant who answers
through the session's HTTP API as the page does (no browser), the answers it gave, and the database's rows."""

from __future__ import annotations

import hashlib
import json
import socket
import sqlite3
import subprocess
import sys
import time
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
    """

    def __init__(self, post, participant: str, info: dict | None = None, params: dict | None = None):
        self.post, self.participant = post, participant
        self.info = dict(INFO if info is None else info)
        self.params = {"participant": participant} if params is None else params
        self.given: dict[tuple[int, str, str], object] = {}
        self.first, self.run = None, None
        self.config = None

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
        if not answer["finished"] and self.first is None:
            self.first = answer["trial"]["seq"]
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
        self.ok("/api/done", {"participant": self.participant, "seq": trial["seq"]})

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


def http_post(base: str, retry_s: float = 60, pause_s: float = 0.0):
    """`post(path, body)` over HTTP that tries again while the server is away (as the page does); `pause_s`
    before each request (a participant's pace)."""
    import httpx

    client = httpx.Client(base_url=base, timeout=10)  # one connection kept, as a browser keeps one

    def post(path: str, body):
        time.sleep(pause_s)
        end = time.monotonic() + retry_s
        while True:
            try:
                if body is None:
                    response = client.get(path)
                else:
                    response = client.post(path, content=json.dumps(body), headers={"content-type": "application/json"})
                if response.status_code < 500:
                    return response.status_code, response.json()
            except httpx.HTTPError:
                pass
            if time.monotonic() > end:
                raise AssertionError(f"no answer to {path} in {retry_s} s")
            time.sleep(0.05)

    return post
