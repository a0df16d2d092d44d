"""Rendering of a plan's results: readable text tables and one self-contained HTML report.

The HTML page embeds its figures as base64 PNG (no external files, scripts or fonts): per ANOVA the
cell means with 95% confidence intervals (t interval of the subjects' cell values, per level and
group, in the plan's level order as in the tables; every interval drawn to its true ends, past the rating
scale if need be), the free-report shares per group, and ratings against stimulus metrics. Data from simulated
observers carry a SIMULATED DATA banner at the top of the page and the text.
"""

from __future__ import annotations

import base64
import html
import io
import itertools
import textwrap
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.figure import Figure  # not pyplot: rendering never touches the user's backend
from matplotlib.ticker import MaxNLocator

from morphlab.analysis.engine import format_effect, format_p
from morphlab.analysis.plan import FIGURE_METRICS, AnovaOutcome, MetricsOutcome, ModelOutcome, PlanResult
from morphlab.analysis.plan.models import ddf_name, effects
from morphlab.analysis.plan.results import ClmmOutcome, LmmOutcome
from morphlab.responses import SCALE_POINTS

SIMULATED = "SIMULATED DATA: these responses come from simulated observers (analysis/simulate.py), not from people."
MIXED = (
    "SIMULATED DATA MIXED WITH REAL: {k} of the {n} participants analysed are simulated observers "
    "(analysis/simulate.py), analysed with the real ones on request (--include simulated)."
)
MAUCHLY_ALPHA = 0.05
TITLE_CHARS_PER_INCH = 11  # characters of a 9-point figure title per inch of figure width


# --- text ----------------------------------------------------------------------------------


def shown(path) -> str:
    """A file as the report names it: relative to the current folder when inside it, else its name alone
    (a report is shared; the machine's folders are nobody's business)."""
    p = Path(path)
    try:
        return p.resolve().relative_to(Path.cwd().resolve()).as_posix()
    except (ValueError, OSError):
        return p.name


def banner(res: PlanResult) -> str | None:
    """The warning that heads the report: every participant simulated, or some of them; None for real data."""
    if not res.simulated:
        return None
    people = res.participants
    k = int((people["simulated"] == "yes").sum()) if "simulated" in people.columns else 0
    return SIMULATED if k in (0, len(people)) else MIXED.format(k=k, n=len(people))


def data_text(res: PlanResult) -> str:
    """Every data file analysed, as the report names them."""
    return "; ".join(shown(f) for f in res.data_files)


def repetition_text(res: PlanResult) -> str:
    """How repeated showings of a movie enter the analyses."""
    return (
        f"Each movie was shown up to {res.repetitions} times to a participant (column repetition): a participant's "
        "ratings of one movie (and part) were averaged over its showings, then over the movies of a design cell, "
        "before the cell means and the ANOVAs."
        + (" The mixed models take every showing's rating, nothing averaged." if res.models else "")
    )


def _rows(frame: pd.DataFrame) -> Iterator[Any]:
    """The rows of a result table as named tuples (`DataFrame.itertuples`). Typed Any: a field's type is its
    column's, which the table's contract fixes and the checker cannot see (pandas-stubs gives any scalar)."""
    return frame.itertuples()


def _run_text(run) -> str:
    return f"run {run.run_id}, started {run.started}" if run is not None else ""


def sphericity_note(row) -> str:
    """How sphericity bears on one effect (empty for effects with one df or between-only effects)."""
    if np.isnan(row["eps_GG"]) or row["df1"] <= 1 or row["eps_GG"] >= 1:
        return ""
    test = "" if np.isnan(row["mauchly_p"]) else f"Mauchly W = {row['mauchly_W']:.2f}, {format_p(row['mauchly_p'])}"
    violated = not np.isnan(row["mauchly_p"]) and row["mauchly_p"] < MAUCHLY_ALPHA
    verdict = (
        "sphericity rejected: read the Greenhouse-Geisser test"
        if violated
        else "sphericity not rejected"
        if test
        else "no Mauchly test (too few subjects)"
    )
    return (
        f"{test + '; ' if test else ''}{verdict}; ε_GG = {row['eps_GG']:.2f}, ε_HF = {row['eps_HF']:.2f}; "
        f"GG: {format_effect(row, correction='GG')}"
    )


def anova_text(o: AnovaOutcome) -> str:
    lines = [
        f"{o.spec.id}: {o.spec.title}",
        f"  {o.result.design}",
        f"  data: block '{o.spec.block}', scale '{o.spec.scale}'",
    ]
    if o.spec.paper:
        lines.append(f"  paper: {o.spec.paper}")
    width = max(len(e) for e in o.result.table["effect"])
    for _, row in o.result.table.iterrows():
        lines.append(f"  {row['effect']:<{width}}  {format_effect(row)}")
        note = sphericity_note(row)
        if note:
            lines.append(f"  {'':<{width}}    {note}")
    factors = [*o.spec.within, *o.spec.between]
    lines.append(f"  cell means ({' / '.join(factors)}): M, SD, n, 95% CI of the subjects' cell values")
    lines += [
        f"    {' / '.join(str(getattr(r, f)) for f in factors)}: M = {r.mean:.2f}, SD = {_r(r.sd)}, n = {r.n}, "
        f"[{_r(r.ci_low)}, {_r(r.ci_high)}]"
        for r in _rows(o.summary)
    ]
    return "\n".join(lines)


def posthoc_rows(table: pd.DataFrame) -> list[str]:
    return [
        f"{r.A} vs {r.B}: M = {r.mean_A:.2f} vs {r.mean_B:.2f}, t({r.dof:.0f}) = {r.T:.2f}, "
        f"p = {r.p_unc:.3f}, p_{r.p_adjust} = {r.p_corr:.3f}, d = {r.cohen_d:.2f}"
        for r in _rows(table)
    ]


MODEL_NAMES = {"lmm": "linear mixed model (lmm)", "clmm": "cumulative-link mixed model (clmm)"}
TRIAL_ROWS = "every rating row, nothing averaged: one per participant, stimulus, part and showing, after the exclusions"


def model_head(o: ModelOutcome) -> str:
    """What was fitted, in one line: the model, its estimation, the formula and the rows it saw."""
    r = o.result
    if isinstance(o, LmmOutcome):
        how = "REML" if o.result.reml else "ML"
    else:
        how = f"{o.result.link} link, {o.result.method}"
    groups = ", ".join(f"{g} {n}" for g, n in r.n_groups.items())
    return f"{MODEL_NAMES[o.spec.model]}, {how}: {r.formula}; {r.n_obs} ratings (levels: {groups})"


def variance_rows(o: ModelOutcome) -> list[str]:
    """The variance components, one line each (lmm: also the correlations of a random intercept and slopes)."""
    v = o.result.variance
    if isinstance(o, ClmmOutcome):
        return [f"{r.group}: (Intercept): variance = {r.variance:.3f}, SD = {r.sd:.3f}" for r in _rows(v)]
    out = []
    for r in _rows(v):
        if isinstance(r.var2, str):
            out.append(f"{r.group}: corr({r.var1}, {r.var2}) = {_r(r.sd_or_corr)}")
        else:
            name = r.group if r.group == "Residual" else f"{r.group}: {r.var1}"
            out.append(f"{name}: variance = {r.variance:.3f}, SD = {r.sd_or_corr:.3f}")
    return out


def tests_text(o: ModelOutcome) -> list[str]:
    """Each effect's test in APA style: F with the fit's denominator df (lmm) or the likelihood-ratio chi-square
    (clmm)."""
    if isinstance(o, ClmmOutcome):
        return [f"χ²({r.df}) = {r.chisq:.2f}, {format_p(r.p)}" for r in _rows(o.result.lrt)]
    return [f"F({r.num_df:.0f}, {r.den_df:.2f}) = {r.F:.2f}, {format_p(r.p)}" for r in _rows(o.result.anova)]


def _effect_tests(o: ModelOutcome) -> pd.DataFrame:
    """The tests of a model's effects as its engine gives them: type III F (lmm) or likelihood ratio (clmm)."""
    return o.result.anova if isinstance(o, LmmOutcome) else o.result.lrt


def _levels_text(row: dict, factors) -> str:
    """The factor levels of one row of marginal means (factors averaged over are empty there)."""
    return " / ".join(row[f] for f in factors if isinstance(row[f], str))


def model_text(o: ModelOutcome) -> str:
    """One mixed model as text: the fit, its tests, variance components, means or probabilities, warnings."""
    r, factors = o.result, list(o.spec.factors)
    lines = [f"{o.spec.id}: {o.spec.title}", f"  {model_head(o)}"]
    lines.append(f"  data: block '{o.spec.block}', scale '{o.spec.scale}': {TRIAL_ROWS}")
    lines.append(f"  contrasts: {r.contrasts}")
    if o.spec.paper:
        lines.append(f"  paper: {o.spec.paper}")
    lines += [f"  warning: {w}" for w in r.warnings]
    if isinstance(o, LmmOutcome):
        lines.append(f"  type III F tests, {ddf_name(o.result.ddf)} df:")
    else:
        lines.append("  likelihood-ratio tests (each term against the model without it):")
    tests = _effect_tests(o)
    lines += [f"    {e}: {t}" for e, t in zip(tests["effect"], tests_text(o), strict=True)]
    lines += ["  variance components:"] + [f"    {v}" for v in variance_rows(o)]
    if isinstance(o, LmmOutcome):
        lines.append(f"  estimated marginal means (SE, {ddf_name(o.result.ddf)} df, 95% CI):")
        lines += [
            f"    {m['effect']} {_levels_text(m, factors)}: {m['emmean']:.2f} (SE {m['se']:.3f}, df {m['df']:.1f}) "
            f"[{m['lower']:.2f}, {m['upper']:.2f}]"
            for m in o.emmeans.to_dict("records")
        ]
        lines.append("  pairwise contrasts of each factor's means (Holm-adjusted within the factor):")
        lines += [
            f"    {c.contrast}: {c.estimate:.2f} (SE {c.se:.3f}), t({c.df:.1f}) = {c.t:.2f}, "
            f"{format_p(c.p).replace('p', 'p_holm', 1)}"
            for c in _rows(o.contrasts)
        ]
    else:
        lines.append(
            "  thresholds: " + ", ".join(f"{t.threshold} = {t.estimate:.2f}" for t in _rows(o.result.thresholds))
        )
        lines.append("  predicted category probabilities (random effects at 0; 95% CI):")
        for key, part in o.result.probabilities.groupby(factors, sort=False):
            cells = ", ".join(f"{p.rating}: {p.prob:.2f} [{p.lower:.2f}, {p.upper:.2f}]" for p in _rows(part))
            lines.append(f"    {' / '.join(map(str, key if isinstance(key, tuple) else (key,)))}: {cells}")
    return "\n".join(lines)


def text_report(res: PlanResult, power: pd.DataFrame | None = None, run=None) -> str:
    """All results as plain text (the readable form of the CSV tables); run: the output RunFolder (its id and
    start time head the text, as in report.html, so that the two are seen to come from one run)."""
    out = []
    if (head := banner(res)) is not None:
        out += [head, ""]
    out += [res.plan.name, f"plan: {shown(res.plan.source)}", f"data: {data_text(res)}", _sample_text(res)]
    out += [_run_text(run), ""] if run is not None else [""]
    sel = res.selection
    if sel and (sel.excluded or sel.notes):
        out += ["Left out before the analyses"] + [f"  {e.line()}" for e in sel.excluded]
        out += [f"  {n}" for n in sel.notes] + [""]
    if sel and not sel.flagged.empty:
        out += [f"Movie showings with flagged timing ({len(sel.flagged)})"]
        out += [
            f"  {r.participant} {r.block}/{r.stimulus} showing {r.repetition}, trial {r.trial}: {r.flag} "
            f"[answers: {r.answers}]"
            for r in _rows(sel.flagged)
        ] + [""]
    if res.dropped:
        out += ["Participants left out"] + [f"  {line}" for line in res.dropped_lines()] + [""]
    if res.repetitions > 1:
        out += ["Repeated showings", f"  {repetition_text(res)}"]
        if res.test_retest is not None and not res.test_retest.empty:
            out.append("  test-retest: ratings of one participant, movie and part in two showings")
            out += [
                f"    {r.block} {r.scale}, showing {r.repetition_a} vs {r.repetition_b}: n = {r.n}, "
                f"r = {_r(r.pearson_r)}, rho = {_r(r.spearman_rho)}, identical {_share(r.identical)}"
                for r in _rows(res.test_retest)
            ]
        out.append("")
    out += [anova_text(o) + "\n" for o in res.anovas]
    out += [model_text(o) + "\n" for o in res.models]
    for p in res.posthocs:
        out += [f"{p.spec.id}: {p.spec.title}"] + ([f"  paper: {p.spec.paper}"] if p.spec.paper else [])
        out += ["  " + line for line in posthoc_rows(p.table)] + [""]
    if res.free_reports:
        fro = res.free_reports
        out.append("Free reports: share of each group reporting each category at least once")
        for coding, part in fro.shares.groupby("coding", sort=False):
            out.append(f"  coding: {coding}")
            for cat, rows in part.groupby("label", sort=False):
                cells = ", ".join(f"{r.group} {r.n_reporting}/{r.n_group} ({100 * r.share:.0f}%)" for r in _rows(rows))
                paper = rows["paper"].iloc[0]
                out.append(f"    {cat}: {cells}" + (f"   [paper: {paper}]" if paper else ""))
        if fro.agreement is not None:
            out.append("  keyword vs manual coding (Cohen's kappa):")
            out += [
                f"    {r.label}: kappa = {r.kappa:.2f}, agreement {100 * r.agreement:.1f}% of {r.n_reports} reports "
                f"({r.keyword_positive} vs {r.manual_positive} positive)"
                for r in _rows(fro.agreement)
            ]
        out.append("")
    if res.metrics:
        out.append("Ratings vs stimulus metrics (stimulus means)")
        out += [
            f"  {r.block} {r.scale} ~ {r.metric}: n = {r.n}, Pearson r = {r.pearson_r:.2f} (p = {r.pearson_p:.3f}), "
            f"Spearman rho = {r.spearman_rho:.2f} (p = {r.spearman_p:.3f})"
            for r in _rows(res.metrics.correlations)
        ]
        if res.metrics.unmatched:
            out.append(f"  rated stimuli without metrics: {', '.join(res.metrics.unmatched)}")
        out.append("")
    if power is not None:
        out.append(
            f"Power by simulation ({int(power['n_sims'].iloc[0])} studies per analysis, alpha = .05, "
            f"participants: {power['subjects'].iloc[0]})"
        )
        out += [
            f"  {r.analysis} {r.effect}: F({r.df1:.0f}, {r.df2:.0f}) power = {r.power:.3f} "
            f"[{r.power_low:.3f}, {r.power_high:.3f}], GG {r.power_GG:.3f}, median F = {r.median_F:.2f}"
            for r in _rows(power)
        ]
        out.append("")
    if res.notes:
        out += ["Notes"] + [f"  {n}" for n in res.notes]
    return "\n".join(out).rstrip() + "\n"


def _sample_text(res: PlanResult) -> str:
    people = res.participants
    if "group" in people.columns:
        counts = people["group"].value_counts(sort=False)
        return f"{len(people)} participants (" + ", ".join(f"{g} {n}" for g, n in counts.items()) + ")"
    return f"{len(people)} participants"


# --- figures -------------------------------------------------------------------------------


def _png(fig: Figure) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    return buf.getvalue()


def means_plot(means: pd.DataFrame, factors: list[str], levels: dict[str, list], title: str, ylabel: str) -> Figure:
    """Means with 95% intervals (columns mean, ci_low, ci_high): x = levels of the first factor, one line per
    combination of the others, both in the order of `levels` (factor -> its levels). Every interval is drawn to
    its true ends: the axis reaches past the rating scale when an interval does (few subjects, high variance),
    the scale's range stays marked by a band."""
    x_factor, *others = factors
    s = means.astype({f: pd.CategoricalDtype(levels[f]) for f in factors})
    order = levels[x_factor]
    width = max(5.0, 0.9 * len(order) + 2)
    fig = Figure(figsize=(width, 3.4), layout="constrained")
    title = textwrap.fill(title, int(TITLE_CHARS_PER_INCH * width))  # a long title wraps, never runs off the page
    ax = fig.subplots()
    series = s.groupby(others, sort=True, observed=True) if others else [((), s)]  # sorted: categories' order
    n_series = s.groupby(others, observed=True).ngroups if others else 1
    offsets = np.linspace(-0.12, 0.12, n_series) if n_series > 1 else [0.0]
    for k, (key, part) in enumerate(series):
        key = key if isinstance(key, tuple) else (key,)
        part = part.set_index(x_factor).reindex(order)
        x = np.arange(len(order)) + offsets[k]
        ax.errorbar(
            x,
            part["mean"],
            yerr=[part["mean"] - part["ci_low"], part["ci_high"] - part["mean"]],
            marker="o",
            capsize=3,
            label=" / ".join(map(str, key)) or "all",
        )
    ax.set_xticks(np.arange(len(order)), [str(v) for v in order], rotation=20, ha="right", fontsize=8)
    ax.set_ylabel(ylabel)
    low = np.nanmin([1.0, s["ci_low"].min()])  # NaN ends (one subject in a cell) draw no bar
    high = np.nanmax([float(SCALE_POINTS), s["ci_high"].max()])
    pad = 0.05 * (high - low)
    ax.set_ylim(low - pad, high + pad)
    ax.axhspan(1, SCALE_POINTS, color="0.92", zorder=0)
    if low < 1 or high > SCALE_POINTS:
        ax.set_title(f"{title}\n(grey band: the rating scale 1-{SCALE_POINTS}; CIs reach past it)", fontsize=9)
    else:
        ax.set_title(title, fontsize=9)
    if others:
        ax.legend(fontsize=7, title=" / ".join(others), title_fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5))
    return fig


def anova_plot(o: AnovaOutcome) -> Figure:
    """Cell means with 95% CIs of the subjects' cell values (`means_plot`), in the plan's level order."""
    factors = [*o.spec.within, *o.spec.between]
    levels = {f: list(o.cells[f].cat.categories) for f in factors}
    return means_plot(o.summary, factors, levels, o.spec.title, f"{o.spec.scale} (mean, 95% CI)")


def anova_figure(o: AnovaOutcome) -> bytes:
    """`anova_plot` as PNG."""
    return _png(anova_plot(o))


def probability_plot(probs: pd.DataFrame, factors: list[str], levels: dict[str, list], title: str) -> Figure:
    """Predicted probability of each rating with 95% intervals: x = the rating categories, one series per level
    of the first factor, one panel per combination of the other factors (levels in the order of `levels`)."""
    x_factor, *others = factors
    panels = list(itertools.product(*(levels[f] for f in others)))
    ratings = list(dict.fromkeys(probs["rating"]))
    ncols = min(3, len(panels))
    nrows = -(-len(panels) // ncols)
    fig = Figure(figsize=(3.4 * ncols + 1.6, 2.6 * nrows + 0.6), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False, sharey=True)
    series = levels[x_factor]
    offsets = np.linspace(-0.25, 0.25, len(series)) if len(series) > 1 else [0.0]
    top = min(1.0, 1.1 * float(probs["upper"].max()))
    for ax, key in zip(axes.flat, panels, strict=False):
        part = probs
        for f, v in zip(others, key, strict=True):
            part = part[part[f] == v]
        for k, level in enumerate(series):
            p = part[part[x_factor] == level].set_index("rating").reindex(ratings)
            ax.errorbar(
                np.arange(len(ratings)) + offsets[k],
                p["prob"],
                yerr=[p["prob"] - p["lower"], p["upper"] - p["prob"]],
                marker="o",
                markersize=3,
                capsize=2,
                linewidth=1,
                color=f"C{k}",
                label=str(level),
            )
        ax.set_xticks(np.arange(len(ratings)), ratings)
        ax.set_xlabel("rating", fontsize=8)
        ax.set_ylim(0, top)
        ax.tick_params(labelsize=7)
        ax.grid(axis="y", alpha=0.3)
        ax.set_title(" / ".join(f"{f} {v}" for f, v in zip(others, key, strict=True)), fontsize=8)
    for ax in axes.flat[len(panels) :]:
        ax.set_visible(False)
    for ax in axes[:, 0]:
        ax.set_ylabel("predicted probability\n(95% CI)", fontsize=8)
    fig.suptitle(f"{title}\n(random effects at 0)", fontsize=9)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, title=x_factor, loc="outside right center", fontsize=7, title_fontsize=7)
    return fig


def model_plot(o: ModelOutcome) -> Figure:
    """lmm: the estimated marginal means of every cell with 95% CIs (`means_plot`); clmm: the predicted
    probability of each rating per cell with 95% CIs (`probability_plot`); levels in the plan's order."""
    factors = list(o.spec.factors)
    levels = {f: list(o.rows[f].cat.categories) for f in factors}
    if isinstance(o, ClmmOutcome):
        return probability_plot(o.result.probabilities, factors, levels, o.spec.title)
    cells = o.emmeans[o.emmeans["effect"] == effects(o.spec)[-1]]
    means = cells.rename(columns={"emmean": "mean", "lower": "ci_low", "upper": "ci_high"})
    return means_plot(means, factors, levels, o.spec.title, f"{o.spec.scale} (estimated mean, 95% CI)")


def shares_figure(shares: pd.DataFrame) -> bytes:
    """Bars: share of each group reporting each category (first coding: manual if present)."""
    coding = "manual" if (shares["coding"] == "manual").any() else "keywords"
    table = shares[shares["coding"] == coding].pivot_table(index="label", columns="group", values="share", sort=False)
    fig = Figure(figsize=(6.5, 3.2), layout="constrained")
    ax = fig.subplots()
    width = 0.8 / table.shape[1]
    for k, group in enumerate(table.columns):
        ax.bar(np.arange(len(table)) + (k - (table.shape[1] - 1) / 2) * width, 100 * table[group], width, label=group)
    ax.set_xticks(np.arange(len(table)), table.index, rotation=15, ha="right", fontsize=8)
    ax.set_ylabel("% of group reporting")
    ax.set_ylim(0, 100)
    ax.set_title(f"Free reports ({coding} coding)", fontsize=9)
    ax.legend(fontsize=8)
    return _png(fig)


def metrics_figure(m: MetricsOutcome) -> bytes | None:
    """Stimulus mean ratings against the plan's figure metrics: one row per scale, one column per metric, one
    colour per block, Pearson r per block in each panel's title; None without shared stimuli or metrics."""
    joined = m.means.merge(m.metrics, on="stimulus", how="inner")
    cols, scales = list(m.figure), list(dict.fromkeys(joined["scale"]))
    if joined.empty or not cols:
        return None
    fig = Figure(figsize=(2.9 * len(cols), 2.6 * len(scales) + 0.4), layout="constrained")
    axes = fig.subplots(len(scales), len(cols), squeeze=False, sharey="row")
    blocks = list(dict.fromkeys(joined["block"]))
    r = m.correlations.set_index(["block", "scale", "metric"])["pearson_r"]
    for i, scale in enumerate(scales):
        part = joined[joined["scale"] == scale]
        for j, metric in enumerate(cols):
            ax = axes[i, j]
            for k, block in enumerate(blocks):
                b = part[part["block"] == block]
                ax.scatter(b[metric], b["mean"], s=24, color=f"C{k}", label=block)
            rs = ", ".join(f"{block} r = {_r(r.get((block, scale, metric), np.nan))}" for block in blocks)
            ax.set_title(f"{FIGURE_METRICS.get(metric, metric)}\n{rs}", fontsize=8)
            ax.set_xlabel(metric, fontsize=9)
            if j == 0:
                ax.set_ylabel(f"mean {scale} rating", fontsize=9)
            ax.xaxis.set_major_locator(MaxNLocator(4))
            ax.tick_params(labelsize=7)
            ax.grid(alpha=0.3)
    fig.legend(*axes[0, 0].get_legend_handles_labels(), loc="outside upper center", ncols=len(blocks), fontsize=8)
    return _png(fig)


def _r(value: float) -> str:
    return "n/a" if np.isnan(value) else f"{value:.2f}"  # n/a: a constant metric, too few stimuli or subjects


def _share(value: float) -> str:
    return "n/a" if np.isnan(value) else f"{100 * value:.0f}%"


def figures(res: PlanResult) -> dict[str, bytes]:
    """Every figure of the report as PNG bytes, keyed by a file-name stem."""
    out = {f"anova_{o.spec.id}": anova_figure(o) for o in res.anovas}
    out |= {f"model_{o.spec.id}": _png(model_plot(o)) for o in res.models}
    if res.free_reports:
        out["free_reports_shares"] = shares_figure(res.free_reports.shares)
    if res.metrics and (png := metrics_figure(res.metrics)) is not None:
        out["ratings_vs_metrics"] = png
    return out


# --- HTML ----------------------------------------------------------------------------------

_CSS = """
body { font-family: sans-serif; max-width: 72em; margin: 1em auto; padding: 0 1em; color: #222; }
.simulated { background: #b00020; color: #fff; font-weight: bold; padding: .6em 1em; font-size: 1.2em; }
table { border-collapse: collapse; margin: .5em 0 1em; font-size: .85em; }
th, td { border: 1px solid #bbb; padding: .2em .5em; text-align: left; }
th { background: #eee; }
.note { color: #555; font-size: .9em; }
.warning { color: #8a3b00; font-weight: bold; }
img { max-width: 100%; display: block; margin: .5em 0; }
"""


def _table(frame: pd.DataFrame, table_id: str, floats: int = 3) -> str:
    counts = [str(c) == "n" or str(c).startswith(("df", "n_", "dof")) for c in frame.columns]

    def cell(v, count: bool):
        if isinstance(v, float):
            return "" if np.isnan(v) else f"{v:.0f}" if count and v.is_integer() else f"{v:.{floats}f}"
        return html.escape(str(v))

    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in frame.columns)
    body = "".join(
        "<tr>" + "".join(f"<td>{cell(v, k)}</td>" for v, k in zip(row, counts, strict=True)) + "</tr>"
        for row in frame.itertuples(index=False)
    )
    return f'<table id="{table_id}"><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>'


def _img(png: bytes, alt: str) -> str:
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{base64.b64encode(png).decode()}">'


def _anova_section(o: AnovaOutcome, png: bytes) -> str:
    rows = []
    for _, r in o.result.table.iterrows():
        rows.append(
            {
                "effect": r["effect"],
                "test": format_effect(r),
                "η²G": r["eta2_g"],
                "ε GG": r["eps_GG"],
                "ε HF": r["eps_HF"],
                "GG-corrected": format_effect(r, correction="GG")
                if not np.isnan(r["eps_GG"]) and r["eps_GG"] < 1
                else "",
                "Mauchly W": r["mauchly_W"],
                "Mauchly p": r["mauchly_p"],
            }
        )
    notes = [
        f"<li>{html.escape(r['effect'])}: {html.escape(n)}</li>"
        for _, r in o.result.table.iterrows()
        if (n := sphericity_note(r))
    ]
    summary = o.summary.rename(columns={"ci_low": "95% CI low", "ci_high": "95% CI high"})
    parts = [
        f'<section id="anova-{o.spec.id}"><h2>{html.escape(o.spec.title)}</h2>',
        f'<p class="note">{html.escape(o.result.design)}; block {html.escape(o.spec.block)}, '
        f"scale {html.escape(o.spec.scale)}</p>",
    ]
    if o.spec.paper:
        parts.append(f"<p><b>Paper:</b> {html.escape(o.spec.paper)}</p>")
    parts.append(_table(pd.DataFrame(rows), f"table-anova-{o.spec.id}"))
    parts.append(
        "<p><b>Sphericity:</b></p><ul class='note'>"
        + ("".join(notes) or "<li>no within effect with more than one df</li>")
        + "</ul>"
    )
    parts.append(_img(png, f"cell means of {o.spec.id}"))
    parts.append(_table(summary, f"table-cells-{o.spec.id}"))
    return "".join(parts) + "</section>"


def _p_text(frame: pd.DataFrame) -> pd.DataFrame:
    """p columns as text for a table: three decimals, two significant digits below .001 (never "0.000")."""
    cols = [c for c in frame.columns if c == "p" or str(c).startswith("p_") and c != "p_adjust"]
    return frame.assign(**{c: frame[c].map(lambda p: f"{p:.3f}" if p >= 0.001 else f"{p:.2g}") for c in cols})


def _tests_table(o: ModelOutcome) -> pd.DataFrame:
    """The tests of a model's effects, each written out after its effect (`tests_text`)."""
    table = _p_text(_effect_tests(o))
    table.insert(1, "test", tests_text(o))
    return table


def probability_table(o: ClmmOutcome) -> pd.DataFrame:
    """A clmm's cell probabilities wide: one row per cell, one column per rating, "prob [lower, upper]"."""
    probs = o.result.probabilities
    factors = list(o.spec.factors)
    text = probs.assign(cell=[f"{r.prob:.3f} [{r.lower:.3f}, {r.upper:.3f}]" for r in _rows(probs)])
    cells = pd.MultiIndex.from_frame(probs[factors].drop_duplicates())  # the engine's order: the plan's levels
    wide = text.pivot(index=factors, columns="rating", values="cell").reindex(cells).reset_index()
    wide.columns = [*factors, *(f"P({r})" for r in wide.columns[len(factors) :])]
    return wide


def _model_section(o: ModelOutcome, png: bytes) -> str:
    r, sid = o.result, o.spec.id
    parts = [
        f'<section id="model-{sid}"><h2>{html.escape(o.spec.title)}</h2>',
        f'<p class="note">{html.escape(model_head(o))}; block {html.escape(o.spec.block)}, scale '
        f"{html.escape(o.spec.scale)}: {TRIAL_ROWS}.</p>",
        f"<p class='note'><b>Contrasts:</b> {html.escape(r.contrasts)}.</p>",
    ]
    if o.spec.paper:
        parts.append(f"<p><b>Paper:</b> {html.escape(o.spec.paper)}</p>")
    if r.warnings:
        parts.append(
            f"<ul class='warning' id='warnings-{sid}'>"
            + "".join(f"<li>{html.escape(w)}</li>" for w in r.warnings)
            + "</ul>"
        )
    else:
        fine = "not singular, converged" if isinstance(o, LmmOutcome) else "converged, Hessian positive definite"
        parts.append(f"<p class='note' id='warnings-{sid}'>Fit: no warnings ({fine}).</p>")
    if isinstance(o, LmmOutcome):
        ddf = ddf_name(o.result.ddf)
        parts += [
            f"<p><b>Type III F tests</b> ({ddf} denominator df)</p>",
            _table(_tests_table(o), f"table-model-{sid}"),
            "<p><b>Variance components</b></p>",
            _table(r.variance.fillna(""), f"table-variance-{sid}"),
            _img(png, f"estimated marginal means of {sid}"),
            f"<p><b>Estimated marginal means</b> (95% CI, {ddf} df; averaged over the other factors with "
            "equal weights)</p>",
            _table(o.emmeans.fillna(""), f"table-emmeans-{sid}"),
            "<p><b>Pairwise contrasts</b> of each factor's means (Holm-adjusted within the factor)</p>",
            _table(_p_text(o.contrasts), f"table-contrasts-{sid}"),
            "<p><b>Fixed-effect coefficients</b> (sum-to-zero coding)</p>",
            _table(_p_text(r.fixed), f"table-fixed-{sid}"),
        ]
    else:
        parts += [
            "<p><b>Likelihood-ratio tests</b> (each term against the model without it)</p>",
            _table(_tests_table(o), f"table-model-{sid}"),
            "<p><b>Variance components</b> (random intercepts)</p>",
            _table(r.variance, f"table-variance-{sid}"),
            _img(png, f"predicted category probabilities of {sid}"),
            "<p><b>Predicted category probabilities</b> per cell, P(rating) [95% CI] (random effects at 0; delta "
            "method, clipped to 0..1)</p>",
            _table(probability_table(o), f"table-probabilities-{sid}"),
            "<p><b>Thresholds</b></p>",
            _table(_p_text(o.result.thresholds), f"table-thresholds-{sid}"),
            "<p><b>Fixed-effect coefficients</b> (sum-to-zero coding; Wald z tests)</p>",
            _table(_p_text(r.fixed), f"table-fixed-{sid}"),
        ]
    return "".join(parts) + "</section>"


def html_report(
    res: PlanResult, power: pd.DataFrame | None = None, figs: dict[str, bytes] | None = None, run=None
) -> str:
    """The whole report as one self-contained HTML page (figs: from `figures`, computed if not given; run: as
    in `text_report`)."""
    figs = figures(res) if figs is None else figs
    title = f"morphlab analysis: {res.plan.name}"
    body = []
    if (head := banner(res)) is not None:
        body.append(f'<div class="simulated" id="simulated-banner">{html.escape(head)}</div>')
    stamp = f"; {_run_text(run)}" if run is not None else ""
    body.append(
        f"<h1>{html.escape(title)}</h1><p class='note' id='provenance'>plan {html.escape(shown(res.plan.source))}; "
        f"data {html.escape(data_text(res))}; {html.escape(_sample_text(res))}{html.escape(stamp)}. "
        "Cell means with 95% t confidence intervals of the subjects' cell values, drawn to their computed ends "
        f"(past the rating scale where they reach past it; grey band: the scale 1-{SCALE_POINTS}); p values "
        "uncorrected unless marked GG (Greenhouse-Geisser) or Holm/Bonferroni.</p>"
    )
    sel = res.selection
    if sel and (sel.excluded or sel.notes):
        body.append(
            "<section id='exclusions'><h2>Left out before the analyses</h2><ul class='note'>"
            + "".join(f"<li>{html.escape(line)}</li>" for line in [*(e.line() for e in sel.excluded), *sel.notes])
            + "</ul></section>"
        )
    if sel and not sel.flagged.empty:
        body.append(
            "<section id='flagged-trials'><h2>Movie showings with flagged timing</h2><p class='note'>Showings whose "
            "movie duration or dropped frames were off by more than the protocol's threshold, and what became of "
            "their answers (exclude.flagged_trials = true in the plan leaves them out).</p>"
            + _table(sel.flagged.assign(file=sel.flagged["file"].map(shown)), "table-flagged-trials")
            + "</section>"
        )
    if res.repetitions > 1:
        body.append(
            f"<section id='repetitions'><h2>Repeated showings</h2><p class='note'>{html.escape(repetition_text(res))}"
            " Test-retest: the ratings of one participant, movie and part in two showings, across participants "
            "and movies.</p>"
            + (_table(res.test_retest, "table-test-retest") if res.test_retest is not None else "")
            + "</section>"
        )
    if res.dropped:
        body.append(
            "<section id='left-out'><h2>Participants left out</h2><ul class='note'>"
            + "".join(f"<li>{html.escape(line)}</li>" for line in res.dropped_lines())
            + "</ul></section>"
        )
    if res.notes:
        body.append("<ul class='note'>" + "".join(f"<li>{html.escape(n)}</li>" for n in res.notes) + "</ul>")
    body += [_anova_section(o, figs[f"anova_{o.spec.id}"]) for o in res.anovas]
    body += [_model_section(o, figs[f"model_{o.spec.id}"]) for o in res.models]
    for p in res.posthocs:
        body.append(
            f'<section id="posthoc-{p.spec.id}"><h2>Post hoc: {html.escape(p.spec.title)}</h2>'
            + (f"<p><b>Paper:</b> {html.escape(p.spec.paper)}</p>" if p.spec.paper else "")
            + _table(p.table, f"table-posthoc-{p.spec.id}")
            + "</section>"
        )
    if res.free_reports:
        fro = res.free_reports
        body.append(
            '<section id="free-reports"><h2>Free reports</h2>'
            "<p class='note'>Share of each group's participants who reported the category at least "
            "once (any movie).</p>"
            + _table(fro.shares, "table-free-shares")
            + _img(figs["free_reports_shares"], "free-report shares per group")
            + "<p class='note'>Reports naming each category, per method and group.</p>"
            + _table(fro.by_level, "table-free-by-level", floats=0)
        )
        if fro.agreement is not None:
            body.append(
                "<p class='note'>Keyword coding against the manual coding: percent agreement and "
                "Cohen's kappa per category.</p>" + _table(fro.agreement, "table-free-kappa")
            )
        body.append("</section>")
    if res.metrics:
        m = res.metrics
        body.append(
            '<section id="metrics"><h2>Ratings vs stimulus metrics</h2>'
            "<p class='note'>Mean rating per stimulus against each artifact metric; Pearson and "
            "Spearman correlations across stimuli.</p>"
            + _table(m.correlations, "table-metrics")
            + (_img(figs["ratings_vs_metrics"], "ratings against metrics") if "ratings_vs_metrics" in figs else "")
            + (
                f"<p class='note'>Rated stimuli without metrics: {html.escape(', '.join(m.unmatched))}</p>"
                if m.unmatched
                else ""
            )
            + "</section>"
        )
    if power is not None:
        body.append(
            f'<section id="power"><h2>Power by simulation</h2><p class="note">{int(power["n_sims"].iloc[0])} '
            "simulated studies per analysis under the simulated-observer response model "
            "(analysis/simulate.py), alpha = .05; 95% Wilson intervals.</p>"
            + _table(power, "table-power")
            + "</section>"
        )
    return (
        f'<!DOCTYPE html><html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>'
        f'<link rel="icon" href="data:,"><style>{_CSS}</style></head><body>{"".join(body)}</body></html>\n'
    )
