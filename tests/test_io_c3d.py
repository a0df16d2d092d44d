"""C3D marker reader: against ezc3d's raw values and SOURCES.md, and on files ezc3d writes here (units, axes, gaps)."""

from __future__ import annotations

import numpy as np
import pytest

from morphlab.stimuli.core.motion import MotionFormatError
from morphlab.stimuli.io import load_motion, read_c3d
from tests.motion_errors import format_error

C3D_FILES = {"gait-raw": (142, 50.0, 27), "gait-pig": (142, 50.0, 77)}  # SOURCES.md: frames, rate, points


@pytest.fixture(scope="module")
def raw(mocap_dir):
    import ezc3d

    return {name: ezc3d.c3d(str(mocap_dir / f"c3d_org_samples/{name}.c3d")) for name in C3D_FILES}


def test_rate_frames_labels_as_in_sources_md(mocap_dir):
    assert sorted(p.stem for p in mocap_dir.rglob("*.c3d")) == sorted(C3D_FILES)
    for name, (frames, rate, points) in C3D_FILES.items():
        m = read_c3d(mocap_dir / f"c3d_org_samples/{name}.c3d")
        assert (m.n_frames, m.fps, len(m.labels)) == (frames, rate, points)
        assert m.notes[0] == "lengths: mm (POINT:UNITS 'mm') -> m"
    assert read_c3d(mocap_dir / "c3d_org_samples/gait-raw.c3d").labels[:3] == ("SACR", "LASI", "LTHI")


def test_z_up_millimetres_become_y_up_metres_with_gaps_as_nan(mocap_dir, raw):
    for name in C3D_FILES:
        m = read_c3d(mocap_dir / f"c3d_org_samples/{name}.c3d")
        xyz = raw[name]["data"]["points"][:3].transpose(2, 1, 0)  # (F, M, 3) mm, Z up
        residual = raw[name]["data"]["meta_points"]["residuals"][0].T
        missing = (residual < 0) | (xyz == 0).all(-1)
        assert np.array_equal(np.isnan(m.positions).any(-1), missing)
        assert np.isnan(m.positions).all(-1).sum() == missing.sum()
        ok = ~missing
        np.testing.assert_allclose(m.positions[ok], np.stack([xyz[..., 0], xyz[..., 2], -xyz[..., 1]], -1)[ok] / 1000)
        assert f"missing: {missing.sum()} of {missing.size}" in m.notes[3]
        assert "rotated so that +Z -> +Y" in m.notes[1]


def test_markers_stand_on_the_floor(mocap_dir):
    m = read_c3d(mocap_dir / "c3d_org_samples/gait-raw.c3d")
    height = {lab: np.nanmedian(m.positions[:, m.labels.index(lab), 1]) for lab in ("SACR", "LKNE", "LTOE")}
    assert 0.8 < height["SACR"] < 1.2 and 0.3 < height["LKNE"] < 0.6 and 0.0 < height["LTOE"] < 0.1
    assert np.nanmin(m.positions[..., 1]) > -0.01


def test_model_outputs_are_counted_and_units_can_be_overridden(mocap_dir):
    pig = read_c3d(mocap_dir / "c3d_org_samples/gait-pig.c3d")
    assert "28 points are model outputs" in pig.notes[4]
    metres = read_c3d(mocap_dir / "c3d_org_samples/gait-raw.c3d", units="m", up="+Y")
    mm = read_c3d(mocap_dir / "c3d_org_samples/gait-raw.c3d")
    np.testing.assert_allclose(metres.positions[..., 0], mm.positions[..., 0] * 1000)
    np.testing.assert_allclose(metres.positions[..., 1], -mm.positions[..., 2] * 1000)  # kept: y was y


def test_bad_c3d_input(tmp_path, mocap_dir):
    fake = tmp_path / "fake.c3d"
    fake.write_text("not a c3d file\n" * 20)
    with pytest.raises(MotionFormatError, match="not a readable C3D file"):
        read_c3d(fake)
    with pytest.raises(MotionFormatError, match="file not found"):
        read_c3d(tmp_path / "missing.c3d")
    with pytest.raises(MotionFormatError, match="up"):
        read_c3d(mocap_dir / "c3d_org_samples/gait-raw.c3d", up="sideways")


# ---------------------------------------------------------------- files written by ezc3d

# two markers over three frames, as stored; marker B is unseen (residual -1) in frame 2
STORED = np.array(
    [
        [[100.0, 200.0, 300.0], [-50.0, 10.0, 1500.0]],
        [[110.0, 190.0, 310.0], [-45.0, 15.0, 1495.0]],
        [[120.0, 180.0, 320.0], [-40.0, 20.0, 1490.0]],
    ]
)


def write_c3d(path, units: str | None = None, y_screen: str | None = None, gap: bool = True, points=STORED):
    """A C3D file of points (F, M, 3) at 200 Hz; the parameters left None are not written."""
    import ezc3d

    c3d = ezc3d.c3d()
    f, n = points.shape[:2]
    c3d["parameters"]["POINT"]["RATE"]["value"] = [200.0]
    c3d["parameters"]["POINT"]["LABELS"]["value"] = tuple(["A", "B"][:n])
    data = np.ones((4, n, f))
    data[:3] = points.transpose(2, 1, 0)
    residuals = np.zeros((1, n, f))
    if gap:
        residuals[0, 1, 1] = -1.0
    c3d["data"]["points"] = data
    c3d["data"]["meta_points"] = {"residuals": residuals, "camera_masks": np.zeros((7, n, f), dtype=bool)}
    for name, value in [("UNITS", units), ("Y_SCREEN", y_screen)]:
        if value is not None:
            c3d.add_parameter("POINT", name, [value])
    c3d.write(str(path))
    return path


def test_metres_y_up_are_kept_as_stored(tmp_path):
    m = read_c3d(write_c3d(tmp_path / "a.c3d", units="m", y_screen="+Y"))
    assert (m.fps, m.labels, m.n_frames) == (200.0, ("A", "B"), 3)
    np.testing.assert_array_equal(m.positions[:, 0], STORED[:, 0])
    assert np.isnan(m.positions[1, 1]).all() and np.isfinite(np.delete(m.positions, 1, axis=0)).all()
    assert m.notes[:2] == ("lengths: m (POINT:UNITS 'm') -> m", "axes: up was +Y (POINT:Y_SCREEN); kept")
    assert "missing: 1 of 6 point samples" in m.notes[3] and "0 points never seen" in m.notes[3]
    # these points are a human's size in mm (1.2 m apart): read as m they make a 1.2 km figure, and the notes say so
    assert m.notes[4].startswith("size: the markers span 1.21e+03 m per frame (median)") and "POINT:UNITS" in m.notes[4]


def test_millimetres_z_up_become_metres_y_up(tmp_path):
    m = load_motion(write_c3d(tmp_path / "b.c3d", units="mm", y_screen="+Z"))
    # (x, y, z) mm, Z up -> (x, z, -y) m: (100, 200, 300) -> (0.1, 0.3, -0.2)
    np.testing.assert_allclose(m.positions[0], [[0.1, 0.3, -0.2], [-0.05, 1.5, -0.01]], atol=1e-12)
    assert "rotated so that +Z -> +Y" in m.notes[1] and m.notes[2] == "rate: 200 Hz (POINT:RATE)"
    assert not any(n.startswith("size:") for n in m.notes)


@pytest.mark.parametrize(
    "units, y_screen, scale, note",
    [
        (None, None, 0.001, "lengths: mm (no POINT:UNITS; the C3D default) -> m"),
        ("", "Z", 0.001, "lengths: mm (no POINT:UNITS; the C3D default) -> m"),
        ("meters", "+Z", 1.0, "lengths: m (POINT:UNITS 'meters') -> m"),
        ("CM", "+z", 0.01, "lengths: cm (POINT:UNITS 'CM') -> m"),
    ],
)
def test_missing_blank_and_spelled_out_units_and_axes(units, y_screen, scale, note, tmp_path):
    m = read_c3d(write_c3d(tmp_path / "c.c3d", units=units, y_screen=y_screen, gap=False))
    assert m.notes[0] == note
    np.testing.assert_allclose(m.positions[0, 0], np.array([100.0, 300.0, -200.0]) * scale, atol=1e-12)


def test_stored_points_read_with_overrides(tmp_path):
    path = write_c3d(tmp_path / "d.c3d", units="m", y_screen="+Y")
    m = read_c3d(path, units="mm", up="-Z")
    # -Z up: (x, y, z) -> (x, -z, y)
    np.testing.assert_allclose(m.positions[0, 0], [0.1, -0.3, 0.2], atol=1e-12)
    assert m.notes[:2] == (
        "lengths: mm (given) -> m",
        "axes: up was -Z (given); rotated so that -Z -> +Y (right-handed)",
    )


def test_c3d_without_points_or_with_unknown_units_and_axes(tmp_path):
    path = write_c3d(tmp_path / "e.c3d", points=np.zeros((3, 0, 3)), gap=False)
    with format_error(path, "POINT:USED", "expected 3-D points, found none"):
        read_c3d(path)
    path = write_c3d(tmp_path / "f.c3d", units="furlong", y_screen="sideways")
    with format_error(path, "POINT:UNITS", "found 'furlong'", "load_motion(..., units=)"):
        read_c3d(path)
    with format_error(path, "POINT:Y_SCREEN", "found 'SIDEWAYS'", "load_motion(..., up=)"):
        read_c3d(path, units="mm")
    assert read_c3d(path, units="mm", up="z").notes[1].startswith("axes: up was +Z (given)")


def test_truncated_c3d_is_reported_not_read_as_a_shorter_take(tmp_path):
    path = write_c3d(tmp_path / "long.c3d", points=np.tile(STORED, (40, 1, 1)), gap=False)  # 120 frames
    assert read_c3d(path).n_frames == 120
    path.write_bytes(path.read_bytes()[:-1024])  # ezc3d alone would read the frames left
    with format_error(path, "header", "expected 120 frames", "truncated file?"):
        read_c3d(path)
