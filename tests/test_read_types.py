"""Typed read-back of MCAP episodes edited or produced by another tool: every field and topic is
checked where it is read (one line naming the file and the field), validate flags each; a FIFO
named like an episode is refused at once; an empty stream is an empty table; ids are shown
escaped and held by one file only; phases outside the recording or with gaps are flagged."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from mcap.writer import CompressionType, Writer

import tactile_data as td
import tactile_data.formats.mcap_episode as mcap_episode
from conftest import T0
from tactile_data.errors import EpisodeFileError
from tactile_data.formats.episode_record import episode_fields
from tactile_data.formats.episode_writer import write_episode
from tactile_data.formats.mcap_episode import METADATA_NAME, McapEpisodeWriter
from tactile_data.info import describe
from tactile_data.locate import locate
from tactile_data.ros.messages import Message, episode_info_message, time_of
from tactile_data.ros.typestore import msgdef, typestore
from tactile_data.validate import validate_mcap
from tactile_data.viewer import episodes_at


def with_fields(monkeypatch, tmp_path, episode, **texts):
    """The episode written by our writer with some metadata fields replaced by ``texts`` (JSON text)."""
    real = episode_fields
    monkeypatch.setattr(mcap_episode, "episode_fields", lambda e: {**real(e), **texts})
    write_episode(episode, tmp_path, ("mcap",))
    monkeypatch.setattr(mcap_episode, "episode_fields", real)
    return tmp_path / "episodes" / f"{episode.episode_id}.mcap"


@pytest.mark.parametrize(("texts", "says"), [
    ({"meta": "[]"}, "field meta is [], not an object (whose prototype is an integer or null)"),
    ({"episode_id": "42"}, "field episode_id is 42, not a non-empty string"),
    ({"phases": '{"grasp": ["a", 2]}'}, "field phases is {\"grasp\": [\"a\", 2]}, not {phase: [start_ns, end_ns]}"),
    ({"report": '[{"kind": "bogus", "text": "x"}]'}, "field report is"),
    ({"meta": "{not json"}, "field meta is not JSON"),
    ({"meta": "[" * 50_000 + "]" * 50_000}, "field meta nests deeper than 64 levels"),
])
def test_a_metadata_field_of_the_wrong_type_is_one_line_naming_the_file_and_field(monkeypatch, tmp_path, episode,
                                                                                  texts, says):
    path = with_fields(monkeypatch, tmp_path, episode, **texts)
    with pytest.raises(EpisodeFileError) as error:
        td.read_episode(path)
    assert str(error.value).startswith(f"{path}: metadata record: {says}") and "\n" not in str(error.value)
    assert describe(locate(path))[1] == [str(error.value)]
    assert any(p.startswith(f"{path.name}: metadata record: {says}") for p in validate_mcap(path))


def test_a_topic_carrying_another_type_is_refused_and_flagged(tmp_path, episode):
    types = typestore().types
    joints = types["sensor_msgs/msg/JointState"](header=types["std_msgs/msg/Header"](stamp=time_of(T0), frame_id="imu"),
                                                 name=["a"], position=np.zeros(1), velocity=np.zeros(0),
                                                 effort=np.zeros(0))
    path = tmp_path / "trial_042.mcap"
    with McapEpisodeWriter(path) as writer:
        writer.write(Message(T0, "/imu", "sensor_msgs/msg/JointState", joints))
        writer.finish(dataclasses.replace(episode, phases={}))
    with pytest.raises(EpisodeFileError, match="/imu carries sensor_msgs/msg/JointState, not sensor_msgs/msg/Imu$"):
        td.read_episode(path)
    assert "trial_042.mcap: /imu carries sensor_msgs/msg/JointState, not sensor_msgs/msg/Imu" in validate_mcap(path)


def test_an_episode_info_whose_meta_json_is_not_json_is_flagged(tmp_path, episode):
    info = episode_info_message(episode, T0)
    info.data.meta_json = "{not json"
    path = tmp_path / "trial_042.mcap"
    with McapEpisodeWriter(path) as writer:
        writer.write(info)
        writer.finish(dataclasses.replace(episode, phases={}))
    assert any(p.startswith("trial_042.mcap: /episode_info: meta_json is not JSON") for p in validate_mcap(path))


def test_a_stream_with_a_channel_and_no_message_is_an_empty_table(tmp_path, episode):
    path = tmp_path / "trial_042.mcap"
    with path.open("wb") as f:
        writer = Writer(f, compression=CompressionType.ZSTD)
        writer.start(profile="ros2", library="another tool")
        for topic, typename in (("/imu", "sensor_msgs/msg/Imu"), ("/imu/aux", "tactile_msgs/msg/ImuAux")):
            schema = writer.register_schema(name=typename, encoding="ros2msg", data=msgdef(typename).encode())
            writer.register_channel(topic=topic, message_encoding="cdr", schema_id=schema)
        writer.add_metadata(METADATA_NAME, episode_fields(dataclasses.replace(episode, phases={})))
        writer.finish()
    read = td.read_episode(path)
    imu = read.stream("imu")
    assert imu.empty and imu.columns[0] == "t_ns" and "temperature_c" in imu.columns and imu["t_ns"].dtype == np.int64
    assert read.time_range is None


def test_a_fifo_named_like_an_episode_is_refused_at_once_by_every_reader(tmp_path, episode):
    """In a real process: a stuck open() of a FIFO would ignore SIGTERM (the timeout kills it)."""
    write_episode(episode, tmp_path, ("mcap",))
    fifo = tmp_path / "episodes" / "evil.mcap"
    os.mkfifo(fifo)
    script = textwrap.dedent(f"""
        import json, sys
        import tactile_data as td
        from tactile_data.cli import main
        from tactile_data.errors import EpisodeFileError
        try:
            td.read_episode({str(fifo)!r})
        except EpisodeFileError as error:
            print(error, file=sys.stderr)
        folder = {str(tmp_path / "episodes")!r}
        codes = [main(["validate", folder]), main(["info", folder]), main(["annotate", folder]),
                 main(["view", folder, "--save", {str(tmp_path / "x.rrd")!r}])]
        print(json.dumps(codes))
    """)
    started = time.monotonic()
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert time.monotonic() - started < 60
    assert json.loads(done.stdout.strip().splitlines()[-1]) == [1, 1, 1, 1], done.stderr
    said = done.stdout + done.stderr
    assert f"{fifo}: not a regular file (a FIFO); only regular files are read\n" in said  # read_episode
    assert "problem: evil.mcap: not a regular file (a FIFO); only regular files are read" in said  # validate
    assert said.count("not a regular file (a FIFO)") == 5 and "Traceback" not in said


def test_info_shows_an_id_holding_a_newline_or_escape_escaped(tmp_path, episode):
    evil = "trial\n\x1b[31mred"
    write_episode(dataclasses.replace(episode, episode_id=evil), tmp_path, ("mcap",))
    lines, problems = describe(locate(tmp_path / "episodes"))
    assert problems == [] and lines[1].startswith(f"{evil!r}  source=exo")
    assert "\x1b" not in "\n".join(lines) and len("\n".join(lines).splitlines()) == len(lines)


def test_two_files_holding_one_episode_id_count_once_and_are_named(tmp_path, episode):
    write_episode(episode, tmp_path, ("mcap",))
    original = tmp_path / "episodes" / "trial_042.mcap"
    copy = original.with_name("trial_042_backup.mcap")
    copy.write_bytes(original.read_bytes())
    lines, problems = describe(locate(tmp_path))
    assert lines[0].startswith("1 episodes (2 MCAP file(s)")
    assert problems == [f"{copy}: holds episode 'trial_042', as {original} does: left out (one id, one episode; "
                        "rename or remove one of them)"]
    skipped: list[EpisodeFileError] = []
    assert [e.episode_id for e in episodes_at(tmp_path, on_error=skipped.append)] == ["trial_042"]
    assert [str(error) for error in skipped] == problems


def test_validate_flags_phases_outside_the_recording_and_gaps_in_automatic_ones(tmp_path, episode):
    end = T0 + 490_000_000  # the episode's last sample is at T0 + 0.49 s
    auto = dataclasses.replace(episode, phases_method="auto", phases={
        "approach": (T0, T0 + 100), "grasp": (T0 + 200, T0 + 300), "lift": (T0 + 300, end + 10**9)})
    write_episode(auto, tmp_path, ("mcap",))
    problems = validate_mcap(tmp_path / "episodes" / "trial_042.mcap")
    assert "trial_042.mcap: a gap of 100 ns between approach and grasp (automatic phases are contiguous)" in problems
    assert any(p.startswith(f"trial_042.mcap: lift [{T0 + 300}, {end + 10**9}] lies outside the recording [")
               for p in problems)
    manual = dataclasses.replace(auto, episode_id="manual", phases_method="manual",
                                 phases={**auto.phases, "lift": (T0 + 300, end)})
    write_episode(manual, tmp_path, ("mcap",))
    assert validate_mcap(tmp_path / "episodes" / "manual.mcap") == []  # an annotator's gap is kept as given


def test_a_valid_episode_reads_back_with_its_fields(tmp_path, episode):
    write_episode(episode, tmp_path, ("mcap",))
    path = tmp_path / "episodes" / "trial_042.mcap"
    assert validate_mcap(path) == []
    read = td.read_episode(path)
    assert (read.meta, read.phases) == (episode.meta, episode.phases)
    assert json.loads(episode_fields(read)["meta"]) == episode.meta
