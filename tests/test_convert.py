"""Converting raw exoskeleton sessions: outputs, resume, parallel jobs, atomicity, error paths."""

from __future__ import annotations

import json
import os
import shutil
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import tactile_data as td
import tactile_data.convert as convert_module
from conftest import lines, real_folder
from tactile_data.convert import InputError, convert
from tactile_data.locate import locate
from tactile_data.synth.exo import synth_exo_session
from tactile_data.validate import validate

SMALL = {"width": 192, "height": 108, "duration_s": 3.0}


pytestmark = pytest.mark.xdist_group("test_convert")  # one xdist worker: its module fixtures built once


@pytest.fixture(scope="module")
def session(tmp_path_factory) -> Path:
    raw = tmp_path_factory.mktemp("raw")
    synth_exo_session(raw, episodes=3, seed=5, **SMALL)
    return raw


@pytest.fixture
def raw(session, tmp_path) -> Path:
    """A private copy of the session that a test may damage."""
    return Path(shutil.copytree(session, tmp_path / "raw"))


@pytest.fixture(scope="module")
def converted(session, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("out")
    summary = convert(session, out)
    assert not summary.failed, summary.failed[0].error
    return out


def test_every_trial_becomes_a_valid_episode(session, converted):
    truth = json.loads((session / "ground_truth.json").read_text())["trials"]
    dataset = td.open_dataset(converted)
    episodes = dataset.episodes.set_index("episode_id")
    streams = dataset.streams.set_index(["episode_id", "stream"])
    assert sorted(episodes.index) == sorted(truth)
    assert validate(locate(converted)) == []
    for episode_id, gt in truth.items():
        row = episodes.loc[episode_id]
        assert (row["label"], row["object"]) == (gt["label"], gt["object"])
        assert streams.loc[(episode_id, "tactip_0"), "count"] == streams.loc[(episode_id, "tactip_1"), "count"] == 90
        assert streams.loc[(episode_id, "imu"), "rate_hz"] == pytest.approx(100, rel=0.02)
        assert (converted / row["mcap_path"]).exists()


def test_phases_match_the_ground_truth(session, converted):
    truth = json.loads((session / "ground_truth.json").read_text())["trials"]
    dataset = td.open_dataset(converted)
    for episode_id, gt in truth.items():
        phases = dataset.episode(episode_id).phases
        for phase in ("grasp", "lift"):
            assert abs(phases[phase][0] - gt["phases"][phase][0]) < 100e6, (episode_id, phase)


def test_mcap_and_parquet_hold_the_same_samples(converted):
    dataset = td.open_dataset(converted)
    row = dataset.episodes.iloc[0]
    from_mcap = td.read_episode(converted / row["mcap_path"])
    from_parquet = dataset.episode(row["episode_id"])
    for stream in ("imu", "displacement"):
        pd.testing.assert_frame_equal(from_mcap.stream(stream)[from_parquet.stream(stream).columns],
                                      from_parquet.stream(stream), check_dtype=False)
    mcap_frames, parquet_frames = from_mcap.stream("tactip_0"), from_parquet.stream("tactip_0")
    assert list(mcap_frames["t_ns"]) == list(parquet_frames["t_ns"])
    assert np.asarray(mcap_frames["image"][0]).shape == (108, 192, 3)
    assert np.asarray(parquet_frames["image"][0]).shape == (256, 256)


def test_rerun_skips_unchanged_and_redoes_changed(raw, tmp_path):
    out = tmp_path / "out"
    assert convert(raw, out).count("converted") == 3
    assert convert(raw, out).count("skipped") == 3
    log = raw / "trial_001" / "displacement.csv"
    frame = pd.read_csv(log)
    frame.loc[0, "mm"] += 0.01
    frame.to_csv(log, index=False)
    summary = convert(raw, out)
    assert [(r.episode_id, r.status) for r in summary.results] == [
        ("trial_000", "skipped"), ("trial_001", "converted"), ("trial_002", "skipped")]
    assert convert(raw, out, overwrite=True).count("converted") == 3


def test_two_jobs_give_the_same_episodes(session, converted, tmp_path):
    summary = convert(session, tmp_path / "out", jobs=2)
    assert summary.count("converted") == 3
    ours = td.open_dataset(tmp_path / "out").episodes.drop(columns=["mcap_path"])
    theirs = td.open_dataset(converted).episodes.drop(columns=["mcap_path"])
    pd.testing.assert_frame_equal(ours, theirs)


def test_an_interrupted_run_leaves_the_previous_state(raw, tmp_path, monkeypatch):
    out = tmp_path / "out"
    convert(raw, out)
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}

    from tactile_data.formats.episode_writer import EpisodeWriter

    original = EpisodeWriter.add_frame
    calls = {"n": 0}

    def crash_midway(self, frame):  # noqa: ANN001
        calls["n"] += 1
        if calls["n"] == 50:
            raise KeyboardInterrupt  # as a Ctrl-C or a kill would
        original(self, frame)

    monkeypatch.setattr(EpisodeWriter, "add_frame", crash_midway)
    with pytest.raises(KeyboardInterrupt):
        convert(raw, out, overwrite=True)
    after = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert after == before  # no temporaries, nothing half-written
    monkeypatch.setattr(EpisodeWriter, "add_frame", original)
    assert convert(raw, out).count("skipped") == 3  # and the next run resumes


def test_fewer_frames_than_the_log_is_an_error_for_that_trial_only(raw, tmp_path):
    log = raw / "trial_001" / "tactip_0.frames.csv"
    frames = pd.read_csv(log)
    extra = pd.DataFrame({"frame": [len(frames)], "t_ns": [frames["t_ns"].iloc[-1] + 33_333_333]})
    pd.concat([frames, extra]).to_csv(log, index=False)
    summary = convert(raw, tmp_path / "out")
    assert [r.episode_id for r in summary.failed] == ["trial_001"]
    assert summary.failed[0].error == "trial_001/tactip_0.avi: decodes 90 frames but its frame log lists 91"
    assert sorted(td.open_dataset(tmp_path / "out").episodes["episode_id"]) == ["trial_000", "trial_002"]
    assert not (tmp_path / "out" / "episodes" / "trial_001.mcap").exists()


def test_an_interrupted_trial_keeps_the_frames_that_decode(raw, tmp_path):
    trial = raw / "trial_002"
    log = trial / "tactip_0.frames.csv"
    frames = pd.read_csv(log)
    extra = pd.DataFrame({"frame": [90, 91], "t_ns": frames["t_ns"].iloc[-1] + np.array([1, 2]) * 33_333_333})
    pd.concat([frames, extra]).to_csv(log, index=False)
    meta = json.loads((trial / "trial.json").read_text())
    (trial / "trial.json").write_text(json.dumps({**meta, "interrupted": True}))
    summary = convert(trial, tmp_path / "out")
    assert not summary.failed
    episode = td.open_dataset(tmp_path / "out").episode("trial_002")
    assert len(episode.stream("tactip_0")) == 90
    assert any("frame log lists 92" in line and line.endswith("(repair)") for line in lines(episode.report))


@pytest.mark.parametrize(
    "damage, message",
    [
        (lambda t: (t / "tactip_0.avi").write_bytes(b"\0" * 5000),
         "trial_000/tactip_0.avi: cannot open the video"),
        (lambda t: (t / "displacement.csv").write_text("t_ns,width\n1,2\n"),
         "trial_000/displacement.csv: no mm column (has t_ns, width)"),
        (lambda t: (t / "trial.json").write_text("{not json"),
         "trial_000/trial.json: not valid JSON"),
        (lambda t: (t / "imu.bin").write_bytes(bytes(range(256)) * 8),
         "trial_000/imu.bin: "),
        (lambda t: (t / "phases.json").write_text('{"grasp": [5, 1]}'),
         "trial_000/phases.json: grasp ends before it starts"),
    ],
)
def test_bad_input_fails_its_trial_with_a_one_line_error(raw, tmp_path, damage, message):
    damage(raw / "trial_000")
    summary = convert(raw, tmp_path / "out")
    assert [r.episode_id for r in summary.failed] == ["trial_000"]
    error = summary.failed[0].error
    assert error.startswith(message) and "\n" not in error
    assert summary.count("converted") == 2


def test_missing_or_foreign_inputs_are_input_errors(tmp_path):
    with pytest.raises(InputError, match="no such file or folder"):
        convert(tmp_path / "absent", tmp_path / "out")
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "readme.txt").write_text("hello")
    with pytest.raises(InputError, match="not a session or trial folder"):
        convert(tmp_path / "notes", tmp_path / "out")


def test_manual_phases_win(raw, tmp_path):
    trial = raw / "trial_000"
    start = json.loads((trial / "trial.json").read_text())["start_time_ns"]
    manual = {"approach": [start, start + 10**9], "grasp": [start + 10**9, start + 2 * 10**9],
              "lift": [start + 2 * 10**9, start + 2 * 10**9 + 900_000_000]}  # the last frame: 2.967 s
    (trial / "phases.json").write_text(json.dumps(manual))
    convert(trial, tmp_path / "out")
    episode = td.read_episode(tmp_path / "out" / "episodes" / "trial_000.mcap")
    assert episode.phases_method == "manual"
    assert episode.phases == {k: tuple(v) for k, v in manual.items()}


def test_real_gelsight_video_and_witmotion_text_convert(tmp_path):
    gelsight, witmotion = real_folder("gelsight"), real_folder("witmotion")
    trial = tmp_path / "session" / "gel_0"
    trial.mkdir(parents=True)
    (trial / "tactip_0.avi").symlink_to((gelsight / "video_0.avi").resolve())
    (trial / "imu.txt").symlink_to((witmotion / "20220706095740.txt").resolve())
    (trial / "trial.json").write_text(json.dumps({"start_time_ns": 1_657_000_000_000_000_000, "imu_rate_hz": 10}))
    summary = convert(trial, tmp_path / "out")
    assert not summary.failed, summary.failed[0].error
    row = td.open_dataset(tmp_path / "out").streams.set_index("stream")
    assert row.loc["tactip_0", "count"] == 38 and row.loc["tactip_0", "rate_hz"] == pytest.approx(25.0)
    assert row.loc["imu", "count"] > 50 and row.loc["imu", "rate_hz"] == pytest.approx(10.0)
    assert validate(locate(tmp_path / "out")) == []


def test_labels_csv_fills_in_and_trial_json_wins_and_changes_are_seen(raw, tmp_path):
    meta_path = raw / "trial_000" / "trial.json"
    meta = json.loads(meta_path.read_text())
    meta.pop("label")
    meta_path.write_text(json.dumps(meta))
    labels = pd.read_csv(raw / "labels.csv")
    truth = dict(zip(labels["trial"], labels["label"]))
    flipped = {"stable": "unstable", "unstable": "stable"}
    labels["label"] = labels["label"].map(flipped)  # disagrees with every trial.json
    labels.to_csv(raw / "labels.csv", index=False)
    labels.loc[len(labels)] = {**labels.iloc[0].to_dict(), "trial": "trial_099"}  # no such trial
    labels.to_csv(raw / "labels.csv", index=False)
    out = tmp_path / "out"
    summary = convert(raw, out)
    assert summary.notes == [f"{raw.name}/labels.csv: rows for trials that are not in the session: "
                             "trial_099 (not read)"]
    episodes = td.open_dataset(out).episodes.set_index("episode_id")["label"]
    assert episodes["trial_000"] == flipped[truth["trial_000"]]  # from labels.csv
    assert episodes["trial_001"] == truth["trial_001"]  # trial.json wins, and says so
    report = lines(next(r.report for r in summary.results if r.episode_id == "trial_001"))
    assert (f"trial.json label {truth['trial_001']!r}, labels.csv row {flipped[truth['trial_001']]!r}: trial.json's "
            "kept (warning)") in report
    assert not any("labels.csv row" in line for line in lines(next(r.report for r in summary.results
                                                                    if r.episode_id == "trial_000")))
    labels.loc[labels["trial"] == "trial_000", "label"] = truth["trial_000"]
    labels.to_csv(raw / "labels.csv", index=False)
    summary = convert(raw, out)
    assert [r.episode_id for r in summary.results if r.status == "converted"] == ["trial_000"]
    assert td.open_dataset(out).episodes.set_index("episode_id").loc["trial_000", "label"] == truth["trial_000"]


def test_a_session_folder_that_is_no_trial_fails_loudly(raw, tmp_path):
    (raw / "trial_001" / "tactip_0.avi").rename(raw / "trial_001" / "camera.avi")
    summary = convert(raw, tmp_path / "out")
    [failed] = summary.failed
    assert failed.episode_id == "trial_001"
    assert failed.error.startswith(
        "trial_001: not a trial of any known source (exo needs tactip_0.<mp4|avi|mkv|mov> or <trial>.mcap;")


def test_a_trial_that_now_fails_keeps_its_old_episode(raw, tmp_path):
    out = tmp_path / "out"
    convert(raw, out)
    before = (out / "episodes" / "trial_002.mcap").read_bytes()
    (raw / "trial_002" / "displacement.csv").write_text("t_ns,mm\n1,abc\n")  # the raw file broke
    summary = convert(raw, out)
    assert [(r.episode_id, r.kept_previous) for r in summary.failed] == [("trial_002", True)]
    assert sorted(td.open_dataset(out).episodes["episode_id"]) == ["trial_000", "trial_001", "trial_002"]
    assert (out / "episodes" / "trial_002.mcap").read_bytes() == before  # the only good copy
    assert validate(locate(out)) == []


def test_an_interrupt_in_a_later_trial_keeps_the_dataset_consistent(raw, tmp_path, monkeypatch):
    out = tmp_path / "out"
    convert(raw, out)
    log = raw / "trial_000" / "displacement.csv"
    frame = pd.read_csv(log).iloc[:-20]  # trial_000 changes: fewer samples
    frame.to_csv(log, index=False)

    from tactile_data.converters import exo

    original = exo.convert_trial

    def interrupt_trial_001(trial, writer, **kwargs):  # noqa: ANN001
        if trial.episode_id == "trial_001":
            raise KeyboardInterrupt
        return original(trial, writer, **kwargs)

    monkeypatch.setattr(exo, "convert_trial", interrupt_trial_001)
    with pytest.raises(KeyboardInterrupt):
        convert(raw, out, overwrite=True)
    assert validate(locate(out)) == []
    assert td.open_dataset(out).streams.set_index(["episode_id", "stream"]).loc[
        ("trial_000", "displacement"), "count"] == 280


def test_formats_can_be_added_later(raw, tmp_path):
    out = tmp_path / "out"
    convert(raw, out, formats=("mcap",))
    assert not (out / "dataset").exists()
    convert(raw, out, formats=("parquet",))
    episodes = td.open_dataset(out).episodes
    assert episodes["mcap_path"].notna().all()
    assert convert(raw, out).count("skipped") == 3
    (out / "dataset" / "imu" / "trial_001.parquet").unlink()
    assert [r.episode_id for r in convert(raw, out).results if r.status == "converted"] == ["trial_001"]


def test_empty_displacement_is_absent_and_reported(raw, tmp_path):
    (raw / "trial_000" / "displacement.csv").write_text("")
    convert(raw / "trial_000", tmp_path / "out")
    episode = td.open_dataset(tmp_path / "out").episode("trial_000")
    assert "displacement" not in episode.streams
    assert "displacement.csv: holds no samples; treated as absent (loss)" in lines(episode.report)


def test_mkv_video_and_seconds_columns(raw, tmp_path):
    from tactile_data.opencv import cv2

    trial = raw / "trial_000"
    cap = cv2.VideoCapture(str(trial / "tactip_0.avi"))
    writer = cv2.VideoWriter(str(trial / "tactip_0.mkv"), cv2.VideoWriter_fourcc(*"MJPG"), 30, (192, 108))
    while (frame := cap.read())[0]:
        writer.write(frame[1])
    writer.release()
    (trial / "tactip_0.avi").unlink()
    log = pd.read_csv(trial / "displacement.csv")
    pd.DataFrame({"t_s": log["t_ns"] / 1e9, "mm": log["mm"]}).to_csv(trial / "displacement.csv", index=False)
    summary = convert(trial, tmp_path / "out")
    assert not summary.failed, summary.failed[0].error
    row = td.open_dataset(tmp_path / "out").streams.set_index("stream")
    assert row.loc["tactip_0", "count"] == 90
    assert row.loc["displacement", "count"] == len(log)
    assert abs(row.loc["displacement", "rate_hz"] - 100) < 2


# --- the re-encode path's encoder thread; the process pool's workers ---------------------------


def test_an_encoder_thread_error_fails_the_trial_with_its_message_and_stops_the_thread(tmp_path, monkeypatch):
    from tactile_data.converters import video

    synth_exo_session(tmp_path / "raw", episodes=2, seed=6, width=64, height=36, duration_s=2.0, codec="mp4v")
    real = video._encode

    def encode(image: np.ndarray, size: int) -> tuple[bytes, np.ndarray] | None:
        if threading.current_thread().name.startswith(f"{video.ENCODER_THREAD} tactip_1.mp4"):
            raise MemoryError("no memory for the JPEG encoder")
        return real(image, size)

    monkeypatch.setattr(video, "_encode", encode)
    summary = convert(tmp_path / "raw", tmp_path / "out")
    assert [(r.episode_id, r.status, r.error) for r in summary.results] == [
        (f"trial_00{k}", "failed", f"trial_00{k}: MemoryError: no memory for the JPEG encoder") for k in (0, 1)]
    assert [t.name for t in threading.enumerate() if t.name.startswith(video.ENCODER_THREAD)] == []
    assert not list((tmp_path / "out").rglob(".~td.*"))


@pytest.mark.parametrize("started", [False, True])
def test_a_signal_while_the_encoder_thread_starts_leaves_no_thread_behind(tmp_path, monkeypatch, started):
    """Ctrl-C inside ``Thread.start()`` (before or after the thread runs): the thread still ends, so
    the interpreter's exit does not wait on an encoder blocked on its full queue."""
    from tactile_data.converters import video

    synth_exo_session(tmp_path / "raw", episodes=1, seed=6, width=64, height=36, duration_s=2.0, codec="mp4v")

    class Interrupted(threading.Thread):
        def start(self) -> None:
            if not self.name.startswith(video.ENCODER_THREAD):
                return super().start()
            if started:
                super().start()
                time.sleep(0.2)  # the encoder fills its queue and waits for room
            raise KeyboardInterrupt

    monkeypatch.setattr(video.threading, "Thread", Interrupted)
    frames = video.iter_frames(video.probe(tmp_path / "raw" / "trial_000" / "tactip_0.mp4"))
    with pytest.raises(KeyboardInterrupt):
        next(frames)
    deadline = time.monotonic() + 5
    while (alive := [t for t in threading.enumerate() if t.name.startswith(video.ENCODER_THREAD)]) and \
            time.monotonic() < deadline:
        time.sleep(0.01)
    assert alive == []


def first_trial_in_a_worker(job: convert_module.TrialJob) -> tuple[str | None, list[str], str | None]:
    """Converts a trial in a pool worker; returns its error, the modules it imported, and the
    warm-up variable as the worker sees it."""
    before = set(sys.modules)
    result = convert_module.convert_one(job)
    return result.error, sorted(set(sys.modules) - before), os.environ.get(convert_module.WARM_UP_VARIABLE)


def test_pool_workers_start_warm_and_the_warm_up_leaves_no_trace(session, tmp_path):
    context = convert_module._pool_context()
    if context.get_start_method() != "forkserver":
        pytest.skip("workers are forked from this process itself")
    assert convert_module.WARM_UP_VARIABLE not in os.environ
    (tmp_path / "out").mkdir()
    job = convert_module.TrialJob(session / "trial_000", "exo", tmp_path / "out", ("mcap", "parquet"), True, False,
                                  256, {})
    with ProcessPoolExecutor(1, mp_context=context, initializer=convert_module._init_worker,
                             initargs=(os.getpid(),)) as pool:
        error, imported, variable = pool.submit(first_trial_in_a_worker, job).result()
    assert error is None
    assert imported == []  # the forkserver imported and built it all before forking the worker
    assert variable is None


def test_the_warm_up_converts_in_a_temporary_folder_it_removes_and_never_fails(tmp_path, monkeypatch):
    monkeypatch.setattr(convert_module.tempfile, "tempdir", str(tmp_path))
    converted = []
    real = convert_module.convert_one
    monkeypatch.setattr(convert_module, "convert_one", lambda job: converted.append(real(job)))
    convert_module._warm_up()
    assert [r.status for r in converted] == ["converted"]
    assert list(tmp_path.iterdir()) == []

    def fail(job: convert_module.TrialJob) -> None:
        raise OSError("disk full")

    monkeypatch.setattr(convert_module, "convert_one", fail)
    convert_module._warm_up()  # nothing raised: a worker is only colder
    assert list(tmp_path.iterdir()) == []
