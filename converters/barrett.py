"""The Barrett hand of Guo et al. (THU grasp dataset): three fingers and a palm of 24 tactile
cells each (3 x 8, N/cm²) and a strain gauge per finger.

A trial holds a bag (ROS1 ``.bag``, ROS 2 bag folder or ``.mcap``) with
``bhand_controller/msg/TactileArray`` on ``/bhand_node/tact_array`` and
``sensor_msgs/JointState`` on ``/joint_states`` (``--topic taxels=... joints=...`` override
them), or ``barrett.csv`` (read first when both are there). Finger i's strain is the effort of
``bh_j<i>2_joint``.

The label is trial.json's (or labels.csv's); else it is computed with the grasp assessment
value q (:mod:`tactile_data.assessment`): q at the moment the closing stopped (``q_closed``)
and at the end of the recording, after the lift-and-swing (``q_final``); stable when q is above
the threshold at both moments (Guo et al.: *still* above it after the check). Where no closing
is found (``q_closed`` is ``None``), q_final alone decides and the report says so. Both go into
``meta`` with the parameters used. trial.json's ``grasp`` gets its rotation class
(:func:`angle_class`: 18 classes of 10°, modulo 180°).

Phases: the aperture is minus the mean flexion of the finger joints, the contact signal the
summed taxel pressure; there is no IMU, so the lift starts when the summed strain leaves its
level of the hold (the object's weight passing to the fingers), else when the closing has
stopped plus :data:`tactile_data.phases.SETTLE_S`. Manual ``phases.json`` wins. What the hands
share (detection, reading, streams, phases) is :class:`tactile_data.converters.hands.HandSource`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from tactile_data.assessment import AssessmentParams, grasp_quality
from tactile_data.converters import DECLARED
from tactile_data.converters.hands import HandRecording, HandSource, PadColumns, PadSeries, TableLayout, listing
from tactile_data.converters.trial import ConvertOptions, Trial
from tactile_data.episode import Episode, Note
from tactile_data.errors import TrialError
from tactile_data.ros.bags import TopicMessages

__all__ = ["BARRETT", "Barrett", "angle_class", "assess", "finger_load", "flexion_joints", "strain_series"]

FINGERS = ("finger1", "finger2", "finger3")
PALM = "palm"
ROWS, COLS = 3, 8
CELLS = ROWS * COLS
STRAIN_JOINTS = tuple(f"bh_j{i}2_joint" for i in range(1, len(FINGERS) + 1))  # also the flexion joints
SPREAD_JOINTS = ("bh_j11_joint", "bh_j21_joint")
STRAIN_PREFIX = "strain_"
ANGLE_CLASS_DEG = 10.0  # the THU grasp rotation classes: 10° wide, centred on multiples of 10°
ANGLE_CLASSES = 18  # 0°, 10°, ..., 170°: a grasp turned by 180° is the same grasp


class Barrett(HandSource[AssessmentParams]):
    """The Barrett hand as a trial source; its setup is the grasp assessment's parameters."""

    SOURCE = "barrett"
    EXPECTS, SYNTH = DECLARED["barrett"].EXPECTS, DECLARED["barrett"].SYNTH
    CSV_NAME = "barrett.csv"
    TAXEL_TYPE = "bhand_controller/msg/TactileArray"
    DEFAULT_TOPICS = {"taxels": "/bhand_node/tact_array", "joints": "/joint_states"}

    def setup(self, trial: Trial, options: ConvertOptions | None) -> AssessmentParams:
        return assessment_params(trial, options)

    def bag_pads(self, rel: str, taxels: TopicMessages, setup: AssessmentParams) -> tuple[list[PadSeries], list[Note]]:
        """The three fingers and, where recorded, the palm.

        Raises:
            TrialError: Messages with another cell count, or NaN values.
        """
        pads = [PadSeries(name, ROWS, COLS, _cells(rel, name, taxels)) for name in FINGERS]
        if not any(g.message.palm.shape[1] for g in taxels.groups):
            return pads, [Note("taxels: no palm cells recorded")]
        return [*pads, PadSeries(PALM, ROWS, COLS, _cells(rel, PALM, taxels))], []

    def table_layout(self, rel: str, columns: Sequence[str], setup: AssessmentParams) -> TableLayout:
        """``finger<k>_0..23``, optional ``palm_0..23``, and ``strain_0..2`` (the efforts of
        bh_j12, bh_j22 and bh_j32).

        Raises:
            TrialError: Missing columns.
        """
        names = [*FINGERS, *([PALM] if any(c.startswith(f"{PALM}_") for c in columns) else [])]
        pads = [PadColumns(name, ROWS, COLS, {f"{name}_{c}": c for c in range(CELLS)}) for name in names]
        efforts = {joint: f"{STRAIN_PREFIX}{k}" for k, joint in enumerate(STRAIN_JOINTS)}
        have = set(columns)
        missing = [c for c in [*(c for pad in pads for c in pad.cells), *efforts.values()] if c not in have]
        if missing:
            raise TrialError(f"{rel}: missing columns {listing(missing)}")
        return TableLayout(pads, efforts)

    def flexion(self, joints: pd.DataFrame) -> list[str]:
        return flexion_joints(joints)

    def load(self, joints: pd.DataFrame) -> tuple[np.ndarray, np.ndarray] | None:
        return finger_load(joints)

    def finish(self, trial: Trial, episode: Episode, recording: HandRecording, setup: AssessmentParams) -> None:
        """q at the closing and at the end, the label from both where none is given, and the grasp
        with its rotation class.

        Raises:
            TrialError: ``grasp.angle_deg`` is not a number.
        """
        params, closed_ns = setup, episode.meta["closed_ns"]
        strain = strain_series(recording.joints)
        q_closed = None if strain is None or closed_ns is None else assess(recording, strain, closed_ns, params)
        q_final = None if strain is None else assess(recording, strain, None, params)
        episode.meta.update(q_closed=q_closed, q_final=q_final, assessment=params.used(len(FINGERS)))
        if (grasp := grasp_meta(trial)) is not None:
            episode.meta["grasp"] = grasp
        if q_final is None:
            episode.report.append(Note(f"assessment: no strain reading ({', '.join(STRAIN_JOINTS)} effort); no q",
                                       "warning"))
            return
        verdict = "stable" if params.stable_grasp(q_closed, q_final) else "unstable"
        closed = "none (no closing found: q_final alone decides)" if q_closed is None else f"{q_closed:.3f}"
        given = "" if episode.label is None else f"; label {episode.label} as given"
        episode.report.append(Note(f"assessment: q_closed {closed}, q_final {q_final:.3f} (threshold "
                                   f"{params.threshold}): {verdict}{given}"))
        episode.label = episode.label or verdict


BARRETT = Barrett()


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
    """The rotation class of a grasp (Guo et al.): class k holds the angles in [10k − 5°, 10k + 5°)
    modulo 180° (a grasp turned by 180° is the same grasp), k = 0 … 17 for 0°, 10°, …, 170°."""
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
