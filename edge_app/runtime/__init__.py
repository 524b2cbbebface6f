"""The on-device loop: capture, stages, events to sinks, heartbeats, the watchdog."""

from edge_app.runtime.loop import Runtime
from edge_app.runtime.queue import LatestQueue
from edge_app.runtime.stages import FrameContext, Stage
from edge_app.runtime.stats import RunStats

__all__ = ["FrameContext", "LatestQueue", "RunStats", "Runtime", "Stage"]
