"""NW-UCLA importer (real archive and small real subsets), the ``view`` column, the cross-view
protocol, the label map and the cross-dataset evaluation."""

from __future__ import annotations

import json
import tarfile
from collections import Counter
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pytest
from conftest import Imported

from drivers.skeleton_dataset import DatasetWriter, SequenceInfo, load
from edge_app.datasets.label_map import SHARED_ACTIONS, shared_action
from edge_app.datasets.nw_ucla import ACTIONS, import_nw_ucla
from edge_app.errors import ImportFormatError
from edge_app.recognition.data import load_training_samples
from edge_app.recognition.errors import RecognitionError
from edge_app.recognition.evaluation import Sample, cross_dataset, splits

Cli = Callable[[Sequence[str]], int]
ARCHIVE = Path("NW-UCLA") / "nw_ucla_skeletons.tar.xz"
# Real clips with the defects the importer handles (found in the archive):
SUBSET = (
    "a01_s01_e00_v01", "a01_s01_e00_v02", "a01_s01_e00_v03",  # a clean take, three views
    "a02_s01_e00_v02", "a02_s01_e00_v03",  # v03 is an exact copy of v02
    "a02_s09_e04_v02", "a02_s09_e04_v03",  # one frame each (and copies of each other)
    "a04_s01_e01_v01",  # frame 34: six joints at exactly (0, 0, 0)
    "a01_s08_e03_v01",  # frame 8 repeats frame 7 exactly
)


def _raw(shared: Path, names: Sequence[str]) -> dict[str, bytes]:
    """The named members of the shared archive (bytes of their JSON)."""
    path = shared / ARCHIVE
    if not path.is_file():
        pytest.skip(f"{path} is not staged")
    wanted = {f"{n}.json" for n in names}
    out = {}
    with tarfile.open(path) as tar:
        for member in tar:
            name = Path(member.name).name
            if name in wanted:
                f = tar.extractfile(member)
                assert f is not None
                out[name[:-5]] = f.read()
    assert len(out) == len(wanted)
    return out


@pytest.fixture(scope="module")
def nw_ucla(shared_datasets: Path, tmp_path_factory: pytest.TempPathFactory) -> Imported:
    """The whole shared archive, imported straight from the .tar.xz."""
    if not (shared_datasets / ARCHIVE).is_file():
        pytest.skip(f"{shared_datasets / ARCHIVE} is not staged")
    dest = tmp_path_factory.mktemp("nw_ucla")
    report = import_nw_ucla(shared_datasets / ARCHIVE, dest, progress=False)
    return report, load(dest)


# --- importer -----------------------------------------------------------------------------------

def test_full_archive_counts_labels_views(nw_ucla: Imported) -> None:
    report, ds = nw_ucla
    # 1484 clips - 95 exact copies - a02_s09_e04_v02 (one frame)
    assert report.sequences == len(ds.sequences) == 1388
    assert report.frames == 55748
    assert ds.joint_set == "kinect_v1" and ds.name == "NW-UCLA"
    labels = Counter(s.label for s in ds.sequences)
    assert set(labels) == set(ACTIONS.values())
    assert labels["pick_up_two_hands"] == 101 and labels["drop_trash"] == 96
    assert Counter(s.view for s in ds.sequences) == {"1": 516, "2": 503, "3": 369}
    assert {s.subject for s in ds.sequences} == {str(i) for i in range(1, 11)}
    info = ds.sequence("a12_s06_e04_v03")
    assert (info.label, info.subject, info.episode, info.view) == ("carry", "6", "4", "3")
    # every view-3 clip of a02/a03 repeats its view-2 clip: none is left in view 3
    assert not [s for s in ds.sequences if s.view == "3" and s.label in
                ("pick_up_two_hands", "drop_trash")]
    copies = ds.meta["copies"]
    assert isinstance(copies, dict) and len(copies) == 95
    assert copies["a03_s10_e03_v03"] == "a03_s10_e03_v02"
    assert "read 1484 clips; the official release has 1494" in report.lines
    assert sum("exact copy" in line for line in report.lines) == 1
    assert (ds.root / "objects.csv").read_text().count(",none,") == 1388


def test_full_archive_values_and_axes(nw_ucla: Imported, shared_datasets: Path) -> None:
    _, ds = nw_ucla
    raw = np.asarray(json.loads(_raw(shared_datasets, ["a05_s03_e01_v02"])["a05_s03_e01_v02"])
                     ["skeletons"])
    np.testing.assert_allclose(ds.joints("a05_s03_e01_v02"), raw * [-1.0, -1.0, 1.0], atol=1e-6)
    # optical frame, as every importer: right shoulder at smaller x, head above the hips
    names = ds.joint_names
    j = np.concatenate([ds.joints(s.id) for s in ds.sequences])
    ok = np.isfinite(j).all(axis=(1, 2))
    r, left = names.index("right_shoulder"), names.index("left_shoulder")
    assert np.mean(j[ok, r, 0] < j[ok, left, 0]) > 0.95
    assert np.mean(j[ok, names.index("head"), 1] < j[ok, names.index("left_hip"), 1]) > 0.95


def _subset_folder(shared: Path, root: Path) -> Path:
    folder = root / "nw_ucla_skeletons"
    folder.mkdir(parents=True)
    for name, data in _raw(shared, SUBSET).items():
        (folder / f"{name}.json").write_bytes(data)
    return folder


def test_subset_defects_folder_and_archive(shared_datasets: Path, tmp_path: Path) -> None:
    folder = _subset_folder(shared_datasets, tmp_path / "src")
    # a real clip whose label field disagrees with its file name
    doc = json.loads((folder / "a01_s01_e00_v01.json").read_text())
    doc["label"] = 5
    doc["file_name"] = "a06_s01_e00_v01"
    (folder / "a06_s02_e00_v01.json").write_text(json.dumps(doc))
    report = import_nw_ucla(tmp_path / "src", tmp_path / "out", progress=False)
    ds = load(tmp_path / "out")
    assert sorted(s.id for s in ds.sequences) == [
        "a01_s01_e00_v01", "a01_s01_e00_v02", "a01_s01_e00_v03", "a01_s08_e03_v01",
        "a02_s01_e00_v02", "a04_s01_e01_v01"]
    lines = report.lines
    assert ("dropped 2 clips whose skeletons are an exact copy of another clip (a02 v03 = v02: "
            "2); a copy is no recording from its camera (the pairs are in dataset.json "
            "'copies')") in lines
    assert "a02_s09_e04_v02: dropped the clip: 1 frame(s), at least 2 are needed" in lines
    assert ("a01_s08_e03_v01: dropped 1 frame(s) repeating the previous frame exactly "
            "(index 8)") in lines
    assert "a04_s01_e01_v01: 6 joint(s) at exactly (0, 0, 0) in frame(s) 34 set missing (NaN)" \
        in lines
    assert any(line.startswith("a06_s02_e00_v01.json: its file_name field") for line in lines)
    assert any(line.startswith("a06_s02_e00_v01: dropped the clip: label field 5 disagrees")
               for line in lines)
    assert "read 10 clips; the official release has 1494" in lines
    assert ds.meta["copies"] == {"a02_s01_e00_v03": "a02_s01_e00_v02",
                                 "a02_s09_e04_v03": "a02_s09_e04_v02"}
    zeros = ds.joints("a04_s01_e01_v01")
    assert np.isnan(zeros[34]).any(axis=1).sum() == 6
    assert not np.isnan(np.delete(zeros, 34, 0)).any()
    assert len(ds.joints("a01_s08_e03_v01")) == 63
    assert [s.view for s in ds.sequences if s.id.startswith("a01_s01_e00")] == ["1", "2", "3"]
    # the same files as a .tar.xz (the shared archive's layout) give the same dataset
    (folder / "a06_s02_e00_v01.json").unlink()
    archive = tmp_path / "small.tar.xz"
    with tarfile.open(archive, "w:xz") as tar:
        tar.add(folder, arcname="nw_ucla_skeletons")
    report2 = import_nw_ucla(archive, tmp_path / "out2", progress=False)
    ds2 = load(tmp_path / "out2")
    assert [s.id for s in ds2.sequences] == [s.id for s in ds.sequences]
    np.testing.assert_array_equal(ds2.joints("a01_s01_e00_v03"), ds.joints("a01_s01_e00_v03"))
    assert report2.sequences == 6


def test_bad_sources_are_one_clear_error(tmp_path: Path) -> None:
    with pytest.raises(ImportFormatError, match=r"nowhere: no such file.*expected the NW-UCLA"):
        import_nw_ucla(tmp_path / "nowhere", tmp_path / "o", progress=False)
    (tmp_path / "empty").mkdir()
    with pytest.raises(ImportFormatError, match=r"neither nw_ucla_skeletons\.tar\.xz nor"):
        import_nw_ucla(tmp_path / "empty", tmp_path / "o", progress=False)
    (tmp_path / "junk.tar.xz").write_bytes(b"not xz")
    with pytest.raises(ImportFormatError, match="not a readable tar archive"):
        import_nw_ucla(tmp_path / "junk.tar.xz", tmp_path / "o", progress=False)
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "a01_s01_e00_v01.json").write_text('{"file_name": "a01_s01_e00_v01", "label": 1, '
                                              '"skeletons": [[[1, 2]]]}')
    with pytest.raises(ImportFormatError, match=r"a01_s01_e00_v01.json: skeletons of shape"):
        import_nw_ucla(bad, tmp_path / "o", progress=False)


def test_cli_import(cli: Cli, shared_datasets: Path, tmp_path: Path,
                    capsys: pytest.CaptureFixture[str]) -> None:
    _subset_folder(shared_datasets, tmp_path / "src")
    assert cli(["dataset", "import", "--format", "nw-ucla", str(tmp_path / "src"),
                str(tmp_path / "out"), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("nw-ucla: wrote 6 sequences") and "exact copy" in out
    assert cli(["dataset", "info", str(tmp_path / "out"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["per_view"] == {"1": 3, "2": 2, "3": 1}


# --- the view column ----------------------------------------------------------------------------

def _write(root: Path, views: Sequence[str], labels: Sequence[str] = ("a", "b")) -> None:
    rng = np.random.default_rng(0)
    with DatasetWriter(root, "tiny", "kinect_v1", 30.0) as w:
        for k, view in enumerate(views):
            w.add(SequenceInfo(f"s{k}", labels[k % len(labels)], str(k % 2 + 1), "1", view),
                  rng.normal(size=(3, 20, 3)))


def test_view_column_round_trip_and_absence(tmp_path: Path) -> None:
    _write(tmp_path / "v", ["1", "2", "3"])
    assert (tmp_path / "v" / "sequences.csv").read_text().splitlines()[:2] == [
        "id,label,subject,episode,view", "s0,a,1,1,1"]
    assert [s.view for s in load(tmp_path / "v").sequences] == ["1", "2", "3"]
    _write(tmp_path / "plain", ["", "", ""])
    assert (tmp_path / "plain" / "sequences.csv").read_text().splitlines()[0] == \
        "id,label,subject,episode"
    assert [s.view for s in load(tmp_path / "plain").sequences] == ["", "", ""]
    # a reader that knows only id,label,subject,episode: the view column is one more column
    (tmp_path / "v" / "sequences.csv").write_text(
        "id,label,subject,episode,view,extra\ns0,a,1,1,2,x\ns1,b,2,1,,y\ns2,a,1,1,1,z\n")
    assert [s.view for s in load(tmp_path / "v").sequences] == ["2", "", "1"]


# --- cross-view ---------------------------------------------------------------------------------

def test_view_split_never_trains_on_a_test_view(nw_ucla: Imported) -> None:
    _, ds = nw_ucla
    samples, _, _ = load_training_samples([ds.root])
    for train_views, expect_train, expect_test in (
            (None, {"1", "2"}, {"3"}), ("1", {"1"}, {"2", "3"}), ("03,1", {"1", "3"}, {"2"})):
        ((train, test),) = splits(samples, "cross-view", train_views=train_views)
        assert {samples[i].view for i in train} == expect_train
        assert {samples[i].view for i in test} == expect_test
        assert sorted(train + test) == list(range(len(samples)))
    ((train, test),) = splits(samples, "cross-view")
    assert (len(train), len(test)) == (516 + 503, 369)
    with pytest.raises(RecognitionError,
                       match=r"--train-views 4: view\(s\) 4 are not in the dataset"):
        splits(samples, "cross-view", train_views="4")
    with pytest.raises(RecognitionError, match="0 test samples"):
        splits(samples, "cross-view", train_views="1,2,3")


def test_cli_cross_view(cli: Cli, nw_ucla: Imported, tmp_path: Path,
                        capsys: pytest.CaptureFixture[str]) -> None:
    _, ds = nw_ucla
    out = tmp_path / "cv.json"
    assert cli(["evaluate", str(ds.root), "--protocol", "cross-view", "--train-views", "1",
                "--classes", "sit_down,stand_up", "--variant", "eigenjoints", "--json", str(out),
                "--no-progress"]) == 0
    doc = json.loads(out.read_text())
    assert doc["protocol"] == "cross-view" and doc["options"]["train_views"] == "1"
    (r,) = doc["results"]
    views = Counter((s.view, s.label) for s in ds.sequences if s.label in ("sit_down", "stand_up"))
    assert r["n_train"] == sum(n for (v, _), n in views.items() if v == "1")
    assert r["n_test"] == sum(n for (v, _), n in views.items() if v != "1")
    assert r["accuracy"] > 0.6  # two classes; chance is 0.5
    assert "training views 1" in capsys.readouterr().out


def test_cli_cross_view_auto_chooses_by_leave_one_view_out(cli: Cli, nw_ucla: Imported,
                                                          tmp_path: Path) -> None:
    _, ds = nw_ucla
    out = tmp_path / "cv.json"
    assert cli(["evaluate", str(ds.root), "--protocol", "cross-view",
                "--classes", "sit_down,stand_up", "--variant", "auto", "--json", str(out),
                "--no-progress"]) == 0
    doc = json.loads(out.read_text())
    assert doc["options"]["variants"]["auto"]["inner_folds"] == "leave-one-view-out"
    (r,) = doc["results"]
    (fold,) = r["folds"]
    assert fold["inner_hold_out"] == "view" and fold["inner_subjects"] == ["1", "2"]
    assert r["chosen_variant"] == fold["chosen_variant"]  # one fold: the choice itself


def test_cross_view_refused_without_a_view_column(cli: Cli, tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    _write(tmp_path / "plain", ["", "", "", ""])
    assert cli(["evaluate", str(tmp_path / "plain"), "--protocol", "cross-view"]) != 0
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "has no view column in sequences.csv" in err and "--format nw-ucla" in err
    assert cli(["evaluate", str(tmp_path / "plain"), "--train-views", "1"]) != 0
    assert "--train-views 1 applies to --protocol cross-view only" in capsys.readouterr().err


# --- label map and cross-dataset ----------------------------------------------------------------

def test_label_map_table() -> None:
    assert shared_action("UTKinect-Action3D", "sitDown") == shared_action("NW-UCLA", "sit_down") \
        == shared_action("KARD", "sit_down") == shared_action("Florence 3D Actions", "sit_down") \
        == "sit_down"
    assert shared_action("Florence 3D Actions", "answer_phone") == "phone_call"
    assert shared_action("UTKinect-Action3D", "push") is None
    assert shared_action("NW-UCLA", "donning") is None
    # a dataset not in the table takes part with labels that are shared names already
    assert shared_action("my home", "drink") == "drink" and shared_action("my home", "x") is None
    assert [shared_action("NW-UCLA", x) for x in ("pick_up_one_hand", "pick_up_two_hands",
                                                  "doffing")] == ["pick_up", "pick_up", None]
    # every mapped label exists in its dataset's importer vocabulary
    from edge_app.datasets import florence3d, kard, nw_ucla

    assert set(SHARED_ACTIONS["NW-UCLA"]) <= set(nw_ucla.ACTIONS.values())
    assert set(SHARED_ACTIONS["KARD"]) <= set(kard.ACTIONS)
    assert set(SHARED_ACTIONS["Florence 3D Actions"]) <= set(florence3d.ACTIONS)


def _samples(labels: Sequence[str], prefix: str) -> list[Sample]:
    return [Sample(f"{prefix}/{k}", lab, "1", "1", np.zeros((2, 15, 3), np.float32))
            for k, lab in enumerate(labels)]


def test_cross_dataset_relabels_and_reports_hand_made() -> None:
    utk = _samples(["sitDown", "push", "walk", "throw", "sitDown"], "u")
    nw = _samples(["walk_around", "donning", "pick_up_two_hands", "sit_down", "walk_around"], "n")
    samples, ((train, test),), shared = cross_dataset([("UTKinect-Action3D", utk)],
                                                      ("NW-UCLA", nw))
    assert shared.classes == ("sit_down", "walk")  # throw: no NW test sample; pick_up: no UTK
    assert [s.id for s in samples] == ["u/0", "u/2", "u/4", "n/0", "n/3", "n/4"]
    assert [s.label for s in samples] == ["sit_down", "walk", "sit_down", "walk", "sit_down",
                                          "walk"]
    assert (train, test) == ([0, 1, 2], [3, 4, 5])
    assert shared.to_json() == {
        "shared_classes": ["sit_down", "walk"],
        "label_map": {"UTKinect-Action3D": {"sitDown": "sit_down", "walk": "walk"},
                      "NW-UCLA": {"sit_down": "sit_down", "walk_around": "walk"}}}
    with pytest.raises(RecognitionError, match="share no action after the label map"):
        cross_dataset([("UTKinect-Action3D", _samples(["push"], "u"))], ("NW-UCLA", nw))


def test_cli_cross_dataset(cli: Cli, nw_ucla: Imported, utk: Imported, tmp_path: Path,
                           capsys: pytest.CaptureFixture[str]) -> None:
    _, nw = nw_ucla
    _, ut = utk
    out = tmp_path / "xd.json"
    assert cli(["evaluate", str(ut.root), "--train-on", str(nw.root), "--classes",
                "sit_down,stand_up,walk", "--variant", "eigenjoints", "--json", str(out),
                "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "shared classes (6): carry = NW-UCLA carry / UTKinect-Action3D carry; pick_up = " \
        "NW-UCLA pick_up_one_hand,pick_up_two_hands / UTKinect-Action3D pickUp" in printed
    doc = json.loads(out.read_text())
    assert doc["protocol"] == "cross-dataset" and doc["options"]["joint_set"] == "canonical15"
    assert doc["shared_classes"] == ["carry", "pick_up", "sit_down", "stand_up", "throw", "walk"]
    assert doc["label_map"]["UTKinect-Action3D"]["sitDown"] == "sit_down"
    assert doc["label_map"]["NW-UCLA"]["walk_around"] == "walk"
    assert [d["name"] for d in doc["train_datasets"]] == ["NW-UCLA"]
    (r,) = doc["results"]
    assert r["labels"] == ["sit_down", "stand_up", "walk"]
    nw_counts = Counter(s.label for s in nw.sequences)
    assert r["n_train"] == nw_counts["sit_down"] + nw_counts["stand_up"] + nw_counts["walk_around"]
    assert r["n_test"] == 60  # UTKinect: 20 sitDown, 20 standUp, 20 walk segments
    assert r["accuracy"] > 0.5  # three classes; chance is 1/3
    # options that do not fit a cross-dataset run: one line each
    assert cli(["evaluate", str(ut.root), "--train-on", str(nw.root), "--protocol", "loso"]) != 0
    assert "--protocol loso does not apply with --train-on" in capsys.readouterr().err
    assert cli(["evaluate", str(ut.root), "--train-on", str(nw.root), "--train-subjects",
                "1"]) != 0
    assert "--train-subjects does not apply with --train-on" in capsys.readouterr().err
    assert cli(["evaluate", str(ut.root), "--train-on", str(ut.root)]) != 0
    assert "is DATASET itself" in capsys.readouterr().err
