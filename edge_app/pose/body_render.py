"""The body as registered depth and color: capsules along the bones over a floor and a back wall
(for ``tools/synthetic_capture.py`` and the camera path). A capsule of radius r is drawn at its
centre's z − r/2: what a keypoint lifted with this depth reads.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from drivers.joints import adapt, joint_names
from drivers.types import Intrinsics

# PrimeSense / Kinect v1 factory values for the 640x480 depth registered to color.
KINECT_640 = Intrinsics(fx=525.0, fy=525.0, cx=319.5, cy=239.5, width=640, height=480)
BONES = (("head", "neck"), ("neck", "spine"), ("left_shoulder", "right_shoulder"),
         ("left_shoulder", "left_elbow"), ("left_elbow", "left_wrist"),
         ("right_shoulder", "right_elbow"), ("right_elbow", "right_wrist"),
         ("left_hip", "right_hip"), ("spine", "left_hip"), ("spine", "right_hip"),
         ("left_hip", "left_knee"), ("left_knee", "left_ankle"), ("right_hip", "right_knee"),
         ("right_knee", "right_ankle"))
RADIUS_M = {"head": 0.10, "spine": 0.14, "neck": 0.07}
LIMB_RADIUS_M = 0.05  # every bone whose first joint has no entry in RADIUS_M


def background(k: Intrinsics, camera_height_m: float, wall_m: float
               ) -> tuple[npt.NDArray[np.uint16], npt.NDArray[np.uint8]]:
    """Depth and color of a back wall at wall_m and a level floor camera_height_m below."""
    v, _ = np.mgrid[0:k.height, 0:k.width].astype(np.float64)
    ray_y = (v - k.cy) / k.fy  # y down
    z_floor = np.where(ray_y > 1e-6, camera_height_m / np.maximum(ray_y, 1e-6), np.inf)
    z = np.minimum(z_floor, wall_m)
    depth = np.round(z * 1000).astype(np.uint16)
    color = np.empty((k.height, k.width, 3), np.uint8)
    floor = z_floor < wall_m
    shade = np.clip(200 - 40 * ray_y, 0, 255).astype(np.uint8)
    color[...] = np.stack([shade, shade - 10, shade - 25], axis=-1)[..., :3]
    color[floor] = (90, 110, 140)
    return depth, color


def _blobs(j: npt.NDArray[np.float32]) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Centres (N, 3) and radii (N,) of the discs: 8 a known bone, then the head."""
    names = joint_names("canonical15")
    a = np.array([names.index(x) for x, _ in BONES])
    b = np.array([names.index(y) for _, y in BONES])
    r = np.array([RADIUS_M.get(x, LIMB_RADIUS_M) for x, _ in BONES])
    ok = np.isfinite(j[a]).all(axis=1) & np.isfinite(j[b]).all(axis=1)
    t = np.linspace(0, 1, 8)[None, :, None]
    pts = j[a[ok]][:, None, :] * (1 - t) + j[b[ok]][:, None, :] * t  # (B, 8, 3) float64
    radii = np.repeat(r[ok], 8)
    return (np.concatenate([pts.reshape(-1, 3), j[names.index("head")][None].astype(np.float64)]),
            np.append(radii, RADIUS_M["head"]))


def render(joints_m: npt.NDArray[np.float32], joint_set: str, k: Intrinsics,
           bg_depth: npt.NDArray[np.uint16], bg_color: npt.NDArray[np.uint8]
           ) -> tuple[npt.NDArray[np.uint16], npt.NDArray[np.uint8]]:
    """One frame: body capsules drawn far to near into copies of the background."""
    import cv2

    j = adapt(joints_m, joint_set, "canonical15")
    depth, color = bg_depth.copy(), bg_color.copy()
    p, r = _blobs(j)
    z = p[:, 2]
    order = np.argsort(-z, kind="stable")
    order = order[z[order] > 0.2]
    with np.errstate(invalid="ignore", divide="ignore"):
        u = np.rint(k.fx * p[:, 0] / z + k.cx)
        v = np.rint(k.fy * p[:, 1] / z + k.cy)
        rad = np.maximum(1, np.rint(k.fx * r / z))
        d = np.trunc((z - r * 0.5) * 1000)
        # the head disc (last) in float32 arithmetic, as its joint is float32
        h = j[joint_names("canonical15").index("head")]
        u[-1], v[-1] = np.rint(k.fx * h[0] / h[2] + k.cx), np.rint(k.fy * h[1] / h[2] + k.cy)
        rad[-1] = max(1, np.rint((k.fx * RADIUS_M["head"]) / h[2]))
        d[-1] = np.trunc((h[2] - RADIUS_M["head"] * 0.5) * 1000)
    for ui, vi, ri, di in zip(u[order].astype(int).tolist(), v[order].astype(int).tolist(),
                              rad[order].astype(int).tolist(), d[order].astype(int).tolist(),
                              strict=True):
        cv2.circle(depth, (ui, vi), ri, di, -1)
        cv2.circle(color, (ui, vi), ri, (60, 90, 160), -1)
    return depth, color
