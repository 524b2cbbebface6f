"""``--variant auto``: the linear engine against the ordinary NBNN path, the inner folds never
holding a test subject, the choice rule, variant names, and mirrored training."""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import Imported

from edge_app import modelfile
from edge_app.recognition import selection as S
from edge_app.recognition.data import load_training_samples
from edge_app.recognition.descriptor import FeatureConfig, describe_prepared, prepare
from edge_app.recognition.ensemble import EnsembleClassifier
from edge_app.recognition.errors import RecognitionError
from edge_app.recognition.evaluation import Sample, run_protocol, splits
from edge_app.recognition.geometry import mirror
from edge_app.recognition.variants import (
    BEST_CANDIDATES,
    make_classifier,
    parse_variant,
    variant_config,
)


def inner_scores(samples: Sequence[Sample], joint_set: str, candidates: Sequence[str],
                 n_components: int = 128, hold_out: str = "subject") -> dict[str, float]:
    """Each candidate's pooled inner accuracy (``selection.inner_costs`` scored)."""
    costs, code = S.inner_costs(samples, joint_set, candidates, n_components, hold_out=hold_out)
    return {name: S.cost_accuracy(c, code) for name, c in costs.items()}


Cli = Callable[[Sequence[str]], int]


def synthetic(n_subjects: int = 4, reps: int = 3, seed: int = 0) -> list[Sample]:
    """Three actions (raise the left wrist, raise the right wrist, squat) by people of different
    builds standing in front of the camera, on canonical15."""
    from test_geometry import POSE

    rng = np.random.default_rng(seed)
    names = list(POSE)
    base = np.array([POSE[n] for n in names], np.float32)
    upper = np.array([not n.endswith(("knee", "ankle")) for n in names])
    out = []
    for s in range(n_subjects):
        body = base * rng.uniform(0.85, 1.15) + rng.normal(scale=0.03, size=base.shape)
        for label in ("raise_left", "raise_right", "squat"):
            for r in range(reps):
                t = int(rng.integers(12, 30))
                seg = np.repeat(body[None], t, axis=0) + rng.normal(scale=0.02, size=(t, 15, 3))
                ramp = np.linspace(0, 0.5 + 0.1 * s, t)
                if label == "squat":
                    seg[:, upper, 1] += 0.6 * ramp[:, None]
                else:
                    seg[:, names.index(label.replace("raise_", "") + "_wrist"), 1] -= ramp
                out.append(Sample(f"{label}_s{s}_e{r}", label, str(s + 1), str(r + 1),
                                  seg.astype(np.float32)))
    return out


@pytest.mark.parametrize("channels", [("fcc",), ("fcp", "fci"), ("fcc", "fcp", "fci", "fcn", "td"),
                                      ("td", "fcn")])
@pytest.mark.parametrize("co", [False, True])
def test_channel_map_reproduces_the_descriptor(channels: tuple[str, ...], co: bool) -> None:
    seg = synthetic(1, 1)[0].joints
    cfg = FeatureConfig(channels=channels, co=co, center="hip_center", scale="torso",
                        frames="uniform", n_frames=9)
    p = prepare(seg, "canonical15", cfg)
    want = describe_prepared(p, cfg)
    got = S.raw_rows(p, cfg.td_relative) @ S.channel_map(cfg, 15).T
    np.testing.assert_allclose(got, want, atol=1e-5)


@pytest.mark.parametrize("variant", ["eigenjoints", "co/mirror", "nf+td+co/fcc2/n15/body",
                                     "td/body/mirror"])
def test_engine_equals_the_ordinary_loso(variant: str) -> None:
    samples = synthetic()
    want = run_protocol(samples, splits(samples, "loso"),
                        partial(make_classifier, variant, "canonical15", n_components=16),
                        "ALL", variant).accuracy
    got = inner_scores(samples, "canonical15", [variant], n_components=16)[variant]
    assert got == pytest.approx(want)
    assert got > 0.3  # three classes: better than chance, so the comparison means something


def test_engine_equals_the_ordinary_loso_on_florence(florence: Imported) -> None:
    samples, js, _ = load_training_samples([florence[1].root], "canonical15")
    samples = [s for s in samples if int(s.subject) <= 5]  # 5 people: a quicker LOSO
    v = "nf+td+co/fcc2/n15/body/mirror"
    want = run_protocol(samples, splits(samples, "loso"), partial(make_classifier, v, js), "ALL",
                        v).accuracy
    assert inner_scores(samples, js, [v])[v] == pytest.approx(want)
    assert want > 0.8


def test_inner_selection_never_sees_a_test_subject() -> None:
    samples = synthetic(n_subjects=4, reps=2)
    seen: list[set[str]] = []
    inner = S.chooser("canonical15", candidates=["co", "co/mirror", "nf+td+co/body"],
                      frames=(), n_components=16)

    def spy(train: list[Sample]) -> tuple[str, Callable[[], Any], dict[str, Any]]:
        seen.append({s.subject for s in train})
        return inner(train)

    folds = splits(samples, "loso")
    res = run_protocol(samples, folds, None, "ALL", "auto", choose=spy)
    assert len(seen) == len(folds) == 4
    for (train, test), got, fold in zip(folds, seen, res.folds, strict=True):
        test_subjects = {samples[i].subject for i in test}
        assert got == {samples[i].subject for i in train}
        assert not got & test_subjects
        assert set(fold["test_subjects"]) == test_subjects
        assert not set(fold["inner_subjects"]) & test_subjects
        assert set(fold["inner_scores"]) >= {"co", "co/mirror", "nf+td+co/body"}
        assert fold["members"][0] == fold["chosen_variant"]  # the ensemble's ranking is inner
        assert set(fold["members"]) <= set(fold["inner_scores"])
    doc = res.to_json()
    assert doc["chosen_variant"] == [f["chosen_variant"] for f in res.folds]
    assert doc["n_test"] == len(samples)


def test_cross_view_selection_holds_out_views_and_never_the_test_view() -> None:
    # four people each filmed by cameras 1-3: auto on the cross-view split chooses by
    # leave-one-VIEW-out over the training views, so the test camera is never seen
    base = synthetic(n_subjects=4, reps=1)
    samples = [replace(s, id=f"{s.id}_v{v}", view=str(v)) for s in base for v in (1, 2, 3)]
    ((train, test),) = splits(samples, "cross-view")
    assert {samples[i].view for i in test} == {"3"}
    inner = S.chooser("canonical15", candidates=["co", "td"], frames=(), n_components=16,
                      hold_out="view")
    res = run_protocol(samples, [(train, test)], None, "ALL", "auto", choose=inner)
    (fold,) = res.folds
    assert fold["inner_hold_out"] == "view"
    assert fold["inner_subjects"] == ["1", "2"]  # the inner folds: views 1 and 2
    sel = S.select_variant([samples[i] for i in train], "canonical15", candidates=["co"],
                           frames=(), n_components=16, hold_out="view")
    # one inner fold per training view: view 1 tests against view 2's rows and back
    want = inner_scores([samples[i] for i in train], "canonical15", ["co"], 16,
                          hold_out="view")["co"]
    assert sel.scores["co"] == want and sel.subjects == ("1", "2")
    with pytest.raises(RecognitionError, match="use 'subject' or 'view'"):
        S.select_variant(samples, "canonical15", hold_out="episode")


def test_run_protocol_reports_progress_per_sequence() -> None:
    samples = synthetic(n_subjects=3, reps=2)
    folds = splits(samples, "loso")
    total, done = 0, 0

    def progress(more: int, n: int) -> None:
        nonlocal total, done
        total += more
        done += n
        assert done <= total

    run_protocol(samples, folds, partial(make_classifier, "co", "canonical15", n_components=16),
                 "ALL", "co", progress=progress)
    # every sequence described once (the cache), every sequence classified once (LOSO)
    assert total == done == 2 * len(samples)


def test_choice_rule_ties_and_frames() -> None:
    assert S._best({"a": 0.9, "b": 0.95, "c": 0.95}) == "b"  # ties: the earlier candidate
    assert S.with_frames("nf+td+co/fcc0.5/body/mirror", 30) == "nf+td+co/fcc0.5/n30/body/mirror"
    assert variant_config(S.with_frames("co/body", 15)) == replace(variant_config("co/body"),
                                                                   n_frames=15)
    assert len(S.GRID) == 28 and S.GRID[0] == "eigenjoints"
    for name in S.GRID:
        parse_variant(name)
    samples = synthetic(n_subjects=3, reps=2)
    sel = S.select_variant(samples, "canonical15", candidates=["co", "td"], frames=(10,),
                           n_components=16)
    assert set(sel.scores) == {"co", "td", S.with_frames(S._best(
        {k: sel.scores[k] for k in ("co", "td")}), 10)}
    assert sel.variant == S._best(sel.scores)
    assert sel.inner_accuracy == sel.scores[sel.variant]
    one = S.select_variant([s for s in samples if s.subject == "1"], "canonical15")
    assert one.variant == S.DEFAULT and "no inner folds" in one.note


def test_variant_names() -> None:
    for name, cfg in BEST_CANDIDATES.items():  # the generic modifiers give the historical configs
        assert parse_variant(name.replace("nf+td+co", "nf+td+co/n20", 1)).features == cfg
    assert parse_variant("nf+td+co/n30/energy").features == BEST_CANDIDATES["nf+td+co/energy/n30"]
    v = parse_variant("co/body/mirror")
    assert v.mirror and v.features.body_frame and v.features.co
    assert make_classifier("co/mirror", "canonical15").mirror
    for bad in ("nope", "co/zz", "co/fcn2", "auto"):
        with pytest.raises(RecognitionError, match="--variant"):
            parse_variant(bad)


def test_mirrored_training_and_its_round_trip(tmp_path: Path) -> None:
    samples = synthetic()
    segs, labels = [s.joints for s in samples], [s.label for s in samples]
    m1 = make_classifier("co/body/mirror", "canonical15", n_components=16).fit(segs, labels)
    m2 = make_classifier("co/body", "canonical15", n_components=16).fit(
        segs + [mirror(s, "canonical15") for s in segs], labels * 2)
    np.testing.assert_array_equal(m1.decision_scores(segs), m2.decision_scores(segs))
    loaded = modelfile.load(modelfile.save(tmp_path / "m.npz", m1)).recogniser
    assert loaded.mirror and loaded.features_.body_frame
    np.testing.assert_array_equal(loaded.decision_scores(segs), m1.decision_scores(segs))
    # mirroring teaches the other hand: a model trained only on right-wrist raises, mirrored,
    # recognises a left-wrist raise as the same action
    right = [s for s in samples if s.label in ("raise_right", "squat")]
    m = make_classifier("co/mirror", "canonical15", n_components=16).fit(
        [s.joints for s in right], [s.label for s in right])
    lefts = [mirror(s.joints, "canonical15") for s in right if s.label == "raise_right"]
    assert np.mean(m.predict(lefts) == "raise_right") == 1.0


def test_evaluate_auto_records_the_choice(cli: Cli, utk: Imported, tmp_path: Path) -> None:
    out = tmp_path / "auto.json"
    assert cli(["evaluate", str(utk[1].root), "--protocol", "cross-subject", "--variant", "auto",
                "--json", str(out), "--no-progress"]) == 0
    doc = json.loads(out.read_text())
    (r,) = doc["results"]
    assert r["variant"] == "auto" and isinstance(r["chosen_variant"], str)
    parse_variant(r["chosen_variant"])
    (fold,) = r["folds"]
    assert fold["chosen_variant"] == r["chosen_variant"]
    assert fold["inner_subjects"] == ["1", "3", "5", "7", "9"]
    assert not set(fold["inner_subjects"]) & set(fold["test_subjects"])
    assert len(fold["inner_scores"]) >= len(S.GRID)
    assert doc["options"]["variants"]["auto"]["candidates"] == list(S.GRID)
    assert r["accuracy"] > 0.8


def test_train_defaults_to_auto(cli: Cli, florence: Imported, tmp_path: Path,
                                capsys: pytest.CaptureFixture[str]) -> None:
    model = tmp_path / "m.npz"
    assert cli(["train", str(florence[1].root), "--out", str(model),
                "--exclude-subjects", "6,7,8,9,10"]) == 0
    assert "auto: " in capsys.readouterr().out
    trained = modelfile.load(model)
    loaded, training = trained.recogniser, trained.provenance.training
    assert training["variant"] == "auto"
    chosen = parse_variant(training["chosen_variant"])
    assert training["selection"]["chosen_variant"] == training["chosen_variant"]
    assert training["selection"]["inner_subjects"] == ["1", "2", "3", "4", "5"]
    members = training["selection"]["members"]
    assert members[0] == training["chosen_variant"] and training["members"] == members
    assert set(members) <= set(training["selection"]["inner_scores"])
    parts = loaded.members if isinstance(loaded, EnsembleClassifier) else [loaded]
    assert len(parts) == len(members)  # the top-k ensemble the inner folds chose, or one
    for part, name in zip(parts, members, strict=True):
        assert part.mirror == parse_variant(name).mirror
        assert part.features_ == parse_variant(name).features
    assert parts[0].features_ == chosen.features


def test_leave_one_view_out_fits_each_inner_pca_on_the_other_views_rows() -> None:
    # people 1-4 filmed by cameras 1 and 2: the PCA of the inner fold that holds out view 1 is
    # fitted on every person's rows of view 2 (the per-fold sums were once keyed by subject,
    # so it was fitted on person 2's rows of both views)
    samples = [replace(s, id=f"{s.id}_v{v}", view=str(v)) for s in synthetic(4, 1)
               for v in (1, 2)]
    codes = np.zeros(len(samples), np.intp)
    view_code = np.array([int(s.view) - 1 for s in samples], np.intp)
    (group,) = S._groups(samples, "canonical15", ["co"], ["1", "2"], codes, view_code,
                         "view").values()
    orig = group.orig
    for h, other in ((0, "2"), (1, "1")):
        rows = np.concatenate([orig.w[a:a + c] for s, a, c in
                               zip(samples, orig.starts, orig.counts, strict=True)
                               if s.view == other]).astype(np.float64)
        mean, lroot, n = group.factors[(False, h)]
        assert n == len(rows) == sum(c for s, c in zip(samples, orig.counts, strict=True)
                                     if s.view == other)
        np.testing.assert_allclose(mean, rows.mean(axis=0), atol=1e-9)
        np.testing.assert_allclose(lroot @ lroot.T, np.cov(rows.T, bias=True), atol=1e-7)
