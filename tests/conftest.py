"""Shared fixtures: where the staged real datasets live (tests using them skip without them)."""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import pytest

from drivers.skeleton_dataset import SkeletonDataset, load
from edge_app.datasets.florence3d import import_florence3d
from edge_app.datasets.kard import import_kard
from edge_app.datasets.msr_action3d import import_msr_action3d, import_msr_action3d_screen
from edge_app.datasets.report import ImportReport
from edge_app.datasets.utkinect import import_utkinect

# EDGE_APP_SHARED_DATASETS: another place for them (a worktree whose parent has no shared/)
SHARED_DATASETS = Path(os.environ.get("EDGE_APP_SHARED_DATASETS", "")
                       or Path(__file__).resolve().parents[1].parent / "shared" / "datasets")
REAL_ONI = SHARED_DATASETS.parent / "real" / "kinect_v1_3dj_test.oni"


@pytest.fixture(scope="session")
def shared_datasets() -> Path:
    """../shared/datasets next to the repository; skips the test when it is not staged."""
    if not SHARED_DATASETS.is_dir():
        pytest.skip(f"real skeleton datasets not staged at {SHARED_DATASETS} "
                    "(see shared/datasets/README.md)")
    return SHARED_DATASETS


@pytest.fixture(scope="session")
def real_oni() -> Path:
    """../shared/real/kinect_v1_3dj_test.oni (a real Kinect v1 recording); skips without it."""
    if not REAL_ONI.is_file():
        pytest.skip(f"the real Kinect recording is not staged at {REAL_ONI} "
                    "(see shared/real/README.md)")
    return REAL_ONI


@pytest.fixture
def cli() -> Callable[[Sequence[str]], int]:
    """The real ``edge-app`` entry point (every subcommand loaded), called in-process."""
    from edge_app.cli import main

    return main


Imported = tuple[ImportReport, SkeletonDataset]


def _import(shared: Path, tmp_path_factory: pytest.TempPathFactory, folder: str,
            fn: Callable[..., ImportReport], **kw: object) -> Imported:
    if not (shared / folder).exists():
        pytest.skip(f"{shared / folder} is not staged")
    dest = tmp_path_factory.mktemp(fn.__name__)
    report = fn(shared / folder, dest, progress=False, **kw)
    return report, load(dest)


@pytest.fixture(scope="session")
def msr(shared_datasets: Path, tmp_path_factory: pytest.TempPathFactory) -> Imported:
    return _import(shared_datasets, tmp_path_factory, "MSRAction3D", import_msr_action3d)


@pytest.fixture(scope="session")
def msr_cvpr12(shared_datasets: Path, tmp_path_factory: pytest.TempPathFactory) -> Imported:
    return _import(shared_datasets, tmp_path_factory, "MSRAction3D", import_msr_action3d,
                   subset="cvpr12")


@pytest.fixture(scope="session")
def msr_screen(shared_datasets: Path, tmp_path_factory: pytest.TempPathFactory) -> Imported:
    return _import(shared_datasets, tmp_path_factory, "MSRAction3D", import_msr_action3d_screen)


@pytest.fixture(scope="session")
def utk(shared_datasets: Path, tmp_path_factory: pytest.TempPathFactory) -> Imported:
    return _import(shared_datasets, tmp_path_factory, "UTKinect-Action3D", import_utkinect)


@pytest.fixture(scope="session")
def florence(shared_datasets: Path, tmp_path_factory: pytest.TempPathFactory) -> Imported:
    return _import(shared_datasets, tmp_path_factory, "Florence3D", import_florence3d)


@pytest.fixture(scope="session")
def kard(shared_datasets: Path, tmp_path_factory: pytest.TempPathFactory) -> Imported:
    return _import(shared_datasets, tmp_path_factory, "KARD", import_kard)


@pytest.fixture(autouse=True)
def small_segments_only_training(monkeypatch: pytest.MonkeyPatch) -> dict[str, Any]:
    """Every test that trains a model on segments only (no continuous recordings) trains its
    decoding spotter at small settings (seconds, not minutes): smaller pools, 10 Hz, the tuner
    on 10 synthetic streams within 20 s of each. The product's own (decoding.SEGMENTS_ONLY)
    take about 20 minutes on all of KARD; benchmarks/segments_only_streams.py measures them."""
    from edge_app.spotting import decoding

    settings = {"pools": {"class_rows": 800, "background_rows": 800, "compress": "random"},
                "tune_synthetic": 10, "rate_hz": 10.0, "tune_budget_s": 20.0}
    monkeypatch.setattr(decoding, "SEGMENTS_ONLY", settings)
    return settings
