"""The stream-kind registry, any number of cameras, and what outside tools see in our files:
NaN for lost IMU vectors, a bag's frame_id, empty JointState arrays, time-ordered MCAP files."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import given
from hypothesis import strategies as st
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader
from rosbags.highlevel import AnyReader

import tactile_data as td
from conftest import T0, jpeg_frames
from tactile_data.episode import Episode
from tactile_data.formats import mcap_episode
from tactile_data.formats.episode_writer import mcap_path_of, write_episode
from tactile_data.formats.mcap_episode import McapEpisodeWriter, rewrite_mcap_episode
from tactile_data.formats.parquet_dataset import write_episodes_table
from tactile_data.formats.tables import table_names
from tactile_data.info import describe
from tactile_data.locate import locate
from tactile_data.ros.messages import Message as OurMessage
from tactile_data.ros.messages import pad_image_topics
from tactile_data.ros.typestore import typestore
from tactile_data.streams import (
    DATASET_TABLES,
    KINDS,
    STREAM_TABLES,
    find_kind,
    is_frame_stream,
    kind_of,
    sort_streams,
    stream_of_topic,
    table_of_stream,
)
from tactile_data.validate import validate, validate_mcap

# --- the registry ------------------------------------------------------------------------------


def test_every_stream_name_has_one_kind():
    assert [kind_of(s).name for s in ("tactip_0", "tactip_2", "tactip_17", "imu", "displacement", "joints",
                                      "taxels", "phases")] == [
        "frames", "frames", "frames", "imu", "displacement", "joints", "taxels", "phases"]
    assert is_frame_stream("tactip_3") and not is_frame_stream("tactip_") and not is_frame_stream("tactip_01")
    assert find_kind("camera") is None
    with pytest.raises(KeyError, match="unknown stream"):
        kind_of("camera")
    assert table_of_stream("tactip_5") == "frames" and table_of_stream("joints") == "joints"
    with pytest.raises(KeyError):
        table_of_stream("phases")  # the episodes table holds the phases


def test_topics_map_back_to_their_streams():
    for kind in KINDS:
        stream = "tactip_4" if kind.frames else kind.name
        for topic in kind.topics_of(stream):
            assert stream_of_topic(topic.name) == (None if kind.episode_level else stream)
    assert stream_of_topic("/episode_info") is None
    assert stream_of_topic("/tactip_12/image") == "tactip_12"
    assert stream_of_topic("/taxels/f1/image") == "taxels"  # a view


def test_one_order_of_streams():
    assert sort_streams(["taxels", "tactip_10", "joints", "imu", "tactip_2", "displacement", "tactip_0"]) == [
        "tactip_0", "tactip_2", "tactip_10", "imu", "displacement", "joints", "taxels"]


def test_every_table_of_the_registry_has_its_layout_in_schemas():
    assert sorted(table_names()) == sorted([*DATASET_TABLES, *STREAM_TABLES])


# --- any number of cameras -----------------------------------------------------------------------

@pytest.fixture
def three_cameras(episode) -> Episode:
    return dataclasses.replace(episode, episode_id="three", sources={
        **episode.sources, "tactip_2": jpeg_frames(5, 7_000_000)})


def test_a_third_camera_reaches_every_format_and_validates(tmp_path, three_cameras):
    write_episodes_table(tmp_path / "dataset", [write_episode(three_cameras, tmp_path)])
    mcap = td.read_episode(mcap_path_of(tmp_path, "three"))
    dataset = td.open_dataset(tmp_path)
    parquet = dataset.episode("three")
    for back in (mcap, parquet):
        assert back.streams == ["tactip_0", "tactip_1", "tactip_2", "imu", "displacement", "phases"]
        assert list(back.stream("tactip_2")["t_ns"]) == list(three_cameras.stream("tactip_2")["t_ns"])
    frames = pd.read_parquet(tmp_path / "dataset" / "frames")
    assert frames.groupby("stream").size().to_dict() == {"tactip_0": 12, "tactip_1": 6, "tactip_2": 5}
    streams = dataset.streams.set_index("stream")
    assert streams.loc["tactip_2", "count"] == 5 and streams.loc["tactip_2", "kind"] == "frames"
    assert validate(locate(tmp_path)) == []
    for path in (tmp_path, tmp_path / "episodes"):  # the dataset's streams table, and the MCAP files
        lines, _ = describe(locate(path))
        assert any(line.split()[:3] == ["tactip_2", "5", "samples"] for line in lines), path


def test_validate_finds_a_camera_that_the_streams_table_leaves_out(tmp_path, three_cameras):
    write_episodes_table(tmp_path / "dataset", [write_episode(three_cameras, tmp_path, ["parquet"])])
    path = tmp_path / "dataset" / "streams.parquet"
    table = pq.read_table(path)
    pq.write_table(table.filter(pa.compute.not_equal(table["stream"], "tactip_2")), path)
    problems = validate(locate(tmp_path / "dataset"))
    assert ("frames/three.parquet: holds 5 tactip_2 samples of three, which streams.parquet does not list"
            in problems)


def test_the_frames_table_names_things_as_the_api_does(tmp_path, episode):
    write_episode(episode, tmp_path, ["parquet"])
    columns = pq.read_schema(tmp_path / "dataset" / "frames" / f"{episode.episode_id}.parquet").names
    assert columns == ["episode_id", "t_ns", "stream", "frame", "height", "width", "image"]


# --- what outside tools see in MCAP ---------------------------------------------------------------

def all_messages(path: Path) -> list[tuple[int, str, object]]:
    """(log time, topic, deserialised message) of every message, in file order."""
    store = typestore()
    out = []
    with open(path, "rb") as f:
        reader = StreamReader(f)
        schemas, channels = {}, {}
        for record in reader.records:
            kind = type(record).__name__
            if kind == "Schema":
                schemas[record.id] = record
            elif kind == "Channel":
                channels[record.id] = record
            elif isinstance(record, Message):
                channel = channels[record.channel_id]
                out.append((record.log_time, channel.topic, store.deserialize_cdr(record.data,
                                                                                  schemas[channel.schema_id].name)))
    return out


def file_order(path: Path) -> tuple[list[tuple[int, str, object]], list[Chunk]]:
    """The messages in the order the file holds them, and its chunks."""
    with open(path, "rb") as f:
        chunks = [r for r in StreamReader(f, emit_chunks=True).records if isinstance(r, Chunk)]
    return all_messages(path), chunks


def test_lost_imu_vectors_are_nan_with_covariance_minus_one(tmp_path, episode):
    write_episode(episode, tmp_path, ["mcap"])
    with AnyReader([mcap_path_of(tmp_path, episode.episode_id)]) as reader:
        imu = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages() if c.topic == "/imu"]
    lost, kept, one_axis = imu[3], imu[4], imu[12]
    assert lost.orientation_covariance[0] == -1.0
    assert all(np.isnan(getattr(lost.orientation, a)) for a in "xyzw")  # plots show a gap, not zeros
    assert kept.orientation_covariance[0] == 0.0 and not np.isnan(kept.orientation.w)
    assert np.isnan(one_axis.angular_velocity.y) and one_axis.angular_velocity_covariance[0] == 0.0
    back = td.read_episode(mcap_path_of(tmp_path, episode.episode_id)).stream("imu")
    pd.testing.assert_frame_equal(back[episode.stream("imu").columns], episode.stream("imu"), check_dtype=False)


def hand_episode(joints: pd.DataFrame, frame_id: str | None) -> Episode:
    if frame_id is not None:
        joints.attrs["frame_id"] = frame_id
    taxels = pd.DataFrame({"t_ns": T0 + np.arange(3) * 10_000_000, "pad": "palm", "rows": np.int16(2),
                           "cols": np.int16(2), "values": [np.arange(4, dtype=np.float32) + i for i in range(3)]})
    return Episode(episode_id="hand", source="barrett", sources={"joints": joints, "taxels": taxels})


def joint_rows(effort: list[list[float]]) -> pd.DataFrame:
    names = ["bh_j11_joint", "bh_j12_joint"]
    n = len(effort)
    return pd.DataFrame({"t_ns": np.repeat(T0 + np.arange(n) * 10_000_000, 2), "joint": names * n,
                         "position": np.linspace(0, 1, 2 * n), "velocity": np.nan,
                         "effort": np.array(effort, float).reshape(-1)})


@pytest.mark.parametrize("effort", [[[np.nan, np.nan]] * 3, [[1.0, 2.0], [np.nan, np.nan], [3.0, np.nan]]],
                         ids=["never-measured", "sometimes-measured"])
def test_unmeasured_joint_state_arrays_are_empty_and_come_back_as_nan(tmp_path, effort):
    episode = hand_episode(joint_rows(effort), None)
    write_episode(episode, tmp_path, ["mcap"])
    path = mcap_path_of(tmp_path, "hand")
    states = [m for _, topic, m in all_messages(path) if topic == "/joint_states"]
    assert [len(m.velocity) for m in states] == [0, 0, 0]
    assert [len(m.effort) for m in states] == [0 if np.isnan(e).all() else 2 for e in np.array(effort)]
    assert all(len(m.position) == 2 for m in states)
    back = td.read_episode(path).stream("joints")
    pd.testing.assert_frame_equal(back, episode.stream("joints"), check_dtype=False)


def test_a_bags_frame_id_is_kept_through_every_format(tmp_path):
    episode = hand_episode(joint_rows([[1.0, 2.0]] * 3), "bhand_palm_link")
    row = write_episode(episode, tmp_path / "a")
    assert {s["stream"]: s["frame_id"] for s in row["streams"]} == {"joints": "bhand_palm_link", "taxels": "taxels"}
    frame_ids = {(topic, m.header.frame_id) for _, topic, m in all_messages(mcap_path_of(tmp_path / "a", "hand"))}
    assert ("/joint_states", "bhand_palm_link") in frame_ids and ("/taxels", "taxels") in frame_ids
    write_episodes_table(tmp_path / "a" / "dataset", [row])
    mcap, dataset = td.read_episode(mcap_path_of(tmp_path / "a", "hand")), td.open_dataset(tmp_path / "a")
    for back in (mcap, dataset.episode("hand")):
        assert back.stream("joints").attrs["frame_id"] == "bhand_palm_link"
        write_episode(back, tmp_path / "b", ["mcap"])  # and on to another file
        again = [m for _, t, m in all_messages(mcap_path_of(tmp_path / "b", "hand")) if t == "/joint_states"]
        assert {m.header.frame_id for m in again} == {"bhand_palm_link"}


def test_streams_without_a_source_frame_id_use_their_names(tmp_path, episode):
    write_episode(episode, tmp_path, ["mcap"])
    frame_ids = {topic: m.header.frame_id for _, topic, m in all_messages(mcap_path_of(tmp_path, episode.episode_id))}
    assert frame_ids == {"/episode_info": "episode_info", "/phases": "phases", "/imu": "imu", "/imu/aux": "imu",
                         "/displacement": "displacement", "/tactip_0/image": "tactip_0", "/tactip_1/image": "tactip_1"}


def pad_rows(t_ns: list[int], pads: list[tuple[str, int, int, list[float]]]) -> pd.DataFrame:
    return pd.DataFrame([(t, name, rows, cols, np.array(v, np.float32)) for t in t_ns for name, rows, cols, v in pads],
                        columns=["t_ns", "pad", "rows", "cols", "values"]).astype({"rows": np.int16, "cols": np.int16})


@pytest.mark.parametrize("varying", [False, True], ids=["one-layout", "layout-changes"])
def test_each_pad_is_also_a_32fc1_image_that_is_not_read_back(tmp_path, varying):
    nan = float("nan")
    pads = [("f1", 2, 3, [0, 1, 2, 3, 4, 5]), ("palm pad", 2, 2, [nan, 1, 2, nan]), ("strip", 0, 0, [7, 8])]
    taxels = pad_rows([T0, T0 + 10_000_000], pads)
    if varying:  # a later sample without the palm: no single layout, each message built on its own
        taxels = pd.concat([taxels, pad_rows([T0 + 20_000_000], pads[:1])], ignore_index=True)
    episode = Episode(episode_id="hand", source="barrett", sources={"taxels": taxels})
    write_episode(episode, tmp_path, ["mcap"])
    path = mcap_path_of(tmp_path, "hand")
    images: dict[str, list] = {}
    for _, topic, m in all_messages(path):
        if topic.endswith("/image"):
            images.setdefault(topic, []).append(m)
    # a pad that does not fill its grid has no image; a name that a ROS topic cannot hold is mended
    assert sorted(images) == ["/taxels/f1/image", "/taxels/palm_pad/image"]
    assert len(images["/taxels/f1/image"]) == (3 if varying else 2)
    for topic, (_, rows, cols, values) in (("/taxels/f1/image", pads[0]), ("/taxels/palm_pad/image", pads[1])):
        for m in images[topic]:
            assert (m.height, m.width, m.encoding, m.step, m.is_bigendian) == (rows, cols, "32FC1", 4 * cols, 0)
            np.testing.assert_array_equal(m.data.view("<f4"), np.array(values, np.float32))  # NaN where no cell
    assert validate_mcap(path) == []
    back = td.read_episode(path)
    assert back.streams == ["taxels"]
    pd.testing.assert_frame_equal(back.stream("taxels"), taxels, check_dtype=False)


@given(st.lists(st.text(max_size=8), max_size=8))
def test_pad_image_topics_are_distinct_valid_ros_names(pads):
    topics = pad_image_topics(pads)
    assert set(topics) == set(pads) and len(set(topics.values())) == len(topics)
    for topic in topics.values():  # ROS 2: tokens of letters, digits and single underscores, a letter first
        assert re.fullmatch(r"/taxels/[A-Za-z](?:[A-Za-z0-9]|_(?!_))*(?<!_)/image", topic), topic
    assert pad_image_topics(pads) == topics  # the same in every episode


def test_pads_whose_names_mend_alike_get_topics_of_their_own():
    topics = pad_image_topics(["f1 a", "f1-a", "f1", "拇指"])
    assert topics["f1"] == "/taxels/f1/image" and topics["拇指"] == "/taxels/pad/image"
    assert topics["f1 a"] != topics["f1-a"] and all(topics[p].startswith("/taxels/f1_a_") for p in ("f1 a", "f1-a"))


@pytest.fixture
def small_chunks(monkeypatch):
    monkeypatch.setattr(mcap_episode, "CHUNK_SIZE", 4096)


def assert_time_ordered(path: Path) -> list[tuple[int, str, object]]:
    messages, chunks = file_order(path)
    times = [t for t, _, _ in messages]
    assert times == sorted(times)
    assert len(chunks) > 3
    assert all(b.message_start_time >= a.message_end_time for a, b in zip(chunks, chunks[1:]))
    return messages


def test_message_order_in_the_file_is_time_order(tmp_path, episode, small_chunks):
    write_episode(episode, tmp_path, ["mcap"])
    path = mcap_path_of(tmp_path, episode.episode_id)
    messages = assert_time_ordered(path)
    assert messages[0][1] == "/episode_info" and messages[0][0] == T0  # first, at the episode's start
    phases = [(t, m.name, m.start) for t, topic, m in messages if topic == "/phases"]
    assert [(t, name) for t, name, _ in phases] == [(start, name) for name, (start, _) in episode.phases.items()]
    assert validate_mcap(path) == []
    later = dataclasses.replace(episode, phases={"approach": (T0, T0 + 200_000_000),
                                                 "grasp": (T0 + 200_000_000, T0 + 250_000_000),
                                                 "lift": (T0 + 250_000_000, T0 + 490_000_000)})
    rewrite_mcap_episode(path, later)  # annotate: new phases at their times among the samples
    messages = assert_time_ordered(path)
    assert [t for t, topic, _ in messages if topic == "/phases"] == [T0, T0 + 200_000_000, T0 + 250_000_000]
    assert td.read_episode(path).phases == later.phases
    assert validate_mcap(path) == []


def test_validate_finds_chunks_that_overlap_in_time(tmp_path, episode, small_chunks):
    path = tmp_path / "x.mcap"
    store = typestore()
    header = store.types["std_msgs/msg/Header"]
    stamp = store.types["builtin_interfaces/msg/Time"]
    with McapEpisodeWriter(path) as writer:
        for t in [*range(10, 200), 5]:  # the last one after chunks of later times, as /phases used to be
            msg = header(stamp=stamp(sec=t, nanosec=0), frame_id="x" * 40)
            writer.write(OurMessage(t * 10**9, "/x", "std_msgs/msg/Header", msg))
        writer.finish(dataclasses.replace(episode, episode_id="x"))
    problems = validate_mcap(path)
    assert any("chunk(s) overlap earlier ones in time" in p for p in problems), problems


def test_validate_finds_a_stream_topic_of_the_wrong_type(tmp_path, episode):
    path = tmp_path / "x.mcap"
    store = typestore()
    msg = store.types["std_msgs/msg/Header"](stamp=store.types["builtin_interfaces/msg/Time"](sec=1, nanosec=0),
                                             frame_id="imu")
    with McapEpisodeWriter(path) as writer:
        writer.write(OurMessage(10**9, "/imu", "std_msgs/msg/Header", msg))
        writer.write(OurMessage(10**9, "/tactip_3/image", "std_msgs/msg/Header", msg))
        writer.finish(dataclasses.replace(episode, episode_id="x"))
    problems = validate_mcap(path)
    assert "x.mcap: /imu carries std_msgs/msg/Header, not sensor_msgs/msg/Imu" in problems
    assert "x.mcap: /tactip_3/image carries std_msgs/msg/Header, not sensor_msgs/msg/CompressedImage" in problems


def test_validate_finds_a_pad_image_that_is_not_the_pads_grid(tmp_path, episode):
    path = tmp_path / "x.mcap"
    types = typestore().types
    header = types["std_msgs/msg/Header"](stamp=types["builtin_interfaces/msg/Time"](sec=1, nanosec=0),
                                          frame_id="taxels")
    image = types["sensor_msgs/msg/Image"]
    good = image(header=header, height=2, width=2, encoding="32FC1", is_bigendian=0, step=8,
                 data=np.zeros(4, "<f4").view(np.uint8))
    bad = image(header=header, height=4, width=4, encoding="rgb8", is_bigendian=1, step=1, data=np.zeros(3, np.uint8))
    with McapEpisodeWriter(path) as writer:
        writer.write(OurMessage(10**9, "/taxels/ok/image", "sensor_msgs/msg/Image", good))
        writer.write(OurMessage(10**9, "/taxels/broken/image", "sensor_msgs/msg/Image", bad))
        writer.finish(dataclasses.replace(episode, episode_id="x", phases={}))  # none outside its one second
    assert validate_mcap(path) == [
        "x.mcap: /taxels/broken/image: not a 32FC1 little-endian image whose data fills height x step (1 messages)"]
