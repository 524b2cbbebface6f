"""benchmarks/common.write_section: a benchmark script rewrites its own RESULTS.md section and
carries over the hand-written text below its KEEP line; other sections are untouched."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.common import KEEP, write_section


def test_a_rewritten_section_keeps_its_hand_written_tail(tmp_path: Path) -> None:
    p = tmp_path / "RESULTS.md"
    p.write_text("# Benchmark results\n\n<!-- BEGIN a -->\nold table\n\n" + KEEP +
                 "\n\nrun notes\n<!-- END a -->\n<!-- BEGIN b -->\nb text\n<!-- END b -->\n")
    write_section("a", "new table\n", p)
    assert p.read_text() == ("# Benchmark results\n\n<!-- BEGIN a -->\nnew table\n\n" + KEEP +
                             "\n\nrun notes\n<!-- END a -->\n<!-- BEGIN b -->\nb text\n"
                             "<!-- END b -->\n")
    write_section("b", "b again", p)  # no KEEP line: replaced whole
    assert p.read_text().endswith("<!-- BEGIN b -->\nb again\n<!-- END b -->\n")
    write_section("c", "c first", p)  # a new section is appended
    assert p.read_text().endswith("\n\n<!-- BEGIN c -->\nc first\n<!-- END c -->\n")
