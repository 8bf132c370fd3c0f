"""One live trial: its folder in the raw layout (CONTRACT §3), ``trial.json``, the sources, the
phase marks and the stop.

``trial.json`` says ``"interrupted": true`` from before the first byte is recorded and false only
once every source has stopped and closed its files cleanly (a signal, a crash or a kill leaves it
true: ``convert`` then keeps what decodes and says so). It also keeps the recording's clock (the
monotonic reading and epoch time it was mapped to) and what each source was and how it ended.
Every device is opened before the trial's folder is made: one that cannot be opened creates nothing.
"""

from __future__ import annotations

import json
import re
import shutil
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

from tactile_data import __version__
from tactile_data.atomic import atomic_path, signals_deferred
from tactile_data.converters.exo_recorded import recorded_name
from tactile_data.episode import LABELS, PHASES, Episode
from tactile_data.formats.mcap_episode import rewrite_mcap_episode
from tactile_data.recorders.camera import CameraSource, FrameSink
from tactile_data.recorders.mcap_sink import McapSink
from tactile_data.recorders.raw import RawDisplacement, RawFrames, RawImu
from tactile_data.recorders.serial_sources import (
    DEFAULT_LINE,
    DisplacementSink,
    DisplacementSource,
    ImuSink,
    WitMotionSource,
    configuration,
)
from tactile_data.recorders.source import HostClock, Source, failure_line

__all__ = ["FORMATS", "Port", "RecordError", "TrialRecorder", "TrialSetup", "parse_port"]

FORMATS = ("raw", "mcap")
# How long a thread may hold the GIL while another waits for it (Python's default: 5 ms). The MCAP
# writer thread's bursts (messages, chunks) made the sources wait that long to stamp a read
# (benchmarks/record.py --format mcap: 5-21 ms at the worst, under 4-5 ms with this).
SWITCH_INTERVAL_S = 0.0005


class RecordError(ValueError):
    """A trial that cannot be recorded as asked (one line)."""


@dataclass(frozen=True)
class Port:
    """A serial port and its baud rate."""

    path: str
    baud: int


def parse_port(text: str, default_baud: int) -> Port:
    """``PORT[@BAUD]`` (``/dev/ttyUSB0@115200``).

    Raises:
        ValueError: The baud rate is not a positive integer.
    """
    path, at, baud = text.rpartition("@") if "@" in text else (text, "", "")
    if at and not (baud.isdigit() and int(baud) > 0):
        raise ValueError(f"{text}: the baud rate after @ must be a positive integer")
    return Port(path, int(baud) if at else default_baud)


@dataclass(frozen=True)
class TrialSetup:
    """What one trial records (the ``record`` command's options)."""

    session: Path
    trial: str
    cameras: Sequence[str] = ()
    imu: Port | None = None
    imu_rate_hz: float = 100.0
    configure_imu: bool = True
    displacement: Port | None = None
    displacement_line: str = DEFAULT_LINE
    object: str | None = None
    label: str | None = None
    operator: str | None = None
    format: str = "raw"  # or "mcap": straight into an MCAP episode

    def check(self) -> None:
        """Raises :class:`RecordError` for a setup that cannot record, before anything is created."""
        if self.format not in FORMATS:
            raise RecordError(f"--format {self.format!r}: {' or '.join(FORMATS)}")
        if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", self.trial):
            raise RecordError(f"--trial {self.trial!r}: a trial name is letters, digits, '_', '-' and '.'")
        if not (self.cameras or self.imu or self.displacement):
            raise RecordError("nothing to record: give --camera, with --imu and --displacement as the trial has them")
        if not self.cameras:  # whatever record writes, convert reads: an exo trial has tactip_0
            raise RecordError("--camera is needed: every trial has its tactile camera (convert refuses one without "
                              "tactip_0)")
        if self.label not in (None, *LABELS):
            raise RecordError(f"--label {self.label!r}: stable or unstable")
        if self.imu is not None and self.configure_imu:
            try:
                configuration(self.imu_rate_hz)
            except ValueError as error:
                raise RecordError(f"--imu-rate: {error}") from None
        try:
            if re.compile(self.displacement_line).groups < 1:
                raise RecordError("--displacement-format needs a group around the number, e.g. '^([0-9.]+)'")
        except re.error as error:
            raise RecordError(f"--displacement-format: not a regular expression ({error})") from None
        for option, port in (("--imu", self.imu), ("--displacement", self.displacement)):
            if port is not None and "://" not in port.path:  # a device path, not a pyserial URL
                if not Path(port.path).exists():
                    raise RecordError(f"{option} {port.path}: no such serial port")
                if not Path(port.path).is_char_device():  # opening a FIFO would wait for a writer forever
                    raise RecordError(f"{option} {port.path}: not a serial device")
        for camera in self.cameras:
            path = Path(camera)
            if not camera.isdigit() and not path.exists():
                raise RecordError(f"--camera {camera}: no such camera device or video file")
            if not camera.isdigit() and not (path.is_file() or path.is_char_device()):
                raise RecordError(f"--camera {camera}: not a camera device or a video file (a FIFO or folder "
                                  "is never read)")
        above = next(path for path in (self.session, *self.session.parents) if path.exists())
        if not above.is_dir():
            raise RecordError(f"{above}: not a folder (SESSION is the folder that trials are recorded into)")
        if (self.session / self.trial).exists():
            raise RecordError(f"{self.session / self.trial}: exists (a recorded trial is never replaced: "
                              "choose another --trial)")


@dataclass
class TrialRecorder:
    """Records one trial (see the module docstring): :meth:`open` (else :meth:`start` opens), :meth:`start`,
    :meth:`mark`, :meth:`stop`."""

    setup: TrialSetup
    folder: Path = field(init=False)
    clock: HostClock = field(init=False)
    sources: list[Source] = field(init=False, default_factory=list)
    marks: dict[str, int] = field(init=False, default_factory=dict)
    started_ns: int = field(init=False, default=0)
    meta: dict[str, Any] = field(init=False, default_factory=dict)
    sink: McapSink | None = field(init=False, default=None)
    episode: Episode | None = field(init=False, default=None)  # --format mcap: what the file says
    _switch_interval: float = field(init=False, default=0.005)

    def open(self) -> None:
        """Checks the setup and opens every device (an IMU is configured): nothing is created yet,
        and a device that cannot be opened creates nothing.

        Raises:
            RecordError: The setup cannot record, or a device cannot be opened.
        """
        self.setup.check()
        self.folder = self.setup.session / self.setup.trial
        self.clock = HostClock.start()
        try:
            self.sources = self._sources()
            self._open()
        except OSError as error:
            raise RecordError(failure_line(error)) from None

    def start(self) -> None:
        """Opens every device (unless :meth:`open` did), then creates the trial folder and
        ``trial.json`` (interrupted) and starts every source.

        Raises:
            RecordError: The setup cannot record, a device cannot be opened, or the trial folder
                cannot be made or exists (made by another run).
        """
        if not self.sources:
            self.open()
        try:
            self._make_folder()
        except BaseException:
            self.release()
            raise
        try:
            self.started_ns = self.clock.now()
            self.meta = self._first_meta()
            self._write_meta()
            if self.sink is not None:
                self.sink.start()
        except BaseException:
            shutil.rmtree(self.folder)  # only what was just made: nothing was recorded
            self.release()
            raise
        self._switch_interval = sys.getswitchinterval()
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        for source in self.sources:
            source.start()

    def _open(self) -> None:
        """Opens every source's device (the ones opened are closed again when one fails)."""
        try:
            for source in self.sources:
                source.open()
        except BaseException:
            self.release()
            raise

    def release(self) -> None:
        """Closes the devices of a trial that does not start."""
        for source in self.sources:
            source.release()

    def _make_folder(self) -> None:
        session, folder = self.setup.session, self.folder
        try:
            session.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise RecordError(f"{session}: cannot make the session folder ({error.strerror or error})") from None
        try:
            folder.mkdir()  # atomic: of two recorders of one trial, one gets it
        except FileExistsError:
            raise RecordError(f"{folder}: exists (another recorder made it)") from None
        except OSError as error:
            raise RecordError(f"{folder}: cannot make the trial folder ({error.strerror or error})") from None

    def _first_meta(self) -> dict[str, Any]:
        setup = self.setup
        meta: dict[str, Any] = {k: v for k, v in {"object": setup.object, "label": setup.label,
                                                  "operator": setup.operator}.items() if v is not None}
        meta.update(start_time_ns=self.started_ns, interrupted=True, recorder={
            "version": __version__, "clock": {"monotonic_ns": self.clock.monotonic_ns, "epoch_ns": self.clock.epoch_ns},
            "sources": self._described()})
        if setup.imu is not None:
            meta["imu_rate_hz"] = setup.imu_rate_hz
        return meta

    def _sources(self) -> list[Source]:
        setup, folder, clock = self.setup, self.folder, self.clock
        frames: Callable[[int], FrameSink]
        imu: Callable[[], ImuSink]
        displacement: Callable[[], DisplacementSink]
        if setup.format == "mcap":
            self.sink = sink = McapSink(folder / recorded_name(folder), clock,
                                        imu_rate_hz=setup.imu_rate_hz if setup.imu else None)
            frames, imu, displacement = sink.frames, sink.imu, sink.displacement
        else:
            frames, imu, displacement = (partial(RawFrames, folder), partial(RawImu, folder),
                                         partial(RawDisplacement, folder))
        sources: list[Source] = [CameraSource(frames(k), clock, k, spec) for k, spec in enumerate(setup.cameras)]
        if setup.imu is not None:
            sources.append(WitMotionSource(imu(), clock, setup.imu.path, setup.imu.baud,
                                           rate_hz=setup.imu_rate_hz, configure=setup.configure_imu))
        if setup.displacement is not None:
            sources.append(DisplacementSource(displacement(), clock, setup.displacement.path,
                                              setup.displacement.baud, line=setup.displacement_line))
        return sources

    def _described(self) -> dict[str, Any]:
        setup = self.setup
        described: dict[str, Any] = {f"tactip_{k}": spec for k, spec in enumerate(setup.cameras)}
        if setup.imu is not None:
            described["imu"] = {"port": setup.imu.path, "baud": setup.imu.baud, "configured": setup.configure_imu}
        if setup.displacement is not None:
            described["displacement"] = {"port": setup.displacement.path, "baud": setup.displacement.baud,
                                         "line": setup.displacement_line}
        return described

    def _write_meta(self) -> None:
        self._write_json("trial.json", self.meta, indent=2)

    def _write_json(self, name: str, value: Any, indent: int | None = None) -> None:
        with atomic_path(self.folder / name) as tmp:
            tmp.write_text(json.dumps(value, indent=indent) + "\n", encoding="utf-8")

    @property
    def elapsed_s(self) -> float:
        return (self.clock.now() - self.started_ns) / 1e9

    @property
    def running(self) -> bool:
        """Whether any source still records."""
        return any(source.is_alive() for source in self.sources)

    def mark(self, phase: str) -> None:
        """Marks the start of a phase now (a key press)."""
        self.marks[phase] = self.clock.now()

    def status(self, *, average: bool = False) -> str:
        """``3.2 s | tactip_0 30.0/s | imu 100.0/s, 1 dropped | ...``: rates since the previous
        status line (``average``: since the start)."""
        elapsed = max(self.elapsed_s, 1e-9)
        marks = "".join(f" | {phase} at {(t - self.started_ns) / 1e9:.1f} s" for phase, t in self.marks.items())
        failed = f" | FAILED: {self.sink.failure}" if self.sink is not None and self.sink.failure else ""
        sources = " | ".join(source.status(elapsed, average=average) for source in self.sources)
        return f"{elapsed:.1f} s | {sources}{marks}{failed}"

    def stop(self, *, clean: bool = True) -> dict[str, str]:
        """Stops every source and waits for it to close its files; writes ``phases.json`` from
        the marks and the final ``trial.json`` (interrupted false when ``clean``). Returns the
        failures, each one line: source (or file) -> what failed."""
        with signals_deferred():  # a second Ctrl-C does not cut the files short
            for source in self.sources:
                source.stop()
            for source in self.sources:
                source.join()
            failures = {s.source: s.failure for s in self.sources if s.failure}
            phases = self._phases()
            if phases:
                self._saved(failures, "phases.json", partial(self._write_json, "phases.json", phases))
            self.meta["recorder"]["ended"] = {s.source: s.failure or ("ended" if s.finished else "stopped")
                                              for s in self.sources}
            if self.sink is not None:  # the episode file complete before trial.json says so
                clean = self._finish_episode(phases, failures, clean=clean)
            self.meta["interrupted"] = not clean
            if not self._saved(failures, "trial.json", self._write_meta):
                failures["trial.json"] += " (it still says the trial was interrupted)"
            sys.setswitchinterval(self._switch_interval)
        return self._explained(failures)

    def _finish_episode(self, phases: dict[str, list[int]], failures: dict[str, str], *, clean: bool) -> bool:
        """Completes the episode file; tells whether the trial is still clean."""
        assert self.sink is not None
        self.meta["interrupted"] = not clean
        self.episode = Episode(self.setup.trial, "exo", object=self.setup.object, label=self.meta.get("label"),
                               meta=dict(self.meta), phases={p: (a, b) for p, (a, b) in phases.items()},
                               phases_method="manual" if phases else None)
        try:
            self.sink.finish(self.episode)
        except (OSError, ValueError) as error:
            failures["mcap"] = self.meta["recorder"]["ended"]["mcap"] = failure_line(error)
            return False
        return clean

    @staticmethod
    def _saved(failures: dict[str, str], name: str, write: Callable[[], None]) -> bool:
        """Runs ``write``; a failure (a full disk) goes into ``failures`` under ``name``."""
        try:
            write()
        except (OSError, ValueError) as error:  # a full disk; an episode file that no longer reads
            failures[name] = failure_line(error)
            return False
        return True

    def _explained(self, failures: dict[str, str]) -> dict[str, str]:
        """A source's failure says whether the other sources recorded on (into files that took them)."""
        recording = [s.source for s in self.sources if not s.failure]
        on = " (the other sources recorded on)" if recording and "mcap" not in failures else ""
        names = {s.source for s in self.sources}
        return {name: text + on if name in names else text for name, text in failures.items()}

    def set_label(self, label: str) -> dict[str, str]:
        """Sets the label of a stopped trial (asked at the end); returns the failures (file -> one line)."""
        self.meta["label"] = label
        failures: dict[str, str] = {}
        if self.sink is not None and self.episode is not None and not self.meta["interrupted"]:
            self.episode.label = label
            self.episode.meta["label"] = label
            self._saved(failures, "mcap", partial(rewrite_mcap_episode, self.sink.path, self.episode))
        self._saved(failures, "trial.json", self._write_meta)
        return failures

    def _phases(self) -> dict[str, list[int]]:
        """The marked phases: approach from its mark (else the start) to the grasp mark, grasp
        from its mark to the lift mark, lift from its mark to the last sample (of the sources
        whose samples keep their stamps: an IMU sample is timed before its read's arrival, and
        a lift past the recording's end would fail the trial). A phase whose end is not marked,
        or a mark out of order, is left to the automatic segmentation."""
        lasts = [s.stats.last_ns for s in self.sources if s.stats.last_ns is not None and s.stamps_are_sample_times]
        onsets: dict[str, int] = {}
        for phase in PHASES:  # in order: a mark not after the previous one is dropped
            t = self.marks.get(phase, self.started_ns if phase == "approach" else None)
            if t is not None and all(t > earlier for earlier in onsets.values()):
                onsets[phase] = t
        ends = {"approach": onsets.get("grasp"), "grasp": onsets.get("lift"), "lift": max(lasts, default=None)}
        return {phase: [start, end] for phase, start in onsets.items()
                if (end := ends[phase]) is not None and start < end and self.marks}
