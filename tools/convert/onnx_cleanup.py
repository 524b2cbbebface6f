"""Exact graph clean-ups of a tf2onnx result, run by the tool environment's Python
(``.venv-convert``, which has ``onnx``):

- ``Pad(constant -inf) -> MaxPool`` (how TF's SAME max-pool comes out of tf2onnx) becomes the
  MaxPool's own ``pads``: the same numbers (MaxPool pads with -inf), one op and one copy of the
  feature map fewer; ONNX Runtime's optimiser folds zero Pads into Conv but not this one.
- ``--open-input``: the image input's height and width become named (free) dimensions, for a
  graph whose computation does not depend on them (NanoDet's: convolutions, pools, Resize by
  scale factors, Reshapes to shapes computed from the tensors); the recorded intermediate
  shapes, which were worked out for one size, are dropped. The caller checks the outputs.

    python onnx_cleanup.py IN.onnx OUT.onnx [--open-input]     (prints the counts as JSON)
"""

from __future__ import annotations

import json
import sys
from typing import Any


def fold_pad_into_maxpool(model: Any) -> int:
    """Fold ``Pad(constant -inf, spatial only) -> MaxPool`` into the MaxPool's pads; returns the
    count folded. Exact: MaxPool pads with -inf itself."""
    import numpy as np
    from onnx import helper, numpy_helper

    g = model.graph
    init = {i.name: numpy_helper.to_array(i) for i in g.initializer}
    users: dict[str, list[Any]] = {}
    for n in g.node:
        for i in n.input:
            users.setdefault(i, []).append(n)
    folded = []
    for n in g.node:
        if n.op_type != "Pad" or len(n.input) < 3:
            continue
        mode = next((a.s for a in n.attribute if a.name == "mode"), b"constant")
        pads, value = init.get(n.input[1]), init.get(n.input[2])
        after = users.get(n.output[0], [])
        if (mode != b"constant" or pads is None or value is None or pads.size != 8
                or not bool(np.isneginf(value).all()) or len(after) != 1
                or after[0].op_type != "MaxPool" or any(int(pads[k]) for k in (0, 1, 4, 5))):
            continue
        pool = after[0]
        attrs = {a.name: a for a in pool.attribute}
        auto = attrs.get("auto_pad")
        if "pads" in attrs or (auto is not None and auto.s not in (b"", b"NOTSET")):
            continue
        pool.attribute.append(helper.make_attribute(
            "pads", [int(pads[2]), int(pads[3]), int(pads[6]), int(pads[7])]))
        pool.input[0] = n.input[0]
        folded.append(n)
    for n in folded:
        g.node.remove(n)
    used = {i for n in g.node for i in n.input} | {o.name for o in g.output}
    for t in [t for t in g.initializer if t.name not in used]:
        g.initializer.remove(t)  # the -inf pad values and pads, now unused
    return len(folded)


def open_input_size(model: Any) -> int:
    """Make the spatial dimensions (NCHW: 2 and 3) of every graph input named ``height`` and
    ``width`` instead of fixed; returns how many inputs changed."""
    g = model.graph
    weights = {t.name for t in g.initializer}
    changed = 0
    for inp in g.input:
        if inp.name in weights:
            continue
        dims = inp.type.tensor_type.shape.dim
        if len(dims) != 4:
            continue
        for d, name in ((dims[2], "height"), (dims[3], "width")):
            d.ClearField("dim_value")
            d.dim_param = name
        changed += 1
    if changed:
        del g.value_info[:]  # shapes inferred for the old fixed size
    return changed


def main() -> int:
    import onnx

    src, dst = sys.argv[1:3]
    model = onnx.load(src)
    counts = {"pad_maxpool_folded": fold_pad_into_maxpool(model)}
    if "--open-input" in sys.argv[3:]:
        counts["inputs_opened"] = open_input_size(model)
    onnx.checker.check_model(model)
    onnx.save(model, dst)
    print(json.dumps(counts))
    return 0


if __name__ == "__main__":
    sys.exit(main())
