"""Issue 12, stimuli side: outputs that never destroy inputs, every odd value a clear error or a right answer.

Each test reproduces one case of the issue with the command line (`morphlab.cli.main`) or the Python API.
"""

from __future__ import annotations

import hashlib
import json
import time

import numpy as np
import pandas as pd
import pytest

from morphlab.cli import main
from morphlab.errors import ArgumentError, InputError
from morphlab.output import INDEX, is_complete
from morphlab.stimuli.core.derivatives import savgol_window, smooth_derivatives
from morphlab.stimuli.core.motion import Motion, MotionFormatError, Skeleton, forward_kinematics
from morphlab.stimuli.core.ops import trim
from morphlab.stimuli.example import builtin_prototypes
from morphlab.stimuli.io.bvh import format_bvh, read_bvh, write_bvh
from morphlab.stimuli.io.load import load_motion
from morphlab.stimuli.physics.validate import validate

pytestmark = pytest.mark.slow  # morphs and renders of hostile inputs (not in the quick lane)


@pytest.fixture(scope="module")
def walks(tmp_path_factory):
    """Short built-in walk and limp as BVH files (40 frames at 120 Hz): cheap to morph and validate."""
    folder = tmp_path_factory.mktemp("walks")
    paths = []
    for name, m in builtin_prototypes().items():
        write_bvh(trim(m, 0, 40), folder / f"{name}.bvh")
        paths.append(folder / f"{name}.bvh")
    return paths


def digest(*paths) -> list[str]:
    return [hashlib.sha256(p.read_bytes()).hexdigest() for p in paths]


def run(argv, capsys) -> tuple[int, str]:
    """Exit code and stderr of one command; a failure must be one line."""
    code = main([str(a) for a in argv])
    err = capsys.readouterr().err
    if code == 2:
        assert len(err.strip().splitlines()) == 1, err
    return code, err


def morph(walks, *extra):
    return ["stimuli", "morph", "--prototype", walks[0], "--prototype", walks[1], "--steps", "20", *extra]


# ---------------------------------------------------------------- data loss


def test_morph_never_writes_over_a_prototype(walks, capsys, tmp_path):
    before = digest(*walks)
    for alias in (walks[0], walks[0].parent / "." / walks[0].name):
        code, err = run(morph(walks, "--out", alias), capsys)
        assert code == 2 and "is the input" in err
    link = tmp_path / "link.bvh"
    link.symlink_to(walks[1])
    code, err = run(morph(walks, "--out", link), capsys)
    assert code == 2 and "is the input" in err
    assert digest(*walks) == before


@pytest.mark.parametrize("out", ["/tmp/elsewhere.bvh", "../up.bvh", "notes.txt", "mocap:x.bvh", "sub/../../x.bvh"])
def test_a_protocol_writes_only_bvh_inside_its_folder(tmp_path, out):
    from morphlab.stimuli.morph.protocol import read_morph_protocol

    protocol = tmp_path / "p.toml"
    protocol.write_text(f'[morph]\nprototypes = ["a.bvh", "b.bvh"]\nout = "{out}"\n')
    with pytest.raises(InputError, match="morph.out"):
        read_morph_protocol(protocol)


def test_a_protocol_out_inside_its_folder_and_never_the_protocol_itself(tmp_path, walks, capsys):
    protocol = tmp_path / "p.toml"
    protocol.write_text(f'[morph]\nprototypes = ["{walks[0]}", "{walks[1]}"]\nsteps = 20\nout = "m.bvh"\n')
    assert run(["stimuli", "morph", protocol], capsys)[0] == 0
    assert read_bvh(tmp_path / "m.bvh").n_frames > 0
    protocol.write_text(f'[morph]\nprototypes = ["{walks[0]}", "{walks[1]}"]\nout = "{walks[0].name}"\n')
    before = digest(protocol, *walks)
    code, err = run(["stimuli", "morph", protocol, "--out", walks[0]], capsys)
    assert code == 2 and "--out" in err and "is the input" in err
    assert digest(protocol, *walks) == before


def test_every_output_path_is_checked_before_the_work(walks, tmp_path, capsys, monkeypatch):
    import morphlab.stimuli.io.load as load

    def no_work(*args, **kwargs):
        raise AssertionError("the motions were loaded before the output was checked")

    monkeypatch.setattr(load, "load_motion", no_work)
    (tmp_path / "dir.bvh").mkdir()
    (tmp_path / "file").write_text("x")
    kept = tmp_path / "kept.bvh"
    kept.write_text("the lab's file")
    kept.chmod(0o444)
    cases = {
        "": "empty",
        tmp_path / "dir.bvh": "found the folder",
        tmp_path / "file" / "out.bvh": "found a file at",
        kept: "read-only",
        tmp_path / "out.csv": "expected a .bvh file",
    }
    for out, words in cases.items():
        code, err = run(morph(walks, "--out", out), capsys)
        assert code == 2 and words in err and "--out" in err
    for out, words in {"": "empty", tmp_path / "file": "found the file"}.items():
        code, err = run(["stimuli", "validate", walks[0], "--out", out], capsys)
        assert code == 2 and words in err
    assert kept.read_text() == "the lab's file"


def test_validate_run_folder_replaces_its_own_files_and_refuses_foreign_ones(walks, tmp_path, capsys):
    out = tmp_path / "checks"
    assert run(["stimuli", "validate", walks[0], "--out", out], capsys)[0] == 0
    assert is_complete(out) and json.loads((out / INDEX).read_text())["kind"] == "validate"
    assert run(["stimuli", "validate", walks[1], "--out", out], capsys)[0] == 0  # its own earlier run: replaced
    assert list(pd.read_csv(out / "validation.csv")["stimulus"]) == ["limp"]
    (out / "mine.txt").write_text("x")
    code, err = run(["stimuli", "validate", walks[0], "--out", out], capsys)
    assert code == 2 and "mine.txt" in err and "--force" in err
    assert run(["stimuli", "validate", walks[0], "--out", out, "--force"], capsys)[0] == 0
    assert not (out / "mine.txt").exists()


def test_demo_refuses_a_folder_with_other_files(tmp_path, capsys):
    (tmp_path / "thesis.tex").write_text("x")
    code, err = run(["demo", "--out", tmp_path], capsys)
    assert code == 2 and "thesis.tex" in err and "--force" in err
    assert (tmp_path / "thesis.tex").read_text() == "x"


# ---------------------------------------------------------------- values that ran silently


@pytest.mark.parametrize("option", ["--weights", "--ramp"])
def test_empty_weights_and_ramp_are_errors(walks, tmp_path, capsys, option):
    code, err = run(morph(walks, option, "", "--out", tmp_path / "m.bvh"), capsys)
    assert code == 2 and option in err
    assert not (tmp_path / "m.bvh").exists()


@pytest.mark.parametrize(
    "table, field",
    [
        ("ramp = { start = [1, 0], end = [0, 1], ends = [0, 1] }", "morph.ramp.ends"),
        ("piecewise = { knots = [0, 1], values = [[1, 0], [0, 1]], knot = 2 }", "morph.piecewise.knot"),
    ],
)
def test_unknown_keys_of_inline_tables_are_named(tmp_path, table, field):
    from morphlab.stimuli.morph.protocol import read_morph_protocol

    protocol = tmp_path / "p.toml"
    protocol.write_text(f'[morph]\nprototypes = ["a.bvh", "b.bvh"]\n{table}\n')
    with pytest.raises(InputError, match=f"{field}: unknown field"):
        read_morph_protocol(protocol)


def test_negative_weights_in_the_space_form_and_messages_that_name_the_option(walks, tmp_path, capsys):
    out = tmp_path / "m.bvh"
    assert run(morph(walks, "--weights", "-0.2,1.2", "--extrapolate", "--out", out), capsys)[0] == 0
    assert read_bvh(out).n_frames > 0
    assert run(morph(walks, "--ramp", "-0.2,1.2:1.2,-0.2", "--extrapolate", "--out", out), capsys)[0] == 0
    code, err = run(morph(walks, "--weights", "-0.2,1.2", "--out", out), capsys)
    assert code == 2 and "--extrapolate" in err and "extrapolate=True" not in err


def test_protocol_messages_name_the_protocol_field(tmp_path):
    from morphlab.stimuli.morph.protocol import read_morph_protocol

    protocol = tmp_path / "p.toml"
    protocol.write_text('[morph]\nprototypes = ["a.bvh", "b.bvh"]\nweights = [-0.2, 1.2]\n')
    with pytest.raises(InputError, match="set extrapolate = true") as info:
        read_morph_protocol(protocol)
    assert "extrapolate=True" not in str(info.value)


def test_amc_without_its_skeleton_names_no_command_line_option(tmp_path):
    (tmp_path / "a.asf").write_text("x")
    (tmp_path / "b.asf").write_text("x")
    (tmp_path / "walk.amc").write_text("1\n")
    with pytest.raises(MotionFormatError) as info:
        load_motion(tmp_path / "walk.amc")
    assert "pass asf=" not in str(info.value) and "load_motion(..., asf=)" in str(info.value)


def test_mocap_paths_work_in_validate_and_stay_in_the_mocap_folder(mocap_dir, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("MORPHLAB_MOCAP_DIR", str(mocap_dir))
    name = "mocap:bandai_namco/dataset-1_walk_normal_001.bvh"
    assert run(["stimuli", "validate", name, "--out", tmp_path / "v"], capsys)[0] == 0
    for bad in ("mocap:../../../etc/passwd", "mocap:/etc/passwd", "mocap:"):
        for argv in (["stimuli", "validate", bad, "--out", tmp_path / "w"], ["stimuli", "morph", "--prototype", bad]):
            code, err = run(argv + ["--out", tmp_path / "m.bvh"] if argv[1] == "morph" else argv, capsys)
            assert code == 2 and "expected a file inside the motion-capture folder" in err


# ---------------------------------------------------------------- samples, rates and sizes


def _bvh_text(walks) -> str:
    return walks[0].read_text()


def _with_root_sample(text: str, frame: int, value: str) -> str:
    lines = text.split("\n")
    start = next(i for i, line in enumerate(lines) if line.startswith("Frame Time")) + 1
    row = lines[start + frame].split()
    row[0] = value
    lines[start + frame] = " ".join(row)
    return "\n".join(lines)


def test_absurd_root_samples_are_refused_or_flagged(walks, tmp_path):
    bad = tmp_path / "far.bvh"
    bad.write_text(_with_root_sample(_bvh_text(walks), 5, "1e300"))
    with pytest.raises(
        MotionFormatError, match=r"far.bvh, frame 5, joint \w+: expected finite coordinates within 1000 m"
    ):
        load_motion(bad)
    bad.write_text(_with_root_sample(_bvh_text(walks), 5, "1e6"))  # 10 km in centimetres
    with pytest.raises(MotionFormatError, match="frame 5"):
        load_motion(bad)
    bad.write_text(_with_root_sample(_bvh_text(walks), 5, "1e5"))  # 1 km: read, but validation says so
    v = validate(load_motion(bad))
    warning = next(n for n in v.notes if n.startswith("WARNING: the root moves"))
    assert "frames 4 and 5" in warning or "frames 5 and 6" in warning
    m = load_motion(walks[0])
    far = Motion(m.skeleton, m.root_positions + [0, 0, 5000.0], m.rotations, m.fps)
    with pytest.raises(InputError, match="frame 0, joint"):
        validate(far)
    assert not any(n.startswith("WARNING") for n in validate(m).notes)


@pytest.mark.parametrize("frame_time", ["0.000001", "1e300", "100", "0", "-0.01"])
def test_frame_times_outside_1_hz_to_10_khz_are_refused_at_once(walks, tmp_path, capsys, frame_time):
    bad = tmp_path / "rate.bvh"
    text = _bvh_text(walks)
    old = next(line for line in text.split("\n") if line.startswith("Frame Time"))
    bad.write_text(text.replace(old, f"Frame Time: {frame_time}"))
    start = time.perf_counter()
    code, err = run(["stimuli", "validate", bad, "--out", tmp_path / "v"], capsys)
    assert code == 2 and "Frame Time of 0.0001 to 1 s" in err and time.perf_counter() - start < 5


@pytest.mark.parametrize(
    "args, words",
    [
        (["--fps", "inf"], "--fps: expected a frame rate of 1 to 10000 Hz, found inf"),
        (["--fps", "nan"], "--fps: expected a frame rate"),
        (["--fps", "0.5"], "--fps: expected a frame rate"),
        (["--fps", "1e6"], "GB per second"),
        (["--steps", "20000"], "would need about 12.8 GB"),
        (["--steps", "2"], "--steps: expected an integer >= 3"),
        (["--lambda", "inf"], "--lambda: expected a finite number"),
        (["--reference", "²"], "--reference: expected \"average\" or a prototype index 0 .. 1, found '²'"),
    ],
)
def test_rates_and_sizes_are_bounded_with_the_cost_in_the_message(walks, tmp_path, capsys, args, words):
    code, err = run(morph(walks, *args, "--out", tmp_path / "m.bvh"), capsys)
    assert code == 2 and words in err


def test_a_job_too_big_for_memory_is_refused_with_its_estimate(tmp_path, capsys):
    long = builtin_prototypes()["walk"]
    slow = Motion(long.skeleton, long.root_positions, long.rotations, 1.0)  # 524 s at 1 Hz
    write_bvh(slow, tmp_path / "a.bvh")
    write_bvh(slow, tmp_path / "b.bvh")
    argv = ["stimuli", "morph", "--prototype", tmp_path / "a.bvh", "--prototype", tmp_path / "b.bvh"]
    code, err = run(argv + ["--fps", "10000", "--out", tmp_path / "m.bvh"], capsys)
    assert code == 2 and "--fps: expected a job that fits in" in err and "GB" in err


def test_savgol_window_is_constant_time_and_rejects_non_rates():
    start = time.perf_counter()
    assert savgol_window(120.0, 6.0) == 23 and savgol_window(1e6, 6.0) > savgol_window(1e4, 6.0) > 1000
    assert savgol_window(1e-300, 6.0) == 5
    assert time.perf_counter() - start < 5
    for fps in (0.0, float("inf"), float("nan"), -1.0):
        with pytest.raises(ArgumentError, match="fps"):
            savgol_window(fps, 6.0)
    with pytest.raises(ArgumentError, match="smooth_derivatives, fps"):
        smooth_derivatives(np.zeros((10, 3)), 1e-300)  # 1/fps² overflows: was an OverflowError


def test_hierarchies_of_any_depth(tmp_path, capsys):
    n = 1500
    skeleton = Skeleton(tuple(f"j{j}" for j in range(n)), np.arange(-1, n - 1), np.tile([0.0, 0.001, 0.0], (n, 1)))
    rng = np.random.default_rng(0)
    q = rng.normal(size=(3, n, 4)) * [0.02, 0.02, 0.02, 1]
    motion = Motion(skeleton, rng.normal(size=(3, 3)), q / np.linalg.norm(q, axis=-1, keepdims=True), 30.0)
    write_bvh(motion, tmp_path / "deep.bvh")
    back = read_bvh(tmp_path / "deep.bvh", units="cm")
    np.testing.assert_allclose(forward_kinematics(back).positions, forward_kinematics(motion).positions, atol=1e-9)
    code, err = run(["stimuli", "validate", tmp_path / "deep.bvh", "--out", tmp_path / "v"], capsys)
    assert code == 2 and "deep" in err  # no feet for a mass model: an error, not a RecursionError


# ---------------------------------------------------------------- the Python API


@pytest.mark.parametrize("path", [None, 123, ["a.bvh"], b"a.bvh", ""])
def test_load_motion_names_a_bad_path_argument(path):
    with pytest.raises(ArgumentError, match="^load_motion, path: expected a file path"):
        load_motion(path)


@pytest.mark.parametrize(
    "options, argument",
    [({"fps": "30"}, "fps"), ({"fps": float("inf")}, "fps"), ({"fps": True}, "fps"), ({"units": 3}, "units")],
)
def test_load_motion_names_a_bad_option(walks, options, argument):
    with pytest.raises(ArgumentError, match=f"^load_motion, {argument}: expected"):
        load_motion(walks[0], **options)


def test_validate_and_write_bvh_name_bad_arguments(walks, tmp_path):
    m = load_motion(walks[0])
    cases = [
        ((None,), {}, "motion"),
        ((m, m), {}, "prototypes"),
        ((m, ["x.bvh"]), {}, r"prototypes\[0\]"),
        ((m,), {"height": "1.7"}, "height"),
        ((m,), {"mass": float("nan")}, "mass"),
        ((m,), {"sex": ["male"]}, "sex"),
        ((m,), {"cutoff_hz": 0}, "cutoff_hz"),
    ]
    for args, kwargs, argument in cases:
        with pytest.raises(ArgumentError, match=f"^validate, {argument}: expected"):
            validate(*args, **kwargs)
    for call, argument in (
        (lambda: write_bvh("motion", tmp_path / "x.bvh"), "motion"),
        (lambda: write_bvh(m, None), "path"),
        (lambda: write_bvh(m, tmp_path / "x.bvh", units="furlong"), "units"),
        (lambda: format_bvh(Motion(m.skeleton, m.root_positions, m.rotations, 1e6)), r"motion\.fps"),
    ):
        with pytest.raises(ArgumentError, match=f"{argument}: expected"):
            call()
    assert issubclass(ArgumentError, InputError) and issubclass(ArgumentError, ValueError)
