"""Static INT8 (QDQ) quantization of an ONNX model with ``onnxruntime.quantization``, run by the
tool environment's Python (``.venv-convert``: it has ``onnx``, the runtime does not).

Steps: (1) ``onnx_cleanup.fold_pad_into_maxpool`` (exact; a no-op on a model already cleaned by
its conversion) — left alone, the ``-inf`` pad gets an infinite quantization scale and breaks
the whole model; (2) ``quant_pre_process`` (ONNX Runtime's basic, hardware-independent optimisation
with constant folding, then shape inference); (3) ``quantize_static``: QDQ, weights int8
per-channel (symmetric), activations uint8 (ORT's U8S8, the VNNI path), ranges calibrated on
the given preprocessed real-image tensors.

    python quantize_onnx.py --model IN.onnx --calib CALIB.npy --out OUT.onnx [--method MinMax]
        [--exclude NODE ...]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

from onnx_cleanup import fold_pad_into_maxpool  # tools/convert/ is sys.path[0]


def output_tail(model: Any) -> list[str]:
    """Names of the nodes from each graph output back to (and including) the nearest Conv: the
    head's last convolution, its Split/Sigmoid/Reshape/Transpose. Kept in float, the class
    logits do not share one 8-bit scale with the much wider box logits of the same conv."""
    prod = {o: n for n in model.graph.node for o in n.output}
    names: list[str] = []
    todo = [o.name for o in model.graph.output]
    while todo:
        n = prod.get(todo.pop())
        if n is None or n.name in names:
            continue
        names.append(n.name)
        if n.op_type != "Conv":
            todo.extend(i for i in n.input if i in prod)
    return names


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", type=Path, required=True)
    ap.add_argument("--calib", type=Path, required=True,
                    help="a .npy (K, ...) of preprocessed network inputs, one per sample")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--method", default="MinMax", choices=("MinMax", "Entropy", "Percentile"))
    ap.add_argument("--exclude", nargs="*", default=[], help="node names kept in float")
    ap.add_argument("--float-tail", action="store_true",
                    help="keep the nodes between the outputs and the last Conv (inclusive) in "
                         "float (see output_tail)")
    args = ap.parse_args()

    import numpy as np
    import onnx
    from onnxruntime.quantization import (
        CalibrationDataReader,
        CalibrationMethod,
        QuantFormat,
        QuantType,
        quantize_static,
    )
    from onnxruntime.quantization.shape_inference import quant_pre_process

    model = onnx.load(str(args.model))
    folded = fold_pad_into_maxpool(model)
    onnx.checker.check_model(model)
    exclude = list(args.exclude) + (output_tail(model) if args.float_tail else [])
    (input_name,) = [i.name for i in model.graph.input
                     if i.name not in {t.name for t in model.graph.initializer}]
    calib = np.load(args.calib)

    class Reader(CalibrationDataReader):
        def __init__(self) -> None:
            self.i = 0

        def get_next(self) -> dict[str, Any] | None:
            if self.i >= len(calib):
                return None
            self.i += 1
            return {input_name: calib[self.i - 1:self.i]}

    with tempfile.TemporaryDirectory() as tmp:
        clean, pre = Path(tmp) / "clean.onnx", Path(tmp) / "pre.onnx"
        onnx.save(model, str(clean))
        quant_pre_process(str(clean), str(pre), skip_symbolic_shape=True)
        quantize_static(str(pre), str(args.out), Reader(), quant_format=QuantFormat.QDQ,
                        per_channel=True, activation_type=QuantType.QUInt8,
                        weight_type=QuantType.QInt8,
                        calibrate_method=getattr(CalibrationMethod, args.method),
                        nodes_to_exclude=exclude)
    import onnxruntime

    print(json.dumps({"folded_pad_maxpool": folded, "calibration_samples": len(calib),
                      "method": args.method, "excluded": exclude,
                      "onnxruntime": onnxruntime.__version__, "onnx": onnx.__version__}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
