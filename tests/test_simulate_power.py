"""Simulated observers (paper's design, response model, tidy output) and power by simulation."""

import numpy as np
import pandas as pd
import pytest
from statsmodels.stats.proportion import proportion_confint

from morphlab.analysis import responses as rsp
from morphlab.analysis.plan import read_plan, run_plan
from morphlab.analysis.power import plan_power, simulate_power, wilson_interval
from morphlab.analysis.simulate import (
    METHODS,
    PAPER_REPORTS,
    PHRASES,
    ReportModel,
    ScaleModel,
    paper_participants,
    paper_stimuli,
    simulate_cells,
    simulate_study,
)
from morphlab.errors import InputError
from morphlab.resources import protocol_file

PAPER_PLAN = protocol_file("paper_analysis.toml")


@pytest.fixture(scope="module")
def plan():
    return read_plan(PAPER_PLAN)


def test_paper_design_participants():
    people = paper_participants()
    assert people.groupby("group").size().to_dict() == {"naive": 8, "expert": 11}
    assert (people["martial_arts"] == "yes").sum() == 8
    assert set(people.loc[people["martial_arts"] == "yes", "group"]) == {"naive", "expert"}  # both groups
    sexes = people.groupby(["group", "sex"]).size().to_dict()
    assert sexes == {("naive", "f"): 5, ("naive", "m"): 3, ("expert", "f"): 2, ("expert", "m"): 9}
    naive, expert = people[people["group"] == "naive"], people[people["group"] == "expert"]
    assert naive["age"].between(25, 33).all() and expert["age"].between(27, 29).all()


def test_simulated_study_is_valid_tidy_data_and_seeded(tmp_path):
    a, b, c = simulate_study(7), simulate_study(7), simulate_study(8)
    pd.testing.assert_frame_equal(a.responses, b.responses)
    assert not a.responses["value"].equals(c.responses["value"])
    back = rsp.read_responses(rsp.write_responses(a.responses, tmp_path / "sim.csv"))
    assert rsp.is_simulated(back) and (back["simulated"] == "yes").all()
    ratings = rsp.ratings(back)
    assert ratings["value"].isin([1, 2, 3, 4, 5]).all()
    # per participant: 5 kata movies x 6 answers + 7 locomotion movies x 3 answers, and 12 free reports
    assert (ratings.groupby("participant").size() == 5 * 6 + 7 * 3).all()
    assert (rsp.free_reports(back).groupby("participant").size() == 12).all()
    assert set(zip(ratings["scale"], ratings["part"], strict=True)) >= {
        ("skill", "beginning"),
        ("skill", "end"),
        ("speed", "beginning"),
        ("speed", "end"),
    }


def test_plan_on_simulated_observers_has_the_papers_dfs(plan):
    res = run_plan(plan, simulate_study(0).responses, "simulated")
    dfs = {(o.spec.id, r.effect): (r.df1, r.df2) for o in res.anovas for r in o.result.table.itertuples()}
    assert dfs[("kata_naturalness", "method")] == (4, 68)
    assert dfs[("kata_skill", "method")] == (4, 72) and dfs[("kata_skill", "part")] == (1, 18)
    assert dfs[("kata_speed", "method")] == (4, 72) and dfs[("kata_speed", "part")] == (1, 18)
    assert dfs[("kata_skill_martial_arts", "martial_arts")] == (1, 17)
    for scale in ("naturalness", "quality", "walk_limp"):
        assert dfs[(f"locomotion_{scale}", "stimulus")] == (6, 102)


def test_response_model_without_noise_is_the_rounded_clipped_sum():
    model = ScaleModel(
        3.0, {"group": {"expert": -0.6}, "method": {"pca": 2.2, "hstmm-constant": 0.4}}, sd_subject=0.0, sd_noise=0.0
    )
    people = paper_participants()
    cells = pd.DataFrame({"method": list(METHODS)})
    values = simulate_cells(model, people, cells, 2, np.random.default_rng(0))
    latent = 3.0 + np.where(people["group"] == "expert", -0.6, 0)[:, None] + np.array([0.4, 0, 0, 0, 2.2])[None, :]
    np.testing.assert_array_equal(values[0], np.clip(np.floor(latent + 0.5), 1, 5))
    assert values[0, 0, 4] == 5 and values[0, -1, 0] == 3  # 5.2 clipped; 2.8 rounds to 3


def test_response_model_means_and_sds_in_scale_points():
    model = ScaleModel(3.0, {"method": {"pca": 0.5}}, sd_subject=0.4, sd_noise=0.3)
    cells = pd.DataFrame({"method": ["pca", "hstmm-constant"]})
    people = paper_participants(400, 400, (0, 0))
    v = simulate_cells(model, people, cells, 50, np.random.default_rng(1))
    diff = v[..., 0] - v[..., 1]
    assert diff.mean() == pytest.approx(0.5, abs=0.02)  # rounding keeps the mean shift
    # subject offsets are shared by a subject's cells: the cells correlate by about 0.4² / (0.4² + 0.3² + 1/12)
    r = np.corrcoef(v[..., 0].ravel(), v[..., 1].ravel())[0, 1]
    assert r == pytest.approx(0.16 / (0.16 + 0.09 + 1 / 12), abs=0.05)


def test_free_reports_follow_the_report_model():
    people = paper_participants(300, 300, (0, 0), seed=2)
    study = simulate_study(seed=2, participants=people)
    coding = study.coding.merge(people[["participant", "group"]], on="participant")
    per_person = coding.groupby(["participant", "group"])[list(PAPER_REPORTS.notice)].max().reset_index()
    assert per_person.loc[per_person["group"] == "naive", "foot_sliding"].sum() == 0  # notice = 0
    methods = paper_stimuli()["method"]
    for cat, by_group in PAPER_REPORTS.notice.items():
        vis = methods.map(lambda m: PAPER_REPORTS.visibility[cat].get(m, 0.05)).to_numpy()
        expected = by_group["expert"] * (1 - np.prod(1 - vis))
        share = per_person.loc[per_person["group"] == "expert", cat].mean()
        assert share == pytest.approx(expected, abs=4 * np.sqrt(expected * (1 - expected) / 300) + 1e-9)
    # the text of each report holds exactly one phrase of each coded category
    reports = rsp.free_reports(study.responses).merge(study.coding, on=["participant", "block", "stimulus"])
    assert len(reports) == len(study.coding)
    for cat, langs in PHRASES.items():
        phrases = [p for ps in langs.values() for p in ps]
        present = reports["text"].map(lambda t: sum(p in t.split("; ") for p in phrases))
        np.testing.assert_array_equal(present.to_numpy(), reports[cat].to_numpy())


def test_report_model_probabilities_are_honoured_at_the_extremes():
    always = ReportModel(
        notice={"foot_sliding": {"naive": 1.0, "expert": 1.0}}, visibility={"foot_sliding": {m: 1.0 for m in METHODS}}
    )
    study = simulate_study(seed=0, reports=always)
    coded = study.coding.merge(paper_stimuli()[["stimulus", "method"]], on="stimulus")
    assert (coded.loc[coded["method"] != "prototype", "foot_sliding"] == 1).all()


def test_wilson_interval_matches_statsmodels():
    for k, n in [(0, 50), (7, 50), (500, 10_000), (10_000, 10_000)]:
        lo, hi = wilson_interval(np.array(k), n)
        ref = proportion_confint(k, n, alpha=0.05, method="wilson")
        assert (float(lo), float(hi)) == pytest.approx(ref, abs=1e-12)


def test_power_at_zero_effect_is_alpha_within_binomial_error():
    null = ScaleModel(3.0, {}, sd_subject=0.5, sd_noise=0.8)
    table = simulate_power(
        null, paper_participants(), {"method": list(METHODS)}, ["group"], n_sims=10_000, alpha=0.05, seed=11
    )
    se = np.sqrt(0.05 * 0.95 / 10_000)
    assert table["effect"].tolist() == ["group", "method", "group:method"]
    assert (table["df1"].tolist(), table["df2"].tolist()) == ([1, 4, 4], [17, 68, 68])
    assert np.all(np.abs(table["power"] - 0.05) < 3.3 * se), table
    assert np.all(table["power_GG"] <= table["power"] + 1e-12)  # GG is never more liberal
    # two within factors, no between factor
    table = simulate_power(
        null, paper_participants(), {"method": list(METHODS), "part": ["beginning", "end"]}, n_sims=10_000, seed=12
    )
    assert table["effect"].tolist() == ["method", "part", "method:part"]
    assert np.all(np.abs(table["power"] - 0.05) < 3.3 * se), table


def test_power_increases_with_sample_size():
    model = ScaleModel(3.0, {"method": {"pca": -0.4}})
    power = [
        simulate_power(
            model,
            paper_participants(8 * k, 11 * k, (3 * k, 5 * k)),
            {"method": list(METHODS)},
            ["group"],
            n_sims=10_000,
            seed=k,
        )
        .set_index("effect")
        .loc["method"]
        for k in (1, 2, 3)
    ]
    assert power[0]["power_high"] < power[1]["power_low"] and power[1]["power_high"] < power[2]["power_low"]
    assert 0.1 < power[0]["power"] < power[2]["power"] < 1


def test_plan_power_covers_every_analysis_with_its_effects(plan):
    table = plan_power(plan, n_sims=2000)
    res = run_plan(plan, simulate_study(0).responses, "simulated")
    for o in res.anovas:
        mine = table[table["analysis"] == o.spec.id]
        assert mine["effect"].tolist() == o.result.table["effect"].tolist()
        np.testing.assert_array_equal(mine["df2"], o.result.table["df2"])
    # the default model's effect sizes reproduce the paper's typical F values (section 5.2)
    paper = {
        ("kata_naturalness", "method"): 2.3,
        ("kata_skill", "method"): 3.7,
        ("kata_skill_martial_arts", "martial_arts"): 6,
        ("kata_speed", "part"): 28.6,
        ("kata_speed", "method"): 9,
        ("locomotion_naturalness", "stimulus"): 4.8,
        ("locomotion_walk_limp", "stimulus"): 41,
    }
    median = table.set_index(["analysis", "effect"])["median_F"]
    for key, f in paper.items():
        assert median[key] == pytest.approx(f, rel=0.25), key


def test_plan_power_refuses_a_plan_it_has_no_model_for():
    """A plan whose ANOVAs are all of blocks or scales the power model does not cover is refused by name."""
    import dataclasses

    plan = read_plan(protocol_file("paper_analysis.toml"))
    other = dataclasses.replace(plan, anovas=tuple(dataclasses.replace(a, block="other") for a in plan.anovas))
    with pytest.raises(InputError, match=r"paper_analysis.toml, anova: expected an ANOVA of a block and scale"):
        plan_power(other, n_sims=10)
