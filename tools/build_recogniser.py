"""Build the shipped everyday-action model: one call of the product's own build path,
``edge-app train --recipe models/recipes/recogniser_everyday.yaml`` (see that recipe; extra
arguments are passed on, e.g. ``--no-progress``)."""

import sys
from pathlib import Path

from edge_app.cli import main

ROOT = Path(__file__).resolve().parents[1]

if __name__ == "__main__":
    sys.exit(main(["train", "--recipe", str(ROOT / "models/recipes/recogniser_everyday.yaml"),
                   "--out", str(ROOT / "models/recogniser_everyday.npz"), *sys.argv[1:]]))
