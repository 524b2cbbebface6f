"""benchmarks/objects_streams.py and everyday_stream.py render their RESULTS.md sections from a
JSON alone (issue 24 item 7): hand-made measurements, hand-computed cells, the same text twice,
and a re-render keeps the hand-written tail."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks import everyday_stream, objects_streams
from benchmarks.common import KEEP, parse_tables, render_section, save_results, split_section

META = {"command": "python benchmarks/x.py", "machine": "2 cores (test)",
        "date": "2026-12-22 00:00 UTC", "commit": "abc1234",
        "load": {"start": [0.5, 0.6, 0.7], "end": [1.5, 1.1, 1.2]}}


def _score(f1: float, p: float, r: float, lat: float, det: int) -> dict[str, Any]:
    return {"f1": f1, "precision": p, "recall": r, "latency_s": lat, "latency_max_s": 2.5,
            "n_detections": det, "n_ground_truth": 99,
            "f1_at_iou": {"0.1": 0.7, "0.3": 0.65, "0.5": f1, "0.7": 0.3},
            "per_class": {"walk": {"f1": 0.5, "precision": 0.4, "recall": 2 / 3}}}


def objects_json() -> dict[str, Any]:
    dec = {**_score(0.667, 0.726, 0.616, 0.53, 84), "options": {"wait_s": 0.4},
           "f1_at_wait": {"0.25": 0.6557, "0.5": 0.6667}, "bench_wall_s": 108.4,
           "bench_cpu_s": 117.2,
           "per_class": {"walk": {"f1": 0.57, "precision": 0.55, "recall": 0.6},
                         "push": {"f1": 0.63, "precision": 0.67, "recall": 0.6}}}
    lever = {"lever": "chosen", "what": "w", "f1": 0.6876, "precision": 0.73, "recall": 0.65,
             "synthetic_f1": None, "rows": 18431, "cpu_s": 119.6}
    return {"meta": META,
            "object_cue": [{"dataset": "KARD", "samples": 540,
                            "accuracy": [0.99444, 0.99630, 0.99259]}],
            "stream": {"n_frames": 7246, "shipped_spotter": "decoding",
                       "voting": {"selection": [], "wall_s": 3.14,
                                  "score": _score(0.51, 0.76, 0.384, 6.94, 50),
                                  "settings": {"stride_s": 0.5, "min_confidence": 0.3,
                                               "min_votes": 1.2, "min_run": 0.3}},
                       "decoding": dec, "levers": [lever],
                       "per_frame": [["decoding (shipped model)", 2.071, 0.655]]}}


def test_objects_streams_renders_from_a_hand_made_json(tmp_path: Path) -> None:
    res = objects_json()
    text = objects_streams.render(res)
    assert objects_streams.render(res) == text
    cue, spotters, waits, per_class, targets, lev, frame = parse_tables(text)
    assert cue[1] == ["KARD", "540", "99.4", "99.6", "99.3"]
    assert spotters[1][0] == ("voting (stride 0.5 s, min_confidence 0.3, min_votes 1.2, "
                              "min_run 0.3)")
    assert spotters[1][1:5] == ["0.510", "0.760", "0.384", "6.94"] and spotters[1][-2:] == \
        ["3.1", "-"]
    assert spotters[2][0] == "decoding, lag 0.4 s" and spotters[2][-2:] == ["108.4", "117"]
    assert waits[1] == ["decoding", "0.6557", "0.6667", "-"]  # no figure at 1.0 s
    # walk: both spotters; push: the voting spotter has no figure for it
    assert per_class[1:] == [["walk", "0.50 (0.40, 0.67)", "0.57 (0.55, 0.60)"],
                             ["push", "-", "0.63 (0.67, 0.60)"]]
    assert [r[-1] for r in targets[1:]] == ["missed", "met"]  # 0.667 < 0.8; 108 s <= 120 s
    assert lev[1] == ["chosen", "w", "0.688", "0.730", "0.650", "-", "18431", "120"]
    assert frame[1] == ["decoding (shipped model)", "2.07", "0.66"]
    assert "proposal" not in text and "1.5 (2 cores" in text  # the end's 1-minute load


def everyday_json() -> dict[str, Any]:
    row = {"lever": "build", "what": "the build's settings", "inner_f1": 0.61666,
           "precision": 0.669, "recall": 0.5724, "rows": 37398, "spot_ms_per_frame": 1.137,
           "wall_s": 531.6, "held_out": {"f1": 0.63158, "n_detections": 19, "n_actions": 19}}
    return {"meta": META, "recipe": "models/recipes/recogniser_everyday.yaml",
            "held_out_subjects": ["10"], "rows": [row]}


def test_everyday_stream_renders_and_keeps_its_tail(tmp_path: Path) -> None:
    res = everyday_json()
    save_results("everyday_stream", res, tmp_path)
    (tmp_path / "RESULTS.md").write_text(
        "# Benchmark results\n\n<!-- BEGIN everyday_stream -->\nold\n\n" + KEEP +
        "\n\nthe decision\n<!-- END everyday_stream -->\n")
    text = render_section("everyday_stream", everyday_stream.render, out_dir=tmp_path)
    (table,) = parse_tables(text)
    assert table[1] == ["build", "the build's settings", "0.617", "0.669", "0.572",
                        "0.632 (19 / 19)", "37398", "1.14", "532"]
    assert "models/recipes/recogniser_everyday.yaml" in text and "subject 10" in text
    before = (tmp_path / "RESULTS.md").read_text()
    rendered, kept = split_section("everyday_stream", before)
    assert rendered.strip() == text.strip() and kept.endswith("the decision")
    render_section("everyday_stream", everyday_stream.render, out_dir=tmp_path)
    assert (tmp_path / "RESULTS.md").read_text() == before


def test_the_recipe_settings_sit_on_the_chosen_ones() -> None:
    """What edge-app train --recipe trains with: CHOSEN, the recipe's pool options merged."""
    from edge_app.commands.recipe import read_recipe
    from edge_app.spotting.stream_training import CHOSEN

    opt = everyday_stream.recipe_training(read_recipe(everyday_stream.RECIPE))
    assert (opt.pools.class_rows, opt.pools.background_rows, opt.pools.compress) == \
        (3000, 3000, "random")
    assert opt.pools.search == CHOSEN.pools.search == "hnsw"  # kept from CHOSEN
    assert opt.tune_synthetic == 60 and opt.verifier and opt.synthetic_per_subject == 2
