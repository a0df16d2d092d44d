"""`morphlab analyze`: end to end on CSV and SQLite, the written tables, clear errors, the demo hook."""

import contextlib
import io

import pandas as pd
import pytest

from morphlab.analysis import responses as rsp
from morphlab.analysis.engine import format_effect
from morphlab.analysis.simulate import simulate_study, write_study
from morphlab.cli import main
from morphlab.demo import demo_analysis
from morphlab.resources import protocol_file

pytestmark = pytest.mark.slow  # whole analyses from the command line (not in the quick lane)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    out = tmp_path_factory.mktemp("data")
    paths = write_study(simulate_study(seed=2), out)
    paths["db"] = rsp.write_responses(simulate_study(seed=2).responses, out / "responses.db")
    return paths


def _analyze(*args) -> int:
    return main(["analyze", str(protocol_file("paper_analysis.toml")), *map(str, args)])


@pytest.fixture(scope="module")
def csv_run(files, tmp_path_factory):
    """The CSV run with coding and metrics, its exit code and its printed output."""
    out = tmp_path_factory.mktemp("res")
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        rc = _analyze(
            "--data", files["responses"], "--coding", files["coding"], "--metrics", files["metrics"], "--out", out
        )
    return out, rc, printed.getvalue()


def test_csv_run_writes_every_table(csv_run):
    out, rc, printed = csv_run
    assert rc == 0 and f"report: {out / 'report.html'}" in printed
    for name in (
        "anova",
        "cell_means",
        "posthoc",
        "free_reports_coded",
        "free_reports_shares",
        "free_reports_by_level",
        "free_reports_agreement",
        "metrics_correlations",
        "metrics_stimulus_means",
    ):
        assert len(pd.read_csv(out / f"{name}.csv")) > 0, name
    anova = pd.read_csv(out / "anova.csv")
    assert anova.columns[0] == "analysis" and anova["analysis"].nunique() == 8
    row = anova[(anova["analysis"] == "kata_naturalness") & (anova["effect"] == "method")].iloc[0]
    text = (out / "tables.txt").read_text(encoding="utf-8")
    assert format_effect(row).startswith("F(4, 68) = ") and format_effect(row) in text
    assert text.startswith("SIMULATED DATA")
    assert "foot sliding: naive 0/8 (0%)" in text and "kappa = " in text
    assert len(list((out / "figures").glob("*.png"))) == 10


def test_sqlite_input_gives_the_same_tables(files, csv_run, tmp_path):
    assert _analyze("--data", files["db"], "--out", tmp_path) == 0
    for name in ("anova", "cell_means", "posthoc", "free_reports_shares"):
        from_csv = pd.read_csv(csv_run[0] / f"{name}.csv")
        if name == "free_reports_shares":  # the CSV run also has the manual coding's shares
            from_csv = from_csv[from_csv["coding"] == "keywords"]
        pd.testing.assert_frame_equal(from_csv, pd.read_csv(tmp_path / f"{name}.csv"))


def test_column_the_plan_names_but_the_data_lack(files, tmp_path, capsys):
    data = rsp.read_responses(files["responses"]).drop(columns="martial_arts")
    path = rsp.write_responses(data, tmp_path / "no_ma.csv")
    assert _analyze("--data", path, "--out", tmp_path / "res") == 2
    err = capsys.readouterr().err
    assert f"{path}, column 'martial_arts'" in err
    assert "(kata_skill_martial_arts).between) names column 'martial_arts', which the data lack" in err
    assert not (tmp_path / "res" / "report.html").exists()


def test_bad_rating_and_bad_metrics_are_reported_with_line(files, tmp_path, capsys):
    bad = rsp.read_responses(files["responses"])
    bad["value"] = bad["value"].astype(object)
    bad.loc[3, "value"] = "often"
    path = rsp.write_responses(bad, tmp_path / "bad.csv")
    assert _analyze("--data", path, "--out", tmp_path / "r") == 2
    assert f"{path}, line 5, column 'value': expected an integer rating 1..5, found 'often'" in capsys.readouterr().err
    metrics = pd.read_csv(files["metrics"])
    metrics["sliding_speed_mean"] = metrics["sliding_speed_mean"].astype(object)
    metrics.loc[2, "sliding_speed_mean"] = "n/a"
    metrics.to_csv(tmp_path / "m.csv", index=False)
    assert _analyze("--data", files["responses"], "--metrics", tmp_path / "m.csv", "--out", tmp_path / "r") == 2
    assert "m.csv, line 4, column 'sliding_speed_mean': expected a number, found 'n/a'" in capsys.readouterr().err


def test_simulate_with_power(tmp_path):
    assert _analyze("--simulate", "--seed", "4", "--power", "300", "--out", tmp_path) == 0
    power = pd.read_csv(tmp_path / "power.csv")
    assert set(power["analysis"]) == {
        "kata_naturalness",
        "kata_skill",
        "kata_skill_martial_arts",
        "kata_speed",
        "kata_quality",
        "locomotion_naturalness",
        "locomotion_quality",
        "locomotion_walk_limp",
    }
    assert (power["n_sims"] == 300).all() and power["power"].between(0, 1).all()
    assert (tmp_path / "data" / "simulated_responses.csv").exists()


def test_demo_analysis_hook(tmp_path):
    report = demo_analysis(tmp_path / "demo", power_sims=500)
    assert report == tmp_path / "demo" / "report.html" and report.exists()
    assert "SIMULATED DATA" in report.read_text(encoding="utf-8")
    assert (tmp_path / "demo" / "free_reports_agreement.csv").exists()
