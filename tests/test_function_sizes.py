"""No function longer than a screen: at most 60 lines in edge_app/, 100 in benchmarks/ and tools/
(issue 24), counted with ``ast`` from a function's ``def`` line to its last line (decorators and
nested functions included in the function that holds them)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# Files not counted yet (other work of issue 24 removes their long functions); none left.
NOT_YET: set[str] = set()


def long_functions(folder: str, limit: int, root: Path = ROOT) -> list[str]:
    """``path:line name (N lines)`` of every function of ``root/folder`` over ``limit`` lines."""
    out = []
    for path in sorted((root / folder).rglob("*.py")):
        rel = path.relative_to(root).as_posix()
        if rel in NOT_YET or "/convert/" in rel:  # tools/convert runs in its own environment
            continue
        for node in ast.walk(ast.parse(path.read_text(), filename=rel)):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                assert node.end_lineno is not None
                n = node.end_lineno - node.lineno + 1
                if n > limit:
                    out.append(f"{rel}:{node.lineno} {node.name} ({n} lines)")
    return out


def test_the_counter_counts_def_to_last_line(tmp_path: Path) -> None:
    """A hand-made module: a 3-line and a 5-line function (with a nested one) under limit 4."""
    (tmp_path / "m").mkdir()
    (tmp_path / "m" / "a.py").write_text(
        "def short():\n    x = 1\n    return x\n\n\n"
        "def long():\n    def inner():\n        return 1\n    y = inner()\n    return y\n")
    assert long_functions("m", 4, tmp_path) == ["m/a.py:6 long (5 lines)"]
    assert long_functions("m", 5, tmp_path) == []
    assert long_functions("m", 2, tmp_path) == ["m/a.py:1 short (3 lines)",
                                                "m/a.py:6 long (5 lines)"]


@pytest.mark.parametrize("folder", ["benchmarks", "tools"])
def test_no_function_over_100_lines_in_benchmarks_and_tools(folder: str) -> None:
    assert long_functions(folder, 100) == []


def test_no_function_over_60_lines_in_edge_app() -> None:
    assert long_functions("edge_app", 60) == []
