"""Test captures of an object that is already in the hand (issue 25, item 4).

    python tools/held_object_captures.py --kard DIR_OF_IMPORTED_KARD --out DIR [NAME ...]

NAME is one of (default: all three, written to DIR/NAME.mcap):

- ``cut_sample``: the shipped drink sample (edge_app/data/sample.mcap) from its first frame with
  the cup in the hand (frame 45: the sample has 1.5 s of standing still without the cup first);
  times and frame numbers start again at 0. Needs no dataset.
- ``three_sips``: KARD subject 10 (held out of the shipped recogniser) holding the cup for about
  20 s and drinking three times (his three drink recordings ``a16_s10_e01..e03``) with still
  holds between them; the cup is in the hand in every frame.
- ``walk_in``: KARD subject 10 walking into view from the left (the left-to-right half of his
  walk ``a14_s10_e02``, its sideways travel stretched so that he starts outside the image) with
  the cup in the hand, turning to the camera, then drinking (``a16_s10_e02``).

The motion of each part is the recorded one; parts are joined by moving the next part so that
its hip centre starts where the previous one ended and by a short linear blend of the poses.
Rendering is tools/synthetic_capture.py's (body capsules, the coffee.png cup at the right hand).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import numpy.typing as npt
from synthetic_capture import Held, coffee_cup, write_capture  # tools/ is sys.path[0]

from drivers.capture import CaptureWriter
from drivers.joints import adapt
from drivers.replay import CaptureReader
from drivers.skeleton_dataset import SkeletonDataset, load

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "edge_app" / "data" / "sample.mcap"
SAMPLE_FIRST_HELD = 45  # make_sample_capture.py: pre_s = 1.5 s at 30 fps before the cup
SIPS = ("a16_s10_e01", "a16_s10_e02", "a16_s10_e03")  # subject 10's three drinks
WALK, WALK_DRINK = "a14_s10_e02", "a16_s10_e02"
WALK_STRETCH = 2.2  # sideways travel x 2.2: 1.05 m becomes 2.3 m (0.9 m/s), from off-image
DISTANCE_M = 1.8  # as the shipped sample
F32 = npt.NDArray[np.float32]


def cut(src: str | os.PathLike[str], out: str | os.PathLike[str], first: int) -> int:
    """Write ``src`` from its frame ``first`` on to ``out``, device and host times and frame
    numbers starting at 0; color is stored as PNG (the decoded pixels exactly). Returns the
    number of frames written."""
    n = 0
    with CaptureWriter(Path(out), color_format="png") as w:
        for i, f in enumerate(CaptureReader(src).frames()):
            if i < first:
                continue
            if n == 0:
                t0, h0, s0 = f.t_ns, f.t_host_ns, f.seq
            w.write_frame(dataclasses.replace(f, t_ns=f.t_ns - t0, t_host_ns=f.t_host_ns - h0,
                                              seq=f.seq - s0))
            n += 1
    return n


def _hip_centre(pose: F32, joint_set: str) -> F32:
    c = adapt(pose[None], joint_set, "canonical15")[0]
    out: F32 = c[[9, 12]].mean(axis=0)
    return out


def moved_to(seq: F32, pose: F32, joint_set: str) -> F32:
    """``seq`` (T, J, 3) moved so that its first hip centre is the one of ``pose`` (J, 3)."""
    offset = _hip_centre(pose, joint_set) - _hip_centre(seq[0], joint_set)
    out: F32 = (seq + offset).astype(np.float32)
    return out


def blend(a: F32, b: F32, n: int) -> F32:
    """``n`` poses going linearly from pose ``a`` to pose ``b`` (both excluded)."""
    w = (np.arange(1, n + 1, dtype=np.float32) / (n + 1))[:, None, None]
    out: F32 = (a[None] * (1 - w) + b[None] * w).astype(np.float32)
    return out


def chain(parts: Sequence[F32], joint_set: str, fps: float, hold_s: Sequence[float],
          blend_s: float = 0.5) -> F32:
    """The parts one after another: ``hold_s[0]`` s of the first pose standing still, each
    part followed by ``hold_s[i + 1]`` s of its last pose held, then a ``blend_s`` blend into
    the next part (moved to start where the previous one ended)."""
    if len(hold_s) != len(parts) + 1:
        raise ValueError(f"{len(hold_s)} holds for {len(parts)} parts; give one more hold "
                         "than parts (before, between and after them)")
    out = [np.repeat(parts[0][:1], round(hold_s[0] * fps), axis=0)]
    last = parts[0][0]
    for i, part in enumerate(parts):
        p = moved_to(part, last, joint_set)
        if i:
            out.append(blend(last, p[0], round(blend_s * fps)))
        out.append(p)
        last = p[-1]
        out.append(np.repeat(p[-1:], round(hold_s[i + 1] * fps), axis=0))
    return np.concatenate(out).astype(np.float32)


def three_sips_joints(ds: SkeletonDataset) -> F32:
    """About 20 s: 1.5 s still, drink, 2.5 s still, drink, 2.5 s still, drink, 1.5 s still."""
    return chain([ds.joints(s) for s in SIPS], ds.joint_set, ds.fps, (1.5, 2.5, 2.5, 1.5))


def walk_in_joints(ds: SkeletonDataset) -> tuple[F32, int]:
    """Walking in (stretched sideways), 0.5 s still, the drink, 1.5 s still; and the index of
    the drink's first frame (where the person stands at the capture's distance)."""
    walk = ds.joints(WALK)
    hips = np.array([_hip_centre(p, ds.joint_set) for p in walk])
    start = int(np.argmin(hips[:, 0]))  # the left end of the walk, then he walks right
    while start + 1 < len(walk) and hips[start + 1, 0] < hips[start, 0] + 0.02:
        start += 1  # the turn at the left end, in place
    walk = walk[start:]
    travel = hips[start:, 0] - hips[-1, 0]  # <= 0: how far left of the end he is
    walk = walk.copy()
    walk[..., 0] += ((WALK_STRETCH - 1) * travel)[:, None]
    joints = chain([walk, ds.joints(WALK_DRINK)], ds.joint_set, ds.fps, (0.0, 0.5, 1.5))
    return joints, len(walk) + round(1.0 * ds.fps)  # walk, 0.5 s hold, 0.5 s blend


def write_three_sips(out: str | os.PathLike[str], ds: SkeletonDataset) -> int:
    """The ``three_sips`` capture; returns its number of frames."""
    return write_capture(out, three_sips_joints(ds), ds.joint_set, ds.fps,
                         Held(coffee_cup(), size_m=0.14), distance_m=DISTANCE_M, pre_s=0.0,
                         post_s=0.0, device_id="synthetic:kard-s10-three-sips")


def write_walk_in(out: str | os.PathLike[str], ds: SkeletonDataset) -> int:
    """The ``walk_in`` capture; returns its number of frames."""
    joints, anchor = walk_in_joints(ds)
    return write_capture(out, joints, ds.joint_set, ds.fps, Held(coffee_cup(), size_m=0.14),
                         distance_m=DISTANCE_M, pre_s=0.0, post_s=0.0, anchor=anchor,
                         min_joints_in_view=8, device_id="synthetic:kard-s10-walk-in")


WRITERS: dict[str, Callable[[Path, Path | None], int]] = {
    "cut_sample": lambda out, _kard: cut(SAMPLE, out, SAMPLE_FIRST_HELD),
    "three_sips": lambda out, kard: write_three_sips(out, load(_need(kard))),
    "walk_in": lambda out, kard: write_walk_in(out, load(_need(kard))),
}


def _need(kard: Path | None) -> Path:
    if kard is None:
        raise SystemExit("--kard DIR is needed for this capture: import KARD first with "
                         "edge-app dataset import --format kard ../shared/datasets/KARD DIR")
    return kard


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("names", nargs="*", metavar="NAME",
                    help=f"captures to write (default: all): {', '.join(WRITERS)}")
    ap.add_argument("--kard", type=Path, help="an imported KARD dataset folder")
    ap.add_argument("--out", type=Path, required=True, help="folder for NAME.mcap")
    args = ap.parse_args()
    unknown = [n for n in args.names if n not in WRITERS]
    if unknown:
        ap.error(f"unknown capture {unknown[0]!r}; choose from {', '.join(WRITERS)}")
    args.out.mkdir(parents=True, exist_ok=True)
    for name in args.names or WRITERS:
        path = args.out / f"{name}.mcap"
        print(f"{path}: {WRITERS[name](path, args.kard)} frames")
    return 0


if __name__ == "__main__":
    sys.exit(main())
