"""Issue 9's measured goals as properties: style that follows the weights, warping that slides less than its
unwarped twin, static roots, end sites, explicit options, the foot-skate cleanup."""

import warnings
from dataclasses import replace

import numpy as np
import pytest

from morphlab.errors import InputError
from morphlab.stimuli.core.motion import forward_kinematics
from morphlab.stimuli.core.trajectory import from_trajectory
from morphlab.stimuli.example import builtin_prototypes, gait_cycles
from morphlab.stimuli.morph.methods import METHODS, morph_prototypes, synthesize, synthesize_trajectory
from morphlab.stimuli.morph.model import build_model
from morphlab.stimuli.morph.schedule import ramp
from morphlab.stimuli.morph.segmentation import Segmentation
from morphlab.stimuli.physics.validate import validate

CYCLES = 8
TWINS = (("hstmm-constant", "hstmm-constant-notw"), ("hstmm-continuous", "hstmm-continuous-notw"))


@pytest.fixture(scope="module")
def walks():
    p = builtin_prototypes(cycles=CYCLES)
    protos = [p["walk"], p["limp"]]
    return protos, [gait_cycles(m, CYCLES) for m in protos]


@pytest.fixture(scope="module")
def walk_model(walks):
    return build_model(*walks)


def sliding(motion):
    m = validate(motion).metrics
    return m["sliding_speed_mean"], m["skating_ratio"]


@pytest.mark.parametrize("schedule", [[0.5, 0.5], ramp([1, 0], [0, 1])], ids=["equal", "ramp"])
def test_warped_methods_slide_less_than_their_unwarped_twins_and_continuous_least(walk_model, schedule):
    got = {m: sliding(synthesize(walk_model, m, schedule)) for pair in TWINS for m in pair}
    for warped, plain in TWINS:
        assert got[warped][0] < got[plain][0], (warped, got)
        assert got[warped][1] <= got[plain][1], (warped, got)
    assert got["hstmm-continuous"][0] <= min(v[0] for v in got.values()) + 1e-12
    assert got["hstmm-continuous"][0] < 0.016


def test_constant_weight_ramp_integrates_the_root_and_the_paper_literal_eq5_drifts(walk_model):
    schedule = ramp([1, 0], [0, 1])
    default = sliding(synthesize(walk_model, "hstmm-constant", schedule))
    literal = synthesize(walk_model, "hstmm-constant", schedule, integrate="paper-literal")
    np.testing.assert_allclose(
        literal.root_positions, synthesize(walk_model, "hstmm-constant", schedule, integrate=()).root_positions
    )
    assert sliding(literal)[1] > 3 * default[1]  # eq. 5's boundary lines move the body over the planted feet
    # constant weights: the integrated root is eq. 5's
    for w in ([0.5, 0.5], [0.3, 0.7]):
        a = synthesize(walk_model, "hstmm-constant", w)
        b = synthesize(walk_model, "hstmm-constant", w, integrate=())
        np.testing.assert_allclose(a.root_positions, b.root_positions, atol=1e-9)


def test_pure_eq2_misaligns_foot_events_and_warns_while_the_default_aligns_them(walks):
    with pytest.warns(UserWarning, match="foot-contact events .* lie .* of primitive"):
        pure = build_model(*walks, contact_weight=0.0, contact_events=False)
        _ = pure.correspondences
    default = build_model(*walks)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _ = default.correspondences
    assert np.nanmax(pure.correspondences.misalignment) > 0.1
    assert np.nanmax(default.correspondences.misalignment) < 0.075
    # in frames: the share times the primitive's frames
    frames = np.diff(walks[1][0].boundaries)
    np.testing.assert_allclose(
        default.correspondences.misalignment_frames[0], default.correspondences.misalignment[0] * frames
    )
    # and the pure eq. 2 morph slides more than the contact-aware one
    assert (
        sliding(synthesize(pure, "hstmm-constant", [0.5, 0.5]))[0]
        > sliding(synthesize(default, "hstmm-constant", [0.5, 0.5]))[0]
    )


@pytest.mark.parametrize("method", METHODS)
def test_cleanup_pins_planted_feet_within_joint_limits(walk_model, method):
    schedule = ramp([1, 0], [0, 1])
    raw = synthesize(walk_model, method, schedule)
    clean = synthesize(walk_model, method, schedule, cleanup=True)
    before, after = validate(raw).metrics, validate(clean).metrics
    assert after["sliding_speed_mean"] < 0.7 * before["sliding_speed_mean"]
    assert after["skating_ratio"] < before["skating_ratio"]
    assert after["skating_ratio"] <= 0.01  # issue 9's goal, every method
    assert after["joint_limit_share"] == 0.0 and after["bone_length_change_max"] < 1e-6
    assert any(n.startswith("foot-skate cleanup:") for n in clean.notes)
    assert not any(n.startswith("foot-skate cleanup:") for n in raw.notes)  # off by default
    # the root moves only where a pinned foot is beyond the leg's reach: by a few cm, smoothly
    moved = clean.root_positions - raw.root_positions
    assert np.abs(moved).max() < 0.03
    assert np.abs(np.diff(moved, 2, axis=0)).max() < 1e-3  # m per frame²: no jumps
    np.testing.assert_allclose(clean.rotations[:, 0], raw.rotations[:, 0])  # only the legs turn


def test_cleanup_root_adjustment_reaches_targets_the_legs_alone_cannot(walk_model):
    from morphlab.stimuli.morph.cleanup import foot_skate_cleanup

    raw = synthesize(walk_model, "pca", ramp([1, 0], [0, 1]))
    fixed, with_root = foot_skate_cleanup(raw)
    legs_only, without = foot_skate_cleanup(raw, root=False)
    assert without.unreached > 5 * max(with_root.unreached, 1)
    assert with_root.root_shift > 0 and without.root_shift == 0
    np.testing.assert_array_equal(legs_only.root_positions, raw.root_positions)
    assert "root moved by up to" in with_root.note()


def test_cleanup_leaves_a_motion_without_sliding_alone(walks):
    from morphlab.stimuli.morph.cleanup import foot_skate_cleanup

    walk = walks[0][0]
    clean, report = foot_skate_cleanup(walk)
    assert report.max_correction < 0.005
    assert np.abs(forward_kinematics(clean).positions - forward_kinematics(walk).positions).max() < 0.005


def alpha_per_primitive(model, combined):
    """Projection of each primitive's mean joint-angle posture onto the prototypes' difference (0 = first,
    1 = second)."""
    rot = model.layouts[0].rotations
    means = [
        np.stack([x[s.boundaries[i] : s.boundaries[i + 1] + 1, rot].mean(0) for i in range(model.n_primitives)])
        for x, s in zip(model.trajectories, model.segmentations, strict=True)
    ]
    frames = np.rint(combined.boundaries * model.fps).astype(int)
    out = []
    for i in range(model.n_primitives):
        d = means[1][i] - means[0][i]
        out.append((combined.x[frames[i] : frames[i + 1] + 1, rot].mean(0) - means[0][i]) @ d / (d @ d))
    return np.array(out)


@pytest.fixture(scope="module")
def kata_model(mocap_dir):
    from morphlab.stimuli.io.load import load_motion
    from morphlab.stimuli.morph.segmentation_file import read_segmentation

    from .test_morph import MANUAL, TEMPLATE

    folder = mocap_dir / "hachaj_kata_pairs"
    protos = [load_motion(folder / "pinian_nidan.bvh"), load_motion(folder / "2-pinian_nidan.bvh")]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # primitive 5's contact events: see the study script
        model = build_model(protos, [read_segmentation(TEMPLATE).segmentation, read_segmentation(MANUAL).segmentation])
        _ = model.correspondences
    return model


@pytest.mark.parametrize("method", METHODS)
def test_kata_ramp_style_follows_the_weights(kata_model, method):
    a = alpha_per_primitive(kata_model, synthesize_trajectory(kata_model, method, ramp([1, 0], [0, 1])))
    assert a[0] <= 0.1 and a[-1] >= 0.9, a
    assert np.all(np.diff(a) > -0.05), a  # monotone up to the posture noise of single techniques


def test_paper_literal_integration_drifts_back_toward_the_first_performer(kata_model):
    a = alpha_per_primitive(
        kata_model,
        synthesize_trajectory(kata_model, "hstmm-continuous", ramp([1, 0], [0, 1]), integrate="paper-literal"),
    )
    assert a[-1] < 0.5, a  # eq. 8 with a ramp cancels the mean posture difference (module docstring: 0.20)


@pytest.fixture(scope="module")
def bandai(mocap_dir):
    from morphlab.stimuli.io.load import load_motion

    from .test_morph import heel_strikes

    walks = [load_motion(mocap_dir / "bandai_namco" / f"dataset-1_walk_{s}_001.bvh") for s in ("normal", "old")]
    return walks, [heel_strikes(m, "Foot_L", base="Hips") for m in walks]


def test_static_root_is_registered_and_integrated_on_the_pelvis(bandai):
    walks, segs = bandai
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = build_model(walks, segs)
    assert any("stands still" in n and "Hips" in n for n in model.notes)
    hips = walks[0].skeleton.index("Hips")
    t = model.layouts[0].translations.start + 3 * (hips - 1)
    assert t in model.columns["root_horizontal"] and t + 2 in model.columns["root_horizontal"]
    for p, (m, s) in enumerate(zip(walks, segs, strict=True)):  # unit weights: each take exactly
        own = synthesize(model, "hstmm-constant-notw", np.eye(2)[p])
        span = forward_kinematics(m).positions[s.boundaries[0] : s.boundaries[-1] + 1]
        np.testing.assert_allclose(forward_kinematics(own).positions, span, atol=1e-6)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        plain = build_model(walks, segs, registration=False)

    def pelvis_gap(model):
        """distance of the two takes' mean pelvis position at matched boundaries, in the registered frame (the
        least-squares alignment makes them coincide; a static root's own positions could not move it)"""
        at = []
        for x, lay, s in zip(model.trajectories, model.layouts, model.segmentations, strict=True):
            frame = from_trajectory(x, replace(lay, origin=np.zeros(3), heading0=0.0), 30.0)
            at.append(forward_kinematics(frame).positions[s.boundaries, hips][:, [0, 2]])
        return np.linalg.norm(at[0].mean(axis=0) - at[1].mean(axis=0))

    assert pelvis_gap(model) < 1e-6 and pelvis_gap(plain) > 0.1, (pelvis_gap(model), pelvis_gap(plain))


def test_prototypes_with_different_end_sites_morph_over_the_common_structure(walks):
    (walk, limp), segs = walks
    sk = limp.skeleton
    keep = np.array([sk.names[j] != "Head" for j in sk.end_parents])
    bare = replace(limp, skeleton=replace(sk, end_parents=sk.end_parents[keep], end_offsets=sk.end_offsets[keep]))
    out = morph_prototypes("hstmm-continuous", [walk, bare], segs, [0.5, 0.5])
    assert len(out.skeleton.end_parents) == len(sk.end_parents) - 1
    assert any("end sites" in n and "Head" in n for n in out.notes)


def test_unknown_options_are_named_with_the_valid_ones(walks, walk_model):
    with pytest.raises(InputError, match="build_model, lamda: unknown option; did you mean 'lam'\\?.*contact_weight"):
        build_model(*walks, lamda=2.0)
    with pytest.raises(
        InputError, match="morph_prototypes, pca_component: unknown option; did you mean 'pca_components'"
    ):
        morph_prototypes("pca", *walks, [0.5, 0.5], pca_component=3)
    with pytest.raises(InputError, match="synthesize, clean_up: .*'cleanup'"):
        synthesize(walk_model, "pca", [0.5, 0.5], clean_up=True)
    with pytest.raises(InputError, match='synthesize, integrate: expected "paper-literal" or a tuple'):
        synthesize(walk_model, "hstmm-continuous", [0.5, 0.5], integrate=("knees",))
    with pytest.raises(InputError, match="combination: expected one of corresponding, eq4"):
        synthesize(walk_model, "hstmm-constant", [0.5, 0.5], combination="eq5")
    # options reach their function through morph_prototypes()
    a = morph_prototypes("pca", *walks, [0.5, 0.5], pca_components=1, steps=20)
    b = morph_prototypes("pca", *walks, [0.5, 0.5], steps=20)
    assert np.abs(a.rotations - b.rotations).max() > 1e-3


def test_model_repr_names_prototypes_primitives_steps_and_rate(walk_model):
    assert repr(walk_model) == "MorphModel(walk, limp; 8 primitives, 200 steps, 120 fps, reference 'average')"


def test_whole_motions_without_segmentation_morph_as_one_primitive(walks):
    (walk, limp), _ = walks
    out = morph_prototypes("hstmm-constant", [walk, limp], None, [0.5, 0.5], steps=50)
    assert out.n_frames > 0 and isinstance(Segmentation.whole(walk.n_frames), Segmentation)


def test_kata_primitive_5_misalignment_is_the_performers_not_the_matching(kata_model):
    """Primitive 5: danuta lifts the left foot and sets the right heel down within 2 of 200 samples, marcin 56
    (38 frames) apart; no warp within max_slope 2 aligns both, so the warning stays and says what to do.
    Elsewhere the events matched across the prototypes align (the average's own flags are no events)."""
    share = kata_model.correspondences.misalignment
    worst = np.nan_to_num(share, nan=0.0)
    assert np.unravel_index(np.argmax(worst), worst.shape) == (1, 4) and worst[1, 4] > 0.1
    worst[1, 4] = 0.0
    assert worst.max() < 0.05
    model = build_model(kata_model.prototypes, kata_model.segmentations)
    with pytest.warns(UserWarning, match=r"primitive 5 \(its frames .*max_slope.*cleanup=True"):
        _ = model.correspondences
    steep = build_model(kata_model.prototypes, kata_model.segmentations, max_slope=20.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert np.nanmax(steep.correspondences.misalignment) < 0.1


# --- issue 12: every bad argument of the morph API is an ArgumentError naming the function and the argument


@pytest.mark.parametrize(
    "call, where",
    [
        (lambda w, s: morph_prototypes("pca", ["a.bvh", "b.bvh"], None, [0.5, 0.5]), "morph_prototypes, prototypes"),
        (lambda w, s: build_model(["a.bvh"]), "build_model, prototypes"),
        (lambda w, s: build_model("a.bvh"), "build_model, prototypes"),
        (lambda w, s: build_model([]), "build_model, prototypes"),
        (lambda w, s: build_model(w, s, steps=2), "build_model, steps"),
        (lambda w, s: build_model(w, s, steps=True), "build_model, steps"),
        (lambda w, s: build_model(w, s, fps=-1), "build_model, fps"),
        (lambda w, s: build_model(w, s, lam="x"), "build_model, lam"),
        (lambda w, s: build_model(w, s, contact_weight=-1), "build_model, contact_weight"),
        (lambda w, s: build_model(w, s, reference=5), "build_model, reference"),
        (lambda w, s: build_model(w, s, interpolation="spline"), "build_model, interpolation"),
        (lambda w, s: build_model(w, s, substeps=0), "build_model, substeps"),
        (lambda w, s: build_model(w, s, iterations=-1), "build_model, iterations"),
        (lambda w, s: build_model(w, s, contact_events="yes"), "build_model, contact_events"),
        (lambda w, s: build_model(w, s[:1]), "build_model, segmentations"),
        (lambda w, s: build_model(w, "walk.toml"), "build_model, segmentations"),
        (lambda w, s: build_model(w, [[0, 5], ["a", "b"]]), "build_model, segmentations"),
        (lambda w, s: synthesize("model", "pca", [0.5, 0.5]), "synthesize, model"),
        (lambda w, s: synthesize(build_model(w, s), "pca", [0.5, 0.5], pca_components=0), "synthesize, pca_comp"),
        (lambda w, s: synthesize(build_model(w, s), "pca", [0.2, 0.2]), "synthesize, schedule"),
        (lambda w, s: synthesize(build_model(w, s), "pca", [1.0]), "synthesize, schedule"),
        (lambda w, s: synthesize(build_model(w, s), "pca", ["a", "b"]), "synthesize, schedule"),
        (lambda w, s: synthesize(build_model(w, s), "pca", [0.5, 0.5], cleanup="yes"), "synthesize, cleanup"),
        (lambda w, s: synthesize(build_model(w, s), "hstmm", [0.5, 0.5]), "synthesize_trajectory, method"),
        (
            lambda w, s: synthesize_trajectory(build_model(w, s), "pca", [0.5, 0.5], combination="x"),
            "synthesize_trajectory, combination",
        ),
        (
            lambda w, s: synthesize_trajectory(build_model(w, s), "pca", [0.5, 0.5], integrate="x"),
            "synthesize, integrate",
        ),
    ],
)
def test_bad_arguments_of_the_morph_api_are_argument_errors(walks, call, where):
    from morphlab.errors import ArgumentError

    protos, segs = walks
    with pytest.raises(ArgumentError, match=f"^{where}"):
        call(protos, segs)


def test_bad_arguments_of_correspond_schedules_and_segmentation_are_argument_errors(walks):
    from morphlab.errors import ArgumentError
    from morphlab.stimuli.morph.correspondence import correspond
    from morphlab.stimuli.morph.schedule import constant, per_primitive, piecewise
    from morphlab.stimuli.morph.segmentation import segment_like

    x = np.zeros((10, 2))
    cases = [
        (lambda: correspond(x, np.zeros((9, 2))), "correspond, x_p, x_r"),
        (lambda: correspond("a", x), "correspond, x_p"),
        (lambda: correspond(x, x, lam=-1), "correspond, lam"),
        (lambda: correspond(x, x, weights=[1, -1]), "correspond, weights"),
        (lambda: correspond(x, x, substeps=0), "correspond, substeps"),
        (lambda: correspond(x, x, max_slope=500), "correspond, max_slope"),
        (lambda: correspond(x, x, smooth=-1), "correspond, smooth"),
        (lambda: correspond(x, x, anchors=[1, 2, 3]), "correspond, anchors"),
        (lambda: constant([0.7, 0.7]), "constant, w"),
        (lambda: constant("ab"), "constant, w"),
        (lambda: ramp([1, 0], [0, 1, 0]), "ramp, start, end"),
        (lambda: ramp([2, -1], [0, 1]), "ramp, start, end"),
        (lambda: per_primitive([[1, 0], [0.5, 0.6]]), "per_primitive, w"),
        (lambda: piecewise([1, 0], [[1, 0], [0, 1]]), "piecewise, knots"),
        (lambda: Segmentation([5, 3], ()), "Segmentation, boundaries"),
        (lambda: Segmentation(["a"], ()), "Segmentation, boundaries"),
        (lambda: segment_like("walk.bvh", walks[1][0], walks[0][1]), "segment_like, template"),
        (lambda: segment_like(walks[0][0], [0, 10], walks[0][1]), "segment_like, segmentation"),
        (lambda: segment_like(walks[0][0], walks[1][0], walks[0][1], joints=("Nose",)), "limb_signals, joints"),
    ]
    for call, where in cases:
        with pytest.raises(ArgumentError, match=f"^{where}"):
            call()
    with pytest.raises(ArgumentError, match="load it first"):  # says what to do with a file name
        morph_prototypes("pca", ["a.bvh", "b.bvh"], None, [0.5, 0.5])
