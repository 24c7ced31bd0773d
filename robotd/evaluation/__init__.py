"""Evaluations that need both the robot's code and the simulated world.

- :mod:`robotd.evaluation.match`: ``robotd sim --report``, the daemon's pipeline
  (robotd.daemon.pipeline) against the simulated robot in simulated time;
- :mod:`robotd.evaluation.markers`: ``robotd markers-eval``, the marker localizer on
  rendered 360 routes.

This package sits above both: the world (robotd.sim) never imports the filter, the
controller or the localizers, and the localizers never import the renderers.
"""
