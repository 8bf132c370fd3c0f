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
fingers, left out), contact = the summed taxels. What the hands share (detection, reading,
streams, phases) is :class:`tactile_data.converters.hands.HandSource`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, TypeGuard

import numpy as np
import pandas as pd

from tactile_data.converters import DECLARED
from tactile_data.converters.hands import (
    POSITION_PREFIX,
    HandRecording,
    HandSource,
    PadColumns,
    PadSeries,
    TableLayout,
    listing,
)
from tactile_data.converters.trial import ConvertOptions, Trial, read_json
from tactile_data.episode import Episode, Note
from tactile_data.errors import TrialError
from tactile_data.features import MAX_PAD_CELLS
from tactile_data.ros.bags import TopicMessages

__all__ = ["PADS_NAME", "ROBOTIQ", "Pad", "Robotiq", "finger_joints", "read_pads"]

PADS_NAME = "pads.json"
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
    if rows * cols > MAX_PAD_CELLS:
        raise TrialError(f"{rel}: pad {name} declares a {rows}x{cols} grid ({rows * cols:,} cells), more than the "
                         f"{MAX_PAD_CELLS:,} cells a pad may have")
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
        TrialError: Not a regular file, too large or not JSON, no pads, a pad without name or
            grid, a grid of more than :data:`~tactile_data.features.MAX_PAD_CELLS` cells, a cell
            outside its grid or listed twice, a pad name used twice.
    """
    rel = trial.rel(PADS_NAME)
    data = read_json(trial.path / PADS_NAME, rel)
    entries = data.get("pads") if isinstance(data, dict) else None
    if not isinstance(entries, list) or not entries:
        raise TrialError(f'{rel}: must hold {{"pads": [...]}} with at least one pad')
    pads = [_pad(rel, i, entry) for i, entry in enumerate(entries)]
    names = [p.name for p in pads]
    if twice := sorted({n for n in names if names.count(n) > 1}):
        raise TrialError(f"{rel}: pad name {twice[0]} is used twice")
    return pads


class Robotiq(HandSource[list[Pad]]):
    """The Robotiq 3-finger hand as a trial source; its setup is the trial's pads.json."""

    SOURCE = "robotiq"
    EXPECTS, SYNTH = DECLARED["robotiq"].EXPECTS, DECLARED["robotiq"].SYNTH
    CSV_NAME = "robotiq.csv"
    TAXEL_TYPE = "tactile_msgs/msg/TaxelArray"
    DEFAULT_TOPICS = {"taxels": "/taxels", "joints": "/joint_states"}
    NEEDS = (PADS_NAME,)

    def setup(self, trial: Trial, options: ConvertOptions | None) -> list[Pad]:
        return read_pads(trial)

    def bag_pads(self, rel: str, taxels: TopicMessages, setup: list[Pad]) -> tuple[list[PadSeries], list[Note]]:
        """The pads of pads.json, matched by name.

        Raises:
            TrialError: Pads that do not match pads.json (:func:`_bag_grids`).
        """
        grids = _bag_grids(rel, setup, taxels)
        return [PadSeries(p.name, p.rows, p.cols, g) for p, g in zip(setup, grids)], []

    def table_layout(self, rel: str, columns: Sequence[str], setup: list[Pad]) -> TableLayout:
        """One ``<pad>_<r>_<c>`` column per cell that pads.json lists, and nothing else.

        Raises:
            TrialError: Columns for cells pads.json does not list (or any other column), missing
                cell columns.
        """
        pads = [PadColumns(p.name, p.rows, p.cols, {f"{p.name}_{r}_{c}": r * p.cols + c for r, c in p.cells})
                for p in setup]
        cells = {c for pad in pads for c in pad.cells}
        unknown = [c for c in columns if c not in cells and c not in TIME_COLUMNS and not c.startswith(POSITION_PREFIX)]
        if unknown:
            raise TrialError(f"{rel}: columns that are no cell of pads.json (nor t_ns or pos_<joint>): "
                             f"{listing(unknown)}")
        have = set(columns)
        missing = [c for pad in pads for c in pad.cells if c not in have]
        if missing:
            raise TrialError(f"{rel}: missing columns {listing(missing)} (cells that pads.json lists)")
        return TableLayout(pads, {})

    def flexion(self, joints: pd.DataFrame) -> list[str]:
        return finger_joints(joints)

    def finish(self, trial: Trial, episode: Episode, recording: HandRecording, setup: list[Pad]) -> None:
        """The pad layouts go into ``meta["pads"]``."""
        episode.meta["pads"] = [p.to_json() for p in setup]


ROBOTIQ = Robotiq()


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
            grid_shapes, seen = np.unique(np.stack([got.rows[wrong], got.cols[wrong]], axis=1), axis=0,
                                          return_counts=True)
            for (rows, cols), k in zip(grid_shapes, seen):
                problem = (f"pad {got.name} is {rows}x{cols} with {count} values in ",
                           f"; pads.json says {pad.rows}x{pad.cols}")
                problems[problem] = problems.get(problem, 0) + int(k)
    if problems:
        (before, after), k = next(iter(problems.items()))
        raise TrialError(f"{rel}: {before}{k} of {n} messages{after}")
    grids = [np.full((n, p.rows * p.cols), np.nan, np.float32) for p in pads]  # once the messages fit them
    for g in data.groups:
        for got in g.message.pads:
            grids[index[got.name]][g.index] = got.values
    _check_cells(rel, pads, grids, "messages")
    return grids


def finger_joints(joints: pd.DataFrame) -> list[str]:
    """The joints with positions that close the fingers (not the palm / scissor joints)."""
    named = joints.loc[joints["position"].notna(), "joint"].unique().tolist()
    return [j for j in named if not any(word in j.lower() for word in SPREAD_WORDS)]
