"""Simulated observers in the paper's design, written in the tidy response format.

Response model (per rating scale of a block, `ScaleModel`), in scale points:

    latent[s, c] = base + Σ_col effects[col][level of subject s or cell c in col]
                   + u_s + e_sc,      u_s ~ N(0, sd_subject²),  e_sc ~ N(0, sd_noise²)
    rating       = clip(floor(latent + 0.5), 1, 5)

Effects are additive shifts keyed by a column of the participants table (group, martial_arts, ...)
or of the design cells (method, stimulus, part); levels not listed shift by 0. There are no
interactions in the model. u_s is a per-subject offset, drawn once per scale.

Free reports (`ReportModel`): participant s notices category k with probability notice[k][group];
a participant who notices k writes it in the report of a movie of method m with probability
visibility[k][m] (0.05 for methods not listed). Each reported category adds one phrase, drawn from
English or German templates (the participant's language, German with probability p_german); some
phrasings deliberately escape the plan's keyword rules, as real reports do. The simulated coder's
0/1 codes (the truth) are returned as a manual coding sheet.

Paper design (section 5.1): 8 naive observers (5 f, 3 m, 25-33 y) and 11 graphics experts
(2 f, 9 m, 27-29 y); 8 of the 19 with martial-arts training (3 naive, 5 experts here). Kata block:
one movie per method, rated for naturalness, skill and speed (beginning and end) and quality;
locomotion block: walking and limping prototypes and the five equal-weight morphs, rated for
naturalness, quality and walking (1) to limping (5); a free report on every movie. Every row carries
simulated = yes, so reports of these data are labelled SIMULATED DATA.
"""

from __future__ import annotations

import itertools
import numbers
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

import numpy as np
import pandas as pd

from morphlab.analysis import responses as rsp
from morphlab.errors import InputError
from morphlab.output import RunFolder, write_text
from morphlab.responses import COLUMNS, FREE_REPORT, SCALE_POINTS

METHODS = ("hstmm-constant", "hstmm-constant-notw", "hstmm-continuous", "hstmm-continuous-notw", "pca")
PARTS = ("beginning", "end")
# (block, scale) -> the parts it is rated for, in questionnaire order (section 5.1)
QUESTIONS = {
    ("kata", "naturalness"): ("whole",),
    ("kata", "skill"): PARTS,
    ("kata", "speed"): PARTS,
    ("kata", "quality"): ("whole",),
    ("locomotion", "naturalness"): ("whole",),
    ("locomotion", "quality"): ("whole",),
    ("locomotion", "walk_limp"): ("whole",),
}


def _frozen(d: Mapping) -> Mapping:
    return MappingProxyType({k: MappingProxyType(dict(v)) if isinstance(v, Mapping) else v for k, v in d.items()})


@dataclass(frozen=True)
class ScaleModel:
    """Ratings of one scale (see module doc); shifts, sd_subject and sd_noise in scale points."""

    base: float = 3.0
    effects: Mapping[str, Mapping[str, float]] = field(default_factory=dict)
    sd_subject: float = 0.5
    sd_noise: float = 0.8

    def __post_init__(self):
        object.__setattr__(self, "effects", _frozen(self.effects))


@dataclass(frozen=True)
class ReportModel:
    """Free reports (see module doc): probabilities per category and group, and per category and method."""

    notice: Mapping[str, Mapping[str, float]]
    visibility: Mapping[str, Mapping[str, float]]
    p_german: float = 0.6

    def __post_init__(self):
        object.__setattr__(self, "notice", _frozen(self.notice))
        object.__setattr__(self, "visibility", _frozen(self.visibility))


def _loco(shifts: Mapping[str, float]) -> dict[str, float]:
    return {f"loco_{k}": v for k, v in shifts.items()}


# Effects chosen so that typical simulated F values resemble the paper's (section 5.2).
PAPER_SCALES: Mapping[tuple[str, str], ScaleModel] = MappingProxyType(
    {
        ("kata", "naturalness"): ScaleModel(
            3.0,
            {"method": {"hstmm-continuous": 0.5, "pca": -0.2, "hstmm-constant": -0.1}, "group": {"expert": -0.1}},
            sd_subject=0.6,
            sd_noise=0.9,
        ),
        ("kata", "skill"): ScaleModel(
            3.0,
            {
                "part": {"beginning": -0.14, "end": 0.14},
                "method": {"hstmm-continuous": 0.32, "hstmm-continuous-notw": 0.11, "pca": -0.32},
                "martial_arts": {"yes": -0.22, "no": 0.22},
            },
            sd_subject=0.3,
            sd_noise=0.8,
        ),
        ("kata", "speed"): ScaleModel(
            3.0,
            {
                "part": {"beginning": -0.32, "end": 0.32},
                "method": {
                    "hstmm-constant-notw": -0.44,
                    "hstmm-continuous-notw": -0.44,
                    "pca": 0.44,
                    "hstmm-continuous": 0.22,
                },
            },
            sd_subject=0.4,
            sd_noise=0.8,
        ),
        ("kata", "quality"): ScaleModel(
            2.8, {"method": {"hstmm-continuous": 0.1, "pca": -0.1}}, sd_subject=0.7, sd_noise=1.0
        ),
        ("locomotion", "naturalness"): ScaleModel(
            3.0,
            {"stimulus": _loco({"walk": 0.85, "limp": 0.53, "hstmm-constant": -0.32, "hstmm-continuous": -0.32})},
            sd_subject=0.5,
            sd_noise=0.9,
        ),
        ("locomotion", "quality"): ScaleModel(
            2.9,
            {"stimulus": _loco({"walk": 0.6, "limp": 0.4, "hstmm-constant": -0.3, "hstmm-continuous": -0.2})},
            sd_subject=0.6,
            sd_noise=0.9,
        ),
        ("locomotion", "walk_limp"): ScaleModel(
            3.0, {"stimulus": _loco({"walk": -2.1, "limp": 2.1})}, sd_subject=0.3, sd_noise=0.7
        ),
    }
)

# Notice probabilities are the paper's shares (section 5.2); visibility follows its remarks (sliding
# mostly for PCA and constant weights with time warping).
PAPER_REPORTS = ReportModel(
    notice={
        "foot_sliding": {"naive": 0.0, "expert": 0.4},
        "self_collision": {"naive": 0.125, "expert": 0.4},
        "kinematic_violation": {"naive": 0.25, "expert": 0.5},
        "jerky_slow": {"naive": 0.15, "expert": 0.12},
        "posture_error": {"naive": 0.15, "expert": 0.12},
    },
    visibility={
        "foot_sliding": {"pca": 0.9, "hstmm-constant": 0.8, "hstmm-continuous-notw": 0.2, "hstmm-constant-notw": 0.2},
        "self_collision": {m: 0.35 for m in METHODS},
        "kinematic_violation": {m: 0.3 for m in METHODS},
        "jerky_slow": {"hstmm-constant": 0.4, "hstmm-constant-notw": 0.4, "pca": 0.3},
        "posture_error": {"pca": 0.5, "hstmm-constant": 0.2},
    },
)

# Report phrases; the last of each list escapes the paper plan's keyword rules.
PHRASES = {
    "foot_sliding": {
        "en": [
            "the feet slide over the floor",
            "feet are skating",
            "the left foot slips during the kick",
            "the standing foot is not planted",
        ],
        "de": [
            "Füße rutschen über den Boden",
            "Fußrutschen bei der Drehung",
            "Standbein gleitet weg",
            "die Füße kleben nicht am Boden",
        ],
    },
    "self_collision": {
        "en": ["the arm goes through the body", "hands intersect the torso", "the fist disappears in the chest"],
        "de": ["Arm geht durch den Körper", "Hand durchdringt die Brust", "Arm verschwindet im Oberkörper"],
    },
    "kinematic_violation": {
        "en": [
            "the knee bends the wrong way",
            "elbow joint overstretched",
            "foot goes into the floor",
            "the shoulder looks strange",
        ],
        "de": [
            "Knie knickt in die falsche Richtung",
            "Ellbogen überstreckt",
            "Fuß im Boden",
            "Schulter sieht komisch aus",
        ],
    },
    "jerky_slow": {
        "en": ["movement is jerky", "motion looks slow", "the transitions are not fluent"],
        "de": ["Bewegung ruckelt", "zu langsam", "Übergänge wirken hakelig"],
    },
    "posture_error": {
        "en": ["posture looks wrong", "body leans too far", "upper body looks odd"],
        "de": ["Haltung unnatürlich", "Oberkörper schief", "Oberkörper sieht seltsam aus"],
    },
}
NOTHING = {"en": "nothing noticed", "de": "nichts aufgefallen"}


def check_seed(seed, where: str = "seed") -> int:
    """A random seed: a whole number >= 0 (InputError naming `where` otherwise)."""
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise InputError(where, None, f"expected a whole number >= 0, found {seed!r}")
    return int(seed)


def paper_participants(
    n_naive: int = 8, n_expert: int = 11, martial_arts: tuple[int, int] = (3, 5), seed: int = 0
) -> pd.DataFrame:
    """Participants of the paper's design (section 5.1): ids, group, age, sex, martial_arts, simulated."""
    rng = np.random.default_rng(check_seed(seed))
    rows = []
    for group, n, n_ma, females, ages in (
        ("naive", n_naive, martial_arts[0], round(5 / 8 * n_naive), (25, 33)),
        ("expert", n_expert, martial_arts[1], round(2 / 11 * n_expert), (27, 29)),
    ):
        ma = np.zeros(n, bool)
        ma[rng.permutation(n)[:n_ma]] = True
        sex = np.where(np.arange(n) < females, "f", "m")[rng.permutation(n)]
        for i in range(n):
            rows.append(
                dict(
                    group=group,
                    age=int(rng.integers(ages[0], ages[1] + 1)),
                    sex=sex[i],
                    martial_arts="yes" if ma[i] else "no",
                )
            )
    out = pd.DataFrame(rows)
    out.insert(0, "participant", [f"SIM{i + 1:02d}" for i in range(len(out))])
    out["simulated"] = "yes"
    return out


def paper_stimuli() -> pd.DataFrame:
    """The movies in presentation order: block, trial, stimulus, method (always the same order)."""
    kata = [("kata", f"kata_{m}", m) for m in METHODS]
    loco = [("locomotion", "loco_walk", "prototype"), ("locomotion", "loco_limp", "prototype")] + [
        ("locomotion", f"loco_{m}", m) for m in METHODS
    ]
    out = pd.DataFrame(kata + loco, columns=["block", "stimulus", "method"])
    out.insert(1, "trial", np.arange(1, len(out) + 1))
    return out


def simulate_cells(
    model: ScaleModel, subjects: pd.DataFrame, cells: pd.DataFrame, n_datasets: int, rng: np.random.Generator
) -> np.ndarray:
    """Ratings (n_datasets, n_subjects, n_cells) of the response model; the core of both the tidy
    simulation and the power analysis."""

    def shift(table: pd.DataFrame) -> np.ndarray:
        total = np.zeros(len(table))
        for col, levels in model.effects.items():
            if col in table.columns:
                total += table[col].astype(str).map(dict(levels)).fillna(0.0).to_numpy(float)
        return total

    unknown = [c for c in model.effects if c not in subjects.columns and c not in cells.columns]
    if unknown:
        raise ValueError(f"model effects name column(s) {unknown} found in neither subjects nor cells")
    n_s, n_c = len(subjects), len(cells)
    latent = (
        model.base
        + shift(subjects)[None, :, None]
        + shift(cells)[None, None, :]
        + model.sd_subject * rng.standard_normal((n_datasets, n_s, 1))
        + model.sd_noise * rng.standard_normal((n_datasets, n_s, n_c))
    )
    return np.clip(np.floor(latent + 0.5), 1, SCALE_POINTS)


@dataclass(frozen=True)
class SimulatedStudy:
    responses: pd.DataFrame  # tidy format (analysis/README.md)
    coding: pd.DataFrame  # the simulated coder's sheet (free_reports manual coding format)
    metrics: pd.DataFrame  # simulated per-stimulus artifact metrics (stimulus + numeric columns)


def simulate_study(
    seed: int = 0,
    participants: pd.DataFrame | None = None,
    scales: Mapping[tuple[str, str], ScaleModel] = PAPER_SCALES,
    reports: ReportModel = PAPER_REPORTS,
) -> SimulatedStudy:
    """One simulated study in the paper's design (or the given participants), seeded.

    Parameters
    ----------
    seed : int
        Seed (>= 0) of numpy's generator.
    participants : DataFrame, optional
        One row per participant (default: `paper_participants`, 8 naive and 11 expert observers).
    scales : mapping
        (block, scale) -> ScaleModel (default: PAPER_SCALES, the paper's F values on average).
    reports : ReportModel
        The free-report model.

    Returns
    -------
    SimulatedStudy
        responses (tidy format, simulated = yes), coding (the true codes as a manual coding sheet) and
        metrics (per-stimulus artifact metrics under the names `morphlab stimuli validate` writes).

    Examples
    --------
    >>> study = simulate_study(seed=1)
    >>> study.responses["participant"].nunique(), sorted(study.responses["block"].unique())
    (19, ['kata', 'locomotion'])
    """
    rng = np.random.default_rng(check_seed(seed))
    people = paper_participants(seed=seed) if participants is None else participants
    movies = paper_stimuli()
    frames = []
    for (block, scale), model in scales.items():
        cells = movies[movies["block"] == block].merge(pd.DataFrame({"part": QUESTIONS[(block, scale)]}), how="cross")
        values = simulate_cells(model, people, cells, 1, rng)[0]
        frames.append(_long(people, cells, scale, values.ravel(), rng))
    free, coding = _free_reports(people, movies, reports, rng)
    responses = pd.concat(frames + [free], ignore_index=True)
    order = {q: i for i, q in enumerate(dict.fromkeys(s for _, s in QUESTIONS))}
    responses = (
        responses.assign(_q=responses["scale"].map(order).fillna(len(order)))
        .sort_values(["participant", "trial", "_q", "part"], kind="stable")
        .drop(columns="_q")
    )
    columns = [c.name for c in COLUMNS if c.name in responses.columns]  # one showing each, no test rows
    return SimulatedStudy(responses[columns].reset_index(drop=True), coding, _metrics(movies, rng))


def _long(people: pd.DataFrame, cells: pd.DataFrame, scale: str, values: np.ndarray, rng) -> pd.DataFrame:
    """Rows for every subject x cell (subject-major, as values.ravel())."""
    out = people.loc[people.index.repeat(len(cells))].reset_index(drop=True)
    out = pd.concat([out, pd.concat([cells] * len(people), ignore_index=True)], axis=1)
    out["scale"] = scale
    out["value"] = values.astype(int)
    out["rt_s"] = np.round(rng.lognormal(np.log(3.0), 0.4, len(out)), 3)
    out["text"] = ""
    return out


def _free_reports(people, movies, model: ReportModel, rng) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Free-report rows (one per participant and movie) and the true codes."""
    cats = list(model.notice)
    n_p, n_m = len(people), len(movies)
    notice = np.array([[model.notice[c].get(g, 0.0) for c in cats] for g in people["group"]])  # (P, K)
    visible = np.array([[model.visibility[c].get(m, 0.05) for c in cats] for m in movies["method"]])  # (M, K)
    noticed = rng.random((n_p, 1, len(cats))) < notice[:, None, :]
    reported = noticed & (rng.random((n_p, n_m, len(cats))) < visible[None])  # (P, M, K)
    german = rng.random(n_p) < model.p_german
    texts = np.empty((n_p, n_m), dtype=object)
    for p, m in itertools.product(range(n_p), range(n_m)):  # text assembly only; the draws above are vectorised
        lang = "de" if german[p] else "en"
        phrases = [
            PHRASES[c][lang][rng.integers(len(PHRASES[c][lang]))]
            for c, r in zip(cats, reported[p, m], strict=True)
            if r
        ]
        texts[p, m] = "; ".join(phrases) if phrases else NOTHING[lang]
    rows = people.loc[people.index.repeat(n_m)].reset_index(drop=True)
    rows = pd.concat([rows, pd.concat([movies] * n_p, ignore_index=True)], axis=1)
    rows["part"], rows["scale"], rows["value"] = "whole", FREE_REPORT, np.nan
    rows["rt_s"] = np.round(rng.lognormal(np.log(20.0), 0.5, len(rows)), 3)
    rows["text"] = texts.ravel()
    coding = rows[["participant", "block", "stimulus"]].copy()
    for k, c in enumerate(cats):
        coding[c] = reported[:, :, k].ravel().astype(int)
    return rows, coding


def _metrics(movies: pd.DataFrame, rng) -> pd.DataFrame:
    """Simulated artifact metrics per stimulus under the names `morphlab stimuli validate` writes, larger (LDLJ:
    more negative) where the report model makes the artifact visible."""
    vis = {
        c: movies["method"].map(lambda m, c=c: PAPER_REPORTS.visibility[c].get(m, 0.05)).to_numpy()
        for c in PAPER_REPORTS.visibility
    }
    n = len(movies)
    return pd.DataFrame(
        {
            "stimulus": movies["stimulus"],
            "sliding_speed_mean": np.round(0.15 * vis["foot_sliding"] + rng.gamma(2, 0.005, n), 4),
            "collision_share": np.round(np.clip(0.4 * vis["self_collision"] * rng.uniform(0.5, 1.5, n), 0, 1), 4),
            "joint_limit_share": np.round(
                np.clip(0.5 * vis["kinematic_violation"] * rng.uniform(0.5, 1.5, n), 0, 1), 4
            ),
            "ldlj_mean": np.round(-8 - 3 * vis["jerky_slow"] + rng.normal(0, 0.3, n), 3),
            "posture_distance_mean": np.round(0.1 * vis["posture_error"] + rng.gamma(2, 0.005, n), 4),
            "zmp_distance_mean": np.round(0.03 * vis["posture_error"] + rng.gamma(2, 0.002, n), 4),
        }
    )


def write_study(study: SimulatedStudy, out: str | Path | RunFolder) -> dict[str, Path]:
    """Write simulated_responses.csv, simulated_coding.csv and simulated_metrics.csv (each atomically) into a
    folder, or into data/ of a run folder (files registered as the run's own); returns their paths."""
    files = {
        "responses": "simulated_responses.csv",
        "coding": "simulated_coding.csv",
        "metrics": "simulated_metrics.csv",
    }
    if isinstance(out, RunFolder):
        paths = {k: out.path(f"data/{name}") for k, name in files.items()}
    else:
        Path(out).mkdir(parents=True, exist_ok=True)
        paths = {k: Path(out) / name for k, name in files.items()}
    rsp.write_responses(study.responses, paths["responses"])
    write_text(paths["coding"], study.coding.to_csv(index=False))
    write_text(paths["metrics"], study.metrics.to_csv(index=False))
    return paths
