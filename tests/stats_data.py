"""Shared test data and independent computations for the ANOVA engine's tests.

- random long-format designs (`mixed_data`, `factorial_data`);
- the published references of tests/data/anova_refs (`obk_long`, `read_ref`, `check_printed`);
- `stratum_anova`: sums of squares by brute force, from least-squares fits of the long data (one row
  per observation) with sum-to-zero dummy columns: an effect's SS is the drop in residual SS when its
  columns join the model (type III: all other terms present; type II: the terms not containing it),
  and its error SS is the drop when the subject x (its within factors) columns join the full model.
  No shared code with analysis.engine (which works on per-subject contrast scores).
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pandas as pd

REFS = Path(__file__).parent / "data" / "anova_refs"


def mixed_data(sizes, k, seed, n_within2=None) -> pd.DataFrame:
    """Long data: groups of the given sizes, k within levels (and a second within factor)."""
    rng = np.random.default_rng(seed)
    rows, sid = [], 0
    levels2 = range(n_within2) if n_within2 else [None]
    for g, n in enumerate(sizes):
        for _ in range(n):
            offset = rng.normal()
            for j in range(k):
                for m in levels2:
                    scale = 1 + 0.4 * j + (0.3 * m if m is not None else 0)
                    row = dict(s=f"s{sid:02d}", g=f"g{g}", w=f"w{j}", y=offset + rng.normal(scale=scale) + 0.3 * g * j)
                    if m is not None:
                        row["v"] = f"v{m}"
                    rows.append(row)
            sid += 1
    return pd.DataFrame(rows)


def factorial_data(cell_sizes, within_levels, seed) -> tuple[pd.DataFrame, list[str], list[str]]:
    """Random long data: between cells of the given sizes (an array: one axis per between factor a, b)
    crossed with within factors w, v of the given numbers of levels (none: one value per subject);
    unequal variances and an effect."""
    cell_sizes = np.asarray(cell_sizes)
    between, within = ["a", "b"][: cell_sizes.ndim], ["w", "v"][: len(within_levels)]
    rng = np.random.default_rng(seed)
    rows, sid = [], 0
    for cell in itertools.product(*map(range, cell_sizes.shape)):
        for _ in range(cell_sizes[cell]):
            offset = rng.normal()
            for wc in itertools.product(*map(range, within_levels)):
                j = wc[0] if wc else 0
                row = dict(s=f"s{sid:03d}", y=offset + rng.normal() * (1 + 0.3 * j) + 0.4 * cell[0] * j)
                row.update({f: f"{f}{c}" for f, c in zip(between + within, cell + wc, strict=True)})
                rows.append(row)
            sid += 1
    return pd.DataFrame(rows), between, within


def obk_long() -> pd.DataFrame:
    wide = pd.read_csv(REFS / "obrien_kaiser.csv", comment="#")
    long = wide.melt(id_vars=["id", "treatment", "gender"], var_name="cell", value_name="value")
    long[["phase", "hour"]] = long["cell"].str.split(".", expand=True)
    return long.drop(columns="cell")


def read_ref(name: str, index: str = "effect") -> pd.DataFrame:
    return pd.read_csv(REFS / name, comment="#", dtype=str).set_index(index)


def check_printed(ours: pd.Series, printed: pd.Series, what: str, tol: float | None = None):
    """Each value agrees with the printed one to half a unit of its last printed digit (or tol)."""
    for effect, text in printed.dropna().items():
        if tol is None:
            mantissa, _, exp = text.lower().partition("e")
            decimals = len(mantissa.partition(".")[2])
            limit = 0.5 * 10.0 ** (int(exp or 0) - decimals) + 1e-12 * abs(float(text))
        else:
            limit = tol
        assert abs(ours[effect] - float(text)) <= limit, f"{what} {effect}: {ours[effect]} vs {text}"


# --- brute force: sums of squares from least-squares fits of the long data ------------------


def _basis(x: np.ndarray) -> np.ndarray:
    u, sv, _ = np.linalg.svd(x, full_matrices=False)
    return u[:, sv > sv[0] * 1e-10]


def _rss(y: np.ndarray, x: np.ndarray) -> tuple[float, int]:
    """Residual SS of y on the columns of x, and their rank."""
    q = _basis(x)
    fit = q.T @ y
    return float(y @ y - fit @ fit), q.shape[1]


def _sum_coded(codes: np.ndarray, n_levels: int) -> np.ndarray:
    return np.vstack([np.eye(n_levels - 1), -np.ones(n_levels - 1)])[codes]


def _product(columns: list[np.ndarray], n: int) -> np.ndarray:
    out = np.ones((n, 1))
    for c in columns:
        out = (out[:, :, None] * c[:, None, :]).reshape(n, -1)
    return out


def stratum_anova(data: pd.DataFrame, dv: str, subject: str, within, between, ss_type: int = 3) -> pd.DataFrame:
    """SS, df1, SS_error, df2 and F of every effect (complete data), by the least-squares fits above."""
    factors = [*between, *within]
    n = len(data)
    y = data[dv].to_numpy(float)
    coded = {f: _sum_coded(pd.factorize(data[f])[0], data[f].nunique()) for f in factors}
    terms = {
        t: _product([coded[f] for f in t], n)
        for k in range(len(factors) + 1)
        for t in itertools.combinations(factors, k)
    }
    full = np.hstack(list(terms.values()))
    subj = np.eye(data[subject].nunique())[pd.factorize(data[subject])[0]]
    rows = {}
    for t, cols in terms.items():
        if not t:
            continue
        if ss_type == 3:
            rest = np.hstack([c for s, c in terms.items() if s != t])
        else:
            rest = np.hstack([c for s, c in terms.items() if s != t and not set(t) <= set(s)])
        (rss_rest, r0), (rss_with, r1) = _rss(y, rest), _rss(y, np.hstack([rest, cols]))
        w = [f for f in within if f in t]
        base = np.hstack([full, subj]) if w else full
        error = _product([subj] + [coded[f] for f in w], n) if w else subj
        (rss_base, b0), (rss_err, b1) = _rss(y, base), _rss(y, np.hstack([base, error]))
        ss, sse, df1, df2 = rss_rest - rss_with, rss_base - rss_err, r1 - r0, b1 - b0
        rows[":".join([f for f in between if f in t] + w)] = dict(
            SS=ss, df1=df1, SS_error=sse, df2=df2, F=(ss / df1) / (sse / df2)
        )
    return pd.DataFrame(rows).T
