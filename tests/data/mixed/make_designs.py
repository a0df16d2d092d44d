"""Seeded simulated designs for the mixed-model comparison against R (tests/test_mixed.py).

    .venv/bin/python tests/data/mixed/make_designs.py      # writes <name>.csv and designs.csv here

Each design is one tidy CSV (participant, stimulus, the factors, rating). `designs.csv` lists the model fitted
to each by make_reference.R (lme4/lmerTest/emmeans, ordinal) and by morphlab.analysis.mixed: the fixed and random
parts are written in one syntax that both read. The test checks that this script reproduces the stored CSVs.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent

# name, kind, fixed, random, options (R's nAGQ / link for clmm; "ml" = also fit by ML), emmeans specs
# (";"-separated, "a:b" = cells of a and b, "a|b" = a within each level of b)
DESIGNS = [
    ("balanced", "lmm", "cond", "(1 | participant) + (1 | stimulus)", "ml", "cond"),
    ("unbalanced", "lmm", "group * level", "(1 | participant) + (1 | stimulus)", "ml", "level;group:level;level|group"),
    ("missing_cells", "lmm", "method", "(1 | participant) + (1 | stimulus)", "ml", "method"),
    ("singular", "lmm", "cond", "(1 | participant) + (1 | stimulus)", "ml", "cond"),
    ("random_slopes", "lmm", "cond", "(1 + cond | participant) + (1 | stimulus)", "ml", "cond"),
    (
        "paper_nested",
        "lmm",
        "group * method",
        "(1 | participant) + (1 | stimulus)",
        "ml",
        "method;group:method;method|group",
    ),
    (
        "paper_crossed",
        "lmm",
        "group * method",
        "(1 | participant) + (1 | stimulus) + (1 | stimulus:method)",
        "ml",
        "method;group|method",
    ),
    ("slopes_3level", "lmm", "group * method", "(1 + method | participant) + (1 | stimulus)", "", "method"),
    ("clmm_one", "clmm", "group * cond", "(1 | participant)", "agq10;laplace;probit", "group:cond"),
    ("clmm_two", "clmm", "group * method", "(1 | participant) + (1 | stimulus)", "laplace", "group:method"),
]


def ids(prefix: str, n: int) -> list[str]:
    return [f"{prefix}{i + 1:02d}" for i in range(n)]


def to_rating(latent: np.ndarray, cuts=(-1.5, -0.5, 0.5, 1.5)) -> np.ndarray:
    return 1 + np.searchsorted(np.asarray(cuts), latent)


def balanced(rng):
    p, s = ids("p", 20), ids("s", 12)
    up, us = rng.normal(0, 0.6, len(p)), rng.normal(0, 0.4, len(s))
    rows = []
    for i, pp in enumerate(p):
        for j, ss in enumerate(s):
            for c, eff in (("a", -0.15), ("b", 0.15)):
                rows.append([pp, ss, c, 3 + eff + up[i] + us[j] + rng.normal(0, 0.8)])
    return ["participant", "stimulus", "cond", "rating"], rows


def unbalanced(rng):
    p, s = ids("p", 24), ids("s", 15)
    group = ["g1"] * 10 + ["g2"] * 14
    up, us = rng.normal(0, 0.7, len(p)), rng.normal(0, 0.5, len(s))
    effect = {"x": -0.3, "y": 0.0, "z": 0.3}
    rows = []
    for i, pp in enumerate(p):
        for j, ss in enumerate(s):
            for lv, eff in effect.items():
                if rng.random() < 0.2:  # a fifth of the ratings missing at random
                    continue
                g = 0.2 * (group[i] == "g2") * (lv == "z")
                rows.append([pp, group[i], ss, lv, 3 + eff + g + up[i] + us[j] + rng.normal(0, 1.0)])
    return ["participant", "group", "stimulus", "level", "rating"], rows


def missing_cells(rng):
    p = ids("p", 18)
    methods = {"m1": -0.4, "m2": 0.0, "m3": 0.5}
    stim = {m: [f"{m}_s{k + 1}" for k in range(4)] for m in methods}
    up = rng.normal(0, 0.6, len(p))
    us = {s: rng.normal(0, 0.4) for m in methods for s in stim[m]}
    rows = []
    for i, pp in enumerate(p):
        for m, eff in methods.items():
            if (m == "m3" and i < 5) or (m == "m1" and i in (7, 8)):  # whole participant x method cells missing
                continue
            for s in stim[m]:
                for _ in range(2):
                    rows.append([pp, s, m, 3 + eff + up[i] + us[s] + rng.normal(0, 0.9)])
    return ["participant", "stimulus", "method", "rating"], rows


def singular(rng):
    p, s = ids("p", 16), ids("s", 8)
    up = rng.normal(0, 0.5, len(p))  # no stimulus variance at all: the fit ends on the boundary
    rows = []
    for i, pp in enumerate(p):
        for ss in s:
            for c, eff in (("a", 0.0), ("b", 0.3)):
                rows.append([pp, ss, c, 3 + eff + up[i] + rng.normal(0, 1.0)])
    return ["participant", "stimulus", "cond", "rating"], rows


def random_slopes(rng):
    p, s = ids("p", 30), ids("s", 16)
    cov = np.array([[0.5**2, 0.3 * 0.5 * 0.4], [0.3 * 0.5 * 0.4, 0.4**2]])
    ub = rng.multivariate_normal([0, 0], cov, len(p))
    us = rng.normal(0, 0.4, len(s))
    rows = []
    for i, pp in enumerate(p):
        for j, ss in enumerate(s):
            for c, sign in (("a", 1.0), ("b", -1.0)):  # sum coding: cond1 = +1 for a, -1 for b
                mu = 3 + ub[i, 0] + sign * (0.2 + ub[i, 1]) + us[j]
                rows.append([pp, ss, c, mu + rng.normal(0, 0.7)])
    return ["participant", "stimulus", "cond", "rating"], rows


PAPER_METHODS = {"hc": 0.4, "hcn": 0.2, "hv": 0.3, "hvn": 0.0, "pca": -0.6}


def paper_nested(rng):
    p = ids("p", 24)
    group = ["expert"] * 11 + ["naive"] * 13
    stim = {m: [f"{m}_{k + 1}" for k in range(3)] for m in PAPER_METHODS}
    up = rng.normal(0, 0.6, len(p))
    us = {s: rng.normal(0, 0.35) for m in PAPER_METHODS for s in stim[m]}
    rows = []
    for i, pp in enumerate(p):
        for m, eff in PAPER_METHODS.items():
            for s in stim[m]:
                for _ in range(2):
                    g = 0.3 * (group[i] == "expert") * (m == "pca")
                    rows.append([pp, group[i], s, m, 3 + eff - g + up[i] + us[s] + rng.normal(0, 0.8)])
    return ["participant", "group", "stimulus", "method", "rating"], rows


def paper_crossed(rng):
    p, s = ids("p", 20), ids("mo", 6)
    group = ["expert"] * 9 + ["naive"] * 11
    methods = {"hc": 0.3, "hv": 0.1, "pca": -0.4}
    up, us = rng.normal(0, 0.6, len(p)), rng.normal(0, 0.4, len(s))
    usm = rng.normal(0, 0.25, (len(s), len(methods)))
    rows = []
    for i, pp in enumerate(p):
        for j, ss in enumerate(s):
            for k, (m, eff) in enumerate(methods.items()):
                g = -0.25 * (group[i] == "expert") * (m == "pca")
                rows.append([pp, group[i], ss, m, 3 + eff + g + up[i] + us[j] + usm[j, k] + rng.normal(0, 0.8)])
    return ["participant", "group", "stimulus", "method", "rating"], rows


def slopes_3level(rng):
    p, s = ids("p", 28), ids("mo", 8)
    group = ["expert"] * 12 + ["naive"] * 16
    methods = {"hc": 0.3, "hv": 0.0, "pca": -0.4}
    sd = np.array([0.6, 0.3, 0.25])
    ub = rng.normal(0, 1, (len(p), 3)) * sd
    us = rng.normal(0, 0.3, len(s))
    coding = {"hc": (1, 0), "hv": (0, 1), "pca": (-1, -1)}  # contr.sum of three levels
    rows = []
    for i, pp in enumerate(p):
        for j, ss in enumerate(s):
            for m, eff in methods.items():
                c = coding[m]
                slope = ub[i, 1] * c[0] + ub[i, 2] * c[1]
                rows.append([pp, group[i], ss, m, 3 + eff + ub[i, 0] + slope + us[j] + rng.normal(0, 0.7)])
    return ["participant", "group", "stimulus", "method", "rating"], rows


def clmm_one(rng):
    p, s = ids("p", 40), ids("s", 10)
    group = ["expert"] * 18 + ["naive"] * 22
    up = rng.normal(0, 1.0, len(p))
    rows = []
    for i, pp in enumerate(p):
        for ss in s:
            for c, eff in (("a", -0.4), ("b", 0.4)):
                g = 0.3 * (group[i] == "expert") * (c == "b")
                latent = eff + g + up[i] + rng.logistic(0, 1)
                rows.append([pp, group[i], ss, c, int(to_rating(latent, (-2.0, -0.7, 0.6, 1.9)))])
    return ["participant", "group", "stimulus", "cond", "rating"], rows


def clmm_two(rng):
    p, s = ids("p", 30), ids("mo", 10)
    group = ["expert"] * 14 + ["naive"] * 16
    methods = {"hc": 0.5, "hv": 0.1, "pca": -0.6}
    up, us = rng.normal(0, 0.9, len(p)), rng.normal(0, 0.6, len(s))
    rows = []
    for i, pp in enumerate(p):
        for j, ss in enumerate(s):
            for m, eff in methods.items():
                g = -0.4 * (group[i] == "expert") * (m == "pca")
                latent = eff + g + up[i] + us[j] + rng.logistic(0, 1)
                rows.append([pp, group[i], ss, m, int(to_rating(latent, (-2.2, -0.8, 0.7, 2.0)))])
    return ["participant", "group", "stimulus", "method", "rating"], rows


MAKERS = {f.__name__: f for f in (balanced, unbalanced, missing_cells, singular, random_slopes, paper_nested,
                                  paper_crossed, slopes_3level, clmm_one, clmm_two)}  # fmt: skip


def design_csv(name: str, seed: int) -> str:
    """The CSV text of design `name` simulated from `seed` (ratings with three decimals, or integers 1..5)."""
    header, rows = MAKERS[name](np.random.default_rng(seed))
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(header)
    for row in rows:
        value = row[-1]
        writer.writerow(row[:-1] + [value if isinstance(value, int) else f"{value:.3f}"])
    return out.getvalue()


def seed_of(name: str) -> int:
    """2201, 2202, ... in the order of DESIGNS; the singular design takes the first seed whose REML fit in lme4
    ends on the boundary (about half of the seeds do, with no stimulus variance in the simulation)."""
    return 3204 if name == "singular" else 2201 + [row[0] for row in DESIGNS].index(name)


def manifest_csv() -> str:
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(["name", "kind", "fixed", "random", "options", "emmeans", "seed"])
    for row in DESIGNS:
        writer.writerow([*row, seed_of(row[0])])
    return out.getvalue()


def all_files() -> dict[str, str]:
    """File name -> text of every file this script writes."""
    files = {"designs.csv": manifest_csv()}
    for row in DESIGNS:
        files[f"{row[0]}.csv"] = design_csv(row[0], seed_of(row[0]))
    return files


if __name__ == "__main__":
    for name, text in all_files().items():
        (HERE / name).write_text(text, encoding="utf-8")
