"""What the Barrett and Robotiq hand sources share: telling them apart, pads and joints as
streams, and phases.

A trial's hand is told by its files (:data:`HANDS`); a bag that fits neither hand is an error
that says what it holds and what each hand expects. A hand's aperture is minus the mean position
of its flexion joints, its contact signal the summed taxels; ``phases.json`` wins over
segmentation.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pandas as pd

from tactile_data.converters.bags import bag_name, bag_types, find_bag
from tactile_data.converters.trial import Trial, TrialError, time_outliers
from tactile_data.episode import REPAIR, Episode
from tactile_data.formats.episode_writer import EpisodeWriter
from tactile_data.phases import Signals

PADS_NAME = "pads.json"  # the pad layouts of a Robotiq trial (its mark among hand trials)
POSITION_PREFIX = "pos_"
LISTED = 6  # column names an error lists before "and N more"
TAXEL_COLUMNS = ["t_ns", "pad", "rows", "cols", "values"]
JOINT_COLUMNS = ["t_ns", "joint", "position", "velocity", "effort"]
Flexion = Callable[[pd.DataFrame], list[str]]  # a hand's closing joints among those of a joints stream
Load = Callable[[pd.DataFrame], tuple[np.ndarray, np.ndarray] | None]  # a hand's finger load from its joints


class HandMarks(NamedTuple):
    """What marks a hand's trial: its CSV table, or a bag with its taxel type (on any topic;
    ``taxel_topic`` is the default), with pads.json where ``needs_pads``."""

    csv: str
    taxel_type: str
    taxel_topic: str
    needs_pads: bool


HANDS = {  # in the order detection tries them (CONTRACT §3)
    "barrett": HandMarks("barrett.csv", "bhand_controller/msg/TactileArray", "/bhand_node/tact_array", False),
    "robotiq": HandMarks("robotiq.csv", "tactile_msgs/msg/TaxelArray", "/taxels", True),
}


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
    notes: list[str]


def hand_of(trial_dir: Path) -> str | None:
    """Returns the hand whose trial a folder is (a key of :data:`HANDS`), ``None`` when it holds
    neither a hand's CSV nor a bag.

    A CSV table wins over a bag; a bag is told by its connection list (no message is read).
    Several bags are claimed (by Robotiq with pads.json, else by Barrett) so that converting the
    trial names them.

    Raises:
        TrialError: The bag cannot be read, or holds no taxel topic that fits a hand: says what
            it holds and what the hand expects.
    """
    pads = (trial_dir / PADS_NAME).is_file()
    fits = [name for name, hand in HANDS.items() if pads or not hand.needs_pads]
    by_csv = [name for name in fits if (trial_dir / HANDS[name].csv).is_file()]
    if by_csv:
        return by_csv[0]
    try:
        paths = find_bag(trial_dir)
    except TrialError:  # several bags: claimed, so that converting it names the problem
        return fits[-1]
    if not paths:
        return None
    rel = bag_name(Trial(trial_dir), paths)
    types = bag_types(paths, rel)
    by_type = [name for name in fits if HANDS[name].taxel_type in types.values()]
    if by_type:
        return by_type[0]
    raise TrialError(_unfit(rel, types, pads))


def _unfit(rel: str, types: Mapping[str, str], pads: bool) -> str:
    """Why a bag fits no hand: a hand's taxels without the pads.json it needs, a taxel topic of
    the wrong type, or no taxel topic at all (with the topics it has)."""
    for name, hand in HANDS.items():
        topic = next((t for t, msgtype in types.items() if msgtype == hand.taxel_type), None)
        if topic is not None:  # only a hand that needs pads.json gets here
            return f"{rel}: topic {topic} is {hand.taxel_type}, a {name} bag, which needs {PADS_NAME} beside it"
    hands = {name: hand for name, hand in HANDS.items() if hand.needs_pads or not pads}
    for name, hand in hands.items():
        if hand.taxel_topic in types:
            return f"{rel}: topic {hand.taxel_topic} is {types[hand.taxel_topic]}, {name} expects {hand.taxel_type}"
    wanted = " or ".join(f"{hand.taxel_type} ({name})" for name, hand in hands.items())
    held = listing([f"{topic} ({msgtype})" for topic, msgtype in sorted(types.items())]) or "no topics"
    return f"{rel}: no topic of type {wanted}; has {held}"


def ignored_bag_note(trial: Trial, csv_name: str) -> list[str]:
    """A report line when a trial holds both its CSV (which is read) and a bag (which is not)."""
    bag = find_bag(trial.path) if (trial.path / csv_name).is_file() else []
    if not bag:
        return []
    return [f"{', '.join(p.name for p in bag)}: not read, {csv_name} is (both are in the trial) {REPAIR}"]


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


def time_order(t_ns: np.ndarray, values: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Returns the samples of a CSV table (times, rows of values) in time order, those whose
    stamp jumps far from both neighbours in file order dropped, and report lines."""
    outliers, dropped = time_outliers(t_ns, name)
    if outliers.any():
        t_ns, values = t_ns[~outliers], values[~outliers]
    notes = [f"{name}: {len(t_ns)} samples", *dropped]
    if np.any(np.diff(t_ns) < 0):
        order = np.argsort(t_ns, kind="stable")
        t_ns, values = t_ns[order], values[order]
        notes.append(f"{name}: time stamps were not in order; sorted {REPAIR}")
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
