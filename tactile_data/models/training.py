"""Training and evaluating a classifier on a dataset of ``{input_key: x, "label": y}`` items, with the
paper's optimiser settings as defaults, seeded, with checkpoints that resume.

Zhao et al.: Adam (lr 1e-4, betas 0.9 / 0.999, eps 1e-3), batch 32, 30 epochs, categorical
cross-entropy, no learning-rate decay. Checkpoints are plain state dicts (model, optimiser, epoch,
RNG state) written atomically and loaded with ``torch.load(weights_only=True)``. A loss or a weight
that is not finite stops the training (:class:`TrainingFailed`); its epoch is never checkpointed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from tactile_data.atomic import atomic_path
from tactile_data.errors import described
from tactile_data.progress import progress_bar

__all__ = ["TrainConfig", "TrainingFailed", "predict", "train"]

CHECKPOINT = "checkpoint.pt"


class TrainingFailed(RuntimeError):
    """The training diverged: a loss or a weight is not finite.

    Attributes:
        losses: The mean loss of each epoch completed before it.
    """

    def __init__(self, message: str, losses: list[float]) -> None:
        super().__init__(message)
        self.losses = losses


@dataclass(frozen=True)
class TrainConfig:
    """How a model is trained (the defaults are the paper's)."""

    epochs: int = 30
    batch_size: int = 32
    lr: float = 1e-4
    betas: tuple[float, float] = (0.9, 0.999)
    eps: float = 1e-3
    seed: int = 0
    workers: int = 0
    device: str = field(default_factory=lambda: "cuda" if torch.cuda.is_available() else "cpu")


def _loader(dataset: torch.utils.data.Dataset, config: TrainConfig, shuffle: bool, epoch: int) -> Any:
    generator = torch.Generator().manual_seed(config.seed * 1_000_003 + epoch)
    return torch.utils.data.DataLoader(dataset, batch_size=config.batch_size, shuffle=shuffle, generator=generator,
                                       num_workers=config.workers)


def train(model: nn.Module, dataset: torch.utils.data.Dataset, out: str | Path, *, key: str = "triplets",
          config: TrainConfig = TrainConfig(), progress: bool = True) -> list[float]:
    """Trains ``model`` on ``dataset`` and returns the mean loss of each epoch, resuming from
    ``out/checkpoint.pt`` when it is there (the epochs done are not run again).

    The checkpoint is written after every epoch (atomically: a kill leaves the previous one).

    Raises:
        TrainingFailed: A loss or a weight became non-finite (the checkpoint keeps the last good epoch).
        ValueError: The checkpoint cannot be resumed from.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(config.seed)
    model.to(config.device)
    optimiser = torch.optim.Adam(model.parameters(), lr=config.lr, betas=config.betas, eps=config.eps)
    losses: list[float] = []
    start = 0
    if (out / CHECKPOINT).exists():
        try:
            state = torch.load(out / CHECKPOINT, weights_only=True, map_location=config.device)
            model.load_state_dict(state["model"])
            optimiser.load_state_dict(state["optimiser"])
            start, losses = int(state["epoch"]), [float(x) for x in state["losses"]]
        except Exception as error:  # noqa: BLE001 - one line naming the file, whatever is wrong with it
            raise ValueError(f"{out / CHECKPOINT}: cannot resume from it ({described(error)}); "
                             "remove it to start afresh") from None
    for epoch in range(start, config.epochs):
        if hasattr(dataset, "set_epoch"):
            dataset.set_epoch(epoch)
        model.train()
        total, count = 0.0, 0
        batches = progress_bar(_loader(dataset, config, True, epoch), desc=f"epoch {epoch + 1}/{config.epochs}",
                               unit="batch", enabled=progress, leave=False)
        for number, batch in enumerate(batches, 1):
            x, y = batch[key].to(config.device), batch["label"].to(config.device)
            loss = nn.functional.cross_entropy(model(x), y)
            if not torch.isfinite(loss):
                raise TrainingFailed(f"the loss became {loss.item()} in epoch {epoch + 1} (batch {number})", losses)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            total, count = total + loss.item() * len(y), count + len(y)
        if not all(torch.isfinite(p).all() for p in model.parameters()):
            raise TrainingFailed(f"the weights became non-finite in epoch {epoch + 1}", losses)
        losses.append(total / max(count, 1))
        with atomic_path(out / CHECKPOINT) as tmp:  # fsynced, renamed: a kill keeps the previous epoch's
            torch.save({"model": model.state_dict(), "optimiser": optimiser.state_dict(), "epoch": epoch + 1,
                        "losses": losses}, tmp)
    return losses


@torch.no_grad()
def predict(model: nn.Module, dataset: torch.utils.data.Dataset, *, key: str = "triplets",
            config: TrainConfig = TrainConfig(), progress: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """The labels of ``dataset`` and ``model``'s probability of label 1 (stable) for each item, in order."""
    model.to(config.device).eval()
    labels, stable = [], []
    for batch in progress_bar(_loader(dataset, config, False, 0), desc="predict", unit="batch", enabled=progress,
                              leave=False):
        labels.append(batch["label"].numpy())
        stable.append(torch.softmax(model(batch[key].to(config.device)), dim=1)[:, 1].cpu().numpy())
    if not labels:
        return np.zeros(0, np.int64), np.zeros(0)
    return np.concatenate(labels), np.concatenate(stable).astype(np.float64)
