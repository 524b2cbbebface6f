"""The shipped NanoDet detector on real photos (scikit-image's bundled coffee.png, chelsea.png),
its decode on a hand-made output tensor, and the bad-input paths."""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

import models
from edge_app.detection import (
    DEFAULT_MODEL,
    HOUSEHOLD_CLASSES,
    Detection2D,
    DetectionInputError,
    DetectorModelError,
    ObjectDetector,
    boxes,
    nanodet,
)
from edge_app.detection.boxes import box_iou

data = pytest.importorskip("skimage.data")
Cli = Callable[[Sequence[str]], int]

# The cup's body in coffee.png (600x400), read off the image by eye: rim top at y≈20, left/right
# sides at x≈172/412, bottom of the body at y≈265 (handle and saucer excluded).
CUP_BOX = (172.0, 20.0, 412.0, 265.0)


iou = box_iou


def greedy_nms(boxes: np.ndarray, scores: np.ndarray, cls: np.ndarray, threshold: float,
               max_keep: int | None = None) -> np.ndarray:
    """Textbook greedy NMS, class by class written out, in float64: take the best remaining
    box (ties: lower index), drop every remaining box of its class with IoU > threshold."""
    b = boxes.astype(np.float64)
    area = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    alive = np.ones(len(b), bool)
    keep: list[int] = []
    for i in np.argsort(-scores, kind="stable"):
        if not alive[i]:
            continue
        keep.append(int(i))
        if max_keep is not None and len(keep) == max_keep:
            break
        alive[i] = False
        j = np.flatnonzero(alive & (cls == cls[i]))
        w = (np.minimum(b[i, 2], b[j, 2]) - np.maximum(b[i, 0], b[j, 0])).clip(0)
        h = (np.minimum(b[i, 3], b[j, 3]) - np.maximum(b[i, 1], b[j, 1])).clip(0)
        inter = w * h
        union = area[i] + area[j] - inter
        iou_ = np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)
        alive[j[iou_ > threshold]] = False
    return np.array(keep, np.intp)


def bgr(rgb: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(rgb[:, :, ::-1])


@pytest.fixture(scope="module")
def detector() -> ObjectDetector:
    return ObjectDetector().load()


def test_finds_the_cup_on_coffee(detector: ObjectDetector) -> None:
    image = bgr(data.coffee())
    found = detector.detect(image)
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        detector.detect(image)
        times.append((time.perf_counter() - t0) * 1e3)
    print(f"\nnanodet on coffee.png {image.shape[1]}x{image.shape[0]}: median "
          f"{np.median(times):.1f} ms per image (inference {detector.last_inference_ms:.1f} ms)")
    assert found, "nothing found on coffee.png"
    best = found[0]
    assert best.label == "cup"
    assert 0.2 < best.score <= 1.0
    assert iou(best.box_xyxy, CUP_BOX) > 0.8, best.box_xyxy
    assert all(isinstance(d, Detection2D) and d.label in HOUSEHOLD_CLASSES for d in found)
    assert [d.score for d in found] == sorted((d.score for d in found), reverse=True)


def test_nothing_absurd_on_the_cat(detector: ObjectDetector) -> None:
    image = bgr(data.chelsea())
    assert detector.detect(image) == []  # no household object in a cat photo
    everything = ObjectDetector(classes=None, min_score=0.3).load().detect(image)
    assert everything[0].label == "cat"
    h, w = image.shape[:2]
    assert iou(everything[0].box_xyxy, (0, 0, w, h)) > 0.8


def test_class_filter_and_all_classes() -> None:
    image = bgr(data.coffee())
    only_spoons = ObjectDetector(classes=["spoon"], min_score=0.1).load().detect(image)
    assert only_spoons and {d.label for d in only_spoons} == {"spoon"}
    everything = ObjectDetector(classes=None).load().detect(image)
    assert "dining table" in {d.label for d in everything}  # not a household class


def test_decode_on_a_hand_made_tensor() -> None:
    size, stride, bins = 416, 8, 11
    cells = size // stride
    n = cells * cells
    scores = np.zeros((n, 80), np.float32)
    reg = np.full((n, 4 * bins), -20.0, np.float32)
    row, col = 30, 20
    i = row * cells + col
    scores[i, 41] = 0.9      # a cup at (col 20, row 30)
    scores[i + 1, 41] = 0.6  # its neighbour, same class, overlapping: suppressed by NMS
    scores[i, 45] = 0.5      # a bowl at the same place: another class, kept
    for k in (i, i + 1):
        reg[k].reshape(4, bins)[:, 3] = 20.0  # every side 3 bins = 24 px
    levels = [(stride, scores, reg),
              (16, np.zeros((676, 80), np.float32), np.zeros((676, 44), np.float32)),
              (32, np.zeros((169, 80), np.float32), np.zeros((169, 44), np.float32))]
    boxes, sc, cls = nanodet.decode(levels, size, np.arange(80), 0.3, 0.6)
    cx, cy = (col + 0.5) * stride, (row + 0.5) * stride
    assert cls.tolist() == [41, 45]
    np.testing.assert_allclose(sc, [0.9, 0.5])
    np.testing.assert_allclose(boxes[0], [cx - 24, cy - 24, cx + 24, cy + 24], atol=1e-3)
    only_bowls = nanodet.decode(levels, size, np.array([45]), 0.3)
    assert only_bowls[2].tolist() == [45]
    # back to a 800x400 original through the letterbox: scale 416/800, 104 px border on top
    m = nanodet.resize_matrix(800, 400, size)
    orig = nanodet.to_original(boxes[:1], m, 800, 400)
    r = size / 800
    np.testing.assert_allclose(orig[0], [(cx - 24) / r, (cy - 24 - 104) / r,
                                         (cx + 24) / r, (cy + 24 - 104) / r], atol=1e-2)


def test_preprocess_is_the_upstream_normalisation() -> None:
    """The fast per-plane multiply-add gives NanoDet's (BGR - mean) / std, NCHW float32."""
    image = bgr(data.astronaut())
    for resize in ("letterbox", "stretch"):
        x, m = nanodet.preprocess(image, 416, resize)
        warped = cv2.warpAffine(image, m, (416, 416), flags=cv2.INTER_LINEAR,
                                borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0))
        ref = ((warped.astype(np.float32) - nanodet.MEAN_BGR) / nanodet.STD_BGR
               ).transpose(2, 0, 1)
        assert x.shape == (1, 3, 416, 416) and x.dtype == np.float32 and x.flags.c_contiguous
        np.testing.assert_allclose(x[0], ref, atol=1e-5)


def test_decode_skips_the_sort_only_when_it_cannot_matter(detector: ObjectDetector) -> None:
    """Below NMS_PRE candidates the top-k sort is skipped; the result is the same as sorting
    first, also at a threshold low enough that more than NMS_PRE points pass."""
    def reference(levels: Any, class_ids: np.ndarray, threshold: float) -> tuple[Any, ...]:
        boxes, scores, cls = [], [], []
        for stride, sc, reg in levels:
            sc, pts = sc[:, class_ids], nanodet.anchor_points(416, stride)
            keep = np.argsort(-sc.max(axis=1), kind="stable")[:nanodet.NMS_PRE]
            sc, reg, pts = sc[keep], reg[keep], pts[keep]
            rows, cols = np.nonzero(sc > threshold)
            d = nanodet.dfl_distances(reg[rows], stride)
            p = pts[rows]
            boxes.append(np.concatenate([p - d[:, :2], p + d[:, 2:]], 1).clip(0, 416))
            scores.append(sc[rows, cols])
            cls.append(class_ids[cols])
        b, s, c = (np.concatenate(boxes).astype(np.float32), np.concatenate(scores),
                   np.concatenate(cls))
        # greedy NMS keeps a prefix: stopping at MAX_DETECTIONS is cutting the full run
        keep = greedy_nms(b, s, c, 0.6, nanodet.MAX_DETECTIONS)
        return b[keep], s[keep], c[keep]

    x, _ = nanodet.preprocess(bgr(data.coffee()), 416)
    out = dict(zip(detector._names, detector._session.run(None, {detector.input_name_: x}),
                   strict=True))
    levels = [(s, out[detector.outputs_[("scores", s)]][0],
               out[detector.outputs_[("boxes", s)]][0]) for s in (8, 16, 32)]
    for threshold in (0.001, 0.05, 0.25):
        for ids in (np.arange(80), detector.class_ids_):
            got = nanodet.decode(levels, 416, ids, threshold)
            want = reference(levels, ids, threshold)
            for g, w in zip(got, want, strict=True):
                np.testing.assert_array_equal(g, w)


def random_boxes(rng: np.random.Generator, n: int, classes: int
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """n random boxes (float32 xyxy, fractional pixels) with ties: a tenth of the scores equal,
    some boxes exact copies of others (some of those with the same score too)."""
    xy = rng.uniform(0, 400, (n, 2)).astype(np.float32)
    wh = rng.uniform(5, 80, (n, 2)).astype(np.float32)
    boxes = np.concatenate([xy, xy + wh], 1)
    scores = rng.uniform(0, 1, n).astype(np.float32)
    scores[: n // 10] = 0.5
    if n >= 4:
        dup = rng.choice(n, n // 4, replace=False)
        boxes[dup[: len(dup) // 2]] = boxes[dup[len(dup) // 2:][: len(dup) // 2]]
        scores[dup[:2]] = scores[dup[-2:]]
    return boxes, scores, rng.integers(0, classes, n).astype(np.intp)


def test_nms_is_greedy_nms_on_random_boxes_with_ties() -> None:
    rng = np.random.default_rng(7)
    for n, classes in ((3000, 3), (500, 1), (40, 5), (7, 2), (1, 1), (0, 1)):
        for threshold in (0.3, 0.6):
            boxes_, scores, cls = random_boxes(rng, n, classes)
            full = boxes.batched_nms(boxes_, scores, cls, threshold)
            np.testing.assert_array_equal(full, greedy_nms(boxes_, scores, cls, threshold))
            for k in (1, 10, 100, 10_000):  # the cut is made after NMS, not before
                np.testing.assert_array_equal(
                    boxes.batched_nms(boxes_, scores, cls, threshold, k), full[:k])


def test_nms_by_hand() -> None:
    """Continuous coordinates, no "+1": [0, 10]² and [0, 5]-[10, 15] overlap by 50 of 150
    (IoU 1/3; with +1 pixels it would be 66/176 = 0.375); fractional boxes are not rounded;
    other classes never suppress; equal scores keep the lower index."""
    two = np.array([[0, 0, 10, 10], [0, 5, 10, 15]], np.float32)
    sc = np.array([0.9, 0.8], np.float32)
    same = np.zeros(2, np.intp)
    assert boxes.batched_nms(two, sc, same, 0.33).tolist() == [0]
    assert boxes.batched_nms(two, sc, same, 0.34).tolist() == [0, 1]
    assert boxes.batched_nms(two, sc, np.array([0, 1]), 0.1).tolist() == [0, 1]
    assert boxes.batched_nms(two, sc[::-1].copy(), same, 0.33).tolist() == [1]
    tiny = two / 50  # IoU still 1/3; rounded to int pixels both boxes would be empty
    assert boxes.batched_nms(tiny, sc, same, 0.34).tolist() == [0, 1]
    assert boxes.batched_nms(tiny, sc, same, 0.33).tolist() == [0]
    left = two - 50  # negative coordinates: classes still apart (OpenCV alone mixes them)
    assert boxes.batched_nms(left, sc, np.array([0, 1]), 0.1).tolist() == [0, 1]
    assert boxes.batched_nms(left, sc, same, 0.33).tolist() == [0]
    tie = np.array([[0, 0, 4, 4]] * 3, np.float32)
    assert boxes.batched_nms(tie, np.full(3, 0.5, np.float32), np.zeros(3, np.intp),
                             0.6).tolist() == [0]
    assert box_iou((0, 0, 10, 10), (0, 5, 10, 15)) == pytest.approx(1 / 3)
    assert box_iou((0, 0, 10, 10), (20, 20, 30, 30)) == 0.0
    assert box_iou((1, 1, 1, 1), (1, 1, 1, 1)) == 0.0  # two empty boxes


def test_default_model_is_shipped_and_from_file_agrees(detector: ObjectDetector) -> None:
    path = models.path(DEFAULT_MODEL)  # checksum verified
    assert detector.model == DEFAULT_MODEL
    same = ObjectDetector.from_file(path, models.entry(DEFAULT_MODEL))
    image = bgr(data.coffee())
    assert same.detect(image) == detector.detect(image)


def test_bad_inputs_are_specific_errors(detector: ObjectDetector) -> None:
    with pytest.raises(DetectionInputError, match="uint8"):
        detector.detect(np.zeros((10, 10, 3), np.float32))
    with pytest.raises(DetectionInputError, match="uint8"):
        detector.detect(np.zeros((10, 10), np.uint8))
    with pytest.raises(DetectionInputError, match="'teapot'"):
        ObjectDetector(classes=["cup", "teapot"]).load()
    with pytest.raises(DetectionInputError, match="min_score"):
        ObjectDetector(min_score=2.0).load()


@pytest.fixture
def corrupted_models(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A copy of the models folder whose nanodet.onnx lost a byte, as the package folder."""
    folder = tmp_path / "models"
    folder.mkdir()
    shutil.copyfile(models.folder() / "manifest.json", folder / "manifest.json")
    raw = (models.folder() / "nanodet.onnx").read_bytes()
    (folder / "nanodet.onnx").write_bytes(raw[:1000] + raw[1001:])
    monkeypatch.setattr(models, "folder", lambda: folder)
    return folder


def test_corrupted_model_is_a_clear_error(corrupted_models: Path, cli: Cli,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(DetectorModelError, match="corrupted"):
        ObjectDetector().load()
    cv2.imwrite(str(corrupted_models / "coffee.png"), bgr(data.coffee()))
    assert cli(["detect", str(corrupted_models / "coffee.png")]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "corrupted" in err and "convert_nanodet.py" in err


def test_cli_json_and_text(cli: Cli, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "coffee.png"
    cv2.imwrite(str(path), bgr(data.coffee()))
    # the default is the loop's full-frame threshold (detection.min_score, 0.4): the cup on this
    # photo scores 0.28 (the loop finds held objects in hand crops, at hand_min_score)
    assert cli(["detect", str(path)]) == 0
    assert "nothing above score 0.4" in capsys.readouterr().out
    assert cli(["detect", str(path), "--json", "--min-score", "0.25"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out[0]["label"] == "cup" and isinstance(out[0]["score"], float)
    assert len(out[0]["box"]) == 4 and iou(out[0]["box"], CUP_BOX) > 0.8
    assert cli(["detect", str(path), "--classes", "spoon,bowl", "--min-score", "0.1"]) == 0
    text = capsys.readouterr().out
    assert "spoon" in text and "cup" not in text


def test_cli_non_image_is_one_line(cli: Cli, tmp_path: Path,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "notes.png"
    path.write_text("not a picture\n")
    assert cli(["detect", str(path)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not an image" in err and str(path) in err
    assert cli(["detect", str(tmp_path / "missing.jpg")]) == 1
    assert "no such image file" in capsys.readouterr().err


def test_tfjs_attribute_fix_of_the_conversion() -> None:
    """The model.json fix the conversion relies on (DESIGN.md section 3), on hand-made nodes."""
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "tools" / "convert" / "tfjs_fix.py"
    spec = importlib.util.spec_from_file_location("tfjs_fix", path)
    assert spec is not None and spec.loader is not None
    fix = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(fix)
    nodes: list[dict[str, Any]] = [
        {"op": "_FusedConv2D", "attr": {"T": {"type": "DT_FLOAT"}, "num_args": {"i": "2"}}},
        {"op": "FusedDepthwiseConv2dNative", "attr": {"num_args": {"i": "1"}}},
        {"op": "_FusedMatMul", "attr": {"T": {"type": "DT_FLOAT"}, "num_args": {"i": "1"},
                                        "TArgs": {"list": {"type": ["DT_FLOAT"]}}}},
        {"op": "TopKV2"},
        {"op": "Conv2D", "attr": {}},
    ]
    assert fix.patch_nodes(nodes) == {"_FusedConv2D": 1, "FusedDepthwiseConv2dNative": 1,
                                      "TopKV2": 1}
    assert nodes[0]["attr"]["TArgs"] == {"list": {"type": ["DT_FLOAT", "DT_FLOAT"]}}
    assert nodes[1]["attr"]["TArgs"] == {"list": {"type": ["DT_FLOAT"]}}
    assert nodes[3]["attr"]["index_type"] == {"type": "DT_INT32"}
    assert nodes[4]["attr"] == {}


# --- the input size left open (issue 16): hand crops at a smaller input -------------------------

# `edge-app detect PHOTO --json --classes all` before the model was rebuilt with a free input
# size (fixed 416×416 graph, commit eff54a1): label, score, box.
BEFORE = {
    "coffee": [("dining table", 0.5289, (8.5, 4.8, 598.0, 398.7)),
               ("cup", 0.2788, (171.2, 21.5, 413.4, 264.9))],
    "astronaut": [("person", 0.7366, (15.1, 14.6, 364.5, 508.0)),
                  ("chair", 0.3195, (275.9, 346.7, 499.8, 512.0))],
    "chelsea": [("cat", 0.5715, (1.3, 1.6, 443.7, 296.2)),
                ("dog", 0.3558, (2.8, 1.2, 441.6, 297.8))],
}


@pytest.mark.parametrize("photo", sorted(BEFORE))
def test_same_boxes_as_the_fixed_size_model(photo: str) -> None:
    """At its default 416 the rebuilt model gives today's detections: the same labels in the
    same order, scores within 0.0005 and boxes within 0.1 px (beyond the reference's
    rounding to 4 digits / 0.1 px)."""
    det = ObjectDetector(classes=None).load()
    assert det.input_size_ == 416
    found = det.detect(bgr(getattr(data, photo)()))
    assert [d.label for d in found] == [label for label, _, _ in BEFORE[photo]]
    for d, (_, score, box) in zip(found, BEFORE[photo], strict=True):
        assert d.score == pytest.approx(score, abs=5e-4)
        np.testing.assert_allclose(d.box_xyxy, box, atol=0.1)


def test_smaller_input_for_crops_shares_the_session(detector: ObjectDetector) -> None:
    small = detector.at_size(256)
    assert small.input_size_ == 256 and detector.input_size_ == 416
    assert small._session is detector._session  # one model in memory
    x, _ = nanodet.preprocess(bgr(data.coffee()), 256)
    outs = small._session.run(None, {small.input_name_: x})
    assert sorted(o.shape[1] for o in outs) == sorted(2 * [32 * 32, 16 * 16, 8 * 8])
    cups = [d for d in small.detect(bgr(data.coffee())) if d.label == "cup"]
    assert cups and iou(cups[0].box_xyxy, CUP_BOX) > 0.8, cups  # the cup, at 256 too
    assert detector.at_size(None).input_size_ == 416


def test_input_size_must_fit_the_model(detector: ObjectDetector) -> None:
    with pytest.raises(DetectionInputError, match="multiple of 32"):
        detector.at_size(250)
    with pytest.raises(DetectionInputError, match="multiple of 32"):
        ObjectDetector(input_size=16).load()
    fixed = {k: v for k, v in models.entry(DEFAULT_MODEL).items() if k != "input_sizes"}
    with pytest.raises(DetectionInputError, match=r"takes 416 only.*convert_nanodet\.py"):
        ObjectDetector.from_file(models.path(DEFAULT_MODEL), fixed, input_size=320)
