"""Helpers for the fault tests: a block that fails where it would hang."""

from __future__ import annotations

import signal
from collections.abc import Iterator
from contextlib import contextmanager


@contextmanager
def deadline(seconds: int = 10) -> Iterator[None]:
    """Fails the block with ``TimeoutError`` where it blocks (an ``open()`` of a FIFO), rather
    than hanging the whole run."""
    def expire(*_: object) -> None:
        raise TimeoutError(f"blocked for {seconds} s (a FIFO opened after all?)")
    previous = signal.signal(signal.SIGALRM, expire)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
