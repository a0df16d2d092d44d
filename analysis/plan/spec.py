"""The analysis plan as typed specs, and `read_plan`: a plan TOML file (schema: morphlab.schema.plan) -> `Plan`."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from morphlab.analysis.free_reports import Category, FreeReportSpec
from morphlab.errors import load_toml
from morphlab.responses import FREE_REPORT
from morphlab.schema.core import field_path, validate
from morphlab.schema.plan import (
    FIGURE_METRICS,
    AnovaTable,
    ExcludeTable,
    FreeReportsTable,
    MetricsTable,
    PlanDocument,
    PosthocTable,
)


@dataclass(frozen=True)
class AnovaSpec:
    """[[anova]] (model = "anova"): a repeated-measures or mixed ANOVA of one block and scale on cell means."""

    id: str
    title: str
    block: str
    scale: str
    within: tuple[str, ...]
    between: tuple[str, ...] = ()
    paper: str = ""
    where: str = ""  # the spec's place in the plan file, for messages


@dataclass(frozen=True)
class ModelSpec:
    """[[anova]] with model = "lmm" or "clmm": a mixed model of the trial-level ratings of one block and scale.

    Fixed effects: the within and between factors, fully crossed (sum-to-zero contrasts); random intercepts of
    the plan's subject and of `stimulus`, and (lmm) by-subject random slopes of the within factors in `slopes`.
    `reml` and `ddf` (the denominator df: "satterthwaite" or "kenward-roger") apply to "lmm", `link` ("logit" or
    "probit") to "clmm".
    """

    id: str
    title: str
    model: str
    block: str
    scale: str
    stimulus: str
    within: tuple[str, ...] = ()
    between: tuple[str, ...] = ()
    slopes: tuple[str, ...] = ()
    reml: bool = True
    ddf: str = "satterthwaite"
    link: str = "logit"
    paper: str = ""
    where: str = ""

    @property
    def factors(self) -> tuple[str, ...]:
        """The fixed factors: within, then between."""
        return (*self.within, *self.between)


@dataclass(frozen=True)
class PosthocSpec:
    """Paired comparisons of `reference` against every other level of `factor`, on an ANOVA's data."""

    id: str
    title: str
    anova: str
    factor: str
    reference: str
    padjust: str = "holm"
    paper: str = ""
    where: str = ""


@dataclass(frozen=True)
class MetricsSpec:
    """[metrics]: the rating scales held against the metrics file; `figure`: the metric columns plotted."""

    scales: tuple[str, ...]
    figure: tuple[str, ...] = tuple(FIGURE_METRICS)


@dataclass(frozen=True)
class ExcludeRule:
    """exclude.rules[i]: rows whose `column` lies below `below` or above `above`, or equals one of `equals`; at
    level "participant" such a row leaves out its whole participant."""

    column: str
    below: float | None = None
    above: float | None = None
    equals: tuple[str | float, ...] = ()
    level: str = "row"
    reason: str = ""
    where: str = ""  # "exclude.rules[0]"

    def describe(self) -> str:
        """The condition in words, e.g. "rt_s below 0.2 or above 30"."""
        if self.equals:
            cond = f"{self.column} equals {' or '.join(repr(v) for v in self.equals)}"
        else:
            bounds = [f"below {v:g}" for v in (self.below,) if v is not None]
            bounds += [f"above {v:g}" for v in (self.above,) if v is not None]
            cond = f"{self.column} {' or '.join(bounds)}"
        return cond + (f" ({self.reason})" if self.reason else "")


@dataclass(frozen=True)
class ExcludeSpec:
    """[exclude]: participants left out by id, rules over columns, and whether to leave out the answers of movie
    showings whose timing was flagged (the session database's trials.timing_flag, or a timing_flag column)."""

    participants: tuple[str, ...] = ()
    flagged_trials: bool = False
    rules: tuple[ExcludeRule, ...] = ()


@dataclass(frozen=True)
class Plan:
    """A read plan: its ANOVAs and mixed models (each kind in the file's order), post hoc tests, free-report
    coding, metrics, level orders and exclusions."""

    name: str
    source: str
    anovas: tuple[AnovaSpec, ...]
    posthocs: tuple[PosthocSpec, ...] = ()
    free_reports: FreeReportSpec | None = None
    metrics: MetricsSpec | None = None
    levels: dict[str, tuple[str, ...]] = field(default_factory=dict)
    subject: str = "participant"
    ss_type: int = 3
    unknown_levels: str = "error"
    exclude: ExcludeSpec = ExcludeSpec()
    models: tuple[ModelSpec, ...] = ()

    @property
    def analyses(self) -> tuple[AnovaSpec | ModelSpec, ...]:
        """Every analysis of one block and scale: the ANOVAs, then the mixed models."""
        return (*self.anovas, *self.models)

    def known_levels(self) -> dict[str, set[str]]:
        """The block and scale levels the plan knows: those it analyses, plus any listed under [levels]."""
        analysed = self.analyses
        scales = {a.scale for a in analysed} | {FREE_REPORT} | set(self.metrics.scales if self.metrics else ())
        return {
            "block": {a.block for a in analysed} | set(self.levels.get("block", ())),
            "scale": scales | set(self.levels.get("scale", ())),
        }


def read_plan(path: str | Path) -> Plan:
    """Read and check an analysis plan TOML file.

    Parameters
    ----------
    path : str or Path
        The plan (format: the comments of protocols/paper_analysis.toml and analysis/README.md; schema:
        morphlab.schema.plan).

    Returns
    -------
    Plan
        Typed specs; every bad field is an InputError naming the file and the field. [[anova]] entries with
        model = "lmm" or "clmm" are `Plan.models`, the others `Plan.anovas`.

    Examples
    --------
    >>> from morphlab.resources import protocol_file
    >>> plan = read_plan(protocol_file("paper_analysis.toml"))
    >>> plan.anovas[0].id, plan.anovas[0].within, plan.unknown_levels
    ('kata_naturalness', ('method',), 'error')
    """
    path = Path(path)
    doc = load_toml(path)
    spec = validate(PlanDocument, doc, path)
    head, exclude = spec.plan, spec.exclude
    entries = [(a, field_path(("anova", i), doc)) for i, a in enumerate(spec.anova)]
    return Plan(
        name=head.name,
        source=str(path),
        anovas=tuple(_anova(a, where) for a, where in entries if a.model == "anova"),
        models=tuple(_model(a, where) for a, where in entries if a.model != "anova"),
        posthocs=tuple(_posthoc(p, field_path(("posthoc", i), doc)) for i, p in enumerate(spec.posthoc)),
        free_reports=None if spec.free_reports is None else _free_reports(spec.free_reports),
        metrics=None if spec.metrics is None else _metrics(spec.metrics),
        levels={k: tuple(v) for k, v in spec.levels.items()},
        subject=head.subject,
        ss_type=head.ss_type,
        unknown_levels=head.unknown_levels,
        exclude=ExcludeSpec() if exclude is None else _exclude(exclude, doc),
    )


def _anova(a: AnovaTable, where: str) -> AnovaSpec:
    return AnovaSpec(
        id=a.id,
        title=a.title or a.id,
        block=a.block,
        scale=a.scale,
        within=tuple(a.within),
        between=tuple(a.between),
        paper=a.paper,
        where=where,
    )


def _model(a: AnovaTable, where: str) -> ModelSpec:
    assert a.stimulus is not None  # the schema requires the stimulus column of a mixed model (AnovaTable)
    return ModelSpec(
        id=a.id,
        title=a.title or a.id,
        model=a.model,
        block=a.block,
        scale=a.scale,
        stimulus=a.stimulus,
        within=tuple(a.within),
        between=tuple(a.between),
        slopes=tuple(a.slopes),
        reml=True if a.reml is None else a.reml,
        ddf=a.ddf or "satterthwaite",
        link=a.link or "logit",
        paper=a.paper,
        where=where,
    )


def _metrics(m: MetricsTable) -> MetricsSpec:
    return MetricsSpec(scales=tuple(m.scales), figure=tuple(m.figure))


def _posthoc(p: PosthocTable, where: str) -> PosthocSpec:
    return PosthocSpec(
        id=p.id,
        title=p.title or p.id,
        anova=p.anova,
        factor=p.factor,
        reference=p.reference,
        padjust=p.padjust,
        paper=p.paper,
        where=where,
    )


def _free_reports(f: FreeReportsTable) -> FreeReportSpec:
    categories = []
    for cid, c in f.categories.items():
        words: dict[str, tuple[str, ...]] = {  # as written
            lang: tuple(getattr(c, lang)) for lang in ("en", "de") if lang in c.model_fields_set
        }
        categories.append(Category(id=cid, label=c.label or cid, words=words, paper=c.paper))
    return FreeReportSpec(categories=tuple(categories), group=f.group, by=f.by, negations=tuple(f.negations))


def _exclude(e: ExcludeTable, doc: dict) -> ExcludeSpec:
    rules = tuple(
        ExcludeRule(
            column=r.column,
            below=r.below,
            above=r.above,
            equals=tuple(r.equals or ()),
            level=r.level,
            reason=r.reason,
            where=field_path(("exclude", "rules", i), doc),
        )
        for i, r in enumerate(e.rules)
    )
    return ExcludeSpec(participants=tuple(e.participants), flagged_trials=e.flagged_trials, rules=rules)
