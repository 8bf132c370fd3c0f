"""tactile-data: raw tactile grasping recordings -> clean episodes -> PyTorch training data.

    import tactile_data as td
    ds = td.open_dataset("OUT/dataset")          # episodes table + per-episode access
    ep = td.read_episode("OUT/episodes/x.mcap")  # the same Episode model from MCAP

The names below are imported when first used, so that the command line starts (and answers
Ctrl-C) before pandas, pyarrow and OpenCV are loaded.
"""

from __future__ import annotations

from importlib import import_module
from pathlib import Path
from typing import TYPE_CHECKING, Any

__version__ = "0.3.0"

if TYPE_CHECKING:
    from tactile_data.episode import LABELS, PHASES, Episode, Frame
    from tactile_data.formats.parquet_dataset import Dataset, open_dataset

__all__ = ["LABELS", "PHASES", "Dataset", "Episode", "Frame", "__version__", "open_dataset", "read_episode"]

_HOMES = {"LABELS": "tactile_data.episode", "PHASES": "tactile_data.episode", "Episode": "tactile_data.episode",
          "Frame": "tactile_data.episode", "Dataset": "tactile_data.formats.parquet_dataset",
          "open_dataset": "tactile_data.formats.parquet_dataset"}


def __getattr__(name: str) -> Any:
    if name not in _HOMES:
        raise AttributeError(f"module 'tactile_data' has no attribute {name!r}")
    return getattr(import_module(_HOMES[name]), name)


def read_episode(path: str | Path) -> Episode:
    """Reads one episode from its MCAP file; streams are loaded when first asked for."""
    from tactile_data.formats.mcap_episode import read_mcap_episode

    return read_mcap_episode(Path(path))
