"""Power by simulation: the share of simulated studies in which each ANOVA effect reaches p < alpha.

Effect sizes are given as a response model (analysis.simulate.ScaleModel: shifts per level in scale
points, subject and noise SDs, 5-point rounding); studies are simulated in batches of the same design
and analysed with the vectorised engine (analysis.engine.anova_batch). Each power comes with a 95%
Wilson interval for its binomial error; power_GG uses the Greenhouse-Geisser corrected p.
"""

from __future__ import annotations

import itertools
import numbers
from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd
from scipy import stats

from morphlab.analysis.engine import anova_batch
from morphlab.analysis.plan import Plan, level_order
from morphlab.analysis.simulate import (
    PAPER_SCALES,
    QUESTIONS,
    ScaleModel,
    check_seed,
    paper_participants,
    paper_stimuli,
    simulate_cells,
)
from morphlab.errors import InputError

CHUNK = 2500  # studies per engine call (bounds memory: CHUNK x subjects x cells floats)
MAX_SIMS = 1_000_000  # bounds the run time: 10,000 studies of the paper plan take about 1 s on one core


def wilson_interval(k: np.ndarray, n: int, level: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
    """Wilson score interval of a binomial proportion k/n."""
    z = stats.norm.ppf(0.5 + level / 2)
    p = np.asarray(k, float) / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return centre - half, centre + half


def simulate_power(
    model: ScaleModel,
    subjects: pd.DataFrame,
    within: Mapping[str, Sequence[str]],
    between: Sequence[str] = (),
    n_sims: int = 10_000,
    alpha: float = 0.05,
    seed: int = 0,
    cells: pd.DataFrame | None = None,
) -> pd.DataFrame:
    """Power of every effect of one design under `model`.

    subjects: one row per simulated subject with the between columns (and any column the model's
    effects name); within: factor -> levels (design cells: their product, first factor slowest).
    cells: the rated cells (e.g. movies x parts) with the within columns; each subject's ratings are
    averaged within a design cell, as `plan.select` does (default: one rated cell per design cell).
    Returns effect, df1, df2, n_sims, power, power_low, power_high, power_GG, median_F, mean_eta2_p.
    """
    names = list(within)
    design = pd.DataFrame(list(itertools.product(*within.values())), columns=names)
    cells = design if cells is None else cells
    sizes_w = tuple(len(v) for v in within.values())
    index = (
        np.ravel_multi_index(tuple(pd.Categorical(cells[f].astype(str), list(within[f])).codes for f in names), sizes_w)
        if names
        else np.zeros(len(cells), int)
    )
    average = np.zeros((len(cells), len(design)))
    average[np.arange(len(cells)), index] = 1.0
    average /= average.sum(axis=0, keepdims=True)  # rated cells -> design cell means
    codes = [pd.Categorical(subjects[b].astype(str)) for b in between]
    sizes = tuple(len(c.categories) for c in codes)
    groups = (
        np.ravel_multi_index(tuple(c.codes for c in codes), sizes) if between else np.zeros(len(subjects), int)
    ).astype(int)
    rng = np.random.default_rng(seed)
    parts = []
    for start in range(0, n_sims, CHUNK):
        values = simulate_cells(model, subjects, cells, min(CHUNK, n_sims - start), rng) @ average
        parts.append(
            anova_batch(values, groups, sizes_w, between_levels=sizes, within_names=names, between_names=list(between))
        )
    out = parts[0]
    p, p_gg = (np.concatenate([x[k] for x in parts]) for k in ("p", "p_GG"))
    f, eta = (np.concatenate([x[k] for x in parts]) for k in ("F", "eta2_p"))
    hits = (p < alpha).sum(axis=0)
    low, high = wilson_interval(hits, n_sims)
    return pd.DataFrame(
        {
            "effect": list(out["effects"]),
            "df1": out["df1"],
            "df2": out["df2"],
            "n_sims": n_sims,
            "power": hits / n_sims,
            "power_low": low,
            "power_high": high,
            "power_GG": (np.where(np.isnan(p_gg), p, p_gg) < alpha).mean(axis=0),
            "median_F": np.nanmedian(f, axis=0),
            "mean_eta2_p": np.nanmean(eta, axis=0),
        }
    )


def plan_power(
    plan: Plan,
    subjects: pd.DataFrame | None = None,
    scales: Mapping[tuple[str, str], ScaleModel] = PAPER_SCALES,
    n_sims: int = 10_000,
    alpha: float = 0.05,
    seed: int = 0,
) -> pd.DataFrame:
    """Power of every effect of every plan ANOVA whose block and scale the model covers.

    Parameters
    ----------
    plan : Plan
        From `read_plan`.
    subjects : DataFrame, optional
        E.g. the data's participants; the paper's 19 when None or when they lack a column the model or plan
        needs.
    scales : mapping
        (block, scale) -> ScaleModel: the effect sizes.
    n_sims : int
        Simulated studies per analysis, 1..MAX_SIMS.
    alpha : float
        Significance level.
    seed : int
        Seed (>= 0).

    Returns
    -------
    DataFrame
        One row per analysis and effect: effect, df1, df2, n_sims, power with its 95% Wilson interval,
        power_GG, median_F, mean_eta2_p, and `subjects` (whose participants were simulated).

    Examples
    --------
    >>> from morphlab.analysis.plan import read_plan
    >>> from morphlab.resources import protocol_file
    >>> power = plan_power(read_plan(protocol_file("paper_analysis.toml")), n_sims=200)
    >>> power.loc[0, "analysis"], power.loc[0, "effect"], int(power.loc[0, "df2"])
    ('kata_naturalness', 'group', 17)
    """
    if isinstance(n_sims, bool) or not isinstance(n_sims, numbers.Integral) or not 1 <= n_sims <= MAX_SIMS:
        raise InputError(
            "n_sims", None, f"expected a whole number of simulated studies 1..{MAX_SIMS:,}, found {n_sims!r}"
        )
    check_seed(seed)
    movies = paper_stimuli()
    needed = {c for m in scales.values() for c in m.effects if c not in movies.columns and c != "part"}
    needed |= {b for a in plan.anovas for b in a.between}
    label = f"data ({0 if subjects is None else len(subjects)})"
    if subjects is None or not needed <= set(subjects.columns):
        subjects, label = paper_participants(), "paper design (19)"
    tables = []
    for k, spec in enumerate(plan.anovas):
        model = scales.get((spec.block, spec.scale))
        if model is None:
            continue
        cells = movies[movies["block"] == spec.block].merge(
            pd.DataFrame({"part": QUESTIONS[(spec.block, spec.scale)]}), how="cross"
        )
        within = {f: level_order(plan, f, cells[f].astype(str)) for f in spec.within}
        table = simulate_power(model, subjects, within, spec.between, n_sims, alpha, seed + k, cells=cells)
        table.insert(0, "analysis", spec.id)
        tables.append(table.assign(subjects=label))
    if not tables:
        covered = ", ".join(f"{b}/{s}" for b, s in scales)
        raise InputError(
            plan.source,
            "anova",
            f"expected an ANOVA of a block and scale the power model covers ({covered}), found none",
        )
    return pd.concat(tables, ignore_index=True)
