"""Objects the hands can touch and the contacts with them: detector boxes lifted to 3D with the
registered depth, ArUco-tagged objects and the calibration's zones (``objects``), and hand-object
contact with hysteresis (``detector``), and what the hands hold (``held``, shared by the
detection and contact stages)."""

from edge_app.contact.detector import HANDS, ContactDetector, ContactEvent, ObjectContacts
from edge_app.contact.held import HeldObjects, Placement
from edge_app.contact.objects import (
    ObjectError,
    ObjectObservation,
    detect_in_regions,
    detect_markers,
    hand_regions,
    lift_box,
    nearest,
    zone_observations,
)

__all__ = ["HANDS", "ContactDetector", "ContactEvent", "HeldObjects", "ObjectContacts",
           "ObjectError", "ObjectObservation", "Placement",
           "detect_in_regions", "detect_markers", "hand_regions", "lift_box", "nearest",
           "zone_observations"]
