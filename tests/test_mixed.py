"""Linear and cumulative-link mixed models (morphlab.analysis.mixed) against R lme4, lmerTest, emmeans and ordinal.

The designs are seeded simulations (tests/data/mixed/make_designs.py writes them; designs.csv lists each model).
tests/data/mixed/reference.csv holds every quantity R reports for them (make_reference.R made it; R 4.2.2,
lme4 1.1-31, lmerTest 3.1-3, emmeans 1.8.4-1, ordinal 2022.11-16, each with its default settings), 15 digits.

Tolerances (|ours - R| <= rel * |R| + abs). R's numbers are as exact as its optimiser's stopping rule: lme4's
default BOBYQA stops with theta good to about 1e-5 relative (our L-BFGS-B with the exact gradient reaches a
log-likelihood up to 4e-8 higher), which moves every quantity that depends on the variance parameters — SEs, t and
F by up to 6e-5, Satterthwaite df by up to 1e-4, variance components by up to 5e-4 relative (lme4 does not even
stop at the same point on every run for the 6-parameter model slopes_3level: its covariances vary by 1.5e-3).
That is below the precision R prints (4-5 significant digits; df with 3 decimals), which the tolerances allow.
ordinal's Laplace approximation with one grouping factor (its C code path) takes log|D| at the last-but-one Newton
iterate of the random effects rather than at their mode: its log-likelihood is up to 5e-4 lower than the exact
Laplace value computed here, and the estimates differ accordingly (relative 2e-4); those comparisons (design
clmm_one, fits "laplace" and "probit") get wider tolerances. ordinal's nlminb stops with estimates good to about
1e-4 (thresholds of clmm_two differ by 7e-5 at equal log-likelihoods), below the 4 digits it prints. Adaptive
quadrature and the crossed Laplace fit agree with ordinal to 1e-8 in the log-likelihood.
"""

from __future__ import annotations

import importlib.util
import shutil
import subprocess
import warnings
from functools import cache
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import morphlab.analysis as ma
from morphlab.analysis.mixed.lmm import SINGULAR_MESSAGE
from morphlab.errors import InputError

DATA = Path(__file__).parent / "data" / "mixed"
DESIGNS = pd.read_csv(DATA / "designs.csv", keep_default_na=False)
REFERENCE = pd.read_csv(DATA / "reference.csv", keep_default_na=False, dtype={"value": str})
CLMM_OPTIONS = {"agq10": {"nagq": 10}, "laplace": {"nagq": 1}, "probit": {"nagq": 1, "link": "probit"}}

# (table, quantity) -> (rel, abs)
LMM_TOL = {
    ("fit", "logLik"): (0, 1e-6),
    ("fit", "sigma"): (1e-5, 0),
    ("fit", "singular"): (0, 0),
    ("varcorr", "vcov"): (1e-3, 1e-5),
    ("varcorr", "sdcor"): (1e-3, 1e-4),  # correlations: R prints 2 decimals
    ("fixef", "Estimate"): (1e-5, 1e-8),
    ("fixef", "Std. Error"): (1e-4, 0),
    ("fixef", "df"): (1e-3, 0),
    ("fixef", "t value"): (1e-4, 1e-6),
    ("fixef", "Pr(>|t|)"): (1e-3, 1e-8),
    ("anova", "Sum Sq"): (1e-4, 1e-8),
    ("anova", "Mean Sq"): (1e-4, 1e-8),
    ("anova", "NumDF"): (0, 0),
    ("anova", "DenDF"): (1e-3, 0),
    ("anova", "F value"): (1e-4, 1e-8),
    ("anova", "Pr(>F)"): (1e-3, 1e-8),
    ("emmeans", "emmean"): (1e-6, 1e-8),
    ("emmeans", "SE"): (1e-4, 0),
    ("emmeans", "df"): (1e-3, 0),
    ("emmeans", "lower.CL"): (1e-4, 1e-6),
    ("emmeans", "upper.CL"): (1e-4, 1e-6),
    ("contrast", "estimate"): (1e-5, 1e-8),
    ("contrast", "SE"): (1e-4, 0),
    ("contrast", "df"): (1e-3, 0),
    ("contrast", "t.ratio"): (1e-4, 1e-6),
    ("contrast", "p.tukey"): (1e-3, 1e-8),
    ("contrast", "p.holm"): (1e-3, 1e-8),
}
CLMM_TOL = {  # exact paths (adaptive quadrature, crossed Laplace)
    ("fit", "logLik"): (0, 1e-6),
    ("coef", "Estimate"): (1e-4, 2e-4),
    ("coef", "Std. Error"): (1e-3, 0),
    ("coef", "z value"): (1e-3, 1e-4),
    ("coef", "Pr(>|z|)"): (1e-2, 1e-6),
    ("varcorr", "variance"): (1e-4, 1e-6),
    ("varcorr", "sd"): (1e-4, 1e-6),
    ("lrt", "logLik0"): (0, 1e-6),
    ("lrt", "chisq"): (1e-6, 1e-6),
    ("lrt", "df"): (0, 0),
    ("lrt", "p"): (1e-5, 1e-8),
    ("prob", "prob"): (1e-4, 1e-6),
    ("prob", "SE"): (1e-3, 1e-6),
}
# ordinal's one-factor Laplace: log|D| off the mode (see the module docstring)
CLMM_SSR_TOL = CLMM_TOL | {
    ("fit", "logLik"): (0, 1e-3),
    ("coef", "Estimate"): (1e-3, 3e-4),
    ("coef", "Std. Error"): (1e-3, 0),
    ("varcorr", "variance"): (3e-4, 1e-6),
    ("varcorr", "sd"): (2e-4, 1e-6),
    ("lrt", "logLik0"): (0, 1e-3),
    ("lrt", "chisq"): (1e-3, 1e-3),
    ("lrt", "p"): (1e-3, 1e-6),
    ("prob", "prob"): (1e-3, 1e-5),
}


def design(name: str) -> pd.Series:
    return DESIGNS.set_index("name").loc[name]


def load(name: str) -> pd.DataFrame:
    return pd.read_csv(DATA / f"{name}.csv")


def spec_parts(spec: str) -> tuple[list[str], list[str]]:
    specs, _, by = spec.partition("|")
    return specs.split(":"), by.split(":") if by else []


@cache
def fit_lmm(name: str, fit: str):
    d = design(name)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ma.MixedModelWarning)
        return ma.lmm(load(name), dv="rating", fixed=d.fixed, random=d.random, reml=fit == "reml")


@cache
def fit_clmm(name: str, option: str):
    d = design(name)
    return ma.clmm(load(name), dv="rating", fixed=d.fixed, random=d.random, **CLMM_OPTIONS[option])


def lmm_values(m, emm_specs) -> dict:
    """Our results under R's keys: (table, key, quantity) -> value."""
    out = {("fit", "", "logLik"): m.loglik, ("fit", "", "sigma"): m.sigma, ("fit", "", "singular"): float(m.singular)}
    for r in m.variance.itertuples():
        key = f"{r.group}|{'NA' if pd.isna(r.var1) else r.var1}|{'' if pd.isna(r.var2) else r.var2}"
        out["varcorr", key, "vcov"], out["varcorr", key, "sdcor"] = r.variance, r.sd_or_corr
    names = {"Estimate": "estimate", "Std. Error": "se", "df": "df", "t value": "t", "Pr(>|t|)": "p"}
    for _, r in m.fixed.iterrows():
        out.update({("fixef", r.term, q): r[c] for q, c in names.items()})
    names = {
        "Sum Sq": "sum_sq",
        "Mean Sq": "mean_sq",
        "NumDF": "num_df",
        "DenDF": "den_df",
        "F value": "F",
        "Pr(>F)": "p",
    }
    for _, r in m.anova.iterrows():
        out.update({("anova", r.effect, q): r[c] for q, c in names.items()})
    out.update(emm_values(m, emm_specs))
    return out


def emm_values(m, emm_specs) -> dict:
    """Our emmeans and pairwise contrasts (Tukey and Holm) of a fit, keyed as the reference CSVs key R's."""
    out = {}
    for spec in emm_specs:
        specs, by = spec_parts(spec)
        names = {"emmean": "emmean", "SE": "se", "df": "df", "lower.CL": "lower", "upper.CL": "upper"}
        for _, r in ma.emmeans(m, specs, by=by or None).iterrows():
            key = spec + "|" + ",".join(f"{f}={r[f]}" for f in specs + by)
            out.update({("emmeans", key, q): r[c] for q, c in names.items()})
        for adjust in ("tukey", "holm"):
            for _, r in ma.emm_contrasts(m, specs, by=by or None, adjust=adjust).iterrows():
                key = spec + "|" + ",".join(f"{f}={r[f]}" for f in by) + "|" + r.contrast
                if adjust == "tukey":
                    names = {"estimate": "estimate", "SE": "se", "df": "df", "t.ratio": "t"}
                    out.update({("contrast", key, q): r[c] for q, c in names.items()})
                out["contrast", key, f"p.{adjust}"] = r.p
    return out


def clmm_values(m, emm_specs) -> dict:
    out = {("fit", "", "logLik"): m.loglik}
    names = {"Estimate": "estimate", "Std. Error": "se", "z value": "z", "Pr(>|z|)": "p"}
    for _, r in m.thresholds.iterrows():
        out.update({("coef", r.threshold, q): r[c] for q, c in names.items()})
    for _, r in m.fixed.iterrows():
        out.update({("coef", r.term, q): r[c] for q, c in names.items()})
    for r in m.variance.itertuples():
        out["varcorr", r.group, "variance"], out["varcorr", r.group, "sd"] = r.variance, r.sd
    for r in m.lrt.itertuples():
        out.update({("lrt", r.effect, "logLik0"): r.loglik_reduced, ("lrt", r.effect, "chisq"): r.chisq})
        out.update({("lrt", r.effect, "df"): r.df, ("lrt", r.effect, "p"): r.p})
    for spec in emm_specs:
        specs, _ = spec_parts(spec)
        for _, r in m.probabilities.iterrows():
            key = spec + "|" + ",".join(f"{f}={r[f]}" for f in specs) + f",rating={r.rating}"
            out["prob", key, "prob"], out["prob", key, "SE"] = r.prob, r.se
    return out


def compare(ours: dict, ref: pd.DataFrame, tol: dict) -> list[str]:
    """Every reference value must be among ours and within its tolerance; the failures, described."""
    assert len(ref) > 0
    failures = []
    for row in ref.itertuples():
        key = (row.table, row.key, row.quantity)
        if key not in ours:
            failures.append(f"missing {key}")
            continue
        rel, abs_ = tol[row.table, row.quantity]
        want, got = float(row.value), float(ours[key])
        if not abs(got - want) <= rel * abs(want) + abs_:
            failures.append(f"{key}: ours {got!r}, R {want!r}")
    return failures


LMM_FITS = [
    (n, f)
    for n, f in REFERENCE[REFERENCE.table == "anova"][["design", "fit"]].drop_duplicates().itertuples(index=False)
]
CLMM_FITS = [
    (n, f) for n, f in REFERENCE[REFERENCE.table == "lrt"][["design", "fit"]].drop_duplicates().itertuples(index=False)
]


def test_reference_covers_the_designs():
    """At least 8 LMM designs (REML, most also ML) and CLMMs with one and two grouping factors are compared."""
    assert len({n for n, _ in LMM_FITS}) >= 8 and len(LMM_FITS) >= 15
    assert {"agq10", "laplace", "probit"} <= {f for _, f in CLMM_FITS}
    assert {design(n).random.count("|") for n, _ in CLMM_FITS} == {1, 2}
    assert (REFERENCE[(REFERENCE.quantity == "singular")].value.astype(float) == 1).any()


@pytest.mark.parametrize(("name", "fit"), LMM_FITS, ids=[f"{n}-{f}" for n, f in LMM_FITS])
def test_lmm_matches_r(name, fit):
    """logLik, variance components, fixed effects, type III F/df/p, emmeans and contrasts as lme4/lmerTest/emmeans."""
    m = fit_lmm(name, fit)
    ref = REFERENCE[(REFERENCE.design == name) & (REFERENCE.fit == fit)]
    ours = lmm_values(m, design(name).emmeans.split(";"))
    assert compare(ours, ref, LMM_TOL) == []
    r_loglik = float(ref[ref.quantity == "logLik"].value.iloc[0])
    assert m.loglik >= r_loglik - 1e-9  # at least as good an optimum as lme4's


@pytest.mark.parametrize(("name", "option"), CLMM_FITS, ids=[f"{n}-{f}" for n, f in CLMM_FITS])
def test_clmm_matches_r(name, option):
    """logLik, thresholds, fixed effects, variances, LR tests and cell probabilities as ordinal::clmm (+ emmeans)."""
    m = fit_clmm(name, option)
    ref = REFERENCE[(REFERENCE.design == name) & (REFERENCE.fit == option) & (REFERENCE.quantity != "max_grad")]
    ours = clmm_values(m, design(name).emmeans.split(";"))
    tol = CLMM_SSR_TOL if (option != "agq10" and design(name).random.count("|") == 1) else CLMM_TOL
    assert compare(ours, ref, tol) == []
    assert m.converged and m.warnings == ()


def test_designs_are_the_seeded_simulations():
    """The stored CSVs are exactly what make_designs.py writes from its seeds."""
    spec = importlib.util.spec_from_file_location("make_designs", DATA / "make_designs.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    files = module.all_files()
    assert set(files) == {p.name for p in DATA.glob("*.csv")} - {"reference.csv", "kr_reference.csv"}
    for name, text in files.items():
        assert (DATA / name).read_text(encoding="utf-8") == text, name


def r_ready(packages: tuple[str, ...] = ("lme4", "lmerTest", "emmeans", "ordinal")) -> str | None:
    """None where Rscript and these R packages are installed, else why a re-run of a reference script is skipped."""
    debian = " ".join(["r-base-core", *(f"r-cran-{p.lower()}" for p in packages)])
    if shutil.which("Rscript") is None:
        return f"Rscript not installed (Debian: {debian})"
    names = ",".join(f"'{p}'" for p in packages)
    probe = subprocess.run(
        ["Rscript", "-e", f"for (p in c({names})) library(p, character.only=TRUE)"], capture_output=True, text=True
    )
    if probe.returncode != 0:
        return (
            f"R packages {', '.join(packages)} are not all installed (Debian: {debian}): {probe.stderr.strip()[-200:]}"
        )
    return None


def assert_same_reference(stored: pd.DataFrame, written: Path) -> None:
    """The values a re-run reference script wrote are the stored ones: the same keys, values to 1e-6 relative
    (2e-3 for slopes_3level)."""
    fresh = pd.read_csv(written, keep_default_na=False, dtype={"value": str})
    keys = ["design", "fit", "table", "key", "quantity"]
    both = stored.merge(fresh, on=keys, how="outer", suffixes=("_stored", "_fresh"), indicator=True)
    assert (both["_merge"] == "both").all()
    a, b = both.value_stored.astype(float), both.value_fresh.astype(float)
    # lme4's BOBYQA (nloptr) does not stop at the same point on every run for the 6-parameter slope model
    # slopes_3level: its covariances vary by up to 1.5e-3 relative between runs, the rest by far less
    loose = both.design == "slopes_3level"
    close = np.where(
        loose,
        np.isclose(a, b, rtol=2e-3, atol=1e-4, equal_nan=True),
        np.isclose(a, b, rtol=1e-6, atol=1e-9, equal_nan=True),
    )
    assert close.all(), both[~close].head(10).to_string()


@pytest.mark.slow  # R refits every design
def test_reference_script_reproduces_the_stored_values(tmp_path):
    """Where R is installed, make_reference.R re-run on the stored designs gives the stored reference values."""
    reason = r_ready()
    if reason:
        pytest.skip(reason)
    run = subprocess.run(["Rscript", str(DATA / "make_reference.R"), str(tmp_path)], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr[-2000:]
    assert_same_reference(REFERENCE, tmp_path / "reference.csv")


# --- properties that need no R ---


def test_singular_fit_is_reported_as_lme4_does():
    d = design("singular")
    with pytest.warns(ma.MixedModelWarning, match="boundary \\(singular\\) fit"):
        m = ma.lmm(load("singular"), dv="rating", fixed=d.fixed, random=d.random)
    assert m.singular and SINGULAR_MESSAGE in m.warnings
    stim = m.variance[m.variance.group == "stimulus"]
    assert float(stim.variance.iloc[0]) == 0.0
    assert not fit_lmm("balanced", "reml").singular and fit_lmm("balanced", "reml").warnings == ()


def test_lmm_random_intercept_matches_statsmodels():
    """One grouping factor: REML and ML log-likelihood and fixed effects equal statsmodels MixedLM's."""
    smf = pytest.importorskip("statsmodels.formula.api")
    data = load("paper_nested")
    for reml in (True, False):
        ours = ma.lmm(data, dv="rating", fixed="group * method", random="(1 | participant)", reml=reml)
        sm = smf.mixedlm("rating ~ C(group, Sum) * C(method, Sum)", data, groups=data["participant"]).fit(reml=reml)
        assert ours.loglik == pytest.approx(sm.llf, abs=1e-6)
        assert np.allclose(ours.fixed.estimate, sm.fe_params.to_numpy(), atol=1e-6)
        assert ours.variance.variance.iloc[0] == pytest.approx(float(sm.cov_re.iloc[0, 0]), rel=1e-4)


def test_results_do_not_depend_on_row_order_or_level_labels():
    data = load("unbalanced")
    d = design("unbalanced")
    base = fit_lmm("unbalanced", "reml")
    shuffled = data.sample(frac=1.0, random_state=3).reset_index(drop=True)
    renamed = shuffled.assign(
        participant="id '; DROP " + shuffled.participant + " é", stimulus=shuffled.stimulus + " %41"
    )
    m = ma.lmm(renamed, dv="rating", fixed=d.fixed, random=d.random)
    assert m.loglik == pytest.approx(base.loglik, abs=1e-8)
    assert np.allclose(m.anova[["F", "den_df"]], base.anova[["F", "den_df"]], rtol=1e-6)


def test_emmeans_of_a_balanced_design_are_the_cell_means():
    """Balanced data, sum-to-zero contrasts: each EMM is the raw marginal mean; 2 means: Tukey p = t-test p."""
    data = load("balanced")
    m = fit_lmm("balanced", "reml")
    e = ma.emmeans(m, "cond")
    assert np.allclose(e.emmean, data.groupby("cond").rating.mean().to_numpy(), atol=1e-10)
    c = ma.emm_contrasts(m, "cond", adjust="tukey")
    assert c.contrast.tolist() == ["a - b"]
    assert c.p.iloc[0] == pytest.approx(c.p_unadjusted.iloc[0], rel=1e-6)
    assert c.p.iloc[0] == pytest.approx(float(m.anova.p.iloc[0]), rel=1e-6)  # the same 1-df test as the F test


def test_clmm_probabilities_sum_to_one_and_warn_on_separation():
    m = fit_clmm("clmm_two", "laplace")
    sums = m.probabilities.groupby(["group", "method"]).prob.sum()
    assert np.allclose(sums, 1.0)
    data = load("clmm_one")
    data.loc[data.cond == "b", "rating"] = 5  # every rating of one condition at the top: beta runs to infinity
    with pytest.warns(ma.MixedModelWarning):
        bad = ma.clmm(data, dv="rating", fixed="cond", random="(1 | participant)", lrt=False)
    assert bad.warnings and not bad.converged


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"dv": "nope", "fixed": "cond", "random": "(1|participant)"}, "expected columns"),
        ({"dv": "rating", "fixed": "cond", "random": "participant"}, "expected terms like"),
        ({"dv": "rating", "fixed": "cond", "random": "(1 | )"}, "grouping column"),
        ({"dv": "rating", "fixed": "cond +", "random": "(1|participant)"}, "empty term"),
        ({"dv": "rating", "fixed": "cond"}, "expected `random`"),
        ({"dv": "rating", "fixed": "participant", "random": "(1|stimulus)"}, None),
    ],
)
def test_lmm_bad_arguments_are_input_errors(kwargs, match):
    data = load("balanced")
    if match is None:  # a factor with one level per row group is fine; one with one level is not
        data = data.assign(participant="only")
        match = "at least 2 levels"
    with pytest.raises(InputError, match=match):
        ma.lmm(data, **kwargs)


def test_bad_data_are_input_errors():
    data = load("unbalanced")
    with pytest.raises(InputError, match="expected a pandas DataFrame"):
        ma.lmm(data.to_dict(), dv="rating", fixed="level", subject="participant")
    bad = data.astype({"rating": object})
    bad.loc[5, "rating"] = "high"
    with pytest.raises(InputError, match="row 6.*expected a number, found 'high'"):
        ma.lmm(bad, dv="rating", fixed="level", subject="participant")
    empty_cell = data[~((data.group == "g1") & (data.level == "z"))]
    with pytest.raises(InputError, match="empty cell.*group=g1, level=z"):
        ma.lmm(empty_cell, dv="rating", fixed="group * level", subject="participant", stimulus="stimulus")
    with pytest.raises(InputError, match="fewer levels"):
        ma.lmm(data.assign(row=range(len(data))), dv="rating", fixed="level", random="(1 | row)")
    m = fit_lmm("unbalanced", "reml")
    with pytest.raises(InputError, match="fixed factors"):
        ma.emmeans(m, "nope")
    with pytest.raises(InputError, match="adjust"):
        ma.emm_contrasts(m, "level", adjust="scheffe")


def test_clmm_bad_arguments_are_input_errors():
    data = load("clmm_two")
    with pytest.raises(InputError, match="random intercepts"):
        ma.clmm(data, dv="rating", fixed="method", random="(1 + method | participant)")
    with pytest.raises(InputError, match="one grouping factor"):
        ma.clmm(data, dv="rating", fixed="method", random="(1|participant) + (1|stimulus)", nagq=5)
    with pytest.raises(InputError, match="at least 3 ordered categories"):
        ma.clmm(data.assign(rating=data.rating > 3), dv="rating", fixed="method", random="(1|participant)")
    with pytest.raises(InputError, match="link"):
        ma.clmm(data, dv="rating", fixed="method", random="(1|participant)", link="cauchit")


def test_missing_values_are_dropped_and_counted():
    data = load("balanced")
    data.loc[[0, 7, 11], "rating"] = np.nan
    m = ma.lmm(data, dv="rating", fixed="cond", subject="participant", stimulus="stimulus")
    assert m.dropped_rows == 3 and m.n_obs == len(data) - 3
    assert "sum-to-zero" in m.contrasts and m.n_groups == {"participant": 20, "stimulus": 12}
