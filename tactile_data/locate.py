"""What a PATH argument names: a convert output, an ``episodes/`` folder, one MCAP file, or a dataset."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from tactile_data.formats.parquet_dataset import EPISODES_FILE
from tactile_data.manifest import STATE_DIR

__all__ = ["Located", "NotAnEpisodePath", "locate"]


class NotAnEpisodePath(ValueError):
    """The path holds no episodes (exit code 2)."""


@dataclass(frozen=True)
class Located:
    """The episode files under a PATH: MCAP files and/or a Parquet dataset folder."""

    root: Path
    mcaps: tuple[Path, ...]
    dataset: Path | None


def locate(path: Path) -> Located:
    """Finds the episodes a PATH argument names. A convert output (a folder holding
    ``.tactile-data/``) or its ``episodes/`` folder may hold none: a convert whose every trial
    failed, or that was stopped before its first episode, leaves a valid, empty output.

    Raises:
        NotAnEpisodePath: Missing, or holds neither MCAP episodes nor a dataset and is no convert output.
    """
    if not path.exists():
        raise NotAnEpisodePath(f"{path}: no such file or folder")
    if path.is_file():
        if path.suffix != ".mcap":
            raise NotAnEpisodePath(f"{path}: not an .mcap episode file")
        return Located(path.parent, (path,), None)
    dataset = next((d for d in (path, path / "dataset") if (d / EPISODES_FILE).exists()), None)
    episodes = path / "episodes" if (path / "episodes").is_dir() else path
    mcaps = tuple(sorted(p for p in episodes.glob("*.mcap") if not p.name.startswith(".")))
    outputs = [path, *([path.parent] if path.name == "episodes" else [])]
    if not mcaps and dataset is None and not any((o / STATE_DIR).is_dir() for o in outputs):
        raise NotAnEpisodePath(f"{path}: holds no episodes (no episodes/*.mcap, no dataset/{EPISODES_FILE})")
    return Located(path, mcaps, dataset)
