"""What a ninet ONNX file is: its format tag, metadata prefix, input names and the opsets it is written in.

Torch-free, so ``ninet export``'s option defaults and the ONNX backend read them without loading the
exporter (:mod:`ninet.export` writes these files, :mod:`ninet.predict.onnx` runs them).
"""

#: ``ninet.format`` value of the files :mod:`ninet.export` writes (bump on incompatible graph changes)
FORMAT = "ninet-onnx/1"
#: the prefix of ninet's keys in the ONNX ``metadata_props``
META_PREFIX = "ninet."
#: GridSample (warps, deformable convolution, propagation) needs opset 16; 20 is the TorchScript exporter's last
MIN_OPSET, MAX_OPSET, DEFAULT_OPSET = 16, 20, 17
#: the graph's inputs, (B, 3, H, W) float32 in [0, 1] each
INPUT_NAMES = ("left", "right")
