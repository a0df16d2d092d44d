"""The contracts between the stages, each defined once (issue 20, item 4): the session never imports the analysis,
the contract modules import no stage and no numeric stack, the format names and the record's constants live in
their contract module alone, one file hash, format versions checked, and a set the session cannot show refused."""

from __future__ import annotations

import ast
import functools
import hashlib
import re
import subprocess
import sys
from collections import deque
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

from morphlab import manifest, versions
from morphlab.errors import InputError
from morphlab.experiment.stimuli import of_sets, open_stimuli
from morphlab.versions import Version
from tests.stimset import make_set
from tests.test_packaging import MODULES

CONTRACTS = ("morphlab.responses", "morphlab.manifest", "morphlab.versions")


@functools.cache
def _tree(path: Path) -> ast.Module:
    return ast.parse(path.read_text(encoding="utf-8"))


def _imports(name: str, path: Path) -> set[str]:
    """Project modules that `name` imports anywhere (inside functions too: a lazy import is still a dependency),
    relative imports resolved, and names given to importlib.import_module as string literals."""
    tree = _tree(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                base = ".".join(parts[: len(parts) - node.level + 1] + ([base] if base else []))
            found |= {base, *(f"{base}.{a.name}" for a in node.names)}
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            if re.fullmatch(r"morphlab(\.\w+)+", node.value):
                found.add(node.value)
    out = set()
    for module in found:
        while module and module not in MODULES:  # morphlab.x.y.name -> the module morphlab.x.y
            module = module.rpartition(".")[0]
        if module and module != name:
            out.add(module)
    return out


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def _reached(start: list[str]) -> dict[str, str | None]:
    """Every module reachable from `start`, each with the module that imports it on a shortest way (None: a start)."""
    via: dict[str, str | None] = {s: None for s in start}
    todo = deque(start)
    while todo:
        node = todo.popleft()
        for nxt in sorted(GRAPH[node] - via.keys()):
            via[nxt] = node
            todo.append(nxt)
    return via


def _chain(via: dict[str, str | None], node: str) -> str:
    chain = [node]
    while (parent := via[chain[-1]]) is not None:
        chain.append(parent)
    return " <- ".join(chain)


def test_the_session_never_imports_the_analysis():
    session = sorted(n for n in MODULES if n.startswith("morphlab.experiment"))
    assert "morphlab.experiment.database" in session and "morphlab.experiment.web.study" in session
    via = _reached(session)
    into = sorted(n for n in via if n.startswith("morphlab.analysis"))
    assert not into, "the session reaches the analysis: " + "; ".join(_chain(via, n) for n in into)


def test_the_contract_modules_import_no_stage():
    via = _reached(list(CONTRACTS))
    assert set(via) <= {*CONTRACTS, "morphlab", "morphlab.errors"}, sorted(via)


def test_the_contract_modules_load_without_the_numeric_stack():
    code = (
        "import sys\nimport " + ", ".join(CONTRACTS) + "\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('numpy', 'pandas', 'scipy', 'psychopy') "
        "or m.startswith(('morphlab.analysis', 'morphlab.experiment', 'morphlab.stimuli'))))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd="/")
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "[]"


def _code_strings(path: Path) -> list[str]:
    """The string literals of a module that are not docstrings."""
    tree = _tree(path)
    docs = {
        id(node.body[0].value)
        for node in ast.walk(tree)
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))
        and node.body
        and isinstance(node.body[0], ast.Expr)
    }
    return [
        n.value
        for n in ast.walk(tree)
        if isinstance(n, ast.Constant) and isinstance(n.value, str) and id(n) not in docs
    ]


def test_format_names_and_record_constants_are_defined_in_their_contract_alone():
    names = {"morphlab.stimulus-set": "morphlab.manifest", "morphlab.responses/": "morphlab.responses"}
    constants = ("FREE_REPORT", "SCALE_POINTS", "SQLITE_SUFFIXES", "ANSWER_KEY", "PARTICIPANT_FIELDS", "FORMAT_KEY")
    spelled, assigned = [], []
    for module, path in MODULES.items():
        strings = _code_strings(path)
        for text, owner in names.items():
            if module != owner and any(text in s for s in strings):
                spelled.append(f"{module} spells {text!r}")
        for node in _tree(path).body:
            targets = (
                node.targets
                if isinstance(node, ast.Assign)
                else [node.target]
                if isinstance(node, ast.AnnAssign)
                else []
            )
            for t in targets:
                if isinstance(t, ast.Name) and t.id in constants and module != "morphlab.responses":
                    assigned.append(f"{module} defines {t.id}")
    assert not spelled and not assigned, spelled + assigned


def test_one_file_hash_helper():
    """manifest.sha256_file is the only code that hashes a file's bytes: no other module digests a file
    (hashlib.file_digest) or hashes a whole file read at once (hashlib.sha256(p.read_bytes()))."""
    found = []
    for module, path in MODULES.items():
        for node in ast.walk(_tree(path)):
            if not isinstance(node, ast.Call) or not isinstance(node.func, ast.Attribute):
                continue
            if node.func.attr == "file_digest" and module != "morphlab.manifest":
                found.append(f"{module}: file_digest")
            reads = [a for a in node.args if isinstance(a, ast.Call) and isinstance(a.func, ast.Attribute)]
            if node.func.attr.startswith("sha") and any(a.func.attr == "read_bytes" for a in reads):
                found.append(f"{module}: {node.func.attr}(...read_bytes())")
    assert not found, found


def test_the_file_hash_is_sha256_of_the_bytes(tmp_path):
    for size in (0, 1, (1 << 20) + 7):  # empty, tiny, more than one block
        data = np.random.default_rng(size).bytes(size)
        (tmp_path / "f").write_bytes(data)
        assert manifest.sha256_file(tmp_path / "f") == hashlib.sha256(data).hexdigest()
    with pytest.raises(IsADirectoryError):
        manifest.sha256_file(tmp_path)
    from morphlab.data import fetch

    assert not hasattr(fetch, "sha256") and fetch.sha256_file is manifest.sha256_file  # the download check uses it


# --- format versions ----------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "tag, version",
    [("x.y/1", Version(1, 0)), ("x.y/1.0", Version(1, 0)), ("x.y/1.12", Version(1, 12)), ("x.y/20", Version(20, 0))],
)
def test_version_tags_round_trip(tag, version):
    assert versions.parse(tag, "x.y") == version
    assert versions.parse(versions.tag("x.y", version), "x.y") == version
    assert versions.tag("x.y", Version(1, 0)) == "x.y/1"  # minor 0 written as files written before minors were


@pytest.mark.parametrize(
    "found", ["x.y", "x.y/", "x.y/1.", "x.y/a", "x.y/1.2.3", "z/1", " x.y/1", "x.y/-1", None, 1, []]
)
def test_a_tag_that_is_no_version_of_the_format_is_named(found):
    assert versions.parse(found, "x.y") is None
    with pytest.raises(InputError, match=r"^f\.json, format: expected 'x\.y/2', found ") as e:
        versions.check(found, name="x.y", majors=(1, 2), source="f.json", where="format")
    assert "\n" not in str(e.value)


def test_an_unknown_major_version_is_refused_naming_what_was_found_and_what_is_read():
    read = versions.check("x.y/2.3", name="x.y", majors=(1, 2), source="f.json", where="format")
    assert read == Version(2, 3)
    with pytest.raises(InputError) as e:
        versions.check("x.y/3.1", name="x.y", majors=(1, 2), source="f.json", where="format")
    assert str(e.value) == (
        "f.json, format: expected format version 1.x or 2.x of x.y (the versions this morphlab reads), found "
        "version 3.1 ('x.y/3.1'), written by a newer morphlab: update morphlab to read it"
    )
    with pytest.raises(InputError, match="found version 0.0 .* a version this morphlab no longer reads"):
        versions.check("x.y/0", name="x.y", majors=(1, 2), source="f.json", where="format")


# --- a set the session cannot show ------------------------------------------------------------------------------


def _png_movie(folder: Path, frames: int = 6, size=(64, 48)) -> None:
    folder.mkdir(parents=True)
    for k in range(frames):
        iio.imwrite(folder / f"frame_{k:05d}.png", np.full((size[1], size[0], 3), 10 * k, np.uint8))


@pytest.fixture(scope="module")
def png_set(tmp_path_factory) -> Path:
    """A checked set of one mp4 movie and one movie of PNG frames (as `[render] format = "png"` builds it)."""
    folder = make_set(tmp_path_factory.mktemp("pngset") / "set", ids=[("walk", "b", "pca")], frames=6)
    _png_movie(folder / "movies" / "frames b")  # a space in the name: shown as found
    doc = manifest.read_set(folder).doc
    png = doc["stimuli"][0] | {"id": "frames", "file": "movies/frames b", "fps": 60, "frames": 6, "duration_s": 0.1}
    png["sha256"] = manifest.movie_digest(folder / "movies" / "frames b")
    entries = [doc["stimuli"][0], png]
    (folder / manifest.MANIFEST).write_text(manifest.dumps(manifest.document(
        created=doc["created"], protocol=doc["protocol"], protocol_sha256=doc["protocol_sha256"],
        software=doc["software"], entries=entries, complete=True,
    )), encoding="utf-8")  # fmt: skip
    return folder


def test_a_set_of_png_frames_is_read_but_the_session_refuses_it_before_planning(png_set):
    sset = manifest.read_set(png_set)  # a valid set: previews and metrics read it
    assert manifest.movie_format(sset.stimuli["frames"].path) == "png"
    assert manifest.movie_format(sset.stimuli["walk"].path) == "mp4"
    for verify in (True, False):  # `session run` checks the movies, `session plan` and `protocol check` do not
        with pytest.raises(InputError) as e:
            open_stimuli(png_set, verify=verify)
        assert str(e.value) == (
            f"{png_set / manifest.MANIFEST}, stimulus frames: expected mp4 movies, the format a session (lab or "
            "browser) shows, found 'png' ('movies/frames b', a folder of PNG frames): build the set with [render] "
            'format = "mp4" (PNG frames of one motion: morphlab stimuli render --out FOLDER)'
        )


def test_a_set_of_mp4_movies_passes_the_format_check(tmp_path):
    folder = make_set(tmp_path / "set", ids=[("a", "b", "pca"), ("c", "b", "prototype")], frames=6)
    assert set(of_sets(manifest.read_set(folder)).stimuli) == {"a", "c"}
    for fmt in manifest.SESSION_FORMATS:
        manifest.check_session_format(fmt, "p.toml", "render.format")
    with pytest.raises(InputError, match=r"^p\.toml, render\.format: expected mp4 movies, .* found 'png':"):
        manifest.check_session_format("png", "p.toml", "render.format")
