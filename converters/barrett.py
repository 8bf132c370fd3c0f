"""The Barrett hand of Guo et al. (THU grasp dataset): three fingers and a palm of 24 tactile
cells each (3 x 8, N/cm²) and a strain gauge per finger.

A trial holds a bag (ROS1 ``.bag``, ROS 2 bag folder or ``.mcap``) with
``bhand_controller/msg/TactileArray`` on ``/bhand_node/tact_array`` and
``sensor_msgs/JointState`` on ``/joint_states`` (``--topic taxels=... joints=...`` override
them), or ``barrett.csv`` (read first when both are there). Finger i's strain is the effort of
``bh_j<i>2_joint``.

The label is trial.json's (or labels.csv's); else it is computed with the grasp assessment
value q (:mod:`tactile_data.assessment`): q at the moment the closing stopped (``q_closed``)
and at the end of the recording, after the lift-and-swing (``q_final``); stable when
``q_final`` > threshold. Both go into ``meta`` with the parameters used.

Phases: the aperture is minus the mean flexion of the finger joints, the contact signal the
summed taxel pressure; there is no IMU, so the lift starts when the summed strain leaves its
level of the hold (the object's weight passing to the fingers), else when the closing has
stopped plus :data:`tactile_data.phases.SETTLE_S`. Manual ``phases.json`` wins. The helpers for hand
streams (pads, joints, phases) are in :mod:`tactile_data.converters.hands`.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from tactile_data.assessment import AssessmentParams, grasp_quality
from tactile_data.converters.bags import (
    JOINT_STATE,
    TopicMessages,
    bag_name,
    find_bag,
    joint_frame,
    read_topics,
    topics_for,
)
from tactile_data.converters.hands import (
    HANDS,
    POSITION_PREFIX,
    HandRecording,
    PadSeries,
    episode_signals,
    hand_of,
    ignored_bag_note,
    joint_rows,
    listing,
    numeric_columns,
    recording_signals,
    taxel_frame,
    time_order,
)
from tactile_data.converters.trial import ConvertOptions, Trial, TrialError, read_csv, read_times, set_phases
from tactile_data.episode import Episode
from tactile_data.formats.episode_writer import EpisodeWriter
from tactile_data.frames import DEFAULT_SIZE
from tactile_data.phases import Signals, closed_at

__all__ = ["SOURCE", "angle_class", "closed_at", "convert_trial", "detect", "phase_signals"]

SOURCE = "barrett"
CSV_NAME = HANDS[SOURCE].csv
TACTILE_ARRAY = HANDS[SOURCE].taxel_type
DEFAULT_TOPICS = {"taxels": HANDS[SOURCE].taxel_topic, "joints": "/joint_states"}
FINGERS = ("finger1", "finger2", "finger3")
PALM = "palm"
ROWS, COLS = 3, 8
CELLS = ROWS * COLS
STRAIN_JOINTS = tuple(f"bh_j{i}2_joint" for i in range(1, len(FINGERS) + 1))  # also the flexion joints
SPREAD_JOINTS = ("bh_j11_joint", "bh_j21_joint")
STRAIN_PREFIX = "strain_"
ANGLE_CLASS_DEG = 10.0  # the THU grasp rotation classes: 10° wide, centred on multiples of 10°
ANGLE_CLASSES = 36


def detect(trial_dir: Path) -> bool:
    """Tells whether a folder is a Barrett trial: ``barrett.csv``, or a bag with a TactileArray
    topic (:func:`~tactile_data.converters.hands.hand_of`).

    Raises:
        TrialError: The bag cannot be read, or fits neither hand.
    """
    return hand_of(trial_dir) == SOURCE


def _cells(rel: str, pad: str, data: TopicMessages) -> np.ndarray:
    """One pad's cells over the messages as float32 ``[messages, 24]``.

    Raises:
        TrialError: Messages with another cell count, or NaN values.
    """
    n = len(data.t_ns)
    values = np.empty((n, CELLS), np.float32)
    wrong: dict[int, int] = {}  # cell count -> messages
    for g in data.groups:
        cells = getattr(g.message, pad)
        if cells.shape[1] == CELLS:
            values[g.index] = cells
        else:
            wrong[cells.shape[1]] = wrong.get(cells.shape[1], 0) + len(g.index)
    if wrong:
        seen = " or ".join(str(c) for c in sorted(wrong))
        raise TrialError(f"{rel}: {pad} has {seen} cells in {sum(wrong.values())} of {n} messages, expected {CELLS}")
    nan = np.isnan(values)
    if nan.any():
        raise TrialError(f"{rel}: {pad} has {int(nan.sum())} NaN values in {int(nan.any(axis=1).sum())} of "
                         f"{n} messages")
    return values


def read_bag(trial: Trial, options: ConvertOptions | None) -> HandRecording:
    """Reads a Barrett bag: the tactile array and the joint states.

    Raises:
        TrialError: See :func:`tactile_data.converters.bags.read_topics`; or wrong cell counts,
            NaN taxel values.
    """
    paths = find_bag(trial.path)
    topics = topics_for(trial, DEFAULT_TOPICS, options)
    found, notes = read_topics(trial, paths, {topics["taxels"]: TACTILE_ARRAY, topics["joints"]: JOINT_STATE})
    rel = bag_name(trial, paths)
    tactile = found[topics["taxels"]]
    pads = [PadSeries(name, ROWS, COLS, _cells(rel, name, tactile)) for name in FINGERS]
    if any(g.message.palm.shape[1] for g in tactile.groups):
        pads.append(PadSeries(PALM, ROWS, COLS, _cells(rel, PALM, tactile)))
    else:
        notes.append("taxels: no palm cells recorded")
    return HandRecording(tactile.t_ns, pads, joint_frame(found[topics["joints"]]), notes)


def read_barrett_csv(trial: Trial) -> HandRecording:
    """Reads ``barrett.csv``: ``t_ns`` (or ``t_s``), ``finger<k>_0..23``, optional ``palm_0..23``,
    ``strain_0..2`` and optional ``pos_<joint>`` columns (radians).

    Raises:
        TrialError: Missing columns, values that are not numbers, no samples.
    """
    rel = trial.rel(CSV_NAME)
    raw = read_csv(trial.path / CSV_NAME, rel)
    if raw is None or raw.empty:
        raise TrialError(f"{rel}: holds no samples")
    pad_names = [*FINGERS, *([PALM] if any(str(c).startswith(f"{PALM}_") for c in raw.columns) else [])]
    cells = [f"{pad}_{c}" for pad in pad_names for c in range(CELLS)]
    strain = [f"{STRAIN_PREFIX}{i}" for i in range(len(FINGERS))]
    missing = [c for c in [*cells, *strain] if c not in raw]
    if missing:
        raise TrialError(f"{rel}: missing columns {listing(missing)}")
    positions = [c for c in raw.columns if str(c).startswith(POSITION_PREFIX)]
    t, values, notes = time_order(read_times(raw, rel), numeric_columns(raw, [*cells, *strain, *positions], rel),
                                  CSV_NAME)
    taxels, strains, pos = np.split(values, [len(cells), len(cells) + len(strain)], axis=1)
    pads = [PadSeries(name, ROWS, COLS, taxels[:, k * CELLS:(k + 1) * CELLS].astype(np.float32))
            for k, name in enumerate(pad_names)]
    absent = np.full(len(t), np.nan)
    joints = {c[len(POSITION_PREFIX):]: (pos[:, k], absent) for k, c in enumerate(positions)}
    for k, joint in enumerate(STRAIN_JOINTS):
        joints[joint] = (joints[joint][0] if joint in joints else absent, strains[:, k])
    if not positions:
        notes.append(f"{CSV_NAME}: no pos_ columns; phases from the taxels alone")
    return HandRecording(t, pads, joint_rows(t, dict(sorted(joints.items()))), notes)


def flexion_joints(joints: pd.DataFrame) -> list[str]:
    """bh_j12, bh_j22 and bh_j32 where they have positions; else every non-spread joint."""
    named = joints.loc[joints["position"].notna(), "joint"].unique().tolist()
    return [j for j in STRAIN_JOINTS if j in named] or [j for j in named if j not in SPREAD_JOINTS]


def _at(t_ns: np.ndarray, moment: int | None) -> int:
    """Index of the last sample at or before ``moment`` (the first if none; ``None``: the last)."""
    return len(t_ns) - 1 if moment is None else max(0, int(np.searchsorted(t_ns, moment, "right")) - 1)


def strain_series(joints: pd.DataFrame) -> list[tuple[np.ndarray, np.ndarray]] | None:
    """(t_ns, strain) of each finger: the effort of bh_j<i>2_joint where published; ``None``
    when a finger has none."""
    series = []
    for joint in STRAIN_JOINTS:
        rows = joints[(joints["joint"] == joint) & joints["effort"].notna()]
        if rows.empty:
            return None
        series.append((rows["t_ns"].to_numpy(np.int64), rows["effort"].to_numpy(float)))
    return series


def finger_load(joints: pd.DataFrame) -> tuple[np.ndarray, np.ndarray] | None:
    """(t_ns, summed strain of the three fingers): it rises as the lift hands the object's weight
    from the table to the fingers, at the times every finger has a reading; ``None`` without any."""
    rows = joints[joints["joint"].isin(STRAIN_JOINTS) & joints["effort"].notna()]
    total = rows.groupby("t_ns", sort=True)["effort"].agg(["sum", "count"])
    total = total[total["count"] == len(STRAIN_JOINTS)]
    return (total.index.to_numpy(np.int64), total["sum"].to_numpy(float)) if len(total) else None


def assess(recording: HandRecording, strain: list[tuple[np.ndarray, np.ndarray]], moment: int | None,
           params: AssessmentParams) -> float:
    """q from the last samples at or before ``moment`` (``None``: the end of the recording)."""
    i = _at(recording.t_ns, moment)
    t_max = [float(pad.values[i].max()) for pad in recording.pads if pad.name in FINGERS]
    return grasp_quality(t_max, [float(v[_at(t, moment)]) for t, v in strain], params)


def angle_class(angle_deg: float) -> int:
    """The rotation class of a grasp: class k holds angles in [10k − 5°, 10k + 5°), modulo 36."""
    return int(math.floor(angle_deg / ANGLE_CLASS_DEG + 0.5)) % ANGLE_CLASSES


def grasp_meta(trial: Trial) -> dict[str, Any] | None:
    """trial.json's ``grasp`` with its ``angle_class`` added (``None`` without an angle).

    Raises:
        TrialError: ``grasp.angle_deg`` is not a number.
    """
    grasp = trial.meta.get("grasp")
    if not isinstance(grasp, dict) or grasp.get("angle_deg") is None:
        return None
    angle = grasp["angle_deg"]
    if isinstance(angle, bool) or not isinstance(angle, int | float) or not math.isfinite(angle):
        raise TrialError(f"{trial.rel('trial.json')}: grasp.angle_deg must be a number, not {angle!r}")
    return {**grasp, "angle_class": angle_class(float(angle))}


def assessment_params(trial: Trial, options: ConvertOptions | None) -> AssessmentParams:
    """The assessment parameters: defaults with ``ConvertOptions.assessment`` overrides.

    Raises:
        TrialError: An unknown or invalid parameter.
    """
    try:
        return AssessmentParams.from_overrides(options.assessment if options is not None else {})
    except ValueError as error:
        raise TrialError(f"{trial.episode_id}: {error}") from None


def phase_signals(episode: Episode) -> Signals:
    """The signals that segment a Barrett episode's phases (``tactile-data annotate``)."""
    return episode_signals(episode, flexion_joints, finger_load)


def convert_trial(trial: Trial, writer: EpisodeWriter, *, size: int = DEFAULT_SIZE,
                  options: ConvertOptions | None = None) -> Episode:
    """Converts one Barrett trial into ``writer``; returns the episode (streams not attached).

    ``size`` is part of every source's signature (the Barrett hand has no frames).

    Raises:
        TrialError: A missing topic or column, wrong cell counts, NaN values, bad options.
    """
    params = assessment_params(trial, options)
    recording = read_barrett_csv(trial) if (trial.path / CSV_NAME).is_file() else read_bag(trial, options)
    recording.notes.extend(ignored_bag_note(trial, CSV_NAME))
    writer.add_stream("taxels", taxel_frame(recording.t_ns, recording.pads))
    writer.add_stream("joints", recording.joints)
    signals = recording_signals(writer, recording, flexion_joints, finger_load)
    closed_ns = closed_at(signals)
    strain = strain_series(recording.joints)
    q_closed = None if strain is None or closed_ns is None else assess(recording, strain, closed_ns, params)
    q_final = None if strain is None else assess(recording, strain, None, params)
    meta: dict[str, Any] = {**trial.meta, "q_closed": q_closed, "q_final": q_final, "closed_ns": closed_ns,
                            "assessment": params.used(len(FINGERS))}
    if (grasp := grasp_meta(trial)) is not None:
        meta["grasp"] = grasp
    label = trial.label
    report = list(recording.notes)
    if q_final is None:
        report.append(f"assessment: no strain reading ({', '.join(STRAIN_JOINTS)} effort); no q")
    else:
        verdict = "stable" if params.stable(q_final) else "unstable"
        closed = "none" if q_closed is None else f"{q_closed:.3f}"
        report.append(f"assessment: q_closed {closed}, q_final {q_final:.3f} (threshold {params.threshold}): "
                      f"{verdict}" + ("" if label is None else f"; label {label} as given"))
        label = label or verdict
    episode = Episode(episode_id=trial.episode_id, source=SOURCE, object=trial.object, label=label, meta=meta,
                      report=report)
    set_phases(episode, trial, signals)
    return episode
