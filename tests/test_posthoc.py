"""Pairwise tests against pingouin 0.7 and statsmodels; simple effects against sub-ANOVAs."""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
import pingouin as pg
import pytest
from statsmodels.stats.multitest import multipletests

from morphlab.analysis.engine import anova
from morphlab.analysis.posthoc import adjust_p, pairwise_tests, simple_effects
from morphlab.errors import InputError
from tests.stats_data import mixed_data


def compare(ours: pd.DataFrame, ref: pd.DataFrame):
    assert list(ours["A"]) == list(ref["A"]) and list(ours["B"]) == list(ref["B"])
    for col, rcol in [("T", "T"), ("dof", "dof"), ("p_unc", "p_unc"), ("cohen_d", "cohen")]:
        np.testing.assert_allclose(ours[col], ref[rcol], rtol=1e-9, err_msg=col)
    corrected = ref["p_corr"].notna().to_numpy()  # pingouin leaves one-test families uncorrected
    np.testing.assert_allclose(ours["p_corr"][corrected], ref["p_corr"][corrected], rtol=1e-9)


@pytest.mark.parametrize("welch", [True, False])
@pytest.mark.parametrize("padjust", ["holm", "bonf"])
@pytest.mark.parametrize("within_first", [True, False])
def test_mixed_pairwise_matches_pingouin(welch, padjust, within_first):
    data = mixed_data([8, 11], 4, seed=3)
    ours = pairwise_tests(
        data, dv="y", subject="s", within="w", between="g", padjust=padjust, welch=welch, within_first=within_first
    )
    ref = pg.pairwise_tests(
        data,
        dv="y",
        within="w",
        between="g",
        subject="s",
        padjust=padjust,
        effsize="cohen",
        correction=welch,
        within_first=within_first,
    )
    assert list(ours["contrast"]) == list(ref["Contrast"])
    compare(ours, ref)
    assert set(ours["test"]) == {"paired", "welch" if welch else "pooled"}


def test_single_factor_pairwise_matches_pingouin():
    data = mixed_data([5, 7, 6], 3, seed=9)
    compare(
        pairwise_tests(data, dv="y", subject="s", within="w"),
        pg.pairwise_tests(data, dv="y", within="w", subject="s", padjust="holm", effsize="cohen"),
    )
    means = data.groupby(["s", "g"], as_index=False)["y"].mean()
    compare(
        pairwise_tests(data, dv="y", subject="s", between="g", padjust="bonf"),
        pg.pairwise_tests(means, dv="y", between="g", padjust="bonf", effsize="cohen", correction=True),
    )


def test_adjust_p_matches_statsmodels():
    p = np.array([0.01, 0.04, 0.03, 0.2, 0.005, 0.5])
    np.testing.assert_allclose(adjust_p(p, "holm"), multipletests(p, method="holm")[1])
    np.testing.assert_allclose(adjust_p(p, "bonf"), multipletests(p, method="bonferroni")[1])
    np.testing.assert_array_equal(adjust_p(p, "none"), p)


def test_simple_effects_are_the_sub_anovas():
    data = mixed_data([6, 8], 4, seed=5)
    gap = data.drop(index=data.index[(data["s"] == "s02") & (data["w"] == "w3")])
    by_group = simple_effects(gap, dv="y", subject="s", within=["w"], between=["g"], by="g", padjust="holm")
    assert by_group.attrs["dropped_subjects"] == ("s02",)
    for level in ["g0", "g1"]:
        sub = gap[(gap["g"] == level) & (gap["s"] != "s02")]
        ref = anova(sub, dv="y", subject="s", within=["w"]).table
        row = by_group[by_group["level"] == level]
        np.testing.assert_allclose(row["F"], ref["F"])
        np.testing.assert_allclose(row["p_GG"], ref["p_GG"])
    np.testing.assert_allclose(by_group["p_corr"], adjust_p(by_group["p"].to_numpy(), "holm"))
    # at each within level the group effect is a one-way ANOVA: F = pooled t squared
    by_level = simple_effects(gap, dv="y", subject="s", within=["w"], between=["g"], by="w")
    pairs = pairwise_tests(gap, dv="y", subject="s", within="w", between="g", welch=False)
    inter = pairs[pairs["contrast"] == "w * g"]
    np.testing.assert_allclose(by_level["F"], inter["T"] ** 2, rtol=1e-10)
    np.testing.assert_allclose(by_level["p"], inter["p_unc"], rtol=1e-10)


def test_bad_arguments():
    data = mixed_data([4, 4], 3, seed=1)
    with pytest.raises(InputError, match="padjust: expected one of holm, bonf, none"):
        pairwise_tests(data, dv="y", subject="s", within="w", padjust="fdr")
    with pytest.raises(InputError, match="by: expected one of the factors"):
        simple_effects(data, dv="y", subject="s", within=["w"], between=["g"], by="x")
    with pytest.raises(InputError, match="need a second factor"):
        simple_effects(data, dv="y", subject="s", within=["w"], by="w")
    with pytest.raises(InputError, match="column 'z': not in the data"):
        pairwise_tests(data, dv="y", subject="s", between="z")


def test_no_variance_gives_nan_or_infinite_t_without_warnings():
    data = mixed_data([4, 4], 3, seed=2)
    flat = data.assign(y=np.where(data["w"] == "w2", 5.0, 3.0))  # w2 always 2 above, no spread
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        pairs = pairwise_tests(flat, dv="y", subject="s", within="w", between="g").set_index(["contrast", "A", "B"])
    assert np.isnan(pairs.loc[("w", "w0", "w1"), "T"]) and pairs.loc[("w", "w0", "w2"), "T"] == -np.inf
    assert pairs.loc[("w", "w0", "w2"), "p_unc"] == 0
