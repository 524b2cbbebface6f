"""The dataset: backend, and recording it with the CLI."""

from __future__ import annotations

import json
import re
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from drivers.errors import InvalidOption, SourceNotFound, SourceStateError
from drivers.registry import create_source
from drivers.replay import CaptureReader
from drivers.skeleton_dataset import DatasetWriter, SequenceInfo
from drivers.types import Frame

LENGTHS = {"s01_a01": 5, "s01_a02": 3, "s02_a01": 4}


@pytest.fixture()
def dataset(tmp_path: Path) -> tuple[Path, dict[str, np.ndarray]]:
    rng = np.random.default_rng(3)
    root = tmp_path / "tiny"
    joints = {}
    with DatasetWriter(root, name="tiny", joint_set="canonical15", fps=30.0) as w:
        for seq_id, n in LENGTHS.items():
            arr = rng.normal(0.0, 1.0, size=(n, 15, 3)).astype(np.float32)
            arr[0, 3] = np.nan  # a joint the tracker lost
            arr[-1, 7, 2] = np.nan  # one coordinate only
            joints[seq_id] = arr
            w.add(SequenceInfo(seq_id, "wave", seq_id[:3], seq_id[-3:]), arr)
    return root, joints


def frames_of(uri: str, **options: object) -> list[Frame]:
    with create_source(uri, **options) as src:
        assert src.kind == "replay"
        return list(src.frames())


def test_whole_dataset_back_to_back(dataset: tuple[Path, dict[str, np.ndarray]]) -> None:
    root, joints = dataset
    got = frames_of(f"dataset:{root}")
    assert len(got) == sum(LENGTHS.values())
    assert [f.seq for f in got] == list(range(len(got)))
    assert [f.t_ns for f in got] == [i * 1_000_000_000 // 30 for i in range(len(got))]
    assert all(isinstance(f.t_ns, int) for f in got)
    expected_meta = [{"sequence": s, "frame": str(k)} for s, n in LENGTHS.items()
                     for k in range(n)]
    assert [f.meta for f in got] == expected_meta
    for f in got:
        assert f.device_id == "dataset:tiny" and f.source_kind == "replay"
        assert f.depth_mm is None and f.color_bgr is None and f.channels == ("skeletons",)
        (s,) = f.skeletons
        assert s.track_id == 0 and s.joint_set == "canonical15"
        ref = joints[f.meta["sequence"]][int(f.meta["frame"])]
        assert np.array_equal(s.joints_m, ref, equal_nan=True) and s.joints_m.dtype == np.float32
        assert np.array_equal(s.confidence, np.isfinite(ref).all(axis=1).astype(np.float32))
    assert got[0].skeletons[0].confidence[3] == 0.0 and got[4].skeletons[0].confidence[7] == 0.0


def test_one_sequence_and_fps(dataset: tuple[Path, dict[str, np.ndarray]]) -> None:
    root, joints = dataset
    got = frames_of(f"dataset:{root}#s01_a02", fps=10)
    assert [f.meta["frame"] for f in got] == ["0", "1", "2"]
    assert [f.t_ns for f in got] == [0, 100_000_000, 200_000_000]
    assert np.array_equal(got[1].skeletons[0].joints_m, joints["s01_a02"][1], equal_nan=True)


def test_unknown_sequence_lists_valid_ids(dataset: tuple[Path, dict[str, np.ndarray]]) -> None:
    root, _ = dataset
    with pytest.raises(SourceNotFound, match="s01_a01") as exc:
        create_source(f"dataset:{root}#nope").open()
    assert "'nope'" in str(exc.value)
    with pytest.raises(SourceNotFound, match=re.escape(str(root / "missing"))):
        create_source(f"dataset:{root / 'missing'}").open()
    with pytest.raises(SourceNotFound, match="names no folder"):
        create_source("dataset:").open()
    with pytest.raises(InvalidOption, match="fps"):
        create_source(f"dataset:{root}", fps=0).open()


def test_lifecycle_and_realtime(dataset: tuple[Path, dict[str, np.ndarray]]) -> None:
    root, _ = dataset
    src = create_source(f"dataset:{root}#s01_a01", fps=50, realtime=True)
    with pytest.raises(SourceStateError, match="new"):
        src.frames()
    started = time.monotonic()
    with src:
        assert len(list(src.frames())) == 5
    assert time.monotonic() - started >= 0.07  # 4 gaps of 20 ms
    with pytest.raises(SourceStateError, match="closed"):
        src.frames()




def test_cli_record_dataset_then_info(cli: Callable[[list[str]], int], tmp_path: Path,
                                      dataset: tuple[Path, dict[str, np.ndarray]],
                                      capsys: pytest.CaptureFixture[str]) -> None:
    root, joints = dataset
    out = tmp_path / "x.mcap"
    assert cli(["record", "--source", f"dataset:{root}#s02_a01", "--out", str(out),
                "--no-progress"]) == 0
    assert "4 frames written" in capsys.readouterr().out
    assert cli(["capture", "info", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["frames"] == LENGTHS["s02_a01"] and summary["complete"] is True
    assert summary["channels"] == ["/skeletons/joints", "/skeletons", "/frame"]
    assert summary["duration_s"] == pytest.approx(3 / 30)
    back = list(CaptureReader(out).frames())
    assert np.array_equal(back[2].skeletons[0].joints_m, joints["s02_a01"][2], equal_nan=True)
    assert [f.meta["frame"] for f in back] == ["0", "1", "2", "3"]

    assert cli(["record", "--source", f"dataset:{root}", "--out", str(out),
                "--no-progress"]) == 1
    assert "--force" in capsys.readouterr().err
    assert cli(["record", "--source", f"dataset:{root}", "--out", str(out), "--force",
                "--frames", "6", "--no-progress"]) == 0
    assert "6 frames written" in capsys.readouterr().out
    assert cli(["record", "--source", f"dataset:{root}#zzz", "--out",
                str(tmp_path / "y.mcap"), "--no-progress"]) == 1
    assert "'zzz'" in capsys.readouterr().err and not (tmp_path / "y.mcap").exists()
