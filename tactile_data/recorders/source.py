"""What every live source shares: one host clock, a thread of its own, counts for the status
line, and a failure that stops only this source."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from tactile_data.errors import reason

__all__ = ["HostClock", "Source", "SourceStats", "failure_line"]


@dataclass(frozen=True)
class HostClock:
    """The one clock of a recording: the monotonic clock (steady, never stepped), mapped once to
    nanoseconds since the epoch when the recording starts."""

    monotonic_ns: int
    epoch_ns: int

    @classmethod
    def start(cls) -> HostClock:
        return cls(time.monotonic_ns(), time.time_ns())

    def now(self) -> int:
        """Now, in epoch ns."""
        return self.at(time.monotonic_ns())

    def at(self, monotonic_ns: int) -> int:
        """A ``time.monotonic_ns()`` reading in epoch ns."""
        return self.epoch_ns + monotonic_ns - self.monotonic_ns


@dataclass
class SourceStats:
    """What the status line shows of a source: samples stored, the last stamp, and what was
    dropped (bad packets, unreadable lines)."""

    samples: int = 0
    dropped: int = 0
    last_ns: int | None = None
    lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def stored(self, t_ns: int, count: int = 1) -> None:
        with self.lock:
            self.samples += count
            self.last_ns = t_ns


def failure_line(error: BaseException, path: Path | None = None) -> str:
    """What failed, in one line naming the file (the error's, else ``path``) once: an OS error
    as its reason, without the errno prefix."""
    if isinstance(error, OSError) and error.strerror:
        where, text = error.filename or path, str(error.strerror)
    else:
        where, text = path, reason(error)
    return f"{where}: {text}" if where is not None and not text.startswith(str(where)) else text


class Source(threading.Thread):
    """A source recording in its own thread until :meth:`stop`; :meth:`record` is its loop.

    Its device is opened by :meth:`open`, before the trial's folder is made (a device that cannot
    be opened creates nothing). An exception in the loop ends this source only: it becomes
    :attr:`failure` (one line), the files are closed with what they hold, and the other sources go on.
    """

    # Whether a stored sample's time is the stamp this source took (frames, readings); the IMU's
    # reads are stamped on arrival, its samples timed later from them, a little earlier.
    stamps_are_sample_times = True

    def __init__(self, name: str, clock: HostClock) -> None:
        super().__init__(name=f"record {name}", daemon=True)
        self.source = name
        self.clock = clock
        self.stats = SourceStats()
        self.failure: str | None = None
        self.finished = False  # ended by itself (a replayed video's end), not stopped
        self._halt = threading.Event()
        self._last_status = (0.0, 0)  # (elapsed s, samples) at the previous status line

    def stop(self) -> None:
        self._halt.set()

    @property
    def stopping(self) -> bool:
        return self._halt.is_set()

    def run(self) -> None:
        try:
            self.record()
        except Exception as error:  # noqa: BLE001 - reported on the status line and at the end
            self.failure = failure_line(error)
        try:
            self.close()
        except Exception as error:  # noqa: BLE001 - closing after a full disk fails again: the first cause stays
            self.failure = self.failure or failure_line(error)

    def open(self) -> None:
        """Opens the device (in the caller's thread, before :meth:`start`).

        Raises:
            OSError: It cannot be opened (one line naming it).
        """

    def record(self) -> None:
        raise NotImplementedError

    def release(self) -> None:
        """Closes the device (again: nothing); for a source that never started, too."""

    def close(self) -> None:
        """Closes the source's files and device (called once the loop has ended)."""
        self.release()

    def status(self, elapsed_s: float, *, average: bool = False) -> str:
        """``imu 100.0/s, 2 dropped`` (and ``FAILED: ...`` once it failed): the rate since the
        previous status, so that a source that stalls shows 0 at once (``average``: since the start)."""
        then_s, then_samples = (0.0, 0) if average else self._last_status
        samples = self.stats.samples
        rate = (samples - then_samples) / (elapsed_s - then_s) if elapsed_s > then_s else 0.0
        self._last_status = (elapsed_s, samples)
        text = f"{self.source} {rate:.1f}/s"
        if self.stats.dropped:
            text += f", {self.stats.dropped} dropped"
        if self.failure:
            text += f", FAILED: {self.failure}"
        elif self.finished:
            text += ", ended"
        return text
