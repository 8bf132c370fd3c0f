"""The robot-hand sources (Barrett, Robotiq): one base, :class:`HandSource`, that finds a hand's
trials, reads its bag or CSV table into pads and joints, writes the streams and sets the phases;
each hand's module says what the hand is and does what differs.

A hand's trial holds its CSV table, or a bag with a topic of its taxel message type (told by the
bag's connection list, no message read), and the files the hand needs beside it (Robotiq's
pads.json). Its aperture is minus the mean position of its flexion joints, its contact signal
the summed taxels; ``phases.json`` wins over segmentation
(:func:`~tactile_data.converters.trial.set_phases`). A sample holding an infinite taxel, strain
or joint value is dropped and counted in a loss note (:func:`finite_samples`).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, ClassVar, Generic, NamedTuple, TypeVar

import numpy as np
import pandas as pd

from tactile_data.converters.trial import (
    ConvertOptions,
    SynthSpec,
    Trial,
    Unclaimed,
    read_csv,
    read_times,
    set_phases,
    time_outliers,
)
from tactile_data.episode import Episode, Note
from tactile_data.errors import TrialError
from tactile_data.formats.episode_writer import EpisodeWriter
from tactile_data.frames import DEFAULT_SIZE
from tactile_data.phases import Signals, closed_at
from tactile_data.ros.bags import (
    JOINT_STATE,
    TopicMessages,
    bag_types,
    find_bag,
    frame_id_of,
    joint_frame,
    read_topics,
)

__all__ = ["POSITION_PREFIX", "HandRecording", "HandSource", "PadColumns", "PadSeries", "TableLayout", "listing",
           "topics_for"]

POSITION_PREFIX = "pos_"
LISTED = 6  # column names an error lists before "and N more"
TAXEL_COLUMNS = ["t_ns", "pad", "rows", "cols", "values"]
JOINT_COLUMNS = ["t_ns", "joint", "position", "velocity", "effort"]
Flexion = Callable[[pd.DataFrame], list[str]]  # a hand's closing joints among those of a joints stream
Load = Callable[[pd.DataFrame], tuple[np.ndarray, np.ndarray] | None]  # a hand's finger load from its joints
Setup = TypeVar("Setup")  # what a hand reads of a trial before its recording (pads.json, the assessment)


class PadSeries(NamedTuple):
    """One tactile pad over time: ``values[sample, row * cols + col]`` (NaN where no cell)."""

    name: str
    rows: int
    cols: int
    values: np.ndarray


class HandRecording(NamedTuple):
    """A hand trial as read: its pads on the taxel times, its joints in long form."""

    t_ns: np.ndarray
    pads: list[PadSeries]
    joints: pd.DataFrame
    notes: list[Note]
    frame_id: str | None = None  # the taxel messages' header.frame_id in a bag (kept in the episode)


class PadColumns(NamedTuple):
    """One pad of a hand's CSV table: its grid, and the column of each cell that exists."""

    name: str
    rows: int
    cols: int
    cells: dict[str, int]  # column -> row-major index of its cell


class TableLayout(NamedTuple):
    """The columns of a hand's CSV table beside ``t_ns`` and ``pos_<joint>``."""

    pads: list[PadColumns]
    efforts: dict[str, str]  # joint -> the column of its effort (Barrett's strain gauges)


class HandSource(ABC, Generic[Setup]):
    """A robot hand as a trial source (:class:`tactile_data.converters.TrialSource`).

    A subclass sets the class attributes and implements the abstract methods; the base does the
    rest: :meth:`detect`, :meth:`convert_trial` (read, write ``taxels`` and ``joints``, find when
    the hand closed, set the phases) and :meth:`phase_signals`.

    Attributes:
        SOURCE: The source's name.
        EXPECTS: What a trial holds, as "not a trial" errors say it.
        SYNTH: Its synthesiser (:class:`~tactile_data.converters.trial.SynthSpec`), or ``None``.
        CSV_NAME: Its CSV table (read first when a bag is there too).
        TAXEL_TYPE: The message type of its taxels in a bag (found on any topic for detection).
        DEFAULT_TOPICS: Stream (``taxels``, ``joints``) -> topic; ``--topic`` overrides them.
        NEEDS: Files a trial holds beside its recording (pads.json): each adds to the
            detection score, so the hand that needs more claims a trial that fits both.
    """

    SOURCE: str
    EXPECTS: str
    SYNTH: SynthSpec | None = None
    CSV_NAME: ClassVar[str]
    TAXEL_TYPE: ClassVar[str]
    DEFAULT_TOPICS: ClassVar[dict[str, str]]
    NEEDS: ClassVar[tuple[str, ...]] = ()

    # --- what a hand says ---------------------------------------------------------------------

    @abstractmethod
    def setup(self, trial: Trial, options: ConvertOptions | None) -> Setup:
        """What the hand reads of a trial before its recording (its pad layout, its options).

        Raises:
            TrialError: It cannot be read or is invalid.
        """

    @abstractmethod
    def bag_pads(self, rel: str, taxels: TopicMessages, setup: Setup) -> tuple[list[PadSeries], list[Note]]:
        """The pads of the taxel messages of a bag (``rel`` names it), and report lines.

        Raises:
            TrialError: Messages that do not fit the hand.
        """

    @abstractmethod
    def table_layout(self, rel: str, columns: Sequence[str], setup: Setup) -> TableLayout:
        """Which columns of its CSV table (``rel``) hold what.

        Raises:
            TrialError: Missing columns, or columns the hand does not know.
        """

    @abstractmethod
    def flexion(self, joints: pd.DataFrame) -> list[str]:
        """The joints, among those of a joints stream, whose positions close the hand."""

    def load(self, joints: pd.DataFrame) -> tuple[np.ndarray, np.ndarray] | None:
        """(t_ns, finger load) where the hand measures one (it changes as the lift hands the
        object's weight to the fingers); ``None`` by default."""
        return None

    def finish(self, trial: Trial, episode: Episode, recording: HandRecording, setup: Setup) -> None:
        """Adds what the hand knows beyond its streams to a converted episode (meta, a label,
        report lines) before its phases are set; ``episode.meta`` already holds trial.json and
        ``closed_ns`` (:func:`tactile_data.phases.closed_at`). Nothing by default.

        Raises:
            TrialError: What the hand finds wrong in the trial.
        """

    # --- what the base does -------------------------------------------------------------------

    def detect(self, trial_dir: Path) -> int:
        """How surely a folder is a trial of this hand: ``1 + len(NEEDS)`` when it holds the hand's
        CSV table or a bag with a topic of :attr:`TAXEL_TYPE`, and the files it needs; several
        bags are claimed too (converting names them); 0 otherwise.

        Raises:
            TrialError: The bag cannot be read; the hand's table or bag without a file the hand
                needs; the bag's default taxel topic of another type. :class:`Unclaimed`: a bag
                with no topic of the hand's type (said only when no source claims the folder).
        """
        missing = [name for name in self.NEEDS if not (trial_dir / name).is_file()]
        score = 1 + len(self.NEEDS)
        if (trial_dir / self.CSV_NAME).is_file():
            if missing:
                raise TrialError(f"{trial_dir.name}/{self.CSV_NAME}: a {self.SOURCE} table, which needs "
                                 f"{missing[0]} beside it")
            return score
        try:
            paths = find_bag(trial_dir)
        except TrialError:  # several bags: claimed, so that converting names the problem
            return 0 if missing else score
        if not paths:
            return 0
        rel = bag_name(Trial(trial_dir), paths)
        types = _bag_types(paths, rel)
        topic = next((t for t, msgtype in types.items() if msgtype == self.TAXEL_TYPE), None)
        if topic is not None and missing:
            raise TrialError(f"{rel}: topic {topic} is {self.TAXEL_TYPE}, a {self.SOURCE} bag, which needs "
                             f"{missing[0]} beside it")
        if topic is not None:
            return score
        default = self.DEFAULT_TOPICS["taxels"]
        if default in types:
            raise TrialError(f"{rel}: topic {default} is {types[default]}, {self.SOURCE} expects {self.TAXEL_TYPE}")
        held = listing([f"{t} ({msgtype})" for t, msgtype in sorted(types.items())]) or "no topics"
        raise Unclaimed(rel, f"{self.TAXEL_TYPE} ({self.SOURCE})", held)

    def convert_trial(self, trial: Trial, writer: EpisodeWriter, *, size: int = DEFAULT_SIZE,
                      options: ConvertOptions | None = None) -> Episode:
        """Converts one trial of the hand into ``writer``; returns the episode (streams not
        attached). ``size`` is part of every source's signature (hands have no frames).

        Raises:
            TrialError: What :meth:`setup` and the readers raise: a missing topic or column,
                messages or cells that do not fit the hand, bad options.
        """
        setup = self.setup(trial, options)
        recording = self.read(trial, options, setup)
        writer.add_stream("taxels", taxel_frame(recording.t_ns, recording.pads), frame_id=recording.frame_id)
        report = list(recording.notes)
        if len(recording.joints):
            writer.add_stream("joints", recording.joints)
        else:
            report.append(Note("joints: absent"))
        signals = recording_signals(writer, recording, self.flexion, self.load)
        episode = Episode(episode_id=trial.episode_id, source=self.SOURCE, object=trial.object, label=trial.label,
                          meta={**trial.meta, "closed_ns": closed_at(signals)}, report=report)
        self.finish(trial, episode, recording, setup)
        set_phases(episode, trial, signals)
        return episode

    def phase_signals(self, episode: Episode) -> Signals:
        """The signals that segment a written episode of the hand (``tactile-data annotate``)."""
        return episode_signals(episode, self.flexion, self.load)

    def read(self, trial: Trial, options: ConvertOptions | None, setup: Setup) -> HandRecording:
        """Reads the trial's CSV table, else its bag (a bag beside the table is reported, not read).

        Raises:
            TrialError: See :meth:`read_bag` and :meth:`read_table`.
        """
        table = (trial.path / self.CSV_NAME).is_file()
        recording = self.read_table(trial, setup) if table else self.read_bag(trial, options, setup)
        recording.notes.extend(ignored_bag_note(trial, self.CSV_NAME))
        return recording

    def read_bag(self, trial: Trial, options: ConvertOptions | None, setup: Setup) -> HandRecording:
        """Reads the hand's bag: its taxels (:meth:`bag_pads`) and joint states.

        Raises:
            TrialError: See :func:`tactile_data.ros.bags.read_topics`, and :meth:`bag_pads`.
        """
        paths = find_bag(trial.path)
        topics = topics_for(trial, self.DEFAULT_TOPICS, options)
        rel = bag_name(trial, paths)
        found, notes = read_topics(paths, rel, {topics["taxels"]: self.TAXEL_TYPE, topics["joints"]: JOINT_STATE})
        taxels = found[topics["taxels"]]
        pads, pad_notes = self.bag_pads(rel, taxels, setup)
        name = f"{', '.join(p.name for p in paths)}: "
        t_ns, pads, lost = finite_pads(taxels.t_ns, pads, f"{name}{topics['taxels']}", rel)
        joints, lost_joints = finite_joints(joint_frame(found[topics["joints"]]), f"{name}{topics['joints']}")
        return HandRecording(t_ns, pads, joints, [*notes, *pad_notes, *lost, *lost_joints], frame_id_of(taxels))

    def read_table(self, trial: Trial, setup: Setup) -> HandRecording:
        """Reads the hand's CSV table: ``t_ns`` (or ``t_s``), the cells and efforts of
        :meth:`table_layout`, and ``pos_<joint>`` columns (radians); joints in the order of their
        columns, those with an effort alone after them.

        Raises:
            TrialError: See :meth:`table_layout`; values that are not numbers, no samples.
        """
        rel = trial.rel(self.CSV_NAME)
        raw = read_csv(trial.path / self.CSV_NAME, rel)
        if raw is None or raw.empty:
            raise TrialError(f"{rel}: holds no samples")
        columns = [str(c) for c in raw.columns]
        layout = self.table_layout(rel, columns, setup)
        cells = [c for pad in layout.pads for c in pad.cells]
        efforts = list(layout.efforts.values())
        positions = [c for c in columns if c.startswith(POSITION_PREFIX)]
        read = [*cells, *efforts, *positions]
        t, values = read_times(raw, rel), numeric_columns(raw, read, rel)
        finite, lost = finite_samples(values, self.CSV_NAME, lambda row, col: f"line {row + 2}, column {read[col]}")
        if not finite.any():
            raise TrialError(f"{rel}: holds no sample whose values are all finite")
        t, values, notes = time_order(t[finite], values[finite], self.CSV_NAME)
        notes += lost
        by_column = dict(zip([*cells, *efforts, *positions], values.T))
        pads = []
        for pad in layout.pads:
            grid = np.full((len(t), pad.rows * pad.cols), np.nan, np.float32)
            for column, flat in pad.cells.items():
                grid[:, flat] = by_column[column]
            pads.append(PadSeries(pad.name, pad.rows, pad.cols, grid))
        absent = np.full(len(t), np.nan)
        joints = {c[len(POSITION_PREFIX):]: (by_column[c], absent) for c in positions}
        for joint, column in layout.efforts.items():
            joints[joint] = (joints[joint][0] if joint in joints else absent, by_column[column])
        if not positions:
            notes.append(Note(f"{self.CSV_NAME}: no pos_ columns; phases from the taxels alone"))
        return HandRecording(t, pads, joint_rows(t, joints), notes)


def bag_name(trial: Trial, paths: Sequence[Path]) -> str:
    """A bag as errors name it: ``trial_007/x.bag`` (split bags: ``trial_007/x_0.bag, x_1.bag``)."""
    return trial.rel(", ".join(p.name for p in paths))


def topics_for(trial: Trial, defaults: Mapping[str, str], options: ConvertOptions | None) -> dict[str, str]:
    """Returns stream -> topic: a source's defaults with the ``--topic NAME=TOPIC`` overrides.

    Raises:
        TrialError: An override names a stream the source does not read, or gives two streams
            one topic.
    """
    overrides = options.topics if options is not None else {}
    unknown = sorted(set(overrides) - set(defaults))
    if unknown:
        raise TrialError(f"{trial.episode_id}: --topic names unknown stream {unknown[0]!r} "
                         f"(this source reads {', '.join(defaults)})")
    topics = {stream: overrides.get(stream, topic) for stream, topic in defaults.items()}
    streams = list(topics)
    shared = next(((a, b) for i, a in enumerate(streams) for b in streams[i + 1:] if topics[a] == topics[b]), None)
    if shared:
        raise TrialError(f"{trial.episode_id}: --topic gives {shared[0]} and {shared[1]} one topic, "
                         f"{topics[shared[0]]}; each stream needs its own")
    return topics


_SEEN_TYPES: dict[tuple[Any, ...], dict[str, str]] = {}  # the last bag's connection list: each hand detects


def _bag_types(paths: Sequence[Path], rel: str) -> dict[str, str]:
    """:func:`~tactile_data.ros.bags.bag_types`, the last bag's remembered while its files
    are unchanged (every hand asks for it when a trial is detected).

    Raises:
        TrialError: The bag cannot be opened.
    """
    try:
        files = [f for p in paths for f in (sorted(p.iterdir()) if p.is_dir() else [p])]
        key = tuple((str(f), st.st_ino, st.st_size, st.st_mtime_ns) for f in files for st in [f.stat()])
    except OSError:  # a file went away: bag_types says what is wrong
        return bag_types(paths, rel)
    if key not in _SEEN_TYPES:
        types = bag_types(paths, rel)
        _SEEN_TYPES.clear()
        _SEEN_TYPES[key] = types
    return dict(_SEEN_TYPES[key])


def ignored_bag_note(trial: Trial, csv_name: str) -> list[Note]:
    """A report line when a trial holds both its CSV (which is read) and a bag (which is not)."""
    bag = find_bag(trial.path) if (trial.path / csv_name).is_file() else []
    if not bag:
        return []
    return [Note(f"{', '.join(p.name for p in bag)}: not read, {csv_name} is (both are in the trial)", "warning")]


def listing(names: Sequence[str]) -> str:
    """``a, b, c`` for an error message, cut to :data:`LISTED` names and a count."""
    more = f" and {len(names) - LISTED} more" if len(names) > LISTED else ""
    return ", ".join(names[:LISTED]) + more


def numeric_columns(raw: pd.DataFrame, columns: Sequence[str], rel: str) -> np.ndarray:
    """Returns CSV columns as float ``[rows, columns]``.

    Raises:
        TrialError: A value is empty or not a number (the first one is named by its file line).
    """
    values = raw[list(columns)].apply(pd.to_numeric, errors="coerce").to_numpy(float)
    bad = np.isnan(values)
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise TrialError(f"{rel}: {int(bad.sum())} values are not numbers (the first on line {row + 2}, "
                         f"column {columns[col]})")
    return values


def finite_samples(values: np.ndarray, name: str, where: Callable[[int, int], str]) -> tuple[np.ndarray, list[Note]]:
    """Which samples (rows of ``values``; NaN: no value there) hold no infinite value, and a
    loss note for the others, which are dropped: a sensor gives numbers, and an infinite one
    would turn every feature and loss computed from it into NaN.

    Args:
        values: ``[samples, values]``.
        name: What the note names (``barrett.csv``, ``grasp.bag: /joint_states``).
        where: The first infinite value's place from its row and column (``line 6, column x``).
    """
    bad = np.isinf(values)
    lost = bad.any(axis=1)
    if not lost.any():
        return ~lost, []
    row, col = (int(i) for i in np.argwhere(bad)[0])
    return ~lost, [Note(f"{name}: {int(lost.sum())} of {len(lost)} samples hold values that are not finite (the "
                        f"first at {where(row, col)}: {values[row, col]}); dropped", "loss")]


def finite_pads(t_ns: np.ndarray, pads: Sequence[PadSeries], name: str,
                rel: str) -> tuple[np.ndarray, list[PadSeries], list[Note]]:
    """The taxel samples of a bag (``name``: its file and topic) without those holding an
    infinite value (:func:`finite_samples`).

    Raises:
        TrialError: No sample is left (``rel`` names the bag).
    """
    values = np.concatenate([p.values for p in pads], axis=1) if pads else np.zeros((len(t_ns), 0))
    starts = np.cumsum([0, *(p.values.shape[1] for p in pads)])

    def where(row: int, col: int) -> str:
        j = int(np.searchsorted(starts, col, "right")) - 1
        return f"t_ns {t_ns[row]}, pad {pads[j].name} cell {col - starts[j]}"

    finite, lost = finite_samples(values, name, where)
    if not finite.any() and len(t_ns):
        raise TrialError(f"{rel}: no taxel message whose values are all finite")
    if not lost:
        return t_ns, list(pads), []
    return t_ns[finite], [p._replace(values=p.values[finite]) for p in pads], lost


def finite_joints(joints: pd.DataFrame, name: str) -> tuple[pd.DataFrame, list[Note]]:
    """A long-form joints stream without the readings (one joint at one time) that hold an
    infinite value (:func:`finite_samples`; ``name``: the bag's file and topic)."""
    columns = ["position", "velocity", "effort"]
    values = joints[columns].to_numpy(float)
    t_ns, names = joints["t_ns"].to_numpy(), joints["joint"].to_numpy()
    finite, lost = finite_samples(values, name, lambda row, col: f"t_ns {t_ns[row]}, {names[row]} {columns[col]}")
    if not lost:
        return joints, []
    kept = joints[finite].reset_index(drop=True)
    kept.attrs = dict(joints.attrs)
    return kept, lost


def time_order(t_ns: np.ndarray, values: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray, list[Note]]:
    """Returns the samples of a CSV table (times, rows of values) in time order, those whose
    stamp jumps far from both neighbours in file order dropped, and report lines."""
    outliers, dropped = time_outliers(t_ns, name)
    if outliers.any():
        t_ns, values = t_ns[~outliers], values[~outliers]
    notes = [Note(f"{name}: {len(t_ns)} samples"), *dropped]
    if np.any(np.diff(t_ns) < 0):
        order = np.argsort(t_ns, kind="stable")
        t_ns, values = t_ns[order], values[order]
        notes.append(Note(f"{name}: time stamps were not in order; sorted", "repair"))
    return t_ns, values, notes


def taxel_frame(t_ns: np.ndarray, pads: Sequence[PadSeries]) -> pd.DataFrame:
    """Returns the long-form taxels stream: one row per pad per sample, pads in the given order."""
    n, count = len(t_ns), len(pads)
    values: list[Any] = [None] * (n * count)
    for j, pad in enumerate(pads):
        values[j::count] = list(np.ascontiguousarray(pad.values, np.float32))
    return pd.DataFrame({
        "t_ns": np.repeat(np.asarray(t_ns, np.int64), count),
        "pad": np.tile(np.array([p.name for p in pads], object), n),
        "rows": np.tile(np.array([p.rows for p in pads], np.int16), n),
        "cols": np.tile(np.array([p.cols for p in pads], np.int16), n),
        "values": values,
    })


def joint_rows(t_ns: np.ndarray, joints: Mapping[str, tuple[np.ndarray, np.ndarray]]) -> pd.DataFrame:
    """Returns the long-form joints stream from per-joint ``(position, effort)`` arrays on the
    times ``t_ns`` (NaN where absent; velocity is not recorded)."""
    names = list(joints)
    n = len(t_ns)

    def column(k: int) -> np.ndarray:
        return np.stack([joints[j][k] for j in names], axis=1).reshape(-1) if names else np.zeros(0)

    return pd.DataFrame({
        "t_ns": np.repeat(np.asarray(t_ns, np.int64), len(names)),
        "joint": np.tile(np.array(names, object), n),
        "position": column(0), "velocity": np.full(n * len(names), np.nan), "effort": column(1),
    })


def contact_signal(taxels: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """(t_ns, summed taxel values) per sample of a long-form taxels stream (NaN cells count 0)."""
    values = taxels["values"].to_numpy()
    lengths = np.fromiter(map(len, values), np.int64, len(values))
    flat = np.concatenate(values) if len(values) else np.zeros(0, np.float32)  # a new array: safe to change
    flat[np.isnan(flat)] = 0.0
    ends = np.cumsum(lengths)
    cumulative = np.concatenate(([0.0], np.cumsum(flat, dtype=np.float64)))
    per_row = cumulative[ends] - cumulative[ends - lengths]
    t, first = np.unique(taxels["t_ns"].to_numpy(np.int64), return_index=True)
    return t, np.add.reduceat(per_row, first) if len(per_row) else np.zeros(0)


def pressure(recording: HandRecording) -> tuple[np.ndarray, np.ndarray]:
    """(t_ns, summed taxel values) of a recording as read (the fast path of :func:`contact_signal`)."""
    return recording.t_ns, np.asarray(sum(np.nansum(pad.values, axis=1, dtype=np.float64) for pad in recording.pads))


def hand_signals(span: tuple[int, int], contact: tuple[np.ndarray, np.ndarray], joints: pd.DataFrame,
                 flexion: Sequence[str], load: tuple[np.ndarray, np.ndarray] | None = None) -> Signals:
    """The segmentation signals of a hand: aperture = minus the mean position of the ``flexion``
    joints (none without positions), contact = the summed taxels (``contact``), and the finger
    ``load`` where the hand measures one."""
    rows = joints[joints["joint"].isin(flexion) & joints["position"].notna()]
    aperture = None
    if len(rows):
        mean = rows.groupby("t_ns", sort=True)["position"].mean()
        aperture = (mean.index.to_numpy(np.int64), -mean.to_numpy(float))
    return Signals(span[0], span[1], aperture, None, contact, load)


def written_span(writer: EpisodeWriter) -> tuple[int, int]:
    """First and last sample time of what a writer holds."""
    times = [t for st in writer.stats.values() for t in (st.first_ns, st.last_ns) if t is not None]
    return min(times), max(times)


def episode_streams(episode: Episode) -> tuple[tuple[int, int], tuple[np.ndarray, np.ndarray], pd.DataFrame]:
    """The time span, contact signal and joints of a hand episode (empty where it has none)."""
    taxels = episode.stream("taxels") if "taxels" in episode.sources else pd.DataFrame(columns=TAXEL_COLUMNS)
    joints = episode.stream("joints") if "joints" in episode.sources else pd.DataFrame(columns=JOINT_COLUMNS)
    return episode.time_range or (0, 0), contact_signal(taxels), joints


def recording_signals(writer: EpisodeWriter, recording: HandRecording, flexion: Flexion,
                      load: Load | None = None) -> Signals:
    """The segmentation signals of a recording whose streams ``writer`` holds."""
    joints = recording.joints
    return hand_signals(written_span(writer), pressure(recording), joints, flexion(joints),
                        None if load is None else load(joints))


def episode_signals(episode: Episode, flexion: Flexion, load: Load | None = None) -> Signals:
    """The segmentation signals of a written hand episode (``tactile-data annotate``)."""
    span, contact, joints = episode_streams(episode)
    return hand_signals(span, contact, joints, flexion(joints), None if load is None else load(joints))
