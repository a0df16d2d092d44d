"""The plan's mixed models ([[anova]] with model = "lmm" or "clmm"), fitted on trial-level rating rows.

The within and between factors are the fixed effects, fully crossed, with sum-to-zero contrasts; the plan's
subject and the spec's stimulus column get random intercepts, and (lmm) the within factors in `slopes` get
by-subject random slopes. The rows are every rating of the block and scale that the exclusions and the unknown-
level rule left (one per participant, stimulus, part and showing): nothing is averaged, so that the stimulus
variance is estimated beside the participant variance (Judd, Westfall & Kenny 2012) and a participant lacking a
cell stays in. The engines (morphlab.analysis.mixed) are checked against R in tests/test_mixed.py; their warnings
(singular fit, no convergence) are kept in the result, never printed by the engine here.
"""

from __future__ import annotations

import warnings
from typing import TypedDict

import pandas as pd

from morphlab.analysis.mixed.clmm import clmm
from morphlab.analysis.mixed.emmeans import emm_contrasts, emmeans
from morphlab.analysis.mixed.lmm import MixedModelWarning, lmm
from morphlab.analysis.plan.results import ClmmOutcome, LmmOutcome, ModelOutcome
from morphlab.analysis.plan.spec import ModelSpec, Plan

CONTRAST_ADJUST = "holm"  # the pairwise contrasts of each factor's marginal means
DDF_NAMES = {"satterthwaite": "Satterthwaite", "kenward-roger": "Kenward-Roger"}  # as reports name them


def ddf_name(ddf: str) -> str:
    """The name of a denominator df method (`morphlab.analysis.mixed.lmm.DDF`) as a report writes it."""
    return DDF_NAMES[ddf]


class _Common(TypedDict):
    """The arguments that both engines (`lmm`, `clmm`) take alike."""

    dv: str
    fixed: str
    subject: str
    stimulus: str
    source: str


def effects(spec: ModelSpec) -> list[str]:
    """The sets of factors that get marginal means: each factor, then all of them together (with two or more)."""
    factors = list(spec.factors)
    return factors + ([":".join(factors)] if len(factors) > 1 else [])


def fit_model(spec: ModelSpec, plan: Plan, rows: pd.DataFrame, source: str) -> ModelOutcome:
    """Fit one mixed model of a plan on its rows (`checks.trial_rows`, factors ordered by `as_ordered_factors`).

    Parameters
    ----------
    spec : ModelSpec
        The model.
    plan : Plan
        Its plan (the subject column).
    rows : DataFrame
        Subject, stimulus, factor and value columns, one row per rating.
    source : str
        Names the data in messages.

    Returns
    -------
    ModelOutcome
        An `LmmOutcome`: the lmm fit (`morphlab.analysis.lmm`) with its marginal means (95% CIs, the fit's df)
        per effect and the Holm-adjusted pairwise contrasts of each factor's means; or a `ClmmOutcome`: the clmm
        fit (`morphlab.analysis.clmm`: likelihood-ratio tests, thresholds, cell probabilities).
    """
    common = _Common(
        dv="value",
        fixed=" * ".join(spec.factors),
        subject=plan.subject,
        stimulus=spec.stimulus,
        source=f"{source} ({spec.id})",
    )
    with warnings.catch_warnings():  # the warnings are in result.warnings, reported with the model
        warnings.simplefilter("ignore", MixedModelWarning)
        if spec.model == "clmm":
            return ClmmOutcome(spec=spec, result=clmm(rows, link=spec.link, **common), rows=rows)
        result = lmm(rows, slopes=spec.slopes, reml=spec.reml, ddf=spec.ddf, **common)
    means = pd.concat([emmeans(result, e).assign(effect=e) for e in effects(spec)], ignore_index=True)
    pairs = pd.concat(
        [emm_contrasts(result, f, adjust=CONTRAST_ADJUST).assign(effect=f) for f in spec.factors], ignore_index=True
    )
    first = ["effect", *spec.factors]
    return LmmOutcome(
        spec=spec,
        result=result,
        rows=rows,
        emmeans=means[[*first, *means.columns.drop(first)]],
        contrasts=pairs[["effect", *pairs.columns.drop("effect")]].assign(p_adjust=CONTRAST_ADJUST),
    )


def fit_row(o: ModelOutcome) -> dict:
    """One fitted model in one row: what was fitted on which rows, its log-likelihood and its warnings."""
    singular: bool | str  # "" for a clmm, which has no singular-fit check
    if isinstance(o, LmmOutcome):
        estimation, link, den_df = "REML" if o.result.reml else "ML", "", ddf_name(o.result.ddf)
        singular, converged = o.result.singular, not any("converge" in w for w in o.result.warnings)
    else:
        estimation, link, den_df = o.result.method, o.result.link, ""
        singular, converged = "", o.result.converged
    r = o.result
    return {
        "analysis": o.spec.id,
        "model": o.spec.model,
        "formula": r.formula,
        "block": o.spec.block,
        "scale": o.spec.scale,
        "estimation": estimation,
        "link": link,
        "den_df": den_df,
        "n_obs": r.n_obs,
        **{f"n_{group}": n for group, n in r.n_groups.items()},
        "loglik": r.loglik,
        "singular": singular,
        "converged": converged,
        "warnings": "; ".join(r.warnings),
        "contrasts": r.contrasts,
    }
