"""Recipes (``edge-app train --recipe``): the file's checks, and a small build end to end with
the camera-path augmentation and its held-out camera-path figure."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import pytest

from edge_app import modelfile
from edge_app.commands.recipe import read_recipe
from edge_app.errors import UsageError

SHIPPED = Path(__file__).resolve().parents[1] / "models" / "recipes" / "recogniser_everyday.yaml"


def _recipe(tmp_path: Path, root: Path, extra: str = "") -> Path:
    p = tmp_path / "small.yaml"
    p.write_text(f"""format: edge-app-recipe/1
name: small
root: {root}
joint_set: canonical15
variant: eigenjoints
held_out_subjects: ["10"]
datasets:
  - key: Florence3D
    importer: florence3d
    source: Florence3D
    labels: {{drink: drink, answer_phone: phone_call, clap: clap, wave: wave}}
spotter:
  kind: decoding
{extra}""")
    return p


def test_the_shipped_recipe_reads_and_bad_keys_are_named(tmp_path: Path) -> None:
    r = read_recipe(SHIPPED)
    assert r.name == "recogniser_everyday" and r.variant == "auto" and r.held_out == ("10",)
    assert [d.key for d in r.datasets] == ["KARD", "Florence3D", "UTKinect-Action3D"]
    assert r.augment_camera_path is False
    assert read_recipe(_recipe(tmp_path, tmp_path, "augment_camera_path: true\n")
                       ).augment_camera_path is True
    with pytest.raises(UsageError, match=r"'augment_camera_path' must be true or false, got 1"):
        read_recipe(_recipe(tmp_path, tmp_path, "augment_camera_path: 1\n"))
    with pytest.raises(UsageError, match=r"unknown keys \['augment_views'\]"):
        read_recipe(_recipe(tmp_path, tmp_path, "augment_views: 2\n"))


def test_a_recipe_build_with_the_camera_path_augmentation(
        cli: Callable[[Sequence[str]], int], shared_datasets: Path, tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    """Florence3D, four actions, subject 10 held out: the recogniser fits every training
    segment and its camera-path copy; the held-out figures cover both skeletons."""
    out = tmp_path / "small.npz"
    recipe = _recipe(tmp_path, shared_datasets, "augment_camera_path: true\n")
    assert cli(["train", "--recipe", str(recipe), "--out", str(out), "--no-progress"]) == 0
    training = modelfile.load(out).provenance.training
    assert training["augment_camera_path"] is True
    assert training["n_train"] < training["n_fitted"] <= 2 * training["n_train"]
    cam = training["held_out_camera_path"]
    assert cam["n_test"] == training["n_test"] > 0 and cam["n_describable"] <= cam["n_test"]
    assert 0.5 <= cam["accuracy"] <= 1.0 and 0.5 <= training["held_out_accuracy"] <= 1.0
    assert "held-out camera-path copies:" in capsys.readouterr().out
