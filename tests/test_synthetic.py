"""The semi-synthetic drink capture: real KARD motion of a person the shipped model never saw,
rendered to RGB-D with a real cup photo in the hand; the real detector, contact and recogniser
must find what is in it, also after a round trip through a capture file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import Imported
from helpers import load_default_model
from synthetic_capture import Held, coffee_cup, write_capture

from drivers import create_source
from drivers.joints import adapt
from edge_app.contact import ContactDetector, detect_in_regions, hand_regions, lift_box
from edge_app.detection.detector import ObjectDetector
from edge_app.spotting import ContactSegmenter


@pytest.fixture(scope="module")
def drink_capture(kard: Imported, tmp_path_factory: pytest.TempPathFactory) -> Path:
    _, ds = kard
    out = tmp_path_factory.mktemp("synth") / "drink.mcap"
    n = write_capture(out, ds.joints("a16_s10_e01"), ds.joint_set, ds.fps,
                      Held(coffee_cup(), 0.14), distance_m=1.8)
    assert n == ds.joints("a16_s10_e01").shape[0] + 90  # 1.5 s still before and after
    return out


def test_detector_contact_and_recogniser_on_the_drink_capture(drink_capture: Path) -> None:
    model = load_default_model().recogniser
    detector = ObjectDetector(min_score=0.12, classes=["cup", "bottle", "cell phone"]).load()
    contact = ContactDetector()
    segmenter = ContactSegmenter(model)
    starts, actions, seen, near = [], [], 0, []
    with create_source(f"replay:{drink_capture}") as src:
        for frame in src.frames():
            assert frame.depth_mm is not None and frame.color_bgr is not None
            assert frame.intrinsics is not None
            sk = frame.skeletons[0]
            joints = adapt(sk.joints_m, sk.joint_set, "canonical15")
            dets = []
            if frame.seq % 2 == 0:  # detection at half the frame rate, as the runtime does
                regions = hand_regions(joints, "canonical15", frame.intrinsics)
                dets = detect_in_regions(detector.detect, frame.color_bgr, regions)
            obs = [o for o in (lift_box(d.label, d.box_xyxy, frame.depth_mm, frame.intrinsics,
                                        d.score) for d in dets) if o is not None]
            cups = [o for o in obs if o.name == "cup"]
            seen += bool(cups)
            near += [float(np.linalg.norm(o.centre_m - joints[8])) for o in cups]
            for e in contact.update(frame.t_ns, joints, "canonical15", obs):
                if e.kind == "start":
                    starts.append(e.object)
                    segmenter.contact_started(e.object, e.t_ns)
            actions += list(segmenter.push(frame))
    actions += list(segmenter.finish())
    assert seen >= 20  # the cup is found in many of the frames where it is held
    assert np.median(near) < 0.15  # and placed in 3D at the hand
    assert "cup" in starts
    assert "drink" in [a.label for a in actions]


def test_the_object_cue_never_turns_the_drink_wrong(kard: Imported) -> None:
    _, ds = kard
    model = load_default_model().recogniser
    drinks = [s.id for s in ds.sequences if s.label == "drink" and s.subject == "10"]
    segs = [ds.joints(i) for i in drinks]
    segs = [adapt(s, ds.joint_set, "canonical15") for s in segs]
    plain = model.predict(segs)
    cued = model.predict(segs, ["cup"] * len(segs))
    assert all(c == "drink" for p, c in zip(plain, cued, strict=True) if p == "drink")
    assert (cued == "drink").sum() >= (plain == "drink").sum()
