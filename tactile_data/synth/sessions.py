"""The session folder every synthesiser writes, and what its sessions share.

A session is ``OUT/trial_XXX/`` (the source's raw files and ``trial.json``), ``OUT/labels.csv``
(``trial,object,label``; the label empty where the trial leaves it to the converter) and
``OUT/ground_truth.json`` (source, seed, the session's parameters, and each trial's truth).
:func:`write_session` writes it for every source; the source writes each trial's raw files.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, TypeVar

import numpy as np
import pandas as pd

__all__ = ["Clock", "TrialPlan", "assign_objects", "check_arguments", "clear_outputs", "write_json", "write_session"]


def assign_objects(rng: np.random.Generator, catalogue_size: int, episodes: int) -> np.ndarray:
    """Returns each trial's object index: about ``episodes / 2`` objects of the catalogue, each
    grasped in several trials (models are split by object), in shuffled order."""
    n_objects = max(1, min(catalogue_size, episodes // 2))
    chosen = rng.choice(catalogue_size, size=n_objects, replace=False)
    assignment = np.resize(chosen, episodes)
    rng.shuffle(assignment)
    return assignment


def check_arguments(*, episodes: int, storage: str | None = None, storages: Sequence[str] = ()) -> None:
    """Checks the arguments every synthesiser takes.

    Raises:
        ValueError: A storage not among ``storages``, or fewer than one episode.
    """
    if storage is not None and storage not in storages:
        raise ValueError(f"storage must be one of {', '.join(storages)}, not {storage!r}")
    if episodes < 1:
        raise ValueError(f"episodes must be at least 1, not {episodes}")


def write_json(path: Path, obj: Any) -> None:
    """Writes ``obj`` as indented JSON with a final newline."""
    path.write_text(json.dumps(obj, indent=2) + "\n", encoding="utf-8")


def clear_outputs(trial_dir: Path, names: Iterable[str]) -> None:
    """Removes a synthesiser's own outputs from an earlier run (a writer never overwrites)."""
    for name in names:
        path = trial_dir / name
        if path.is_dir():
            shutil.rmtree(path)
        elif path.exists():
            path.unlink()


@dataclass(frozen=True)
class Clock:
    """A trial's times for its ground truth: seconds from the start of the recording to ns since the epoch."""

    start_ns: int
    duration_s: float

    def ns(self, t_s: float) -> int:
        return self.start_ns + int(round(t_s * 1e9))

    def recording(self, grasp_s: float, lift_s: float) -> dict[str, Any]:
        """``start_time_ns``, ``end_time_ns`` and the ``phases``: approach until ``grasp_s``, grasp
        until ``lift_s``, lift to the end."""
        start, close, lift, end = self.start_ns, self.ns(grasp_s), self.ns(lift_s), self.ns(self.duration_s)
        return {"start_time_ns": start, "end_time_ns": end,
                "phases": {"approach": [start, close], "grasp": [close, lift], "lift": [lift, end]}}

    def drop(self, drop_s: float | None) -> dict[str, Any]:
        """``drop_ns`` (when the object left the grasp, None if it stayed) and ``dropped``."""
        return {"drop_ns": None if drop_s is None else self.ns(drop_s), "dropped": drop_s is not None}


class TrialPlan(Protocol):
    """What :func:`write_session` reads of a trial's plan: the name of its folder."""

    @property
    def name(self) -> str: ...


P = TypeVar("P", bound=TrialPlan)


def write_session(out: Path, *, source: str, seed: int, parameters: dict[str, Any], plans: Iterable[P],
                  trial: Callable[[Path, P], tuple[dict[str, Any], dict[str, Any]]]) -> dict:
    """Writes every trial, ``labels.csv`` and ``ground_truth.json``.

    Args:
        out: Session folder (made if missing).
        source: Source name in the ground truth.
        seed: The session's seed.
        parameters: The ground truth's ``parameters``: the session's arguments and the generator's
            constants, in the order they are written.
        plans: One plan per trial, in order; a plan's ``name`` is its folder.
        trial: Writes one trial's raw files into its folder (made before); returns the trial's
            ground truth (``object``, ``label``, optionally ``label_in_trial_json``) and its
            ``trial.json``.

    Returns:
        The ground truth. ``labels.csv`` leaves the label empty where ``label_in_trial_json`` is false.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    trials: dict[str, Any] = {}
    for plan in plans:
        trial_dir = out / plan.name
        trial_dir.mkdir(exist_ok=True)
        truth, meta = trial(trial_dir, plan)
        write_json(trial_dir / "trial.json", meta)
        trials[plan.name] = truth
    labels = pd.DataFrame(
        [(name, v["object"], v["label"] if v.get("label_in_trial_json", True) else "") for name, v in trials.items()],
        columns=["trial", "object", "label"],
    )
    labels.to_csv(out / "labels.csv", index=False, lineterminator="\n")
    ground_truth = {"source": source, "seed": seed, "parameters": parameters, "trials": trials}
    write_json(out / "ground_truth.json", ground_truth)
    return ground_truth
