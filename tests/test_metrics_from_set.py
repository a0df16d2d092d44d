"""`analyze --metrics SET` (issue 23, item 4): the metrics a build stored with each movie, read from the set's
manifest through the set contract, give the same correlation tables as the same metrics in a CSV."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from morphlab import manifest
from morphlab.analysis.metrics import read_metrics
from morphlab.analysis.responses import write_responses
from morphlab.analysis.simulate import simulate_study
from morphlab.cli import main
from morphlab.errors import InputError
from morphlab.resources import protocol_file
from tests.stimset import PAPER_IDS, make_set

pytestmark = pytest.mark.slow  # stimulus sets built with metrics (not in the quick lane)


@pytest.fixture(scope="module")
def study():
    return simulate_study(seed=3)


def _with_metrics(folder, metrics: pd.DataFrame, change=None):
    """The set's manifest with each entry's metrics taken from the table (as a build stores them)."""
    path = folder / manifest.MANIFEST
    doc = json.loads(path.read_text(encoding="utf-8"))
    table = metrics.set_index("stimulus")
    for entry in doc["stimuli"]:
        if entry["id"] in table.index:
            entry["metrics"] = {k: float(v) for k, v in table.loc[entry["id"]].items()}
    if change:
        change(doc)
    path.write_text(manifest.dumps(doc), encoding="utf-8")
    return folder


@pytest.fixture(scope="module")
def built(tmp_path_factory, study):
    return _with_metrics(make_set(tmp_path_factory.mktemp("set"), frames=3), study.metrics)


def test_the_set_gives_the_metrics_table(built, study):
    for given in (built, built / manifest.MANIFEST):
        table = read_metrics(given)
        assert sorted(table["stimulus"]) == sorted(sid for sid, _, _ in PAPER_IDS)
        mine = table.set_index("stimulus").loc[study.metrics["stimulus"], study.metrics.columns[1:]]
        np.testing.assert_array_equal(mine.to_numpy(), study.metrics.set_index("stimulus").to_numpy())
        prototypes = table[~table["stimulus"].isin(study.metrics["stimulus"])]  # no metrics stored: NaN
        assert prototypes[study.metrics.columns[1:]].isna().all().all()
        assert table.set_index("stimulus").loc["kata_pca", "method"] == "pca"  # carried, not correlated


def test_analyze_with_a_set_equals_analyze_with_the_csv(built, study, tmp_path):
    data = write_responses(study.responses, tmp_path / "responses.csv")
    csv = tmp_path / "metrics.csv"
    study.metrics.to_csv(csv, index=False)
    plan = str(protocol_file("paper_analysis.toml"))
    for name, metrics in (("csv", csv), ("set", built)):
        assert (
            main(["analyze", plan, "--data", str(data), "--metrics", str(metrics), "--out", str(tmp_path / name)]) == 0
        )
    tables = sorted(p.name for p in (tmp_path / "csv").glob("metrics_*.csv"))
    assert tables and tables == sorted(p.name for p in (tmp_path / "set").glob("metrics_*.csv"))
    for name in tables:
        pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "csv" / name), pd.read_csv(tmp_path / "set" / name))


@pytest.mark.parametrize(
    ("change", "where", "says"),
    [
        (lambda d: d["stimuli"][0]["metrics"].update(skating="high"), "metrics.skating", "expected a number"),
        (lambda d: d["stimuli"][0]["metrics"].update(jerk=True), "metrics.jerk", "expected a number"),
        (lambda d: d["stimuli"][0].update(metrics=[1, 2]), ".metrics", "expected a table of metrics"),
        (lambda d: d["stimuli"][0]["metrics"].update(method=1.0), "metrics.method", "other than 'method'"),
    ],
)
def test_bad_stored_metrics_name_the_entry(tmp_path, study, change, where, says):
    folder = _with_metrics(make_set(tmp_path / "set", frames=3), study.metrics, change)
    with pytest.raises(InputError, match=says) as err:
        read_metrics(folder)
    assert err.value.where.startswith(f"stimulus {PAPER_IDS[0][0]}") and err.value.where.endswith(where)


def test_a_set_without_metrics_is_refused(tmp_path, capsys):
    folder = make_set(tmp_path / "bare", frames=3)
    with pytest.raises(InputError, match="expected stored metrics"):
        read_metrics(folder)
    with pytest.raises(InputError, match="stimulus set folder not found"):
        read_metrics(tmp_path / "none" / manifest.MANIFEST)
