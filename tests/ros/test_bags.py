"""Bag reading: ROS1, ROS 2 sqlite3 and mcap folders, bare .mcap; definitions; times; topics.

The bags are written with the helpers of tests/bagtools.py (the synthesisers' bag writer).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Ros2Writer

from bagtools import (
    CUSTOM,
    JOINT_STATE,
    KINDS,
    T0,
    bag_path,
    custom_store,
    joint_state,
    joints_records,
    stamp,
    write_bag,
)
from conftest import lines
from tactile_data.converters.hands import bag_name, topics_for
from tactile_data.converters.trial import ConvertOptions, Trial
from tactile_data.errors import TrialError
from tactile_data.ros.bags import bag_types, find_bag, joint_frame, read_topics
from tactile_data.ros.bulk_decode import FEW
from tactile_data.ros.typestore import typestore

JOINTS_WANTED = {"/joint_states": JOINT_STATE}


def read(trial: Trial, paths: list[Path], wanted: dict[str, str]) -> tuple[dict, list[str]]:
    """:func:`read_topics` with the bag named from its trial, as the hand sources name it."""
    return read_topics(paths, bag_name(trial, paths), wanted)


def messages(data: Any) -> list[Any]:
    """The messages of a topic one by one, in time order."""
    at = {int(i): (g, k) for g in data.groups for k, i in enumerate(g.index)}
    return [g.message_at(k) for g, k in (at[i] for i in range(len(data.t_ns)))]


# --- finding bags ------------------------------------------------------------------------------

@pytest.mark.parametrize("kind", KINDS)
def test_find_bag_finds_each_kind_and_bag_types_lists_topics(tmp_path, kind):
    path = write_bag(bag_path(tmp_path / "t", kind), kind, joints_records())
    assert find_bag(tmp_path / "t") == [path]
    assert bag_types([path], "t/bag") == {"/joint_states": JOINT_STATE}


def test_find_bag_reads_split_ros1_bags_as_one(tmp_path):
    records = joints_records(6)
    first = write_bag(bag_path(tmp_path, "ros1", "rec_0"), "ros1", records[:3])
    second = write_bag(bag_path(tmp_path, "ros1", "rec_1"), "ros1", records[3:])
    assert find_bag(tmp_path) == [first, second]
    found, _ = read(Trial(tmp_path), [first, second], JOINTS_WANTED)
    assert len(found["/joint_states"].t_ns) == 6


def test_find_bag_ignores_other_files(tmp_path):
    (tmp_path / "notes.txt").write_text("x")
    (tmp_path / "folder").mkdir()
    (tmp_path / "folder" / "other.mcap").write_bytes(b"")  # not named after its folder: no bag folder
    assert find_bag(tmp_path) == []


def random_bytes(path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(np.random.default_rng(3).bytes(4000))


UNREADABLE = {  # how a bag is broken -> (what find_bag finds, the start of the error)
    "random bytes": (lambda t: random_bytes(t / "trial.bag"), "trial.bag",
                     "not a readable ROS1 bag: bytes that should be text are not UTF-8)"),
    "ros1 header only": (lambda t: (t / "trial.bag").write_bytes(b"#ROSBAG V2.0\n"), "trial.bag",
                         "not a readable ROS1 bag: "),
    "mcap of random bytes": (lambda t: random_bytes(t / "grasp.mcap"), "grasp.mcap",
                             "not a readable MCAP bag: File magic is invalid."),
    "garbage metadata.yaml": (lambda t: (t / "grasp" / "metadata.yaml").write_text("a: [b\n c: d\n"), "grasp",
                              "not a readable ROS 2 bag: Could not load YAML from trial_003/grasp/metadata.yaml: "),
    "metadata.yaml of random bytes": (lambda t: random_bytes(t / "grasp" / "metadata.yaml"), "grasp",
                                      "not a readable ROS 2 bag: bytes that should be text are not UTF-8)"),
    "no metadata.yaml": (lambda t: (t / "grasp" / "grasp_0.db3").write_bytes(b"SQLite"), "grasp",
                         "a ROS 2 bag folder without metadata.yaml; `ros2 bag reindex` rebuilds it)"),
}


@pytest.mark.parametrize("broken", UNREADABLE)
def test_a_bag_that_cannot_be_opened_is_one_line_naming_it(tmp_path, broken):
    make, name, reason = UNREADABLE[broken]
    trial = tmp_path / "trial_003"
    (trial / "grasp").mkdir(parents=True)
    make(trial)
    paths = find_bag(trial)
    assert paths == [trial / name]
    with pytest.raises(TrialError) as error:
        bag_types(paths, f"trial_003/{name}")
    message = str(error.value)
    assert message.startswith(f"trial_003/{name}: cannot read the bag ({reason}"), message
    assert "\n" not in message and str(tmp_path) not in message


# --- reading topics ----------------------------------------------------------------------------

@pytest.mark.parametrize("kind", KINDS)
def test_read_topics_gives_header_times_and_joint_frame(tmp_path, kind):
    trial = Trial(tmp_path / "trial_007")
    path = write_bag(bag_path(trial.path, kind), kind, joints_records(effort=[0.5, 0.25]))
    found, notes = read(trial, [path], JOINTS_WANTED)
    data = found["/joint_states"]
    assert data.t_ns.tolist() == [T0 + i * 10_000_000 for i in range(5)]
    assert lines(notes) == ["/joint_states: 5 messages"]
    df = joint_frame(data)
    assert df["joint"].tolist()[:4] == ["a", "b", "a", "b"]
    assert df["position"].tolist()[:4] == [0, 0, 1, -1]
    assert np.isnan(df["velocity"]).all() and df["effort"].tolist()[:2] == [0.5, 0.25]


def test_unset_header_stamp_takes_the_bag_time(tmp_path):
    records = [("/joint_states", JOINT_STATE, T0 + 1000 * i + 7, joint_state(T0 + 1000 * i, ["a"], [i], stamped=i != 1))
               for i in range(3)]
    path = write_bag(tmp_path / "x.bag", "ros1", records)
    found, _ = read(Trial(tmp_path), [path], JOINTS_WANTED)
    assert found["/joint_states"].t_ns.tolist() == [T0, T0 + 1007, T0 + 2000]


def test_out_of_order_stamps_are_sorted_and_reported(tmp_path):
    order = [0, 2, 1, 3]
    records = [("/joint_states", JOINT_STATE, T0 + i, joint_state(T0 + 1000 * k, ["a"], [k]))
               for i, k in enumerate(order)]
    path = write_bag(tmp_path / "x.bag", "ros1", records)
    found, notes = read(Trial(tmp_path), [path], JOINTS_WANTED)
    data = found["/joint_states"]
    assert data.t_ns.tolist() == [T0 + 1000 * k for k in range(4)]
    assert [m.position[0] for m in messages(data)] == [0, 1, 2, 3]
    assert str(notes[-1]) == "x.bag: /joint_states time stamps were not in order; sorted (repair)"


@pytest.mark.parametrize("n", [5, 2 * FEW])  # messages decoded one by one, and in bulk
def test_a_stamp_far_from_both_neighbours_is_dropped_as_a_repair(tmp_path, n):
    records = joints_records(n)
    topic, msgtype, t, _ = records[2]
    records[2] = (topic, msgtype, t, joint_state(t + 10**15, ["a", "b"], [2, -2]))  # stamped 10^6 s late
    found, notes = read(Trial(tmp_path), [write_bag(tmp_path / "x.bag", "ros1", records)], JOINTS_WANTED)
    data = found["/joint_states"]
    kept = [i for i in range(n) if i != 2]
    assert data.t_ns.tolist() == [T0 + i * 10_000_000 for i in kept]
    assert [m.position[0] for m in messages(data)] == kept
    assert lines(notes) == [f"/joint_states: {n - 1} messages",
                     f"x.bag: /joint_states: 1 of {n} time stamps more than 60 s from both neighbours; "
                     "dropped (repair)"]


def test_missing_topic_names_the_topics_there_are(tmp_path):
    trial = Trial(tmp_path / "trial_007")
    path = write_bag(bag_path(trial.path, "ros1", "x"), "ros1", joints_records() + joints_records(topic="/b"))
    with pytest.raises(TrialError) as error:
        read(trial, [path], {"/bhand_node/tact_array": "bhand_controller/msg/TactileArray"})
    assert str(error.value) == "trial_007/x.bag: no topic /bhand_node/tact_array (has /b, /joint_states)"


def test_topic_of_another_type_is_an_error(tmp_path):
    path = write_bag(tmp_path / "x.bag", "ros1", joints_records())
    with pytest.raises(TrialError, match=r"x.bag: topic /joint_states is of type sensor_msgs/msg/JointState, "
                                         r"expected tactile_msgs/msg/TaxelArray$"):
        read(Trial(tmp_path), [path], {"/joint_states": "tactile_msgs/msg/TaxelArray"})


def test_bag_without_definitions_is_read_with_schemas(tmp_path):
    store = typestore()
    header = stamp(T0)
    pad = store.types["tactile_msgs/msg/TaxelPad"](name="p", rows=1, cols=2, values=np.array([1, np.nan], np.float32))
    taxels = store.types["tactile_msgs/msg/TaxelArray"](header=header, pads=[pad])
    path = write_bag(tmp_path / "bag", "sqlite3", [("/taxels", "tactile_msgs/msg/TaxelArray", T0, taxels)],
                     definitions=False)
    assert bag_types([path], "bag") == {"/taxels": "tactile_msgs/msg/TaxelArray"}
    found, _ = read(Trial(tmp_path), [path], {"/taxels": "tactile_msgs/msg/TaxelArray"})
    assert messages(found["/taxels"])[0].pads[0].values[0] == 1.0


def test_type_found_nowhere_is_an_error_naming_topic_and_type(tmp_path):
    store = custom_store()
    grip = store.types[CUSTOM](header=stamp(T0, store), force=1.0)
    path = write_bag(tmp_path / "bag", "sqlite3", [("/grip", CUSTOM, T0, grip)], store=store, definitions=False)
    with pytest.raises(TrialError) as error:
        read(Trial(tmp_path), [path], {"/grip": CUSTOM})
    assert str(error.value) == (f"{tmp_path.name}/bag: topic /grip is of type {CUSTOM}, which neither the bag nor "
                                "schemas/ defines")


def test_custom_type_with_embedded_definition_reads(tmp_path):
    store = custom_store()
    grip = store.types[CUSTOM](header=stamp(T0, store), force=2.5)
    path = write_bag(tmp_path / "x.bag", "ros1", [("/grip", CUSTOM, T0, grip)], store=store)
    found, _ = read(Trial(tmp_path), [path], {"/grip": CUSTOM})
    assert messages(found["/grip"])[0].force == 2.5


def test_empty_topic_is_an_error(tmp_path):
    with Ros1Writer(tmp_path / "x.bag") as writer:
        writer.add_connection("/joint_states", JOINT_STATE, typestore=typestore())
    with pytest.raises(TrialError, match=r"x.bag: topic /joint_states holds no messages$"):
        read(Trial(tmp_path), [tmp_path / "x.bag"], JOINTS_WANTED)


def test_unreadable_bag_is_an_error(tmp_path):
    trial = Trial(tmp_path / "trial_001")
    trial.path.mkdir()
    (trial.path / "broken.bag").write_bytes(b"#ROSBAG V2.0\nnot really")
    with pytest.raises(TrialError, match=r"^trial_001/broken.bag: cannot read the bag \("):
        read(trial, [trial.path / "broken.bag"], JOINTS_WANTED)


def test_a_bag_damaged_after_its_index_fails_while_reading(tmp_path):
    trial = Trial(tmp_path / "trial_001")
    path = write_bag(bag_path(trial.path, "ros1", "x"), "ros1", joints_records(20))
    data = path.read_bytes()
    path.write_bytes(data.replace(b"op=\x02", b"op=\x09", 1))  # the first message record's opcode
    assert bag_types([path], "trial_001/x.bag")  # its index still opens
    with pytest.raises(TrialError, match=r"^trial_001/x.bag: cannot read the bag \(not a readable ROS1 bag: [^\n]+\)$"):
        read(trial, [path], JOINTS_WANTED)


def test_topics_for_applies_overrides_and_rejects_unknown_streams(tmp_path):
    defaults = {"taxels": "/t", "joints": "/j"}
    trial = Trial(tmp_path / "trial_003")
    assert topics_for(trial, defaults, ConvertOptions(topics={"joints": "/x"})) == {"taxels": "/t", "joints": "/x"}
    assert topics_for(trial, defaults, None) == defaults
    with pytest.raises(TrialError, match=r"^trial_003: --topic names unknown stream 'taxel' \(this source reads "
                                         r"taxels, joints\)$"):
        topics_for(trial, defaults, ConvertOptions(topics={"taxel": "/x"}))
    with pytest.raises(TrialError, match=r"^trial_003: --topic gives taxels and joints one topic, /j; each stream "
                                         r"needs its own$"):
        topics_for(trial, defaults, ConvertOptions(topics={"taxels": "/j"}))


def test_joint_frame_of_several_layouts_out_of_order_keeps_time_and_joint_order(tmp_path):
    n = 2 * FEW  # enough messages of each length to be decoded in bulk
    names = [["a", "b"] if i % 2 == 0 else ["c"] for i in range(n)]
    order = [i ^ 1 for i in range(n)]  # message i is the (i ^ 1)-th in time: every pair swapped
    records = [("/joint_states", JOINT_STATE, T0 + i,
                joint_state(T0 + 1000 * k, names[i], [10 * k + j for j in range(len(names[i]))]))
               for i, k in enumerate(order)]
    found, _ = read(Trial(tmp_path), [write_bag(tmp_path / "x.bag", "ros1", records)], JOINTS_WANTED)
    data = found["/joint_states"]
    assert len(data.groups) == 2
    df = joint_frame(data)
    expected = [(k, name, 10 * k + j) for k in range(n) for j, name in enumerate(names[k ^ 1])]
    assert list(zip((df["t_ns"] - T0) // 1000, df["joint"], df["position"])) == expected


@pytest.mark.parametrize("kind", ["ros1", "mcap"])
def test_messages_that_cannot_be_deserialised_are_counted_and_left_out(tmp_path, kind):
    store = typestore()
    records = joints_records(20)
    path = bag_path(tmp_path, kind)
    serialise = store.serialize_ros1 if kind == "ros1" else store.serialize_cdr
    raws = [bytes(serialise(msg, JOINT_STATE)) for *_, msg in records]
    raws[3] = raws[3][:-12]  # cut short
    if kind == "ros1":
        with Ros1Writer(path) as writer:
            connection = writer.add_connection("/joint_states", JOINT_STATE, typestore=store)
            for (_, _, t, _), raw in zip(records, raws):
                writer.write(connection, t, raw)
    else:
        with Ros2Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
            connection = writer.add_connection("/joint_states", JOINT_STATE, typestore=store)
            for (_, _, t, _), raw in zip(records, raws):
                writer.write(connection, t, raw)
    found, notes = read(Trial(tmp_path), [path], JOINTS_WANTED)
    assert len(found["/joint_states"].t_ns) == 19
    assert f"{path.name}: /joint_states: 1 of 20 messages cannot be deserialised; left out (loss)" in lines(notes)
    assert [m.position[0] for m in messages(found["/joint_states"])] == [i for i in range(20) if i != 3]
