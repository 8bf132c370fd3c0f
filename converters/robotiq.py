"""The Robotiq 3-finger hand with tactile pads of Hyttinen, Kragic and Detry (shape-aware KLR).

A trial holds ``pads.json`` (each pad's grid, the cells that exist, whether it is a fingertip)
and either a bag (ROS1 ``.bag``, ROS 2 bag folder or ``.mcap``) with ``tactile_msgs/msg/TaxelArray``
on ``/taxels`` and ``sensor_msgs/JointState`` on ``/joint_states`` (``--topic`` overrides them),
or ``robotiq.csv`` (read first when both are there: ``t_ns``, one ``<pad>_<r>_<c>`` column per
cell, one ``pos_<joint>`` column per joint).

Taxels are stored on each pad's full grid, NaN where a cell does not exist; the pad layouts go
into ``meta["pads"]`` so that moment features can be computed from the episode alone. The label
is trial.json's or labels.csv's (none otherwise). Phases as for the Barrett hand: aperture =
minus the mean position of the finger joints (the palm / scissor joints, which spread the
fingers, left out), contact = the summed taxels.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeGuard

import numpy as np
import pandas as pd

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
    PADS_NAME,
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

__all__ = ["SOURCE", "Pad", "convert_trial", "detect", "phase_signals", "read_pads"]

SOURCE = "robotiq"
CSV_NAME = HANDS[SOURCE].csv
TAXEL_ARRAY = HANDS[SOURCE].taxel_type
DEFAULT_TOPICS = {"taxels": HANDS[SOURCE].taxel_topic, "joints": "/joint_states"}
TIME_COLUMNS = ("t_ns", "t_s")
SPREAD_WORDS = ("palm", "scissor")  # joints that spread the fingers rather than close them


@dataclass(frozen=True)
class Pad:
    """One tactile pad of pads.json: a rows x cols grid of which ``cells`` exist."""

    name: str
    rows: int
    cols: int
    cells: tuple[tuple[int, int], ...]
    fingertip: bool = False

    @property
    def flat(self) -> np.ndarray:
        """Row-major indices of the cells that exist."""
        return np.array([r * self.cols + c for r, c in self.cells], np.int64)

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "rows": self.rows, "cols": self.cols, "cells": [list(c) for c in self.cells],
                "fingertip": self.fingertip}


def _positive_int(value: Any) -> TypeGuard[int]:
    return isinstance(value, int) and not isinstance(value, bool) and value > 0


def _pad(rel: str, index: int, entry: Any) -> Pad:
    """Validates one pads.json entry."""
    if not isinstance(entry, dict) or not isinstance(entry.get("name"), str) or not entry["name"]:
        raise TrialError(f"{rel}: pad {index} needs a name")
    name, rows, cols = entry["name"], entry.get("rows"), entry.get("cols")
    if not (_positive_int(rows) and _positive_int(cols)):
        raise TrialError(f"{rel}: pad {name}: rows and cols must be positive integers, not {rows!r} and {cols!r}")
    if not isinstance(entry.get("fingertip", False), bool):
        raise TrialError(f"{rel}: pad {name}: fingertip must be true or false")
    if not isinstance(entry.get("cells", []), list):
        raise TrialError(f"{rel}: pad {name}: cells must be a list of [row, col]")
    cells: list[tuple[int, int]] = []
    for cell in entry.get("cells") or []:
        if not (isinstance(cell, list) and len(cell) == 2 and all(isinstance(v, int) and not isinstance(v, bool)
                                                                   for v in cell)):
            raise TrialError(f"{rel}: pad {name}: cell {cell!r} is not [row, col]")
        if not (0 <= cell[0] < rows and 0 <= cell[1] < cols):
            raise TrialError(f"{rel}: pad {name}: cell {cell} is outside its {rows}x{cols} grid")
        if tuple(cell) in cells:
            raise TrialError(f"{rel}: pad {name}: cell {cell} is listed twice")
        cells.append((cell[0], cell[1]))
    if not cells:
        raise TrialError(f"{rel}: pad {name} lists no cells")
    return Pad(name, rows, cols, tuple(cells), entry.get("fingertip", False))


def read_pads(trial: Trial) -> list[Pad]:
    """Reads and validates a trial's pads.json (any number of cells per pad is accepted; the
    paper's pads have 8 to 12).

    Raises:
        TrialError: Not JSON, no pads, a pad without name or grid, a cell outside its grid or
            listed twice, a pad name used twice.
    """
    rel = trial.rel(PADS_NAME)
    try:
        data = json.loads((trial.path / PADS_NAME).read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise TrialError(f"{rel}: not valid JSON ({error})") from None
    entries = data.get("pads") if isinstance(data, dict) else None
    if not isinstance(entries, list) or not entries:
        raise TrialError(f'{rel}: must hold {{"pads": [...]}} with at least one pad')
    pads = [_pad(rel, i, entry) for i, entry in enumerate(entries)]
    names = [p.name for p in pads]
    if twice := sorted({n for n in names if names.count(n) > 1}):
        raise TrialError(f"{rel}: pad name {twice[0]} is used twice")
    return pads


def detect(trial_dir: Path) -> bool:
    """Tells whether a folder is a Robotiq trial: pads.json plus robotiq.csv or a bag with a
    TaxelArray topic (:func:`~tactile_data.converters.hands.hand_of`).

    Raises:
        TrialError: The bag cannot be read, or fits neither hand.
    """
    return hand_of(trial_dir) == SOURCE


def _check_cells(rel: str, pads: Sequence[Pad], grids: Sequence[np.ndarray], what: str) -> None:
    """Cells that exist must hold numbers, cells that do not must be NaN.

    Raises:
        TrialError: Naming the pad and the count of ``what`` (messages, rows) it happens in.
    """
    for pad, grid in zip(pads, grids):
        exists = np.zeros(pad.rows * pad.cols, bool)
        exists[pad.flat] = True
        nan = np.isnan(grid)
        for bad, problem in ((nan & exists, "NaN values at its cells"),
                             (~nan & ~exists, "values at cells that pads.json does not list")):
            rows = bad.any(axis=1)
            if rows.any():
                raise TrialError(f"{rel}: {pad.name} has {int(bad.sum())} {problem} in {int(rows.sum())} of "
                                 f"{len(grid)} {what}")


def _bag_grids(rel: str, pads: Sequence[Pad], data: TopicMessages) -> list[np.ndarray]:
    """Each pad's grid over the messages, ``[messages, rows * cols]``, in pads.json order.

    Raises:
        TrialError: Messages whose pads, grids or value counts differ from pads.json (the first
            problem, with the number of messages it is in).
    """
    n = len(data.t_ns)
    index = {p.name: j for j, p in enumerate(pads)}
    grids = [np.full((n, p.rows * p.cols), np.nan, np.float32) for p in pads]
    problems: dict[tuple[str, str], int] = {}  # (text before, after "<k> of <n> messages") -> k
    for g in data.groups:
        names = [p.name for p in g.message.pads]
        if sorted(names) != sorted(index):
            problem = ("", f" hold the pads {', '.join(names) or '(none)'}; pads.json lists {', '.join(index)}")
            problems[problem] = problems.get(problem, 0) + len(g.index)
            continue
        for got in g.message.pads:
            pad = pads[index[got.name]]
            count = got.values.shape[1]
            wrong = (got.rows != pad.rows) | (got.cols != pad.cols) | (count != pad.rows * pad.cols)
            if not wrong.any():
                grids[index[got.name]][g.index] = got.values
                continue
            grid_shapes, seen = np.unique(np.stack([got.rows[wrong], got.cols[wrong]], axis=1), axis=0,
                                          return_counts=True)
            for (rows, cols), k in zip(grid_shapes, seen):
                problem = (f"pad {got.name} is {rows}x{cols} with {count} values in ",
                           f"; pads.json says {pad.rows}x{pad.cols}")
                problems[problem] = problems.get(problem, 0) + int(k)
    if problems:
        (before, after), k = next(iter(problems.items()))
        raise TrialError(f"{rel}: {before}{k} of {n} messages{after}")
    _check_cells(rel, pads, grids, "messages")
    return grids


def read_bag(trial: Trial, pads: Sequence[Pad], options: ConvertOptions | None) -> HandRecording:
    """Reads a Robotiq bag: the taxel arrays and the joint states.

    Raises:
        TrialError: See :func:`tactile_data.converters.bags.read_topics`; or pads that do not
            match pads.json.
    """
    paths = find_bag(trial.path)
    topics = topics_for(trial, DEFAULT_TOPICS, options)
    found, notes = read_topics(trial, paths, {topics["taxels"]: TAXEL_ARRAY, topics["joints"]: JOINT_STATE})
    taxels = found[topics["taxels"]]
    grids = _bag_grids(bag_name(trial, paths), pads, taxels)
    series = [PadSeries(p.name, p.rows, p.cols, g) for p, g in zip(pads, grids)]
    return HandRecording(taxels.t_ns, series, joint_frame(found[topics["joints"]]), notes)


def read_robotiq_csv(trial: Trial, pads: Sequence[Pad]) -> HandRecording:
    """Reads ``robotiq.csv``: ``t_ns`` (or ``t_s``), ``<pad>_<r>_<c>`` per cell, ``pos_<joint>``.

    Raises:
        TrialError: Columns for cells pads.json does not list (or any other column), missing
            cell columns, values that are not numbers, no samples.
    """
    rel = trial.rel(CSV_NAME)
    raw = read_csv(trial.path / CSV_NAME, rel)
    if raw is None or raw.empty:
        raise TrialError(f"{rel}: holds no samples")
    cells = {f"{p.name}_{r}_{c}": (j, r * p.cols + c) for j, p in enumerate(pads) for r, c in p.cells}
    positions = [str(c) for c in raw.columns if str(c).startswith(POSITION_PREFIX)]
    unknown = [str(c) for c in raw.columns if c not in cells and c not in TIME_COLUMNS and c not in positions]
    if unknown:
        raise TrialError(f"{rel}: columns that are no cell of pads.json (nor t_ns or pos_<joint>): {listing(unknown)}")
    missing = [c for c in cells if c not in raw]
    if missing:
        raise TrialError(f"{rel}: missing columns {listing(missing)} (cells that pads.json lists)")
    t, values, notes = time_order(read_times(raw, rel), numeric_columns(raw, [*cells, *positions], rel), CSV_NAME)
    grids = [np.full((len(t), p.rows * p.cols), np.nan, np.float32) for p in pads]
    for k, (j, flat) in enumerate(cells.values()):
        grids[j][:, flat] = values[:, k]
    series = [PadSeries(p.name, p.rows, p.cols, g) for p, g in zip(pads, grids)]
    absent = np.full(len(t), np.nan)
    joints = {c[len(POSITION_PREFIX):]: (values[:, len(cells) + k], absent) for k, c in enumerate(positions)}
    return HandRecording(t, series, joint_rows(t, joints), notes)


def finger_joints(joints: pd.DataFrame) -> list[str]:
    """The joints with positions that close the fingers (not the palm / scissor joints)."""
    named = joints.loc[joints["position"].notna(), "joint"].unique().tolist()
    return [j for j in named if not any(word in j.lower() for word in SPREAD_WORDS)]


def phase_signals(episode: Episode) -> Signals:
    """The signals that segment a Robotiq episode's phases (``tactile-data annotate``)."""
    return episode_signals(episode, finger_joints)


def convert_trial(trial: Trial, writer: EpisodeWriter, *, size: int = DEFAULT_SIZE,
                  options: ConvertOptions | None = None) -> Episode:
    """Converts one Robotiq trial into ``writer``; returns the episode (streams not attached).

    ``size`` is part of every source's signature (the Robotiq hand has no frames).

    Raises:
        TrialError: A bad pads.json, a missing topic or column, cells that do not match pads.json.
    """
    pads = read_pads(trial)
    recording = read_robotiq_csv(trial, pads) if (trial.path / CSV_NAME).is_file() else read_bag(trial, pads, options)
    recording.notes.extend(ignored_bag_note(trial, CSV_NAME))
    writer.add_stream("taxels", taxel_frame(recording.t_ns, recording.pads))
    report = list(recording.notes)
    if len(recording.joints):
        writer.add_stream("joints", recording.joints)
    else:
        report.append("joints: absent")
    signals = recording_signals(writer, recording, finger_joints)
    meta = {**trial.meta, "pads": [p.to_json() for p in pads], "closed_ns": closed_at(signals)}
    episode = Episode(episode_id=trial.episode_id, source=SOURCE, object=trial.object, label=trial.label, meta=meta,
                      report=report)
    set_phases(episode, trial, signals)
    return episode
