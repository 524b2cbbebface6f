"""``edge-app evaluate DATASET``: accuracy of recogniser variants under a protocol."""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from functools import partial
from pathlib import Path
from typing import Any

from edge_app import progress
from edge_app.commands.train import add_common_model_options
from edge_app.errors import UsageError
from edge_app.parallel import Engine, add_engine_options, engine_options
from edge_app.recognition.data import load_training_samples
from edge_app.recognition.evaluation import (
    DEFAULT_TRAIN_VIEWS,
    PROTOCOLS,
    Result,
    Sample,
    SharedClasses,
    cross_dataset,
    parse_object_cue,
    run_protocol,
    select_classes,
    splits,
)
from edge_app.recognition.selection import GRID, chooser
from edge_app.recognition.variants import (
    AUTO,
    CLASSIFIER,
    VARIANTS,
    make_classifier,
    variant_config,
)


def add_parser(sub: Any) -> None:
    p = sub.add_parser("evaluate", help="evaluate recogniser variants on a dataset",
                       description="Train and test under a protocol; prints a table, optional "
                                   "JSON and confusion-matrix PNGs.")
    p.add_argument("dataset", metavar="DATASET")
    p.add_argument("--protocol", choices=PROTOCOLS, default=None,
                   help="cross-subject (default), episodes, loso, or cross-view (multi-view "
                        "datasets: --train-views train, the other views test)")
    p.add_argument("--train-subjects", metavar="1,3,5,7,9",
                   help="cross-subject: training subjects (default: odd-numbered)")
    p.add_argument("--train-episodes", metavar="1", default=None,
                   help="episodes: training episodes (default 1; the rest test)")
    p.add_argument("--train-views", metavar=DEFAULT_TRAIN_VIEWS, default=None,
                   help=f"cross-view: training views (default {DEFAULT_TRAIN_VIEWS}; the "
                        "other views test)")
    p.add_argument("--train-on", action="append", metavar="TRAIN_DIR", default=None,
                   help="cross-dataset: train on this dataset (repeatable) and test on DATASET, "
                        "over the actions they share after the label map "
                        "(edge_app/datasets/label_map.py); joints default to canonical15")
    p.add_argument("--classes", action="append", metavar="SET",
                   help="AS1|AS2|AS3|ALL|label,label,... (repeatable; default ALL)")
    p.add_argument("--variant", nargs="+", default=None, metavar="NAME",
                   help=f"variants to compare (default nf+td+co, while 'edge-app train' makes "
                        f"{AUTO} in canonical15 by default: a note says so); known: {AUTO} "
                        "(chosen in each fold's training subjects by leave-one-subject-out: "
                        "the top-k ensemble of the inner ranking, k chosen there too), "
                        f"{', '.join(VARIANTS)}, with /modifiers (e.g. co/body/mirror)")
    p.add_argument("--object-cue", default="none", metavar="none|oracle|noisy:P",
                   help="test-time object cue: none, the annotated object, or the annotation "
                        "replaced by a wrong object or none with probability P")
    p.add_argument("--json", metavar="OUT", help="write results as JSON")
    p.add_argument("--plots", metavar="DIR", help="write confusion-matrix PNGs here")
    p.add_argument("--no-progress", action="store_true")
    add_common_model_options(p)
    add_engine_options(p)
    p.set_defaults(handler=run)


def _check_options(args: argparse.Namespace) -> str:
    """The protocol to run ("cross-dataset" with --train-on); refuses options that do not
    apply to it."""
    if args.train_on:
        if args.protocol is not None:
            raise UsageError(f"--protocol {args.protocol} does not apply with --train-on (the "
                             "--train-on datasets train, DATASET tests); drop one of them")
        for option in ("train_subjects", "train_episodes"):
            if getattr(args, option) is not None:
                raise UsageError(f"--{option.replace('_', '-')} does not apply with --train-on "
                                 "(every sample of the --train-on datasets trains)")
        test = Path(args.dataset).resolve()
        if any(Path(t).resolve() == test for t in args.train_on):
            raise UsageError(f"--train-on {args.dataset} is DATASET itself; train on other "
                             "datasets, or use --protocol cross-subject on one")
        protocol = "cross-dataset"
    else:
        protocol = args.protocol or "cross-subject"
    if args.train_views is not None and protocol != "cross-view":
        raise UsageError(f"--train-views {args.train_views} applies to --protocol cross-view "
                         f"only (this run: {protocol})")
    return protocol


def _load(args: argparse.Namespace, protocol: str
          ) -> tuple[list[Sample], str, list[dict[str, object]], SharedClasses | None,
                     list[tuple[list[int], list[int]]]]:
    """Samples (relabelled to shared actions for cross-dataset), their joint set, the identity
    of every dataset (the tested one first), and for cross-dataset what was shared and its
    train/test fold."""
    if protocol != "cross-dataset":
        samples, joint_set, identity = load_training_samples([args.dataset],
                                                             args.joints or "native")
        if protocol == "cross-view" and not any(s.view for s in samples):
            raise UsageError(f"{args.dataset} has no view column in sequences.csv: --protocol "
                             "cross-view needs a multi-view dataset (edge-app dataset import "
                             "--format nw-ucla); use --protocol cross-subject here")
        return samples, joint_set, identity, None, []
    joints = args.joints or "canonical15"
    test, joint_set, identity = load_training_samples([args.dataset], joints,
                                                      prefix_subjects=True)
    train = []
    for root in args.train_on:
        part, js, ident = load_training_samples([root], joints, prefix_subjects=True)
        if js != joint_set:
            raise UsageError(f"--train-on {root} is in joint set {js}, {args.dataset} in "
                             f"{joint_set}; pass --joints canonical15")
        train.append((str(ident[0]["name"]), part))
        identity += ident
    samples, folds, shared = cross_dataset(train, (str(identity[0]["name"]), test))
    return samples, joint_set, identity, shared, folds


def _plan(args: argparse.Namespace, samples: list[Sample], protocol: str,
          shared_folds: list[tuple[list[int], list[int]]] | None, variants: list[str]
          ) -> list[tuple[str, str, list[Sample], list[tuple[list[int], list[int]]]]]:
    """(classes name, variant, samples, folds) of every job, computed before any work so the
    progress total is known."""
    plan = []
    for classes in args.classes or ["ALL"]:
        name, subset = select_classes(samples, classes)
        if shared_folds is not None:  # cross-dataset: the tested dataset's samples test
            test_ids = {samples[i].id for i in shared_folds[0][1]}
            folds = [([i for i, s in enumerate(subset) if s.id not in test_ids],
                      [i for i, s in enumerate(subset) if s.id in test_ids])]
        else:
            folds = splits(subset, protocol, args.train_subjects, args.train_episodes,
                           args.train_views)
        plan += [(name, v, list(subset), folds) for v in variants]
    return plan


def run(args: argparse.Namespace) -> int:
    variants = args.variant or ["nf+td+co"]
    parse_object_cue(args.object_cue)
    for v in variants:
        if v != AUTO:
            variant_config(v)  # validate names before any work
    protocol = _check_options(args)
    samples, joint_set, identity, shared, shared_folds = _load(args, protocol)
    # auto's inner folds: the held-out condition of the protocol (an unseen camera for
    # cross-view: leave-one-view-out over the training views; else an unseen person)
    inner = "view" if protocol == "cross-view" else "subject"
    plan = _plan(args, samples, protocol, shared_folds if shared is not None else None,
                 variants)
    results: list[Result] = []
    caches: dict[str, dict[str, Any]] = {v: {} for v in variants}
    # one bar over every fold of every (classes, variant), its total known before the first;
    # each sequence described or classified refreshes it (a plain line every few seconds off
    # a terminal, also inside a long fold)
    with progress.bar(sum(len(f) for *_, f in plan), "evaluate", "fold",
                      enabled=not args.no_progress) as b, \
            Engine(engine_options(args), not args.no_progress) as engine:
        for name, variant, subset, folds in plan:
            seqs = 0

            def on_sequences(more: int, done: int, what: str = f"{name} {variant}") -> None:
                nonlocal seqs
                seqs += done
                b.set_postfix_str(f"{what}: {seqs} sequences", refresh=False)
                b.update(0)
            opts = {"n_components": args.n_components, "search": args.search,
                    "augment_views": args.augment_views}
            res = run_protocol(subset, folds,
                               None if variant == AUTO else
                               partial(make_classifier, variant, joint_set, **opts),
                               name, variant, on_fold=lambda: b.update(1),
                               cache=caches[variant], progress=on_sequences,
                               object_cue=args.object_cue,
                               choose=chooser(joint_set, hold_out=inner, **opts)
                               if variant == AUTO else None, engine=engine)
            results.append(res)
    if variants != [AUTO] or joint_set != "canonical15":
        print(f"note: this measures {', '.join(variants)} in joint set {joint_set}; the model "
              f"'edge-app train' makes by default is {AUTO} in canonical15: pass --variant "
              f"{AUTO} --joints canonical15 to measure that one", file=sys.stderr)
    _print_table(args, protocol, identity, shared, joint_set, results)
    _write_outputs(args, protocol, identity, shared, joint_set, inner, variants, results)
    return 0


def _print_table(args: argparse.Namespace, protocol: str, identity: list[dict[str, object]],
                 shared: SharedClasses | None, joint_set: str, results: list[Result]) -> None:
    if shared is not None:
        print(f"{identity[0]['name']}: trained on "
              f"{', '.join(str(i['name']) for i in identity[1:])}, joint set {joint_set}")
        print(f"shared classes ({len(shared.classes)}): " + "; ".join(
            f"{c} = " + " / ".join(f"{d} {','.join(sorted(k for k, v in m.items() if v == c))}"
                                   for d, m in shared.label_maps.items() if c in m.values())
            for c in shared.classes))
    else:
        views = (f", training views {args.train_views or DEFAULT_TRAIN_VIEWS}"
                 if protocol == "cross-view" else "")
        print(f"{identity[0]['name']}: protocol {protocol}{views}, joint set {joint_set}")
    print(f"{'classes':<10} {'variant':<22} {'accuracy':>8} {'train':>6} {'test':>6}")
    for r in results:
        print(f"{r.classes:<10} {r.variant:<22} {100 * r.accuracy:7.1f}% {r.n_train:>6} "
              f"{r.n_test:>6}")
        if r.variant == AUTO:
            counts = Counter(f["chosen_variant"] for f in r.folds)
            print(f"{'':<10} auto chose " + ", ".join(f"{v} ({n} fold{'s' * (n > 1)})"
                                                     for v, n in counts.most_common()))
            sizes = Counter(len(f.get("members", [None])) for f in r.folds)
            print(f"{'':<10} ensemble of k: " + ", ".join(
                f"k={k} ({n} fold{'s' * (n > 1)})" for k, n in sorted(sizes.items())))


def _write_outputs(args: argparse.Namespace, protocol: str, identity: list[dict[str, object]],
                   shared: SharedClasses | None, joint_set: str, inner: str,
                   variants: list[str], results: list[Result]) -> None:
    """--json and --plots."""
    options = {"joint_set": joint_set, "object_cue": args.object_cue,
               "train_subjects": args.train_subjects,
               "train_episodes": args.train_episodes,
               "train_views": (args.train_views or DEFAULT_TRAIN_VIEWS
                               if protocol == "cross-view" else None),
               "train_on": args.train_on, "search": args.search,
               "classifier": {**CLASSIFIER, "n_components": args.n_components,
                              "augment_views": args.augment_views},
               "variants": {v: {"candidates": list(GRID), "inner_folds": f"leave-one-{inner}-out"}
                            if v == AUTO else
                            variant_config(v).to_json() for v in variants}}
    if args.json:
        doc: dict[str, Any] = {"dataset": str(identity[0]["name"]), "protocol": protocol,
                               "options": options, "results": [r.to_json() for r in results]}
        if shared is not None:
            doc.update(shared.to_json())
            doc["train_datasets"] = identity[1:]
        Path(args.json).write_text(json.dumps(doc, indent=1) + "\n")
    if args.plots:
        from edge_app.recognition.plots import confusion_png

        for r in results:
            safe = f"{r.classes}_{r.variant}".replace("/", "-").replace(",", "-")
            names = _label_names(args.dataset)
            confusion_png(Path(args.plots) / f"confusion_{protocol}_{safe}.png",
                          r.confusion, [names.get(c, c) for c in r.labels],
                          f"{identity[0]['name']} {r.classes} {r.variant} ({protocol}): "
                          f"{100 * r.accuracy:.1f}%")


def _label_names(root: str) -> dict[str, str]:
    """Action names for a dataset's labels in plots: ``label_names`` of its dataset.json (the
    MSR Action3D importer writes "a02 horizontal arm wave"-style names), else the labels."""
    from drivers.skeleton_dataset import load
    from edge_app.datasets.msr_action3d import ACTION_NAMES

    ds = load(root)
    names = ds.meta.get("label_names")
    if not isinstance(names, dict) and ds.name.lower().startswith("msr"):
        names = ACTION_NAMES  # imported before the importer wrote them
    if not isinstance(names, dict):
        return {}
    return {str(k): f"{k} {v}" for k, v in names.items()}
