"""`run_plan`: every analysis of a plan on checked tidy responses, after the exclusions."""

from __future__ import annotations

import itertools
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from morphlab.analysis import free_reports as fr
from morphlab.analysis import metrics as mx
from morphlab.analysis import responses as rsp
from morphlab.analysis.engine import anova
from morphlab.analysis.exclusions import Data, as_data, leave_out
from morphlab.analysis.plan.checks import check_columns, select, trial_rows, unknown_levels
from morphlab.analysis.plan.levels import as_ordered_factors, in_level_order, level_notes
from morphlab.analysis.plan.models import fit_model
from morphlab.analysis.plan.results import (
    AnovaOutcome,
    Dropped,
    FreeReportOutcome,
    MetricsOutcome,
    PlanResult,
    PosthocOutcome,
)
from morphlab.analysis.plan.spec import AnovaSpec, FreeReportSpec, MetricsSpec, ModelSpec, Plan, PosthocSpec
from morphlab.analysis.posthoc import adjust_p, pairwise_tests
from morphlab.errors import InputError


def cell_summary(cells: pd.DataFrame, factors: list[str], dv: str = "value") -> pd.DataFrame:
    """Mean, SD, n and 95% t confidence interval of the subjects' cell values for each factor combination, in
    the factors' level order (categorical factors: their categories' order, the plan's; never the data's)."""
    g = cells.groupby(factors, sort=True, observed=True)[dv]
    out = g.agg(mean="mean", sd="std", n="count").reset_index()
    half = stats.t.ppf(0.975, np.maximum(out["n"] - 1, 1)) * out["sd"] / np.sqrt(out["n"])
    out["ci_low"], out["ci_high"] = out["mean"] - half, out["mean"] + half
    return out


def run_plan(
    plan: Plan,
    data: pd.DataFrame | Data,
    source: str | Path,
    coding: str | Path | None = None,
    metrics: str | Path | None = None,
    include: Iterable[str] = (),
) -> PlanResult:
    """Run every analysis of the plan on checked tidy responses (`read_responses`), after leaving out what the
    defaults and the plan's [exclude] table leave out (`exclusions.leave_out`).

    Parameters
    ----------
    plan : Plan
        From `read_plan`.
    data : DataFrame or Data
        Tidy responses, or the files of `exclusions.read_data` (with their flagged movie showings; a DataFrame
        has them in a timing_flag column, if at all).
    source : str or Path
        Names the data in messages.
    coding : str or Path, optional
        Manual coding CSV of the free reports (compared with the keyword coding).
    metrics : str or Path, optional
        Per-stimulus metrics CSV (correlated with the plan's [metrics] scales).
    include : iterable of str
        What is left out by default but analysed here: "test", "simulated", "flagged" (`exclusions.INCLUDE`).

    Returns
    -------
    PlanResult
        One outcome per ANOVA (on cell means), mixed model (on every rating row) and post hoc test, the free
        reports, the metrics, notes, ``selection`` (what was left out before the analyses, the flagged showings),
        the test-retest table with repeated showings, and ``dropped``: every participant left out of an analysis
        with the reason (no rows of its block and scale, a missing cell of an ANOVA, rows with levels unknown to
        the plan).

    Examples
    --------
    >>> from morphlab.analysis.simulate import simulate_study
    >>> from morphlab.analysis.plan import read_plan
    >>> from morphlab.resources import protocol_file
    >>> res = run_plan(read_plan(protocol_file("paper_analysis.toml")), simulate_study(seed=1).responses, "sim")
    >>> res.anovas[0].result.table.set_index("effect").loc["method", ["df1", "df2"]].tolist(), res.dropped
    ([4.0, 68.0], ())
    """
    source = str(source)
    files = data if isinstance(data, Data) else as_data(data, source)
    data, selection = leave_out(plan, files, include)
    check_columns(plan, data, source)
    everyone = list(dict.fromkeys(data[plan.subject].astype(str)))
    data, notes, unknown = unknown_levels(plan, data, source)
    notes = [*files.notes, *notes]
    repetitions = int(data["repetition"].max()) if "repetition" in data.columns else 1
    dropped: list[Dropped] = []
    outcomes = []
    for spec in plan.anovas:
        cells = as_ordered_factors(plan, spec, select(spec, plan, data, source))
        notes += level_notes(plan, spec, cells)
        result = anova(
            cells,
            dv="value",
            within=spec.within,
            subject=plan.subject,
            between=spec.between,
            ss_type=plan.ss_type,
            source=f"{source} ({spec.id})",
        )
        notes += [f"{spec.id}: {n}" for n in result.notes]
        dropped += _dropped(spec, plan, cells, result.dropped_subjects, everyone, unknown)
        kept = cells[~cells[plan.subject].isin(result.dropped_subjects)]
        summary = cell_summary(kept, [*spec.within, *spec.between])
        outcomes.append(AnovaOutcome(spec=spec, result=result, cells=kept, summary=summary))
    models = []
    for model in plan.models:
        rows = as_ordered_factors(plan, model, trial_rows(model, plan, data, source))
        notes += level_notes(plan, model, rows)
        dropped += _dropped(model, plan, rows, (), everyone, unknown)
        models.append(fit_model(model, plan, rows, source))
    by_id = {o.spec.id: o for o in outcomes}
    posthocs = tuple(_posthoc_vs_reference(p, by_id[p.anova].cells, plan, source) for p in plan.posthocs)
    held = None
    if metrics is not None and plan.metrics is not None:
        held = _metrics(plan, plan.metrics, data, metrics)
        if len(held.figure) < len(plan.metrics.figure):
            absent = [c for c in plan.metrics.figure if c not in held.figure]
            notes.append(f"figure metrics (metrics.figure) not in the metrics file: {', '.join(absent)}")
    return PlanResult(
        plan=plan,
        data_source=source,
        simulated=rsp.is_simulated(data),
        participants=fr.participants_of(data),
        anovas=tuple(outcomes),
        models=tuple(models),
        posthocs=posthocs,
        free_reports=_free(plan, plan.free_reports, data, coding) if plan.free_reports is not None else None,
        metrics=held,
        notes=tuple(dict.fromkeys(notes)),
        dropped=tuple(dropped),
        selection=selection,
        repetitions=repetitions,
        test_retest=retest_table(plan, data) if repetitions > 1 else None,
    )


def retest_table(plan: Plan, data: pd.DataFrame) -> pd.DataFrame:
    """Agreement of a participant's ratings of one movie across its showings (column repetition).

    Per block and scale (in the plan's level order) and per pair of showings a < b: the pairs of ratings of one
    participant, movie and part in showings a and b (n), their Pearson r and p, Spearman rho, and the share of
    identical ratings. r and rho are NaN with fewer than three pairs or ratings that do not vary.
    """
    rated = rsp.ratings(data).dropna(subset=["value"])
    wide = rated.pivot_table(
        index=["block", "scale", "participant", "stimulus", "part"], columns="repetition", values="value",
        aggfunc="first", observed=True,
    )  # fmt: skip
    showings = sorted(int(r) for r in wide.columns)
    wide.columns = showings
    pairs = wide.reset_index()
    pairs = in_level_order(plan, pairs, ["block", "scale"])
    rows = []
    for (block, scale), part in pairs.groupby(["block", "scale"], sort=False):
        for a, b in itertools.combinations(showings, 2):
            both = part[[a, b]].dropna()
            x, y = both[a].to_numpy(float), both[b].to_numpy(float)
            varies = len(both) >= 3 and np.ptp(x) > 0 and np.ptp(y) > 0
            r, p = stats.pearsonr(x, y) if varies else (np.nan, np.nan)
            rho = stats.spearmanr(x, y)[0] if varies else np.nan
            rows.append(
                dict(block=block, scale=scale, repetition_a=a, repetition_b=b, n=len(both), pearson_r=float(r),
                     pearson_p=float(p), spearman_rho=float(rho),
                     identical=float(np.mean(x == y)) if len(both) else np.nan)
            )  # fmt: skip
    return pd.DataFrame(rows)


def _dropped(
    spec: AnovaSpec | ModelSpec, plan: Plan, cells: pd.DataFrame, incomplete, everyone, unknown
) -> list[Dropped]:
    """The participants of the data an analysis lacks: no rows of its block and scale, or (ANOVA) a missing
    cell."""
    out = []
    present = set(cells[plan.subject].astype(str))
    within = list(spec.within)
    combos = pd.MultiIndex.from_product([cells[f].cat.categories for f in within]) if within else None
    for who in everyone:
        if who not in present:
            reason = f"no {spec.block}/{spec.scale} ratings"
        elif who in map(str, incomplete):
            have = cells[cells[plan.subject].astype(str) == who]
            gaps: pd.MultiIndex | list[tuple[str, ...]] = (
                combos.difference(pd.MultiIndex.from_frame(have[within].astype(str))) if combos is not None else []
            )
            shown = [", ".join(f"{f}={v!r}" for f, v in zip(within, c, strict=True)) for c in gaps[:3]]
            reason = f"no answer for {'; '.join(shown)}{f' and {len(gaps) - 3} more cells' if len(gaps) > 3 else ''}"
        else:
            continue
        if who in unknown:
            reason += f" (their rows with {', '.join(unknown[who])} are unknown to the plan)"
        out.append(Dropped(analysis=spec.id, participant=who, reason=reason))
    return out


def _posthoc_vs_reference(spec: PosthocSpec, cells: pd.DataFrame, plan: Plan, source: str) -> PosthocOutcome:
    """Paired t-tests of the reference level against each other level, corrected over those tests."""
    levels = list(cells[spec.factor].cat.categories)
    if spec.reference not in levels:
        raise InputError(
            plan.source,
            f"{spec.where}.reference",
            f"expected a level of {spec.factor} in the data ({', '.join(levels)}), found {spec.reference!r}",
        )
    pairs = pairwise_tests(
        cells, dv="value", within=spec.factor, subject=plan.subject, padjust="none", source=f"{source} ({spec.id})"
    )
    mine = pairs[(pairs["A"] == spec.reference) | (pairs["B"] == spec.reference)].copy()
    flip = (mine["B"] == spec.reference).to_numpy()  # orient every row as reference minus other
    for a, b in (("A", "B"), ("mean_A", "mean_B"), ("n_A", "n_B")):
        mine.loc[flip, [a, b]] = mine.loc[flip, [b, a]].to_numpy()
    mine.loc[flip, ["T", "cohen_d"]] *= -1
    mine["p_corr"] = adjust_p(mine["p_unc"].to_numpy(), spec.padjust)
    mine["p_adjust"] = spec.padjust
    return PosthocOutcome(spec=spec, table=mine.drop(columns=["at"]).reset_index(drop=True))


def _free(plan: Plan, spec: FreeReportSpec, data: pd.DataFrame, coding) -> FreeReportOutcome:
    reports = rsp.free_reports(data)
    people = fr.participants_of(data)
    coded = fr.code_reports(reports, spec)
    codings = [("keywords", coded)]
    manual = agreement = None
    if coding is not None:
        sheet = fr.read_manual_coding(coding, spec)
        manual = fr.match_coding(coded, sheet, coding)
        manual = coded.drop(columns=[c.id for c in spec.categories]).merge(manual, on=list(fr.UNIT), how="left")
        agreement = fr.agreement_table(coded, manual, spec)
        codings.append(("manual", manual))
    # in the plan's level order (as the cell means), not in the data's
    shares = [in_level_order(plan, fr.share_table(c, people, spec, coding=k), ["group"]) for k, c in codings]
    by_level = [in_level_order(plan, fr.by_level_table(c, spec, coding=k), [spec.by, spec.group]) for k, c in codings]
    return FreeReportOutcome(
        coded=coded,
        shares=pd.concat(shares, ignore_index=True),
        by_level=pd.concat(by_level, ignore_index=True),
        manual=manual,
        agreement=agreement,
    )


def _metrics(plan: Plan, spec: MetricsSpec, data: pd.DataFrame, path) -> MetricsOutcome:
    table = mx.read_metrics(path)
    rated = set(rsp.ratings(data)["scale"])
    absent = [s for s in spec.scales if s not in rated]
    if absent:
        raise InputError(
            plan.source,
            "metrics.scales",
            f"expected scales the data rate ({', '.join(sorted(rated))}), "
            f"found {', '.join(map(repr, absent))}, which has no rating rows",
        )
    means = mx.stimulus_means(data, spec.scales)
    return MetricsOutcome(
        means=means,
        metrics=table,
        correlations=mx.correlation_table(means, table),
        unmatched=tuple(mx.unmatched_stimuli(means, table)),
        figure=tuple(c for c in spec.figure if c in mx.metric_columns(table)),
    )
