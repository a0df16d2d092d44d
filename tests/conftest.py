"""Shared fixtures: the real motion-capture folder (MORPHLAB_MOCAP_DIR, default ../shared/mocap beside the checkout,
else the folder `morphlab data fetch` downloads into)."""

from __future__ import annotations

import os
from pathlib import Path

# one BLAS thread per process, set before numpy loads: the suite's matrices are small, and on a 2-core machine the
# BLAS threads of one fit compete with those of the build workers and servers the tests start (a mixed-model test
# took 26 s with them, 0.3 s without)
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import pytest  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared" / "mocap"
FETCH = "morphlab data fetch cmu_asfamc bandai_namco hachaj_kata_pairs c3d_org_samples --accept-terms"


def _mocap_dir() -> Path:
    if os.environ.get("MORPHLAB_MOCAP_DIR"):
        return Path(os.environ["MORPHLAB_MOCAP_DIR"])
    if SHARED.is_dir():
        return SHARED
    from morphlab.data.registry import cache_dir

    return cache_dir()


MOCAP_DIR = _mocap_dir()
if MOCAP_DIR.is_dir():  # the commands the tests start resolve mocap: paths there too
    os.environ.setdefault("MORPHLAB_MOCAP_DIR", str(MOCAP_DIR))


@pytest.fixture(scope="session")
def mocap_dir() -> Path:
    """The real motion-capture folder; tests that need it skip (with the reason) when it is absent."""
    if not MOCAP_DIR.is_dir():
        pytest.skip(f"motion-capture folder {MOCAP_DIR} not found (set MORPHLAB_MOCAP_DIR, or run `{FETCH}`)")
    return MOCAP_DIR
