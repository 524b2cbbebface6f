"""Activity monitoring: rules over recognised actions and contacts, with persisted state."""

from edge_app.monitor.rules import ActivityMonitor, MonitorError
from edge_app.monitor.state import StateFile

__all__ = ["ActivityMonitor", "MonitorError", "StateFile"]
