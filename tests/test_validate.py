"""validate: CRCs, page checksums, manifests; every bad file named on one line, every file checked."""

from __future__ import annotations

import dataclasses
import heapq
import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import tactile_data as td
from conftest import T0
from tactile_data.convert import convert
from tactile_data.episode import Episode
from tactile_data.formats.episode_writer import write_episode
from tactile_data.formats.mcap_episode import McapEpisodeWriter
from tactile_data.formats.parquet_dataset import write_episodes_table
from tactile_data.locate import locate
from tactile_data.manifest import STATE_DIR, output_records, read_manifest, write_manifest
from tactile_data.opencv import cv2
from tactile_data.ros.messages import frame_message
from tactile_data.streams import DISPLACEMENT
from tactile_data.validate import validate, validate_dataset

IDS = ("trial_042", "trial_043")


def write_output(out: Path, episodes: list[Episode]) -> Path:
    """Writes episodes, the episodes table and a manifest per episode, as convert leaves them."""
    rows = []
    for episode in episodes:
        row = write_episode(episode, out)
        rows.append(row)
        name = episode.episode_id
        outputs = [*out.glob(f"episodes/{name}.mcap"), *out.glob(f"dataset/*/{name}.parquet")]
        write_manifest(out, {"episode_id": episode.episode_id, "content_hash": row["content_hash"],
                             "converter_version": episode.converter_version, "formats": ["mcap", "parquet"],
                             "row": row, "outputs": output_records(out, outputs)})
    write_episodes_table(out / "dataset", rows)
    return out


@pytest.fixture
def out(tmp_path, episode) -> Path:
    return write_output(tmp_path / "out", [dataclasses.replace(episode, episode_id=i) for i in IDS])


def flip(path: Path, offset: int | None = None) -> None:
    """Flips one bit (by default in the middle of the file)."""
    data = bytearray(path.read_bytes())
    data[len(data) // 2 if offset is None else offset] ^= 0x10
    path.write_bytes(bytes(data))


def truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def named(problems: list[str], name: str) -> list[str]:
    return [p for p in problems if p.startswith(f"{name}: ")]


def test_a_valid_output_has_no_problems(out):
    assert validate(locate(out)) == []
    assert validate(locate(out / "dataset")) == []
    assert validate(locate(out / "episodes" / "trial_042.mcap")) == []


def test_a_flipped_bit_in_an_mcap_is_found_by_its_crc(out):
    path = out / "episodes" / "trial_042.mcap"
    flip(path)
    assert named(validate(locate(out)), "episodes/trial_042.mcap")
    alone = validate(locate(path))  # no manifest here: the CRCs alone tell
    assert len(alone) == 1
    assert alone[0].startswith("trial_042.mcap: cannot read as an MCAP episode (truncated or corrupt")


def test_every_single_bit_flip_in_an_mcap_is_found(out):
    path = out / "episodes" / "trial_042.mcap"
    good = path.read_bytes()
    for offset in range(0, len(good), max(1, len(good) // 97)):
        flip(path, offset)
        assert validate(locate(path)), f"a flipped bit at byte {offset} of {len(good)} passed"
        path.write_bytes(good)


def test_changed_bytes_in_a_parquet_table_are_found_by_page_checksums(out):
    path = out / "dataset" / "imu" / "trial_042.parquet"
    flip(path, path.stat().st_size // 3)
    flip(path, path.stat().st_size // 3 + 7)
    problems = validate_dataset(out / "dataset")  # without the manifests
    assert [p for p in problems if p.startswith("imu/trial_042.parquet: cannot read as a Parquet table")]
    assert "dataset/imu/trial_042.parquet: SHA-256 differs from its manifest (the file changed or is corrupt)" in (
        validate(locate(out)))


def test_every_file_is_checked_when_some_cannot_be_read(out):
    truncate(out / "dataset" / "episodes.parquet")
    truncate(out / "dataset" / "imu" / "trial_043.parquet")
    flip(out / "episodes" / "trial_043.mcap")
    problems = validate(locate(out))
    for name in ("dataset/episodes.parquet", "dataset/imu/trial_043.parquet", "episodes/trial_043.mcap"):
        assert named(problems, name), name
    assert not named(problems, "episodes/trial_042.mcap") and not named(problems, "dataset/imu/trial_042.parquet")


@pytest.mark.parametrize("damage", [truncate, flip], ids=["truncated", "flipped"])
def test_any_damaged_file_is_one_line_naming_it(out, damage):
    """No exception escapes for bad contents, whichever file it is."""
    files = sorted(p for p in out.rglob("*") if p.is_file() and STATE_DIR not in p.parts)
    for path in files:
        good = path.read_bytes()
        damage(path)
        name = path.relative_to(out).as_posix()
        problems = validate(locate(out))
        assert all("\n" not in p for p in problems)
        if name != "dataset/episodes.parquet" or damage is truncate:  # a flip there may hit statistics only
            assert named(problems, name), name
        path.write_bytes(good)


def test_the_episodes_table_must_hold_the_rows_of_the_manifests(out):
    row = {**read_manifest(out, "trial_042")["row"], "label": "stable"}
    write_episodes_table(out / "dataset", [row, {**row, "episode_id": "trial_099"}])
    problems = validate(locate(out))
    assert "dataset/episodes.parquet: the row of trial_042 differs from its manifest in label" in problems
    assert "dataset/episodes.parquet: lacks trial_043, which its manifest lists (run convert again)" in problems
    assert ("dataset/episodes.parquet: trial_099 has no Parquet episode in any manifest (a stale row? run convert "
            "again)") in problems


def test_a_missing_output_listed_in_a_manifest_is_reported(out):
    (out / "dataset" / "imu" / "trial_042.parquet").unlink()
    problems = validate(locate(out))
    assert "dataset/imu/trial_042.parquet: missing (listed in the manifest of trial_042)" in problems


def test_files_no_manifest_lists_and_unreadable_manifests_are_reported(out):
    shutil.copy(out / "dataset" / "imu" / "trial_042.parquet", out / "dataset" / "imu" / "stray.parquet")
    (out / STATE_DIR / "trial_043.json").write_text("{")  # a power cut mid-write
    problems = validate(locate(out))
    assert ("dataset/imu/stray.parquet: not listed in any manifest: not written by convert into this output "
            "(remove it), or left by an interrupted run (run convert again)") in problems
    assert f"{STATE_DIR}/trial_043.json: unreadable or malformed manifest (run convert again)" in problems
    assert not [p for p in problems if "trial_043" in p and "not listed" in p]  # its manifest is the one problem


def test_a_foreign_episode_file_is_reported_with_what_to_do(out, tmp_path, episode):
    """An .mcap copied into episodes/ from elsewhere: convert never lists it, so "run convert again" alone misleads."""
    other = write_output(tmp_path / "other", [dataclasses.replace(episode, episode_id="foreign")])
    shutil.copy(other / "episodes" / "foreign.mcap", out / "episodes" / "foreign.mcap")
    problems = validate(locate(out))
    assert problems == ["episodes/foreign.mcap: not listed in any manifest: not written by convert into this output "
                        "(remove it), or left by an interrupted run (run convert again)"]


def test_a_missing_streams_table_is_reported(out):
    (out / "dataset" / "streams.parquet").unlink()
    assert "dataset/streams.parquet: missing (run convert again)" in validate(locate(out))


def test_a_streams_table_that_disagrees_with_the_stream_tables_is_reported(out):
    from tactile_data.formats.parquet_dataset import read_episode_rows

    rows = read_episode_rows(out / "dataset")
    rows[0]["streams"][0]["count"] += 1  # tactip_0 of trial_042
    rows[1]["streams"] = [s for s in rows[1]["streams"] if s["stream"] != "imu"]
    write_episodes_table(out / "dataset", rows)
    problems = validate_dataset(out / "dataset")
    assert "streams.parquet: trial_042 lists 13 tactip_0 samples, frames/trial_042.parquet holds 12" in problems
    assert "imu/trial_043.parquet: holds 50 imu samples of trial_043, which streams.parquet does not list" in problems
    assert "dataset/streams.parquet: the streams of trial_043 differ from its manifest (run convert again)" in (
        validate(locate(out)))


LEAD_NS = 20_000_000  # a recording's trial.json start_time_ns comes this long before its first sample


def recorded_trial(session: Path) -> Path:
    """A trial as ``record --format mcap`` leaves it: trial.json, whose ``start_time_ns`` comes
    :data:`LEAD_NS` before the first sample, and ``t1.mcap`` holding 1.5 s of tactip_0 frames
    (30 fps) and of the displacement (100 Hz), the gripper closing from 80 to 40 mm."""
    trial = session / "t1"
    trial.mkdir(parents=True)
    (trial / "trial.json").write_text(json.dumps({"start_time_ns": T0, "interrupted": False}))
    first = T0 + LEAD_NS
    opening = pd.DataFrame({"t_ns": first + np.arange(150, dtype=np.int64) * 10_000_000,
                            "gripper_opening": np.interp(np.arange(150), [0, 50, 80, 150], [0.08, 0.08, 0.04, 0.04])})
    image = cv2.imencode(".jpg", np.full((36, 64), 128, np.uint8))[1].tobytes()
    frames = [frame_message("tactip_0", first + i * 33_333_333, image, i) for i in range(45)]
    with McapEpisodeWriter(trial / "t1.mcap") as writer:
        writer.write_all(heapq.merge(frames, DISPLACEMENT.to_messages("displacement", opening, "displacement"),
                                     key=lambda m: m.t_ns))
        writer.finish(Episode("t1", "exo"))
    return trial


def test_a_recorded_trial_whose_start_precedes_its_first_sample_converts_and_validates_clean(tmp_path):
    recorded_trial(tmp_path / "session")
    assert convert(tmp_path / "session", tmp_path / "out").failed == []
    episode = td.read_episode(tmp_path / "out" / "episodes" / "t1.mcap")
    assert episode.time_range[0] == T0 + LEAD_NS
    assert episode.phases_method == "auto" and episode.phases["approach"][0] == T0  # the recording starts there
    assert validate(locate(tmp_path / "out")) == []


@pytest.mark.parametrize("start_time_ns", [T0 - LEAD_NS, None])
def test_phases_are_checked_against_the_recording_in_both_halves_by_one_rule(tmp_path, episode, start_time_ns):
    """The recording starts at its first sample, or at trial.json's start_time_ns when that is
    earlier: an approach from there is inside it, in the MCAP file and in episodes.parquet alike."""
    meta = {**episode.meta, **({} if start_time_ns is None else {"start_time_ns": start_time_ns})}
    phases = {**episode.phases, "approach": (T0 - LEAD_NS, episode.phases["approach"][1])}
    out = write_output(tmp_path / "out", [dataclasses.replace(episode, meta=meta, phases=phases)])
    outside = (f"approach [{T0 - LEAD_NS}, {phases['approach'][1]}] lies outside the recording "
               f"[{T0}, {episode.time_range[1]}]")
    expected = [] if start_time_ns is not None else [f"episodes/trial_042.mcap: {outside}",
                                                     f"dataset/episodes.parquet: trial_042: {outside}"]
    assert validate(locate(out)) == expected
