"""Fake devices for the recorder's tests and benchmark: a WitMotion IMU and a displacement sensor on
pseudo-terminals, sending real packets and lines at their real rates, and a video file as camera.

Each device keeps the monotonic time at which it sent each sample, so that what the recorder
stamped can be compared with the truth; an ``event_at`` (monotonic ns) makes it send a spike
there (the shared event of the alignment benchmark). Each sample carries a code (its index modulo
:attr:`FakeSerialDevice.PERIOD`), so that what a recording kept can be matched to what was sent.
"""

from __future__ import annotations

import errno
import os
import pty
import select
import threading
import time
import tty
from pathlib import Path

import numpy as np
import pandas as pd

from tactile_data.converters.witmotion_packets import G, encode_imu_bin
from tactile_data.opencv import cv2

EVENT_G = 8.0  # the spike's vertical acceleration, in g
EVENT_MM = 5.0  # the spike's opening


class FakeSerialDevice(threading.Thread):
    """A device on a pseudo-terminal (raw mode): :attr:`port` is what the recorder opens.
    :meth:`unplug` closes it mid-trial, as a pulled cable does."""

    def __init__(self, rate_hz: float, *, event_at: int | None = None) -> None:
        super().__init__(daemon=True)
        self.master, self._slave = pty.openpty()
        tty.setraw(self._slave)  # bytes as they are: no echo, no CR/LF translation
        os.set_blocking(self.master, False)
        self.port = os.ttyname(self._slave)
        self.rate_hz, self.event_at = rate_hz, event_at
        self.sent_ns: list[int] = []  # monotonic ns at which sample k was written
        self.event_index: int | None = None
        self.received = bytearray()
        self._halt = threading.Event()

    PERIOD = 1000  # a sample's code is its index k modulo this

    def payload(self, k: int, event: bool) -> bytes:
        raise NotImplementedError

    @staticmethod
    def codes(samples: pd.DataFrame) -> np.ndarray:
        """The codes of recorded samples (the device's stream, as read back)."""
        raise NotImplementedError

    def indices(self, samples: pd.DataFrame, stamps_ns: np.ndarray) -> np.ndarray:
        """The index k of each recorded sample, from its code and its stamp (monotonic ns): of the
        samples sent with that code, the one sent nearest that time."""
        sent = np.asarray(self.sent_ns, np.int64)
        codes = self.codes(samples)[:, None]
        candidates = codes + self.PERIOD * np.arange(len(sent) // self.PERIOD + 1)
        inside = candidates < len(sent)
        distance = np.where(inside, np.abs(sent[np.where(inside, candidates, 0)] - np.asarray(stamps_ns)[:, None]),
                            np.iinfo(np.int64).max)
        return candidates[np.arange(len(candidates)), distance.argmin(axis=1)]

    def run(self) -> None:
        start, k, grid = time.monotonic_ns(), 0, 0
        while not self._halt.is_set():
            due = start + round(grid * 1e9 / self.rate_hz)
            event = self.event_at is not None and self.event_index is None and due >= self.event_at
            if event and self.event_at is not None:  # an extra sample, sent exactly when the event happens
                due = self.event_at
            data = self.payload(k, event)  # made before it is due: sent on time
            while (left := due - time.monotonic_ns()) > 0 and not self._halt.is_set():
                self._read(min(left / 1e9, 0.01))
            try:
                os.write(self.master, data)
            except BlockingIOError:
                pass  # nobody reads the port yet: the sample is lost, as on a real line
            except OSError as error:
                if error.errno in (errno.EBADF, errno.EIO):
                    return
                raise
            self.sent_ns.append(time.monotonic_ns())
            if event:
                self.event_index = k
            else:
                grid += 1
            k += 1

    def _read(self, timeout_s: float) -> None:
        try:
            if select.select([self.master], [], [], timeout_s)[0]:
                self.received += os.read(self.master, 4096)
        except OSError:
            self._halt.wait(timeout_s)

    def stop(self) -> None:
        self._halt.set()
        self.join()
        for fd in (self.master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass

    def unplug(self) -> None:
        """The cable is pulled: the port goes away under the recorder."""
        self._halt.set()
        self.join()
        os.close(self.master)
        os.close(self._slave)
        self.master = self._slave = -1


class FakeWitMotion(FakeSerialDevice):
    """A BWT901CL at rest (gravity on z), one update cycle (chip time, acceleration, angular rate,
    angles, magnetometer, quaternion: 66 bytes) per sample; the event is a vertical knock. The
    cycles are encoded ahead (:data:`AHEAD` of them, then repeated): sending one costs nothing.
    The yaw is the code: ``angle_z_deg = code / 10 - 50``."""

    AHEAD = FakeSerialDevice.PERIOD

    def __init__(self, rate_hz: float, *, event_at: int | None = None) -> None:
        super().__init__(rate_hz, event_at=event_at)
        n = self.AHEAD + 1
        rng = np.random.default_rng(0)
        samples = pd.DataFrame({
            "t_ns": time.time_ns() + np.arange(n) * round(1e9 / rate_hz),
            "linear_acceleration_x": rng.normal(0, 0.05, n), "linear_acceleration_y": rng.normal(0, 0.05, n),
            "linear_acceleration_z": np.r_[np.full(n - 1, G), G * EVENT_G], "temperature_c": 24.0,
            **{f"angular_velocity_{a}": 0.0 for a in "xyz"}, "angle_x_deg": 0.0, "angle_y_deg": 0.0,
            "angle_z_deg": np.arange(n) / 10 - 50,
            "magnetic_x": 100.0, "magnetic_y": 0.0, "magnetic_z": -300.0,
            **{f"orientation_{a}": 0.0 for a in "xyz"}, "orientation_w": 1.0,
        })
        data, starts = encode_imu_bin(samples)
        ends = [*starts[1:], len(data)]
        self._cycles = [data[a:b] for a, b in zip(starts, ends)]

    def payload(self, k: int, event: bool) -> bytes:
        return self._cycles[-1] if event else self._cycles[k % self.AHEAD]

    @staticmethod
    def codes(samples: pd.DataFrame) -> np.ndarray:
        """The codes of recorded samples (an ``imu`` stream)."""
        return np.round((samples["angle_z_deg"].to_numpy() + 50) * 10).astype(np.int64)


class FakeDisplacement(FakeSerialDevice):
    """A displacement sensor sending ``<mm>\\n``: the opening closes from 80 to 40 mm (in steps of a
    tenth of a mm; the digits after them are the code); the event is a jump to :data:`EVENT_MM`."""

    def payload(self, k: int, event: bool) -> bytes:
        mm = EVENT_MM if event else 80.0 - min(k / self.rate_hz, 2.0) * 20.0
        return f"{mm:.1f}{k % self.PERIOD:03d}\n".encode()

    @staticmethod
    def codes(samples: pd.DataFrame) -> np.ndarray:
        """The codes of recorded samples (a ``displacement`` stream, in metres)."""
        return np.round(samples["gripper_opening"].to_numpy() * 1e7).astype(np.int64) % FakeSerialDevice.PERIOD


def camera_video(path: Path, frames: int, *, fps: float = 30.0, width: int = 160, height: int = 120,
                 flash_at: int | None = None, codec: str = "MJPG") -> Path:
    """A video of a moving bar (frame ``flash_at`` white: the shared event), Motion JPEG by default."""
    writer = cv2.VideoWriter(str(path), cv2.CAP_FFMPEG, cv2.VideoWriter.fourcc(*codec), fps, (width, height), True)
    for i in range(frames):
        image = np.full((height, width, 3), 255 if i == flash_at else 40, np.uint8)
        cv2.rectangle(image, (i % width, 0), (i % width + 8, height), (200, 200, 200), -1)
        writer.write(image)
    writer.release()
    return path
