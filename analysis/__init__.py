"""morphlab.analysis: repeated-measures and mixed ANOVAs, linear and ordinal mixed models, analysis plans, reports.

The names below load lazily, so importing this package costs nothing until one is used.

Examples
--------
>>> import pandas as pd
>>> import morphlab.analysis as ma
>>> data = pd.DataFrame({"subject": [s for s in "abcd" for _ in range(2)],
...                      "method": ["x", "y"] * 4, "rating": [1, 3, 2, 4, 2, 3, 1, 4]})
>>> result = ma.anova(data, dv="rating", within=["method"], subject="subject")
>>> round(float(result.table.loc[0, "F"]), 2)  # two levels: F is the paired t squared, (2 / (0.8165 / 2))²
24.0
"""

from morphlab._lazy import lazy_api

_EXPORTS = {
    "AnovaResult": ".engine",
    "anova": ".engine",
    "anova_batch": ".engine",
    "pairwise_tests": ".posthoc",
    "adjust_p": ".posthoc",
    "Plan": ".plan",
    "PlanResult": ".plan",
    "read_plan": ".plan",
    "run_plan": ".plan",
    "analyze": ".run",
    "read_responses": ".responses",
    "write_responses": ".responses",
    "check_responses": ".responses",
    "sqlite_schema": "morphlab.responses",  # the contract of the record (the session writes it)
    "code_reports": ".free_reports",
    "cohen_kappa": ".free_reports",
    "simulate_study": ".simulate",
    "plan_power": ".power",
    "lmm": ".mixed.lmm",
    "LmmResult": ".mixed.lmm",
    "MixedModelWarning": ".mixed.lmm",
    "emmeans": ".mixed.emmeans",
    "emm_contrasts": ".mixed.emmeans",
    "clmm": ".mixed.clmm",
    "ClmmResult": ".mixed.clmm",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_api(__name__, _EXPORTS)
