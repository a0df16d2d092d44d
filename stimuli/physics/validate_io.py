"""Files and printout of validation results: the per-motion table, CSV and JSON, and the paper's Fig. 5.

The numeric checks are in morphlab.stimuli.physics.validate; this module only formats and writes them.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pandas as pd

from morphlab.output import RunFolder, spreadsheet_safe
from morphlab.stimuli.physics.artifacts import JOINT_LIMITS
from morphlab.stimuli.physics.validate import METRICS, MOVING_AVERAGE_S, Validation, table_rows


def format_table(result: Validation) -> str:
    """The metrics of one motion with unit, threshold and meaning, then the worst offenders and the notes."""
    lines = [
        f"== {result.name} ({int(result.metrics['frames'])} frames, {result.fps:g} Hz) ==",
        f"{'metric':26s} {'value':>10s}  {'unit':13s} {'threshold':20s} meaning",
    ]
    for key, value in result.metrics.items():
        unit, threshold, meaning = METRICS[key]
        lines.append(f"{key:26s} {value:10.4g}  {unit:13s} {threshold:20s} {meaning}")
    for key, label in (("joint_limit_worst", "worst joint"), ("collision_worst_pair", "deepest collision")):
        if result.details.get(key):
            lines.append(f"  {label}: {result.details[key]}")
    lines += [f"  note: {note}" for note in result.notes]
    return "\n".join(lines)


def _plain(x):
    """JSON has no NaN or infinity: null instead."""
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    return None if isinstance(x, float) and not math.isfinite(x) else x


def write_results(results: list[Validation], out: str | Path | RunFolder, force: bool = False) -> list[Path]:
    """validation.csv (one row per motion: stimulus and every metric), validation.json (units, thresholds and
    meanings of the metrics, the joint ranges, then per motion metrics, details and notes) and
    zmp_distance.png (Fig. 5), each written atomically.

    out: a RunFolder (the command line claims it before the work), or a folder path, claimed here as a
    "validate" run folder (new, empty, or an earlier validate run's; other content needs force). The CSV is
    for spreadsheets, so its stimulus names are made safe from formula injection (morphlab.output.spreadsheet_safe);
    the JSON keeps them verbatim.
    """
    if not isinstance(out, RunFolder):
        with RunFolder(out, "validate", force) as run:
            return write_results(results, run)
    table = pd.DataFrame(table_rows(results))
    table["stimulus"] = table["stimulus"].map(spreadsheet_safe)
    paths = [out.write_text("validation.csv", table.to_csv(index=False))]
    units = {k: {"unit": u, "threshold": t, "meaning": m} for k, (u, t, m) in METRICS.items()}
    limits = {
        lim.name: {"low_deg": lim.low, "high_deg": lim.high, "definition": lim.definition} for lim in JOINT_LIMITS
    }
    motions = [
        {"stimulus": r.name, "fps": r.fps, "metrics": r.metrics, "details": r.details, "notes": list(r.notes)}
        for r in results
    ]
    doc = {
        "run": {"id": out.run_id, "started": out.started},
        "metrics": units,
        "joint_limits": limits,
        "motions": motions,
    }
    paths.append(out.write_text("validation.json", json.dumps(_plain(doc), indent=1)))
    with out.open("zmp_distance.png", "wb") as fh:
        zmp_figure({"motions": results}).savefig(fh, format="png", dpi=120)
    return paths + [out.folder / "zmp_distance.png"]


def zmp_figure(groups: dict[str, list[Validation]], title: str = ""):
    """Fig. 5 of the paper: ZMP distance from the support polygon (moving average) over time, one panel per
    group (e.g. {"(a) prototypes": [...], "(b) morphs": [...]}), one line per motion. Returns the Figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(groups), 1, figsize=(8, 2.8 * len(groups)), squeeze=False, sharex=True)
    for ax, (label, results) in zip(axes[:, 0], groups.items(), strict=True):
        for r in results:
            ax.plot(r.series["time"], r.series["zmp_distance_ma"], lw=1.2, label=r.name)
        ax.set_ylabel("ZMP distance (m)")
        ax.set_title(label, loc="left", fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    axes[-1, 0].set_xlabel("time (s)")
    fig.suptitle(title or f"Distance of ZMP from support polygon ({MOVING_AVERAGE_S:g} s moving averages)", fontsize=11)
    fig.tight_layout()
    return fig
