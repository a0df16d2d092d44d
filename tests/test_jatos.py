"""The JATOS study (`morphlab session export-web`) and its results (`morphlab session import-jatos`): the exported
folder and plan against the lab session's orders; the exported page in headless Chromium against a fake jatos.js
served with the folder by a loopback server that keeps the result data as JATOS exports it; the import of that
file, of scripted results, of tampered, foreign and broken ones; SIGKILLs of both commands."""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import signal
import sqlite3
import subprocess
import sys
import threading
import time
import zipfile
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest

from morphlab.analysis.responses import read_responses
from morphlab.cli import main
from morphlab.experiment.protocol import read_protocol
from morphlab.experiment.stimuli import open_stimuli
from morphlab.experiment.trials import assign_list, plan_trials
from morphlab.experiment.web import vendor
from morphlab.experiment.web.jatos import PLAN, RECORD, export_web, id_digest
from morphlab.experiment.web.study import Refused, Study
from tests.session_harness import REPO
from tests.stimset import make_set
from tests.web_harness import DEMO, DEMO_IDS, INFO, TEXTS, ApiParticipant, count, stored_answers, value

pytestmark = pytest.mark.slow  # exported studies run in Chromium and imported (not in the quick lane)

if not vendor.DEFAULT_NPM.joinpath("node_modules", "jspsych").is_dir():
    pytest.skip(f"jsPsych not installed in {vendor.DEFAULT_NPM} (run scripts/setup.sh)", allow_module_level=True)

MORPHLAB = [sys.executable, "-m", "morphlab.cli"]
TABLES = ("participants", "sessions", "trials", "events", "answer_history", "responses", "practice_responses")
# a fake jatos.js: the ids of a new component result from the server at load, every result data POSTed to it
# (the path ends in the record's kind, /api/answer, as the served page's requests do: the scripted participant
# waits for them)
FAKE_JATOS = """
window.jatos = (() => {
  const jatos = { urlQueryParameters: Object.fromEntries(new URLSearchParams(window.location.search)) };
  const ready = fetch("jatos/start", { method: "POST" }).then((r) => r.json()).then((ids) => Object.assign(jatos, ids));
  const kind = (data) => { try { return JSON.parse(data).kind; } catch (err) { return "data"; } };
  const send = (what, data) =>
    fetch(`jatos/${what}/${jatos.componentResultId}/api/${kind(data)}`, { method: "POST", body: data }).then((r) => {
      if (!r.ok) throw new Error(`HTTP ${r.status}`);
    });
  jatos.onLoad = (callback) => ready.then(callback);
  jatos.appendResultData = (data) => send("append", data);
  jatos.submitResultData = (data) => send("submit", data);
  jatos.endStudyAjax = (successful, message) => send("end", JSON.stringify({ kind: "end-study", successful, message }));
  jatos.endStudy = jatos.endStudyAjax;
  return jatos;
})();
"""


@pytest.fixture(scope="module")
def demo_set(tmp_path_factory):
    return make_set(tmp_path_factory.mktemp("set"), ids=DEMO_IDS, frames=6)


@pytest.fixture(scope="module")
def exported(demo_set, tmp_path_factory):
    """The demo protocol exported for four issued participants, with its .jzip."""
    base = tmp_path_factory.mktemp("export")
    return export_web(DEMO, [demo_set], base / "study", participants=4, jzip=base / "study.jzip")


def _plan(folder: Path) -> dict:
    return json.loads((folder / PLAN).read_text(encoding="utf-8"))


def _lab_order(demo_set: Path, participant: str, protocol: Path = DEMO) -> list[str]:
    """The trial order the lab session plans for this participant (practice first)."""
    p = read_protocol(protocol)
    return [t.stimulus.id for t in plan_trials(p, open_stimuli([demo_set], verify=False), assign_list(p, participant))]


def _tables(db: Path) -> list[int]:
    return [count(db, f"SELECT COUNT(*) FROM {t}") for t in TABLES]


def _one_line(capsys, *needles: str) -> str:
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    for needle in needles:
        assert needle in err, (needle, err)
    return err


# --- scripted results, as the page writes them (the browser test checks that the page does) -------------------
def scripted(plan: dict, participant: str, *, worker: str = "7", run: str | None = None, stop_after: int | None = None,
             info: dict | None = None) -> tuple[list[dict], dict]:  # fmt: skip
    """The records of one participant's run of the exported page, and the answers given by (seq, scale, part)."""
    index = plan["participants"][id_digest(participant)]
    trials = plan["lists"][str(index)]
    run = run or f"run-{participant}-{worker}"
    ids = {"worker": worker, "study_result": f"sr{worker}", "component_result": f"cr{worker}"}

    def record(kind: str, **body) -> dict:
        return {"morphlab": RECORD, "protocol_sha256": plan["protocol_sha256"], "kind": kind,
                "at": "2026-12-01T10:00:00.000Z", "jatos": ids, "participant": participant, **body}  # fmt: skip

    out = [record("begin", params={"participant": participant}, run=run,
                  environment={"window_px": [1280, 900]}, info=info or INFO, list=index,
                  order=[t["stimulus"] for t in trials])]  # fmt: skip
    given = {}
    for shown, t in enumerate(trials):
        if stop_after is not None and shown >= stop_after:
            return out, given
        seq, movie = t["seq"], plan["movies"][t["stimulus"]]
        out.append(record("movie", seq=seq, showing=f"showing-{run}-{seq}", presented=movie["frames"],
                          dropped=0, intervals=[1 / movie["fps"]] * movie["frames"], refresh_hz=60.0,
                          window_px=[1280, 900], device_pixel_ratio=1.0, user_agent="scripted",
                          started="2026-12-01T10:00:01.000Z", stimulus=t["stimulus"],
                          sha256=movie["sha256"]))  # fmt: skip
        for k, s in enumerate(plan["config"]["blocks"][t["block"]]["scales"]):
            given[(seq, s["scale"], s["part"])] = value(participant, seq, s["scale"])
            out.append(record("answer", seq=seq, answer=f"answer-{run}-{seq}-{k}", scale=s["scale"],
                              part=s["part"], value=given[(seq, s["scale"], s["part"])], rt_s=1.25))  # fmt: skip
        given[(seq, "free_report", "whole")] = TEXTS[seq % len(TEXTS)]
        if given[(seq, "free_report", "whole")]:
            out.append(record("answer", seq=seq, answer=f"answer-{run}-{seq}-text", scale="free_report",
                              part="whole", text=given[(seq, "free_report", "whole")], rt_s=2.0))  # fmt: skip
        out.append(record("done", seq=seq))
    out.append(record("end"))
    return out, given


def write_results(path: Path, *components: list[dict]) -> Path:
    """The result data as JATOS exports it: each component result's data (one record a line), then a line break."""
    data = ["".join(json.dumps(r, ensure_ascii=False) + "\n" for r in records) for records in components]
    path.write_text("".join(d + "\n" for d in data), encoding="utf-8")
    return path


class JatosServer:
    """The exported folder on a loopback port with the fake jatos.js; result data kept by component result."""

    def __init__(self, folder: Path):
        self.folder, self.data, self.ended = folder.resolve(), {}, []
        lock, outer = threading.Lock(), self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):
                pass

            def _send(self, code: int, body: bytes, kind: str = "text/plain") -> None:
                self.send_response(code)
                self.send_header("content-type", kind)
                self.send_header("content-length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

            def do_GET(self):
                path = self.path.split("?")[0]
                if path == "/jatos.js":
                    return self._send(200, FAKE_JATOS.encode(), "text/javascript")
                target = (outer.folder / (path.lstrip("/") or "index.html")).resolve()
                if not target.is_relative_to(outer.folder) or not target.is_file():
                    return self._send(404, b"not found")
                kinds = {".html": "text/html", ".js": "text/javascript", ".css": "text/css",
                         ".json": "application/json", ".mp4": "video/mp4"}  # fmt: skip
                self._send(200, target.read_bytes(), kinds.get(target.suffix, "application/octet-stream"))

            def do_POST(self):
                body = self.rfile.read(int(self.headers.get("content-length", 0))).decode("utf-8")
                parts = self.path.split("/")
                with lock:
                    if self.path == "/jatos/start":
                        k = str(len(outer.data) + 1)
                        outer.data[k] = ""
                        ids = {"workerId": 17, "studyResultId": 3, "componentResultId": k}
                        return self._send(200, json.dumps(ids).encode(), "application/json")
                    what, component = parts[2], parts[3]
                    if what == "append":
                        outer.data[component] += body
                    elif what == "submit":
                        outer.data[component] = body
                    else:
                        outer.ended.append(component)
                self._send(200, b"ok")

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}"
        threading.Thread(target=self.httpd.serve_forever, daemon=True).start()

    def results(self, path: Path) -> Path:
        """The result data as JATOS's export writes it: each component result's data and a line break."""
        path.write_text("".join(d + "\n" for d in self.data.values()), encoding="utf-8")
        return path

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


# --- export-web ---------------------------------------------------------------------------------------------------
def test_the_export_holds_the_page_jspsych_the_movies_and_the_lab_orders(exported, demo_set):
    folder = exported.folder
    assert len(exported.issued) == 4 and all(re.fullmatch(read_protocol(DEMO).id_pattern, i) for i in exported.issued)
    page = (folder / "index.html").read_text(encoding="utf-8")
    loaded = re.findall(r'(?:src|href)="([^"]+)"', page)
    assert "jatos.js" in loaded and "static/session-jatos.js" in loaded
    assert all(not re.match(r"[a-z]+:|//|/", url) for url in loaded), loaded  # relative: JATOS's own server
    assert loaded.index("static/session-jatos.js") < loaded.index("static/session.js")
    for url in loaded:
        if url != "jatos.js":  # JATOS serves it
            assert (folder / url).is_file(), url
    files = vendor.check_vendor(vendor.DEFAULT_NPM)
    assert {p.name: p.read_bytes() for p in (folder / "lib").iterdir()} == files
    for name in ("session.js", "session-jatos.js", "session.css"):
        assert (folder / "static" / name).read_bytes() == (REPO / "experiment/web/static" / name).read_bytes()
    movies = {p.name: p.read_bytes() for p in (folder / "movies").iterdir()}
    assert movies == {p.name: p.read_bytes() for p in (demo_set / "movies").iterdir()}
    plan = _plan(folder)
    assert plan["protocol_sha256"] == read_protocol(DEMO).sha256 and plan["record"] == RECORD
    text = (folder / PLAN).read_text(encoding="utf-8")
    for who in exported.issued:  # each participant's list: the lab's order; the plan names no id
        trials = plan["lists"][str(plan["participants"][hashlib.sha256(who.encode()).hexdigest()])]
        assert [t["stimulus"] for t in trials] == _lab_order(demo_set, who)
        assert who not in text
    first = plan["lists"][str(plan["participants"][id_digest(exported.issued[0])])]
    assert [t["first"] for t in first][:2] == [["intro", "practice"], ["intro"]]  # a run resumed at trial 2
    assert first[0]["after"] == ["practice_end"] and first[1]["before"] == [] and first[2]["progress"] == "Movie 2 of 7"


def _study_post(study: Study):
    """`post(path, body)` straight to the server's study logic (body None: the page's settings)."""
    routes = {"/api/begin": study.begin, "/api/next": study.next_step, "/api/movie": study.movie,
              "/api/answer": study.answer, "/api/done": study.done}  # fmt: skip

    def post(path: str, body):
        try:
            return 200, study.config() if body is None else routes[path](body)
        except Refused as exc:
            return exc.status, {"error": exc.message, **exc.extra}

    return post


def test_the_plan_gives_each_step_as_the_server_does(demo_set, tmp_path):
    """What the page assembles from the plan (session-jatos.js: a list's showing, its screens at a run's start,
    after the showing before it and with a break due) is what `session serve` answers at each step."""
    protocol = tmp_path / "breaks.toml"
    protocol.write_text(DEMO.read_text(encoding="utf-8").replace("seed = 7", "seed = 7\nbreak_every_trials = 2", 1))
    ids = tmp_path / "ids.txt"
    ids.write_text("P07\n")
    plan = _plan(export_web(protocol, [demo_set], tmp_path / "study", participant_ids=ids).folder)
    trials = plan["lists"][str(plan["participants"][id_digest("P07")])]

    def screen(name: str, block: str) -> dict:
        return {"name": name, "text": plan["screens"]["intro"][block] if name == "intro" else plan["screens"][name]}

    study = Study(protocol, [demo_set], tmp_path / "web.db")
    try:
        assert plan["config"] == study.config()
        p = ApiParticipant(_study_post(study), "P07")
        p.begin("run-00000001")
        for i, t in enumerate(trials):
            for since in (0, 2):
                body = {"participant": "P07", "first": trials[0]["seq"] if i else None, "since": since, "elapsed_s": 0}
                step = study.next_step(body)
                names = t["first"] if i == 0 else t["due"] if since >= 2 else t["before"]
                assert step["before"] == [screen(n, t["block"]) for n in names], (i, since)
                assert step["after"] == [screen(n, t["block"]) for n in t["after"]]
                movie = plan["movies"][t["stimulus"]]
                assert step["trial"] | {"shown": False, "answers": {}, "text": None} == {
                    **{k: t[k] for k in ("seq", "trial", "practice", "block", "repetition", "progress")},
                    **{k: movie[k] for k in ("movie", "type", "fps", "frames", "width", "height")},
                    "shown": False, "answers": {}, "text": None}  # fmt: skip
            p.movie(step["trial"], f"showing-{i:04d}-x")
            p.rate(step["trial"])
    finally:
        study.close()
    assert [t["due"] != t["before"] for t in trials] == [False, False] + [True] * 6  # not next to practice
    assert stored_answers(tmp_path / "web.db", "P07") == p.given


def test_the_jzip_is_jatos_study_archive(exported):
    with zipfile.ZipFile(exported.jzip) as zf:
        names = zf.namelist()
        jas = json.loads(zf.read("study.jas"))
        files = {n.removeprefix("study/"): zf.read(n) for n in names if n.startswith("study/")}
    assert set(names) == {"study.jas", *(f"study/{n}" for n in files)}
    local = {
        p.relative_to(exported.folder).as_posix(): p.read_bytes() for p in exported.folder.rglob("*") if p.is_file()
    }
    assert files == local
    data = jas["data"]
    assert jas["version"] == "3" and data["dirName"] == "study" and data["title"] == read_protocol(DEMO).name
    assert {"uuid", "title", "dirName", "componentList"} <= set(data)  # the schema's required fields
    (component,) = data["componentList"]
    assert component["htmlFilePath"] == "index.html" and component["active"] and component["reloadable"]
    assert data["batchList"][0]["active"] and "GeneralSingle" in data["batchList"][0]["allowedWorkerTypes"]


def test_without_participants_a_latin_study_holds_every_list_and_random_needs_ids(demo_set, tmp_path, capsys):
    latin = tmp_path / "latin.toml"
    latin.write_text(DEMO.read_text(encoding="utf-8").replace('order = "random"', 'order = "latin"', 1))
    done = export_web(latin, [demo_set], tmp_path / "latin")
    plan = _plan(done.folder)
    assert plan["participants"] is None and plan["list_count"] == 14 and len(plan["lists"]) == 14  # 7 movies: 2n
    for who in ("P07", "ZZ9999"):
        index = int.from_bytes(hashlib.sha256(who.encode()).digest()[:8], "big") % 14  # the page's rule
        assert [t["stimulus"] for t in plan["lists"][str(index)]] == _lab_order(demo_set, who, latin)
    argv = ["session", "export-web", str(DEMO), "--stimuli", str(demo_set), "--out", str(tmp_path / "random")]
    assert main(argv) == 2
    _one_line(capsys, "orders the movies at random", "--participants N")
    assert not (tmp_path / "random").exists()


def test_participant_id_files_are_checked_by_line(demo_set, tmp_path, capsys):
    ids = tmp_path / "ids.txt"
    ids.write_text("P07\n\nAB123\n", encoding="utf-8")
    done = export_web(DEMO, [demo_set], tmp_path / "ok", participant_ids=ids)
    assert set(_plan(done.folder)["participants"]) == {id_digest("P07"), id_digest("AB123")} and done.issued == []
    for k, (text, says) in enumerate([("P07\nP08\nP07\n", "line 3: the id 'P07' is on line 1 already"),
                                      ("P07\n'; DROP TABLE x\n", "line 2: expected a pseudonymous id"),
                                      ("\n\n", "found none"), ("P07\nA\u00dc12\n", "line 2")]):  # fmt: skip
        ids.write_text(text, encoding="utf-8")
        argv = ["session", "export-web", str(DEMO), "--stimuli", str(demo_set), "--out", str(tmp_path / f"bad{k}"),
                "--participant-ids", str(ids)]  # fmt: skip
        assert main(argv) == 2
        _one_line(capsys, says)
        assert not (tmp_path / f"bad{k}").exists()


@pytest.mark.parametrize(
    ("args", "says"),
    [(["--out", "{tmp}/exists"], "exists and is never written into"),
     (["--out", "{tmp}/file.txt"], "the file"),
     (["--out", "{tmp}/none/study"], "expected an existing folder"),
     (["--out", ""], "expected an output folder"),
     (["--participant-ids", "{tmp}"], "found the folder"),
     (["--participant-ids", "{tmp}/missing.txt"], "file not found"),
     (["--participant-ids", "{tmp}/binary.txt"], "expected participant ids as UTF-8"),
     (["--participants", "0"], "expected 1 to 100000 participants"),
     (["--jzip", "{tmp}/study.zip"], "expected a .jzip file"),
     (["--jzip", "{tmp}"], "expected a file path, found the folder"),
     (["--jspsych", "{tmp}"], "jsPsych 8 is not installed there")],
    ids=["exists", "file", "no-parent", "empty", "ids-folder", "ids-missing", "ids-binary", "zero", "jzip-suffix",
         "jzip-folder", "no-jspsych"],
)  # fmt: skip
def test_export_web_refuses_bad_input_in_one_line(demo_set, tmp_path, capsys, args, says):
    (tmp_path / "exists").mkdir()
    (tmp_path / "exists" / "keep.txt").write_text("mine")
    (tmp_path / "file.txt").write_text("mine")
    (tmp_path / "binary.txt").write_bytes(b"\xff\xfe\x00P07")
    argv = ["session", "export-web", str(DEMO), "--stimuli", str(demo_set), "--out", str(tmp_path / "new"),
            "--participants", "2"]  # fmt: skip
    argv += [a.replace("{tmp}", str(tmp_path)) for a in args]
    if "--participant-ids" in args:
        argv.remove("--participants"), argv.remove("2")
    before = sorted(p.name for p in tmp_path.iterdir())
    assert main(argv) == 2
    _one_line(capsys, says)
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing made, nothing left behind
    assert (tmp_path / "exists" / "keep.txt").read_text() == "mine" and (tmp_path / "file.txt").read_text() == "mine"


def test_odd_folder_names_are_plain_names(demo_set, tmp_path, capsys):
    name = "stud y %41 '; DROP TABLE x; -- \u00fc"
    argv = ["session", "export-web", str(DEMO), "--stimuli", str(demo_set), "--out", str(tmp_path / name),
            "--participants", "3", "--jzip", str(tmp_path / f"{name}.jzip")]  # fmt: skip
    assert main(argv) == 0
    out = capsys.readouterr().out.split()
    assert out == ["J01", "J02", "J03"]  # issued, printed
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([name, f"{name}.jzip"])
    with zipfile.ZipFile(tmp_path / f"{name}.jzip") as zf:
        jas = json.loads(zf.read("stud_y_41_DROP_TABLE_x_--.jas"))
    assert jas["data"]["dirName"] == "stud_y_41_DROP_TABLE_x_--"  # JATOS's folder names: letters, digits, _ and -


def test_a_killed_export_leaves_no_partial_folder_and_a_rerun_completes(demo_set, tmp_path):
    out = tmp_path / "study"
    part = tmp_path / ".study.export-web.part"
    cmd = [*MORPHLAB, "session", "export-web", str(DEMO), "--stimuli", str(demo_set), "--out", str(out),
           "--participants", "500"]  # fmt: skip
    killed = 0
    for _ in range(5):  # until a kill lands while the folder is written
        proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        while proc.poll() is None and not part.exists():
            time.sleep(0.0005)
        if proc.poll() is None:
            time.sleep(0.002)
            os.kill(proc.pid, signal.SIGKILL)
            killed += 1
        proc.wait(30)
        if out.exists():  # finished before the kill: start over
            assert proc.returncode == 0
            shutil.rmtree(out)
            continue
        assert not out.exists() and proc.returncode == -signal.SIGKILL
        break
    assert killed >= 1
    done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert len(done.stdout.split()) == 500 and not part.exists()
    assert len(_plan(out)["participants"]) == 500 and len(list((out / "movies").iterdir())) == len(DEMO_IDS)


# --- import-jatos ---------------------------------------------------------------------------------------------
def _import(results: Path, db: Path, demo_set: Path, protocol: Path = DEMO) -> int:
    return main(["session", "import-jatos", str(results), "--protocol", str(protocol), "--stimuli", str(demo_set),
                 "--db", str(db)])  # fmt: skip


def test_imported_results_hold_exactly_the_answers_given_and_again_add_nothing(exported, demo_set, tmp_path, capsys):
    plan = _plan(exported.folder)
    a, b = exported.issued[:2]
    first, given_a = scripted(plan, a, worker="1", stop_after=3)  # a reload after three showings: a second run
    again, _ = scripted(plan, a, worker="1", run=f"run-{a}-2")
    records_b, given_b = scripted(plan, b, worker="2")
    records_b[5:5] = [records_b[4]]  # an answer JATOS stored twice (a retried request): stored once
    again = again[:1] + [r for r in again[1:] if r.get("seq", 99) > 3]  # from the fourth showing on
    results = write_results(tmp_path / "results.txt", first, again, records_b)
    db = tmp_path / "web.db"
    assert _import(results, db, demo_set) == 0
    assert "2 of the 2 sessions complete" in capsys.readouterr().err
    given_a.update(scripted(plan, a)[1])
    assert stored_answers(db, a) == given_a and stored_answers(db, b) == given_b  # verbatim: commas, quotes, ...
    with sqlite3.connect(db) as con:
        rows = con.execute(
            "SELECT participant, trial_order, status, runs, software FROM sessions ORDER BY 1"
        ).fetchall()
        jatos = [json.loads(r[0]) for r in con.execute("SELECT detail FROM events WHERE kind = 'jatos' ORDER BY id")]
        shown = con.execute("SELECT COUNT(*), SUM(showings), COUNT(timing_flag) FROM trials").fetchone()
    assert [(r[0], json.loads(r[1]), r[2], r[3]) for r in rows] == [
        (a, _lab_order(demo_set, a), "completed", 2), (b, _lab_order(demo_set, b), "completed", 1)]  # fmt: skip
    assert all(json.loads(r[4])["front_end"] == "web" for r in rows)
    assert [j["worker"] for j in jatos] == ["1", "1", "2"] and jatos[0]["results"] == "results.txt"
    assert shown == (16, 16, 0)  # each movie shown once, none flagged (the scripted timing is exact)
    before = _tables(db)
    assert _import(results, db, demo_set) == 0
    assert "0 stored anew" in capsys.readouterr().err and _tables(db) == before
    frame = read_responses(db)  # what analyze reads
    assert set(frame["participant"]) == {a, b} and len(frame) == 2 * 7 * 4
    assert main(["session", "export", str(db), "--out", str(tmp_path / "export")]) == 0
    plan_toml = tmp_path / "plan.toml"
    plan_toml.write_text('[plan]\nname = "jatos"\nunknown_levels = "drop"\n[[anova]]\nid = "nat"\ntitle = "nat"\n'
                         'block = "locomotion"\nscale = "naturalness"\nwithin = ["stimulus"]\n')  # fmt: skip
    assert main(["analyze", str(plan_toml), "--data", str(db), "--out", str(tmp_path / "res")]) == 0


def test_a_results_archive_and_records_spread_over_lines_read_the_same(exported, demo_set, tmp_path):
    plan = _plan(exported.folder)
    records, given = scripted(plan, exported.issued[2])
    lines = [json.dumps(r, ensure_ascii=False) for r in records]
    odd = " ".join(lines[:3]) + "\n" + json.dumps(records[3], indent=2) + "\n" + "".join(lines[4:]) + "\n"
    jrzip = tmp_path / "results.jrzip"
    with zipfile.ZipFile(jrzip, "w") as zf:
        zf.writestr("study_result_10/comp_result_2/data.txt", odd)
        zf.writestr("metadata.json", "{}")
    db = tmp_path / "web.db"
    assert _import(jrzip, db, demo_set) == 0
    assert stored_answers(db, exported.issued[2]) == given


def _tamper(records: list[dict], kind: str) -> list[dict]:
    out = [dict(r) for r in records]
    movie = next(i for i, r in enumerate(out) if r["kind"] == "movie")
    answer = next(i for i, r in enumerate(out) if r["kind"] == "answer")
    if kind == "hash":
        out[movie]["sha256"] = "0" * 64
    elif kind == "protocol":
        out[answer]["protocol_sha256"] = "f" * 64
    elif kind == "order":
        out[0]["order"] = out[0]["order"][::-1]
    elif kind == "stimulus":
        out[movie]["stimulus"] = "loco_limp" if out[movie]["stimulus"] != "loco_limp" else "loco_walk"
    elif kind == "format":
        del out[answer]["morphlab"]
    elif kind == "id":
        out[answer]["participant"] = "'; DROP TABLE sessions; --"
    elif kind == "value":
        out[answer]["value"] = 9
    elif kind == "kind":
        out[answer]["kind"] = "<script>"
    return out


TAMPERED = [
    ("hash", 2, r"stimulus loco_walk: the result's movie has sha256 0{64}, the set's [0-9a-f]{64}"),
    ("protocol", 3, r"another protocol \(sha256 f{64}\) than .*session_demo\.toml' \(sha256 [0-9a-f]{64}\)"),
    ("order", 1, "the trial order differs from the lab session's"),
    ("stimulus", 2, "trial 1 of this participant shows 'loco_walk'"),
    ("format", 3, "not a record of a morphlab study page"),
    ("id", 3, "expected a pseudonymous id"),
    ("value", 3, "expected value as a whole number from 1 to 5"),
    ("kind", 3, "expected kind one of begin"),
]  # fmt: skip


@pytest.mark.parametrize(("kind", "line", "says"), TAMPERED, ids=[t[0] for t in TAMPERED])
def test_tampered_or_foreign_results_are_refused_with_nothing_stored(exported, demo_set, tmp_path, capsys, kind,
                                                                     line, says):  # fmt: skip
    plan = _plan(exported.folder)
    good, _ = scripted(plan, exported.issued[1], worker="1")
    records, _ = scripted(plan, exported.issued[0], worker="42")
    results = write_results(tmp_path / "results.txt", good, _tamper(records, kind))
    db = tmp_path / "web.db"
    assert _import(results, db, demo_set) == 2
    err = _one_line(capsys, f"results.txt, line {len(good) + 1 + line}: JATOS worker '42'")
    assert re.search(says, err), err
    assert not db.exists()  # refused before anything was stored (the first participant's records neither)


def test_conflicting_duplicates_are_refused(exported, demo_set, tmp_path, capsys):
    plan = _plan(exported.folder)
    who = exported.issued[0]
    records, given = scripted(plan, who)
    db = tmp_path / "web.db"
    assert _import(write_results(tmp_path / "one.txt", records), db, demo_set) == 0
    capsys.readouterr()
    before = _tables(db)
    changed = [dict(r) for r in records]
    changed[2]["value"] = 1 + changed[2]["value"] % 5  # the same answer id, another answer
    other_form, _ = scripted(plan, who, worker="9", run="run-second-browser", info=INFO | {"age": "55"})
    second_run, _ = scripted(plan, who, worker="9", run="run-second-browser")  # the session done again elsewhere
    refused = [("changed", changed, "line 3: JATOS worker '7'.*is stored with another answer"),
               ("form", other_form, "line 1: JATOS worker '9'.*participant form has other answers"),
               ("again", second_run, "line 2: JATOS worker '9'.*trial 1 is not the session's current")]  # fmt: skip
    for name, data, says in refused:
        assert _import(write_results(tmp_path / f"{name}.txt", data), db, demo_set) == 2
        assert re.search(says, _one_line(capsys, f"{name}.txt")), name
        assert _tables(db) == before and stored_answers(db, who) == given


@pytest.mark.parametrize(
    ("content", "says"),
    [(None, "found a folder"), (b"", "found none"), (b"\x00\xff\x10garbage", "expected UTF-8 text"),
     (b'{"morphlab": 1}\n{"kind": "ans', "line 2: expected a JSON record of the study page"),
     (b"[1, 2]\n", "line 1: expected a JSON object"), (b"not json at all\n", "line 1: expected a JSON record"),
     (b"PK\x03\x04broken", "found a broken one"), ("missing", "file not found"),
     (b"1" * 5000 + b"\n", "line 1: expected a JSON record")],
    ids=["folder", "empty", "binary", "truncated", "list", "text", "zip", "missing", "huge-number"],
)  # fmt: skip
def test_unreadable_results_are_refused_in_one_line(demo_set, tmp_path, capsys, content, says):
    results = tmp_path / "results.txt"
    if content is None:
        results.mkdir()
    elif isinstance(content, bytes):
        results.write_bytes(content)
    assert _import(results, tmp_path / "web.db", demo_set) == 2
    _one_line(capsys, says)
    assert not (tmp_path / "web.db").exists()


@pytest.mark.parametrize(
    ("db", "says"),
    [("{tmp}", "expected an SQLite database file, found the folder"), ("{tmp}/text.db", "not a readable SQLite"),
     ("{tmp}/none/web.db", "expected a file in an existing folder")],
    ids=["folder", "text", "no-folder"],
)  # fmt: skip
def test_bad_databases_are_refused_in_one_line(exported, demo_set, tmp_path, capsys, db, says):
    (tmp_path / "text.db").write_text("participant,value\nP07,3\n")
    records, _ = scripted(_plan(exported.folder), exported.issued[0])
    results = write_results(tmp_path / "results.txt", records)
    assert _import(results, Path(db.replace("{tmp}", str(tmp_path))), demo_set) == 2
    _one_line(capsys, says)
    assert (tmp_path / "text.db").read_text() == "participant,value\nP07,3\n"


def test_a_killed_import_leaves_the_database_consistent_and_a_rerun_completes(demo_set, tmp_path):
    base = export_web(DEMO, [demo_set], tmp_path / "study", participants=6)
    plan = _plan(base.folder)
    runs = [scripted(plan, who, worker=str(k)) for k, who in enumerate(base.issued)]
    results = write_results(tmp_path / "results.txt", *(r for r, _ in runs))
    db = tmp_path / "web.db"
    cmd = [*MORPHLAB, "session", "import-jatos", str(results), "--protocol", str(DEMO), "--stimuli", str(demo_set),
           "--db", str(db)]  # fmt: skip
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    end = time.monotonic() + 120
    stored = 0
    while proc.poll() is None and time.monotonic() < end:  # the dry run first; then kill in the real one
        if db.exists():
            try:
                stored = count(db, "SELECT COUNT(*) FROM answer_history")
            except sqlite3.Error:
                stored = 0
            if stored >= 40:
                break
        time.sleep(0.01)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(30)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.read().decode()
    with sqlite3.connect(db) as con:
        assert con.execute("PRAGMA integrity_check").fetchone() == ("ok",)
    partial = {who: stored_answers(db, who) for who in base.issued}
    assert 0 < sum(map(len, partial.values())) < sum(len(g) for _, g in runs)  # killed in the middle
    for (_, given), who in zip(runs, base.issued, strict=True):
        assert all(given[k] == v for k, v in partial[who].items())  # what is there is what was given
    done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    for (_, given), who in zip(runs, base.issued, strict=True):
        assert stored_answers(db, who) == given
    assert count(db, "SELECT COUNT(*) FROM sessions WHERE status = 'completed'") == 6
    assert count(db, "SELECT COUNT(*) FROM trials WHERE showings != 1 OR done IS NULL") == 0


# --- the exported page in Chromium ----------------------------------------------------------------------------
@pytest.mark.slow
def test_the_exported_page_in_headless_chromium_through_jatos_js(exported, demo_set, tmp_path):
    """The real page of the export in Chromium with a fake jatos.js: the form, texts, movies and rating pages;
    reloaded in the middle of a rating page (it resumes there from what the browser kept), completed; the result
    data as JATOS keeps it imported: the database holds exactly the answers typed and clicked, in the lab's order,
    with the browser's timing; no request leaves the server, markup typed is never run. A Latin-order study
    exported without ids picks the list of any id by the lab's rule in the page."""
    from tests.web_browser import BrowserParticipant, chromium

    who = exported.issued[0]
    server = JatosServer(exported.folder)
    latin_protocol = tmp_path / "latin.toml"
    latin_protocol.write_text(DEMO.read_text(encoding="utf-8").replace('order = "random"', 'order = "latin"', 1))
    latin = JatosServer(export_web(latin_protocol, [demo_set], tmp_path / "latin").folder)
    try:
        with chromium() as launched:
            participant = BrowserParticipant(launched, f"{server.url}/?participant={who}", INFO)
            participant.run(stop_after=3)
            seq = participant.state("state.step.trial.seq")
            participant.page.reload()  # the same browser: what it kept resumes the session
            end = participant.run()
            other = BrowserParticipant(launched, f"{latin.url}/?participant=P07", INFO)
            other.run(stop_after=1)
            movie = other.state("state.step.trial.movie")
    finally:
        server.close()
        latin.close()
    assert "The session is complete" in end and server.ended  # the study run ended in JATOS
    assert participant.foreign == [] and participant.xss is None and participant.errors == [] and other.errors == []
    assert len(server.data) == 2  # the reload: a second component result
    db = tmp_path / "web.db"
    results = server.results(tmp_path / "results.txt")
    assert _import(results, db, demo_set) == 0
    assert stored_answers(db, who) == participant.given and len(participant.given) == 8 * 4 and seq == 4
    with sqlite3.connect(db) as con:
        order, runs, status = con.execute("SELECT trial_order, runs, status FROM sessions").fetchone()
        rows = con.execute("SELECT frames_shown, duration_s, intended_s, window_px, user_agent, timing_flag, skipped, "
                           "refresh_hz FROM trials ORDER BY seq").fetchall()  # fmt: skip
    assert json.loads(order) == _lab_order(demo_set, who) and (runs, status) == (2, "completed")
    for shown, duration, intended, window, agent, flag, skipped, refresh in rows:
        assert 1 <= shown <= 6 and 0.05 < duration < 2 and intended == pytest.approx(0.1) and window == "1280x900"
        assert "Chrome" in agent and (flag is not None) == (
            abs(duration - intended) > 1 / refresh + 1e-9 or skipped > 1
        )
    before = _tables(db)
    assert _import(results, db, demo_set) == 0 and _tables(db) == before
    assert movie == f"movies/{_lab_order(demo_set, 'P07', latin_protocol)[1]}.mp4"
