"""skeleton-dataset/1 joints read by name: a known set in another order (NiTE's own order), a
subset (custom), names outside the vocabulary (one line). The strong check: a dataset whose
columns are permuted, with dataset.json listing them in the permuted order, gives the very same
joints, features, accuracy and model as the original."""

from __future__ import annotations

import csv
import json
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pytest

from drivers.errors import JointSetError
from drivers.joints import JOINT_SETS, adapt, read_names
from drivers.skeleton_dataset import DatasetFormatError, SkeletonDataset, load
from edge_app import modelfile

Cli = Callable[[Sequence[str]], int]

# NiTE's own joint order (NITE_JOINT_HEAD ... NITE_JOINT_RIGHT_FOOT)
NITE = ("head", "neck", "spine", "left_shoulder", "left_elbow", "right_shoulder", "right_elbow",
        "left_hip", "left_knee", "right_hip", "right_knee", "left_hand", "right_hand",
        "left_foot", "right_foot")
CLASSES = ("drink", "phone_call", "take_umbrella", "toss_paper", "high_throw")
SUBJECTS = ("1", "2", "3", "4")


def test_read_names_hand_cases() -> None:
    kard = JOINT_SETS["kard15"]
    same = read_names(kard)
    assert (same.joint_set, same.reordered, same.custom, same.label) == (
        "kard15", False, False, "kard15")
    nite = read_names(NITE)
    assert (nite.joint_set, nite.reordered, nite.custom) == ("kard15", True, False)
    assert [NITE[i] for i in nite.order] == list(kard)  # column order[i] holds kard15 joint i
    # canonical15 and florence15 have the same names: the declared one is taken
    assert read_names(JOINT_SETS["canonical15"]).joint_set == "canonical15"
    assert read_names(JOINT_SETS["canonical15"], "florence15").joint_set == "florence15"
    subset = read_names(["left_shoulder", "right_shoulder", "head", "left_elbow", "right_elbow",
                         "left_wrist", "right_wrist", "left_hip", "right_hip", "left_knee",
                         "right_knee", "left_ankle", "right_ankle"])
    assert subset.custom and subset.label == "custom (13 joints)"
    assert subset.joint_set.startswith("custom13-") and not subset.reordered
    assert read_names(JOINT_SETS[subset.joint_set]) == subset  # the same key every time
    # missing neck and spine are synthesised by name: neck = mean of the shoulders
    x = np.arange(13 * 3, dtype=np.float32).reshape(1, 13, 3)
    canon = adapt(x, subset.joint_set)
    np.testing.assert_allclose(canon[0, 1], (x[0, 0] + x[0, 1]) / 2)
    np.testing.assert_allclose(canon[0, 2], x[0, [0, 1, 7, 8]].mean(axis=0))
    np.testing.assert_array_equal(canon[0, 0], x[0, 2])
    with pytest.raises(JointSetError, match=r"\['left_toe', 'tail'\] are not in the joint "
                                            r"vocabulary"):
        read_names(["head", "left_toe", "neck", "tail"])
    with pytest.raises(JointSetError, match=r"\['head'\] are listed more than once"):
        read_names(["head", "neck", "head"])


def _copy(src: SkeletonDataset, dest: Path, ids: list[str], order: Sequence[str]) -> Path:
    """Sequences ``ids`` of ``src`` with their columns (and dataset.json's list) in ``order``."""
    (dest / "joints").mkdir(parents=True)
    meta = json.loads((src.root / "dataset.json").read_text())
    meta["joints"] = list(order)
    meta.pop("joint_set", None)
    (dest / "dataset.json").write_text(json.dumps(meta))
    rows = [s for s in src.sequences if s.id in set(ids)]
    with (dest / "sequences.csv").open("w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["id", "label", "subject", "episode"])
        w.writerows([s.id, s.label, s.subject, s.episode] for s in rows)
    columns = [src.joint_names.index(n) for n in order]
    for s in rows:
        np.save(dest / "joints" / f"{s.id}.npy", src.joints(s.id)[:, columns])
    return dest


@pytest.fixture(scope="module")
def nite_and_original(kard: tuple[object, SkeletonDataset],
                      tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A small KARD subset (5 classes, episodes 1-2 of subjects 1-4: 40 sequences, 4 LOSO
    folds) twice: columns in NiTE's order, and as imported (kard15)."""
    _, ds = kard
    ids = [s.id for s in ds.sequences
           if s.label in CLASSES and s.subject in SUBJECTS and s.episode in ("1", "2")]
    base = tmp_path_factory.mktemp("names")
    nite = _copy(ds, base / "nite", ids, NITE)
    original = _copy(ds, base / "original", ids, ds.joint_names)
    return nite, original


def test_nite_order_reads_as_the_original(nite_and_original: tuple[Path, Path],
                                          cli: Cli, capsys: pytest.CaptureFixture[str]) -> None:
    nite, original = (load(p) for p in nite_and_original)
    assert nite.joint_set == original.joint_set == "kard15"
    assert nite.named is not None and nite.named.reordered
    assert nite.joint_names == original.joint_names == JOINT_SETS["kard15"]
    raw = np.load(nite.joints_path(nite.sequences[0].id))
    assert not np.array_equal(raw, original.joints(nite.sequences[0].id))  # really permuted
    for s in original.sequences:
        np.testing.assert_array_equal(nite.joints(s.id), original.joints(s.id))
    from edge_app.recognition.data import load_training_samples

    a, set_a, _ = load_training_samples([nite.root], "canonical15")
    b, set_b, _ = load_training_samples([original.root], "canonical15")
    assert set_a == set_b == "canonical15" and len(a) == len(b) == 40
    for x, y in zip(a, b, strict=True):
        assert (x.id, x.label) == (y.id, y.label)
        np.testing.assert_array_equal(x.joints, y.joints)
    assert cli(["dataset", "info", str(nite.root)]) == 0
    out = capsys.readouterr().out
    assert "joint set kard15 (15 joints), read by name (dataset.json lists them in another " \
           "order)" in out
    assert "40 sequences" in out


def test_nite_order_evaluates_and_trains_as_the_original(
        nite_and_original: tuple[Path, Path], cli: Cli, tmp_path: Path) -> None:

    results, models = [], []
    for root, tag in zip(nite_and_original, ("nite", "original"), strict=True):
        out = tmp_path / f"{tag}.json"
        assert cli(["evaluate", str(root), "--protocol", "loso", "--json", str(out),
                    "--no-progress"]) == 0
        results.append(json.loads(out.read_text())["results"])
        model = tmp_path / f"{tag}.npz"
        assert cli(["train", str(root), "--out", str(model)]) == 0
        models.append(modelfile.load(model).recogniser)
    assert results[0] == results[1]  # accuracy and the whole confusion matrix
    assert results[0][0]["n_test"] == 40 and results[0][0]["accuracy"] > 0.5
    original = load(nite_and_original[1])
    probes = [adapt(original.joints(s.id), "kard15") for s in original.sequences[:10]]
    np.testing.assert_array_equal(models[0].predict(probes), models[1].predict(probes))


def test_subset_is_custom_and_trains(kard: tuple[object, SkeletonDataset], tmp_path: Path,
                                     cli: Cli, capsys: pytest.CaptureFixture[str]) -> None:
    _, ds = kard
    ids = [s.id for s in ds.sequences
           if s.label in CLASSES[:3] and s.subject in SUBJECTS and s.episode == "1"]
    names = [n for n in NITE if n not in ("neck", "spine")]
    root = _copy(ds, tmp_path / "subset", ids, names)
    assert cli(["dataset", "info", str(root)]) == 0
    out = capsys.readouterr().out
    assert "joint set custom (13 joints), 30 fps" in out
    sub = load(root)
    from edge_app.recognition.data import load_training_samples

    samples, joint_set, _ = load_training_samples([root], "canonical15")
    first = ds.joints(ids[0])
    j = JOINT_SETS["kard15"]
    shoulders = (first[:, j.index("left_shoulder")] + first[:, j.index("right_shoulder")]) / 2
    np.testing.assert_allclose(samples[0].joints[:, 1], shoulders, rtol=1e-6)  # neck
    np.testing.assert_array_equal(samples[0].joints[:, 0], first[:, j.index("head")])
    assert sub.joint_set_label == "custom (13 joints)" and joint_set == "canonical15"
    assert cli(["train", str(root), "--out", str(tmp_path / "m.npz")]) == 0


def test_names_outside_the_vocabulary_get_one_line(tmp_path: Path) -> None:
    import subprocess
    import sys

    root = tmp_path / "bad"
    (root / "joints").mkdir(parents=True)
    (root / "dataset.json").write_text(json.dumps({
        "format": "skeleton-dataset/1", "name": "bad", "fps": 30,
        "joints": ["head", "neck", "left_toe", "pelvis"]}))
    (root / "sequences.csv").write_text("id,label,subject,episode\n")
    with pytest.raises(DatasetFormatError, match=r"\['left_toe', 'pelvis'\]"):
        load(root)
    proc = subprocess.run([sys.executable, "-m", "edge_app.cli", "dataset", "info", str(root)],
                          capture_output=True, text=True, timeout=60,
                          cwd=Path(__file__).resolve().parents[1])
    assert proc.returncode != 0
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "'left_toe', 'pelvis'" in lines[0], proc.stderr
    assert "dataset.json" in lines[0]
