"""kill -9 of `morphlab stimuli morph` writing over an existing output: the output is the old file or the
complete new one, never a truncated file posing as complete (issue 12)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from morphlab.stimuli.example import builtin_prototypes
from morphlab.stimuli.io.bvh import write_bvh

pytestmark = pytest.mark.slow  # builds killed and resumed (not in the quick lane)

MORPHLAB = Path(sys.executable).parent / "morphlab"


@pytest.mark.skipif(not MORPHLAB.exists(), reason="the morphlab console script is not installed beside python")
def test_kill_9_while_writing_leaves_the_old_file_or_the_complete_new_one(tmp_path):
    for name, m in builtin_prototypes().items():
        write_bvh(m, tmp_path / f"{name}.bvh")
    out = tmp_path / "morph.bvh"
    argv = [MORPHLAB, "stimuli", "morph", "--prototype", tmp_path / "walk.bvh", "--prototype", tmp_path / "limp.bvh"]
    argv += ["--method", "pca", "--steps", "50", "--fps", "3000", "--out", out]  # a 10 MB BVH: a long write
    start = time.perf_counter()
    subprocess.run(argv, check=True, capture_output=True)
    duration = time.perf_counter() - start
    complete = out.read_bytes()
    old = b"the lab's earlier morph\n"
    outcomes = []
    # kills at moments over the whole run, and the moment the temporary file appears (inside the write)
    for when in [0.5, 0.9, "writing", "writing+"]:
        out.write_bytes(old)
        proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        if isinstance(when, float):
            time.sleep(when * duration)
        else:
            deadline = time.perf_counter() + 3 * duration
            while not list(tmp_path.glob(".morph.bvh.*.part")) and time.perf_counter() < deadline:
                time.sleep(0.001)
            assert list(tmp_path.glob(".morph.bvh.*.part")), "the write never started"
            if when == "writing+":
                time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        data = out.read_bytes()
        assert data in (old, complete), f"kill at {when}: {len(data)} bytes, neither the old nor the new file"
        outcomes.append("old" if data == old else "new")
        for part in tmp_path.glob(".morph.bvh.*.part"):  # a temporary name never passes for the output
            part.unlink()
    assert "old" in outcomes  # at least one kill landed before the rename
