"""Analysis plans: the paper's plan as typed specs, field-level errors, and running a plan on tidy data."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from morphlab.analysis import responses as rsp
from morphlab.analysis.plan import cell_summary, read_plan, run_plan, select
from morphlab.analysis.posthoc import adjust_p
from morphlab.analysis.simulate import simulate_study
from morphlab.errors import InputError
from morphlab.resources import protocol_file

PAPER_PLAN = protocol_file("paper_analysis.toml")
MINIMAL = """
[plan]
name = "t"
[levels]  # known, not analysed
block = ["locomotion"]
scale = ["skill", "speed", "quality", "walk_limp"]
[[anova]]
id = "a"
block = "kata"
scale = "naturalness"
within = ["method"]
between = ["group"]
[[posthoc]]
id = "p"
anova = "a"
factor = "method"
reference = "pca"
"""


@pytest.fixture(scope="module")
def plan():
    return read_plan(PAPER_PLAN)


@pytest.fixture(scope="module")
def data():
    return simulate_study(seed=1).responses


def test_paper_plan_has_the_papers_analyses(plan):
    designs = {a.id: (a.block, a.scale, a.within, a.between) for a in plan.anovas}
    assert designs == {
        "kata_naturalness": ("kata", "naturalness", ("method",), ("group",)),
        "kata_skill": ("kata", "skill", ("method", "part"), ()),
        "kata_skill_martial_arts": ("kata", "skill", ("method", "part"), ("martial_arts",)),
        "kata_speed": ("kata", "speed", ("method", "part"), ()),
        "kata_quality": ("kata", "quality", ("method",), ("group",)),
        "locomotion_naturalness": ("locomotion", "naturalness", ("stimulus",), ("group",)),
        "locomotion_quality": ("locomotion", "quality", ("stimulus",), ("group",)),
        "locomotion_walk_limp": ("locomotion", "walk_limp", ("stimulus",), ("group",)),
    }
    (post,) = plan.posthocs
    assert (post.anova, post.factor, post.reference, post.padjust) == (
        "kata_naturalness",
        "method",
        "hstmm-continuous",
        "holm",
    )
    cats = {c.id: c for c in plan.free_reports.categories}
    assert list(cats) == ["foot_sliding", "self_collision", "kinematic_violation", "jerky_slow", "posture_error"]
    assert all(c.words["en"] and c.words["de"] for c in cats.values())
    assert plan.ss_type == 3 and plan.metrics.scales == ("naturalness", "quality")


def _plan_file(tmp_path, text: str) -> Path:
    path = tmp_path / "plan.toml"
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.parametrize(
    "old, new, where, message",
    [
        ('within = ["method"]', 'within = "method"', "anova[0] (a).within", "expected a list, found text 'method'"),
        ('scale = "naturalness"\n', "", "anova[0] (a).scale", "missing required field (a non-empty text)"),
        (
            'block = "kata"',
            'block = "kata"\nblok = 1',
            "anova[0] (a).blok",
            "unknown field (did you mean 'block'?); expected one of id, title",
        ),
        ('between = ["group"]', 'betwen = ["group"]', "anova[0] (a).betwen", "unknown field (did you mean 'between'?)"),
        ('name = "t"', 'name = "t"\nsubjetc = "participant"', "plan.subjetc", "did you mean 'subject'?"),
        ('name = "t"', 'name = "t"\nss_type = "3"', "plan.ss_type", "expected one of 2, 3, found text '3'"),
        ('id = "a"', "id = 1", "anova[0].id", "expected a non-empty text, found 1"),
        ('anova = "a"', 'anova = "b"', "posthoc[0] (p).anova", "expected the id of an [[anova]] (a), found 'b'"),
        (
            'factor = "method"',
            'factor = "group"',
            "posthoc[0] (p).factor",
            "expected a within factor of a (method), found 'group'",
        ),
        (
            'reference = "pca"',
            'reference = "pca"\npadjust = "fdr"',
            "posthoc[0] (p).padjust",
            "expected one of holm, bonf, none, found 'fdr'",
        ),
        (
            'within = ["method"]',
            'within = ["method", "part", "stimulus"]',
            "anova[0] (a)",
            "at most two within and two between factors, found 3 and 1",
        ),
        ('between = ["group"]', 'between = ["method"]', "anova[0] (a).between", "'method' is also within-subject"),
        ('name = "t"', 'name = "t"\nss_type = 4', "plan.ss_type", "expected one of 2, 3, found 4"),
        (
            'within = ["method"]',
            'within = ["method", "method"]',
            "anova[0] (a).within[1]",
            "expected distinct entries, found 'method' twice",
        ),
        ("[[posthoc]]", "[posthoc]", "posthoc", "expected [[posthoc]] tables (double brackets, one per analysis)"),
    ],
)
def test_bad_plan_field_is_named(tmp_path, old, new, where, message):
    assert old in MINIMAL
    with pytest.raises(InputError) as err:
        read_plan(_plan_file(tmp_path, MINIMAL.replace(old, new, 1)))
    assert err.value.where == where
    assert message in err.value.detail


def test_duplicate_ids_and_toml_syntax_errors(tmp_path):
    twice = MINIMAL.replace("[[posthoc]]", MINIMAL.split("[[anova]]")[1].join(["[[anova]]", "[[posthoc]]"]))
    with pytest.raises(InputError, match=r"anova\[1\] \(a\)\.id: expected unique ids, found 'a' more than once"):
        read_plan(_plan_file(tmp_path, twice))
    with pytest.raises(InputError, match=r"plan.toml, line 8: not valid TOML"):
        read_plan(_plan_file(tmp_path, MINIMAL.replace('id = "a"', 'id = "a')))


def test_column_the_plan_names_but_the_data_lack(plan, data):
    with pytest.raises(InputError) as err:
        run_plan(plan, data.drop(columns="martial_arts"), "resp.csv")
    assert err.value.source == "resp.csv" and err.value.where == "column 'martial_arts'"
    assert "anova[2] (kata_skill_martial_arts).between" in err.value.detail
    assert "names column 'martial_arts', which the data lack" in err.value.detail


def test_analysis_without_matching_rows_lists_what_the_data_have(plan, data):
    kata_only = data[data["block"] == "kata"]
    with pytest.raises(
        InputError,
        match=r"analyses block 'locomotion', scale 'naturalness'; the data have no such "
        r"ratings \(block/scale found: kata/naturalness, kata/quality",
    ):
        run_plan(plan, kata_only, "resp.csv")


def test_incomplete_subject_is_dropped_and_reported(plan, data):
    assert run_plan(plan, data, "resp.csv").notes == ()
    # the paper's walking-limping test had one observer fewer: F(6, 96)
    gone = (data["participant"] == "SIM04") & (data["scale"] == "walk_limp") & (data["stimulus"] == "loco_pca")
    res = run_plan(plan, data[~gone], "resp.csv")
    walk = next(o for o in res.anovas if o.spec.id == "locomotion_walk_limp")
    row = walk.result.table.set_index("effect").loc["stimulus"]
    assert (row.df1, row.df2) == (6, 96) and walk.result.dropped_subjects == ("SIM04",)
    assert res.dropped_lines() == [
        "participant SIM04 left out of locomotion_walk_limp: no answer for stimulus='loco_pca'"
    ]


def test_level_names_the_plan_does_not_know_are_noted_when_kept(plan, data):
    renamed = data.replace({"method": {"pca": "eigen"}, "stimulus": {"kata_pca": "kata_eigen"}})
    res = run_plan(replace(plan, unknown_levels="keep"), renamed, "resp.csv")
    assert "kata_naturalness: the plan lists method level(s) pca that the data lack" in res.notes
    assert "kata_naturalness: the data have method level(s) eigen that the plan does not list" in res.notes
    assert list(res.anovas[0].cells["method"].cat.categories)[-1] == "eigen"  # unknown levels go last


def test_posthoc_is_reference_minus_each_other_level_with_holm(plan, data):
    res = run_plan(plan, data, "resp.csv")
    table = res.posthocs[0].table
    assert (table["A"] == "hstmm-continuous").all() and len(table) == 4
    means = data[(data["block"] == "kata") & (data["scale"] == "naturalness")].pivot(
        index="participant", columns="method", values="value"
    )
    for r in table.itertuples():
        ref = stats.ttest_rel(means["hstmm-continuous"], means[r.B])
        assert r.T == pytest.approx(ref.statistic, rel=1e-10) and r.p_unc == pytest.approx(ref.pvalue, rel=1e-10)
    holm = adjust_p(table["p_unc"].to_numpy(), "holm")
    np.testing.assert_allclose(table["p_corr"], holm)
    # Holm by hand: sorted p times (m, m-1, ...), running max
    p = np.sort(table["p_unc"].to_numpy())
    np.testing.assert_allclose(np.sort(table["p_corr"]), np.minimum(np.maximum.accumulate(p * [4, 3, 2, 1]), 1))


def test_cell_summary_ci_is_the_t_interval(plan, data):
    cells = select(plan.anovas[0], plan, rsp.ratings(data), "resp.csv")
    summary = cell_summary(cells, ["method", "group"])
    for r in summary.itertuples():
        x = cells[(cells["method"] == r.method) & (cells["group"] == r.group)]["value"]
        lo, hi = stats.t.interval(0.95, len(x) - 1, loc=x.mean(), scale=stats.sem(x))
        assert (r.n, r.ci_low, r.ci_high) == (len(x), pytest.approx(lo), pytest.approx(hi))


def test_several_movies_per_cell_are_averaged(plan, data):
    # a second kata movie per method: each participant's cell value is the mean of the two answers
    extra = data[(data["block"] == "kata")].copy()
    extra["stimulus"] = extra["stimulus"] + "_b"
    extra["value"] = np.where(extra["scale"] != "free_report", 1.0, np.nan)
    both = pd.concat([data, extra], ignore_index=True)
    spec = plan.anovas[0]
    merged = select(spec, plan, both, "x").set_index(["participant", "method"])["value"]
    single = select(spec, plan, data, "x").set_index(["participant", "method"])["value"]
    np.testing.assert_allclose(merged.loc[single.index], (single + 1.0) / 2)


def test_between_only_analysis_equals_the_mixed_designs_group_test(plan, data, tmp_path):
    # averaging over the within factor first leaves the between test of the mixed ANOVA unchanged
    text = MINIMAL.split("[[posthoc]]")[0].replace('within = ["method"]\n', "")
    res = run_plan(read_plan(_plan_file(tmp_path, text)), data, "resp.csv")
    mixed = run_plan(plan, data, "resp.csv").anovas[0].result.table.set_index("effect").loc["group"]
    alone = res.anovas[0].result.table.set_index("effect").loc["group"]
    assert (alone.df1, alone.df2) == (1, 17)
    assert alone.F == pytest.approx(mixed.F, rel=1e-10) and alone.p == pytest.approx(mixed.p, rel=1e-10)


def test_empty_factor_cell_is_an_error_naming_the_participants(tmp_path, data):
    text = MINIMAL.split("[[posthoc]]")[0].replace('between = ["group"]', 'between = ["hand"]')
    hand = data.assign(
        hand=np.where(
            data["participant"].isin(["SIM03", "SIM07"]), "", np.where(data["participant"] < "SIM10", "left", "right")
        )
    )
    with pytest.raises(InputError) as err:
        run_plan(read_plan(_plan_file(tmp_path, text)), hand, "resp.csv")
    assert err.value.where == "column 'hand'"
    assert "uses 'hand' as a factor; expected a level on every row" in err.value.detail
    assert "found 10 empty (participant(s) SIM03, SIM07)" in err.value.detail


def test_metrics_scale_without_ratings_is_named(tmp_path, data):
    metrics = tmp_path / "m.csv"
    metrics.write_text("stimulus,x\nkata_pca,1\nkata_hstmm-constant,2\nkata_hstmm-continuous,3\n", encoding="utf-8")
    text = MINIMAL.split("[[posthoc]]")[0] + '[metrics]\nscales = ["naturalness", "natural"]\n'
    with pytest.raises(InputError) as err:
        run_plan(read_plan(_plan_file(tmp_path, text)), data, "resp.csv", metrics=metrics)
    assert err.value.where == "metrics.scales" and "found 'natural', which has no rating rows" in err.value.detail


def test_numeric_level_names_display_in_numeric_order(tmp_path, data):
    text = MINIMAL.split("[[posthoc]]")[0]
    numbered = data.replace(
        {
            "method": {
                m: str(i)
                for m, i in zip(
                    ["hstmm-constant", "hstmm-constant-notw", "hstmm-continuous", "hstmm-continuous-notw", "pca"],
                    [9, 10, 1, 2, 20],
                    strict=True,
                )
            }
        }
    )
    res = run_plan(read_plan(_plan_file(tmp_path, text)), numbered, "resp.csv")
    assert list(res.anovas[0].cells["method"].cat.categories) == ["1", "2", "9", "10", "20"]
    base = run_plan(read_plan(_plan_file(tmp_path, text)), data, "resp.csv").anovas[0].result.table
    np.testing.assert_allclose(res.anovas[0].result.table["F"], base["F"])
