"""The analysis plan's schema (protocols/paper_analysis.toml; read by morphlab.analysis.plan.read_plan).

Tables: [plan], [levels], [[anova]], [[posthoc]], [free_reports] with [free_reports.categories.<id>], [metrics],
[exclude] with [[exclude.rules]]. An [[anova]] entry is an ANOVA (model = "anova", the default) or a mixed model
(model = "lmm" or "clmm", with its stimulus column and options). The cross-field rules (a posthoc names an ANOVA
and one of its within factors, ids are unique, a mixed model names its stimulus column and only the options of its
kind, a rule has one kind of condition) are the models' validators.
"""

from __future__ import annotations

from typing import Annotated

from pydantic import Field, model_validator

from morphlab.analysis.mixed.clmm import LINKS
from morphlab.analysis.mixed.lmm import DDF
from morphlab.analysis.posthoc import PADJUST
from morphlab.schema.core import ArrayOfTables, Distinct, Expect, Names, OneOf, Table, Text, fail

# the validation metrics (morphlab stimuli validate) that stand for the paper's free-report categories: foot
# sliding, self-collision, joint limits, jerk, posture, balance (ZMP outside the support polygon)
FIGURE_METRICS = {
    "sliding_speed_mean": "foot sliding",
    "collision_share": "self-collision",
    "joint_limit_share": "joint limits",
    "ldlj_mean": "jerk",
    "posture_distance_mean": "posture",
    "zmp_distance_mean": "balance (ZMP)",
}
UNKNOWN_LEVELS = ("error", "drop", "keep")  # [plan].unknown_levels: what a level the plan does not know does
RULE_LEVELS = ("row", "participant")  # exclude.rules[i].level: a matching row leaves out itself, or its participant
MAX_FACTORS = 2  # within and between factors of one analysis, each
MODELS = ("anova", "lmm", "clmm")  # [[anova]].model: ANOVA of cell means, linear or cumulative-link mixed model
MIXED_OPTIONS = {"stimulus": ("lmm", "clmm"), "slopes": ("lmm",), "reml": ("lmm",), "ddf": ("lmm",), "link": ("clmm",)}
# a cell value an exclusion rule matches
Value = Annotated[Text | int | float, Expect("a value (non-empty text or a number)")]


class PlanTable(Table):
    """[plan]: the plan's name, the subject column, the sums of squares, what unknown levels do."""

    name: Text = Field(description="the plan's title, shown in the report")
    subject: Text = Field("participant", description="the column that identifies a subject")
    ss_type: Annotated[int, OneOf((2, 3))] = Field(3, description="type of sums of squares")
    unknown_levels: Annotated[str, OneOf(UNKNOWN_LEVELS)] = Field(
        "error", description="a block, scale or factor level the plan does not know: error, drop its rows, or keep"
    )


class AnovaTable(Table):
    """[[anova]]: one analysis of one block and scale: an ANOVA of cell means, or a mixed model of every rating."""

    id: Text
    title: Text | None = Field(None, description="default: the id")
    model: Annotated[str, OneOf(MODELS)] = Field(
        "anova",
        description="anova: repeated-measures or mixed ANOVA of the cell means; lmm: linear mixed model, clmm: "
        "cumulative-link (ordinal) mixed model, both of every rating with participant and stimulus random intercepts",
    )
    block: Text = Field(description="the block analysed (tidy column block)")
    scale: Text = Field(description="the scale analysed (tidy column scale)")
    within: Names = Field([], description="within-subject factors (columns), at most two")
    between: Names = Field([], description="between-subject factors (columns), at most two")
    stimulus: Text | None = Field(
        None, description="lmm, clmm: the column of the stimuli, a random factor (e.g. stimulus)"
    )
    slopes: Names = Field([], description="lmm: within factors with by-participant random slopes")
    reml: bool | None = Field(None, description="lmm: REML (default true) or maximum likelihood (false)")
    ddf: Annotated[str, OneOf(DDF)] | None = Field(
        None,
        description="lmm: the denominator df of its F tests and means (default satterthwaite; kenward-roger: REML)",
    )
    link: Annotated[str, OneOf(LINKS)] | None = Field(None, description="clmm: the link function (default logit)")
    paper: str = Field("", description="what the paper printed, shown next to the result")

    @model_validator(mode="after")
    def _design(self) -> AnovaTable:
        if not self.within and not self.between:
            fail("expected at least one within or between factor, found none", "within")
        if len(self.within) > MAX_FACTORS or len(self.between) > MAX_FACTORS:
            fail(
                f"expected at most two within and two between factors, found {len(self.within)} and {len(self.between)}"
            )
        both = sorted(set(self.within) & set(self.between))
        if both:
            fail(f"factor {both[0]!r} is also within-subject", "between")
        for option, models in MIXED_OPTIONS.items():
            if option in self.model_fields_set and self.model not in models:
                fail(f"expected {option} only with model = {' or '.join(map(repr, models))}, found it with "
                     f"model = {self.model!r}", option)  # fmt: skip
        if self.model == "anova":
            return self
        if self.stimulus is None:
            fail(f'expected the stimulus column of the {self.model} (stimulus = "stimulus"), found none', "stimulus")
        if self.stimulus in (*self.within, *self.between):
            fail(f"expected a random factor, found {self.stimulus!r}, which is also a fixed factor", "stimulus")
        if self.ddf == "kenward-roger" and self.reml is False:
            fail(
                "expected reml = true with ddf = 'kenward-roger' (Kenward-Roger's df are of REML fits), found false",
                "ddf",
            )
        for i, slope in enumerate(self.slopes):
            if slope not in self.within:
                fail(f"expected a within factor ({', '.join(self.within) or 'none'}), found {slope!r}", "slopes", i)
        return self


class PosthocTable(Table):
    """[[posthoc]]: paired comparisons of one level of a within factor against each other level."""

    id: Text
    title: Text | None = Field(None, description="default: the id")
    anova: Text = Field(description="the id of the [[anova]] whose data are compared")
    factor: Text = Field(description="a within factor of that ANOVA")
    reference: Text = Field(description="the level compared with each other level")
    padjust: Annotated[str, OneOf(PADJUST)] = Field("holm", description="correction for the several comparisons")
    paper: str = ""


class CategoryTable(Table):
    """[free_reports.categories.<id>]: one artifact category and its keywords."""

    label: Text | None = Field(None, description="default: the category's id")
    paper: str = ""
    en: Names = Field([], description="English keywords")
    de: Names = Field([], description="German keywords")

    @model_validator(mode="after")
    def _words(self) -> CategoryTable:
        if not self.en and not self.de:
            fail("expected keyword lists en and/or de, found none")
        return self


class FreeReportsTable(Table):
    """[free_reports]: keyword coding of the free reports by artifact category."""

    group: Text = Field("group", description="the column of the observer groups compared")
    by: Text = Field("method", description="the column the report counts are broken down by")
    negations: Names = Field([], description="words that cancel a keyword match after them in a clause")
    categories: Annotated[dict[str, CategoryTable], Field(min_length=1)]


class MetricsTable(Table):
    """[metrics]: the rating scales held against the stimuli's metrics file (morphlab analyze --metrics)."""

    scales: Names
    figure: Names = Field(list(FIGURE_METRICS), description="the metric columns plotted against the mean ratings")


class RuleTable(Table):
    """[[exclude.rules]]: rows whose column lies below or above a number, or equals one of some values."""

    column: Text
    below: float | None = None
    above: float | None = None
    equals: Annotated[list[Value], Distinct(), Field(min_length=1)] | None = None
    level: Annotated[str, OneOf(RULE_LEVELS)] = Field(
        "row", description='"participant": a matching row leaves out its participant'
    )
    reason: str = ""

    @model_validator(mode="after")
    def _condition(self) -> RuleTable:
        bounds = self.below is not None or self.above is not None
        if self.equals is not None and bounds:
            fail("expected either equals or below / above, found both (write two rules)", "equals")
        if self.equals is None and not bounds:
            fail("expected a condition: below, above or equals, found none")
        if self.below is not None and self.above is not None and self.above < self.below:
            fail(
                f"expected above >= below ({self.below:g}), found {self.above:g}: the rule would leave out every row",
                "above",
            )
        return self


class ExcludeTable(Table):
    """[exclude]: what to leave out before the analyses (analysis/exclusions.py)."""

    participants: Names = Field([], description="participant ids left out whole")
    flagged_trials: bool = Field(False, description="leave out the answers of movie showings whose timing was flagged")
    rules: Annotated[list[RuleTable], ArrayOfTables("rule")] = []


class PlanDocument(Table):
    """An analysis plan (morphlab analyze): ANOVAs, post hoc tests, free-report coding, metrics, exclusions."""

    plan: PlanTable
    levels: dict[str, Names] = Field({}, description="display order of a column's levels (and the known levels)")
    anova: Annotated[list[AnovaTable], ArrayOfTables("analysis"), Field(min_length=1)]
    posthoc: Annotated[list[PosthocTable], ArrayOfTables("analysis")] = []
    free_reports: FreeReportsTable | None = None
    metrics: MetricsTable | None = None
    exclude: ExcludeTable | None = None

    @model_validator(mode="after")
    def _references(self) -> PlanDocument:
        for i, a in enumerate(self.anova):
            if a.stimulus is not None and a.stimulus == self.plan.subject:
                fail(f"expected a column other than the subject ({a.stimulus!r})", "anova", i, "stimulus")
        for key, specs in (("anova", self.anova), ("posthoc", self.posthoc)):
            ids = [s.id for s in specs]
            for i, sid in enumerate(ids):
                if sid in ids[:i]:
                    fail(f"expected unique ids, found {sid!r} more than once", key, i, "id")
        anovas = {a.id: a for a in self.anova if a.model == "anova"}
        models = {a.id: a.model for a in self.anova if a.model != "anova"}
        for i, p in enumerate(self.posthoc):
            if p.anova not in anovas:
                mixed = (f", a model = {models[p.anova]!r}: a mixed model's pairwise contrasts are in its own tables"
                         if p.anova in models else "")  # fmt: skip
                fail(f"expected the id of an [[anova]] ({', '.join(anovas)}), found {p.anova!r}{mixed}",
                     "posthoc", i, "anova")  # fmt: skip
            within = anovas[p.anova].within
            if p.factor not in within:
                fail(
                    f"expected a within factor of {p.anova} ({', '.join(within)}), found {p.factor!r}",
                    "posthoc",
                    i,
                    "factor",
                )
        return self
