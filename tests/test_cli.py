"""The command line (issue 28): ``--replay``'s capture anywhere on the line, no ``Broken pipe``
error, help without reStructuredText markup, ``--out`` checked before work, one detection
threshold, evaluate's progress with a total that does not grow."""

from __future__ import annotations

import re
import subprocess
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pytest
from conftest import Imported

from edge_app.cli import _SUBCOMMANDS, build_parser, replay_path_first
from edge_app.config import DetectionConfig
from edge_app.data import sample_capture

Cli = Callable[[Sequence[str]], int]
COMMANDS = [m.rsplit(".", 1)[1].replace("_", "-") for m in _SUBCOMMANDS]


@pytest.mark.parametrize(("argv", "expected"), [
    (["--replay", "--realtime", "x.mcap"], ["--replay", "x.mcap", "--realtime"]),
    (["--realtime", "--replay", "--loop", "x.mcap", "-v"],
     ["--realtime", "--replay", "x.mcap", "--loop", "-v"]),
    (["--replay", "--config", "c.yaml", "x.mcap"], ["--replay", "x.mcap", "--config", "c.yaml"]),
    (["--replay", "x.mcap", "--realtime"], ["--replay", "x.mcap", "--realtime"]),
    (["--replay", "--realtime"], ["--replay", "--realtime"]),  # the shipped sample
    (["--replay", "-v", "capture", "info", "x.mcap"], ["--replay", "-v", "capture", "info",
                                                      "x.mcap"]),  # a subcommand: left alone
])
def test_replay_capture_anywhere_on_the_line(argv: list[str], expected: list[str]) -> None:
    assert replay_path_first(argv, COMMANDS) == expected


def test_replay_realtime_then_the_capture_parses_and_runs(
        cli: Cli, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    args = build_parser().parse_args(replay_path_first(["--replay", "--realtime", "x.mcap"],
                                                       COMMANDS))
    assert args.replay == "x.mcap" and args.realtime and args.command is None
    missing = tmp_path / "gone.mcap"
    assert cli(["--replay", "--realtime", str(missing)]) == 1
    err = capsys.readouterr().err
    assert err == f"edge-app: error: capture {missing} does not exist; record one with " \
                  "'edge-app record'\n"


def test_a_closed_pipe_ends_quietly() -> None:
    """``capture info X | head -1``: the reader is gone before edge-app writes; no error line
    (it was ``edge-app: error: : Broken pipe``), status 141 as for SIGPIPE."""
    proc = subprocess.Popen([sys.executable, "-m", "edge_app.cli", "capture", "info",
                             str(sample_capture())], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 141 and err == ""
    head = subprocess.run(f"{sys.executable} -m edge_app.cli capture info "
                          f"{sample_capture()} | head -1", shell=True, capture_output=True,
                          text=True, timeout=60)
    assert head.stdout.startswith(f"{sample_capture()}: 224 frames") and head.stderr == ""


@pytest.mark.parametrize("argv", [["record"], ["capture"], ["capture", "concat"], ["config"],
                                  ["config", "check"], ["run"], ["evaluate"], ["detect"]])
def test_help_is_plain_text(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        build_parser().parse_args([*argv, "--help"])
    text = capsys.readouterr().out
    assert "``" not in text and ":func:" not in text, text


def test_train_refuses_a_missing_out_folder_before_any_work(
        cli: Cli, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "missing" / "m.npz"
    # the dataset does not exist either: the --out check comes first
    assert cli(["train", str(tmp_path / "no-dataset"), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert err == f"edge-app: error: --out {out}: folder {out.parent} does not exist; create " \
                  "it or choose another --out\n"


def test_detect_uses_the_loops_threshold(cli: Cli, tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    """One default: the config's detection.min_score (0.4), or --config's; a grey image has
    nothing above it and the command says which threshold it used."""
    import cv2

    image = tmp_path / "grey.png"
    cv2.imwrite(str(image), np.full((240, 320, 3), 128, np.uint8))
    assert DetectionConfig().min_score == 0.4
    assert cli(["detect", str(image)]) == 0
    assert "nothing above score 0.4 among" in capsys.readouterr().out
    cfg = tmp_path / "c.yaml"
    cfg.write_text("detection: {min_score: 0.7}\n")
    assert cli(["detect", str(image), "--config", str(cfg)]) == 0
    assert "nothing above score 0.7 among" in capsys.readouterr().out
    assert cli(["detect", str(image), "--min-score", "0.9", "--config", str(cfg)]) == 0
    assert "nothing above score 0.9 among" in capsys.readouterr().out


def test_evaluate_progress_has_a_fixed_total_and_plain_lines(
        cli: Cli, florence: Imported, capsys: pytest.CaptureFixture[str]) -> None:
    """stderr is not a terminal here: plain lines, every one with the same total (the 10
    folds of leave-one-subject-out on Florence), the last at 10/10; and a note that this is
    not the model 'train' makes by default."""
    _, ds = florence
    assert cli(["evaluate", str(ds.root), "--protocol", "loso", "--variant", "eigenjoints"]) == 0
    err = capsys.readouterr().err
    lines = re.findall(r"^evaluate: (\d+)/(\d+) fold", err, re.M)
    assert lines and {t for _, t in lines} == {"10"}, err
    assert lines[-1] == ("10", "10")
    assert [int(n) for n, _ in lines] == sorted(int(n) for n, _ in lines)
    assert "note: this measures eigenjoints in joint set" in err
    assert "--variant auto --joints canonical15" in err
