"""A live view for the technician: the Foxglove WebSocket protocol (``foxglove-sdk``), so the
Foxglove app shows what the robot sees, in 3D, in the camera optical frame.

Channels: ``/skeletons`` (foxglove.SceneUpdate: joints as spheres, bones as lines),
``/detections`` (JSON: the last detector result), ``/zones`` (SceneUpdate cubes, when a
calibration with zones is loaded), ``/events`` (JSON: every event). Camera images
(``/camera/color``, JPEG) only when ``live.images: true`` — it is someone's home. Bound to
127.0.0.1 unless ``live.host`` says otherwise.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import Any

import numpy as np

from calibration.schema import Zone
from drivers.joints import CANONICAL, JOINT_SETS, adapt
from edge_app.config import LiveConfig
from edge_app.errors import EdgeAppError
from edge_app.events.schema import Event
from edge_app.runtime.stages import NOTHING, Added, FrameContext

log = logging.getLogger(__name__)
FRAME_ID = "camera"
_BONES = (("head", "neck"), ("neck", "spine"), ("neck", "left_shoulder"),
          ("left_shoulder", "left_elbow"), ("left_elbow", "left_wrist"),
          ("neck", "right_shoulder"), ("right_shoulder", "right_elbow"),
          ("right_elbow", "right_wrist"), ("spine", "left_hip"), ("left_hip", "left_knee"),
          ("left_knee", "left_ankle"), ("spine", "right_hip"), ("right_hip", "right_knee"),
          ("right_knee", "right_ankle"), ("left_hip", "right_hip"))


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
            "detections": foxglove.Channel("/detections", context=ctx),
            "events": foxglove.Channel("/events", context=ctx),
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
        from foxglove.messages import SceneUpdate

        t = ctx.frame.t_ns
        ents = [self._skeleton_entity(s.track_id, s.joint_set, s.joints_m, t)
                for s in ctx.skeletons]
        self._ch["skeletons"].log(SceneUpdate(entities=ents))
        self._ch["detections"].log({"t_ns": t, "seq": ctx.frame.seq,
                                    "objects": [d.to_json() for d in ctx.objects]})
        if "color" in self._ch and ctx.frame.color_bgr is not None:
            self._log_image(ctx)
        self.published += 1
        return NOTHING

    def _skeleton_entity(self, track: int, joint_set: str, joints: np.ndarray, t_ns: int) -> Any:
        from foxglove.messages import (
            Color,
            KeyValuePair,
            LinePrimitive,
            LinePrimitiveLineType,
            Point3,
            Pose,
            Quaternion,
            SceneEntity,
            SpherePrimitive,
            Vector3,
        )

        j = joints if joint_set == CANONICAL else adapt(joints, joint_set, CANONICAL)
        names = JOINT_SETS[CANONICAL]
        ok = np.asarray(~np.isnan(j).any(axis=1), dtype=bool)
        color = Color(r=0.1, g=0.8, b=0.3, a=1.0)
        ident = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
        spheres = [SpherePrimitive(pose=Pose(position=Vector3(x=float(p[0]), y=float(p[1]),
                                                              z=float(p[2])), orientation=ident),
                                   size=Vector3(x=0.05, y=0.05, z=0.05), color=color)
                   for p, good in zip(j, ok, strict=True) if good]
        idx = {n: i for i, n in enumerate(names)}
        pts = []
        for a, b in _BONES:
            ia, ib = idx[a], idx[b]
            if ok[ia] and ok[ib]:
                pts += [Point3(x=float(j[ia, 0]), y=float(j[ia, 1]), z=float(j[ia, 2])),
                        Point3(x=float(j[ib, 0]), y=float(j[ib, 1]), z=float(j[ib, 2]))]
        lines = [LinePrimitive(type=LinePrimitiveLineType.LineList, points=pts, thickness=0.02,
                               color=color, pose=Pose(position=Vector3(x=0.0, y=0.0, z=0.0),
                                                      orientation=ident))] if pts else []
        return SceneEntity(frame_id=FRAME_ID, id=f"person-{track}", spheres=spheres, lines=lines,
                           metadata=[KeyValuePair(key="stream_t_ns", value=str(t_ns))])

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
