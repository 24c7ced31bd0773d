"""The simulated robot and its world: renderers, rigid body, clock, trajectories, datasets.

See docs/SIMULATOR.md for what is simulated and what is not. Modules import lazily what
they need (OpenCV, numpy); importing ``robotd.sim`` itself is cheap.
"""
