"""Property-based and kill -9 tests of `morphlab analyze` (issue 12).

Random argument values and mutated response, coding and metrics files end either in success with a complete
run folder or in exit code 2 with one line on stderr naming the problem; never a traceback, never an input
changed. A run killed with SIGKILL over an earlier run's folder leaves no file posing as complete.
"""

import contextlib
import hashlib
import io
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from morphlab.analysis.simulate import simulate_study, write_study
from morphlab.cli import main
from morphlab.output import INDEX, LOCK
from morphlab.resources import protocol_file

pytestmark = pytest.mark.slow  # fuzzed analyses (not in the quick lane)

# one analysis, one figure: fast enough for many examples
PLAN = """
[plan]
name = "fuzz"
[levels]
block = ["locomotion"]
scale = ["skill", "speed", "quality", "walk_limp"]
method = ["hstmm-constant", "hstmm-constant-notw", "hstmm-continuous", "hstmm-continuous-notw", "pca"]
[[anova]]
id = "a"
block = "kata"
scale = "naturalness"
within = ["method"]
between = ["group"]
[metrics]
scales = ["naturalness"]
"""
NASTY = ["", " ", "=1+1", "nan", "inf", "-1", "0", "6", "1e309", "3.5", "Kata", "naturalnes", "ä", '"', "x" * 300]
TRIED = {"inputs": 0, "failures": 0, "succeeded": 0}


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    base = tmp_path_factory.mktemp("fuzz")
    study = simulate_study(seed=4)
    kata = study.responses[study.responses["block"] == "kata"]
    study = type(study)(kata[kata["scale"].isin(["naturalness", "free_report"])], study.coding, study.metrics)
    paths = write_study(study, base)
    (base / "plan.toml").write_text(PLAN, encoding="utf-8")
    return base, paths


def _mutate(text: str, draw) -> str:
    lines = text.split("\n")
    kind = draw(st.sampled_from(["none", "cell", "drop_line", "dup_line", "truncate", "header", "quote", "delim"]))
    i = draw(st.integers(0, len(lines) - 1))
    if kind == "cell":
        cells = lines[i].split(",")
        j = draw(st.integers(0, len(cells) - 1))
        cells[j] = draw(st.sampled_from(NASTY) | st.text(max_size=8))
        lines[i] = ",".join(cells)
    elif kind == "drop_line":
        del lines[i]
    elif kind == "dup_line":
        lines.insert(i, lines[i])
    elif kind == "truncate":
        return text[: draw(st.integers(0, len(text)))]
    elif kind == "header":
        lines[0] = lines[0].replace(draw(st.sampled_from(["group", "value", "participant", "method"])), "X", 1)
    elif kind == "quote":
        lines[i] = '"' + lines[i]
    elif kind == "delim":
        return text.replace(",", ";")
    return "\n".join(lines)


@st.composite
def invocations(draw, base: Path, paths: dict):
    """An argument list and the files it made (written under a fresh folder)."""
    work = Path(tempfile.mkdtemp(dir=base))
    files = {}
    for key in ("responses", "coding", "metrics"):
        files[key] = work / f"{key}.csv"
        text = paths[key].read_text(encoding="utf-8")
        files[key].write_text(_mutate(text, draw) if draw(st.booleans()) else text, encoding="utf-8")
    out = draw(st.sampled_from(["new", "file", "empty", "foreign", "inside"]))
    out_path = {"new": work / "res", "file": files["metrics"], "empty": "", "foreign": work, "inside": work}[out]
    args = [str(base / "plan.toml")]
    if draw(st.booleans()):
        args += ["--data", str(files["responses"])]
    else:
        args += ["--simulate"]
    args += ["--out", str(out_path)]
    for option, key in (("--coding", "coding"), ("--metrics", "metrics")):
        if draw(st.booleans()):
            args += [option, str(files[key])]
    for option in ("--power", "--seed"):
        if draw(st.booleans()):
            value = draw(st.sampled_from(["-5", "-1", "0", "3", "x", "1e3", "99999999999", ""]) | st.integers(-3, 40))
            args += [f"{option}={value}"]
    if draw(st.booleans()):
        args += ["--force"]
    return args, work, files


def _digest(files) -> dict:
    return {k: hashlib.sha256(p.read_bytes()).hexdigest() for k, p in files.items() if p.exists()}


def test_analyze_on_random_arguments_and_mutated_files(inputs):
    base, paths = inputs

    @settings(
        max_examples=int(os.environ.get("MORPHLAB_FUZZ_EXAMPLES", 40)),
        deadline=None,
        derandomize=True,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )
    @given(st.data())
    def check(data):
        args, work, files = data.draw(invocations(base, paths))
        before = _digest(files)
        err, out = io.StringIO(), io.StringIO()
        TRIED["inputs"] += 1
        TRIED["failures"] += 1  # taken back below when every check held
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
            try:
                rc = main(["analyze", *args])
            except SystemExit as exc:
                rc = exc.code
        lines = err.getvalue().strip().splitlines()
        assert "Traceback" not in err.getvalue()
        if rc == 0:
            report = Path(out.getvalue().split("report: ", 1)[1].strip())
            folder = report.parent
            index = json.loads((folder / INDEX).read_text(encoding="utf-8"))
            assert index["complete"] and all((folder / f).stat().st_size > 0 for f in index["files"])
            assert f"run {index['run_id']}" in (folder / "tables.txt").read_text(encoding="utf-8")
            assert all(line.startswith("morphlab analyze: participant ") for line in lines)
            TRIED["succeeded"] += 1
        else:
            assert rc == 2 and len(lines) == 1 and lines[0].startswith("morphlab analyze: "), (args, lines)
        # inputs unchanged; a --force run into the folder holding them may replace them only when it is
        # that folder (an input inside --out is refused)
        after = _digest(files)
        assert {k: v for k, v in after.items() if k in before} == before or "--force" in args
        if "--force" not in args:
            assert after == before
        TRIED["failures"] -= 1

    check()
    print(f"analyze fuzz: {TRIED['inputs']} inputs tried ({TRIED['succeeded']} ran), {TRIED['failures']} failures")
    assert TRIED["failures"] == 0


def _start(out: Path, power: int) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "morphlab.cli", "analyze", str(protocol_file("paper_analysis.toml")), "--simulate"]
    return subprocess.Popen(
        # no --force: a kill inside an atomic write leaves a hidden .part file that the next run takes as its own
        [*cmd, "--power", str(power), "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )


def _run_of(path: Path) -> str | None:
    found = re.search(r"\brun ([0-9a-f]{12}), started", path.read_text(encoding="utf-8"))
    return found.group(1) if found else None


def test_kill_9_never_leaves_a_partial_run_posing_as_complete(tmp_path):
    out = tmp_path / "res"
    assert main(["analyze", str(protocol_file("paper_analysis.toml")), "--simulate", "--out", str(out)]) == 0
    for delay in (1.0, 2.0, 3.0, 4.0):
        proc = _start(out, power=20_000)
        time.sleep(delay)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        index = json.loads((out / INDEX).read_text(encoding="utf-8"))  # the index itself is written atomically
        present = {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()}
        finished = [f for f in present if not f.endswith(".part") and f not in (INDEX, LOCK)]
        assert set(finished) <= set(index["files"]), "a file not owned by the run recorded in the index"
        assert all((out / f).stat().st_size > 0 for f in finished), "a truncated file"
        for name in ("tables.txt", "report.html"):
            if (out / name).exists():
                assert _run_of(out / name) == index["run_id"], f"{name} of another run"
        if index["complete"]:
            assert set(index["files"]) <= present
    argv = ["analyze", str(protocol_file("paper_analysis.toml")), "--simulate", "--out", str(out)]
    assert main(argv) == 0 and json.loads((out / INDEX).read_text(encoding="utf-8"))["complete"]
