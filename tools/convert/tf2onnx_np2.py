"""Run ``python -m tf2onnx.convert`` under NumPy 2, which dropped the ``np.product`` alias that
tf2onnx's TF.js loader still calls. Executed by the tool environment's Python; arguments are
passed through to tf2onnx unchanged."""

from __future__ import annotations

import runpy
import sys

import numpy as np

if not hasattr(np, "product"):
    setattr(np, "product", np.prod)  # noqa: B010

sys.argv = ["tf2onnx.convert", *sys.argv[1:]]
runpy.run_module("tf2onnx.convert", run_name="__main__", alter_sys=True)
