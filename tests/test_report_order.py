"""Report figures and cell-mean tables (issue 19): every confidence interval drawn to its true ends, even past
the rating scale, and the cell means listed in the plan's level order, the order of the figure's axis."""

import html
import re

import pandas as pd
import pytest
from matplotlib.container import ErrorbarContainer

from morphlab.analysis import report
from morphlab.analysis import responses as rsp
from morphlab.analysis.plan import read_plan, run_plan
from morphlab.analysis.run import analyze
from morphlab.responses import SCALE_POINTS

ORDER = ["zeta", "alpha", "mid"]  # the plan's order, not alphabetical
GROUPS = ["naive", "expert"]
PLAN = f"""
[plan]
name = "order"
subject = "participant"
[levels]
method = {ORDER!r}
group = {GROUPS!r}
[[anova]]
id = "a"
title = "method x group"
block = "kata"
scale = "naturalness"
within = ["method"]
between = ["group"]
"""


def _responses(wide: bool) -> pd.DataFrame:
    """Three subjects per group; wide: ratings spread over the whole scale (CIs far past 1 and 5). Rows are in
    alphabetical method order and the expert group comes first, so that the data's order is not the plan's."""
    spread = [[1, 5, 3], [5, 1, 3], [1, 1, 2]] if wide else [[3, 3, 3], [3, 3, 4], [3, 4, 3]]
    fixed = dict(block="kata", part="whole", scale="naturalness", rt_s=1.0, text="")
    rows = [
        dict(fixed, participant=f"{group}{i}", group=group, trial=t, stimulus=f"s_{method}", method=method, value=v)
        for group in ("expert", "naive")
        for i, values in enumerate(spread)
        for t, (method, v) in enumerate(zip(sorted(ORDER), values, strict=True), 1)
    ]
    return pd.DataFrame(rows)


@pytest.fixture
def plan(tmp_path):
    path = tmp_path / "plan.toml"
    path.write_text(PLAN, encoding="utf-8")
    return path


def _outcome(plan, wide: bool):
    return run_plan(read_plan(plan), _responses(wide), "r.csv").anovas[0]


def _bar_ends(ax) -> list[tuple[float, float]]:
    """(low, high) of every drawn error bar, as matplotlib holds them."""
    bars = [c for c in ax.containers if isinstance(c, ErrorbarContainer)]
    return [(seg[:, 1].min(), seg[:, 1].max()) for c in bars for seg in c.lines[2][0].get_segments()]


def test_error_bars_reach_their_true_ends_past_the_scale(plan):
    o = _outcome(plan, wide=True)
    low, high = o.summary["ci_low"].min(), o.summary["ci_high"].max()
    assert low < 1 and high > SCALE_POINTS  # the case of the issue: a lower bound below 1
    ax = report.anova_plot(o).axes[0]
    bottom, top = ax.get_ylim()
    assert bottom < low and top > high and bottom < 1 and top > SCALE_POINTS
    ends = sorted(_bar_ends(ax))
    assert ends == pytest.approx(sorted(zip(o.summary["ci_low"], o.summary["ci_high"], strict=True)))
    assert "rating scale" in ax.get_title()  # the reader is told why the axis leaves 1..5
    assert report.anova_figure(o).startswith(b"\x89PNG")


def test_axis_keeps_the_scale_when_every_interval_lies_inside(plan):
    o = _outcome(plan, wide=False)
    assert o.summary["ci_low"].min() >= 1 and o.summary["ci_high"].max() <= SCALE_POINTS
    ax = report.anova_plot(o).axes[0]
    assert ax.get_ylim() == pytest.approx((0.8, SCALE_POINTS + 0.2))
    assert "rating scale" not in ax.get_title()


def test_cell_means_follow_the_plans_level_order_everywhere(plan, tmp_path):
    data = rsp.write_responses(_responses(wide=True), tmp_path / "r.csv")
    out = analyze(plan, data, tmp_path / "res").parent
    cells = [(m, g) for m in ORDER for g in GROUPS]  # method major, group minor: the plan's order
    table = pd.read_csv(out / "cell_means.csv")
    assert list(zip(table["method"], table["group"], strict=True)) == cells
    text = (out / "tables.txt").read_text(encoding="utf-8")
    assert re.findall(r"^    (\w+) / (\w+): M = ", text, flags=re.M) == cells
    assert "[-" in text  # the true lower bound is printed, as drawn
    page = (out / "report.html").read_text(encoding="utf-8")
    section = page[page.index('id="table-cells-a"') :].split("</table>")[0]
    rows = [[html.unescape(c) for c in re.findall(r"<td>(.*?)</td>", r)] for r in section.split("<tr>")[2:]]
    assert [tuple(r[:2]) for r in rows] == cells
    ax = report.anova_plot(_outcome(plan, wide=True)).axes[0]
    assert [t.get_text() for t in ax.get_xticklabels()] == ORDER
    assert [t.get_text() for t in ax.get_legend().get_texts()] == GROUPS
