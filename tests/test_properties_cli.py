"""Property-based tests of the command line (issue 12): random arguments and mutated motion files end either in
success with valid output or in exit code 2 with one line on stderr naming the problem; never a traceback, never
an input file changed.

Run with --hypothesis-show-statistics to see how many inputs were tried.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from morphlab.cli import main
from morphlab.output import INDEX, is_complete
from morphlab.stimuli.core.ops import trim
from morphlab.stimuli.example import builtin_prototypes
from morphlab.stimuli.io.bvh import read_bvh, write_bvh

pytestmark = pytest.mark.slow  # property-based runs of the commands (not in the quick lane)

SETTINGS = settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture], derandomize=True
)
MORPHLAB = Path(sys.executable).parent / "morphlab"


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    """Two short prototypes, a protocol and a segmentation-like text file; each example works in a subfolder."""
    root = tmp_path_factory.mktemp("cli")
    for name, m in builtin_prototypes().items():
        write_bvh(trim(m, 0, 40), root / f"{name}.bvh")
    (root / "p.toml").write_text('[morph]\nprototypes = ["walk.bvh", "limp.bvh"]\nsteps = 20\nout = "p_out.bvh"\n')
    (root / "notes.txt").write_text("not a motion\n")
    (root / "dir.bvh").mkdir()
    return root


def digest(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in folder.iterdir() if p.is_file()}


def outcome(argv: list[str], capsys) -> tuple[int, str]:
    """Exit code and stderr; exit code 2 (argparse or morphlab) must come with one line and no traceback."""
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse: usage errors and --help
        code = exc.code
    err = capsys.readouterr().err
    assert code in (0, 2), (argv, code, err)
    assert "Traceback" not in err
    if code == 2:
        assert len(err.strip().splitlines()) == 1, (argv, err)
    event(f"exit code {code}")
    return code, err


def values(folder: Path):
    """Option values a hurried or hostile user types: numbers of every kind, lists, paths, odd text."""
    paths = [str(folder / n) for n in ("walk.bvh", "limp.bvh", "p.toml", "notes.txt", "dir.bvh", "missing.bvh")]
    return st.one_of(
        st.sampled_from(
            [
                "",
                " ",
                "0",
                "-1",
                "3",
                "20",
                "200",
                "5001",
                "1e300",
                "nan",
                "inf",
                "-inf",
                "1e6",
                "10000",
                "0.5",
                "0.5,0.5",
                "-0.2,1.2",
                "1,0:0,1",
                "0.5,0.5,0",
                ",",
                ":",
                "1,0:",
                "average",
                "1",
                "²",
                "mocap:../x",
                "mocap:",
                "pca",
                "hstmm-constant",
                "hstmm-continuous-notw",
                "=1+1",
                "-",
            ]
            + paths
        ),
        st.floats(allow_nan=True, allow_infinity=True).map(repr),
        st.integers(-(10**6), 10**6).map(str),
        st.text(max_size=8),
    )


OPTIONS = ["--method", "--weights", "--ramp", "--steps", "--fps", "--lambda", "--reference", "--pca-components"]


@SETTINGS
@given(data=st.data())
def test_morph_with_random_arguments(folder, tmp_path_factory, capsys, data):
    work = tmp_path_factory.mktemp("m")
    before = digest(folder)
    argv = ["stimuli", "morph"]
    if data.draw(st.booleans(), "protocol"):
        argv.append(str(folder / "p.toml"))
    if data.draw(st.integers(0, 9), "prototypes") > 0:
        argv += ["--prototype", str(folder / "walk.bvh"), "--prototype", str(folder / "limp.bvh")]
    chosen = data.draw(st.lists(st.sampled_from(OPTIONS), max_size=3, unique=True), "options")
    for option in chosen:
        argv += [option, data.draw(values(folder), option)]
    if "--steps" not in chosen:
        argv += ["--steps", "20"]  # keeps each morph short
    if data.draw(st.booleans(), "extrapolate"):
        argv.append("--extrapolate")
    out = data.draw(st.one_of(st.just(str(work / "m.bvh")), values(folder)), "out")
    argv += ["--out", out]
    code, err = outcome(argv, capsys)
    if code == 0:
        written = Path(out)
        assert written.suffix == ".bvh" and read_bvh(written).n_frames > 0
        assert written.parent != folder or written.name not in before  # never over an input
    after = digest(folder)
    assert all(after[k] == v for k, v in before.items() if k != "p_out.bvh")  # the protocol's own output may change


MUTATIONS = st.lists(
    st.tuples(
        st.sampled_from(["value"] * 6 + ["token", "delete", "duplicate", "truncate", "insert", "frame time", "frames"]),
        st.integers(0, 10**6),
        st.sampled_from(
            [
                "1e300",
                "1e5",
                "-1e5",
                "nan",
                "inf",
                "0",
                "-0",
                "1e-300",
                "0.000001",
                "1e30",
                "",
                "{",
                "}",
                "JOINT x",
                "End Site",
                "\ufeff",
                "CHANNELS 7",
                "ROOT",
                "1,5",
                "0x10",
                "1_0",
                "٣",
                "12.5",
                "-3",
                "1e3",
                "2e-5",
                "999",
            ]
        ),
    ),
    max_size=3,
)


def mutate(text: str, mutations) -> str:
    for kind, at, payload in mutations:
        lines = text.split("\n")
        i = at % len(lines)
        if kind == "value":  # a sample of the motion data: the file stays readable, the value may be absurd
            first = next((k for k, line in enumerate(lines) if line.startswith("Frame Time")), len(lines)) + 1
            i = first + at % max(1, len(lines) - first - 1)
            kind, i = ("token", i) if i < len(lines) else ("insert", i % len(lines))
        if kind == "token" and lines[i].split():
            toks = lines[i].split()
            toks[at % len(toks)] = payload
            lines[i] = " ".join(toks)
        elif kind == "delete":
            del lines[i]
        elif kind == "duplicate":
            lines.insert(i, lines[i])
        elif kind == "frame time":
            lines = [f"Frame Time: {payload}" if line.startswith("Frame Time") else line for line in lines]
        elif kind == "frames":
            lines = [f"Frames: {payload}" if line.startswith("Frames") else line for line in lines]
        elif kind == "truncate":
            return "\n".join(lines)[: at % max(1, len(text))]
        else:
            lines.insert(i, payload)
        text = "\n".join(lines)
    return text


@SETTINGS
@given(mutations=MUTATIONS, prototype=st.booleans())
def test_validate_mutated_files(folder, tmp_path_factory, capsys, mutations, prototype):
    work = tmp_path_factory.mktemp("v")
    motion = work / "mutated.bvh"
    motion.write_text(mutate((folder / "walk.bvh").read_text(), mutations))
    before = digest(work) | digest(folder)
    argv = ["stimuli", "validate", str(motion), "--out", str(work / "out")]
    if prototype:
        argv += ["--prototype", str(folder / "limp.bvh")]
    code, err = outcome(argv, capsys)
    if code == 0:
        assert is_complete(work / "out") and json.loads((work / "out" / INDEX).read_text())["kind"] == "validate"
        assert list(pd.read_csv(work / "out" / "validation.csv")["stimulus"]) == ["mutated"]
        assert json.loads((work / "out" / "validation.json").read_text())["motions"][0]["stimulus"] == "mutated"
    else:
        assert "mutated.bvh" in err or "--" in err
    assert (digest(work) | digest(folder)) == before


@SETTINGS
@given(
    height=st.one_of(st.floats(), st.sampled_from(["1.75", "0", "-1", "1e300", "x", ""])),
    cutoff=st.one_of(st.floats(), st.sampled_from(["6", "0", "inf", "1e-300", "1e6"])),
    out=st.sampled_from(["", " ", "new", "notes.txt", "dir.bvh", "missing/deeper"]),
)
def test_validate_random_options(folder, tmp_path_factory, capsys, height, cutoff, out):
    work = tmp_path_factory.mktemp("o")
    (work / "notes.txt").write_text("x")
    (work / "dir.bvh").mkdir()
    before = digest(folder)
    target = str(work / out) if out.strip() else out
    argv = ["stimuli", "validate", str(folder / "walk.bvh"), "--out", target, "--height", str(height)]
    code, _ = outcome(argv + ["--cutoff", str(cutoff)], capsys)
    if code == 0:
        assert is_complete(target)
    assert digest(folder) == before and (work / "notes.txt").read_text() == "x"


@pytest.mark.skipif(not MORPHLAB.exists(), reason="the morphlab console script is not installed beside python")
@pytest.mark.parametrize(
    "argv",
    [
        ["stimuli", "morph", "--prototype", "a.bvh", "--weights", "", "--out", "x.bvh"],
        ["stimuli", "morph", "--prototype", "a.bvh", "--fps", "inf", "--out", "x.bvh"],
        ["stimuli", "validate", "mocap:../../..", "--out", "v"],
        ["stimuli", "validate", "--out"],
    ],
)
def test_console_script_errors_are_one_line(tmp_path, argv):
    done = subprocess.run([MORPHLAB, *argv], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1 and "Traceback" not in done.stderr
    assert list(tmp_path.iterdir()) == []
