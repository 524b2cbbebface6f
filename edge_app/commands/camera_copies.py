"""``train --augment-camera-path``: every training segment also as the robot's camera path makes
it (``edge_app.pose.camera_path``: MoveNet's keypoints with their 2D error and losses, rendered
depth, the runtime's tracker and lifting). Measured in ``benchmarks/camera_path_loso.py``: chosen
by leave-one-subject-out inside the training subjects it is on in nearly every fold of KARD,
Florence3D and UTKinect, and costs at most 0.9 points on Kinect test skeletons."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

from edge_app import progress
from edge_app.errors import SegmentError, UsageError
from edge_app.pose.camera_path import (
    CameraPathOptions,
    SimulatedPoseModel,
    camera_path_sequence,
    sequence_rng,
)
from edge_app.recognition.evaluation import Sample
from edge_app.recognition.preprocess import fill_missing

SUFFIX = "~camera"  # a copy's id: the segment's id + SUFFIX (ids stay unique)


def camera_path_copies(samples: Sequence[Sample], joint_set: str, seed: int = 0,
                       show: bool = True, default_fps: float = 30.0
                       ) -> tuple[list[Sample], int]:
    """The camera-path copy of every sample (same label, subject, episode, object, fps; joints
    canonical15, seed ``(seed, id)``) and the number left out because the camera path lost a
    joint in every frame (the runtime reports no action for those: they cannot train)."""
    if joint_set != "canonical15":
        raise UsageError(f"--augment-camera-path: the camera path makes canonical15 skeletons, "
                         f"not {joint_set}; train with --joints canonical15 (the default)")
    opts = CameraPathOptions(seed=seed)
    model = SimulatedPoseModel()
    model.load()
    out: list[Sample] = []
    lost = 0
    for s in progress.track(samples, len(samples), "train: camera-path copies", "segment",
                            show):
        fps = float(s.fps or default_fps)
        cam = camera_path_sequence(s.joints, joint_set, fps, opts, model,
                                   sequence_rng(seed, s.id))
        try:
            fill_missing(cam.joints_m)
        except SegmentError:
            lost += 1
            continue
        out.append(dataclasses.replace(s, id=s.id + SUFFIX, joints=cam.joints_m))
    return out, lost
