"""Tracking and detection stages with the real shipped models inside the loop: a real photo of
a person gets a skeleton, a real photo of a cup an ``object_seen`` event; detection runs on its
own thread at the configured rate."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from helpers import ListSource

from drivers.types import Frame, Intrinsics
from edge_app.config import from_dict
from edge_app.events.jsonl import JsonlSink
from edge_app.runtime import Runtime
from edge_app.runtime.build import _optional_stages
from edge_app.runtime.stages import Stage

skimage_data = pytest.importorskip("skimage.data")
cv2 = pytest.importorskip("cv2")


def _frames(rgb: np.ndarray, n: int, fps: float = 30.0) -> list[Frame]:
    bgr = cv2.cvtColor(cv2.resize(rgb, (640, 480)), cv2.COLOR_RGB2BGR)
    depth = np.full((480, 640), 2000, np.uint16)
    k = Intrinsics(fx=525.0, fy=525.0, cx=319.5, cy=239.5, width=640, height=480)
    return [Frame(seq=i, t_ns=int(i * 1e9 / fps), t_host_ns=0, depth_mm=depth, color_bgr=bgr,
                  depth_registered=True, intrinsics=k, source_kind="replay")
            for i in range(n)]


def _stages(tmp_path: Path, **cfg: object) -> list[Stage]:
    notes: list[str] = []
    stages = _optional_stages(from_dict(cfg), notes)
    if not stages:
        pytest.skip(f"perception stages not available: {notes}")
    return stages


def test_detection_stage_reports_the_cup_at_its_rate(tmp_path: Path) -> None:
    stages = _stages(tmp_path, tracking={"enabled": "off"}, contact={"enabled": "off"},
                     detection={"enabled": "on", "rate_hz": 5.0, "min_score": 0.3})
    out = tmp_path / "ev.jsonl"
    rt = Runtime(ListSource(_frames(skimage_data.coffee(), 30)), stages, [JsonlSink(str(out))],
                 lossless=True)
    assert rt.run() == 0
    evs = [json.loads(x) for x in out.read_text().splitlines()]
    seen = [e for e in evs if e["type"] == "object_seen"]
    assert [e["object"] for e in seen].count("cup") == 1  # once, not once per run
    info = rt.heartbeat("ok").data["stages"]["detection"]
    assert 1 <= info["runs"] <= 6  # 1 s of stream at 5 Hz (fewer if the detector is slower)
    assert info["infer_mean_ms"] > 0


def test_tracking_stage_gives_skeletons_to_later_stages(tmp_path: Path) -> None:
    stages = _stages(tmp_path, tracking={"enabled": "on"}, detection={"enabled": "off"},
                     contact={"enabled": "off"})
    rt = Runtime(ListSource(_frames(skimage_data.astronaut(), 10)), stages, [], lossless=True)
    assert rt.run() == 0
    assert rt.stats.skeletons >= 8
    assert rt.heartbeat("ok").data["stages"]["tracking"]["tracked"] == 10


def test_contact_with_a_zone_gives_start_end_and_a_fridge_alert(tmp_path: Path) -> None:
    """A wrist goes into the fridge-door zone and stays there: contact_start, and the monitor's
    counterpart rule (no contact_end within the time) raises an alert; at the end of the stream
    the contact ends."""
    from drivers.types import Skeleton
    from edge_app.config import RuleConfig
    from edge_app.contact import ContactDetector, ObjectObservation
    from edge_app.monitor import ActivityMonitor
    from edge_app.runtime.perception import ContactStage
    from edge_app.runtime.stages import MonitorStage

    fridge = ObjectObservation("refrigerator", np.array([0.5, 0.0, 2.0]), np.full(3, 0.2), "zone")
    frames = []
    for i in range(60):
        j = np.tile(np.array([0.0, 0.0, 2.0], np.float32), (15, 1))
        if i >= 10:
            j[8] = [0.45, 0.0, 2.0]  # right wrist inside the zone
        frames.append(Frame(seq=i, t_ns=int(i * 1e9 / 30), t_host_ns=0, skeletons=(
            Skeleton(3, "canonical15", j.astype(np.float32), np.ones(15, np.float32)),)))
    rule = RuleConfig(name="fridge_left_open", kind="counterpart",
                      match="contact_start:refrigerator", then="contact_end:refrigerator",
                      within_s=0.2)
    clock = [1000.0]

    def tick() -> float:
        clock[0] += 0.02
        return clock[0]

    mon = ActivityMonitor([rule], str(tmp_path / "state.json"), clock=tick, tick_s=0).load()
    out = tmp_path / "ev.jsonl"
    stages: list[Stage] = [ContactStage(ContactDetector(min_duration_s=0.1), [fridge]),
                           MonitorStage(mon)]
    rt = Runtime(ListSource(frames), stages, [JsonlSink(str(out))], lossless=True)
    assert rt.run() == 0
    evs = [json.loads(x) for x in out.read_text().splitlines()]
    types = [e["type"] for e in evs if e["type"] != "heartbeat"]
    assert types == ["contact_start", "alert", "contact_end"]
    start = evs[0]
    assert start["object"] == "refrigerator" and start["track_id"] == 3
    assert start["data"]["hand"] == "right_wrist"


def test_aruco_tagged_pill_box_gives_a_contact_in_the_loop(tmp_path: Path) -> None:
    """A pill box carrying ArUco marker 7 (the calibration's tagged objects) on a real color
    image: the hand reaching it starts a contact named by the calibration file, posed from the
    marker alone (no depth)."""
    from drivers.types import Skeleton
    from edge_app.contact import ContactDetector
    from edge_app.runtime.perception import ContactStage

    k = Intrinsics(fx=525.0, fy=525.0, cx=319.5, cy=239.5, width=640, height=480)
    side_m, z_m = 0.06, 1.0
    px = round(side_m * k.fx / z_m)
    marker = cv2.aruco.generateImageMarker(
        cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50), 7, px)
    img = np.full((480, 640, 3), 255, np.uint8)
    u0, v0 = 420, 200
    img[v0:v0 + px, u0:u0 + px] = marker[..., None]
    box_centre = np.array([(u0 + px / 2 - k.cx) * z_m / k.fx, (v0 + px / 2 - k.cy) * z_m / k.fy,
                           z_m], np.float32)
    frames = []
    for i in range(45):
        j = np.tile(np.array([0.0, 0.0, 1.5], np.float32), (15, 1))
        j[8] = box_centre if 10 <= i < 30 else [0.0, 0.2, 1.5]  # right wrist on the box
        frames.append(Frame(seq=i, t_ns=int(i * 1e9 / 30), t_host_ns=0, color_bgr=img,
                            intrinsics=k, source_kind="replay", skeletons=(
                                Skeleton(1, "canonical15", j, np.ones(15, np.float32)),)))
    stage = ContactStage(ContactDetector(min_duration_s=0.1), [], {7: ("pill_box", side_m)})
    out = tmp_path / "ev.jsonl"
    assert Runtime(ListSource(frames), [stage], [JsonlSink(str(out))], lossless=True).run() == 0
    evs = [json.loads(x) for x in out.read_text().splitlines()]
    got = [(e["type"], e["object"]) for e in evs if e["type"].startswith("contact")]
    assert got == [("contact_start", "pill_box"), ("contact_end", "pill_box")]
    assert stage.info()["markers_seen"] >= 4  # looked for every 0.1 s, not on every frame
    assert stage.info()["markers_seen"] <= 16


def test_a_detection_taken_as_the_held_object_is_no_object_seen() -> None:
    """The detector's results, scripted: cup, cup, then "bowl" at the hand while the cup is
    held, then a real bowl on the table. The held cup's phantom bowl gives no object_seen (the
    held-object service that detection and contact share names it the cup) and does not hide
    the real bowl that comes after it. Each stage returns what it adds; the context is frozen."""
    from drivers.types import Skeleton
    from edge_app.contact import ContactDetector
    from edge_app.detection.detector import Detection2D
    from edge_app.runtime.detection import DetectionStage
    from edge_app.runtime.perception import ContactStage
    from edge_app.runtime.stages import FrameContext

    class Scripted:
        def __init__(self, script: list[list[tuple[str, tuple[float, float, float, float]]]]
                     ) -> None:
            self.script = script
            self.i = 0

        def detect(self, img: np.ndarray) -> list[Detection2D]:
            out = [Detection2D(label, 0.5, box) for label, box in self.script[self.i]]
            self.i = min(self.i + 1, len(self.script) - 1)
            return out

    at_hand = ("cup", (300.0, 220.0, 340.0, 260.0))  # around pixel (320, 240), 2 m away
    phantom = ("bowl", (300.0, 220.0, 340.0, 260.0))
    table = ("bowl", (20.0, 400.0, 80.0, 450.0))  # far from the hand
    script = [[at_hand]] * 4 + [[phantom]] * 3 + [[at_hand]] * 2 + [[table]] * 2
    contact = ContactStage(ContactDetector(min_duration_s=0.05))
    det = DetectionStage(Scripted(script), "scripted", rate_hz=1000.0, lockstep=True,
                         held=contact.held)
    frames = _frames(np.zeros((480, 640, 3), np.uint8), len(script))
    joints = np.full((15, 3), np.nan, np.float32)
    joints[5] = joints[8] = (0.0, 0.0, 2.0)  # canonical15 wrists: on the object's centre
    seen, starts, held_as = [], [], []
    for f in frames:
        ctx = FrameContext(frame=f, capture_ns=0, skeletons=(
            Skeleton(0, "canonical15", joints, np.ones(15, np.float32)),))
        ctx = ctx.added(det.process(ctx))
        after = ctx.added(contact.process(ctx))
        assert after.objects is ctx.objects  # contact adds events, never edits the objects
        seen += [(f.seq, e.object) for e in after.events if e.type == "object_seen"]
        starts += [e.object for e in after.events if e.type == "contact_start"]
        held_as += [d.held_as for d in ctx.objects]
    assert seen == [(0, "cup"), (9, "bowl")]
    assert starts and set(starts) == {"cup"}
    assert contact.info()["held_renamed"] == 3
    assert held_as == [None] * 4 + ["cup"] * 3 + [None] * 4


def test_hand_crops_go_to_the_crop_detector_and_the_idle_rate_holds_away_from_objects() -> None:
    """Scripted detectors and a still person, 30 fps, 2 s: while the cup the crop detector
    finds is 0.27 m from the wrists (near_m 0.1) the detector runs at idle_rate_hz (2 Hz); once
    it is at the wrist, at rate_hz (10 Hz). Where the cup is comes from the held-object
    service (its box lifted with the frame's depth). Hand crops never reach the full-frame
    detector."""
    from drivers.types import Skeleton
    from edge_app.contact import ContactDetector, HeldObjects
    from edge_app.detection.detector import Detection2D
    from edge_app.runtime.detection import DetectionStage
    from edge_app.runtime.stages import FrameContext

    class Scripted:
        def __init__(self, box: tuple[float, float, float, float]) -> None:
            self.box = box
            self.calls = 0

        def detect(self, img: np.ndarray) -> list[Detection2D]:
            self.calls += 1
            return [Detection2D("cup", 0.5, self.box)]

    # the crop around the wrists (image centre, 2 m) is 130 px from (254, 174): a box at its
    # corner is centred on pixel (269, 189), 0.19 m left of and above the wrists
    full, crops = Scripted((5.0, 5.0, 25.0, 25.0)), Scripted((5.0, 5.0, 25.0, 25.0))
    det = DetectionStage(full, "scripted", rate_hz=10.0, regions="hands", lockstep=True,
                         crop_detector=crops, idle_rate_hz=2.0, near_m=0.1,
                         held=HeldObjects(ContactDetector()))
    frames = _frames(np.zeros((480, 640, 3), np.uint8), 120)
    joints = np.full((15, 3), np.nan, np.float32)
    joints[:] = (0.0, 0.0, 2.0)  # canonical15: everything at the image centre, 2 m away
    slots = []
    for f in frames:
        if f.seq == 60:  # the cup is now where the wrists are (the crop's centre)
            crops.box = (55.0, 55.0, 75.0, 75.0)
        ctx = FrameContext(frame=f, capture_ns=0, skeletons=(
            Skeleton(0, "canonical15", joints, np.ones(15, np.float32)),))
        before = crops.calls
        det.process(ctx)
        if crops.calls > before:
            slots.append(f.seq)
    assert full.calls == 0
    first, second = [s for s in slots if s < 60], [s for s in slots if s >= 60]
    assert first == [0, 15, 30, 45]  # 2 Hz (a slot every 15 frames)
    # the slot at 60 is an idle one (the cup was far); it finds the cup at the wrist, so from
    # then on near: every 3 frames
    assert second == list(range(60, 120, 3))
    assert det.info()["idle_slots"] == 4
