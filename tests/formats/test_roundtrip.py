"""MCAP -> Episode -> Parquet -> Episode loses nothing; rosbags reads what we write."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pyarrow as pa
import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader

import tactile_data as td
from tactile_data.episode import Episode, Note
from tactile_data.formats.episode_record import episode_fields
from tactile_data.formats.episode_writer import EpisodeWriter, mcap_path_of, write_episode
from tactile_data.formats.parquet_dataset import write_episodes_table
from tactile_data.frames import preprocess

FIELDS = ("episode_id", "source", "object", "label", "meta", "phases", "phases_method", "inputs", "report",
          "converter_version", "prototype")


def assert_same_fields(a: Episode, b: Episode) -> None:
    for name in FIELDS:
        assert getattr(a, name) == getattr(b, name), name


def test_mcap_round_trip_keeps_everything(tmp_path, episode):
    write_episode(episode, tmp_path, ["mcap"])
    back = td.read_episode(mcap_path_of(tmp_path, episode.episode_id))
    assert_same_fields(episode, back)
    assert set(back.streams) == set(episode.streams)
    for stream in ("imu", "displacement"):
        pd.testing.assert_frame_equal(back.stream(stream)[episode.stream(stream).columns], episode.stream(stream),
                                      check_dtype=False)
    for stream in ("tactip_0", "tactip_1"):
        ours, theirs = episode.stream(stream), back.stream(stream)
        assert list(theirs["t_ns"]) == list(ours["t_ns"])
        assert list(theirs["frame"]) == list(ours["frame"])  # indices survive a dropped frame
        assert [f.data for f in theirs["image"]] == [f.data for f in ours["image"]]  # JPEG passed through
    assert back.stream("phases")["phase"].tolist() == ["approach", "grasp", "lift"]


def test_report_notes_are_stored_with_their_kind(episode):
    """Notes are stored (MCAP metadata, ``report_json``) as {"kind", "text"} objects; a bare string
    (episodes written before notes had kinds) reads as info; a wrong kind or shape is refused."""
    assert json.loads(episode_fields(episode)["report"]) == [{"kind": "info", "text": "imu.bin: 50 packets"},
                                  {"kind": "repair", "text": "imu.bin: 2 samples sorted"}]
    assert [n.needs_attention for n in episode.report] == [False, True]
    assert str(episode.report[1]) == "imu.bin: 2 samples sorted (repair)"
    assert Note.from_json("x.csv: sorted (repair)") == Note("x.csv: sorted (repair)")
    with pytest.raises(ValueError, match="note kind must be one of info, warning, repair, loss, not 'fixed'"):
        Note.from_json({"kind": "fixed", "text": "x"})
    with pytest.raises(ValueError, match="not a report note"):
        Note.from_json(["x"])


def test_mcap_to_parquet_to_episode_loses_nothing(tmp_path, episode):
    write_episode(episode, tmp_path / "a", ["mcap"])
    from_mcap = td.read_episode(mcap_path_of(tmp_path / "a", episode.episode_id))
    row = write_episode(from_mcap, tmp_path / "b", ["parquet"])
    write_episodes_table(tmp_path / "b" / "dataset", [row])
    dataset = td.open_dataset(tmp_path / "b")
    back = dataset.episode(episode.episode_id)
    assert_same_fields(episode, back)
    assert set(back.streams) == set(episode.streams)
    for stream in ("imu", "displacement"):
        pd.testing.assert_frame_equal(back.stream(stream), episode.stream(stream), check_dtype=False)
    for stream in ("tactip_0", "tactip_1"):
        frames = back.stream(stream)
        assert list(frames["t_ns"]) == list(episode.stream(stream)["t_ns"])
        assert list(frames["frame"]) == list(episode.stream(stream)["frame"])
        for ours, theirs in zip(episode.stream(stream)["image"], frames["image"]):
            np.testing.assert_array_equal(np.asarray(theirs), preprocess(np.asarray(ours)))
    streams = dataset.streams.set_index("stream")
    assert streams.loc["imu", "count"] == 50
    assert streams.loc["tactip_0", "rate_hz"] == pytest.approx(11 / (12 / 30), rel=1e-6)  # 12 frames, one lost


def test_parquet_tables_read_as_one_table_with_pandas(tmp_path, episode):
    write_episode(episode, tmp_path, ["parquet"])
    imu = pd.read_parquet(tmp_path / "dataset" / "imu")
    assert list(imu["episode_id"].unique()) == ["trial_042"]
    assert np.isnan(imu.loc[3, "orientation_w"]) and not np.isnan(imu.loc[4, "orientation_w"])


def test_rosbags_anyreader_opens_the_mcap(tmp_path, episode):
    write_episode(episode, tmp_path, ["mcap"])
    path = mcap_path_of(tmp_path, episode.episode_id)
    with AnyReader([path]) as reader:
        topics = {c.topic: c.msgtype for c in reader.connections}
        assert topics["/imu"] == "sensor_msgs/msg/Imu"
        assert topics["/tactip_0/image"] == "sensor_msgs/msg/CompressedImage"
        assert topics["/phases"] == "tactile_msgs/msg/GraspPhase"
        times, imu = [], []
        for connection, t, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            times.append(t)
            if connection.topic == "/imu":
                imu.append(msg)
    assert len(imu) == 50
    assert imu[3].orientation_covariance[0] == -1.0  # absent quaternion, sensor_msgs convention
    assert imu[4].orientation_covariance[0] == 0.0
    assert times == sorted(times)


def test_mcap_is_chunked_zstd_with_indexes_and_metadata(tmp_path, episode):
    write_episode(episode, tmp_path, ["mcap"])
    with open(mcap_path_of(tmp_path, episode.episode_id), "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert reader.get_header().profile == "ros2"
        assert summary.chunk_indexes and all(c.compression == "zstd" for c in summary.chunk_indexes)
        assert all(c.message_index_offsets for c in summary.chunk_indexes)
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
        assert [m.name for m in reader.iter_metadata()] == ["tactile_data.episode"]


def test_failed_write_leaves_nothing(tmp_path, episode):
    broken = Episode(**{**{f: getattr(episode, f) for f in FIELDS if f != "prototype"},
                        "sources": {**episode.sources, "imu": episode.stream("imu").drop(columns="temperature_c")}})
    with pytest.raises(KeyError):
        write_episode(broken, tmp_path, ["mcap", "parquet"])
    assert [p for p in tmp_path.rglob("*") if p.is_file()] == []


def test_a_writer_left_without_finish_puts_nothing_in_place(tmp_path, episode):
    with EpisodeWriter(tmp_path, episode.episode_id, ["mcap", "parquet"]) as writer:
        for stream in ("imu", "displacement"):
            writer.add_stream(stream, episode.stream(stream))
    assert [p for p in tmp_path.rglob("*") if p.is_file()] == []


def test_a_background_parquet_error_fails_finish_and_leaves_nothing(tmp_path, episode):
    imu = episode.stream("imu").assign(temperature_c="warm")  # not a float: pyarrow refuses it on the thread
    with pytest.raises(pa.ArrowException):
        with EpisodeWriter(tmp_path, episode.episode_id, ["parquet"]) as writer:
            writer.add_stream("imu", imu)
            writer.finish(episode)
    assert [p for p in tmp_path.rglob("*") if p.is_file()] == []
