"""Importers against the real staged datasets (../shared/datasets), the PySKL pickle importer with
pickles built here, and the ``edge-app dataset`` CLI."""

from __future__ import annotations

import io
import json
import os
import pickle
import tarfile
from collections import Counter
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pytest
from conftest import Imported

from drivers.skeleton_dataset import load
from edge_app.datasets.kard import import_kard
from edge_app.datasets.msr_action3d import (
    import_msr_action3d,
    read_cvpr12_list,
)
from edge_app.datasets.pyskl import import_pyskl
from edge_app.datasets.utkinect import import_utkinect, map_segment
from edge_app.errors import ImportFormatError, UnsafePickleError


def _msr_raw(shared: Path, seq_id: str, screen: bool = False) -> np.ndarray:
    if screen:
        path = shared / "MSRAction3D" / "MSRAction3DSkeleton(20joints)" / f"{seq_id}_skeleton.txt"
    else:
        path = shared / "MSRAction3D" / "MSRAction3DSkeletonReal3D" / f"{seq_id}_skeleton3D.txt"
    return np.loadtxt(path).reshape(-1, 20, 4)


# --- MSR Action3D -------------------------------------------------------------------------------

def test_msr_counts_and_labels(msr: Imported) -> None:
    report, ds = msr
    assert report.sequences == len(ds.sequences) == 566  # 567 minus the empty a13_s09_e02
    assert report.frames == 22365
    assert {s.label for s in ds.sequences} == {f"a{i:02d}" for i in range(1, 21)}
    assert {s.subject for s in ds.sequences} == {str(i) for i in range(1, 11)}
    assert {s.episode for s in ds.sequences} == {"1", "2", "3"}
    assert ds.joint_set == "msr20" and ds.fps == 15.0
    assert Counter(s.label for s in ds.sequences)["a13"] == 29
    assert "a13_s09_e02" not in {s.id for s in ds.sequences}
    assert any(line.startswith("a13_s09_e02: dropped the sequence") for line in report.lines)
    notes = ds.meta["notes"]
    assert isinstance(notes, list) and any("a13_s09_e02" in n for n in notes)
    info = ds.sequence("a07_s04_e01")
    assert (info.label, info.subject, info.episode) == ("a07", "4", "1")


def test_msr_values_match_raw_file(msr: Imported, shared_datasets: Path) -> None:
    _, ds = msr
    raw = _msr_raw(shared_datasets, "a01_s01_e01")
    got = ds.joints("a01_s01_e01")
    assert got.dtype == np.float32 and got.shape == (len(raw), 20, 3)
    expected = raw[..., :3] * np.array([-1.0, -1.0, 1.0])
    np.testing.assert_allclose(got, expected, atol=1e-6)


def test_msr_all_zero_frames_dropped(msr: Imported, shared_datasets: Path) -> None:
    report, ds = msr
    raw = _msr_raw(shared_datasets, "a07_s04_e01")[..., :3]
    assert len(raw) == 45
    kept = raw[~(raw == 0).all(axis=(1, 2))]
    got = ds.joints("a07_s04_e01")
    assert len(got) == 9  # 45 - 36 all-zero frames
    np.testing.assert_allclose(got, kept * np.array([-1.0, -1.0, 1.0]), atol=1e-6)
    assert "a07_s04_e01: dropped 36 all-zero frames of 45 (9 left)" in report.lines
    assert len(ds.joints("a13_s09_e03")) == 936 - 740
    assert not any(np.isnan(ds.joints(s.id)).any() for s in ds.sequences[:50])


def test_msr_cvpr12_subset(msr_cvpr12: Imported, shared_datasets: Path) -> None:
    report, ds = msr_cvpr12
    wanted = read_cvpr12_list(shared_datasets / "MSRAction3D" / "files_used_in_cvpr12_paper.txt")
    assert len(wanted) == 557
    assert report.sequences == len(ds.sequences) == 557  # a13_s09_e02 is not in the list
    assert {s.id for s in ds.sequences} == wanted
    assert ds.meta["subset"] == "cvpr12"


def test_msr_screen_sentinel_and_unprojection(msr_screen: Imported, msr: Imported,
                                               shared_datasets: Path) -> None:
    report, ds = msr_screen
    assert report.sequences == 566
    raw = _msr_raw(shared_datasets, "a06_s08_e02", screen=True)
    sentinel = raw[..., 1] == 2147480000
    assert sentinel.sum() == 1 and sentinel[20, 12]
    got = ds.joints("a06_s08_e02")
    assert np.isnan(got[20, 12]).all() and np.isnan(got).sum() == 3
    total_nan = sum(int(np.isnan(ds.joints(s.id)[..., 0]).sum()) for s in ds.sequences)
    assert total_nan == 85  # the dataset README says 86 rows; the files hold 85
    assert any("85 joints to NaN" in line for line in report.lines)
    assert any(line.startswith("a13_s09_e03: the screen file has 255 frames")
               for line in report.lines)
    # Unprojection with the Kinect v1 320x240 intrinsics reproduces the Real3D joints.
    real = msr[1].joints("a01_s01_e01")
    screen = ds.joints("a01_s01_e01")
    assert np.nanmax(np.abs(screen - real)) < 0.02


# --- UTKinect -----------------------------------------------------------------------------------

def test_utkinect_counts(utk: Imported) -> None:
    report, ds = utk
    assert report.sequences == len(ds.sequences) == 20
    assert report.segments == len(ds.segments) == 199
    assert all(s.label == "" for s in ds.sequences)
    assert {s.subject for s in ds.sequences} == {str(i) for i in range(1, 11)}
    assert {s.episode for s in ds.sequences} == {"1", "2"}
    counts = Counter(g.label for g in ds.segments)
    assert counts.pop("carry") == 19 and set(counts.values()) == {20} and len(counts) == 9
    assert ds.meta["label_file"] == "actionLabel_modified.txt"
    assert ds.fps == 7.5 and ds.joint_set == "kinect_v1"
    assert "s10_e02 carry: dropped the segment: start/end are NaN (unlabelled)" in report.lines
    assert report.frames == 15318  # 15860 lines minus 542 repeated frame numbers
    assert any(line.startswith("dropped 542 lines") for line in report.lines)


def test_utkinect_values_and_frame_numbers(utk: Imported, shared_datasets: Path) -> None:
    _, ds = utk
    raw = np.loadtxt(shared_datasets / "UTKinect-Action3D" / "joints" / "joints_s01_e01.txt")
    frame_no = np.load(ds.root / "frame_numbers" / "s01_e01.npy")
    assert raw[0, 0] == raw[1, 0] == 190  # a duplicate: the first line is kept
    got = ds.joints("s01_e01")
    expected = raw[[0, 2], 1:].reshape(2, 20, 3) * np.array([-1.0, -1.0, 1.0])
    np.testing.assert_allclose(got[:2], expected, atol=1e-6)
    assert list(frame_no[:3]) == [190, 194, 196] and len(frame_no) == len(got)


def test_utkinect_segment_boundaries(utk: Imported) -> None:
    """s01_e01 walk: 252 390 (source frame numbers) -> stored indices 21..64."""
    _, ds = utk
    frame_no = np.load(ds.root / "frame_numbers" / "s01_e01.npy")
    walk = next(g for g in ds.segments if g.id == "s01_e01" and g.label == "walk")
    assert (walk.start, walk.end) == (21, 64)
    assert frame_no[20] < 252 == frame_no[21] and frame_no[64] == 390 < frame_no[65]
    push = next(g for g in ds.segments if g.id == "s03_e01" and g.label == "push")
    f3 = np.load(ds.root / "frame_numbers" / "s03_e01.npy")
    assert f3[push.start] >= 3556 > f3[push.start - 1]  # the corrected boundary


def test_map_segment_hand_computed() -> None:
    frame_no = np.array([10, 14, 18, 22, 26])
    assert map_segment(frame_no, 12, 22) == (1, 3)
    assert map_segment(frame_no, 10, 11) == (0, 0)
    assert map_segment(frame_no, 15, 17) is None
    assert map_segment(frame_no, 0, 100) == (0, 4)


def test_utkinect_small_folder(tmp_path: Path) -> None:
    """Duplicates, a two-space label line, a NaN segment and the label-file choice."""
    src = tmp_path / "joints"
    src.mkdir()
    rows = []
    for i, f in enumerate([10, 14, 14, 18, 22, 26]):
        rows.append(" ".join([str(f)] + [f"{i + 0.01 * j:.3f}" for j in range(60)]))
    (src / "joints_s01_e01.txt").write_text("\n".join(rows) + "\n")
    (src / "actionLabel.txt").write_text("s01_e01\nwalk: 12 22\ncarry:  NaN NaN\n"
                                         "sitDown:  14  26 \n")
    report = import_utkinect(tmp_path, tmp_path / "out", progress=False)
    ds = load(tmp_path / "out")
    assert [(g.label, g.start, g.end) for g in ds.segments] == [("walk", 1, 3),
                                                                 ("sitDown", 1, 4)]
    assert ds.joints("s01_e01").shape == (5, 20, 3)
    assert ds.joints("s01_e01")[1, 0, 2] == np.float32(1.02)  # line 2 (first 14) kept
    assert ds.meta["label_file"] == "actionLabel.txt"
    assert report.lines[0].startswith("segments from actionLabel.txt (actionLabel_modified")
    assert any("dropped 1 lines" in line for line in report.lines)


# --- Florence3D and KARD ------------------------------------------------------------------------

def test_florence_counts_and_values(florence: Imported, shared_datasets: Path) -> None:
    report, ds = florence
    assert report.sequences == len(ds.sequences) == 215 and report.frames == 3802
    assert Counter(s.label for s in ds.sequences) == {
        "wave": 24, "drink": 21, "answer_phone": 22, "clap": 29, "tight_lace": 26,
        "sit_down": 20, "stand_up": 20, "read_watch": 23, "bow": 30}
    clap_1 = sorted(s.episode for s in ds.sequences if s.label == "clap" and s.subject == "1")
    assert clap_1 == ["1", "2", "3", "4"]
    raw = np.loadtxt(shared_datasets / "Florence3D" / "florence" / "a01_s1_id1.txt")
    expected = raw.reshape(-1, 15, 3) * np.array([-1.0, -1.0, 1.0]) / 1000.0
    np.testing.assert_allclose(ds.joints("a01_s1_id1"), expected, atol=1e-6)
    assert ds.sequence("a01_s1_id1") .subject == "1" and ds.joint_set == "florence15"


def test_kard_counts_and_values(kard: Imported, shared_datasets: Path) -> None:
    report, ds = kard
    assert report.sequences == len(ds.sequences) == 540 and report.frames == 63630
    counts = Counter(s.label for s in ds.sequences)
    assert len(counts) == 18 and set(counts.values()) == {30}
    assert {s.subject for s in ds.sequences} == {str(i) for i in range(1, 11)}
    with tarfile.open(shared_datasets / "KARD" / "kard_realworld.tar.xz") as tar:
        f = tar.extractfile("kard_realworld/a15_s03_e02_realworld.txt")
        assert f is not None
        raw = np.loadtxt(io.BytesIO(f.read())).reshape(-1, 15, 3)
    expected = raw * np.array([1.0, -1.0, 1.0]) / 1000.0
    np.testing.assert_allclose(ds.joints("a15_s03_e02"), expected, atol=1e-6)
    info = ds.sequence("a15_s03_e02")
    assert (info.label, info.subject, info.episode) == ("phone_call", "3", "2")


def test_kard_unpacked_folder_and_plain_archive(tmp_path: Path) -> None:
    frame = "\n".join(f"{j} {100 + j} {2000 + j}" for j in range(15))
    unpacked = tmp_path / "kard_realworld"
    unpacked.mkdir()
    for name in ("a01_s01_e01", "a18_s10_e03"):
        (unpacked / f"{name}_realworld.txt").write_text(frame + "\n" + frame + "\n")
    report = import_kard(tmp_path, tmp_path / "out", progress=False)
    assert report.sequences == 2
    assert load(tmp_path / "out").joints("a18_s10_e03")[0, 3].tolist() == pytest.approx(
        [0.003, -0.103, 2.003])
    archive = tmp_path / "small.tar.gz"
    with tarfile.open(archive, "w:gz") as tar:
        tar.add(unpacked, arcname="kard_realworld")
    assert import_kard(archive, tmp_path / "out2", progress=False).sequences == 2
    assert any("KARD has 540" in line for line in report.lines)


def test_destination_clearing(tmp_path: Path) -> None:
    """Only files of a previous (or crashed) import are removed; a mixed folder is refused."""
    src = tmp_path / "src"
    src.mkdir()
    frame = "\n".join(f"{j} {j} {2000 + j}" for j in range(15))
    (src / "a01_s01_e01_realworld.txt").write_text(frame + "\n" + frame + "\n")
    dest = tmp_path / "dest"
    dest.mkdir()
    (dest / "mine.txt").write_text("keep")
    import_kard(src, dest, progress=False)
    (dest / "segments.csv").write_text("id,label,start,end\na01_s01_e01,x,0,1\n")
    import_kard(src, dest, progress=False)  # our dataset.json: stale segments.csv removed
    assert (dest / "mine.txt").exists() and not (dest / "segments.csv").exists()
    (dest / "dataset.json").unlink()  # as after a crash mid-import, next to a foreign file
    with pytest.raises(ImportFormatError,
                       match=r"holds joints, objects.csv, sequences.csv next to other"):
        import_kard(src, dest, progress=False)
    (dest / "mine.txt").unlink()  # leftovers only: cleared and re-imported
    assert import_kard(src, dest, progress=False).sequences == 1


# --- Conventions shared by every importer -------------------------------------------------------

@pytest.mark.parametrize("name", ["msr", "msr_screen", "utk", "florence", "kard"])
def test_right_shoulder_has_smaller_x(name: str, request: pytest.FixtureRequest) -> None:
    """Optical frame, not mirrored: facing the camera, the right shoulder is at smaller x."""
    _, ds = request.getfixturevalue(name)
    r, left = ds.joint_names.index("right_shoulder"), ds.joint_names.index("left_shoulder")
    joints = np.concatenate([ds.joints(s.id) for s in ds.sequences])
    ok = np.isfinite(joints[:, [r, left], 0]).all(axis=1)
    frac = float(np.mean(joints[ok, r, 0] < joints[ok, left, 0]))
    assert frac > 0.9, f"{name}: right shoulder left of the left one in only {frac:.1%}"
    # y down: the head is above (smaller y than) the hips in nearly every frame
    head = ds.joint_names.index("head")
    hip = ds.joint_names.index("left_hip")
    assert np.mean(joints[ok, head, 1] < joints[ok, hip, 1]) > 0.9
    assert 0.5 < float(np.nanmedian(joints[..., 2])) < 5.0  # metres from the camera


def test_bad_sources_name_the_path(tmp_path: Path, shared_datasets: Path) -> None:
    with pytest.raises(ImportFormatError, match=r"nowhere.*expected the MSR"):
        import_msr_action3d(tmp_path / "nowhere", tmp_path / "o", progress=False)
    with pytest.raises(ImportFormatError, match=r"Florence3D.*expected the UTKinect"):
        import_utkinect(shared_datasets / "Florence3D", tmp_path / "o", progress=False)
    with pytest.raises(ImportFormatError, match="expected the KARD folder"):
        import_kard(shared_datasets / "Florence3D", tmp_path / "o", progress=False)


# --- PySKL --------------------------------------------------------------------------------------

def _ntu_pickle(path: Path, c: int = 3, v: int = 25, protocol: int = 4,
                plain_list: bool = False) -> list[dict[str, object]]:
    rng = np.random.default_rng(0)
    anns: list[dict[str, object]] = []
    for k, (frame_dir, label) in enumerate([("S001C001P003R002A005", 4),
                                            ("S002C003P010R001A060", 59), ("clip/07", 0)]):
        kp = rng.normal(size=(2, 6, v, c)).astype(np.float32)
        kp[..., 2:3] += 3.0 if c == 3 else 0.0
        kp[0, 5] = 0.0  # an empty last frame for person 0
        anns.append({"frame_dir": frame_dir, "label": np.int64(label) if k else label,
                     "keypoint": kp, "total_frames": 6})
    data: object = anns if plain_list else {
        "split": {"xsub_train": ["S001C001P003R002A005", "clip/07"],
                  "xsub_val": ["S002C003P010R001A060", "S999C001P001R001A001"]},
        "annotations": anns}
    path.write_bytes(pickle.dumps(data, protocol=protocol))
    return anns


@pytest.mark.parametrize("protocol", [2, 4, 5])
def test_pyskl_import(tmp_path: Path, protocol: int) -> None:
    anns = _ntu_pickle(tmp_path / "ntu.pkl", protocol=protocol)
    report = import_pyskl(tmp_path / "ntu.pkl", tmp_path / "out", progress=False)
    ds = load(tmp_path / "out")
    assert ds.joint_set == "kinect_v2" and report.sequences == 3
    assert [(s.id, s.label, s.subject, s.episode) for s in ds.sequences] == [
        ("S001C001P003R002A005", "A005", "3", "2"), ("S002C003P010R001A060", "A060", "10", "1"),
        ("clip_07", "A001", "", "")]
    kp = np.asarray(anns[0]["keypoint"])
    np.testing.assert_allclose(ds.joints("S001C001P003R002A005"),
                               kp[0, :5] * np.array([-1.0, -1.0, 1.0]), atol=1e-6)
    splits = tmp_path / "out" / "splits"
    assert (splits / "xsub_train.txt").read_text().split() == ["S001C001P003R002A005", "clip_07"]
    assert (splits / "xsub_val.txt").read_text().split() == ["S002C003P010R001A060"]
    assert any("kept person 0" in line for line in report.lines)


def test_pyskl_labels_file_and_plain_list(tmp_path: Path) -> None:
    _ntu_pickle(tmp_path / "ntu.pkl", plain_list=True)
    labels = tmp_path / "labels.txt"
    labels.write_text("".join(f"action {i}\n" for i in range(60)))
    import_pyskl(tmp_path / "ntu.pkl", tmp_path / "out", progress=False, labels=labels)
    assert [s.label for s in load(tmp_path / "out").sequences] == ["action 4", "action 59",
                                                                   "action 0"]
    labels.write_text("only\n")
    with pytest.raises(ImportFormatError, match=r"label 4 but .*labels.txt names only labels 0..0"):
        import_pyskl(tmp_path / "ntu.pkl", tmp_path / "out2", progress=False, labels=labels)


def test_pyskl_rejects_2d_and_wrong_joint_count(tmp_path: Path) -> None:
    _ntu_pickle(tmp_path / "2d.pkl", c=2)
    with pytest.raises(ImportFormatError, match=r"C=2 coordinates .2D pixels.*3D metres"):
        import_pyskl(tmp_path / "2d.pkl", tmp_path / "out", progress=False)
    _ntu_pickle(tmp_path / "v17.pkl", v=17)
    with pytest.raises(ImportFormatError, match=r"V=17 joints; name the joint set.*coco17"):
        import_pyskl(tmp_path / "v17.pkl", tmp_path / "out", progress=False)
    with pytest.raises(ImportFormatError, match="V=17 joints but joint set 'kinect_v2' has 25"):
        import_pyskl(tmp_path / "v17.pkl", tmp_path / "out", progress=False, joints="kinect_v2")
    assert import_pyskl(tmp_path / "v17.pkl", tmp_path / "o17", progress=False,
                        joints="coco17").sequences == 3


class _Evil:
    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[Callable[..., object], tuple[str]]:
        return (os.system, (f"touch {self.marker}",))


def test_pyskl_refuses_malicious_pickle(tmp_path: Path) -> None:
    marker = tmp_path / "pwned"
    payload = {"annotations": [{"frame_dir": "x", "label": 0, "keypoint": _Evil(marker)}]}
    (tmp_path / "evil.pkl").write_bytes(pickle.dumps(payload))
    with pytest.raises(UnsafePickleError, match=r"asks for (posix|os|nt)\.system, refused"):
        import_pyskl(tmp_path / "evil.pkl", tmp_path / "out", progress=False)
    assert not marker.exists()
    assert not (tmp_path / "out" / "dataset.json").exists()
    (tmp_path / "junk.pkl").write_bytes(b"not a pickle at all")
    with pytest.raises(ImportFormatError, match=r"junk.pkl: not a readable pickle"):
        import_pyskl(tmp_path / "junk.pkl", tmp_path / "out", progress=False)


# --- CLI ----------------------------------------------------------------------------------------



def test_cli_import_and_info(cli: Callable[[Sequence[str]], int], shared_datasets: Path,
                             tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    dest = tmp_path / "flo"
    argv = ["dataset", "import", "--format", "florence3d", str(shared_datasets / "Florence3D"),
            str(dest), "--no-progress"]
    assert cli(argv) == 0
    assert "florence3d: wrote 215 sequences" in capsys.readouterr().out
    assert cli(argv) == 1  # DEST holds a dataset
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--force" in err
    (dest / "segments.csv").write_text("id,label,start,end\na01_s1_id1,stale,0,1\n")
    assert cli([*argv, "--force"]) == 0
    assert not (dest / "segments.csv").exists()  # stale files of the old import are removed
    capsys.readouterr()
    assert cli(["dataset", "info", str(dest), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["sequences"] == 215 and info["per_label"]["bow"] == 30
    assert info["per_subject"]["1"] == 29 and info["joint_set"] == "florence15"
    assert info["length"] == {"min": 7, "mean": pytest.approx(3802 / 215), "max": 34}
    assert info["total_frames"] == 3802
    assert cli(["dataset", "info", str(dest)]) == 0
    assert "per label:" in capsys.readouterr().out


def test_cli_info_counts_utkinect_segments(cli: Callable[[Sequence[str]], int], utk: Imported,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    assert cli(["dataset", "info", str(utk[1].root), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["segments"] == 199 and info["per_label"]["carry"] == 19
    assert info["continuous_sequences"] == 20


@pytest.mark.parametrize("argv", [
    ["dataset", "import", "--format", "msr-action3d", "{tmp}/missing", "{tmp}/out"],
    ["dataset", "import", "--format", "utkinect", "{tmp}", "{tmp}/out"],
    ["dataset", "import", "--format", "pyskl", "{tmp}/missing.pkl", "{tmp}/out"],
    ["dataset", "import", "--format", "kard", "{tmp}", "{tmp}/out", "--subset", "cvpr12"],
    ["dataset", "info", "{tmp}/missing"],
    ["dataset", "import", "--format", "utkinect", "{tmp}", "{tmp}/joints"],
])
def test_cli_bad_input_is_one_line(cli: Callable[[Sequence[str]], int], tmp_path: Path,
                                   capsys: pytest.CaptureFixture[str], argv: list[str]) -> None:
    assert cli([a.format(tmp=tmp_path) for a in argv]) == 1
    err = capsys.readouterr().err
    assert err.startswith("edge-app: error: ") and err.count("\n") == 1
    assert str(tmp_path) in err or "--subset" in err
