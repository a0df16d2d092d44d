"""Repeated-measures and mixed ANOVA (up to two within- and two between-subject factors).

The multivariate (SPSS GLM / R car::Anova) approach, exact for balanced and unbalanced groups:

- each subject's cell means y (K cells, C order of the within factors) are turned into orthonormal
  within contrasts: one block per within term W (the grand mean, A, B, A:B), built as Kronecker
  products of normalised Helmert contrasts and normalised mean vectors;
- the between design is the full factorial of the between factors in sum-to-zero (effect) coding;
  the hypothesis sum of squares of between term B in stratum W is ||Z_B' Y C_W||², where Z_B is an
  orthonormal basis of the part of the design that B adds: type III (SPSS, afex default) = over
  all other terms, type II (car default) = over the terms that do not contain B;
- the error of stratum W is the residual SSP matrix S_W = (Y C_W)' (I - P_X) (Y C_W): the within
  covariance pooled over the between groups (as SPSS, car and afex do). Greenhouse-Geisser
  epsilon, Huynh-Feldt epsilon (Lecoutre's 1991 correction, as car and afex print it, capped at 1)
  and Mauchly's test (R car's formula) come from S_W.

`anova` checks and reshapes a tidy DataFrame and calls `anova_batch` on a batch of one dataset, so
the single and batched forms share one code path. Sums of squares are in squared units of the dv.
"""

from __future__ import annotations

import itertools
import numbers
from collections.abc import Sequence
from dataclasses import dataclass
from functools import reduce
from typing import Literal, TypedDict, get_args

import numpy as np
import pandas as pd
from scipy import stats

from morphlab.errors import InputError

ZERO_SS = 1e-20  # sums of squares below this share of sum(y²) are rounding noise of an exact zero
Statistic = Literal[
    "SS",
    "df1",
    "df2",
    "MS",
    "F",
    "p",
    "eta2_p",
    "eta2_g",
    "eps_GG",
    "eps_HF",
    "p_GG",
    "p_HF",
    "df1_GG",
    "df2_GG",
    "mauchly_W",
    "mauchly_p",
    "SS_error",
    "MSE",
]
STATISTICS: tuple[Statistic, ...] = get_args(Statistic)  # the table's columns after "effect", in order
COLUMNS = ("effect", *STATISTICS)


class BatchResult(TypedDict):
    """`anova_batch`'s result: the effects, their degrees of freedom (n_effects,), and every other statistic of
    every dataset (n_datasets, n_effects); the keys after ``effects`` are `STATISTICS`."""

    effects: tuple[str, ...]
    SS: np.ndarray
    df1: np.ndarray
    df2: np.ndarray
    MS: np.ndarray
    F: np.ndarray
    p: np.ndarray
    eta2_p: np.ndarray
    eta2_g: np.ndarray
    eps_GG: np.ndarray
    eps_HF: np.ndarray
    p_GG: np.ndarray
    p_HF: np.ndarray
    df1_GG: np.ndarray
    df2_GG: np.ndarray
    mauchly_W: np.ndarray
    mauchly_p: np.ndarray
    SS_error: np.ndarray
    MSE: np.ndarray


@dataclass(frozen=True)
class AnovaResult:
    """One ANOVA: `table` has one row per effect (columns COLUMNS, NaN where not applicable).

    Between-only effects have no sphericity columns; within effects with one df have eps = 1 and
    no Mauchly test. eps_HF is capped at 1. SS_error/MSE are the effect's error term. An error SS
    of zero (no variance left, e.g. constant ratings) gives F = inf (p = 0) for an effect with SS > 0
    and F = NaN for one without, NaN epsilons, and a line in `notes`.
    """

    table: pd.DataFrame
    dropped_subjects: tuple
    n_subjects: int
    design: str
    notes: tuple[str, ...] = ()

    def __repr__(self) -> str:
        kind = self.design.split(" ANOVA", 1)[0]
        effects = "; ".join(f"{r['effect']} {format_effect(r)}" for _, r in self.table.iterrows())
        return f"AnovaResult({kind} ANOVA, {self.n_subjects} subjects: {effects})"


@dataclass(frozen=True)
class WideData:
    """Complete subjects in wide form: values (n_subjects, n_cells), cells in C order of within."""

    values: np.ndarray
    subjects: tuple
    within: tuple[str, ...]
    within_levels: tuple[tuple, ...]  # the levels of each within factor, in cell order
    between: tuple[str, ...]
    between_levels: tuple[tuple, ...]
    between_codes: np.ndarray  # (n_subjects, n_between) level index per factor
    dropped_subjects: tuple  # incomplete subjects removed (listwise deletion)


def anova(
    data: pd.DataFrame,
    *,
    dv: str,
    within: Sequence[str] = (),
    subject: str,
    between: Sequence[str] = (),
    ss_type: int = 3,
    correction: bool = True,
    observed: Sequence[str] = (),
    aggregate: bool = False,
    source: str = "data",
) -> AnovaResult:
    """Repeated-measures, mixed or between-subject ANOVA of tidy (long) data.

    Parameters
    ----------
    data : DataFrame
        One row per observation (positional; every other argument is keyword-only, in pingouin's order).
    dv : str
        Numeric column of the dependent variable (NaN = missing).
    within : sequence of str
        Up to two within-subject factor columns.
    subject : str
        Subject id column.
    between : sequence of str
        Up to two between-subject factor columns.
    ss_type : {3, 2}
        Type III (SPSS, afex) or type II (car) sums of squares; they differ only with unequal groups.
    correction : bool
        Greenhouse-Geisser / Huynh-Feldt epsilons and corrected p (False: those columns NaN).
    observed : sequence of str
        Measured (not manipulated) factors for generalised eta squared (afex "ges"; Olejnik & Algina 2003).
    aggregate : bool
        Average several rows of one subject and cell (otherwise an InputError).
    source : str
        Names the data (e.g. its file) in error messages.

    Returns
    -------
    AnovaResult
        ``table``: one row per effect (columns ``COLUMNS``); subjects missing a within cell are dropped
        (listwise) and listed in ``dropped_subjects``.

    Examples
    --------
    >>> import pandas as pd
    >>> data = pd.DataFrame({"s": [1, 1, 2, 2, 3, 3, 4, 4], "w": ["a", "b"] * 4, "y": [1, 3, 2, 4, 2, 3, 1, 4]})
    >>> res = anova(data, dv="y", within=["w"], subject="s")
    >>> res
    AnovaResult(repeated-measures ANOVA, 4 subjects: w F(1, 3) = 24.00, p = .02, η²p = .89)
    >>> format_effect(res.table.iloc[0])
    'F(1, 3) = 24.00, p = .02, η²p = .89'
    """
    wide = wide_data(data, dv=dv, subject=subject, within=within, between=between, aggregate=aggregate, source=source)
    n_between = [len(levels) for levels in wide.between_levels]
    cells = (
        np.ravel_multi_index(tuple(wide.between_codes.T), n_between)
        if wide.between
        else np.zeros(len(wide.subjects), int)
    )
    empty = np.bincount(cells, minlength=int(np.prod(n_between))) == 0
    if empty.any():
        combo = list(itertools.product(*wide.between_levels))[np.argmax(empty)]
        raise InputError(
            source,
            "between cells",
            "no complete subject in "
            + ", ".join(f"{f}={lv!r}" for f, lv in zip(wide.between, combo, strict=True))
            + " (every combination of the "
            "between factors needs subjects)"
            + (f"; dropped as incomplete: {list(wide.dropped_subjects)}" if wide.dropped_subjects else ""),
        )
    out = anova_batch(
        wide.values[None],
        cells,
        tuple(len(lv) for lv in wide.within_levels),
        ss_type,
        between_levels=tuple(n_between),
        within_names=wide.within,
        between_names=wide.between,
        observed=observed,
        correction=correction,
        source=source,
    )
    table = pd.DataFrame({"effect": list(out["effects"])})
    for col in STATISTICS:
        table[col] = np.broadcast_to(out[col], (1, len(out["effects"])))[0]
    no_error = table.loc[table["SS_error"] == 0, "effect"].tolist()
    notes = (
        (
            f"error SS is 0 for {', '.join(no_error)}: every subject's values equal the design's cell "
            "means (no variance left, e.g. constant ratings), so F is infinite where the effect SS is "
            "positive and undefined (NaN) where it is 0",
        )
        if no_error
        else ()
    )
    return AnovaResult(table, wide.dropped_subjects, len(wide.subjects), _design_text(wide, cells, ss_type), notes)


def anova_batch(
    values: np.ndarray,
    groups: np.ndarray,
    within_levels: tuple[int, ...],
    ss_type: int = 3,
    *,
    between_levels: tuple[int, ...] | None = None,
    within_names: Sequence[str] | None = None,
    between_names: Sequence[str] | None = None,
    observed: Sequence[str] = (),
    correction: bool = True,
    source: str = "anova_batch",
) -> BatchResult:
    """Many datasets of one design in one vectorised call (the engine behind `anova` and the power analysis).

    Parameters
    ----------
    values : ndarray, shape (n_datasets, n_subjects, n_cells)
        Cell values, cells in C order of the within factors (n_cells = prod(within_levels), 1 for a
        between-only design).
    groups : ndarray of int, shape (n_subjects,)
        Between-cell code of each subject. With ``between_levels=None`` one between factor (a single distinct
        code: none); with ``between_levels=(a, b)`` the combined code a_i * b + b_i of two factors (C order).
    within_levels : tuple of int
        Levels of each within factor.
    ss_type : {3, 2}
        As in `anova`.
    between_levels, within_names, between_names, observed, correction, source
        Keyword-only; names default to W1, W2 and B1, B2.

    Returns
    -------
    BatchResult
        A dict: "effects" (tuple of names, afex order), "df1", "df2" of shape (n_effects,), and "SS", "MS", "F",
        "p", "eta2_p", "eta2_g", "eps_GG", "eps_HF", "p_GG", "p_HF", "df1_GG", "df2_GG", "mauchly_W",
        "mauchly_p", "SS_error", "MSE" of shape (n_datasets, n_effects).

    Examples
    --------
    >>> import numpy as np
    >>> y = np.array([[[1, 3], [2, 4], [2, 3], [1, 4]]], float)  # one dataset, 4 subjects, 2 cells
    >>> out = anova_batch(y, np.zeros(4, int), (2,))
    >>> out["effects"], out["F"].round(2).tolist()
    (('W1',), [[24.0]])
    """
    y = np.asarray(values, dtype=float)
    groups = np.asarray(groups)
    within_levels = tuple(int(n) for n in within_levels)
    if y.ndim != 3 or y.shape[2] != int(np.prod(within_levels)):
        raise InputError(
            source, "values", f"expected shape (n_datasets, n_subjects, {int(np.prod(within_levels))}), found {y.shape}"
        )
    if groups.shape != (y.shape[1],) or not np.issubdtype(groups.dtype, np.integer):
        raise InputError(
            source, "groups", f"expected {y.shape[1]} integer codes, found {groups.dtype} array of shape {groups.shape}"
        )
    if between_levels is None:
        codes, groups = np.unique(groups, return_inverse=True)
        between_levels = (len(codes),) if len(codes) > 1 else ()
    between_levels = tuple(int(n) for n in between_levels)
    if ss_type not in (2, 3):
        raise InputError(source, "ss_type", f"expected 2 or 3, found {ss_type!r}")
    if any(n < 2 for n in within_levels + between_levels):
        raise InputError(
            source,
            "levels",
            f"every factor needs at least two levels, found within {within_levels}, between {between_levels}",
        )
    within_names = tuple(within_names or (f"W{i + 1}" for i in range(len(within_levels))))
    between_names = tuple(between_names or (f"B{i + 1}" for i in range(len(between_levels))))
    for name in observed:
        if name not in within_names + between_names:
            raise InputError(
                source,
                "observed",
                f"'{name}' is not a factor of this design (factors: {', '.join(within_names + between_names)})",
            )
    n_cells_b = int(np.prod(between_levels))
    if groups.min(initial=0) < 0 or groups.max(initial=0) >= n_cells_b:
        raise InputError(source, "groups", f"codes must lie in [0, {n_cells_b}), found {groups.min()}..{groups.max()}")
    counts = np.bincount(groups, minlength=n_cells_b)
    if np.any(counts == 0):
        empty = np.unravel_index(np.flatnonzero(counts == 0)[0], between_levels)
        raise InputError(
            source,
            "groups",
            "between cell "
            + ", ".join(f"{n}=level {i}" for n, i in zip(between_names, empty, strict=True))
            + " has no subjects",
        )
    n_subjects = y.shape[1]
    df_err = n_subjects - n_cells_b
    if df_err < 1:
        raise InputError(
            source, "subjects", f"{n_subjects} subjects in {n_cells_b} between cells leave no error degrees of freedom"
        )

    w_terms = _terms(len(within_levels))
    b_terms = _terms(len(between_levels))
    basis = _within_basis(within_levels, w_terms)  # (K, K)
    zb, z_err = _between_bases(groups, between_levels, b_terms, ss_type)
    t = y @ basis  # (D, N, K)
    resid = z_err.T @ t  # (D, df_err, K)
    hyp = {b: zb[b].T @ t for b in b_terms}  # (D, df_B, K)

    names: list[str] = []
    df1: list[int] = []
    df2: list[int] = []
    cols: dict[Statistic, list[np.ndarray]] = {c: [] for c in STATISTICS if c not in ("df1", "df2", "eta2_g")}
    sse_strata = []
    observed_set = set(observed)
    is_obs: list[bool] = []
    # Sums of squares at rounding level are exact zeros (e.g. constant ratings): F is then inf or
    # NaN, not a ratio of rounding errors.
    tiny = ZERO_SS * np.sum(y**2, axis=(1, 2))  # (D,)
    for w, wcols in zip(w_terms, _term_columns(within_levels, w_terms), strict=True):
        p_w = len(wcols)
        r = resid[:, :, wcols]
        s = np.swapaxes(r, 1, 2) @ r  # (D, p_w, p_w)
        sse = np.trace(s, axis1=1, axis2=2)
        zero = sse <= tiny
        sse = np.where(zero, 0.0, sse)
        s = np.where(zero[:, None, None], 0.0, s)
        sse_strata.append(sse)
        gg, hf, mw, mp = _sphericity(s, df_err, y.shape[2]) if w else (np.full_like(sse, np.nan),) * 4
        for b in b_terms:
            if not w and not b:
                continue  # the grand mean
            ss = np.sum(hyp[b][:, :, wcols] ** 2, axis=(1, 2))
            ss = np.where(ss <= tiny, 0.0, ss)
            d1 = p_w * zb[b].shape[1]
            d2 = p_w * df_err
            names.append(":".join([between_names[i] for i in b] + [within_names[i] for i in w]))
            is_obs.append(
                any(between_names[i] in observed_set for i in b) or any(within_names[i] in observed_set for i in w)
            )
            df1.append(d1)
            df2.append(d2)
            with np.errstate(divide="ignore", invalid="ignore"):
                f_val = (ss / d1) / (sse / d2)
            cols["SS"].append(ss)
            cols["MS"].append(ss / d1)
            cols["F"].append(f_val)
            cols["p"].append(stats.f.sf(f_val, d1, d2))  # inf -> 0, NaN -> NaN
            with np.errstate(divide="ignore", invalid="ignore"):
                cols["eta2_p"].append(ss / (ss + sse))
            cols["SS_error"].append(sse)
            cols["MSE"].append(sse / d2)
            eps_gg, eps_hf = (gg, hf) if correction else (np.full_like(sse, np.nan),) * 2
            cols["eps_GG"].append(eps_gg)
            cols["p_GG"].append(stats.f.sf(f_val, eps_gg * d1, eps_gg * d2))
            cols["eps_HF"].append(eps_hf)
            cols["p_HF"].append(stats.f.sf(f_val, eps_hf * d1, eps_hf * d2))
            cols["df1_GG"].append(eps_gg * d1)
            cols["df2_GG"].append(eps_gg * d2)
            cols["mauchly_W"].append(mw)
            cols["mauchly_p"].append(mp)
    out = {k: np.stack(v, axis=1) for k, v in cols.items()}
    # Generalised eta squared (afex "ges"): every stratum's error plus the observed effects.
    obs = np.array(is_obs)
    ss = out["SS"]
    denom = np.sum(sse_strata, axis=0)[:, None] + np.sum(ss * obs, axis=1, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        eta2_g = ss / (ss + denom - ss * obs)
    return BatchResult(
        effects=tuple(names),
        SS=ss,
        df1=np.array(df1, float),
        df2=np.array(df2, float),
        MS=out["MS"],
        F=out["F"],
        p=out["p"],
        eta2_p=out["eta2_p"],
        eta2_g=eta2_g,
        eps_GG=out["eps_GG"],
        eps_HF=out["eps_HF"],
        p_GG=out["p_GG"],
        p_HF=out["p_HF"],
        df1_GG=out["df1_GG"],
        df2_GG=out["df2_GG"],
        mauchly_W=out["mauchly_W"],
        mauchly_p=out["mauchly_p"],
        SS_error=out["SS_error"],
        MSE=out["MSE"],
    )


def wide_data(
    data: pd.DataFrame,
    *,
    dv: str,
    within: Sequence[str] = (),
    subject: str,
    between: Sequence[str] = (),
    aggregate: bool = False,
    source: str = "data",
) -> WideData:
    """Check tidy data and reshape it to one row per complete subject (see `anova`)."""
    within = [within] if isinstance(within, str) else list(within)
    between = [between] if isinstance(between, str) else list(between)
    if not isinstance(data, pd.DataFrame):
        raise InputError(source, None, f"expected a pandas DataFrame, found {type(data).__name__}")
    if data.empty:
        raise InputError(source, None, "expected one row per observation, found an empty DataFrame")
    named = [dv, subject, *within, *between]
    for col in named:
        if named.count(col) > 1:
            raise InputError(
                source,
                f"column '{col}'",
                "named more than once (dv, subject, within and between must be different columns)",
            )
        if col not in data.columns:
            raise InputError(
                source, f"column '{col}'", "not in the data; columns present: " + ", ".join(map(str, data.columns))
            )
    if not within and not between:
        raise InputError(source, "factors", "no within or between factor given")
    if len(within) > 2 or len(between) > 2:
        raise InputError(
            source,
            "factors",
            f"at most two within and two between factors are supported, found within {within}, between {between}",
        )
    values = _numeric(data[dv], dv, source)
    for col in [subject, *within, *between]:
        missing = data[col].isna().to_numpy()
        if missing.any():
            raise InputError(
                source,
                f"row {data.index[int(np.argmax(missing))]}, column '{col}'",
                "expected a factor level or subject id, found a missing value",
            )
    levels = {f: _levels(data[f]) for f in within + between}
    for f, lv in levels.items():
        if len(lv) < 2:
            raise InputError(source, f"column '{f}'", f"a factor needs at least two levels, found only {lv[0]!r}")

    subj_codes, subj_ids = pd.factorize(data[subject])
    n_subj = len(subj_ids)
    first_row = np.unique(subj_codes, return_index=True)[1]
    b_codes = np.empty((n_subj, len(between)), int)
    for j, f in enumerate(between):
        codes = pd.Categorical(data[f], categories=levels[f]).codes
        clash = codes != codes[first_row][subj_codes]
        if clash.any():
            i = np.argmax(clash)
            raise InputError(
                source,
                f"subject '{subj_ids[subj_codes[i]]}'",
                f"in two levels of between factor '{f}': "
                f"{levels[f][codes[first_row][subj_codes[i]]]!r} and {levels[f][codes[i]]!r}",
            )
        b_codes[:, j] = codes[first_row]

    shape = tuple(len(levels[f]) for f in within)
    cell = (
        np.ravel_multi_index(tuple(pd.Categorical(data[f], categories=levels[f]).codes for f in within), shape)
        if within
        else np.zeros(len(data), int)
    )
    n_cells = int(np.prod(shape))
    ok = ~np.isnan(values)
    flat = subj_codes[ok] * n_cells + cell[ok]
    counts = np.bincount(flat, minlength=n_subj * n_cells).reshape(n_subj, n_cells)
    sums = np.bincount(flat, weights=values[ok], minlength=n_subj * n_cells).reshape(n_subj, n_cells)
    if not aggregate and (counts > 1).any():
        s, c = np.argwhere(counts > 1)[0]
        where = ", ".join(f"{f}={levels[f][i]!r}" for f, i in zip(within, np.unravel_index(c, shape), strict=True))
        raise InputError(
            source,
            f"subject '{subj_ids[s]}'" + (f", cell {where}" if where else ""),
            f"{counts[s, c]} rows for one subject and cell, expected one (pass aggregate=True to average them)",
        )
    complete = np.asarray((counts > 0).all(axis=1))  # (numpy's stubs: all over an axis may be a scalar)
    if not complete.any():
        raise InputError(
            source,
            f"column '{subject}'",
            f"no subject has data in every within cell ({n_cells} cells)"
            + _rare_levels(counts, within, levels, subj_ids),
        )
    kept = np.flatnonzero(complete)
    wide = WideData(
        values=sums[kept] / counts[kept],
        subjects=tuple(subj_ids[kept]),
        within=tuple(within),
        within_levels=tuple(levels[f] for f in within),
        between=tuple(between),
        between_levels=tuple(levels[f] for f in between),
        between_codes=b_codes[kept],
        dropped_subjects=tuple(subj_ids[~complete]),
    )
    for j, f in enumerate(between):
        if len(np.unique(wide.between_codes[:, j])) < 2:
            raise InputError(
                source,
                f"column '{f}'",
                f"fewer than two levels left after dropping incomplete subjects {list(wide.dropped_subjects)}",
            )
    return wide


def _rare_levels(counts: np.ndarray, within: list[str], levels: dict, subj_ids) -> str:
    """Within levels that only some subjects have (a misspelt level makes every subject incomplete)."""
    shape = tuple(len(levels[f]) for f in within)
    per = counts.reshape(len(subj_ids), *shape) > 0
    found = []
    for k, f in enumerate(within):
        has = np.asarray(per.any(axis=tuple(1 + j for j in range(len(within)) if j != k)))  # (subjects, levels of f)
        n = has.sum(axis=0)
        for i in np.flatnonzero(n < n.max()):
            who = ", ".join(map(str, subj_ids[has[:, i]][:3])) + (", ..." if n[i] > 3 else "")
            found.append(
                (n[i], f"{f}={levels[f][i]!r} ({n[i]} of {len(subj_ids)} subjects{': ' + who if n[i] else ''})")
            )
    rarest = [text for _, text in sorted(found, key=lambda x: x[0])]
    return f"; levels only some subjects have (misspelt?): {'; '.join(rarest)}" if found else ""


def format_effect(row, es: str = "eta2_p", correction: str | None = None) -> str:
    """APA text of one table row, e.g. "F(4, 68) = 2.30, p = .07, η²p = .12".

    es: "eta2_p" (η²p) or "eta2_g" (η²G). correction: None (uncorrected df and p), "GG" or "HF"
    (df multiplied by that epsilon, its p). p has no leading zero and reads "p < .001" below .001.
    """
    df1, df2, p = row["df1"], row["df2"], row["p"]
    if correction is not None:
        eps = row[f"eps_{correction}"]
        if not np.isnan(eps):
            df1, df2, p = df1 * eps, df2 * eps, row[f"p_{correction}"]
    symbol = {"eta2_p": "η²p", "eta2_g": "η²G"}[es]
    head = f"F({_fmt_df(df1)}, {_fmt_df(df2)})"
    if np.isnan(row["F"]):
        return f"{head} undefined (no variance: effect and error SS are 0)"
    if np.isinf(row["F"]):
        return f"{head} = ∞ (error SS is 0), p < .001, {symbol} = {_no_zero(row[es], 2)}"
    return f"{head} = {row['F']:.2f}, {format_p(p)}, {symbol} = {_no_zero(row[es], 2)}"


def format_p(p: float) -> str:
    """APA p: "p < .001", else two decimals (three below .01 or near .05) without leading zero."""
    if p < 0.001:
        return "p < .001"
    digits = 2 if p >= 0.01 and abs(p - 0.05) >= 0.005 else 3
    return f"p = {_no_zero(p, digits)}"


def _no_zero(x: float, digits: int) -> str:
    text = f"{x:.{digits}f}"
    return text.replace("0.", ".", 1) if text.startswith(("0.", "-0.")) else text


def _fmt_df(df: float) -> str:
    return f"{df:.0f}" if abs(df - round(df)) < 1e-9 else f"{df:.2f}"


def _numeric(col: pd.Series, dv: str, source: str) -> np.ndarray:
    """The dv as floats (NaN = missing); anything else non-numeric is an InputError."""
    if pd.api.types.is_numeric_dtype(col) and not pd.api.types.is_bool_dtype(col):
        values = col.to_numpy(dtype=float, na_value=np.nan)
    else:
        bad = col.map(lambda v: not (pd.isna(v) or (isinstance(v, numbers.Real) and not isinstance(v, bool))))
        if bad.any():
            i = int(bad.to_numpy().argmax())
            raise InputError(source, f"row {col.index[i]}, column '{dv}'", f"expected a number, found {col.iloc[i]!r}")
        values = col.to_numpy(dtype=float, na_value=np.nan)
    if np.isinf(values).any():
        i = np.isinf(values).argmax()
        raise InputError(source, f"row {col.index[i]}, column '{dv}'", f"expected a finite number, found {values[i]}")
    return values


def _levels(col: pd.Series) -> tuple:
    """Factor levels: the categories' order for a categorical column, else sorted."""
    if isinstance(col.dtype, pd.CategoricalDtype):
        return tuple(c for c in col.cat.categories if (col == c).any())
    uniq = pd.unique(col)
    try:
        return tuple(sorted(uniq))
    except TypeError:
        return tuple(uniq)


def _terms(n_factors: int) -> list[tuple[int, ...]]:
    """All subsets of the factors, in afex order: (), (0,), (1,), (0, 1)."""
    return [t for k in range(n_factors + 1) for t in itertools.combinations(range(n_factors), k)]


def _helmert(n: int) -> np.ndarray:
    """(n, n-1) orthonormal contrasts (normalised Helmert), orthogonal to the mean."""
    h = np.zeros((n, n - 1))
    for j in range(1, n):
        h[:j, j - 1] = 1.0
        h[j, j - 1] = -j
    return h / np.linalg.norm(h, axis=0)


def _within_basis(levels: tuple[int, ...], terms) -> np.ndarray:
    """(K, K) orthonormal basis of the cells, grouped by within term (columns of _term_columns)."""
    one: np.ndarray = np.ones((1, 1))
    blocks = [
        reduce(np.kron, [(_helmert(n) if i in t else np.full((n, 1), n**-0.5)) for i, n in enumerate(levels)], one)
        for t in terms
    ]
    return np.hstack(blocks)


def _term_columns(levels: tuple[int, ...], terms) -> list[np.ndarray]:
    sizes = [int(np.prod([levels[i] - 1 for i in t])) for t in terms]
    edges = np.cumsum([0] + sizes)
    return [np.arange(a, b) for a, b in zip(edges[:-1], edges[1:], strict=True)]


def _between_bases(cells: np.ndarray, levels: tuple[int, ...], terms, ss_type: int):
    """Orthonormal bases Z_B (N, df_B) of each between term's hypothesis space, and of the error."""
    codes = np.unravel_index(cells, levels) if levels else ()
    cols = {}
    for t in terms:  # sum-to-zero coding, interactions as products
        x = np.ones((len(cells), 1))
        for i in t:
            contrast = np.vstack([np.eye(levels[i] - 1), -np.ones(levels[i] - 1)])[codes[i]]
            x = (x[:, :, None] * contrast[:, None, :]).reshape(len(cells), -1)
        cols[t] = x
    full = np.hstack([cols[t] for t in terms])  # full rank: every between cell is filled
    bases = {}
    for t in terms:
        if ss_type == 3:
            rest = [s for s in terms if s != t]
        else:  # type II: terms not containing t
            rest = [s for s in terms if s != t and not set(t) <= set(s)]
        x = cols[t]
        if rest:
            q0 = np.linalg.qr(np.hstack([cols[s] for s in rest]))[0]
            x = x - q0 @ (q0.T @ x)
        u, sv, _ = np.linalg.svd(x, full_matrices=False)
        bases[t] = u[:, sv > sv[0] * 1e-10]
    return bases, np.linalg.qr(full, mode="complete")[0][:, full.shape[1] :]


def _sphericity(s: np.ndarray, df_err: int, n_cells: int):
    """GG epsilon, HF epsilon (Lecoutre, capped at 1), Mauchly W and p from error SSP (D, p, p).

    Mauchly's p follows R (mauchly.test, car): its second-order term uses the total number of
    within cells, not the effect's dimension.
    """
    p = s.shape[1]
    if p == 1:
        ones = np.ones(s.shape[0])
        return ones, ones, ones * np.nan, ones * np.nan
    tr = np.trace(s, axis1=1, axis2=2)
    with np.errstate(divide="ignore", invalid="ignore"):
        gg = tr**2 / (p * np.sum(s * s, axis=(1, 2)))  # NaN for a zero error SSP
        num = (df_err + 1) * p * gg - 2
        den = p * (df_err - p * gg)
        hf = np.where(np.isnan(gg), np.nan, np.where(den > 0, np.minimum(num / den, 1.0), 1.0))
    if p > df_err:  # singular SSP: no Mauchly test
        nan = np.full(s.shape[0], np.nan)
        return gg, hf, nan, nan
    sign, logdet = np.linalg.slogdet(s)
    with np.errstate(divide="ignore", invalid="ignore"):
        log_w = np.where(tr == 0, np.nan, np.where(sign > 0, logdet - p * np.log(tr / p), -np.inf))
    rho = 1 - (2 * p**2 + p + 2) / (6 * p * df_err)
    w2 = (p + 2) * (p - 1) * (p - 2) * (2 * p**3 + 6 * p**2 + 3 * n_cells + 2) / (288 * (df_err * p * rho) ** 2)
    z = -df_err * rho * log_w
    f = p * (p + 1) / 2 - 1
    p1, p2 = stats.chi2.sf(z, f), stats.chi2.sf(z, f + 4)
    return gg, hf, np.exp(log_w), p1 + w2 * (p2 - p1)


def _design_text(wide: WideData, cells: np.ndarray, ss_type: int) -> str:
    parts = []
    if wide.within:
        parts.append(
            "within " + " × ".join(f"{f} ({len(lv)})" for f, lv in zip(wide.within, wide.within_levels, strict=True))
        )
    if wide.between:
        sizes = np.bincount(cells, minlength=int(np.prod([len(lv) for lv in wide.between_levels])))
        labels = [" & ".join(map(str, combo)) for combo in itertools.product(*wide.between_levels)]
        parts.append(
            "between "
            + " × ".join(f"{f} ({len(lv)})" for f, lv in zip(wide.between, wide.between_levels, strict=True))
            + " [n: "
            + ", ".join(f"{lab} {n}" for lab, n in zip(labels, sizes, strict=True))
            + "]"
        )
    kind = "mixed" if wide.within and wide.between else ("repeated-measures" if wide.within else "between-subjects")
    text = (
        f"{kind} ANOVA, " + "; ".join(parts) + f"; {len(wide.subjects)} subjects; type "
        f"{'III' if ss_type == 3 else 'II'} sums of squares"
    )
    if wide.dropped_subjects:
        text += f"; {len(wide.dropped_subjects)} incomplete subject(s) dropped: " + ", ".join(
            map(str, wide.dropped_subjects)
        )
    return text
