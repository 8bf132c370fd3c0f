"""Exoskeleton trials with inputs of the wrong kind or glitchy time stamps (converters/exo.py)."""

from __future__ import annotations

import itertools
import os
import shutil
import threading
import time
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from faulttools import deadline
from mcap.reader import make_reader

from conftest import lines
from tactile_data.converters import exo, video
from tactile_data.converters.trial import Trial
from tactile_data.discover import find_trials
from tactile_data.episode import Episode
from tactile_data.errors import TrialError
from tactile_data.formats.episode_writer import EpisodeWriter, FrameRecord, mcap_path_of
from tactile_data.frames import preprocess
from tactile_data.opencv import cv2
from tactile_data.synth.exo import synth_exo_session

FRAMES = 90  # 3 s at 30 fps


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    raw = tmp_path_factory.mktemp("exo")
    synth_exo_session(raw, episodes=1, seed=2, width=32, height=18, duration_s=3.0)
    return raw / "trial_000"


@pytest.fixture
def trial(session: Path, tmp_path: Path) -> Path:
    """A private copy of the trial that a test may damage."""
    return Path(shutil.copytree(session, tmp_path / "trial_000"))


def convert(folder: Path) -> tuple[Episode, Path]:
    """Converts a trial to MCAP; returns the episode and the file."""
    trial = Trial.open(folder)
    out = folder.parent / "out"
    with EpisodeWriter(out, trial.episode_id, ("mcap",)) as writer:
        episode = exo.convert_trial(trial, writer, size=16)
        writer.finish(episode)
    return episode, mcap_path_of(out, trial.episode_id)


def error_of(folder: Path) -> str:
    with pytest.raises(TrialError) as error:
        convert(folder)
    return str(error.value)


def frames_written(mcap: Path, stream: str = "tactip_0") -> tuple[list[int], list[int]]:
    """Frame numbers and times of a camera's messages, in the order they are in the file."""
    with mcap.open("rb") as f:
        records = [(m.sequence, m.log_time) for _, c, m in make_reader(f).iter_messages(log_time_order=False)
                   if c.topic == f"/{stream}/image"]
    return [s for s, _ in records], [t for _, t in records]


def edit_log(trial: Path, change) -> np.ndarray:
    """Applies ``change`` to tactip_0's frame times; returns them as they were."""
    path = trial / "tactip_0.frames.csv"
    log = pd.read_csv(path)
    before = log["t_ns"].to_numpy().copy()
    t = before.copy()
    change(t)
    log["t_ns"] = t
    log.to_csv(path, index=False)
    return before


def test_swapped_frame_times_are_passed_on_in_time_order_and_reported(trial):
    def swap(t):
        t[10], t[11] = t[11], t[10]
    before = edit_log(trial, swap)
    episode, mcap = convert(trial)
    frames, times = frames_written(mcap)
    assert frames == [*range(10), 11, 10, *range(12, FRAMES)]
    assert times == sorted(before)
    assert ("tactip_0.frames.csv: 1 frames' times go backwards (the first: frame 11); frames passed on in time "
            "order (repair)") in lines(episode.report)


def test_frames_too_far_out_of_time_order_fail_naming_the_first(trial):
    def early(t):
        t[85] = t[5] - 1  # frames 5 to 84 would wait for frame 85
    edit_log(trial, early)
    assert error_of(trial) == ("trial_000/tactip_0.frames.csv: the time of frame 85 goes backwards, and frames are "
                               f"too far out of time order to sort (80 held back, at most {exo.MAX_REORDER_FRAMES})")


def test_shared_and_outlying_frame_times(trial):
    def glitch(t):
        t[20] = t[19]
        t[40] += 10**15  # some 11 days late
    before = edit_log(trial, glitch)
    episode, mcap = convert(trial)
    frames, times = frames_written(mcap)
    assert frames == [f for f in range(FRAMES) if f != 40]
    assert times == sorted(np.delete(np.where(np.arange(FRAMES) == 20, before[19], before), 40))
    assert ("tactip_0.frames.csv: 1 time stamps more than 60 s from both neighbours (the first on line 42); "
            "dropped (repair)") in lines(episode.report)
    assert ("tactip_0.frames.csv: 1 frames share the time of another (the first: frame 20); kept in frame order "
            "(repair)") in lines(episode.report)


def test_held_back_counts_the_frames_waiting():
    assert exo.held_back(np.arange(5)) == 0
    assert exo.held_back(np.array([0, 2, 1, 3])) == 1
    assert exo.held_back(np.array([3, 0, 1, 2])) == 3  # frames 0 to 2 wait for frame 3
    assert exo.held_back(np.array([1, 2, 3, 0])) == 1  # frame 0 waits alone
    assert exo.held_back(np.array([0, 2, 4, 5])) == 0  # frames 1 and 3 dropped
    assert exo.held_back(np.zeros(0, int)) == 0


def test_in_time_order_holds_frames_back_only_as_needed():
    def records(numbers):
        return (FrameRecord("tactip_0", i, 0, b"", np.zeros((1, 1), np.uint8)) for i in numbers)
    assert [r.index for r in exo.in_time_order(records([0, 1, 3, 4]), np.array([0, 2, 1, 4, 3]))] == [0, 1, 4, 3]
    assert [r.index for r in exo.in_time_order(records(range(4)), np.array([3, 0, 1, 2]))] == [3, 0, 1, 2]
    arriving = records(range(4))
    passed = exo.in_time_order(arriving, np.array([1, 0, 2, 3]))
    assert next(passed).index == 1 and len(list(arriving)) == 2  # as soon as frame 1 has arrived


def test_two_videos_for_one_camera_are_an_error_naming_both(trial):
    shutil.copy(trial / "tactip_1.avi", trial / "tactip_1.mkv")
    assert error_of(trial) == "trial_000/tactip_1.avi and trial_000/tactip_1.mkv: two files for tactip_1 (keep one)"


def test_a_second_imu_format_is_reported_as_not_read(trial):
    (trial / "imu.txt").write_text("not even a header\n")
    episode, _ = convert(trial)
    assert "imu.txt: not read, imu.bin is the IMU recording (warning)" in lines(episode.report)
    assert any(line.startswith("imu.bin: ") for line in lines(episode.report))
    (trial / "imu.csv").write_text("x\n")
    assert error_of(trial) == "trial_000/imu.txt and trial_000/imu.csv: two files for the IMU text export (keep one)"


@pytest.mark.parametrize("name", ["tactip_0.avi", "tactip_1.avi", "tactip_0.frames.csv", "imu.bin",
                                  "imu.bin.times.csv", "displacement.csv"])
def test_a_folder_where_a_file_is_expected(trial, name):
    (trial / name).unlink()
    (trial / name).mkdir()
    assert error_of(trial) == f"trial_000/{name}: is a folder, a file was expected"


@pytest.mark.parametrize("name", ["tactip_0.avi", "imu.bin", "displacement.csv"])
def test_a_fifo_is_refused_without_being_opened(trial, name):
    (trial / name).unlink()
    os.mkfifo(trial / name)
    with deadline():
        assert error_of(trial) == f"trial_000/{name}: not a regular file (a FIFO); only regular files are read"


@pytest.mark.parametrize("data", [b"", b"RIFF\0\0\0\0AVI garbage" + bytes(range(256)) * 20])
def test_an_empty_or_garbage_video(trial, data):
    (trial / "tactip_0.avi").write_bytes(data)
    assert error_of(trial) == "trial_000/tactip_0.avi: cannot open the video (not a video, or a codec FFmpeg lacks)"


def test_displacement_with_inf_and_an_outlying_stamp(trial):
    path = trial / "displacement.csv"
    table = pd.read_csv(path)
    table["mm"] = table["mm"].astype(object)
    table.loc[50, "mm"] = "inf"
    table.loc[120, "t_ns"] += 10**15
    table.loc[130, "mm"] = ""
    table.to_csv(path, index=False)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no numpy warning on inf
        episode, _ = convert(trial)
    kept = len(table) - 3
    assert f"displacement.csv: {kept} samples" in lines(episode.report)
    assert ("displacement.csv: 1 time stamps more than 60 s from both neighbours (the first on line 122); "
            "dropped (repair)") in lines(episode.report)
    assert ("displacement.csv: 2 mm values are missing or not finite (the first on line 52); dropped (loss)"
            in lines(episode.report))
    path.write_text("t_ns,mm\n1,inf\n2,-inf\n")
    episode, _ = convert(trial)
    assert "displacement.csv: holds no samples; treated as absent (loss)" in lines(episode.report)


def test_trial_json_types_decide_interrupted(trial):
    log = trial / "tactip_0.frames.csv"
    frames = pd.read_csv(log)
    pd.concat([frames, pd.DataFrame({"frame": [FRAMES], "t_ns": [frames["t_ns"].iloc[-1] + 33_333_333]})]).to_csv(
        log, index=False)
    meta = (trial / "trial.json").read_text().rstrip().removesuffix("}")
    (trial / "trial.json").write_text(meta + ', "interrupted": "no"}')
    assert error_of(trial) == 'trial_000/trial.json: "interrupted" must be true or false, not "no"'


def imu_written(mcap: Path) -> list[int]:
    """The times of the /imu messages, in the order they are in the file."""
    with mcap.open("rb") as f:
        return [m.log_time for _, c, m in make_reader(f).iter_messages(log_time_order=False) if c.topic == "/imu"]


GARBAGE = np.random.default_rng(7).integers(0, 256, 3000, dtype=np.uint8).tobytes()


@pytest.mark.parametrize("data, problem", [
    (GARBAGE, f"times file is not text (byte 0x{GARBAGE[0]:02x} at offset 0 is not UTF-8); expected rows of "
              "'offset,t_ns'"),
    (b"offset,t_ns\n0,1\n198,2\n330,", "times file has a row that is not two integers 'offset,t_ns' (line 4: '330,')"),
    (b"offset,t_ns,x\n0,1,2\n", "times file header must be 'offset,t_ns', got 'offset,t_ns,x' (line 1)"),
    (b"", "times file is empty; expected the header 'offset,t_ns' and rows"),
])
def test_garbage_imu_times_csv_is_one_line_naming_the_file(trial, data, problem):
    (trial / "imu.bin.times.csv").write_bytes(data)
    assert error_of(trial) == f"trial_000/imu.bin.times.csv: {problem}"


@pytest.mark.parametrize("name", ["imu.txt", "imu.csv"])
def test_garbage_imu_text_export_is_one_line_naming_the_file(trial, name):
    for path in trial.glob("imu.bin*"):
        path.unlink()
    (trial / name).write_bytes(GARBAGE)
    message = error_of(trial)
    assert message.startswith(f"trial_000/{name}: not a text export (binary data: ") and "\n" not in message
    (trial / name).write_text("Time,Foo,Bar\n1,2,3\n")
    assert error_of(trial) == (f"trial_000/{name}: unknown IMU text header: no acceleration, gyro or angle column "
                               "in 'Time', 'Foo', 'Bar'")
    (trial / name).write_text("t_ns,AccX(g),AccY(g),AccZ(g)\nx,0,0,1\n2,0,0\n99999999999999999999999,0,0,1\n")
    assert error_of(trial) == f"trial_000/{name}: no usable IMU row (3 rows, 3 bad)"


def test_imu_times_going_backwards_are_a_repair_and_samples_stay_in_time_order(trial):
    path = trial / "imu.bin.times.csv"
    table = pd.read_csv(path)
    _, before = convert(trial)
    expected = imu_written(before)
    table.loc[[3, 4], "t_ns"] = table.loc[[4, 3], "t_ns"].to_numpy()  # rows 3 and 4 swap their times
    table.to_csv(path, index=False)
    episode, mcap = convert(trial)
    times = imu_written(mcap)
    assert times == sorted(times) and len(times) == len(expected)
    assert (f"imu.bin.times.csv: 1 rows' times go backwards (the first at offset {table.offset[3]}); left out, the "
            "samples timed by the rows around them, in time order (repair)") in lines(episode.report)
    moved = [k for k, (a, b) in enumerate(zip(times, expected)) if a != b]
    assert moved and np.abs(np.array(times) - expected).max() < table.t_ns[5] - table.t_ns[2]


def case_sensitive(folder: Path) -> bool:
    probe = folder / "Case.Probe"
    probe.touch()
    try:
        return not (folder / "case.probe").exists()
    finally:
        probe.unlink()


@pytest.mark.parametrize("suffixes", [(".AVI", ".Avi"), (".Avi", ".MKV")])
def test_video_suffixes_in_any_case(trial, suffixes):
    for camera, suffix in enumerate(suffixes):
        (trial / f"tactip_{camera}.avi").rename(trial / f"tactip_{camera}{suffix}")
    assert exo.detect(trial)
    assert [(t.source, t.problem) for t in find_trials(trial).trials] == [("exo", None)]
    episode, mcap = convert(trial)
    assert [len(frames_written(mcap, f"tactip_{k}")[0]) for k in (0, 1)] == [FRAMES, FRAMES]
    assert "tactip_1: absent" not in lines(episode.report)


def test_the_same_video_name_in_two_cases_is_two_files(trial):
    if not case_sensitive(trial):
        pytest.skip("a case-insensitive filesystem holds one of tactip_0.avi and tactip_0.AVI")
    shutil.copy(trial / "tactip_0.avi", trial / "tactip_0.AVI")
    assert error_of(trial) == "trial_000/tactip_0.AVI and trial_000/tactip_0.avi: two files for tactip_0 (keep one)"
    (trial / "tactip_0.avi").unlink()
    shutil.copy(trial / "tactip_0.AVI", trial / "tactip_0.mp4")
    assert error_of(trial) == "trial_000/tactip_0.mp4 and trial_000/tactip_0.AVI: two files for tactip_0 (keep one)"


def test_only_a_video_suffix_makes_a_camera_video(trial):
    for name in ("tactip_0.avi.bak", "tactip_00.mp4", "xtactip_0.mov", "tactip_0.", "tactip_0.mp3", "tactip_0.MOV"):
        (trial / name).write_bytes(b"")
    assert video.video_names(trial, "tactip_0") == ["tactip_0.avi", "tactip_0.MOV"]
    assert [video.is_video_name(n, "tactip_1") for n in ("tactip_1.mKv", "tactip_1.Mp4", "tactip_1.frames.csv")] == [
        True, True, False]


# --- the re-encode path: a JPEG encoder thread per video ----------------------------------------


@pytest.fixture(scope="module")
def mpeg4_session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    raw = tmp_path_factory.mktemp("exo-mp4v")
    synth_exo_session(raw, episodes=1, seed=4, width=64, height=36, duration_s=2.0, codec="mp4v")
    return raw / "trial_000"


@pytest.fixture
def mpeg4(mpeg4_session: Path, tmp_path: Path) -> Path:
    return Path(shutil.copytree(mpeg4_session, tmp_path / "trial_000"))


def encoder_threads() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name.startswith(video.ENCODER_THREAD)]


def test_reencoded_frames_are_those_of_a_plain_loop_in_decode_order(mpeg4):
    info = video.probe(mpeg4 / "tactip_0.mp4")
    assert not info.passthrough
    expected = []
    cap = cv2.VideoCapture(str(info.path), cv2.CAP_FFMPEG)
    while (read := cap.read())[0]:
        ok, jpeg = cv2.imencode(".jpg", read[1], [cv2.IMWRITE_JPEG_QUALITY, video.JPEG_QUALITY])
        expected.append((jpeg.tobytes(), preprocess(read[1], 16)))
    cap.release()
    frames = list(video.iter_frames(info, size=16))
    assert len(frames) == len(expected) == 60
    for got, want in zip(frames, expected):
        assert got is not None and got[0] == want[0] and np.array_equal(got[1], want[1])
    assert encoder_threads() == []


def test_decoding_stays_a_few_frames_ahead_of_the_consumer(mpeg4, monkeypatch):
    reads = 0
    real = cv2.VideoCapture

    class Counting:
        def __init__(self, *args: object) -> None:
            self.cap = real(*args)

        def read(self) -> tuple[bool, np.ndarray]:
            nonlocal reads
            reads += 1
            return self.cap.read()

        def __getattr__(self, name: str) -> object:
            return getattr(self.cap, name)

    monkeypatch.setattr(cv2, "VideoCapture", Counting)
    ahead = []
    for consumed, _ in enumerate(video.iter_frames(video.probe(mpeg4 / "tactip_0.mp4")), 1):
        ahead.append(reads - consumed)
        time.sleep(0.01)  # a slow writer: the encoder thread runs as far ahead as it may
    assert len(ahead) == 60
    # frames ready and the one in hand: decoding overlaps writing, memory stays flat
    assert video.ENCODE_AHEAD <= max(ahead) <= video.ENCODE_AHEAD + 1
    assert encoder_threads() == []


def test_a_closed_or_interrupted_video_leaves_no_encoder_thread(mpeg4, monkeypatch):
    frames = video.iter_frames(video.probe(mpeg4 / "tactip_0.mp4"), size=16)
    next(frames)
    assert len(encoder_threads()) == 1
    frames.close()
    assert encoder_threads() == []

    real = EpisodeWriter.add_frame

    def add_frame(self: EpisodeWriter, frame: FrameRecord) -> None:
        if frame.index == 10:
            raise KeyboardInterrupt
        real(self, frame)

    monkeypatch.setattr(EpisodeWriter, "add_frame", add_frame)
    with pytest.raises(KeyboardInterrupt):
        convert(mpeg4)
    assert encoder_threads() == []


def test_an_error_in_the_encoder_thread_is_raised_with_its_message(mpeg4, monkeypatch):
    calls = itertools.count()
    real = video._encode

    def encode(image: np.ndarray, size: int) -> tuple[bytes, np.ndarray] | None:
        if next(calls) == 20:
            raise RuntimeError(f"JPEG encoder failed in {threading.current_thread().name}")
        return real(image, size)

    monkeypatch.setattr(video, "_encode", encode)
    with pytest.raises(RuntimeError, match=f"^JPEG encoder failed in {video.ENCODER_THREAD}"):
        convert(mpeg4)
    assert encoder_threads() == []
