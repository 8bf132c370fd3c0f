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
same name. Both are :class:`~tactile_data.registry.Registry` mappings: the built-in sources are
listed by name (:data:`DECLARED`) and imported when first used, so that the command line is built
without loading them. ``convert``, ``annotate``, ``info`` and ``synth`` then know it (README, "Adding a
sensor").
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple, Protocol, cast, runtime_checkable

from tactile_data.registry import Lazy, Registry

if TYPE_CHECKING:  # the sources' own modules are imported when a source is first used
    from tactile_data.converters.trial import ConvertOptions, RowError, Trial
    from tactile_data.episode import Episode, Note
    from tactile_data.formats.episode_writer import EpisodeWriter
    from tactile_data.phases import Signals

__all__ = [
    "DECLARED",
    "FILE_SOURCES",
    "Declared",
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


class SynthSpec(NamedTuple):
    """What ``tactile-data synth --source NAME`` knows of a source's synthesiser, the function
    ``tactile_data.synth.SYNTHESISERS[NAME]``, called ``(out, *, episodes, seed, progress,
    **options)`` (a source's ``SYNTH``; see :class:`TrialSource`).

    Attributes:
        storages: The values its ``storage`` option takes (``--storage``), its default first;
            ``()`` when it writes one layout.
        options: The other command-line options it takes, by keyword: ``duration_s``
            (``--duration``), ``width`` and ``height`` (``--width``, ``--height``).
        unit: What the counts it passes to ``progress`` are (``frame``, ``sample``).
        total: The sum of those counts for a number of trials and the options given (``None``
            where that is not known beforehand: the progress bar then counts without a total).
    """

    storages: tuple[str, ...] = ()
    options: frozenset[str] = frozenset({"duration_s"})
    unit: str = "sample"
    total: Callable[[int, Mapping[str, Any]], int] | None = None

    def progress_total(self, episodes: int, options: Mapping[str, Any]) -> int | None:
        """The progress bar's total for ``episodes`` trials (``None``: not known)."""
        return None if self.total is None else self.total(episodes, options)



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

    def convert_trial(self, trial: Trial, writer: EpisodeWriter, *, size: int = ...,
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


class Declared(Lazy):
    """A built-in trial source before it is imported: where it is, and its ``EXPECTS`` and
    ``SYNTH`` (stated here once; its module takes them from here)."""

    __slots__ = ("EXPECTS", "SYNTH")

    def __init__(self, module: str, attribute: str | None = None, *, expects: str,
                 synth: SynthSpec | None = None) -> None:
        super().__init__(module, attribute)
        self.EXPECTS, self.SYNTH = expects, synth


def _exo_frames(episodes: int, options: Mapping[str, Any]) -> int:
    """What the exoskeleton's synthesiser counts: the frames of its two cameras (30 fps, 7 s)."""
    return episodes * 2 * round(float(options.get("duration_s", 7.0)) * float(options.get("fps", 30.0)))


# In the order that ties in detection go.
DECLARED: dict[str, Declared] = {
    "exo": Declared("tactile_data.converters.exo", expects="tactip_0.<mp4|avi|mkv|mov> or <trial>.mcap",
                    synth=SynthSpec(options=frozenset({"duration_s", "width", "height"}), unit="frame",
                                    total=_exo_frames)),
    "barrett": Declared("tactile_data.converters.barrett", "BARRETT",
                        expects="a bag with /bhand_node/tact_array or barrett.csv",
                        synth=SynthSpec(storages=("ros1", "ros2", "mcap", "csv"))),
    "robotiq": Declared("tactile_data.converters.robotiq", "ROBOTIQ", expects="pads.json with robotiq.csv or a bag",
                        synth=SynthSpec(storages=("csv", "mcap"))),
}
SOURCES: Registry[TrialSource] = Registry(DECLARED)
FILE_SOURCES: Registry[TableSource] = Registry({"taxel-csv": Lazy("tactile_data.converters.taxel_csv")})


def _known(name: str) -> TrialSource | Declared:
    """What is known of a trial source without importing it: the source, or its declaration."""
    entry = SOURCES.peek(name) if isinstance(SOURCES, Registry) else SOURCES[name]
    return cast("TrialSource | Declared", entry)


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
    from tactile_data.converters.trial import Unclaimed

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
    return "; ".join(f"{name}{' needs' if k == 0 else ''} {_known(name).EXPECTS}" for k, name in enumerate(SOURCES))


def synth_sources() -> dict[str, SynthSpec]:
    """The sources that ``tactile-data synth`` writes: those with a ``SYNTH`` and a synthesiser
    in ``tactile_data.synth.SYNTHESISERS``, in :data:`SOURCES` order."""
    from tactile_data.synth import SYNTHESISERS

    specs = {name: _known(name).SYNTH for name in SOURCES}
    return {name: spec for name, spec in specs.items() if spec is not None and name in SYNTHESISERS}


def synthesiser(name: str) -> Callable[..., dict[str, Any]]:
    """The synthesiser of a source: ``(out, *, episodes, seed, progress, **options) -> ground truth``.

    Raises:
        KeyError: The source has none.
    """
    from tactile_data.synth import SYNTHESISERS

    return SYNTHESISERS[name]
