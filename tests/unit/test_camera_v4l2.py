"""The V4L2 source against a scriptable capture (and a real camera, when there is one)."""

from __future__ import annotations

import asyncio
import os
import time
from pathlib import Path
from typing import ClassVar

import cv2
import numpy as np
import pytest

from robotd.errors import DeviceNotFoundError, DevicePermissionError
from robotd.sensors.camera import CameraFormatError, V4l2FrameSource
from robotd.sensors.camera.v4l2 import video_index


def fourcc(code: str) -> float:
    return float(cv2.VideoWriter.fourcc(*code))


class FakeV4l2Capture:
    """A UVC camera as cv2.VideoCapture(dev, CAP_V4L2) presents it.

    ``modes``: the (fourcc, width, height) it can do; a set() of anything else keeps the
    current mode, as the V4L2 driver does. Frames carry monotonic buffer timestamps.
    ``freeze()`` makes read() return the same buffer again (what happens after an unplug).
    """

    instances: ClassVar[list[FakeV4l2Capture]] = []

    def __init__(self, device: str, api: int, *, modes=(("MJPG", 640, 360), ("YUYV", 640, 480))):
        self.device, self.api = device, api
        self.modes = [(fourcc(f), w, h) for f, w, h in modes]
        self.mode = self.modes[-1]
        self.props = {cv2.CAP_PROP_FPS: 30.0, cv2.CAP_PROP_BUFFERSIZE: 4.0}
        self.sets: list[tuple[int, float]] = []
        self.opened = os.path.exists(device)
        self.frozen = False
        self.n = 0
        self.ts_ms = 0.0
        self.released = False
        FakeV4l2Capture.instances.append(self)

    def isOpened(self) -> bool:  # OpenCV's name
        return self.opened

    def set(self, prop: int, value: float) -> bool:
        self.sets.append((prop, value))
        f, w, h = self.mode
        if prop == cv2.CAP_PROP_FOURCC:
            f = value
        elif prop == cv2.CAP_PROP_FRAME_WIDTH:
            w = int(value)
        elif prop == cv2.CAP_PROP_FRAME_HEIGHT:
            h = int(value)
        else:
            self.props[prop] = value
            return True
        matches = [
            m
            for m in self.modes
            if m[0] == f and (w, h) in ((m[1], m[2]), (self.mode[1], self.mode[2]))
        ]
        exact = [m for m in matches if (m[1], m[2]) == (w, h)]
        if exact or matches:
            self.mode = (exact or matches)[0]
            return True
        return False

    def get(self, prop: int) -> float:
        if prop == cv2.CAP_PROP_FOURCC:
            return self.mode[0]
        if prop == cv2.CAP_PROP_FRAME_WIDTH:
            return float(self.mode[1])
        if prop == cv2.CAP_PROP_FRAME_HEIGHT:
            return float(self.mode[2])
        if prop == cv2.CAP_PROP_POS_MSEC:
            return self.ts_ms
        return self.props.get(prop, -1.0)

    def read(self):
        time.sleep(0.002)  # the driver's wait for the next buffer
        if not self.frozen:
            self.n += 1
            self.ts_ms = time.monotonic_ns() / 1e6 - 1.0  # exposure ended 1 ms ago
        img = np.full((self.mode[2], self.mode[1], 3), self.n % 256, np.uint8)
        return True, img

    def release(self) -> None:
        self.released = True


@pytest.fixture
def node(tmp_path: Path) -> Path:
    """A stand-in /dev node (a plain file: existence and removal are what matter)."""
    p = tmp_path / "video0"
    p.write_bytes(b"")
    return p


@pytest.fixture(autouse=True)
def _clear_instances():
    FakeV4l2Capture.instances.clear()
    yield


def source(node: Path, **kw) -> V4l2FrameSource:
    return V4l2FrameSource(str(node), capture_factory=FakeV4l2Capture, **kw)


async def test_asks_for_mjpg_first_then_resolution_and_fps(node: Path) -> None:
    async with source(node, width=640, height=360, fps=30.0) as src:
        frame = await src.next_frame(2.0)
    cap = FakeV4l2Capture.instances[0]
    assert cap.api == cv2.CAP_V4L2 and cap.device == str(node)
    props = [p for p, _ in cap.sets]
    assert props[:4] == [
        cv2.CAP_PROP_FOURCC,
        cv2.CAP_PROP_FRAME_WIDTH,
        cv2.CAP_PROP_FRAME_HEIGHT,
        cv2.CAP_PROP_FPS,
    ]
    assert cap.sets[0][1] == fourcc("MJPG")
    assert frame.image.shape == (360, 640, 3)
    assert src.stats["mode"] == {"fourcc": "MJPG", "width": 640, "height": 360, "fps": 30.0}
    assert cap.released


async def test_capture_timestamp_comes_from_the_buffer(node: Path) -> None:
    async with source(node) as src:
        frame = await src.next_frame(2.0)
        cap = FakeV4l2Capture.instances[0]
        assert frame.t_ns <= time.monotonic_ns()
        assert abs(frame.t_ns - round(cap.ts_ms * 1e6)) < 20_000_000  # the buffer's, not ours


async def test_camera_refusing_the_format_says_what_it_offers(node: Path) -> None:
    def yuyv_only(dev: str, api: int) -> FakeV4l2Capture:
        return FakeV4l2Capture(dev, api, modes=(("YUYV", 640, 480),))

    async with V4l2FrameSource(str(node), capture_factory=yuyv_only) as src:
        with pytest.raises(CameraFormatError) as info:
            await src.next_frame(2.0)
    msg = str(info.value)
    assert "refused MJPG 640x360" in msg and "it gives YUYV 640x480" in msg
    assert "v4l2-ctl -d" in msg and "--list-formats-ext" in msg
    assert src.stats["state"] == "closed" and src.opens == 0


def test_missing_node_fails_at_start(tmp_path: Path) -> None:
    src = source(tmp_path / "video9")
    with pytest.raises(DeviceNotFoundError, match=r"camera .*video9 does not exist.*udev"):
        src.start()
    src.close()


def test_permission_denied_names_the_group(node: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(os, "access", lambda path, mode: False)  # we run as root here
    src = source(node)
    with pytest.raises(DevicePermissionError) as info:
        src.start()
    msg = str(info.value)
    assert "permission denied" in msg and "sudo usermod -aG" in msg and "log out" in msg
    src.close()


async def test_reconnects_when_the_node_disappears_and_comes_back(node: Path) -> None:
    async with source(node) as src:
        await src.next_frame(2.0)
        await asyncio.to_thread(node.unlink)  # unplugged: udev removes the node
        for _ in range(200):
            if src.state == "reconnecting":
                break
            await asyncio.sleep(0.01)
        assert src.state == "reconnecting" and "does not exist" in src.last_error
        await asyncio.to_thread(node.write_bytes, b"")  # plugged back in
        frame = await src.next_frame(3.0)
        while src.opens < 2:  # a frame from before the unplug may still have been waiting
            frame = await src.next_frame(3.0)
        assert src.reconnects == 1 and src.opens == 2 and src.state == "ok"
        assert len(FakeV4l2Capture.instances) == 2 and FakeV4l2Capture.instances[0].released
        assert frame.seq > 0


async def test_frozen_buffer_is_not_a_new_frame_and_triggers_reconnect(node: Path) -> None:
    async with source(node, max_frame_age_s=0.1) as src:
        first = await src.next_frame(2.0)
        FakeV4l2Capture.instances[0].frozen = True  # read() "succeeds" with the old buffer
        frames_before = src.frames
        await asyncio.sleep(0.15)
        assert src.frames <= frames_before + 1
        assert src.state in ("stale", "reconnecting", "ok")
        again = await src.next_frame(3.0)  # from the reopened capture
        assert again.seq > first.seq and src.reconnects >= 1


def test_video_index_resolves_udev_links(tmp_path: Path) -> None:
    link = tmp_path / "robotd-camera"
    link.symlink_to("/dev/video3")
    assert video_index(str(link)) == 3
    assert video_index("/dev/video12") == 12
    assert video_index(str(tmp_path)) is None


async def test_falls_back_to_the_index_when_a_build_cannot_open_by_name(
    node: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import robotd.sensors.camera.v4l2 as v4l2

    monkeypatch.setattr(v4l2, "video_index", lambda device: 7)
    opened: list[object] = []

    def index_only(dev, api: int) -> FakeV4l2Capture:
        cap = FakeV4l2Capture(str(node), api)
        cap.opened = isinstance(dev, int)  # this build refuses paths
        opened.append(dev)
        return cap

    async with V4l2FrameSource(str(node), capture_factory=index_only) as src:
        await src.next_frame(2.0)
    assert opened == [str(node), 7]
    assert FakeV4l2Capture.instances[0].released


HW_DEVICE = os.environ.get("ROBOTD_TEST_CAMERA", "/dev/video0")


@pytest.mark.hardware
@pytest.mark.skipif(
    not os.path.exists(HW_DEVICE), reason=f"no camera at {HW_DEVICE} (set ROBOTD_TEST_CAMERA)"
)
async def test_real_camera_delivers_frames() -> None:
    async with V4l2FrameSource(HW_DEVICE) as src:
        frame = await src.next_frame(5.0)
    assert frame.image.shape == (360, 640, 3)


@pytest.mark.parametrize(
    ("kind", "group", "hint"),
    [
        ("camera", "video", "v4l/by-id"),
        ("i2c", "i2c", "modprobe i2c-dev"),
        ("serial", "dialout", "serial/by-id"),
    ],
)
def test_device_errors_name_the_group_and_the_fix(
    tmp_path: Path, kind: str, group: str, hint: str
) -> None:
    import errno as errno_mod

    from robotd.sensors.devices import error_from_oserror

    missing = error_from_oserror(
        str(tmp_path / "nope"), kind, FileNotFoundError(errno_mod.ENOENT, "x")
    )
    assert isinstance(missing, DeviceNotFoundError) and hint in str(missing)
    denied = error_from_oserror(
        str(tmp_path / "nope"), kind, PermissionError(errno_mod.EACCES, "x")
    )
    assert isinstance(denied, DevicePermissionError)
    assert f"usermod -aG {group} $USER" in str(denied) and f"SupplementaryGroups={group}" in str(
        denied
    )
