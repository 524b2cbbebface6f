"""benchmarks/camera_path_loso.py on a hand-made dataset: the test subject's skeletons, Kinect or
camera path, never train a fold nor its inner on/off choice; undescribable camera-path segments
train nothing and count as wrong."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from benchmarks import camera_path_loso as cpl
from benchmarks.common import KEEP, RESULTS, load_results, parse_tables, split_section
from edge_app.recognition.evaluation import Sample

JS = "canonical15"
VARIANT = "nf+td+co/fcc2/mirror"
# a person standing 2.5 m in front of the camera (optical frame: x right, y down, z forward)
STAND = np.array([(0, -0.75, 2.5), (0, -0.55, 2.5), (0, -0.25, 2.5),
                  (-0.2, -0.5, 2.5), (-0.25, -0.25, 2.5), (-0.3, 0.0, 2.5),
                  (0.2, -0.5, 2.5), (0.25, -0.25, 2.5), (0.3, 0.0, 2.5),
                  (-0.1, 0.0, 2.5), (-0.1, 0.45, 2.5), (-0.1, 0.9, 2.5),
                  (0.1, 0.0, 2.5), (0.1, 0.45, 2.5), (0.1, 0.9, 2.5)], np.float32)
LABELS = ("raise", "reach")  # the right arm to the side and up, or forward (not mirror images)


def motion(label: str, subject: int, episode: int, n: int = 12) -> np.ndarray:
    """One segment: the right arm raised to the side or reached forward and back, a little
    different per subject and episode."""
    rng = np.random.default_rng([subject, episode, len(label)])
    t = np.sin(np.linspace(0, np.pi, n))
    j = np.repeat(STAND[None], n, axis=0) * (1 + 0.05 * subject)
    for k, length in ((7, 0.25), (8, 0.5)):  # right elbow, right wrist
        if label == "raise":
            j[:, k, 0] += length * t
            j[:, k, 1] -= length * t
        else:
            j[:, k, 2] -= length * t
            j[:, k, 1] -= 0.5 * length * t
    return (j + rng.normal(0, 0.01, j.shape)).astype(np.float32)


def dataset() -> tuple[list[Sample], list[Sample]]:
    """Three subjects × two classes × two episodes, and their "camera-path" copies: shifted
    2 cm, the first frame without a person, one segment with a single tracked frame."""
    kinect, camera = [], []
    for subject in (1, 2, 3):
        for label in LABELS:
            for episode in (1, 2):
                s = Sample(f"s{subject}_{label}_{episode}", label, str(subject), str(episode),
                           motion(label, subject, episode), None, 30.0)
                kinect.append(s)
                cam = s.joints + np.float32(0.02)
                cam[0] = np.nan
                if (subject, label, episode) == (2, "raise", 2):
                    cam[2:] = np.nan
                camera.append(replace(s, joints=cam))
    return kinect, camera


def scrambled(samples: list[Sample], subject: str) -> list[Sample]:
    """The samples with ``subject``'s joints moved by noise and its labels swapped."""
    rng = np.random.default_rng(7)
    swap = dict(zip(LABELS, LABELS[::-1], strict=True))
    return [replace(s, label=swap[s.label],
                    joints=(s.joints + rng.normal(0, 0.05, s.joints.shape)).astype(np.float32))
            if s.subject == subject else s for s in samples]


def same(a: tuple[np.ndarray, ...], b: tuple[np.ndarray, ...]) -> bool:
    """Costs, classes and samples identical."""
    return all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


Data = tuple[list[Sample], list[Sample], cpl.Engine]


@pytest.fixture(scope="module")
def data() -> Data:
    kinect, camera = dataset()
    return kinect, camera, cpl.engine(kinect, camera, VARIANT, JS)


def test_training_rows_exclude_the_test_subject_in_both_copies(data: Data) -> None:
    _, _, e = data
    assert set(e.sources) == {"kinect", "kinect_flip", "camera", "camera_flip"}
    for h in range(3):
        train = [x for x in range(3) if x != h]
        for train_set in cpl.TRAIN_SETS:
            keys = cpl.train_keys(e, train_set)
            assert {k.removesuffix("_flip") for k in keys} == set(cpl.TRAIN_SETS[train_set])
            for k, rows in cpl.training_rows(e, keys, train).items():
                got = set(e.sources[k].subjects[rows].tolist())
                assert got == set(train)  # every training subject, never the test one


def test_the_test_subjects_other_copy_moves_nothing(data: Data) -> None:
    """Scrambling the test subject's camera-path skeletons leaves its Kinect costs (with the
    Kinect + camera-path training) as they were; scrambling its Kinect skeletons (the labels
    too) leaves its camera-path costs."""
    kinect, camera, e = data
    for h in range(3):
        train = [x for x in range(3) if x != h]
        name = e.subject_names[h]
        other = cpl.engine(kinect, scrambled(camera, name), VARIANT, JS)
        assert same(cpl.class_costs(e, "both", train, h, "kinect"),
                    cpl.class_costs(other, "both", train, h, "kinect"))
        # the Kinect copy carries the labels: keep the test subject's, scramble its joints
        moved = [replace(s, joints=t.joints) for s, t in zip(
            kinect, scrambled(kinect, name), strict=True)]
        other = cpl.engine(moved, camera, VARIANT, JS)
        assert same(cpl.class_costs(e, "both", train, h, "camera"),
                    cpl.class_costs(other, "both", train, h, "camera"))


def test_the_inner_choice_is_the_one_made_without_the_test_subject(data: Data) -> None:
    """The on/off choice of the fold holding out subject 1 (its skeletons scrambled and
    mislabelled in both copies) is the choice made on a dataset where it does not exist."""
    kinect, camera, _ = data
    poisoned = cpl.engine(scrambled(kinect, "1"), scrambled(camera, "1"), VARIANT, JS)
    alone = cpl.engine([s for s in kinect if s.subject != "1"],
                       [s for s in camera if s.subject != "1"], VARIANT, JS)
    assert poisoned.subject_names[1:] == alone.subject_names
    assert cpl.choose(poisoned, [1, 2]) == cpl.choose(alone, [0, 1])


def test_an_undescribable_camera_segment_trains_nothing_and_counts_wrong(data: Data) -> None:
    kinect, _, e = data
    assert e.undescribed == ["s2_raise_2"]
    bad = [s.id for s in kinect].index("s2_raise_2")
    assert bad not in e.sources["camera"].samples
    assert len(e.sources["camera"].samples) == len(kinect) - 1
    h = e.subject_names.index("2")
    _, idx = cpl.predict(e, "kinect", [0, 2], h, "camera")
    assert len(idx) == 3 and bad not in idx  # 4 segments of subject 2, one not describable
    # this motion is easy: the three described are right, the fourth counts as wrong
    assert cpl.correct(e, "kinect", [0, 2], h, "camera") == 3
    assert cpl.loso(e, [0, 1, 2], "kinect", "kinect") == 1.0
    assert cpl.loso(e, [0, 1, 2], "kinect", "camera") == pytest.approx(11 / 12)


def test_the_committed_section_is_what_its_committed_json_renders() -> None:
    """RESULTS.md holds what ``--render`` makes of the committed JSON: nothing edited by hand
    above the KEEP line."""
    rendered, kept = split_section("camera_path_loso", RESULTS.read_text())
    text = cpl.render(load_results("camera_path_loso"))
    assert text.strip() == rendered.strip()
    assert parse_tables(text) == parse_tables(rendered)
    assert kept == "" or kept.startswith(KEEP)
