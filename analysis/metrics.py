"""Ratings held against objective artifact metrics per stimulus: the correlation table (figure: report.py).

Metrics table (as `morphlab stimuli validate` writes it): a CSV with a `stimulus` column (the ids of
the tidy responses) and numeric metric columns in their own units; columns that are entirely
non-numeric (e.g. a method or file name) are carried but not correlated. Or a built stimulus set (its folder
or its manifest.json): the metrics the build stored with each movie (``metrics`` of each entry), read through
the set contract `morphlab.manifest`. For each scale, ratings are
averaged per stimulus over participants (and parts), then Pearson's r and Spearman's rho with each
metric are computed across the stimuli of each block that both tables share.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from morphlab import manifest
from morphlab.analysis import responses as rsp
from morphlab.analysis.csvfile import numbers, read_cells, stripped
from morphlab.errors import InputError

MIN_STIMULI = 3  # fewer shared stimuli give no correlation (NaN)


def read_metrics(path: str | Path) -> pd.DataFrame:
    """Read a per-stimulus metrics CSV, or the metrics of a built set (its folder or manifest.json); InputError
    names the line and column (the manifest entry and metric) of a bad cell."""
    path = Path(path)
    if path.is_dir() or path.name == manifest.MANIFEST:
        return set_metrics(path if path.is_dir() else path.parent)
    sheet = read_cells(path, "metrics file", ("stimulus",))
    raw = stripped(sheet.frame)
    if "stimulus" not in raw.columns:
        raise InputError(path, "header", f"expected a 'stimulus' column, found {', '.join(raw.columns)}")
    if raw.empty:
        raise InputError(path, None, "no stimulus rows after the header")
    dup = np.flatnonzero(raw["stimulus"].duplicated().to_numpy())
    if len(dup):
        raise InputError(
            path,
            f"{sheet.where[dup[0]]}, column 'stimulus'",
            f"expected one row per stimulus, found {raw['stimulus'].iloc[dup[0]]!r} again",
        )
    out = raw[["stimulus"]].copy()
    for col in raw.columns.drop("stimulus"):
        cells = raw[col]
        num = numbers(cells, sheet.decimal)
        bad = num.isna() & (cells != "") & ~cells.str.lower().isin(("nan", "na"))
        if bad.all():
            out[col] = cells  # a label column, not a metric
            continue
        if bad.any():
            i = np.flatnonzero(bad.to_numpy())[0]
            raise InputError(path, f"{sheet.where[i]}, column '{col}'", f"expected a number, found {cells.iloc[i]!r}")
        out[col] = num
    if not metric_columns(out):
        raise InputError(path, "header", "expected at least one numeric metric column besides 'stimulus'")
    return out


def set_metrics(folder: Path) -> pd.DataFrame:
    """The metrics table of a built set: one row per movie (stimulus, method, then each stored metric)."""
    sset = manifest.read_set(folder, verify=False)
    source = folder / manifest.MANIFEST
    rows = []
    for entry in sset.stimuli.values():
        stored = entry.data.get("metrics") or {}
        if not isinstance(stored, dict):
            raise InputError(source, f"stimulus {entry.id}.metrics", f"expected a table of metrics, found {stored!r}")
        row: dict[str, str | float] = {"stimulus": entry.id, "method": entry.method}
        for name, value in stored.items():
            where = f"stimulus {entry.id}.metrics.{name}"
            if name in row:
                raise InputError(source, where, f"expected a metric name other than {name!r}")
            if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))):
                raise InputError(source, where, f"expected a number (or null), found {value!r}")
            row[name] = np.nan if value is None else float(value)
        rows.append(row)
    out = pd.DataFrame(rows)
    if not metric_columns(out):
        raise InputError(source, None, "expected stored metrics in the entries (a set built by morphlab stimuli build)")
    return out


def metric_columns(metrics: pd.DataFrame) -> list[str]:
    return [c for c in metrics.columns if c != "stimulus" and pd.api.types.is_float_dtype(metrics[c])]


def stimulus_means(data: pd.DataFrame, scales) -> pd.DataFrame:
    """Mean rating per stimulus (over participants and parts) for each scale: stimulus, block, scale, mean, n."""
    rows = rsp.ratings(data)
    rows = rows[rows["scale"].isin(scales)]
    return (
        rows.groupby(["block", "stimulus", "scale"], sort=False, observed=True)["value"]
        .agg(mean="mean", n="count")
        .reset_index()
    )


def correlation_table(means: pd.DataFrame, metrics: pd.DataFrame) -> pd.DataFrame:
    """Pearson and Spearman correlations of stimulus means with each metric, per block and scale
    (blocks are kept apart: a kata and a gait movie are not rated on a common footing)."""
    joined = means.merge(metrics, on="stimulus", how="inner")
    out = []
    for (block, scale), part in joined.groupby(["block", "scale"], sort=False):
        for metric in metric_columns(metrics):
            ok = part[metric].notna()
            x, y = part.loc[ok, metric].to_numpy(), part.loc[ok, "mean"].to_numpy()
            row: dict[str, object] = dict(
                block=block,
                scale=scale,
                metric=metric,
                n=len(x),
                pearson_r=np.nan,
                pearson_p=np.nan,
                spearman_rho=np.nan,
                spearman_p=np.nan,
            )
            if len(x) >= MIN_STIMULI and np.ptp(x) > 0 and np.ptp(y) > 0:
                r = stats.pearsonr(x, y)
                rho = stats.spearmanr(x, y)
                row.update(pearson_r=r.statistic, pearson_p=r.pvalue, spearman_rho=rho.statistic, spearman_p=rho.pvalue)
            out.append(row)
    return pd.DataFrame(
        out, columns=["block", "scale", "metric", "n", "pearson_r", "pearson_p", "spearman_rho", "spearman_p"]
    )


def unmatched_stimuli(means: pd.DataFrame, metrics: pd.DataFrame) -> list[str]:
    """Rated stimuli that the metrics table lacks."""
    return sorted(set(means["stimulus"]) - set(metrics["stimulus"]))
