"""Shared parts of the writer property and fault tests (issue 18): small real inputs (built-in motions, a
4-stimulus set protocol at 64x48, a 2-trial session protocol, a one-ANOVA analysis plan), a TOML writer for
mutated tables, folder snapshots, and the one-line-or-success check of a command run in-process."""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import shutil
import sqlite3
import sys
from collections import Counter
from contextlib import contextmanager
from pathlib import Path

from morphlab.cli import main

REPO = Path(__file__).resolve().parents[1]
MORPHLAB = [sys.executable, "-m", "morphlab.cli"]

SET_PROTOCOL_TEMPLATE = """  # four movies of the built-in walk and limp at 64x48 (also tests/test_build.py)
[morph]
prototypes = ["walk.bvh", "limp.bvh"]
weights = [0.5, 0.5]
[stimuli]
block = "locomotion"
prefix = "loco"
prototype_names = ["walk", "limp"]
methods = ["hstmm-constant"]
duration = {duration}
[render]
width = 64
height = 48
fps = 20
[[stimulus]]
id = "loco_pca_30"
method = "pca"
weights = [0.3, 0.7]
"""
SET_PROTOCOL = SET_PROTOCOL_TEMPLATE.format(duration=0.25)
SET_IDS = ["loco_walk", "loco_limp", "loco_hstmm-constant", "loco_pca_30"]


def session_protocol() -> str:
    """The demo session cut to one block of two movies, one scale, no practice: a simulated run takes seconds."""
    text = (REPO / "protocols" / "session_demo.toml").read_text(encoding="utf-8")
    text = re.sub(r"practice = \[.*?\].*?\n", "", text)
    text = re.sub(r"stimuli = \[.*?\]\n", 'stimuli = ["loco_walk", "loco_pca_30"]\n', text, flags=re.S)
    head, first, _rest = text.partition("[[blocks.scales]]")
    scale, _, _ = _rest.partition("[[blocks.scales]]")
    free = _rest[_rest.index("[blocks.free_report]") :]
    return head + first + scale + free


ANALYSIS_PLAN = """
[plan]
name = "locomotion naturalness"
subject = "participant"
ss_type = 3
unknown_levels = "drop"

[[anova]]
id = "loco_naturalness"
title = "Locomotion: naturalness by stimulus"
block = "locomotion"
scale = "naturalness"
within = ["stimulus"]
"""


def write_inputs(folder: Path) -> Path:
    """Two built-in prototypes (one gait cycle), the set protocol, the session protocol and the plan."""
    from morphlab.stimuli import builtin_prototypes, write_bvh

    folder.mkdir(parents=True, exist_ok=True)
    for name, m in builtin_prototypes(cycles=1).items():
        write_bvh(m, folder / f"{name}.bvh")
    (folder / "set.toml").write_text(SET_PROTOCOL, encoding="utf-8")
    (folder / "session.toml").write_text(session_protocol(), encoding="utf-8")
    (folder / "plan.toml").write_text(ANALYSIS_PLAN, encoding="utf-8")
    return folder


# -- running a command -----------------------------------------------------------------------------------------


class Tally:
    """Outcomes per property, printed at the end of the module: cases tried, and how each ended."""

    def __init__(self):
        self.counts: dict[str, Counter] = {}

    def add(self, prop: str, what: str) -> None:
        self.counts.setdefault(prop, Counter())[what] += 1

    def report(self) -> str:
        lines = []
        for prop, c in sorted(self.counts.items()):
            parts = ", ".join(f"{k}: {v}" for k, v in sorted(c.items()))
            lines.append(f"{prop}: {sum(c.values())} cases ({parts})")
        return "\n".join(lines)


def run_main(argv: list[str], capsys) -> tuple[int, str, str]:
    """Exit code, stdout and stderr of `morphlab <argv>` run in this process (argparse exits too)."""
    import traceback

    tb = ""
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 2
    except Exception:  # what the console script would print
        code, tb = 1, traceback.format_exc()
    out = capsys.readouterr()
    return code, out.out, out.err + tb


def check_outcome(argv, code: int, err: str) -> None:
    """Exit 0, or exit 2 with exactly one line on stderr; never a traceback."""
    assert "Traceback" not in err, (argv, err[-3000:])
    assert code in (0, 2), (argv, code, err[-3000:])
    if code == 2:
        lines = [line for line in err.splitlines() if line.strip() and "warning:" not in line]
        assert len(lines) == 1, (argv, err)


@contextmanager
def cwd(folder: Path):
    old = os.getcwd()
    os.chdir(folder)
    try:
        yield
    finally:
        os.chdir(old)


# -- snapshots -------------------------------------------------------------------------------------------------


def snapshot(root: Path) -> dict[str, str]:
    """Every path under root (relative) -> "dir", "link:<target>" or the file's sha256."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        base = Path(dirpath)
        for d in dirnames:
            p = base / d
            out[str(p.relative_to(root))] = f"link:{os.readlink(p)}" if p.is_symlink() else "dir"
        for f in filenames:
            p = base / f
            rel = str(p.relative_to(root))
            if p.is_symlink():
                out[rel] = f"link:{os.readlink(p)}"
            else:
                h = hashlib.sha256()
                with open(p, "rb") as fh:
                    for chunk in iter(lambda: fh.read(1 << 20), b""):
                        h.update(chunk)
                out[rel] = h.hexdigest()
    return out


EMPTY = hashlib.sha256(b"").hexdigest()


def changes(before: dict, after: dict) -> dict[str, str]:
    """Changed paths: "new", "gone" or "changed"."""
    out = {k: "gone" for k in before if k not in after}
    out.update({k: "new" for k in after if k not in before})
    out.update({k: "changed" for k in before if k in after and before[k] != after[k]})
    return out


def under(rel: str, outputs: list[str]) -> bool:
    """Whether relative path rel is one of the outputs or inside one of them."""
    return any(rel == o or rel.startswith(o.rstrip("/") + "/") for o in outputs if o not in ("", "."))


def relative_output(root: Path, path: str | Path, base: Path) -> str | None:
    """The output path (as the command resolves it from base) relative to root; None when outside root."""
    p = Path(os.path.normpath(base / path))
    try:
        return str(p.relative_to(root))
    except ValueError:
        return None


def assert_changes_allowed(argv, code: int, before: dict, after: dict, outputs: list[str]) -> dict[str, str]:
    """Exit 2: nothing changed but a new empty output (folder or file). Exit 0: only paths under an output.
    New folders above an output (made for it) are allowed either way."""
    diff = changes(before, after)
    parents = {str(p) for o in outputs for p in Path(o).parents}
    diff = {k: v for k, v in diff.items() if not (v == "new" and after[k] == "dir" and k in parents)}
    if code == 2:
        bad = {k: v for k, v in diff.items() if not (v == "new" and after[k] in ("dir", EMPTY) and under(k, outputs))}
        assert not bad, (argv, "exit 2 changed", bad)
    else:
        bad = {k: v for k, v in diff.items() if not under(k, outputs)}
        assert not bad, (argv, "changed outside the output", outputs, bad)
    return diff


# -- TOML -----------------------------------------------------------------------------------------------------


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def toml_dumps(doc: dict) -> str:
    """TOML of a document of tables, sub-tables and arrays of tables (what protocols hold)."""
    lines: list[str] = []

    def table(name: str, t: dict) -> None:
        subs = {k: v for k, v in t.items() if isinstance(v, dict)}
        arrays = {k: v for k, v in t.items() if isinstance(v, list) and v and all(isinstance(x, dict) for x in v)}
        lines.append(f"[{name}]")
        for k, v in t.items():
            if k not in subs and k not in arrays:
                lines.append(f"{json.dumps(k)} = {toml_value(v)}")
        for k, v in subs.items():
            table(f"{name}.{json.dumps(k)}", v)
        for k, items in arrays.items():
            for item in items:
                array_item(f"{name}.{json.dumps(k)}", item)

    def array_item(name: str, t: dict) -> None:
        lines.append(f"[[{name}]]")
        lines.extend(f"{json.dumps(k)} = {toml_value(v)}" for k, v in t.items())  # sub-tables inline

    for k, v in doc.items():
        if isinstance(v, dict):
            table(json.dumps(k), v)
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for item in v:
                array_item(json.dumps(k), item)
        else:
            lines.insert(0, f"{json.dumps(k)} = {toml_value(v)}")
    return "\n".join(lines) + "\n"


def leaves(doc, prefix=()) -> list[tuple]:
    """Paths (keys and list indices) to every value of a document, tables and lists included."""
    out = []
    items = doc.items() if isinstance(doc, dict) else enumerate(doc) if isinstance(doc, list) else ()
    for k, v in items:
        out.append((*prefix, k))
        out.extend(leaves(v, (*prefix, k)))
    return out


def mutate_doc(doc, mutations: list[tuple[str, int, object, str]]):
    """Apply (kind, at, value, key) mutations: "drop" a value, "set" it to value, "add" key = value to a table."""
    doc = json.loads(json.dumps(doc, allow_nan=True))  # a deep copy
    for kind, at, value, key in mutations:
        paths = leaves(doc)
        if not paths:
            return value if kind == "set" else doc
        path = paths[at % len(paths)]
        parent = doc
        for k in path[:-1]:
            parent = parent[k]
        if kind == "drop":
            del parent[path[-1]]
        elif kind == "set":
            parent[path[-1]] = value
        else:  # add: to the table holding the value, or the value itself when it is a table
            target = parent[path[-1]] if isinstance(parent[path[-1]], dict) else parent
            if isinstance(target, dict):
                target[key] = value
            else:
                target.append(value)
    return doc


# -- databases ------------------------------------------------------------------------------------------------


def db_rows(db: Path, sql: str) -> list[tuple]:
    """Rows of a query on a copy of the database (and its WAL), so that reading changes nothing."""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        copy = Path(tmp) / "copy.db"
        for suffix in ("", "-wal"):
            if Path(f"{db}{suffix}").exists():
                shutil.copyfile(f"{db}{suffix}", f"{copy}{suffix}")
        con = sqlite3.connect(copy)
        try:
            return con.execute(sql).fetchall()
        finally:
            con.close()


def build_set(inputs: Path, out: Path) -> Path:
    """The 4-stimulus set of SET_PROTOCOL built into out, checked against the set contract."""
    from morphlab.manifest import read_set
    from morphlab.stimuli.render.build import build_set as build

    build(inputs / "set.toml", out, progress=False)
    read_set(out)
    return out


RUNNER = r"""
import contextlib, io, json, os, sys, traceback
from morphlab.cli import main
real = sys.stdout
for line in sys.stdin:
    req = json.loads(line)
    out, err = io.StringIO(), io.StringIO()
    os.chdir(req["cwd"])
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(req["argv"])
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 2
        except BaseException:
            traceback.print_exc()
            code = 1
    real.write("\x00" + json.dumps({"code": code, "out": out.getvalue(), "err": err.getvalue()}) + "\n")
    real.flush()
"""


class Runner:
    """One long-lived `morphlab` process for session commands: PsychoPy is imported once (a session run in
    the test process would share its OpenGL state with the renderer's EGL), the display is the test's Xvfb."""

    def __init__(self, env: dict):
        import subprocess

        self.env, self.proc = env, None
        self._popen = lambda: subprocess.Popen(
            [sys.executable, "-c", RUNNER], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env
        )

    def __call__(self, argv: list, cwd: Path) -> tuple[int, str, str]:
        if self.proc is None or self.proc.poll() is not None:
            self.proc = self._popen()
        self.proc.stdin.write(json.dumps({"argv": [str(a) for a in argv], "cwd": str(cwd)}) + "\n")
        self.proc.stdin.flush()
        while True:
            line = self.proc.stdout.readline()
            if not line:  # the process died (a crash is no exit 2 either)
                self.proc = None
                return -1, "", "the morphlab process died"
            if line.startswith("\x00"):
                r = json.loads(line[1:])
                return r["code"], r["out"], r["err"]

    def close(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.stdin.close()
            self.proc.wait(30)
