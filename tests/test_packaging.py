"""The package as a user gets it: one import name, modules that import alone and without cycles, a lazy and
collision-free public API, a fast `morphlab --help`, and a wheel that works from outside the checkout."""

import ast
import os
import subprocess
import sys
import venv
import zipfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # wheels built and every module imported in its own interpreter (not in the quick lane)

REPO = Path(__file__).resolve().parents[1]
# where each installed package's source lives in the checkout (pyproject.toml's package-dir)
SOURCES = {
    "morphlab": "morphlab",
    "morphlab.stimuli": "stimuli",
    "morphlab.analysis": "analysis",
    "morphlab.experiment": "experiment",
    "morphlab.data": "data",
    "morphlab.protocols": "protocols",
}
NUMERIC = ("numpy", "scipy", "pandas", "matplotlib", "numba", "psychopy", "pyrender", "OpenGL")


def _modules() -> dict[str, Path]:
    """Every module of the package: dotted name -> source file."""
    found = {}
    for package, folder in SOURCES.items():
        for path in sorted((REPO / folder).rglob("*.py")):
            rel = path.relative_to(REPO / folder).with_suffix("")
            parts = [p for p in rel.parts if p != "__init__"]
            if any(p.startswith(".") or p == "__pycache__" for p in rel.parts):
                continue
            found[".".join([package, *parts])] = path
    return found


MODULES = _modules()


def _imports(name: str, path: Path) -> set[str]:
    """Project modules that `name` imports at module level (not inside functions)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in tree.body:
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(
                    package.split(".")[: len(package.split(".")) - node.level + 1] + ([base] if base else [])
                )
            out.add(base)
            out |= {f"{base}.{a.name}" for a in node.names}
    return {m for m in out if m in MODULES and m != name}


def test_every_module_is_found_and_installed():
    # pyproject.toml lists the packages; a package folder missing there would be absent from the wheel
    import tomllib

    listed = set(tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    packages = {n for n, p in MODULES.items() if p.name == "__init__.py"}
    assert packages == listed


def test_no_import_cycles_at_module_level():
    graph = {name: _imports(name, path) for name, path in MODULES.items()}
    state: dict[str, int] = {}

    def visit(node, trail):
        if state.get(node) == 1:
            raise AssertionError("import cycle: " + " -> ".join([*trail[trail.index(node) :], node]))
        if state.get(node) == 2:
            return
        state[node] = 1
        for nxt in sorted(graph[node]):
            visit(nxt, [*trail, node])
        state[node] = 2

    for name in sorted(graph):
        visit(name, [])


def test_errors_and_output_are_leaves():
    # imported by every layer, so they must import nothing of the project but each other
    assert _imports("morphlab.errors", MODULES["morphlab.errors"]) == set()
    assert _imports("morphlab.output", MODULES["morphlab.output"]) <= {"morphlab.errors"}


# the session's window modules need an X display (tested under Xvfb in the session tests)
@pytest.mark.parametrize("name", sorted(n for n in MODULES if not n.startswith("morphlab.experiment")))
def test_module_imports_alone(name):
    out = subprocess.run([sys.executable, "-c", f"import {name}"], capture_output=True, text=True, cwd="/")
    assert out.returncode == 0, out.stderr[-2000:]


def test_help_imports_no_numeric_stack():
    code = (
        "import sys, contextlib, io\nfrom morphlab.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):\n"
        "    main(['--help'])\n"
        f"print(sorted(m for m in {NUMERIC!r} if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd="/")
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_public_api_resolves_lazily_without_collisions():
    code = (
        "import sys\nimport morphlab.stimuli as ms, morphlab.analysis as ma\n"
        f"assert not [m for m in {NUMERIC!r} if m in sys.modules], 'eager import'\n"
        "for mod in (ms, ma):\n"
        "    for name in mod.__all__:\n"
        "        assert getattr(mod, name) is not None, name\n"
        "clash = set(ms.__all__) & set(ma.__all__)\n"
        "assert not clash, clash\n"
        "assert set(ms.__all__) <= set(dir(ms))\n"
        "try:\n    ms.no_such_name\nexcept AttributeError as e:\n    print('ok', e)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd="/")
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.startswith("ok") and "no_such_name" in out.stdout


def test_help_of_the_stimuli_package_shows_the_api():
    out = subprocess.run(
        [sys.executable, "-c", "import morphlab.stimuli as ms; help(ms)"],
        capture_output=True,
        text=True,
        cwd="/",
        env={**os.environ, "PAGER": "cat", "TERM": "dumb"},
    )
    assert out.returncode == 0, out.stderr
    for name in ("build_model", "load_motion", "validate", "Motion", "forward_kinematics"):
        assert name in out.stdout


def test_console_script_is_installed():
    script = Path(sys.executable).with_name("morphlab")
    out = subprocess.run([str(script), "--help"], capture_output=True, text=True, cwd="/")
    assert out.returncode == 0 and "stimuli" in out.stdout and "analyze" in out.stdout


def test_wheel_installs_one_name_and_runs_outside_the_checkout(tmp_path):
    dist = tmp_path / "dist"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(dist), str(REPO)],
        check=True,
        capture_output=True,
    )
    (wheel,) = dist.glob("morphlab-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert {n.split("/")[0] for n in names} == {"morphlab", wheel.name.split("-py3")[0] + ".dist-info"}
    assert "morphlab/protocols/paper_analysis.toml" in names
    assert "morphlab/protocols/segmentation/pinan_nidan_marcin.toml" in names

    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=True)
    py = env_dir / "bin" / "python"
    subprocess.run(
        [str(py), "-m", "pip", "install", "-q", "-c", str(REPO / "constraints.txt"), f"{wheel}[render]"],
        check=True,
        capture_output=True,
    )
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    where = subprocess.run(
        [str(py), "-c", "import morphlab.stimuli as m; print(m.__file__)"],
        capture_output=True,
        text=True,
        cwd=outside,
        env=env,
        check=True,
    ).stdout
    assert str(env_dir) in where and str(REPO) not in where
    script = env_dir / "bin" / "morphlab"
    assert subprocess.run([str(script), "--help"], cwd=outside, env=env, capture_output=True).returncode == 0
    demo = subprocess.run([str(script), "demo", "--out", "demo"], cwd=outside, env=env, capture_output=True, text=True)
    assert demo.returncode == 0, demo.stderr[-3000:]
    assert (outside / "demo" / "analysis" / "report.html").is_file()
