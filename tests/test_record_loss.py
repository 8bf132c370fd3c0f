"""What a killed, interrupted or starved recorder leaves (CONTRACT §7): at most the last second of
every stream, in both formats, whenever the SIGKILL comes; every signal of a shutdown acted on as
the first asked; a full disk reported stream by stream. Real processes, pseudo-terminals, signals
and a tmpfs."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

import tactile_data as td
from recordtools import FakeDisplacement, FakeSerialDevice, FakeWitMotion, camera_video
from tactile_data.atomic import TEMPORARY
from tactile_data.convert import convert
from tactile_data.recorders.source import HostClock

pytest.importorskip("av")
pytest.importorskip("serial")
pytestmark = pytest.mark.realtime

STREAMS = ("tactip_0", "imu", "displacement")


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    return camera_video(tmp_path_factory.mktemp("camera") / "camera.avi", 300)


@dataclass
class Recording:
    """``record SESSION --trial t1`` in a process of its own, from a camera and its own fake IMU and
    displacement sensor (100 Hz each), SIGKILLed ``kill_after_s`` after its trial.json appears."""

    session: Path
    kill_after_s: float
    options: tuple[str, ...]
    devices: dict[str, FakeSerialDevice] = field(default_factory=dict)
    process: subprocess.Popen[str] | None = None
    started: float | None = None  # monotonic s at which trial.json appeared
    killed_ns: int = 0  # monotonic ns

    def start(self, video: Path) -> None:
        self.devices = {"imu": FakeWitMotion(100.0), "displacement": FakeDisplacement(100.0)}
        for device in self.devices.values():
            device.start()
        self.process = subprocess.Popen(
            [sys.executable, "-m", "tactile_data.cli", "record", str(self.session), "--trial", "t1", "--camera",
             str(video), "--imu", self.devices["imu"].port, "--displacement", self.devices["displacement"].port,
             "--duration", "30", *self.options], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)

    @property
    def trial(self) -> Path:
        return self.session / "t1"

    def kill(self) -> None:
        assert self.process is not None
        self.process.send_signal(signal.SIGKILL)
        self.killed_ns = time.monotonic_ns()
        self.process.wait()

    def stop(self) -> None:
        if self.process is not None and self.process.poll() is None:
            self.process.kill()
            self.process.wait()
        for device in self.devices.values():
            device.stop()

    def clock(self) -> HostClock:
        clock = json.loads((self.trial / "trial.json").read_text())["recorder"]["clock"]
        return HostClock(clock["monotonic_ns"], clock["epoch_ns"])


def kill_each_at_its_time(recordings: list[Recording]) -> None:
    """Polls for each trial.json and SIGKILLs each recording its ``kill_after_s`` later."""
    deadline = time.monotonic() + 60
    while any(r.killed_ns == 0 for r in recordings) and time.monotonic() < deadline:
        now = time.monotonic()
        for r in recordings:
            if r.started is None and (r.trial / "trial.json").exists():
                r.started = now
            elif r.started is not None and r.killed_ns == 0 and now >= r.started + r.kill_after_s:
                r.kill()
        time.sleep(0.002)
    assert all(r.killed_ns for r in recordings), "a recording never started"


def assert_lost_under_a_second(recording: Recording, episode: td.Episode) -> None:
    """Every stream holds every sample its device sent from its first kept one on (each sample
    known by its code), up to one sent within a second of the kill."""
    clock = recording.clock()
    for stream in STREAMS:
        samples = episode.stream(stream)
        assert len(samples), f"{stream}: nothing kept (killed after {recording.kill_after_s} s)"
        stamps = samples["t_ns"].to_numpy() - clock.epoch_ns + clock.monotonic_ns  # as the devices' clock
        if stream in recording.devices:
            device = recording.devices[stream]
            sent = device.indices(samples, stamps)
            assert np.all(np.diff(sent) == 1), f"{stream}: samples {sent[:-1][np.diff(sent) != 1]}... missing"
            last_ns = device.sent_ns[sent[-1]]
        else:  # the camera: frames from the first on, the last read when stamped
            assert samples["frame"].tolist() == list(range(len(samples)))
            last_ns = int(stamps.max())
        lost_s = (recording.killed_ns - last_ns) / 1e9
        assert lost_s < 1.0, f"{stream} lost {lost_s:.2f} s (killed after {recording.kill_after_s} s)"


@pytest.mark.parametrize("output", ["raw", "mcap"])
def test_a_recorder_killed_at_any_moment_loses_under_a_second_of_every_stream(tmp_path, video, output):
    """Three recordings at once (on a loaded machine each starves the others), killed 0.6, 1.2 and
    2.5 s after they start: what ``convert`` recovers against what the devices sent."""
    recordings = [Recording(tmp_path / f"at_{after}", after, ("--format", output)) for after in (0.6, 1.2, 2.5)]
    try:
        for recording in recordings:
            recording.start(video)
        kill_each_at_its_time(recordings)
    finally:
        for recording in recordings:
            recording.stop()
    for recording in recordings:
        meta = json.loads((recording.trial / "trial.json").read_text())
        assert meta["interrupted"] is True  # never cleared: the stop did not happen
        out = recording.session.with_name(recording.session.name + "_out")
        assert convert(recording.session, out).failed == []
        episode = td.read_episode(out / "episodes" / "t1.mcap")
        assert_lost_under_a_second(recording, episode)
        notes = [note.text for note in episode.report]
        if output == "mcap":  # the note names the file once, as the trial's other notes do
            assert any(text.startswith("t1.mcap: cut short; ") for text in notes), notes
        else:
            assert len(episode.stream("tactip_0")) == len(np.loadtxt(recording.trial / "tactip_0.frames.csv",
                                                                     skiprows=1, delimiter=",", ndmin=2))


def test_an_mcap_recorder_killed_in_its_finishing_rewrite_leaves_a_trial_that_converts(tmp_path, video):
    recording = Recording(tmp_path / "session", 1.0, ("--format", "mcap"))
    try:
        recording.start(video)
        assert recording.process is not None
        while not (recording.trial / "t1.mcap").exists():
            time.sleep(0.002)
        time.sleep(recording.kill_after_s)
        recording.process.send_signal(signal.SIGINT)  # the stop: the last chunks, the summary, then the rewrite
        while not any(TEMPORARY.fullmatch(name) for name in os.listdir(recording.trial)):
            assert recording.process.poll() is None, "the rewrite was not caught"
        recording.kill()
    finally:
        recording.stop()
    assert any(TEMPORARY.fullmatch(name) for name in os.listdir(recording.trial))  # killed during the rewrite
    assert convert(recording.session, tmp_path / "out").failed == []  # the file was complete: its summary written
    assert_lost_under_a_second(recording, td.read_episode(tmp_path / "out" / "episodes" / "t1.mcap"))


def test_every_signal_of_a_shutdown_is_acted_on_as_the_first_asked(tmp_path, video):
    """Signals 30 ms apart (the later ones arriving while the recorder stops) or all at once (one
    arriving while the handler runs for another): the files are closed whole and the process exits
    as the first signal asked, never killed by a later one, never hung."""
    twice, thrice = (signal.SIGINT, signal.SIGINT), (signal.SIGINT, signal.SIGINT, signal.SIGTERM)
    cases = [("raw", thrice, 0.03, 130, "interrupted"), ("raw", thrice, 0.0, 130, "interrupted"),
             ("mcap", twice, 0.03, 130, "interrupted"),
             ("raw", (signal.SIGTERM, signal.SIGINT, signal.SIGINT), 0.03, 143, "terminated")]
    sessions = [tmp_path / f"case_{k}" for k in range(len(cases))]
    processes = [subprocess.Popen([sys.executable, "-m", "tactile_data.cli", "record", str(session), "--trial", "t1",
                                   "--camera", str(video), "--duration", "30", "--format", output],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
                 for session, (output, *_) in zip(sessions, cases)]
    try:
        for session, process, (_, signals, gap_s, _, _) in zip(sessions, processes, cases):
            while not (session / "t1" / "trial.json").exists():
                assert process.poll() is None, process.stderr.read() if process.stderr else ""
                time.sleep(0.005)
            time.sleep(0.5)
            for signum in signals:
                process.send_signal(signum)
                time.sleep(gap_s)
        ended = [(process.wait(timeout=30), process.stderr.read() if process.stderr else "") for process in processes]
    finally:
        for process in processes:
            process.kill()
    for session, (returncode, stderr), (output, _, _, code, word) in zip(sessions, ended, cases):
        assert (returncode, stderr) == (code, f"error: {word}\n"), output
        meta = json.loads((session / "t1" / "trial.json").read_text())
        assert meta["interrupted"] is True and meta["recorder"]["ended"] == {"tactip_0": "stopped"}
        if output == "mcap":  # finished: its summary and metadata written
            assert td.read_episode(session / "t1" / "t1.mcap").stream("tactip_0")["frame"].iloc[-1] > 0
        assert convert(session, tmp_path / f"{session.name}_out").failed == []


@pytest.fixture
def full_disk(tmp_path):
    """A 4 MB tmpfs holding 60 kB free (mounting needs root: skipped without)."""
    mount = tmp_path / "small"
    mount.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(mount)], capture_output=True).returncode:
        pytest.skip("cannot mount a small tmpfs here")
    try:
        (mount / "filler").write_bytes(b"\0" * (shutil.disk_usage(mount).free - 60_000))
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=False)


@pytest.mark.parametrize("output", ["raw", "mcap"])
def test_a_full_disk_says_which_stream_and_file_failed(tmp_path, full_disk, output):
    video = camera_video(tmp_path / "camera.avi", 150, width=640, height=360)
    imu, displacement = FakeWitMotion(100.0), FakeDisplacement(100.0)
    imu.start(), displacement.start()
    try:
        done = subprocess.run([sys.executable, "-m", "tactile_data.cli", "record", str(full_disk / "session"),
                               "--trial", "t1", "--camera", str(video), "--imu", imu.port, "--displacement",
                               displacement.port, "--duration", "2", "--format", output],
                              capture_output=True, text=True, timeout=60)
    finally:
        imu.stop(), displacement.stop()
    assert done.returncode == 1
    lines = done.stderr.splitlines()
    assert all(line.startswith("warning: ") for line in lines), done.stderr  # one line each, no traceback
    trial = full_disk / "session" / "t1"
    failed = {line.split(": ")[1]: line for line in lines}
    if output == "raw":  # the video is the first to meet it; each source names its file
        assert f"{trial / 'tactip_0.mkv'}: the disk is full" in failed["tactip_0"]
        for source, line in failed.items():
            assert source == "trial.json" or (f"{trial}/" in line and "the disk is full" in line), line
    else:  # while recording, or in the finishing rewrite
        mcap = re.escape(str(trial / "t1.mcap"))
        assert re.search(f"{mcap}(: No space left on device| \\(.* MB free)", failed["mcap"]), failed["mcap"]
    if "trial.json" in failed:  # as the other writes, when it came last
        assert f"out of disk space writing {trial / 'trial.json'}" in failed["trial.json"]
    assert "recorded" in done.stdout
