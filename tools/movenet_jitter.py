"""MoveNet's frame-to-frame jitter, measured on scikit-image's astronaut: the shipped model on
``--copies`` copies of the photo shifted by up to ±2 px, scaled by up to ±3 % and with grey
noise σ 2 (what consecutive frames of a still person differ by), its keypoints mapped back.

Prints, per keypoint the model sees confidently (≥ 0.5), the per-axis std over the shoulder
breadth in pixels, and that over the keypoint's COCO OKS sigma: the ratio
``edge_app.pose.camera_path.JITTER_PER_SIGMA`` is taken from (python tools/movenet_jitter.py).
"""

from __future__ import annotations

import argparse

import cv2
import numpy as np


def main() -> None:
    from skimage import data

    from edge_app.pose import COCO17, PoseEstimator2D
    from edge_app.pose.camera_path import OKS_SIGMAS

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--copies", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    est = PoseEstimator2D().load()
    bgr = np.ascontiguousarray(data.astronaut()[:, :, ::-1])
    base = est.estimate(bgr)[0]
    rng = np.random.default_rng(args.seed)
    seen = []
    for _ in range(args.copies):
        dx, dy = rng.uniform(-2, 2, 2)
        s = rng.uniform(0.97, 1.03)
        img = cv2.warpAffine(bgr, np.array([[s, 0, dx], [0, s, dy]]), bgr.shape[1::-1],
                             flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        img = np.clip(img + rng.normal(0, 2, img.shape), 0, 255).astype(np.uint8)
        people = est.estimate(img)
        if people:
            seen.append((people[0].xy - (dx, dy)) / s)
    sd = np.array(seen).std(axis=0).mean(axis=1)
    shoulder = float(np.linalg.norm(base.xy[5] - base.xy[6]))
    ratios = []
    for i, name in enumerate(COCO17):
        if base.confidence[i] >= 0.5:
            ratios.append(sd[i] / shoulder / OKS_SIGMAS[i])
            print(f"{name:15s} conf {base.confidence[i]:.2f}  std/shoulder "
                  f"{sd[i] / shoulder:.4f}  /sigma {ratios[-1]:.3f}")
    print(f"{len(seen)} copies; jitter per sigma (median of the confident keypoints): "
          f"{np.median(ratios):.3f}")


if __name__ == "__main__":
    main()
