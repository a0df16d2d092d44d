"""Free reports: keyword rules (English, German, negation), manual coding import, Cohen's kappa, shares."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from sklearn.metrics import cohen_kappa_score

from morphlab.analysis import free_reports as fr
from morphlab.analysis.plan import read_plan
from morphlab.errors import InputError
from morphlab.resources import protocol_file

PAPER_PLAN = protocol_file("paper_analysis.toml")
CATS = ["foot_sliding", "self_collision", "kinematic_violation", "jerky_slow", "posture_error"]


@pytest.fixture(scope="module")
def spec():
    return read_plan(PAPER_PLAN).free_reports


def _reports(texts, participants=None, group="expert"):
    n = len(texts)
    return pd.DataFrame(
        {
            "participant": participants or [f"P{i}" for i in range(n)],
            "block": "kata",
            "stimulus": [f"s{i}" for i in range(n)],
            "group": group,
            "method": "pca",
            "text": texts,
        }
    )


@pytest.mark.parametrize(
    "text, expected",
    [
        ("The feet are sliding on the floor", {"foot_sliding"}),
        ("Die Füße rutschen", {"foot_sliding"}),
        ("Fussrutschen am Ende", {"foot_sliding"}),  # compound, ß written ss
        ("FUESSE RUTSCHEN", {"foot_sliding"}),  # umlaut written ue, upper case
        ("no foot sliding, but the arm goes through the body", {"self_collision"}),
        ("Keine Fußrutschen. Arm kollidiert mit dem Körper", {"self_collision"}),
        ("Knie knickt in die falsche Richtung", {"kinematic_violation"}),
        ("the knee bends the wrong way; movement is jerky", {"kinematic_violation", "jerky_slow"}),
        ("Bewegung nicht flüssig, Haltung schief", {"jerky_slow", "posture_error"}),
        ("nothing noticed", set()),
        ("nichts aufgefallen", set()),
        ("clean animation", set()),  # "lean" must start a word
    ],
)
def test_keyword_rules(spec, text, expected):
    coded = fr.code_reports(_reports([text]), spec)
    assert {c for c in CATS if coded[c].iloc[0]} == expected


def test_reports_of_one_movie_are_pooled(spec):
    rows = _reports(["feet slide", "arm through the chest"], participants=["P1", "P1"])
    rows["stimulus"] = "s"
    coded = fr.code_reports(rows, spec)
    assert len(coded) == 1 and coded[["foot_sliding", "self_collision"]].iloc[0].tolist() == [1, 1]


def test_cohen_kappa_textbook_example():
    # Wikipedia "Cohen's kappa", worked example: 50 items, 20 yes/yes, 15 no/no, 5 yes/no, 10 no/yes:
    # p_o = 0.7, p_e = 0.5, kappa = 0.4
    a = np.array(["y"] * 20 + ["y"] * 5 + ["n"] * 10 + ["n"] * 15)
    b = np.array(["y"] * 20 + ["n"] * 5 + ["y"] * 10 + ["n"] * 15)
    assert fr.cohen_kappa(a, b) == pytest.approx(0.4)


@pytest.mark.parametrize("seed, k", [(0, 2), (1, 2), (2, 3), (3, 5)])
def test_cohen_kappa_matches_sklearn(seed, k):
    rng = np.random.default_rng(seed)
    a = rng.integers(0, k, 200)
    b = np.where(rng.random(200) < 0.6, a, rng.integers(0, k, 200))
    assert fr.cohen_kappa(a, b) == pytest.approx(cohen_kappa_score(a, b), abs=1e-12)


def test_cohen_kappa_undefined_when_both_coders_are_constant():
    assert np.isnan(fr.cohen_kappa(np.zeros(5), np.zeros(5)))


def test_share_table_counts_each_participant_once_and_silent_ones_too(spec):
    # 10 experts: 4 report sliding (P0 twice); 8 naive: none. P9 and the naive wrote no report at all.
    texts = ["feet slide", "feet slide again", "skating", "the feet glide", "slipping feet", "fine", "ok"]
    who = ["P0", "P0", "P1", "P2", "P3", "P4", "P5"]
    coded = fr.code_reports(_reports(texts, participants=who), spec)
    people = pd.DataFrame(
        {
            "participant": [f"P{i}" for i in range(10)] + [f"N{i}" for i in range(8)],
            "group": ["expert"] * 10 + ["naive"] * 8,
        }
    )
    shares = fr.share_table(coded, people, spec).set_index(["group", "category"])
    assert shares.loc[("expert", "foot_sliding"), ["n_group", "n_reporting", "share"]].tolist() == [10, 4, 0.4]
    assert shares.loc[("naive", "foot_sliding"), ["n_group", "n_reporting", "share"]].tolist() == [8, 0, 0.0]
    counts = fr.by_level_table(coded, spec)
    assert counts.loc[0, ["method", "group", "n_reports", "foot_sliding"]].tolist() == ["pca", "expert", 7, 5]


def _sheet(tmp_path, rows, header="participant,block,stimulus," + ",".join(CATS)) -> Path:
    path = tmp_path / "coding.csv"
    path.write_text(header + "\n" + "\n".join(rows) + "\n", encoding="utf-8")
    return path


def test_manual_coding_import_and_agreement(spec, tmp_path):
    coded = fr.code_reports(_reports(["feet slide", "arm through the body", "the shoulder looks strange"]), spec)
    path = _sheet(tmp_path, ["P0,kata,s0,1,0,0,0,0", "P1,kata,s1,1,1,0,0,0", "P2,kata,s2,0,0,1,0,0"])
    manual = fr.match_coding(coded, fr.read_manual_coding(path, spec), path)
    agree = fr.agreement_table(coded, manual, spec).set_index("category")
    assert agree.loc["foot_sliding", ["keyword_positive", "manual_positive"]].tolist() == [1, 2]
    assert agree.loc["foot_sliding", "kappa"] == pytest.approx(cohen_kappa_score([1, 0, 0], [1, 1, 0]))
    assert agree.loc["self_collision", "kappa"] == pytest.approx(1.0)
    assert agree.loc["kinematic_violation", "agreement"] == pytest.approx(2 / 3)


@pytest.mark.parametrize(
    "rows, header, where, message",
    [
        (["P0,kata,s0,1,0,2,0,0"], None, "line 2, column 'kinematic_violation'", "expected 0 or 1, found '2'"),
        (
            ["P0,kata,s0,1,0,0,0"],
            "participant,block,stimulus," + ",".join(CATS[:-1]),
            "header",
            "missing posture_error",
        ),
        (
            ["P0,kata,s0,1,0,0,0,0,1"],
            "participant,block,stimulus," + ",".join(CATS) + ",other",
            "header",
            "unknown other",
        ),
        (["P0,kata,s0,1,0,0,0,0", "P0,kata,s0,0,0,0,0,0"], None, "line 3", "found P0/kata/s0 again"),
        ([",kata,s0,1,0,0,0,0"], None, "line 2, column 'participant'", "expected a non-empty value"),
        (["P0,kata,s0,1,0,0,0,0,1"], None, 2, "expected 8 fields (as in the header), found 9"),
        (["P0,kata,s0,1,0,0,0,0"], "P9,kata,s9,0,0,0,0,0", 1, "does it start with its header line?"),
    ],
)
def test_bad_manual_coding(spec, tmp_path, rows, header, where, message):
    path = _sheet(tmp_path, rows, **({"header": header} if header else {}))
    with pytest.raises(InputError) as err:
        fr.read_manual_coding(path, spec)
    assert err.value.where == where and message in err.value.detail


def test_semicolon_coding_sheet_is_read_like_a_comma_one(spec, tmp_path):
    rows = ["P0,kata,s0,1,0,0,0,0", "P1,kata,s1,0,1,0,0,1"]
    comma = fr.read_manual_coding(_sheet(tmp_path, rows), spec)
    path = tmp_path / "de.csv"
    path.write_text(
        "\ufeff" + "\n".join(r.replace(",", ";") for r in ["participant,block,stimulus," + ",".join(CATS), *rows]),
        encoding="utf-8",
    )
    pd.testing.assert_frame_equal(fr.read_manual_coding(path, spec), comma)


def test_manual_coding_must_cover_the_reports(spec, tmp_path):
    coded = fr.code_reports(_reports(["feet slide", "ok"]), spec)
    path = _sheet(tmp_path, ["P0,kata,s0,1,0,0,0,0"])
    with pytest.raises(InputError, match=r"lacks 1 report\(s\).*P1/kata/s1"):
        fr.match_coding(coded, fr.read_manual_coding(path, spec), path)
    path = _sheet(tmp_path, ["P0,kata,s0,1,0,0,0,0", "P1,kata,s1,0,0,0,0,0", "P7,kata,s9,0,0,0,0,0"])
    with pytest.raises(InputError, match=r"has 1 report\(s\) that the response data lack"):
        fr.match_coding(coded, fr.read_manual_coding(path, spec), path)
