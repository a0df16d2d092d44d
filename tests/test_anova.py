"""ANOVA engine against pingouin 0.7, statsmodels, scipy, least-squares fits of the long data, and
published afex/car, JASP and textbook outputs."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pingouin as pg
import pytest
import statsmodels.formula.api as smf
from scipy import stats
from statsmodels.stats.anova import AnovaRM, anova_lm

from morphlab.analysis.engine import COLUMNS, anova, anova_batch, format_effect, format_p
from morphlab.analysis.posthoc import adjust_p
from morphlab.errors import InputError
from tests.stats_data import REFS, check_printed, factorial_data, mixed_data, obk_long, read_ref, stratum_anova

# --- agreement with pingouin 0.7 on random data ---------------------------------------------


@pytest.mark.parametrize("sizes,k", [([8, 8], 4), ([8, 11], 5), ([5, 7, 9], 3), ([3, 6, 4, 8], 4)])
def test_mixed_one_within_one_between_matches_pingouin(sizes, k):
    data = mixed_data(sizes, k, seed=sum(sizes) + k)
    ref = (
        pg.mixed_anova(data, dv="y", within="w", between="g", subject="s", effsize="ng2", correction=True)
        .set_index("Source")
        .rename(index={"Interaction": "g:w"})
    )
    ref_np2 = pg.mixed_anova(data, dv="y", within="w", between="g", subject="s")["np2"].to_numpy()
    balanced = len(set(sizes)) == 1
    for ss_type in (2, 3):
        ours = anova(data, dv="y", subject="s", within=["w"], between=["g"], ss_type=ss_type).table.set_index("effect")
        # pingouin's within main effect uses weighted marginal means: that is type II, and equals
        # type III only with equal group sizes (type III is checked against afex below).
        effects = ["g", "w", "g:w"] if ss_type == 2 or balanced else ["g", "g:w"]
        o, r = ours.loc[effects], ref.loc[effects]
        np.testing.assert_allclose(o["SS"], r["SS"], rtol=1e-10)
        np.testing.assert_allclose(o["F"], r["F"], rtol=1e-10)
        np.testing.assert_allclose(o["p"], r["p_unc"], rtol=1e-8, atol=1e-14)
        np.testing.assert_allclose(o["eta2_g"], r["ng2"], rtol=1e-10)
        np.testing.assert_allclose(ours.loc[["g", "w", "g:w"], "eta2_p"].iloc[[0, 2]], ref_np2[[0, 2]], rtol=1e-10)
        within = ["w", "g:w"] if "w" in effects else ["g:w"]
        np.testing.assert_allclose(ours.loc[within, "eps_GG"], ref.loc[within, "eps"], rtol=1e-10)
        np.testing.assert_allclose(ours.loc[within, "p_GG"], ref.loc[within, "p_GG_corr"], rtol=1e-8)
        np.testing.assert_allclose(ours.loc["w", "mauchly_W"], ref.loc["w", "W_spher"], rtol=1e-10)
        np.testing.assert_allclose(ours.loc["w", "mauchly_p"], ref.loc["w", "p_spher"], rtol=1e-8)
    if not balanced:
        type2 = anova(data, dv="y", subject="s", within=["w"], between=["g"], ss_type=2).table.set_index("effect")
        type3 = anova(data, dv="y", subject="s", within=["w"], between=["g"], ss_type=3).table.set_index("effect")
        assert abs(type2.loc["w", "F"] - type3.loc["w", "F"]) > 1e-3


def test_two_level_within_factor_has_no_sphericity_correction():
    data = mixed_data([2, 9, 5], 2, seed=16)  # three unequal groups, one of two subjects
    ref = pg.mixed_anova(data, dv="y", within="w", between="g", subject="s").set_index("Source")
    ours = anova(data, dv="y", subject="s", within=["w"], between=["g"], ss_type=2).table.set_index("effect")
    np.testing.assert_allclose(ours.loc[["g", "w", "g:w"], "F"], ref["F"], rtol=1e-10)
    within = ours.loc[["w", "g:w"]]
    assert (within["eps_GG"] == 1).all() and (within["eps_HF"] == 1).all()
    assert within["mauchly_W"].isna().all() and within["mauchly_p"].isna().all()
    np.testing.assert_array_equal(within["p_GG"], within["p"])


@pytest.mark.parametrize("levels", [(3, 4), (3, 3)])
def test_repeated_measures_one_and_two_within_match_pingouin(levels):
    data = mixed_data([12], levels[0], seed=5, n_within2=levels[1])
    ref2 = (
        pg.rm_anova(data, dv="y", within=["w", "v"], subject="s", correction=True, effsize="ng2")
        .set_index("Source")
        .rename(index={"w * v": "w:v"})
    )
    ours2 = anova(data, dv="y", subject="s", within=["w", "v"]).table.set_index("effect").loc[ref2.index]
    for col, rcol in [
        ("SS", "SS"),
        ("F", "F"),
        ("p", "p_unc"),
        ("eta2_g", "ng2"),
        ("eps_GG", "eps"),
        ("p_GG", "p_GG_corr"),
        ("mauchly_W", "W_spher"),
        ("mauchly_p", "p_spher"),
    ]:
        np.testing.assert_allclose(ours2[col], ref2[rcol], rtol=1e-8, err_msg=col)
    one = data.groupby(["s", "v"], as_index=False)["y"].mean()
    ref1 = pg.rm_anova(one, dv="y", within="v", subject="s", correction=True, effsize="ng2", detailed=True).iloc[0]
    ours1 = anova(one, dv="y", subject="s", within=["v"]).table.iloc[0]
    for col, rcol in [
        ("SS", "SS"),
        ("F", "F"),
        ("p", "p_unc"),
        ("eta2_g", "ng2"),
        ("eps_GG", "eps"),
        ("p_GG", "p_GG_corr"),
        ("mauchly_W", "W_spher"),
        ("mauchly_p", "p_spher"),
    ]:
        np.testing.assert_allclose(ours1[col], ref1[rcol], rtol=1e-8, err_msg=col)
    # Huynh-Feldt for one group (Lecoutre's form reduces to the original): pingouin.epsilon
    hf = pg.epsilon(one, dv="y", within="v", subject="s", correction="hf")
    np.testing.assert_allclose(ours1["eps_HF"], min(hf, 1.0), rtol=1e-10)


def test_two_within_matches_statsmodels_anovarm():
    data = mixed_data([9], 3, seed=11, n_within2=2)
    ref = AnovaRM(data, "y", "s", within=["w", "v"]).fit().anova_table
    ours = anova(data, dv="y", subject="s", within=["w", "v"]).table.set_index("effect").loc[["w", "v", "w:v"]]
    np.testing.assert_allclose(ours["F"], ref["F Value"], rtol=1e-10)
    np.testing.assert_allclose(ours["df2"], ref["Den DF"])
    np.testing.assert_allclose(ours["p"], ref["Pr > F"], rtol=1e-8)


@pytest.mark.parametrize("sizes", [[4, 1, 6], [[2, 5], [4, 1], [3, 6]], [[3, 3], [3, 3], [3, 3]]])
def test_between_only_matches_statsmodels_ols(sizes):
    # one or two between factors, unequal cells (one with a single subject): OLS with sum-to-zero contrasts
    data, between, _ = factorial_data(sizes, (), seed=3)
    formula = "y ~ " + " * ".join(f"C({f}, Sum)" for f in between)
    names = {f"C({f}, Sum)": f for f in between} | {"C(a, Sum):C(b, Sum)": "a:b"}
    for ss_type in (2, 3):
        ref = anova_lm(smf.ols(formula, data).fit(), typ=ss_type).rename(index=names)
        ref = ref.drop(index=[i for i in ("Intercept", "Residual") if i in ref.index])
        ours = (
            anova(data, dv="y", subject="s", between=between, ss_type=ss_type).table.set_index("effect").loc[ref.index]
        )
        np.testing.assert_allclose(ours["SS"], ref["sum_sq"], rtol=1e-10)
        np.testing.assert_allclose(ours["F"], ref["F"], rtol=1e-10)
        np.testing.assert_allclose(ours["p"], ref["PR(>F)"], rtol=1e-8)


@pytest.mark.parametrize(
    "sizes,within",
    [
        ([[3, 3], [3, 3], [3, 3]], (4,)),  # 1 within x 2 between, balanced
        ([[2, 5], [4, 1], [3, 6]], (4,)),  # 1 within x 2 between, unbalanced, a one-subject cell
        ([4, 4, 4], (3, 2)),  # 2 within x 1 between, balanced
        ([2, 5, 7], (3, 4)),  # 2 within x 1 between, unbalanced
    ],
)
def test_matches_least_squares_fits_of_the_long_data(sizes, within):
    data, between, within = factorial_data(sizes, within, seed=sum(np.ravel(sizes)))
    for ss_type in (2, 3):
        ref = stratum_anova(data, "y", "s", within, between, ss_type).astype(float)
        ours = anova(data, dv="y", subject="s", within=within, between=between, ss_type=ss_type).table.set_index(
            "effect"
        )
        assert sorted(ours.index) == sorted(ref.index)
        for col in ref.columns:
            np.testing.assert_allclose(ours.loc[ref.index, col], ref[col], rtol=1e-9, err_msg=f"{col}, type {ss_type}")


def test_between_only_matches_scipy_one_way():
    data = mixed_data([4, 6, 5], 2, seed=3)
    ours = anova(data, dv="y", subject="s", between=["g"], aggregate=True).table.iloc[0]
    means = data.groupby(["g", "s"])["y"].mean()
    ref = stats.f_oneway(*[means[g].to_numpy() for g in ["g0", "g1", "g2"]])
    np.testing.assert_allclose([ours["F"], ours["p"]], [ref.statistic, ref.pvalue], rtol=1e-10)
    assert np.isnan(ours["eps_GG"]) and np.isnan(ours["mauchly_W"])


# --- published references (O'Brien & Kaiser data; see tests/data/anova_refs/README.md) ------


@pytest.fixture(scope="module")
def obk():
    return obk_long()


def obk_table(obk, within, between, ss_type=3, observed=(), aggregate=False):
    return anova(
        obk,
        dv="value",
        subject="id",
        within=within,
        between=between,
        ss_type=ss_type,
        observed=observed,
        aggregate=aggregate,
    ).table.set_index("effect")


def test_afex_type3_full_design(obk):
    ours = obk_table(obk, ["phase", "hour"], ["treatment", "gender"], observed=["gender"])
    ref = read_ref("obk_afex_full_type3.csv")
    assert list(ours.index) == list(ref.index)
    ours = ours.assign(MSE_unc=ours["SS_error"] / ours["df2"])
    for col, ocol in [("df1", "df1"), ("df2", "df2"), ("MSE", "MSE_unc"), ("F", "F"), ("eta2_g", "eta2_g"), ("p", "p")]:
        check_printed(ours[ocol], ref[col], col)


def test_afex_type3_greenhouse_geisser_and_pes(obk):
    ours = obk_table(obk, ["phase", "hour"], ["treatment", "gender"], observed=["gender"])
    gg = ours["eps_GG"].fillna(1.0)
    corrected = ours.assign(
        df1=ours["df1"] * gg,
        df2=ours["df2"] * gg,
        p=ours["p_GG"].fillna(ours["p"]),
        MSE=ours["SS_error"] / (ours["df2"] * gg),
    )
    ref = read_ref("obk_afex_full_type3_gg.csv")
    for col in ["df1", "df2", "MSE", "F", "eta2_g", "p"]:
        check_printed(corrected[col], ref[col], col, tol=5e-7)
    within = ours["eps_GG"].notna()
    np.testing.assert_allclose(ours.loc[within, "df1_GG"], corrected.loc[within, "df1"])
    pes = read_ref("obk_afex_full_type3_pes.csv")
    for col in ["MSE", "F", "eta2_p", "p"]:
        check_printed(ours[col], pes[col], col, tol=5e-7)


def test_car_type2_with_sphericity(obk):
    ours = obk_table(obk, ["phase", "hour"], ["treatment", "gender"], ss_type=2)
    ref = read_ref("obk_car_type2.csv")
    assert list(ours.index) == list(ref.index)
    for col in ["SS", "df1", "SS_error", "df2", "F", "p", "mauchly_W", "mauchly_p", "eps_GG", "p_GG", "eps_HF", "p_HF"]:
        check_printed(ours[col], ref[col], col)
    # type II differs from type III in this unbalanced design (car's table is not afex's)
    type3 = obk_table(obk, ["phase", "hour"], ["treatment", "gender"])
    assert abs(type3.loc["treatment", "F"] - ours.loc["treatment", "F"]) > 0.5


def test_afex_one_between_two_within(obk):
    ours = obk_table(obk, ["phase", "hour"], ["treatment"])
    ref = read_ref("obk_afex_treatment_x_phase_hour.csv")
    assert list(ours.index) == list(ref.index)
    gg = ours["eps_GG"].fillna(1.0)
    p_gg = ours["p_GG"].fillna(ours["p"])
    corrected = ours.assign(
        df1=ours["df1"] * gg,
        df2=ours["df2"] * gg,
        p_holm=adjust_p(p_gg, "holm"),
        MSE=ours["SS_error"] / (ours["df2"] * gg),
    )
    for col in ["df1", "df2", "MSE", "F", "eta2_g", "p_holm"]:
        check_printed(corrected[col], ref[col], col, tol=5e-7)


@pytest.mark.parametrize(
    "name,within,between,observed",
    [
        ("obk_afex_treatment_gender_x_hour.csv", ["hour"], ["treatment", "gender"], ["gender"]),
        ("obk_afex_phase_hour.csv", ["phase", "hour"], [], []),
        ("obk_afex_treatment_gender.csv", [], ["treatment", "gender"], ["gender"]),
    ],
)
def test_afex_other_designs(obk, name, within, between, observed):
    ours = obk_table(obk, within, between, observed=observed, aggregate=True)
    ref = read_ref(name)
    assert list(ours.index) == list(ref.index)
    gg = ours["eps_GG"].fillna(1.0)
    corrected = ours.assign(
        df1=ours["df1"] * gg,
        df2=ours["df2"] * gg,
        p=ours["p_GG"].fillna(ours["p"]),
        MSE=ours["SS_error"] / (ours["df2"] * gg),
    )
    for col in ["df1", "df2", "MSE", "F", "eta2_g", "p"]:
        check_printed(corrected[col], ref[col], col, tol=5e-7)


def test_maxwell_delaney_two_within_table_12_6():
    wide = pd.read_csv(REFS / "maxwell_delaney_reacttime.csv", comment="#")
    long = wide.melt(id_vars="rownames", var_name="cell", value_name="rt")
    long["angle"] = long["cell"].str.extract(r"deg(\d)", expand=False).astype(int)
    long["noise"] = long["cell"].str[-2:]
    ours = anova(long, dv="rt", subject="rownames", within=["angle", "noise"]).table.set_index("effect")
    ref = read_ref("maxwell_delaney_table12_6.csv")
    assert list(ours.index) == list(ref.index)
    for col in ref.columns:
        check_printed(ours[col], ref[col], col)


@pytest.mark.parametrize("name", ["jasp_ranova.csv", "jasp_friedman.csv"])
def test_jasp_verified_one_way_repeated_measures(name):
    wide = pd.read_csv(REFS / name, comment="#").reset_index()  # one row per subject
    long = wide.melt(id_vars="index", value_vars=[c for c in wide.columns if c not in ("index", "Groups")])
    ours = anova(long, dv="value", subject="index", within=["variable"]).table.iloc[0]
    check_printed(ours, read_ref("jasp_rm_oneway.csv", index="data").loc[name], name)


# --- edge cases ------------------------------------------------------------------------------


def test_zero_error_gives_infinite_or_undefined_f_with_a_note():
    data = mixed_data([4, 5], 3, seed=1)
    constant = anova(data.assign(y=3.0), dv="y", subject="s", within=["w"], between=["g"])
    assert constant.table[["F", "p", "eps_GG", "eps_HF", "mauchly_W"]].isna().all().all()
    assert (constant.table["SS"] == 0).all() and (constant.table["SS_error"] == 0).all()
    assert "error SS is 0 for g, w, g:w" in constant.notes[0]
    # subject offset + a within effect, no noise: the within effect is exact, the interaction absent
    exact = data.assign(y=data["s"].str[1:].astype(float) + 0.1 * data["w"].str[1:].astype(float))
    res = anova(exact, dv="y", subject="s", within=["w"], between=["g"])
    table = res.table.set_index("effect")
    assert table.loc["w", "F"] == np.inf and table.loc["w", "p"] == 0 and np.isnan(table.loc["g:w", "F"])
    assert np.isfinite(table.loc["g", "F"]) and np.isnan(table.loc["w", "eps_GG"])
    assert res.notes and "w, g:w" in res.notes[0]
    assert format_effect(table.loc["w"]) == "F(2, 14) = ∞ (error SS is 0), p < .001, η²p = 1.00"
    assert format_effect(table.loc["g:w"], correction="GG").startswith("F(2, 14) undefined")
    assert anova(data, dv="y", subject="s", within=["w"], between=["g"]).notes == ()


def test_numeric_subject_ids_and_levels_are_ordered_numerically():
    data = mixed_data([5, 6], 3, seed=12)
    numeric = data.assign(
        s=data["s"].str[1:].astype(int),
        g=data["g"].str[1:].astype(int) + 1,
        w=data["w"].map({"w0": 2, "w1": 10, "w2": 1}),
    )
    res = anova(numeric, dv="y", subject="s", within=["w"], between=["g"])
    pd.testing.assert_frame_equal(res.table, anova(data, dv="y", subject="s", within=["w"], between=["g"]).table)
    assert "between g (2) [n: 1 5, 2 6]" in res.design
    gap = numeric[~((numeric["s"] == 3) & (numeric["w"] == 10))]
    assert anova(gap, dv="y", subject="s", within=["w"], between=["g"]).dropped_subjects == (3,)


# --- invariants and the batch form ---------------------------------------------------------


def test_batch_is_the_single_call_per_dataset():
    sizes, k = [8, 11], 5
    datasets = [mixed_data(sizes, k, seed=s) for s in range(4)]
    values = np.stack([d.pivot(index="s", columns="w", values="y").to_numpy() for d in datasets])
    groups = np.repeat([0, 1], sizes)
    out = anova_batch(values, groups, (k,), between_names=["g"], within_names=["w"])
    assert out["effects"] == ("g", "w", "g:w")
    for i, data in enumerate(datasets):
        table = anova(data, dv="y", subject="s", within=["w"], between=["g"]).table
        for col in COLUMNS[1:]:
            np.testing.assert_allclose(
                np.broadcast_to(out[col], out["F"].shape)[i], table[col], rtol=1e-12, err_msg=col
            )


def test_batch_two_between_factors_combined_codes(obk):
    wide = pd.read_csv(REFS / "obrien_kaiser.csv", comment="#")
    treatment = wide["treatment"].map({"A": 0, "B": 1, "control": 2}).to_numpy()
    gender = wide["gender"].map({"F": 0, "M": 1}).to_numpy()
    # columns pre/post/fup.1-5 -> C order of (phase sorted: fup, post, pre) x hour
    values = wide[[f"{p}.{h}" for p in ["fup", "post", "pre"] for h in range(1, 6)]].to_numpy()
    out = anova_batch(
        values[None],
        treatment * 2 + gender,
        (3, 5),
        between_levels=(3, 2),
        within_names=["phase", "hour"],
        between_names=["treatment", "gender"],
    )
    table = obk_table(obk, ["phase", "hour"], ["treatment", "gender"])
    np.testing.assert_allclose(out["F"][0], table["F"], rtol=1e-12)


def test_invariant_to_row_order_level_names_and_scale():
    data = mixed_data([6, 9], 4, seed=7)
    base = anova(data, dv="y", subject="s", within=["w"], between=["g"]).table
    shuffled = data.sample(frac=1.0, random_state=1).assign(
        w=lambda d: d["w"].map({"w0": "z", "w1": "b", "w2": "a", "w3": "m"}), y=lambda d: 3 * d["y"] + 5
    )
    other = anova(shuffled, dv="y", subject="s", within=["w"], between=["g"]).table
    np.testing.assert_allclose(other["SS"], 9 * base["SS"], rtol=1e-10)
    for col in ["F", "p", "eta2_p", "eta2_g", "eps_GG", "eps_HF", "mauchly_W", "mauchly_p"]:
        np.testing.assert_allclose(other[col], base[col], rtol=1e-9, err_msg=col)


def test_paper_degrees_of_freedom():
    data = mixed_data([8, 11], 5, seed=1)
    mixed = anova(data, dv="y", subject="s", within=["w"], between=["g"]).table.set_index("effect")
    assert (mixed.loc["w", "df1"], mixed.loc["w", "df2"]) == (4, 68)
    within = anova(data, dv="y", subject="s", within=["w"]).table.iloc[0]
    assert (within["df1"], within["df2"]) == (4, 72)
    two = data[data["w"].isin(["w0", "w1"])]
    assert tuple(anova(two, dv="y", subject="s", within=["w"]).table.iloc[0][["df1", "df2"]]) == (1, 18)


# --- bad input -----------------------------------------------------------------------------


def test_incomplete_subject_is_dropped_and_reported():
    data = mixed_data([6, 7], 3, seed=2)
    gap = data.drop(index=data.index[(data["s"] == "s03") & (data["w"] == "w1")])
    gap.loc[(gap["s"] == "s08") & (gap["w"] == "w2"), "y"] = np.nan
    res = anova(gap, dv="y", subject="s", within=["w"], between=["g"])
    assert res.dropped_subjects == ("s03", "s08") and res.n_subjects == 11
    assert "s03" in res.design and "s08" in res.design
    ref = anova(data[~data["s"].isin(["s03", "s08"])], dv="y", subject="s", within=["w"], between=["g"])
    pd.testing.assert_frame_equal(res.table, ref.table)
    even = data["s"].str[-1].astype(int) % 2 == 0
    everyone_incomplete = data[~((even & (data["w"] == "w0")) | (~even & (data["w"] == "w1")))]
    with pytest.raises(InputError, match="no subject has data in every within cell"):
        anova(everyone_incomplete, dv="y", subject="s", within=["w"], between=["g"])


@pytest.mark.parametrize(
    "change,match",
    [
        (lambda d: d.assign(g="g0"), "needs at least two levels, found only 'g0'"),
        (
            lambda d: d.assign(y=d["y"].astype(object).where(d.index != 5, "five")),
            "row 5, column 'y': expected a number, found 'five'",
        ),
        (lambda d: d.drop(columns="g"), "column 'g': not in the data"),
        (
            lambda d: d.assign(g=np.where(d.index == 0, "g1", d["g"])),
            "subject 's00': in two levels of between factor 'g'",
        ),
        (lambda d: pd.concat([d, d.iloc[[0]]]), "subject 's00', cell w='w0': 2 rows for one subject and cell"),
        (lambda d: d[d["w"] == "w0"], "column 'w': a factor needs at least two levels, found only 'w0'"),
    ],
)
def test_bad_input_gives_clear_error(change, match):
    data = mixed_data([6, 5], 3, seed=4)
    with pytest.raises(InputError, match=match):
        anova(change(data), dv="y", subject="s", within=["w"], between=["g"], source="ratings.csv")


def test_error_messages_name_the_source_and_aggregate_averages():
    data = mixed_data([5, 5], 3, seed=6)
    with pytest.raises(InputError, match=r"^ratings.csv, column 'rating': not in the data"):
        anova(data, dv="rating", subject="s", within=["w"], source="ratings.csv")
    doubled = pd.concat([data, data.assign(y=data["y"] + 2.0)])
    res = anova(doubled, dv="y", subject="s", within=["w"], between=["g"], aggregate=True)
    ref = anova(data.assign(y=data["y"] + 1.0), dv="y", subject="s", within=["w"], between=["g"])
    pd.testing.assert_frame_equal(res.table, ref.table)


def test_empty_between_combination_is_an_error(obk):
    no_female_a = obk[~((obk["treatment"] == "A") & (obk["gender"] == "F"))]
    with pytest.raises(InputError, match="no complete subject in treatment='A', gender='F'"):
        anova(no_female_a, dv="value", subject="id", within=["phase"], between=["treatment", "gender"], aggregate=True)


def test_error_after_deletion_leaves_a_between_factor_with_one_level():
    data = mixed_data([3, 4], 3, seed=8)
    gap = data[~((data["g"] == "g0") & (data["w"] == "w2"))]
    with pytest.raises(InputError, match="fewer than two levels left after dropping"):
        anova(gap, dv="y", subject="s", within=["w"], between=["g"])


# --- APA text ------------------------------------------------------------------------------


def test_format_effect_and_p():
    row = pd.Series(dict(df1=4.0, df2=68.0, F=2.3049, p=0.0671, eta2_p=0.1192, eta2_g=0.05, eps_GG=0.7, p_GG=0.091))
    assert format_effect(row) == "F(4, 68) = 2.30, p = .07, η²p = .12"
    assert format_effect(row, es="eta2_g", correction="GG") == "F(2.80, 47.60) = 2.30, p = .09, η²G = .05"
    assert [format_p(p) for p in (0.0004, 0.0049, 0.047, 0.052, 0.2349, 1.0)] == [
        "p < .001",
        "p = .005",
        "p = .047",
        "p = .052",
        "p = .23",
        "p = 1.00",
    ]
