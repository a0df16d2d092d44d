"""Run an analysis plan on a response file and write every table, figure and the report."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from morphlab.analysis import report
from morphlab.analysis import responses as rsp
from morphlab.analysis.plan import read_plan, run_plan
from morphlab.analysis.power import plan_power


def analyze(plan_path, data_path, out_dir, coding=None, metrics=None, power_sims: int = 0, seed: int = 0) -> Path:
    """Run a plan on a response file and write every table, figure and report.html; returns the report path.

    Files in out_dir: anova.csv, cell_means.csv, posthoc.csv, free_reports_*.csv, metrics_*.csv,
    power.csv (with power_sims > 0), tables.txt, figures/*.png, report.html.
    """
    plan = read_plan(plan_path)
    data = rsp.read_responses(data_path)
    res = run_plan(plan, data, data_path, coding=coding, metrics=metrics)
    power = None
    if power_sims > 0:
        power = plan_power(plan, res.participants, n_sims=power_sims, seed=seed)
    out = Path(out_dir)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    tables = {
        "anova": pd.concat([o.result.table.assign(analysis=o.spec.id) for o in res.anovas]),
        "cell_means": pd.concat([o.summary.assign(analysis=o.spec.id) for o in res.anovas]),
    }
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
    for name, table in tables.items():
        table = table[["analysis", *table.columns.drop("analysis")]] if "analysis" in table.columns else table
        table.to_csv(out / f"{name}.csv", index=False)
    (out / "tables.txt").write_text(report.text_report(res, power), encoding="utf-8")
    figs = report.figures(res)
    for name, png in figs.items():
        (out / "figures" / f"{name}.png").write_bytes(png)
    path = out / "report.html"
    path.write_text(report.html_report(res, power, figs), encoding="utf-8")
    return path
