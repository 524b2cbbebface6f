"""Objects the hands can touch, contact with them, and what the hands hold."""

from edge_app.contact.detector import HANDS, ContactDetector, ContactEvent, ObjectContacts
from edge_app.contact.held import HeldObjects, Placement
from edge_app.contact.objects import (
    ObjectError,
    ObjectObservation,
    detect_in_regions,
    detect_markers,
    hand_regions,
    lift_box,
    zone_observations,
)

__all__ = ["HANDS", "ContactDetector", "ContactEvent", "HeldObjects", "ObjectContacts",
           "ObjectError", "ObjectObservation", "Placement",
           "detect_in_regions", "detect_markers", "hand_regions", "lift_box",
           "zone_observations"]
