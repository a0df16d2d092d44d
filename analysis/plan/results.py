"""What running a plan gives: one outcome per analysis, the free reports, the metrics, and `PlanResult`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, TypeAlias

import pandas as pd

from morphlab.analysis.engine import AnovaResult
from morphlab.analysis.plan.spec import AnovaSpec, ModelSpec, Plan, PosthocSpec

if TYPE_CHECKING:
    from morphlab.analysis.exclusions import Selection
    from morphlab.analysis.mixed.clmm import ClmmResult
    from morphlab.analysis.mixed.lmm import LmmResult


@dataclass(frozen=True)
class AnovaOutcome:
    spec: AnovaSpec
    result: AnovaResult
    cells: pd.DataFrame  # the ANOVA's input: one value per subject and design cell
    summary: pd.DataFrame  # per design cell: mean, sd, n, 95% CI of the subjects' values


@dataclass(frozen=True)
class LmmOutcome:
    """A fitted linear mixed model of a plan (model = "lmm"), with its marginal means and contrasts."""

    spec: ModelSpec
    result: LmmResult
    rows: pd.DataFrame  # the model's input: every rating row, factors as Categoricals in the plan's level order
    emmeans: pd.DataFrame  # marginal means with 95% CIs per effect (each factor, then all)
    contrasts: pd.DataFrame  # pairwise contrasts of each factor's marginal means, Holm-adjusted

    @property
    def n_stimuli(self) -> int:
        return int(self.result.n_groups[self.spec.stimulus])


@dataclass(frozen=True)
class ClmmOutcome:
    """A fitted cumulative-link mixed model of a plan (model = "clmm")."""

    spec: ModelSpec
    result: ClmmResult
    rows: pd.DataFrame  # the model's input, as in `LmmOutcome.rows`

    @property
    def n_stimuli(self) -> int:
        return int(self.result.n_groups[self.spec.stimulus])


# A fitted mixed model of a plan: isinstance tells the kind (as spec.model does) and narrows result to its type.
ModelOutcome: TypeAlias = LmmOutcome | ClmmOutcome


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
    selection: Selection  # the data files, what was left out before the analyses, flagged showings
    dropped: tuple[Dropped, ...] = ()
    repetitions: int = 1  # the most showings of one movie to one participant (column repetition)
    test_retest: pd.DataFrame | None = None  # with repetitions > 1: per block, scale and pair of showings
    models: tuple[ModelOutcome, ...] = ()

    @property
    def data_files(self) -> tuple[str, ...]:
        """Every data file analysed."""
        return self.selection.files

    def dropped_lines(self) -> list[str]:
        """One line per participant and reason, naming the analyses they were left out of."""
        grouped: dict[tuple[str, str], list[str]] = {}
        for d in self.dropped:
            grouped.setdefault((d.participant, d.reason), []).append(d.analysis)
        return [f"participant {p} left out of {', '.join(a)}: {r}" for (p, r), a in grouped.items()]

    def model_warnings(self) -> list[str]:
        """Every mixed model's fit warnings (singular fit, not converged, ...), one line each, named by analysis."""
        return [f"{o.spec.id}: {w}" for o in self.models for w in o.result.warnings]
