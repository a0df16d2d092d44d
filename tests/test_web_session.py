"""The browser session (`morphlab session serve`): its API in-process (Starlette's TestClient) against a real SQLite
database and a real built set; hostile requests refused with nothing stored; the demo protocol completed in headless
Chromium through the real page. The server SIGKILLed mid-session: tests/test_web_faults.py."""

from __future__ import annotations

import json
import re
import shutil
import sqlite3

import pytest

from morphlab.analysis.responses import read_responses, timing_flags
from morphlab.cli import main
from morphlab.errors import InputError
from morphlab.experiment.protocol import read_protocol
from morphlab.experiment.session import prepare
from morphlab.experiment.stimuli import open_stimuli
from morphlab.experiment.trials import assign_list, plan_trials
from morphlab.experiment.web import vendor
from morphlab.experiment.web.app import create_app
from tests.stimset import make_set
from tests.web_harness import (
    DEMO,
    DEMO_IDS,
    INFO,
    MARKUP,
    TEXTS,
    ApiParticipant,
    Server,
    client_post,
    count,
    http_post,
    stored_answers,
)

starlette = pytest.importorskip("starlette")
from starlette.testclient import TestClient  # noqa: E402

pytestmark = pytest.mark.slow  # a real server, browsers and kills (not in the quick lane)

if not vendor.DEFAULT_NPM.joinpath("node_modules", "jspsych").is_dir():
    pytest.skip(f"jsPsych not installed in {vendor.DEFAULT_NPM} (run scripts/setup.sh)", allow_module_level=True)

# (surrounding white space is stripped, as the lab's dialog does: "P07 " is P07)
HOSTILE_IDS = ["'; DROP TABLE sessions; --", "%41", "P 07", " P07x", "../P07", "P\u00d607", "P07\x00", "", "A" * 300,
               "p07", "P0", "<b>P07</b>", "P07\nP08"]  # fmt: skip
TRAVERSAL = ["/movies/../manifest.json", "/movies/..%2Fmanifest.json", "/movies/%2e%2e%2fmanifest.json",
             "/movies/", "/movies", "/lib/", "/lib/../package.json", "/lib/..%2F..%2Fpackage.json", "/static/",
             "/static/..%2Fapp.py", "/static/index.html", "/static/../study.py", "/movies/loco_walk",
             "/movies/loco_walk.mp4%00.txt", "/movies/movies%2Floco_walk.mp4", "/admin/status", "/admin/db",
             "/.web/node_modules/jspsych/package.json", "/manifest.json", "/api/",
             "/node_modules/jspsych/dist/index.browser.js"]  # fmt: skip


@pytest.fixture(scope="module")
def demo_set(tmp_path_factory):
    return make_set(tmp_path_factory.mktemp("set"), ids=DEMO_IDS, frames=6)


@pytest.fixture
def web(demo_set, tmp_path):
    """A TestClient of the app on a new database; (client, db path)."""
    db = tmp_path / "web.db"
    with TestClient(create_app(DEMO, [demo_set], db)) as client:
        yield client, db


@pytest.fixture(scope="module")
def shared(demo_set, tmp_path_factory):
    """One app and database for the tests that each use participants of their own."""
    db = tmp_path_factory.mktemp("shared") / "web.db"
    with TestClient(create_app(DEMO, [demo_set], db)) as client:
        yield client, db


def _plan(demo_set, participant: str) -> list[str]:
    """The trial order the lab session plans for this participant (practice first)."""
    protocol = read_protocol(DEMO)
    trials = plan_trials(protocol, open_stimuli([demo_set], verify=False), assign_list(protocol, participant))
    return [t.stimulus.id for t in trials]


def test_a_session_through_the_api_stores_exactly_the_answers_given(web, demo_set):
    client, db = web
    p = ApiParticipant(client_post(client), "P07")
    last = p.complete()
    assert last["finished"] and last["end"] == read_protocol(DEMO).texts.end
    assert stored_answers(db, "P07") == p.given  # ratings and reports, verbatim (commas, quotes, umlauts, markup)
    n = len(_plan(demo_set, "P07"))
    with sqlite3.connect(db) as con:
        order, status, software = con.execute("SELECT trial_order, status, software FROM sessions").fetchone()
        trials = con.execute("SELECT done, showings, frames_shown, window_px, user_agent FROM trials").fetchall()
        history = con.execute("SELECT COUNT(*), COUNT(answer_id) FROM answer_history").fetchone()
    assert json.loads(order) == _plan(demo_set, "P07")  # the lab's order for this participant
    assert status == "completed" and json.loads(software)["front_end"] == "web"
    assert len(trials) == n and all(t[0] and t[1] == 1 and t[2] == 6 and t[3] == "1280x900" for t in trials)
    texts = sum(1 for (_, scale, _), v in p.given.items() if scale == "free_report" and v)
    assert history == (n * 4, n * 3 + texts)  # each answer once with its id; an empty report stored on done, no id
    frame = read_responses(db)  # what `morphlab analyze` reads: the lab's tables
    assert set(frame["participant"]) == {"P07"} and len(frame) == (n - 1) * 4  # practice not among them
    assert frame.loc[frame["scale"] == "free_report", "text"].fillna("").isin(TEXTS).all()


def test_every_post_sent_twice_is_stored_once(web):
    client, db = web
    post = client_post(client)
    twice = lambda path, body: (post(path, body), post(path, body))[1]  # noqa: E731
    p = ApiParticipant(twice, "P07")
    p.complete()
    with sqlite3.connect(db) as con:
        assert con.execute("SELECT runs FROM sessions").fetchone() == (1,)
        assert con.execute("SELECT COUNT(*) FROM trials WHERE showings != 1").fetchone() == (0,)
        assert con.execute("SELECT COUNT(*) FROM events WHERE kind = 'movie'").fetchone()[0] == len(p.given) // 4
        history = con.execute("SELECT COUNT(*) FROM answer_history").fetchone()[0]
    assert history == len(p.given)  # one row per answer given (a report left empty: stored once, on done)
    assert stored_answers(db, "P07") == p.given


def test_reopening_the_link_resumes_where_it_stopped(web):
    client, db = web
    post = client_post(client)
    p = ApiParticipant(post, "P07")
    step = p.complete(stop_after=3)  # three showings done, the fourth's movie shown and one scale answered
    trial = step["trial"]
    p.movie(trial, "showing-fourth")
    scale, part = p.scales(trial)[0]
    p.answer(trial, scale, part, "answer-fourth-0")
    again = ApiParticipant(post, "P07")
    begun = again.begin("run-0002")
    assert begun["state"] == "running" and begun["resumed"]
    assert [s["name"] for s in begun["opening"]] == ["resume", "instructions"]
    resumed = again.step()["trial"]
    assert resumed["seq"] == trial["seq"] == 4 and resumed["shown"]  # at its rating page, not its movie
    assert resumed["answers"] == {f"{scale}/{part}": p.given[(4, scale, part)]}
    again.given = dict(p.given)
    again.complete("run-0002")
    assert stored_answers(db, "P07") == again.given
    assert count(db, "SELECT runs FROM sessions") == 2 and count(db, "SELECT SUM(showings) FROM trials") == 8


def test_a_completed_participant_cannot_start_again(demo_set, tmp_path):
    db = tmp_path / "web.db"
    app = create_app(DEMO, [demo_set], db)
    with TestClient(app) as client:
        post = client_post(client)
        p = ApiParticipant(post, "P07")
        p.complete()
        before = stored_answers(db, "P07")
        status, begun = post("/api/begin", {"params": {"participant": "P07"}, "run": "run-0003", "info": INFO})
        assert status == 200 and begun["state"] == "completed"
        assert begun["text"] == read_protocol(DEMO).web.already_completed
        status, refused = post("/api/answer", {"participant": "P07", "seq": 8, "answer": "answer-late-1",
                                               "scale": "naturalness", "part": "whole", "value": 1})  # fmt: skip
        assert status == 409
        assert post("/api/done", {"participant": "P07", "seq": 8}) == (200, {"stored": False})  # already done
    assert stored_answers(db, "P07") == before and count(db, "SELECT runs FROM sessions") == 1


def test_completion_code_and_url_from_the_protocol(demo_set, tmp_path):
    text = DEMO.read_text(encoding="utf-8") + (
        '\n[web]\nparticipant_param = "PROLIFIC_PID"\nstudy_param = "STUDY_ID"\nsession_param = "SESSION_ID"\n'
        'completion_code = "C0DE42"\ncompletion_url = "https://panel.example/complete?cc={code}"\n'
    )
    protocol = tmp_path / "prolific.toml"
    protocol.write_text(text, encoding="utf-8")
    db = tmp_path / "web.db"
    params = {"PROLIFIC_PID": "P07", "STUDY_ID": "study-1", "SESSION_ID": "s-9", "participant": "X99"}
    with TestClient(create_app(protocol, [demo_set], db)) as client:
        last = ApiParticipant(client_post(client), "P07", params=params).complete()
    assert last["code"] == "C0DE42" and last["line"] == "Your completion code is C0DE42."
    assert last["url"] == "https://panel.example/complete?cc=C0DE42"
    with sqlite3.connect(db) as con:
        assert con.execute("SELECT participant FROM sessions").fetchall() == [("P07",)]  # PROLIFIC_PID, not X99
        env = json.loads(con.execute("SELECT environment FROM sessions").fetchone()[0])
    assert env["panel"] == {"study": "study-1", "session": "s-9"} and env["front_end"] == "web"


def test_hostile_participant_ids_are_refused_and_nothing_stored(shared):
    client, db = shared
    post = client_post(client)
    before = [count(db, f"SELECT COUNT(*) FROM {t}") for t in ("participants", "sessions", "events")]
    for who in HOSTILE_IDS:
        for where in ({"params": {"participant": who}}, {"params": {}, "participant": who}):
            status, answer = post("/api/begin", {**where, "run": "run-0001", "info": INFO})
            assert status == 400, who
            assert re.search(r"one to three capital letters then two to four digits|at most 200", answer["error"])
        for path in ("/api/next", "/api/answer", "/api/done", "/api/movie"):
            assert post(path, {"participant": who, "seq": 1})[0] == 400, (who, path)
    assert [count(db, f"SELECT COUNT(*) FROM {t}") for t in ("participants", "sessions", "events")] == before


def test_only_the_sets_movies_are_served(shared, demo_set):
    client, _ = shared
    movie = client.get("/movies/loco_walk.mp4")
    assert movie.status_code == 200 and movie.content == (demo_set / "movies" / "loco_walk.mp4").read_bytes()
    assert movie.headers["content-type"] == "video/mp4"
    secret = (demo_set / "manifest.json").read_bytes()[:40]
    for path in TRAVERSAL:
        response = client.get(path)
        assert response.status_code in (404, 405), path
        assert secret not in response.content and b"morphlab" not in response.content.lower(), path


def test_oversized_malformed_and_foreign_bodies_are_refused(shared):
    client, db = shared
    before = count(db, "SELECT COUNT(*) FROM sessions")
    big = json.dumps({"params": {"participant": "P07"}, "run": "run-0001", "info": INFO, "pad": "x" * 70_000})
    headers = {"content-type": "application/json"}
    assert client.post("/api/begin", content=big, headers=headers).status_code == 413
    chunks = (big[i : i + 4096].encode() for i in range(0, len(big), 4096))  # no Content-Length: chunked
    assert client.post("/api/begin", content=chunks, headers=headers).status_code == 413
    assert client.post("/api/begin", content=b"{not json", headers=headers).status_code == 400
    assert client.post("/api/begin", content=b"[1, 2]", headers=headers).status_code == 400
    assert client.post("/api/begin", data={"participant": "P07"}).status_code == 415  # a form post from another site
    assert count(db, "SELECT COUNT(*) FROM sessions") == before
    long_text = ApiParticipant(client_post(client), "P408")
    long_text.complete(stop_after=0)
    step = long_text.step()["trial"]
    long_text.movie(step, "showing-long-1")
    body = long_text.answer_body(step, "free_report", "whole", "answer-long-1") | {"text": "x" * 10_001}
    assert client.post("/api/answer", json=body).status_code == 400
    assert stored_answers(db, "P408") == {}


def test_reports_for_other_trials_and_participants_and_replays_are_refused(web):
    client, db = web
    post = client_post(client)
    a, b = ApiParticipant(post, "P07"), ApiParticipant(post, "P08")
    a.complete(stop_after=1)
    b.complete(stop_after=0)
    trial_a, trial_b = a.step()["trial"], b.step()["trial"]
    body = a.answer_body(trial_a, "naturalness", "whole", "answer-early-1")
    assert post("/api/answer", body)[0] == 409  # before its movie
    assert post("/api/done", {"participant": "P07", "seq": trial_a["seq"]})[0] == 409
    a.movie(trial_a, "showing-a-2")
    assert post("/api/movie", {**_movie(a, trial_a), "showing": "showing-a-3"})[0] == 409  # shown already
    replay = a.answer_body(trial_a, "naturalness", "whole", "answer-P07-1-0")  # P07's first answer, sent again
    assert post("/api/answer", replay) == (200, {"stored": False})
    assert post("/api/answer", {**replay, "participant": "P08", "seq": trial_b["seq"]})[0] == 409  # as P08's
    assert post("/api/answer", {**body, "seq": trial_a["seq"] + 1, "answer": "answer-next-1"})[0] == 409
    assert post("/api/answer", {**body, "seq": 1, "answer": "answer-done-1"})[0] == 409  # a trial done
    assert post("/api/answer", {**body, "participant": "P08", "answer": "answer-other-1"})[0] == 409
    assert post("/api/answer", {**body, "value": 6, "answer": "answer-range-1"})[0] == 400
    assert post("/api/answer", {**body, "value": True, "answer": "answer-bool-1"})[0] == 400
    assert post("/api/answer", {**body, "scale": "skill", "answer": "answer-scale-1"})[0] == 400
    assert post("/api/answer", {**body, "answer": "short"})[0] == 400
    status, lacking = post("/api/done", {"participant": "P07", "seq": trial_a["seq"]})
    assert status == 409 and lacking["error"] == read_protocol(DEMO).texts.missing
    assert set(lacking["lacking"]) == {"naturalness/whole", "quality/whole", "walk_limp/whole"}
    assert stored_answers(db, "P07") == a.given and stored_answers(db, "P08") == {}
    assert count(db, "SELECT COUNT(*) FROM answer_history") == len(a.given)  # P07's first trial: 3 scales, 1 text


def _movie(p: ApiParticipant, trial: dict) -> dict:
    return {"participant": p.participant, "seq": trial["seq"], "presented": 6, "dropped": 0, "intervals": [0.1] * 2,
            "window_px": [800, 600], "device_pixel_ratio": 2.0, "user_agent": "x", "started": "2026"}  # fmt: skip


@pytest.mark.parametrize(
    ("k", "intervals", "presented", "flagged"),
    [(0, [1 / 60] * 6, 6, None), (1, [1 / 60] * 5 + [1 / 60 + 0.016], 6, None),
     (2, [1 / 60] * 5 + [1 / 60 + 0.018], 6, "ms"), (3, [0.05] * 4, 4, "ms"), (4, [1 / 60] * 6, 5, None),
     (5, [1 / 60] * 6, 4, "2 of 6 frames skipped")],
)  # fmt: skip
def test_a_showing_is_flagged_by_the_lab_sessions_rule(shared, k, intervals, presented, flagged):
    """[display] of the demo: one refresh period (60 Hz: 16.7 ms) of duration error, at most one frame skipped."""
    client, db = shared
    p = ApiParticipant(client_post(client), f"P50{k}")
    p.complete(stop_after=0)
    trial = p.step()["trial"]
    answer = p.movie(trial, "showing-flag-1", intervals=intervals, presented=presented)
    error = sum(intervals) - trial["frames"] / trial["fps"]
    expected = abs(error) > 1 / 60 or trial["frames"] - presented > 1  # the rule, computed here
    assert (answer["timing_flag"] is not None) == expected and (flagged is None) == (not expected)
    if flagged:
        assert flagged in answer["timing_flag"]
    with sqlite3.connect(db) as con:
        row = con.execute("SELECT duration_s, intended_s, skipped, timing_flag, device_pixel_ratio, refresh_hz "
                          "FROM trials JOIN sessions USING (session) WHERE seq = ? AND participant = ?",
                          (trial["seq"], p.participant)).fetchone()  # fmt: skip
    assert row[:4] == (pytest.approx(sum(intervals)), pytest.approx(0.1), 6 - presented, answer["timing_flag"])
    assert row[4:] == (1.0, 60.0)


def test_requests_per_client_are_bounded(demo_set, tmp_path):
    with TestClient(create_app(DEMO, [demo_set], tmp_path / "web.db", rate=5)) as client:
        codes = [client.get("/api/protocol").status_code for _ in range(7)]
    assert codes == [200] * 5 + [429] * 2


def test_no_page_loads_anything_from_another_host(shared):
    client, _ = shared
    page = client.get("/?participant=P07")
    assert page.status_code == 200
    csp = page.headers["content-security-policy"]
    assert "default-src 'self'" in csp and "script-src 'self';" in csp and "connect-src 'self'" in csp
    assert page.headers["x-content-type-options"] == "nosniff" and page.headers["referrer-policy"] == "no-referrer"
    loaded = re.findall(r'(?:src|href)="([^"]+)"', page.text)
    assert loaded and all(not re.match(r"[a-z]+:|//", url) for url in loaded), loaded  # relative: this server
    for url in loaded:
        body = client.get("/" + url)
        assert body.status_code == 200, url
        assert "sourceMappingURL" not in body.text  # jsPsych's point to unpkg.com: removed
        assert not re.search(r"""(?:import\s*\(|url\(|@import|\bsrc\s*=|fetch\()\s*['"]?(?:https?:)?//""", body.text)
    assert re.search(r"fetch\(path", client.get("/static/session.js").text)


def test_missing_jspsych_says_how_to_install(demo_set, tmp_path):
    with pytest.raises(InputError, match=r"jsPsych 8 is not installed there .*scripts/setup\.sh, or: npm install "
                       r"--prefix .*jspsych@8\.3\.0"):  # fmt: skip
        create_app(DEMO, [demo_set], tmp_path / "web.db", npm=tmp_path / "none")
    wrong = tmp_path / "old"
    for path in vendor.vendor_files(vendor.DEFAULT_NPM).values():
        target = wrong / path.relative_to(vendor.DEFAULT_NPM)
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(path, target)
    (wrong / "node_modules/jspsych/package.json").write_text('{"version": "7.3.4"}')
    with pytest.raises(InputError, match=r"jspsych is 7\.3\.4, the session needs 8\.3\.0"):
        create_app(DEMO, [demo_set], tmp_path / "web.db", npm=wrong)
    assert not (tmp_path / "web.db").exists() or count(tmp_path / "web.db", "SELECT COUNT(*) FROM sessions") == 0


WEB_BAD = [
    ('participant_param = "PROLIFIC PID"', "web.participant_param", "expected a query parameter name"),
    ('participant_param = ""', "web.participant_param", "expected a query parameter name"),
    ('study_param = "participant"', "web.study_param", "named twice"),
    ('completion_url = "http://panel.example/done"', "web.completion_url", "expected an https:// address"),
    ('completion_url = "https://panel.example/\\"><script>"', "web.completion_url", "without spaces or quotes"),
    ('completion_url = "https://panel.example/?cc={code}"', "web.completion_url", "has {code} but"),
    ('completion_code = "C0 DE"', "web.completion_code", "expected 1..64 letters"),
    ('completion_code = "C0DE"\ncompletion = "Thanks"', "web.completion", "expected a text with {code}"),
    ("min_window = [50, 600]", "web.min_window", "expected [width, height] in CSS pixels"),
    ("fullscreen = 1", "web.fullscreen", "expected true or false, found 1"),
    ('connection_lost = " "', "web.connection_lost", "expected a non-empty text"),
    ("completion_cod = 1", "web.completion_cod", "did you mean 'completion_code'"),
]


@pytest.mark.parametrize(("line", "field", "says"), WEB_BAD, ids=[w[1] + str(i) for i, w in enumerate(WEB_BAD)])
def test_web_table_fields_are_checked(tmp_path, line, field, says):
    path = tmp_path / "p.toml"
    path.write_text(DEMO.read_text(encoding="utf-8") + f"\n[web]\n{line}\n", encoding="utf-8")
    with pytest.raises(InputError) as info:
        read_protocol(path)
    assert info.value.where == field and says in info.value.detail, str(info.value)


def test_the_lab_session_reads_a_protocol_with_a_web_table(tmp_path):
    """The lab ignores [web]: the protocol's lab fields read the same with and without it."""
    path = tmp_path / "p.toml"
    path.write_text(DEMO.read_text(encoding="utf-8") + '\n[web]\nparticipant_param = "PROLIFIC_PID"\n')
    with_web, without = read_protocol(path), read_protocol(DEMO)
    assert with_web.web.participant_param == "PROLIFIC_PID" and without.web.participant_param == "participant"
    for field in ("display", "texts", "blocks", "fields", "order", "id_pattern", "repeats"):
        assert getattr(with_web, field) == getattr(without, field)


def test_the_admin_view_is_behind_a_token(demo_set, tmp_path):
    db = tmp_path / "web.db"
    token = "t0ken-" + "x" * 20
    with TestClient(create_app(DEMO, [demo_set], db, admin_token=token)) as client:
        ApiParticipant(client_post(client), "P07").complete(stop_after=2)
        for headers in ({}, {"authorization": "Bearer wrong"}, {"authorization": token}):
            assert client.get("/admin/status", headers=headers).status_code == 404
        status = client.get("/admin/status", headers={"authorization": f"Bearer {token}"})
        assert status.status_code == 200 and "P07" in status.text and "running" in status.text
        copy = client.get("/admin/db", headers={"authorization": f"Bearer {token}"})
    assert copy.status_code == 200 and copy.content.startswith(b"SQLite format 3\x00")
    (tmp_path / "copy.db").write_bytes(copy.content)
    assert stored_answers(tmp_path / "copy.db", "P07") == stored_answers(db, "P07")
    with pytest.raises(InputError, match="at least 16 characters"):
        create_app(DEMO, [demo_set], tmp_path / "other.db", admin_token="short")


def test_analyze_reads_the_web_database_like_a_lab_one(demo_set, tmp_path):
    db = tmp_path / "web.db"
    with TestClient(create_app(DEMO, [demo_set], db)) as client:
        for k in range(4):
            ApiParticipant(client_post(client), f"P1{k}", info=INFO | {"group": ("naive", "expert")[k % 2]}).complete()
    plan = tmp_path / "plan.toml"
    plan.write_text('[plan]\nname = "web"\nunknown_levels = "drop"\n[[anova]]\nid = "nat"\n'
                    'title = "naturalness by movie"\nblock = "locomotion"\nscale = "naturalness"\n'
                    'within = ["stimulus"]\n')  # fmt: skip
    assert main(["analyze", str(plan), "--data", str(db), "--out", str(tmp_path / "res")]) == 0
    table = (tmp_path / "res" / "tables.txt").read_text(encoding="utf-8")
    assert "nat" in table
    flags = timing_flags(db)
    assert flags is not None and len(flags) == 0  # the scripted showings kept their duration


@pytest.mark.parametrize(
    ("args", "says"),
    [(["--db", "{tmp}"], "expected an SQLite database file, found the folder"),
     (["--db", "{tmp}/text.db"], "not a readable SQLite database"),
     (["--db", "{tmp}/none/web.db"], "expected a file in an existing folder"),
     (["--jspsych", "{tmp}"], "jsPsych 8 is not installed there"),
     (["--admin-token-file", "{tmp}"], "expected a file with the token, found the folder"),
     (["--admin-token-file", "{tmp}/short.txt"], "at least 16 characters"),
     (["--port", "70000"], "expected a port from 1 to 65535"),
     (["--rate", "0"], "expected a number >= 1")],
    ids=["db-folder", "db-text", "db-no-folder", "no-jspsych", "token-folder", "token-short", "port", "rate"],
)  # fmt: skip
def test_serve_refuses_bad_input_in_one_line(demo_set, tmp_path, capsys, args, says):
    (tmp_path / "text.db").write_text("participant,value\nP07,3\n")
    (tmp_path / "short.txt").write_text("abc\n")
    before = (tmp_path / "text.db").read_bytes()
    argv = ["session", "serve", str(DEMO), "--stimuli", str(demo_set), "--db", str(tmp_path / "web.db")]
    argv += [a.replace("{tmp}", str(tmp_path)) for a in args]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert says in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert (tmp_path / "text.db").read_bytes() == before


def test_serve_refuses_a_database_of_another_study(demo_set, tmp_path, capsys):
    db = tmp_path / "web.db"
    other = tmp_path / "other.toml"
    other.write_text(DEMO.read_text(encoding="utf-8").replace('name = "morphlab demo', 'name = "another study', 1))
    with TestClient(create_app(other, [demo_set], db)) as client:
        ApiParticipant(client_post(client), "P07").complete(stop_after=0)
    with pytest.raises(InputError, match="holds the sessions of the study 'another study"):
        create_app(DEMO, [demo_set], db)


def test_the_demo_session_in_headless_chromium(demo_set, tmp_path):
    """The real page in Chromium: the form, texts, movies, rating pages; closed in the middle of a rating page and
    the link opened again (the session resumes there, the stored report put back as text), completed; the database
    holds exactly the answers typed and clicked, with the browser's timing; no request leaves the server; markup in
    a report is never rendered nor run."""
    from tests.web_browser import BrowserParticipant, chromium

    browser = chromium()
    db = tmp_path / "web.db"
    server = Server(demo_set, db).start()
    try:
        with browser as launched:
            participant = BrowserParticipant(launched, f"{server.url}/?participant=P07", INFO)
            participant.run(stop_after=3)
            seq = participant.state("state.step.trial.seq")
            report = {"participant": "P07", "seq": seq, "answer": "answer-markup-1", "scale": "free_report",
                      "part": "whole", "text": MARKUP, "rt_s": 2.0}  # fmt: skip
            assert http_post(server.url)("/api/answer", report) == (200, {"stored": True})  # as if typed before
            participant.reopen()
            end = participant.run()
    finally:
        server.stop()
    assert "The session is complete" in end
    assert participant.given[(seq, "free_report", "whole")] == MARKUP  # put back into the box as it was typed
    assert stored_answers(db, "P07") == participant.given
    assert participant.foreign == [] and participant.xss is None and participant.errors == []
    assert not [url for url in participant.requests if "x-loaded" in url]
    with sqlite3.connect(db) as con:
        rows = con.execute("SELECT frames_shown, dropped, duration_s, intended_s, skipped, timing_flag, "
                           "window_px, device_pixel_ratio, user_agent, refresh_hz FROM trials ORDER BY seq"
                           ).fetchall()  # fmt: skip
        runs = con.execute("SELECT runs, status FROM sessions").fetchone()
    assert runs == (2, "completed")
    for shown, dropped, duration, intended, skipped, flag, window, ratio, agent, refresh in rows:
        assert 1 <= shown <= 6 and dropped >= 0 and skipped == 6 - shown and intended == pytest.approx(0.1)
        assert 0.05 < duration < 2 and window == "1280x900" and ratio == 1 and "Chrome" in agent
        expected = abs(duration - intended) > 1 / refresh + 1e-9 or skipped > 1  # the lab's rule, here
        assert (flag is not None) == expected, (duration, skipped, refresh, flag)


def test_the_lab_session_does_not_resume_a_browser_session(shared, demo_set):
    client, db = shared
    ApiParticipant(client_post(client), "P601").complete(stop_after=1)
    with pytest.raises(InputError, match=r"begun in the browser \(session serve\)"):
        prepare(DEMO, [demo_set], db, "P601", [f"{k}={v}" for k, v in INFO.items()], resume=True)


def test_what_the_browser_says_of_itself_is_kept_only_where_it_makes_sense(shared):
    client, db = shared
    odd = {"window_px": ["wide", -1], "screen_px": [1920, 1080], "refresh_hz": "fast", "user_agent": 5,
           "device_pixel_ratio": 2.5, "browser": "x" * 2000}  # fmt: skip
    body = {"params": {"participant": "P602"}, "run": "run-odd-env", "info": INFO, "environment": odd}
    assert client.post("/api/begin", json=body).json()["state"] == "running"
    with sqlite3.connect(db) as con:
        env = json.loads(con.execute("SELECT environment FROM sessions WHERE participant = 'P602'").fetchone()[0])
    assert env["window_px"] is None and env["screen_px"] == [1920, 1080] and env["refresh_hz"] is None
    assert env["user_agent"] is None and env["device_pixel_ratio"] == 2.5 and len(env["browser"]) == 512
