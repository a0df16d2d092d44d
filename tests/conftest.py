"""Shared fixtures: the real motion-capture folder (MORPHLAB_MOCAP_DIR, default ../shared/mocap)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
MOCAP_DIR = Path(os.environ.get("MORPHLAB_MOCAP_DIR", REPO.parent / "shared" / "mocap"))


@pytest.fixture(scope="session")
def mocap_dir() -> Path:
    """The real motion-capture folder; tests that need it skip (with the reason) when it is absent."""
    if not MOCAP_DIR.is_dir():
        pytest.skip(f"motion-capture folder {MOCAP_DIR} not found (set MORPHLAB_MOCAP_DIR)")
    return MOCAP_DIR
