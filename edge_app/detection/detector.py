"""The object detector: NanoDet (COCO-80) on ONNX Runtime, household classes by default."""

from __future__ import annotations

import copy
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from edge_app.detection import nanodet
from edge_app.detection.errors import DetectionInputError, DetectorModelError
from edge_app.onnx_models import make_session, open_session

# The shipped model the detector opens unless told otherwise: NanoDet-g fp32. (An INT8 build,
# tools/quantize_nanodet.py, is 2.3x faster but fails its agreement check with this model on
# low-score detections, the cups in the hand crops among them; see models/nanodet.md.)
DEFAULT_MODEL = "nanodet"

# The COCO classes a home robot cares about (DESIGN.md section 3); what the config asks for.
HOUSEHOLD_CLASSES: tuple[str, ...] = (
    "cup", "bottle", "wine glass", "bowl", "spoon", "fork", "knife", "cell phone", "book",
    "remote", "toothbrush", "laptop", "refrigerator", "oven", "microwave", "sink", "chair", "couch",
)


@dataclass(frozen=True)
class Detection2D:
    """One detected object: COCO label, score in [0, 1], box (x1, y1, x2, y2) in pixels; in the
    loop, ``position_m`` (lifted, optical frame) and ``held_as`` (the held object's name)."""

    label: str
    score: float
    box_xyxy: tuple[float, float, float, float]
    position_m: tuple[float, float, float] | None = None
    held_as: str | None = None

    def rounded(self) -> Detection2D:
        """Score to 4 digits and box to 0.1 px: what events and captures carry."""
        x1, y1, x2, y2 = (round(v, 1) for v in self.box_xyxy)
        return replace(self, score=round(self.score, 4), box_xyxy=(x1, y1, x2, y2))

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"label": self.label, "score": round(self.score, 4),
                               "box": [round(v, 1) for v in self.box_xyxy]}
        if self.position_m is not None:
            out["position_m"] = [round(v, 3) for v in self.position_m]
        if self.held_as is not None:
            out["held_as"] = self.held_as
        return out


class ObjectDetector:
    """NanoDet on ONNX Runtime (``load()`` opens the verified model); classes: COCO names
    (None: all 80); resize: "letterbox" (upstream) or "stretch"; input_size: pixels, a multiple
    of 32 (None: the model's 416)."""

    def __init__(self, model: str = DEFAULT_MODEL, *,
                 classes: Sequence[str] | None = HOUSEHOLD_CLASSES, min_score: float = 0.25,
                 iou_threshold: float = 0.6, threads: int = 2,
                 resize: nanodet.Resize = "letterbox", input_size: int | None = None) -> None:
        self.model = model
        self.classes = classes
        self.min_score = min_score
        self.iou_threshold = iou_threshold
        self.threads = threads
        self.resize = resize
        self.input_size = input_size
        self._session: Any = None
        self.last_inference_ms: float = float("nan")

    def load(self) -> ObjectDetector:
        """Validate the options, verify and open the model; returns self."""
        if self._session is not None:
            return self
        self._check_options()
        session, info, path = open_session(self.model, self.threads, DetectorModelError)
        return self._bind(session, info, path)

    @classmethod
    def from_file(cls, path: Path, info: dict[str, Any], **options: Any) -> ObjectDetector:
        """A loaded detector on an ONNX file outside the manifest, described by ``info``."""
        det = cls(str(path), **options)
        det._check_options()
        return det._bind(make_session(path, det.threads), info, path)

    def _check_options(self) -> None:
        if not 0.0 <= self.min_score <= 1.0:
            raise DetectionInputError(f"min_score={self.min_score}: must be in [0, 1]")
        if self.threads < 1:
            raise DetectionInputError(f"threads={self.threads}: must be at least 1")
        if self.resize not in ("letterbox", "stretch"):
            raise DetectionInputError(f"resize={self.resize!r}: use 'letterbox' or 'stretch'")

    def _bind(self, session: Any, info: dict[str, Any], path: Path) -> ObjectDetector:
        self.class_names_: tuple[str, ...] = tuple(info["class_names"])
        wanted = self.class_names_ if self.classes is None else tuple(self.classes)
        unknown = [c for c in wanted if c not in self.class_names_]
        if unknown:
            raise DetectionInputError(
                f"unknown class {', '.join(map(repr, unknown))}; {self.model} knows: "
                f"{', '.join(self.class_names_)}")
        self.class_ids_ = np.array([self.class_names_.index(c) for c in wanted], np.intp)
        self.default_size_ = int(info["input_size"][0])
        self.open_size_ = bool(info.get("input_sizes"))  # height and width free in the graph
        self.max_stride_ = max(int(s) for s in info.get("strides", (32,)))
        self.input_size_ = self._checked_size(self.input_size)
        self.outputs_ = {(o["role"], int(o["stride"])): o["name"] for o in info["outputs"]}
        self.input_name_ = session.get_inputs()[0].name
        self._names = [o.name for o in session.get_outputs()]
        missing = set(self.outputs_.values()) - set(self._names)
        if missing:
            raise DetectorModelError(f"{path}: outputs {sorted(missing)} from the manifest are "
                                     f"not in the graph ({self._names})")
        self._session = session
        return self

    def _checked_size(self, size: int | None) -> int:
        if size is None or size == self.default_size_:
            return self.default_size_
        if not self.open_size_:
            raise DetectionInputError(
                f"input_size={size}: model {self.model} takes {self.default_size_} only; use "
                f"a model whose manifest entry has input_sizes (rebuild it with "
                f"python tools/convert_nanodet.py) or leave the input size at its default")
        if size < self.max_stride_ or size % self.max_stride_:
            raise DetectionInputError(f"input_size={size}: must be a multiple of "
                                      f"{self.max_stride_} (the model's largest stride)")
        return int(size)

    def at_size(self, input_size: int | None) -> ObjectDetector:
        """This loaded detector at another input size (the same session), for hand crops."""
        self.load()
        out = copy.copy(self)
        out.input_size = input_size
        out.input_size_ = self._checked_size(input_size)
        return out

    def detect(self, bgr: npt.NDArray[np.uint8]) -> list[Detection2D]:
        """Objects in one BGR uint8 (H, W, 3) image, best score first."""
        if not (isinstance(bgr, np.ndarray) and bgr.dtype == np.uint8 and bgr.ndim == 3
                and bgr.shape[2] == 3 and min(bgr.shape[:2]) > 0):
            shape = getattr(bgr, "shape", None)
            dtype = getattr(bgr, "dtype", type(bgr).__name__)
            raise DetectionInputError(f"image of shape {shape} and dtype {dtype}: the detector "
                                      "takes a uint8 (H, W, 3) BGR image")
        self.load()
        h, w = bgr.shape[:2]
        x, m = nanodet.preprocess(np.ascontiguousarray(bgr), self.input_size_, self.resize)
        t0 = time.perf_counter()
        out = dict(zip(self._names, self._session.run(None, {self.input_name_: x}), strict=True))
        self.last_inference_ms = (time.perf_counter() - t0) * 1e3
        levels = [(s, out[self.outputs_[("scores", s)]][0], out[self.outputs_[("boxes", s)]][0])
                  for s in sorted({s for _, s in self.outputs_})]
        boxes, scores, cls = nanodet.decode(levels, self.input_size_, self.class_ids_,
                                            self.min_score, self.iou_threshold)
        boxes = nanodet.to_original(boxes, m, w, h)
        return [Detection2D(self.class_names_[c], float(s),
                            (float(b[0]), float(b[1]), float(b[2]), float(b[3])))
                for b, s, c in zip(boxes, scores, cls, strict=True)]
