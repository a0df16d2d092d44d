"""The order of a column's levels in tables and figures: the plan's [levels] lists, then natural order."""

from __future__ import annotations

import re

import numpy as np
import pandas as pd

from morphlab.analysis.plan.spec import AnovaSpec, ModelSpec, Plan


def natural_key(text: str) -> list:
    """Sort key that orders the numbers in a text by value ("2" before "10")."""
    return [
        (0, float(part), "") if i % 2 else (1, 0.0, part) for i, part in enumerate(re.split(r"(\d+(?:\.\d+)?)", text))
    ]


def level_order(plan: Plan, column: str, present) -> list[str]:
    """The plan's display order for a column's levels, then any others in natural order ("2" before "10")."""
    present = list(dict.fromkeys(present))
    listed = [v for v in plan.levels.get(column, ()) if v in present]
    return listed + sorted((v for v in present if v not in listed), key=natural_key)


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


def as_ordered_factors(plan: Plan, spec: AnovaSpec | ModelSpec, frame: pd.DataFrame) -> pd.DataFrame:
    """`frame` with the spec's factor columns as Categoricals in the plan's level order (the order of every table
    and figure, and the coding order of the mixed models)."""
    out = frame.copy()
    for col in (*spec.within, *spec.between):
        out[col] = pd.Categorical(out[col].astype(str), level_order(plan, col, out[col].astype(str)))
    return out


def level_notes(plan: Plan, spec: AnovaSpec | ModelSpec, cells: pd.DataFrame) -> list[str]:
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
