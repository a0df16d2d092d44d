"""Free reports: keyword coding into artifact categories, manual coding import, Cohen's kappa, shares.

Keyword rule (one per category, from the plan's English and German word lists):
- text and keywords are normalised alike: case-folded (ß -> ss), umlauts written ae / oe / ue;
- a keyword matches where a word starts ("slid" matches "sliding", "slides"); a keyword written with a
  leading "*" matches anywhere, for German compounds ("*rutsch" matches "Fussrutschen"); spaces in a
  keyword match any run of white space;
- a match preceded in the same clause (no . , ; : ! ? between) by one of the plan's negation words,
  with at most two words between, does not count ("no foot sliding", "keine Kollision");
- a report is coded 1 for a category when it has more matches than negated matches.
The coding unit is a participant's report on one movie: (participant, block, stimulus); several
free-report rows for one movie are pooled.

Manual coding CSV (the human coder's sheet): columns participant, block, stimulus and one column per
category id holding 0 or 1; one row per coded movie report.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from morphlab.analysis.csvfile import read_cells, stripped
from morphlab.errors import InputError
from morphlab.responses import PARTICIPANT_FIELDS

UNIT = ("participant", "block", "stimulus")  # one coded report = one participant's report on one movie
_UMLAUTS = str.maketrans({"ä": "ae", "ö": "oe", "ü": "ue"})
_CLAUSE_BREAK = r".,;:!?"


@dataclass(frozen=True)
class Category:
    """An artifact category of the free reports with its keyword lists (one per language)."""

    id: str
    label: str
    words: dict[str, tuple[str, ...]]  # language -> keywords
    paper: str = ""  # what the paper reported for it

    @property
    def keywords(self) -> tuple[str, ...]:
        return tuple(w for ws in self.words.values() for w in ws)


@dataclass(frozen=True)
class FreeReportSpec:
    """The plan's free-report section: categories, the group column, the column for per-level counts."""

    categories: tuple[Category, ...]
    group: str = "group"
    by: str = "method"
    negations: tuple[str, ...] = ()


def normalise(text: str) -> str:
    """Case-fold, umlauts as ae/oe/ue (ß -> ss by case folding), white space collapsed."""
    return " ".join(text.casefold().translate(_UMLAUTS).split())


def keyword_pattern(keywords) -> str:
    """Regex alternation of keywords under the module's matching rule."""
    parts = []
    for word in keywords:
        anywhere = word.startswith("*")
        body = r"\s+".join(re.escape(w) for w in normalise(word.lstrip("*")).split())
        parts.append(body if anywhere else rf"\b{body}")
    return "(?:" + "|".join(parts) + ")"


def code_reports(reports: pd.DataFrame, spec: FreeReportSpec) -> pd.DataFrame:
    """Keyword coding of free-report rows: one row per (participant, block, stimulus), 0/1 per category.

    Parameters
    ----------
    reports : DataFrame
        Tidy free-report rows (columns UNIT, text, and spec.group / spec.by when present).
    spec : FreeReportSpec
        Categories with keyword lists and negations (the module doc gives the matching rule).

    Returns
    -------
    DataFrame
        The unit columns, the group and `by` columns, the pooled text, and one int column per category.

    Examples
    --------
    >>> import pandas as pd
    >>> spec = FreeReportSpec((Category("foot_sliding", "foot sliding", {"en": ("slid",), "de": ("*rutsch",)}),),
    ...                       negations=("no",))
    >>> reports = pd.DataFrame({"participant": ["P1", "P2", "P3"], "block": "kata", "stimulus": "kata_pca",
    ...                         "text": ["the feet slide", "no sliding at all", "Fussrutschen"]})
    >>> code_reports(reports, spec)["foot_sliding"].tolist()
    [1, 0, 1]
    """
    keep = list(dict.fromkeys([*UNIT, *(c for c in (spec.group, spec.by) if c in reports.columns)]))
    pooled = (
        reports.groupby(keep, sort=False, observed=True)["text"]
        .agg(lambda t: " | ".join(x for x in t if x))
        .reset_index()
    )
    text = pooled["text"].map(normalise)
    negation = (
        (
            rf"\b(?:{'|'.join(re.escape(normalise(n)) for n in spec.negations)})\b"
            rf"(?:[^\w{_CLAUSE_BREAK}]+\w+){{0,2}}?[^\w{_CLAUSE_BREAK}]+\w*?"
        )
        if spec.negations
        else None
    )
    for cat in spec.categories:
        pattern = keyword_pattern(cat.keywords)
        hits = text.str.count(pattern)
        if negation:
            hits = hits - text.str.count(negation + pattern)
        pooled[cat.id] = (hits > 0).astype(int)
    return pooled


def read_manual_coding(path: str | Path, spec: FreeReportSpec) -> pd.DataFrame:
    """Read a manual coding CSV (see module doc); InputError names the line, column, expected and found."""
    path = Path(path)
    sheet = read_cells(path, "manual coding file", UNIT)
    raw = stripped(sheet.frame)
    ids = [c.id for c in spec.categories]
    expected = [*UNIT, *ids]
    missing = [c for c in expected if c not in raw.columns]
    unknown = [c for c in raw.columns if c not in expected]
    if missing or unknown:
        raise InputError(
            path,
            "header",
            f"expected columns {', '.join(expected)}; "
            + (f"missing {', '.join(missing)}" if missing else "")
            + ("; " if missing and unknown else "")
            + (f"unknown {', '.join(unknown)}" if unknown else ""),
        )
    if raw.empty:
        raise InputError(path, None, "no coded reports after the header")
    for col in UNIT:
        empty = np.flatnonzero((raw[col] == "").to_numpy())
        if len(empty):
            raise InputError(path, f"{sheet.where[empty[0]]}, column '{col}'", "expected a non-empty value, found ''")
    for col in ids:
        bad = np.flatnonzero(~raw[col].isin(("0", "1")).to_numpy())
        if len(bad):
            raise InputError(
                path, f"{sheet.where[bad[0]]}, column '{col}'", f"expected 0 or 1, found {raw[col].iloc[bad[0]]!r}"
            )
    dup = np.flatnonzero(raw.duplicated(list(UNIT)).to_numpy())
    if len(dup):
        raise InputError(
            path,
            sheet.where[dup[0]],
            f"expected one row per {', '.join(UNIT)}; found {'/'.join(raw.loc[dup[0], list(UNIT)])} again",
        )
    return raw[expected].astype({c: int for c in ids})


def match_coding(keyword: pd.DataFrame, manual: pd.DataFrame, source: str | Path) -> pd.DataFrame:
    """Align manual codes to the keyword-coded reports; every report must be coded and vice versa."""
    merged = keyword[list(UNIT)].merge(manual, on=list(UNIT), how="outer", indicator=True)
    only_manual = merged[merged["_merge"] == "right_only"]
    if len(only_manual):
        raise InputError(
            source,
            "/".join(only_manual.iloc[0][list(UNIT)]),
            f"the manual coding has {len(only_manual)} report(s) that the response data lack "
            f"(first: participant/block/stimulus {'/'.join(only_manual.iloc[0][list(UNIT)])})",
        )
    only_data = merged[merged["_merge"] == "left_only"]
    if len(only_data):
        raise InputError(
            source,
            None,
            f"the manual coding lacks {len(only_data)} report(s) of the response data "
            f"(first: participant/block/stimulus {'/'.join(only_data.iloc[0][list(UNIT)])})",
        )
    return keyword[list(UNIT)].merge(manual, on=list(UNIT), how="left")


def cohen_kappa(a, b) -> float:
    """Cohen's kappa of two codings of the same items: (p_o - p_e) / (1 - p_e).

    Parameters
    ----------
    a, b : array_like, shape (n_items,)
        The two codings (any labels).

    Returns
    -------
    float
        Kappa; NaN when chance agreement p_e is 1 (both coders used one label only).

    Examples
    --------
    >>> round(cohen_kappa([1, 1, 0, 0, 1], [1, 0, 0, 0, 1]), 3)
    0.615
    """
    a, b = np.asarray(a), np.asarray(b)
    if a.shape != b.shape or a.ndim != 1 or len(a) == 0:
        raise ValueError(f"cohen_kappa: expected two equal-length 1-d codings, found {a.shape} and {b.shape}")
    labels, codes = np.unique(np.concatenate([a, b]), return_inverse=True)
    ca, cb = codes[: len(a)], codes[len(a) :]
    table = np.zeros((len(labels), len(labels)))
    np.add.at(table, (ca, cb), 1)
    table /= len(a)
    p_o = np.trace(table)
    p_e = table.sum(axis=1) @ table.sum(axis=0)
    return float("nan") if np.isclose(p_e, 1.0) else float((p_o - p_e) / (1 - p_e))


def agreement_table(keyword: pd.DataFrame, manual: pd.DataFrame, spec: FreeReportSpec) -> pd.DataFrame:
    """Per category: reports coded, positives by each coder, percent agreement and Cohen's kappa."""
    rows = []
    for cat in spec.categories:
        a, b = keyword[cat.id].to_numpy(), manual[cat.id].to_numpy()
        rows.append(
            dict(
                category=cat.id,
                label=cat.label,
                n_reports=len(a),
                keyword_positive=int(a.sum()),
                manual_positive=int(b.sum()),
                agreement=float(np.mean(a == b)),
                kappa=cohen_kappa(a, b),
            )
        )
    return pd.DataFrame(rows)


def share_table(
    coded: pd.DataFrame, participants: pd.DataFrame, spec: FreeReportSpec, coding: str = "keywords"
) -> pd.DataFrame:
    """Share of each group's participants who reported each category at least once (any movie).

    participants: one row per participant with the group column (every participant of the data, so
    those who wrote nothing count in the denominator).
    """
    groups = participants[["participant", spec.group]].drop_duplicates("participant")
    ids = [c.id for c in spec.categories]
    per_person = coded.groupby("participant", observed=True)[ids].max()
    per_person = groups.set_index("participant").join(per_person).fillna(0)
    rows = []
    for group, members in per_person.groupby(spec.group, sort=False, observed=True):
        for cat in spec.categories:
            k = int(members[cat.id].sum())
            rows.append(
                dict(
                    coding=coding,
                    group=group,
                    category=cat.id,
                    label=cat.label,
                    n_group=len(members),
                    n_reporting=k,
                    share=k / len(members),
                    paper=cat.paper,
                )
            )
    return pd.DataFrame(rows)


def by_level_table(coded: pd.DataFrame, spec: FreeReportSpec, coding: str = "keywords") -> pd.DataFrame:
    """Number of movie reports naming each category, per level of spec.by (e.g. method) and group."""
    ids = [c.id for c in spec.categories]
    keys = [k for k in (spec.by, spec.group) if k in coded.columns]
    counts = coded.groupby(keys, sort=False, observed=True)[ids].sum()
    counts.insert(0, "n_reports", coded.groupby(keys, sort=False, observed=True).size())
    out = counts.reset_index()
    out.insert(0, "coding", coding)
    return out


def participants_of(data: pd.DataFrame) -> pd.DataFrame:
    """One row per participant with the participant fields present."""
    cols = ["participant", *(c for c in PARTICIPANT_FIELDS if c in data.columns)]
    return data[cols].drop_duplicates("participant").reset_index(drop=True)
