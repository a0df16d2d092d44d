"""Batch ANOVA engine vs a loop over pingouin.mixed_anova (the paper's mixed design).

10,000 simulated studies: 19 subjects (8 naive + 11 experts) x 5 animation types. The batch
engine analyses all of them in one call; pingouin is timed on the first --loop datasets (long
DataFrames built beforehand, only the mixed_anova calls timed) and extrapolated to all.

    .venv/bin/python benchmarks/bench_anova.py [--n 10000] [--loop 200]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pandas as pd
import pingouin as pg
from timing import best_of

from morphlab.analysis.engine import anova, anova_batch

SIZES, LEVELS = (8, 11), 5


def simulate(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(n, 19, 5) ratings: subject offsets, a method effect, a group x method effect, noise."""
    rng = np.random.default_rng(seed)
    groups = np.repeat(np.arange(len(SIZES)), SIZES)
    method = np.linspace(-0.5, 0.5, LEVELS)
    values = (
        rng.normal(0, 0.8, (n, groups.size, 1))
        + method
        + 0.3 * groups[:, None] * method
        + rng.normal(0, 1.0, (n, groups.size, LEVELS))
    )
    return values, groups


def long_frame(values: np.ndarray, groups: np.ndarray) -> pd.DataFrame:
    n_subj = values.shape[0]
    return pd.DataFrame(
        {
            "subject": np.repeat(np.arange(n_subj), LEVELS),
            "group": np.repeat(groups, LEVELS),
            "method": np.tile(np.arange(LEVELS), n_subj),
            "rating": values.ravel(),
        }
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10_000, help="simulated datasets")
    ap.add_argument("--loop", type=int, default=200, help="datasets timed with pingouin")
    args = ap.parse_args()
    values, groups = simulate(args.n)
    kw = dict(within_names=["method"], between_names=["group"])

    t_batch3 = best_of(lambda: anova_batch(values, groups, (LEVELS,), 3, **kw))
    t_batch2 = best_of(lambda: anova_batch(values, groups, (LEVELS,), 2, **kw))
    type3 = anova_batch(values, groups, (LEVELS,), 3, **kw)
    type2 = anova_batch(values, groups, (LEVELS,), 2, **kw)

    frames = [long_frame(values[i], groups) for i in range(args.loop)]
    refs = []
    t0 = time.perf_counter()
    for frame in frames:
        refs.append(
            pg.mixed_anova(frame, dv="rating", within="method", between="group", subject="subject", correction=True)
        )
    t_loop = time.perf_counter() - t0
    t_pingouin = t_loop * args.n / args.loop
    f_ref = np.array([r["F"].to_numpy() for r in refs])  # group, method, interaction
    eps_ref = np.array([r["eps"].to_numpy()[1] for r in refs])
    pgg_ref = np.array([r["p_GG_corr"].to_numpy()[1:] for r in refs])
    idx = [type2["effects"].index(e) for e in ("group", "method", "group:method")]
    f2, f3 = type2["F"][: args.loop][:, idx], type3["F"][: args.loop][:, idx]

    frame0 = long_frame(values[0], groups)
    t_single = best_of(lambda: anova(frame0, dv="rating", subject="subject", within=["method"], between=["group"]), 5)

    print(f"design: mixed ANOVA, {sum(SIZES)} subjects ({SIZES[0]} + {SIZES[1]}) x {LEVELS} within levels")
    print(f"batch engine, {args.n} datasets, type III: {t_batch3:.3f} s  ({t_batch3 / args.n * 1e6:.1f} us per ANOVA)")
    print(f"batch engine, {args.n} datasets, type II:  {t_batch2:.3f} s")
    print(
        f"pingouin.mixed_anova loop: {t_loop:.2f} s for {args.loop} datasets "
        f"({t_loop / args.loop * 1e3:.1f} ms a call), extrapolated to {args.n}: {t_pingouin:.1f} s"
    )
    print(f"speed ratio (pingouin extrapolated / batch type III): {t_pingouin / t_batch3:.0f}x  (goal >= 100x)")
    print(f"single anova() call on tidy data (checks + reshape + batch of one): {t_single * 1e3:.2f} ms")
    print(f"max |F diff| vs pingouin over {args.loop} datasets, type II, all effects: {np.abs(f2 - f_ref).max():.2e}")
    print(
        f"max |F diff| vs pingouin, type III, group and interaction: "
        f"{np.abs(f3[:, [0, 2]] - f_ref[:, [0, 2]]).max():.2e}  (type III method effect differs from "
        f"pingouin's weighted-means test with 8 vs 11 subjects: max |diff| "
        f"{np.abs(f3[:, 1] - f_ref[:, 1]).max():.3f})"
    )
    eps = type3["eps_GG"][: args.loop, idx[1]]
    p_gg = type3["p_GG"][: args.loop][:, idx[1:]]
    print(
        f"max |GG eps diff| {np.abs(eps - eps_ref).max():.2e}, max |p_GG diff| (type II) "
        f"{np.abs(type2['p_GG'][: args.loop][:, idx[1:]] - pgg_ref).max():.2e}, "
        f"type III interaction {np.abs(p_gg[:, 1] - pgg_ref[:, 1]).max():.2e}"
    )


if __name__ == "__main__":
    main()
