"""One calibration session: frames in, a validated ``Calibration`` (and what the report shows) out.

``Options`` only stores what was asked; ``run`` validates it, then: board views → intrinsics check
(re-estimate when it fails or is asked) → registration check → floor fit on the median depth →
noise model → T_base_camera → zones and tags → quality figures.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from importlib.metadata import PackageNotFoundError, version

import numpy as np
import numpy.typing as npt

from calibration.boards import Board, BoardView, MarkerDetection, detect_markers
from calibration.errors import (
    BoardNotFound,
    CalibrationFailed,
    InvalidOption,
    MarkerNotFound,
    NotEnoughDepth,
)
from calibration.floor import (
    FloorFit,
    NoiseModel,
    depth_noise,
    fit_floor,
    floor_consistent_depth,
    median_depth,
)
from calibration.geometry import F64, undistorted_rays
from calibration.intrinsics import (
    IntrinsicsCheck,
    RegistrationCheck,
    reestimate,
    registration,
    verify,
)
from calibration.pose import BoardPlacement, PoseResult, depth_at, marker_pose, pose_from_floor
from calibration.schema import Calibration, QualityValue, TaggedObject, Zone
from drivers.types import Frame, Intrinsics

try:
    TOOL_VERSION = f"edge-calibrate {version('edge-app')}"
except PackageNotFoundError:  # a source tree that was not installed
    TOOL_VERSION = "edge-calibrate 0.0.0+source"


@dataclass(frozen=True)
class ZoneSpec:
    """A zone to register: from an ArUco marker (marker_id, printed side marker_m), depth
    pixels (u, v), or an explicit base-frame box. A marker or one pixel gives a cube of box_m
    edge centred on it; several pixels (e.g. a shelf's corners) give their base-frame bounding
    box grown by pad_m on every side."""

    name: str
    marker_id: int | None = None
    marker_m: float | None = None
    pixels: tuple[tuple[float, float], ...] = ()
    box: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None
    box_m: float = 0.30
    pad_m: float = 0.05


@dataclass(frozen=True)
class Options:
    board: Board = field(default_factory=Board)
    max_rms_px: float = 1.0
    recalibrate: bool = False
    board_at: BoardPlacement | None = None
    zones: tuple[ZoneSpec, ...] = ()
    tags: tuple[TaggedObject, ...] = ()
    zone_marker_m: float = 0.10
    contact_m: float | None = None  # None: suggest from the depth noise
    max_depth_scale: float = 0.015  # |median (depth - board z) / z| above which K fails
    min_views: int = 5
    min_inlier_ratio: float = 0.30


@dataclass(eq=False)
class Result:
    calibration: Calibration
    views: list[BoardView]
    check_factory: IntrinsicsCheck | None
    check_final: IntrinsicsCheck
    floor: FloorFit
    noise: NoiseModel
    pose: PoseResult
    registration: RegistrationCheck | None
    markers: dict[int, MarkerDetection]
    frame: Frame  # the frame the report shows (the last with the board)
    depth_median_mm: npt.NDArray[np.uint16]
    notes: list[str] = field(default_factory=list)


def validate(opt: Options) -> None:
    """Check the options (raises InvalidOption naming the flag); run() calls it too."""
    opt.board.validate()
    if not opt.max_rms_px > 0:
        raise InvalidOption(f"--max-rms {opt.max_rms_px}: must be > 0 px")
    if opt.board_at is not None and opt.board.kind != "charuco":
        raise InvalidOption("--board-at needs --board charuco: a chessboard looks the same "
                            "turned by 180°, so it cannot give the yaw")
    board_ids = opt.board.marker_ids()
    names: set[str] = set()
    for z in opt.zones:
        if z.name in names:
            raise InvalidOption(f"--zone {z.name}: zone named twice; give each zone one name")
        names.add(z.name)
        if z.marker_id is not None and z.marker_id in board_ids:
            raise InvalidOption(
                f"--zone {z.name}={z.marker_id}: marker id {z.marker_id} is one of the ChArUco "
                f"board's own ids ({board_ids.start}..{board_ids.stop - 1}); print zone markers "
                f"with ids from {board_ids.stop} up")
        if not z.box_m > 0:
            raise InvalidOption(f"--zone-box-m {z.box_m}: must be > 0")
    ids = [t.marker_id for t in opt.tags]
    if len(set(ids)) != len(ids):
        raise InvalidOption("--tag: a marker id is given twice; map each id to one name")
    zone_ids = {z.marker_id for z in opt.zones if z.marker_id is not None}
    for t in opt.tags:
        if t.marker_id in board_ids or t.marker_id in zone_ids:
            raise InvalidOption(f"--tag {t.marker_id}={t.name}: id {t.marker_id} is already used "
                                "by the board or a zone marker; use another id")
    if opt.contact_m is not None and not opt.contact_m > 0:
        raise InvalidOption(f"--contact-m {opt.contact_m}: must be > 0")


def _distinct(views: list[BoardView], poses: Sequence[F64], min_deg: float = 5.0,
              min_m: float = 0.05) -> list[int]:
    """Indices of views whose board pose differs from every kept one (calibrateCamera needs
    different poses, not the same one many times)."""
    kept: list[int] = []
    for i, t in enumerate(poses):
        ok = True
        for j in kept:
            r = poses[j][:3, :3].T @ t[:3, :3]
            ang = math.degrees(math.acos(float(np.clip((np.trace(r) - 1) / 2, -1, 1))))
            if ang < min_deg and np.linalg.norm(poses[j][:3, 3] - t[:3, 3]) < min_m:
                ok = False
                break
        if ok:
            kept.append(i)
    return kept


def _depth_scale(views: list[BoardView], check: IntrinsicsCheck, frames: list[Frame]) -> float:
    """Median over views of median (depth - z) / z at the board corners (NaN without depth)."""
    rels = []
    for v, t in zip(views, check.poses, strict=True):
        d = frames[v.frame_index].depth_mm
        if d is not None:
            r = registration(v, t, d)
            if r.n_corners >= 4:
                rels.append(r.relative)
    return float(np.median(rels)) if rels else float("nan")


def suggest_contact_m(noise: NoiseModel, far_m: float) -> float:
    """Contact distance: 5 cm for hand-pose error plus 6 sigma of the depth noise (3 sigma each
    for the hand and the surface) at the farthest zone, within 5..30 cm, rounded up to 5 mm."""
    sig = noise.sigma(far_m) if math.isfinite(noise.sigma_at_1m_m) else 0.01
    d = min(max(0.05 + 6.0 * sig, 0.05), 0.30)
    return math.ceil(d * 200.0 - 1e-9) / 200.0


def run(frames: Iterable[Frame], opt: Options, *, serial: str | None = None,
        say: Callable[[str], None] = lambda s: None,
        confirm_reestimate: Callable[[str], bool] | None = None) -> Result:
    """Calibrate from gathered frames (color + registered depth). Raises a CalibrationError leaf
    with a one-line message when the input cannot give a calibration."""
    validate(opt)
    frames = [f for f in frames]
    if not frames:
        raise CalibrationFailed("the source gave no frames; check --source")
    color_frames = [(i, f) for i, f in enumerate(frames) if f.color_bgr is not None]
    depth_frames = [f for f in frames if f.depth_mm is not None]
    if not color_frames:
        raise CalibrationFailed("the frames carry no color image; enable the color stream")
    if not depth_frames:
        raise NotEnoughDepth("the frames carry no depth image; enable the depth stream")
    if not all(f.depth_registered for f in depth_frames):
        raise CalibrationFailed("depth is not registered to color; enable registration in the "
                                "driver (depth_registered=False in the frames)")
    serial = serial or frames[0].device_id
    if not serial:
        raise CalibrationFailed("the frames carry no device serial (device_id); pass --serial")
    first = color_frames[0][1]
    assert first.color_bgr is not None
    h, w = first.color_bgr.shape[:2]
    factory = first.intrinsics
    notes: list[str] = []
    for f in depth_frames:
        assert f.depth_mm is not None
        if f.depth_mm.shape != (h, w):
            raise CalibrationFailed(
                f"frame {f.seq}: depth is {f.depth_mm.shape[1]}x{f.depth_mm.shape[0]} but color "
                f"is {w}x{h}; registered depth must have the color image's size (check the "
                "driver's stream settings)")

    # -- board views and intrinsics ----------------------------------------------------------
    views = [v for i, f in color_frames
             if f.color_bgr is not None and (v := opt.board.detect(f.color_bgr, i)) is not None]
    say(f"board seen in {len(views)} of {len(color_frames)} frames")
    if not views:
        raise BoardNotFound(
            f"no {opt.board.kind} board ({opt.board.squares[0]}x{opt.board.squares[1]} squares) "
            f"in any of {len(color_frames)} frames; put all of it in view, well lit, and check "
            "--board/--squares")
    check_factory = verify(views, factory) if factory is not None else None
    k: Intrinsics
    if factory is not None and (factory.width, factory.height) != (w, h):
        raise CalibrationFailed(f"the intrinsics are for {factory.width}x{factory.height} but "
                                f"the color image is {w}x{h}; fix the driver's stream settings")
    # A board a few tens of cm wide cannot tell a focal-length error from a distance error, so
    # the check also compares the board's distance (from the color pose) with the depth.
    scale_factory = (_depth_scale(views, check_factory, frames)
                     if check_factory is not None else float("nan"))
    failed = check_factory is None or check_factory.rms_px > opt.max_rms_px or \
        abs(scale_factory) > opt.max_depth_scale
    why = ("asked for (--recalibrate)" if opt.recalibrate else
           "no factory intrinsics" if check_factory is None else
           f"the factory intrinsics reproject the board with RMS {check_factory.rms_px:.2f} px"
           f" (limit {opt.max_rms_px:g}) and put it {100 * scale_factory:+.1f}% off its depth "
           f"(limit {100 * opt.max_depth_scale:g}%)")
    need = opt.recalibrate or failed
    if need and check_factory is not None and not opt.recalibrate and confirm_reestimate:
        need = confirm_reestimate(why)
    cal_rms: float | None = None
    if need:
        poses = (check_factory.poses if check_factory is not None
                 else verify(views, Intrinsics(float(w), float(w), (w - 1) / 2, (h - 1) / 2,
                                               w, h)).poses)
        keep = _distinct(views, poses)
        if len(keep) < opt.min_views:
            raise CalibrationFailed(
                f"intrinsics must be re-estimated ({why}) but the board was seen in only "
                f"{len(keep)} distinct poses (need {opt.min_views}); move and tilt it across the "
                "image while frames are gathered")
        k, cal_rms = reestimate([views[i] for i in keep], (w, h), factory,
                                min_views=opt.min_views)
        say(f"intrinsics re-estimated from {len(keep)} views: RMS {cal_rms:.3f} px")
    elif failed:
        raise CalibrationFailed(f"intrinsics check failed: {why}; re-estimate them")
    else:
        assert factory is not None
        k = factory
    check_final = verify(views, k)
    scale_final = _depth_scale(views, check_final, frames)
    say(f"board reprojection RMS {check_final.rms_px:.3f} px, depth vs board "
        f"{100 * scale_final:+.2f}%")
    if check_final.rms_px > opt.max_rms_px:
        raise CalibrationFailed(
            f"the board reprojects with RMS {check_final.rms_px:.2f} px > {opt.max_rms_px:g} px "
            "even after re-estimating; check the board's --square-mm and that it is flat")
    if abs(scale_final) > opt.max_depth_scale:
        raise CalibrationFailed(
            f"the depth puts the board {100 * scale_final:+.1f}% off the distance the color image "
            f"gives (limit {100 * opt.max_depth_scale:g}%); check --square-mm, then the depth "
            "sensor's own calibration and registration")

    last_view = views[-1]
    shown = frames[last_view.frame_index]
    t_camera_board = check_final.poses[-1]

    # -- registration and floor --------------------------------------------------------------
    reg = None
    if shown.depth_mm is not None:
        reg = registration(last_view, t_camera_board, shown.depth_mm)
    depths = [f.depth_mm for f in depth_frames if f.depth_mm is not None]
    med = median_depth(depths) if len(depths) > 1 else depths[0]
    where = f"depth of {len(depths)} frames"
    floor = fit_floor(med, k, min_inlier_ratio=opt.min_inlier_ratio, where=where)
    if len(depths) > 1:  # refit on the floor samples of every frame (see floor_consistent_depth)
        med = floor_consistent_depth(depths, k, floor)
        floor = fit_floor(med, k, min_inlier_ratio=opt.min_inlier_ratio, where=where)
    noise = depth_noise(depths[-1], k, floor)
    pose = pose_from_floor(floor, opt.board_at, t_camera_board if opt.board_at else None)
    if pose.reference == "assumed":
        notes.append("yaw and x/y assumed 0 (no --board-at)")
    t_bc = pose.T_base_camera

    # -- zones and tags ----------------------------------------------------------------------
    markers: dict[int, MarkerDetection] = {}
    if any(z.marker_id is not None for z in opt.zones):
        for f in frames:  # the last sighting of each marker wins
            if f.color_bgr is not None:
                markers.update(detect_markers(f.color_bgr, opt.board.dictionary,
                                              exclude=opt.board.marker_ids()))
    zones = []
    far = 3.0 if not opt.zones else 0.0
    for spec in opt.zones:
        pts = _zone_points(spec, opt, markers, k, med, t_bc)  # (N, 3) optical frame
        far = max(far, float(np.linalg.norm(pts, axis=1).max()))
        p_base = pts @ t_bc[:3, :3].T + t_bc[:3, 3]
        if spec.box is not None:
            lo_a, hi_a = np.asarray(spec.box[0]), np.asarray(spec.box[1])
        elif len(p_base) == 1:
            lo_a, hi_a = p_base[0] - spec.box_m / 2.0, p_base[0] + spec.box_m / 2.0
        else:
            lo_a, hi_a = p_base.min(axis=0) - spec.pad_m, p_base.max(axis=0) + spec.pad_m
        lo = (float(lo_a[0]), float(lo_a[1]), float(lo_a[2]))
        hi = (float(hi_a[0]), float(hi_a[1]), float(hi_a[2]))
        zones.append(Zone(spec.name, lo, hi, "base"))
    contact_suggested = suggest_contact_m(noise, far)
    contact = opt.contact_m if opt.contact_m is not None else contact_suggested

    q: dict[str, QualityValue] = {
        "reprojection_rms_px": check_final.rms_px,
        "intrinsics_source": "re-estimated" if need else "factory",
        "board_views": len(views),
        "plane_rms_m": floor.rms_m,
        "inlier_ratio": floor.inlier_ratio,
        "floor_points": floor.n_inliers,
        "valid_depth_fraction": float(np.count_nonzero(med)) / med.size,
        "camera_height_m": pose.height_m,
        "pitch_deg": math.degrees(pose.pitch_rad),
        "roll_deg": math.degrees(pose.roll_rad),
        "yaw_deg": math.degrees(pose.yaw_rad),
        "pose_reference": pose.reference,
        "depth_noise_mm_at_1m": noise.sigma_at_1m_m * 1000.0,
        "contact_distance_suggested_m": contact_suggested,
        "frames": len(frames),
    }
    if check_factory is not None:
        q["factory_reprojection_rms_px"] = check_factory.rms_px
        q["factory_depth_scale_error"] = scale_factory
    q["depth_scale_error"] = scale_final
    if cal_rms is not None:
        q["calibrate_rms_px"] = cal_rms
    if pose.reference == "board":
        q["board_height_residual_m"] = pose.board_height_residual_m
    if reg is not None and reg.n_corners:
        q["registration_median_mm"] = reg.median_mm
        q["registration_rms_mm"] = reg.rms_mm
        q["registration_corners"] = reg.n_corners
    q = {key: v for key, v in q.items() if not (isinstance(v, float) and not math.isfinite(v))}

    cal = Calibration(
        device_serial=serial, intrinsics=k, T_base_camera=t_bc, zones=tuple(zones),
        tagged_objects=opt.tags, aruco_dictionary=opt.board.dictionary,
        contact_distance_m=contact, quality=q,
        created=datetime.now(UTC).replace(microsecond=0).isoformat(), tool_version=TOOL_VERSION)
    return Result(cal, views, check_factory, check_final, floor, noise, pose, reg, markers,
                  shown, med, notes)


def _zone_points(spec: ZoneSpec, opt: Options, markers: dict[int, MarkerDetection],
                 k: Intrinsics, med: npt.NDArray[np.uint16], t_bc: F64) -> F64:
    """The zone's reference points (N, 3) in the optical frame (m)."""
    if spec.marker_id is not None:
        det = markers.get(spec.marker_id)
        if det is None:
            seen = ", ".join(str(i) for i in sorted(markers)) or "none"
            raise MarkerNotFound(
                f"--zone {spec.name}={spec.marker_id}: marker {spec.marker_id} "
                f"({opt.board.dictionary}) is not in any frame (markers seen: {seen}); put it in "
                "view, flat and well lit")
        # The depth at the marker's centre fixes its range better than PnP on a marker a few
        # tens of pixels wide (whose range error grows with the size error); PnP when no depth.
        u, v = det.center_px
        z = depth_at(med, u, v)
        if z is not None:
            return (_ray(k, u, v) * z)[None]
        size = spec.marker_m if spec.marker_m is not None else opt.zone_marker_m
        return marker_pose(det, size, k)[:3, 3][None]
    if spec.pixels:
        out = []
        for u, v in spec.pixels:
            z = depth_at(med, u, v)
            if z is None:
                raise NotEnoughDepth(
                    f"--zone {spec.name}=px:{u:g},{v:g}: no valid depth at that pixel of the "
                    f"{k.width}x{k.height} depth; pick another point")
            out.append(_ray(k, u, v) * z)
        return np.array(out)
    assert spec.box is not None  # an explicit base-frame box: its centre, seen from the camera
    c = (np.asarray(spec.box[0]) + np.asarray(spec.box[1])) / 2.0
    centre_cam: F64 = (t_bc[:3, :3].T @ (c - t_bc[:3, 3]))[None]
    return centre_cam


def _ray(k: Intrinsics, u: float, v: float) -> F64:
    """The optical-frame ray (3,) with z = 1 through pixel (u, v)."""
    out: F64 = undistorted_rays(k, np.array([[u, v]], dtype=np.float64))[0]
    return out
