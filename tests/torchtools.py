"""Small Parquet datasets for the torch dataset and model tests: built frame by frame, or converted
from a synthetic session."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from tactile_data.convert import convert
from tactile_data.episode import Episode
from tactile_data.formats.episode_writer import EpisodeWriter, FrameRecord
from tactile_data.formats.parquet_dataset import write_episodes_table

T0 = 1_700_000_000_000_000_000
S = 1_000_000_000


def coded_episode(out: Path, episode_id: str, *, fps: float, frames: int, label: str | None = "stable",
                  obj: str = "mug", phases_s: tuple[float, float, float, float] | None = (0.0, 1.0, 2.0, 3.0),
                  cameras: int = 1, size: int = 16) -> dict:
    """Writes an episode whose frame at position i has every pixel = i % 256 (camera c: + 100 c),
    phases at the given seconds from the first frame; returns its row."""
    with EpisodeWriter(out, episode_id, ["parquet"]) as writer:
        for i in range(frames):
            for c in range(cameras):
                image = np.full((size, size), (i + 100 * c) % 256, np.uint8)
                writer.add_frame(FrameRecord(f"tactip_{c}", i, T0 + round(i * S / fps), b"", image))
        bounds = {} if phases_s is None else {
            p: (T0 + round(a * S), T0 + round(b * S)) for p, a, b in zip(("approach", "grasp", "lift"), phases_s,
                                                                           phases_s[1:])}
        episode = Episode(episode_id=episode_id, source="exo", object=obj, label=label, phases=bounds,
                          phases_method="manual" if bounds else None)
        return writer.finish(episode)


def write_dataset(out: Path, rows: list[dict]) -> Path:
    write_episodes_table(out / "dataset", rows)
    return out / "dataset"


def converted(folder: Path, synthesise: Callable[..., object], episodes: int,
              formats: tuple[str, ...] = ("parquet",), **options: object) -> Path:
    """A synthetic session, converted (by default to the Parquet dataset alone: what the torch layer reads);
    returns the output folder."""
    synthesise(folder / "raw", episodes=episodes, seed=2, **options)
    assert not convert(folder / "raw", folder / "out", formats=formats).failed
    return folder / "out"
