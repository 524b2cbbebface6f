"""Cross-dataset labels: dataset name (dataset.json's ``name``) → its label → a shared action.

Only labels naming the same action share a name (a label left out takes no part: UTKinect
``push``); several may share one where other datasets do not distinguish them (NW-UCLA's one- and
two-hand pick-ups); "high throw" gestures stay apart from throwing a thing. A dataset not in the
table takes part with the labels that are shared names already (a home recording's ``sit_down``).
"""

from __future__ import annotations

from collections.abc import Mapping

_MSR = {"a01": "wave", "a02": "wave", "a11": "wave", "a10": "clap", "a13": "bend",
        "a06": "high_throw", "a07": "draw_x", "a08": "draw_tick", "a14": "forward_kick",
        "a15": "side_kick"}

SHARED_ACTIONS: Mapping[str, Mapping[str, str]] = {
    "UTKinect-Action3D": {
        "walk": "walk", "sitDown": "sit_down", "standUp": "stand_up", "pickUp": "pick_up",
        "carry": "carry", "throw": "throw", "waveHands": "wave", "clapHands": "clap",
    },
    "NW-UCLA": {
        "walk_around": "walk", "sit_down": "sit_down", "stand_up": "stand_up",
        "pick_up_one_hand": "pick_up", "pick_up_two_hands": "pick_up", "carry": "carry",
        "throw": "throw",
    },
    "KARD": {
        "walk": "walk", "sit_down": "sit_down", "stand_up": "stand_up", "drink": "drink",
        "phone_call": "phone_call", "horizontal_arm_wave": "wave", "high_arm_wave": "wave",
        "two_hand_wave": "wave", "hand_clap": "clap", "bend": "bend", "high_throw": "high_throw",
        "draw_x": "draw_x", "draw_tick": "draw_tick", "forward_kick": "forward_kick",
        "side_kick": "side_kick",
    },
    "Florence 3D Actions": {
        "sit_down": "sit_down", "stand_up": "stand_up", "drink": "drink",
        "answer_phone": "phone_call", "wave": "wave", "clap": "clap",
    },
    "MSR Action3D": _MSR,
    "MSR Action3D (screen)": _MSR,
}

SHARED_NAMES: frozenset[str] = frozenset(n for row in SHARED_ACTIONS.values()
                                         for n in row.values())


def shared_action(dataset: str, label: str) -> str | None:
    """The shared action name of ``label`` in ``dataset``, or None when it has none."""
    row = SHARED_ACTIONS.get(dataset)
    if row is None:
        return label if label in SHARED_NAMES else None
    return row.get(label)

