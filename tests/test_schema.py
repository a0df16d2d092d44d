"""The schema layer (morphlab.schema): every model refuses each bad field with its path; the session and set
readers refuse it with the model's message; every [render] field reaches the renderer's settings; the checks the
models share with the command line are one; TOML round trips; the exported JSON Schemas are up to date, named by
the shipped protocols, and refuse what the models refuse."""

from __future__ import annotations

import copy
import json
import re
import tomllib
from dataclasses import replace
from pathlib import Path

import jsonschema
import pytest

from morphlab.errors import InputError, load_toml
from morphlab.experiment.protocol import read_protocol
from morphlab.schema import KINDS, document_model, kind_of, schema_text
from morphlab.schema.core import field_path, validate
from morphlab.schema.morph import prototype_index
from morphlab.schema.stimuli import RenderTable
from morphlab.stimuli.render import settings
from tests.writers_support import toml_dumps

PROTOCOLS = Path(__file__).resolve().parents[1] / "protocols"
SHIPPED = sorted(PROTOCOLS.glob("*.toml")) + sorted((PROTOCOLS / "segmentation").glob("*.toml"))
BASE = {
    "plan": PROTOCOLS / "paper_analysis.toml",
    "morph": PROTOCOLS / "morph_kata.toml",
    "segmentation": PROTOCOLS / "segmentation" / "pinan_nidan_marcin.toml",
    "stimuli": PROTOCOLS / "stimuli_locomotion_builtin.toml",
    "session": PROTOCOLS / "session_paper.toml",
}
DELETE = object()


def mutated(kind: str, path: tuple, value) -> dict:
    """The base file of a kind with the value at ``path`` set (or deleted: DELETE)."""
    doc = copy.deepcopy(load_toml(BASE[kind]))
    node = doc
    for step in path[:-1]:
        node = node.setdefault(step, {}) if isinstance(step, str) else node[step]
    if value is DELETE:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return doc


def refusal(kind: str, doc: dict) -> InputError:
    with pytest.raises(InputError) as err:
        validate(document_model(kind), doc, "f.toml")
    return err.value


# (kind, path, value, the field path reported, what the message says; json: the JSON Schema refuses it too)
CASES = [
    ("plan", ("plan", "ss_type"), "3", "plan.ss_type", "expected one of 2, 3, found text '3'", True),
    ("plan", ("plan", "ss_type"), True, "plan.ss_type", "expected one of 2, 3, found true", True),
    ("plan", ("plan", "subjetc"), "p", "plan.subjetc", "unknown field (did you mean 'subject'?); expected one of name",
     True),
    ("plan", ("anova", 1, "within"), "method", "anova[1] (kata_skill).within", "expected a list, found text 'method'",
     True),
    ("plan", ("anova", 0, "scale"), DELETE, "anova[0] (kata_naturalness).scale",
     "missing required field (a non-empty text): the scale analysed", True),
    ("plan", ("anova", 2, "between"), ["method"], "anova[2] (kata_skill_martial_arts).between",
     "factor 'method' is also within-subject", False),
    ("plan", ("posthoc", 0, "anova"), "nope", "posthoc[0] (kata_naturalness_continuous_vs_others).anova",
     "expected the id of an [[anova]] (kata_naturalness, kata_skill", False),
    ("plan", ("posthoc",), {"id": "x"}, "posthoc", "expected [[posthoc]] tables (double brackets", True),
    ("plan", ("levels", "method"), ["pca", "pca"], "levels.method[1]", "expected distinct entries, found 'pca' twice",
     False),
    ("plan", ("metrics", "scales"), 5, "metrics.scales", "expected a list, found 5", True),
    ("plan", ("free_reports", "categories", "foot sliding"), {"en": [""]},
     'free_reports.categories."foot sliding".en[0]', "expected a non-empty text, found ''", True),
    ("plan", ("exclude",), {"rules": [{"column": "rt_s", "below": "0.2"}]}, "exclude.rules[0].below",
     "expected a number, found text '0.2'", True),
    ("plan", ("exclude",), {"rules": [{"column": "rt_s", "below": 30, "above": 1}]}, "exclude.rules[0].above",
     "expected above >= below (30), found 1", False),
    # JSON has no float 3.0 apart from 3: only the model refuses it
    ("morph", ("morph", "steps"), 3.0, "morph.steps", "expected an integer >= 3 and <= 5000, found 3.0", False),
    ("morph", ("morph", "steps"), True, "morph.steps", "found true", True),
    ("morph", ("morph", "steps"), 6000, "morph.steps", "found 6000 (steps 6000 would need about 1.15 GB", True),
    ("morph", ("morph", "ramp", "start", 1), "0", "morph.ramp.start[1]", "expected a number, found text '0'", True),
    ("morph", ("morph", "ramp", "ends"), [0, 1], "morph.ramp.ends", "did you mean 'end'?", True),
    ("morph", ("morph", "lambda"), -1, "morph.lambda", "expected a finite number >= 0, found -1", True),
    ("morph", ("morph", "reference"), 2, "morph.reference", 'expected "average" or a prototype index 0 .. 1, found 2',
     False),
    ("morph", ("morph", "weights"), [0.5, 0.5], "morph.ramp", "expected one weight schedule, found weights, ramp",
     False),
    ("morph", ("morph", "prototypes"), DELETE, "morph.prototypes", "missing required field (a list of non-empty texts)",
     True),
    ("morph", ("morph", "method"), "blend", "morph.method", "expected one of hstmm-constant", True),
    ("morph", ("morph", "per_primitive"), [[1, 0], [1]], "morph.ramp", "one weight schedule", False),
    ("segmentation", ("segmentation", "boundaries", 3), 100, "segmentation.boundaries[3]",
     "expected increasing frames in 0 .. 3268, found 100 after 318", False),
    ("segmentation", ("segmentation", "frames"), "3269", "segmentation.frames", "found text '3269'", True),
    ("segmentation", ("segmentation", "fps"), 0, "segmentation.fps", "expected a frame rate in Hz (a number > 0)",
     True),
    ("segmentation", ("segmentation", "motion"), "../../etc/passwd", "segmentation.motion",
     "expected a path inside the motion-capture folder, found '../../etc/passwd'", False),
    ("segmentation", ("segmentation", "names", 0), 1, "segmentation.names[0]", "expected text, found 1", True),
    ("stimuli", ("render", "width"), 641, "render.width", "expected an even number of pixels", True),
    ("stimuli", ("render", "samples"), 3, "render.samples", "expected one of 0, 2, 4, 8, 9, 16, found 3", True),
    ("stimuli", ("render", "camera", "distance"), 3, "render.camera.fill", "expected either fill or distance", False),
    ("stimuli", ("render", "colors"), {"shirt": [1, 0]}, "render.colors.shirt", "expected an sRGB colour", True),
    ("stimuli", ("render", "floor", "height"), "low", "render.floor.height", '"auto" or a height in m', True),
    ("stimuli", ("stimuli", "methods"), ["blend"], "stimuli.methods[0]", "expected one of hstmm-constant", True),
    ("stimuli", ("stimuli", "prototype_names"), ["a"], "stimuli.prototype_names",
     "expected 2 names (one per prototype) or [], found 1", False),
    ("stimuli", ("stimulus",), [{"id": "x", "method": "prototype", "prototype": 5}], "stimulus[0] (x).prototype",
     "expected a prototype index 0 .. 1, found 5", False),
    ("stimuli", ("stimuli", "block"), "a b", "stimuli.block", "expected a name of letters, digits", True),
    ("stimuli", ("stimuli", "file"), "{id.__class__}.mp4", "stimuli.file",
     "expected {id} as the only placeholder (no . [ ! :), found '{id.__class__}.mp4'", False),
    ("stimuli", ("stimuli",), {"methods": [], "prototype_names": []}, "stimuli",
     "expected at least one stimulus (methods, prototype_names or [[stimulus]])", False),
    ("stimuli", ("stimulus",), [{"id": "x", "method": "prototype"}], "stimulus[0] (x).prototype",
     "expected a prototype index 0 .. 1, found nothing", False),
    ("session", ("session", "order"), "shuffled", "session.order", "expected one of fixed, random, latin", True),
    ("session", ("session", "repeats"), 0, "session.repeats", "expected showings of each movie >= 1 and <= 100", True),
    ("session", ("display", "size"), [1280], "display.size", "expected [width, height] in pixels, each 100..16384",
     True),
    ("session", ("display", "refresh_hz"), 10, "display.refresh_hz", "expected a refresh rate in Hz >= 20", True),
    ("session", ("display", "movie_sise"), "native", "display.movie_sise", "did you mean 'movie_size'?", True),
    ("session", ("display", "screen_width_cm"), 50, "display.viewing_distance_cm",
     "missing field: screen_width_cm is given", False),
    ("session", ("blocks", 0, "scales", 0, "low"), DELETE, "blocks[0] (kata).scales[0].low",
     "missing required field (a non-empty text): the label of 1", True),
    ("session", ("blocks", 1, "id"), "kata", "blocks[1] (kata).id", "block 'kata' appears twice", False),
    ("session", ("blocks", 0, "stimuli"), [], "blocks[0] (kata).stimuli",
     "expected at least one stimulus id (a block without trials), found an empty list", True),
    ("session", ("blocks", 0, "scales"), [], "blocks[0] (kata).scales",
     "expected at least one [[blocks.scales]] table, found an empty list", True),
    ("session", ("blocks", 0, "stimuli", 1), "kata_hstmm-constant", "blocks[0] (kata).stimuli[1]",
     "expected distinct entries", False),
    ("session", ("participant", "fields", 0, "kind"), "list", "participant.fields[0].kind",
     "expected one of choice, int, text, found 'list'", True),
    ("session", ("participant", "id_pattern"), "([", "participant.id_pattern", "expected a regular expression", False),
    ("session", ("texts", "progress"), "Movie {x}", "texts.progress", "expected a text with {k} and {n}", False),
    ("session", ("texts", "break"), 5, "texts.break", "expected a non-empty text, found 5", True),
    ("session", ("web",), {"completion_url": "http://x"}, "web.completion_url", "expected an https:// address", True),
    ("session", ("web",), {"study_param": "participant"}, "web.study_param", "is named twice in [web]", False),
]  # fmt: skip


@pytest.mark.parametrize("kind, path, value, where, says, _", CASES)
def test_every_model_refuses_each_bad_field_with_its_path(kind, path, value, where, says, _):
    err = refusal(kind, mutated(kind, path, value))
    assert (err.source, err.where) == ("f.toml", where)
    assert says in err.detail and "\n" not in str(err)


@pytest.mark.parametrize("kind, path, value, where, says, _", [c for c in CASES if c[0] == "session"])
def test_the_session_reader_refuses_what_the_model_refuses_with_its_message(tmp_path, kind, path, value, where,
                                                                            says, _):  # fmt: skip
    file = tmp_path / "session.toml"
    file.write_text(toml_dumps(mutated(kind, path, value)), encoding="utf-8")
    with pytest.raises(InputError) as read:
        read_protocol(file)
    model = refusal(kind, mutated(kind, path, value))
    assert (read.value.source, read.value.where, read.value.detail) == (str(file), model.where, model.detail)


def lay_out_builtin(folder: Path) -> Path:
    """The built-in locomotion protocol laid out as the demo lays it: beside motions/ and segmentation/."""
    from morphlab.stimuli.example import builtin_prototypes
    from morphlab.stimuli.io.bvh import write_bvh

    for sub in ("motions", "segmentation"):
        (folder / sub).mkdir(parents=True, exist_ok=True)
    for name, motion in builtin_prototypes().items():
        write_bvh(motion, folder / "motions" / f"loco_{name}.bvh")
    for f in (PROTOCOLS / "segmentation").glob("builtin_*.toml"):
        (folder / "segmentation" / f.name).write_text(f.read_text(encoding="utf-8"), encoding="utf-8")
    protocol = folder / BASE["stimuli"].name
    protocol.write_text(BASE["stimuli"].read_text(encoding="utf-8"), encoding="utf-8")
    return protocol


@pytest.fixture(scope="module")
def builtin_set(tmp_path_factory) -> Path:
    return lay_out_builtin(tmp_path_factory.mktemp("builtin")).parent


@pytest.mark.parametrize("kind, path, value, where, says, _", [c for c in CASES if c[0] == "stimuli"])
def test_the_set_reader_refuses_what_the_model_refuses_with_its_message(builtin_set, kind, path, value, where, says,
                                                                        _):  # fmt: skip
    from morphlab.stimuli.render.protocol import read_set_protocol

    file = builtin_set / "set.toml"
    file.write_text(toml_dumps(mutated(kind, path, value)), encoding="utf-8")
    with pytest.raises(InputError) as read:
        read_set_protocol(file)
    model = refusal(kind, mutated(kind, path, value))
    assert (read.value.source, read.value.where, read.value.detail) == (str(file), model.where, model.detail)


# a valid value other than the default for every field of [render] and its tables
CHANGED = {
    None: {"style": "points", "width": 64, "height": 48, "fps": 30, "format": "png", "crf": 23, "preset": "slow",
           "platform": "osmesa", "samples": 8, "antialias": "msaa", "background": [0, 0, 0.5], "points": "joints",
           "dot_size": 0.05},
    "camera": {"mode": "fixed", "reference": "world", "azimuth": 10, "elevation": 20, "distance": 3,
               "target_height": 1, "fov": 40, "smoothing": 1, "fill": 0.6},
    "floor": {"pattern": "grid", "tile": 1, "colors": [[1, 1, 1], [0, 0, 0.5]], "height": 0.1},
    "light": {"azimuth": 10, "elevation": 20, "intensity": 2, "ambient": 0.2, "shadows": False, "shadow_size": 1024,
              "shadow_extent": 3},
    "colors": {k: [0.1, 0.2, 0.3] for k in ("shirt", "trousers", "skin", "shoes", "dots")},
}  # fmt: skip


def _tuples(value):
    return tuple(_tuples(v) for v in value) if isinstance(value, list) else value


def test_every_render_field_sets_the_renderers_field_of_its_name():
    """Each field of the schema's [render] tables, set alone, changes that field of RenderSettings and nothing else
    (a number read as a float where the renderer holds one); the points style brings its own defaults."""
    defaults = settings.RenderSettings()
    tables = {None: RenderTable, **{g: RenderTable.model_fields[g].annotation.__args__[0] for g in settings.GROUPS}}
    for group, values in CHANGED.items():
        assert set(values) | (set() if group else set(settings.GROUPS)) == set(tables[group].model_fields), group
        for key, value in values.items():
            got = settings.read_render_settings({key: value} if group is None else {group: {key: value}}, "t.toml")
            if group is None:
                expected = settings.POINTS if key == "style" else replace(defaults, **{key: _tuples(value)})
                before, after = getattr(defaults, key), getattr(got, key)
            else:
                expected = replace(defaults, **{group: replace(getattr(defaults, group), **{key: _tuples(value)})})
                before, after = getattr(getattr(defaults, group), key), getattr(getattr(got, group), key)
            assert got == expected and after != before, (group, key)
            assert not isinstance(before, float) or isinstance(after, float), (group, key)


def test_prototype_index_is_the_one_check_of_an_index():
    assert [prototype_index(v, 2) for v in (0, 1)] == ["", ""]
    for value in (2, -1, True, 1.0, "1", "average", None):
        assert prototype_index(value, 2) == "a prototype index 0 .. 1", value
    assert prototype_index("average", 2, average=True) == ""
    assert prototype_index(2, 2, average=True) == '"average" or a prototype index 0 .. 1'


@pytest.mark.parametrize("rest", ["a/b.bvh", "a/../b.bvh", "./a.bvh", "..", "../a.bvh", "a/../../b.bvh", "/etc/passwd",
                                  "", "x/../y.bvh", "..a/b.bvh", "a b/%41 '; DROP.bvh"])  # fmt: skip
def test_the_segmentation_model_and_mocap_paths_keep_to_the_same_folder(rest, tmp_path, monkeypatch):
    """One check: a segmentation file's motion is refused exactly where a ``mocap:`` path would be."""
    from morphlab.resources import inside_mocap, mocap_path

    monkeypatch.setenv("MORPHLAB_MOCAP_DIR", str(tmp_path))
    try:
        validate(document_model("segmentation"), mutated("segmentation", ("segmentation", "motion"), rest), "f")
        model_ok = True
    except InputError as exc:
        assert exc.where == "segmentation.motion" and "inside the motion-capture folder" in exc.detail
        model_ok = False
    with pytest.raises(InputError) as err:
        mocap_path(rest)  # no such file in an empty folder: refused either way, saying why
    assert ("expected a file inside the motion-capture folder" in err.value.detail) == (not model_ok)
    assert inside_mocap(rest) == model_ok


def test_a_deprecated_order_reads_as_its_successor_and_stays_valid_for_editors():
    doc = mutated("session", ("session", "order"), "counterbalanced")
    doc["session"]["block_order"] = "counterbalanced"
    spec = validate(document_model("session"), doc, "f.toml")
    assert (spec.session.order, spec.session.block_order) == ("latin", "latin")
    schema = json.loads((PROTOCOLS / "schemas" / "session.schema.json").read_text(encoding="utf-8"))
    assert jsonschema.Draft202012Validator(schema).is_valid(json.loads(json.dumps(doc)))


def test_the_session_model_has_the_fields_of_the_readers_tables():
    """experiment/protocol.py reads each of these tables into a dataclass of the same fields (a field added to the
    schema reaches the session only if its dataclass has it too)."""
    from morphlab.experiment import protocol as p
    from morphlab.schema import session as s

    pairs = [(s.WebTable, p.Web), (s.DisplayTable, p.Display), (s.TextsTable, p.Texts), (s.ScaleTable, p.Scale),
             (s.FreeReportTable, p.FreeReport), (s.BlockTable, p.Block)]  # fmt: skip
    for model, table in pairs:
        assert set(model.model_fields) == set(table.__dataclass_fields__), model.__name__


@pytest.mark.parametrize("file", SHIPPED, ids=lambda p: p.name)
def test_toml_round_trip(file):
    """A file read into its model, written back as TOML and read again is the same model, with the same defaults."""
    doc = load_toml(file)
    model = document_model(kind_of(doc, file))
    first = validate(model, doc, file)
    text = toml_dumps(first.model_dump(by_alias=True, exclude_unset=True))  # what the file sets, typed
    again = validate(model, tomllib.loads(text), "round trip")
    assert again == first and again.model_dump(by_alias=True) == first.model_dump(by_alias=True)
    assert again.model_fields_set == first.model_fields_set


def test_strict_types_refuse_what_looks_alike():
    """No "5" for 5, no true for 1, no 5.0 for an integer; an integer is a number."""
    for value, ok in (("5", False), (True, False), (5.0, False), (5, True)):
        doc = mutated("morph", ("morph", "steps"), value)
        if ok:
            assert validate(document_model("morph"), doc, "f").morph.steps == 5
        else:
            assert refusal("morph", doc).where == "morph.steps"
    assert validate(document_model("morph"), mutated("morph", ("morph", "lambda"), 2), "f").morph.lam == 2.0


@pytest.mark.parametrize("kind", list(KINDS))
def test_exported_schemas_are_up_to_date(kind):
    file = PROTOCOLS / "schemas" / f"{kind}.schema.json"
    assert file.read_text(encoding="utf-8") == schema_text(kind), (
        f"regenerate: morphlab protocol schema {kind} > protocols/schemas/{kind}.schema.json"
    )
    jsonschema.Draft202012Validator.check_schema(json.loads(file.read_text(encoding="utf-8")))


@pytest.mark.parametrize("file", SHIPPED, ids=lambda p: p.name)
def test_every_shipped_protocol_names_its_schema_and_matches_it(file):
    doc = load_toml(file)
    kind = kind_of(doc, file)
    first = file.read_text(encoding="utf-8").splitlines()[0]
    named = re.fullmatch(r"#:schema (\S+)", first)
    assert named, f"{file.name}: the first line names no schema"
    schema_file = (file.parent / named.group(1)).resolve()
    assert schema_file == (PROTOCOLS / "schemas" / f"{kind}.schema.json").resolve()
    schema = json.loads(schema_file.read_text(encoding="utf-8"))
    errors = [e.message for e in jsonschema.Draft202012Validator(schema).iter_errors(json.loads(json.dumps(doc)))]
    assert errors == []


@pytest.mark.parametrize("kind, path, value, where, says, _", [c for c in CASES if c[5]])
def test_the_json_schema_refuses_what_the_model_refuses_within_a_field(kind, path, value, where, says, _):
    schema = json.loads((PROTOCOLS / "schemas" / f"{kind}.schema.json").read_text(encoding="utf-8"))
    assert not jsonschema.Draft202012Validator(schema).is_valid(mutated(kind, path, value))


def test_a_files_kind_is_known_by_its_tables():
    kinds = {f.name: kind_of(load_toml(f), f) for f in SHIPPED}
    assert kinds["morph_kata.toml"] == "morph" and kinds["stimuli_kata.toml"] == "stimuli"
    assert kinds["session_demo.toml"] == "session" and kinds["paper_analysis.toml"] == "plan"
    assert kinds["pinan_nidan_marcin.toml"] == "segmentation"
    with pytest.raises(InputError, match=r"f.toml: expected a study file with a \[session\].*found 'sesion' "
                       r"\(did you mean \[session\]\?\)"):  # fmt: skip
        kind_of({"sesion": {}}, "f.toml")
    with pytest.raises(InputError, match="found an empty file"):
        kind_of({}, "f.toml")


def test_field_paths_quote_odd_keys_and_label_entries_with_their_id():
    doc = {"anova": [{"id": "a b"}, {"id": 3}], "x": {"foot sliding": {"é": 1}}}
    assert field_path(("anova", 0, "within"), doc) == "anova[0] (a b).within"
    assert field_path(("anova", 1, "id"), doc) == "anova[1].id"
    assert field_path(("x", "foot sliding", "é"), doc) == 'x."foot sliding"."é"'
    assert field_path(("ramp",), {}, "stimulus[2]") == "stimulus[2].ramp"
    long = {"blocks": [{"id": "line\nbreak"}]}
    assert "\n" not in field_path(("blocks", 0), long)
