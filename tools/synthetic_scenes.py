"""Exact synthetic scenes for tests and rehearsal: a ray caster over textured planar patches.

Every pixel (supersampled) is a ray of the true camera (intrinsics with distortion) at a known
``T_base_camera``; it hits the floor (base z = 0) or a rectangle (a board, a marker on a fridge
door, a wall). Color comes from the patch textures, depth (uint16 mm, registered to color) from
the hit distance with Kinect-like noise (sigma = noise_mm_at_1m * z^2) and holes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from calibration.boards import Board, marker_image
from calibration.geometry import F64, rigid, rot_z, undistorted_rays
from drivers.types import Frame, Intrinsics

TRUE_INTRINSICS = Intrinsics(fx=530.0, fy=528.0, cx=322.5, cy=241.0, width=640, height=480,
                             distortion=(0.05, -0.12, 0.0005, -0.0004, 0.03))


_RAYS: dict[tuple[Intrinsics, tuple[int, ...]], tuple[F64, F64]] = {}


@dataclass(frozen=True, eq=False)
class Patch:
    """A textured rectangle: T_base_patch's x/y span it from its origin (the texture's top-left)
    over size_m; texture is gray uint8 covering it; z of T_base_patch points into the surface."""

    T_base_patch: F64
    size_m: tuple[float, float]
    texture: npt.NDArray[np.uint8]


@dataclass(eq=False)
class Scene:
    """A floor (gray level ``floor_gray``) plus patches; infinite planes go in ``patches`` with a
    large size."""

    patches: list[Patch] = field(default_factory=list)
    floor: bool = True
    floor_gray: int = 150

    def add_board_on_floor(self, board: Board, x: float, y: float, yaw: float,
                           px_per_m: float = 4000.0, margin_m: float = 0.02) -> F64:
        """Lay ``board`` face up on the floor with its origin at base (x, y), its x axis at
        ``yaw`` (rad); returns T_base_board (4, 4)."""
        # face up: board z = base -z, board y = board z x board x
        xb = np.array([math.cos(yaw), math.sin(yaw), 0.0])
        zb = np.array([0.0, 0.0, -1.0])
        t_board = rigid(np.column_stack([xb, np.cross(zb, xb), zb]), [x, y, 0.0005])
        self._add(board.image(px_per_m, margin_m), t_board, margin_m, px_per_m)
        return t_board

    def add_upright(self, texture: npt.NDArray[np.uint8], center_base: tuple[float, float, float],
                    facing_yaw: float, width_m: float, px_per_m: float | None = None) -> F64:
        """A vertical rectangle (a door, a wall, a marker on a cupboard) centred at center_base,
        its face towards base direction ``facing_yaw``; returns T_base_patch of its centre."""
        h_px, w_px = texture.shape[:2]
        ppm = px_per_m if px_per_m is not None else w_px / width_m
        face = np.array([math.cos(facing_yaw), math.sin(facing_yaw), 0.0])
        zp = -face  # into the surface
        yp = np.array([0.0, 0.0, -1.0])  # texture rows go down
        xp = np.cross(yp, zp)
        center = rigid(np.column_stack([xp, yp, zp]), center_base)
        origin = center.copy()
        origin[:3, 3] -= xp * (w_px / ppm) / 2 + yp * (h_px / ppm) / 2
        self.patches.append(Patch(origin, (w_px / ppm, h_px / ppm), texture))
        return center

    def add_marker(self, dictionary: str, marker_id: int, size_m: float,
                   center_base: tuple[float, float, float], facing_yaw: float,
                   px_per_m: float = 4000.0) -> F64:
        """An ArUco marker (black square size_m, with a white quiet zone) upright in the scene."""
        px = round(size_m * px_per_m)
        tex = marker_image(dictionary, marker_id, px, quiet_px=px // 4)
        return self.add_upright(tex, center_base, facing_yaw, tex.shape[1] / px_per_m, px_per_m)

    def add_wall(self, x: float, gray: int = 200) -> None:
        """A wall facing the robot at base x (plain texture, 20 m wide)."""
        self.add_upright(np.full((8, 8), gray, np.uint8), (x, 0.0, 5.0), math.pi, 20.0)

    def _add(self, texture: npt.NDArray[np.uint8], t_origin: F64, margin_m: float,
             ppm: float) -> None:
        t = t_origin.copy()
        t[:3, 3] -= t[:3, 0] * margin_m + t[:3, 1] * margin_m
        h, w = texture.shape[:2]
        self.patches.append(Patch(t, (w / ppm, h / ppm), texture))

    # -- rendering ------------------------------------------------------------------------
    def render(self, k: Intrinsics, t_base_camera: F64, *, supersample: int = 2,
               noise_mm_at_1m: float = 1.5, hole_fraction: float = 0.03, holes: int = 6,
               max_range_m: float = 8.0, image_noise: float = 1.5, color: bool = True,
               rng: np.random.Generator | None = None
               ) -> tuple[npt.NDArray[np.uint8], npt.NDArray[np.uint16], npt.NDArray[np.float64]]:
        """(color_bgr uint8 (H, W, 3), depth_mm uint16 (H, W), exact depth float64 m (H, W));
        color=False skips the (supersampled, slower) color image and returns it black."""
        rng = rng if rng is not None else np.random.default_rng(0)
        w, h = k.width, k.height
        ss = supersample
        if color:
            offs = (np.arange(ss) + 0.5) / ss - 0.5
            us = (np.arange(w)[None, :] + offs[:, None]).T.reshape(-1)  # ss subpixels a pixel
            vs = (np.arange(h)[None, :] + offs[:, None]).T.reshape(-1)
            uu, vv = np.meshgrid(us, vs)
            gray, _ = self._cast(k, t_base_camera, uu, vv)
            shade = gray.reshape(h, ss, w, ss).mean(axis=(1, 3))
            shade = shade + rng.normal(0.0, image_noise, shade.shape)
        else:
            shade = np.zeros((h, w))
        uc, vc = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        _, z = self._cast(k, t_base_camera, uc, vc, shade=False)
        color_u8 = np.clip(np.rint(shade), 0, 255).astype(np.uint8)
        bgr = np.repeat(color_u8[:, :, None], 3, axis=2)
        valid = np.isfinite(z) & (z < max_range_m)
        zv = np.where(valid, z, 0.0)
        noisy = zv + rng.normal(0.0, 1.0, z.shape) * (noise_mm_at_1m / 1000.0) * zv**2
        depth = np.where(valid, np.rint(noisy * 1000.0), 0)
        depth = np.clip(depth, 0, 65535).astype(np.uint16)
        depth[rng.random(depth.shape) < hole_fraction] = 0
        for _ in range(holes):  # blobs: dark or shiny spots, shadows
            cy, cx = rng.integers(0, h), rng.integers(0, w)
            r = int(rng.integers(4, 18))
            yy, xx = np.ogrid[:h, :w]
            depth[(yy - cy) ** 2 + (xx - cx) ** 2 < r * r] = 0
        return bgr, depth, z

    def _cast(self, k: Intrinsics, t_bc: F64, uu: F64, vv: F64, shade: bool = True
              ) -> tuple[F64, F64]:
        # Rays are (rx, ry, 1) in the optical frame, kept as two flat arrays: every base-frame
        # dot product is then a*rx + b*ry + c with scalars (an (N, 3) @ (3, 3) is far slower).
        key = (k, uu.shape)
        rays = _RAYS.get(key)
        if rays is None:
            r = undistorted_rays(k, np.column_stack([uu.reshape(-1), vv.reshape(-1)]))
            rays = (np.ascontiguousarray(r[:, 0]), np.ascontiguousarray(r[:, 1]))
            if len(_RAYS) >= 4:  # a camera or two at a time: keeps memory bounded
                _RAYS.clear()
            _RAYS[key] = rays
        rx, ry = rays
        c, rot = t_bc[:3, 3], t_bc[:3, :3]

        def along(v: F64, sel: npt.NDArray[np.intp] | None = None) -> F64:
            """v · (base direction of each ray)."""
            a, b, cc = v @ rot
            out: F64 = a * rx + b * ry + cc if sel is None else a * rx[sel] + b * ry[sel] + cc
            return out

        n = rx.size
        best = np.full(n, np.inf)
        gray = np.zeros(n)
        if self.floor:
            dz = along(np.array([0.0, 0.0, 1.0]))
            with np.errstate(divide="ignore", invalid="ignore"):
                s = np.where(dz < 0, -c[2] / dz, np.inf)
            hit = s < best
            best[hit] = s[hit]
            gray[hit] = self.floor_gray
        for p in self.patches:
            tp = p.T_base_patch
            o, ax, ay, nz = tp[:3, 3], tp[:3, 0], tp[:3, 1], tp[:3, 2]
            den = along(nz)
            with np.errstate(divide="ignore", invalid="ignore"):
                s = ((o - c) @ nz) / den
            cand = (s > 0) & (s < best)
            if not np.any(cand):
                continue
            idx = np.nonzero(cand)[0]
            si = s[idx]
            lx = (c - o) @ ax + si * along(ax, idx)
            ly = (c - o) @ ay + si * along(ay, idx)
            inside = (lx >= 0) & (ly >= 0) & (lx < p.size_m[0]) & (ly < p.size_m[1])
            idx, lx, ly = idx[inside], lx[inside], ly[inside]
            best[idx] = s[idx]
            if shade:
                gray[idx] = _sample(p.texture, lx / p.size_m[0], ly / p.size_m[1])
        return gray.reshape(uu.shape), best.reshape(uu.shape)


def _sample(tex: npt.NDArray[np.uint8], fu: F64, fv: F64) -> F64:
    """Bilinear texture lookup at fractional coordinates (0..1 across the texture)."""
    h, w = tex.shape[:2]
    x = np.clip(fu * w - 0.5, 0, w - 1.000001)
    y = np.clip(fv * h - 0.5, 0, h - 1.000001)
    x0, y0 = np.floor(x).astype(np.intp), np.floor(y).astype(np.intp)
    x1, y1 = np.minimum(x0 + 1, w - 1), np.minimum(y0 + 1, h - 1)
    ax, ay = x - x0, y - y0
    t = tex.astype(np.float64)
    top = t[y0, x0] * (1 - ax) + t[y0, x1] * ax
    bot = t[y1, x0] * (1 - ax) + t[y1, x1] * ax
    out: F64 = top * (1 - ay) + bot * ay
    return out


def board_view_pose(board: Board, distance_m: float, tilt_x: float, tilt_y: float,
                    spin: float, shift: tuple[float, float] = (0.0, 0.0)) -> F64:
    """T_camera_board of a board held in front of the camera (for intrinsics views): its centre
    ``distance_m`` ahead (plus shift in x, y), tilted about its x and y axes, spun about z."""
    w, h = board.size_m
    r = rot_z(spin)
    rx = np.array([[1, 0, 0], [0, math.cos(tilt_x), -math.sin(tilt_x)],
                   [0, math.sin(tilt_x), math.cos(tilt_x)]])
    ry = np.array([[math.cos(tilt_y), 0, math.sin(tilt_y)], [0, 1, 0],
                   [-math.sin(tilt_y), 0, math.cos(tilt_y)]])
    rot = rx @ ry @ r
    center = np.array([shift[0], shift[1], distance_m])
    return rigid(rot, center - rot @ np.array([w / 2, h / 2, 0.0]))


def render_board_view(board: Board, k: Intrinsics, t_camera_board: F64, *,
                      px_per_m: float = 4000.0, margin_m: float = 0.02,
                      rng: np.random.Generator | None = None
                      ) -> tuple[npt.NDArray[np.uint8], npt.NDArray[np.uint16]]:
    """(color (H, W, 3), registered depth mm (H, W)) of ``board`` at t_camera_board against an
    empty background (no depth there)."""
    scene = Scene(floor=False)
    scene._add(board.image(px_per_m, margin_m), t_camera_board, margin_m, px_per_m)
    color, depth, _ = scene.render(k, np.eye(4), rng=rng, holes=0)
    return color, depth


def make_frame(seq: int, color: npt.NDArray[np.uint8], depth: npt.NDArray[np.uint16] | None,
               k: Intrinsics | None, serial: str) -> Frame:
    """A registered RGB-D frame as a live camera would give it (30 fps timestamps)."""
    t = 1_800_000_000_000_000_000 + seq * 33_333_333
    return Frame(seq=seq, t_ns=t, t_host_ns=t, depth_mm=depth, color_bgr=color,
                 depth_registered=True, intrinsics=k, device_id=serial)


@dataclass(frozen=True, eq=False)
class DemoTruth:
    """Ground truth of ``demo_capture``."""

    intrinsics: Intrinsics
    T_base_camera: F64
    height_m: float
    pitch_deg: float
    roll_deg: float
    yaw_deg: float
    board: Board
    board_at: tuple[float, float, float]  # x, y m, yaw deg
    markers: dict[int, tuple[float, float, float]]  # zone marker id -> centre, base frame
    marker_m: float
    serial: str


def demo_scene(*, height_m: float = 1.00, pitch_deg: float = 22.0, roll_deg: float = -2.0,
               yaw_deg: float = 4.0, xy_m: tuple[float, float] = (0.10, 0.02),
               serial: str = "SIM-0001", wall_x_m: float | None = None,
               board_on_floor: bool = True, board: Board | None = None
               ) -> tuple[Scene, DemoTruth]:
    """A kitchen corner: floor, a ChArUco board (7x5 of 100 mm) face up at a known place, a fridge
    with ArUco marker 20 and a shelf with marker 21 (100 mm). wall_x_m puts a wall close in
    front (the floor is then not the dominant plane); board_on_floor=False leaves the board out
    (a frame where the technician holds it up instead); board replaces the ChArUco board."""
    board = board if board is not None else Board("charuco", (7, 5), 0.10, 0.075)
    scene = Scene()
    at = (1.70, 0.35, -90.0)
    if board_on_floor:
        scene.add_board_on_floor(board, at[0], at[1], math.radians(at[2]))
    scene.add_upright(np.full((8, 8), 215, np.uint8), (2.64, -0.55, 0.9), math.pi, 0.7,
                      px_per_m=8 / 0.7)  # fridge door (0.7 x 0.7 m square patch)
    markers = {20: (2.6, -0.55, 0.85), 21: (2.5, 0.65, 0.55)}
    for mid, c in markers.items():
        scene.add_marker("DICT_4X4_50", mid, 0.10, c, math.pi - 0.2 * (mid - 20))
    if wall_x_m is not None:
        scene.add_wall(wall_x_m)
    t = camera_pose_deg(xy_m[0], xy_m[1], height_m, yaw_deg, pitch_deg, roll_deg)
    truth = DemoTruth(TRUE_INTRINSICS, t, height_m, pitch_deg, roll_deg, yaw_deg, board, at,
                      markers, 0.10, serial)
    return scene, truth


def camera_pose_deg(x: float, y: float, z: float, yaw_deg: float, pitch_deg: float,
                    roll_deg: float) -> F64:
    from calibration.geometry import camera_pose

    return camera_pose(x, y, z, math.radians(yaw_deg), math.radians(pitch_deg),
                       math.radians(roll_deg))


def demo_capture(path: str, frames: int = 4, *, factory: Intrinsics | None = None,
                 seed: int = 0, **scene_kw: object) -> DemoTruth:
    """Write a capture of ``demo_scene`` (static camera, fresh noise per frame) with
    drivers.capture.CaptureWriter; factory: the intrinsics the frames carry (default: true)."""
    from drivers.capture import CaptureWriter

    scene, truth = demo_scene(**scene_kw)  # type: ignore[arg-type]
    rng = np.random.default_rng(seed)
    with CaptureWriter(path) as w:
        for i in range(frames):
            color, depth, _ = scene.render(truth.intrinsics, truth.T_base_camera, rng=rng)
            w.write_frame(make_frame(i, color, depth, factory or truth.intrinsics,
                                     truth.serial))
    return truth
