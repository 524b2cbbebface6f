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

The figures go to benchmarks/runtime.json (with the command, machine, date, commit and load)
and the "runtime" section is rendered from that file alone; ``--render`` re-renders it from the
committed JSON without measuring. What the figures mean is written by hand in the section's
KEEP text; a new run puts the realtime table it replaces at the head of that text.

    .venv/bin/python benchmarks/runtime.py [--seconds 20] [--rss-s 3600] [--repeat 3]
        [--before-tree DIR] [--no-budget-ab] [--no-profile] [--only-realtime] [--no-write]
    .venv/bin/python benchmarks/runtime.py --render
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

from benchmarks.common import (
    ROOT,
    add_output_options,
    load_average,
    log,
    previous_run,
    render_section,
    run_meta,
    save_results,
    write_section,
)
from benchmarks.runtime_render import fmt_threads, render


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


# --- pose keypoints reused while still: the accuracy cost ----------------------------------

def still_rows(astronaut: Path, sample: Path, change: float, max_age_s: float
               ) -> list[dict[str, Any]]:
    """The tracker with keypoints reused while still (``change``, ``max_age_s``) against the
    same tracker running the model on every frame, on the benchmark's astronaut capture (no
    ground truth: their 2D keypoints and 3D joints compared) and on the shipped sample with its
    recorded skeletons taken out (3D joints of both against the recorded skeleton)."""
    import dataclasses

    from drivers.replay import CaptureReader
    from edge_app.pose import PoseEstimator2D, SkeletonTracker, StillOptions

    rows: list[dict[str, Any]] = []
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
        rows.append({"capture": name, "frames": n, "model_runs": still.model_runs,
                     "jump_p95_px": float(np.percentile(jump, 95)),
                     "px_mean": float(np.mean(px)), "px_p95": float(np.percentile(px, 95)),
                     "mm_mean": float(np.mean(mm)), "mm_p95": float(np.percentile(mm, 95)),
                     "truth_mm": ({k: float(np.mean(v)) for k, v in gt.items()}
                                  if gt["every"] else None),
                     "found_by_one_only": differ})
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


# --- measuring ----------------------------------------------------------------------------------

PERCEPTION = {"tracking": {"enabled": "on"}, "detection": {"enabled": "on", "rate_hz": 10.0}}
# what the render reads of a run's summary (the rest stays out of runtime.json)
RUN_KEYS = ("frames", "captured", "dropped", "drop_ratio", "fps", "cpu_cores", "cpu_ms_per_frame",
            "threads_cores", "stages", "stage_cpu", "stream_s", "realtime_ratio",
            "loop_latency_s", "event_latency_s", "load_1min", "exit_status")


def slim(r: dict[str, Any]) -> dict[str, Any]:
    """A run's summary as runtime.json keeps it: what the section shows."""
    out = {k: r[k] for k in RUN_KEYS if k in r}
    out["stage_info"] = {"detection": r.get("stage_info", {}).get("detection", {})}
    return out


def variants_for(args: argparse.Namespace) -> dict[str, dict[str, Any]]:
    """The realtime variants: the checkout before (if given), this tree's defaults and its A/Bs."""
    variants: dict[str, dict[str, Any]] = {}
    if args.before_tree:
        variants["before"] = {"tree": str(args.before_tree.resolve())}
    variants["after"] = {}
    variants["after, MoveNet on every frame"] = {"extra": {"tracking": {
        "enabled": "on", "still_change": 0.0}}}
    variants["after, detection idle at 3 Hz"] = {"extra": {"detection": {
        "enabled": "on", "rate_hz": 10.0, "idle_rate_hz": 3.0}}}
    if not args.no_budget_ab:
        variants["after, OpenCV pool at its default"] = {"opencv_untouched": True}
        variants["after, every pool at 2 threads"] = {"extra": {"threads": {
            "cores": 8, "pose": 2, "detector": 2, "blas": 2, "opencv": 2}}}
    return variants


def measure_realtime(variants: dict[str, dict[str, Any]], caps: dict[bool, Path], repeat: int
                     ) -> list[list[Any]]:
    """``repeat`` rounds of every variant, interleaved so a busy minute hits them alike; each
    run a fresh process (``caps[True]``: the JSON capture the checkout before reads)."""
    runs: list[list[Any]] = []
    for rep in range(repeat):
        for name, v in variants.items():
            r = child_run({"uri": f"replay:{caps[bool(v.get('tree'))]}", "realtime": True,
                           "extra": {**PERCEPTION, **v.get("extra", {})}, "tree": v.get("tree"),
                           "opencv_untouched": v.get("opencv_untouched", False)})
            runs.append([name, slim(r)])
            log(f"realtime {rep + 1}/{repeat}, {name}: {r['fps']} fps, dropped "
                f"{r['dropped']}/{r['captured']}, {r['cpu_cores']} cores "
                f"({fmt_threads(r['threads_cores'])}), load {r['load_1min']}")
    return runs


def measure_profiles(variants: dict[str, dict[str, Any]], caps: dict[bool, Path], tmp: Path
                     ) -> list[dict[str, Any]]:
    """One realtime run per tree under py-spy, summarised per thread."""
    out = []
    for name in [n for n in ("before", "after") if n in variants]:
        raw = tmp / f"profile-{name}.txt"
        tree = variants[name].get("tree")
        r = child_run({"uri": f"replay:{caps[bool(tree)]}", "realtime": True,
                       "extra": PERCEPTION, "tree": tree, "profile": str(raw)})
        out.append({"name": name, "cpu_cores": r["cpu_cores"], "fps": r["fps"],
                    "load_1min": r["load_1min"],
                    "rows": profile_summary(raw, r["threads_cores"])})
        log(f"profile {name}: done")
    return out


def measure_rest(args: argparse.Namespace, variants: dict[str, dict[str, Any]],
                 caps: dict[bool, Path]) -> dict[str, Any]:
    """Sections 2-4 and the keypoint-reuse accuracy: everything after the realtime runs."""
    from edge_app.config import TrackingConfig
    from edge_app.data import sample_capture

    tc = TrackingConfig()
    res: dict[str, Any] = {"still": {
        "change": tc.still_change, "max_age_s": tc.still_max_age_s,
        "rows": still_rows(caps[False], sample_capture(), tc.still_change, tc.still_max_age_s)}}
    log("still accuracy: done")
    res["profiles"] = ([] if args.no_profile else
                       measure_profiles(variants, caps, caps[False].parent))
    res["fast"] = {name: slim(child_run({
        "uri": f"replay:{caps[bool(variants[name].get('tree'))]}", "realtime": False,
        "extra": PERCEPTION, "tree": variants[name].get("tree")}))
        for name in ("before", "after") if name in variants}
    log(f"as fast as possible: {res['fast']['after']['realtime_ratio']}x real time")
    res["latency"] = slim(child_run({"uri": f"replay:{sample_capture()}", "realtime": True,
                                     "speed": args.latency_speed}))
    utk = ROOT / "edge_app" / "data" / "sample_utkinect.mcap"
    res["latency_utkinect"] = slim(child_run({"uri": f"replay:{utk}", "realtime": True,
                                              "speed": args.latency_speed}))
    log(f"latency: {res['latency']['event_latency_s']}, UTKinect sample: "
        f"{res['latency_utkinect']['event_latency_s']}")
    rss = rss_run(args.rss_s)
    log(f"rss: {rss['rss_start_mb']:.0f} -> {rss['rss_end_mb']:.0f} MiB, exit {rss['rc']}")
    st = rss.pop("stats")
    rss.pop("stderr")
    res["rss"] = {**rss, "stream_s": st["stream_s"], "frames": st["frames"],
                  "realtime_ratio": st["realtime_ratio"]}
    return res


def measure(args: argparse.Namespace) -> dict[str, Any]:
    """Every figure of the section (with ``--only-realtime``: section 1's)."""
    variants = variants_for(args)
    tmp = Path(tempfile.mkdtemp())
    caps = {False: tmp / "bench640.mcap", True: tmp / "bench640_json.mcap"}
    n = make_capture(caps[False], args.seconds)
    log(f"capture: {n} frames 640x480 ({caps[False].stat().st_size / 2**20:.0f} MiB)")
    # the code before the protobuf encoding (issue 16) reads only JSON captures: it replays the
    # same frames in the format it knew, so 'before' includes the old decoding cost
    if "before" in variants:
        make_capture(caps[True], args.seconds, encoding="json")
    res: dict[str, Any] = {
        "seconds": args.seconds, "repeat": args.repeat, "latency_speed": args.latency_speed,
        "rss_s": args.rss_s, "variants": list(variants),
        "before": Path(variants["before"]["tree"]).name if "before" in variants else None,
        "runs": measure_realtime(variants, caps, args.repeat)}
    res["alone"] = standalone_cpu(caps[False])
    log(f"standalone CPU ms: {res['alone']}")
    if not args.only_realtime:
        res.update(measure_rest(args, variants, caps))
    return res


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
                    help="section 1 only (prints; writes neither runtime.json nor RESULTS.md)")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--no-write", action="store_true",
                    help="print, do not touch runtime.json or RESULTS.md")
    add_output_options(ap, "runtime", " and figures/")
    args = ap.parse_args()
    if args.child:
        return child_main(json.loads(args.child))
    if args.render:
        print(render_section("runtime", render, out_dir=args.out))
        return 0
    command = "python benchmarks/runtime.py " + " ".join(sys.argv[1:])
    load0 = load_average()
    res = measure(args)
    res = {"meta": run_meta(command, load0), **res}
    text = render(res)
    if args.only_realtime or args.no_write:
        print(text)
        return 0
    save_results("runtime", res, args.out)
    plot_rss(res["rss"]["samples"], res["rss"]["stream_s"], args.out / "figures" / "rss.png")
    write_section("runtime", text, args.out / "RESULTS.md",
                  archive=previous_run("runtime", args.out / "RESULTS.md", ("| variant",)))
    print(text)
    return 0

if __name__ == "__main__":
    sys.exit(main())
