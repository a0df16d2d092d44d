"""Model terms and model matrices of the mixed models, with R's coding rules (sum-to-zero contrasts).

The fixed part is a list of factor terms: `"group * method"`, `"group + method + group:method"` or
`["group", "method", "group:method"]` (`a * b` expands to every main effect and interaction of a and b; terms are
ordered by degree, then by first appearance, as R's `terms()` orders them). Every fixed variable is a factor; an
intercept is always in the model. The random part is written as in lme4, e.g.
`"(1 | participant) + (1 + method | participant) + (1 | stimulus:method)"`: a list of effects before `|`
(`1`, `0`, factor terms) and a grouping factor after it (a column, or `a:b` for the combinations of two).

Coding (R's `model.matrix` with `options(contrasts = c("contr.sum", "contr.poly"))`): a factor of a term is coded
by sum-to-zero contrasts (k - 1 columns named `<factor>1` ... `<factor>k-1`, the last level coded -1) when the term
without it is in the model (the intercept counting as the empty term), and by one indicator column per level
(`<factor><level>`) otherwise; interaction columns are products, the first factor varying fastest. Levels are
the categories of a pandas Categorical (in their order), otherwise the sorted distinct values, observed ones only.
Rows with a missing value in any model column are dropped.
"""

from __future__ import annotations

import itertools
import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from morphlab.errors import InputError

CONTRASTS = "sum-to-zero (contr.sum: the last level is coded -1; the intercept is the unweighted grand mean)"

Term = tuple[str, ...]  # the factors of a term; () is the intercept


@dataclass(frozen=True)
class RandomTerm:
    """One `(effects | group)` term: the effect terms, whether it has an intercept, the grouping columns."""

    effects: tuple[Term, ...]
    intercept: bool
    group: tuple[str, ...]

    @property
    def group_name(self) -> str:
        return ":".join(self.group)


@dataclass(frozen=True)
class Factors:
    """The levels of every factor of a model (in coding order) and the rows' level codes."""

    levels: dict[str, tuple[str, ...]]
    codes: dict[str, np.ndarray]


def term_label(term: Term) -> str:
    return ":".join(term) if term else "(Intercept)"


def _split_terms(text: str, source: str, where: str | None) -> list[Term]:
    """Terms of one `a * b + c:d` expression, in written order (with `*` expanded)."""
    out: list[Term] = []
    for piece in (p.strip() for p in text.split("+")):
        if not piece:
            raise InputError(source, where, f"expected terms joined by '+', found an empty term in {text!r}")
        if "*" in piece:
            names = [n.strip() for n in piece.split("*")]
            if not all(names) or any(":" in n for n in names):
                raise InputError(source, where, f"expected 'a * b', found {piece!r}")
            out.extend(c for r in range(1, len(names) + 1) for c in itertools.combinations(names, r))
        else:
            names = [n.strip() for n in piece.split(":")]
            if not all(names):
                raise InputError(source, where, f"expected a factor name or 'a:b', found {piece!r}")
            out.append(tuple(names))
    return out


def order_terms(terms: Sequence[Term]) -> tuple[Term, ...]:
    """R's term order: unique terms by degree, then by first appearance; factors within a term in the order
    in which they first appear anywhere."""
    first: dict[str, int] = {}
    for term in terms:
        for name in term:
            first.setdefault(name, len(first))
    seen: dict[frozenset, Term] = {}
    for term in terms:
        if len(set(term)) != len(term):
            raise InputError("fixed", None, f"a factor appears twice in the term {':'.join(term)!r}")
        seen.setdefault(frozenset(term), tuple(sorted(term, key=first.__getitem__)))
    return tuple(sorted(seen.values(), key=len))


def parse_fixed(fixed: str | Sequence[str], source: str = "fixed") -> tuple[Term, ...]:
    """The fixed terms of `fixed` (a formula right-hand side or a list of terms), intercept excluded."""
    texts = [fixed] if isinstance(fixed, str) else list(fixed)
    terms: list[Term] = []
    for text in texts:
        if not isinstance(text, str):
            raise InputError(source, None, f"expected terms as text, found {text!r}")
        if text.strip() in ("", "1"):
            continue
        terms.extend(_split_terms(text, source, None))
    return order_terms(terms)


_RANDOM = re.compile(r"\(([^()|]*)\|([^()|]*)\)")


def parse_random(random: str | Sequence[str], source: str = "random") -> tuple[RandomTerm, ...]:
    """The random terms of lme4-style text, e.g. `"(1 + cond | participant) + (1 | stimulus)"`."""
    texts = [random] if isinstance(random, str) else list(random)
    out: list[RandomTerm] = []
    for text in texts:
        if not isinstance(text, str):
            raise InputError(source, None, f"expected '(effects | group)' terms as text, found {text!r}")
        body = text.strip()
        if "(" not in body:
            body = f"({body})"
        matches = list(_RANDOM.finditer(body))
        rest = _RANDOM.sub("", body).replace("+", "").strip()
        if not matches or rest:
            raise InputError(source, None, f"expected terms like '(1 | participant) + (1 | stimulus)', found {text!r}")
        for m in matches:
            lhs, rhs = m.group(1).strip(), m.group(2).strip()
            group = tuple(g.strip() for g in rhs.split(":"))
            if not all(group):
                raise InputError(source, None, f"expected a grouping column after '|', found {m.group(0)!r}")
            pieces = [p.strip() for p in lhs.split("+")]
            intercept = "0" not in pieces and "-1" not in pieces
            effects = [p for p in pieces if p not in ("0", "1", "-1")]
            if not lhs or any(not p for p in pieces):
                raise InputError(
                    source, None, f"expected effects like '1' or '1 + cond' before '|', found {m.group(0)!r}"
                )
            terms = order_terms(_split_terms(" + ".join(effects), source, None)) if effects else ()
            if not terms and not intercept:
                raise InputError(source, None, f"the random term {m.group(0)!r} has no effect")
            out.append(RandomTerm(terms, intercept, group))
    if not out:
        raise InputError(source, None, "expected at least one random term, found none")
    return tuple(out)


def model_columns(fixed: Sequence[Term], random: Sequence[RandomTerm]) -> tuple[str, ...]:
    """Every data column the model uses (factors and grouping columns), each once."""
    names = [n for t in fixed for n in t]
    for r in random:
        names += [n for t in r.effects for n in t] + list(r.group)
    return tuple(dict.fromkeys(names))


def prepare(data, dv: str, columns: Sequence[str], source: str) -> tuple[pd.DataFrame, int]:
    """The rows of `data` with a value in dv and every model column (as R's na.omit), and how many were dropped."""
    if not isinstance(data, pd.DataFrame):
        raise InputError(source, None, f"expected a pandas DataFrame, found {type(data).__name__}")
    missing = [c for c in (dv, *columns) if c not in data.columns]
    if missing:
        raise InputError(
            source, "columns", f"expected columns {', '.join(map(repr, missing))}, found {list(data.columns)}"
        )
    frame = data[[dv, *columns]]
    y = pd.to_numeric(frame[dv], errors="coerce")
    bad = frame[dv].notna() & y.isna()
    if bad.any():
        row = bad.to_numpy().nonzero()[0][0]
        raise InputError(source, f"column {dv!r}, row {row + 1}", f"expected a number, found {frame[dv].iloc[row]!r}")
    if not np.isfinite(y.dropna().to_numpy(dtype=float)).all():
        raise InputError(source, f"column {dv!r}", "expected finite numbers, found inf")
    frame = frame.assign(**{dv: y})
    keep = frame.notna().all(axis=1).to_numpy()
    return frame[keep].reset_index(drop=True), int((~keep).sum())


def factor_levels(frame: pd.DataFrame, names: Sequence[str]) -> Factors:
    """Levels (observed ones, in category order or sorted) and integer codes of each factor column."""
    levels, codes = {}, {}
    for name in names:
        col = frame[name]
        if isinstance(col.dtype, pd.CategoricalDtype):
            observed = set(col.unique())
            values = [c for c in col.cat.categories if c in observed]
        else:
            try:
                values = sorted(col.unique())
            except TypeError:  # mixed types: sort by text
                values = sorted(col.unique(), key=str)
        index = {v: i for i, v in enumerate(values)}
        codes[name] = col.map(index).to_numpy(dtype=np.intp)
        levels[name] = tuple(str(v) for v in values)
    return Factors(levels, codes)


def _coding(k: int, contrast: bool) -> np.ndarray:
    """(k, k-1) contr.sum or (k, k) indicator coding of a k-level factor."""
    if not contrast:
        return np.eye(k)
    return np.vstack([np.eye(k - 1), -np.ones((1, k - 1))])


def term_codings(terms: Sequence[Term], intercept: bool) -> list[list[bool]]:
    """For each term and factor: True = contrasts, False = indicators (R: contrasts when the term without
    the factor is among the terms before it, the intercept being the empty term)."""
    present: set[frozenset[str]] = {frozenset()} if intercept else set()
    out = []
    for term in terms:
        out.append([frozenset(term) - {f} in present for f in term])
        present.add(frozenset(term))
    return out


def term_matrix(term: Term, contrast: Sequence[bool], factors: Factors, codes: dict, n: int):
    """Columns of one term (first factor varying fastest) and their names, for n rows of level codes."""
    mat, names = np.ones((n, 1)), [""]
    for f, con in zip(term, contrast, strict=True):
        levels = factors.levels[f]
        coding = _coding(len(levels), con)[codes[f]]
        labels = [str(j + 1) for j in range(coding.shape[1])] if con else list(levels)
        # new factor varies slowest: column (old j, new c) at index c * n_old + j
        mat = (coding[:, :, None] * mat[:, None, :]).reshape(n, -1)
        names = [f"{old}:{f}{lab}".lstrip(":") for lab in labels for old in names]
    return mat, names


def model_matrix(terms: Sequence[Term], intercept: bool, factors: Factors, rows=None, n: int | None = None):
    """Model matrix, column names and the term index of each column (0 = intercept, i = terms[i - 1]).

    `rows` (factor -> level codes) replaces the data's codes, e.g. a grid of cells; `n` is the number of rows
    where no factor gives it (an intercept-only model)."""
    codes = factors.codes if rows is None else rows
    if codes:
        n = len(next(iter(codes.values())))
    if n is None:
        raise TypeError("model_matrix: n is needed where no factor gives the number of rows")
    blocks, names, assign = [], [], []
    if intercept:
        blocks.append(np.ones((n, 1)))
        names.append("(Intercept)")
        assign.append(0)
    for i, (term, coding) in enumerate(zip(terms, term_codings(terms, intercept), strict=True), start=1):
        mat, cols = term_matrix(term, coding, factors, codes, n)
        blocks.append(mat)
        names += cols
        assign += [i] * len(cols)
    return np.hstack(blocks) if blocks else np.empty((n, 0)), names, np.array(assign)


def check_factors(factors: Factors, names: Sequence[str], source: str) -> None:
    for name in names:
        if len(factors.levels[name]) < 2:
            found = factors.levels[name][0] if factors.levels[name] else "none"
            raise InputError(source, f"column {name!r}", f"a factor needs at least 2 levels, found one ({found!r})")


def check_cells(frame: pd.DataFrame, terms: Sequence[Term], factors: Factors, source: str) -> None:
    """Every combination of the levels of each interaction term must have data (else X is rank deficient)."""
    for term in terms:
        if len(term) < 2:
            continue
        sizes = [len(factors.levels[f]) for f in term]
        cell = np.ravel_multi_index([factors.codes[f] for f in term], sizes)
        empty = np.setdiff1d(np.arange(int(np.prod(sizes))), cell)
        if empty.size:
            idx = np.unravel_index(empty[0], sizes)
            where = ", ".join(f"{f}={factors.levels[f][i]}" for f, i in zip(term, idx, strict=True))
            raise InputError(
                source,
                f"term {':'.join(term)!r}",
                f"expected ratings in every cell, found {empty.size} empty cell(s), e.g. {where} "
                "(the interaction cannot be estimated: drop it or the empty level)",
            )


def group_codes(frame: pd.DataFrame, group: Sequence[str]) -> tuple[np.ndarray, tuple[str, ...]]:
    """Level index of each row in a grouping factor (a column or the combinations of several) and the levels."""
    if len(group) == 1:
        key = frame[group[0]].astype(str)
    else:
        key = frame[list(group)].astype(str).agg(":".join, axis=1)
    levels = tuple(sorted(key.unique()))
    index = {v: i for i, v in enumerate(levels)}
    return key.map(index).to_numpy(dtype=np.intp), levels


def cell_grid(names: Sequence[str], factors: Factors) -> dict[str, np.ndarray]:
    """Codes of every combination of the factors' levels, the first factor varying fastest (as emmeans)."""
    sizes = [len(factors.levels[f]) for f in names]
    grid = np.indices(sizes[::-1]).reshape(len(sizes), -1)[::-1] if sizes else np.zeros((0, 1), dtype=np.intp)
    return {f: grid[i] for i, f in enumerate(names)}
