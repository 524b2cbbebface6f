"""`edge-app train` and `edge-app evaluate` on the real MSR Action3D import."""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from pathlib import Path

import pytest
from conftest import Imported

from edge_app import modelfile

Cli = Callable[[Sequence[str]], int]


def test_evaluate_writes_the_documented_json(cli: Cli, msr: Imported, tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    _, ds = msr
    out = tmp_path / "out.json"
    plots = tmp_path / "plots"
    assert cli(["evaluate", str(ds.root), "--protocol", "cross-subject", "--classes", "AS1",
                "--variant", "nf+td+co", "--json", str(out), "--plots", str(plots),
                "--no-progress"]) == 0
    doc = json.loads(out.read_text())
    assert set(doc) >= {"dataset", "protocol", "options", "results"}
    assert doc["protocol"] == "cross-subject"
    (r,) = doc["results"]
    assert r["classes"] == "AS1" and r["variant"] == "nf+td+co"
    assert r["n_train"] == 119 and r["n_test"] == 106  # a13_s09_e02 (empty) is dropped
    assert r["labels"] == ["a02", "a03", "a05", "a06", "a10", "a13", "a18", "a20"]
    assert sum(map(sum, r["confusion"])) == r["n_test"]
    # regression guard on the paper's combination (benchmarks/RESULTS.md has 92.5)
    assert r["accuracy"] >= 0.88
    assert (plots / "confusion_cross-subject_AS1_nf+td+co.png").stat().st_size > 1000
    assert "AS1" in capsys.readouterr().out


def test_loso_pools_all_folds(cli: Cli, florence: Imported, tmp_path: Path) -> None:
    _, ds = florence
    out = tmp_path / "loso.json"
    assert cli(["evaluate", str(ds.root), "--protocol", "loso", "--variant", "eigenjoints",
                "--json", str(out), "--no-progress"]) == 0
    (r,) = json.loads(out.read_text())["results"]
    assert r["n_test"] == 215  # every sequence is tested exactly once


def test_train_writes_a_loadable_model(cli: Cli, florence: Imported, tmp_path: Path) -> None:
    _, ds = florence
    model = tmp_path / "m.npz"
    assert cli(["train", str(ds.root), "--out", str(model), "--variant", "co",
                "--exclude-subjects", "10"]) == 0
    trained = modelfile.load(model)
    assert trained.recogniser.joint_set == "canonical15"
    assert trained.provenance.training["excluded_subjects"] == ["10"]
    assert trained.recogniser.features_.co is True
    assert len(trained.recogniser.classes_) == 9


def test_bad_arguments_are_one_line(cli: Cli, msr: Imported,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    _, ds = msr
    assert cli(["evaluate", str(ds.root), "--variant", "nope"]) != 0
    assert "--variant 'nope'" in capsys.readouterr().err
    assert cli(["evaluate", str(ds.root), "--classes", "a01,zz"]) != 0
    assert "['zz']" in capsys.readouterr().err
    assert cli(["evaluate", str(ds.root), "--protocol", "cross-subject",
                "--train-subjects", "1,2,3,4,5,6,7,8,9,10"]) != 0
    assert "0 test samples" in capsys.readouterr().err


def test_missing_npy_is_a_clear_error(cli: Cli, florence: Imported, tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    import shutil

    _, ds = florence
    copy = tmp_path / "flo"
    shutil.copytree(ds.root, copy)
    victim = next((copy / "joints").iterdir())
    victim.unlink()
    assert cli(["evaluate", str(copy), "--protocol", "loso", "--no-progress"]) != 0
    err = capsys.readouterr().err
    assert victim.name in err and "re-import" in err


def test_plots_name_the_actions(msr: Imported, tmp_path: Path) -> None:
    """Confusion plots say what the action is, not only its code: the importer writes the
    dataset's own names into dataset.json, and an older import falls back to the same table."""
    from edge_app.commands.evaluate import _label_names

    _, ds = msr
    names = _label_names(str(ds.root))
    assert names["a02"] == "a02 horizontal arm wave" and names["a20"] == "a20 pick up & throw"
    assert ds.meta["label_names"]["a13"] == "bend"  # type: ignore[index]
