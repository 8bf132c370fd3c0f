"""``tactile-data info``: episodes, streams with counts and rates, durations, labels, phases."""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

from tactile_data.episode import PHASES, Episode
from tactile_data.errors import EpisodeFileError
from tactile_data.formats.episode_record import FieldError, from_fields
from tactile_data.formats.mcap_episode import METADATA_NAME, open_mcap
from tactile_data.formats.parquet_dataset import StreamStats, episode_row, read_episode_rows
from tactile_data.locate import IdClaims, Located
from tactile_data.streams import find_kind, stream_of_topic

__all__ = ["describe"]


def _mcap_row(path: Path) -> dict[str, Any]:
    """The episode row of an MCAP file: its metadata record, and counts and spans per stream
    (messages of each stream's first topic, one per sample)."""
    stats: dict[str, StreamStats] = {}
    with open_mcap(path, check_all_crcs=True) as reader:
        fields = next((m.metadata for m in reader.iter_metadata() if m.name == METADATA_NAME), {})
        for _, channel, message in reader.iter_messages(log_time_order=False):
            stream = stream_of_topic(channel.topic)
            kind = find_kind(stream) if stream else None
            if stream and kind is not None and channel.topic == kind.topics_of(stream)[0].name:
                stats.setdefault(stream, StreamStats()).add(message.log_time)
        try:
            episode = from_fields(fields) if fields else Episode(episode_id=path.stem, source="?")
        except FieldError as error:
            raise EpisodeFileError(path, f"metadata record: {error}") from None
    return episode_row(episode, stats=stats, mcap_path=path.name)


def _s(t: float, t0: float) -> str:
    return f"{(t - t0) / 1e9:.2f}"


def _text(value: object) -> str:
    """A value as one line shows it: ``-`` for none, text escaped as ``validate`` does (a
    newline or terminal escape in an id is shown, not obeyed)."""
    if value is None:
        return "-"
    text = str(value)
    return text if text.isprintable() else repr(text)


def _lines(row: dict[str, Any]) -> list[str]:
    duration = "-" if row["duration_s"] is None else f"{row['duration_s']:.2f}"
    lines = [f"{_text(row['episode_id'])}  source={_text(row['source'])}  object={_text(row['object'])}  "
             f"label={_text(row['label'])}  duration={duration} s"]
    phases = [p for p in PHASES if row.get(f"{p}_start_ns") is not None]
    if phases:
        # the recording may start before its first sample
        t0 = min(t for t in (row["start_ns"], row[f"{phases[0]}_start_ns"]) if t is not None)
        spans = "  ".join(f"{p} {_s(row[f'{p}_start_ns'], t0)}-{_s(row[f'{p}_end_ns'], t0)} s" for p in phases)
        lines.append(f"  phases ({row['phases_method']}): {spans}")
    for stream in row["streams"]:
        rate = "" if stream["rate_hz"] is None else f" at {stream['rate_hz']:.1f} Hz"
        lines.append(f"  {_text(stream['stream']):<14}{stream['count']:>7} samples{rate}")
    return lines


def describe(located: Located) -> tuple[list[str], list[str]]:
    """Returns the summary lines of the episodes under a located PATH, and the MCAP files that
    could not be read or hold an episode id that another file holds (one line each; the others
    are summarised).

    Raises:
        EpisodeFileError: The dataset's ``episodes.parquet`` or ``streams.parquet`` is truncated
            or corrupt.
        OSError: One of them cannot be opened.
    """
    problems: list[str] = []
    if located.dataset is not None:
        rows = read_episode_rows(located.dataset)
        where = f"dataset {located.dataset}"
    else:
        rows = []
        claims = IdClaims()
        for path in located.mcaps:
            try:
                row = _mcap_row(path)
                claims.claim(row["episode_id"], path)
                rows.append(row)
            except EpisodeFileError as error:
                problems.append(str(error))
            except OSError as error:
                problems.append(f"{path}: cannot be read ({error.strerror or error})")
        where = f"{len(located.mcaps)} MCAP file(s) in {located.root}"
    lines = [f"{len(rows)} episodes ({where})"]
    for row in sorted(rows, key=lambda r: r["episode_id"]):
        lines += _lines(row)
    labels = Counter(r["label"] or "unlabelled" for r in rows)
    objects = len({r["object"] for r in rows if r["object"] is not None})
    lines.append(f"labels: {', '.join(f'{k} {v}' for k, v in sorted(labels.items())) or 'none'}; objects: {objects}")
    return lines, problems
