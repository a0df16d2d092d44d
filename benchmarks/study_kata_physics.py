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
from pathlib import Path

import pandas as pd

from morphlab.stimuli.example import builtin_prototypes, gait_cycles
from morphlab.stimuli.io.load import load_motion
from morphlab.stimuli.morph.methods import METHODS, build_model, synthesize
from morphlab.stimuli.morph.schedule import ramp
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


def study(protos, segmentation) -> tuple[pd.DataFrame, list, list]:
    """Ramp morphs of the five methods; (table of prototypes and morphs, prototype results, morph results)."""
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
    print(
        f"\nwrote {out / 'kata_physics.csv'}, {out / 'walk_control_physics.csv'} and {out / 'fig5_kata_zmp.png'} "
        f"in {time.perf_counter() - start:.1f} s"
    )


if __name__ == "__main__":
    main()
