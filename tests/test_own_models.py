"""What a user brings: a model made with ``edge-app train`` deploys as it is (durations for the
spotters, the decoding spotter's stream model from its continuous recordings, or from
synthetic streams chained from the segments for a model of segments only), a bare capture
path is
``replay:``, a model that cannot take the source's skeletons is refused in one line, and a
recognition thread that crashes makes the process exit non-zero."""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import Imported
from helpers import ListSource, make_frames

from edge_app import modelfile
from edge_app.config import Config
from edge_app.data import sample_capture
from edge_app.events.jsonl import JsonlSink
from edge_app.runtime import FrameContext, Runtime
from edge_app.runtime.build import make_spotter
from edge_app.runtime.stages import Added
from edge_app.spotting import DecodingSpotter

Cli = Callable[[Sequence[str]], int]


def _actions(out: str) -> list[str]:
    return [ln for ln in out.splitlines() if "(confidence" in ln]


def test_a_model_trained_on_segments_only_decodes_synthetic_streams(
        cli: Cli, kard: Imported, tmp_path: Path, capsys: pytest.CaptureFixture[str],
        small_segments_only_training: dict[str, Any]) -> None:
    """KARD has no continuous recordings: ``--spotter auto`` trains the decoding spotter on
    synthetic streams chained from the segments (three subjects, four actions; smaller pools,
    10 Hz, the tuner on 10 of the streams instead of 60 within 20 s of each: all of KARD at
    the real settings takes about 20 minutes), the model records its durations and objects
    and the training data's digest, and the runtime runs it: through the contact path it finds
    the sample's drink with its cup (subject 10: a person the model never saw)."""
    _, ds = kard
    model = tmp_path / "kard.npz"
    classes = {"drink", "walk", "phone_call", "sit_down"}
    assert cli(["train", str(ds.root), "--out", str(model), "--variant", "eigenjoints",
                "--classes", ",".join(sorted(classes)),
                "--exclude-subjects", ",".join(str(s) for s in range(4, 11)),
                "--no-progress"]) == 0
    assert "spotter: decoding (trained on synthetic streams" in capsys.readouterr().out
    trained = modelfile.load(model)
    m = trained.recogniser
    assert trained.spotter is not None and trained.spotter.kind == "decoding"
    prov = trained.provenance.training
    assert prov["spotter"] == "decoding"
    assert prov["spotter_training"]["trained_on"] == "synthetic streams"
    assert prov["spotter_training"]["settings"] == small_segments_only_training
    assert prov["excluded_subjects"] == [str(s) for s in sorted(range(4, 11), key=str)]
    with np.load(model) as z:
        assert any(k.startswith("spotter.") for k in z.files)
    assert trained.provenance.data_sha256 is not None and trained.provenance.recipe is None
    assert set(m.train_durations_s_) == classes
    assert m.train_durations_s_["drink"] > 0.5 and "cup" in m.object_actions_
    assert isinstance(make_spotter(Config(), trained), DecodingSpotter)
    assert cli(["--replay", str(sample_capture()), "--model", str(model)]) == 0
    acts = _actions(capsys.readouterr().out)
    assert any(" drink " in a and "with cup" in a for a in acts), acts


def test_a_model_trained_on_continuous_recordings_decodes_the_stream(
        cli: Cli, utk: Imported, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """UTKinect recordings of two subjects: the decoding spotter's stream model is trained on
    them and kept in the file's spotter section, and the runtime decodes the shipped UTKinect
    sample (subject 10, never seen) into actions."""
    _, ds = utk
    model = tmp_path / "utk.npz"
    held = ",".join(str(s) for s in range(3, 11))
    assert cli(["train", str(ds.root), "--out", str(model), "--variant", "eigenjoints",
                "--exclude-subjects", held, "--no-progress"]) == 0
    assert "spotter: decoding (trained on recordings" in capsys.readouterr().out
    trained = modelfile.load(model)
    assert trained.spotter is not None and trained.spotter.kind == "decoding"
    assert trained.recogniser.n_background_ > 0
    assert json.loads(json.dumps(trained.provenance.training))["spotter"] == "decoding"
    assert cli(["--replay", str(sample_capture("sample_utkinect.mcap")), "--model",
                str(model)]) == 0
    assert len(_actions(capsys.readouterr().out)) >= 3


def test_a_retired_spotter_is_refused_in_one_line(
        cli: Cli, kard: Imported, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``--spotter proposals`` / ``voting``: one line naming what replaced it, before any
    training (exit 2, argparse's usage error)."""
    _, ds = kard
    for name in ("proposals", "voting"):
        with pytest.raises(SystemExit) as stop:
            cli(["train", str(ds.root), "--out", str(tmp_path / "m.npz"), "--spotter",
                 name, "--classes", "drink,walk", "--no-progress"])
        err = capsys.readouterr().err
        assert stop.value.code == 2 and len(err.strip().splitlines()) == 1, err
        assert f"argument --spotter: spotter {name!r} was retired (issue 24: the decoding " \
               f"spotter" in err and "use 'decoding'" in err


def test_a_bare_capture_path_is_replay(cli: Cli, tmp_path: Path) -> None:
    """Same frames, lossless, same events as replay:PATH."""
    sample = str(sample_capture())
    runs = {}
    for uri in (sample, f"replay:{sample}"):
        ev, st = tmp_path / f"{len(runs)}.jsonl", tmp_path / f"{len(runs)}.json"
        assert cli(["run", "--source", uri, "--events", str(ev), "--stats", str(st)]) == 0
        stats = json.loads(st.read_text())
        events = [json.loads(line) for line in ev.read_text().splitlines()]
        runs[uri] = (stats["frames"], stats["dropped"],
                     [(e["type"], e.get("label"), e.get("object"), e.get("seq_start"))
                      for e in events if e["type"] != "heartbeat"])
    assert runs[sample] == runs[f"replay:{sample}"]
    assert runs[sample][:2] == (224, 0)


def test_a_model_of_another_joint_set_is_refused_before_recognition(
        cli: Cli, msr: Imported, tmp_path: Path, capsys: pytest.CaptureFixture[str],
        small_segments_only_training: dict[str, Any]) -> None:
    """An msr20 model (segments only: its decoding spotter at small settings) cannot take the
    sample's kard15 skeletons: one line, exit 1."""
    _, ds = msr
    model = tmp_path / "msr20.npz"
    assert cli(["train", str(ds.root), "--joints", "native", "--classes", "AS1", "--out",
                str(model), "--variant", "eigenjoints", "--no-progress"]) == 0
    capsys.readouterr()
    assert cli(["--replay", str(sample_capture()), "--model", str(model)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "joint set 'msr20'" in err and "--joints canonical15" in err


class _Crash:
    """A deferred stage with a bug: it raises a non-edge-app error on frame 5."""

    name = "recognition"
    deferred = True

    def process(self, ctx: FrameContext) -> Added:
        if ctx.frame.seq == 5:
            raise ValueError("matmul: size 465 is different from 770")
        return Added()

    def finish(self, ctx: FrameContext | None) -> list[object]:
        return []

    def info(self) -> dict[str, object]:
        return {}


def test_a_crashed_recognition_thread_is_a_non_zero_exit(tmp_path: Path) -> None:
    """Whether the crash surfaces while frames still flow (re-raised) or only at shutdown
    (the last frames), the run does not end with status 0: systemd must restart it."""
    rt = Runtime(ListSource(make_frames(6, skeletons=1)), [_Crash()],  # type: ignore[list-item]
                 [JsonlSink(str(tmp_path / "ev.jsonl"))], lossless=True)
    assert rt.run() == 1
    assert rt.thread_errors == {"recognition": 1}
