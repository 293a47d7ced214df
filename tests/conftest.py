"""Shared pytest fixtures."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """Shared real-data folder: env GAITFIT_SHARED_DATA or <repo>/../shared/data; skip if absent."""
    env = os.environ.get("GAITFIT_SHARED_DATA")
    path = Path(env) if env else REPO_ROOT.parent / "shared" / "data"
    if not path.is_dir():
        pytest.skip(
            f"shared real data not found at {path} (set GAITFIT_SHARED_DATA to the shared/data folder)"
        )
    return path
