"""Summary of a skeleton-dataset/1 folder: counts per label and subject, lengths, joint set."""

from __future__ import annotations

from collections import Counter
from typing import Any

import numpy as np

from drivers.skeleton_dataset import SkeletonDataset


def summarize(ds: SkeletonDataset) -> dict[str, Any]:
    """JSON-ready summary (lengths in frames); every sequence is read and validated."""
    lengths = [int(ds.joints(s.id).shape[0]) for s in ds.sequences]
    seg_lengths = [g.end - g.start + 1 for g in ds.segments]
    labelled = Counter(s.label for s in ds.sequences if s.label)
    labelled.update(g.label for g in ds.segments)
    return {
        "root": str(ds.root),
        "name": ds.name,
        "joint_set": ds.joint_set_label,
        "joints": len(ds.joint_names),
        "joints_reordered": bool(ds.named is not None and ds.named.reordered),
        "fps": ds.fps,
        "sequences": len(ds.sequences),
        "continuous_sequences": sum(1 for s in ds.sequences if not s.label),
        "segments": len(ds.segments),
        "labelled_actions": sum(labelled.values()),
        "per_label": dict(sorted(labelled.items())),
        "per_subject": dict(sorted(Counter(s.subject for s in ds.sequences).items(),
                                   key=lambda kv: _natural(kv[0]))),
        "per_view": (dict(sorted(Counter(s.view for s in ds.sequences).items(),
                                 key=lambda kv: _natural(kv[0])))
                     if any(s.view for s in ds.sequences) else None),
        "total_frames": int(sum(lengths)),
        "length": _stats(lengths),
        "segment_length": _stats(seg_lengths) if seg_lengths else None,
        "infinite_values": sum(ds.infinite.values()),
        "sequences_with_infinite_values": sorted(ds.infinite),
    }


def format_summary(info: dict[str, Any]) -> str:
    """Human-readable text of ``summarize``'s result."""
    length = info["length"]
    joint_set = info["joint_set"]
    if not joint_set.startswith("custom"):
        joint_set += f" ({info['joints']} joints)"
    if info.get("joints_reordered"):
        joint_set += ", read by name (dataset.json lists them in another order)"
    lines = [
        f"{info['name']}  ({info['root']})",
        f"  joint set {joint_set}, {info['fps']:g} fps",
        f"  {info['sequences']} sequences ({info['continuous_sequences']} continuous), "
        f"{info['segments']} segments, {info['labelled_actions']} labelled actions",
        f"  {info['total_frames']} frames; sequence length min {length['min']}, "
        f"mean {length['mean']:.1f}, max {length['max']}",
    ]
    if info["segment_length"]:
        sl = info["segment_length"]
        lines.append(f"  segment length min {sl['min']}, mean {sl['mean']:.1f}, max {sl['max']}")
    if info.get("infinite_values"):
        seqs = info["sequences_with_infinite_values"]
        lines.append(f"  warning: {info['infinite_values']} joint coordinates in {len(seqs)} "
                     f"sequences are ±inf, read as missing (NaN): {', '.join(seqs[:5])}"
                     f"{', ...' if len(seqs) > 5 else ''}")
    lines.append("  per label:   " + ", ".join(f"{k} {v}" for k, v in info["per_label"].items()))
    lines.append("  per subject: " + ", ".join(f"{k or '(none)'} {v}"
                                              for k, v in info["per_subject"].items()))
    if info.get("per_view"):
        lines.append("  per view:    " + ", ".join(f"{k or '(none)'} {v}"
                                                  for k, v in info["per_view"].items()))
    return "\n".join(lines)


def _stats(values: list[int]) -> dict[str, float]:
    if not values:
        return {"min": 0, "mean": 0.0, "max": 0}
    return {"min": min(values), "mean": float(np.mean(values)), "max": max(values)}


def _natural(key: str) -> tuple[int, str]:
    """Sort '2' before '10'; non-numeric subjects after the numbers."""
    return (int(key), "") if key.isdigit() else (1 << 30, key)
