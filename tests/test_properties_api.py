"""Property-based tests of the Python API (issue 12): load_motion, validate, write_bvh/read_bvh.

Random argument values end in a result or in the project's error (InputError, with ArgumentError naming the
argument), never another exception; random motions within the documented bounds (1 Hz - 10 kHz, 1 km, any
hierarchy) survive a BVH round trip.
"""

from __future__ import annotations

import hashlib

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from morphlab.errors import ArgumentError, InputError
from morphlab.stimuli.core.motion import Motion, Skeleton, forward_kinematics
from morphlab.stimuli.core.ops import trim
from morphlab.stimuli.example import builtin_prototypes
from morphlab.stimuli.io.bvh import read_bvh, write_bvh
from morphlab.stimuli.io.load import load_motion
from morphlab.stimuli.physics.validate import Validation, validate

pytestmark = pytest.mark.slow  # property-based runs of the API (not in the quick lane)

SETTINGS = settings(
    max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture], derandomize=True
)
ANYTHING = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(),
    st.floats(),
    st.text(max_size=6),
    st.binary(max_size=4),
    st.lists(st.integers(), max_size=2),
    st.sampled_from(["30", "m", "cm", "auto", "+Z", "inf", "nan", 1e300, -1.0, 0.0, 120.0, 1e4, 1e4 + 1]),
)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("api")
    m = trim(builtin_prototypes()["walk"], 0, 30)
    write_bvh(m, folder / "walk.bvh")
    return folder, m


def expect_result_or_input_error(call):
    """The call's result, or None for the project's error; any other exception fails the test."""
    try:
        result = call()
    except InputError as exc:
        assert str(exc) and "\n" not in str(exc)
        event(type(exc).__name__)
        return None
    event("result")
    return result


@SETTINGS
@given(path=st.one_of(ANYTHING, st.sampled_from(["walk.bvh"] * 4 + [".", "missing.bvh", "x.asf"])), opts=st.data())
def test_load_motion_with_random_arguments(files, path, opts):
    folder, _ = files
    if isinstance(path, str) and path in ("walk.bvh", ".", "missing.bvh", "x.asf"):
        path = folder / path
    keys = opts.draw(st.lists(st.sampled_from(["fps", "units", "asf", "up", "bogus"]), max_size=2, unique=True))
    kwargs = {k: opts.draw(ANYTHING, k) for k in keys}
    before = hashlib.sha256((folder / "walk.bvh").read_bytes()).hexdigest()
    result = expect_result_or_input_error(lambda: load_motion(path, **kwargs))
    if result is not None:
        assert isinstance(result, Motion) and result.n_frames == 30
        assert 1 <= result.fps <= 10_000
    assert hashlib.sha256((folder / "walk.bvh").read_bytes()).hexdigest() == before


@settings(SETTINGS, max_examples=40)
@given(
    which=st.sampled_from(["none", "motion", "height", "mass", "sex", "cutoff_hz"]),
    value=ANYTHING,
    valid=st.fixed_dictionaries(
        {"height": st.floats(1.0, 2.2), "mass": st.floats(40, 120), "sex": st.sampled_from(["male", "female"])}
    ),
    prototypes=st.sampled_from(["none", "walk", "motion", "junk"]),
)
def test_validate_with_random_arguments(files, which, value, valid, prototypes):
    """One argument at a time takes a random value (the others are valid), so that each is tried alone."""
    _, m = files
    protos = {"none": (), "walk": [m], "motion": m, "junk": [m, "walk.bvh"]}[prototypes]
    kwargs = valid | ({} if which in ("none", "motion") else {which: value})
    motion = value if which == "motion" else m
    result = expect_result_or_input_error(lambda: validate(motion, protos, **kwargs))
    if result is not None:
        assert isinstance(result, Validation) and result.metrics["frames"] == 30


@st.composite
def motions(draw):
    """Random skeletons (any branching, depth up to the joint count) and motions within the documented bounds."""
    n = draw(st.integers(1, 25))
    parents = [-1] + [draw(st.integers(0, j - 1)) for j in range(1, n)]
    frames = draw(st.integers(1, 4))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    scale = draw(st.sampled_from([0.01, 0.3, 5.0]))
    names = tuple(f"j{j}" if draw(st.booleans()) else f"Bip01 j{j}" for j in range(n))
    skeleton = Skeleton(names, np.array(parents), rng.normal(0, scale, (n, 3)), [n - 1], [[0.0, scale, 0.0]])
    q = rng.normal(size=(frames, n, 4))
    root = rng.uniform(-500, 500, (frames, 3))
    fps = draw(st.one_of(st.floats(1.0, 10_000.0), st.sampled_from([1.0, 24.0, 29.97, 120.0, 10_000.0])))
    translations = rng.normal(0, scale, (frames, n, 3)) if draw(st.booleans()) else None
    return Motion(skeleton, root, q / np.linalg.norm(q, axis=-1, keepdims=True), fps, translations)


@SETTINGS
@given(motion=motions(), units=st.sampled_from(["cm", "m", "mm", "in"]))
def test_write_then_read_bvh_gives_the_same_motion(tmp_path_factory, motion, units):
    path = tmp_path_factory.mktemp("rt") / "m.bvh"
    write_bvh(motion, path, units=units)
    back = read_bvh(path, units=units)
    assert back.n_frames == motion.n_frames and sorted(back.skeleton.names) == sorted(motion.skeleton.names)
    assert back.fps == pytest.approx(motion.fps, rel=1e-12)
    order = [back.skeleton.names.index(name) for name in motion.skeleton.names]  # the file is depth-first
    size = 1.0 + np.abs(motion.root_positions).max()
    np.testing.assert_allclose(
        forward_kinematics(back).positions[:, order], forward_kinematics(motion).positions, atol=1e-9 * size * 100
    )


@SETTINGS
@given(
    motion=motions(),
    field=st.sampled_from(["root", "fps", "offset"]),
    value=st.sampled_from([np.nan, np.inf, -np.inf, 1e300, 2e3, -5e3, 0.5, 2e4]),
)
def test_write_bvh_refuses_what_the_reader_would(tmp_path_factory, motion, field, value):
    if field == "root":
        root = motion.root_positions.copy()
        root[-1, 0] = value
        bad = Motion(motion.skeleton, root, motion.rotations, motion.fps)
    elif field == "offset":
        offsets = motion.skeleton.offsets.copy()
        offsets[-1, 1] = value
        sk = Skeleton(motion.skeleton.names, motion.skeleton.parents, offsets)
        bad = Motion(sk, motion.root_positions, motion.rotations, motion.fps)
    else:
        if not 0 < value < np.inf:  # the Motion itself refuses a rate that is not positive and finite
            with pytest.raises(ArgumentError, match="fps"):
                Motion(motion.skeleton, motion.root_positions, motion.rotations, float(value))
            return
        bad = Motion(motion.skeleton, motion.root_positions, motion.rotations, float(value))
    path = tmp_path_factory.mktemp("bad") / "m.bvh"
    if expect_result_or_input_error(lambda: write_bvh(bad, path) or "written"):
        assert read_bvh(path, units="cm").n_frames == bad.n_frames  # written: then it reads back
    else:
        assert not path.exists()  # refused before anything was written
