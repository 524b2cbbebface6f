"""The camera path: a sensor skeleton turned into what the robot's runtime would make of it.

1. Joints (metres, optical frame) → MoveNet's COCO-17 points, face points on an adult head.
2. Projected with real intrinsics (pinhole).
3. 2D error (:class:`KeypointNoise`): OKS sigma × the person's size (slow, AR(1)) plus MoveNet's
   jitter measured on scikit-image's astronaut (``tools/movenet_jitter.py``).
4. Keypoints MoveNet loses are NaN: outside the image, face turned away, wrist before the face.
5. The body is rendered to depth and color and tracked by the runtime's own
   :class:`SkeletonTracker` with these keypoints in place of the model's, then to canonical15.
"""

from __future__ import annotations

import math
import os
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt

from drivers.joints import adapt, joint_names
from drivers.types import Frame, Intrinsics
from edge_app.pose.body_render import KINECT_640, RADIUS_M, background, render
from edge_app.pose.errors import PoseInputError
from edge_app.pose.estimator import COCO17, Person2D, PoseEstimator2D
from edge_app.pose.tracker import JOINT_SET, SkeletonTracker, StillOptions

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
C15 = {n: i for i, n in enumerate(joint_names("canonical15"))}
K17 = {n: i for i, n in enumerate(COCO17)}

# COCO keypoint OKS sigmas (cocoapi): annotators' 2D error std over sqrt(segment area)
OKS_SIGMAS = np.array([.26, .25, .25, .35, .35, .79, .79, .72, .72, .62, .62, 1.07, 1.07, .87,
                       .87, .89, .89]) / 10.0
# MoveNet's per-axis jitter over the shoulder breadth, in OKS sigmas (0.11-0.16, median 0.134
# over its confident keypoints on 40 perturbed astronauts: tools/movenet_jitter.py)
JITTER_PER_SIGMA = 0.13
SLOW_ERROR_TAU_S = 0.5  # assumption: the model's own error follows the pose, not the frame
CONF_SEEN = 0.7  # median confidence of the keypoints MoveNet saw on the astronaut
CONF_LOST = 0.05
# nose, eyes, ears around the head joint, metres (forward, left, up): pupils 63 mm apart
# (Dodgson 2004), ears 0.14 m (ANSUR II), pupils 8 cm and nose 10 cm ahead, nose 3 cm lower
FACE_OFFSETS_M = np.array([(0.10, 0.0, -0.02), (0.08, 0.0315, 0.01), (0.08, -0.0315, 0.01),
                           (0.0, 0.07, 0.0), (0.0, -0.07, 0.0)])
FACE_SEEN_COS = -0.25  # a face point is seen up to ~105° between its outward normal and the eye


@dataclass(frozen=True)
class CameraPathOptions:
    """seed: of the 2D error (per sequence: (seed, id)); noise: 2D error on/off; still: the
    tracker's reuse rule (None: none); wall_behind_m: behind the body's farthest joint."""

    seed: int = 0
    noise: bool = True
    intrinsics: Intrinsics = KINECT_640
    still: StillOptions | None = field(default_factory=StillOptions)
    wall_behind_m: float = 1.0


@dataclass(frozen=True, eq=False)
class CameraPathSequence:
    """joints_m: float32 (T, 15, 3) canonical15 (NaN: not tracked); coco_m: (T, 17, 3) the
    tracker's output; keypoints_px: (T, 17, 2) the model's (NaN: lost); lost: (T, 17);
    reused: frames whose keypoints were reused."""

    joints_m: F32
    coco_m: F32
    keypoints_px: F32
    lost: npt.NDArray[np.bool_]
    reused: int


def head_frame(c15: F64) -> tuple[F64, F64, F64]:
    """(forward, left, up) unit vectors (..., 3) of the head, from the neck and shoulders."""
    up = c15[..., C15["head"], :] - c15[..., C15["neck"], :]
    up = up / np.linalg.norm(up, axis=-1, keepdims=True)
    side = c15[..., C15["left_shoulder"], :] - c15[..., C15["right_shoulder"], :]
    left = side - (side * up).sum(axis=-1, keepdims=True) * up
    left = left / np.linalg.norm(left, axis=-1, keepdims=True)
    return np.cross(left, up), left, up


def face_points(c15: npt.ArrayLike) -> F64:
    """(..., 5, 3) nose, left/right eye, left/right ear from canonical15 joints (..., 15, 3)."""
    c = np.asarray(c15, np.float64)
    fwd, left, up = head_frame(c)
    basis = np.stack([fwd, left, up], axis=-2)  # (..., 3 axes, 3)
    return c[..., None, C15["head"], :] + FACE_OFFSETS_M @ basis


def coco_points(joints_m: npt.ArrayLike, joint_set: str) -> F64:
    """(..., 17, 3) COCO-17 points of a skeleton in any joint set (through canonical15)."""
    c15 = adapt(joints_m, joint_set, "canonical15").astype(np.float64)
    out = np.empty((*c15.shape[:-2], 17, 3))
    out[..., :5, :] = face_points(c15)
    for name in COCO17[5:]:
        out[..., K17[name], :] = c15[..., C15[name], :]
    return out


def project(points_m: npt.ArrayLike, k: Intrinsics) -> F64:
    """(..., 2) pixels of points (..., 3) (pinhole; NaN where z ≤ 0)."""
    p = np.asarray(points_m, np.float64)
    z = np.where(p[..., 2] > 0, p[..., 2], np.nan)
    return np.stack([k.fx * p[..., 0] / z + k.cx, k.fy * p[..., 1] / z + k.cy], axis=-1)


def lost_keypoints(coco_m: F64, xy: F64, k: Intrinsics) -> npt.NDArray[np.bool_]:
    """(..., 17) keypoints MoveNet would not give: unknown, outside the image, a face point
    turned away, a wrist in front of the face."""
    lost = ~np.isfinite(xy).all(axis=-1)
    lost |= (xy[..., 0] < -0.5) | (xy[..., 0] > k.width - 0.5)
    lost |= (xy[..., 1] < -0.5) | (xy[..., 1] > k.height - 0.5)
    head = coco_m[..., 3:5, :].mean(axis=-2)  # the ears' midpoint: the head's centre
    normal = coco_m[..., :5, :] - head[..., None, :]
    eye = -coco_m[..., :5, :]
    cos = (normal * eye).sum(axis=-1) / (np.linalg.norm(normal, axis=-1)
                                         * np.linalg.norm(eye, axis=-1))
    lost[..., :5] |= ~(cos > FACE_SEEN_COS)
    head_px = project(head, k)
    radius_px = k.fx * RADIUS_M["head"] / head[..., 2]
    for w in (K17["left_wrist"], K17["right_wrist"]):
        near = np.linalg.norm(xy[..., w, :] - head_px, axis=-1) <= radius_px
        lost[..., w] |= near & (coco_m[..., w, 2] < head[..., 2])
    return lost


@dataclass(frozen=True)
class KeypointNoise:
    """Unit 2D error of a sequence: slow (T, 17, 2) AR(1), and white (T, 17, 2) jitter."""

    slow: F64
    white: F64

    @classmethod
    def draw(cls, rng: np.random.Generator, n_frames: int, fps: float) -> KeypointNoise:
        rho = math.exp(-1.0 / (fps * SLOW_ERROR_TAU_S))
        innov = rng.standard_normal((n_frames, 17, 2))
        slow = np.empty_like(innov)
        for t in range(n_frames):
            slow[t] = innov[t] if t == 0 else rho * slow[t - 1] + math.sqrt(1 - rho**2) * innov[t]
        return cls(slow, rng.standard_normal((n_frames, 17, 2)))

    def pixels(self, t: int, scale_px: float, shoulder_px: float) -> F64:
        """(17, 2) error of frame t: slow sigma·scale/√2 plus white jitter."""
        sig = OKS_SIGMAS[:, None]
        return (self.slow[t] * sig * scale_px / math.sqrt(2.0)
                + self.white[t] * sig * JITTER_PER_SIGMA * shoulder_px)


class SimulatedPoseModel(PoseEstimator2D):
    """MoveNet's interface (input size, crop, warp) giving ``person`` instead of running it."""

    person: Person2D | None = None

    def estimate_input(self, img: npt.NDArray[np.uint8], m: npt.NDArray[np.float64]
                       ) -> list[Person2D]:
        p = self.person
        return [] if p is None or p.score < self.min_score else [p]


def _person(xy: F64, lost: npt.NDArray[np.bool_]) -> Person2D:
    """The pose model's answer: seen keypoints at ``xy`` with CONF_SEEN, lost ones NaN."""
    conf = np.where(lost, CONF_LOST, CONF_SEEN).astype(np.float32)
    pts = np.where(lost[:, None], np.nan, xy).astype(np.float32)
    return Person2D(float(conf.mean()), pts, conf)


def _scene(joints_m: F32, joint_set: str, opts: CameraPathOptions
           ) -> tuple[npt.NDArray[np.uint16], npt.NDArray[np.uint8]]:
    """The room behind the person: the floor under their lowest ankle, a wall behind them."""
    c15 = adapt(joints_m, joint_set, "canonical15")
    ankles = c15[:, [C15["left_ankle"], C15["right_ankle"]], 1]
    z = c15[..., 2]
    if not (np.isfinite(ankles).any() and np.isfinite(z).any()):
        raise PoseInputError("a sequence has no finite joints; re-import the dataset")
    feet_y = max(float(np.nanmax(ankles)), 0.3)  # the floor below the camera
    return background(opts.intrinsics, feet_y, float(np.nanmax(z)) + opts.wall_behind_m)


def camera_path_sequence(joints_m: npt.ArrayLike, joint_set: str, fps: float,
                         opts: CameraPathOptions, model: SimulatedPoseModel,
                         rng: np.random.Generator) -> CameraPathSequence:
    """One sequence (T, J, 3) of ``joint_set`` through the camera path (see the module)."""
    j = np.asarray(joints_m, np.float32)
    k = opts.intrinsics
    bg_depth, bg_color = _scene(j, joint_set, opts)
    truth = coco_points(j, joint_set)
    xy_true = project(truth, k)
    lost = lost_keypoints(truth, xy_true, k)
    noise = KeypointNoise.draw(rng, len(j), fps) if opts.noise else None
    tracker = SkeletonTracker(model, still=opts.still)
    n = len(j)
    coco = np.full((n, 17, 3), np.nan, np.float32)
    given = np.full((n, 17, 2), np.nan, np.float32)
    for t in range(n):
        depth, color = render(j[t], joint_set, k, bg_depth, bg_color)
        xy = xy_true[t]
        if noise is not None:
            scale_px = math.sqrt(np.count_nonzero(depth != bg_depth))
            sh = truth[t, [K17["left_shoulder"], K17["right_shoulder"]]]
            shoulder_px = k.fx * float(np.linalg.norm(sh[0] - sh[1]) / sh[:, 2].mean())
            xy = xy + noise.pixels(t, scale_px, shoulder_px)
        model.person = _person(xy, lost[t])
        t_ns = round(t * 1e9 / fps)
        people = tracker.track_frame(Frame(t, t_ns, t_ns, depth, color, True, k))
        if people:
            coco[t] = people[0].joints_m
        if tracker.last_person is not None:
            given[t] = tracker.last_person.xy
    c15 = adapt(coco, JOINT_SET, "canonical15")
    return CameraPathSequence(c15, coco, given, lost, tracker.reused)


def sequence_rng(seed: int, seq_id: str) -> np.random.Generator:
    """The generator of one sequence: the same for a seed and an id, whatever else is run."""
    return np.random.default_rng([seed, zlib.crc32(seq_id.encode("utf-8"))])


@dataclass(frozen=True)
class CameraPathReport:
    """What a conversion did; keypoints_lost: fraction of frames × 17."""

    dest: str
    sequences: int
    frames: int
    frames_without_person: int
    keypoints_lost: float
    frames_reused: int

    def format(self) -> str:
        return (f"wrote {self.dest}: {self.sequences} sequences, {self.frames} frames on the "
                f"camera path; no person in {self.frames_without_person} frames, "
                f"{100 * self.keypoints_lost:.1f} % of keypoints lost, keypoints reused "
                f"(still image) in {self.frames_reused} frames")


def notes(opts: CameraPathOptions, src: str) -> list[str]:
    """The lines dataset.json's notes get: what was done, with which seed and camera."""
    k = opts.intrinsics
    return [
        f"camera path of {src} (edge-app dataset camera-path, seed {opts.seed}, noise "
        f"{'on' if opts.noise else 'off'}): joints mapped to MoveNet's COCO-17 (face points on "
        f"an adult head, hips at the hip joints), projected with fx={k.fx:g} fy={k.fy:g} "
        f"cx={k.cx:g} cy={k.cy:g} {k.width}x{k.height}",
        "2D error: COCO OKS sigma x the person's scale (AR(1), tau "
        f"{SLOW_ERROR_TAU_S} s) + MoveNet jitter {JITTER_PER_SIGMA} sigma x shoulder breadth "
        "(measured on scikit-image's astronaut); lost: outside the image, face points turned "
        "away, a wrist in front of the face",
        "body rendered to depth (edge_app.pose.body_render capsules) and tracked by the "
        "runtime's SkeletonTracker (crop, still-image reuse "
        f"{'off' if opts.still is None else 'on'}, depth lifting, One Euro), coco17 -> "
        "canonical15 by drivers.joints.adapt; frames with no person are NaN",
    ]


def convert_dataset(src: str | os.PathLike[str], dest: str | os.PathLike[str],
                    opts: CameraPathOptions, progress: bool = True) -> CameraPathReport:
    """Write the camera path of dataset ``src`` to ``dest`` (canonical15, all else the same)."""
    from drivers.skeleton_dataset import DatasetWriter, load
    from edge_app.progress import track

    ds = load(src)
    model = SimulatedPoseModel()
    model.load()
    keep = {k: v for k, v in ds.meta.items() if k not in ("joint_set", "source", "notes")}
    old = ds.meta.get("notes")
    old_notes = [str(n) for n in old] if isinstance(old, list) else []
    frames = empty = reused = 0
    lost = 0.0
    # the same name: label maps and benchmarks key on it
    with DatasetWriter(dest, ds.name, "canonical15", ds.fps, **keep,
                       source=f"{ds.meta.get('source', ds.name)}, on the camera path",
                       notes=old_notes + notes(opts, str(src))) as w:
        for info in track(ds.sequences, len(ds.sequences), "camera path", "seq", progress):
            out = camera_path_sequence(ds.joints(info.id), ds.joint_set, ds.fps, opts, model,
                                       sequence_rng(opts.seed, info.id))
            w.add(info, out.joints_m)
            frames += len(out.joints_m)
            empty += int((~np.isfinite(out.coco_m).any(axis=(1, 2))).sum())
            lost += float(out.lost.sum())
            reused += out.reused
        w.add_segments(ds.segments)
        w.add_objects(ds.objects)
    return CameraPathReport(str(dest), len(ds.sequences), frames, empty,
                            lost / max(1, 17 * frames), reused)


def load_intrinsics(path: str | os.PathLike[str]) -> Intrinsics:
    """The camera of a calibration file or of a capture's first frame with intrinsics."""
    p = Path(path)
    if not p.is_file():
        raise PoseInputError(f"--intrinsics {p}: no such file; give a calibration file or a "
                             "capture (.mcap)")
    if p.suffix != ".mcap":
        from calibration.errors import CalibrationError
        from calibration.schema import load as load_calibration

        try:
            return load_calibration(p).intrinsics
        except CalibrationError as exc:
            raise PoseInputError(f"--intrinsics {p}: {exc}") from None
    from drivers import create_source

    with create_source(f"replay:{p}") as source:
        for frame in source.frames():
            if frame.intrinsics is not None:
                return frame.intrinsics
    raise PoseInputError(f"--intrinsics {p}: the capture has no frame with intrinsics; give "
                         "an RGB-D capture or a calibration file")
