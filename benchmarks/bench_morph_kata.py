"""Benchmark: the full five-method morph of the kata pair (Pinan Nidan, marcin -> danuta), time per stage.

Stages: automatic segmentation of danuta like marcin's hand segmentation (key events + template DP), model
building (flat trajectories, registration, sampling on the 200-step grid and the sample grid of all
prototype frames), correspondences of the 22 primitives (iterated average reference, eq. 1-2, on the steps
grid, then carried to the sample grid), and each of the five methods with the kata ramp (eq. 5, combination,
concatenation, time rescaling, inverse map to a Motion). Loading the BVH files is not
counted. Warm: one full run first (numba caches loaded), then the best of --repeats runs, in one thread.
Goal: total < 1 s on the 2-core machine. The first (cold) run is printed too.

    .venv/bin/python benchmarks/bench_morph_kata.py [--repeats 3]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[var] = "1"

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from morphlab.resources import mocap_dir  # noqa: E402
from morphlab.stimuli.io.load import load_motion  # noqa: E402
from morphlab.stimuli.morph.methods import METHODS, synthesize  # noqa: E402
from morphlab.stimuli.morph.model import build_model  # noqa: E402
from morphlab.stimuli.morph.schedule import ramp  # noqa: E402
from morphlab.stimuli.morph.segmentation import segment_like  # noqa: E402
from morphlab.stimuli.morph.segmentation_file import read_segmentation  # noqa: E402


def run(protos, template) -> dict[str, float]:
    times = {}
    t = time.perf_counter()
    seg_b = segment_like(protos[0], template, protos[1])
    times["segmentation"] = time.perf_counter() - t
    t = time.perf_counter()
    model = build_model(protos, [template, seg_b])
    times["model (trajectories, registration, sampling)"] = time.perf_counter() - t
    t = time.perf_counter()
    _ = model.correspondences, model.displacements  # computed on first use
    times[f"correspondences ({model.n_primitives} primitives)"] = time.perf_counter() - t
    schedule = ramp([1.0, 0.0], [0.0, 1.0])
    for method in METHODS:
        t = time.perf_counter()
        synthesize(model, method, schedule)
        times[method] = time.perf_counter() - t
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    folder = mocap_dir() / "hachaj_kata_pairs"
    protos = [load_motion(folder / "pinian_nidan.bvh"), load_motion(folder / "2-pinian_nidan.bvh")]
    template = read_segmentation(REPO / "protocols" / "segmentation" / "pinan_nidan_marcin.toml").segmentation
    cold = run(protos, template)
    grid = len(build_model(protos, [template, segment_like(protos[0], template, protos[1])]).clock)
    warm = [run(protos, template) for _ in range(args.repeats)]
    best = {k: min(r[k] for r in warm) for k in cold}
    print(
        f"kata pair: {protos[0].n_frames} + {protos[1].n_frames} frames at {protos[0].fps:g} Hz, "
        f"{template.n_primitives} primitives, 200 steps each, {grid} samples on the sample grid"
    )
    print(f"{'stage':<50} {'warm s':>8} {'cold s':>8}")
    for k in cold:
        print(f"{k:<50} {best[k]:8.3f} {cold[k]:8.3f}")
    total = min(sum(r.values()) for r in warm)
    print(f"{'total':<50} {total:8.3f} {sum(cold.values()):8.3f}")
    print(f"ratio to the 1 s goal: {total / 1.0:.2f}")


if __name__ == "__main__":
    main()
