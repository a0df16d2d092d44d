"""Benchmark: space-time correspondence (morphlab.stimuli.morph.correspondence.correspond) vs dtaidistance's C DTW.

Both sides get the same two smooth random trajectories of N samples x 60 dimensions (N = 200, a primitive
of the morph, and N = 1000), single-threaded (BLAS limited to one thread before numpy loads), warm (JIT
compiled and caches loaded), in this process; the time is the best of many alternating repeats.
dtaidistance: dtw_ndim.warping_path(a, b, use_c=True) (full N x N DTW, Euclidean cost over the 60
dimensions, path back-tracked). morphlab: the eq. 2 DP on a twice-refined reference grid (N x 2N cells,
slope-limited, time-shift penalty), warp smoothing and the residual X. Goal: ratio <= 0.3.

    .venv/bin/python benchmarks/bench_correspondence.py [--repeats 30]
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[var] = "1"

import numpy as np  # noqa: E402
from dtaidistance import dtw_ndim  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from timing import best_of  # noqa: E402

from morphlab.stimuli.morph.correspondence import correspond  # noqa: E402


def trajectory(n: int, d: int, rng) -> np.ndarray:
    """Smooth random trajectory: a few sinusoids per dimension (radian-sized, like joint angles)."""
    t = np.linspace(0, 1, n)[:, None, None]
    f, ph = rng.uniform(0.5, 4, (1, d, 3)), rng.uniform(0, 2 * np.pi, (1, d, 3))
    return (rng.uniform(0.1, 0.5, (1, d, 3)) * np.sin(2 * np.pi * f * t + ph)).sum(-1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    print(f"{'N x d':>10} {'morphlab ms':>12} {'dtaidistance ms':>16} {'ratio':>7}")
    for n in (200, 1000):
        a, b = trajectory(n, 60, rng), trajectory(n, 60, rng)
        ours = lambda: correspond(a, b)  # noqa: E731
        peer = lambda: dtw_ndim.warping_path(a, b, use_c=True)  # noqa: E731
        ours(), peer()  # warm up
        reps = args.repeats if n <= 200 else max(3, args.repeats // 5)
        t_ours, t_peer = np.inf, np.inf
        for _ in range(3):  # alternate against load changes
            t_ours = min(t_ours, best_of(ours, reps))
            t_peer = min(t_peer, best_of(peer, reps))
        print(f"{f'{n} x 60':>10} {t_ours * 1e3:12.3f} {t_peer * 1e3:16.3f} {t_ours / t_peer:7.3f}")


if __name__ == "__main__":
    main()
