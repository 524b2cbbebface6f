"""Events the app emits (versioned JSON objects) and the sinks that carry them (JSONL, MQTT)."""

from edge_app.events.schema import EVENT_TYPES, SCHEMA_VERSION, Event, EventError, Sink

__all__ = ["EVENT_TYPES", "SCHEMA_VERSION", "Event", "EventError", "Sink"]
