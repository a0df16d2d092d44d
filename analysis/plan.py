"""Analysis plans: a TOML file (protocols/paper_analysis.toml) -> typed specs, and running them.

A plan holds ANOVAs (a block and a scale of the tidy responses, within and between factors), post-hoc
comparisons of one level against the others, free-report keyword rules, the scales held against
stimulus metrics and what to leave out ([exclude]: participants, rows or participants by rule, movie showings
whose timing was flagged; applied by analysis/exclusions.py). The file's schema is morphlab.schema.plan: every
bad field is an InputError naming the plan file and the field; every column the plan names but the data lack is
an InputError naming the data file, the column and the plan field.
"""

from __future__ import annotations

import itertools
import re
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from morphlab.analysis import free_reports as fr
from morphlab.analysis import metrics as mx
from morphlab.analysis import responses as rsp
from morphlab.analysis.engine import AnovaResult, anova
from morphlab.analysis.exclusions import Data, Selection, as_data, leave_out
from morphlab.analysis.free_reports import Category, FreeReportSpec
from morphlab.analysis.posthoc import adjust_p, pairwise_tests
from morphlab.errors import InputError, load_toml
from morphlab.schema.core import field_path, validate
from morphlab.schema.plan import (
    FIGURE_METRICS,
    AnovaTable,
    ExcludeTable,
    FreeReportsTable,
    PlanDocument,
    PosthocTable,
)


@dataclass(frozen=True)
class AnovaSpec:
    id: str
    title: str
    block: str
    scale: str
    within: tuple[str, ...]
    between: tuple[str, ...] = ()
    paper: str = ""
    where: str = ""  # the spec's place in the plan file, for messages


@dataclass(frozen=True)
class PosthocSpec:
    """Paired comparisons of `reference` against every other level of `factor`, on an ANOVA's data."""

    id: str
    title: str
    anova: str
    factor: str
    reference: str
    padjust: str = "holm"
    paper: str = ""
    where: str = ""


@dataclass(frozen=True)
class MetricsSpec:
    """[metrics]: the rating scales held against the metrics file; `figure`: the metric columns plotted."""

    scales: tuple[str, ...]
    figure: tuple[str, ...] = tuple(FIGURE_METRICS)


@dataclass(frozen=True)
class ExcludeRule:
    """exclude.rules[i]: rows whose `column` lies below `below` or above `above`, or equals one of `equals`; at
    level "participant" such a row leaves out its whole participant."""

    column: str
    below: float | None = None
    above: float | None = None
    equals: tuple[str | float, ...] = ()
    level: str = "row"
    reason: str = ""
    where: str = ""  # "exclude.rules[0]"

    def describe(self) -> str:
        """The condition in words, e.g. "rt_s below 0.2 or above 30"."""
        if self.equals:
            cond = f"{self.column} equals {' or '.join(repr(v) for v in self.equals)}"
        else:
            bounds = [f"below {v:g}" for v in (self.below,) if v is not None]
            bounds += [f"above {v:g}" for v in (self.above,) if v is not None]
            cond = f"{self.column} {' or '.join(bounds)}"
        return cond + (f" ({self.reason})" if self.reason else "")


@dataclass(frozen=True)
class ExcludeSpec:
    """[exclude]: participants left out by id, rules over columns, and whether to leave out the answers of movie
    showings whose timing was flagged (the session database's trials.timing_flag, or a timing_flag column)."""

    participants: tuple[str, ...] = ()
    flagged_trials: bool = False
    rules: tuple[ExcludeRule, ...] = ()


@dataclass(frozen=True)
class Plan:
    name: str
    source: str
    anovas: tuple[AnovaSpec, ...]
    posthocs: tuple[PosthocSpec, ...] = ()
    free_reports: FreeReportSpec | None = None
    metrics: MetricsSpec | None = None
    levels: dict[str, tuple[str, ...]] = field(default_factory=dict)
    subject: str = "participant"
    ss_type: int = 3
    unknown_levels: str = "error"
    exclude: ExcludeSpec = ExcludeSpec()

    def known_levels(self) -> dict[str, set[str]]:
        """The block and scale levels the plan knows: those it analyses, plus any listed under [levels]."""
        scales = {a.scale for a in self.anovas} | {rsp.FREE_REPORT} | set(self.metrics.scales if self.metrics else ())
        return {
            "block": {a.block for a in self.anovas} | set(self.levels.get("block", ())),
            "scale": scales | set(self.levels.get("scale", ())),
        }


# --- reading -------------------------------------------------------------------------------


def read_plan(path: str | Path) -> Plan:
    """Read and check an analysis plan TOML file.

    Parameters
    ----------
    path : str or Path
        The plan (format: the comments of protocols/paper_analysis.toml and analysis/README.md; schema:
        morphlab.schema.plan).

    Returns
    -------
    Plan
        Typed specs; every bad field is an InputError naming the file and the field.

    Examples
    --------
    >>> from morphlab.resources import protocol_file
    >>> plan = read_plan(protocol_file("paper_analysis.toml"))
    >>> plan.anovas[0].id, plan.anovas[0].within, plan.unknown_levels
    ('kata_naturalness', ('method',), 'error')
    """
    path = Path(path)
    doc = load_toml(path)
    spec = validate(PlanDocument, doc, path)
    head, exclude = spec.plan, spec.exclude
    return Plan(
        name=head.name,
        source=str(path),
        anovas=tuple(_anova(a, field_path(("anova", i), doc)) for i, a in enumerate(spec.anova)),
        posthocs=tuple(_posthoc(p, field_path(("posthoc", i), doc)) for i, p in enumerate(spec.posthoc)),
        free_reports=None if spec.free_reports is None else _free_reports(spec.free_reports),
        metrics=None if spec.metrics is None else MetricsSpec(tuple(spec.metrics.scales), tuple(spec.metrics.figure)),
        levels={k: tuple(v) for k, v in spec.levels.items()},
        subject=head.subject,
        ss_type=head.ss_type,
        unknown_levels=head.unknown_levels,
        exclude=ExcludeSpec() if exclude is None else _exclude(exclude, doc),
    )


def _anova(a: AnovaTable, where: str) -> AnovaSpec:
    return AnovaSpec(
        id=a.id,
        title=a.title or a.id,
        block=a.block,
        scale=a.scale,
        within=tuple(a.within),
        between=tuple(a.between),
        paper=a.paper,
        where=where,
    )


def _posthoc(p: PosthocTable, where: str) -> PosthocSpec:
    return PosthocSpec(
        id=p.id,
        title=p.title or p.id,
        anova=p.anova,
        factor=p.factor,
        reference=p.reference,
        padjust=p.padjust,
        paper=p.paper,
        where=where,
    )


def _free_reports(f: FreeReportsTable) -> FreeReportSpec:
    categories = []
    for cid, c in f.categories.items():
        words = {lang: tuple(getattr(c, lang)) for lang in ("en", "de") if lang in c.model_fields_set}  # as written
        categories.append(Category(cid, c.label or cid, words, c.paper))
    return FreeReportSpec(tuple(categories), group=f.group, by=f.by, negations=tuple(f.negations))


def _exclude(e: ExcludeTable, doc: dict) -> ExcludeSpec:
    rules = tuple(
        ExcludeRule(
            column=r.column,
            below=r.below,
            above=r.above,
            equals=tuple(r.equals or ()),
            level=r.level,
            reason=r.reason,
            where=field_path(("exclude", "rules", i), doc),
        )
        for i, r in enumerate(e.rules)
    )
    return ExcludeSpec(participants=tuple(e.participants), flagged_trials=e.flagged_trials, rules=rules)


# --- checking a plan against data ----------------------------------------------------------


def check_columns(plan: Plan, data: pd.DataFrame, source: str | Path) -> None:
    """Every column the plan names must be in the data (InputError naming column and plan field)."""
    named = [(plan.subject, "[plan].subject")]
    for a in plan.anovas:
        named += [(c, f"{a.where}.within") for c in a.within] + [(c, f"{a.where}.between") for c in a.between]
    if plan.free_reports:
        named += [(plan.free_reports.group, "[free_reports].group"), (plan.free_reports.by, "[free_reports].by")]
    for column, where in named:
        if column not in data.columns:
            raise InputError(
                source,
                f"column '{column}'",
                f"the plan {plan.source} ({where}) names column '{column}', which the data lack; "
                f"columns found: {', '.join(map(str, data.columns))}",
            )


def check_data(plan: Plan, data: pd.DataFrame, source: str | Path) -> None:
    """That the data have what the plan names, without running it: the columns, the levels (as unknown_levels
    says), rating rows of every analysed block and scale with a level on every factor cell (`select`), the post
    hoc references, and the factor levels listed under [levels] (InputError naming the data or the plan field).
    """
    check_columns(plan, data, source)
    unknown_levels(plan, data, source)
    for spec in plan.anovas:
        cells = select(spec, plan, data, source)
        for column in (*spec.within, *spec.between):
            absent = [v for v in plan.levels.get(column, ()) if v not in set(cells[column].astype(str))]
            if absent:
                raise InputError(
                    plan.source,
                    f"levels.{column}",
                    f"expected levels the data {source} have in {spec.id} ({spec.block}/{spec.scale}), found "
                    f"{', '.join(map(repr, absent))}, which no row has",
                )
        for post in (p for p in plan.posthocs if p.anova == spec.id):
            levels = sorted(set(cells[post.factor].astype(str)), key=_natural_key)
            if post.reference not in levels:
                raise InputError(
                    plan.source,
                    f"{post.where}.reference",
                    f"expected a level of {post.factor} in the data {source} ({', '.join(levels)}), found "
                    f"{post.reference!r}",
                )


def unknown_levels(plan: Plan, data: pd.DataFrame, source: str | Path) -> tuple[pd.DataFrame, list[str], dict]:
    """Rows whose block, scale or ANOVA factor level the plan does not know, under [plan].unknown_levels.

    Known: the blocks and scales the plan analyses (or lists under [levels].block / .scale), the free-report
    scale, and for a factor with a [levels] list the levels listed there (a factor without a list accepts any
    level). "error" raises an InputError naming the level, the participants and the fix; "drop" leaves such rows
    out; "keep" keeps them (unknown blocks and scales are then simply not analysed). Returns the data to analyse,
    notes, and per participant the unknown levels found in their rows (the reason they may lack cells).
    """
    known = plan.known_levels()
    checks = [(np.ones(len(data), bool), col, known[col], f"[levels].{col}") for col in ("block", "scale")]
    for spec in plan.anovas:
        rows = ((data["block"] == spec.block) & (data["scale"] == spec.scale)).to_numpy()
        checks += [
            (rows, col, set(plan.levels[col]), f"[levels].{col}")
            for col in (*spec.within, *spec.between)
            if plan.levels.get(col)
        ]
    found: dict[tuple[str, str], tuple[np.ndarray, set[str], str]] = {}  # (column, level) -> rows, known, field
    for rows, col, levels, field_name in checks:
        values = data[col].astype(str).to_numpy()
        unknown = rows & ~np.isin(values, list(levels))
        for level in dict.fromkeys(values[unknown]):
            hit, known_levels, _ = found.get((col, level), (np.zeros(len(data), bool), set(), field_name))
            found[(col, level)] = (hit | (unknown & (values == level)), known_levels | levels, field_name)
    leave_out = np.zeros(len(data), bool)
    notes, reasons = [], {}
    for (col, level), (hit, levels, field_name) in found.items():
        who = sorted(set(data.loc[hit, plan.subject].astype(str)))
        first = data[hit].iloc[0]
        rows_text = f"{int(hit.sum())} row(s) of participant(s) {', '.join(who[:5])}{', ...' if len(who) > 5 else ''}"
        if plan.unknown_levels == "error":
            raise InputError(
                source,
                f"column '{col}'",
                f"unknown {col} level {level!r} in {rows_text} (first: trial {first['trial']}, stimulus "
                f"{first['stimulus']!r}); the plan {Path(plan.source).name} knows {', '.join(sorted(levels))}. "
                f"Correct the data, add the level to {field_name} of the plan, or set [plan].unknown_levels = "
                '"drop" to leave such rows out',
            )
        for w in who:
            reasons.setdefault(w, []).append(f"{col} {level!r}")
        if plan.unknown_levels == "drop":
            leave_out |= hit
            notes.append(f"left out {rows_text} with the {col} level {level!r}, which the plan does not know")
        elif col in ("block", "scale"):  # "keep": factor levels are noted per analysis (level_notes)
            notes.append(f"not analysed: {rows_text} with the {col} level {level!r}, which the plan does not know")
    return (data[~leave_out] if leave_out.any() else data), notes, reasons


def select(spec: AnovaSpec, plan: Plan, data: pd.DataFrame, source: str | Path) -> pd.DataFrame:
    """One value per subject and design cell: the spec's rating rows averaged over the showings of each movie
    (column repetition, where present), then over the movies of each cell."""
    rows = data[(data["block"] == spec.block) & (data["scale"] == spec.scale)]
    if rows.empty:
        rated = rsp.ratings(data)
        pairs = sorted(set(zip(rated["block"], rated["scale"], strict=True)))
        raise InputError(
            source,
            None,
            f"the plan {plan.source} ({spec.where}) analyses block '{spec.block}', "
            f"scale '{spec.scale}'; the data have no such ratings (block/scale found: "
            f"{', '.join('/'.join(p) for p in pairs)})",
        )
    keys = [plan.subject, *spec.between, *spec.within]
    for col in keys:
        empty = rows[col].isna() | (rows[col].astype(str).str.strip() == "")
        if empty.any():
            who = sorted(set(rows.loc[empty, plan.subject].astype(str)))
            raise InputError(
                source,
                f"column '{col}'",
                f"the plan {plan.source} ({spec.where}) uses '{col}' as a "
                f"factor; expected a level on every row of block '{spec.block}', scale '{spec.scale}', "
                f"found {int(empty.sum())} empty (participant(s) {', '.join(who[:5])}"
                f"{', ...' if len(who) > 5 else ''})",
            )
    # two steps, so that each movie counts once in its cell however often it was shown: a participant's ratings
    # of one movie and part averaged over its showings (repetition), then the movies of a cell averaged
    movie = list(dict.fromkeys([*keys, "stimulus", "part"]))
    per_movie = rows.groupby(movie, sort=False, observed=True)["value"].mean().reset_index()
    return per_movie.groupby(keys, sort=False, observed=True)["value"].mean().reset_index()


def level_order(plan: Plan, column: str, present) -> list[str]:
    """The plan's display order for a column's levels, then any others in natural order ("2" before "10")."""
    present = list(dict.fromkeys(present))
    listed = [v for v in plan.levels.get(column, ()) if v in present]
    return listed + sorted((v for v in present if v not in listed), key=_natural_key)


def in_level_order(plan: Plan, frame: pd.DataFrame, columns) -> pd.DataFrame:
    """The rows sorted by the plan's level order of `columns` (those present), stably: the rows of one level
    keep their order."""
    columns = [c for c in columns if c in frame.columns]
    if frame.empty or not columns:
        return frame
    rank = {c: {v: i for i, v in enumerate(level_order(plan, c, frame[c].astype(str)))} for c in columns}
    keys = pd.DataFrame({c: frame[c].astype(str).map(rank[c]).to_numpy() for c in columns})
    order = np.lexsort([keys[c].to_numpy() for c in reversed(columns)])
    return frame.iloc[order].reset_index(drop=True)


def _natural_key(text: str) -> list:
    return [
        (0, float(part), "") if i % 2 else (1, 0.0, part) for i, part in enumerate(re.split(r"(\d+(?:\.\d+)?)", text))
    ]


def level_notes(plan: Plan, spec: AnovaSpec, cells: pd.DataFrame) -> list[str]:
    """Plan levels an analysis's data lack, and data levels the plan does not list (naming mismatches)."""
    notes = []
    for column in (*spec.within, *spec.between):
        listed = plan.levels.get(column)
        if not listed:
            continue
        present = set(cells[column].astype(str))
        absent = [v for v in listed if v not in present]
        extra = sorted(present - set(listed))
        if absent:
            notes.append(f"{spec.id}: the plan lists {column} level(s) {', '.join(absent)} that the data lack")
        if extra:
            notes.append(f"{spec.id}: the data have {column} level(s) {', '.join(extra)} that the plan does not list")
    return notes


# --- descriptive statistics ----------------------------------------------------------------


def cell_summary(cells: pd.DataFrame, factors: list[str], dv: str = "value") -> pd.DataFrame:
    """Mean, SD, n and 95% t confidence interval of the subjects' cell values for each factor combination, in
    the factors' level order (categorical factors: their categories' order, the plan's; never the data's)."""
    g = cells.groupby(factors, sort=True, observed=True)[dv]
    out = g.agg(mean="mean", sd="std", n="count").reset_index()
    half = stats.t.ppf(0.975, np.maximum(out["n"] - 1, 1)) * out["sd"] / np.sqrt(out["n"])
    out["ci_low"], out["ci_high"] = out["mean"] - half, out["mean"] + half
    return out


# --- running -------------------------------------------------------------------------------


@dataclass(frozen=True)
class AnovaOutcome:
    spec: AnovaSpec
    result: AnovaResult
    cells: pd.DataFrame  # the ANOVA's input: one value per subject and design cell
    summary: pd.DataFrame  # per design cell: mean, sd, n, 95% CI of the subjects' values


@dataclass(frozen=True)
class PosthocOutcome:
    spec: PosthocSpec
    table: pd.DataFrame  # reference vs each other level: paired t, p_unc, p_corr, cohen_d


@dataclass(frozen=True)
class FreeReportOutcome:
    coded: pd.DataFrame  # keyword codes, one row per participant and movie
    shares: pd.DataFrame  # share of each group reporting each category (per coding)
    by_level: pd.DataFrame  # report counts per level of spec.by and group (per coding)
    manual: pd.DataFrame | None = None  # manual codes aligned to `coded`
    agreement: pd.DataFrame | None = None  # keyword vs manual: agreement and Cohen's kappa per category


@dataclass(frozen=True)
class MetricsOutcome:
    means: pd.DataFrame  # mean rating per stimulus and scale
    metrics: pd.DataFrame  # the metrics table as read
    correlations: pd.DataFrame  # scale x metric: n, Pearson r and p, Spearman rho and p
    unmatched: tuple[str, ...]  # rated stimuli missing from the metrics table
    figure: tuple[str, ...] = ()  # the plan's figure metrics that the metrics table has


@dataclass(frozen=True)
class Dropped:
    """A participant left out of one analysis, and why."""

    analysis: str
    participant: str
    reason: str


@dataclass(frozen=True)
class PlanResult:
    plan: Plan
    data_source: str
    simulated: bool
    participants: pd.DataFrame
    anovas: tuple[AnovaOutcome, ...]
    posthocs: tuple[PosthocOutcome, ...]
    free_reports: FreeReportOutcome | None
    metrics: MetricsOutcome | None
    notes: tuple[str, ...]
    dropped: tuple[Dropped, ...] = ()
    selection: Selection | None = None  # the data files, what was left out before the analyses, flagged showings
    repetitions: int = 1  # the most showings of one movie to one participant (column repetition)
    test_retest: pd.DataFrame | None = None  # with repetitions > 1: per block, scale and pair of showings

    @property
    def data_files(self) -> tuple[str, ...]:
        """Every data file analysed."""
        return self.selection.files if self.selection else (self.data_source,)

    def dropped_lines(self) -> list[str]:
        """One line per participant and reason, naming the analyses they were left out of."""
        grouped: dict[tuple[str, str], list[str]] = {}
        for d in self.dropped:
            grouped.setdefault((d.participant, d.reason), []).append(d.analysis)
        return [f"participant {p} left out of {', '.join(a)}: {r}" for (p, r), a in grouped.items()]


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
        One outcome per ANOVA and post hoc test, the free reports, the metrics, notes, ``selection`` (what was
        left out before the analyses, the flagged showings), the test-retest table with repeated showings, and
        ``dropped``: every participant left out of an analysis with the reason (no rows of its block and scale,
        a missing cell, rows with levels unknown to the plan).

    Examples
    --------
    >>> from morphlab.analysis.simulate import simulate_study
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
        cells = select(spec, plan, data, source)
        for col in (*spec.within, *spec.between):
            cells[col] = pd.Categorical(cells[col].astype(str), level_order(plan, col, cells[col].astype(str)))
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
        outcomes.append(AnovaOutcome(spec, result, kept, cell_summary(kept, [*spec.within, *spec.between])))
    by_id = {o.spec.id: o for o in outcomes}
    posthocs = tuple(_posthoc_vs_reference(p, by_id[p.anova].cells, plan, source) for p in plan.posthocs)
    held = _metrics(plan, data, metrics) if metrics is not None and plan.metrics else None
    if held is not None and len(held.figure) < len(plan.metrics.figure):
        absent = [c for c in plan.metrics.figure if c not in held.figure]
        notes.append(f"figure metrics ([metrics].figure) not in the metrics file: {', '.join(absent)}")
    return PlanResult(
        plan,
        source,
        rsp.is_simulated(data),
        fr.participants_of(data),
        tuple(outcomes),
        posthocs,
        _free(plan, data, coding) if plan.free_reports else None,
        held,
        tuple(dict.fromkeys(notes)),
        tuple(dropped),
        selection,
        repetitions,
        retest_table(plan, data) if repetitions > 1 else None,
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


def _dropped(spec: AnovaSpec, plan: Plan, cells: pd.DataFrame, incomplete, everyone, unknown) -> list[Dropped]:
    """The participants of the data an analysis lacks: no rows of its block and scale, or a missing cell."""
    out = []
    present = set(cells[plan.subject].astype(str))
    within = list(spec.within)
    combos = pd.MultiIndex.from_product([cells[f].cat.categories for f in within]) if within else None
    for who in everyone:
        if who not in present:
            reason = f"no {spec.block}/{spec.scale} ratings"
        elif who in map(str, incomplete):
            have = cells[cells[plan.subject].astype(str) == who]
            gaps = combos.difference(pd.MultiIndex.from_frame(have[within].astype(str))) if within else []
            shown = [", ".join(f"{f}={v!r}" for f, v in zip(within, c, strict=True)) for c in gaps[:3]]
            reason = f"no answer for {'; '.join(shown)}{f' and {len(gaps) - 3} more cells' if len(gaps) > 3 else ''}"
        else:
            continue
        if who in unknown:
            reason += f" (their rows with {', '.join(unknown[who])} are unknown to the plan)"
        out.append(Dropped(spec.id, who, reason))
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
    return PosthocOutcome(spec, mine.drop(columns=["at"]).reset_index(drop=True))


def _free(plan: Plan, data: pd.DataFrame, coding) -> FreeReportOutcome:
    spec = plan.free_reports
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
        coded, pd.concat(shares, ignore_index=True), pd.concat(by_level, ignore_index=True), manual, agreement
    )


def _metrics(plan: Plan, data: pd.DataFrame, path) -> MetricsOutcome:
    table = mx.read_metrics(path)
    rated = set(rsp.ratings(data)["scale"])
    absent = [s for s in plan.metrics.scales if s not in rated]
    if absent:
        raise InputError(
            plan.source,
            "metrics.scales",
            f"expected scales the data rate ({', '.join(sorted(rated))}), "
            f"found {', '.join(map(repr, absent))}, which has no rating rows",
        )
    means = mx.stimulus_means(data, plan.metrics.scales)
    return MetricsOutcome(
        means,
        table,
        mx.correlation_table(means, table),
        tuple(mx.unmatched_stimuli(means, table)),
        tuple(c for c in plan.metrics.figure if c in mx.metric_columns(table)),
    )
