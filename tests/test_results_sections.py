"""Benchmarks measure to benchmarks/NAME.json and render their RESULTS.md section from it
(issue 24): write_section keeps a section's hand-written text below its KEEP line; the committed
sections are what their committed JSON renders; every renderer, fed a hand-made JSON, writes the
committed section's tables with hand-computed cells."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks import (
    auto_loso,
    capture,
    cluster,
    detector,
    home,
    msr_action3d,
    nw_ucla,
    pitch_per_person,
    runtime,
    sensors,
)
from benchmarks.common import (
    KEEP,
    RESULTS,
    load_results,
    parse_tables,
    previous_run,
    render_section,
    save_results,
    split_section,
    table,
    write_section,
)


def test_a_rewritten_section_keeps_its_hand_written_tail(tmp_path: Path) -> None:
    p = tmp_path / "RESULTS.md"
    p.write_text("# Benchmark results\n\n<!-- BEGIN a -->\nold table\n\n" + KEEP +
                 "\n\nrun notes\n<!-- END a -->\n<!-- BEGIN b -->\nb text\n<!-- END b -->\n")
    write_section("a", "new table\n", p)
    assert p.read_text() == ("# Benchmark results\n\n<!-- BEGIN a -->\nnew table\n\n" + KEEP +
                             "\n\nrun notes\n<!-- END a -->\n<!-- BEGIN b -->\nb text\n"
                             "<!-- END b -->\n")
    write_section("b", "b again", p)  # no KEEP line: replaced whole
    assert p.read_text().endswith("<!-- BEGIN b -->\nb again\n<!-- END b -->\n")
    write_section("c", "c first", p)  # a new section is appended
    assert p.read_text().endswith("\n\n<!-- BEGIN c -->\nc first\n<!-- END c -->\n")


# --- measure -> JSON -> render --------------------------------------------------------------


def test_a_table_reads_back_as_written() -> None:
    rows = [["a", 1, "x / y"], ["b", 2.5, "–"]]
    md = "text\n\n" + table(["name", "n", "cell"], rows) + "\n\nmore\n"
    assert parse_tables(md) == [[["name", "n", "cell"], ["a", "1", "x / y"], ["b", "2.5", "–"]]]


@pytest.mark.parametrize("name,module", [("home", home), ("msr_action3d", msr_action3d),
                                         ("nw_ucla", nw_ucla),
                                         ("pitch_per_person", pitch_per_person),
                                         ("cluster", cluster)])
def test_the_committed_section_is_what_its_committed_json_renders(name: str, module: object
                                                                   ) -> None:
    """RESULTS.md holds what ``--render`` makes of the committed JSON (twice the same): nothing
    was edited by hand above the KEEP line; the hand-written conclusions sit below it."""
    rendered, kept = split_section(name, RESULTS.read_text())
    text = module.render(load_results(name))  # type: ignore[attr-defined]
    assert text.strip() == rendered.strip()
    assert parse_tables(text) == parse_tables(rendered)
    assert kept == "" or kept.startswith(KEEP)
    assert module.render(load_results(name)) == text  # type: ignore[attr-defined]


def run(frames: int, dropped: int, cpu: float, cpf: float, fps: float) -> dict[str, object]:
    """A realtime run's summary as runtime.json keeps it (hand-made figures)."""
    return {"frames": frames, "captured": frames + dropped, "dropped": dropped,
            "drop_ratio": dropped / (frames + dropped), "fps": fps, "cpu_cores": cpu,
            "cpu_ms_per_frame": cpf, "threads_cores": {"processing": 0.2, "detection": 0.1},
            "stages": {"tracking": {"mean_ms": 5.0, "p95_ms": 9.0, "n": frames},
                       "recognition": {"mean_ms": 2.0, "p95_ms": 4.0, "n": frames}},
            "stage_cpu": {"tracking": {"mean_ms": 4.0}}, "stream_s": 20.0,
            "realtime_ratio": 1.0, "loop_latency_s": {"p50": 0.01, "p95": 0.02},
            "event_latency_s": {"n": 2, "p50": 0.4, "p95": 0.5}, "load_1min": 1.5,
            "exit_status": 0,
            "stage_info": {"detection": {"runs": 200, "infer_mean_ms": 17.0,
                                         "cpu_mean_ms": 15.0}}}


def runtime_json() -> dict[str, object]:
    """A hand-made runtime.json: two realtime runs of 'after', one of 'before'."""
    meta = {"command": "python benchmarks/runtime.py --repeat 2", "machine": "2 cores (test)",
            "date": "2026-12-22 00:00 UTC", "commit": "abc1234",
            "load": {"start": [0.5, 0.6, 0.7], "end": [1.0, 1.1, 1.2]}}
    fast = {"before": run(600, 0, 1.6, 23.0, 73.0), "after": run(600, 0, 1.3, 12.0, 113.0)}
    return {"meta": meta, "seconds": 20.0, "repeat": 2, "latency_speed": 1.0, "rss_s": 150.0,
            "variants": ["before", "after"], "before": "before_tree",
            "runs": [["before", run(600, 0, 0.8, 28.0, 30.0)],
                     ["after", run(600, 0, 0.4, 14.0, 30.0)],
                     ["after", run(594, 6, 0.6, 16.0, 29.7)]],
            "alone": {"pose": 7.6, "detector": 13.2},
            "still": {"change": 3.0, "max_age_s": 0.5, "rows": [
                {"capture": "astronaut", "frames": 600, "model_runs": 150, "jump_p95_px": 5.9,
                 "px_mean": 0.0, "px_p95": 0.0, "mm_mean": 0.0, "mm_p95": 0.0,
                 "truth_mm": None, "found_by_one_only": 0}]},
            "profiles": [{"name": "after", "cpu_cores": 0.46, "fps": 30.0, "load_1min": 0.6,
                          "rows": [["processing", 0.14, 185, "track_frame 84 %"]]}],
            "fast": fast, "latency": run(224, 0, 0.4, 14.0, 30.0),
            "latency_utkinect": run(949, 0, 0.03, 1.0, 7.5),
            "rss": {"rc": 0, "stop_s": 0.2, "samples": [[0.0, 250.0], [22.0, 259.0]],
                    "rss_start_mb": 259.0, "rss_end_mb": 265.0, "rss_max_mb": 265.0,
                    "stream_s": 796.0, "frames": 23889, "realtime_ratio": 5.38}}


def test_the_runtime_section_renders_from_a_hand_made_json(tmp_path: Path) -> None:
    res = runtime_json()
    save_results("runtime", res, tmp_path)
    assert json.loads((tmp_path / "runtime.json").read_text()) == res
    (tmp_path / "RESULTS.md").write_text(
        "# Benchmark results\n\n<!-- BEGIN runtime -->\nold\n\n| variant | x |\n|---|---|\n"
        "| before | 1 |\n\n" + KEEP + "\n\nrun notes\n<!-- END runtime -->\n")
    text = render_section("runtime", runtime.render, out_dir=tmp_path)
    tables = parse_tables(text)
    realtime, medians = tables[0], tables[1]
    assert [r[0] for r in realtime[1:]] == ["before", "after", "after"]
    assert realtime[3][1:5] == ["594 / 600", "6 (1.00 %)", "29.7", "**0.6**"]
    assert realtime[3][-1] == "met"  # 1 % dropped at 29.7 fps: the target's edge
    # medians of the two 'after' runs: CPU cores (0.4, 0.6) -> 0.5, ms/frame (14, 16) -> 15
    assert medians[2][:5] == ["after", "2", "0.5", "15", "1.00 %"]
    assert ["MoveNet", "7.6"] in tables[2] and ["detector", "13.2"] in tables[2]
    assert "decoding spotter" in text and "proposal" not in text
    rendered, kept = split_section("runtime", (tmp_path / "RESULTS.md").read_text())
    assert rendered.strip() == text.strip() and kept.endswith("run notes")
    # --render again: the same section, the hand-written tail kept once
    before = (tmp_path / "RESULTS.md").read_text()
    render_section("runtime", runtime.render, out_dir=tmp_path)
    assert (tmp_path / "RESULTS.md").read_text() == before


def test_a_new_runtime_run_keeps_the_table_it_replaces(tmp_path: Path) -> None:
    """What a measuring run does: the old realtime table moves into the hand-written tail."""
    path = tmp_path / "RESULTS.md"
    old = runtime_json()
    write_section("runtime", runtime.render(old), path)
    archive = previous_run("runtime", path, ("| variant",))
    assert archive.startswith("#### Kept from the run before this one")
    assert parse_tables(archive) == parse_tables(runtime.render(old))[:2]  # runs, medians
    new = runtime_json()
    new["meta"]["date"] = "2026-12-23 00:00 UTC"  # type: ignore[index]
    write_section("runtime", runtime.render(new), path, archive=archive)
    rendered, kept = split_section("runtime", path.read_text())
    assert "2026-12-23" in rendered and "- date: 2026-12-22 00:00 UTC" in kept


def test_render_refuses_a_json_without_meta(tmp_path: Path) -> None:
    (tmp_path / "home.json").write_text('{"KARD": {}}\n')
    with pytest.raises(SystemExit, match="did not finish"):
        load_results("home", tmp_path)


META = {"command": "python benchmarks/x.py", "machine": "2 cores (test)",
        "date": "2026-12-22 00:00 UTC", "commit": "abc1234",
        "load": {"start": [0.5, 0.6, 0.7], "end": [1.0, 1.1, 1.2]}}


def auto_loso_json() -> dict[str, object]:
    folds = [{"chosen_variant": v, "seconds": 10.0, "members": m}
             for v, m in (("td", ["td", "co"]), ("co", ["co"]), ("td", ["td"]))]
    return {"meta": META, "reused": False, "datasets": [
        {"key": "kard", "dataset": "KARD", "n_test": 540, "accuracy": 0.998, "folds": folds,
         "wall_s": 884.2, "cpu_s": 430.4, "load": [4.8, 5.5, 5.1]}]}


def capture_json() -> dict[str, object]:
    dec = dict.fromkeys(capture.DECODE_COLUMNS, 1.0)
    wr = dict.fromkeys(capture.WRITE_COLUMNS, 2.0)
    return {"meta": META, "frames": 150, "repeat": 3,
            "decode": {"640x480 astronaut, json": dec}, "write": {"json, png": wr}}


def detector_json() -> dict[str, object]:
    return {"meta": META, "model": "nanodet", "reps": 60, "crop_rounds": 3,
            "images": [{"model": "nanodet", "resize": "letterbox", "threads": 1,
                        "ort_p50_ms": 47.61, "ort_p95_ms": 61.8, "pipeline_p50_ms": 51.9,
                        "pipeline_p95_ms": 66.7, "pipeline_over_shipped": 1.0,
                        "cup_score": 0.284, "cup_box": [171, 22, 413, 265]}],
            "crops": [{"size": 256, "cpu_mean_ms": 11.96, "cpu_p50_ms": 11.0,
                       "cpu_p95_ms": 19.2, "wall_p50_ms": 26.9, "cpu_over_416": 0.41,
                       "cups": 33, "crops": 112}],
            "events": [[416, 4, "–", "object_seen cup t 1.5-1.5 s score 0.1777"]]}


def sensors_json() -> dict[str, object]:
    return {"meta": META, "tracker": {"p50_ms": 7.94, "p95_ms": 8.7, "people": 1},
            "oak": {"backend_p50_ms": 0.124, "library_p50_ms": 0.089, "added_ms": 0.035},
            "openni2": {"error": "TimeoutExpired: 60 s"}}



@pytest.mark.parametrize("name,module,make", [
    ("auto_loso", auto_loso, auto_loso_json), ("capture", capture, capture_json),
    ("detector", detector, detector_json), ("sensors", sensors, sensors_json),
    ("runtime", runtime, runtime_json)])
def test_a_hand_made_json_renders_the_committed_sections_tables(name: str, module: object,
                                                                 make: object) -> None:
    """The sections with no JSON yet: their renderer, fed a hand-made JSON, writes the same
    tables (header rows) as the committed section, and the same text twice."""
    text = module.render(make())  # type: ignore[attr-defined, operator]
    assert module.render(make()) == text  # type: ignore[attr-defined, operator]
    committed = [t[0] for t in parse_tables(split_section(name, RESULTS.read_text())[0])]
    headers = [t[0] for t in parse_tables(text)]
    assert [h for h in committed if h not in headers] == []
    # runtime adds one: the models alone, outside the loop (a sentence of the old findings)
    assert len(set(map(tuple, headers)) - set(map(tuple, committed))) == (name == "runtime")
    assert "- commit: abc1234" in text and "- date: 2026-12-22 00:00 UTC" in text


def test_hand_computed_cells_of_the_small_sections() -> None:
    (_, kard), = [t for t in parse_tables(auto_loso.render(auto_loso_json()))]
    assert kard == ["KARD", "540", "3", "99.8", "`td` ×2, `co` ×1", "1×2, 2×1", "30",
                    "884 / 430", "4.8, 5.5, 5.1"]
    images, crops, _ = parse_tables(detector.render(detector_json()))
    assert images[1][3] == "47.6" and images[1][8] == "0.28"
    assert crops[1][-2:] == ["33 / 112", "met"]  # 11.96 ms mean CPU <= 12
    tracker, backends = parse_tables(sensors.render(sensors_json()))
    assert tracker[1] == ["7.9", "8.7", "≤ 15 ms", "1"]
    assert backends[2][1] == "TimeoutExpired: 60 s"
