"""Bag ingest speed: converting a 100,000-message Barrett bag against a bare rosbags pass.

The baseline opens the same bag with ``rosbags.highlevel.AnyReader`` and deserialises every
message once, doing nothing else. Measured against it: the ingest (the Barrett converter reading,
checking, assessing and segmenting into an episode, with nothing written) and the full
conversion (``tactile_data.convert.convert``: source detection, input hashing, that ingest, MCAP
and Parquet; the MCAP file holds a pad image per taxel sample besides, 3x the bag's messages).
Target: at most 1.5x (missed since the pad images: about 2.2x). The three are measured in turn,
``--repeats`` times, and the best of each is kept, so that a slow moment of a noisy machine does
not fall on one of them only.

    python benchmarks/bags.py [--messages N] [--storage ros1|ros2|mcap]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from rosbags.highlevel import AnyReader

from tactile_data.convert import convert
from tactile_data.converters import SOURCES
from tactile_data.converters.trial import ConvertOptions, Trial
from tactile_data.formats.episode_writer import EpisodeWriter
from tactile_data.ros.typestore import typestore
from tactile_data.synth.barrett import synth_barrett_session


def bag_of(trial: Path) -> Path:
    return next(p for p in sorted(trial.iterdir()) if p.suffix in (".bag", ".mcap") or (p / "metadata.yaml").exists())


def bare_pass(bag: Path) -> tuple[float, int]:
    started = time.perf_counter()
    count = 0
    with AnyReader([bag], default_typestore=typestore()) as reader:
        for connection, _, raw in reader.messages():
            reader.deserialize(raw, connection.msgtype)
            count += 1
    return time.perf_counter() - started, count


def timed_ingest(trial: Path, out: Path) -> float:
    started = time.perf_counter()
    with EpisodeWriter(out, trial.name, formats=()) as writer:  # no format: counts only
        SOURCES["barrett"].convert_trial(Trial.open(trial), writer, options=ConvertOptions())
    return time.perf_counter() - started


def timed_convert(trial: Path, out: Path) -> float:
    started = time.perf_counter()
    summary = convert(trial, out, overwrite=True)
    if summary.failed:
        raise SystemExit(summary.failed[0].error)
    return time.perf_counter() - started


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--messages", type=int, default=100_000)
    parser.add_argument("--storage", default="ros1", choices=["ros1", "ros2", "mcap"])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    rate_hz = 100.0
    with tempfile.TemporaryDirectory() as tmp_name:
        raw = Path(tmp_name) / "raw"
        # two topics (tactile array, joint states) at rate_hz each
        synth_barrett_session(raw, episodes=1, seed=0, duration_s=args.messages / (2 * rate_hz), rate_hz=rate_hz,
                              storage=args.storage)
        trial = raw / "trial_000"
        bag = bag_of(trial)
        runs = [(bare_pass(bag), timed_ingest(trial, Path(tmp_name) / "none"),
                 timed_convert(trial, Path(tmp_name) / "out")) for _ in range(args.repeats)]
        (baseline, count), ingest, full = min(r[0] for r in runs), min(r[1] for r in runs), min(r[2] for r in runs)
        print(f"{count} messages ({args.storage}), bare AnyReader deserialise {baseline:6.2f} s")
        print(f"   ingest into an episode      {ingest:6.2f} s | ratio {ingest / baseline:4.2f}x")
        print(f"   full conversion (MCAP + Parquet) {full:6.2f} s | ratio {full / baseline:4.2f}x (target <= 1.5x)")


if __name__ == "__main__":
    main()
