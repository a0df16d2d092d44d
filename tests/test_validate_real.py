"""validate() on every motion of ../shared/mocap, physically sensible ranges, bad input, and the CLI.

Ranges measured with the defaults (1.75 m, 79 kg, 6 Hz cut-off of every derivative order) and asserted
with margin (with the former 3.6 Hz effective acceleration cut-off, `cutoff_hz=4`, ZMP distances are ~25 %
smaller on the Hachaj and Bandai data and alike on CMU):
- CMU 135 (optical, 120 Hz): while standing still (CoM < 0.05 m/s, < 0.3 m/s^2) the ZMP is within 2 cm of
  the support polygon in every such frame (100 % measured), and in 64-85 % of all frames; mean distance
  0.024-0.118 m (the kicks 135_07 and 135_11 highest); no flight; double support 62-78 % (kata techniques
  stand on both feet); skating ratio 0.07-0.19 (karate's gliding steps); rigid bones.
- Bandai walks (30 fps): ZMP mean 0.021-0.053 m, 95th percentile <= 0.121 m; double support 25-40 %;
  no flight; no ground penetration beyond 3 mm.
- Hachaj kata (100 Hz, inertial capture): much larger ZMP distances (mean 0.28-0.33 m) from a root that sinks,
  rises and jumps by centimetres; still, in danuta's 2-pinian_nidan every still frame has its ZMP inside.
  marcin's files stand with the left foot up to 11 cm above the right (a recording defect), so only loose
  bounds hold there.
- c3d.org gait markers: no mass model, so no ZMP; skin markers change their distances by up to ~9 %.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from morphlab.analysis.metrics import read_metrics
from morphlab.cli import main
from morphlab.errors import InputError
from morphlab.stimuli.core.derivatives import smooth_derivatives
from morphlab.stimuli.core.motion import MarkerMotion, Motion, Skeleton
from morphlab.stimuli.example import walk
from morphlab.stimuli.io.bvh import write_bvh
from morphlab.stimuli.io.load import load_motion
from morphlab.stimuli.physics.validate import METRICS, validate
from tests.synthetic import chain_skeleton, smooth_motion

pytestmark = pytest.mark.slow  # real motion capture morphed and validated (not in the quick lane)

CMU = ("135_04", "135_05", "135_06", "135_07", "135_09", "135_10", "135_11")


@pytest.fixture(scope="module")
def results(mocap_dir):
    files = sorted(mocap_dir.glob("*/*.bvh")) + sorted(mocap_dir.glob("*/*.amc")) + sorted(mocap_dir.glob("*/*.c3d"))
    out = {}
    for f in files:
        m = load_motion(f)
        out[m.name] = (m, validate(m))
    return out


def _still_inside(motion, result) -> float:
    """Share of still frames (CoM slower than 0.05 m/s, horizontal acc < 0.3 m/s^2) with the ZMP within 2 cm."""
    from morphlab.stimuli.physics.body_model import body_model, body_state

    model = body_model(motion.skeleton)
    state = body_state(model, motion)
    com = np.einsum("s,fsi->fi", model.masses, state.com) / model.mass
    vel, acc = smooth_derivatives(com, motion.fps, 6.0, orders=(1, 2))
    still = (np.linalg.norm(vel, axis=1) < 0.05) & (np.linalg.norm(acc[:, [0, 2]], axis=1) < 0.3)
    d = result.series["zmp_distance"]
    ok = still & np.isfinite(d)
    assert ok.sum() > 30
    return float(np.mean(d[ok] <= 0.02))


def test_every_motion_validates_with_float_metrics(results):
    assert len(results) == 17  # 7 BVH, 8 AMC, 2 C3D
    for name, (motion, r) in results.items():
        assert list(r.metrics) == list(METRICS)
        assert all(isinstance(v, float) for v in r.metrics.values())
        applicable = [k for k in METRICS if not k.startswith("posture")]
        if isinstance(motion, MarkerMotion):
            applicable = [k for k in applicable if not k.startswith(("zmp", "unloaded", "collision", "joint"))]
        assert all(np.isfinite(r.metrics[k]) for k in applicable), name
        assert r.metrics["frames"] == motion.n_frames


def test_cmu_optical_kata_is_physically_sensible(results):
    for name in CMU:
        motion, r = results[name]
        m = r.metrics
        assert _still_inside(motion, r) >= 0.95, name
        assert np.nanmean(r.series["zmp_distance"] <= 0.02) >= 0.55, name
        assert m["zmp_distance_mean"] < 0.15, name
        assert m["flight_share"] < 0.05 and m["unloaded_share"] < 0.05, name
        assert 0.5 < m["double_support_share"] < 0.9, name
        assert m["skating_ratio"] < 0.3 and m["sliding_speed_mean"] < 0.06, name
        assert m["bone_length_change_max"] < 1e-6, name
        assert m["ground_penetration_max"] < 0.03, name
    still = results["135_08"][1].metrics  # the calibration pose: nothing moves
    assert still["zmp_distance_mean"] == 0.0 and still["skating_ratio"] == 0.0


def test_bandai_walks_are_physically_sensible(results):
    for style in ("normal", "old", "tired"):
        m = results[f"dataset-1_walk_{style}_001"][1].metrics
        assert m["zmp_distance_mean"] < 0.07 and m["zmp_distance_p95"] < 0.15, style
        assert m["flight_share"] == 0.0, style
        assert 0.2 < m["double_support_share"] < 0.45, style
        assert m["ground_penetration_max"] < 0.01, style
        assert m["skating_ratio"] < 0.15, style


def test_hachaj_kata_pair_within_loose_bounds(results):
    for name in ("pinian_nidan", "2-pinian_nidan", "pinian_shodan", "1-pinian_shodan"):
        m = results[name][1].metrics
        assert m["flight_share"] < 0.05, name
        assert 0.3 < m["double_support_share"] < 0.8, name
        assert 0.15 < m["zmp_distance_mean"] < 0.45, name  # the inertial capture's root is noisy
        assert m["skating_ratio"] < 0.35, name
    assert _still_inside(*results["2-pinian_nidan"]) >= 0.9


def test_marker_motions_get_the_metrics_without_a_mass_model(results):
    for name in ("gait-raw", "gait-pig"):
        motion, r = results[name]
        assert np.isnan(r.metrics["zmp_distance_mean"])
        assert any("no segment mass model" in n for n in r.notes)
        assert 0.0 < r.metrics["bone_length_change_max"] < 15.0
        assert r.metrics["flight_share"] < 0.05


def test_posture_distance_is_zero_to_itself_and_positive_to_another_performer(results):
    a, _ = results["pinian_nidan"]
    b, _ = results["2-pinian_nidan"]
    own = validate(a, prototypes=[a]).metrics["posture_distance_mean"]
    other = validate(a, prototypes=[b]).metrics["posture_distance_mean"]
    assert own < 1e-6
    assert 0.02 < other < 0.3


def test_morphs_of_the_kata_pair_validate_within_the_prototypes_magnitude(results):
    from pathlib import Path

    from morphlab.stimuli.morph.methods import METHODS, synthesize
    from morphlab.stimuli.morph.model import build_model
    from morphlab.stimuli.morph.schedule import ramp
    from morphlab.stimuli.morph.segmentation_file import read_segmentation

    protos = [results["pinian_nidan"][0], results["2-pinian_nidan"][0]]
    seg = read_segmentation(Path(__file__).resolve().parents[1] / "protocols/segmentation/pinan_nidan_marcin.toml")
    model = build_model(protos, seg.segmentation)
    means = [results[p.name][1].metrics["zmp_distance_mean"] for p in protos]
    for method in METHODS:
        m = validate(synthesize(model, method, ramp([1.0, 0.0], [0.0, 1.0]), name=method), prototypes=protos).metrics
        assert all(np.isfinite(v) for v in m.values()), method
        # the paper: morphs keep the prototypes' magnitude of ZMP distance
        assert 0.5 * min(means) < m["zmp_distance_mean"] < 1.5 * max(means), method
        assert m["posture_distance_mean"] < 0.1, method


def _without_feet(m: Motion) -> Motion:
    sk = m.skeleton
    keep = [j for j, n in enumerate(sk.names) if "Foot" not in n and "Toe" not in n]
    ends = [e for e, p in enumerate(sk.end_parents) if p in keep]
    cut = Skeleton(
        tuple(sk.names[j] for j in keep),
        [-1 if sk.parents[j] < 0 else keep.index(sk.parents[j]) for j in keep],
        sk.offsets[keep],
        [keep.index(sk.end_parents[e]) for e in ends],
        sk.end_offsets[ends],
    )
    return Motion(cut, m.root_positions, m.rotations[:, keep], m.fps, name="footless")


def test_bad_input_gets_clear_errors():
    sk = chain_skeleton(5)
    with pytest.raises(InputError, match="body-model family"):
        validate(smooth_motion(sk))
    m = walk("normal", cycles=1)
    with pytest.raises(InputError, match=r"^footless, joints: .*left leg: no joint below 'LeftLeg' for the ankle"):
        validate(_without_feet(m))
    root = m.root_positions.copy()
    root[[10, 11]] = np.nan
    with pytest.raises(InputError, match=r"frames 10, 11.*NaN"):
        validate(Motion(m.skeleton, root, m.rotations, m.fps, name="broken"))
    q = m.rotations.copy()
    q[7, 3] = 0.0
    with pytest.raises(InputError, match=r"frames 7: .*zero quaternions"):
        validate(Motion(m.skeleton, m.root_positions, q, m.fps, name="zeroq"))
    for n in (0, 1):
        short = Motion(m.skeleton, m.root_positions[:n], m.rotations[:n], m.fps, name="short")
        with pytest.raises(InputError, match=f"at least 2 frames, found {n}"):
            validate(short)
    three = validate(Motion(m.skeleton, m.root_positions[:3], m.rotations[:3], m.fps, name="three"))
    assert any("fewer than the differentiator's window" in n for n in three.notes)
    markers = MarkerMotion(np.random.default_rng(0).normal(size=(20, 2, 3)), ("A", "B"), 100.0, name="m")
    with pytest.raises(InputError, match="toe markers"):
        validate(markers)
    # marker motions have no mass model: not as posture references; their own validation ignores prototypes
    with pytest.raises(InputError, match="m, prototypes: .*marker motions have no segment mass model"):
        validate(m, prototypes=[markers])
    feet = MarkerMotion(
        np.random.default_rng(0).normal(size=(20, 4, 3)), ("LHEE", "LTOE", "RHEE", "RTOE"), 100.0, name="feet"
    )
    assert any("prototypes ignored" in n for n in validate(feet, prototypes=[m]).notes)


def test_cli_writes_table_json_and_figure(tmp_path, capsys):
    write_bvh(walk("normal", cycles=2), tmp_path / "walk.bvh")
    write_bvh(walk("limp", cycles=2), tmp_path / "limp.bvh")
    out = tmp_path / "checks"
    rc = main(
        [
            "stimuli",
            "validate",
            str(tmp_path / "walk.bvh"),
            str(tmp_path / "limp.bvh"),
            "--prototype",
            str(tmp_path / "walk.bvh"),
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    printed = capsys.readouterr().out
    assert "== walk" in printed and "== limp" in printed and "skating_ratio" in printed
    table = read_metrics(out / "validation.csv")  # what the analysis package reads
    assert list(table["stimulus"]) == ["walk", "limp"]
    assert table.loc[0, "posture_distance_mean"] < 1e-3 < table.loc[1, "posture_distance_mean"]
    doc = json.loads((out / "validation.json").read_text())
    assert doc["metrics"]["skating_ratio"]["unit"] == "share"
    assert doc["joint_limits"]["knee_flexion_l"]["high_deg"] == 160.0
    assert "unit" in printed and "> 0.1 m/s" in printed  # units and thresholds are printed
    assert (out / "zmp_distance.png").stat().st_size > 10_000
    rc = main(["stimuli", "validate", str(tmp_path / "missing.bvh"), "--out", str(out)])
    assert rc == 2 and "missing.bvh" in capsys.readouterr().err
