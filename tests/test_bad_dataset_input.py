"""Bad skeleton-dataset input gets one line naming the file or sequence and a non-zero exit:
CSVs that are not UTF-8, joint arrays of the wrong dtype/shape or not .npy at all, a PySKL
keypoint that is not an array, sequences too short or lost for training; ±inf joints are read as
missing and counted, with no numpy warnings."""

from __future__ import annotations

import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from drivers.skeleton_dataset import DatasetWriter, SequenceInfo

ROOT = Path(__file__).resolve().parents[1]


def _dataset(root: Path, n_frames: int = 24) -> Path:
    """2 actions x 3 subjects of canonical15 joints: a standing figure raising one arm or the
    other, with noise."""
    rng = np.random.default_rng(7)
    base = rng.normal(0.0, 0.2, size=(15, 3)).astype(np.float32) + np.float32([0, 0, 2.5])
    with DatasetWriter(root, "tiny", "canonical15", 30.0) as w:
        for subject in ("1", "2", "3"):
            for label, arm in (("raise_left", 5), ("raise_right", 8)):
                t = np.linspace(0, 1, n_frames, dtype=np.float32)[:, None]
                seq = np.repeat(base[None], n_frames, axis=0)
                seq[:, arm, 1] -= 0.5 * t[:, 0]
                seq += rng.normal(0.0, 0.005, size=seq.shape).astype(np.float32)
                w.add(SequenceInfo(f"{label}_s{subject}", label, subject, "1"), seq)
    return root


def _edge_app(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "edge_app.cli", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)


def _one_line(proc: subprocess.CompletedProcess[str], *needles: str) -> str:
    assert proc.returncode == 1, (proc.returncode, proc.stdout, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    # progress lines (``train: describing 6 segments``) may come first; the error is one line,
    # the last, and nothing else on stderr is an error or a traceback
    errors = [ln for ln in lines if ln.startswith("edge-app: error: ")]
    assert len(errors) == 1 and lines[-1] == errors[0], proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    for n in needles:
        assert n in errors[0], errors[0]
    return errors[0]


@pytest.mark.parametrize("name", ["sequences.csv", "segments.csv", "objects.csv"])
def test_csv_not_utf8_names_the_file(tmp_path: Path, name: str) -> None:
    root = _dataset(tmp_path / "d")
    header = {"sequences.csv": "id,label,subject,episode\n",
              "segments.csv": "id,label,start,end\n",
              "objects.csv": "id,object,start,end\n"}[name]
    row = {"sequences.csv": "raise_left_s1,caf\xe9,1,1\n",
           "segments.csv": "raise_left_s1,caf\xe9,0,5\n",
           "objects.csv": "raise_left_s1,caf\xe9,,\n"}[name]
    (root / name).write_bytes((header + row).encode("latin-1"))
    line = _one_line(_edge_app("dataset", "info", str(root)), str(root / name), "not UTF-8",
                     "0xe9", "save it as UTF-8")
    assert "Traceback" not in line


@pytest.mark.parametrize(("content", "needle"), [
    ("object", "dtype object, expected float32"),
    ("random", "not a readable .npy"),
    ("int", "dtype int64, expected float32"),
    ("joints", "shape (24, 12, 3), expected (T, 15, 3) (dataset.json lists 15 joints)"),
    ("flat", "shape (24, 45), expected (T, 15, 3)"),
])
def test_broken_joints_file_is_one_line_in_info_train_and_evaluate(
        tmp_path: Path, content: str, needle: str) -> None:
    root = _dataset(tmp_path / "d")
    path = root / "joints" / "raise_right_s2.npy"
    good = np.load(path)
    if content == "object":
        np.save(path, np.array([{"x": 1}] * 3, dtype=object), allow_pickle=True)
    elif content == "random":
        path.write_bytes(np.random.default_rng(1).bytes(3000))
    elif content == "int":
        np.save(path, (good * 1000).astype(np.int64))
    elif content == "joints":
        np.save(path, good[:, :12])
    else:
        np.save(path, good.reshape(24, 45))
    for argv in (["dataset", "info", str(root)], ["train", str(root), "--out",
                                                  str(tmp_path / "m.npz")],
                 ["evaluate", str(root), "--protocol", "loso", "--no-progress"]):
        _one_line(_edge_app(*argv), str(path), needle)
    assert not (tmp_path / "m.npz").exists()


def test_infinite_joints_are_missing_counted_and_warn_once(tmp_path: Path) -> None:
    root = _dataset(tmp_path / "d")
    for seq, (rows, sign) in {"raise_left_s1": ((3, 4), 1.0),
                              "raise_right_s3": ((10,), -1.0)}.items():
        path = root / "joints" / f"{seq}.npy"
        arr = np.load(path)
        arr[list(rows), 2, :] = sign * np.inf  # the spine of 2 frames (1 frame), every axis
        np.save(path, arr)
    proc = _edge_app("dataset", "info", str(root))
    assert proc.returncode == 0, proc.stderr
    assert "warning: 9 joint coordinates in 2 sequences are ±inf, read as missing (NaN): " \
           "raise_left_s1, raise_right_s3" in proc.stdout
    proc = _edge_app("dataset", "info", str(root), "--json")
    import json

    info = json.loads(proc.stdout)
    assert info["infinite_values"] == 9
    assert info["sequences_with_infinite_values"] == ["raise_left_s1", "raise_right_s3"]
    proc = _edge_app("train", str(root), "--out", str(tmp_path / "m.npz"))
    assert proc.returncode == 0, proc.stderr
    warnings = [ln for ln in proc.stderr.splitlines() if "warning" in ln.lower()]
    assert len(warnings) == 1, proc.stderr
    assert "9 joint coordinates in 2 sequences are ±inf, read as missing (NaN)" in warnings[0]
    assert "encountered" not in proc.stderr and "RuntimeWarning" not in proc.stderr
    from drivers.skeleton_dataset import load

    ds = load(root)
    arr = ds.joints("raise_left_s1")
    assert np.isnan(arr[[3, 4], 2]).all() and np.isfinite(np.delete(arr, [3, 4], 0)).all()
    assert ds.infinite == {"raise_left_s1": 6}


@pytest.mark.parametrize("case", ["all_nan", "one_frame", "lost_joint"])
def test_train_names_the_sequence_it_cannot_use(tmp_path: Path, case: str) -> None:
    root = _dataset(tmp_path / "d")
    path = root / "joints" / "raise_left_s2.npy"
    arr = np.load(path)
    if case == "all_nan":
        arr[:] = np.nan
    elif case == "one_frame":
        arr = arr[:1]
    else:
        arr[:, 7] = np.nan  # the left elbow lost in every frame
    np.save(path, arr)
    for argv in (["train", str(root), "--out", str(tmp_path / "m.npz")],
                 ["evaluate", str(root), "--protocol", "loso", "--no-progress"]):
        line = _one_line(_edge_app(*argv), "sequence raise_left_s2 (raise_left)",
                         "remove its row from the dataset's sequences.csv")
        assert "segment 0" not in line
        assert ("0 frame(s)" if case == "all_nan" else "1 frame(s)" if case == "one_frame"
                else "missing in every frame") in line


def test_pyskl_keypoint_that_is_not_an_array(tmp_path: Path) -> None:
    src = tmp_path / "bad.pkl"
    src.write_bytes(pickle.dumps({"annotations": [
        {"frame_dir": "S001C001P001R001A001", "label": 0, "keypoint": "notanarray"}]}))
    line = _one_line(_edge_app("dataset", "import", "--format", "pyskl", str(src),
                               str(tmp_path / "out")),
                     str(src), "'S001C001P001R001A001'", "keypoint is a str 'notanarray'",
                     "not an array of numbers (M, T, V, C)")
    assert "Traceback" not in line
    src.write_bytes(pickle.dumps([{"frame_dir": "x", "label": 0,
                                   "keypoint": [[[0.0, 1.0, 2.0]], [[1.0]]]}]))  # ragged
    _one_line(_edge_app("dataset", "import", "--format", "pyskl", str(src),
                        str(tmp_path / "out2")), "keypoint is a list")
