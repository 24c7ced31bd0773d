"""Data, training, ONNX export and evaluation of the localization CNN (the paper, section 4).

``model``, ``train`` and ``export`` need torch and onnx (extra ``train``); ``data``,
``batches`` and ``evaluate`` are numpy/OpenCV/onnxruntime only, so `robotd eval` runs
on the robot. Nothing is imported here, so importing the package costs nothing.
"""
