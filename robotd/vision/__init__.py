"""CNN self-localization at run time (the paper, section 3): preprocess, linemark, cnn.

The paper: Dikairono, Setiawardhana, Purwanto, Sardjono, "CNN-Based Self Localization Using
Visual Modelling of a Gyrocompass Line Mark and Omni-Vision Image for a Wheeled Soccer Robot
Application", IJIES 13(6), 2020; "the paper" across robotd.

No torch: the daemon runs the exported ONNX model with onnxruntime.
"""
