"""CNN self-localization at run time (seeds/000 section 3): preprocess, linemark, cnn.

No torch: the daemon runs the exported ONNX model with onnxruntime.
"""
