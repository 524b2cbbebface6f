"""Semi-synthetic RGB-D captures: real skeleton motion (a dataset sequence) rendered into depth
and color frames with real camera intrinsics, and a real photo of an object composited where
the hand holds it. For tests and the README demo: the real detector must find the object, the
contact must fire and the action must be recognised, all through the normal capture path.

Rendering: the body is capsules along the skeleton's bones (painter's order, far to near) over
a floor and a back wall (``edge_app.pose.body_render``); depth is registered to color.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from drivers.capture import CaptureWriter
from drivers.joints import adapt, joint_names
from drivers.types import Frame, Intrinsics, Skeleton
from edge_app.errors import EdgeAppError
from edge_app.pose.body_render import KINECT_640, background, render


class SyntheticError(EdgeAppError, ValueError):
    """The inputs of the generator are unusable (no such sequence, no image package)."""


@dataclass(frozen=True)
class Held:
    """An object photo held in ``hand`` from frame ``start`` to ``end`` (inclusive)."""

    image_bgr: npt.NDArray[np.uint8]  # a crop of the object, background included
    size_m: float  # physical height of the crop
    hand: str = "right_wrist"
    start: int = 0
    end: int = -1


def coffee_cup() -> npt.NDArray[np.uint8]:
    """The cup of scikit-image's bundled coffee.png (a real photo), as BGR."""
    try:
        from skimage import data
    except ImportError:
        raise SyntheticError("scikit-image is needed for the bundled photo: pip install "
                             "scikit-image (it is in the [test] extra)") from None
    rgb = data.coffee()
    return np.ascontiguousarray(rgb[10:280, 150:440, ::-1])


def _paste(color: npt.NDArray[np.uint8], depth: npt.NDArray[np.uint16], obj: Held,
           p: npt.NDArray[np.float32], k: Intrinsics) -> None:
    import cv2

    if not (np.all(np.isfinite(p)) and p[2] > 0.2):
        return
    h_px = max(4, round(k.fy * obj.size_m / p[2]))
    w_px = max(4, round(h_px * obj.image_bgr.shape[1] / obj.image_bgr.shape[0]))
    patch = cv2.resize(obj.image_bgr, (w_px, h_px), interpolation=cv2.INTER_AREA)
    u = round(k.fx * p[0] / p[2] + k.cx) - w_px // 2
    v = round(k.fy * p[1] / p[2] + k.cy) - h_px // 2
    u0, v0 = max(0, u), max(0, v)
    u1, v1 = min(color.shape[1], u + w_px), min(color.shape[0], v + h_px)
    if u1 <= u0 or v1 <= v0:
        return
    color[v0:v1, u0:u1] = patch[v0 - v:v1 - v, u0 - u:u1 - u]
    depth[v0:v1, u0:u1] = int((p[2] - 0.05) * 1000)  # the object is in front of the hand


def frames(joints_m: npt.NDArray[np.float32], joint_set: str, fps: float, held: Held | None,
           k: Intrinsics = KINECT_640, distance_m: float = 1.8, pre_s: float = 1.5,
           post_s: float = 1.5, device_id: str = "synthetic", anchor: int = 0,
           min_joints_in_view: int = 0) -> Iterator[Frame]:
    """Frames of the sequence placed ``distance_m`` from the camera (its hip centre at frame
    ``anchor``), with ``pre_s``/``post_s`` seconds of the first/last pose standing still. A
    frame carries the skeleton only when at least ``min_joints_in_view`` joints project into
    the image (a tracker does not see a person outside it)."""
    j = np.asarray(joints_m, dtype=np.float32)
    first = adapt(j[anchor:anchor + 1], joint_set, "canonical15")[0]
    hips = first[[9, 12]].mean(axis=0)
    # hip centre straight ahead at distance_m; the body's vertical middle at the image centre
    mid_y = (float(np.nanmin(first[:, 1])) + float(np.nanmax(first[:, 1]))) / 2
    j = j - np.array([hips[0], mid_y, hips[2] - distance_m], dtype=np.float32)
    n_pre, n_post = round(pre_s * fps), round(post_s * fps)
    seq = np.concatenate([np.repeat(j[:1], n_pre, 0), j, np.repeat(j[-1:], n_post, 0)])
    feet_y = float(np.nanmax(adapt(j, joint_set, "canonical15")[:, [11, 14], 1]))
    bg_depth, bg_color = background(k, camera_height_m=feet_y, wall_m=distance_m + 1.5)
    hand = joint_names("canonical15").index(held.hand) if held else 0
    end = (held.end if held and held.end >= 0 else len(j) - 1) if held else -1
    conf = np.ones(j.shape[1], np.float32)
    for i, pose in enumerate(seq):
        depth, color = render(pose, joint_set, k, bg_depth, bg_color)
        src = i - n_pre
        if held is not None and held.start <= src <= end:
            _paste(color, depth, held, adapt(pose, joint_set, "canonical15")[hand], k)
        t_ns = round(i * 1e9 / fps)
        seen = joints_in_view(pose, k) >= min_joints_in_view
        yield Frame(seq=i, t_ns=t_ns, t_host_ns=t_ns, depth_mm=depth, color_bgr=color,
                    depth_registered=True, intrinsics=k,
                    skeletons=(Skeleton(0, joint_set, pose, conf),) if seen else (),
                    device_id=device_id,
                    source_kind="replay", meta={"synthetic": "1"})


def joints_in_view(pose_m: npt.NDArray[np.float32], k: Intrinsics) -> int:
    """How many joints of one pose (J, 3), camera optical frame, project into the image."""
    p = np.asarray(pose_m, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = k.fx * p[:, 0] / p[:, 2] + k.cx
        v = k.fy * p[:, 1] / p[:, 2] + k.cy
    inside = (p[:, 2] > 0.2) & (u >= 0) & (u < k.width) & (v >= 0) & (v < k.height)
    return int(np.count_nonzero(inside))


def write_capture(out: str | os.PathLike[str], joints_m: npt.NDArray[np.float32],
                  joint_set: str, fps: float, held: Held | None,
                  color_format: Literal["png", "jpeg"] = "jpeg",
                  **options: Any) -> int:
    """Render and record; returns the number of frames written."""
    n = 0
    with CaptureWriter(Path(out), color_format=color_format) as w:
        for f in frames(joints_m, joint_set, fps, held, **options):
            w.write_frame(f)
            n += 1
    return n
