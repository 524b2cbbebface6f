"""Shipped ONNX models: checksum verified, CPU sessions for a shared 2-core machine."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import models
from edge_app.errors import EdgeAppError


def open_session(name: str, threads: int, error: type[EdgeAppError]
                 ) -> tuple[Any, dict[str, Any], Path]:
    """(session, manifest entry, path) of model ``name``; a bad file raises ``error``."""
    try:
        path = models.path(name)
        info = models.entry(name)
    except models.ArtifactError as exc:
        raise error(str(exc)) from None
    try:
        session = make_session(path, threads)
    except Exception as exc:  # ORT raises its own untyped errors for a bad graph
        raise error(f"{path}: ONNX Runtime cannot load it ({exc}); rebuild it with "
                    f"{info.get('built_by', 'its build script')}") from None
    return session, info, path


def make_session(path: Path, threads: int) -> Any:
    """A CPU session of ``path`` (no checksum: ``open_session`` is for shipped models)."""
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    so.log_severity_level = 3
    # Idle ORT threads spin by default; on two cores shared with the processing loop (and the
    # other model) spinning only steals CPU: measured 50 vs 65 CPU-ms per NanoDet run.
    so.add_session_config_entry("session.intra_op.allow_spinning", "0")
    return ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
