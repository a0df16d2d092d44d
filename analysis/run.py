"""Run an analysis plan on a response file and write every table, figure and the report into one run folder.

The output folder is a `morphlab.output.RunFolder` of kind "analyze": a new or empty folder, or one that an
earlier analyze run wrote, whose files this run removes (so nothing of a simulated run stays beside a real
one); other content is refused unless `force`. Every file is written atomically, report.html last, and the
folder's index is marked complete only when all are written. The path problems a user can fix (an empty
path, a file where the folder should be, a read-only place, an input inside the folder) are found before any
computation; the inputs are read and the plan run before the folder is touched, so a bad input leaves an
earlier run's results as they were.

Tables that a lab opens in a spreadsheet (every CSV here but data/) have their text cells made safe from
formula injection (`morphlab.output.spreadsheet_safe`); the response data in data/ stay verbatim.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from pathlib import Path

import pandas as pd

from morphlab.analysis import report
from morphlab.analysis.exclusions import check_include, read_data
from morphlab.analysis.plan import read_plan, run_plan
from morphlab.analysis.plan.models import fit_row
from morphlab.analysis.power import plan_power
from morphlab.analysis.simulate import SimulatedStudy, check_seed, write_study
from morphlab.errors import InputError
from morphlab.output import RunFolder, spreadsheet_safe

KIND = "analyze"


def analyze(
    plan_path: str | Path,
    data: str | Path | Iterable[str | Path] | SimulatedStudy,
    out_dir: str | Path,
    *,
    coding: str | Path | None = None,
    metrics: str | Path | None = None,
    power_sims: int = 0,
    seed: int = 0,
    force: bool = False,
    include: Iterable[str] = (),
    log: Callable[[str], None] | None = None,
) -> Path:
    """Run a plan on response data and write every table, figure and report.html into a run folder.

    Parameters
    ----------
    plan_path : str or Path
        Analysis plan TOML (e.g. ``morphlab.resources.protocol_file("paper_analysis.toml")``).
    data : str, Path, iterable of them, or SimulatedStudy
        Tidy responses (.csv, or .db/.sqlite with a ``responses`` table): one file or several analysed together
        (one per lab computer; a participant in two files is refused), or a simulated study, whose
        responses, coding sheet and metrics are written to ``data/`` of the output folder and analysed
        (``coding`` and ``metrics`` default to the study's).
    out_dir : str or Path
        Output folder: new, empty, or written by an earlier analyze run (see the module doc).
    coding, metrics : str or Path, optional
        Manual coding CSV of the free reports; per-stimulus metrics CSV.
    power_sims : int
        Simulated studies per analysis for the power table (0: none).
    seed : int
        Seed (>= 0) of the power simulation.
    force : bool
        Replace whatever the output folder holds.
    include : iterable of str
        Analyse what is left out by default (analysis/exclusions.py): "test" (participants of --test
        sessions), "simulated" (simulated observers beside real participants), "flagged" (the answers of
        flagged movie showings that the plan's exclude.flagged_trials leaves out).
    log : callable, optional
        Called with the note on a database whose sessions ran under more than one protocol, one line per step
        that left rows out before the analyses, one on the flagged movie showings, one per participant left
        out of an analysis and one per warning of a mixed-model fit (the CLI prints them on stderr).

    Returns
    -------
    Path
        The report.html written. Beside it: anova.csv, cell_means.csv (with ANOVAs), mixed_models.csv, lmm_*.csv
        and clmm_*.csv (with mixed models, `_model_tables`), posthoc.csv, free_reports_*.csv,
        metrics_*.csv, power.csv (with power_sims > 0), exclusions.csv (when something was left out),
        flagged_trials.csv (when showings were flagged), test_retest.csv (with repeated showings), tables.txt,
        figures/*.png and the index ``.morphlab-run.json``.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from morphlab.analysis.simulate import simulate_study
    >>> from morphlab.resources import protocol_file
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     path = analyze(protocol_file("paper_analysis.toml"), simulate_study(seed=1), pathlib.Path(tmp) / "res")
    ...     print(path.name, (path.parent / "tables.txt").read_text(encoding="utf-8").startswith("SIMULATED"))
    report.html True
    """
    if isinstance(power_sims, bool) or not isinstance(power_sims, int) or power_sims < 0:
        raise InputError("power_sims", None, f"expected a whole number >= 0, found {power_sims!r}")
    check_seed(seed)
    include = check_include(include)
    given = [] if isinstance(data, SimulatedStudy) else [data] if isinstance(data, (str, Path)) else list(data)
    inputs = [("plan", plan_path), ("--coding", coding), ("--metrics", metrics), *(("--data", p) for p in given)]
    check_out_folder(out_dir, [(k, v) for k, v in inputs if v is not None])
    plan = read_plan(plan_path)
    if power_sims and not plan.anovas:
        raise InputError(
            "--power",
            None,
            f'expected a plan with an ANOVA (model = "anova"; the power simulation covers ANOVAs), found only mixed '
            f"models in {plan.source}",
        )
    if isinstance(data, SimulatedStudy):  # our own data: the folder is claimed first, to hold them
        folder = RunFolder(out_dir, KIND, force=force)
        try:
            paths = write_study(data, folder)
            coding, metrics = coding or paths["coding"], metrics or paths["metrics"]
            files = read_data([paths["responses"]])
            res = run_plan(plan, files, files.source, coding=coding, metrics=metrics, include=include)
        except BaseException:
            folder.close()
            raise
    else:
        files = read_data(given)
        res = run_plan(plan, files, files.source, coding=coding, metrics=metrics, include=include)
        folder = RunFolder(out_dir, KIND, force=force)
    # sessions under two protocols pooled, what was left out, flagged showings, mixed-model fit warnings: on
    # stderr and in the report
    if log:
        for line in [*files.notes, *res.selection.lines(), *res.dropped_lines(), *res.model_warnings()]:
            log(line)
    with folder:
        power = plan_power(plan, res.participants, n_sims=power_sims, seed=seed) if power_sims > 0 else None
        for name, table in _tables(res, power).items():
            folder.write_text(f"{name}.csv", _spreadsheet_safe(table).to_csv(index=False))
        folder.write_text("tables.txt", report.text_report(res, power, run=folder))
        figs = report.figures(res)
        for name, png in figs.items():
            folder.write_bytes(f"figures/{name}.png", png)
        return folder.write_text("report.html", report.html_report(res, power, figs, run=folder))


def check_out_folder(out_dir, inputs: Iterable[tuple[str, str | Path]]) -> Path:
    """The output folder, checked before any work: a path given, not a file, in a writable place, and holding
    none of the inputs ((option, path) pairs: its files are replaced). InputError naming --out otherwise."""
    if out_dir is None or str(out_dir).strip() == "":
        raise InputError("--out", None, "expected an output folder, found an empty path")
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InputError("--out", None, f"expected a folder, found the file {str(out)!r}")
    existing = next(p for p in (out, *out.parents) if p.exists())
    if not existing.is_dir():
        raise InputError("--out", None, f"expected a folder for {str(out)!r}, found the file {str(existing)!r}")
    if not os.access(existing, os.W_OK) or not existing.stat().st_mode & 0o222:
        raise InputError("--out", None, f"expected a writable folder, {str(existing)!r} is read-only")
    for name, given in inputs:
        if Path(given).exists() and Path(given).resolve().is_relative_to(out.resolve()):
            raise InputError(
                name,
                None,
                f"{str(given)!r} lies inside the output folder {str(out)!r}, whose files an analyze run "
                "replaces; move it or choose another --out",
            )
    return out


def _tables(res, power: pd.DataFrame | None) -> dict[str, pd.DataFrame]:
    """The result tables by file stem, the analysis id first."""
    tables = {}
    if res.anovas:
        tables["anova"] = pd.concat([o.result.table.assign(analysis=o.spec.id) for o in res.anovas])
        tables["cell_means"] = pd.concat([o.summary.assign(analysis=o.spec.id) for o in res.anovas])
    tables |= _model_tables(res.models)
    if res.posthocs:
        tables["posthoc"] = pd.concat([p.table.assign(analysis=p.spec.id) for p in res.posthocs])
    if res.free_reports:
        fro = res.free_reports
        tables |= {
            "free_reports_coded": fro.coded,
            "free_reports_shares": fro.shares,
            "free_reports_by_level": fro.by_level,
        }
        if fro.agreement is not None:
            tables["free_reports_agreement"] = fro.agreement
    if res.metrics:
        tables |= {"metrics_correlations": res.metrics.correlations, "metrics_stimulus_means": res.metrics.means}
    if power is not None:
        tables["power"] = power
    if res.dropped:
        tables["left_out"] = pd.DataFrame([vars(d) for d in res.dropped])
    if res.selection.excluded:
        tables["exclusions"] = pd.DataFrame([e.row() for e in res.selection.excluded])
    if not res.selection.flagged.empty:
        tables["flagged_trials"] = res.selection.flagged.assign(file=lambda t: t["file"].map(report.shown))
    if res.test_retest is not None:
        tables["test_retest"] = res.test_retest
    return {
        name: table[["analysis", *table.columns.drop("analysis")]] if "analysis" in table.columns else table
        for name, table in tables.items()
    }


def _model_tables(models) -> dict[str, pd.DataFrame]:
    """The mixed models' tables, each model's rows under its analysis id: mixed_models (one row per fit),
    lmm_anova (type III F, Satterthwaite df), lmm_fixed, lmm_variance, lmm_emmeans, lmm_contrasts (Holm),
    clmm_lrt, clmm_thresholds, clmm_fixed, clmm_variance, clmm_probabilities."""
    if not models:
        return {}
    tables = {"mixed_models": pd.DataFrame([fit_row(o) for o in models])}
    parts = {
        "lmm": {
            "anova": lambda o: o.result.anova,
            "fixed": lambda o: o.result.fixed,
            "variance": lambda o: o.result.variance,
            "emmeans": lambda o: o.emmeans,
            "contrasts": lambda o: o.contrasts,
        },
        "clmm": {
            "lrt": lambda o: o.result.lrt,
            "thresholds": lambda o: o.result.thresholds,
            "fixed": lambda o: o.result.fixed,
            "variance": lambda o: o.result.variance,
            "probabilities": lambda o: o.result.probabilities,
        },
    }
    for kind, tabs in parts.items():
        mine = [o for o in models if o.spec.model == kind]
        for name, table in tabs.items() if mine else ():
            tables[f"{kind}_{name}"] = pd.concat([table(o).assign(analysis=o.spec.id) for o in mine], ignore_index=True)
    return tables


def _spreadsheet_safe(table: pd.DataFrame) -> pd.DataFrame:
    """Text cells and column names that a spreadsheet shows but never runs as a formula."""
    out = table.rename(columns=lambda c: spreadsheet_safe(str(c)))
    for col in out.columns:
        if not pd.api.types.is_numeric_dtype(out[col]):
            out[col] = out[col].map(spreadsheet_safe)
    return out
