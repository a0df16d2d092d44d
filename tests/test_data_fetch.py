"""`morphlab data list|fetch` and `mocap:` paths: the shipped registry against the project's copy of the data, and
downloads from a local HTTP server on 127.0.0.1 (a thread of this process) of files the tests make, through a test
registry ($MORPHLAB_DATA_REGISTRY): good, cached, corrupted, broken off, refused by the server, unreachable, killed
with SIGKILL; terms refused; hostile destinations. No test reaches the internet."""

from __future__ import annotations

import hashlib
import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
import tomllib
from collections import Counter
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib.resources import files
from pathlib import Path
from urllib.parse import quote, unquote, urlsplit

import pytest

from morphlab.cli import main
from morphlab.data.fetch import LOCK, STAGING, fetch
from morphlab.data.registry import REGISTRY_ENV, cache_dir, load_registry
from morphlab.errors import InputError
from morphlab.output import Lock
from morphlab.resources import resolve_input

REPO = Path(__file__).resolve().parents[1]
SHIPPED = Path(str(files("morphlab.data").joinpath("registry.toml")))
COMMIT = "0123456789abcdef0123456789abcdef01234567"


# -- the local server and test registries ---------------------------------------------------------------------------
class _Handler(BaseHTTPRequestHandler):
    """Serves ``server.routes[path] = (body, mode)``: mode "ok", "truncate" (half the body, then the connection
    closes), "slow" (1 kB every 20 ms) or an HTTP status code; counts requests per path in ``server.hits``."""

    def do_GET(self):  # noqa: N802 (http.server's name)
        srv = self.server
        with srv.lock:
            srv.hits[self.path] += 1
        body, mode = srv.routes.get(self.path, (b"", 404))
        if isinstance(mode, int):
            self.send_error(mode)
            return
        self.send_response(200)
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        try:
            if mode == "ok":
                self.wfile.write(body)
            elif mode == "truncate":
                self.wfile.write(body[: len(body) // 2])
            elif mode == "slow":
                for i in range(0, len(body), 1024):
                    self.wfile.write(body[i : i + 1024])
                    self.wfile.flush()
                    time.sleep(0.02)
        except (BrokenPipeError, ConnectionResetError):
            pass  # the client was killed

    def log_message(self, *args):
        pass


@pytest.fixture
def server():
    srv = ThreadingHTTPServer(("127.0.0.1", 0), _Handler)
    srv.daemon_threads = True
    srv.routes, srv.hits, srv.lock = {}, Counter(), threading.Lock()
    srv.base = f"http://127.0.0.1:{srv.server_address[1]}"
    thread = threading.Thread(target=srv.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
    thread.start()
    yield srv
    srv.shutdown()
    srv.server_close()


def serve(srv, dataset: str, name: str, data: bytes, mode="ok", sha: str | None = None, remote: str | None = None):
    """A registry entry for ``data``, served at a path like a pinned raw URL (quoted: spaces, unicode)."""
    route = f"/owner/repo/{COMMIT}/{quote(remote or name)}"
    srv.routes[route] = (data, mode)
    entry = {"name": name, "size": len(data), "sha256": sha or hashlib.sha256(data).hexdigest()}
    return {**entry, "url": srv.base + route, "route": route}


def write_registry(path: Path, datasets: dict[str, list[dict]], accept_terms: bool = True) -> Path:
    """A registry TOML of the given files (JSON strings are TOML basic strings)."""
    lines = []
    for ds, entries in datasets.items():
        lines += [
            f"[datasets.{ds}]",
            f'title = "test data {ds}"',
            'licence = "test licence"',
            'source = "a local test server"',
            f'terms = "TERMS OF {ds}: for tests only."',
            f"accept_terms = {str(accept_terms).lower()}",
        ]
        for e in entries:
            lines.append(f"[[datasets.{ds}.files]]")
            lines += [f"{k} = {json.dumps(v)}" for k, v in e.items() if k != "route"]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


@pytest.fixture
def env(tmp_path, monkeypatch):
    """A user data folder of the test's own (the default download folder), no MORPHLAB_MOCAP_DIR, no proxy; the
    current folder is the test's too."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg"))
    monkeypatch.delenv("MORPHLAB_MOCAP_DIR", raising=False)
    monkeypatch.setenv("NO_PROXY", "127.0.0.1")
    monkeypatch.setenv("no_proxy", "127.0.0.1")
    return monkeypatch


@pytest.fixture
def walks(tmp_path, server, env):
    """A registry of two datasets served by ``server``: "walks" (two files, one with a space and unicode in its
    URL) and "kata" (one file)."""
    data = {"walk a.bvh": os.urandom(5000), "walk_b.bvh": os.urandom(3000), "kata.bvh": os.urandom(2000)}
    reg = {
        "walks": [
            serve(server, "walks", "walk_a.bvh", data["walk a.bvh"], remote="data/walk a ü.bvh"),
            serve(server, "walks", "walk_b.bvh", data["walk_b.bvh"]),
        ],
        "kata": [serve(server, "kata", "kata.bvh", data["kata.bvh"])],
    }
    env.setenv(REGISTRY_ENV, str(write_registry(tmp_path / "registry.toml", reg)))
    return {"data": data, "reg": reg}


def run(argv, capsys):
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def leftovers(folder: Path) -> list[str]:
    """Everything under ``folder`` (names relative to it)."""
    return sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*")) if folder.exists() else []


def sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


# -- the shipped registry --------------------------------------------------------------------------------------------
def test_shipped_registry_has_the_checksums_and_sizes_of_the_projects_copy(mocap_dir):
    registry = load_registry(SHIPPED)
    listed = {(ds.name, f.name): f for ds in registry.values() for f in ds.files}
    on_disk = {p.relative_to(mocap_dir).parts: p for p in mocap_dir.rglob("*") if p.is_file() and p.parent != mocap_dir}
    assert set(listed) == set(on_disk)
    sums = {}
    for line in (mocap_dir / "SHA256SUMS").read_text().splitlines():
        digest, name = line.split(maxsplit=1)
        sums[tuple(Path(name).parts[-2:])] = digest
    assert set(sums) == set(listed)
    for key, entry in listed.items():
        assert entry.sha256 == sha(on_disk[key]) == sums[key], key
        assert entry.size == on_disk[key].stat().st_size, key


def test_shipped_registry_urls_are_raw_files_at_pinned_commits_and_terms_need_acceptance():
    registry = load_registry(SHIPPED)
    assert list(registry) == ["cmu_asfamc", "bandai_namco", "hachaj_kata_pairs", "c3d_org_samples"]
    for ds in registry.values():
        assert ds.accept_terms and ds.terms and ds.licence  # non-commercial or unclear: all four
        for f in ds.files:
            url = urlsplit(f.url)
            assert url.scheme == "https" and url.netloc == "raw.githubusercontent.com" and not url.query, f.url
            owner, repo, commit, *path = url.path.lstrip("/").split("/")
            assert re.fullmatch(r"[0-9a-f]{40}", commit) and path, f.url
            assert quote(unquote(url.path)) == url.path, f.url  # quoted exactly once
    readme = registry["c3d_org_samples"].file("sample03_readme.txt")
    assert readme.url.endswith("/tests/c3d_org_samples/sample_03/-%20readme.txt")


def test_every_mocap_path_of_the_shipped_protocols_is_a_registry_file():
    registry = load_registry(SHIPPED)
    found = set()
    for path in (REPO / "protocols").rglob("*.toml"):
        found |= set(re.findall(r'"mocap:([^"]+)"', path.read_text(encoding="utf-8")))
    assert found, "the protocols name no mocap: paths any more"
    for rest in found:
        dataset, name = rest.split("/", 1)
        assert registry[dataset].file(name) is not None, rest


# -- fetch -----------------------------------------------------------------------------------------------------------
def test_fetch_downloads_verified_files_shows_terms_and_a_second_fetch_downloads_nothing(walks, server, capsys):
    code, out, err = run(["data", "fetch", "walks", "kata", "--accept-terms"], capsys)
    assert code == 0, err
    folder = cache_dir()
    assert folder == Path(os.environ["XDG_DATA_HOME"]) / "morphlab" / "mocap"
    for (ds, name), data in zip(
        [("walks", "walk_a.bvh"), ("walks", "walk_b.bvh"), ("kata", "kata.bvh")], walks["data"].values(), strict=True
    ):
        assert (folder / ds / name).read_bytes() == data
        assert sha(folder / ds / name) == hashlib.sha256(data).hexdigest()
        assert (folder / ds / name).stat().st_mode & 0o777 == 0o644  # readable by all, like atomic_open's files
    assert leftovers(folder) == ["kata", "kata/kata.bvh", "walks", "walks/walk_a.bvh", "walks/walk_b.bvh"]
    assert out.index("TERMS OF walks") < out.index("walks/walk_a.bvh") and "TERMS OF kata" in out
    assert "3 files downloaded" in out
    hits = dict(server.hits)
    assert sorted(hits.values()) == [1, 1, 1]

    code, out, err = run(["data", "fetch", "kata", "walks", "--accept-terms"], capsys)
    assert code == 0 and server.hits == hits  # cached: nothing asked of the server
    assert "0 files downloaded" in out and "3 already there and verified" in out


def test_data_list_shows_each_file_size_licence_and_whether_it_is_there(walks, capsys):
    def states():
        code, out, _ = run(["data", "list"], capsys)
        assert code == 0
        assert "walks: test data walks" in out and "licence: test licence; fetch needs --accept-terms" in out
        assert f"folder: {cache_dir()}" in out
        return {m[0]: (m[1], m[2]) for m in re.findall(r"^ {4}(\S+)\s+(\d+(?:\.\d)? k?B)\s+(\w+)$", out, re.M)}

    assert states() == {"walk_a.bvh": ("5.0 kB", "missing"), "walk_b.bvh": ("3.0 kB", "missing"),
                        "kata.bvh": ("2.0 kB", "missing")}  # fmt: skip
    assert run(["data", "fetch", "walks", "--accept-terms"], capsys)[0] == 0
    assert {k: v[1] for k, v in states().items()} == {"walk_a.bvh": "cached", "walk_b.bvh": "cached",
                                                       "kata.bvh": "missing"}  # fmt: skip
    (cache_dir() / "walks" / "walk_b.bvh").write_bytes(b"edited")
    assert states()["walk_b.bvh"][1] == "changed"
    code, out, _ = run(["data", "list", "--dest", cache_dir() / "nowhere"], capsys)
    assert code == 0 and out.count("missing") == 3


def test_a_checksum_that_differs_is_refused_and_nothing_is_left(tmp_path, server, env, capsys):
    entry = serve(server, "walks", "walk.bvh", b"changed upstream", sha=hashlib.sha256(b"the original").hexdigest())
    env.setenv(REGISTRY_ENV, str(write_registry(tmp_path / "r.toml", {"walks": [entry]})))
    dest = tmp_path / "new" / "dest"
    code, _, err = run(["data", "fetch", "walks", "--accept-terms", "--dest", dest], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert entry["url"] in err and "SHA-256" in err and hashlib.sha256(b"changed upstream").hexdigest() in err
    assert not (tmp_path / "new").exists()  # the folders it made, removed again: nothing left behind


def test_a_transfer_that_breaks_off_leaves_nothing_and_a_rerun_resumes_with_the_missing_file(
    tmp_path, server, env, capsys
):
    good = serve(server, "walks", "a.bvh", os.urandom(4000))
    broken = serve(server, "walks", "b.bvh", os.urandom(20000), mode="truncate")
    env.setenv(REGISTRY_ENV, str(write_registry(tmp_path / "r.toml", {"walks": [good, broken]})))
    dest = tmp_path / "dest"
    dest.mkdir()
    code, _, err = run(["data", "fetch", "walks", "--accept-terms", "--dest", dest], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert broken["url"] in err and "broke off" in err
    assert leftovers(dest) == ["walks", "walks/a.bvh"]  # the verified file is kept; no part of the broken one

    server.routes[broken["route"]] = (server.routes[broken["route"]][0], "ok")
    code, out, err = run(["data", "fetch", "walks", "--accept-terms", "--dest", dest], capsys)
    assert code == 0, err
    assert server.hits[good["route"]] == 1 and server.hits[broken["route"]] == 2  # only the missing file again
    assert sha(dest / "walks" / "b.bvh") == broken["sha256"] and "1 already there" in out


@pytest.mark.parametrize("status", [404, 500])
def test_a_server_error_is_one_line_naming_the_url(tmp_path, server, env, capsys, status):
    entry = serve(server, "walks", "a.bvh", b"x", mode=status)
    env.setenv(REGISTRY_ENV, str(write_registry(tmp_path / "r.toml", {"walks": [entry]})))
    code, _, err = run(["data", "fetch", "walks", "--accept-terms", "--dest", tmp_path / "d"], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert entry["url"] in err and f"HTTP {status}" in err and "Traceback" not in err
    assert not (tmp_path / "d").exists()


def test_an_unreachable_server_is_one_line_naming_the_url(tmp_path, env, capsys):
    with socket.socket() as s:  # a port that nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    url = f"http://127.0.0.1:{port}/owner/repo/{COMMIT}/a.bvh"
    entry = {"name": "a.bvh", "size": 1, "sha256": "0" * 64, "url": url}
    env.setenv(REGISTRY_ENV, str(write_registry(tmp_path / "r.toml", {"walks": [entry]})))
    dest = tmp_path / "d"
    dest.mkdir()
    code, _, err = run(["data", "fetch", "walks", "--accept-terms", "--dest", dest], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert url in err and "cannot connect (offline" in err
    assert leftovers(dest) == []


def test_terms_are_shown_and_a_download_without_accept_terms_is_refused(tmp_path, walks, server, env, capsys):
    code, out, err = run(["data", "fetch", "walks", "--dest", tmp_path / "d"], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1 and "--accept-terms" in err and "walks" in err
    assert "TERMS OF walks: for tests only." in out
    assert not server.hits and not (tmp_path / "d").exists()

    free = serve(server, "open", "a.bvh", b"free data")  # a dataset whose terms need no acceptance
    env.setenv(REGISTRY_ENV, str(write_registry(tmp_path / "free.toml", {"open": [free]}, accept_terms=False)))
    code, out, err = run(["data", "fetch", "open", "--dest", tmp_path / "d"], capsys)
    assert code == 0 and "TERMS OF open" in out and (tmp_path / "d" / "open" / "a.bvh").read_bytes() == b"free data"


@pytest.mark.parametrize("name", ["nope", "../walks", "walks/x", "", "'; DROP TABLE x; --"])
def test_an_unknown_dataset_is_one_line_naming_the_known_ones(walks, server, capsys, name):
    code, _, err = run(["data", "fetch", name, "--accept-terms"], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1 and "walks, kata" in err
    assert not server.hits and not cache_dir().exists()


@pytest.mark.parametrize("folder", ["with space", "ünïcødé ☃", "%41 '; DROP", "~tilde", "a/b/c"])
def test_odd_destination_names_are_plain_folders(tmp_path, walks, env, capsys, folder):
    dest = tmp_path / folder  # given relative to the current folder: "~tilde" stays a folder of that name
    code, _, err = run(["data", "fetch", "kata", "--accept-terms", "--dest", folder], capsys)
    assert code == 0, err
    assert (dest / "kata" / "kata.bvh").read_bytes() == walks["data"]["kata.bvh"]
    assert leftovers(dest) == ["kata", "kata/kata.bvh"]


def test_hostile_destinations_are_refused_and_left_as_they_were(tmp_path, walks, server, capsys):
    a_file = tmp_path / "a file"
    a_file.write_bytes(b"mine")
    blocked = tmp_path / "blocked"
    blocked.mkdir()
    (blocked / "kata").write_bytes(b"mine too")  # a file where the dataset's folder should be
    read_only = tmp_path / "read-only"
    read_only.mkdir()
    read_only.chmod(0o555)
    try:
        for dest, expected in [
            (a_file, "expected a folder, found the file"),
            (a_file / "sub", "expected a folder, found the file"),
            (blocked, "expected a folder for kata, found the file"),
            (read_only, "read-only"),
            (read_only / "new", "read-only"),
            ("", "expected a folder, found an empty path"),
        ]:
            code, _, err = run(["data", "fetch", "kata", "--accept-terms", "--dest", dest], capsys)
            assert code == 2 and len(err.strip().splitlines()) == 1 and expected in err, (dest, err)
        assert a_file.read_bytes() == b"mine" and leftovers(blocked) == ["kata"]
        assert (blocked / "kata").read_bytes() == b"mine too" and leftovers(read_only) == []
        assert not server.hits
    finally:
        read_only.chmod(0o755)


def test_a_file_of_a_datasets_name_that_is_another_is_refused_and_kept(tmp_path, walks, server, capsys):
    dest = tmp_path / "d"
    (dest / "kata").mkdir(parents=True)
    (dest / "kata" / "kata.bvh").write_bytes(b"my edited kata")
    code, _, err = run(["data", "fetch", "kata", "--accept-terms", "--dest", dest], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert str(dest / "kata" / "kata.bvh") in err and "move it away" in err
    assert (dest / "kata" / "kata.bvh").read_bytes() == b"my edited kata" and not server.hits


def test_a_second_fetch_into_a_folder_being_written_is_refused(tmp_path, walks, server, capsys):
    dest = tmp_path / "d"
    dest.mkdir()
    with Lock(dest / LOCK) as held:
        assert held.acquire()  # as a fetch in another process holds it
        code, _, err = run(["data", "fetch", "kata", "--accept-terms", "--dest", dest], capsys)
    assert code == 2 and "another morphlab data fetch is writing" in err and not server.hits
    assert run(["data", "fetch", "kata", "--accept-terms", "--dest", dest], capsys)[0] == 0


@pytest.mark.parametrize(
    ("field", "value", "expected"),
    [
        ("name", "../../etc/evil", "datasets.walks.files[0].name"),
        ("name", ".hidden", "datasets.walks.files[0].name"),
        ("sha256", "abc", "datasets.walks.files[0].sha256"),
        ("url", "file:///etc/passwd", "datasets.walks.files[0].url"),
        ("size", -1, "datasets.walks.files[0].size"),
    ],
)
def test_a_bad_registry_is_one_line_naming_the_field(tmp_path, server, env, capsys, field, value, expected):
    entry = {**serve(server, "walks", "a.bvh", b"x"), field: value}
    env.setenv(REGISTRY_ENV, str(write_registry(tmp_path / "r.toml", {"walks": [entry]})))
    for argv in (["data", "fetch", "walks", "--accept-terms", "--dest", tmp_path / "d"], ["data", "list"]):
        code, _, err = run(argv, capsys)
        assert code == 2 and len(err.strip().splitlines()) == 1 and expected in err
    assert not server.hits and not (tmp_path / "d").exists() and not (tmp_path / "etc").exists()


def test_the_python_api_returns_the_folder_and_reports_through_say(tmp_path, walks):
    said = []
    assert fetch(["kata"], tmp_path / "d", accept_terms=True, say=said.append) == tmp_path / "d"
    assert any("TERMS OF kata" in line for line in said) and "1 file downloaded" in said[-1]
    with pytest.raises(InputError, match="--accept-terms"):
        fetch(["walks"], tmp_path / "d", say=said.append)


# -- mocap: paths ----------------------------------------------------------------------------------------------------
def test_mocap_paths_look_in_the_env_folder_then_in_the_download_folder_then_name_the_fetch_command(
    tmp_path, walks, env, capsys
):
    assert run(["data", "fetch", "walks", "--accept-terms"], capsys)[0] == 0  # into the download folder
    cached = cache_dir() / "walks"
    lab = tmp_path / "lab"
    (lab / "walks").mkdir(parents=True)
    (lab / "walks" / "walk_a.bvh").write_bytes(b"the lab's own copy")

    env.setenv("MORPHLAB_MOCAP_DIR", str(lab))
    assert resolve_input("mocap:walks/walk_a.bvh") == lab / "walks" / "walk_a.bvh"  # the env folder first
    assert resolve_input("mocap:walks/walk_b.bvh") == cached / "walk_b.bvh"  # then the download folder
    with pytest.raises(InputError) as info:
        resolve_input("mocap:kata/kata.bvh", source="protocol.toml")
    text = str(info.value)
    assert text.startswith("protocol.toml, mocap:kata/kata.bvh: not found in") and str(lab) in text
    assert "`morphlab data fetch kata --accept-terms`" in text and str(cache_dir()) in text

    env.delenv("MORPHLAB_MOCAP_DIR")
    assert resolve_input("mocap:walks/walk_a.bvh") == cached / "walk_a.bvh"
    for rest, expected in [
        ("walks/nope.bvh", "the dataset walks has no file 'nope.bvh' (its files: walk_a.bvh, walk_b.bvh)"),
        ("elsewhere/x.bvh", "'elsewhere' is no dataset of 'morphlab data list' (walks, kata)"),
        ("kata", "morphlab data fetch kata --accept-terms"),
    ]:
        with pytest.raises(InputError, match=re.escape(expected)):
            resolve_input(f"mocap:{rest}")
    with pytest.raises(InputError, match="expected a file inside the motion-capture folder"):
        resolve_input("mocap:../walks/walk_a.bvh")


def test_a_command_given_a_missing_mocap_file_says_how_to_fetch_it(tmp_path, walks, capsys):
    code, _, err = run(["stimuli", "validate", "mocap:kata/kata.bvh", "--out", tmp_path / "v"], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "morphlab data fetch kata --accept-terms" in err and not (tmp_path / "v").exists()


# -- SIGKILL ---------------------------------------------------------------------------------------------------------
def test_sigkill_mid_download_leaves_nothing_under_the_final_name_and_a_rerun_completes(tmp_path, server, env):
    data = os.urandom(300_000)  # 1 kB every 20 ms: about 6 s
    entry = serve(server, "big", "big.bvh", data, mode="slow")
    env.setenv(REGISTRY_ENV, str(write_registry(tmp_path / "r.toml", {"big": [entry]})))
    dest = tmp_path / "d"
    final = dest / "big" / "big.bvh"
    cmd = [sys.executable, "-m", "morphlab.cli", "data", "fetch", "big", "--accept-terms", "--dest", str(dest)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 30
        partial = []
        while not partial and time.monotonic() < deadline:  # pooch streams into its temporary file
            partial = [p for p in (dest / STAGING).rglob("*") if p.is_file() and p.stat().st_size > 10_000]
            time.sleep(0.05)
        assert partial, "the download never started"
        assert not final.exists() and proc.poll() is None
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    assert not final.exists() and not (dest / "big").exists()

    server.routes[entry["route"]] = (data, "ok")
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert final.read_bytes() == data and leftovers(dest) == ["big", "big/big.bvh"]  # the killed one's temp: gone


def test_data_help_says_what_and_shows_an_example(capsys):
    for argv in (["data"], ["data", "list"], ["data", "fetch"]):
        with pytest.raises(SystemExit) as exit_:
            main([*argv, "--help"])
        assert exit_.value.code == 0 and "example: morphlab data" in capsys.readouterr().out
    assert tomllib.loads(SHIPPED.read_text(encoding="utf-8"))["datasets"]  # shipped as package data
