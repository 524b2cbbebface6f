"""One report per action: the arbitration between contact-segmented and window-spotted actions,
on hand-made detections (times in seconds)."""

from __future__ import annotations

from edge_app.spotting import ContactSpan, SpottedAction
from edge_app.spotting.arbitration import Arbiter

S = 1_000_000_000


def _act(label: str, t0: float, t1: float, obj: str | None = None) -> SpottedAction:
    return SpottedAction(label, int(t0 * S), int(t1 * S), 0.5, int(t0 * 10), int(t1 * 10),
                         object=obj)


def test_a_window_over_a_contact_drink_is_merged_into_it() -> None:
    arb = Arbiter({"cup": ["drink"]})
    arb.contact_action(_act("drink", 1.5, 4.2, "cup"))
    assert arb.decide(_act("drink", 2.0, 5.0)) == "merged"          # same label
    assert arb.decide(_act("walk", 3.0, 8.0)) == "report"           # incompatible with a cup
    assert arb.decide(_act("drink", 4.2, 6.0)) == "report"          # touches, no overlap
    assert arb.decide(_act("clap", 10.0, 12.0)) == "report"         # elsewhere


def test_a_window_spanning_two_contact_drinks_is_dropped() -> None:
    arb = Arbiter({"cup": ["drink"]})
    arb.contact_action(_act("drink", 1.5, 4.2, "cup"))
    arb.contact_action(_act("drink", 9.1, 11.8, "cup"))
    assert arb.decide(_act("drink", 3.0, 10.0)) == "straddles"
    assert arb.decide(_act("walk", 3.0, 10.0)) == "straddles"
    assert arb.counts == {"straddles": 2}


def test_open_contact_segments_claim_their_compatible_actions() -> None:
    """A segment still open (not classified yet): a window of an action seen with its object is
    merged; of another action, reported; a segment of an object the model has no actions for
    claims whatever overlaps it."""
    arb = Arbiter({"cup": ["drink"], "refrigerator": ["open_fridge"]})
    cup_open = [ContactSpan(int(20 * S), int(23 * S), "cup")]
    assert arb.decide(_act("drink", 19.0, 22.0), cup_open) == "merged"
    assert arb.decide(_act("sit_down", 19.0, 22.0), cup_open) == "report"
    unknown = [ContactSpan(int(20 * S), int(23 * S), None)]
    assert arb.decide(_act("sit_down", 19.0, 22.0), unknown) == "merged"
    assert arb.decide(_act("drink", 19.0, 22.0), cup_open + unknown) == "straddles"
