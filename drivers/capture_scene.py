"""Skeletons as a foxglove.SceneUpdate (joints as spheres, bones as lines): the one construction
of the ``/skeletons`` channel, used by capture files and by the live view, so a Foxglove layout
made on one shows the other.

Every update first deletes the topic's earlier entities (``SceneEntityDeletion`` All), so the 3D
panel shows exactly the people of that frame, also when a recording is opened mid-way or a person
leaves. Joints are drawn in canonical15 (every joint set adapts to it), in the camera optical
frame ``FRAME_ID``; each entity's metadata carries the stream time, track and source joint set.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from drivers.capture_codec import FRAME_ID
from drivers.errors import DriverError
from drivers.joints import CANONICAL, JOINT_SETS, adapt
from drivers.types import Skeleton

__all__ = ["BONES", "FRAME_ID", "skeleton_scene"]

BONES = (("head", "neck"), ("neck", "spine"), ("neck", "left_shoulder"),
         ("left_shoulder", "left_elbow"), ("left_elbow", "left_wrist"),
         ("neck", "right_shoulder"), ("right_shoulder", "right_elbow"),
         ("right_elbow", "right_wrist"), ("spine", "left_hip"), ("left_hip", "left_knee"),
         ("left_knee", "left_ankle"), ("spine", "right_hip"), ("right_hip", "right_knee"),
         ("right_knee", "right_ankle"), ("left_hip", "right_hip"))
_JOINT_SIZE_M = 0.05
_BONE_THICKNESS_M = 0.02


def skeleton_scene(skeletons: Sequence[Skeleton], t_ns: int, stream_t_ns: int) -> Any:
    """A foxglove.messages.SceneUpdate of ``skeletons`` at time t_ns (what the message and its
    entities are stamped with: the capture's log time, wall clock where the source has one);
    stream_t_ns (the frame's device time) goes into each entity's metadata."""
    from foxglove.messages import (
        SceneEntityDeletion,
        SceneEntityDeletionType,
        SceneUpdate,
    )

    stamp = _timestamp(t_ns)
    return SceneUpdate(
        deletions=[SceneEntityDeletion(timestamp=stamp, type=SceneEntityDeletionType.All)],
        entities=[_entity(s, stamp, stream_t_ns) for s in skeletons])


def _timestamp(t_ns: int) -> Any:
    from foxglove.messages import Timestamp

    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    return Timestamp(sec, nsec)


def _entity(s: Skeleton, stamp: Any, stream_t_ns: int) -> Any:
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

    try:
        j = np.asarray(adapt(s.joints_m, s.joint_set, CANONICAL), dtype=np.float64)
        bones: tuple[tuple[str, str], ...] = BONES
    except DriverError:  # a joint set that does not adapt: its joints, no bones
        j, bones = np.asarray(s.joints_m, dtype=np.float64).reshape(-1, 3), ()
    ok = [bool(np.isfinite(row).all()) for row in j]
    color = Color(r=0.1, g=0.8, b=0.3, a=1.0)
    origin = Pose(position=Vector3(x=0.0, y=0.0, z=0.0),
                  orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))
    size = Vector3(x=_JOINT_SIZE_M, y=_JOINT_SIZE_M, z=_JOINT_SIZE_M)
    spheres = [SpherePrimitive(pose=Pose(position=Vector3(x=p[0], y=p[1], z=p[2]),
                                         orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)),
                               size=size, color=color)
               for p, good in zip(j.tolist(), ok, strict=True) if good]
    idx = {n: i for i, n in enumerate(JOINT_SETS[CANONICAL])}
    points = [Point3(x=float(j[i, 0]), y=float(j[i, 1]), z=float(j[i, 2]))
              for a, b in bones if ok[idx[a]] and ok[idx[b]] for i in (idx[a], idx[b])]
    lines = [LinePrimitive(type=LinePrimitiveLineType.LineList, pose=origin, points=points,
                           thickness=_BONE_THICKNESS_M, color=color)] if points else []
    return SceneEntity(timestamp=stamp, frame_id=FRAME_ID, id=f"person-{s.track_id}",
                       spheres=spheres, lines=lines, metadata=[
                           KeyValuePair(key="stream_t_ns", value=str(int(stream_t_ns))),
                           KeyValuePair(key="track_id", value=str(int(s.track_id))),
                           KeyValuePair(key="joint_set", value=s.joint_set)])
