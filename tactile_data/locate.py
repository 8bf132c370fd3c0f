"""What a PATH argument names: a convert output, an ``episodes/`` folder, one MCAP file, or a dataset."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from tactile_data.errors import EpisodeFileError
from tactile_data.files import special_file
from tactile_data.formats.parquet_dataset import EPISODES_FILE
from tactile_data.manifest import is_convert_output

__all__ = ["IdClaims", "Located", "NotAnEpisodePath", "locate"]


class NotAnEpisodePath(ValueError):
    """The path holds no episodes (exit code 2)."""


@dataclass(frozen=True)
class Located:
    """The episode files under a PATH: MCAP files and/or a Parquet dataset folder."""

    root: Path
    mcaps: tuple[Path, ...]
    dataset: Path | None

    @property
    def output(self) -> Path | None:
        """The convert output (:func:`~tactile_data.manifest.is_convert_output`) that holds the
        located episodes: the folder of their dataset, PATH itself, or the folder of an
        ``episodes/`` PATH (or of an MCAP file's); ``None``: none does."""
        folders = [*([self.dataset.parent] if self.dataset is not None else []), self.root,
                   *([self.root.parent] if self.root.name == "episodes" else [])]
        return next((folder for folder in folders if is_convert_output(folder)), None)


def locate(path: Path) -> Located:
    """Finds the episodes a PATH argument names. A convert output or its ``episodes/`` folder
    may hold none: a convert whose every trial failed, or that was stopped before its first
    episode, leaves a valid, empty output.

    Raises:
        NotAnEpisodePath: Missing, or holds neither MCAP episodes nor a dataset and is no convert output.
    """
    if not path.exists():
        raise NotAnEpisodePath(f"{path}: no such file or folder")
    if not (path.is_file() or path.is_dir()):
        raise NotAnEpisodePath(f"{path}: {special_file(path.stat().st_mode)}, not an episode file or folder")
    if path.is_file():
        if path.suffix != ".mcap":
            raise NotAnEpisodePath(f"{path}: not an .mcap episode file")
        return Located(path.parent, (path,), None)
    dataset = next((d for d in (path, path / "dataset") if (d / EPISODES_FILE).exists()), None)
    episodes = path / "episodes" if (path / "episodes").is_dir() else path
    mcaps = tuple(sorted(p for p in episodes.glob("*.mcap") if not p.name.startswith(".")))
    located = Located(path, mcaps, dataset)
    if not mcaps and dataset is None and located.output is None:
        raise NotAnEpisodePath(f"{path}: holds no episodes (no episodes/*.mcap, no dataset/{EPISODES_FILE})")
    return located


class IdClaims:
    """Which file holds each episode id, for readers of several files: one id, one episode (a
    copy of a file beside it would be shown or counted twice)."""

    def __init__(self) -> None:
        self._files: dict[str, Path] = {}

    def claim(self, episode_id: str, path: Path) -> None:
        """Records that ``path`` holds ``episode_id``.

        Raises:
            EpisodeFileError: Another file holds it already (naming both; the first one keeps it).
        """
        first = self._files.setdefault(episode_id, path)
        if first != path:
            raise EpisodeFileError(path, f"holds episode {episode_id!r}, as {first} does: left out (one id, one "
                                         "episode; rename or remove one of them)")
