"""`morphlab analyze` outputs (issue 12): run folders that never mix, the output checked first, participants
left out named with the reason, unknown levels, odd inputs, spreadsheet-safe tables, no machine paths, the
figure selection, and a report module that leaves matplotlib's backend alone."""

import contextlib
import html
import io
import json
import os
import re
import subprocess
import sys

import pandas as pd
import pytest

from morphlab.analysis import responses as rsp
from morphlab.analysis.engine import anova
from morphlab.analysis.simulate import simulate_study, write_study
from morphlab.cli import main
from morphlab.errors import InputError
from morphlab.output import INDEX, from_spreadsheet
from morphlab.resources import protocol_file

pytestmark = pytest.mark.slow  # whole analyses run into folders (not in the quick lane)

PLAN = protocol_file("paper_analysis.toml")


@pytest.fixture(scope="module")
def study():
    return simulate_study(seed=3)


@pytest.fixture(scope="module")
def files(study, tmp_path_factory):
    """A real-looking response file (no simulated flag) and the simulated coding and metrics sheets."""
    paths = write_study(study, tmp_path_factory.mktemp("inputs"))
    paths["real"] = rsp.write_responses(study.responses.drop(columns="simulated"), paths["responses"].parent / "r.csv")
    return paths


def _analyze(*args) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = main(["analyze", str(PLAN), *map(str, args)])
        except SystemExit as exc:  # argparse
            rc = exc.code
    return rc, out.getvalue(), err.getvalue()


def _run_id(folder) -> str:
    return json.loads((folder / INDEX).read_text(encoding="utf-8"))["run_id"]


def test_rerun_replaces_its_own_files_and_leaves_no_stale_ones(files, tmp_path):
    out = tmp_path / "res"
    assert _analyze("--simulate", "--power", "50", "--out", out)[0] == 0
    for name in ("metrics_correlations.csv", "free_reports_agreement.csv", "power.csv"):
        assert (out / name).exists()
    assert (out / "figures" / "ratings_vs_metrics.png").exists() and (out / "data" / "simulated_responses.csv").exists()
    rc, printed, _ = _analyze("--data", files["real"], "--out", out)
    assert rc == 0 and "report:" in printed
    left = {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()}
    index = json.loads((out / INDEX).read_text(encoding="utf-8"))
    assert index["complete"] and left == set(index["files"]) | {INDEX}
    for stale in ("metrics_correlations.csv", "free_reports_agreement.csv", "power.csv"):
        assert stale not in left
    assert "figures/ratings_vs_metrics.png" not in left and not (out / "data").exists()
    run = index["run_id"]
    assert f"run {run}" in (out / "tables.txt").read_text(encoding="utf-8")
    assert f"run {run}" in (out / "report.html").read_text(encoding="utf-8")
    assert "SIMULATED" not in (out / "tables.txt").read_text(encoding="utf-8")


def test_folder_with_other_files_is_refused_unless_force(files, tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me", encoding="utf-8")
    rc, _, err = _analyze("--data", files["real"], "--out", out)
    assert rc == 2 and "notes.txt" in err and "--force" in err and len(err.strip().splitlines()) == 1
    assert (out / "notes.txt").read_text(encoding="utf-8") == "keep me"
    assert _analyze("--data", files["real"], "--out", out, "--force")[0] == 0
    assert not (out / "notes.txt").exists() and (out / "report.html").exists()


def test_output_folder_is_checked_before_the_work(files, tmp_path):
    a_file = tmp_path / "f.txt"
    a_file.write_text("x", encoding="utf-8")
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        cases = {
            "": "expected an output folder, found an empty path",
            a_file: "expected a folder, found the file",
            a_file / "sub": "found the file",
            locked / "res": "is read-only",
        }
        for out, message in cases.items():
            rc, _, err = _analyze("--data", files["real"], "--power", "100000", "--out", out)
            assert rc == 2 and message in err and err.startswith("morphlab analyze: --out"), (out, err)
    finally:
        locked.chmod(0o755)
    assert a_file.read_text(encoding="utf-8") == "x" and list(locked.iterdir()) == []


def test_an_input_inside_the_output_folder_is_refused(study, tmp_path):
    out = tmp_path / "res"
    assert _analyze("--simulate", "--out", out)[0] == 0
    inside = out / "data" / "simulated_responses.csv"
    before = inside.read_bytes()
    rc, _, err = _analyze("--data", inside, "--out", out)
    assert rc == 2 and "--data" in err and "lies inside the output folder" in err
    assert inside.read_bytes() == before


def test_a_bad_input_leaves_the_earlier_results_alone(files, tmp_path):
    out = tmp_path / "res"
    assert _analyze("--data", files["real"], "--out", out)[0] == 0
    run = _run_id(out)
    bad = tmp_path / "bad.csv"
    bad.write_text(files["real"].read_text(encoding="utf-8").replace(",kata,", ",Kata,", 3), encoding="utf-8")
    assert _analyze("--data", bad, "--out", out)[0] == 2
    assert _run_id(out) == run and (out / "report.html").exists()


def _misspelt(files, tmp_path, column, old, new, who="SIM05"):
    data = rsp.read_responses(files["real"])
    hit = (data["participant"] == who) & (data[column] == old)
    path = rsp.write_responses(data.assign(**{column: data[column].where(~hit, new)}), tmp_path / f"{new}.csv")
    return path, int(hit.sum())


@pytest.mark.parametrize(
    ("column", "old", "new"),
    [("block", "kata", "Kata"), ("scale", "naturalness", "naturalnes"), ("part", "end", "ned")],
)
def test_an_unknown_level_is_an_error_naming_it(files, tmp_path, column, old, new):
    path, n = _misspelt(files, tmp_path, column, old, new)
    rc, _, err = _analyze("--data", path, "--out", tmp_path / "res")
    assert rc == 2 and len(err.strip().splitlines()) == 1
    assert f"column '{column}': unknown {column} level '{new}' in {n} row(s) of participant(s) SIM05" in err
    assert "unknown_levels" in err and not (tmp_path / "res" / "report.html").exists()


def test_dropped_participants_are_named_with_the_reason(files, tmp_path):
    path, _ = _misspelt(files, tmp_path, "block", "kata", "Kata")
    plan = tmp_path / "plan.toml"
    plan.write_text(
        PLAN.read_text(encoding="utf-8").replace('unknown_levels = "error"', 'unknown_levels = "drop"'), "utf-8"
    )
    out = io.StringIO()
    with contextlib.redirect_stderr(out):
        assert main(["analyze", str(plan), "--data", str(path), "--out", str(tmp_path / "res")]) == 0
    reason = "no kata/naturalness ratings (their rows with block 'Kata' are unknown to the plan)"
    line = f"participant SIM05 left out of kata_naturalness: {reason}"
    assert f"morphlab analyze: {line}" in out.getvalue()
    assert line in (tmp_path / "res" / "tables.txt").read_text(encoding="utf-8")
    assert html.escape(line) in (tmp_path / "res" / "report.html").read_text(encoding="utf-8")
    anova_csv = pd.read_csv(tmp_path / "res" / "anova.csv").set_index(["analysis", "effect"])
    assert anova_csv.loc[("kata_naturalness", "group"), "df2"] == 16  # 18 participants left
    assert set(pd.read_csv(tmp_path / "res" / "left_out.csv")["participant"]) == {"SIM05"}
    # a missing cell names the cell
    data = rsp.read_responses(files["real"])
    gone = (data["participant"] == "SIM02") & (data["stimulus"] == "loco_pca") & (data["scale"] == "walk_limp")
    path = rsp.write_responses(data[~gone], tmp_path / "gap.csv")
    rc, _, err = _analyze("--data", path, "--out", tmp_path / "gap")
    assert rc == 0 and "participant SIM02 left out of locomotion_walk_limp: no answer for stimulus='loco_pca'" in err


def test_misspelt_within_level_without_a_level_list_is_named():
    data = simulate_study(seed=1).responses
    skill = data[(data["block"] == "kata") & (data["scale"] == "skill")]
    skill = skill.assign(
        part=skill["part"].where(~((skill["participant"] == "SIM07") & (skill["part"] == "end")), "ned")
    )
    with pytest.raises(InputError, match=r"levels only some subjects have \(misspelt\?\): part='ned' \(1 of 19"):
        anova(skill, dv="value", within=["method", "part"], subject="participant")


def test_odd_inputs_are_clear_errors(files, tmp_path):
    with pytest.raises(InputError, match="found an empty DataFrame"):
        anova(pd.DataFrame({"y": [], "s": [], "w": []}), dv="y", within=["w"], subject="s")
    for args, message in (
        (("--seed", "-1"), "argument --seed: expected a whole number >= 0, found -1"),
        (("--power", "-5"), "argument --power: expected 0..1,000,000 simulated studies, found -5"),
        (("--power", "x"), "expected a whole number of simulated studies, found 'x'"),
    ):
        rc, _, err = _analyze("--simulate", *args, "--out", tmp_path / "r")
        assert rc == 2 and message in err and len(err.strip().splitlines()) == 1, err
    passwd = tmp_path / "passwd"
    passwd.write_text("root:x:0:0:root:/root:/bin/bash\ndaemon:x:1:1::/usr/sbin:/usr/sbin/nologin\n", "utf-8")
    rc, _, err = _analyze("--data", passwd, "--out", tmp_path / "r")
    assert rc == 2 and "root" not in err.replace(str(tmp_path), "") and "is this a response file" in err
    rc, _, err = _analyze("--data", tmp_path, "--out", tmp_path / "r")
    assert rc == 2 and "expected a response file, found a folder" in err


def test_free_text_longer_than_csvs_field_limit(files, tmp_path):
    data = rsp.read_responses(files["real"])
    long_text = "the feet slide, " * 12_000 + '\n"quoted" end'  # 192,000+ characters
    first = data.index[data["scale"] == "free_report"][0]
    data.loc[first, "text"] = long_text
    path = rsp.write_responses(data, tmp_path / "long.csv")
    assert rsp.read_responses(path).loc[first, "text"] == long_text
    assert _analyze("--data", path, "--out", tmp_path / "res")[0] == 0


INJECTED = ['=HYPERLINK("http://x","y")', "+1+1", "-2+3", "@SUM(A1)", "'quoted", "\tTAB"]


def test_formula_injection_data_verbatim_exports_safe(files, tmp_path):
    data = rsp.read_responses(files["real"])
    reports = data.index[data["scale"] == "free_report"][: len(INJECTED)]
    data.loc[reports, "text"] = INJECTED
    data["stimulus"] = data["stimulus"].replace({"loco_pca": "=cmd|' /C calc'!A0"})
    plan = tmp_path / "plan.toml"
    plan.write_text(PLAN.read_text(encoding="utf-8").replace('"loco_pca"', "\"=cmd|' /C calc'!A0\""), "utf-8")
    path = rsp.write_responses(data, tmp_path / "inj.csv")
    back = rsp.read_responses(path)
    pd.testing.assert_frame_equal(back, data)  # the tidy data round-trip exactly
    metrics = pd.read_csv(files["metrics"]).replace({"loco_pca": "=cmd|' /C calc'!A0"})
    metrics.to_csv(tmp_path / "m.csv", index=False)
    argv = ["analyze", str(plan), "--data", str(path), "--metrics", str(tmp_path / "m.csv"), "--out"]
    assert main([*argv, str(tmp_path / "res")]) == 0
    for name in ("free_reports_coded", "cell_means", "metrics_stimulus_means", "anova", "free_reports_shares"):
        table = pd.read_csv(tmp_path / "res" / f"{name}.csv", dtype=str, keep_default_na=False)
        cells = [str(c) for c in table.columns] + [v for col in table.columns for v in table[col]]
        risky = [v for v in cells if v.startswith(("=", "+", "@", "\t")) or re.match(r"-[^\d.]", v)]
        assert risky == [], (name, risky[:3])
    coded = pd.read_csv(tmp_path / "res" / "free_reports_coded.csv", dtype=str, keep_default_na=False)
    assert set(INJECTED) <= set(coded["text"].map(from_spreadsheet))
    assert "'=cmd|' /C calc'!A0" in set(pd.read_csv(tmp_path / "res" / "cell_means.csv")["stimulus"])


def test_report_shows_no_machine_paths(files, tmp_path):
    out = tmp_path / "res"
    assert _analyze("--data", files["real"], "--metrics", files["metrics"], "--out", out)[0] == 0
    for name in ("tables.txt", "report.html"):
        text = (out / name).read_text(encoding="utf-8")
        assert str(PLAN.parent) not in text and str(tmp_path) not in text and str(files["real"].parent) not in text
        assert "paper_analysis.toml" in text and "r.csv" in text


def test_figure_shows_the_plans_metrics(files, tmp_path):
    from morphlab.analysis.plan import read_plan, run_plan
    from morphlab.analysis.report import metrics_figure

    data = rsp.read_responses(files["real"])
    res = run_plan(read_plan(PLAN), data, "r.csv", metrics=files["metrics"])
    assert res.metrics.figure == (
        "sliding_speed_mean",
        "collision_share",
        "joint_limit_share",
        "ldlj_mean",
        "posture_distance_mean",
        "zmp_distance_mean",
    )
    png = metrics_figure(res.metrics)
    width, height = int.from_bytes(png[16:20], "big"), int.from_bytes(png[20:24], "big")
    assert (width, height) == (1740, 560)  # 2 scales x 6 metrics at ~2.9 x 2.6 inches
    extra = pd.read_csv(files["metrics"]).drop(columns="ldlj_mean").assign(frames=100.0, duration=2.0)
    extra.to_csv(tmp_path / "m.csv", index=False)
    res = run_plan(read_plan(PLAN), data, "r.csv", metrics=tmp_path / "m.csv")
    assert "ldlj_mean" not in res.metrics.figure and "frames" not in res.metrics.figure
    assert "figure metrics (metrics.figure) not in the metrics file: ldlj_mean" in res.notes


def test_importing_the_report_leaves_the_backend_alone():
    code = (
        "import matplotlib; matplotlib.use('svg'); import morphlab.analysis.report, sys; "
        "print(matplotlib.get_backend(), 'matplotlib.pyplot' in sys.modules)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=os.environ, check=True)
    assert done.stdout.split() == ["svg", "False"]


def test_public_anova_is_the_function_after_the_engine_loaded():
    import morphlab.analysis as ma
    import morphlab.analysis.plan  # noqa: F401  (loads the engine module)

    assert callable(ma.anova) and ma.anova.__module__ == "morphlab.analysis.engine"
