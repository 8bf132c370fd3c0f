"""``tactile-data info``: episodes, streams with counts and rates, durations, labels, phases."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import pandas as pd

from tactile_data.episode import PHASES, Episode
from tactile_data.errors import EpisodeFileError
from tactile_data.formats.episode_record import from_fields
from tactile_data.formats.mcap_episode import METADATA_NAME, open_mcap
from tactile_data.formats.parquet_dataset import StreamStats, episode_row, open_dataset
from tactile_data.formats.ros_messages import IMU_AUX, stream_of_topic
from tactile_data.locate import Located
from tactile_data.schemas import table_schema

__all__ = ["describe"]


def _mcap_row(path: Path) -> dict:
    """The episode row of an MCAP file: its metadata record, and counts and spans per stream."""
    stats: dict[str, StreamStats] = {}
    with open_mcap(path, check_all_crcs=True) as reader:
        fields = next((m.metadata for m in reader.iter_metadata() if m.name == METADATA_NAME), {})
        for _, channel, message in reader.iter_messages(log_time_order=False):
            stream = stream_of_topic(channel.topic)
            if stream and channel.topic != IMU_AUX[0]:
                stats.setdefault(stream, StreamStats()).add(message.log_time)
        episode = from_fields(fields) if fields else Episode(episode_id=path.stem, source="?")
    return episode_row(episode, stats=stats, mcap_path=path.name)


def _streams(row: pd.Series) -> list[tuple[str, int, float | None]]:
    return [(c[:-6], int(row[c]), row.get(f"{c[:-6]}_rate_hz"))
            for c in row.index if c.endswith("_count") and not pd.isna(row[c])]


def _s(t: float, t0: float) -> str:
    return f"{(t - t0) / 1e9:.2f}"


def describe(located: Located) -> tuple[list[str], list[str]]:
    """Returns the summary lines of the episodes under a located PATH, and the MCAP files that
    could not be read (one line each; the others are summarised).

    Raises:
        EpisodeFileError: The dataset's ``episodes.parquet`` is truncated or corrupt.
        OSError: It cannot be opened.
    """
    problems: list[str] = []
    if located.dataset is not None:
        episodes = open_dataset(located.dataset).episodes
        where = f"dataset {located.dataset}"
    else:
        rows = []
        for path in located.mcaps:
            try:
                rows.append(_mcap_row(path))
            except EpisodeFileError as error:
                problems.append(str(error))
            except OSError as error:
                problems.append(f"{path}: cannot be read ({error.strerror or error})")
        episodes = pd.DataFrame(rows, columns=table_schema("episodes").names)
        where = f"{len(rows)} MCAP file(s) in {located.root}"
    lines = [f"{len(episodes)} episodes ({where})"]
    for _, row in episodes.iterrows():
        duration = "-" if pd.isna(row["duration_s"]) else f"{row['duration_s']:.2f}"
        lines.append(f"{row['episode_id']}  source={row['source']}  object={_text(row['object'])}  "
                     f"label={_text(row['label'])}  duration={duration} s")
        if not pd.isna(row.get("approach_start_ns")):
            t0 = min(row["start_ns"], row["approach_start_ns"])  # the recording may start before its first sample
            spans = "  ".join(f"{p} {_s(row[f'{p}_start_ns'], t0)}-{_s(row[f'{p}_end_ns'], t0)} s" for p in PHASES
                              if not pd.isna(row[f"{p}_start_ns"]))
            lines.append(f"  phases ({row['phases_method']}): {spans}")
        for stream, count, rate in _streams(row):
            rate_text = "" if rate is None or pd.isna(rate) else f" at {rate:.1f} Hz"
            lines.append(f"  {stream:<14}{count:>7} samples{rate_text}")
    labels = Counter(episodes["label"].fillna("unlabelled")) if len(episodes) else Counter()
    objects = episodes["object"].nunique() if len(episodes) else 0
    lines.append(f"labels: {', '.join(f'{k} {v}' for k, v in sorted(labels.items())) or 'none'}; objects: {objects}")
    return lines, problems


def _text(value: object) -> str:
    return "-" if value is None or pd.isna(value) else str(value)
