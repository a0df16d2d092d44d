from pathlib import Path

import numpy as np
import pytest

from morphlab.errors import InputError
from morphlab.stimuli.morph.segmentation import (
    KeyEvents,
    Segmentation,
    key_events,
    limb_signals,
    match_events,
    segment_like,
    transfer_boundaries,
)
from morphlab.stimuli.morph.segmentation_file import read_segmentation

REPO = Path(__file__).resolve().parents[1]
TEMPLATE = REPO / "protocols" / "segmentation" / "pinan_nidan_marcin.toml"
MANUAL = REPO / "tests" / "data" / "pinan_nidan_danuta_manual.toml"


def test_key_events_are_the_extrema_and_prominence_drops_wiggles():
    fps = 100.0
    t = np.arange(400) / fps
    slow = np.sin(2 * np.pi * 0.5 * t)  # extrema at 0.5, 1.5, 2.5, 3.5 s
    wiggle = 0.01 * np.sin(2 * np.pi * 2.0 * t)  # adds no extrema of its own once filtered
    ev = key_events(np.stack([slow + wiggle, -slow], axis=1), fps, cutoff_hz=4.0, min_prominence=0.2)
    for sig, sign in ((0, 1), (1, -1)):
        maxima = ev.frames[(ev.signals == sig) & (ev.kinds == sign)]
        minima = ev.frames[(ev.signals == sig) & (ev.kinds == -sign)]
        np.testing.assert_allclose(maxima / fps, [0.5, 2.5], atol=0.03)
        np.testing.assert_allclose(minima / fps, [1.5, 3.5], atol=0.03)
    assert len(ev) == 8
    assert np.all(np.diff(ev.frames) >= 0)


def test_alignment_skips_extra_and_missing_events():
    trace = np.zeros((1000, 1))
    a = KeyEvents(np.arange(100, 900, 100), np.zeros(8), np.tile([1, -1], 4), trace, 100.0)
    # the target: same events, one missing (300) and one extra (450), slightly shifted
    frames = np.array([105, 205, 405, 450, 505, 605, 705, 805])
    kinds = np.array([1, -1, -1, 1, 1, -1, 1, -1])
    b = KeyEvents(frames, np.zeros(8), kinds, trace, 100.0)
    ia, ib = match_events(a, b)
    pairs = {(a.frames[i], b.frames[j]) for i, j in zip(ia, ib, strict=True)}
    assert pairs == {(100, 105), (200, 205), (400, 405), (500, 505), (600, 605), (700, 705), (800, 805)}
    out = transfer_boundaries(a, np.array([0, 300, 600, 999]), b, refine_s=0)
    assert out.tolist() == [0, 305, 605, 999]


def test_segmentation_validates_boundaries_and_names():
    with pytest.raises(ValueError, match="increasing"):
        Segmentation(np.array([0, 10, 10]), ("a", "b"))
    with pytest.raises(ValueError, match="names"):
        Segmentation(np.array([0, 10, 20]), ("a",))
    assert Segmentation.whole(50).boundaries.tolist() == [0, 49]


def test_segmentation_files_are_read():
    seg = read_segmentation(TEMPLATE)
    assert seg.segmentation.n_primitives == 22 and seg.frames == 3269 and seg.fps == 100.0
    assert len(seg.notes) == 23 and seg.motion.endswith("pinian_nidan.bvh")
    assert seg.joints == ("LeftHand", "RightHand", "LeftFoot", "RightFoot")


@pytest.mark.parametrize(
    "fields, error",
    [
        ("fps = 100\nboundaries = [0, 30, 20]\nnames = ['a', 'b']", r"boundaries\[2\].*increasing"),
        ("fps = 100\nboundaries = [0, 30, 40]\nnames = ['a']", "names.*2 names"),
        ("boundaries = [0, 30]\nnames = ['a']", "fps.*missing"),
        ("fps = 100\nboundaries = [0, 30, 50]\nnames = ['a', 'b']", r"boundaries\[2\].*0 \.\. 49.*found 50"),
        ("fps = 100\nboundaries = [0, 30]\nnames = ['a']\njoints = 'LeftHand'", "segmentation.joints"),
    ],
)
def test_segmentation_file_errors_name_the_field(tmp_path, fields, error):
    bad = tmp_path / "bad.toml"
    bad.write_text(f'[segmentation]\nmotion = "m.bvh"\nframes = 50\n{fields}\n')
    with pytest.raises(InputError, match=error):
        read_segmentation(bad)


def test_a_segmentation_file_rejects_a_motion_it_was_not_made_for(tmp_path):
    from morphlab.stimuli.example import builtin_prototypes

    walk = builtin_prototypes()["walk"]
    path = tmp_path / "walk.toml"
    path.write_text(
        f'[segmentation]\nmotion = "walk.bvh"\nfps = 100\nframes = {walk.n_frames}\n'
        'boundaries = [0, 30]\nnames = ["a"]\n'
    )
    with pytest.raises(InputError, match="walk.toml, segmentation.fps.*found a motion of .* at 120 Hz"):
        read_segmentation(path).check_motion(walk)
    with pytest.raises(ValueError, match="key-event joints Hand_L are not in the skeleton of walk"):
        limb_signals(walk, ["Hand_L", walk.skeleton.names[-1]])


@pytest.fixture(scope="module")
def kata(mocap_dir):
    from morphlab.stimuli.io.load import load_motion

    folder = mocap_dir / "hachaj_kata_pairs"
    template, manual = read_segmentation(TEMPLATE), read_segmentation(MANUAL)
    marcin, danuta = load_motion(folder / "pinian_nidan.bvh"), load_motion(folder / "2-pinian_nidan.bvh")
    template.check_motion(marcin)
    manual.check_motion(danuta)
    return marcin, danuta, template.segmentation, manual.segmentation


def test_kata_segmentation_matches_the_manual_check_within_a_quarter_second(kata):
    marcin, danuta, template, manual = kata
    auto = segment_like(marcin, template, danuta)
    err = np.abs(auto.boundaries - manual.boundaries) / danuta.fps
    assert err.max() < 0.25, f"boundary errors (s): {np.round(err, 2).tolist()}"
    assert auto.names == template.names


@pytest.mark.parametrize("seed", range(6))
def test_kata_segmentation_survives_deleted_and_inserted_key_events(kata, seed):
    marcin, danuta, template, manual = kata
    ev_t, ev_d = (key_events(limb_signals(m), m.fps) for m in (marcin, danuta))
    base = transfer_boundaries(ev_t, template.boundaries, ev_d)
    rng = np.random.default_rng(seed)
    k = int(round(0.1 * len(ev_d)))
    keep = np.ones(len(ev_d), bool)
    keep[rng.choice(len(ev_d), k, replace=False)] = False
    deleted = KeyEvents(ev_d.frames[keep], ev_d.signals[keep], ev_d.kinds[keep], ev_d.trace, ev_d.fps)
    new = rng.integers(0, ev_d.n_frames, k)
    inserted = KeyEvents(
        np.r_[ev_d.frames, new],
        np.r_[ev_d.signals, rng.integers(0, ev_d.trace.shape[1], k)],
        np.r_[ev_d.kinds, rng.choice([-1, 1], k)],
        ev_d.trace,
        ev_d.fps,
    )
    for perturbed in (deleted, inserted):
        moved = np.abs(transfer_boundaries(ev_t, template.boundaries, perturbed) - base) / danuta.fps
        assert moved.max() < 0.25, f"boundaries moved by (s): {np.round(moved, 2).tolist()}"
