"""Follow-up tests after an ANOVA: pairwise t-tests with Holm/Bonferroni correction, simple effects.

Pairwise tests (as pingouin.pairwise_tests with effsize="cohen"):
- within levels: paired t-tests on each subject's marginal mean per level (rows of one subject and
  level are averaged, e.g. over another within factor); Cohen's d_av = mean difference /
  sqrt((sd_A² + sd_B²) / 2);
- between groups: independent t-tests on each subject's mean, Welch's test by default
  (welch=False: pooled-variance Student test); Cohen's d = mean difference / pooled SD.
Subjects missing a level are dropped first (listwise, as in `anova`). p values are corrected
within each family (one contrast block).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np
import pandas as pd
from scipy import stats

from morphlab.analysis.engine import anova, wide_data
from morphlab.errors import InputError

PADJUST = ("holm", "bonf", "none")


def adjust_p(p: np.ndarray, method: str = "holm") -> np.ndarray:
    """Holm step-down or Bonferroni adjusted p values (capped at 1).

    Parameters
    ----------
    p : array_like
        Uncorrected p values of one family.
    method : {"holm", "bonf", "none"}
        "none" returns a copy of p.

    Returns
    -------
    ndarray
        Adjusted p values, same shape as p.

    Examples
    --------
    >>> adjust_p([0.01, 0.04, 0.03], "holm").round(2).tolist()
    [0.03, 0.06, 0.06]
    >>> adjust_p([0.01, 0.6], "bonf").tolist()
    [0.02, 1.0]
    """
    p = np.asarray(p, dtype=float)
    if method == "none" or p.size == 0:
        return p.copy()
    if method == "bonf":
        return np.minimum(p * p.size, 1.0)
    if method != "holm":
        raise InputError("padjust", None, f"expected one of {', '.join(PADJUST)}, found {method!r}")
    order = np.argsort(p)
    stepped = np.maximum.accumulate(p[order] * (p.size - np.arange(p.size)))
    out = np.empty_like(p)
    out[order] = np.minimum(stepped, 1.0)
    return out


def pairwise_tests(
    data: pd.DataFrame,
    *,
    dv: str,
    within: str | None = None,
    subject: str,
    between: str | None = None,
    padjust: str = "holm",
    welch: bool = True,
    within_first: bool = True,
    source: str = "data",
) -> pd.DataFrame:
    """All pairwise t-tests of the levels of one within and/or one between factor (as pingouin).

    Parameters
    ----------
    data : DataFrame
        Tidy data (positional; every other argument is keyword-only).
    dv, within, subject, between : str
        Dependent variable, within factor, subject id and between factor columns (within and/or between).
    padjust : {"holm", "bonf", "none"}
        Correction within each family (one contrast block).
    welch : bool
        Welch's test for between groups (False: pooled-variance Student test).
    within_first : bool
        With both factors: the interaction rows compare the groups at each within level (True) or the within
        levels inside each group (False).
    source : str
        Names the data in error messages.

    Returns
    -------
    DataFrame
        contrast, at (the level an interaction row is conditional on), A, B, mean_A, mean_B, n_A, n_B,
        T (A minus B), dof, p_unc, p_corr, p_adjust, cohen_d, test ("paired", "welch" or "pooled");
        ``attrs["dropped_subjects"]`` lists subjects dropped as incomplete.

    Examples
    --------
    >>> import pandas as pd
    >>> data = pd.DataFrame({"s": [1, 1, 2, 2, 3, 3], "w": ["a", "b"] * 3, "y": [1.0, 3, 2, 3, 1, 4]})
    >>> row = pairwise_tests(data, dv="y", within="w", subject="s").iloc[0]
    >>> row["A"], row["B"], round(float(row["T"]), 2), row["test"]
    ('a', 'b', -3.46, 'paired')
    """
    if padjust not in PADJUST:
        raise InputError(source, "padjust", f"expected one of {', '.join(PADJUST)}, found {padjust!r}")
    if within is None and between is None:
        raise InputError(source, "factors", "pairwise_tests needs a within or a between factor")
    wide = wide_data(
        data,
        dv=dv,
        within=[within] if within else [],
        subject=subject,
        between=[between] if between else [],
        aggregate=True,
        source=source,
    )
    blocks = []
    if within:
        w_levels = wide.within_levels[0]
        blocks.append(_paired(wide.values, w_levels, within, None))
    if between:
        g_levels = wide.between_levels[0]
        groups = wide.between_codes[:, 0]
        blocks.append(_independent(wide.values.mean(axis=1), groups, g_levels, between, None, welch))
    if within and between:
        blocks = blocks if within_first else blocks[::-1]
        name = f"{within} * {between}" if within_first else f"{between} * {within}"
        if within_first:
            parts = [
                _independent(wide.values[:, j], groups, g_levels, name, lv, welch) for j, lv in enumerate(w_levels)
            ]
        else:
            parts = [_paired(wide.values[groups == g], w_levels, name, lv) for g, lv in enumerate(g_levels)]
        blocks.append(pd.concat(parts, ignore_index=True))
    for block in blocks:
        block["p_corr"] = adjust_p(block["p_unc"].to_numpy(), padjust)
        block["p_adjust"] = padjust
    out = pd.concat(blocks, ignore_index=True)
    out.attrs["dropped_subjects"] = wide.dropped_subjects
    return out[
        [
            "contrast",
            "at",
            "A",
            "B",
            "mean_A",
            "mean_B",
            "n_A",
            "n_B",
            "T",
            "dof",
            "p_unc",
            "p_corr",
            "p_adjust",
            "cohen_d",
            "test",
        ]
    ]


def simple_effects(
    data: pd.DataFrame,
    *,
    dv: str,
    within: Sequence[str] = (),
    subject: str,
    between: Sequence[str] = (),
    by: str | None = None,
    ss_type: int = 3,
    correction: bool = True,
    observed: Sequence[str] = (),
    padjust: str = "none",
    aggregate: bool = False,
    source: str = "data",
) -> pd.DataFrame:
    """ANOVA of the other factors at each level of `by` (a within or between factor).

    Each level gets its own ANOVA with its own error term (not the omnibus pooled error), on the
    subjects complete in the full design. Columns: by (factor), level, then the ANOVA table;
    `p_corr` adjusts each effect's p across the levels of `by` (padjust: holm, bonf, none).
    """
    within = [within] if isinstance(within, str) else list(within)
    between = [between] if isinstance(between, str) else list(between)
    if by not in within + between:
        raise InputError(source, "by", f"expected one of the factors {within + between}, found {by!r}")
    rest_w = [f for f in within if f != by]
    rest_b = [f for f in between if f != by]
    if not rest_w and not rest_b:
        raise InputError(source, "by", "simple effects need a second factor besides 'by'")
    wide = wide_data(data, dv=dv, within=within, subject=subject, between=between, aggregate=aggregate, source=source)
    complete = data[data[subject].isin(wide.subjects)]
    levels = dict(zip(wide.within + wide.between, wide.within_levels + wide.between_levels, strict=True))[by]
    tables = []
    for level in levels:
        res = anova(
            complete[complete[by] == level],
            dv=dv,
            within=rest_w,
            subject=subject,
            between=rest_b,
            ss_type=ss_type,
            correction=correction,
            observed=[f for f in observed if f != by],
            aggregate=aggregate,
            source=f"{source} ({by} = {level})",
        )
        tables.append(res.table.assign(by=by, level=level))
    out = pd.concat(tables, ignore_index=True)
    out["p_corr"] = out.groupby("effect", sort=False)["p"].transform(lambda p: adjust_p(p.to_numpy(), padjust))
    out.attrs["dropped_subjects"] = wide.dropped_subjects
    return out[["by", "level", *out.columns[:-3], "p_corr"]]


def _paired(values: np.ndarray, levels: tuple, contrast: str, at) -> pd.DataFrame:
    """Paired t-tests of every pair of columns of values (n_subjects, n_levels)."""
    i, j = np.array(list(itertools.combinations(range(len(levels)), 2))).T
    x, y = values[:, i], values[:, j]
    n = values.shape[0]
    d = x - y
    dof = np.full(len(i), n - 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):  # no variance: t = ±inf, or NaN for d = 0
        t = d.mean(axis=0) / (d.std(axis=0, ddof=1) / np.sqrt(n))
        cohen = (x.mean(axis=0) - y.mean(axis=0)) / np.sqrt((x.var(axis=0, ddof=1) + y.var(axis=0, ddof=1)) / 2)
    return _rows(
        contrast,
        at,
        levels,
        i,
        j,
        x.mean(axis=0),
        y.mean(axis=0),
        np.full(len(i), n),
        np.full(len(i), n),
        t,
        dof,
        cohen,
        "paired",
    )


def _independent(values: np.ndarray, groups: np.ndarray, levels: tuple, contrast: str, at, welch: bool) -> pd.DataFrame:
    """Independent t-tests of every pair of groups; values (n_subjects,), groups level codes."""
    i, j = np.array(list(itertools.combinations(range(len(levels)), 2))).T
    n = np.bincount(groups, minlength=len(levels)).astype(float)
    mean = np.bincount(groups, weights=values, minlength=len(levels)) / n
    diff = mean[i] - mean[j]
    with np.errstate(divide="ignore", invalid="ignore"):  # one-subject groups or no variance: NaN/inf
        var = np.bincount(groups, weights=(values - mean[groups]) ** 2, minlength=len(levels)) / (n - 1)
        pooled = ((n[i] - 1) * var[i] + (n[j] - 1) * var[j]) / (n[i] + n[j] - 2)
        if welch:
            a, b = var[i] / n[i], var[j] / n[j]
            t = diff / np.sqrt(a + b)
            dof = (a + b) ** 2 / (a**2 / (n[i] - 1) + b**2 / (n[j] - 1))
        else:
            t = diff / np.sqrt(pooled * (1 / n[i] + 1 / n[j]))
            dof = n[i] + n[j] - 2
        cohen = diff / np.sqrt(pooled)
    return _rows(
        contrast, at, levels, i, j, mean[i], mean[j], n[i], n[j], t, dof, cohen, "welch" if welch else "pooled"
    )


def _rows(contrast, at, levels, i, j, mean_a, mean_b, n_a, n_b, t, dof, cohen, test) -> pd.DataFrame:
    return pd.DataFrame(
        {
            "contrast": contrast,
            "at": at,
            "A": [levels[k] for k in i],
            "B": [levels[k] for k in j],
            "mean_A": mean_a,
            "mean_B": mean_b,
            "n_A": n_a.astype(int),
            "n_B": n_b.astype(int),
            "T": t,
            "dof": dof,
            "p_unc": 2 * stats.t.sf(np.abs(t), dof),
            "cohen_d": cohen,
            "test": test,
        }
    )
