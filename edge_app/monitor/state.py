"""Rule state on disk, written atomically (temp file, fsync, rename)."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

from edge_app.errors import EdgeAppError
from edge_app.files import make_folder

STATE_VERSION = "edge-app.monitor-state/1"


class StateError(EdgeAppError, OSError):
    """The state file cannot be read or written."""


class StateFile:
    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)

    def load(self) -> dict[str, Any]:
        """The saved rule states ({}: no file); a corrupt file is an error naming it."""
        try:
            text = self.path.read_text()
        except FileNotFoundError:
            return {}
        except OSError as exc:
            raise StateError(f"monitor state {self.path} cannot be read "
                             f"({exc.strerror or exc}); check monitor.state_file") from None
        try:
            obj = json.loads(text)
        except json.JSONDecodeError as exc:
            raise StateError(f"monitor state {self.path} is corrupt ({exc}); delete it to start "
                             "with fresh rule state") from None
        if not isinstance(obj, dict) or obj.get("version") != STATE_VERSION:
            raise StateError(f"monitor state {self.path} is not {STATE_VERSION}; delete it to "
                             "start with fresh rule state")
        rules = obj.get("rules", {})
        return rules if isinstance(rules, dict) else {}

    def save(self, rules: dict[str, Any]) -> None:
        data = json.dumps({"version": STATE_VERSION, "rules": rules}, indent=1, sort_keys=True)
        try:
            make_folder(self.path.parent, f"monitor state {self.path.name}")
            fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", dir=self.path.parent)
            try:
                with os.fdopen(fd, "w") as f:
                    f.write(data)
                    f.flush()
                    os.fsync(f.fileno())
                os.replace(tmp, self.path)
            except BaseException:
                Path(tmp).unlink(missing_ok=True)
                raise
        except OSError as exc:
            raise StateError(f"monitor state {self.path} cannot be written "
                             f"({exc.strerror or exc}); check monitor.state_file") from None
