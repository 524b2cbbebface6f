"""Fill in the attributes that old TF.js graph models lack and TensorFlow's importer now requires.

tf2onnx rebuilds each TF.js node as a TensorFlow NodeDef for shape inference; TensorFlow 2.x
rejects ``_FusedConv2D``, ``FusedDepthwiseConv2dNative`` and ``_FusedMatMul`` nodes without
``TArgs`` (the dtypes of the fused extra inputs: ``num_args`` copies of ``T``) and ``TopKV2``
nodes without ``index_type`` (int32, TensorFlow's default). Stdlib only: runs in any Python.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

FUSED_OPS = ("_FusedConv2D", "FusedDepthwiseConv2dNative", "_FusedMatMul")


def patch_nodes(nodes: list[dict[str, Any]]) -> dict[str, int]:
    """Add the missing attributes in place; returns how many nodes of each op were patched."""
    patched: dict[str, int] = {}
    for node in nodes:
        op = node.get("op", "")
        attr = node.setdefault("attr", {})
        if op in FUSED_OPS and "TArgs" not in attr:
            dtype = attr.get("T", {}).get("type", "DT_FLOAT")
            n_args = int(attr.get("num_args", {}).get("i", "0"))
            attr["TArgs"] = {"list": {"type": [dtype] * n_args}}
        elif op == "TopKV2" and "index_type" not in attr:
            attr["index_type"] = {"type": "DT_INT32"}
        else:
            continue
        patched[op] = patched.get(op, 0) + 1
    return patched


def patch_model_json(src: Path, dst: Path) -> dict[str, int]:
    """Write a patched copy of a TF.js ``model.json``; its weight shards must sit beside ``dst``."""
    model = json.loads(src.read_text())
    topology = model["modelTopology"]
    patched = patch_nodes(topology.get("node", []))
    for fn in topology.get("library", {}).get("function", []):
        for op, n in patch_nodes(fn.get("nodeDef", [])).items():
            patched[op] = patched.get(op, 0) + n
    dst.write_text(json.dumps(model))
    return patched
