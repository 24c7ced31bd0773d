"""The configuration schema: one frozen dataclass per TOML section.

The defaults ARE the simulated robot (the embedded default, `robotd sim`); the real
robot's example lives in systemd/robotd.toml. Each field may carry constraints via
:func:`opt` (``min``, ``max``, ``choices``) that the loader checks with a message naming
the key, the bad value and what is allowed. Keys say their unit when it is not SI
(``alpha_deg``, ``watchdog_timeout_ms``).
"""

from __future__ import annotations

from dataclasses import dataclass
from dataclasses import field as dc_field
from typing import Any

from robotd import const


def opt(
    default: Any,
    *,
    min: float | None = None,
    max: float | None = None,
    choices: tuple[Any, ...] | None = None,
    doc: str = "",
) -> Any:
    """A dataclass field with a default and the constraints the loader enforces."""
    meta = {"min": min, "max": max, "choices": choices, "doc": doc}
    if isinstance(default, list | dict):
        return dc_field(default_factory=lambda: type(default)(default), metadata=meta)
    return dc_field(default=default, metadata=meta)


@dataclass(frozen=True)
class RobotSection:
    """Who this robot is.

    Change when: more than one robot shares a base station (each needs its own name).
    """

    name: str = opt("robot1", doc="robot id published in every message")


@dataclass(frozen=True)
class FieldSection:
    """Which field the robot plays on (robotd.field presets).

    Change when: the venue is not the paper's field; the CNN must be trained on the same one.
    """

    preset: str = opt(
        "krsbi", choices=("krsbi", "msl"),
        doc="krsbi: the paper's 6 x 9 m field; msl: the RoboCup MSL 12 x 18 m field",
    )  # fmt: skip


@dataclass(frozen=True)
class DriveSection:
    """The four omni wheels (Dikairono et al., eq. 3-5).

    Change when: bringing up a robot: measure its wheel angles, radius and l; set the
    encoder resolution of its motors.
    """

    alpha_deg: list[float] = opt([45.0, 135.0, 225.0, 315.0], doc="motor axis angles from x_r")
    center_to_wheel_m: float = opt(0.20, min=0.01, max=2.0, doc="l in eq. 4")
    wheel_radius_m: float = opt(0.05, min=0.005, max=0.5, doc="r in eq. 5")
    ticks_per_rev: int = opt(2048, min=1, doc="encoder ticks per wheel revolution")
    max_wheel_speed_rad_s: float = opt(60.0, min=0.1, doc="commands are clamped to this")


@dataclass(frozen=True)
class ImuSection:
    """The MPU6050 gyro: direct on I2C, relayed by the MCU, or simulated.

    Change when: on a real robot (backend, bus, address, the sign of z as mounted).
    """

    backend: str = opt(
        "sim", choices=("sim", "mpu6050", "mcu"),
        doc="mpu6050: the chip on the NUC's I2C bus; mcu: relayed by the microcontroller",
    )  # fmt: skip
    i2c_bus: int = opt(1, min=0, doc="/dev/i2c-N")
    address: int = opt(0x68, choices=(0x68, 0x69), doc="0x68 with AD0 low, 0x69 high")
    rate_hz: float = opt(
        const.IMU_RATE_HZ,
        min=200.0,
        max=1000.0,
        doc="gyro samples per second (sample-rate divider)",
    )
    gyro_range_dps: int = opt(
        500, choices=(250, 500, 1000, 2000),
        doc="gyro full scale (±°/s); above the fastest spin, as small as that allows",
    )  # fmt: skip
    accel_range_g: int = opt(
        16,
        choices=(2, 4, 8, 16),
        doc="accelerometer full scale (±g): collisions read as bumps; backend mcu: the firmware's",
    )
    dlpf_cfg: int = opt(3, min=0, max=6, doc="CONFIG register DLPF_CFG (3 = 44 Hz gyro)")
    z_sign: int = opt(-1, choices=(-1, 1), doc="sign from chip z to the paper's clockwise θ_sz")
    bias_calibration_s: float = opt(
        const.IMU_BIAS_CALIBRATION_S, min=0.0, max=30.0,
        doc="gyro bias averaged at start-up with the robot still; 0 = none",
    )  # fmt: skip
    read_mode: str = opt("fifo", choices=("fifo", "data_ready"), doc="FIFO, or poll DATA_RDY")


@dataclass(frozen=True)
class CameraSection:
    """The upward omni-vision camera.

    Change when: on a real robot (backend v4l2, its udev name, the mode it streams).
    """

    backend: str = opt(
        "sim", choices=("sim", "v4l2", "file"),
        doc="v4l2: the real camera; file: a recorded video or frame folder",
    )  # fmt: skip
    device: str = opt("/dev/robotd-camera", doc="V4L2 node (a udev name)")
    path: str = opt("", doc="video file or frame folder for backend=file")
    width: int = opt(640, min=16, doc="frame width asked of the camera, px")
    height: int = opt(360, min=16, doc="frame height asked of the camera, px")
    fps: float = opt(const.CAMERA_FPS, min=1.0, max=240.0, doc="frame rate asked of the camera")
    fourcc: str = opt("MJPG", doc="four-character pixel format asked of V4L2")
    max_frame_age_s: float = opt(
        const.CAMERA_FRAME_MAX_AGE_S, min=0.01, doc="no new frame for this long: the camera failed"
    )
    file_speed: float = opt(1.0, min=0.0, doc="backend=file: x recorded rate; 0 = as fast as read")
    file_loop: bool = opt(False, doc="backend=file: start again at the end")


@dataclass(frozen=True)
class OmniSection:
    """The cone-mirror optics: image circle and the radius <-> ground-distance calibration.

    Change when: on a real robot: every mirror and mounting differs; measure them.

    ``calib_radius_px[i]`` is the image radius (px from the mirror centre) at which the
    floor at ``calib_ground_m[i]`` metres from the robot centre appears; both increasing.
    """

    mirror_radius_px: float = opt(180.0, min=10.0, doc="outer edge of the mirror image")
    robot_mask_radius_px: float = opt(30.0, min=0.0, doc="robot body hidden inside this")
    calib_radius_px: list[float] = opt(
        [30.0, 60.0, 90.0, 120.0, 140.0, 155.0, 166.0, 174.0, 180.0],
        doc="image radii of the calibration table, px from the mirror centre, increasing",
    )
    calib_ground_m: list[float] = opt(
        [0.25, 0.55, 1.0, 1.8, 2.8, 4.0, 5.5, 7.5, 10.0],
        doc="floor distance from the robot centre seen at each calib_radius_px, increasing",
    )
    center_offset_px: list[float] = opt(
        [0.0, 0.0], min=-50.0, max=50.0, doc="mirror centre minus frame centre (du, dv), px"
    )


@dataclass(frozen=True)
class McuSection:
    """The serial link to the microcontroller (firmware_iface).

    Change when: on a real robot (backend serial, its udev name).
    """

    backend: str = opt("sim", choices=("sim", "serial"), doc="serial: the real microcontroller")
    port: str = opt("/dev/robotd-mcu", doc="serial device (a udev name)")
    baud: int = opt(
        const.SERIAL_BAUD, choices=(57600, 115200, 230400, 460800, 1000000),
        doc="serial line rate; the firmware's must match",
    )  # fmt: skip
    watchdog_timeout_ms: int = opt(
        int(const.MCU_WATCHDOG_TIMEOUT_S * 1000), min=20, max=5000,
        doc="the MCU stops the wheels when no wheel command came for this long",
    )  # fmt: skip


@dataclass(frozen=True)
class VisionSection:
    """Localization sources and the CNN runtime (Dikairono et al., section 3).

    Change when: choosing the method (CNN, markers, both), deploying a retrained model,
    or when the venue's light moves the field-green thresholds.
    """

    method: str = opt(
        "cnn", choices=("cnn", "markers", "both", "none"),
        doc="cnn: omni camera + CNN; markers: 360 camera + wall markers; none: odometry + gyro",
    )  # fmt: skip
    model: str = opt("models/robotd-cnn.onnx", doc="ONNX file, relative to the repo/package root")
    intra_op_threads: int = opt(1, min=1, max=64, doc="onnxruntime threads for one inference")
    intra_op_spinning: bool = opt(
        False, doc="let idle onnxruntime threads spin (a 2-thread 360 px model: yes)"
    )
    line_mark_width_px: int = opt(20, min=1, max=60, doc="w_vm, eq. 9 (px of the 360 px Ip)")
    line_mark_length_px: int = opt(160, min=1, max=180, doc="l_vm, eq. 8 (px of the 360 px Ip)")
    input_px: int = opt(96, min=31, max=720, doc="CNN input side; checked against the model")
    ip_px: int = opt(360, min=32, max=2048, doc="side of Ip, the pre-processed crop (3.1)")
    green_hsv_min: list[int] = opt([35, 60, 40], doc="field green, OpenCV HSV (H 0-180) lower")
    green_hsv_max: list[int] = opt([85, 255, 255], doc="field green, OpenCV HSV upper")
    close_px: int = opt(15, min=0, max=99, doc="closing kernel that bridges white lines")
    min_field_fraction: float = opt(0.05, min=0.0, max=1.0, doc="less green: frame unusable")
    line_compass: bool = opt(
        True, doc="heading mod 90° from the field lines (robotd.vision.compass)"
    )
    line_compass_range_m: float = opt(
        2.5, min=0.5, max=6.0, doc="floor radius the line compass reads"
    )
    line_compass_hz: float = opt(
        10.0, min=0.1, max=120.0,
        doc="the daemon reads the line compass on at most this many frames a second",
    )  # fmt: skip
    line_fit: bool = opt(
        True, doc="position from the field lines near a known prior (robotd.vision.linefit)"
    )
    line_fit_hz: float = opt(
        15.0, min=0.1, max=120.0,
        doc="the daemon runs the line fit on at most this many frames a second (~2.5 ms each)",
    )  # fmt: skip
    line_fit_floor_m: float = opt(
        0.045, min=0.001, max=1.0,
        doc="line fix std every point shares (the mirror centre's error; sim: 3 px jitter)",
    )  # fmt: skip


@dataclass(frozen=True)
class MarkersSection:
    """Angle-of-arrival positioning from wall markers (the report "Development of an Indoor
    Positioning and Navigation System Based on 360-Degree Cameras").

    Change when: the markers method runs: the room's marker map, the 360 camera's
    mounting and device.
    """

    map_file: str = opt("", doc="marker map TOML; empty = the report's 10x10 m room")
    solver: str = opt(
        "lsq", choices=("lsq", "bfgs", "lbfgsb"), doc="resection solver (scipy.optimize)"
    )
    equirect_width: int = opt(2048, min=256, max=16384, doc="360 camera frame width (2:1)")
    equirect_height: int = opt(1024, min=128, max=8192, doc="360 camera frame height")
    min_markers: int = opt(3, min=3, max=100, doc="fewer distinct markers: no fix")
    bearing_sigma_deg: float = opt(0.03, min=0.001, max=5.0, doc="corner bearing noise floor")
    outlier_gate_deg: float = opt(0.5, min=0.01, max=10.0, doc="marker RMS miss that rejects it")
    ring_views: int = opt(8, min=5, max=24, doc="search views around the horizon")
    ring_fov_deg: float = opt(90.0, min=60.0, max=150.0, doc="width of each search view")
    tracking: bool = opt(True, doc="look near the predicted bearings after a fix")
    track_margin_deg: float = opt(3.0, min=0.0, max=30.0, doc="patch margin for prediction error")
    full_search_every: int = opt(0, min=0, doc="force a ring search every N frames; 0 = on loss")
    opencv_threads: int = opt(1, min=0, max=64, doc="cv2.setNumThreads (process-wide); 0 = keep")
    # The daemon's marker source (robotd/daemon/markers_source.py, vision.method markers/both):
    # the 360-degree camera (frames of equirect_width x equirect_height), its mounting, and
    # how fixes go to the EKF. The simulator renders at min(camera_fps, solve_rate_hz).
    camera_backend: str = opt("sim", choices=("sim", "v4l2", "file"), doc="360 camera source")
    camera_device: str = opt("/dev/robotd-camera360", doc="V4L2 node of the 360 camera")
    camera_path: str = opt("", doc="backend=file: a video or folder of equirectangular frames")
    camera_fps: float = opt(30.0, min=0.5, max=120.0, doc="frame rate asked of the 360 camera")
    camera_fourcc: str = opt("MJPG", doc="four-character pixel format asked of V4L2")
    solve_rate_hz: float = opt(3.0, min=0.1, max=60.0, doc="marker fixes per second, at most")
    camera_height_m: float = opt(0.9, min=0.05, max=5.0, doc="360 camera above the floor")
    height_tolerance_m: float = opt(0.25, min=0.01, doc="fixes off camera_height_m more: refused")
    mount_yaw_deg: float = opt(0.0, min=-180.0, max=180.0, doc="camera forward, CCW from robot's")
    mount_offset_m: list[float] = opt(
        [0.0, 0.0], min=-1.0, max=1.0, doc="camera centre in the robot frame (x_r, y_r)"
    )
    fix_min_sigma_m: float = opt(0.01, min=0.0, max=1.0, doc="floor on a fix's position std (EKF)")
    fix_min_sigma_deg: float = opt(0.2, min=0.0, max=10.0, doc="floor on a fix's heading std (EKF)")
    capture_time_sigma_s: float = opt(
        0.01, min=0.0, max=1.0, doc="capture-time uncertainty: adds speed x this to a fix's std"
    )
    reinit_after_rejects: int = opt(
        2, min=0, max=100, doc="consistent fixes the EKF refused in a row: reset pose; 0 = never"
    )


@dataclass(frozen=True)
class FusionSection:
    """The EKF (robotd.fusion).

    Change when: rarely; each value is measured in docs/FUSION.md. Try a change on
    simulated matches (`robotd sim --report`) before a real one.
    """

    gate_chi2: float = opt(13.8, min=1.0, doc="Mahalanobis gate (chi2, 2 dof, 99.9 %)")
    gate_chi2_pose: float = opt(16.3, min=1.0, doc="gate for x, y, yaw poses (chi2, 3 dof, 99.9 %)")
    gate_chi2_heading: float = opt(
        10.8, min=1.0, doc="gate for line-compass headings (chi2, 1 dof, 99.9 %)"
    )
    line_heading_gate_deg: float = opt(
        3.0, min=0.0, max=40.0, doc="line-compass headings this close always pass the gate"
    )
    line_heading_min_sigma_deg: float = opt(
        0.5, min=0.01, max=20.0, doc="floor on a line-compass heading's std"
    )
    line_heading_max_prior_deg: float = opt(
        10.0, min=0.1, max=40.0,
        doc="no line-compass heading while the filter's heading std exceeds this (90° ambiguity)",
    )  # fmt: skip
    line_fit_max_prior_m: float = opt(
        0.25, min=0.01, max=5.0,
        doc="a filter position std above this: a line fix must agree with the CNN's fix",
    )  # fmt: skip
    line_fit_cnn_agree_m: float = opt(
        0.5, min=0.0, max=5.0,
        doc="... within this distance (m), or it is refused (it could be a wrong line)",
    )  # fmt: skip
    line_fit_gate_m: float = opt(
        0.35, min=0.0, max=2.0,
        doc="line fixes this close to the filter always pass its gate (the fit searched only there)",
    )  # fmt: skip
    line_fit_disputed_after: int = opt(
        2, min=0, max=100,
        doc="no line fix while this many CNN fixes in a row disagreed with the filter; 0 = never",
    )  # fmt: skip
    history_s: float = opt(1.0, min=0.05, max=10.0, doc="replay window for delayed measurements")
    init_sigma_m: float = opt(3.0, min=0.001, doc="position std before any fix")
    init_sigma_deg: float = opt(180.0, min=0.01, doc="heading std before any fix")
    set_pose_sigma_m: float = opt(0.02, min=0.0001, doc="position std after set_pose")
    set_pose_sigma_deg: float = opt(1.0, min=0.001, doc="heading std after set_pose")
    accel_sigma_m_s2: float = opt(4.0, min=0.01, doc="body acceleration process noise")
    drift_sigma_m_per_sqrt_m: float = opt(
        0.02, min=0.0, doc="odometry position drift per sqrt(m) travelled"
    )
    drift_floor_m_per_sqrt_s: float = opt(0.002, min=0.0, doc="position random walk at rest")
    odo_sigma_m_s: float = opt(0.02, min=1e-5, doc="wheel odometry velocity noise floor")
    odo_slip_frac: float = opt(
        0.05, min=0.0, max=1.0, doc="odometry velocity noise per m/s of speed"
    )
    odo_sigma_rad_s: float = opt(0.05, min=1e-5, doc="wheel odometry turn rate noise floor")
    odo_turn_slip_frac: float = opt(0.1, min=0.0, max=1.0, doc="odometry turn noise per rad/s")
    odo_scale_sigma: float = opt(0.05, min=0.0, max=0.5, doc="initial std of the odometry scales")
    odo_scale_walk_per_sqrt_s: float = opt(0.001, min=0.0, doc="odometry scale random walk")
    gyro_sigma_rad_s: float = opt(
        0.0007, min=1e-6, doc="gyro rate noise per sample (MPU6050 at DLPF 42 Hz: 0.0007)"
    )
    gyro_heading_sigma_deg: float = opt(3.0, min=0.01, doc="std of an integrated-gyro heading")
    gyro_heading_jump_deg: float = opt(
        5.0, min=0.1, doc="gyro heading jump read as a new reference"
    )
    gyro_bias_sigma_rad_s: float = opt(
        0.0001, min=0.0, doc="initial std of the gyro bias left after the start-up calibration"
    )
    gyro_bias_walk_rad_s_per_sqrt_s: float = opt(
        1.5e-5, min=0.0, doc="gyro bias random walk (MPU6050 ~0.0006 deg/s/sqrt(s))"
    )
    vision_min_p_local: float = opt(
        0.8, min=0.0, max=1.0, doc="CNN fixes with less mass near the arg-max are not used"
    )
    vision_off_grid_m: float = opt(
        0.15, min=0.0, doc="no CNN fixes while the robot is this far outside the cell grid"
    )
    vision_open_edges: bool = opt(
        True, doc="at the grid's edge a CNN fix says nothing about how far out: one axis only"
    )
    vision_min_sigma_m: float = opt(0.15, min=0.0, doc="floor on a reported vision position std")
    vision_decorrelation_m: float = opt(
        0.75, min=0.0, doc="travel over which CNN errors decorrelate"
    )
    vision_decorrelation_s: float = opt(
        2.0, min=0.01, doc="time over which CNN errors decorrelate at rest"
    )
    vision_max_inflation: float = opt(25.0, min=1.0, doc="cap on the correlated-error R inflation")
    kidnap_window_s: float = opt(2.0, min=0.1, doc="window for the kidnapped-robot test")
    kidnap_min_rejects: int = opt(
        6, min=2, doc="rejected fixes in the window before re-initialising"
    )
    kidnap_reject_frac: float = opt(
        0.75, min=0.01, max=1.0, doc="share of the recent fixes rejected"
    )
    kidnap_spread_m: float = opt(0.4, min=0.01, doc="rejected fixes must agree within this (MAD)")
    kidnap_shift_m: float = opt(
        1.0, min=0.0, doc="consistent offsets this long move the position (kidnapped)"
    )
    push_min_offset_m: float = opt(
        0.45, min=0.05, doc="accepted fixes this far off along x or y also disagree (> half a cell)"
    )
    # 1 since the CNN was trained with robots in contact: 2 had made a robot kidnapped
    # while slipping (put down with its wheels turning) wait ~1 s more, long enough to drive
    # into the carpet's edge where every fix is wrong (seed 10305: 15 s to recover).
    kidnap_slip_factor: int = opt(
        1, min=1, max=5, doc="in contact (slipping), a re-initialisation needs this x the fixes"
    )
    kidnap_sigma_m: float = opt(0.4, min=0.01, doc="position std right after re-initialising")
    accel_input: bool = opt(True, doc="use the accelerometer: velocity input, bump and slip cue")
    accel_input_sigma_m_s2: float = opt(
        0.3, min=0.001, doc="body acceleration noise with the accelerometer as the input"
    )
    slip_chi2: float = opt(
        13.8, min=1.0, doc="odometry against the accelerometer: chi2 (2 dof) that counts as slip"
    )
    slip_start_samples: int = opt(3, min=1, doc="odometry samples over slip_chi2 in a row: slip")
    slip_agree_m_s: float = opt(
        0.1, min=0.0, doc="slip ends when odometry agrees within this plus 2 of its sigma"
    )
    slip_end_samples: int = opt(20, min=1, doc="agreeing odometry samples in a row to end slip")
    slip_max_s: float = opt(6.0, min=0.1, doc="odometry trusted again after this long a slip")
    bump_dv_m_s: float = opt(
        1.0, min=0.0, doc="velocity std added per axis by a saturated accelerometer sample"
    )
    traction_window_s: float = opt(
        0.2, min=0.01, max=2.0, doc="traction check window (robotd.fusion.traction)"
    )
    traction_threshold_m_s: float = opt(
        0.35, min=0.0, max=10.0,
        doc="wheels' velocity change beyond the accelerometer's by this: a skid; 0 = off",
    )  # fmt: skip
    bump_accel_m_s2: float = opt(
        40.0, min=1.0, doc="an acceleration over this (no drive makes it) is a hit: slip starts"
    )
    slip_max_residual_m: float = opt(
        1.5, min=0.1, doc="while slipping, vision fixes further than this off are refused"
    )
    slip_vouch_m_s: float = opt(
        0.3, min=0.0, max=2.0,
        doc="slip ends when a second of fixes drifts as the wheels claim, within this; 0 = off",
    )  # fmt: skip


@dataclass(frozen=True)
class ControlSection:
    """Navigation limits and safety (robotd.control).

    Change when: the robot's motors allow other speeds, or the field is crowded.
    """

    rate_hz: float = opt(
        const.CONTROL_RATE_HZ, min=10.0, max=1000.0, doc="control loop ticks per second"
    )
    max_speed_m_s: float = opt(2.0, min=0.0, max=10.0, doc="robot speed limit (commands too)")
    max_accel_m_s2: float = opt(3.0, min=0.0, max=50.0, doc="robot acceleration limit")
    max_turn_rate_rad_s: float = opt(4.0, min=0.0, max=50.0, doc="turn rate limit (commands too)")
    velocity_timeout_s: float = opt(
        const.VELOCITY_COMMAND_TIMEOUT_S, min=0.05, max=10.0,
        doc="a velocity command without its own timeout lapses after this",
    )  # fmt: skip
    max_turn_accel_rad_s2: float = opt(12.0, min=0.0, max=200.0, doc="turn acceleration limit")
    position_gain_1_s: float = opt(2.5, min=0.0, max=100.0, doc="go-to-point speed per m of error")
    heading_gain_1_s: float = opt(4.0, min=0.0, max=100.0, doc="turn rate per rad of error")
    goal_tolerance_m: float = opt(0.03, min=0.001, doc="goal reached within this distance")
    goal_tolerance_deg: float = opt(2.0, min=0.01, doc="goal reached within this heading error")
    pose_timeout_s: float = opt(0.2, min=0.01, max=10.0, doc="stop if the pose is older")
    max_pose_sigma_m: float = opt(1.0, min=0.01, doc="stop if the position std exceeds this")
    sensor_timeout_s: float = opt(0.25, min=0.01, max=10.0, doc="stop if gyro or odometry is older")
    mcu_timeout_s: float = opt(0.3, min=0.01, max=10.0, doc="stop if the MCU link is silent longer")
    pin_loop: bool = opt(
        False, doc="keep the event loop (control loop) alone on one CPU, other threads off it"
    )
    loop_cpu: int = opt(-1, min=-1, max=1023, doc="the CPU for pin_loop; -1 = the last allowed")


@dataclass(frozen=True)
class NetSection:
    """ZeroMQ endpoints (the messages: robotd/net/messages.schema.json).

    Change when: the base station is on another machine (cmd_endpoint off loopback needs
    CURVE keys: docs/SECURITY.md).
    """

    pub_endpoint: str = opt("tcp://*:5556", doc="PUB socket: pose, health, cnn, markers")
    cmd_endpoint: str = opt(
        "tcp://127.0.0.1:5557", doc="command socket; off loopback it needs CURVE keys"
    )
    pose_rate_hz: float = opt(
        const.POSE_RATE_HZ, min=0.1, max=1000.0, doc="periodic pose messages per second"
    )
    health_rate_hz: float = opt(
        const.HEALTH_RATE_HZ, min=0.1, max=100.0, doc="health messages per second"
    )
    command_serving_share: float = opt(
        0.3, min=0.05, max=1.0,
        doc="most of the event loop's time command requests may take (a flood is slowed to it)",
    )  # fmt: skip
    # Security (robotd/net/security.py, docs/SECURITY.md): a cmd_endpoint the network can
    # reach needs both keys, else the daemon refuses to start.
    cmd_curve_key: str = opt(
        "", doc="daemon's CURVE secret certificate (`robotd keys`); empty: off"
    )
    cmd_curve_clients: str = opt("", doc="directory of the authorised clients' public *.key files")


@dataclass(frozen=True)
class SimSection:
    """The simulated robot and world (robotd.sim).

    Change when: testing robotd against other conditions; unused on a real robot.
    """

    seed: int = opt(
        0, min=0, doc="the simulated world's random seed (the same seed: the same match)"
    )
    realtime: bool = opt(True, doc="false: run as fast as possible")
    opponents: int = opt(3, min=0, max=10, doc="other robots driving on the field")
    camera_height_m: float = opt(0.65, min=0.05, max=3.0, doc="mirror viewpoint above the floor")
    robot_height_m: float = opt(0.75, min=0.05, max=3.0, doc="other robots' height (occlusion)")
    robot_radius_m: float = opt(0.25, min=0.05, max=1.0, doc="robots' footprint radius")
    texture_res_m: float = opt(0.02, min=0.005, max=0.1, doc="top-down field texture pixel")
    scene_variants: int = opt(8, min=1, max=64, doc="surroundings/carpet variants to draw from")
    misalign_max_px: float = opt(3.0, min=0.0, max=20.0, doc="random mirror-centre jitter")
    noise_sigma_max: float = opt(
        6.0, min=0.0, max=50.0, doc="largest sensor noise std, grey levels"
    )
    people_max: int = opt(6, min=0, max=30, doc="people standing around the field, at most")
    slip_frac: float = opt(0.03, min=0.0, max=0.5, doc="body slower than the wheels by this share")
    traction_accel_m_s2: float = opt(6.0, min=0.1, max=50.0, doc="harder and the wheels spin")
    slip_noise: float = opt(0.02, min=0.0, max=0.5, doc="random slip, share of the speed")
    process_sched: str = opt(
        "nice",
        choices=("nice", "idle"),
        doc="the simulated robot's process: nice 10, or SCHED_IDLE (only spare CPU)",
    )
    camera_render_ahead: bool = opt(
        True, doc="render each frame just before its capture time (robotd.sensors.camera.sim)"
    )
    camera_delivery_s: float = opt(
        0.002, min=0.0, max=0.03, doc="capture -> frame in the driver: a camera's transfer+decode"
    )


@dataclass(frozen=True)
class LogSection:
    """Logging to stdout (the journal under systemd), and the match log (MCAP files).

    Change when: debugging (DEBUG), or to quieten the journal; ``dir`` to record matches
    (``robotd run|sim --log DIR`` sets it), the sizes to fit the robot's disk.
    """

    level: str = opt(
        "INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"), doc="least severe message logged"
    )
    dir: str = opt("", doc="folder of the match log's MCAP files; empty: no match log")
    rotate_mb: float = opt(256.0, min=1.0, doc="a new log file after this many MiB")
    rotate_s: float = opt(600.0, min=1.0, doc="a new log file after this many seconds")
    max_total_mb: float = opt(
        4096.0, min=1.0, doc="the folder's cap: the oldest files go first (>= rotate_mb)"
    )
    min_free_mb: float = opt(
        512.0, min=0.0, doc="logging stops (health says why) while the disk has less free"
    )


@dataclass(frozen=True)
class Config:
    """The whole configuration; one attribute per TOML section."""

    robot: RobotSection = dc_field(default_factory=RobotSection)
    field: FieldSection = dc_field(default_factory=FieldSection)
    drive: DriveSection = dc_field(default_factory=DriveSection)
    imu: ImuSection = dc_field(default_factory=ImuSection)
    camera: CameraSection = dc_field(default_factory=CameraSection)
    omni: OmniSection = dc_field(default_factory=OmniSection)
    mcu: McuSection = dc_field(default_factory=McuSection)
    vision: VisionSection = dc_field(default_factory=VisionSection)
    markers: MarkersSection = dc_field(default_factory=MarkersSection)
    fusion: FusionSection = dc_field(default_factory=FusionSection)
    control: ControlSection = dc_field(default_factory=ControlSection)
    net: NetSection = dc_field(default_factory=NetSection)
    sim: SimSection = dc_field(default_factory=SimSection)
    log: LogSection = dc_field(default_factory=LogSection)
