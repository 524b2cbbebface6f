"""Runtime benchmark (issues 6 and 16), written to the "runtime" section of RESULTS.md.

1. A 640x480 RGB-D capture (scikit-image's astronaut photo, a real person, on a flat depth
   plane at 2 m; no recorded skeletons, so the tracker runs on every frame) replayed with
   --realtime at 30 fps, pose tracking on every frame, detection at 10 Hz: fps, drops, CPU
   cores (user + system time over wall), CPU ms per frame, per-thread CPU (/proc/self/task),
   stage times wall and CPU. Each run is a fresh process; variants run interleaved: the code
   before a change (``--before-tree``: another checkout, e.g. ``git archive COMMIT | tar -x -C
   DIR``), this tree's defaults, MoveNet on every frame (no reuse while still), detection at an
   idle rate away from objects, and the thread-budget A/B (OpenCV's pool at its own default;
   every pool at 2 threads).
2. Pose keypoints reused while still: the accuracy cost (astronaut capture, shipped sample).
3. Where the CPU goes: one run per tree under py-spy (``pip install py-spy``; ``--no-profile``
   to skip), per thread.
4. The same capture as fast as possible: ratio to real time.
5. Event latency on the shipped sample replayed in real time: from the capture of the frame
   that ends an action's segment to the action event (p50/p95).
6. Memory: the shipped sample looped as fast as possible in a subprocess (`edge-app --replay
   --loop`), RSS sampled from /proc for --rss-s wall seconds (3600: an hour).

    .venv/bin/python benchmarks/runtime.py [--seconds 20] [--rss-s 3600] [--repeat 3]
        [--before-tree DIR] [--no-budget-ab] [--no-profile] [--only-realtime] [--no-write]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.common import ROOT, log, stamp, table, write_section


def make_capture(path: Path, seconds: float, fps: float = 30.0,
                 encoding: str = "protobuf") -> int:
    import cv2
    import skimage.data

    from drivers.capture import CaptureWriter
    from drivers.types import Frame, Intrinsics

    person = cv2.cvtColor(skimage.data.astronaut(), cv2.COLOR_RGB2BGR)
    color = np.zeros((480, 640, 3), np.uint8)
    color[:, 80:560] = cv2.resize(person, (480, 480))
    depth = np.full((480, 640), 2000, np.uint16)
    k = Intrinsics(fx=525.0, fy=525.0, cx=319.5, cy=239.5, width=640, height=480)
    n = int(seconds * fps)
    t0 = 1_700_000_000_000_000_000
    period = int(1e9 / fps)
    rng = np.random.default_rng(0)
    with CaptureWriter(path, color_format="jpeg", jpeg_quality=85,
                       encoding=encoding) as w:  # type: ignore[arg-type]
        for i in range(n):
            shift = int(8 * np.sin(i / 15))  # the person sways a little
            c = np.roll(color, shift, axis=1)
            d = depth + rng.integers(0, 5, depth.shape, dtype=np.uint16)
            w.write_frame(Frame(seq=i, t_ns=t0 + i * period, t_host_ns=i * period, depth_mm=d,
                                color_bgr=c, depth_registered=True, intrinsics=k,
                                device_id="bench:640x480", source_kind="live"))
    return n


# --- per-thread CPU ---------------------------------------------------------------------------


def thread_ids() -> set[int]:
    """Native ids of this process's threads (Linux: /proc/self/task)."""
    return {int(t) for t in os.listdir("/proc/self/task")}


def thread_cpu_s() -> dict[int, float]:
    """User + system CPU seconds of each of this process's threads so far."""
    tick = os.sysconf("SC_CLK_TCK")
    out = {}
    for tid in thread_ids():
        try:
            stat = Path(f"/proc/self/task/{tid}/stat").read_text()
        except OSError:  # it ended in between
            continue
        fields = stat.rsplit(")", 1)[1].split()  # after "(comm)": state is fields[0]
        out[tid] = (int(fields[11]) + int(fields[12])) / tick  # utime, stime
    return out


def census() -> dict[int, str]:
    """Labels of the native threads that exist before a run: OpenBLAS's pool (numpy started it
    when it was imported) and OpenCV's (started by its first parallel call, made here)."""
    import threading

    import cv2

    python = {t.native_id for t in threading.enumerate()}
    labels = {t: "OpenBLAS pool" for t in thread_ids() - python}
    before = thread_ids()
    img = np.zeros((480, 640, 3), np.uint8)
    cv2.warpAffine(cv2.cvtColor(img, cv2.COLOR_BGR2RGB), np.eye(2, 3), (640, 480))
    labels.update({t: "OpenCV pool" for t in thread_ids() - before})
    return labels


class ThreadCPU:
    """CPU cores per thread over a ``with`` block: /proc/self/task/*/stat sampled every
    ``period_s`` on a thread of its own (a thread that ends keeps its last sample). Python
    threads are named as they are named (MainThread: "processing"); other native threads by
    ``labels`` (see :func:`census`), else "native, started in the run"."""

    def __init__(self, labels: dict[int, str], period_s: float = 0.1) -> None:
        self.labels = dict(labels)
        self.period_s = period_s
        self._last: dict[int, float] = {}
        self._names: dict[int, str] = {}

    def _sample(self) -> None:
        import threading

        for t in threading.enumerate():
            if t.native_id is not None:
                self._names[t.native_id] = ("processing" if t is threading.main_thread()
                                            else t.name)
        self._last.update(thread_cpu_s())

    def _loop(self) -> None:
        while not self._stop.wait(self.period_s):
            self._sample()

    def __enter__(self) -> ThreadCPU:
        import threading

        self._c0, self._t0 = thread_cpu_s(), time.monotonic()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="cpu sampler", daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._sample()
        self._stop.set()
        self._thread.join()
        self.wall_s = time.monotonic() - self._t0

    def cores(self) -> dict[str, float]:
        """CPU cores (CPU seconds over wall seconds) per label, busiest first."""
        out: dict[str, float] = {}
        for tid, cpu in self._last.items():
            label = self._names.get(tid) or self.labels.get(tid, "native, started in the run")
            out[label] = out.get(label, 0.0) + (cpu - self._c0.get(tid, 0.0)) / self.wall_s
        return dict(sorted(((k, round(v, 3)) for k, v in out.items() if v >= 0.0005),
                           key=lambda kv: -kv[1]))


# --- one run of the loop ------------------------------------------------------------------------


def run_loop(uri: str, realtime: bool, extra: dict[str, Any] | None = None,
             speed: float = 1.0, opencv_untouched: bool = False) -> dict[str, Any]:
    """One run of the app's loop on ``uri`` in this process, with its CPU figures: cpu_cores
    (user + system time over wall), cpu_ms_per_frame, threads_cores (per thread, see
    ThreadCPU), stage_cpu (the processing thread's CPU per stage, where the tree has it)."""
    from edge_app.config import from_dict
    from edge_app.runtime.build import Overrides, build

    extra = dict(extra or {})
    source = {"speed": speed, **extra.pop("source", {})}
    cfg = from_dict({"source": source, "events": {"console": False, "heartbeat_s": 5.0},
                     **extra})
    labels = census()
    before = thread_ids()
    # --realtime as a camera: latest-wins queue, detection on its thread (a replay is lockstep)
    live: dict[str, Any] = ({"as_live": True} if realtime
                            and "as_live" in Overrides.__dataclass_fields__ else {})
    b = build(cfg, Overrides(uri=uri, realtime=realtime, console=False, **live))
    labels.update({t: "ONNX Runtime pools" for t in thread_ids() - before})
    if opencv_untouched:  # what the app did before the thread budget: OpenCV's own default
        b.runtime.opencv_threads = None
    with ThreadCPU(labels) as per_thread:
        r0, t0 = resource.getrusage(resource.RUSAGE_SELF), time.monotonic()
        status = b.runtime.run()  # 1: e.g. a recognition backlog that did not drain in time
        r1, wall = resource.getrusage(resource.RUSAGE_SELF), time.monotonic() - t0
    s = b.runtime.stats.summary()
    cpu_s = r1.ru_utime - r0.ru_utime + r1.ru_stime - r0.ru_stime
    s["cpu_cores"] = round(cpu_s / wall, 3)
    s["cpu_ms_per_frame"] = round(1e3 * cpu_s / max(s["frames"], 1), 2)
    s["threads_cores"] = per_thread.cores()
    s["stage_cpu"] = b.runtime.stage_cpu() if hasattr(b.runtime, "stage_cpu") else {}
    s["health_notes"] = b.notes
    s["stage_info"] = {st.name: st.info() for st in b.runtime.stages}
    s["load_1min"] = round(os.getloadavg()[0], 2)
    s["exit_status"] = status
    return s


def child_run(spec: dict[str, Any]) -> dict[str, Any]:
    """``run_loop`` in a fresh process (its own CPU figures and threads), optionally on another
    checkout of the project (``spec["tree"]``: the code before a change, for a side-by-side
    run); ``spec["profile"]``: a py-spy raw profile of it written there."""
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", json.dumps(spec)]
    if spec.get("profile"):
        cmd = [str(Path(sys.executable).parent / "py-spy"), "record", "--threads", "--rate",
               "50", "--format", "raw", "--output", spec["profile"], "--", *cmd]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=spec.get("tree") or ROOT)
    if proc.returncode != 0:
        raise SystemExit(f"benchmark run {spec} failed:\n{proc.stderr[-3000:]}")
    last = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")][-1]  # not py-spy's
    out: dict[str, Any] = json.loads(last)
    return out


def child_main(spec: dict[str, Any]) -> int:
    if spec.get("tree"):  # that checkout's edge_app, drivers, models before this one's
        sys.path.insert(0, spec["tree"])
    r = run_loop(spec["uri"], spec["realtime"], spec.get("extra"), spec.get("speed", 1.0),
                 spec.get("opencv_untouched", False))
    print(json.dumps(r, default=str))
    return 0


def rss_run(seconds: float) -> dict[str, Any]:
    tmp = Path(tempfile.mkdtemp())
    stats = tmp / "stats.json"
    errf = (tmp / "stderr.txt").open("w")  # a file, not a pipe: an hour of warnings cannot block
    proc = subprocess.Popen([sys.executable, "-m", "edge_app.cli", "--replay", "--loop",
                             "--stats", str(stats), "--events", os.devnull], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=errf, text=True)
    samples: list[tuple[float, float]] = []
    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds and proc.poll() is None:
        try:
            for line in Path(f"/proc/{proc.pid}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    samples.append((time.monotonic() - t0, int(line.split()[1]) / 1024))
        except OSError:
            break
        time.sleep(2.0)
    proc.send_signal(signal.SIGTERM)
    t = time.monotonic()
    proc.wait(timeout=30)
    stop_s = time.monotonic() - t
    errf.close()
    err = (tmp / "stderr.txt").read_text()
    s = json.loads(stats.read_text())
    after_warmup = [m for t_, m in samples if t_ >= 20] or [m for _, m in samples]
    return {"rc": proc.returncode, "stop_s": stop_s, "samples": samples,
            "rss_start_mb": after_warmup[0], "rss_end_mb": samples[-1][1],
            "rss_max_mb": max(m for _, m in samples), "stats": s, "stderr": err[-500:]}


def met(r: dict[str, Any]) -> bool:
    """The issue's target: the camera's 30 fps kept with at most 1 % of frames dropped."""
    return bool((r["drop_ratio"] or 0) <= 0.01 and r["fps"] >= 29.5)


def stage_rows(s: dict[str, Any]) -> list[list[object]]:
    cpu = s.get("stage_cpu", {})
    return [[name, v["mean_ms"], v["p95_ms"], cpu.get(name, {}).get("mean_ms", "–"), v["n"]]
            for name, v in s["stages"].items()]


# --- pose keypoints reused while still: the accuracy cost ----------------------------------

def still_rows(astronaut: Path, sample: Path, change: float, max_age_s: float
               ) -> list[list[object]]:
    """The tracker with keypoints reused while still (``change``, ``max_age_s``) against the
    same tracker running the model on every frame, on the benchmark's astronaut capture (no
    ground truth: their 2D keypoints and 3D joints compared) and on the shipped sample with its
    recorded skeletons taken out (3D joints of both against the recorded skeleton)."""
    import dataclasses

    from drivers.replay import CaptureReader
    from edge_app.pose import PoseEstimator2D, SkeletonTracker, StillOptions

    rows: list[list[object]] = []
    for name, path in (("astronaut (benchmark capture)", astronaut),
                       ("shipped sample (drink)", sample)):
        every = SkeletonTracker(PoseEstimator2D(threads=1).load())
        still = SkeletonTracker(PoseEstimator2D(threads=1).load(),
                                still=StillOptions(change=change, max_age_s=max_age_s))
        px: list[float] = []
        mm: list[float] = []
        gt: dict[str, list[float]] = {"every": [], "still": []}
        differ = 0
        jump: list[float] = []  # the every-frame tracker's own change from frame to frame
        prev: npt.NDArray[np.float32] | None = None
        for f in CaptureReader(path).frames(warn=False):
            truth = f.skeletons[0].joints_in("canonical15") if f.skeletons else None
            f = dataclasses.replace(f, skeletons=())
            a, b = every.track_frame(f), still.track_frame(f)
            if bool(a) != bool(b):
                differ += 1
                continue
            if not a:
                continue
            pa, pb = every.last_person, still.last_person
            assert pa is not None and pb is not None
            ok = pa.confidence >= 0.3
            px += np.linalg.norm(pa.xy[ok] - pb.xy[ok], axis=1).tolist()
            if prev is not None:
                jump += np.linalg.norm(pa.xy[ok] - prev[ok], axis=1).tolist()
            prev = pa.xy
            ja, jb = a[0].joints_m, b[0].joints_m
            okj = ok & np.isfinite(ja).all(axis=1) & np.isfinite(jb).all(axis=1)
            mm += (1e3 * np.linalg.norm(ja[okj] - jb[okj], axis=1)).tolist()
            if truth is not None:
                for key, sk in (("every", a[0]), ("still", b[0])):
                    est = sk.joints_in("canonical15")
                    okt = np.isfinite(est).all(axis=1) & np.isfinite(truth).all(axis=1)
                    gt[key] += (1e3 * np.linalg.norm(est[okt] - truth[okt], axis=1)).tolist()
        n = still.model_runs + still.reused
        vs_truth = (f"{np.mean(gt['every']):.0f} / {np.mean(gt['still']):.0f}"
                    if gt["every"] else "– (no recorded skeleton)")
        rows.append([name, n, f"{still.model_runs} ({100 * still.model_runs / max(n, 1):.0f} %)",
                     f"{np.percentile(jump, 95):.1f}",
                     f"{np.mean(px):.2f} / {np.percentile(px, 95):.2f}",
                     f"{np.mean(mm):.1f} / {np.percentile(mm, 95):.1f}", vs_truth, differ])
    return rows


# --- the profile --------------------------------------------------------------------------------

# functions a thread waits in (py-spy counts a thread asleep in C as active)
_IDLE = {"Condition.wait", "Event.wait", "Queue.get", "LatestQueue.get", "Pacer.wait",
         "Thread._wait_for_tstate_lock", "Thread.join", "EpollSelector.select", "sleep"}
_WRAPPERS = ("threading.py", "<module>", "child_main", "run_loop (", "Runtime.run (",
             "Runtime._run (", "main (")


def profile_summary(raw: Path, threads_cores: dict[str, float], top: int = 6
                    ) -> list[list[object]]:
    """Rows (thread, CPU cores, busy samples, its busiest functions) from a py-spy raw profile:
    per thread, the share of its busy samples (waits and the process's start-up left out) in
    which each function was on the stack, the thread's own wrappers left out."""
    import collections
    import re

    names: dict[str, str] = {}
    stacks: list[tuple[str, list[str], int]] = []
    for line in raw.read_text().splitlines():
        stack, _, count = line.rpartition(" ")
        frames = stack.split(";")
        m = re.match(r"^thread \((\w+)\)(?:: ?(.*))?$", frames[0])
        tid, name = (m.group(1), m.group(2)) if m else (frames[0], None)
        if name:
            names[tid] = "processing" if name == "MainThread" else name
        stacks.append((tid, [re.sub(r":\d+\)$", ")", f) for f in frames[1:]], int(count)))
    busy: collections.Counter[str] = collections.Counter()
    incl: dict[str, collections.Counter[str]] = collections.defaultdict(collections.Counter)
    for tid, calls, n in stacks:
        if not calls or calls[-1].split(" (")[0] in _IDLE:
            continue
        name = names.get(tid, f"thread {tid}")
        if name == "processing" and not any(f.startswith("Runtime.run (") for f in calls):
            continue  # start-up: imports, loading the models, building the loop
        busy[name] += n
        for f in set(calls):
            if not any(w in f for w in _WRAPPERS):
                incl[name][f] += n
    rows: list[list[object]] = []
    for name, n in busy.most_common():
        funcs = [f"{f.split(' (')[0]} {100 * k / n:.0f} %" for f, k in incl[name].most_common()
                 if k < 0.97 * n][:top]
        rows.append([name, threads_cores.get(name, "–"), n, "; ".join(funcs)])
    return rows


def previous_rows(path: Path = ROOT / "benchmarks" / "RESULTS.md") -> str:
    """The realtime table of the runtime section as it stands, with its stamp, followed by the
    rows it kept itself: what this run replaces, kept beside it (oldest last)."""
    if not path.is_file() or "<!-- BEGIN runtime -->" not in path.read_text():
        return ""
    text = path.read_text().split("<!-- BEGIN runtime -->", 1)[1].split("<!-- END runtime -->")[0]
    head = "#### Kept from the run before this one (as it was committed)"
    current, _, kept = text.partition(head)
    kept = kept.split("\n### ", 1)[0].strip()  # up to the section's next part
    stamp_lines = [ln for ln in current.splitlines() if ln.startswith(("- command", "- date",
                                                                         "- commit", "- load"))]
    tables = [b for b in current.split("\n\n") if b.startswith(("| queue", "| variant"))]
    if not tables:
        return kept
    return "\n".join(stamp_lines) + "\n\n" + tables[0] + ("\n\n" + kept if kept else "")


def plot_rss(samples: list[tuple[float, float]], stream_s: float, out: Path) -> None:
    """RSS over wall time of the looped replay (a figure people would rather look at)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3))
    t = np.array([x for x, _ in samples]) / 60.0
    ax.plot(t, [m for _, m in samples], lw=1)
    ax.set_xlabel("wall time (min)")
    ax.set_ylabel("RSS (MiB)")
    ax.set_ylim(bottom=0)
    ax.set_title(f"edge-app --replay --loop: {stream_s / 3600:.2f} h of stream replayed")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    out.parent.mkdir(exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)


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


def standalone_cpu(capture: Path, reps: int = 30) -> dict[str, float]:
    """CPU ms (this thread's) of MoveNet on the capture's first frame and of the detector on a
    256x256 crop of it at its hand input (256), one thread each, outside the loop."""
    from drivers.replay import CaptureReader
    from edge_app.config import DetectionConfig
    from edge_app.detection import ObjectDetector
    from edge_app.pose import PoseEstimator2D

    frame = next(iter(CaptureReader(capture).frames(warn=False)))
    assert frame.color_bgr is not None
    crop = np.ascontiguousarray(frame.color_bgr[112:368, 192:448])
    pose = PoseEstimator2D(threads=1).load()
    d = DetectionConfig()
    det = ObjectDetector(classes=d.classes, min_score=d.hand_min_score, threads=1).load()
    det = det.at_size(d.hand_input_px)
    out = {}
    for name, fn in (("pose", lambda: pose.estimate(frame.color_bgr)),
                     ("detector", lambda: det.detect(crop))):
        fn()
        times = []
        for _ in range(reps):
            c = time.thread_time()
            fn()
            times.append((time.thread_time() - c) * 1e3)
        out[name] = float(np.median(times))
    return out


def _median(runs: list[tuple[str, dict[str, Any]]], name: str, f: Any) -> float | None:
    vals = [v for v in (f(r) for n, r in runs if n == name) if isinstance(v, int | float)]
    return float(np.median(vals)) if vals else None


def findings(runs: list[tuple[str, dict[str, Any]]], alone: dict[str, float]) -> list[str]:
    """What the medians of the variants say, in sentences (computed from this run)."""
    def med(name: str, f: Any) -> float | None:
        return _median(runs, name, f)

    def cores(name: str, thread: str) -> float | None:  # a thread's CPU cores
        return med(name, lambda r: r["threads_cores"].get(thread, 0.0))

    out = []
    names = {n for n, _ in runs}
    cpf = {n: med(n, lambda r: r["cpu_ms_per_frame"]) for n in names}
    if "before" in names and cpf["before"] and cpf["after"]:
        threads = ("processing", "detection", "recognition", "capture")
        split = ", ".join(f"{t} {cores('before', t):.2f} → {cores('after', t):.2f}"
                          for t in threads if cores("before", t) is not None)
        fps = {n: med(n, lambda r: r["fps"]) for n in ("before", "after")}
        out.append(f"- CPU per processed frame: {cpf['before']:.1f} ms before, "
                   f"{cpf['after']:.1f} ms after ({cpf['after'] / cpf['before']:.2f}×); at 30 "
                   f"fps that is {30 * cpf['before'] / 1e3:.2f} → {30 * cpf['after'] / 1e3:.2f} "
                   "CPU cores (the CPU-cores column is lower where frames were dropped: a "
                   f"starved run processes fewer frames; median fps {fps['before']:.1f} → "
                   f"{fps['after']:.1f}). Per thread, CPU cores before → after: {split} "
                   "(capture decodes every captured frame, dropped or not).")
    tw = med("after", lambda r: r["stages"].get("tracking", {}).get("mean_ms"))
    tc = med("after", lambda r: r["stage_cpu"].get("tracking", {}).get("mean_ms"))
    ec = med("after, MoveNet on every frame",
             lambda r: r["stage_cpu"].get("tracking", {}).get("mean_ms"))
    if tw and tc:
        out.append(f"- Tracking in the loop: {tw:.1f} ms wall but {tc:.1f} ms CPU per frame "
                   "(keypoints reused while still)"
                   + (f", {ec:.1f} ms CPU with MoveNet on every frame" if ec else "")
                   + f"; MoveNet alone, outside the loop, in this run: {alone['pose']:.1f} ms "
                   "CPU. The wall time above the CPU time is time the processing thread waited "
                   "for a core (or the GIL) on this shared machine.")
    dw = med("after", lambda r: r["stage_info"].get("detection", {}).get("infer_mean_ms"))
    dc = med("after", lambda r: r["stage_info"].get("detection", {}).get("cpu_mean_ms"))
    db = med("before", lambda r: r["stage_info"].get("detection", {}).get("infer_mean_ms"))
    if dw and dc:
        out.append(f"- Detector per hand crop in the loop: {dc:.1f} ms CPU ({dw:.1f} ms wall"
                   + (f"; {db:.1f} ms wall before, at 416" if db else "")
                   + f"); alone, on a 256 px crop at its 256 input: {alone['detector']:.1f} ms "
                   "CPU.")
    for name, what in (("after, OpenCV pool at its default", "OpenCV's pool at its default"),
                       ("after, every pool at 2 threads", "every pool at 2 threads")):
        this, base = cpf.get(name), cpf["after"]
        if this and base:
            dropped = med(name, lambda r: 100 * (r["drop_ratio"] or 0))
            base_drop = med("after", lambda r: 100 * (r["drop_ratio"] or 0))
            blas = med(name, lambda r: r["threads_cores"].get("OpenBLAS pool", 0.0))
            out.append(f"- Thread budget A/B, {what}: {this:.1f} ms CPU per frame vs "
                       f"{base:.1f} with the budget ({this / base:.2f}×), "
                       f"median drops {dropped or 0:.1f} % vs {base_drop or 0:.1f} %"
                       + (f"; OpenBLAS's idle pool threads alone burn {blas:.2f} cores "
                          "(they spin waiting for work)" if blas and blas >= 0.01 else "")
                       + ".")
    return out


def side_by_side(a: dict[str, Any] | None, b: dict[str, Any]) -> list[list[object]]:
    rows = []
    for name, v in b["stages"].items():
        old = (a or {}).get("stages", {}).get(name, {})
        rows.append([name, old.get("mean_ms", "–"), old.get("p95_ms", "–"), v["mean_ms"],
                     v["p95_ms"], b["stage_cpu"].get(name, {}).get("mean_ms", "–")])
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="length of the 640x480 capture")
    ap.add_argument("--rss-s", type=float, default=300.0, help="wall seconds of looped replay")
    ap.add_argument("--latency-speed", type=float, default=1.0,
                    help="replay speed for the latency run (1 = real time)")
    ap.add_argument("--repeat", type=int, default=3,
                    help="realtime runs per variant (the machine is shared: show the spread)")
    ap.add_argument("--before-tree", type=Path, metavar="DIR",
                    help="a checkout of the code before a change (e.g. `git archive COMMIT | tar "
                         "-x -C DIR`), run interleaved with this one as the 'before' rows")
    ap.add_argument("--no-budget-ab", action="store_true",
                    help="leave out the thread-budget variants (OpenCV at its default, every "
                         "pool at 2 threads)")
    ap.add_argument("--no-profile", action="store_true", help="no py-spy profile")
    ap.add_argument("--only-realtime", action="store_true",
                    help="section 1 only (prints; does not write RESULTS.md)")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--no-write", action="store_true", help="print, do not touch RESULTS.md")
    args = ap.parse_args()
    if args.child:
        return child_main(json.loads(args.child))
    command = "python benchmarks/runtime.py " + " ".join(sys.argv[1:])
    load_start = os.getloadavg()
    previous = previous_rows()
    perception = {"tracking": {"enabled": "on"}, "detection": {"enabled": "on", "rate_hz": 10.0}}
    before = str(args.before_tree.resolve()) if args.before_tree else None
    variants: dict[str, dict[str, Any]] = {}
    if before:
        variants["before"] = {"tree": before}
    variants["after"] = {}
    variants["after, MoveNet on every frame"] = {"extra": {"tracking": {
        "enabled": "on", "still_change": 0.0}}}
    variants["after, detection idle at 3 Hz"] = {"extra": {"detection": {
        "enabled": "on", "rate_hz": 10.0, "idle_rate_hz": 3.0}}}
    if not args.no_budget_ab:
        variants["after, OpenCV pool at its default"] = {"opencv_untouched": True}
        variants["after, every pool at 2 threads"] = {"extra": {"threads": {
            "cores": 8, "pose": 2, "detector": 2, "blas": 2, "opencv": 2}}}
    tmp = Path(tempfile.mkdtemp())
    cap = tmp / "bench640.mcap"
    n = make_capture(cap, args.seconds)
    log(f"capture: {n} frames 640x480 ({cap.stat().st_size / 2**20:.0f} MiB)")
    # the code before the protobuf encoding (issue 16) reads only JSON captures: it replays the
    # same frames in the format it knew, so 'before' includes the old decoding cost
    cap_json = tmp / "bench640_json.mcap"
    if before:
        make_capture(cap_json, args.seconds, encoding="json")
    runs: list[tuple[str, dict[str, Any]]] = []
    for rep in range(args.repeat):  # interleaved, so a busy minute hits every variant
        for name, v in variants.items():
            extra = {**perception, **v.get("extra", {})}
            src = cap_json if v.get("tree") else cap
            r = child_run({"uri": f"replay:{src}", "realtime": True, "extra": extra,
                           "tree": v.get("tree"), "opencv_untouched": v.get("opencv_untouched",
                                                                            False)})
            runs.append((name, r))
            log(f"realtime {rep + 1}/{args.repeat}, {name}: {r['fps']} fps, dropped "
                f"{r['dropped']}/{r['captured']}, {r['cpu_cores']} cores "
                f"({fmt_threads(r['threads_cores'])}), load {r['load_1min']}")
    first = {name: next(r for n_, r in runs if n_ == name) for name in variants}
    alone = standalone_cpu(cap)
    log(f"standalone CPU ms: {alone}")
    rt_md = [
        "### 1. 640x480 RGB-D replay with --realtime (30 fps), tracking every frame, "
        "detection at 10 Hz",
        "",
        f"{args.seconds:.0f} s capture (scikit-image astronaut on a 2 m depth plane, JPEG color, "
        "no recorded skeletons; protobuf, and JSON for the checkout before, which reads only "
        "JSON); latest-wins capture queue of 4 frames. Each run is a fresh "
        "process; the variants run interleaved (" + ", ".join(variants) + ") so that a busy "
        "minute of this shared machine hits them alike. **CPU cores**: the process's user + "
        "system time over the run's wall time (2 cores = 2.0); CPU ms / frame: the same per "
        "processed frame; per-thread: CPU cores of each thread from /proc/self/task/*/stat "
        "(proc = the processing thread: tracking, contact, the loop; det = the detection "
        "worker; recog = recognition + monitor; capture = replay decoding). Tracking: mean ms "
        "per frame, wall / CPU of the processing thread; detector: per run (one hand crop), "
        "wall / CPU of the worker ('–': the code before had no CPU figure). 'before' = "
        f"{'the checkout ' + Path(before).name if before else 'not run'}; 'after' = this "
        "tree's defaults (MoveNet's keypoints reused while the image is still, hand crops at "
        "256, detection at rate_hz); 'after, MoveNet on every frame' = tracking.still_change "
        "0 (the issue's 'pose on every frame'); 'after, detection idle at 3 Hz' = "
        "detection.idle_rate_hz 3 (nothing near the astronaut's hands, so 3 Hz); "
        "'after, OpenCV pool at its default' and 'after, every pool at 2 threads' are the "
        "thread-budget A/B against the budget's defaults (every pool 1; the second overrides "
        "the budget's check with threads.cores 8 to show what the libraries' own defaults on "
        "two cores cost).",
        "",
        table(["variant", "processed / captured", "dropped", "fps", "CPU cores",
               "CPU ms / frame", "per-thread CPU cores", "tracking ms wall / CPU",
               "detector runs / s", "detector ms per run wall / CPU", "loop latency p95 s",
               "load 1 min", "target 30 fps, <= 1 % dropped"], realtime_rows(runs)),
        "",
        "Medians per variant:",
        "",
        table(["variant", "runs", "CPU cores", "CPU ms / frame", "dropped max",
               "tracking ms wall", "tracking ms CPU", "detector ms wall", "detector ms CPU",
               "target met"], median_rows(runs, list(variants))),
        "",
        "What these say:",
        "",
        *findings(runs, alone),
        "",
        "Stage times per frame, first run of each (wall ms in the loop; the inline stages' CPU "
        "ms of the processing thread; recognition runs on its own thread):",
        "",
        table(["stage", "before mean ms", "before p95 ms", "after mean ms", "after p95 ms",
               "after CPU mean ms"], side_by_side(first.get("before"), first["after"])),
        "",
    ]
    if previous:
        rt_md += ["#### Kept from the run before this one (as it was committed)", "",
                  previous, ""]
    if args.only_realtime:
        print("\n".join(rt_md))
        return 0
    from edge_app.config import TrackingConfig
    from edge_app.data import sample_capture

    tc = TrackingConfig()
    still_md = [
        "### Pose keypoints reused while the image is still: the accuracy cost", "",
        f"`tracking.still_change` = {tc.still_change} grey levels (8x8 cells of the model's "
        f"input), `tracking.still_max_age_s` = {tc.still_max_age_s} s (the defaults) against "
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
              still_rows(cap, sample_capture(), tc.still_change, tc.still_max_age_s)), ""]
    log("still accuracy: done")
    prof_md: list[str] = []
    if not args.no_profile:
        prof_md = ["### Profile: where the CPU goes", "",
                   "One realtime run per tree under `py-spy record --threads --rate 50` (Python "
                   "stacks; a thread's native work — ONNX Runtime, OpenCV, base64 — is counted "
                   "in the Python frame that called it); per thread: its CPU cores (/proc) and "
                   "the functions on its stack in that share of its busy samples (waits left "
                   "out; nested functions overlap).", ""]
        for name in (["before"] if before else []) + ["after"]:
            raw = tmp / f"profile-{name.replace(' ', '_')}.txt"
            src = cap_json if variants[name].get("tree") else cap
            r = child_run({"uri": f"replay:{src}", "realtime": True, "extra": perception,
                           "tree": variants[name].get("tree"), "profile": str(raw)})
            prof_md += [f"{name}: {r['cpu_cores']} CPU cores, {r['fps']} fps, load "
                        f"{r['load_1min']}", "",
                        table(["thread", "CPU cores", "busy samples", "on its stack"],
                              profile_summary(raw, r["threads_cores"])), ""]
            log(f"profile {name}: done")
    fast = {name: child_run({"uri": f"replay:{cap_json if variants[name].get('tree') else cap}",
                             "realtime": False, "extra": perception,
                             "tree": variants[name].get("tree")})
            for name in (["before"] if before else []) + ["after"]}
    log(f"as fast as possible: {fast['after']['realtime_ratio']}x real time")
    lat = child_run({"uri": f"replay:{sample_capture()}", "realtime": True,
                     "speed": args.latency_speed})
    log(f"latency: {lat['event_latency_s']}")
    utk = ROOT / "edge_app" / "data" / "sample_utkinect.mcap"
    lat_w = child_run({"uri": f"replay:{utk}", "realtime": True, "speed": args.latency_speed})
    from edge_app.commands.run import load_default_model

    scorer = load_default_model().proposal_scorer_
    wait_s = scorer.wait_s if scorer is not None else float("nan")
    log(f"latency, window-spotted: {lat_w['event_latency_s']}")
    rss = rss_run(args.rss_s)
    log(f"rss: {rss['rss_start_mb']:.0f} -> {rss['rss_end_mb']:.0f} MiB, exit {rss['rc']}")

    rs = rss["stats"]
    if not args.no_write:
        plot_rss(rss["samples"], rs["stream_s"], ROOT / "benchmarks" / "figures" / "rss.png")
    load_end = os.getloadavg()
    fast_rows = [["ratio to real time", *(f"{f['realtime_ratio']}x" for f in fast.values())],
                 ["fps", *(f["fps"] for f in fast.values())],
                 ["CPU cores", *(f["cpu_cores"] for f in fast.values())],
                 ["CPU ms / frame", *(f["cpu_ms_per_frame"] for f in fast.values())],
                 ["per-thread CPU cores", *(fmt_threads(f["threads_cores"])
                                            for f in fast.values())],
                 ["dropped (lossless replay)", *(f["dropped"] for f in fast.values())]]
    md = [
        "## Runtime loop (issues 6 and 16)",
        "",
        stamp(command),
        f"- load average (1/5/15 min) at start {', '.join(f'{x:.1f}' for x in load_start)}, at "
        f"end {', '.join(f'{x:.1f}' for x in load_end)}: the machine was shared with other "
        "work, so these figures are upper bounds for an idle robot computer; compare the "
        "variants of one run with each other (ratios), not with a run on another day",
        "",
        *rt_md,
        *still_md,
        *prof_md,
        "### 2. Same capture as fast as possible",
        "",
        table(["figure", *fast], fast_rows),
        "",
        table(["stage", "mean ms", "p95 ms", "CPU mean ms", "n"], stage_rows(fast["after"])),
        "",
        f"### 3. Event latency (shipped sample, --realtime, speed {args.latency_speed})",
        "",
        "From the host time the frame at an action's segment end was captured to the action "
        "event being emitted. The sample's drink is segmented by the hand-cup contact (its "
        "event follows the end of the contact segment); the loop's own part is the second "
        "figure.",
        "",
        table(["figure", "value"], [
            ["action events", lat["event_latency_s"]["n"]],
            ["latency p50", f"{lat['event_latency_s']['p50']} s"],
            ["latency p95", f"{lat['event_latency_s']['p95']} s"],
            ["of which the loop (frame that produced the event captured → event) p50 / p95",
             f"{lat['loop_latency_s']['p50']} / {lat['loop_latency_s']['p95']} s"],
            ["recognition stage mean / p95", f"{lat['stages']['recognition']['mean_ms']} / "
             f"{lat['stages']['recognition']['p95_ms']} ms"],
            ["CPU cores", lat["cpu_cores"]],
            ["dropped", lat["dropped"]]]),
        "",
        f"Object-free actions (proposal spotter, `recognition.wait_s` = {wait_s} s after a "
        "window's end, by design): the shipped UTKinect sample "
        "(`edge_app/data/sample_utkinect.mcap`, subject 10, skeletons at 7.5 Hz, so an event "
        f"waits for the first frame ≥ {wait_s} s after the window's end), same command:",
        "",
        table(["figure", "value"], [
            ["action events", lat_w["event_latency_s"]["n"]],
            ["latency p50", f"{lat_w['event_latency_s']['p50']} s"],
            ["latency p95", f"{lat_w['event_latency_s']['p95']} s"],
            ["recognition stage mean / p95", f"{lat_w['stages']['recognition']['mean_ms']} / "
             f"{lat_w['stages']['recognition']['p95_ms']} ms"],
            ["CPU cores", lat_w["cpu_cores"]],
            ["dropped", lat_w["dropped"]]]),
        "",
        f"### 4. Memory over a looped replay ({args.rss_s:.0f} s wall"
        f"{'' if args.rss_s >= 3600 else ', scaled down from an hour'})",
        "",
        table(["figure", "value"], [
            ["stream time replayed", f"{rs['stream_s']:.0f} s ({rs['frames']} frames, "
             f"{rs['realtime_ratio']}x real time)"],
            ["RSS after 20 s warm-up", f"{rss['rss_start_mb']:.0f} MiB"],
            ["RSS at the end", f"{rss['rss_end_mb']:.0f} MiB"],
            ["RSS max", f"{rss['rss_max_mb']:.0f} MiB"],
            ["SIGTERM → exit", f"{rss['stop_s']:.1f} s, exit status {rss['rc']}"]]),
        "",
        "![RSS over the looped replay](figures/rss.png)",
        "",
    ]
    text = "\n".join(md)
    print(text)
    if not args.no_write:
        write_section("runtime", text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
