"""Study reproduction: physical validation of kata morphs (Mezger, Ilg & Giese 2005, section 4.3, Fig. 5).

The real kata pair (Pinan Nidan = Heian Shodan, performers "marcin" and "danuta", ../shared/mocap/
hachaj_kata_pairs) is morphed with the five methods along a ramp from prototype 0 to prototype 1 over the
kata's primitives (protocols/segmentation/pinan_nidan_marcin.toml, transferred to danuta by segment_like).
For prototypes and morphs it prints the ZMP's distance from the support polygon (the paper: morphs stay
within the prototypes' range) and the foot-sliding metrics per method (the paper's observers saw more
sliding for PCA and for constant weights with time warping), writes the table (CSV) and the figure.

Which performer is the more skilled is not stated by the data's source, so the ramp runs from marcin
(the segmentation template, prototype 0) to danuta (prototype 1); the labels "beginner"/"master" of the
paper are not assigned.

The motion capture of the kata is noisy (the prototypes themselves "slide" in a quarter of their frames), so
the same ramp is also run on a control pair whose feet are planted exactly: the built-in walk -> limp over
8 gait cycles. There, any sliding is the method's.

    .venv/bin/python benchmarks/study_kata_physics.py --out kata_physics
"""

from __future__ import annotations

import argparse
import os
import time
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from morphlab.stimuli.core.motion import forward_kinematics
from morphlab.stimuli.example import builtin_prototypes, gait_cycles
from morphlab.stimuli.io.load import load_motion
from morphlab.stimuli.morph.methods import METHODS, synthesize, synthesize_trajectory
from morphlab.stimuli.morph.model import build_model
from morphlab.stimuli.morph.schedule import ramp
from morphlab.stimuli.morph.segmentation import Segmentation, key_events, limb_signals, segment_like
from morphlab.stimuli.morph.segmentation_file import read_segmentation
from morphlab.stimuli.physics.validate import table_rows, validate
from morphlab.stimuli.physics.validate_io import zmp_figure

REPO = Path(__file__).resolve().parents[1]
PAIR = ("hachaj_kata_pairs/pinian_nidan.bvh", "hachaj_kata_pairs/2-pinian_nidan.bvh")
SEGMENTATION = REPO / "protocols" / "segmentation" / "pinan_nidan_marcin.toml"
CONTROL_CYCLES = 8
COLUMNS = [
    "kind",
    "stimulus",
    "zmp_distance_mean",
    "zmp_distance_p95",
    "zmp_distance_ma_max",
    "zmp_outside_share",
    "sliding_speed_mean",
    "sliding_distance",
    "skating_ratio",
    "collision_share",
    "joint_limit_share",
    "ground_penetration_max",
    "ldlj_mean",
    "posture_distance_mean",
]


TWINS = (("hstmm-constant", "hstmm-constant-notw"), ("hstmm-continuous", "hstmm-continuous-notw"))


def study(protos, segmentation) -> tuple[pd.DataFrame, list, list]:
    """Ramp morphs of the five methods; (table of prototypes and morphs, prototype results, morph results)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # misalignment is reported by misalignment_report
        model = build_model(protos, segmentation)
    morphs = [synthesize(model, method, ramp([1.0, 0.0], [0.0, 1.0]), name=method) for method in METHODS]
    proto_res = [validate(p, prototypes=protos) for p in protos]
    morph_res = [validate(m, prototypes=protos) for m in morphs]
    table = pd.DataFrame(table_rows(proto_res + morph_res))
    table.insert(0, "kind", ["prototype"] * len(proto_res) + ["morph"] * len(morph_res))
    return table[COLUMNS], proto_res, morph_res


def report(title: str, table: pd.DataFrame) -> None:
    with pd.option_context("display.width", 200, "display.max_columns", 30, "display.float_format", "{:.3f}".format):
        print(f"\n{title}; units: m, m/s, shares, LDLJ dimensionless")
        print(table.to_string(index=False))
    lo, hi = table.loc[table.kind == "prototype", "zmp_distance_mean"].agg(["min", "max"])
    for _, row in table[table.kind == "morph"].iterrows():
        where = "within" if lo <= row.zmp_distance_mean <= hi else ("below" if row.zmp_distance_mean < lo else "above")
        print(
            f"{row.stimulus:24s} mean ZMP distance {row.zmp_distance_mean:.3f} m: {where} the prototypes' "
            f"range [{lo:.3f}, {hi:.3f}]; skating ratio {row.skating_ratio:.3f}, sliding {row.sliding_distance:.2f} m"
        )


def alpha(model, method: str, **options) -> np.ndarray:
    """(n,) each primitive's mean joint-angle posture projected onto the prototypes' difference (0 = first)."""
    x, _, bounds = synthesize_trajectory(model, method, ramp([1.0, 0.0], [0.0, 1.0]), **options)
    rot = model.layouts[0].rotations
    means = [
        np.stack([t[s.boundaries[i] : s.boundaries[i + 1] + 1, rot].mean(0) for i in range(model.n_primitives)])
        for t, s in zip(model.trajectories, model.segmentations, strict=True)
    ]
    frames = np.rint(bounds * model.fps).astype(int)
    out = []
    for i in range(model.n_primitives):
        d = means[1][i] - means[0][i]
        out.append((x[frames[i] : frames[i + 1] + 1, rot].mean(0) - means[0][i]) @ d / (d @ d))
    return np.array(out)


def style_report(model) -> None:
    print("\nstyle along the kata ramp (alpha: 0 = prototype 0, 1 = prototype 1; goal first <= 0.1, last >= 0.9)")
    for method in METHODS:
        a = alpha(model, method)
        print(f"  {method:24s} first {a[0]:.3f} last {a[-1]:.3f} monotone {bool(np.all(np.diff(a) > -0.05))}")
    lit = alpha(model, "hstmm-continuous", integrate="paper-literal")
    print(f"  {'hstmm-continuous, paper-literal':24s} first {lit[0]:.3f} last {lit[-1]:.3f} (eq. 8 for every column)")


def misalignment_report(model, label: str) -> None:
    c = model.correspondences
    share = c.misalignment[np.isfinite(c.misalignment)]
    frames = c.misalignment_frames[np.isfinite(c.misalignment_frames)]
    print(
        f"  {label}: matched contact events after warping, median {np.median(share):.1%} of a primitive "
        f"({np.median(frames):.1f} frames), largest {share.max():.1%} ({frames.max():.1f} frames)"
    )


def sliding_rows(protos, segs, schedules, cleanup=False, **options) -> pd.DataFrame:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = build_model(protos, segs, **options)
        _ = model.correspondences
    rows = []
    for label, schedule in schedules.items():
        for method in METHODS:
            m = validate(synthesize(model, method, schedule, cleanup=cleanup)).metrics
            rows.append(
                dict(
                    weights=label,
                    method=method,
                    sliding=m["sliding_speed_mean"],
                    skating=m["skating_ratio"],
                    joint_limits=m["joint_limit_share"],
                )
            )
    return pd.DataFrame(rows), model


def twins_report(title: str, table: pd.DataFrame, floor: pd.DataFrame | None = None) -> None:
    print(f"\n{title}: sliding speed (m/s) / skating ratio; warped vs unwarped twin")
    if floor is not None:
        print(
            "  prototypes (noise floor): "
            + ", ".join(f"{r.stimulus} {r.sliding:.4f} / {r.skating:.3f}" for r in floor.itertuples())
        )
    for label, part in table.groupby("weights", sort=False):
        got = {r.method: (r.sliding, r.skating) for r in part.itertuples()}
        cells = "  ".join(f"{m} {v[0]:.4f}/{v[1]:.3f}" for m, v in got.items())
        print(f"  {label}: {cells}")
        for warped, plain in TWINS:
            less = got[warped][0] < got[plain][0], got[warped][1] <= got[plain][1]
            print(f"    {warped} vs {plain}: slides less {less[0]}, skates less or equal {less[1]}")
        hstmm = {m: v for m, v in got.items() if m.startswith("hstmm")}
        least = got["hstmm-continuous"][0] <= min(v[0] for v in hstmm.values()) + 1e-4  # equal weights: one morph
        print(f"    continuous least of HSTMM (to 0.1 mm/s): {least}")


def literal_eq5_report(model, schedule) -> None:
    """hstmm-constant(-notw) with eq. 5 for every column (integrate=(), the paper's form) on the ramp."""
    cells = []
    for method in TWINS[0]:
        m = validate(synthesize(model, method, schedule, integrate=())).metrics
        cells.append(f"{method} {m['sliding_speed_mean']:.4f}/{m['skating_ratio']:.3f}")
    print(f"  ramp, eq. 5 for every column (integrate=(), paper-literal): {'  '.join(cells)}")


def primitive_5_report(kata_model) -> None:
    """Kata primitive 5: the performers' own contact events, and max_slope=20 that can align them."""
    c = kata_model.correspondences
    share = np.nan_to_num(c.misalignment, nan=0.0)
    p, i = np.unravel_index(np.argmax(share), share.shape)
    groups = kata_model._event_groups(i)
    print(
        f"  kata primitive {i + 1}: prototype {p} {share[p, i]:.1%} ({c.misalignment_frames[p, i]:.1f} frames); the "
        f"events matched in both performers lie at samples {np.round(groups[0][:, 0], 1).tolist()} (prototype 0) "
        f"and {np.round(groups[1][:, 0], 1).tolist()} (prototype 1) of 200: a real difference of the performers"
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        steep = build_model(kata_model.prototypes, kata_model.segmentations, max_slope=20.0)
        worst = np.nanmax(steep.correspondences.misalignment)
    print(f"  with max_slope=20 every primitive's matched events align to {worst:.1%} (largest)")


def heel_strike_cycles(motion, foot: str, base: str) -> Segmentation:
    """Gait cycles between the left heel strikes (forward maxima of the foot relative to the pelvis)."""
    ev = key_events(limb_signals(motion, [foot], base), motion.fps)
    return Segmentation(ev.frames[(ev.signals == 2) & (ev.kinds == 1)], ())


def unit_weight_error(model) -> float:
    worst = 0.0
    for method in METHODS:
        for p, (proto, seg) in enumerate(zip(model.prototypes, model.segmentations, strict=True)):
            out = synthesize(model, method, np.eye(model.n_prototypes)[p], pca_components=len(model.posture_pca[1]))
            span = forward_kinematics(proto).positions[seg.boundaries[0] : seg.boundaries[-1] + 1]
            worst = max(worst, float(np.abs(forward_kinematics(out).positions - span).max()))
    return worst


def kata_timing(protos, template) -> float:
    """Best of 3 warm runs: segmentation, model, correspondences and the five ramp morphs, s."""
    best = np.inf
    for _ in range(4):
        t = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            model = build_model(protos, [template, segment_like(protos[0], template, protos[1])])
            for method in METHODS:
                synthesize(model, method, ramp([1.0, 0.0], [0.0, 1.0]))
        best = min(best, time.perf_counter() - t)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--mocap",
        default=os.environ.get("MORPHLAB_MOCAP_DIR", REPO.parent / "shared" / "mocap"),
        help="motion-capture folder (default ../shared/mocap or MORPHLAB_MOCAP_DIR)",
    )
    ap.add_argument("--out", default="kata_physics", help="output folder for the tables and figure")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    protos = [load_motion(Path(args.mocap) / p) for p in PAIR]
    seg = read_segmentation(SEGMENTATION)
    seg.check_motion(protos[0])
    table, proto_res, morph_res = study(protos, seg.segmentation)
    table.to_csv(out / "kata_physics.csv", index=False)
    report(
        f"kata pair: {protos[0].name} (prototype 0) -> {protos[1].name} (prototype 1), ramp over "
        f"{seg.segmentation.n_primitives} primitives",
        table,
    )
    fig = zmp_figure(
        {"(a) prototypes": proto_res, "(b) morphs (prototype 0 -> 1)": morph_res},
        title="Kata Pinan Nidan: distance of ZMP from support polygon (0.5 s moving averages)",
    )
    fig.savefig(out / "fig5_kata_zmp.png", dpi=120)

    walks = builtin_prototypes(cycles=CONTROL_CYCLES)
    walks = [walks["walk"], walks["limp"]]
    control, _, _ = study(walks, [gait_cycles(m, CONTROL_CYCLES) for m in walks])
    control.to_csv(out / "walk_control_physics.csv", index=False)
    report(f"control: built-in walk -> limp (feet planted exactly), ramp over {CONTROL_CYCLES} gait cycles", control)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        kata_model = build_model(protos, [seg.segmentation, segment_like(protos[0], seg.segmentation, protos[1])])
        _ = kata_model.correspondences
    style_report(kata_model)
    print("\nfoot-contact event misalignment (the warning threshold is 10 %)")
    misalignment_report(kata_model, "kata")
    primitive_5_report(kata_model)
    schedules = {"equal": [0.5, 0.5], "ramp": ramp([1.0, 0.0], [0.0, 1.0])}
    walk_segs = [gait_cycles(m, CONTROL_CYCLES) for m in walks]
    twins, walk_model = sliding_rows(walks, walk_segs, schedules)
    misalignment_report(walk_model, "walk -> limp")
    pure, pure_model = sliding_rows(walks, walk_segs, schedules, contact_weight=0.0, contact_events=False)
    misalignment_report(pure_model, "walk -> limp, pure eq. 2")
    twins_report("control walk -> limp", twins)
    literal_eq5_report(walk_model, schedules["ramp"])
    twins_report("control walk -> limp, pure eq. 2 (contact_weight=0, contact_events=False)", pure)
    clean, _ = sliding_rows(walks, walk_segs, {"ramp": schedules["ramp"]}, cleanup=True)
    print("\nwith cleanup=True on the control ramp (goal: skating ratio <= 0.01, joints within limits)")
    from morphlab.stimuli.morph.cleanup import foot_skate_cleanup

    for r in clean.itertuples():
        raw = synthesize(walk_model, r.method, schedules["ramp"])
        _, with_root = foot_skate_cleanup(raw)
        _, legs_only = foot_skate_cleanup(raw, root=False)
        print(
            f"  {r.method:24s} sliding {r.sliding:.4f} m/s, skating ratio {r.skating:.3f}, "
            f"joint-limit share {r.joint_limits:.3f}; root moved up to {with_root.root_shift * 100:.1f} cm, "
            f"foot-frames out of reach {with_root.unreached} (legs only: {legs_only.unreached})"
        )
    twins.to_csv(out / "walk_twins.csv", index=False)
    bandai = Path(args.mocap) / "bandai_namco"
    normal = load_motion(bandai / "dataset-1_walk_normal_001.bvh")
    for style in ("old", "tired"):
        other = load_motion(bandai / f"dataset-1_walk_{style}_001.bvh")
        pair = [normal, other]
        segs = [heel_strike_cycles(m, "Foot_L", "Hips") for m in pair]
        n = min(s.n_primitives for s in segs)
        segs = [Segmentation(s.boundaries[: n + 1], ()) for s in segs]
        table, model = sliding_rows(pair, segs, schedules)
        floor = pd.DataFrame(
            [
                dict(stimulus=m.name, sliding=v["sliding_speed_mean"], skating=v["skating_ratio"])
                for m in pair
                for v in [validate(m).metrics]
            ]
        )
        twins_report(f"Bandai normal -> {style} ({n} gait cycles)", table, floor)
        misalignment_report(model, f"Bandai normal -> {style}")
    print(
        f"\nunit weights reproduce every prototype to {unit_weight_error(walk_model) * 1000:.2g} mm (walk/limp), "
        f"{unit_weight_error(kata_model) * 1000:.2g} mm (kata)"
    )
    print(
        "five-method kata morph (segmentation, model, correspondences, five ramps): "
        f"{kata_timing(protos, seg.segmentation):.2f} s (best of 4, this machine's load included)"
    )
    print(
        f"\nwrote {out / 'kata_physics.csv'}, {out / 'walk_control_physics.csv'} and {out / 'fig5_kata_zmp.png'} "
        f"in {time.perf_counter() - start:.1f} s"
    )


if __name__ == "__main__":
    main()
