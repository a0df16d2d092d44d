from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import find_peaks

from morphlab.errors import InputError
from morphlab.stimuli.core.motion import forward_kinematics
from morphlab.stimuli.core.ops import resample_fps, trim
from morphlab.stimuli.core.trajectory import from_trajectory, to_trajectory
from morphlab.stimuli.example import builtin_prototypes
from morphlab.stimuli.morph.methods import (
    METHODS,
    continuous_combination,
    morph_prototypes,
    synthesize,
    synthesize_trajectory,
)
from morphlab.stimuli.morph.model import build_model, resample_rows
from morphlab.stimuli.morph.registration import apply_alignment, blend_skeleton, planar_alignment
from morphlab.stimuli.morph.schedule import constant, per_primitive, piecewise, ramp
from morphlab.stimuli.morph.segmentation import Segmentation, key_events, limb_signals
from morphlab.stimuli.morph.segmentation_file import read_segmentation

REPO = Path(__file__).resolve().parents[1]
TEMPLATE = REPO / "protocols" / "segmentation" / "pinan_nidan_marcin.toml"
MANUAL = REPO / "tests" / "data" / "pinan_nidan_danuta_manual.toml"


def heel_strikes(motion, foot, base=None, count=4):
    """Segmentation at the first `count` heel strikes of one foot: maxima of its forward position
    relative to the pelvis (key events of limb_signals)."""
    ev = key_events(limb_signals(motion, [foot], base), motion.fps)
    frames = ev.frames[(ev.signals == 2) & (ev.kinds == 1)][:count]
    assert len(frames) == count
    return Segmentation(frames, ())


def max_fk_error(a, b):
    assert a.n_frames == b.n_frames
    pa, pb = forward_kinematics(a), forward_kinematics(b)
    return max(np.abs(pa.positions - pb.positions).max(), np.abs(pa.end_positions - pb.end_positions).max())


@pytest.fixture(scope="module")
def walks():
    p = builtin_prototypes()
    protos = [p["walk"], p["limp"]]
    return protos, [heel_strikes(m, "LeftFoot") for m in protos]


@pytest.fixture(scope="module")
def walk_model(walks):
    return build_model(*walks)


@pytest.fixture(scope="module")
def kata(mocap_dir):
    from morphlab.stimuli.io.load import load_motion

    folder = mocap_dir / "hachaj_kata_pairs"
    protos = [load_motion(folder / "pinian_nidan.bvh"), load_motion(folder / "2-pinian_nidan.bvh")]
    return protos, [read_segmentation(TEMPLATE).segmentation, read_segmentation(MANUAL).segmentation]


@pytest.fixture(scope="module")
def kata_model(kata):
    return build_model(*kata)


def original_span(proto, seg):
    return trim(proto, seg.boundaries[0], seg.boundaries[-1] + 1)


@pytest.mark.parametrize("interpolation", ["cubic", "linear"])
@pytest.mark.parametrize("method", METHODS)
def test_unit_weights_reproduce_each_walk_prototype(walks, walk_model, method, interpolation):
    protos, segs = walks
    model = walk_model if interpolation == "cubic" else build_model(*walks, steps=50, interpolation="linear")
    for p, (proto, seg) in enumerate(zip(protos, segs, strict=True)):
        out = synthesize(model, method, np.eye(2)[p], pca_components=len(model.posture_pca[1]))
        assert max_fk_error(out, original_span(proto, seg)) < 1e-6
        np.testing.assert_allclose(out.skeleton.offsets, proto.skeleton.offsets)


def test_prototypes_at_different_frame_rates_morph_on_one_clock(walks):
    (walk, limp), (seg_w, seg_l) = walks  # both 120 Hz
    slow = resample_fps(limp, 100.0)
    seg_s = Segmentation(np.minimum(np.rint(seg_l.boundaries / 1.2), slow.n_frames - 1).astype(int), ())
    for p, (proto, seg) in enumerate(((walk, seg_w), (slow, seg_s))):
        model = build_model([walk, slow], [seg_w, seg_s], fps=proto.fps)
        out = synthesize(model, "hstmm-continuous", np.eye(2)[p])
        assert out.fps == proto.fps and max_fk_error(out, original_span(proto, seg)) < 1e-6
    half = synthesize(model, "hstmm-constant", [0.5, 0.5])  # durations in s, whatever the rates
    span = np.mean([(s.boundaries[-1] - s.boundaries[0]) / m.fps for s, m in ((seg_w, walk), (seg_s, slow))])
    assert abs((half.n_frames - 1) / half.fps - span) <= 1.0 / half.fps


def test_unit_weights_reproduce_the_kata_performers(kata, kata_model):
    # at the default 200 steps, though primitives have up to 255 frames and one-frame capture glitches (a
    # 0.29 rad jump of marcin's left forearm at frame 1167): the sample grid holds every prototype frame, so
    # the reproduction is exact to rounding, far inside the 1 mm the issue asks for
    for method in METHODS:
        for p, (proto, seg) in enumerate(zip(*kata, strict=True)):
            out = synthesize(kata_model, method, np.eye(2)[p], pca_components=len(kata_model.posture_pca[1]))
            assert max_fk_error(out, original_span(proto, seg)) < 1e-6, (method, p)
            np.testing.assert_allclose(out.skeleton.offsets, proto.skeleton.offsets)  # its own bone lengths


@pytest.mark.parametrize("method", METHODS)
def test_identical_prototypes_give_that_prototype_for_any_weights(walks, method):
    walk, seg = walks[0][0], walks[1][0]
    model = build_model([walk, walk], [seg, seg])
    for schedule in (constant([0.3, 0.7]), ramp([1, 0], [0, 1]), per_primitive([[1, 0], [0.2, 0.8], [0.6, 0.4]])):
        out = synthesize(model, method, schedule, pca_components=len(model.posture_pca[1]))
        assert max_fk_error(out, original_span(walk, seg)) < 1e-3


def test_weights_must_sum_to_one_and_extrapolation_needs_the_flag(walk_model):
    with pytest.raises(ValueError, match="sum to 1"):
        synthesize(walk_model, "hstmm-constant", [0.6, 0.6])
    with pytest.raises(ValueError, match="extrapolat"):
        synthesize(walk_model, "hstmm-constant", [1.2, -0.2])
    with pytest.raises(ValueError, match="2 prototypes"):
        synthesize(walk_model, "hstmm-constant", [0.2, 0.3, 0.5])
    out = synthesize(walk_model, "hstmm-constant-notw", constant([1.2, -0.2], extrapolate=True))
    assert out.n_frames > 0


def boundary_kinematics(motion, frames):
    """Largest joint speed (m/s) and acceleration (m/s²) within 2 frames of the given frames."""
    pos = forward_kinematics(motion).positions
    v = np.linalg.norm(np.diff(pos, axis=0), axis=-1).max(1) * motion.fps
    a = np.linalg.norm(np.diff(pos, 2, axis=0), axis=-1).max(1) * motion.fps**2
    near = np.concatenate([np.arange(f - 2, f + 2) for f in frames if 2 <= f < len(a) - 2])
    return v[near].max(), a[near].max()


@pytest.mark.parametrize("method", METHODS)
def test_no_jumps_at_primitive_boundaries_of_the_kata_morph(kata, kata_model, method):
    protos, segs = kata
    ref_v, ref_a = zip(
        *(boundary_kinematics(m, s.boundaries[1:-1]) for m, s in zip(protos, segs, strict=True)), strict=True
    )
    schedules = [ramp([1, 0], [0, 1])]
    if method.startswith("hstmm-constant"):  # weights that jump from primitive to primitive: what eq. 5 is for
        schedules.append(per_primitive(np.tile([[1.0, 0.0], [0.0, 1.0]], (11, 1))))
    for schedule in schedules:
        out = synthesize(kata_model, method, schedule)
        frames = np.rint(synthesize_trajectory(kata_model, method, schedule).boundaries * out.fps).astype(int)[1:-1]
        v, a = boundary_kinematics(out, frames)
        # the performers pause at boundaries: the morph must not move faster or jerk harder there than they do
        assert v < 2.0 * max(ref_v), (schedule.kind, v, ref_v)
        assert a < 2.5 * max(ref_a), (schedule.kind, a, ref_a)


def test_continuous_weights_integrate_only_the_path_and_the_paper_literal_form_integrates_everything(walks):
    walk, seg = walks[0][0], walks[1][0]
    x, layout = to_trajectory(walk)
    x[:, 1] += 0.2  # same walk, pelvis 20 cm higher
    x[:, layout.joint(1)] += 0.3  # and the spine bent by 0.3 rad
    raised = from_trajectory(x, layout, walk.fps)
    model = build_model([walk, raised], [seg, seg], registration=False)
    fast = piecewise([1.45, 1.55], [[1.0, 0.0], [0.0, 1.0]])  # the whole switch in 10 % of primitive 2
    height, spine = 1, 4 + 3
    for warping in (False, True):
        grid = model.aligned.samples if warping else model.samples

        def added(**options):
            """largest velocity beyond the prototypes' own (identical here) in the height and spine columns"""
            _, values, w_steps, dt = continuous_combination(model, fast, warping, **options)
            own = np.einsum("kp,pkd->kd", w_steps, np.diff(grid, axis=1)) / dt[:, None]
            return np.abs(np.diff(values, axis=0) / dt[:, None] - own)[:, [height, spine]].max(axis=0)

        default, literal, eq6 = added(), added(integrate="paper-literal"), added(integrate=())
        assert np.all(default > 0.5), default  # not integrated by default: the style follows the weights
        assert np.all(literal < 0.01), literal  # eq. 8: no w'·X term anywhere
        assert np.all(eq6 > 0.5), eq6  # eq. 6: 0.2-0.3 in ~0.1 s of switching
        _, end, _, _ = continuous_combination(model, fast, warping)
        _, end_literal, _, _ = continuous_combination(model, fast, warping, integrate="paper-literal")
        # after the switch the default shows the second prototype's posture; the literal form keeps the first's
        assert end[-1, spine] - grid[0, -1, spine] == pytest.approx(0.3, abs=1e-3)
        assert end_literal[-1, spine] - grid[0, -1, spine] == pytest.approx(0.0, abs=1e-3)


@pytest.mark.parametrize("method", METHODS)
def test_equal_weight_walk_morph_lies_between_the_walks(walks, walk_model, method):
    protos, _ = walks
    out = synthesize(walk_model, method, [0.5, 0.5])
    measures = [gait(m, "LeftFoot", "RightFoot", "Hips") for m in protos]
    length, cadence = gait(out, "LeftFoot", "RightFoot", "Hips")
    lengths, cadences = zip(*measures, strict=True)
    assert min(lengths) < length < max(lengths)
    assert min(cadences) < cadence < max(cadences)


def gait(motion, left, right, pelvis):
    """(step length m, cadence steps/min) from the swing-speed peaks of both feet and the pelvis path."""
    pose = forward_kinematics(motion)
    names = motion.skeleton.names
    peaks = []
    for foot in (left, right):
        speed = np.linalg.norm(np.gradient(pose.positions[:, names.index(foot)], axis=0), axis=1) * motion.fps
        peaks.extend(find_peaks(speed, prominence=0.5, distance=int(0.3 * motion.fps))[0])
    peaks = np.sort(peaks)
    travel = pose.positions[peaks[-1], names.index(pelvis)] - pose.positions[peaks[0], names.index(pelvis)]
    steps = len(peaks) - 1
    return np.linalg.norm(travel[[0, 2]]) / steps, 60.0 * steps * motion.fps / (peaks[-1] - peaks[0])


@pytest.mark.parametrize("method", METHODS)
def test_all_methods_run_on_the_bandai_walk_styles(mocap_dir, method):
    from morphlab.stimuli.io.load import load_motion

    walks = [load_motion(mocap_dir / "bandai_namco" / f"dataset-1_walk_{s}_001.bvh") for s in ("normal", "old")]
    segs = [heel_strikes(m, "Foot_L", base="Hips") for m in walks]
    out = morph_prototypes(method, walks, segs, [0.5, 0.5])
    lengths, cadences = zip(
        *(gait(original_span(m, s), "Foot_L", "Foot_R", "Hips") for m, s in zip(walks, segs, strict=True)), strict=True
    )
    length, cadence = gait(out, "Foot_L", "Foot_R", "Hips")
    # at 30 fps the swing-peak cadence is quantised to a few values: between, or equal to one of them
    assert min(lengths) < length < max(lengths) and min(cadences) <= cadence <= max(cadences)


def test_kata_morph_blends_bone_lengths_into_one_valid_skeleton(kata, kata_model):
    out = synthesize(kata_model, "hstmm-continuous", [0.5, 0.5])
    np.testing.assert_allclose(out.skeleton.offsets, 0.5 * (kata[0][0].skeleton.offsets + kata[0][1].skeleton.offsets))
    pos = forward_kinematics(out).positions
    bones = np.linalg.norm(pos[:, 1:] - pos[:, out.skeleton.parents[1:]], axis=-1)
    np.testing.assert_allclose(
        bones, np.linalg.norm(out.skeleton.offsets[1:], axis=-1)[None].repeat(len(pos), 0), atol=1e-9
    )
    assert blend_skeleton([kata[0][0].skeleton], [1.0]).offsets.shape == out.skeleton.offsets.shape


def test_registration_aligns_planar_frames_and_keeps_the_inverse_exact(walks):
    walk = walks[0][0]
    x, layout = to_trajectory(walk)
    angle, shift = 0.7, np.array([0.3, 0.0, -1.2])
    moved, moved_layout = apply_alignment(x, layout, angle, shift)
    back = from_trajectory(moved, moved_layout, walk.fps)
    assert max_fk_error(back, walk) < 1e-9
    found_angle, found_shift = planar_alignment(x[::50, :3], moved[::50, :3])
    assert found_angle == pytest.approx(angle) and np.allclose(found_shift, shift)


def test_pca_with_all_components_is_the_plain_combination_and_default_keeps_99_percent(kata_model):
    schedule = ramp([1, 0], [0, 1])
    full = synthesize_trajectory(kata_model, "pca", schedule, pca_components=len(kata_model.posture_pca[1])).x
    _, eq6, _, dt = continuous_combination(kata_model, schedule, warping=False, integrate=())
    times = np.concatenate([[0.0], np.cumsum(dt)])
    expected = resample_rows(times, eq6, np.arange(len(full)) / kata_model.fps, "cubic")
    np.testing.assert_allclose(full, expected, atol=1e-9)
    _, s, _ = kata_model.posture_pca
    share = np.cumsum(s**2) / np.sum(s**2)
    k = int(np.searchsorted(share, 0.99) + 1)
    assert k < len(s)
    reduced = synthesize_trajectory(kata_model, "pca", schedule).x
    few = synthesize_trajectory(kata_model, "pca", schedule, pca_components=k - 1).x
    assert np.sqrt(np.mean((reduced - full) ** 2)) < np.sqrt(np.mean((few - full) ** 2))


def test_schedules_evaluate_as_documented():
    r = ramp([1, 0], [0, 1])
    np.testing.assert_allclose(r.per_primitive_weights(4)[:, 1], [0.125, 0.375, 0.625, 0.875])
    np.testing.assert_allclose(r.boundary_weights(4)[:, 1], [0, 0.25, 0.5, 0.75, 1.0])
    steps = per_primitive([[1, 0], [0, 1]])
    np.testing.assert_allclose(steps.boundary_weights(2), [[1, 0], [0.5, 0.5], [0, 1]])
    np.testing.assert_allclose(steps.at(np.array([0.0, 0.99, 1.0, 2.0]), 2), [[1, 0], [1, 0], [0, 1], [0, 1]])
    np.testing.assert_allclose(r.boundary_weights(4), r.at(np.arange(5.0), 4))
    p = piecewise([0.5, 1.5], [[1, 0], [0, 1]])
    np.testing.assert_allclose(p.at(np.array([0.0, 1.0, 2.0]), 2), [[1, 0], [0.5, 0.5], [0, 1]])
    with pytest.raises(ValueError, match="increasing knots"):
        piecewise([1.0, 0.5], [[1, 0], [0, 1]])
    with pytest.raises(ValueError, match="3 primitives"):
        per_primitive([[1, 0], [0, 1]]).at(np.array([0.5]), 3)


def test_morph_command_writes_bvh_from_a_protocol_and_from_arguments(tmp_path, mocap_dir, monkeypatch, capsys):
    from morphlab.cli import main
    from morphlab.stimuli.io.load import load_motion

    monkeypatch.setenv("MORPHLAB_MOCAP_DIR", str(mocap_dir))
    out = tmp_path / "kata.bvh"
    assert (
        main(
            [
                "stimuli",
                "morph",
                str(REPO / "protocols" / "morph_kata.toml"),
                "--method",
                "hstmm-constant",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    kata = load_motion(out)
    assert kata.skeleton.n_joints == 20 and 25.0 < kata.duration < 35.0
    args = [
        "stimuli",
        "morph",
        "--prototype",
        "mocap:bandai_namco/dataset-1_walk_normal_001.bvh",
        "--prototype",
        "mocap:bandai_namco/dataset-1_walk_old_001.bvh",
        "--method",
        "pca",
        "--weights",
        "0.5,0.5",
    ]
    assert main(args + ["--out", str(tmp_path / "walk.bvh")]) == 0
    assert load_motion(tmp_path / "walk.bvh").n_frames > 0
    assert main(args[:-1] + ["0.5,0.6", "--out", str(tmp_path / "bad.bvh")]) == 2
    assert main(args[:-1] + ["0.2,0.3,0.5", "--out", str(tmp_path / "bad.bvh")]) == 2
    assert "command line, --weights: expected 2 weights" in capsys.readouterr().err
    assert main(args + ["--pca-components", "500", "--out", str(tmp_path / "bad.bvh")]) == 2
    assert "--pca-components: expected at most" in capsys.readouterr().err
    assert not (tmp_path / "bad.bvh").exists()


@pytest.mark.parametrize(
    "lines, error",
    [
        ('method = "blend"', "morph.method.*hstmm-constant"),
        ("weights = [0.5, 0.5]\nramp = {start=[1,0], end=[0,1]}", "morph.ramp.*one weight schedule"),
        ("ramp = {start=[1,0]}", "morph.ramp"),
        ("weights = [0.5, 0.6]", "morph.weights.*sum to 1"),
        ("steps = 2", "morph.steps.*integer >= 3"),
        ("extrapolate = 'yes'", "morph.extrapolate"),
        ("out = 3", "morph.out"),
        ("reference = 2", "morph.reference.*0 .. 1"),
        ("lambda = -1", "morph.lambda"),
    ],
)
def test_morph_protocol_errors_name_the_field(tmp_path, lines, error):
    from morphlab.stimuli.morph.protocol import read_morph_protocol

    bad = tmp_path / "bad.toml"
    bad.write_text(f'[morph]\nprototypes = ["a.bvh", "b.bvh"]\n{lines}\n')
    with pytest.raises(InputError, match=error):
        read_morph_protocol(bad)


def test_bad_prototypes_segmentations_and_weights_are_named(walks, walk_model):
    (walk, limp), (seg_w, seg_l) = walks
    names = list(walk.skeleton.names)
    names[3] = "Elbow"
    renamed = replace(limp, skeleton=replace(limp.skeleton, names=tuple(names)), name="renamed")
    with pytest.raises(
        ValueError,
        match=f"joints only in prototype 0 \\(walk\\): {walk.skeleton.names[3]}; "
        "only in prototype 1 \\(renamed\\): Elbow",
    ):
        build_model([walk, renamed], [seg_w, seg_l])
    parents = walk.skeleton.parents.copy()
    parents[-1] = 0
    rewired = replace(limp, skeleton=replace(limp.skeleton, parents=parents))
    with pytest.raises(ValueError, match=f"joint {names[-1]} hangs from"):
        build_model([walk, rewired], [seg_w, seg_l])
    late = Segmentation(np.r_[seg_l.boundaries[:-1], limp.n_frames], ())
    with pytest.raises(ValueError, match=f"segmentation 1 ends at frame {limp.n_frames}.*limp"):
        build_model([walk, limp], [seg_w, late])
    n = walk_model.n_primitives
    bad = np.tile([0.5, 0.5], (n, 1))
    bad[1] = [0.5, 0.6]
    with pytest.raises(ValueError, match=f"weight vector 1 of {n} \\[0.5, 0.6\\] sum to 1.1"):
        synthesize(walk_model, "hstmm-constant", per_primitive(bad))
    with pytest.raises(ValueError, match="one vector"):
        synthesize(walk_model, "hstmm-constant", [[0.5, 0.5], [0.5, 0.5]])


def test_registration_turns_motions_on_the_spot_by_their_heading():
    # boundary root positions that nearly coincide say nothing about the turn; the headings do
    rng = np.random.default_rng(3)
    source = np.zeros((4, 3)) + rng.normal(scale=1e-3, size=(4, 3))
    heading = np.array([0.1, 1.2, 2.0, -0.4])
    angle, _ = planar_alignment(source, source, heading, heading + 0.7)
    assert angle == pytest.approx(0.7, abs=0.02)


def test_eq4_refuses_weights_that_outpace_the_timing_and_corresponding_times_do_not(kata_model):
    # the performers' timing differs by ~20 % in the first technique: with eq. 4 a switch within 10 % of it
    # would play the reference backwards (T' < -1); at corresponding times each prototype keeps its own clock
    fast = piecewise([0.45, 0.55], [[1.0, 0.0], [0.0, 1.0]])
    with pytest.raises(ValueError, match="runs backwards in primitive 1.*differs by up to [12][0-9]%"):
        synthesize(kata_model, "hstmm-continuous", fast, combination="eq4")
    for method in ("hstmm-continuous", "hstmm-continuous-notw", "hstmm-constant"):
        assert synthesize(kata_model, method, fast).n_frames > 0


def test_jobs_that_share_one_preparation_morph_as_each_alone(mocap_dir, monkeypatch):
    """A stimulus set's movies share one prepare_job result (render/build.py): morphing from it gives each
    method exactly its own job's result, and no morph changes it for the next."""
    from morphlab.stimuli.morph.protocol import prepare_job, run_job
    from morphlab.stimuli.render.protocol import read_set_protocol

    monkeypatch.setenv("MORPHLAB_MOCAP_DIR", str(mocap_dir))
    sset = read_set_protocol(REPO / "protocols" / "stimuli_locomotion.toml", Path("unused"))
    jobs = [s.job(sset.morph) for s in sset.stimuli]
    assert {j.method for j in jobs} == set(METHODS)
    shared = prepare_job(sset.morph)
    alone = [run_job(j) for j in jobs]
    together = [run_job(j, shared) for j in jobs] + [run_job(jobs[0], shared)]
    for a, b in zip(alone + alone[:1], together, strict=True):
        assert np.array_equal(a.root_positions, b.root_positions) and np.array_equal(a.rotations, b.rotations)
        assert a.fps == b.fps and a.skeleton.names == b.skeleton.names
