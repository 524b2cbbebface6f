"""2D pose: MoveNet single-pose (COCO-17) on ONNX Runtime, keypoints in image pixels."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from drivers.joints import JOINT_SETS
from edge_app.onnx_models import open_session
from edge_app.pose.errors import PoseInputError, PoseModelError

COCO17: tuple[str, ...] = JOINT_SETS["coco17"]
Square = tuple[float, float, float]  # x0, y0, side of a square region in image pixels


@dataclass(frozen=True, eq=False)
class Person2D:
    """score: mean confidence; xy: float32 (17, 2) pixels (centres at integers); confidence:
    float32 (17,) in [0, 1]; COCO-17 order."""

    score: float
    xy: npt.NDArray[np.float32]
    confidence: npt.NDArray[np.float32]

    @property
    def keypoints(self) -> dict[str, tuple[float, float, float]]:
        return {name: (float(x), float(y), float(c))
                for name, (x, y), c in zip(COCO17, self.xy, self.confidence, strict=True)}

    def to_json(self) -> dict[str, Any]:
        return {"score": round(self.score, 4),
                "keypoints": {n: [round(x, 1), round(y, 1), round(c, 4)]
                              for n, (x, y, c) in self.keypoints.items()}}


def square_matrix(region: Square, size: int) -> npt.NDArray[np.float64]:
    """2×3 affine from image pixels to the size×size input showing ``region`` (pixel centres
    aligned as in ``cv2.resize``: x_in + ½ = s·(x − x0 + ½))."""
    x0, y0, side = region
    s = size / side
    return np.array([[s, 0.0, s * (0.5 - x0) - 0.5], [0.0, s, s * (0.5 - y0) - 0.5]])


def full_frame_region(width: int, height: int) -> Square:
    """The square that holds the whole image centred (``tf.image.resize_with_pad``)."""
    side = float(max(width, height))
    return ((width - side) / 2.0, (height - side) / 2.0, side)


class PoseEstimator2D:
    """MoveNet on ONNX Runtime (``load()`` opens the verified model); min_score: of a person's
    mean keypoint confidence."""

    def __init__(self, model: str = "movenet_lightning", *, min_score: float = 0.2,
                 threads: int = 2) -> None:
        self.model = model
        self.min_score = min_score
        self.threads = threads
        self._session: Any = None
        self.last_inference_ms: float = float("nan")

    def load(self) -> PoseEstimator2D:
        if self._session is not None:
            return self
        if not 0.0 <= self.min_score <= 1.0:
            raise PoseInputError(f"min_score={self.min_score}: must be in [0, 1]")
        if self.threads < 1:
            raise PoseInputError(f"threads={self.threads}: must be at least 1")
        session, info, _ = open_session(self.model, self.threads, PoseModelError)
        if tuple(info.get("keypoints", ())) != COCO17:
            raise PoseModelError(f"model {self.model!r} does not give COCO-17 keypoints; "
                                 "use a MoveNet entry of models/manifest.json")
        self.input_size_ = int(info["input_size"][0])
        self.input_name_ = session.get_inputs()[0].name
        self._session = session
        return self

    def model_input(self, bgr: npt.NDArray[np.uint8], region: Square | None = None
                    ) -> tuple[npt.NDArray[np.uint8], npt.NDArray[np.float64]]:
        """The model's (size, size, 3) BGR uint8 view of ``region`` and the 2×3 affine to it
        (only the square is resampled)."""
        if not (isinstance(bgr, np.ndarray) and bgr.dtype == np.uint8 and bgr.ndim == 3
                and bgr.shape[2] == 3 and min(bgr.shape[:2]) > 0):
            raise PoseInputError(f"image of shape {getattr(bgr, 'shape', None)} and dtype "
                                 f"{getattr(bgr, 'dtype', type(bgr).__name__)}: the pose "
                                 "estimator takes a uint8 (H, W, 3) BGR image")
        self.load()
        h, w = bgr.shape[:2]
        region = region or full_frame_region(w, h)
        if region[2] <= 1:
            raise PoseInputError(f"region side {region[2]}: must be more than one pixel")
        m = square_matrix(region, self.input_size_)
        return self.warp(bgr, m), m

    def warp(self, bgr: npt.NDArray[np.uint8], m: npt.NDArray[np.float64]
             ) -> npt.NDArray[np.uint8]:
        """The (size, size, 3) model input through the affine ``m`` (black outside)."""
        size = self.input_size_
        img = cv2.warpAffine(bgr, m, (size, size), flags=cv2.INTER_LINEAR,
                             borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0))
        return np.asarray(img, np.uint8)

    def estimate(self, bgr: npt.NDArray[np.uint8], region: Square | None = None
                 ) -> list[Person2D]:
        """People (at most one) in a BGR uint8 (H, W, 3) image, seen through ``region`` (x0, y0,
        side in pixels, zero-padded; default the whole image, letterboxed)."""
        return self.estimate_input(*self.model_input(bgr, region))

    def estimate_input(self, img: npt.NDArray[np.uint8], m: npt.NDArray[np.float64]
                       ) -> list[Person2D]:
        """:meth:`estimate` on a :meth:`model_input` result (BGR, the affine that made it)."""
        size = self.input_size_
        # BGR -> RGB and uint8 -> int32 in one pass, into the buffer the model reads
        buf = getattr(self, "_buf", None)
        if buf is None or buf.shape[1] != size:
            buf = self._buf = np.empty((1, size, size, 3), np.int32)
        np.copyto(buf[0], img[:, :, ::-1], casting="unsafe")
        t0 = time.perf_counter()
        (out,) = self._session.run(None, {self.input_name_: buf})
        self.last_inference_ms = (time.perf_counter() - t0) * 1e3
        kp = np.asarray(out, np.float32).reshape(17, 3)
        # (y, x) normalised to the input square (0..1 spans it) -> input pixel centres -> image
        x_in = kp[:, 1] * size - 0.5
        y_in = kp[:, 0] * size - 0.5
        xy = np.stack([(x_in - m[0, 2]) / m[0, 0], (y_in - m[1, 2]) / m[1, 1]], axis=1)
        conf = kp[:, 2].clip(0.0, 1.0).astype(np.float32)
        score = float(conf.mean())
        if score < self.min_score:
            return []
        return [Person2D(score, xy.astype(np.float32), conf)]
