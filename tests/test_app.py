"""The main job end to end: the shipped sample and model through `edge-app --replay`, streaming
recognition on a real continuous recording, bad files, and the models manifest."""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pytest
from conftest import Imported
from helpers import load_default_model

import models
from drivers import create_source
from edge_app.data import sample_capture
from edge_app.spotting import DecodingSpotter

Cli = Callable[[Sequence[str]], int]


def test_replay_of_shipped_sample_shows_contact_and_drink(
        cli: Cli, capsys: pytest.CaptureFixture[str]) -> None:
    """The README's run command: the semi-synthetic drink capture (KARD subject 10, never in
    the model's training data, a real cup photo in the hand) gives a cup contact and a drink."""
    assert cli(["--replay"]) == 0
    out = capsys.readouterr().out
    assert "224 frames" in out
    assert "contact start: cup" in out
    # the detector calls the tilted cup a bowl at the mouth: it is the held cup, not a bowl
    assert out.count("object seen:") == 1 and "object seen: cup" in out
    actions = [ln for ln in out.splitlines() if "(confidence" in ln]
    assert len(actions) == 1 and " drink " in actions[0] and "with cup" in actions[0]


def test_replay_of_the_utkinect_sample_recognises_its_actions(
        cli: Cli, capsys: pytest.CaptureFixture[str]) -> None:
    sample = sample_capture().with_name("sample_utkinect.mcap")
    assert cli(["--replay", str(sample)]) == 0
    out = capsys.readouterr().out
    assert "949 frames" in out
    # UTKinect s10_e01 (a person the model never saw) walks, sits down and stands up first.
    labels = [ln.split()[3] for ln in out.splitlines() if "(confidence" in ln]
    assert labels[:3] == ["walk", "sit_down", "stand_up"]


def test_replay_of_cut_capture_warns_with_file_name(cli: Cli, tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    cut = tmp_path / "cut.mcap"
    data = sample_capture().with_name("sample_utkinect.mcap").read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    assert cli(["--replay", str(cut)]) == 0
    captured = capsys.readouterr()
    assert f"{cut}: capture is cut off" in captured.err
    assert cli(["capture", "info", str(cut), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["complete"] is False and 0 < info["frames"] < 949


def test_replay_of_a_capture_cut_before_its_first_frame_fails(
        cli: Cli, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(sample_capture().read_bytes()[:5000])
    assert cli(["--replay", str(cut)]) == 1
    err = capsys.readouterr().err
    assert f"{cut} has no complete frame to replay" in err and "Traceback" not in err


def test_replay_of_a_file_that_is_not_a_capture_fails_in_one_line(
        cli: Cli, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli(["--replay", "/etc/hostname"]) != 0
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.count("\n") == 1 and "/etc/hostname" in captured.err


def test_spotter_finds_actions_in_a_continuous_recording(utk: Imported) -> None:
    """UTKinect s10_e01 streamed frame by frame through the shipped model's decoding spotter
    (subject 10 held out of it): walk and stand up are found where the labels put them
    (IoU > 0.3), and the spotter never reports more than one action at a time."""
    _, ds = utk
    spotter = DecodingSpotter(load_default_model().spotter_part("decoding"))
    found = []
    with create_source(f"dataset:{ds.root}#s10_e01") as src:
        for frame in src.frames():
            found.extend(spotter.push(frame))
    found.extend(spotter.finish())
    everyday = {"walk": "walk", "standUp": "stand_up"}
    truth = {everyday.get(s.label, s.label): (s.start, s.end) for s in ds.segments
             if s.id == "s10_e01"}

    def best_iou(label: str, span: tuple[int, int]) -> float:
        ious = [(min(d.seq_end, span[1]) - max(d.seq_start, span[0])) /
                (max(d.seq_end, span[1]) - min(d.seq_start, span[0]))
                for d in found if d.label == label]
        return max(ious, default=0.0)

    assert best_iou("walk", truth["walk"]) > 0.3
    assert best_iou("stand_up", truth["stand_up"]) > 0.3
    ends = [d.t_end_ns for d in found]
    starts = [d.t_start_ns for d in found]
    assert all(s2 >= e1 for e1, s2 in zip(ends, starts[1:], strict=False))


def test_record_real_dataset_sequence_and_count_frames(cli: Cli, msr: Imported, tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    _, ds = msr
    out = tmp_path / "x.mcap"
    assert cli(["record", "--source", f"dataset:{ds.root}#a01_s01_e01", "--out", str(out),
                "--no-progress"]) == 0
    capsys.readouterr()
    assert cli(["capture", "info", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["frames"] == ds.joints("a01_s01_e01").shape[0]
    assert info["complete"] is True


def test_shipped_model_manifest_and_checksum(tmp_path: Path,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    entry = models.entry("recogniser_everyday")
    assert entry["joint_set"] == "canonical15" and len(entry["sha256"]) == 64
    model = load_default_model().recogniser
    assert model.joint_set == "canonical15"
    assert sorted(model.classes_.tolist()) == sorted(entry["classes"])
    # a corrupted copy is refused with the file name and the way out
    copy = tmp_path / "models"
    shutil.copytree(models.folder(), copy)
    path = copy / entry["file"]
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    monkeypatch.setattr(models, "folder", lambda: copy)
    with pytest.raises(models.ArtifactError, match="corrupted"):
        models.path("recogniser_everyday")
    with pytest.raises(models.ArtifactError, match="no model 'nope'"):
        models.path("nope")


def test_edge_calibrate_prints_help(capsys: pytest.CaptureFixture[str]) -> None:
    from calibration.cli import main

    assert main([]) == 0
    assert "edge-calibrate" in capsys.readouterr().out


def test_devices_lists_or_explains(cli: Cli, capsys: pytest.CaptureFixture[str]) -> None:
    rc = cli(["devices", "--json"])
    captured = capsys.readouterr()
    if rc == 0:
        assert isinstance(json.loads(captured.out), list)
    else:  # no libusb on this machine: the message names the package to install
        assert "libusb-1.0-0" in captured.err


def test_joint_arrays_are_untouched_by_replay(msr: Imported) -> None:
    _, ds = msr
    with create_source(f"dataset:{ds.root}#a02_s01_e01") as src:
        got = np.stack([f.skeletons[0].joints_m for f in src.frames()])
    np.testing.assert_array_equal(got, ds.joints("a02_s01_e01"))
