"""Benchmark: read a long BVH and compute every joint's world position, against pybvh; time CMU AMC too.

Run: .venv/bin/python benchmarks/bench_load_fk.py
(MORPHLAB_MOCAP_DIR points at the mocap folder, default ../shared/mocap)
Prints the best of several warm repeats for each side and the ratio morphlab / pybvh (goal <= 1.0).
"""

from __future__ import annotations

import os
import sys
import time
import warnings
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from morphlab.stimuli.core.motion import forward_kinematics  # noqa: E402
from morphlab.stimuli.io import read_amc, read_asf, read_bvh  # noqa: E402

MOCAP = Path(os.environ.get("MORPHLAB_MOCAP_DIR", REPO.parent / "shared" / "mocap"))
REPEATS = 15


def best_of(*fns, repeats: int = REPEATS) -> list[tuple[float, object]]:
    """Best wall time of each function; runs alternate so that machine load hits all of them alike."""
    outs = [fn() for fn in fns]  # warm: imports, page cache, first-call setup
    best = [float("inf")] * len(fns)
    for _ in range(repeats):
        for i, fn in enumerate(fns):
            start = time.perf_counter()
            outs[i] = fn()
            best[i] = min(best[i], time.perf_counter() - start)
    return list(zip(best, outs, strict=True))


def main() -> int:
    bvh = MOCAP / "hachaj_kata_pairs" / "pinian_nidan.bvh"
    if not bvh.is_file():
        print(f"mocap data not found under {MOCAP} (set MORPHLAB_MOCAP_DIR)", file=sys.stderr)
        return 2
    from pybvh import read_bvh_file

    def pybvh_run():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # pybvh's world-up guess may warn; not part of the work
            return read_bvh_file(bvh).node_positions()

    motion = read_bvh(bvh)
    (ours, pose), (peer, peer_pos), (read_only, _), (fk_only, _) = best_of(
        lambda: forward_kinematics(read_bvh(bvh)).positions,
        pybvh_run,
        lambda: read_bvh(bvh),
        lambda: forward_kinematics(motion),
    )
    nodes = _node_names(bvh)
    agree = abs(pose - 0.01 * peer_pos[:, [nodes.index(n) for n in motion.skeleton.names]]).max()
    print(f"BVH {bvh.name}: {motion.n_frames} frames x {motion.skeleton.n_joints} joints")
    print(
        f"  morphlab read_bvh + forward_kinematics: {ours * 1e3:7.1f} ms  (read {read_only * 1e3:.1f} ms, "
        f"FK {fk_only * 1e3:.1f} ms)"
    )
    print(f"  pybvh read_bvh_file + node_positions:   {peer * 1e3:7.1f} ms")
    print(f"  ratio morphlab / pybvh: {ours / peer:.2f}x (goal <= 1.0x); joint positions agree to {agree:.1e} m")

    asf_path, amc_path = MOCAP / "cmu_asfamc" / "135.asf", MOCAP / "cmu_asfamc" / "135_06.amc"
    asf = read_asf(asf_path)
    cmu = read_amc(amc_path, asf)
    (asf_time, _), (amc_time, _), (cmu_fk, _) = best_of(
        lambda: read_asf(asf_path), lambda: read_amc(amc_path, asf), lambda: forward_kinematics(cmu)
    )
    print(f"AMC {amc_path.name}: {cmu.n_frames} frames x {cmu.skeleton.n_joints} joints")
    print(
        f"  read_asf {asf_time * 1e3:.1f} ms, read_amc {amc_time * 1e3:.1f} ms, forward_kinematics "
        f"{cmu_fk * 1e3:.1f} ms; total {(asf_time + amc_time + cmu_fk) * 1e3:.1f} ms"
    )
    return 0


def _node_names(path: Path) -> list[str]:
    from pybvh import read_bvh_file

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return [node.name for node in read_bvh_file(path).nodes]


if __name__ == "__main__":
    sys.exit(main())
