"""Object annotations (``objects.csv``) for the public datasets, from what each action implies.

No dataset ships object labels; these are the objects the actions are defined with, in the
detector's COCO names; actions with no (COCO) object are written ``none``, a fact to learn.
"""

from __future__ import annotations

from collections.abc import Iterable

from drivers.skeleton_dataset import ObjectSpan, Segment, SequenceInfo

NONE = "none"

ACTION_OBJECTS: dict[str, dict[str, str]] = {
    # KARD: "drink" (from a glass in the videos' description: a cup), "phone call", "take
    # umbrella"; the cap, the paper ball and the thrown ball are not COCO objects worth trusting.
    "KARD": {"drink": "cup", "phone_call": "cell phone", "take_umbrella": "umbrella"},
    # Florence3D: "drink from a bottle", "answer phone"; read watch has no COCO object.
    "Florence 3D Actions": {"drink": "bottle", "answer_phone": "cell phone"},
    # UTKinect: the carried/picked/pushed things are boxes and bins (not COCO).
    "UTKinect-Action3D": {},
    "MSR Action3D": {},
    # NW-UCLA: the picked-up, dropped, thrown and carried things are boxes, trash and balls of
    # no stated kind, and donning/doffing is a jacket (COCO has none): all "none".
    "NW-UCLA": {},
}


def object_spans(dataset: str, sequences: Iterable[SequenceInfo],
                 segments: Iterable[Segment] = ()) -> list[ObjectSpan]:
    """One row per labelled sequence (whole sequence) or labelled segment (its frames)."""
    table = ACTION_OBJECTS.get(dataset, {})
    rows = [ObjectSpan(s.id, table.get(s.label, NONE), None, None) for s in sequences if s.label]
    rows += [ObjectSpan(g.id, table.get(g.label, NONE), g.start, g.end) for g in segments]
    return rows
