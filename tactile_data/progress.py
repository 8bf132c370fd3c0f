"""The library's progress bars: on stderr, and only when it is a terminal (logs and CI get none)."""

from __future__ import annotations

import sys
from collections.abc import Iterable
from typing import Any, TypeVar

from tqdm import tqdm

__all__ = ["progress_bar"]

T = TypeVar("T")


def progress_bar(iterable: Iterable[T], *, desc: str, unit: str, enabled: bool = True, **options: Any) -> tqdm[T]:
    """Wraps ``iterable`` in a tqdm bar on stderr, shown when ``enabled`` and stderr is a terminal."""
    return tqdm(iterable, desc=desc, unit=unit, disable=None if enabled else True, file=sys.stderr, **options)
