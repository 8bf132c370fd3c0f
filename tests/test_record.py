"""The live recorder with fake devices: pseudo-terminals sending real WitMotion packets and
displacement lines at their rates, a video file as camera; killed, unplugged and out of space."""

from __future__ import annotations

import json
import math
import os
import pty
import re
import resource
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import tactile_data as td
from conftest import real_folder
from recordtools import FakeDisplacement, FakeWitMotion, camera_video
from tactile_data.cli import main
from tactile_data.convert import convert
from tactile_data.converters.witmotion import parse_imu_bin, read_times_csv
from tactile_data.converters.witmotion_binary import cycle_starts
from tactile_data.converters.witmotion_packets import encode_imu_bin
from tactile_data.opencv import cv2
from tactile_data.recorders import Port, TrialRecorder, TrialSetup, record_trial
from tactile_data.recorders.journal import SYNC_S, Journal
from tactile_data.recorders.mcap_sink import McapSink
from tactile_data.recorders.raw import RawImu
from tactile_data.recorders.serial_sources import (
    DEFAULT_LINE,
    CycleCounter,
    DisplacementSource,
    configuration,
    parse_line,
)
from tactile_data.recorders.source import HostClock
from tactile_data.streams import IMU
from tactile_data.validate import validate_mcap

pytest.importorskip("av")
pytest.importorskip("serial")


@pytest.fixture
def devices():
    imu, displacement = FakeWitMotion(100.0), FakeDisplacement(100.0)
    imu.start(), displacement.start()
    yield imu, displacement
    imu.stop(), displacement.stop()


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    return camera_video(tmp_path_factory.mktemp("camera") / "camera.avi", 300)


def frames_log(trial: Path) -> pd.DataFrame:
    return pd.read_csv(trial / "tactip_0.frames.csv")


@pytest.mark.realtime
def test_a_trial_records_every_source_and_converts(tmp_path, devices, video, capsys):
    imu, displacement = devices
    session = tmp_path / "session"
    assert main(["record", str(session), "--trial", "t1", "--camera", str(video), "--imu", imu.port,
                 "--displacement", displacement.port, "--duration", "1.5", "--object", "cup",
                 "--label", "stable"]) == 0
    trial = session / "t1"
    meta = json.loads((trial / "trial.json").read_text())
    assert meta["interrupted"] is False and (meta["object"], meta["label"]) == ("cup", "stable")
    assert meta["recorder"]["ended"] == {"tactip_0": "stopped", "imu": "stopped", "displacement": "stopped"}
    assert bytes(imu.received) == b"".join(configuration(100.0))  # unlock, content, rate, save
    assert convert(session, tmp_path / "out").failed == []
    episode = td.read_episode(tmp_path / "out" / "episodes" / "t1.mcap")
    frames, log = episode.stream("tactip_0"), frames_log(trial)
    assert len(frames) == len(log) and 40 <= len(frames) <= 47  # 1.5 s at 30 fps
    assert np.all(np.diff(log["t_ns"]) > 0)
    intervals = np.diff(log["t_ns"]) / 1e6
    assert abs(np.median(intervals) - 1000 / 30) < 3  # replayed in real time
    imu_rows, opening = episode.stream("imu"), episode.stream("displacement")
    assert 90 <= len(imu_rows) <= 150 and 120 <= len(opening) <= 155  # 100 Hz, less the IMU's set-up
    assert np.nanmedian(imu_rows["linear_acceleration_z"]) == pytest.approx(9.80665, abs=0.01)
    assert opening["gripper_opening"].between(0.039, 0.081).all()  # 80 -> 40 mm, in metres
    start, end = episode.time_range
    assert meta["start_time_ns"] <= start and end - meta["start_time_ns"] < 1.8e9
    assert "recorded" in capsys.readouterr().out


@pytest.mark.realtime
def test_a_trial_recorded_straight_into_mcap_is_an_episode_and_converts(tmp_path, devices, video):
    imu, displacement = devices
    session = tmp_path / "session"
    assert main(["record", str(session), "--trial", "t1", "--camera", str(video), "--imu", imu.port,
                 "--displacement", displacement.port, "--duration", "1.5", "--label", "unstable",
                 "--format", "mcap"]) == 0
    trial = session / "t1"
    assert sorted(p.name for p in trial.iterdir()) == ["t1.mcap", "trial.json"]
    assert validate_mcap(trial / "t1.mcap") == []  # complete: summary, metadata, time-ordered chunks
    recorded = td.read_episode(trial / "t1.mcap")
    assert (recorded.episode_id, recorded.source, recorded.label) == ("t1", "exo", "unstable")
    assert json.loads((trial / "trial.json").read_text())["interrupted"] is False
    frames = recorded.stream("tactip_0")
    assert 40 <= len(frames) <= 47 and frames["frame"].tolist() == list(range(len(frames)))
    assert np.all(np.diff(frames["t_ns"]) > 0)
    imu_rows, opening = recorded.stream("imu"), recorded.stream("displacement")
    assert 90 <= len(imu_rows) <= 150 and 120 <= len(opening) <= 155
    assert np.all(np.diff(imu_rows["t_ns"]) > 0)
    assert np.nanmedian(imu_rows["linear_acceleration_z"]) == pytest.approx(9.80665, abs=0.01)
    assert convert(session, tmp_path / "out").failed == []
    episode = td.read_episode(tmp_path / "out" / "episodes" / "t1.mcap")
    for stream in ("tactip_0", "imu", "displacement"):
        pd.testing.assert_frame_equal(episode.stream(stream).drop(columns="image", errors="ignore"),
                                      recorded.stream(stream).drop(columns="image", errors="ignore"))
    assert episode.label == "unstable" and set(episode.phases) == {"approach", "grasp", "lift"}


def record_with_file_limit(session: Path, limit: int, *options: str) -> subprocess.CompletedProcess[str]:
    """Records trial ``t1`` for 2.5 s from the sources in ``options``, in a process whose files may
    grow to ``limit`` bytes each (a full disk, as the recorder meets it: writes past it fail)."""

    def limited() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return subprocess.run([sys.executable, "-m", "tactile_data.cli", "record", str(session), "--trial", "t1",
                           "--duration", "2.5", *options], preexec_fn=limited, capture_output=True, text=True)


def sources(video: Path, imu: FakeWitMotion, displacement: FakeDisplacement) -> list[str]:
    return ["--camera", str(video), "--imu", imu.port, "--displacement", displacement.port]


@pytest.mark.realtime
def test_a_full_disk_under_an_mcap_recording_is_reported_and_its_whole_chunks_convert(tmp_path, devices):
    imu, displacement = devices
    video = camera_video(tmp_path / "camera.avi", 150, width=640, height=360)
    session = tmp_path / "session"

    done = record_with_file_limit(session, 40_000, *sources(video, imu, displacement), "--format", "mcap")
    assert done.returncode == 1
    (warning,) = done.stderr.splitlines()
    assert warning.startswith("warning: mcap: ") and "t1.mcap" in warning
    trial = session / "t1"
    meta = json.loads((trial / "trial.json").read_text())
    assert meta["interrupted"] is True and "mcap" in meta["recorder"]["ended"]
    assert (trial / "t1.mcap").stat().st_size <= 40_000
    assert convert(session, tmp_path / "out").failed == []
    episode = td.read_episode(tmp_path / "out" / "episodes" / "t1.mcap")
    assert len(episode.stream("tactip_0")) > 0 and any("cut short" in note.text for note in episode.report)


@pytest.mark.realtime
def test_a_camera_that_gives_decoded_frames_is_stored_as_jpeg(tmp_path):
    video = camera_video(tmp_path / "camera.mp4", 90, codec="mp4v")
    session = tmp_path / "session"
    assert main(["record", str(session), "--trial", "t1", "--camera", str(video), "--duration", "1"]) == 0
    stored = session / "t1" / "tactip_0.mkv"
    capture = cv2.VideoCapture(str(stored), cv2.CAP_FFMPEG)
    assert int(capture.get(cv2.CAP_PROP_FOURCC)).to_bytes(4, "little") == b"MJPG"
    capture.release()
    assert convert(session, tmp_path / "out").failed == []
    frames = td.read_episode(tmp_path / "out" / "episodes" / "t1.mcap").stream("tactip_0")
    assert 27 <= len(frames) == len(frames_log(session / "t1")) <= 32
    first = cv2.imdecode(np.frombuffer(frames["image"].iloc[0].data, np.uint8), cv2.IMREAD_GRAYSCALE)
    assert first.shape == (120, 160)


@pytest.mark.realtime
def test_a_vanishing_serial_port_is_reported_and_the_others_record_on(tmp_path, devices, video):
    imu, displacement = devices
    recorder = TrialRecorder(TrialSetup(tmp_path / "session", "t1", cameras=[str(video)], imu=Port(imu.port, 115200),
                                        configure_imu=False, displacement=Port(displacement.port, 9600)))
    unplugged: list[int] = []

    def unplug() -> None:
        unplugged.append(recorder.clock.now())
        imu.unplug()

    threading.Timer(0.8, unplug).start()
    failures = record_trial(recorder, 2.0)
    assert list(failures) == ["imu"] and "serial port vanished" in failures["imu"]
    assert "FAILED" in recorder.status()
    stats = {s.source: s.stats for s in recorder.sources}
    assert stats["imu"].last_ns < unplugged[0] + 0.1e9
    assert stats["displacement"].last_ns > unplugged[0] + 0.9e9 and stats["tactip_0"].last_ns > unplugged[0] + 0.9e9
    meta = json.loads((recorder.folder / "trial.json").read_text())
    assert meta["interrupted"] is False and "vanished" in meta["recorder"]["ended"]["imu"]
    assert convert(tmp_path / "session", tmp_path / "out").failed == []


@pytest.mark.realtime
def test_phase_marks_become_phases_json(tmp_path, devices, video):
    imu, displacement = devices
    recorder = TrialRecorder(TrialSetup(tmp_path / "session", "t1", cameras=[str(video)],
                                        imu=Port(imu.port, 115200), configure_imu=False,
                                        displacement=Port(displacement.port, 9600)))
    recorder.start()
    time.sleep(0.3)
    recorder.mark("grasp")
    time.sleep(0.3)
    recorder.mark("lift")
    time.sleep(0.3)
    recorder.stop()
    phases = json.loads((recorder.folder / "phases.json").read_text())
    assert list(phases) == ["approach", "grasp", "lift"]
    assert phases["approach"][0] == recorder.started_ns
    assert phases["approach"][1] == phases["grasp"][0] == recorder.marks["grasp"]
    assert phases["grasp"][1] == phases["lift"][0] == recorder.marks["lift"]
    # the lift ends at the last frame or reading: an IMU read arrives after the sample it completes
    assert phases["lift"][1] == max(s.stats.last_ns for s in recorder.sources if s.source != "imu")
    summary = convert(tmp_path / "session", tmp_path / "out")
    assert summary.failed == []
    episode = td.read_episode(tmp_path / "out" / "episodes" / "t1.mcap")
    assert episode.phases_method == "manual" and episode.phases["grasp"] == tuple(phases["grasp"])


@pytest.mark.realtime
@pytest.mark.parametrize("output", ["raw", "mcap"])
def test_keys_start_mark_and_stop_a_trial_and_the_label_is_asked(tmp_path, devices, video, output):
    _, displacement = devices
    keyboard, terminal = pty.openpty()
    process = subprocess.Popen([sys.executable, "-m", "tactile_data.cli", "record", str(tmp_path / "session"),
                                "--trial", "t1", "--camera", str(video), "--displacement", displacement.port,
                                "--format", output],
                               stdin=terminal, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    os.close(terminal)
    prompt = process.stderr.readline() + process.stderr.readline()
    assert "press Enter to start" in prompt
    for key in ("\n", "g", "l", "\n"):  # start, grasp, lift, stop: half a second apart
        os.write(keyboard, key.encode())
        time.sleep(0.5)
    os.write(keyboard, b"u\n")  # the label, asked at the end
    out, err = process.communicate(timeout=30)
    os.close(keyboard)
    assert process.returncode == 0, err
    trial = tmp_path / "session" / "t1"
    meta = json.loads((trial / "trial.json").read_text())
    assert meta["label"] == "unstable" and meta["interrupted"] is False
    phases = json.loads((trial / "phases.json").read_text())
    assert list(phases) == ["approach", "grasp", "lift"]
    for phase, shortest in (("approach", 0.1e9), ("grasp", 0.3e9), ("lift", 0.3e9)):  # starting may lag Enter
        assert shortest < phases[phase][1] - phases[phase][0] < 0.8e9, phases
    assert "label?" in err and "recorded" in out
    if output == "mcap":  # the episode file says what trial.json says
        recorded = td.read_episode(trial / "t1.mcap")
        assert recorded.label == "unstable" and recorded.phases_method == "manual"
        assert recorded.phases == {phase: tuple(bounds) for phase, bounds in phases.items()}
        assert validate_mcap(trial / "t1.mcap") == []
    assert convert(tmp_path / "session", tmp_path / "out").failed == []
    report = [note.text for note in td.read_episode(tmp_path / "out" / "episodes" / "t1.mcap").report]
    assert "imu: absent" in report and "tactip_1: absent" in report  # as for any trial without them


@pytest.mark.realtime
def test_a_lift_marked_before_the_grasp_is_left_to_segmentation(tmp_path, devices, video):
    _, displacement = devices
    recorder = TrialRecorder(TrialSetup(tmp_path / "session", "t1", cameras=[str(video)],
                                        displacement=Port(displacement.port, 9600)))
    recorder.start()
    recorder.mark("lift")
    time.sleep(0.2)
    recorder.mark("grasp")
    time.sleep(0.2)
    recorder.stop()
    assert list(json.loads((recorder.folder / "phases.json").read_text())) == ["approach"]


def test_setup_errors_are_one_line_and_create_nothing(tmp_path, devices, video, capsys):
    imu, displacement = devices
    session = tmp_path / "session"
    (session / "taken").mkdir(parents=True)
    fifo, not_video = tmp_path / "fifo", tmp_path / "notes.txt"
    os.mkfifo(fifo)
    not_video.write_text("not a video\n")
    camera = ["--camera", str(video)]
    cases = [
        (["--trial", "taken", *camera, "--duration", "1"], "exists"),
        (["--trial", "t", "--duration", "1"], "nothing to record"),
        (["--trial", "t", "--displacement", displacement.port, "--duration", "1"], "--camera is needed"),
        (["--trial", "t", *camera, "--imu", "/dev/no-such-port", "--duration", "1"], "no such serial port"),
        (["--trial", "t", *camera, "--imu", f"{imu.port}@fast", "--duration", "1"], "baud rate"),
        (["--trial", "t", *camera, "--imu", imu.port, "--imu-rate", "33", "--duration", "1"], "rates are"),
        (["--trial", "t", "--camera", str(tmp_path / "none.avi"), "--duration", "1"], "no such camera"),
        (["--trial", "../up", *camera, "--duration", "1"], "a trial name is"),
        (["--trial", "t", *camera], "no keyboard"),  # pytest's stdin is no terminal
        (["--trial", "t", *camera, "--imu", str(fifo), "--duration", "1"], "not a serial device"),
        (["--trial", "t", "--camera", str(fifo), "--duration", "1"], "not a camera device or a video file"),
        (["--trial", "t", "--camera", str(tmp_path), "--duration", "1"], "not a camera device or a video file"),
        (["--trial", "t", "--camera", str(not_video), "--imu", imu.port, "--duration", "1"], "cannot open the camera"),
    ]
    for args, message in cases:
        assert main(["record", str(session), *args]) == 2, args
        (line,) = capsys.readouterr().err.splitlines()
        assert line.startswith("error: ") and message in line, line
    for duration in ("nan", "0", "-1"):  # a usage error, as argparse gives them
        with pytest.raises(SystemExit) as exit_:
            main(["record", str(session), "--trial", "t", *camera, "--duration", duration])
        assert exit_.value.code == 2 and "must be a positive number of seconds" in capsys.readouterr().err
    assert sorted(p.name for p in session.iterdir()) == ["taken"]
    for where in (not_video, not_video / "session"):  # SESSION a file, or inside one
        assert main(["record", str(where), "--trial", "t", *camera, "--duration", "1"]) == 2
        (line,) = capsys.readouterr().err.splitlines()
        assert line == f"error: {not_video}: not a folder (SESSION is the folder that trials are recorded into)"
    assert not_video.read_text() == "not a video\n"


def test_a_full_disk_leaves_every_journal_ending_at_a_record(tmp_path):
    # A file size limit stands in for a full disk: writes past it fail with EFBIG, as with ENOSPC.
    script = f"""
import resource, signal, sys
from pathlib import Path
from tactile_data.recorders.journal import Journal, JournalError
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
resource.setrlimit(resource.RLIMIT_FSIZE, (1000, 1000))
journal = Journal(Path({str(tmp_path / 'log.csv')!r}), b"frame,t_ns\\n")
try:
    for i in range(1000):
        journal.append(f"{{i}},{{1797893457532183829 + i}}\\n".encode())
except JournalError as error:
    print(error)
"""
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True)
    assert done.stdout.startswith(f"{tmp_path / 'log.csv'}: ") and "keeps its first" in done.stdout
    data = (tmp_path / "log.csv").read_bytes()
    assert len(data) <= 1000 and data.endswith(b"\n")
    rows = pd.read_csv(tmp_path / "log.csv")
    assert rows["frame"].tolist() == list(range(len(rows))) and (rows["t_ns"] > 1.7e18).all()


@pytest.mark.realtime
def test_a_source_that_fills_its_disk_fails_alone_and_what_it_wrote_converts(tmp_path, devices):
    imu, displacement = devices
    video = camera_video(tmp_path / "camera.avi", 150, width=640, height=360)
    session = tmp_path / "session"

    done = record_with_file_limit(session, 60_000, *sources(video, imu, displacement))  # the video reaches it first
    assert done.returncode == 1
    (warning,) = done.stderr.splitlines()  # one line, no traceback
    assert warning.startswith("warning: tactip_0: ") and "tactip_0.mkv: File too large" in warning
    assert warning.endswith("(the other sources recorded on)")
    trial = session / "t1"
    ended = json.loads((trial / "trial.json").read_text())["recorder"]["ended"]
    assert "File too large" in ended["tactip_0"] and ended["imu"] == ended["displacement"] == "stopped"
    assert (trial / "tactip_0.mkv").stat().st_size <= 60_000
    assert convert(session, tmp_path / "out").failed == []
    episode = td.read_episode(tmp_path / "out" / "episodes" / "t1.mcap")
    assert len(episode.stream("tactip_0")) == len(frames_log(trial)) > 0
    frames_end, opening_end = (int(episode.stream(s)["t_ns"].max()) for s in ("tactip_0", "displacement"))
    assert opening_end - frames_end > 0.5e9  # the displacement recorded on after the camera stopped


def test_a_sole_source_that_fails_does_not_say_the_others_recorded_on(tmp_path):
    video = camera_video(tmp_path / "camera.avi", 150, width=640, height=360)
    done = record_with_file_limit(tmp_path / "session", 60_000, "--camera", str(video))
    assert done.returncode == 1
    (warning,) = done.stderr.splitlines()
    assert "tactip_0.mkv: File too large" in warning and "other sources" not in warning


@settings(deadline=None)
@given(st.floats(allow_nan=False, allow_infinity=False, width=64), st.sampled_from(["", " mm", "mm", "\r"]))
def test_displacement_lines_read_back_their_number(value, suffix):
    assert parse_line(f"{value!r}{suffix}".encode(), re.compile(DEFAULT_LINE)) == value


@given(st.binary(max_size=40))
def test_displacement_garbage_is_no_reading(line):
    value = parse_line(line, re.compile(DEFAULT_LINE))
    assert value is None or (math.isfinite(value) and float(line.decode().strip().removesuffix("mm")) == value)


def imu_bytes(cycles: int, *, accel: bool = True) -> bytes:
    """WitMotion bytes of ``cycles`` update cycles (chip time, acceleration or not, angles)."""
    columns = {"linear_acceleration_x": 0.1, "linear_acceleration_y": 0.2, "linear_acceleration_z": 9.8,
               "temperature_c": 20.0} if accel else {}
    samples = pd.DataFrame({"t_ns": 1_700_000_000_000_000_000 + np.arange(cycles) * 10_000_000, **columns,
                            "angle_x_deg": np.linspace(0, 10, cycles), "angle_y_deg": 0.0, "angle_z_deg": 0.0})
    return encode_imu_bin(samples)[0]


def reads(data: bytes, cuts: list[int]) -> list[tuple[bytes, int]]:
    """``data`` as serial reads of the sizes in ``cuts`` (then the rest), each stamped 1 ms later."""
    out, at = [], 0
    for k, size in enumerate([*cuts, len(data)]):
        if at < len(data):
            out.append((data[at:at + size], 1_700_000_000_000_000_000 + k * 1_000_000))
            at += size
    return out


@settings(deadline=None)
@given(st.lists(st.integers(1, 40), min_size=1, max_size=60), st.integers(0, 23), st.booleans())
def test_the_cycle_counter_counts_as_the_converter_cuts_however_the_bytes_come(cuts, flipped, accel):
    data = imu_bytes(8, accel=accel)  # 3 packets a cycle (2 without acceleration)
    corrupt = bytearray(data)
    packet = flipped % (7 * (3 if accel else 2))  # in the first 7 cycles: the 8th is not whole yet
    corrupt[packet * 11 + 10] ^= 0xFF  # one packet's checksum
    for stream, bad in ((data, 0), (bytes(corrupt), 1)):
        counter = CycleCounter()
        for chunk, _ in reads(stream, cuts):
            counter.feed(chunk)
        whole = len(cycle_starts(stream)[0]) - 1  # the last cycle is whole only once the next one begins
        assert (counter.cycles, counter.bad) == (whole, bad)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.integers(1, 90), min_size=1, max_size=40), st.integers(1, 6), st.booleans())
def test_mcap_imu_samples_are_those_convert_makes_of_the_raw_bytes(tmp_path_factory, cuts, batch, accel):
    """The same reads, written raw and made live into MCAP messages in batches, give one table."""
    folder = tmp_path_factory.mktemp("raw")
    data = imu_bytes(40, accel=accel)
    raw, live, messages = RawImu(folder), McapSink(folder / "x.mcap", HostClock.start()).imu(), []
    for k, (chunk, t_ns) in enumerate(reads(data, cuts)):
        raw.add(chunk, t_ns)
        live.add(chunk, t_ns)
        if k % batch == 0:
            messages += live.messages(final=False)
    messages += live.messages(final=True)
    raw.close()
    times = folder / "imu.bin.times.csv"
    expected, _ = parse_imu_bin((folder / "imu.bin").read_bytes(),
                                offset_times=read_times_csv(times) if times.exists() else None,
                                start_time_ns=1_700_000_000_000_000_000, rate_hz=100.0)
    by_topic: dict[str, list] = {}
    for message in messages:
        by_topic.setdefault(message.topic, []).append(message.data)
    made = IMU.from_messages("imu", by_topic, {})
    assert len(made) == len(expected)
    if times.exists():  # with two or more reads: timed by their arrival, exactly as convert times them
        np.testing.assert_array_equal(made["t_ns"], expected["t_ns"])
    for column in ("angle_x_deg", "linear_acceleration_z"):
        np.testing.assert_allclose(made[column], expected[column], equal_nan=True)


@pytest.mark.realtime
def test_a_silent_imu_leaves_no_file_and_one_on_another_baud_rate_is_set_aside(tmp_path, video):
    silent, wrong = FakeWitMotion(100.0), FakeDisplacement(100.0)  # the second sends text lines, not packets
    session = tmp_path / "session"
    for trial, device in (("quiet", silent), ("garbled", wrong)):
        if device is wrong:
            device.start()
        assert main(["record", str(session), "--trial", trial, "--camera", str(video), "--imu", device.port,
                     "--no-imu-config", "--duration", "1"]) == (0 if device is silent else 1)
    wrong.stop()
    assert sorted(p.name for p in (session / "quiet").iterdir()) == ["tactip_0.frames.csv", "tactip_0.mkv",
                                                                      "trial.json"]
    assert {"imu.bin.unreadable", "imu.bin.times.csv.unreadable"} <= {p.name for p in (session / "garbled").iterdir()}
    summary = convert(session, tmp_path / "out")
    assert summary.failed == []  # the IMU is optional: both convert without one
    for trial in ("quiet", "garbled"):
        assert "imu" not in td.read_episode(tmp_path / "out" / "episodes" / f"{trial}.mcap").streams


def test_a_displacement_line_format_of_ones_own():
    pattern = re.compile(r"^D=([-0-9.,]+) ?mm")
    assert parse_line(b"D=12.5 mm\r", pattern) == 12.5
    assert parse_line(b"D=12,5 mm", pattern) == 12.5  # a decimal comma
    assert parse_line(b"12.5", pattern) is None and parse_line(b"D=nan mm", pattern) is None
    optional = re.compile(r"^(?:D=([0-9.]+)|ERR)")
    assert parse_line(b"ERR", optional) is None and parse_line(b"D=3.5", optional) == 3.5  # its group left out


def test_displacement_lines_may_end_in_cr_lf_or_crlf_and_are_timed_by_their_byte_positions():
    sink = RecordingSink()
    source = DisplacementSource(sink, HostClock.start(), "unused")
    source.started(0)
    for k, chunk in enumerate((b"\n1.5\r", b"\n2.5\r3", b".5\n4.5\r\n")):  # bytes 0-4, 5-10, 11-18
        source.received(chunk, 100 * (k + 1))
    # a line end at byte b of a read is timed between the previous read's last byte and this one's
    assert sink.rows == [(100, 1.5), (100 + 100 * 5 // 6, 2.5), (200 + 100 * 3 // 8, 3.5), (200 + 100 * 7 // 8, 4.5)]
    assert source.stats.dropped == 0


def test_a_displacement_line_is_a_reading_only_when_it_arrived_whole_after_a_line_end():
    sink = RecordingSink()
    source = DisplacementSource(sink, HostClock.start(), "unused")
    source.started(0)
    reads = [b"0.25\n1.5\n", b"x" * 300, b"23\n", b"4.5\n", b"y" * 300 + b"7\n", b"8\n"]
    for k, chunk in enumerate(reads):
        source.received(chunk, 100 * (k + 1))
    # "0.25" may be the tail of a line begun before reading began; "23" and "7" end over-long runs
    assert [mm for _, mm in sink.rows] == [1.5, 4.5, 8.0]
    assert source.stats.dropped == 2 and source.stats.samples == 3


class RecordingSink:
    def __init__(self) -> None:
        self.rows: list[tuple[int, float]] = []

    def add(self, t_ns: int, mm: float) -> None:
        self.rows.append((t_ns, mm))

    def close(self) -> None:
        pass


def test_a_journal_is_due_for_fsync_only_with_something_new_half_a_second_on(tmp_path, monkeypatch):
    now = [100.0]
    monkeypatch.setattr("tactile_data.recorders.journal.time.monotonic", lambda: now[0])
    journal = Journal(tmp_path / "log.csv", b"t_ns\n")
    assert not journal.due  # just made
    now[0] += SYNC_S
    assert journal.due  # its header, half a second later
    journal.sync()
    now[0] += 10 * SYNC_S
    assert not journal.due  # nothing new: a quiet source is not fsynced again and again
    journal.append(b"1\n")
    assert journal.due
    journal.close()
    assert (tmp_path / "log.csv").read_bytes() == b"t_ns\n1\n"


@pytest.mark.realtime
def test_a_real_gelsight_video_replayed_as_camera_keeps_every_frame(tmp_path):
    """The GelSight Mini's own marker video (MPEG-4, 25 fps): re-encoded frame by frame, in real time,
    to its end; what convert makes of it looks like the original."""
    video = real_folder("gelsight") / "video_0.avi"
    session = tmp_path / "session"
    started = time.monotonic()
    assert main(["record", str(session), "--trial", "t1", "--camera", str(video), "--duration", "5"]) == 0
    assert time.monotonic() - started < 4.5  # it stopped at the video's end (38 frames, 1.5 s), not at 5 s
    ended = json.loads((session / "t1" / "trial.json").read_text())["recorder"]["ended"]
    assert ended == {"tactip_0": "ended"}
    assert convert(session, tmp_path / "out").failed == []
    frames = td.read_episode(tmp_path / "out" / "episodes" / "t1.mcap").stream("tactip_0")
    assert len(frames) == 38
    assert 38 / 25 * 0.9e9 < frames["t_ns"].iloc[-1] - frames["t_ns"].iloc[0] + 1e9 / 25 < 38 / 25 * 1.1e9
    capture = cv2.VideoCapture(str(video), cv2.CAP_FFMPEG)
    for image in frames["image"]:
        ok, original = capture.read()
        stored = cv2.imdecode(np.frombuffer(image.data, np.uint8), cv2.IMREAD_COLOR)
        assert ok and stored.shape == original.shape == (240, 320, 3)
        assert cv2.PSNR(original, stored) > 30  # JPEG at quality 90
    capture.release()


def test_an_mcap_imu_stream_of_garbage_is_not_held_without_end(tmp_path):
    live = McapSink(tmp_path / "x.mcap", HostClock.start()).imu()
    for k in range(200):
        live.add(bytes(100), 1_700_000_000_000_000_000 + k)  # 20 kB holding no packet
        assert live.messages(final=False) == []
    assert len(live.buffer) <= 4096 + 100 and len(live.rows) <= 4096
    live.add(imu_bytes(3), 1_700_000_001_000_000_000)  # the IMU found after all: its cycles are made
    assert len(live.messages(final=True)) == 2 * 3  # /imu and /imu/aux per sample
