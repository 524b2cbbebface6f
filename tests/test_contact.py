"""Objects in 3D (box lifting, ArUco tags, zones) and hand-object contact with hysteresis."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from drivers.joints import joint_names
from drivers.types import Intrinsics
from edge_app.contact import (
    ContactDetector,
    ObjectError,
    ObjectObservation,
    detect_markers,
    lift_box,
)
from edge_app.errors import UsageError

K = Intrinsics(fx=525.0, fy=525.0, cx=319.5, cy=239.5, width=640, height=480)
CUP = ObjectObservation("cup", np.array([0.0, 0.0, 1.0]), np.array([0.04, 0.05, 0.04]),
                        "detector")
RIGHT = joint_names("canonical15").index("right_wrist")


def _hand_at(x: float) -> np.ndarray:
    j = np.full((15, 3), np.nan, np.float32)
    j[RIGHT] = (x, 0.0, 1.0)
    return j


def test_box_distance() -> None:
    assert CUP.distance_m([0.0, 0.0, 1.0]) == 0.0
    assert CUP.distance_m([0.14, 0.0, 1.0]) == pytest.approx(0.10)
    assert CUP.distance_m([0.07, 0.08, 1.0]) == pytest.approx(np.hypot(0.03, 0.03))


def test_contact_needs_min_duration_and_has_hysteresis() -> None:
    det = ContactDetector(enter_m=0.10, exit_m=0.15, min_duration_s=0.3, release_s=0.2)
    # hand distance to the cup box edge over time (0.1 s steps): approach, jitter, leave
    xs = [0.30, 0.13, 0.12, 0.13, 0.13, 0.13, 0.18, 0.13, 0.20, 0.25, 0.25, 0.25]
    #  d:  .26  .09  .08  .09  .09  .09  .14  .09  .16  .21  .21  .21
    events = []
    for i, x in enumerate(xs):
        events += [(e.kind, i) for e in det.update(int(i * 1e8), _hand_at(x), "canonical15",
                                                  [CUP])]
    # near from step 1; active once 0.3 s have passed (step 4); the 0.14 m excursion at step 6
    # is inside the hysteresis band; far from step 8, released 0.2 s later (step 10)
    assert events == [("start", 4), ("end", 10)]


def test_brief_touch_is_not_a_contact_and_lost_objects_end_contacts() -> None:
    det = ContactDetector(min_duration_s=0.3, lost_s=0.5, hold_s=0.5)
    got = [e for i, x in enumerate([0.1, 0.1, 0.3, 0.3])
           for e in det.update(int(i * 1e8), _hand_at(x), "canonical15", [CUP])]
    assert got == []  # 0.1 s near is a pass-by
    for i in range(6):
        list(det.update(int(i * 1e8), _hand_at(0.05), "canonical15", [CUP]))
    assert det.active == [("right_wrist", "cup")]
    ends = list(det.update(int(2e9), _hand_at(0.05), "canonical15", []))  # cup not seen 1.5 s
    assert [e.kind for e in ends] == ["end"]
    det2 = ContactDetector(min_duration_s=0.0)
    assert [e.kind for e in det2.update(0, _hand_at(0.0), "canonical15", [CUP])] == ["start"]
    assert [e.kind for e in det2.finish(int(1e9))] == ["end"]


def test_overlapping_contacts_with_two_objects_are_independent() -> None:
    bottle = ObjectObservation("bottle", np.array([0.1, 0.0, 1.0]), np.full(3, 0.03), "detector")
    det = ContactDetector(min_duration_s=0.0, release_s=0.0)
    got = [(e.kind, e.object) for e in det.update(0, _hand_at(0.05), "canonical15",
                                                  [CUP, bottle])]
    assert sorted(got) == [("start", "bottle"), ("start", "cup")]
    point = [0.12, 0, 1.0]  # beside the bottle, 8 cm past the cup's edge
    assert float(bottle.distance_m(point)) == 0.0
    assert float(CUP.distance_m(point)) == pytest.approx(0.08)


def test_bad_contact_parameters() -> None:
    with pytest.raises(UsageError, match="enter"):
        ContactDetector(enter_m=0.2, exit_m=0.1)


def test_lift_box_takes_the_foreground_depth() -> None:
    depth = np.full((480, 640), 2000, np.uint16)  # wall at 2 m
    depth[200:280, 300:340] = 1000  # cup at 1 m, smaller than its box
    depth[0:10, :] = 0  # holes are ignored
    obs = lift_box("cup", (290, 190, 350, 290), depth, K)
    assert obs is not None
    assert obs.centre_m[2] == pytest.approx(1.0)
    assert obs.centre_m[0] == pytest.approx((320 - K.cx) / K.fx, abs=1e-3)
    empty = np.zeros_like(depth)
    assert lift_box("cup", (290, 190, 350, 290), empty, K) is None  # documented: not placed
    with pytest.raises(ObjectError, match="uint16"):
        lift_box("cup", (290, 190, 350, 290), depth.astype(np.float32), K)  # type: ignore[arg-type]
    with pytest.raises(ObjectError, match="no area"):
        lift_box("cup", (300, 190, 300, 290), depth, K)


def test_aruco_tag_pose_from_a_rendered_marker() -> None:
    side_m, z_m = 0.08, 1.2
    px = round(side_m * K.fx / z_m)  # fronto-parallel marker side in pixels
    marker = cv2.aruco.generateImageMarker(
        cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50), 7, px)
    img = np.full((480, 640, 3), 255, np.uint8)
    u0, v0 = 400, 150
    img[v0:v0 + px, u0:u0 + px] = marker[..., None]
    found = detect_markers(img, K, {7: ("pill_box", side_m), 9: ("keys", 0.05)})
    assert [o.name for o in found] == ["pill_box"]
    c = found[0].centre_m
    cu, cv = u0 + px / 2 - 0.5, v0 + px / 2 - 0.5
    assert c[2] == pytest.approx(z_m, rel=0.03)
    assert c[0] == pytest.approx((cu - K.cx) * z_m / K.fx, abs=0.01)
    assert c[1] == pytest.approx((cv - K.cy) * z_m / K.fy, abs=0.01)
    assert detect_markers(img, K, {}) == []  # unknown ids are ignored
    with pytest.raises(ObjectError, match="dictionary"):
        detect_markers(img, K, {7: ("x", 0.1)}, dictionary="DICT_NOPE")



def test_held_cup_seen_as_a_bowl_stays_one_contact() -> None:
    """The detector calls the held cup "bowl" for a few frames: held_identity keeps the name,
    so there is one cup contact and no bowl contact; a zone named like an object keeps its
    name, and a bowl away from the hand stays a bowl."""
    det = ContactDetector(enter_m=0.10, exit_m=0.15, min_duration_s=0.2, release_s=0.2)
    hand = _hand_at(0.0)

    def seen(name: str, x: float = 0.0, source: str = "detector") -> ObjectObservation:
        return ObjectObservation(name, np.array([x, 0.0, 1.0]), np.full(3, 0.04), source)

    labels = ["cup"] * 4 + ["bowl"] * 3 + ["cup"] * 3
    events = []
    for i, name in enumerate(labels):
        obs = det.held_identity(hand, "canonical15", [seen(name), seen("bowl", 0.6)])
        if i == 5:
            zone = seen("bowl", 0.0, "zone")
            assert [o.name for o in det.held_identity(hand, "canonical15", [zone])] == ["bowl"]
            assert [o.name for o in obs] == ["cup", "bowl"]
        events += [(e.kind, e.object) for e in det.update(int(i * 1e8), hand, "canonical15",
                                                          obs)]
    events += [(e.kind, e.object) for e in det.finish(int(11e8))]
    assert events == [("start", "cup"), ("end", "cup")]


def _run(det: ContactDetector, steps: list[tuple[float, float | None, bool]]
         ) -> list[tuple[str, float, float]]:
    """(kind, t_s of the contact's own time, t_s emitted) for steps of (t_s, hand x or None
    for an untracked hand, cup seen)."""
    out = []
    for t, x, seen in steps:
        hand = _hand_at(x) if x is not None else None
        out += [(e.kind, round(e.t_ns / 1e9, 2), round(e.t_emit_ns / 1e9, 2))
                for e in det.update(int(t * 1e9), hand, "canonical15", [CUP] if seen else [])]
    return out


def test_a_held_cup_lost_at_the_mouth_stays_one_contact() -> None:
    """The cup is not seen for 2 s (occluded at the mouth) while the hand holding it is
    tracked: one contact, one gap bridged. Unseen for longer than hold_s, or with the hand
    lost too (then lost_s), the contact ends."""
    det = ContactDetector(min_duration_s=0.2, release_s=0.2, lost_s=1.0, hold_s=3.0)
    steps = [(i / 10, 0.05, True) for i in range(10)]                     # 0.0-0.9 s in hand
    steps += [(1.0 + i / 10, 0.05, False) for i in range(20)]             # 1.0-2.9 s unseen
    steps += [(3.0 + i / 10, 0.05, True) for i in range(5)]               # seen again
    assert _run(det, steps) == [("start", 0.0, 0.2)]
    assert det.gaps_bridged == 1 and det.starts == 1 and det.ends == 0
    steps = [(3.5 + i / 10, 0.05, False) for i in range(40)]              # gone for good
    assert _run(det, steps) == [("end", 3.4, 6.5)]
    det2 = ContactDetector(min_duration_s=0.0, lost_s=1.0, hold_s=3.0)
    got = _run(det2, [(0.0, 0.05, True)] + [(0.1 * i, None, False) for i in range(1, 15)])
    assert got == [("start", 0.0, 0.0), ("end", 0.0, 1.1)]                # hand lost: lost_s


def test_a_second_contact_starts_at_its_own_approach() -> None:
    """Two drinks in a row: the second contact's start is its own approach, never the first
    one's (a stale 'near since' from before the first contact ended)."""
    det = ContactDetector(min_duration_s=0.2, release_s=0.2, lost_s=0.5, hold_s=0.5)
    steps = [(i / 10, 0.05, True) for i in range(10)]                     # first drink
    steps += [(1.0 + i / 10, None, False) for i in range(10)]             # cup and hand gone
    steps += [(5.0 + i / 10, 0.05, True) for i in range(10)]              # second drink
    got = _run(det, steps)
    assert got == [("start", 0.0, 0.2), ("end", 0.9, 1.5), ("start", 5.0, 5.2)]


def test_a_cup_in_both_hands_is_one_contact() -> None:
    """Per-hand contacts made per object (times in ns): the left hand takes the cup at 10, the
    right joins at 20 and leaves (last near 50), the left lets go (last near 40, certain at
    60): one start (at 10, the left hand's) and one end, at the last time a hand was near, with
    both hands."""
    from edge_app.contact import ContactEvent, ObjectContacts

    per = ObjectContacts()
    hand = [ContactEvent("start", "left_wrist", "cup", 10, 15, 0.05),
            ContactEvent("start", "right_wrist", "cup", 20, 25, 0.03),
            ContactEvent("start", "right_wrist", "bottle", 22, 27, 0.04),
            ContactEvent("end", "right_wrist", "cup", 50, 55, 0.03),
            ContactEvent("end", "left_wrist", "cup", 40, 60, 0.05)]
    got = list(per.feed(hand))
    assert got == [ContactEvent("start", "left_wrist", "cup", 10, 15, 0.05, ("left_wrist",)),
                   ContactEvent("start", "right_wrist", "bottle", 22, 27, 0.04,
                                ("right_wrist",)),
                   ContactEvent("end", "left_wrist", "cup", 50, 60, 0.03,
                                ("left_wrist", "right_wrist"))]
    assert list(per.feed([ContactEvent("end", "left_wrist", "cup", 70, 75, 0.1)])) == []
