"""Mixed models in the analysis plan (issue 22, item 3): [[anova]] entries with model = "lmm" / "clmm".

The plan's fits must be the engines' fits on the same rows (the engines are checked against R in
tests/test_mixed.py): every rating row of the block and scale that the exclusions leave, each showing on its own,
factors in the plan's level order. Bad model fields are refused with their field path; a stimulus column the data
lack, or stimuli that cannot be told from a fixed effect, are refused naming the column and the plan field; the
report and `morphlab analyze` show every table, the contrasts used and the fit warnings.
"""

from __future__ import annotations

import contextlib
import html
import io
import json
import re
import tomllib
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import morphlab.analysis as ma
from morphlab.analysis import report
from morphlab.analysis import responses as rsp
from morphlab.analysis.engine import format_p
from morphlab.analysis.mixed.lmm import MixedModelWarning
from morphlab.analysis.plan import check_data, read_plan, run_plan
from morphlab.analysis.simulate import simulate_study
from morphlab.cli import main
from morphlab.errors import InputError

PLAN = Path(__file__).parent / "data" / "plan_models.toml"
METHODS = {"pca": -0.6, "hstmm-constant": 0.0, "hstmm-continuous": 0.6}  # the plan's level order
GROUPS = ["naive", "expert"]
PARTS = ["beginning", "end"]
ODD_IDS = {"kata_pca_2": "kata_pca_'; DROP", "kata_hstmm-constant_3": "kata %41 李"}  # ids as a lab may write them


def responses(seed: int = 0, stimulus_sd: float = 0.5, people: int = 16, movies: int = 4) -> pd.DataFrame:
    """Tidy responses with `movies` kata movies per method, each shown twice to every participant: naturalness
    (whole movie) and skill (beginning and end) on 1..5, from participant, stimulus, method, group and part
    effects; response times uniform in 0.1..4 s (some below the plan's 0.2 s rule)."""
    rng = np.random.default_rng(seed)
    stimuli = [(ODD_IDS.get(f"kata_{m}_{k}", f"kata_{m}_{k}"), m) for m in METHODS for k in range(1, movies + 1)]
    shift = dict(zip([s for s, _ in stimuli], rng.normal(0, stimulus_sd, len(stimuli)), strict=True))
    rows = []
    for i in range(1, people + 1):
        pid, group = f"P{i:02d}", GROUPS[i % 2 == 0]
        person, slope = rng.normal(0, 0.6), rng.normal(0, 0.3)
        trial = 0
        for repetition in (1, 2):
            for s in rng.permutation(len(stimuli)):
                stim, method = stimuli[s]
                trial += 1
                for scale, parts in (("naturalness", ["whole"]), ("skill", PARTS)):
                    for part in parts:
                        mu = 3 + METHODS[method] + person + shift[stim] + 0.3 * (group == "expert")
                        mu += (0.4 + slope) * (part == "end")
                        value = int(np.clip(np.round(mu + rng.normal(0, 0.8)), 1, 5))
                        rows.append(dict(participant=pid, group=group, block="kata", trial=trial, stimulus=stim,
                                         method=method, part=part, scale=scale, value=value,
                                         rt_s=round(float(rng.uniform(0.1, 4.0)), 3), text="",
                                         repetition=repetition, simulated="yes"))  # fmt: skip
    return pd.DataFrame(rows)


def model_rows(data: pd.DataFrame, scale: str, factors: dict[str, list[str]]) -> pd.DataFrame:
    """The rows the plan's model must see, selected by hand: without P16 and rt_s < 0.2 (the plan's [exclude]),
    the block and scale, every showing; factors as Categoricals in the plan's order."""
    rows = data[(data["participant"] != "P16") & ~(data["rt_s"] < 0.2)]
    rows = rows[(rows["block"] == "kata") & (rows["scale"] == scale)].reset_index(drop=True)
    return rows.assign(**{f: pd.Categorical(rows[f], levels) for f, levels in factors.items()})


def direct(fit, rows, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MixedModelWarning)
        return fit(rows, dv="value", subject="participant", stimulus="stimulus", **kwargs)


@pytest.fixture(scope="module")
def data() -> pd.DataFrame:
    return responses()


@pytest.fixture(scope="module")
def res(data):
    return run_plan(read_plan(PLAN), data, "responses.csv")


def test_the_test_plan_matches_the_exported_json_schema():
    import jsonschema

    schema = json.loads((Path(__file__).parents[1] / "protocols" / "schemas" / "plan.schema.json").read_text("utf-8"))
    jsonschema.validate(tomllib.loads(PLAN.read_text(encoding="utf-8")), schema)
    bad = tomllib.loads(PLAN.read_text(encoding="utf-8"))
    bad["anova"][2]["link"] = "cauchit"
    with pytest.raises(jsonschema.ValidationError, match="cauchit"):
        jsonschema.validate(bad, schema)


def test_the_plan_reads_its_models_by_kind():
    plan = read_plan(PLAN)
    assert [a.id for a in plan.anovas] == ["naturalness_anova"]
    lmm, clmm, skill = plan.models
    assert (lmm.model, lmm.stimulus, lmm.factors, lmm.reml, lmm.slopes) == (
        "lmm", "stimulus", ("method", "group"), True, ())  # fmt: skip
    assert (clmm.model, clmm.link, skill.slopes, skill.reml) == ("clmm", "logit", ("part",), False)
    assert skill.where == "anova[3] (skill_lmm)"


def test_the_plan_lmm_is_a_direct_lmm_fit_of_every_rating_row(data, res):
    o = {m.spec.id: m for m in res.models}["naturalness_lmm"]
    rows = model_rows(data, "naturalness", {"method": list(METHODS), "group": GROUPS})
    fit = direct(ma.lmm, rows, fixed="method * group")
    # every showing of every movie is a row of its own: twice the movies, not one value per cell
    assert o.result.n_obs == len(rows) == len(o.rows) and len(rows) > 15 * 12 * 1.8
    assert o.result.n_groups == {"participant": 15, "stimulus": 12}
    pd.testing.assert_frame_equal(o.rows.reset_index(drop=True), rows[list(o.rows.columns)])
    for table in ("anova", "fixed", "variance"):
        pd.testing.assert_frame_equal(getattr(o.result, table), getattr(fit, table))
    assert o.result.loglik == fit.loglik and o.result.formula == fit.formula
    for effect in ("method", "group", "method:group"):
        mine = o.emmeans[o.emmeans["effect"] == effect].dropna(axis=1).drop(columns="effect").reset_index(drop=True)
        pd.testing.assert_frame_equal(mine, ma.emmeans(fit, effect))
    for factor in ("method", "group"):
        mine = o.contrasts[o.contrasts["effect"] == factor].drop(columns=["effect", "p_adjust"]).reset_index(drop=True)
        pd.testing.assert_frame_equal(mine, ma.emm_contrasts(fit, factor, adjust="holm"), check_exact=True)
    # the ANOVA of the same ratings saw one value per participant and cell, averaged over movies and showings
    assert len(res.anovas[0].cells) == 15 * 3


def test_the_plan_lmm_with_kenward_roger_df_is_the_direct_fit(tmp_path, data):
    """ddf = "kenward-roger" gives the F tests, means and contrasts of lmm(..., ddf="kenward-roger") (checked
    against pbkrtest in test_mixed_kr.py), and the reports name the method."""
    res = run_plan(read_plan(_edit(tmp_path, LMM_ID, LMM_ID + 'ddf = "kenward-roger"\n')), data, "responses.csv")
    o = {m.spec.id: m for m in res.models}["naturalness_lmm"]
    rows = model_rows(data, "naturalness", {"method": list(METHODS), "group": GROUPS})
    fit = direct(ma.lmm, rows, fixed="method * group", ddf="kenward-roger")
    for table in ("anova", "fixed"):
        pd.testing.assert_frame_equal(getattr(o.result, table), getattr(fit, table))
    satterthwaite = direct(ma.lmm, rows, fixed="method * group")
    assert not np.allclose(o.result.anova["den_df"], satterthwaite.anova["den_df"])  # the option took effect
    mine = o.emmeans[o.emmeans["effect"] == "method"].dropna(axis=1).drop(columns="effect").reset_index(drop=True)
    pd.testing.assert_frame_equal(mine, ma.emmeans(fit, "method"))
    text = report.text_report(res)
    assert "type III F tests, Kenward-Roger df:" in text and "marginal means (SE, Kenward-Roger df, 95% CI)" in text
    assert "Kenward-Roger denominator df" in report.html_report(res)


def test_the_plan_lmm_with_slopes_and_ml_is_the_direct_fit(data, res):
    o = {m.spec.id: m for m in res.models}["skill_lmm"]
    rows = model_rows(data, "skill", {"method": list(METHODS), "part": PARTS})
    fit = direct(ma.lmm, rows, fixed="method * part", slopes=["part"], reml=False)
    assert not o.result.reml and "(1 + part | participant)" in o.result.formula
    for table in ("anova", "variance"):
        pd.testing.assert_frame_equal(getattr(o.result, table), getattr(fit, table))
    assert o.result.loglik == fit.loglik


def test_the_plan_clmm_is_a_direct_clmm_fit(data, res):
    o = {m.spec.id: m for m in res.models}["naturalness_clmm"]
    rows = model_rows(data, "naturalness", {"method": list(METHODS), "group": GROUPS})
    fit = direct(ma.clmm, rows, fixed="method * group", link="logit")
    for table in ("lrt", "thresholds", "fixed", "variance", "probabilities"):
        pd.testing.assert_frame_equal(getattr(o.result, table), getattr(fit, table))
    assert o.result.loglik == fit.loglik and o.result.method == "Laplace"
    # the cells in the plan's order, and each cell's probabilities a distribution
    probs = o.result.probabilities
    assert list(dict.fromkeys(probs["method"])) == list(METHODS)
    assert np.allclose(probs.groupby(["method", "group"], observed=True)["prob"].sum(), 1.0)


def test_the_reports_hold_each_models_tables(res):
    text = report.text_report(res)
    lmm, clmm, _ = res.models
    for r in lmm.result.anova.itertuples():
        assert f"{r.effect}: F({r.num_df:.0f}, {r.den_df:.2f}) = {r.F:.2f}, {format_p(r.p)}" in text
    for r in clmm.result.lrt.itertuples():
        assert f"{r.effect}: χ²({r.df}) = {r.chisq:.2f}, {format_p(r.p)}" in text
    assert "stimulus: (Intercept): variance = " in text and "thresholds: 1|2 = " in text
    assert text.count("contrasts: sum-to-zero (contr.sum") == 3
    assert "every rating row, nothing averaged" in text and "The mixed models take every showing's rating" in text
    page = report.html_report(res)
    for o in res.models:
        sid = o.spec.id
        section = re.search(f'<section id="model-{sid}">(.*?)</section>', page, re.S).group(1)
        assert "<b>Contrasts:</b> sum-to-zero" in section and "data:image/png;base64," in section
        assert f"id='warnings-{sid}'" in section and "Fit: no warnings" in section
        ids = ["model", "variance", "fixed"] + (["emmeans", "contrasts"] if o.spec.model == "lmm" else
                                                ["probabilities", "thresholds"])  # fmt: skip
        for table in ids:
            assert f'<table id="table-{table}-{sid}">' in section, (sid, table)
        first = o.result.anova if o.spec.model == "lmm" else o.result.lrt
        stat = first["F" if o.spec.model == "lmm" else "chisq"].iloc[0]
        assert f"<td>{stat:.3f}</td>" in section
    # each factor's estimated means in the table, with their intervals
    means = lmm.emmeans[lmm.emmeans["effect"] == "method"]
    for r in means.itertuples():
        assert f"<td>{r.emmean:.3f}</td><td>{r.se:.3f}</td>" in page and f"<td>{r.lower:.3f}</td>" in page
    figs = report.figures(res)
    assert {f"model_{o.spec.id}" for o in res.models} <= set(figs)


def test_the_model_figures_draw_the_estimates_with_their_intervals(res):
    lmm, clmm, _ = res.models
    ax = report.model_plot(lmm).axes[0]
    cells = lmm.emmeans[lmm.emmeans["effect"] == "method:group"]
    lines = [c for c in ax.containers]
    assert [t.get_text() for t in ax.get_xticklabels()] == list(METHODS) and len(lines) == len(GROUPS)
    for group, container in zip(GROUPS, lines, strict=True):
        want = cells[cells["group"] == group]
        assert np.allclose(container.lines[0].get_ydata(), want["emmean"])
        segments = container.lines[2][0].get_segments()
        assert np.allclose([s[:, 1] for s in segments], want[["lower", "upper"]].to_numpy())
    fig = report.model_plot(clmm)
    panels = [a for a in fig.axes if a.get_visible() and a.containers]
    assert [a.get_title() for a in panels] == ["group naive", "group expert"]
    naive_pca = clmm.result.probabilities.query("group == 'naive' and method == 'pca'")
    assert np.allclose(panels[0].containers[0].lines[0].get_ydata(), naive_pca["prob"])


def _edit(tmp_path: Path, old: str, new: str) -> Path:
    text = PLAN.read_text(encoding="utf-8")
    assert old in text, old
    path = tmp_path / "plan.toml"
    path.write_text(text.replace(old, new, 1), encoding="utf-8")
    return path


LMM_ID, CLMM_ID = 'id = "naturalness_lmm"\n', 'id = "naturalness_clmm"\n'
BAD_FIELDS = [
    (LMM_ID, LMM_ID + 'reml = "yes"\n', "anova[1] (naturalness_lmm).reml", "expected true or false, found text 'yes'"),
    (
        'id = "naturalness_lmm"\ntitle = "Naturalness: method x observer group (LMM, crossed random effects)"\n'
        'model = "lmm"',
        'id = "naturalness_lmm"\nmodel = "glmm"',
        "anova[1] (naturalness_lmm).model",
        "expected one of anova, lmm, clmm, found 'glmm'",
    ),
    (
        'between = ["group"]\nstimulus = "stimulus"\n\n[[anova]]\nid = "naturalness_clmm"',
        'between = ["group"]\n\n[[anova]]\nid = "naturalness_clmm"',
        "anova[1] (naturalness_lmm).stimulus",
        'expected the stimulus column of the lmm (stimulus = "stimulus"), found none',
    ),
    (
        'between = ["group"]\nstimulus = "stimulus"\n\n[[anova]]\nid = "naturalness_clmm"',
        'between = ["group"]\nstimulus = "method"\n\n[[anova]]\nid = "naturalness_clmm"',
        "anova[1] (naturalness_lmm).stimulus",
        "expected a random factor, found 'method', which is also a fixed factor",
    ),
    (
        'between = ["group"]\nstimulus = "stimulus"\n\n[[anova]]\nid = "naturalness_clmm"',
        'between = ["group"]\nstimulus = "participant"\n\n[[anova]]\nid = "naturalness_clmm"',
        "anova[1] (naturalness_lmm).stimulus",
        "expected a column other than the subject ('participant')",
    ),
    (
        'id = "naturalness_anova"\n',
        'id = "naturalness_anova"\nstimulus = "stimulus"\n',
        "anova[0] (naturalness_anova).stimulus",
        "expected stimulus only with model = 'lmm' or 'clmm', found it with model = 'anova'",
    ),
    (
        CLMM_ID,
        CLMM_ID + 'slopes = ["method"]\n',
        "anova[2] (naturalness_clmm).slopes",
        "expected slopes only with model = 'lmm', found it with model = 'clmm'",
    ),
    (CLMM_ID, CLMM_ID + "reml = false\n", "anova[2] (naturalness_clmm).reml", "expected reml only with model = 'lmm'"),
    (LMM_ID, LMM_ID + 'link = "probit"\n', "anova[1] (naturalness_lmm).link", "expected link only with model = 'clmm'"),
    (
        CLMM_ID,
        CLMM_ID + 'ddf = "kenward-roger"\n',
        "anova[2] (naturalness_clmm).ddf",
        "expected ddf only with model = 'lmm'",
    ),
    (
        LMM_ID,
        LMM_ID + 'ddf = "kr"\n',
        "anova[1] (naturalness_lmm).ddf",
        "expected one of satterthwaite, kenward-roger, found 'kr'",
    ),
    (
        "reml = false",
        'reml = false\nddf = "kenward-roger"',
        "anova[3] (skill_lmm).ddf",
        "expected reml = true with ddf = 'kenward-roger'",
    ),
    (
        'link = "logit"',
        'link = "cauchit"',
        "anova[2] (naturalness_clmm).link",
        "expected one of logit, probit, found 'cauchit'",
    ),
    (
        'slopes = ["part"]',
        'slopes = ["group"]',
        "anova[3] (skill_lmm).slopes[0]",
        "expected a within factor (method, part), found 'group'",
    ),
    ('slopes = ["part"]', 'slopes = "part"', "anova[3] (skill_lmm).slopes", "expected a list, found text 'part'"),
    (
        "\n# the ANOVA of the same",
        '\n[[posthoc]]\nid = "p"\nanova = "naturalness_lmm"\nfactor = "method"\n'
        'reference = "pca"\n# the ANOVA of the same',
        "posthoc[0] (p).anova",
        "expected the id of an [[anova]] (naturalness_anova), found 'naturalness_lmm', a model = 'lmm': a mixed "
        "model's pairwise contrasts are in its own tables",
    ),
]


@pytest.mark.parametrize(("old", "new", "where", "says"), BAD_FIELDS, ids=[case[2] for case in BAD_FIELDS])
def test_bad_model_fields_are_refused_with_their_field_path(tmp_path, old, new, where, says):
    path = _edit(tmp_path, old, new)
    with pytest.raises(InputError) as err:
        read_plan(path)
    assert str(err.value).startswith(f"{path}, {where}: {says}"), str(err.value)
    assert "\n" not in str(err.value)


def test_a_stimulus_column_the_data_lack_is_refused_naming_it(tmp_path, data):
    old = 'between = ["group"]\nstimulus = "stimulus"\n\n[[anova]]\nid = "naturalness_clmm"'
    path = _edit(tmp_path, old, old.replace('stimulus = "stimulus"', 'stimulus = "movie"'))
    with pytest.raises(InputError) as err:
        run_plan(read_plan(path), data, "responses.csv")
    message = str(err.value)
    assert message.startswith("responses.csv, column 'movie': the plan ") and "\n" not in message
    assert "(anova[1] (naturalness_lmm).stimulus) names column 'movie', which the data lack" in message


def test_a_stimulus_column_with_empty_cells_is_refused(data):
    holey = data.assign(movie=data["stimulus"].where(data["participant"] != "P03", ""))
    plan = read_plan(PLAN)
    plan = replace(plan, models=tuple(replace(m, stimulus="movie") for m in plan.models))
    with pytest.raises(InputError, match=r"column 'movie': .*uses 'movie' as a factor; expected a level on every row"):
        run_plan(plan, holey, "responses.csv")


def test_stimuli_that_cannot_be_told_from_a_fixed_effect_are_refused(tmp_path):
    """The paper's kata block has one movie per method: a stimulus variance there is the method effect (why the
    paper's plan keeps its ANOVAs); one stimulus alone has no variance at all."""
    plan = tmp_path / "paper_lmm.toml"
    plan.write_text(
        '[plan]\nname = "x"\nunknown_levels = "keep"\n[[anova]]\nid = "kata_lmm"\nmodel = "lmm"\nblock = "kata"\n'
        'scale = "naturalness"\n'
        'within = ["method"]\nbetween = ["group"]\nstimulus = "stimulus"\n',
        encoding="utf-8",
    )
    paper = simulate_study(seed=1).responses
    with pytest.raises(InputError) as err:
        run_plan(read_plan(plan), paper, "sim.csv")
    assert str(err.value).startswith(
        f"{plan}, anova[0] (kata_lmm).stimulus: expected several stimuli (column 'stimulus') per level of method in "
        "kata/naturalness of the data sim.csv, found one stimulus per level (5 stimuli)"
    )
    one = responses(movies=1)
    one = one[one["method"] == "pca"]
    plan.write_text(plan.read_text(encoding="utf-8").replace('within = ["method"]\n', ""), encoding="utf-8")
    with pytest.raises(InputError, match=r"kata_lmm\)\.stimulus: expected ratings of several stimuli .* found one"):
        run_plan(read_plan(plan), one, "one.csv")


def test_plan_check_refuses_what_the_run_refuses(data):
    check_data(read_plan(PLAN), data, "responses.csv")
    paper = simulate_study(seed=1).responses
    with pytest.raises(InputError, match=r"anova\[1\] \(naturalness_lmm\)\.stimulus: expected several stimuli"):
        check_data(replace(read_plan(PLAN), unknown_levels="keep"), paper[paper["block"] == "kata"], "sim.csv")


def _analyze(*args) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(["analyze", *map(str, args)])
    return rc, out.getvalue(), err.getvalue()


def test_analyze_end_to_end_on_a_database_with_singular_fits(tmp_path):
    """A database whose stimuli do not differ (stimulus variance 0): the fits are singular, which the run says
    on stderr, in tables.txt, in report.html and in mixed_models.csv; every table equals the direct fit."""
    data = responses(seed=0, stimulus_sd=0.0)
    db = rsp.write_responses(data, tmp_path / "lab A.db")
    out = tmp_path / "res"
    rc, printed, err = _analyze(PLAN, "--data", db, "--out", out)
    assert rc == 0, err
    assert f"report: {out / 'report.html'}" in printed
    assert "morphlab analyze: naturalness_lmm: boundary (singular) fit" in err
    assert "morphlab analyze: naturalness_clmm: random-intercept variance of 'stimulus' estimated at 0" in err
    fits = pd.read_csv(out / "mixed_models.csv", keep_default_na=False).set_index("analysis")
    assert list(fits.index) == ["naturalness_lmm", "naturalness_clmm", "skill_lmm"]
    assert fits.loc["naturalness_lmm", "singular"] == "True" and fits.loc["skill_lmm", "estimation"] == "ML"
    assert fits.loc["naturalness_lmm", "den_df"] == "Satterthwaite"
    assert fits.loc["naturalness_clmm", "n_stimulus"] == 12 and fits.loc["naturalness_clmm", "link"] == "logit"
    rows = model_rows(data, "naturalness", {"method": list(METHODS), "group": GROUPS})
    lmm, clmm = direct(ma.lmm, rows, fixed="method * group"), direct(ma.clmm, rows, fixed="method * group")
    assert fits.loc["naturalness_lmm", "n_obs"] == lmm.n_obs and fits.loc["naturalness_lmm", "loglik"] == pytest.approx(
        lmm.loglik, abs=1e-9)  # fmt: skip
    for name, table in (("lmm_anova", lmm.anova), ("lmm_variance", lmm.variance), ("clmm_lrt", clmm.lrt),
                        ("clmm_probabilities", clmm.probabilities), ("clmm_thresholds", clmm.thresholds)):  # fmt: skip
        written = pd.read_csv(out / f"{name}.csv", keep_default_na=False)
        assert written.columns[0] == "analysis"
        mine = written[written["analysis"] == "naturalness_" + name.split("_")[0]].drop(columns="analysis")
        numbers = table.select_dtypes("number").columns
        assert np.allclose(mine[numbers].to_numpy(float), table[numbers].to_numpy(float), rtol=1e-12, atol=1e-14)
    emm = pd.read_csv(out / "lmm_emmeans.csv")
    assert set(emm["analysis"]) == {"naturalness_lmm", "skill_lmm"}
    assert set(pd.read_csv(out / "lmm_contrasts.csv")["p_adjust"]) == {"holm"}
    text = (out / "tables.txt").read_text(encoding="utf-8")
    assert text.startswith("SIMULATED DATA") and "  warning: boundary (singular) fit" in text
    page = (out / "report.html").read_text(encoding="utf-8")
    warned = re.search(r"<ul class='warning' id='warnings-naturalness_lmm'>(.*?)</ul>", page).group(1)
    assert html.escape("boundary (singular) fit: see help('isSingular')") in warned
    assert html.escape(str(db.name)) in page and "lab A.db" in text
    for sid in ("naturalness_lmm", "naturalness_clmm", "skill_lmm"):
        assert (out / "figures" / f"model_{sid}.png").read_bytes().startswith(b"\x89PNG")
    assert (out / "figures" / "anova_naturalness_anova.png").exists()


def test_power_needs_an_anova(tmp_path, data):
    text = PLAN.read_text(encoding="utf-8")
    models_only = text[: text.index("# the ANOVA")] + text[text.index('[[anova]]\nid = "naturalness_lmm"') :]
    plan = tmp_path / "models.toml"
    plan.write_text(models_only, encoding="utf-8")
    csv = rsp.write_responses(data, tmp_path / "r.csv")
    rc, _, err = _analyze(plan, "--data", csv, "--power", "10", "--out", tmp_path / "res")
    assert rc == 2 and "--power: expected a plan with an ANOVA" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "res").exists()
    rc, _, err = _analyze(plan, "--data", csv, "--out", tmp_path / "res")
    assert rc == 0, err
    assert not (tmp_path / "res" / "anova.csv").exists() and (tmp_path / "res" / "lmm_anova.csv").exists()
