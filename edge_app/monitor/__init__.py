"""Activity monitoring: rules over recognised actions and contacts, with persisted state."""

from edge_app.monitor.rules import ActivityMonitor
from edge_app.monitor.state import StateError, StateFile

__all__ = ["ActivityMonitor", "StateError", "StateFile"]
