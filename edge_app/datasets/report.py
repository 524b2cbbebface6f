"""What an importer did: counts written and every row it dropped or fixed."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class ImportReport:
    """Counts of one import and a line per defect dropped or fixed and per choice made."""

    source: str
    dest: Path
    sequences: int = 0
    frames: int = 0
    segments: int = 0
    lines: list[str] = field(default_factory=list)

    def note(self, line: str) -> None:
        """Record one dropped/fixed/used line."""
        self.lines.append(line)

    def format(self) -> str:
        """Multi-line summary for the terminal."""
        head = (f"{self.source}: wrote {self.sequences} sequences ({self.frames} frames"
                + (f", {self.segments} labelled segments" if self.segments else "")
                + f") to {self.dest}")
        lines = self.lines or ["nothing dropped or fixed"]
        return "\n".join([head, *(f"  - {line}" for line in lines)])
