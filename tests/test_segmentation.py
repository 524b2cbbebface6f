"""Segmentation of continuous streams: contact onsets, stream edges, and the retired voting
spotter's rolling windows (the copy the benchmarks keep, ``benchmarks/voting_spotter.py``)."""

from __future__ import annotations

import numpy as np
from conftest import Imported
from helpers import load_default_model

from benchmarks.voting_spotter import VotingSpotter
from drivers.joints import adapt
from drivers.types import Frame, Skeleton
from edge_app.recognition.nbnn import NBNNClassifier
from edge_app.spotting import ContactSegmenter, DecodingSpotter, SpottedAction


def _frames(joints: np.ndarray, fps: float, joint_set: str, t0_ns: int = 0, seq0: int = 0):
    conf = np.ones(joints.shape[1], np.float32)
    for i, j in enumerate(joints):
        yield Frame(seq=seq0 + i, t_ns=t0_ns + int(i * 1e9 / fps), t_host_ns=0,
                    skeletons=(Skeleton(0, joint_set, j, conf),), source_kind="replay")


def test_contact_onset_segments_an_unseen_persons_drink(kard: Imported) -> None:
    """KARD subject 10 (held out of the shipped model) drinks; with no spotter claiming the
    contact span, the cup contact's own segment (the drink's mean training length from where
    the hand starts moving) is classified with the cup as object cue."""
    _, ds = kard
    model = load_default_model().recogniser
    seg = ContactSegmenter(model)
    assert seg.knows("cup") and not seg.knows("none") and not seg.knows("remote")
    joints = ds.joints("a16_s10_e01")  # drink
    found = []
    for i, f in enumerate(_frames(joints, ds.fps, ds.joint_set)):
        if i == 0:
            seg.contact_started("cup", f.t_ns)
            seg.contact_started("cup", f.t_ns)  # a second start while it is open: the same
        found.extend(seg.push(f))
    found.extend(seg.finish())
    assert [(d.label, d.object) for d in found] == [("drink", "cup")]
    length_s = (found[0].t_end_ns - found[0].t_start_ns) / 1e9
    expected = model.train_durations_s_["drink"]
    assert length_s <= expected + 0.05 and length_s > 0.5 * expected


def _held_then(still_s: float, joints: np.ndarray, fps: float) -> np.ndarray:
    """``still_s`` of the first pose (holding the cup still), then the motion."""
    return np.concatenate([np.repeat(joints[:1], int(still_s * fps), axis=0), joints])


def test_the_contact_segment_starts_where_the_hand_moves(kard: Imported) -> None:
    """The cup in the hand 2 s before the drink: the segment starts at the hand's movement, not
    at the onset (which would put the still hold into it), and is a drink with the cup."""
    _, ds = kard
    seg = ContactSegmenter(load_default_model().recogniser)
    joints = _held_then(2.0, ds.joints("a16_s10_e02"), ds.fps)
    found = []
    for i, f in enumerate(_frames(joints, ds.fps, ds.joint_set)):
        if i == 0:
            seg.contact_started("cup", f.t_ns)
        found.extend(seg.push(f))
    found.extend(seg.finish())
    assert [(d.label, d.object) for d in found] == [("drink", "cup")]
    assert found[0].t_start_ns >= 1.9e9 and found[0].seq_start >= int(1.9 * ds.fps)


def test_holding_still_is_no_action(kard: Imported) -> None:
    """6 s of one pose with the cup in the hand, the contact ended: nothing."""
    _, ds = kard
    seg = ContactSegmenter(load_default_model().recogniser, wait_s=0.5)
    joints = _held_then(6.0, ds.joints("a16_s10_e01")[:1], ds.fps)
    found = []
    for i, f in enumerate(_frames(joints, ds.fps, ds.joint_set)):
        if i == 0:
            seg.contact_started("cup", f.t_ns)
        if i == 120:
            seg.contact_ended("cup", f.t_ns)
        found.extend(seg.push(f))
    found.extend(seg.finish())
    assert found == []


def test_spotted_actions_in_a_contact_span_take_its_object(kard: Imported) -> None:
    """Hand-made spotted actions against a cup contact from 1 s to 9 s (times in seconds): a
    drink in it is the cup's (however many); a walk in it, or a drink after it, is not; a span
    the spotter claimed gives no segment of its own."""
    _, ds = kard
    seg = ContactSegmenter(load_default_model().recogniser, wait_s=0.5)
    s = 1_000_000_000

    def act(label: str, t0: float, t1: float) -> SpottedAction:
        return SpottedAction(label, int(t0 * s), int(t1 * s), 0.5, int(t0 * 30), int(t1 * 30))

    seg.contact_started("cup", 1 * s)
    assert seg.claim(act("drink", 2.0, 5.0)) == (True, "cup")  # while the contact is open
    assert seg.claim(act("walk", 2.0, 5.0)) == (False, None)
    seg.contact_ended("cup", 9 * s)
    assert seg.claim(act("drink", 6.0, 8.5)) == (True, "cup")  # a second sip, reported late
    assert seg.claim(act("drink", 9.5, 12.0)) == (False, None)  # after the contact
    seg.contact_started("remote", 20 * s)  # the model has no action with it: as it is
    assert seg.claim(act("wave", 21.0, 23.0)) == (True, None)
    joints = _held_then(0.0, ds.joints("a16_s10_e01"), ds.fps)
    found = [d for f in _frames(joints, ds.fps, ds.joint_set, t0_ns=s) for d in seg.push(f)]
    assert found + list(seg.finish()) == []


def test_contact_at_stream_end_is_classified_on_what_there_is(kard: Imported) -> None:
    _, ds = kard
    seg = ContactSegmenter(load_default_model().recogniser)
    joints = ds.joints("a16_s10_e02")
    frames = list(_frames(joints, ds.fps, ds.joint_set))
    out = []
    for f in frames:
        out.extend(seg.push(f))
    seg.contact_started("cup", frames[-1].t_ns)  # onset on the very last frame: too short
    out.extend(seg.finish())
    assert out == []


def test_decoding_a_still_person_reports_nothing(kard: Imported) -> None:
    """'Nothing happening' (a person standing still) yields no action."""
    _, ds = kard
    still = np.repeat(ds.joints("a17_s10_e01")[:1], 300, axis=0)  # 10 s of one pose
    still = still + np.random.default_rng(0).normal(scale=0.005, size=still.shape)
    spotter = DecodingSpotter(load_default_model().spotter_part("decoding"))
    found = []
    for f in _frames(still.astype(np.float32), ds.fps, ds.joint_set):
        found.extend(spotter.push(f))
    found.extend(spotter.finish())
    assert found == []


def test_stream_start_and_end_are_handled(kard: Imported) -> None:
    """An action cut at the start of the stream and one running into its end are both still
    found; an empty stream and a stream of three frames give nothing."""
    _, ds = kard
    model = load_default_model().spotter_part("decoding")  # KARD subject 10 is held out
    walk = ds.joints("a14_s10_e01")
    spotter = DecodingSpotter(model)
    found = []
    for f in _frames(walk, ds.fps, ds.joint_set):
        found.extend(spotter.push(f))
    found.extend(spotter.finish())
    assert "walk" in [d.label for d in found]
    assert all(d.t_emit_ns >= d.t_end_ns for d in found)
    empty = DecodingSpotter(model)
    assert list(empty.finish()) == []
    short = DecodingSpotter(model)
    got = [d for f in _frames(walk[:3], ds.fps, ds.joint_set) for d in short.push(f)]
    assert got + list(short.finish()) == []


def test_voting_finds_two_concatenated_segments_in_order(kard: Imported) -> None:
    """A recogniser of three KARD actions (subjects 1-9) and an unseen person's (subject 10)
    high throw followed by a drink and 2 s of standing still, frame after frame: the voting
    spotter (the benchmarks' copy) reports the two labels in order, the boundary where the
    segments meet (frame 91, within a third of a second), each final only after its end."""
    _, ds = kard
    ids = {s.id for s in ds.sequences}

    def joints(seq_id: str) -> np.ndarray:
        return adapt(ds.joints(seq_id), ds.joint_set, "canonical15")

    train = [(f"a{a}_s{s:02d}_e{e:02d}", lab) for a, lab in
             (("05", "high_throw"), ("14", "walk"), ("16", "drink"))
             for s in range(1, 10) for e in (1, 2)]
    train = [(i, lab) for i, lab in train if i in ids]
    model = NBNNClassifier(joint_set="canonical15", n_components=16).fit(
        [joints(i) for i, _ in train], [lab for _, lab in train], fps=ds.fps)
    throw, drink = joints("a05_s10_e01"), joints("a16_s10_e01")
    spotter = VotingSpotter(model)
    d = sorted(model.train_durations_s_.values())  # ≈ 2.9, 4.2, 6.9 s
    # window lengths: the 20/50/85 % quantiles of the three mean durations, to 0.1 s
    hand = (d[0] + 0.4 * (d[1] - d[0]), d[1], d[1] + 0.7 * (d[2] - d[1]))
    assert spotter.scales_ns == [int(round(s, 1) * 1e9) for s in hand]
    still = np.repeat(drink[-1:], 60, axis=0)  # then 2 s standing still
    frames = list(_frames(np.concatenate([throw, drink, still]), ds.fps, "canonical15"))
    got = [d for f in frames for d in spotter.push(f)] + list(spotter.finish())
    assert [d.label for d in got] == ["high_throw", "drink"]
    assert abs(got[1].seq_start - len(throw)) <= ds.fps / 3
    assert got[0].seq_start <= 5 and got[1].seq_end >= len(throw) + len(drink) - 5
    assert all(d.t_emit_ns >= d.t_end_ns for d in got)
