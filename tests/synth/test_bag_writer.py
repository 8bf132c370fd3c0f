"""The bag writer the synthesisers and the tests share (tactile_data.synth.bags)."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from bagtools import CUSTOM, JOINT_STATE, T0, bag_path, custom_store, joints_records, stamp
from tactile_data.ros.typestore import typestore
from tactile_data.synth.bags import KINDS, BagWriter, header, ros1_typestore, write_bag

TACTILE = "bhand_controller/msg/TactileArray"


def read(path: Path) -> list[tuple[str, str, int, object]]:
    """(topic, type, bag time, message) of every message, in time order."""
    with AnyReader([path], default_typestore=typestore()) as reader:
        return [(c.topic, c.msgtype, t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages()]


@pytest.mark.parametrize("kind", KINDS)
def test_every_kind_reads_back(tmp_path: Path, kind: str) -> None:
    records = joints_records(4)
    taxels = typestore().types["tactile_msgs/msg/TaxelArray"](header=stamp(T0 + 5), pads=[])
    records.insert(1, ("/taxels", "tactile_msgs/msg/TaxelArray", T0 + 5, taxels))
    path = write_bag(bag_path(tmp_path / "trial", kind), kind, records)
    assert path.is_file() if kind in ("ros1", "bare-mcap") else (path / "metadata.yaml").is_file()
    assert [p.name for p in (tmp_path / "trial").iterdir()] == [path.name]  # a bare .mcap leaves no folder
    found = read(path)
    assert [(topic, msgtype, t) for topic, msgtype, t, _ in found] == [r[:3] for r in records]
    for (_, _, t, msg), (*_, sent) in zip(found, records):
        assert msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec == t
        assert msg.header.frame_id == sent.header.frame_id == "hand"
    assert [list(m.position) for _, msgtype, _, m in found if msgtype == JOINT_STATE] == [[i, -i] for i in range(4)]


def test_ros1_headers_carry_seq_and_ros2_headers_do_not() -> None:
    ros1 = header(T0 + 7, "bhand_palm_link", store=ros1_typestore(TACTILE), seq=3)
    assert (ros1.seq, ros1.stamp.sec, ros1.stamp.nanosec, ros1.frame_id) == (3, T0 // 10**9, 7, "bhand_palm_link")
    assert not hasattr(header(T0, "x"), "seq")
    assert TACTILE in ros1_typestore(TACTILE).types


def test_a_streamed_ros1_bag_with_its_own_typestore(tmp_path: Path) -> None:
    store = ros1_typestore(TACTILE)
    cells = np.arange(24, dtype=np.float32)
    with BagWriter(tmp_path / "grasp.bag", "ros1", store=store) as bag:
        connection = bag.add("/bhand_node/tact_array", TACTILE)
        assert bag.add("/bhand_node/tact_array", TACTILE) is connection
        for k in range(3):
            msg = bag.types[TACTILE](header=bag.header(T0 + k, "bhand_palm_link", k), finger1=cells, finger2=cells,
                                     finger3=cells, palm=cells * k)
            bag.write(connection, T0 + k + 100, msg)
    with AnyReader([tmp_path / "grasp.bag"]) as reader:  # the bag carries its ROS 1 definitions
        messages = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages()]
    assert [m.header.seq for m in messages] == [0, 1, 2]
    assert np.array_equal(messages[2].palm, cells * 2)


def test_raw_bytes_are_written_as_they_are(tmp_path: Path) -> None:
    (topic, msgtype, t, msg), = joints_records(1)
    raw = bytes(typestore().serialize_cdr(msg, msgtype))
    with BagWriter(tmp_path / "bag", "mcap") as bag:
        bag.write_raw(bag.add(topic, msgtype), t, raw[:-4])
    with AnyReader([tmp_path / "bag"]) as reader:
        assert [bytes(r) for _, _, r in reader.messages()] == [raw[:-4]]


def test_sqlite3_without_definitions_and_a_custom_type(tmp_path: Path) -> None:
    store = custom_store()
    grip = store.types[CUSTOM](header=stamp(T0, store), force=2.5)
    path = write_bag(tmp_path / "bag", "sqlite3", [("/grip", CUSTOM, T0, grip)], store=store, definitions=False)
    with sqlite3.connect(next(path.glob("*.db3"))) as db:
        assert db.execute("SELECT COUNT(*) FROM message_definitions").fetchone() == (0,)
        assert db.execute("SELECT COUNT(*) FROM messages").fetchone() == (1,)


def test_storage_name_ros2_is_sqlite3_and_bad_kinds_are_refused(tmp_path: Path) -> None:
    write_bag(tmp_path / "bag", "ros2", joints_records(2))
    assert len(list((tmp_path / "bag").glob("*.db3"))) == 1
    with pytest.raises(ValueError, match="bag kind must be one of ros1, sqlite3, mcap, bare-mcap, not 'db'"):
        BagWriter(tmp_path / "x", "db")
    with pytest.raises(ValueError, match="only an sqlite3 bag"):
        BagWriter(tmp_path / "y.bag", "ros1", definitions=False)
    assert not (tmp_path / "y.bag").exists()
