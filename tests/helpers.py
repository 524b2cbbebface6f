"""Synthetic frames and sources for tests (import as ``from helpers import ...``).

``register_synthetic()`` adds a ``synthetic:N`` scheme to the registry (N frames, default 10), the
one seam where tests fake hardware.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

from drivers.registry import register
from drivers.source import BaseSource
from drivers.types import Frame, Intrinsics, Skeleton

T0_NS = 1_700_000_000_123_456_789  # a wall-clock-like device time, not a round number
PERIOD_NS = 33_333_333
INTRINSICS = Intrinsics(fx=525.5, fy=524.25, cx=159.5, cy=119.5, width=320, height=240,
                        distortion=(0.1, -0.25, 0.001, -0.002, 0.05))


def make_frame(seq: int, *, rng: np.random.Generator | None = None, t_ns: int | None = None,
               size: tuple[int, int] = (24, 32), depth: bool = True, color: bool = True,
               skeletons: int = 2, intrinsics: Intrinsics | None = INTRINSICS,
               device_id: str = "sim:0") -> Frame:
    """One frame: depth uint16 (H, W) with zeros, color uint8 (H, W, 3), skeletons of 15 joints
    in metres with NaN joints, meta. size is (H, W)."""
    rng = rng if rng is not None else np.random.default_rng(seq)
    h, w = size
    d = rng.integers(0, 65536, size=(h, w), dtype=np.uint16) if depth else None
    if d is not None:
        d[rng.random((h, w)) < 0.1] = 0  # invalid pixels
    skel = []
    for track in range(skeletons):
        joints = rng.normal([0.0, 0.0, 2.5], 0.4, size=(15, 3)).astype(np.float32)
        joints[rng.random(15) < 0.2] = np.nan
        conf = rng.random(15).astype(np.float32)
        conf[np.isnan(joints[:, 0])] = 0.0
        skel.append(Skeleton(track_id=track + 7, joint_set="canonical15", joints_m=joints,
                             confidence=conf))
    return Frame(
        seq=seq, t_ns=T0_NS + seq * PERIOD_NS if t_ns is None else t_ns,
        t_host_ns=987_654_321_000 + seq * PERIOD_NS + int(rng.integers(0, 1000)),
        depth_mm=d,
        color_bgr=rng.integers(0, 256, size=(h, w, 3), dtype=np.uint8) if color else None,
        depth_registered=bool(seq % 2), intrinsics=intrinsics, skeletons=tuple(skel),
        device_id=device_id, source_kind="live", meta={"seq_text": str(seq), "note": "ü é"})


def make_frames(n: int, seed: int = 0, **kwargs: Any) -> list[Frame]:
    """n frames from one seeded generator (seq 0..n-1, PERIOD_NS apart); kwargs: make_frame's."""
    rng = np.random.default_rng(seed)
    return [make_frame(i, rng=rng, **kwargs) for i in range(n)]


class ListSource(BaseSource):
    """A source that plays a list of frames (kind "live")."""

    def __init__(self, frames: Sequence[Frame], uri: str = "list:") -> None:
        super().__init__(uri)
        self._list = list(frames)

    def _open(self) -> None:
        pass

    def _frames(self) -> Iterator[Frame]:
        yield from self._list


def open_synthetic(uri: str, rest: str, **options: Any) -> ListSource:
    """Registry factory for ``synthetic:N``."""
    return ListSource(make_frames(int(rest or 10), **options), uri)


def register_synthetic() -> None:
    register("synthetic", "helpers:open_synthetic")


def replayed(frame: Frame) -> Frame:
    """What replay returns for a recorded frame: the same, with source_kind "replay"."""
    import dataclasses

    return dataclasses.replace(frame, source_kind="replay")


def held_out_model(root: Any, subject: str = "10", variant: str = "best") -> Any:
    """A ``variant`` recogniser (canonical15, the dataset's own labels and frame rate, so it
    knows each action's duration) trained on every subject of an imported dataset but
    ``subject``: the spotters' tests run it on that subject's frames, whatever variant the
    shipped model's ``auto`` build chose."""
    from edge_app.recognition.data import load_training_samples
    from edge_app.recognition.variants import make_classifier

    samples, _, _ = load_training_samples([root], "canonical15", prefix_subjects=False)
    train = [s for s in samples if s.subject != subject]
    return make_classifier(variant, "canonical15").fit(
        [s.joints for s in train], [s.label for s in train], fps=[s.fps for s in train])


def in_subprocess(code: str, timeout: float = 30.0) -> Any:
    """Run code (which sets ``out``) in a new interpreter from the checkout's root (a native
    library's crash or global state stays there); its JSON-encoded ``out``."""
    import json
    import subprocess
    import sys
    import textwrap
    from pathlib import Path

    script = textwrap.dedent(code) + "\nimport json, os, sys\n" \
        "sys.stdout.write('RESULT ' + json.dumps(out) + '\\n'); sys.stdout.flush(); os._exit(0)\n"
    proc = subprocess.run([sys.executable, "-c", script], cwd=Path(__file__).resolve().parents[1],
                          capture_output=True, text=True, timeout=timeout)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    assert lines, f"subprocess failed (rc {proc.returncode}):\n{proc.stdout}\n{proc.stderr}"
    return json.loads(lines[-1][len("RESULT "):])


def write_capture(path: Any, frames: Sequence[Frame], **kwargs: object) -> Any:
    """A capture file of these frames (CaptureWriter options as keywords); its path."""
    from drivers.capture import CaptureWriter

    with CaptureWriter(path, **kwargs) as w:  # type: ignore[arg-type]
        for f in frames:
            w.write_frame(f)
    return path


def read_capture(path: Any) -> list[Frame]:
    """Every frame of a capture; a warning (a cut or corrupt file) is an error."""
    import warnings

    from drivers.replay import CaptureReader

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a complete file must not warn
        return list(CaptureReader(path).frames())


def load_default_model() -> Any:
    """The shipped everyday-action model (recogniser and spotter part), checksum verified."""
    from edge_app.runtime.checks import load_model

    return load_model("recogniser_everyday")
