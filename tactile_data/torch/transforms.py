"""Composable, seedable transforms of a triplet item, applied alike to every frame of it.

A transform is called as ``transform(x, generator)``: ``x`` is a float tensor of frames with
values I/255 in [0, 1] (any leading shape, e.g. ``[3 phases, 3 frames, H, W]``), ``generator`` a
``torch.Generator`` that the dataset seeds per item (so that a perturbed test set is the same in
every run and every DataLoader worker). The perturbations are Zhao et al.'s (Table I), written in
0-255 terms there:

- :class:`Contrast`: ``255 * (I / 255) ** alpha`` (alpha = 0.4, 0.6, 0.8 in the paper);
- :class:`GaussianNoise`: noise of standard deviation sigma drawn once per item from
  ``[0, beta * 255]`` (beta = 0.02 ... 0.08), the same sigma for all frames of the item, the
  result clipped to the 0-255 range.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import torch

__all__ = ["Compose", "Contrast", "GaussianNoise", "Normalize", "Transform"]


class Transform(Protocol):
    """What a dataset's ``transform`` is called as."""

    def __call__(self, x: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor: ...


class Compose:
    """Applies transforms in order, passing the one generator on."""

    def __init__(self, transforms: Sequence[Transform]) -> None:
        self.transforms = list(transforms)

    def __call__(self, x: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        for transform in self.transforms:
            x = transform(x, generator)
        return x

    def __repr__(self) -> str:
        return f"Compose({self.transforms!r})"


class Contrast:
    """The contrast change ``255 * (I / 255) ** alpha`` (on values in [0, 1]: ``x ** alpha``)."""

    def __init__(self, alpha: float) -> None:
        if alpha <= 0:
            raise ValueError(f"alpha must be positive, not {alpha}")
        self.alpha = alpha

    def __call__(self, x: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        return x.clamp(0, 1).pow(self.alpha)

    def __repr__(self) -> str:
        return f"Contrast(alpha={self.alpha})"


class GaussianNoise:
    """Gaussian noise, sigma drawn uniformly from ``[0, beta]`` (``beta * 255`` grey levels) per
    item, clipped to [0, 1]."""

    def __init__(self, beta: float) -> None:
        if beta < 0:
            raise ValueError(f"beta must not be negative, not {beta}")
        self.beta = beta

    def __call__(self, x: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        sigma = torch.rand((), generator=generator).item() * self.beta
        noise = torch.randn(x.shape, generator=generator, dtype=x.dtype)
        return (x + sigma * noise).clamp(0, 1)

    def __repr__(self) -> str:
        return f"GaussianNoise(beta={self.beta})"


class Normalize:
    """``(x - mean) / std`` (after the perturbations, which need values in [0, 1])."""

    def __init__(self, mean: float = 0.5, std: float = 0.5) -> None:
        if std <= 0:
            raise ValueError(f"std must be positive, not {std}")
        self.mean, self.std = mean, std

    def __call__(self, x: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        return (x - self.mean) / self.std

    def __repr__(self) -> str:
        return f"Normalize(mean={self.mean}, std={self.std})"
