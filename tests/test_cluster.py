"""The engine (edge_app.parallel) on real dask clusters: ``--jobs 2`` (a LocalCluster) and
``--cluster ADDRESS`` (a ``dask scheduler`` and ``dask worker`` processes started here on
loopback) give what the serial run gives, on a small part of Florence3D (4 subjects, 4
actions); without dask the options fail in one line naming the extra to install."""

from __future__ import annotations

import csv
import json
import os
import shutil
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import Imported

from edge_app import modelfile
from edge_app.parallel import SERIAL, Engine, EngineOptions
from edge_app.recognition.data import load_training_samples
from edge_app.recognition.errors import RecognitionError

pytest.importorskip("distributed", reason="dask.distributed not installed "
                                          "(pip install 'edge-app[cluster]')")

Cli = Callable[[Sequence[str]], int]
REPO = Path(__file__).resolve().parents[1]
SUBJECTS = {"1", "2", "3", "4"}
ACTIONS = {"wave", "bow", "clap", "drink"}


def _subset(src: Path, dest: Path, subjects: set[str], labels: set[str]) -> Path:
    """A skeleton-dataset/1 folder of ``src``'s sequences of these subjects and labels (the
    joint files linked, not copied)."""
    (dest / "joints").mkdir(parents=True)
    shutil.copy(src / "dataset.json", dest / "dataset.json")
    with (src / "sequences.csv").open() as f:
        rows = list(csv.DictReader(f))
    kept = [r for r in rows if r["subject"] in subjects and r["label"] in labels]
    ids = {r["id"] for r in kept}
    for name, keep in (("sequences.csv", kept), ("objects.csv", None)):
        if not (src / name).exists():
            continue
        with (src / name).open() as f:
            table = list(csv.DictReader(f))
        with (dest / name).open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(table[0]))
            w.writeheader()
            w.writerows(keep if keep is not None else [r for r in table if r["id"] in ids])
    for i in ids:
        (dest / "joints" / f"{i}.npy").symlink_to(src / "joints" / f"{i}.npy")
    return dest


@pytest.fixture(scope="module")
def small(florence: Imported, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Florence3D's subjects 1-4, actions wave, bow, clap, drink (41 sequences)."""
    _, ds = florence
    return _subset(Path(ds.root), tmp_path_factory.mktemp("flo4") / "flo4", SUBJECTS, ACTIONS)


def _no_seconds(doc: Any) -> Any:
    """The document without its wall-clock fields (``seconds``: a selection's duration)."""
    if isinstance(doc, dict):
        return {k: _no_seconds(v) for k, v in doc.items() if k != "seconds"}
    if isinstance(doc, list):
        return [_no_seconds(v) for v in doc]
    return doc


PROTOCOLS = ("loso", "cross-subject")  # several folds (one task each), one fold (auto's cells)


def _evaluate(cli: Cli, root: Path, protocol: str, out: Path, *engine: str) -> dict[str, Any]:
    args = ["evaluate", str(root), "--protocol", protocol, "--variant", "auto", "co/mirror",
            "--json", str(out), "--no-progress", *engine]
    if protocol == "cross-subject":
        args += ["--train-subjects", "1,2,3"]
    assert cli(args) == 0
    doc: dict[str, Any] = _no_seconds(json.loads(out.read_text()))
    return doc


@pytest.fixture(scope="module")
def serial(small: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, Any]]:
    """The serial run's JSON of each protocol (auto and co/mirror)."""
    from edge_app.cli import main as cli

    out = tmp_path_factory.mktemp("serial")
    return {p: _evaluate(cli, small, p, out / f"{p}.json") for p in PROTOCOLS}


def _check_equal(got: dict[str, Any], want: dict[str, Any]) -> None:
    assert [r["accuracy"] for r in got["results"]] == [r["accuracy"] for r in want["results"]]
    assert [r["confusion"] for r in got["results"]] == [r["confusion"] for r in want["results"]]
    assert got["results"][0]["chosen_variant"] == want["results"][0]["chosen_variant"]
    assert got == want  # every figure, every fold's inner scores


@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_evaluate_with_jobs_2_equals_the_serial_run(
        cli: Cli, small: Path, serial: dict[str, dict[str, Any]], protocol: str,
        tmp_path: Path) -> None:
    got = _evaluate(cli, small, protocol, tmp_path / "jobs.json", "--jobs", "2")
    want = serial[protocol]
    assert want["results"][0]["variant"] == "auto" and want["results"][1]["n_test"] > 0
    _check_equal(got, want)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _stop(proc: subprocess.Popen[bytes]) -> None:
    """Stop a process started here and its children (its own session), by its id."""
    if proc.poll() is None:
        os.killpg(proc.pid, 15)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, 9)
            proc.wait()


@pytest.fixture(scope="module")
def scheduler() -> Iterator[str]:
    """A ``dask scheduler`` and two ``dask worker`` processes (1 thread each) on loopback,
    with this repository on their path; killed at the end. Yields the scheduler's address."""
    from distributed import Client

    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(REPO), str(REPO / "tools"), os.environ.get("PYTHONPATH", "")])}
    common: dict[str, Any] = {"cwd": REPO, "env": env, "start_new_session": True,
                              "stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler",
                               "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard"], **common)]
    try:
        procs += [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker",
                                    address, "--nthreads", "1", "--no-dashboard",
                                    "--name", f"w{i}"], **common) for i in range(2)]
        t0 = time.monotonic()
        with Client(address, timeout="60s", set_as_default=False) as client:
            client.wait_for_workers(2, timeout=60)
        print(f"dask scheduler at {address}, 2 workers up in {time.monotonic() - t0:.1f} s")
        yield address
    finally:
        for p in reversed(procs):
            _stop(p)


def test_evaluate_on_a_running_cluster_equals_the_serial_run(
        cli: Cli, small: Path, serial: dict[str, dict[str, Any]], scheduler: str,
        tmp_path: Path) -> None:
    for protocol in PROTOCOLS:
        got = _evaluate(cli, small, protocol, tmp_path / f"{protocol}.json", "--cluster",
                        scheduler)
        _check_equal(got, serial[protocol])


def test_train_with_jobs_2_predicts_as_the_serial_model(
        cli: Cli, small: Path, florence: Imported, tmp_path: Path) -> None:
    """``train --variant auto`` (auto's candidate × inner-fold cells on the cluster) writes a
    model whose choice and predictions on unseen people (subjects 5-10) are the serial one's."""
    models = {}
    for name, engine in (("serial", []), ("jobs", ["--jobs", "2"])):
        path = tmp_path / f"{name}.npz"
        assert cli(["train", str(small), "--out", str(path), "--no-progress", *engine]) == 0
        models[name] = modelfile.load(path)
    serial_, jobs = models["serial"], models["jobs"]
    pick = _no_seconds(serial_.provenance.training["selection"])
    assert _no_seconds(jobs.provenance.training["selection"]) == pick
    samples, _, _ = load_training_samples([str(florence[1].root)], "canonical15")
    unseen = [s for s in samples if s.subject not in SUBJECTS and s.label in ACTIONS]
    assert len(unseen) > 40
    want = serial_.recogniser.predict([s.joints for s in unseen])
    got = jobs.recogniser.predict([s.joints for s in unseen])
    assert list(got) == list(want)
    assert np.mean([p == s.label for p, s in zip(want, unseen, strict=True)]) > 0.5


def _fold_square(shared: int, item: int) -> int:
    if item < 0:
        raise RecognitionError(f"item {item}: negative")
    return shared * item * item


def test_the_engine_keeps_order_scatters_and_reraises_the_task_error() -> None:
    items = [5, 3, 9, 1, 7, 2]
    want = [10 * i * i for i in items]
    assert SERIAL.map(_fold_square, items, 10) == want  # serial: no dask involved
    with Engine(EngineOptions(jobs=2), show=False) as engine:
        assert engine.distributed
        assert engine.map(_fold_square, items, 10, label="square") == want
        with pytest.raises(RecognitionError, match="item -4: negative"):
            engine.map(_fold_square, [1, -4, 2], 10)
        assert engine.map(_fold_square, [4], 1) == [16]  # still usable after a failure


def test_without_dask_the_options_fail_in_one_line_naming_the_extra(small: Path) -> None:
    code = ("import sys; sys.modules['distributed'] = None; from edge_app.cli import main; "
            f"sys.exit(main(['evaluate', {str(small)!r}, '--jobs', '2']))")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), str(REPO / "tools")])}
    run = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 2
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1, run.stderr
    assert "argument --jobs" in lines[0] and "pip install 'edge-app[cluster]'" in lines[0]

