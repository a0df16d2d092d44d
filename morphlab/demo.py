"""`morphlab demo`: the whole chain that exists so far, on the built-in example (procedural walk and limp).

prototypes -> BVH (checked by reading back) -> the five morphing methods at equal weights -> physical and
artifact validation of prototypes and morphs -> the paper's analysis plan on simulated observers, with the
validation metrics as the per-stimulus metrics table -> the locomotion stimulus set (movies, manifest, contact
sheet) from the built-in locomotion protocol. Without morphlab's render extra the demo stops before the movies,
having written the rest, and says which extra renders them (exit code 0).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

from morphlab.analysis.run import analyze
from morphlab.analysis.simulate import simulate_study
from morphlab.extras import MissingExtra, require
from morphlab.output import RunFolder
from morphlab.resources import protocol_file
from morphlab.stimuli.core.motion import Motion, forward_kinematics
from morphlab.stimuli.example import builtin_prototypes, gait_cycles
from morphlab.stimuli.io.bvh import read_bvh, write_bvh
from morphlab.stimuli.morph.methods import METHODS, synthesize
from morphlab.stimuli.morph.model import build_model
from morphlab.stimuli.physics.validate import table_rows, validate

# columns of the printed validation table: metric -> heading
_SHOWN = {
    "zmp_distance_mean": "ZMP out (m)",
    "sliding_speed_mean": "sliding (m/s)",
    "skating_ratio": "skating",
    "collision_share": "collisions",
    "ldlj_mean": "LDLJ",
    "posture_distance_mean": "posture (m)",
}


def _export(motion: Motion, path: Path) -> float:
    """Write BVH, read it back; the largest joint-position difference in metres."""
    write_bvh(motion, path)
    return float(np.max(np.abs(forward_kinematics(read_bvh(path)).positions - forward_kinematics(motion).positions)))


def demo_analysis(out_dir: str | Path, seed: int = 0, power_sims: int = 10_000, metrics: Path | None = None) -> Path:
    """Simulate the paper's observers, run the paper's plan on them, write tables and report.html.

    Returns the report's path. The data, tables and report are labelled simulated; the report includes the
    power of every test from `power_sims` simulated studies. metrics: a per-stimulus metrics table (e.g. from
    `morphlab stimuli validate`) to use instead of the simulated one.
    """
    return analyze(
        protocol_file("paper_analysis.toml"),
        simulate_study(seed),
        Path(out_dir),
        metrics=metrics,
        power_sims=power_sims,
        seed=seed,
    )


def run(args) -> int:
    """The demo into a "demo" run folder (morphlab.output.RunFolder): new, empty or an earlier demo's, whose files
    it replaces; other content needs --force. Exit code 2 (one line on stderr) if the folder cannot be used."""
    folder = RunFolder(args.out, "demo", args.force)
    try:
        code = _chain(folder)
        if code == 0:
            folder.finish()
    finally:
        folder.close()
    return code


def _chain(folder: RunFolder) -> int:
    out = folder.folder
    prototypes = builtin_prototypes()
    walks = [replace(m, name=f"loco_{name}") for name, m in prototypes.items()]  # stimulus ids of the plan
    print("1. built-in prototypes (procedural, made by morphlab):")
    for m in walks:
        speed = np.linalg.norm(m.root_positions[-1, [0, 2]] - m.root_positions[0, [0, 2]]) / m.duration
        print(
            f"   {m.name:12s} {m.n_frames} frames at {m.fps:g} Hz ({m.duration:.2f} s), "
            f"{m.skeleton.n_joints} joints, {speed:.2f} m/s"
        )

    model = build_model(walks, [gait_cycles(m) for m in walks])
    morphs = [synthesize(model, method, [0.5, 0.5], name=f"loco_{method}") for method in METHODS]
    print(
        f"2. equal-weight morphs of walk and limp by the five methods ({model.n_primitives} gait cycles as "
        f"primitives, {model.steps} steps each)"
    )

    print(f"3. BVH files (open in Blender) in {out / 'motions'}:")
    for m in walks + morphs:
        err = _export(m, folder.path(f"motions/{m.name}.bvh"))
        print(f"   {m.name}.bvh  reads back within {err * 1e3:.2g} mm")
        if err > 1e-6:
            print(f"error: {m.name}.bvh does not load back identically")
            return 1

    results = [validate(m, walks) for m in walks + morphs]
    table = pd.DataFrame(table_rows(results)).set_index("stimulus")
    metrics_csv = folder.write_text("validation.csv", table.to_csv())
    print(f"4. physical and artifact validation (all metrics: {metrics_csv}):")
    print(table[list(_SHOWN)].rename(columns=_SHOWN).to_string(float_format=lambda v: f"{v:.3f}"))

    report = demo_analysis(out / "analysis", metrics=metrics_csv)
    folder.adopt("analysis")  # analyze's own run folder inside the demo's: replaced with it next time
    print(
        "5. the paper's analysis plan on SIMULATED observers (8 naive, 11 experts; not real data), "
        f"ratings held against the metrics above: {report}"
    )

    try:
        require("render", "the stimulus set (movies)")
    except MissingExtra as exc:
        print(f"6. not built: {exc}")
        return 0
    from morphlab.stimuli.render.demo_set import build_demo_set  # OpenGL only for this step

    manifest, sheet = build_demo_set(folder)
    print(
        f"6. the locomotion stimulus set ({len(manifest['stimuli'])} movies, small size, manifest.json) in "
        f"{out / 'stimuli'}; contact sheet: {sheet}"
    )
    print(
        f"7. a lab session on it: morphlab session run {protocol_file('session_demo.toml')} --stimuli "
        f"{out / 'stimuli'} --participant P01   (add --simulate for a simulated observer; README)"
    )
    return 0
