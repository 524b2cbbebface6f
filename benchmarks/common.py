"""Helpers shared by the benchmark scripts: machine description, timing, Markdown tables, and
the measure → JSON → RESULTS.md path every benchmark follows.

A benchmark measures into a JSON-able dict with a ``meta`` entry (:func:`run_meta`: command,
machine, date, commit, load average), saves it as ``benchmarks/NAME.json`` (:func:`save_results`)
and renders its RESULTS.md section from that dict alone (:func:`render_section`), so
``--render`` re-renders the section from the committed JSON without measuring. The rendered part
holds the figures; what they mean (conclusions, decisions) is written by hand below the
section's :data:`KEEP` line, which :func:`write_section` carries over.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
# EDGE_APP_SHARED_DATASETS: another place for them (a worktree whose parent has no shared/)
SHARED = Path(os.environ.get("EDGE_APP_SHARED_DATASETS", "") or ROOT.parent / "shared" / "datasets")


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = ""
    try:
        kb = int(Path("/proc/meminfo").read_text().split()[1])
        mem = f", {kb / 2**20:.0f} GiB RAM"
    except (OSError, ValueError, IndexError):
        pass
    return (f"{os.cpu_count()} cores ({cpu}){mem}, Python {platform.python_version()}, "
            f"{platform.system()} {platform.release()}")


def load_average() -> list[float]:
    """The 1/5/15-minute load average, rounded (what a run on this shared machine reports)."""
    return [round(x, 2) for x in os.getloadavg()]


def run_meta(command: str, load_start: list[float] | None = None) -> dict[str, Any]:
    """What a benchmark's JSON records about its run: the command, the machine, the date, the
    commit, and the load average at the start (``load_start``, taken before measuring) and now
    (the end)."""
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                             capture_output=True, text=True, check=False).stdout.strip()
    except OSError:
        rev = "?"
    return {"command": command, "machine": machine(),
            "date": dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
            "commit": rev or "?", "load": {"start": load_start, "end": load_average()}}


def stamp_md(meta: dict[str, Any]) -> str:
    """The stamp lines at the head of a section, from a run's :func:`run_meta`."""
    return (f"- command: `{meta['command']}`\n- machine: {meta['machine']}\n"
            f"- date: {meta['date']}\n"
            f"- commit: {meta['commit']} (results are from the working tree at that commit)\n")


def stamp(command: str) -> str:
    """The stamp of a run made now (for the scripts that do not keep a JSON yet)."""
    return stamp_md(run_meta(command))


def fmt_load(load: list[float] | None) -> str:
    return ", ".join(f"{x:.1f}" for x in load) if load else "not recorded"


def median_time(fn: Callable[[], object], repeat: int = 50, warmup: int = 3) -> float:
    """Median wall time of ``fn`` in seconds."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def table(header: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


RESULTS = ROOT / "benchmarks" / "RESULTS.md"


KEEP = "<!-- KEEP: written by hand, carried over when the section is rewritten -->"


def write_section(name: str, markdown: str, path: Path = RESULTS, archive: str = "") -> None:
    """Replace (or append) the section ``name`` of RESULTS.md, delimited by HTML comments, so
    every benchmark script owns its part of one results file. Text of the old section from a
    :data:`KEEP` line on (conclusions, run notes, earlier runs kept beside the new one) is
    carried over; ``archive`` (e.g. the figures of the run this one replaces) is put at the
    head of that hand-written tail."""
    begin, end = f"<!-- BEGIN {name} -->", f"<!-- END {name} -->"
    text = path.read_text() if path.is_file() else "# Benchmark results\n\n"
    present = begin in text and end in text
    head, old, tail = "", "", ""
    if present:
        head, rest = text.split(begin, 1)
        old, tail = rest.split(end, 1)
    kept = old.split(KEEP, 1)[1].strip() if KEEP in old else None
    if archive:
        kept = archive.strip() + ("\n\n" + kept if kept else "")
    block = f"{begin}\n{markdown.rstrip()}\n"
    if kept is not None:
        block += f"\n{KEEP}\n" + (f"\n{kept}\n" if kept else "")
    block += f"{end}\n"
    path.write_text(head + block + tail.lstrip("\n") if present
                    else text.rstrip() + "\n\n" + block)

def split_section(name: str, text: str) -> tuple[str, str]:
    """The rendered part of section ``name`` of a RESULTS.md text and its hand-written tail (from
    the :data:`KEEP` line on; "" where it has none). Raises KeyError if there is no such
    section."""
    begin, end = f"<!-- BEGIN {name} -->\n", f"<!-- END {name} -->"
    if begin not in text or end not in text:
        raise KeyError(f"no section {name!r} in RESULTS.md (delimited by {begin.strip()})")
    body = text.split(begin, 1)[1].split(end, 1)[0]
    rendered, keep, tail = body.partition(KEEP)
    return rendered.strip() + "\n", (keep + tail).strip()


def parse_tables(markdown: str) -> list[list[list[str]]]:
    """Every Markdown table of ``markdown`` as rows of cells (the header row first, the
    ``|---|`` line left out): what :func:`table` wrote, read back."""
    tables: list[list[list[str]]] = []
    current: list[list[str]] = []
    for line in [*markdown.splitlines(), ""]:
        if line.startswith("|") and line.endswith("|"):
            if not set(line) <= set("|-"):
                current.append([c.strip() for c in line[1:-1].split(" | ")])
        elif current:
            tables.append(current)
            current = []
    return tables


BENCH = ROOT / "benchmarks"


def save_results(name: str, res: dict[str, Any], out_dir: Path = BENCH) -> Path:
    """Write a benchmark's measurements to ``out_dir/NAME.json`` (the file ``--render`` reads)."""
    if "meta" not in res:
        raise ValueError(f"{name}: results without a 'meta' entry (see run_meta)")
    path = out_dir / f"{name}.json"
    path.write_text(json.dumps(res, indent=1, default=str) + "\n")
    return path


def load_results(name: str, out_dir: Path = BENCH) -> dict[str, Any]:
    path = out_dir / f"{name}.json"
    if not path.is_file():
        raise SystemExit(f"{path}: no measurements to render; run the benchmark without "
                         "--render first")
    out: dict[str, Any] = json.loads(path.read_text())
    if "meta" not in out:
        raise SystemExit(f"{path}: no 'meta' entry, so the run that wrote it did not finish; "
                         "run the benchmark again (home.py: with --resume)")
    return out


def render_section(name: str, render: Callable[[dict[str, Any]], str],
                   res: dict[str, Any] | None = None, out_dir: Path = BENCH,
                   write: bool = True) -> str:
    """Render section ``name`` from ``res`` (default: the committed ``out_dir/NAME.json``) and
    write it into ``out_dir/RESULTS.md`` (keeping its hand-written tail); returns the text."""
    text = render(load_results(name, out_dir) if res is None else res)
    if write:
        write_section(name, text, out_dir / "RESULTS.md")
    return text


KEPT_HEADING = "#### Kept from the run before this one (as it was committed)"


def previous_run(name: str, path: Path, starts: tuple[str, ...]) -> str:
    """The stamp and the tables (those whose header row starts with one of ``starts``) of
    section ``name`` as it stands, under :data:`KEPT_HEADING`: what a new run replaces, for
    :func:`write_section`'s ``archive``, so a re-run loses no figure ("" if there is none)."""
    try:
        current, _ = split_section(name, path.read_text() if path.is_file() else "")
    except KeyError:
        return ""
    stamp_lines = [ln for ln in current.splitlines() if ln.startswith(("- command", "- date",
                                                                         "- commit", "- load"))]
    tables = [b.strip() for b in current.split("\n\n") if b.startswith(starts)]
    if not tables:
        return ""
    return "\n\n".join([KEPT_HEADING, "\n".join(stamp_lines), *tables])


def add_output_options(ap: argparse.ArgumentParser, name: str, folder_holds: str = "") -> None:
    """Every benchmark's ``--render`` (re-render the section from OUT/NAME.json, measure
    nothing) and ``--out`` (the folder of NAME.json and RESULTS.md, default benchmarks/)."""
    ap.add_argument("--render", action="store_true",
                    help=f"re-render the section from OUT/{name}.json; measures nothing")
    ap.add_argument("--out", type=Path, default=BENCH,
                    help=f"folder of {name}.json, RESULTS.md{folder_holds} (default benchmarks/)")
