"""Mixed models on a 40 participants x 60 stimuli study (2,400 ratings): morphlab vs statsmodels and R.

The study: 2 groups (20 + 20) x 5 methods within participants, 12 stimuli per method (stimuli nested in method),
every participant rates every stimulus once on a 1-5 scale. Model:
rating ~ group * method + (1 | participant) + (1 | stimulus).

- LMM (REML): `morphlab.analysis.lmm` (fit + Satterthwaite type III tests) against statsmodels `MixedLM` on the
  same model (crossed effects as variance components of one all-covering group, `vc_formula`; fit only) and, where
  Rscript is installed, lme4::lmer (fit only) and lmerTest::lmer + anova(type = 3).
- Kenward-Roger: `lmm(..., ddf="kenward-roger")` against lmerTest::lmer + anova(type = 3, ddf = "Kenward-Roger")
  (pbkrtest; one run, it takes minutes: pbkrtest works with the dense 2,400 x 2,400 covariance), with the largest
  differences of F and denominator df from R's (skip the R side with --no-r-kr).
- CLMM (logit, Laplace): `morphlab.analysis.clmm` without and with the likelihood-ratio tests against
  ordinal::clmm (fit with its Hessian).

    .venv/bin/python benchmarks/bench_mixed.py [--repeats 3] [--no-statsmodels] [--no-r-kr]

Times are the best of --repeats calls (R: inside one R session, libraries loaded, best of the same number; the
Kenward-Roger anova once).
BLAS threads are not limited here; on a loaded machine OPENBLAS_NUM_THREADS=1 makes small dense algebra faster.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
from timing import best_of

import morphlab.analysis as ma
from morphlab.analysis.mixed import design as ds
from morphlab.analysis.mixed.lmm import ProfiledDeviance, optimise, random_structure

FIXED, RANDOM = "group * method", "(1 | participant) + (1 | stimulus)"

R_SCRIPT = r"""
suppressPackageStartupMessages({library(lme4); library(lmerTest); library(ordinal)})
kr <- commandArgs(trailingOnly = TRUE)[3] == "kr" && requireNamespace("pbkrtest", quietly = TRUE)
options(contrasts = c("contr.sum", "contr.poly"))
args <- commandArgs(trailingOnly = TRUE)
d <- read.csv(args[1], stringsAsFactors = TRUE)
reps <- as.integer(args[2])
best <- function(expr) min(replicate(reps, system.time(eval(expr))[["elapsed"]]))
f <- rating ~ group * method + (1 | participant) + (1 | stimulus)
t_lme4 <- best(quote(lme4::lmer(f, data = d)))
t_lmertest <- best(quote(anova(lmerTest::lmer(f, data = d), type = 3)))
d$r <- factor(d$rating, ordered = TRUE)
t_clmm <- best(quote(clmm(r ~ group * method + (1 | participant) + (1 | stimulus), data = d)))
m <- lme4::lmer(f, data = d)
mc <- clmm(r ~ group * method + (1 | participant) + (1 | stimulus), data = d)
cat(sprintf("%.6f %.6f %.6f %.10f %.10f\n", t_lme4, t_lmertest, t_clmm, logLik(m), logLik(mc)))
if (kr) {
  t_kr <- system.time(a <- anova(lmerTest::lmer(f, data = d), type = 3, ddf = "Kenward-Roger"))[["elapsed"]]
  cat(sprintf("%.6f", c(t_kr, a[["F value"]], a[["DenDF"]])), "\n")
}
"""


def simulate(seed: int = 22) -> pd.DataFrame:
    """2,400 ratings 1-5 from a latent normal model with participant and stimulus effects."""
    rng = np.random.default_rng(seed)
    methods = {"hc": 0.4, "hcn": 0.2, "hv": 0.3, "hvn": 0.0, "pca": -0.6}
    participants = [f"p{i + 1:02d}" for i in range(40)]
    group = ["expert"] * 20 + ["naive"] * 20
    stimuli = [(m, f"{m}_{k + 1:02d}") for m in methods for k in range(12)]
    up = rng.normal(0, 0.6, 40)
    us = {s: rng.normal(0, 0.35) for _, s in stimuli}
    rows = []
    for i, p in enumerate(participants):
        for m, s in stimuli:
            latent = 3 + methods[m] - 0.3 * (group[i] == "expert") * (m == "pca") + up[i] + us[s] + rng.normal(0, 0.9)
            rows.append((p, group[i], s, m, int(np.clip(np.rint(latent), 1, 5))))
    return pd.DataFrame(rows, columns=["participant", "group", "stimulus", "method", "rating"])


def our_fit_only(data: pd.DataFrame) -> float:
    """The REML fit alone (theta optimisation), as lme4's lmer: what our lmm() does before its tests."""
    terms, rterms = ds.parse_fixed(FIXED), ds.parse_random(RANDOM)
    factors = ds.factor_levels(data, ["group", "method"])
    X, _, _ = ds.model_matrix(terms, True, factors)
    dev = ProfiledDeviance(X, data.rating.to_numpy(float), random_structure(data, rterms, factors), True)
    theta, _ = optimise(dev)
    return -0.5 * dev.deviance(dev.solve(theta))


def statsmodels_fit(data: pd.DataFrame):
    import statsmodels.formula.api as smf

    vc = {"participant": "0 + C(participant)", "stimulus": "0 + C(stimulus)"}
    model = smf.mixedlm(
        "rating ~ C(group, Sum) * C(method, Sum)", data, groups=np.ones(len(data)), vc_formula=vc, re_formula="0"
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return model.fit(reml=True)


def r_times(data: pd.DataFrame, repeats: int, kr: bool):
    if shutil.which("Rscript") is None:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        csv, script = Path(tmp) / "study.csv", Path(tmp) / "bench.R"
        data.to_csv(csv, index=False)
        script.write_text(R_SCRIPT, encoding="utf-8")
        cmd = ["Rscript", str(script), str(csv), str(repeats), "kr" if kr else "-"]
        run = subprocess.run(cmd, capture_output=True, text=True)
    if run.returncode != 0:
        print(f"R timing failed: {run.stderr.strip()[-300:]}")
        return None
    return [[float(v) for v in line.split()] for line in run.stdout.splitlines() if line.strip()]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-statsmodels", action="store_true", help="skip statsmodels (slow)")
    ap.add_argument("--no-r-kr", action="store_true", help="skip lmerTest's Kenward-Roger anova (minutes)")
    args = ap.parse_args()
    data = simulate()
    print(f"study: {data.participant.nunique()} participants x {data.stimulus.nunique()} stimuli = {len(data)} ratings")

    fit = ma.lmm(data, dv="rating", fixed=FIXED, random=RANDOM)
    t_fit = best_of(lambda: our_fit_only(data), args.repeats)
    t_lmm = best_of(lambda: ma.lmm(data, dv="rating", fixed=FIXED, random=RANDOM), args.repeats)
    kr = ma.lmm(data, dv="rating", fixed=FIXED, random=RANDOM, ddf="kenward-roger")
    t_kr = best_of(lambda: ma.lmm(data, dv="rating", fixed=FIXED, random=RANDOM, ddf="kenward-roger"), args.repeats)
    c = ma.clmm(data, dv="rating", fixed=FIXED, random=RANDOM, lrt=False)
    t_clmm = best_of(lambda: ma.clmm(data, dv="rating", fixed=FIXED, random=RANDOM, lrt=False), args.repeats)
    t_clmm_lrt = best_of(lambda: ma.clmm(data, dv="rating", fixed=FIXED, random=RANDOM), 1)
    print(f"morphlab lmm: REML fit {t_fit * 1e3:.1f} ms; lmm() with type III Satterthwaite tests {t_lmm * 1e3:.1f} ms")
    print(f"morphlab lmm(ddf='kenward-roger') with type III Kenward-Roger tests: {t_kr * 1e3:.1f} ms")
    print(f"morphlab clmm (Laplace, with Hessian/SEs): {t_clmm * 1e3:.1f} ms; with the 3 LR tests {t_clmm_lrt:.2f} s")
    print(f"  logLik: lmm {fit.loglik:.6f}, clmm {c.loglik:.6f}")

    if not args.no_statsmodels:
        t_sm = best_of(lambda: statsmodels_fit(data), 1)
        sm = statsmodels_fit(data)
        state = "converged" if sm.converged else "NOT converged"
        print(f"statsmodels MixedLM (vc_formula, REML fit): {t_sm:.2f} s, logLik {sm.llf:.6f} ({state})")
        print(f"  ratio statsmodels / morphlab fit: {t_sm / t_fit:.0f}x; / morphlab lmm(): {t_sm / t_lmm:.0f}x")

    r = r_times(data, args.repeats, not args.no_r_kr)
    if r is None:
        print("R: Rscript (lme4, lmerTest, ordinal) not available, no R timings")
        return
    t_lme4, t_lmertest, t_ordinal, ll_r, llc_r = r[0]
    print(f"R lme4::lmer {t_lme4 * 1e3:.1f} ms, lmerTest lmer + anova(type 3) {t_lmertest * 1e3:.1f} ms, ")
    print(f"  ordinal::clmm {t_ordinal * 1e3:.1f} ms; logLik lmer {ll_r:.6f}, clmm {llc_r:.6f}")
    print(f"  ratio morphlab / lme4 fit: {t_fit / t_lme4:.2f} (goal <= 2); lmm() / lmerTest: {t_lmm / t_lmertest:.2f}")
    print(f"  ratio morphlab clmm / ordinal clmm: {t_clmm / t_ordinal:.2f}")
    if len(r) < 2:
        print("R: lmerTest Kenward-Roger not timed (--no-r-kr, or pbkrtest not installed)")
        return
    t_rkr, values = r[1][0], np.array(r[1][1:]).reshape(2, -1)
    ours = kr.anova[["F", "den_df"]].to_numpy().T
    dev = np.abs(ours / values - 1).max(axis=1)
    print(f"R lmerTest lmer + anova(type 3, ddf = Kenward-Roger): {t_rkr:.2f} s (one run)")
    diff = f"F {dev[0]:.1e}, den df {dev[1]:.1e}"
    print(f"  ratio morphlab / lmerTest KR: {t_kr / t_rkr:.4f}; largest relative difference from R: {diff}")


if __name__ == "__main__":
    main()
