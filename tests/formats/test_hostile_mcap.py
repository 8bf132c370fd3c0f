"""Bounded reads: MCAP files whose chunks declare or inflate to gigabytes, or hold millions of tiny
messages, and recorded frames declaring 30000 x 30000 pixels, are refused in one line naming the
file and the declared size, in seconds and within a small memory; episodes our writer produces,
however well they compress, are read."""

from __future__ import annotations

import json
import resource
import struct
import subprocess
import sys
import textwrap
import time
import zlib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Message

import tactile_data as td
from conftest import T0
from tactile_data.convert import convert
from tactile_data.episode import Episode, Frame
from tactile_data.errors import EpisodeFileError
from tactile_data.formats.episode_writer import write_episode
from tactile_data.formats.mcap_episode import McapEpisodeWriter
from tactile_data.formats.mcap_records import (
    BUDGET_BYTES,
    BUDGET_MESSAGES,
    INFLATION,
    MAX_CHUNK_BYTES,
    BoundsError,
    McapFile,
)
from tactile_data.info import describe
from tactile_data.locate import locate
from tactile_data.opencv import cv2
from tactile_data.ros.messages import frame_message
from tactile_data.synth.robotiq import JOINT_NAMES, PADS
from tactile_data.validate import validate_mcap

SKIPPABLE_FRAME = 0x184D2A50  # a zstd frame that decoders skip: pads a payload to the chunk's length
GiB = 1 << 30


def noise_jpegs(n: int, shape: tuple[int, int] = (120, 160)) -> list[bytes]:
    rng = np.random.default_rng(n)
    return [cv2.imencode(".jpg", rng.integers(0, 256, shape, dtype=np.uint8), [cv2.IMWRITE_JPEG_QUALITY, 100])[1]
            .tobytes() for _ in range(n)]


def one_chunk_episode(out: Path) -> Path:
    """A real episode whose one zstd chunk holds ~110 KB of incompressible frames."""
    frames = pd.DataFrame({"t_ns": T0 + np.arange(4) * 33_000_000, "frame": np.arange(4, dtype=np.int32),
                           "image": [Frame(jpeg, "jpeg") for jpeg in noise_jpegs(4)]})
    write_episode(Episode("trial_000", "exo", sources={"tactip_0": frames}), out, ("mcap",))
    return out / "episodes" / "trial_000.mcap"


RECORD = 9 + 22 + 8  # a message record of 8 bytes of data: opcode, length, its fields and the data


def bomb(size: int) -> tuple[bytes, int]:
    """A real zstd frame of about ``size`` bytes of tiny message records; returns it and its size."""
    rb = RecordBuilder()
    Message(channel_id=1, log_time=T0, publish_time=T0, sequence=0, data=b"\0" * 8).write(rb)
    record = rb.end()
    assert len(record) == RECORD
    block = record * ((1 << 20) // len(record))
    blocks = max(size // len(block), 1)
    compressor = zstandard.ZstdCompressor().compressobj(size=blocks * len(block))
    return b"".join([*(compressor.compress(block) for _ in range(blocks)), compressor.flush()]), blocks * len(block)


def patch_chunk(path: Path, *, declared: int, payload: bytes | None = None, messages: int | None = None) -> None:
    """Makes every chunk of the file and its index declare ``declared`` bytes uncompressed (and
    hold ``payload``, padded to the chunk's length), and the statistics ``messages`` messages
    (``None``: as they are), with data section and summary CRCs that match again."""
    data = bytearray(path.read_bytes())
    with path.open("rb") as f:
        indexes = make_reader(f).get_summary().chunk_indexes
    for index in indexes:
        size_at = index.chunk_start_offset + 1 + 8 + 16  # opcode, length, start and end time
        compression = struct.unpack_from("<I", data, size_at + 12)[0]
        data_at = size_at + 12 + 4 + compression
        length = struct.unpack_from("<Q", data, data_at)[0]
        if payload is not None:
            pad = length - len(payload) - 8
            data[data_at + 8:data_at + 8 + length] = payload + struct.pack("<II", SKIPPABLE_FRAME, pad) + bytes(pad)
            struct.pack_into("<I", data, size_at + 8, 0)  # no chunk CRC: the bounds alone refuse it
        struct.pack_into("<Q", data, size_at, declared)
    summary_start = struct.unpack_from("<Q", data, len(data) - 8 - 29 + 9)[0]
    at = summary_start
    while data[at] != Opcode.FOOTER:
        length = struct.unpack_from("<Q", data, at + 1)[0]
        if data[at] == Opcode.CHUNK_INDEX:
            struct.pack_into("<Q", data, at + 9 + length - 8, declared)  # its last field
        elif data[at] == Opcode.STATISTICS and messages is not None:
            struct.pack_into("<Q", data, at + 9, messages)  # its first field
        at += 9 + length
    data_end = summary_start - 13
    struct.pack_into("<I", data, data_end + 9, zlib.crc32(bytes(data[:data_end])))
    struct.pack_into("<I", data, len(data) - 8 - 4, zlib.crc32(bytes(data[summary_start:len(data) - 8 - 4])))
    path.write_bytes(bytes(data))


def hostile(tmp_path: Path, name: str, *, megabytes: int, declared: int | None = None,
            honest: bool = False) -> Path:
    """A real episode whose chunk holds a zstd bomb of ``megabytes``; its statistics declare the
    messages it holds (``honest``) or the few the episode held."""
    path = one_chunk_episode(tmp_path / name)
    payload, size = bomb(megabytes << 20)
    patch_chunk(path, declared=size if declared is None else declared, payload=payload,
                messages=size // RECORD if honest else None)
    return path


def refusals(path: Path) -> list[str]:
    """What read_episode, validate and info say of one file."""
    with pytest.raises(EpisodeFileError) as read:
        episode = td.read_episode(path)
        for stream in episode.streams:
            episode.stream(stream)
    return [str(read.value), *validate_mcap(path), *describe(locate(path))[1]]


def test_a_chunk_declaring_16_gib_is_refused_unread_by_every_reader(tmp_path):
    path = one_chunk_episode(tmp_path)
    patch_chunk(path, declared=16 * GiB)
    started = time.monotonic()
    said = refusals(path)
    assert time.monotonic() - started < 10
    assert said[0] == (f"{path}: a chunk declares 17,179,869,184 bytes uncompressed, more than an episode's chunk "
                       f"holds (at most {MAX_CHUNK_BYTES:,}): refused unread")
    assert said[1] == f"trial_000.mcap: {said[0].removeprefix(f'{path}: ')}"
    assert said[2] == said[0]


@pytest.mark.parametrize(("megabytes", "declared", "honest", "says"), [
    (200, None, True, "more than an episode's chunk holds"),  # a real 200 MB payload, declared as it is
    (200, 1 << 20, False, "a chunk declaring 1,048,576 bytes uncompressed inflates to more"),  # its header lies
    # a million tiny messages would take half a minute: refused from the statistics, or when they lie
    (40, None, True, f"declares 1,075,440 messages, more than a file of 116,381 bytes may hold (at most "
                     f"{BUDGET_MESSAGES:,}: a decompression bomb?)"),
    (40, None, False, "holds more messages than the 5 its summary declares"),
])
def test_a_real_zstd_bomb_is_refused_in_one_line(tmp_path, megabytes, declared, honest, says):
    path = hostile(tmp_path, "out", megabytes=megabytes, declared=declared, honest=honest)
    assert path.stat().st_size < 200_000
    started = time.monotonic()
    said = refusals(path)
    assert time.monotonic() - started < 10
    assert len(said) == 3 and all(says in line for line in said) and all("\n" not in line for line in said)


def test_a_file_without_a_summary_is_counted_as_it_is_read(tmp_path):
    """A recording cut after its chunk, before anything declares its messages, holding a million
    tiny messages: refused at the budget, not read to its end."""
    path = hostile(tmp_path, "out", megabytes=40)
    with path.open("rb") as f:
        (index,) = make_reader(f).get_summary().chunk_indexes
    path.write_bytes(path.read_bytes()[:index.chunk_start_offset + index.chunk_length])
    started = time.monotonic()
    with path.open("rb") as f, pytest.raises(BoundsError, match=f"the file holds {BUDGET_MESSAGES + 1:,} messages, "
                                                               f"more than a file of {path.stat().st_size:,} bytes"):
        for _ in McapFile(f).records():
            pass
    assert time.monotonic() - started < 5


def many_chunk_episode(path: Path, chunks: int) -> Path:
    """A real episode of one frame per chunk (a recording's flushes)."""
    path.parent.mkdir(parents=True)
    with McapEpisodeWriter(path, live=True) as writer:
        for i, jpeg in enumerate(noise_jpegs(chunks)):
            writer.write(frame_message("tactip_0", T0 + i * 33_333_333, jpeg, i))
            writer.flush()
        writer.finish(Episode(path.stem, "exo"))
    return path


def gigabytes_in_chunks(tmp_path: Path, name: str) -> Path:
    """A 1.2 MB episode of 48 chunks, each a real zstd bomb inflating to 60 MiB: 2.8 GiB in all,
    each chunk within the bound of one."""
    path = many_chunk_episode(tmp_path / name / "episodes" / "trial_000.mcap", 48)
    payload, size = bomb(60 << 20)
    patch_chunk(path, declared=size, payload=payload, messages=48 * (size // RECORD))
    return path


def test_chunks_inflating_to_gigabytes_in_all_are_refused_unread(tmp_path):
    path = gigabytes_in_chunks(tmp_path, "out")
    size = path.stat().st_size
    assert size < 1_500_000
    started = time.monotonic()
    said = refusals(path)
    assert time.monotonic() - started < 10
    limit = max(BUDGET_BYTES, INFLATION * size)
    says = (f"its chunks declare 3,019,835,520 bytes uncompressed, more than a file of {size:,} bytes may inflate "
            f"to (at most {limit:,}: a decompression bomb?): refused unread")
    assert said == [f"{path}: {says}", f"trial_000.mcap: {says}", f"{path}: {says}"]


def idle_hand(n: int) -> Episode:
    """A Robotiq episode of ``n`` cycles at 100 Hz in which nothing moves or touches: constant
    joints, every taxel zero (an idle hand, an approach)."""
    t = T0 + np.arange(n, dtype=np.int64) * 10_000_000
    joints = pd.DataFrame({"t_ns": np.repeat(t, len(JOINT_NAMES)), "joint": list(JOINT_NAMES) * n,
                           "position": 0.25, "velocity": np.nan, "effort": np.nan})
    taxels = pd.DataFrame([(ti, pad.name, pad.rows, pad.cols, np.zeros(pad.rows * pad.cols, np.float32))
                           for ti in t for pad in PADS], columns=["t_ns", "pad", "rows", "cols", "values"])
    return Episode("idle", "robotiq", sources={"joints": joints, "taxels": taxels.astype({"rows": np.int16,
                                                                                          "cols": np.int16})})


def test_an_idle_hands_episode_that_compresses_50_times_is_read_described_and_valid(tmp_path):
    write_episode(idle_hand(1500), tmp_path, ("mcap",))
    path = tmp_path / "episodes" / "idle.mcap"
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary.statistics.message_count > 10_000
    assert max(c.uncompressed_size / c.compressed_size for c in summary.chunk_indexes) > 50  # the old bound's refusal
    episode = td.read_episode(path)
    taxels = episode.stream("taxels")
    assert len(taxels) == 1500 * len(PADS) and not np.concatenate(taxels["values"].to_list()).any()
    assert set(episode.stream("joints")["position"]) == {0.25}
    assert validate_mcap(path) == []
    lines, problems = describe(locate(path))
    assert problems == [] and any("taxels" in line for line in lines)


def test_hostile_files_are_answered_in_seconds_within_1_gib_of_address_space(tmp_path):
    """In a child process limited to 1 GiB: the CLI refuses each file (exit 2 for the one file
    named, 1 for one bad file among good ones), no MemoryError."""
    files = [hostile(tmp_path, "big", megabytes=200), hostile(tmp_path, "lies", megabytes=200, declared=1 << 20),
             gigabytes_in_chunks(tmp_path, "in_all")]
    good = one_chunk_episode(tmp_path / "mixed")
    bad = good.with_name("trial_001.mcap")
    bad.write_bytes(good.read_bytes())
    patch_chunk(bad, declared=16 * GiB)
    script = textwrap.dedent(f"""
        import json, resource, sys
        from tactile_data.cli import main
        codes = [main([command, path]) for path in {[str(f) for f in files]!r} for command in ("info", "validate")]
        codes += [main([command, {str(good.parent)!r}]) for command in ("info", "validate")]
        print(json.dumps([codes, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss]))
    """)

    def limited() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (GiB, GiB))

    started = time.monotonic()
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120,
                          preexec_fn=limited)
    assert time.monotonic() - started < 60
    codes, max_rss_kb = json.loads(done.stdout.strip().splitlines()[-1])
    assert codes == [2, 1, 2, 1, 2, 1, 1, 1], done.stderr
    assert max_rss_kb < 1_000_000
    assert "MemoryError" not in done.stderr + done.stdout and "Traceback" not in done.stderr
    assert "trial_001.mcap: a chunk declares 17,179,869,184 bytes uncompressed" in done.stderr + done.stdout


def recorded_trial(session: Path, frames: list[bytes]) -> Path:
    """A trial recorded straight into MCAP: trial.json and ``t1.mcap`` holding tactip_0's JPEG frames."""
    trial = session / "t1"
    trial.mkdir(parents=True)
    (trial / "trial.json").write_text(json.dumps({"object": "mug", "label": "stable", "start_time_ns": T0}))
    with McapEpisodeWriter(trial / "t1.mcap") as writer:
        for i, jpeg in enumerate(frames):
            writer.write(frame_message("tactip_0", T0 + i * 33_333_333, jpeg, i))
        writer.finish(Episode("t1", "exo"))
    return trial


def declaring(jpeg: bytes, width: int, height: int) -> bytes:
    """The JPEG with its frame header (SOF0) declaring another size."""
    data = bytearray(jpeg)
    at = data.find(b"\xff\xc0")
    data[at + 5:at + 9] = height.to_bytes(2, "big") + width.to_bytes(2, "big")
    return bytes(data)


def test_recorded_frames_declaring_30000_by_30000_are_dropped_undecoded(tmp_path):
    frames = noise_jpegs(12, (36, 64))
    frames[5] = declaring(frames[5], 30000, 30000)
    recorded_trial(tmp_path / "session", frames)
    summary = convert(tmp_path / "session", tmp_path / "out", formats=("mcap",))  # decoding it would take 2.7 GB
    (result,) = summary.results
    assert result.status == "converted"
    assert "tactip_0: 1 frames declare a size other than the stream's 64x36 and were dropped undecoded (loss)" in [
        str(note) for note in result.report]
    assert len(td.read_episode(tmp_path / "out" / "episodes" / "t1.mcap").stream("tactip_0")) == 11


def test_a_frame_declaring_gigapixels_is_refused_before_decoding():
    frame = Frame(declaring(noise_jpegs(1, (36, 64))[0], 30000, 30000), "jpeg")
    with pytest.raises(ValueError, match="declares 30000x30000 pixels, more than 33,554,432: refused undecoded"):
        np.asarray(frame)
