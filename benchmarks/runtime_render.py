"""Rendering of the runtime section from runtime.json alone (benchmarks/runtime.py measures):
the realtime runs and their medians, the keypoint-reuse accuracy, the profile, as fast as
possible, event latency and memory. What the figures mean is the section's hand-written text."""

from __future__ import annotations

from typing import Any

import numpy as np

from benchmarks.common import fmt_load, stamp_md, table


def met(r: dict[str, Any]) -> bool:
    """The issue's target: the camera's 30 fps kept with at most 1 % of frames dropped."""
    return bool((r["drop_ratio"] or 0) <= 0.01 and r["fps"] >= 29.5)


def stage_rows(s: dict[str, Any]) -> list[list[object]]:
    cpu = s.get("stage_cpu", {})
    return [[name, v["mean_ms"], v["p95_ms"], cpu.get(name, {}).get("mean_ms", "–"), v["n"]]
            for name, v in s["stages"].items()]


def still_table(rows: list[dict[str, Any]]) -> list[list[object]]:
    """The rows of :func:`still_rows` as table cells."""
    return [[r["capture"], r["frames"],
             f"{r['model_runs']} ({100 * r['model_runs'] / max(r['frames'], 1):.0f} %)",
             f"{r['jump_p95_px']:.1f}", f"{r['px_mean']:.2f} / {r['px_p95']:.2f}",
             f"{r['mm_mean']:.1f} / {r['mm_p95']:.1f}",
             (f"{r['truth_mm']['every']:.0f} / {r['truth_mm']['still']:.0f}"
              if r["truth_mm"] else "– (no recorded skeleton)"), r["found_by_one_only"]]
            for r in rows]


def fmt_threads(tc: dict[str, float]) -> str:
    short = {"processing": "proc", "recognition": "recog", "detection": "det",
             "capture": "capture", "cpu sampler": "sampler"}
    return ", ".join(f"{short.get(k, k)} {v:.2f}" for k, v in tc.items() if v >= 0.005)


def det_cell(r: dict[str, Any], key: str) -> object:
    return r["stage_info"].get("detection", {}).get(key, "–")


def realtime_rows(runs: list[tuple[str, dict[str, Any]]]) -> list[list[object]]:
    rows = []
    for name, r in runs:
        det = r["stage_info"].get("detection", {})
        trk, trk_cpu = r["stages"].get("tracking", {}), r["stage_cpu"].get("tracking", {})
        rows.append([
            name, f"{r['frames']} / {r['captured']}",
            f"{r['dropped']} ({100 * (r['drop_ratio'] or 0):.2f} %)", r["fps"],
            f"**{r['cpu_cores']}**", r["cpu_ms_per_frame"], fmt_threads(r["threads_cores"]),
            f"{trk.get('mean_ms', '–')} / {trk_cpu.get('mean_ms', '–')}",
            f"{det.get('runs', 0) / max(r['stream_s'], 1e-9):.1f}",
            f"{det.get('infer_mean_ms', '–')} / {det.get('cpu_mean_ms', '–')}",
            r["loop_latency_s"]["p95"], r["load_1min"],
            ("met" if met(r) else "NOT met") + (f" (exit {r['exit_status']}: "
                                                "recognition backlog not drained in 10 s)"
                                                if r.get("exit_status") else "")])
    return rows


def median_rows(runs: list[tuple[str, dict[str, Any]]], names: list[str]) -> list[list[object]]:
    rows = []
    for name in names:
        rs = [r for n, r in runs if n == name]
        if not rs:
            continue

        def med(f: Any, rs: list[dict[str, Any]] = rs) -> str:
            vals = [v for v in (f(r) for r in rs) if isinstance(v, int | float)]
            return f"{float(np.median(vals)):.3g}" if vals else "–"

        rows.append([name, len(rs), med(lambda r: r["cpu_cores"]),
                     med(lambda r: r["cpu_ms_per_frame"]),
                     f"{max(100 * (r['drop_ratio'] or 0) for r in rs):.2f} %",
                     med(lambda r: r["stages"].get("tracking", {}).get("mean_ms")),
                     med(lambda r: r["stage_cpu"].get("tracking", {}).get("mean_ms")),
                     med(lambda r: det_cell(r, "infer_mean_ms")),
                     med(lambda r: det_cell(r, "cpu_mean_ms")),
                     f"{sum(met(r) for r in rs)} / {len(rs)}"])
    return rows


def side_by_side(a: dict[str, Any] | None, b: dict[str, Any]) -> list[list[object]]:
    rows = []
    for name, v in b["stages"].items():
        old = (a or {}).get("stages", {}).get(name, {})
        rows.append([name, old.get("mean_ms", "–"), old.get("p95_ms", "–"), v["mean_ms"],
                     v["p95_ms"], b["stage_cpu"].get(name, {}).get("mean_ms", "–")])
    return rows


REALTIME_TEXT = (
    "{seconds:.0f} s capture (scikit-image astronaut on a 2 m depth plane, JPEG color, no "
    "recorded skeletons; protobuf, and JSON for the checkout before, which reads only JSON); "
    "latest-wins capture queue of 4 frames. Each run is a fresh process; the variants run "
    "interleaved ({variants}) so that a busy minute of this shared machine hits them alike. "
    "**CPU cores**: the process's user + system time over the run's wall time (2 cores = 2.0); "
    "CPU ms / frame: the same per processed frame; per-thread: CPU cores of each thread from "
    "/proc/self/task/*/stat (proc = the processing thread: tracking, contact, the loop; det = "
    "the detection worker; recog = recognition + monitor; capture = replay decoding). Tracking: "
    "mean ms per frame, wall / CPU of the processing thread; detector: per run (one hand crop), "
    "wall / CPU of the worker ('–': the code before had no CPU figure). 'before' = {before}; "
    "'after' = this tree's defaults (MoveNet's keypoints reused while the image is still, hand "
    "crops at 256, detection at rate_hz); 'after, MoveNet on every frame' = "
    "tracking.still_change 0 (the issue's 'pose on every frame'); 'after, detection idle at 3 "
    "Hz' = detection.idle_rate_hz 3 (nothing near the astronaut's hands, so 3 Hz); 'after, "
    "OpenCV pool at its default' and 'after, every pool at 2 threads' are the thread-budget A/B "
    "against the budget's defaults (every pool 1; the second overrides the budget's check with "
    "threads.cores 8 to show what the libraries' own defaults on two cores cost).")


def realtime_md(res: dict[str, Any]) -> list[str]:
    """Section 1: every realtime run, the medians per variant, the models alone, stage times."""
    runs = [(n, r) for n, r in res["runs"]]
    first = {name: next(r for n_, r in runs if n_ == name) for name in res["variants"]}
    before = f"the checkout {res['before']}" if res["before"] else "not run"
    alone = res["alone"]
    return [
        "### 1. 640x480 RGB-D replay with --realtime (30 fps), tracking every frame, "
        "detection at 10 Hz", "",
        REALTIME_TEXT.format(seconds=res["seconds"], variants=", ".join(res["variants"]),
                             before=before), "",
        table(["variant", "processed / captured", "dropped", "fps", "CPU cores",
               "CPU ms / frame", "per-thread CPU cores", "tracking ms wall / CPU",
               "detector runs / s", "detector ms per run wall / CPU", "loop latency p95 s",
               "load 1 min", "target 30 fps, <= 1 % dropped"], realtime_rows(runs)), "",
        "Medians per variant:", "",
        table(["variant", "runs", "CPU cores", "CPU ms / frame", "dropped max",
               "tracking ms wall", "tracking ms CPU", "detector ms wall", "detector ms CPU",
               "target met"], median_rows(runs, res["variants"])), "",
        "The models alone, outside the loop (one thread, CPU ms, median of 30 calls): MoveNet "
        "on the capture's first frame; the detector on a 256 px crop of it at its hand input "
        "(256):", "",
        table(["model", "CPU ms"], [["MoveNet", f"{alone['pose']:.1f}"],
                                    ["detector", f"{alone['detector']:.1f}"]]), "",
        "Stage times per frame, first run of each (wall ms in the loop; the inline stages' CPU "
        "ms of the processing thread; recognition runs on its own thread):", "",
        table(["stage", "before mean ms", "before p95 ms", "after mean ms", "after p95 ms",
               "after CPU mean ms"], side_by_side(first.get("before"), first["after"])), ""]


def still_md(still: dict[str, Any]) -> list[str]:
    return [
        "### Pose keypoints reused while the image is still: the accuracy cost", "",
        f"`tracking.still_change` = {still['change']} grey levels (8x8 cells of the model's "
        f"input), `tracking.still_max_age_s` = {still['max_age_s']} s (the defaults) against "
        "the same tracker running MoveNet on every frame, frame by frame (one process, no "
        "timing). Every frame still gets its skeleton, lifted with its own depth and "
        "smoothed. 2D: pixels between the two trackers' keypoints (those MoveNet gives "
        "≥ 0.3 confidence); 3D: their joints after lifting and smoothing; against the "
        "recorded skeleton: mean 3D error of each tracker's canonical15 joints (every frame / "
        "reused), where the capture has one. Where MoveNet is unsteady (its own keypoints jump "
        "from frame to frame: the every-frame tracker's p95 jump), the two trackers differ by "
        "that jitter, and the error against the recorded skeleton is the figure that "
        "counts.", "",
        table(["capture", "frames", "model runs", "every-frame jump p95 px",
               "2D px mean / p95", "3D mm mean / p95",
               "vs recorded skeleton mm (every / reused)", "person found by one only"],
              still_table(still["rows"])), ""]


def profile_md(profiles: list[dict[str, Any]]) -> list[str]:
    if not profiles:
        return []
    out = ["### Profile: where the CPU goes", "",
           "One realtime run per tree under `py-spy record --threads --rate 50` (Python "
           "stacks; a thread's native work — ONNX Runtime, OpenCV, base64 — is counted "
           "in the Python frame that called it); per thread: its CPU cores (/proc) and "
           "the functions on its stack in that share of its busy samples (waits left "
           "out; nested functions overlap).", ""]
    for pr in profiles:
        out += [f"{pr['name']}: {pr['cpu_cores']} CPU cores, {pr['fps']} fps, load "
                f"{pr['load_1min']}", "",
                table(["thread", "CPU cores", "busy samples", "on its stack"], pr["rows"]), ""]
    return out


def fast_md(fast: dict[str, Any]) -> list[str]:
    f = fast.values()
    rows = [["ratio to real time", *(f"{x['realtime_ratio']}x" for x in f)],
            ["fps", *(x["fps"] for x in f)],
            ["CPU cores", *(x["cpu_cores"] for x in f)],
            ["CPU ms / frame", *(x["cpu_ms_per_frame"] for x in f)],
            ["per-thread CPU cores", *(fmt_threads(x["threads_cores"]) for x in f)],
            ["dropped (lossless replay)", *(x["dropped"] for x in f)]]
    return ["### 2. Same capture as fast as possible", "",
            table(["figure", *fast], rows), "",
            table(["stage", "mean ms", "p95 ms", "CPU mean ms", "n"], stage_rows(fast["after"])),
            ""]


def latency_rows(lat: dict[str, Any], loop: bool) -> list[list[object]]:
    ev, rec = lat["event_latency_s"], lat["stages"]["recognition"]
    rows: list[list[object]] = [["action events", ev["n"]], ["latency p50", f"{ev['p50']} s"],
                                ["latency p95", f"{ev['p95']} s"]]
    if loop:
        rows.append(["of which the loop (frame that produced the event captured → event) "
                     "p50 / p95", f"{lat['loop_latency_s']['p50']} / "
                     f"{lat['loop_latency_s']['p95']} s"])
    return [*rows, ["recognition stage mean / p95", f"{rec['mean_ms']} / {rec['p95_ms']} ms"],
            ["CPU cores", lat["cpu_cores"]], ["dropped", lat["dropped"]]]


def latency_md(res: dict[str, Any]) -> list[str]:
    """Section 3: event latency on the shipped samples (the drink; UTKinect's actions)."""
    return [
        f"### 3. Event latency (shipped sample, --realtime, speed {res['latency_speed']})", "",
        "From the host time the frame at an action's segment end was captured to the action "
        "event being emitted. The sample's drink is segmented by the hand-cup contact (its "
        "event follows the end of the contact segment); the loop's own part is the second "
        "figure.", "",
        table(["figure", "value"], latency_rows(res["latency"], loop=True)), "",
        "Object-free actions (the decoding spotter: an action's event comes the decoder's lag "
        "after its decoded end): the shipped UTKinect sample "
        "(`edge_app/data/sample_utkinect.mcap`, subject 10, skeletons at 7.5 Hz), same "
        "command:", "",
        table(["figure", "value"], latency_rows(res["latency_utkinect"], loop=False)), ""]


def rss_md(res: dict[str, Any]) -> list[str]:
    rss = res["rss"]
    return [
        f"### 4. Memory over a looped replay ({res['rss_s']:.0f} s wall"
        f"{'' if res['rss_s'] >= 3600 else ', scaled down from an hour'})", "",
        table(["figure", "value"], [
            ["stream time replayed", f"{rss['stream_s']:.0f} s ({rss['frames']} frames, "
             f"{rss['realtime_ratio']}x real time)"],
            ["RSS after 20 s warm-up", f"{rss['rss_start_mb']:.0f} MiB"],
            ["RSS at the end", f"{rss['rss_end_mb']:.0f} MiB"],
            ["RSS max", f"{rss['rss_max_mb']:.0f} MiB"],
            ["SIGTERM → exit", f"{rss['stop_s']:.1f} s, exit status {rss['rc']}"]]), "",
        "![RSS over the looped replay](figures/rss.png)", ""]


def render(res: dict[str, Any]) -> str:
    """The section from runtime.json alone; what the figures mean is in its hand-written tail."""
    load = res["meta"]["load"]
    md = ["## Runtime loop (issues 6 and 16)", "", stamp_md(res["meta"]),
          f"- load average (1/5/15 min) at start {fmt_load(load['start'])}, at end "
          f"{fmt_load(load['end'])}: the machine was shared with other work, so these figures "
          "are upper bounds for an idle robot computer; compare the variants of one run with "
          "each other (ratios), not with a run on another day", "",
          *realtime_md(res)]
    if "rss" in res:  # not an --only-realtime run
        md += [*still_md(res["still"]), *profile_md(res["profiles"]), *fast_md(res["fast"]),
               *latency_md(res), *rss_md(res)]
    return "\n".join(md)
