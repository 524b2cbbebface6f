"""Issue 25's captures of a cup that is already in the hand (tools/held_object_captures.py,
generated here from the shipped sample and KARD subject 10), replayed through ``edge-app
--replay``: plain checks of what each capture holds, and the events the issue targets: one
contact per object, and the object actions found inside the whole contact span (issue 25 item 3),
each with the cup, however long the cup was held before."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pytest
from conftest import Imported
from held_object_captures import (
    SAMPLE,
    SAMPLE_FIRST_HELD,
    cut,
    write_three_sips,
    write_walk_in,
)

from drivers.joints import adapt, joint_names
from drivers.replay import CaptureReader
from drivers.types import Frame
from edge_app.contact import detect_in_regions, hand_regions
from edge_app.detection.detector import ObjectDetector

Events = list[dict[str, Any]]
NAMES = joint_names("canonical15")
FPS = 30.0


def _replay(capture: Path) -> Events:
    """Every event of ``edge-app --replay CAPTURE --events FILE`` (the real entry point)."""
    from edge_app.cli import main

    out = capture.with_suffix(".events.jsonl")
    assert main(["--replay", str(capture), "--events", str(out)]) == 0
    return [json.loads(line) for line in out.read_text().splitlines()]


@pytest.fixture(scope="module")
def cut_sample(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("held") / "cut_sample.mcap"
    assert cut(SAMPLE, out, SAMPLE_FIRST_HELD) == 224 - SAMPLE_FIRST_HELD
    return out


@pytest.fixture(scope="module")
def three_sips(kard: Imported, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("held") / "three_sips.mcap"
    write_three_sips(out, kard[1])
    return out


@pytest.fixture(scope="module")
def walk_in(kard: Imported, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("held") / "walk_in.mcap"
    write_walk_in(out, kard[1])
    return out


@pytest.fixture(scope="module")
def cut_sample_events(cut_sample: Path) -> Events:
    return _replay(cut_sample)


@pytest.fixture(scope="module")
def three_sips_events(three_sips: Path) -> Events:
    return _replay(three_sips)


@pytest.fixture(scope="module")
def walk_in_events(walk_in: Path) -> Events:
    return _replay(walk_in)


@pytest.fixture(scope="module")
def detector() -> ObjectDetector:
    return ObjectDetector(min_score=0.12, classes=["cup", "bowl"]).load()


def _frames(capture: Path) -> list[Frame]:
    return list(CaptureReader(capture).frames())


def _joints(frame: Frame) -> npt.NDArray[np.float32]:
    sk = frame.skeletons[0]
    return adapt(sk.joints_m, sk.joint_set, "canonical15")


def _cup_at_right_hand(detector: ObjectDetector, frame: Frame) -> bool:
    """The real detector, in the crop around the right hand as the runtime runs it, finds the
    cup (or the bowl it takes a tilted cup for) with the right wrist inside its box widened by
    half its size."""
    assert frame.intrinsics is not None and frame.color_bgr is not None
    j = _joints(frame)
    regions = hand_regions(j, "canonical15", frame.intrinsics, hands=("right_wrist",))
    k, w = frame.intrinsics, j[NAMES.index("right_wrist")]
    u, v = k.fx * w[0] / w[2] + k.cx, k.fy * w[1] / w[2] + k.cy
    for d in detect_in_regions(detector.detect, frame.color_bgr, regions):
        x0, y0, x1, y1 = d.box_xyxy
        mx, my = (x1 - x0) / 2, (y1 - y0) / 2
        if x0 - mx <= u <= x1 + mx and y0 - my <= v <= y1 + my:
            return True
    return False


def _person(frame: Frame) -> npt.NDArray[np.bool_]:
    """Pixels of the person: the empty room's depth is the same along each image row (a back
    wall, a level floor seen by a level camera), the person's differs."""
    assert frame.depth_mm is not None
    depth = frame.depth_mm.astype(np.float64)
    out: npt.NDArray[np.bool_] = depth != np.median(depth, axis=1, keepdims=True)
    return out


def _sips(frames: list[Frame]) -> list[int]:
    """First frames of the right hand's trips to the mouth: the wrist above the neck (KARD's
    drinks take it 0.22 m above; walking, it stays 0.4 m below)."""
    up = [bool(f.skeletons) and bool(_joints(f)[NAMES.index("right_wrist"), 1]
                                     < _joints(f)[NAMES.index("neck"), 1]) for f in frames]
    return [i for i in range(len(up)) if up[i] and (i == 0 or not up[i - 1])]


def _actions(evs: Events) -> list[tuple[str | None, str | None]]:
    return [(e["label"], e["object"]) for e in evs if e["type"] == "action"]


def _contacts(evs: Events) -> list[tuple[str, str | None]]:
    return [(e["type"], e["object"]) for e in evs if e["type"] in ("contact_start",
                                                                   "contact_end")]


# -- (a) the shipped sample from the first frame with the cup in the hand -----------------------
def test_cut_sample_starts_with_the_cup_in_the_hand(cut_sample: Path,
                                                    detector: ObjectDetector) -> None:
    frames, sample = _frames(cut_sample), _frames(SAMPLE)
    assert len(frames) == 179 and frames[0].t_ns == 0 and frames[0].seq == 0
    assert frames[-1].t_ns == sample[-1].t_ns - sample[SAMPLE_FIRST_HELD].t_ns  # 5.93 s
    for mine, theirs in ((frames[0], sample[SAMPLE_FIRST_HELD]), (frames[-1], sample[-1])):
        np.testing.assert_array_equal(mine.skeletons[0].joints_m, theirs.skeletons[0].joints_m)
        np.testing.assert_array_equal(mine.color_bgr, theirs.color_bgr)  # PNG: same pixels
        np.testing.assert_array_equal(mine.depth_mm, theirs.depth_mm)
    assert _cup_at_right_hand(detector, frames[0])
    assert not _cup_at_right_hand(detector, sample[SAMPLE_FIRST_HELD - 1])  # no cup before
    assert len(_sips(frames)) == 1


def test_cut_sample_gives_one_drink_with_the_cup(cut_sample_events: Events) -> None:
    evs = cut_sample_events
    assert _actions(evs) == [("drink", "cup")]
    assert _contacts(evs) == [("contact_start", "cup"), ("contact_end", "cup")]


# -- (b) holding the cup for 20 s, three sips ---------------------------------------------------
def test_three_sips_capture_holds_the_cup_and_sips_three_times(
        three_sips: Path, detector: ObjectDetector) -> None:
    frames = _frames(three_sips)
    assert len(frames) == 595 and frames[-1].t_ns == round(594 * 1e9 / FPS)  # 19.8 s
    assert all(f.skeletons for f in frames)
    sips = _sips(frames)
    assert len(sips) == 3
    # still holds before and between the sips: >= 1.5 s of the very same pose
    joints = np.stack([_joints(f) for f in frames])
    still = np.all(np.abs(np.diff(joints, axis=0)) < 1e-6, axis=(1, 2))
    for lo, hi in zip([0, *sips], sips, strict=False):
        runs = np.diff(np.flatnonzero(np.diff(np.r_[0, still[lo:hi], 0])))[::2]
        assert runs.max() >= 1.5 * FPS
    # the cup is in the hand from frame 0, and in every hold
    assert _cup_at_right_hand(detector, frames[0])
    for i in (sips[0] - 30, sips[1] - 30, sips[2] - 30, len(frames) - 1):
        assert _cup_at_right_hand(detector, frames[i]), f"no cup at the hand in frame {i}"


def test_three_sips_is_one_contact(three_sips_events: Events) -> None:
    assert _contacts(three_sips_events) == [("contact_start", "cup"), ("contact_end", "cup")]


def test_three_sips_gives_three_drinks_with_the_cup(three_sips_events: Events) -> None:
    assert _actions(three_sips_events) == [("drink", "cup")] * 3


# -- (c) walking into view with the cup, then drinking ------------------------------------------
def test_walk_in_capture_enters_with_the_cup(walk_in: Path, detector: ObjectDetector) -> None:
    frames = _frames(walk_in)
    assert len(frames) == 286 and frames[-1].t_ns == round(285 * 1e9 / FPS)  # 9.5 s
    body = [_person(f) for f in frames]
    assert not body[0].any() and not frames[0].skeletons  # nobody in the first frame
    entering = next(i for i, b in enumerate(body) if b.any())
    assert np.flatnonzero(body[entering].any(axis=0)).max() < 40  # at the image's left edge
    seen = [i for i, f in enumerate(frames) if f.skeletons]
    assert seen == list(range(seen[0], len(frames))) and seen[0] >= FPS  # enters after >= 1 s
    k = frames[0].intrinsics
    assert k is not None

    def hip_u(f: Frame) -> float:
        hips = _joints(f)[[NAMES.index("left_hip"), NAMES.index("right_hip")]].mean(axis=0)
        return float(k.fx * hips[0] / hips[2] + k.cx)

    assert entering < seen[0] and hip_u(frames[seen[0]]) < 60  # tracked once half in view
    assert k.cx - 40 < hip_u(frames[-1]) < k.cx + 40
    sips = _sips(frames)
    assert len(sips) == 1 and hip_u(frames[sips[0]]) > k.cx - 60  # drinks where he stopped
    # the cup comes in with the hand: found once the wrist is well inside the image
    def wrist_u(f: Frame) -> float:
        w = _joints(f)[NAMES.index("right_wrist")]
        return float(k.fx * w[0] / w[2] + k.cx)

    first = next(i for i in seen if wrist_u(frames[i]) > 60)
    assert first < sips[0] - FPS
    assert _cup_at_right_hand(detector, frames[first])
    assert _cup_at_right_hand(detector, frames[sips[0] - 45])


def test_walk_in_is_one_contact(walk_in_events: Events) -> None:
    assert _contacts(walk_in_events) == [("contact_start", "cup"), ("contact_end", "cup")]


def test_walk_in_gives_one_drink_with_the_cup(walk_in_events: Events) -> None:
    assert _actions(walk_in_events) == [("drink", "cup")]
