"""Property-based tests of the writers (issue 18): mutated set protocols, manifests, session protocols and
hostile --out / --db / --data paths given to `stimuli build`, `render`, `preview`, `session run --simulate`,
`session export` and `analyze --data`. Every example ends in exit 0 with valid output, or exit 2 with one line
on stderr; never a traceback. Every file of the example's folder is hashed before and after: no file outside
the command's output changes, an input never, a user's file only with --force, and an exit 2 changes nothing
but a new empty output.

Every failing example is collected (not only the first) and listed when the property's test fails; the cases
tried per property and how they ended are printed at the end of the module.
"""

from __future__ import annotations

import json
import shutil
import sqlite3
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, Phase, event, given, settings
from hypothesis import strategies as st

from morphlab.manifest import MANIFEST, probe, read_set, set_hash
from tests.session_harness import xdisplay  # noqa: F401  (a fixture)
from tests.writers_support import (
    SET_PROTOCOL,
    Runner,
    Tally,
    assert_changes_allowed,
    build_set,
    check_outcome,
    cwd,
    db_rows,
    mutate_doc,
    relative_output,
    run_main,
    snapshot,
    toml_dumps,
    write_inputs,
)

pytestmark = pytest.mark.slow  # property-based runs of the writers (not in the quick lane)

TALLY = Tally()
FAILURES: dict[str, list[str]] = {}


def cases(n: int):
    """n examples, reproducible, none shrunk (a failing example is recorded, not minimised)."""
    return settings(
        max_examples=n,
        deadline=None,
        derandomize=True,
        database=None,
        phases=[Phase.explicit, Phase.generate],
        suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
    )


def record(prop: str, argv, check, code) -> None:
    """Run one example's checks and count its exit code; a failure is kept with its command line, so every
    failing case is listed."""
    TALLY.add(prop, f"exit {code}")
    event(f"{prop}: exit {code}")
    try:
        check()
    except AssertionError as exc:
        text = str(exc)
        if "Traceback" in text:  # the exception, not the whole stack
            lines = [line for line in text.replace("\\n", "\n").splitlines() if len(line.strip(" ')\"")) > 3]
            text = "Traceback ... " + lines[-1][:600]
        FAILURES.setdefault(prop, []).append(f"{[str(a) for a in argv]!r}\n    {text[:1500]}")
        TALLY.add(prop, "FAILED")
        event("FAILED")


def no_failures(prop: str) -> None:
    found = FAILURES.get(prop, [])
    assert not found, f"{len(found)} failing cases of {prop}:\n" + "\n".join(found)


@pytest.fixture(scope="module", autouse=True)
def counts(request):
    yield
    reporter = request.config.pluginmanager.getplugin("terminalreporter")
    text = "writer properties, cases tried:\n" + TALLY.report()
    capture = request.config.pluginmanager.getplugin("capturemanager")
    if reporter is not None and capture is not None:
        with capture.global_and_fixture_disabled():  # shown even when output is captured
            reporter.write_line("\n" + text)


# -- fixtures ---------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> Path:
    return write_inputs(tmp_path_factory.mktemp("inputs"))


@pytest.fixture(scope="module")
def built(inputs, tmp_path_factory) -> Path:
    return build_set(inputs, tmp_path_factory.mktemp("built") / "set")


@pytest.fixture(scope="module")
def runner(xdisplay):  # noqa: F811
    r = Runner(xdisplay)
    yield r
    r.close()


@pytest.fixture(scope="module")
def study(runner, inputs, built, tmp_path_factory) -> Path:
    """A session database of two simulated participants on the built set."""
    folder = tmp_path_factory.mktemp("study")
    shutil.copytree(built, folder / "set")
    shutil.copy(inputs / "session.toml", folder)
    for p in ("SIM01", "SIM02"):
        argv = ["session", "run", "session.toml", "--stimuli", "set", "--participant", p, "--simulate", "--db", "s.db"]
        code, out, err = runner(argv, folder)
        assert code == 0, err
    return folder / "s.db"


USER_FILES = {"user/notes.txt": "the lab's notes\n", "user/manifest.json": '{"name": "my web app", "version": 1}\n'}


def workspace(root: Path, inputs: Path, built: Path | None = None) -> Path:
    """root/w: the inputs, optionally a copy of the built set, a user's folder; root/sibling.txt beside it."""
    work = root / "w"
    shutil.copytree(inputs, work)
    if built is not None:
        shutil.copytree(built, work / "set")
    for name, text in USER_FILES.items():
        (work / name).parent.mkdir(exist_ok=True)
        (work / name).write_text(text)
    (root / "sibling.txt").write_text("beside the working folder\n")
    return work


def protected(force: bool, inputs: list[str]) -> list[str]:
    """Paths (relative to the example root) that must be unchanged: inputs always, a user's files unless --force."""
    user = [] if force else ["sibling.txt", *(f"w/{n}" for n in USER_FILES), "w/walk.bvh", "w/limp.bvh"]
    return [*inputs, *user]


def assert_unchanged(argv, before: dict, after: dict, paths: list[str]) -> None:
    bad = {p: ("gone" if p not in after else "changed") for p in paths if p in before and after.get(p) != before[p]}
    assert not bad, (argv, "destroyed or changed", bad)


# -- strategies -------------------------------------------------------------------------------------------------

HOSTILE = [
    "", " ", "..", "../x", "/etc/passwd", "/tmp/abs.mp4", "{id.__class__}", "{id}/..", "{id}", "{id}.mp4",
    "manifest.json", "contact_sheet.png", "²", "loco_../../x", "a%41", "x#1", "\n", "walk.bvh", "set.toml",
    ".morphlab-run.json", "png", "mp4",
    0, -1, 1, 2, 3, 47, 2**63 - 1, 2**64, 1e-300, 1e-10, 1e300, float("nan"), float("inf"), -float("inf"), 0.5,
    100000, True, [], [0.5], ["walk.bvh"], ["walk.bvh", "walk.bvh"], {}, {"a": 1}, [1, "x"],
]  # fmt: skip
KEYS = ["file", "format", "id", "prefix", "block", "duration", "width", "height", "fps", "style", "samples",
        "prototype_names", "steps", "weights", "method", "size", "render", "unknown"]  # fmt: skip
MUTATIONS = st.lists(
    st.tuples(
        st.sampled_from(["drop", "set", "set", "set", "add"]),
        st.integers(0, 10**6),
        st.sampled_from(HOSTILE),
        st.sampled_from(KEYS),
    ),
    min_size=0,
    max_size=2,
)
OUTS = ["new", "user", ".", "..", "new/..", "walk.bvh", "set.toml", "a%41b", "x#1", "with space", "new\nline",
        "user/notes.txt", "user/manifest.json", "", "sub/deeper"]  # fmt: skip
SIZES = [None, None, None, "64x48", "²x48", "64x47", "0x0", "2x2", "100000x100000", "x", "-64x48", "64x48x2"]
FPS = ["60", "20", "1e-300", "1e-10", "0", "-5", "nan", "inf", "1e300", "²", "1000"]


def outputs_of(root: Path, work: Path, out: str, extra: tuple[str, ...] = ()) -> list[str]:
    rel = relative_output(root, out, work)
    return [r for r in [rel, *(relative_output(root, f"{out}{e}", work) for e in extra)] if r is not None]


# -- stimuli build ----------------------------------------------------------------------------------------------


def test_build_with_mutated_protocols_and_outputs(inputs, built, tmp_path_factory, capsys):
    base = tomllib.loads(SET_PROTOCOL)

    @cases(40)
    @given(
        muts=st.one_of(st.just([]), MUTATIONS),
        proto=st.sampled_from(["p.toml"] * 8 + ["user", "walk.bvh", "missing.toml"]),
        out=st.sampled_from(["new"] * 10 + ["set"] * 3 + OUTS + ["p.toml"]),
        size=st.sampled_from([None] * 6 + SIZES),
        force=st.booleans(),
        prebuilt=st.booleans(),
    )
    def prop(muts, proto, out, size, force, prebuilt):
        root = tmp_path_factory.mktemp("build")
        work = workspace(root, inputs, None)
        (work / "p.toml").write_text(toml_dumps(mutate_doc(base, muts)), encoding="utf-8")
        if prebuilt:  # an earlier build of the set in set/
            shutil.copytree(built, work / "set")
        argv = ["stimuli", "build", proto, "--out", out, "--no-progress"]
        argv += ["--size", size] if size else []
        argv += ["--force"] if force else []
        before = snapshot(root)
        with cwd(work):
            code, _, err = run_main(argv, capsys)
        after = snapshot(root)

        def check():
            check_outcome(argv, code, err)
            outs = outputs_of(root, work, out)
            assert_unchanged(argv, before, after, protected(force, ["w/p.toml", "w/walk.bvh", "w/limp.bvh"]))
            diff = assert_changes_allowed(argv, code, before, after, outs)
            if not muts and proto == "p.toml" and out == "new" and size in (None, "64x48"):
                assert code == 0, (argv, "a valid build failed", err)
            if code == 0:
                sset = read_set(work / out, verify=True)
                assert sset.complete and sset.stimuli
                for e in sset.stimuli.values():  # every movie inside the set folder
                    assert (work / out).resolve() in e.path.resolve().parents, (argv, e.file)
                assert not [k for k in after if k.endswith(".part")], (argv, "temporary files left", diff)

        record("build", [*argv, f"mutations: {muts}", f"prebuilt set/: {prebuilt}"], check, code)

    prop()
    no_failures("build")


# -- stimuli render ---------------------------------------------------------------------------------------------


def test_render_with_hostile_arguments_and_settings(inputs, tmp_path_factory, capsys):
    base = tomllib.loads(SET_PROTOCOL)

    @cases(40)
    @given(
        motion=st.sampled_from(["walk.bvh"] * 5 + ["limp.bvh", "set.toml", "user", "missing.bvh", ""]),
        out=st.sampled_from(["new.mp4"] * 8 + ["new"] + [o + ".mp4" for o in OUTS[:11]] + OUTS),
        size=st.sampled_from([None] * 6 + SIZES),
        fps=st.sampled_from([None] * 6 + FPS),
        settings_muts=st.one_of(st.none(), st.none(), MUTATIONS, st.just("render = 5")),
        style=st.sampled_from([None, None, "avatar", "points"]),
    )
    def prop(motion, out, size, fps, settings_muts, style):
        root = tmp_path_factory.mktemp("render")
        work = workspace(root, inputs)
        argv = ["stimuli", "render", motion, "--out", out]
        if size is None and fps is None:
            argv += ["--size", "64x48"]  # keeps the example short
        argv += ["--size", size] if size else []
        argv += ["--fps", fps] if fps else []
        argv += ["--style", style] if style else []
        if settings_muts is not None:
            text = settings_muts if isinstance(settings_muts, str) else toml_dumps(mutate_doc(base, settings_muts))
            (work / "r.toml").write_text(text, encoding="utf-8")
            argv += ["--settings", "r.toml"]
        before = snapshot(root)
        with cwd(work):
            code, _, err = run_main(argv, capsys)
        after = snapshot(root)

        def check():
            check_outcome(argv, code, err)
            assert_unchanged(argv, before, after, protected(False, ["w/walk.bvh", "w/limp.bvh", "w/set.toml"]))
            assert_changes_allowed(argv, code, before, after, outputs_of(root, work, out))
            valid = not settings_muts and size in (None, "64x48") and fps in (None, "60", "20") and style != "points"
            if motion == "walk.bvh" and out == "new.mp4" and valid:
                assert code == 0, (argv, "a valid render failed", err)
            if code == 0:
                target = work / out
                if target.suffix == ".mp4":
                    assert probe(target).frames > 0
                else:
                    assert sorted(target.glob("*.png")), (argv, "no PNG frames")
                assert not [k for k in after if k.endswith(".part")], (argv, "temporary files left")

        record("render", [*argv, f"settings: {settings_muts}"], check, code)

    prop()
    no_failures("render")


# -- manifests: stimuli preview ------------------------------------------------------------------------------------

MANIFEST_VALUES = [
    "../x.mp4", "/etc/passwd", "manifest.json", "loco_walk.mp4", "loco_limp.mp4", "", ".", "..", "a/../../x",
    "0" * 64, "f" * 63, 99999, 4, 100000, 0, -1, 1e300, float("nan"), None, [], {}, "x", 2**63 - 1, 60.0, 1,
    "loco_walk", True,
]  # fmt: skip
MANIFEST_MUTATIONS = st.lists(
    st.tuples(
        st.sampled_from(["drop", "set", "set", "set", "add"]),
        st.integers(0, 10**6),
        st.sampled_from(MANIFEST_VALUES),
        st.sampled_from(["file", "width", "frames", "fps", "sha256", "id", "extra", "complete"]),
    ),
    min_size=1,
    max_size=2,
)
WHOLE_MANIFESTS = ["[]", "null", '{"stimuli": 5}', "", "{", '"x"', '{"format": "morphlab.stimulus-set/1"}']


def mutated_manifest(folder: Path, draw) -> str:
    """Mutate folder/manifest.json: whole documents, field mutations (re-hashed or not), a movie swapped."""
    path = folder / MANIFEST
    kind = draw(st.sampled_from(["fields", "fields", "fields", "whole", "swap", "duplicate"]), "manifest kind")
    doc = json.loads(path.read_text())
    if kind == "whole":
        text = draw(st.sampled_from(WHOLE_MANIFESTS), "manifest")
        path.write_text(text)
        return f"whole {text!r}"
    if kind == "swap":  # another movie of the set under a movie's name, manifest untouched or re-hashed
        a, b = doc["stimuli"][0]["file"], doc["stimuli"][3]["file"]
        shutil.copyfile(folder / b, folder / a)
        return "swap"
    if kind == "duplicate":
        doc["stimuli"].append(dict(doc["stimuli"][0]))
    else:
        muts = draw(MANIFEST_MUTATIONS, "mutations")
        doc = mutate_doc(doc, muts)
    if draw(st.booleans(), "rehash") and isinstance(doc, dict) and isinstance(doc.get("stimuli"), list):
        try:
            doc["content_hash"] = set_hash(doc["stimuli"])
        except Exception:  # entries that cannot be hashed stay as they are
            pass
    path.write_text(json.dumps(doc, indent=1))
    return kind


def test_preview_with_mutated_manifests_and_outputs(inputs, built, tmp_path_factory, capsys):
    @cases(40)
    @given(data=st.data())
    def prop(data):
        root = tmp_path_factory.mktemp("preview")
        work = workspace(root, inputs, built)
        what = mutated_manifest(work / "set", data.draw) if data.draw(st.booleans(), "mutate") else "valid"
        out = data.draw(
            st.sampled_from([None, None, "sheet.png", "set/contact_sheet.png", "set/manifest.json",
                             "set/loco_walk.mp4", "set", "user/notes.txt", "user", "..", "a%41.png", "x#1.png",
                             "new\nline.png", "walk.bvh", "", "/tmp/../" + str(root / "abs.png")]),
            "out",
        )  # fmt: skip
        frames = data.draw(st.sampled_from([None, None, "1", "0", "-1", "1000000", "nan", "²"]), "frames")
        argv = ["stimuli", "preview", data.draw(st.sampled_from(["set"] * 5 + ["user", "missing", "walk.bvh"]))]
        argv += ["--out", out] if out is not None else []
        argv += ["--frames", frames] if frames else []
        before = snapshot(root)
        with cwd(work):
            code, _, err = run_main(argv, capsys)
        after = snapshot(root)
        target = out if out is not None else "set/contact_sheet.png"

        def check():
            check_outcome(argv, code, err)
            inputs_ = [k for k in before if k.startswith("w/set/") and k != "w/set/contact_sheet.png"]
            assert_unchanged(argv, before, after, protected(False, inputs_ + ["w/walk.bvh"]))
            assert_changes_allowed(argv, code, before, after, outputs_of(root, work, target))
            if code == 0:
                assert (work / target).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
                assert not [k for k in after if k.endswith(".part")], (argv, "temporary files left")

        record("preview", [*argv, f"manifest: {what}"], check, code)

    prop()
    no_failures("preview")


# -- session run --simulate ------------------------------------------------------------------------------------------

SESSION_VALUES = [
    [100000, 100000], [0, 0], [1, 1], [-1, 5], "x", 1e300, float("nan"), 2**63 - 1, 0, "", "²",
    ["loco_walk", "loco_walk"], ["missing"], ["../x"], [], {}, True, "random", "counterbalanced",
]  # fmt: skip


def test_session_run_with_mutations(inputs, built, runner, study, tmp_path_factory):
    base = tomllib.loads((inputs / "session.toml").read_text())

    @cases(12)
    @given(data=st.data())
    def prop(data):
        root = tmp_path_factory.mktemp("session")
        work = workspace(root, inputs, built)
        what = "valid"
        kind = data.draw(st.sampled_from(["protocol", "protocol", "manifest", "db", "valid"]), "kind")
        if kind == "protocol":
            muts = data.draw(
                st.lists(st.tuples(st.sampled_from(["drop", "set", "set"]), st.integers(0, 10**6),
                                   st.sampled_from(SESSION_VALUES), st.just("x")), min_size=1, max_size=2),
                "mutations",
            )  # fmt: skip
            if data.draw(st.booleans(), "display.size"):
                muts = [("set", 0, data.draw(st.sampled_from(SESSION_VALUES[:4])), "x")]
                doc = json.loads(json.dumps(base))
                doc["display"]["size"] = muts[0][2]
            else:
                doc = mutate_doc(base, muts)
            (work / "session.toml").write_text(toml_dumps(doc), encoding="utf-8")
            what = f"protocol {muts}"
        elif kind == "manifest":
            what = "manifest " + mutated_manifest(work / "set", data.draw)
        shutil.copyfile(study, work / "other.db")
        (work / "trunc.db").write_bytes(study.read_bytes()[:5000])
        db = data.draw(
            st.sampled_from(["s.db"] * 3 + ["other.db", "trunc.db", "user", "user/notes.txt", "set/manifest.json",
                             "x%41.db", "s#1.db", "with space.db", "new/s.db", "session.toml"])
            if kind == "db" else st.just("s.db"),
            "db",
        )  # fmt: skip
        participant = data.draw(st.sampled_from(["SIM03"] * 4 + ["SIM01", "a/b", "../x", ""]), "participant")
        argv = ["session", "run", "session.toml", "--stimuli", "set", "--db", db, "--participant", participant,
                "--simulate"]  # fmt: skip
        argv += ["--resume"] if data.draw(st.booleans(), "resume") else []
        before = snapshot(root)
        code, _, err = runner(argv, work)
        after = snapshot(root)

        def check():
            check_outcome(argv, code, err)
            inputs_ = [k for k in before if k.startswith("w/set/")] + ["w/session.toml"]
            assert_unchanged(argv, before, after, protected(False, inputs_))
            siblings = ("-wal", "-shm", "-journal", *(f".session-{i}.lock" for i in range(1, 5)))
            assert_changes_allowed(argv, code, before, after, outputs_of(root, work, db, siblings))
            if kind == "valid" and participant == "SIM03" and "--resume" not in argv:
                assert code == 0, (argv, "a valid session failed", err)
            if code == 0:
                assert db_rows(work / db, "PRAGMA integrity_check") == [("ok",)]
                done = db_rows(work / db, f"SELECT COUNT(*) FROM trials t JOIN sessions s ON t.session = s.session "
                                          f"WHERE s.participant = '{participant}' AND t.done IS NOT NULL")  # fmt: skip
                assert done[0][0] >= 2, (argv, "session ended without its trials done", done)

        record("session", [*argv, what], check, code)

    prop()
    no_failures("session")


# -- session export ----------------------------------------------------------------------------------------------


def _db_variant(study: Path, work: Path, kind: str) -> str:
    """A database given to export / analyze: the study, a damaged copy or something that is no database."""
    name = "study.db"
    path = work / name
    data = study.read_bytes()
    if kind == "copy":
        path.write_bytes(data)
    elif kind == "truncated":
        path.write_bytes(data[: len(data) // 2])
    elif kind == "header":
        path.write_bytes(b"SQLite format 3\x00" + b"\xff" * 84 + data[100:])
    elif kind == "text":
        path.write_text("participant,block\nP1,kata\n")
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "folder":
        path.mkdir()
    elif kind in ("no practice", "huge trial", "inf rt", "bad value"):
        path.write_bytes(data)
        con = sqlite3.connect(path)
        sql = {
            "no practice": "DROP TABLE practice_responses",
            "huge trial": f"UPDATE responses SET trial = {2**63 - 1}",
            "inf rt": "UPDATE responses SET rt_s = 9e999",
            "bad value": "UPDATE responses SET value = 7 WHERE value IS NOT NULL",
        }[kind]
        con.execute(sql)
        con.commit()
        con.close()
    return name


DB_KINDS = ["copy"] * 4 + ["truncated", "header", "text", "empty", "folder", "no practice", "huge trial", "inf rt",
                           "bad value", "missing"]  # fmt: skip


def test_export_with_damaged_databases_and_hostile_outputs(inputs, study, tmp_path_factory, capsys):
    responses = db_rows(study, "SELECT COUNT(*) FROM responses")[0][0]

    @cases(40)
    @given(
        kind=st.sampled_from(DB_KINDS),
        out=st.sampled_from(["export"] * 4 + OUTS + ["study.db"]),
        force=st.booleans(),
    )
    def prop(kind, out, force):
        root = tmp_path_factory.mktemp("export")
        work = workspace(root, inputs)
        db = _db_variant(study, work, kind)
        argv = ["session", "export", db, "--out", out] + (["--force"] if force else [])
        before = snapshot(root)
        with cwd(work):
            code, _, err = run_main(argv, capsys)
        after = snapshot(root)

        def check():
            check_outcome(argv, code, err)
            db_files = [k for k in before if k.startswith("w/study.db")]
            assert_unchanged(argv, before, after, protected(force, db_files))
            assert_changes_allowed(argv, code, before, after, outputs_of(root, work, out))
            if kind == "copy" and out == "export":
                assert code == 0, (argv, "a valid export failed", err)
            if code == 0:
                import csv

                with open(work / out / "responses.csv", newline="", encoding="utf-8") as fh:
                    rows = list(csv.DictReader(fh))
                if kind == "copy":
                    assert len(rows) == responses, (argv, len(rows), responses)
                assert not [k for k in after if k.endswith(".part")], (argv, "temporary files left")

        record("export", [*argv, f"db: {kind}"], check, code)

    prop()
    no_failures("export")


# -- analyze --data -------------------------------------------------------------------------------------------------

# a literal name and the file an SQLite URI (or a '#' fragment, a '?' query) would make of it
URI_NAMES = [("uri/s%41.db", "uri/sA.db"), ("study#1.db", "study"), ("q?mode=ro.db", "q"),
             ("with space.db", None), ("uri/%2e%2e/x.db", "x.db"), ("plain.db", None)]  # fmt: skip


def test_analyze_reads_the_named_database_and_no_other(inputs, study, tmp_path_factory, capsys):
    @cases(30)
    @given(
        names=st.sampled_from(URI_NAMES),
        literal=st.sampled_from(["copy", "copy", "missing", "text", "huge trial", "inf rt", "bad value",
                                 "truncated"]),
        decoy=st.sampled_from(["copy", "text"]),
        out=st.sampled_from(["results"] * 4 + ["user", ".", "..", "study.db", "a%41", "x#1"]),
        force=st.booleans(),
    )  # fmt: skip
    def prop(names, literal, decoy, out, force):
        root = tmp_path_factory.mktemp("analyze")
        work = workspace(root, inputs)
        name, decoded = names
        (work / name).parent.mkdir(parents=True, exist_ok=True)
        if literal != "missing":
            (work / name).write_bytes((work / _db_variant(study, work, literal)).read_bytes())
        if decoded is not None:
            (work / decoded).parent.mkdir(parents=True, exist_ok=True)
            (work / decoded).write_bytes(
                study.read_bytes() if decoy == "copy" else b"participant\nnot the database named\n"
            )
        argv = ["analyze", "plan.toml", "--data", name, "--out", out] + (["--force"] if force else [])
        before = snapshot(root)
        with cwd(work):
            code, _, err = run_main(argv, capsys)
        after = snapshot(root)

        def check():
            check_outcome(argv, code, err)
            data_files = [k for k in before if k.startswith(("w/study.db", f"w/{name}"))]
            data_files += [f"w/{decoded}"] if decoded else []
            assert_unchanged(argv, before, after, protected(force, [*data_files, "w/plan.toml"]))
            assert_changes_allowed(argv, code, before, after, outputs_of(root, work, out))
            if literal == "missing" or literal == "text" or literal == "truncated":
                assert code == 2, (argv, "analysed a file other than the one named", err)
            if literal == "copy" and out == "results":
                assert code == 0, (argv, "the database named was not analysed", err)
            if code == 0:
                assert (work / out / "report.html").is_file()

        record("analyze", [*argv, f"literal: {literal}, decoy: {decoy}"], check, code)

    prop()
    no_failures("analyze")
