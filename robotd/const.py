"""Timing, rate and physical constants in one place, units in the names, odd ones explained.

Values that config may override are only the *defaults* here; config/schema.py
refers to them so that the number lives in one place.
"""

from __future__ import annotations

# --- Physics -----------------------------------------------------------------
# Standard gravity g0 (the CGPM's conventional value): the "g" of the MPU6050's accelerometer
# ranges (±2 g ... ±16 g) and of every reading in g turned into m/s².
STANDARD_GRAVITY_M_S2 = 9.80665

# --- Sensors -----------------------------------------------------------------
IMU_RATE_HZ = 200.0  # target: >= 200 Hz gyro samples
IMU_BIAS_CALIBRATION_S = 1.0  # robot held still this long at start-up
CAMERA_FPS = 30.0
# A frame older than this is stale: V4L2 read() can keep "succeeding" after unplug.
CAMERA_FRAME_MAX_AGE_S = 0.5

# --- MCU link ------------------------------------------------------------------
SERIAL_BAUD = 115200
# PX4/MAVLink-style failsafe: the command stream is the proof of life.
MCU_WATCHDOG_TIMEOUT_S = 0.200
MCU_HEARTBEAT_PERIOD_S = 0.050  # 4 chances inside one watchdog window
MCU_RECONNECT_BACKOFF_MAX_S = 5.0

# --- Control -------------------------------------------------------------------
CONTROL_RATE_HZ = 100.0
VELOCITY_COMMAND_TIMEOUT_S = 0.5  # a `velocity` command expires after this unless renewed

# --- Publishing ----------------------------------------------------------------
POSE_RATE_HZ = 100.0
HEALTH_RATE_HZ = 1.0

# --- Supervision ---------------------------------------------------------------
TASK_RESTART_BACKOFF_MIN_S = 0.1
TASK_RESTART_BACKOFF_MAX_S = 10.0
