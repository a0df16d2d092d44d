"""Kenward-Roger df (morphlab.analysis.mixed.kenward_roger) against R lmerTest / pbkrtest / emmeans.

tests/data/mixed/kr_reference.csv holds, for every LMM design of designs.csv fitted by REML, lmerTest's
summary(m, ddf = "Kenward-Roger") and anova(m, type = 3, ddf = "Kenward-Roger"), pbkrtest's F scaling and unscaled
F of each type III hypothesis, and emmeans with lmer.df = "kenward-roger" (means, pairwise contrasts with Tukey and
Holm), 15 digits (make_kr_reference.R made it: R 4.2.2, lme4 1.1-31, lmerTest 3.1-3, emmeans 1.8.4-1,
pbkrtest 0.5.2).

Tolerances (|ours - R| <= rel * |R| + abs; KR_TOL): R's values are as exact as lme4's BOBYQA optimum (theta good to
about 1e-5 relative; ours, with the exact gradient, reaches a log-likelihood at least as high). The largest
deviations found are relative 3e-5 in F, the mean squares and the SEs, 3e-5 in the df, 3e-4 in p values (those of
small p), all from design slopes_3level (6 covariance parameters, where lme4 does not even stop at the same point
on every run) and random_slopes; the other designs agree to 1e-6 or better. The tolerances are those of
tests/test_mixed.py: below the precision R prints (4-5 significant digits; df with 3 decimals). pbkrtest's F
scaling is compared to 1e-6 absolute, numerator df exactly.

The properties below need no R: the cross-product algebra of kenward_roger.py equals pbkrtest's dense n x n
formulas; in balanced designs Kenward-Roger gives the exact F tests (between participants: the one-way ANOVA of the
participant means; within: least squares with participants as fixed blocks) with their df; F and df do not depend
on the rows chosen for a hypothesis; bad `ddf`/`df` values and ML fits are InputErrors.
"""

from __future__ import annotations

import subprocess
import warnings
from functools import cache
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats

import morphlab.analysis as ma
from morphlab.analysis.mixed import design as ds
from morphlab.analysis.mixed.satterthwaite import type3_contrasts
from morphlab.errors import InputError
from tests.test_mixed import LMM_TOL, assert_same_reference, emm_values, load, r_ready

DATA = Path(__file__).parent / "data" / "mixed"
DESIGNS = pd.read_csv(DATA / "designs.csv", keep_default_na=False).set_index("name")
REFERENCE = pd.read_csv(DATA / "kr_reference.csv", keep_default_na=False, dtype={"value": str})
KR_DESIGNS = list(dict.fromkeys(REFERENCE.design))

# (table, quantity) -> (rel, abs): test_mixed.py's for the tables both references have, and pbkrtest's own
KR_TOL = {k: v for k, v in LMM_TOL.items() if k[0] in ("fixef", "anova", "emmeans", "contrast")} | {
    ("kr", "F.scaling"): (0, 1e-6),
    ("kr", "FstatU"): (1e-4, 1e-8),
}


@cache
def fit_kr(name: str):
    d = DESIGNS.loc[name]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ma.MixedModelWarning)
        return ma.lmm(load(name), dv="rating", fixed=d.fixed, random=d.random, ddf="kenward-roger")


def kr_values(m, emm_specs) -> dict:
    """Our results under R's keys: (table, key, quantity) -> value."""
    out = {}
    names = {"Estimate": "estimate", "Std. Error": "se", "df": "df", "t value": "t", "Pr(>|t|)": "p"}
    for _, r in m.fixed.iterrows():
        out.update({("fixef", r.term, q): r[c] for q, c in names.items()})
    names = {"Sum Sq": "sum_sq", "Mean Sq": "mean_sq", "NumDF": "num_df", "DenDF": "den_df", "F value": "F"}
    for _, r in m.anova.iterrows():
        out.update({("anova", r.effect, q): r[c] for q, c in names.items()})
        out["anova", r.effect, "Pr(>F)"] = r.p
    kr = m.model.tests("kenward-roger")
    for label, L in type3_contrasts(m.model).items():
        test = kr.f_test(L, m.model.beta)
        out["kr", label, "F.scaling"], out["kr", label, "FstatU"] = test.F / test.wald, test.wald
    out.update(emm_values(m, emm_specs))
    return out


def deviations(ours: dict, ref: pd.DataFrame) -> pd.DataFrame:
    """Per reference value: ours, R's, |difference| and whether it is within KR_TOL (NaN where ours is missing)."""
    rows = []
    for row in ref.itertuples():
        key = (row.table, row.key, row.quantity)
        rel, abs_ = KR_TOL[row.table, row.quantity]
        want, got = float(row.value), float(ours.get(key, np.nan))
        rows.append((*key, got, want, abs(got - want), abs(got - want) <= rel * abs(want) + abs_))
    return pd.DataFrame(rows, columns=["table", "key", "quantity", "ours", "r", "diff", "ok"])


def test_reference_covers_the_designs():
    """Every LMM design of reference.csv (balanced, unbalanced, missing cells, singular, random slopes, the
    paper-like ones) has Kenward-Roger F tests, coefficients, means and contrasts, some with F scaled."""
    lmm = list(DESIGNS.index[DESIGNS.kind == "lmm"])
    assert KR_DESIGNS == lmm and len(lmm) >= 8
    for name in lmm:
        tables = set(REFERENCE[REFERENCE.design == name].table)
        assert tables == {"fixef", "anova", "kr", "emmeans", "contrast"}, name
    scaling = REFERENCE[REFERENCE.quantity == "F.scaling"].value.astype(float)
    assert (scaling < 1 - 1e-3).any() and (scaling == 1).any()


@pytest.mark.parametrize("name", KR_DESIGNS)
def test_kenward_roger_matches_r(name):
    """F, num/den df, p, mean squares, F scaling; KR SEs/df of coefficients, emmeans and contrasts as R's."""
    m = fit_kr(name)
    assert m.ddf == "kenward-roger"
    ref = REFERENCE[REFERENCE.design == name]
    dev = deviations(kr_values(m, DESIGNS.loc[name].emmeans.split(";")), ref)
    assert dev.ok.all(), dev[~dev.ok].to_string()


def test_emmeans_df_choice_is_independent_of_the_fit_method():
    """emmeans(df=) of a Satterthwaite fit gives the KR fit's numbers, and the reverse; default: the fit's ddf."""
    d = DESIGNS.loc["unbalanced"]
    satt = ma.lmm(load("unbalanced"), dv="rating", fixed=d.fixed, random=d.random)
    kr = fit_kr("unbalanced")
    a = ma.emmeans(satt, "level", by="group", df="kenward-roger")
    pd.testing.assert_frame_equal(a, ma.emmeans(kr, "level", by="group"), rtol=1e-9)
    b = ma.emm_contrasts(kr, "level", df="satterthwaite", adjust="holm")
    pd.testing.assert_frame_equal(b, ma.emm_contrasts(satt, "level", adjust="holm"), rtol=1e-9)
    assert not np.allclose(a.df, ma.emmeans(satt, "level", by="group").df, rtol=1e-3)
    # the fixed effects and anova of a Satterthwaite fit are lmerTest's default ones, unchanged by the option
    assert satt.ddf == "satterthwaite" and satt.anova.F.iloc[0] != kr.anova.F.iloc[0]


def test_cross_products_equal_pbkrtest_dense_formulas():
    """Phi_A and W from Z'Z, Z'X, X'X (Woodbury series) equal pbkrtest's vcovAdj computed with dense n x n
    matrices, on unbalanced random-slope data (4 variance and covariance parameters + residual)."""
    data = load("random_slopes")
    data = data[data.participant.isin(sorted(data.participant.unique())[:10])]
    data = data[np.random.default_rng(5).random(len(data)) > 0.3]  # unbalanced: Phi_A differs from Phi
    d = DESIGNS.loc["random_slopes"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ma.MixedModelWarning)
        m = ma.lmm(data, dv="rating", fixed=d.fixed, random=d.random, ddf="kenward-roger")
    fitted = m.model
    dev, re = fitted.deviance, fitted.deviance.re
    Z = re.Z
    n, q = Z.shape
    X, _, _ = ds.model_matrix(fitted.fixed_terms, True, ds.factor_levels(data.reset_index(drop=True), ["cond"]))
    assert np.allclose(X.T @ X, dev.XtX) and np.allclose(Z.T @ X, dev.ZtX)
    G = []
    for t in range(dev.ntheta):
        sel = re.index == t
        D = np.zeros((q, q))
        D[re.rows[sel], re.cols[sel]] = 1.0
        D[re.cols[sel], re.rows[sel]] = 1.0
        G.append(Z @ D @ Z.T)
    G.append(np.eye(n))
    lam = dev.lam(fitted.theta)
    Sigma = fitted.sigma**2 * (np.eye(n) + Z @ lam @ lam.T @ Z.T)
    Si = np.linalg.inv(Sigma)
    Phi = np.linalg.inv(X.T @ Si @ X)
    H = [g @ Si for g in G]
    O = [h @ X for h in H]
    k = len(G)
    P = [-o.T @ Si @ X for o in O]
    Q = [[O[i].T @ Si @ O[j] for j in range(k)] for i in range(k)]
    info = np.array(
        [
            [np.sum(H[i].T * H[j]) - 2 * np.sum(Phi * Q[i][j]) + np.sum((Phi @ P[i]) * (P[j] @ Phi)) for j in range(k)]
            for i in range(k)
        ]
    )
    W = 2 * np.linalg.inv(info)
    U = sum(W[i, j] * (Q[i][j] - P[i] @ Phi @ P[j]) for i in range(k) for j in range(k))
    kr = fitted.tests("kenward-roger")
    np.testing.assert_allclose(kr.vcov_unadjusted, Phi, rtol=1e-9)
    np.testing.assert_allclose(kr.W, W, rtol=1e-7, atol=1e-12 * np.abs(W).max())
    np.testing.assert_allclose(kr.vcov, Phi + 2 * Phi @ U @ Phi, rtol=1e-8)
    assert not np.allclose(kr.vcov, Phi, rtol=1e-6)  # the adjustment is not nothing here


def _ols_f(y, X_full, X_reduced):
    rss = [np.sum((y - X @ np.linalg.lstsq(X, y, rcond=None)[0]) ** 2) for X in (X_full, X_reduced)]
    r_full, r_red = np.linalg.matrix_rank(X_full), np.linalg.matrix_rank(X_reduced)
    df_res = len(y) - r_full
    return (rss[1] - rss[0]) / (r_full - r_red) / (rss[0] / df_res), r_full - r_red, df_res


def test_balanced_design_gives_the_exact_f_tests():
    """Balanced group x method data, (1 | participant): KR F and df are the exact ones, F unscaled. Between:
    one-way ANOVA of the participant means (scipy); within: least squares with participant blocks."""
    data = load("paper_nested")
    m = ma.lmm(data, dv="rating", fixed="group * method", random="(1 | participant)", ddf="kenward-roger")
    table = m.anova.set_index("effect")
    means = data.groupby(["participant", "group"]).rating.mean().reset_index()
    F, p = stats.f_oneway(*[g.rating for _, g in means.groupby("group")])
    assert table.loc["group", "F"] == pytest.approx(F, rel=1e-6)
    assert table.loc["group", "den_df"] == pytest.approx(len(means) - 2, rel=1e-6)
    assert table.loc["group", "p"] == pytest.approx(p, rel=1e-5)
    y = data.rating.to_numpy(float)
    block = pd.get_dummies(data.participant).to_numpy(float)
    method = pd.get_dummies(data.method, drop_first=True).to_numpy(float)
    g = (data.group == data.group.iloc[0]).to_numpy(float)[:, None] * 2 - 1
    for effect, full, reduced in [
        ("method", [block, method, g * method], [block, g * method]),
        ("group:method", [block, method, g * method], [block, method]),
    ]:
        F, df1, df2 = _ols_f(y, np.hstack(full), np.hstack(reduced))
        assert table.loc[effect, "F"] == pytest.approx(F, rel=1e-6)
        assert (table.loc[effect, "num_df"], table.loc[effect, "den_df"]) == pytest.approx((df1, df2), rel=1e-6)
    kr = m.model.tests("kenward-roger")
    for L in type3_contrasts(m.model).values():
        test = kr.f_test(L, m.model.beta)
        assert test.F == pytest.approx(test.wald, rel=1e-9)  # lambda = 1


def test_f_and_df_do_not_depend_on_the_rows_of_the_hypothesis():
    """KR's F and df of L beta = 0 equal those of T L beta = 0 for any invertible T (unlike Satterthwaite's df)."""
    m = fit_kr("unbalanced")
    kr = m.model.tests("kenward-roger")
    L = type3_contrasts(m.model)["group:level"]
    T = np.array([[2.0, -1.0], [0.5, 3.0]])
    a, b = kr.f_test(L, m.model.beta), kr.f_test(T @ L, m.model.beta)
    assert a.num_df == b.num_df == 2
    assert np.allclose([a.F, a.den_df, a.wald], [b.F, b.den_df, b.wald], rtol=1e-10)
    # a one-row hypothesis: the F test is the squared t test of the contrast with the same df, F unscaled by 1 - A2
    one = L[:1]
    t = kr.f_test(one, m.model.beta)
    assert t.den_df == pytest.approx(float(kr.df(one)[0]), rel=1e-12)
    assert t.wald == pytest.approx(float(one[0] @ m.model.beta) ** 2 / float(one[0] @ kr.vcov @ one[0]), rel=1e-12)


def test_singular_information_uses_a_generalised_inverse():
    """A random term given twice makes the information of the variance parameters singular: pbkrtest then uses a
    generalised inverse, which gives the same adjusted covariance, F and df as the term given once."""
    data = load("unbalanced")
    one = fit_kr("unbalanced")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ma.MixedModelWarning)
        twice = ma.lmm(
            data,
            dv="rating",
            fixed="group * level",
            random="(1 | participant) + (1 | participant) + (1 | stimulus)",
            ddf="kenward-roger",
        )
    W = twice.model.tests("kenward-roger").W
    assert np.linalg.matrix_rank(W, tol=1e-8 * np.abs(W).max()) == W.shape[0] - 1
    np.testing.assert_allclose(twice.anova[["F", "den_df", "p"]], one.anova[["F", "den_df", "p"]], rtol=1e-6)
    np.testing.assert_allclose(twice.fixed[["se", "df"]], one.fixed[["se", "df"]], rtol=1e-6)


@pytest.mark.parametrize("bad", ["kr", "Satterthwait", "", None, 3, "lme4"])
def test_unknown_ddf_is_an_input_error(bad):
    data = load("singular")
    with pytest.raises(InputError, match=r"lmm, ddf: expected one of 'satterthwaite', 'kenward-roger', found"):
        ma.lmm(data, dv="rating", fixed="cond", random="(1 | participant)", ddf=bad)
    m = ma.lmm(data, dv="rating", fixed="cond", random="(1 | participant)")
    if bad is None:  # emmeans' df=None is its default: the fit's ddf
        assert ma.emmeans(m, "cond", df=None).equals(ma.emmeans(m, "cond", df="satterthwaite"))
        return
    with pytest.raises(InputError, match=r"emmeans, df: expected one of 'satterthwaite', 'kenward-roger'"):
        ma.emmeans(m, "cond", df=bad)
    with pytest.raises(InputError, match=r"emmeans, df: expected one of"):
        ma.emm_contrasts(m, "cond", df=bad)


def test_kenward_roger_refuses_ml_fits():
    data = load("singular")
    with pytest.raises(InputError, match=r"lmm, ddf: Kenward-Roger's method is only available for REML fits"):
        ma.lmm(data, dv="rating", fixed="cond", random="(1 | participant)", reml=False, ddf="kenward-roger")
    ml = ma.lmm(data, dv="rating", fixed="cond", random="(1 | participant)", reml=False)
    with pytest.raises(InputError, match=r"emmeans, df: Kenward-Roger's method is only available for REML"):
        ma.emmeans(ml, "cond", df="kenward-roger")
    assert ma.emmeans(ml, "cond").df.notna().all()  # Satterthwaite still works for ML
    # lmerTest's spelling is accepted
    assert ma.lmm(data, dv="rating", fixed="cond", random="(1 | participant)", ddf="Kenward-Roger").ddf == (
        "kenward-roger"
    )


@pytest.mark.slow
def test_reference_script_reproduces_the_stored_values(tmp_path):
    """Where R and pbkrtest are installed, make_kr_reference.R re-run gives the stored values (minutes: pbkrtest
    inverts the n x n covariance for every test)."""
    reason = r_ready(("lme4", "lmerTest", "emmeans", "pbkrtest"))
    if reason:
        pytest.skip(reason)
    run = subprocess.run(["Rscript", str(DATA / "make_kr_reference.R"), str(tmp_path)], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr[-2000:]
    assert_same_reference(REFERENCE, tmp_path / "kr_reference.csv")
