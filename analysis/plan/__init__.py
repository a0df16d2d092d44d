"""Analysis plans: a TOML file (protocols/paper_analysis.toml) -> typed specs, and running them.

A plan holds analyses of one block and one scale of the tidy responses each ([[anova]]: within and between
factors; model = "anova" on cell means, or a mixed model, "lmm" or "clmm", on every rating row with participants
and stimuli as random factors), post-hoc comparisons of one level against the others, free-report keyword rules,
the scales held against stimulus metrics and what to leave out ([exclude]: participants, rows or participants by
rule, movie showings whose timing was flagged; applied by analysis/exclusions.py). The file's schema is
morphlab.schema.plan: every bad field is an InputError naming the plan file and the field; every column the plan
names but the data lack is an InputError naming the data file, the column and the plan field.

Modules, one job each: `spec` (the specs and `read_plan`), `checks` (the plan held against data: columns,
unknown levels, the rows of each analysis), `levels` (level order), `models` (fitting the mixed models),
`results` (the outcome types and `PlanResult`), `runner` (`run_plan`).
"""

from morphlab.analysis.plan.checks import (
    check_columns,
    check_data,
    check_stimuli,
    rating_rows,
    select,
    trial_rows,
    unknown_levels,
)
from morphlab.analysis.plan.levels import as_ordered_factors, in_level_order, level_notes, level_order
from morphlab.analysis.plan.results import (
    AnovaOutcome,
    Dropped,
    FreeReportOutcome,
    MetricsOutcome,
    ModelOutcome,
    PlanResult,
    PosthocOutcome,
)
from morphlab.analysis.plan.runner import cell_summary, retest_table, run_plan
from morphlab.analysis.plan.spec import (
    AnovaSpec,
    ExcludeRule,
    ExcludeSpec,
    MetricsSpec,
    ModelSpec,
    Plan,
    PosthocSpec,
    read_plan,
)
from morphlab.schema.plan import FIGURE_METRICS

__all__ = [
    "FIGURE_METRICS",
    "AnovaOutcome",
    "AnovaSpec",
    "Dropped",
    "ExcludeRule",
    "ExcludeSpec",
    "FreeReportOutcome",
    "MetricsOutcome",
    "MetricsSpec",
    "ModelOutcome",
    "ModelSpec",
    "Plan",
    "PlanResult",
    "PosthocOutcome",
    "PosthocSpec",
    "as_ordered_factors",
    "cell_summary",
    "check_columns",
    "check_data",
    "check_stimuli",
    "in_level_order",
    "level_notes",
    "level_order",
    "rating_rows",
    "read_plan",
    "retest_table",
    "run_plan",
    "select",
    "trial_rows",
    "unknown_levels",
]
