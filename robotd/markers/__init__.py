"""Angle-of-arrival positioning from ArUco wall markers and a 360-degree camera.

After the report "Development of an Indoor Positioning and Navigation System Based on
360-Degree Cameras" (GMT404 Graduation Project II final report, 2021-2022), cited as
"the angle-of-arrival report" across robotd.

``map`` (the installer's marker-map file), ``geometry`` (frames, bearings, projections),
``detect`` (ArUco on perspective re-projections of the equirectangular image),
``refine`` (corners from the marker's edges, fitted on the sphere), ``model`` (pose and
the corner-bearing residuals), ``resection`` (pose from bearings: RANSAC + least squares,
covariance), ``localizer``
(the daemon-facing :class:`~robotd.markers.localizer.MarkerLocalizer`), ``routes`` (the
report's four test routes) and ``evaluate`` (``robotd markers-eval``).
"""
