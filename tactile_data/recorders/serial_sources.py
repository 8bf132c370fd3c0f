"""The serial sources: the WitMotion IMU (its bytes as they come) and the displacement sensor (one
reading per line), through pyserial.

Each read is stamped when it returns (the host clock of :class:`~.source.HostClock`). A port that
vanishes (a pulled cable) ends its source with a one-line failure; the others record on.
"""

from __future__ import annotations

import math
import re
import time
from typing import Any, Protocol

from tactile_data.converters.witmotion_binary import cycle_starts
from tactile_data.converters.witmotion_packets import ACCEL, ANGLE, GYRO, MAG, QUAT, TIME
from tactile_data.recorders.source import HostClock, Source

__all__ = [
    "CycleCounter", "DEFAULT_LINE", "DisplacementSink", "DisplacementSource", "ImuSink", "WitMotionSource",
    "configuration", "open_port", "parse_line",
]

READ_TIMEOUT_S = 0.05  # how often a quiet port looks whether it should stop
COMMAND_GAP_S = 0.1  # the IMU's pause between configuration commands
SETTLE_S = 0.02  # how long a driver may take to push bytes that waited into the queue once it is flushed
# WitMotion's return rates (register 0x03, RRATE) and output content bits (register 0x02, RSW).
RATE_CODES = {0.2: 0x01, 0.5: 0x02, 1: 0x03, 2: 0x04, 5: 0x05, 10: 0x06, 20: 0x07, 50: 0x08, 100: 0x09, 200: 0x0B}
CONTENT_BITS = {TIME: 0, ACCEL: 1, GYRO: 2, ANGLE: 3, MAG: 4, QUAT: 9}
UNLOCK = bytes.fromhex("FFAA6988B5")
# A displacement line: a number in mm, optionally followed by "mm"; a regex of one group replaces it.
DEFAULT_LINE = r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(?:mm)?\s*$"
LINE_END = re.compile(rb"[\r\n]")


class ImuSink(Protocol):
    """Where the IMU's bytes go, with the time the last of them arrived."""

    def add(self, data: bytes, t_ns: int) -> None: ...

    def idle(self) -> None:
        """Called when the port is quiet (fsyncs what is due)."""

    def set_aside(self) -> None:
        """Keeps bytes that hold no WitMotion cycle away from what ``convert`` reads as the IMU."""

    def close(self) -> None: ...


class DisplacementSink(Protocol):
    """Where the displacement readings go."""

    def add(self, t_ns: int, mm: float) -> None: ...

    def idle(self) -> None:
        """Called when the port is quiet (fsyncs what is due)."""

    def close(self) -> None: ...


def _command(register: int, value: int) -> bytes:
    return bytes([0xFF, 0xAA, register, value & 0xFF, value >> 8])


def configuration(rate_hz: float) -> list[bytes]:
    """The vendor commands that set a BWT901CL's output: unlock, content (time, acceleration,
    angular rate, angles, magnetometer, quaternion), return rate, save.

    Raises:
        ValueError: The IMU has no such rate.
    """
    if rate_hz not in RATE_CODES:
        raise ValueError(f"the IMU's rates are {', '.join(f'{r:g}' for r in RATE_CODES)} Hz, not {rate_hz:g}")
    content = sum(1 << bit for bit in CONTENT_BITS.values())
    return [UNLOCK, _command(0x02, content), _command(0x03, RATE_CODES[rate_hz]), _command(0x00, 0)]


def open_port(port: str, baud: int) -> Any:
    """Opens a serial port (a device path, or a pyserial URL) for reading with a short timeout.

    Raises:
        OSError: It cannot be opened (one line naming it).
    """
    try:
        import serial
    except ImportError:
        raise OSError("serial ports need pyserial: pip install 'tactile-data[record]'") from None
    try:
        return serial.serial_for_url(port, baudrate=baud, timeout=READ_TIMEOUT_S)
    except (serial.SerialException, ValueError) as error:
        raise OSError(f"{port}: cannot open the serial port ({error})") from None


class _SerialSource(Source):
    """A source reading a serial port until stopped, each read stamped on arrival; ``sink`` is
    told when the port is quiet, and closed with the source."""

    def __init__(self, name: str, clock: HostClock, port: str, baud: int, sink: ImuSink | DisplacementSink) -> None:
        super().__init__(name, clock)
        self.port, self.baud, self._sink = port, baud, sink
        self._serial: Any = None

    def open(self) -> None:
        self._serial = open_port(self.port, self.baud)
        self.prepare(self._serial)

    def record(self) -> None:
        import serial

        self._discard_waiting()
        self.started(self.clock.now())
        while not self.stopping:
            try:
                data = self._serial.read(max(1, self._serial.in_waiting))
            except (serial.SerialException, OSError) as error:
                raise OSError(f"{self.port}: the serial port vanished ({error})") from None
            if data:
                self.received(data, self.clock.now())
            else:  # a quiet port: what came before it still reaches the disk within the second
                self.idle()

    def _discard_waiting(self) -> None:
        """Drops the bytes that waited for the trial to start (they have no arrival time): the
        kernel's queue, and what the driver's own buffers (a pty's, a USB adapter's) push into it
        just after, so that they are not timed as if they came at the first read."""
        self._serial.reset_input_buffer()
        time.sleep(SETTLE_S)
        self._serial.reset_input_buffer()

    def prepare(self, port: Any) -> None:
        """Called once the port is open, before the trial starts."""

    def started(self, t_ns: int) -> None:
        """Called when reading begins (every byte read arrived after ``t_ns``)."""

    def received(self, data: bytes, t_ns: int) -> None:
        raise NotImplementedError

    def idle(self) -> None:
        """Called when a read found nothing."""
        self._sink.idle()

    def release(self) -> None:
        if self._serial is not None:
            self._serial.close()
            self._serial = None

    def close(self) -> None:
        try:
            self.release()
        finally:
            self._sink.close()


class CycleCounter:
    """Counts WitMotion update cycles as bytes arrive, cut as the converter cuts them, and the
    packets of a known type whose checksum fails, for the status line. The bytes from the last
    cycle's start are kept (that cycle may not be whole yet)."""

    MAX_TAIL = 4096  # bytes kept while no cycle starts: garbage is not held without end

    def __init__(self) -> None:
        self._tail = b""
        self.cycles = 0
        self.bad = 0

    def feed(self, data: bytes) -> None:
        buffer = self._tail + data
        starts, _ = cycle_starts(buffer)
        if len(starts) < 2:
            self._tail = buffer[-self.MAX_TAIL:]
            return
        whole = int(starts[-1])
        self.cycles += len(starts) - 1
        self.bad += cycle_starts(buffer[:whole])[1]
        self._tail = buffer[whole:]


class WitMotionSource(_SerialSource):
    """The IMU: configured with the vendor commands (unless ``configure`` is false), its bytes
    handed to ``sink`` as they come."""

    stamps_are_sample_times = False

    def __init__(self, sink: ImuSink, clock: HostClock, port: str, baud: int = 115200, *, rate_hz: float = 100.0,
                 configure: bool = True) -> None:
        super().__init__("imu", clock, port, baud, sink)
        self.sink, self.rate_hz, self.configure = sink, rate_hz, configure
        self.commands = configuration(rate_hz) if configure else []
        self.counter = CycleCounter()
        self.bytes = 0

    def prepare(self, port: Any) -> None:
        for command in self.commands:  # before the trial starts: the IMU's first samples are recorded
            port.write(command)
            port.flush()
            time.sleep(COMMAND_GAP_S)

    def received(self, data: bytes, t_ns: int) -> None:
        self.sink.add(data, t_ns)
        self.bytes += len(data)
        before = self.counter.cycles
        self.counter.feed(data)
        self.stats.stored(t_ns, self.counter.cycles - before)
        self.stats.dropped = self.counter.bad

    def close(self) -> None:
        try:
            super().close()
        finally:
            if self.bytes and not self.counter.cycles:  # not a WitMotion stream at this baud rate
                self.failure = self.failure or (f"{self.port}: no WitMotion update cycle in {self.bytes} bytes "
                                                "(another baud rate or device?); they are set aside")
                self.sink.set_aside()


def parse_line(line: bytes, pattern: re.Pattern[str]) -> float | None:
    """The reading of one displacement line (its first group, in mm), ``None`` for a line that
    is not one (not text, no match, not a finite number)."""
    try:
        match = pattern.search(line.decode("ascii").strip("\r"))
        number = match.group(1) if match else None
        value = float(number.replace(",", ".")) if number is not None else math.nan
    except (UnicodeDecodeError, ValueError, IndexError):
        return None
    return value if math.isfinite(value) else None


class DisplacementSource(_SerialSource):
    """The displacement sensor: one reading per line, handed to ``sink``. A line is a reading only
    when it arrived whole after a line end: the bytes before the first line end (reading began
    inside a line) and a run longer than :data:`MAX_LINE` are no reading (the second counted as
    dropped, as are lines that do not parse). A read holding several lines times each line end by
    its byte position between this read's arrival and the previous one's, as ``convert`` times
    the IMU's cycles through ``imu.bin.times.csv``."""

    MAX_LINE = 256  # a longer run without a newline is not a reading

    def __init__(self, sink: DisplacementSink, clock: HostClock, port: str, baud: int = 9600, *,
                 line: str = DEFAULT_LINE) -> None:
        super().__init__("displacement", clock, port, baud, sink)
        self.sink = sink
        self.pattern = re.compile(line)
        if self.pattern.groups < 1:
            raise ValueError(f"the displacement line pattern {line!r} needs a group around the number")
        self._partial = b""
        self._in_step = False  # a line end was seen since reading began or a run was cut
        self._arrival: tuple[int, int] | None = None  # (offset of the last byte read, its arrival) so far
        self._size = 0  # bytes read so far

    def started(self, t_ns: int) -> None:
        self._arrival = (self._size - 1, t_ns)

    def received(self, data: bytes, t_ns: int) -> None:
        buffer, first = self._partial + data, self._size - len(self._partial)  # buffer[0]'s offset
        before, then = self._arrival or (self._size - 1, t_ns)  # no earlier arrival: all at this one
        last = self._size + len(data) - 1
        begin = 0
        for end in (match.start() for match in LINE_END.finditer(buffer)):  # CR, LF or CRLF
            at = then + (t_ns - then) * (first + end - before) // (last - before)
            self._line(buffer[begin:end], at)
            begin = end + 1
        self._partial = buffer[begin:]
        self._size, self._arrival = last + 1, (last, t_ns)
        if len(self._partial) > self.MAX_LINE:  # no reading, however it ends
            self._partial, self._in_step = b"", False
            self.stats.dropped += 1

    def _line(self, line: bytes, t_ns: int) -> None:
        whole, self._in_step = self._in_step, True
        if not whole or not line.strip():
            return
        value = parse_line(line, self.pattern) if len(line) <= self.MAX_LINE else None
        if value is None:
            self.stats.dropped += 1
            return
        self.sink.add(t_ns, value)
        self.stats.stored(t_ns)
