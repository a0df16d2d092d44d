"""morphlab.manifest, the stimulus-set contract: every field checked, every movie against its entry, the set hash
over the movies (issue 18)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

from morphlab import manifest as mf
from morphlab.errors import InputError
from morphlab.versions import Version
from tests.stimset import write_movie

FRAMES, SIZE, FPS = 12, (64, 48), 30.0


def entry_for(folder: Path, sid: str, file: str) -> dict:
    probe = mf.probe(folder / file)
    return {
        "id": sid,
        "block": "b",
        "method": "pca",
        "file": file,
        "sha256": mf.movie_digest(folder / file),
        "content_hash": "ab" * 32,
        "fps": FPS,
        "frames": probe.frames,
        "duration_s": probe.frames / FPS,
        "width": probe.width,
        "height": probe.height,
        "renderer": "llvmpipe",
    }


def save(folder: Path, entries: list[dict], complete: bool = True, rehash: bool = True) -> None:
    doc = mf.document(created="2026-12-21T00:00:00+00:00", protocol="p.toml", protocol_sha256="0" * 64,
                      software={}, entries=entries, complete=complete)  # fmt: skip
    if not rehash:
        doc["content_hash"] = json.loads((folder / mf.MANIFEST).read_text())["content_hash"]
    (folder / mf.MANIFEST).write_text(json.dumps(doc))  # NaN allowed: hostile manifests may hold it


@pytest.fixture
def built(tmp_path) -> Path:
    """A set of two mp4 movies and one PNG movie."""
    (tmp_path / "movies").mkdir()
    write_movie(tmp_path / "movies" / "a.mp4", FRAMES, SIZE, FPS, seed=1)
    write_movie(tmp_path / "movies" / "b.mp4", FRAMES, SIZE, FPS, seed=2)
    png = tmp_path / "c"
    png.mkdir()
    for k in range(FRAMES):
        iio.imwrite(png / f"frame_{k:05d}.png", np.full((SIZE[1], SIZE[0], 3), k, np.uint8))
    entries = [entry_for(tmp_path, "a", "movies/a.mp4"), entry_for(tmp_path, "b", "movies/b.mp4")]
    entries.append(entry_for(tmp_path, "c", "c"))
    save(tmp_path, entries)
    return tmp_path


def entries(folder: Path) -> list[dict]:
    return json.loads((folder / mf.MANIFEST).read_text())["stimuli"]


def test_a_built_set_reads_back_with_every_movie_checked(built):
    sset = mf.read_set(built)
    assert list(sset.stimuli) == ["a", "b", "c"]
    a = sset.stimuli["a"]
    assert (a.frames, a.width, a.height, a.fps) == (FRAMES, *SIZE, FPS)
    assert a.path == (built / "movies" / "a.mp4").resolve() and a.file == "movies/a.mp4"
    assert mf.probe(built / "c") == mf.Probe(*SIZE, None, FRAMES)
    assert mf.is_set(built)


def test_the_set_hash_covers_each_movie_its_file_and_its_renderer():
    base = {"id": "a", "content_hash": "1" * 64, "file": "a.mp4", "sha256": "2" * 64, "renderer": "llvmpipe"}
    hashes = {mf.set_hash([base])}
    for key, other in [("sha256", "3" * 64), ("renderer", "NVIDIA"), ("file", "b.mp4"), ("content_hash", "4" * 64),
                       ("id", "b")]:  # fmt: skip
        hashes.add(mf.set_hash([base | {key: other}]))
    assert len(hashes) == 6


def test_a_replaced_movie_is_found_whether_or_not_the_manifest_was_edited_to_match(built):
    before = mf.read_set(built).content_hash
    write_movie(built / "movies" / "a.mp4", FRAMES, SIZE, FPS, seed=4)
    with pytest.raises(InputError, match=r"stimuli\[0\]\.sha256.*changed after the set was built"):
        mf.read_set(built)
    edited = entries(built)
    edited[0]["sha256"] = mf.sha256_file(built / "movies" / "a.mp4")
    save(built, edited, rehash=False)  # the entry edited, the set hash left
    with pytest.raises(InputError, match="content_hash: expected the hash of the set's entries"):
        mf.read_set(built)
    save(built, edited)  # the set hash recomputed too: a valid set, but another one (a resume refuses it)
    assert mf.read_set(built).content_hash != before


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("width", 4, "movie 'movies/a.mp4' has width 64, the manifest says 4"),
        ("height", 100000, "expected a height from 2 to 8192 pixels, found 100000"),
        ("frames", 99999, "duration_s: expected frames / fps"),
        ("fps", 1e-300, "expected a frame rate from 1 to 1000 Hz"),
        ("fps", float("nan"), "expected a frame rate"),
        ("id", "../x", "expected an id"),
        ("sha256", "xyz", "expected a SHA-256 in hex"),
        ("file", "/etc/passwd", "expected a relative path inside the set folder"),
        ("file", "../b.mp4", "expected a relative path inside the set folder"),
        ("file", "manifest.json", "expected a relative path inside the set folder"),
        ("file", "movies/.a.mp4.part", "expected a relative path inside the set folder"),
        ("file", "movies/b.mp4", "belongs to two stimuli"),
        ("renderer", 5, "expected text"),
    ],
)
def test_every_field_is_checked_and_named(built, field, value, message):
    edited = entries(built)
    edited[0][field] = value
    save(built, edited)  # frames: the duration left as it was, so the entry contradicts itself
    named = "duration_s" if field == "frames" else field
    with pytest.raises(InputError, match=r"manifest.json, stimuli\[\d\]\." + named) as e:
        mf.read_set(built)
    assert message in str(e.value)


def test_frame_counts_and_rates_that_the_movie_does_not_have_are_refused(built):
    edited = entries(built)
    edited[0] |= {"frames": FRAMES + 1, "duration_s": (FRAMES + 1) / FPS}
    save(built, edited)
    with pytest.raises(InputError, match=f"stimuli\\[0\\].frames: movie 'movies/a.mp4' has frames {FRAMES}"):
        mf.read_set(built)
    edited[0] |= {"frames": FRAMES, "fps": 60.0, "duration_s": FRAMES / 60}
    save(built, edited)
    with pytest.raises(InputError, match="plays at 30 fps, the manifest says 60"):
        mf.read_set(built)


def test_a_link_out_of_the_set_is_refused(built, tmp_path_factory):
    outside = tmp_path_factory.mktemp("outside") / "x.mp4"
    write_movie(outside, FRAMES, SIZE, FPS)
    os.symlink(outside, built / "movies" / "link.mp4")
    save(built, [*entries(built), entry_for(built, "d", "movies/link.mp4")])
    with pytest.raises(InputError, match="a link out"):
        mf.read_set(built)


@pytest.mark.parametrize("doc", ["[]", "null", '{"stimuli": 5}', "5", '{"format": "morphlab.stimulus-set/1"}', "{"])
def test_malformed_documents_are_one_error_naming_the_manifest(built, doc):
    (built / mf.MANIFEST).write_text(doc)
    with pytest.raises(InputError, match="manifest.json"):
        mf.read_set(built)
    assert not mf.is_set(built) or "format" in doc


def test_a_set_whose_build_has_not_finished_is_refused_unless_asked_for(built):
    save(built, entries(built), complete=False)
    with pytest.raises(InputError, match="has not finished"):
        mf.read_set(built)
    assert not mf.read_set(built, complete=False).complete


def test_a_web_apps_manifest_is_not_a_set(tmp_path):
    (tmp_path / mf.MANIFEST).write_text('{"name": "my app", "icons": []}')
    assert not mf.is_set(tmp_path)
    with pytest.raises(InputError, match="format: expected 'morphlab.stimulus-set/1'"):
        mf.read_set(tmp_path)


def test_a_truncated_or_foreign_movie_is_named(built):
    data = (built / "movies" / "a.mp4").read_bytes()
    (built / "movies" / "cut.mp4").write_bytes(data[: len(data) // 2])
    (built / "movies" / "text.mp4").write_text("hello")
    for name in ("cut.mp4", "text.mp4"):
        with pytest.raises(InputError, match=f"{name}: not a movie ffmpeg can read"):
            mf.probe(built / "movies" / name)


def test_check_movie_before_a_showing_finds_a_swapped_movie(built):
    sset = mf.read_set(built)
    mf.check_movie(sset, sset.stimuli["b"])
    write_movie(built / "movies" / "b.mp4", FRAMES * 2, (32, 32), FPS, seed=9)
    with pytest.raises(InputError, match="stimulus b.sha256"):
        mf.check_movie(sset, sset.stimuli["b"])
    (built / "movies" / "b.mp4").unlink()
    with pytest.raises(InputError, match="not found"):
        mf.check_movie(sset, sset.stimuli["b"])


@pytest.mark.parametrize(
    "name, ok",
    [
        ("a.mp4", True),
        ("./m/a.mp4", True),
        ("", False),
        ("a\\b.mp4", False),
        (".hidden", False),
        ("m/../a.mp4", False),
        ("contact_sheet.png", False),
        ("m/manifest.json", True),
    ],  # fmt: skip
)
def test_file_names_stay_inside_the_set(name, ok):
    if ok:
        assert mf.check_file_name(name, "p.toml", "file") == name.removeprefix("./")
    else:
        with pytest.raises(InputError, match="p.toml, file: expected a relative"):
            mf.check_file_name(name, "p.toml", "file")


# --- the format version -----------------------------------------------------------------------------------------


def _with_format(folder: Path, tag) -> None:
    doc = json.loads((folder / mf.MANIFEST).read_text())
    (folder / mf.MANIFEST).write_text(json.dumps(doc | {"format": tag}))


def test_the_build_writes_version_1_as_sets_were_always_tagged():
    # the tag is an input of every content hash and what older readers compare with: it stays "/1" for 1.0
    assert mf.FORMAT == "morphlab.stimulus-set/1" and mf.VERSION == Version(1, 0)
    doc = mf.document(created="c", protocol="p", protocol_sha256="0" * 64, software={}, entries=[], complete=True)
    assert doc["format"] == mf.FORMAT


def test_a_later_minor_version_is_read(built):
    before = mf.read_set(built)
    _with_format(built, "morphlab.stimulus-set/1.4")
    after = mf.read_set(built)
    assert after.stimuli == before.stimuli and after.content_hash == before.content_hash
    assert mf.is_set(built)


@pytest.mark.parametrize(
    "tag, found",
    [
        ("morphlab.stimulus-set/2", "found version 2.0 ('morphlab.stimulus-set/2'), written by a newer morphlab: "
                                    "update morphlab to read it"),
        ("morphlab.stimulus-set/0.9", "found version 0.9 ('morphlab.stimulus-set/0.9'), a version this morphlab no "
                                      "longer reads"),
    ],
)  # fmt: skip
def test_another_major_version_is_refused_naming_the_manifest_the_version_found_and_those_read(built, tag, found):
    _with_format(built, tag)
    assert mf.is_set(built)  # a set, of a version this morphlab cannot read: refused by name, never overwritten blind
    with pytest.raises(InputError) as e:
        mf.read_set(built, verify=False)
    assert str(e.value) == (
        f"{built / mf.MANIFEST}, format: expected format version 1.x of morphlab.stimulus-set (the versions this "
        f"morphlab reads), {found}"
    )


@pytest.mark.parametrize("tag", ["morphlab.stimulus-set", "morphlab.stimulus-set/one", "morphlab.stimulus-set/1.0.1",
                                 "morphlab.responses/1", 1, None])  # fmt: skip
def test_a_format_that_is_no_set_version_is_named(built, tag):
    _with_format(built, tag)
    with pytest.raises(InputError, match=r"manifest\.json, format: expected 'morphlab\.stimulus-set/1', found "):
        mf.read_set(built, verify=False)
    assert mf.is_set(built) == (isinstance(tag, str) and tag.startswith("morphlab.stimulus-set/"))
