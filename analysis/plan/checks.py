"""A plan held against tidy responses: the columns and levels it names, and the rows each analysis takes.

Every column the plan names but the data lack is an InputError naming the data file, the column and the plan field;
a level the plan does not know is handled as [plan].unknown_levels says (`unknown_levels`). An ANOVA takes one
value per subject and design cell (`select`); a mixed model takes every rating row (`trial_rows`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from morphlab.analysis import responses as rsp
from morphlab.analysis.plan.levels import natural_key
from morphlab.analysis.plan.spec import AnovaSpec, ModelSpec, Plan
from morphlab.errors import InputError


def check_columns(plan: Plan, data: pd.DataFrame, source: str | Path) -> None:
    """Every column the plan names must be in the data (InputError naming column and plan field)."""
    named = [(plan.subject, "plan.subject")]
    for a in plan.analyses:
        named += [(c, f"{a.where}.within") for c in a.within] + [(c, f"{a.where}.between") for c in a.between]
    named += [(m.stimulus, f"{m.where}.stimulus") for m in plan.models]
    if plan.free_reports:
        named += [(plan.free_reports.group, "free_reports.group"), (plan.free_reports.by, "free_reports.by")]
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
    says), rating rows of every analysed block and scale with a level on every factor cell (`select`,
    `trial_rows`), the post hoc references, and the factor levels listed under [levels] (InputError naming the
    data or the plan field).
    """
    check_columns(plan, data, source)
    unknown_levels(plan, data, source)
    for spec in plan.analyses:
        rows = select(spec, plan, data, source) if isinstance(spec, AnovaSpec) else trial_rows(spec, plan, data, source)
        for column in (*spec.within, *spec.between):
            absent = [v for v in plan.levels.get(column, ()) if v not in set(rows[column].astype(str))]
            if absent:
                raise InputError(
                    plan.source,
                    f"levels.{column}",
                    f"expected levels the data {source} have in {spec.id} ({spec.block}/{spec.scale}), found "
                    f"{', '.join(map(repr, absent))}, which no row has",
                )
        for post in (p for p in plan.posthocs if p.anova == spec.id):
            levels = sorted(set(rows[post.factor].astype(str)), key=natural_key)
            if post.reference not in levels:
                raise InputError(
                    plan.source,
                    f"{post.where}.reference",
                    f"expected a level of {post.factor} in the data {source} ({', '.join(levels)}), found "
                    f"{post.reference!r}",
                )


def unknown_levels(
    plan: Plan, data: pd.DataFrame, source: str | Path
) -> tuple[pd.DataFrame, list[str], dict[str, list[str]]]:
    """Rows whose block, scale or analysis factor level the plan does not know, under [plan].unknown_levels.

    Known: the blocks and scales the plan analyses (or lists under [levels].block / .scale), the free-report
    scale, and for a factor with a [levels] list the levels listed there (a factor without a list accepts any
    level; a mixed model's stimulus column is a random factor and accepts any). "error" raises an InputError
    naming the level, the participants and the fix; "drop" leaves such rows out; "keep" keeps them (unknown
    blocks and scales are then simply not analysed). Returns the data to analyse, notes, and per participant the
    unknown levels found in their rows (the reason they may lack cells).
    """
    known = plan.known_levels()
    checks = [(np.ones(len(data), bool), col, known[col], f"levels.{col}") for col in ("block", "scale")]
    for spec in plan.analyses:
        rows = ((data["block"] == spec.block) & (data["scale"] == spec.scale)).to_numpy()
        checks += [
            (rows, col, set(plan.levels[col]), f"levels.{col}")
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
    notes: list[str] = []
    reasons: dict[str, list[str]] = {}  # participant -> their rows' unknown levels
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
                f"Correct the data, add the level to {field_name} of the plan, or set plan.unknown_levels = "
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


def rating_rows(spec: AnovaSpec | ModelSpec, plan: Plan, data: pd.DataFrame, source: str | Path) -> pd.DataFrame:
    """The rating rows of the spec's block and scale, each with a level in every column the analysis groups by
    (the subject, the factors and a mixed model's stimulus; InputError naming the column otherwise)."""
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
    stimulus = [spec.stimulus] if isinstance(spec, ModelSpec) else []
    for col in dict.fromkeys([plan.subject, *spec.between, *spec.within, *stimulus]):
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
    return rows


def select(spec: AnovaSpec, plan: Plan, data: pd.DataFrame, source: str | Path) -> pd.DataFrame:
    """One value per subject and design cell: the spec's rating rows averaged over the showings of each movie
    (column repetition, where present), then over the movies of each cell."""
    rows = rating_rows(spec, plan, data, source)
    keys = [plan.subject, *spec.between, *spec.within]
    # two steps, so that each movie counts once in its cell however often it was shown: a participant's ratings
    # of one movie and part averaged over its showings (repetition), then the movies of a cell averaged
    movie = list(dict.fromkeys([*keys, "stimulus", "part"]))
    per_movie = rows.groupby(movie, sort=False, observed=True)["value"].mean().reset_index()
    return per_movie.groupby(keys, sort=False, observed=True)["value"].mean().reset_index()


def trial_rows(spec: ModelSpec, plan: Plan, data: pd.DataFrame, source: str | Path) -> pd.DataFrame:
    """A mixed model's input: every rating row of its block and scale (one per participant, stimulus, part and
    showing; nothing averaged), with the subject, stimulus, factor and value columns, checked by
    `check_stimuli`."""
    rows = rating_rows(spec, plan, data, source)
    columns = list(dict.fromkeys([plan.subject, spec.stimulus, *spec.factors, "value"]))
    rows = rows[columns].reset_index(drop=True)
    check_stimuli(spec, plan, rows, source)
    return rows


def check_stimuli(spec: ModelSpec, plan: Plan, rows: pd.DataFrame, source: str | Path) -> None:
    """That the stimulus variance of a mixed model can be told from its fixed effects: at least two stimuli, and
    not one stimulus per level of the factors that are constant within a stimulus (e.g. one movie per method:
    the stimulus intercepts would then be the method effects). InputError naming the plan's stimulus field."""
    stimuli = rows[spec.stimulus].astype(str)
    where = f"{spec.where}.stimulus"
    data = f"{spec.block}/{spec.scale} of the data {source}"
    if stimuli.nunique() < 2:
        raise InputError(
            plan.source,
            where,
            f"expected ratings of several stimuli (column '{spec.stimulus}') in {data}, found one "
            f"({stimuli.iloc[0]!r}): a stimulus variance needs several stimuli",
        )
    factors = list(spec.factors)
    per_stimulus = rows.groupby(stimuli, observed=True)[factors].nunique() if factors else pd.DataFrame()
    of_stimulus = [f for f in factors if (per_stimulus[f] == 1).all()]  # each stimulus has one level
    if not of_stimulus:
        return
    counts = rows.groupby([rows[f].astype(str) for f in of_stimulus], observed=True)[spec.stimulus].nunique()
    if (counts == 1).all():
        factor = " x ".join(of_stimulus)
        raise InputError(
            plan.source,
            where,
            f"expected several stimuli (column '{spec.stimulus}') per level of {factor} in {data}, found one "
            f"stimulus per level ({stimuli.nunique()} stimuli): the stimulus intercepts cannot be told from the "
            f'{factor} effect; give several stimuli per level, or analyse these ratings with model = "anova"',
        )
