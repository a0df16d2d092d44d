"""Installs that say what they lack (issue 20, item 10), and the pyrender version the renderer is written for.

The install without extras is a new virtual environment (no network, no package index): morphlab's wheel, built
from the checkout, installed with --no-deps, and beside it only the distributions of morphlab's base
requirements (pyproject.toml's [project] dependencies and theirs, found in this environment's metadata), linked
from this environment's site-packages through a .pth file; the extras' packages are not there (checked).
"""

from __future__ import annotations

import email.message
import inspect
import os
import subprocess
import sys
import tomllib
from importlib import metadata
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

from morphlab import extras
from morphlab.extras import MissingExtra

pytestmark = pytest.mark.slow  # virtual environments built (not in the quick lane)

REPO = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))["project"]
# import names of packages in each extra that must not import in the install without extras
EXTRA_MODULES = {
    "render": ("pyrender", "OpenGL", "trimesh", "imageio", "imageio_ffmpeg", "tqdm", "distributed", "threadpoolctl"),
    "session": ("psychopy", "psychtoolbox"),
    "web": ("starlette", "uvicorn"),
}
PYRENDER = "0.1.45"
# pyrender 0.1.45's private methods that renderer.py's Renderer overrides, with their signatures there
OVERRIDDEN = {
    "_configure_main_framebuffer": "(self)",
    "_configure_shadow_mapping_viewport": "(self, light, flags)",
    "_delete_main_framebuffer": "(self)",
    "_get_light_cam_matrices": "(self, scene, light_node, flags)",
    "_get_primitive_program": "(self, primitive, flags, program_flags)",
    "_read_main_framebuffer": "(self, scene, flags)",
    "_shadow_mapping_pass": "(self, scene, light_node, flags)",
    "_sorted_mesh_nodes": "(self, scene)",
}


def _names(extra: str) -> list[str]:
    """The distribution names of an extra, as pyproject.toml lists them."""
    return [Requirement(r).name for r in PYPROJECT["optional-dependencies"][extra]]


# -- pyrender: the version whose internals the renderer overrides ------------------------------------------------


def test_pyrender_is_pinned_to_the_version_the_renderer_overrides():
    (pin,) = [r for r in PYPROJECT["optional-dependencies"]["render"] if Requirement(r).name == "pyrender"]
    assert str(Requirement(pin).specifier) == f"=={PYRENDER}"
    assert metadata.version("pyrender") == PYRENDER, "renderer.py overrides pyrender 0.1.45's private methods"


def test_the_private_pyrender_parts_the_renderer_uses_are_there_as_expected():
    import numpy as np

    from morphlab.stimuli.render.platform import load_pyrender
    from morphlab.stimuli.render.renderer import _renderer_class

    pyrender = load_pyrender("egl")
    from pyrender.shader_program import ShaderProgram, ShaderProgramCache

    ours = _renderer_class("egl")
    overridden = {n for n in vars(ours) if n.startswith("_") and not n.startswith("__")}
    assert overridden == set(OVERRIDDEN), "a private override added or removed: update OVERRIDDEN and check it"
    for name, signature in OVERRIDDEN.items():
        assert str(inspect.signature(getattr(pyrender.Renderer, name))) == signature, name
    # what the overrides call and read
    assert str(inspect.signature(pyrender.Renderer._update_context)) == "(self, scene, flags)"
    assert str(inspect.signature(ShaderProgram.set_uniform)) == "(self, name, value, unsigned=False)"
    assert str(inspect.signature(ShaderProgramCache.__init__)) == "(self, shader_dir=None)"
    get = "(self, vertex_shader, fragment_shader, geometry_shader=None, defines=None)"
    assert str(inspect.signature(ShaderProgramCache.get_program)) == get
    base = pyrender.Renderer(4, 4)  # no OpenGL call before the first render
    assert all(hasattr(base, a) for a in ("_main_fb", "_main_fb_ms", "_main_fb_dims", "_program_cache"))
    assert hasattr(pyrender.Primitive(positions=np.zeros((3, 3)), indices=np.array([[0, 1, 2]])), "_buffers")
    assert hasattr(pyrender.Texture(width=4, height=4, source_channels="D"), "_texid")
    assert "_program_id" in ShaderProgram("mesh.vert", "mesh.frag").__dict__


# -- morphlab.extras against pyproject.toml's lists -------------------------------------------------------------


def _morphlab() -> metadata.Distribution:
    """morphlab's distribution as a wheel of this checkout's pyproject.toml describes it."""
    optional = PYPROJECT["optional-dependencies"]
    dist = type("Morphlab", (), {})()
    dist.requires = [*PYPROJECT["dependencies"], *(f'{r}; extra == "{e}"' for e, rs in optional.items() for r in rs)]
    dist.metadata = email.message.Message()
    for extra in optional:
        dist.metadata["Provides-Extra"] = extra
    return dist


@pytest.fixture
def installed(monkeypatch):
    """{distribution: version} that morphlab.extras sees as installed (this environment's, changeable)."""
    versions = {name: metadata.version(name) for e in ("render", "session", "web") for name in _names(e)}
    monkeypatch.setattr(extras.metadata, "distribution", lambda name: _morphlab())

    def version(name):
        if versions.get(name) is None:
            raise metadata.PackageNotFoundError(name)
        return versions[name]

    monkeypatch.setattr(extras.metadata, "version", version)
    return versions


def test_the_extras_of_this_environment_are_complete(installed):
    assert [extras.missing(e) for e in ("render", "session", "web")] == [[], [], []]
    extras.require("render", "building a stimulus set")


def test_a_missing_or_wrong_version_is_named_with_the_extra_and_the_pip_command(installed):
    installed["tqdm"] = None
    installed["pyrender"] = "0.1.46"
    assert extras.missing("render") == ["pyrender 0.1.46, needs ==0.1.45", "tqdm"]
    assert extras.missing("session") == [] and extras.missing("web") == []
    with pytest.raises(MissingExtra) as err:
        extras.require("render", "building a stimulus set")
    assert str(err.value) == (
        "building a stimulus set: needs morphlab's 'render' extra, not installed here (missing: pyrender 0.1.46, "
        "needs ==0.1.45, tqdm); install it with: pip install 'morphlab[render]'"
    )
    with pytest.raises(ValueError, match="no extra 'gpu'"):
        extras.missing("gpu")


# -- an install without extras ------------------------------------------------------------------------------------


def _base_distributions() -> list[metadata.Distribution]:
    """The installed distributions of morphlab's base requirements and of theirs (markers for this Python)."""
    found: dict[str, metadata.Distribution] = {}
    seen: set[tuple[str, str]] = set()  # (distribution, extra) whose requirements are queued
    todo = [(r, "") for r in PYPROJECT["dependencies"]]
    while todo:
        line, extra = todo.pop()
        req = Requirement(line)
        if req.marker is not None and not req.marker.evaluate({"extra": extra}):
            continue
        dist = metadata.distribution(req.name)
        found[dist.metadata["Name"]] = dist
        new = [e for e in ("", *req.extras) if (dist.metadata["Name"], e) not in seen]
        seen |= {(dist.metadata["Name"], e) for e in new}
        todo += [(r, e) for e in new for r in dist.requires or []]
    return list(found.values())


@pytest.fixture(scope="module")
def bare(tmp_path_factory) -> Path:
    """A virtual environment with morphlab and its base requirements only: its bin folder."""
    root = tmp_path_factory.mktemp("bare")
    wheels = root / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "--no-index",
                    "-w", str(wheels), str(REPO)], check=True, capture_output=True)  # fmt: skip
    (wheel,) = wheels.glob("morphlab-*.whl")
    env = root / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(env)], check=True, capture_output=True)
    subprocess.run([sys.executable, "-m", "pip", "--python", str(env / "bin" / "python"), "install", "-q",
                    "--no-deps", "--no-index", str(wheel)], check=True, capture_output=True)  # fmt: skip
    linked = root / "base"
    linked.mkdir()
    for dist in _base_distributions():
        site = Path(dist.locate_file(""))
        for top in {f.parts[0] for f in dist.files or [] if f.parts[0] not in ("..", "__pycache__")}:
            if (site / top).exists() and not (linked / top).exists():
                (linked / top).symlink_to(site / top)
    (site_packages,) = (env / "lib").glob("python3*/site-packages")
    (site_packages / "base_requirements.pth").write_text(f"{linked}\n")
    return env / "bin"


def _run(bare: Path, *argv, cwd: Path) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "DISPLAY")}
    return subprocess.run([str(bare / argv[0]), *map(str, argv[1:])], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=600)  # fmt: skip


def _says(extra: str, purpose: str) -> str:
    """MissingExtra's message in the install without extras: what the base requirements do not bring is missing."""
    base = {canonicalize_name(d.metadata["Name"]) for d in _base_distributions()}
    lacking = [n for n in _names(extra) if canonicalize_name(n) not in base]  # pillow comes with matplotlib
    return (f"{purpose}: needs morphlab's {extra!r} extra, not installed here (missing: {', '.join(lacking)}); "
            f"install it with: pip install 'morphlab[{extra}]'")  # fmt: skip


@pytest.mark.slow
def test_the_install_without_extras_has_the_base_requirements_only(bare, tmp_path):
    probe = ("import importlib.util, json, sys; print(json.dumps([m for m in sys.argv[1:] if "
             "importlib.util.find_spec(m) is not None]))")  # fmt: skip
    wanted = ("numpy", "scipy", "pandas", "numba", "ezc3d", "matplotlib", "pooch", "pydantic", "packaging", "morphlab")
    shut_out = [m for names in EXTRA_MODULES.values() for m in names]
    found = _run(bare, "python", "-c", probe, *wanted, *shut_out, cwd=tmp_path)
    assert found.returncode == 0, found.stderr
    assert found.stdout.strip() == repr(list(wanted)).replace("'", '"')


@pytest.mark.slow
def test_the_demo_without_extras_writes_all_but_the_movies_and_names_the_render_extra(bare, tmp_path):
    from morphlab.output import is_complete

    done = _run(bare, "morphlab", "demo", "--out", tmp_path / "demo", cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "Traceback" not in done.stderr
    last = done.stdout.strip().splitlines()[-1]
    assert last == "6. not built: " + _says("render", "the stimulus set (movies)")
    demo = tmp_path / "demo"
    assert (demo / "validation.csv").is_file() and (demo / "analysis" / "report.html").is_file()
    assert len(list((demo / "motions").glob("*.bvh"))) == 7  # two prototypes, five morphs
    assert not (demo / "stimuli").exists()
    assert is_complete(demo)  # the run folder finished: a rerun replaces it without --force
    again = _run(bare, "morphlab", "demo", "--out", demo, cwd=tmp_path)
    assert again.returncode == 0, again.stderr[-3000:]


@pytest.mark.slow
def test_every_command_that_needs_an_extra_names_it_in_one_line(bare, tmp_path):
    from tests.writers_support import write_inputs

    inputs = write_inputs(tmp_path / "inputs")
    (tmp_path / "set").mkdir()  # a folder for the commands that read a set: the extra is checked first
    session = [inputs / "session.toml", "--stimuli", tmp_path / "set", "--db", tmp_path / "s.db"]
    cases = [
        (["stimuli", "build", inputs / "set.toml", "--out", tmp_path / "built"], "render", "building a stimulus set"),
        (["stimuli", "render", inputs / "walk.bvh", "--out", tmp_path / "walk.mp4"], "render", "rendering a movie"),
        (["stimuli", "preview", tmp_path / "set"], "render", "a contact sheet"),
        (["session", "run", *session, "--participant", "P01", "--simulate"], "session", "a lab session"),
        (["session", "serve", *session], "web", "the browser session"),
    ]
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    for argv, extra, purpose in cases:
        done = _run(bare, "morphlab", *argv, cwd=tmp_path)
        command = " ".join(map(str, argv[:2]))
        assert (done.returncode, done.stdout) == (2, ""), (command, done.stderr[-3000:])
        assert done.stderr.splitlines() == [f"morphlab {command}: {_says(extra, purpose)}"]
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before  # nothing written
    # what needs no extra works there: a morph (numba), for one
    morph = ["stimuli", "morph", "--prototype", inputs / "walk.bvh", "--prototype", inputs / "limp.bvh",
             "--weights", "-0.2,1.2", "--extrapolate", "--out", tmp_path / "morph.bvh"]  # fmt: skip
    done = _run(bare, "morphlab", *morph, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    assert (tmp_path / "morph.bvh").is_file()
