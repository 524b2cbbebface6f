"""The PNG report a technician looks at: the color frame with the detected board, the floor-plane
inliers, the markers and zones drawn in; the depth; the figures."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import numpy.typing as npt

from calibration.geometry import F64, dist_coeffs, project
from calibration.session import Result

_EDGES = [(a, b) for a in range(8) for b in range(8) if a < b and bin(a ^ b).count("1") == 1]


def overlay(res: Result) -> npt.NDArray[np.uint8]:
    """BGR image: floor inliers tinted green, board corners and axes, markers, zones, base
    frame axes on the floor."""
    import cv2

    cal = res.calibration
    k = cal.intrinsics
    assert res.frame.color_bgr is not None
    img = res.frame.color_bgr.copy()
    h, w = img.shape[:2]
    mask = np.zeros((h, w), np.uint8)
    uv = res.floor.inlier_uv
    mask[uv[:, 1], uv[:, 0]] = 255
    mask = np.asarray(cv2.dilate(mask, np.ones((3, 3), np.uint8)))
    green = np.zeros_like(img)
    green[:] = (60, 200, 60)
    sel = mask > 0
    img[sel] = (0.55 * img[sel] + 0.45 * green[sel]).astype(np.uint8)

    last = res.views[-1]
    for u, v in last.image_points:
        cv2.circle(img, (round(u), round(v)), 3, (0, 0, 255), -1, cv2.LINE_AA)
    t_cb = res.check_final.poses[-1]
    rvec, _ = cv2.Rodrigues(t_cb[:3, :3])
    cv2.drawFrameAxes(img, k.matrix(), dist_coeffs(k), rvec, t_cb[:3, 3], 0.1, 2)

    for mid, det in res.markers.items():
        pts = det.corners.round().astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(img, [pts], True, (255, 128, 0), 2, cv2.LINE_AA)
        cu, cv_ = det.center_px
        cv2.putText(img, f"id {mid}", (round(cu) + 6, round(cv_) - 6), cv2.FONT_HERSHEY_SIMPLEX,
                    0.45, (255, 128, 0), 1, cv2.LINE_AA)

    for zone in cal.zones:
        corners = cal.zone_corners_camera(zone)
        if np.any(corners[:, 2] < 0.05):
            continue
        p = project(k, corners)
        for a, b in _EDGES:
            cv2.line(img, _pt(p[a]), _pt(p[b]), (0, 220, 255), 2, cv2.LINE_AA)
        top = p[np.argmin(p[:, 1])]
        cv2.putText(img, zone.name, (_pt(top)[0], _pt(top)[1] - 6), cv2.FONT_HERSHEY_SIMPLEX,
                    0.5, (0, 220, 255), 1, cv2.LINE_AA)

    axes = np.array([[0, 0, 0], [0.5, 0, 0], [0, 0.5, 0], [0, 0, 0.5]], dtype=np.float64)
    base_cam = cal.base_to_camera(_ahead(cal.T_base_camera, axes))
    if np.all(base_cam[:, 2] > 0.05):
        p = project(k, base_cam)
        for i, col in ((1, (0, 0, 255)), (2, (0, 255, 0)), (3, (255, 0, 0))):
            cv2.arrowedLine(img, _pt(p[0]), _pt(p[i]), col, 2, cv2.LINE_AA, tipLength=0.15)
    return img


def _ahead(t_bc: F64, axes: F64) -> F64:
    """Base-frame axes drawn 1.5 m ahead of the camera on the floor (the base origin is usually
    under or behind the camera, out of view)."""
    fwd = t_bc[:3, :3] @ np.array([0.0, 0.0, 1.0])
    yaw = math.atan2(float(fwd[1]), float(fwd[0]))
    o = t_bc[:3, 3] + 1.5 * np.array([math.cos(yaw), math.sin(yaw), 0.0])
    o[2] = 0.0
    out: F64 = axes + o
    return out


def _pt(p: F64) -> tuple[int, int]:
    return round(float(p[0])), round(float(p[1]))


def figures(res: Result) -> list[str]:
    """The report's text lines (also printed by the CLI)."""
    cal, q = res.calibration, res.calibration.quality
    k = cal.intrinsics

    def f(key: str, fmt: str, scale: float = 1.0) -> str:
        v = q.get(key)
        return format(float(v) * scale, fmt) if isinstance(v, int | float) else "n/a"

    lines = [
        f"device {cal.device_serial}   {cal.created}   {cal.tool_version}",
        f"intrinsics ({q.get('intrinsics_source')}): fx {k.fx:.2f} fy {k.fy:.2f} "
        f"cx {k.cx:.2f} cy {k.cy:.2f}  {k.width}x{k.height}",
        f"board reprojection RMS {f('reprojection_rms_px', '.3f')} px "
        f"(factory {f('factory_reprojection_rms_px', '.3f')} px) in "
        f"{q.get('board_views')} views",
        f"registration: depth - board z = {f('registration_median_mm', '.1f')} mm median, "
        f"{f('registration_rms_mm', '.1f')} mm RMS",
        f"floor: plane RMS {f('plane_rms_m', '.1f', 1000)} mm, inliers "
        f"{f('inlier_ratio', '.0f', 100)}% of valid depth",
        f"camera height {f('camera_height_m', '.3f')} m, pitch {f('pitch_deg', '.2f')}°, "
        f"roll {f('roll_deg', '.2f')}°, yaw {f('yaw_deg', '.2f')}° ({q.get('pose_reference')})",
        f"base position x {cal.T_base_camera[0, 3]:.3f} m, y {cal.T_base_camera[1, 3]:.3f} m",
        f"depth noise {f('depth_noise_mm_at_1m', '.2f')} mm at 1 m; contact distance "
        f"{cal.contact_distance_m:.3f} m (suggested {f('contact_distance_suggested_m', '.3f')})",
    ]
    for z in cal.zones:
        c = z.center_m
        lines.append(f"zone {z.name}: centre ({c[0]:.2f}, {c[1]:.2f}, {c[2]:.2f}) m base")
    for t in cal.tagged_objects:
        lines.append(f"tag {t.marker_id} -> {t.name} ({t.size_m * 1000:.0f} mm)")
    lines.extend(f"note: {n}" for n in res.notes)
    return lines


def write_report(res: Result, path: str | os.PathLike[str]) -> Path:
    """Write the PNG report (overlay, depth with the floor inliers, figures)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    p = Path(path)
    img = overlay(res)
    depth = res.depth_median_mm.astype(np.float64) / 1000.0
    depth[depth == 0] = np.nan
    fig = plt.figure(figsize=(15, 8.2), dpi=100)
    gs = fig.add_gridspec(2, 2, height_ratios=[3, 1.25], width_ratios=[1, 1])
    ax0 = fig.add_subplot(gs[0, 0])
    ax0.imshow(img[:, :, ::-1])
    ax0.set_title("color: board (red), floor inliers (green), zones (yellow), base axes")
    ax0.axis("off")
    ax1 = fig.add_subplot(gs[0, 1])
    im = ax1.imshow(depth, cmap="turbo")
    uv = res.floor.inlier_uv[::7]
    ax1.scatter(uv[:, 0], uv[:, 1], s=0.2, c="white", alpha=0.35, linewidths=0)
    ax1.set_title(f"depth over all frames (m), floor inliers "
                  f"{100 * res.floor.inlier_ratio:.0f}% (white)")
    ax1.axis("off")
    fig.colorbar(im, ax=ax1, fraction=0.035, pad=0.01)
    ax2 = fig.add_subplot(gs[1, :])
    ax2.axis("off")
    ax2.text(0.0, 1.0, "\n".join(figures(res)), va="top", ha="left", family="monospace",
             fontsize=9.5, transform=ax2.transAxes)
    fig.tight_layout()
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p)
    plt.close(fig)
    return p
