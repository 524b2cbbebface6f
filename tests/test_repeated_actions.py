"""The same drink four times is four drinks (issue 17): the shipped sample written four times in
a row by ``edge-app capture concat`` gives exactly one drink with its cup inside each pass, one
contact start/end pair per pass, and nothing else but the object seen; the UTKinect sample
twice gives its actions twice."""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from pathlib import Path

import pytest

from edge_app.data import sample_capture

Cli = Callable[[Sequence[str]], int]


def _events(path: Path) -> list[dict[str, object]]:
    return [e for e in (json.loads(x) for x in path.read_text().splitlines())
            if e["type"] != "heartbeat"]


def test_the_sample_four_times_is_four_drinks_with_cup(cli: Cli, tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]
                                                        ) -> None:
    x4, ev = tmp_path / "x4.mcap", tmp_path / "ev.jsonl"
    assert cli(["capture", "concat", str(sample_capture()), "--times", "4", "--out",
                str(x4)]) == 0
    capsys.readouterr()
    assert cli(["--replay", str(x4), "--events", str(ev)]) == 0
    out = capsys.readouterr().out
    events = _events(ev)
    drinks = [e for e in events if e["type"] == "action"]
    assert [(e["label"], e["object"]) for e in drinks] == [("drink", "cup")] * 4, out
    passes = [int(e["seq_start"]) // 224 for e in drinks]  # type: ignore[call-overload]
    assert passes == [0, 1, 2, 3]
    assert all(int(e["seq_end"]) // 224 == p  # type: ignore[call-overload]
               for e, p in zip(drinks, passes, strict=True))
    types = [e["type"] for e in events]
    assert types.count("contact_start") == 4 and types.count("contact_end") == 4
    assert set(types) == {"object_seen", "contact_start", "contact_end", "action"}
    # each contact event's span is its own contact's: starts and ends in order, in its pass
    spans = [(int(e["t_start_ns"]), e["type"]) for e in events  # type: ignore[call-overload]
             if str(e["type"]).startswith("contact")]
    assert [t for _, t in spans] == ["contact_start", "contact_end"] * 4
    assert [t for t, _ in spans] == sorted(t for t, _ in spans)
    assert out.count("with cup") == 4


def test_the_utkinect_sample_twice_gives_its_actions_twice(cli: Cli, tmp_path: Path) -> None:
    """As many actions in the second pass as in the first (the first pass of the doubled stream
    is the sample's own replay: the spotter is causal), none across the join, and the same
    labels but for the odd window: the proposal windows' stride grid meets the second pass's
    frames at another phase (949 frames of 7.5 Hz are not a whole number of 0.25 s strides)."""
    utk = sample_capture("sample_utkinect.mcap")
    x2, ev = tmp_path / "x2.mcap", tmp_path / "ev.jsonl"
    assert cli(["capture", "concat", str(utk), "--times", "2", "--out", str(x2)]) == 0
    assert cli(["--replay", str(x2), "--events", str(ev)]) == 0
    acts = [e for e in _events(ev) if e["type"] == "action"]
    first = [str(e["label"]) for e in acts if int(e["seq_end"]) < 949]  # type: ignore[call-overload]
    second = [str(e["label"]) for e in acts if int(e["seq_start"]) >= 949]  # type: ignore[call-overload]
    assert len(first) >= 10 and len(first) + len(second) == len(acts)  # none across the join
    assert len(second) == len(first)
    same = sum(a == b for a, b in zip(first, second, strict=True))
    assert same >= 0.75 * len(first), (first, second)
