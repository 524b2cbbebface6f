"""A live view for the technician over the Foxglove WebSocket protocol, in the optical frame.

Channels as in capture files: ``/skeletons`` and ``/zones`` (SceneUpdate), ``/detections`` and
``/events`` (JSON); camera images (``/camera/color``) only with ``live.images: true`` (it is
someone's home). Bound to 127.0.0.1 unless ``live.host`` says otherwise.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from calibration.schema import Zone
from drivers.capture_codec import TOPIC_DETECTIONS, TOPIC_EVENTS, json_schema_spec
from drivers.capture_scene import FRAME_ID, skeleton_scene
from edge_app.config import LiveConfig
from edge_app.errors import EdgeAppError
from edge_app.events.schema import Event
from edge_app.runtime.stages import NOTHING, Added, FrameContext

log = logging.getLogger(__name__)


class LiveError(EdgeAppError, OSError):
    """The live view could not start (port in use, foxglove-sdk missing)."""


class LiveView:
    """Both a stage (publishes each frame's skeletons and detections) and a sink (events)."""

    name = "live"

    def __init__(self, cfg: LiveConfig, zones: Sequence[Zone] = ()) -> None:
        self.cfg = cfg
        self.zones = list(zones)
        self.server: Any = None
        self.port: int | None = None
        self._ch: dict[str, Any] = {}
        self._ctx: Any = None
        self.published = 0

    def open(self) -> None:
        if self.server is not None:
            return
        try:
            import foxglove
            from foxglove.channels import CompressedImageChannel, SceneUpdateChannel
        except ImportError as exc:
            raise LiveError(f"--live needs foxglove-sdk ({exc}); pip install foxglove-sdk"
                            ) from None
        ctx = self._ctx = foxglove.Context()  # dropping the context closes its channels
        try:
            self.server = foxglove.start_server(name="edge-app", host=self.cfg.host,
                                                port=self.cfg.port, context=ctx)
        except Exception as exc:  # the SDK raises its own types for bind failures
            raise LiveError(f"live view cannot listen on {self.cfg.host}:{self.cfg.port} "
                            f"({exc}); set live.port to a free port") from None
        self._ch = {
            "skeletons": SceneUpdateChannel("/skeletons", context=ctx),
            "zones": SceneUpdateChannel("/zones", context=ctx),
            "detections": _json_channel(foxglove, TOPIC_DETECTIONS, ctx),
            "events": _json_channel(foxglove, TOPIC_EVENTS, ctx),
        }
        if self.cfg.images:
            self._ch["color"] = CompressedImageChannel("/camera/color", context=ctx)
        self.port = int(self.server.port)
        log.info("live view: ws://%s:%d (Foxglove: open connection)", self.cfg.host, self.port)
        self._publish_zones()

    # -- stage --------------------------------------------------------------------------------
    def process(self, ctx: FrameContext) -> Added:
        if self.server is None:
            return NOTHING
        t = ctx.frame.t_ns
        self._ch["skeletons"].log(skeleton_scene(ctx.skeletons, time.time_ns(), t))
        self._ch["detections"].log({"t_ns": t, "seq": ctx.frame.seq,
                                    "objects": [d.to_json() for d in ctx.objects]})
        if "color" in self._ch and ctx.frame.color_bgr is not None:
            self._log_image(ctx)
        self.published += 1
        return NOTHING

    def _publish_zones(self) -> None:
        if not self.zones:
            return
        from foxglove.messages import (
            Color,
            CubePrimitive,
            Pose,
            Quaternion,
            SceneEntity,
            SceneUpdate,
            Vector3,
        )

        ents = []
        for z in self.zones:
            lo, hi = np.asarray(z.min_m, float), np.asarray(z.max_m, float)
            c = (lo + hi) / 2
            ents.append(SceneEntity(frame_id=z.frame, id=f"zone-{z.name}",
                                    cubes=[CubePrimitive(
                                        pose=Pose(position=Vector3(x=c[0], y=c[1], z=c[2]),
                                                  orientation=Quaternion(x=0, y=0, z=0, w=1)),
                                        size=Vector3(x=hi[0] - lo[0], y=hi[1] - lo[1],
                                                     z=hi[2] - lo[2]),
                                        color=Color(r=0.2, g=0.4, b=1.0, a=0.25))]))
        self._ch["zones"].log(SceneUpdate(entities=ents))

    def _log_image(self, ctx: FrameContext) -> None:
        import cv2
        from foxglove.messages import CompressedImage

        img = ctx.frame.color_bgr
        assert img is not None
        ok, jpg = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 70])
        if ok:
            self._ch["color"].log(CompressedImage(frame_id=FRAME_ID, data=jpg.tobytes(),
                                                  format="jpeg"))

    def finish(self, ctx: FrameContext | None) -> list[Event]:
        return []

    def info(self) -> dict[str, Any]:
        return {"port": self.port, "host": self.cfg.host, "images": self.cfg.images}

    # -- sink ---------------------------------------------------------------------------------
    def emit(self, event: Event) -> None:
        if self.server is not None:
            self._ch["events"].log(event.to_dict())

    def health(self) -> dict[str, Any]:
        return {"sink": self.name, "port": self.port, "published": self.published}

    def close(self) -> None:
        if self.server is not None:
            self.server.stop()
            self.server = None
            self._ch = {}
            self._ctx = None


def _json_channel(foxglove: Any, topic: str, ctx: Any) -> Any:
    """A JSON channel with the capture's named JSON schema of ``topic`` (not ``schema-…``)."""
    name, data = json_schema_spec(topic)
    return foxglove.Channel(topic, schema=foxglove.Schema(name=name, encoding="jsonschema",
                                                          data=data),
                            message_encoding="json", context=ctx)
