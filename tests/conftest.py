"""Shared fixtures: where the staged real datasets live (tests using them skip without them)."""

from __future__ import annotations

from pathlib import Path

import pytest

SHARED_DATASETS = Path(__file__).resolve().parents[1].parent / "shared" / "datasets"


@pytest.fixture(scope="session")
def shared_datasets() -> Path:
    """../shared/datasets next to the repository; skips the test when it is not staged."""
    if not SHARED_DATASETS.is_dir():
        pytest.skip(f"real skeleton datasets not staged at {SHARED_DATASETS} "
                    "(see shared/datasets/README.md)")
    return SHARED_DATASETS
