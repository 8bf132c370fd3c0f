"""The recorder's console: keys that start, mark and stop a trial, the status line, the label
asked at the end."""

from __future__ import annotations

import os
import select
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TextIO

from tactile_data.recorders.trial import RecordError, TrialRecorder

__all__ = ["KEYS", "ask_label", "record_trial"]

STATUS_S = 0.5  # how often the status line is redrawn
POLL_S = 0.05  # how soon a signal or the duration's end is acted on
SIGNALS = (signal.SIGINT, signal.SIGTERM)
KEYS = {"a": "approach", "g": "grasp", "l": "lift"}  # a key marks the start of its phase
STOP_KEYS = ("\n", "\r", " ", "s")
HELP = "keys: a approach, g grasp, l lift (each marks its phase's start); Enter or s stops; Ctrl-C abandons"


@contextmanager
def _keyboard() -> Iterator[Callable[[float], str | None]]:
    """stdin in cbreak mode (keys without Enter, no echo); yields ``key(timeout_s)``."""
    import termios
    import tty

    fd = sys.stdin.fileno()
    saved = termios.tcgetattr(fd)
    tty.setcbreak(fd)

    def key(timeout_s: float) -> str | None:
        ready, _, _ = select.select([fd], [], [], timeout_s)
        return os.read(fd, 1).decode("latin-1") if ready else None

    try:
        yield key
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)


def _redraw(out: TextIO, text: str) -> None:
    if out.isatty():
        out.write(f"\r\x1b[K{text}")
        out.flush()


def record_trial(recorder: TrialRecorder, duration_s: float | None, *, out: TextIO = sys.stderr) -> dict[str, str]:
    """Records one trial: for ``duration_s`` (unattended), else from the keyboard (Enter starts;
    :data:`KEYS` mark phases; Enter stops). A signal (Ctrl-C, SIGTERM) stops every source with
    its files whole and leaves the trial marked interrupted, then goes on up as the first signal
    asked (see :func:`_stopping_on_signals`). Returns the failures (source or file -> one line).

    Raises:
        RecordError: No duration and no terminal to take keys from.
    """
    attended = duration_s is None
    if attended and not sys.stdin.isatty():
        raise RecordError("no keyboard (stdin is not a terminal): give --duration S to record unattended")
    with _keyboard() if attended else _no_keys() as key:
        recorder.open()  # every device ready (the IMU configured) before the trial starts
        try:
            if attended:
                print(f"{HELP}\npress Enter to start", file=out, flush=True)
                while key(3600.0) not in STOP_KEYS:
                    pass
        except BaseException:
            recorder.release()
            raise
        with _stopping_on_signals() as signals:
            recorder.start()
            try:
                _run(recorder, duration_s, key, out, signals)
            except BaseException:
                recorder.stop(clean=False)
                raise
            _redraw(out, "")
            failures = recorder.stop(clean=not signals)
    if recorder.setup.label is None and attended and (label := ask_label(recorder, out)) is not None:
        failures.update(recorder.set_label(label))
    return failures


@contextmanager
def _stopping_on_signals() -> Iterator[list[int]]:
    """SIGINT and SIGTERM are noted in the list yielded instead of raising, so that the recording
    stops itself with its files whole, however many signals come and whenever (the handler takes
    no lock: one signal may come while the handler runs for another). Once the block ends, the
    first signal is acted on by the handler it had before (Ctrl-C's KeyboardInterrupt, the CLI's
    SIGTERM clean-up: exit 130 or 143), and later ones are ignored: the process ends as the first
    asked. Outside the main thread (where Python cannot change handlers) none is noted."""
    received: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield received
        return
    previous = {signum: signal.signal(signum, lambda signum, frame: received.append(signum)) for signum in SIGNALS}
    try:
        yield received
    finally:
        for signum, before in previous.items():
            signal.signal(signum, signal.SIG_IGN if received else before)
    if received:
        first = signal.Signals(received[0])
        act = previous[first]
        if callable(act):
            act(first, None)
        raise KeyboardInterrupt


@contextmanager
def _no_keys() -> Iterator[Callable[[float], str | None]]:
    def wait(timeout_s: float) -> None:
        time.sleep(timeout_s)

    yield wait


def _run(recorder: TrialRecorder, duration_s: float | None, key: Callable[[float], str | None], out: TextIO,
         signals: list[int]) -> None:
    """Until the duration, a stop key, a signal, or the end of every source; the status line is
    redrawn every :data:`STATUS_S`."""
    status_at = STATUS_S
    while recorder.running and not signals:
        elapsed = recorder.elapsed_s
        left = POLL_S if duration_s is None else duration_s - elapsed
        if left <= 0:
            return
        pressed = key(min(POLL_S, left))  # short waits: a signal's handler does not end them
        if pressed in STOP_KEYS:
            return
        if pressed is not None and pressed.lower() in KEYS:
            recorder.mark(KEYS[pressed.lower()])
        if elapsed >= status_at:
            _redraw(out, recorder.status())
            status_at = elapsed + STATUS_S


def ask_label(recorder: TrialRecorder, out: TextIO) -> str | None:
    """Asks for the trial's label once it has stopped (Enter: leave it unknown)."""
    while True:
        print(f"{recorder.folder.name}: label? [s]table, [u]nstable, Enter to leave it unknown: ", end="", file=out,
              flush=True)
        answer = sys.stdin.readline().strip().lower()
        if not answer:
            return None
        for label in ("stable", "unstable"):
            if label.startswith(answer):
                return label
