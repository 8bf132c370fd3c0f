"""What the synthesiser tests share: file digests and the determinism check."""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd


def digest(root: Path) -> dict[str, str]:
    """sha256 of every file below ``root``, by relative path."""
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def assert_deterministic(synth: Callable[..., Any], root: Path, varying: tuple[str, ...], **kwargs: Any) -> None:
    """The same seed gives the same bytes; another seed the same files with other samples
    (every file whose name ends with one of ``varying`` differs)."""
    for seed, name in ((1, "a"), (1, "b"), (2, "c")):
        synth(root / name, seed=seed, **kwargs)
    a, b, c = (digest(root / name) for name in "abc")
    assert a == b
    assert a.keys() == c.keys()
    assert all(a[k] != c[k] for k in a if k.endswith(varying))


def row_at(df: pd.DataFrame, t_ns: int) -> pd.Series:
    """The first row at or after ``t_ns`` (the last row after the end)."""
    return df.iloc[min(int(np.searchsorted(df["t_ns"].to_numpy(), t_ns)), len(df) - 1)]
