"""Converters: one module per raw source, all writing the same Episode model.

Two kinds of source, each a :class:`typing.Protocol` that a module or an object satisfies:

- a :class:`TrialSource` reads trial folders (CONTRACT §3): ``SOURCE`` (its name),
  ``EXPECTS`` (its files, for "not a trial" errors), ``SYNTH`` (its synthesiser, or ``None``),
  ``detect`` (a score: the highest wins), ``convert_trial`` and ``phase_signals`` (what
  ``tactile-data annotate`` segments);
- a :class:`TableSource` reads one file of grasps, one per row: ``SOURCE``, ``detect_file``,
  ``read_table``.

Adding a sensor means writing one such module (the robot hands subclass
:class:`~tactile_data.converters.hands.HandSource`) and listing it in :data:`SOURCES` or
:data:`FILE_SOURCES`; its synthesiser goes into ``tactile_data.synth.SYNTHESISERS`` under the
same name. ``convert``, ``annotate``, ``info`` and ``synth`` then know it (README, "Adding a
sensor").
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

from tactile_data.converters import barrett, exo, robotiq, taxel_csv
from tactile_data.converters.trial import ConvertOptions, RowError, SynthSpec, Trial, Unclaimed
from tactile_data.episode import Episode, Note
from tactile_data.formats.episode_writer import EpisodeWriter
from tactile_data.frames import DEFAULT_SIZE
from tactile_data.phases import Signals

__all__ = [
    "FILE_SOURCES",
    "SOURCES",
    "SynthSpec",
    "TableSource",
    "TrialSource",
    "detect_file_source",
    "detect_source",
    "expected_files",
    "synth_sources",
    "synthesiser",
]


@runtime_checkable
class TrialSource(Protocol):
    """A raw source whose trials are folders (a module or an object).

    Attributes:
        SOURCE: Its name: ``--source NAME``, ``Episode.source``, its key in :data:`SOURCES`
            and in ``tactile_data.synth.SYNTHESISERS``.
        EXPECTS: The files a trial of it holds, as "not a trial" errors say them after the
            name (``exo needs tactip_0.<mp4|avi|mkv|mov>``).
        SYNTH: What ``tactile-data synth`` needs to know of its synthesiser (:class:`SynthSpec`),
            ``None`` without one.
    """

    @property
    def SOURCE(self) -> str: ...

    @property
    def EXPECTS(self) -> str: ...

    @property
    def SYNTH(self) -> SynthSpec | None: ...

    def detect(self, trial_dir: Path) -> float:
        """How surely a folder is a trial of this source: 0 (or ``False``) not at all, else the
        number of its marks found (``True`` counts 1; Robotiq's pads.json and table count 2).
        The highest score wins, a tie goes to the first in :data:`SOURCES` (:func:`detect_source`).

        Raises:
            TrialError: The folder looks like this source's but something in it cannot be read
                or lacks what the source needs. It is said only when no source claims the
                folder; :class:`~tactile_data.converters.trial.Unclaimed` findings of several
                sources on one file are merged into one line.
        """
        ...

    def convert_trial(self, trial: Trial, writer: EpisodeWriter, *, size: int = DEFAULT_SIZE,
                      options: ConvertOptions | None = None) -> Episode:
        """Converts one trial into ``writer`` (``add_stream`` / ``add_frame``); returns the
        episode without its streams, its phases set with
        :func:`~tactile_data.converters.trial.set_phases` and its ``meta`` holding trial.json's
        fields (``start_time_ns`` included: ``annotate`` reads it there).

        Raises:
            TrialError: The trial cannot be converted (one line naming the file).
        """
        ...

    def phase_signals(self, episode: Episode) -> Signals:
        """The signals that segment a written episode's phases, from its streams alone
        (``tactile-data annotate``)."""
        ...


@runtime_checkable
class TableSource(Protocol):
    """A raw source of one file with one grasp per row (a module or an object).

    Attributes:
        SOURCE: Its name: ``--source NAME``, ``Episode.source``, its key in :data:`FILE_SOURCES`.
    """

    @property
    def SOURCE(self) -> str: ...

    def detect_file(self, path: Path) -> float:
        """How surely a file is a set of this source (0 or ``False``: not at all)."""
        ...

    def read_table(self, path: Path, options: ConvertOptions) -> tuple[Sequence[Episode | RowError], Sequence[Note]]:
        """Reads the file: each row's episode (its streams attached, its ``inputs`` the row's
        hash) or the :class:`~tactile_data.converters.trial.RowError` of a row that cannot be
        one, in row order; and the file's report lines.

        Raises:
            TrialError: The file as a whole cannot be read.
        """
        ...


# In the order that ties in detection go.
SOURCES: dict[str, TrialSource] = {source.SOURCE: source for source in (exo, barrett.BARRETT, robotiq.ROBOTIQ)}
FILE_SOURCES: dict[str, TableSource] = {source.SOURCE: source for source in (taxel_csv,)}


def detect_source(trial_dir: Path, among: Iterable[str] | None = None) -> str | None:
    """Returns the source whose trial a folder is: of those ``among`` (default: all of
    :data:`SOURCES`), the one whose ``detect`` scores highest, the first of them on a tie;
    ``None`` when none claims it and none found a problem.

    Raises:
        TrialError: No source claims the folder and one found a problem in it (the first, in
            :data:`SOURCES` order; :class:`Unclaimed` findings, merged, only when there is no
            other problem).
        Exception: What a source's ``detect`` raised other than TrialError (a crash), when no
            source claims the folder.
    """
    best, best_score = None, 0.0
    problems: list[Exception] = []
    for name in SOURCES if among is None else among:
        try:
            score = float(SOURCES[name].detect(trial_dir))
        except Exception as error:  # noqa: BLE001 - said below, when no other source claims the folder
            problems.append(error)
            continue
        if score > best_score:
            best, best_score = name, score
    if best is not None or not problems:
        return best
    unclaimed = [p for p in problems if isinstance(p, Unclaimed)]
    if len(unclaimed) < len(problems):
        raise next(p for p in problems if not isinstance(p, Unclaimed))
    raise Unclaimed.merge(unclaimed)


def detect_file_source(path: Path, among: Iterable[str] | None = None) -> str | None:
    """Returns the tabular source of a file: of those ``among`` (default: all of
    :data:`FILE_SOURCES`), the one whose ``detect_file`` scores highest, the first on a tie;
    ``None`` when none claims it."""
    scores = {name: float(FILE_SOURCES[name].detect_file(path)) for name in (FILE_SOURCES if among is None else among)}
    best = max(scores, key=lambda name: scores[name], default=None)
    return best if best is not None and scores[best] > 0 else None


def expected_files() -> str:
    """What a trial of each source holds, for "not a trial" errors: ``exo needs X; barrett Y``."""
    return "; ".join(f"{name}{' needs' if k == 0 else ''} {source.EXPECTS}"
                     for k, (name, source) in enumerate(SOURCES.items()))


def synth_sources() -> dict[str, SynthSpec]:
    """The sources that ``tactile-data synth`` writes: those with a ``SYNTH`` and a synthesiser
    in ``tactile_data.synth.SYNTHESISERS``, in :data:`SOURCES` order."""
    from tactile_data.synth import SYNTHESISERS  # lazily: the synthesisers are heavy and rarely needed

    return {name: source.SYNTH for name, source in SOURCES.items()
            if source.SYNTH is not None and name in SYNTHESISERS}


def synthesiser(name: str) -> Callable[..., dict[str, Any]]:
    """The synthesiser of a source: ``(out, *, episodes, seed, progress, **options) -> ground truth``.

    Raises:
        KeyError: The source has none.
    """
    from tactile_data.synth import SYNTHESISERS

    return SYNTHESISERS[name]
