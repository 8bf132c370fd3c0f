"""Normalized differential convolution (Zhao, He, Lu, RA-L 2024, eq. 2-4).

Over each k x k x k window (time x height x width) of each input channel, the differences
Psi_j = I(centre) - I(neighbour j) are normalised by their absolute sum, Theta_j = Psi_j /
(sum_j |Psi_j| + eps), and weighted like a convolution: out = sum_c sum_j w[o, c, j] Theta_cj. Since

    sum_j w_j Psi_j = I(centre) * sum_j w_j - (w * I)(centre)

the numerator is one convolution and a product, and the normaliser is the only other work: a sum of
k^3 absolute differences, accumulated one neighbour offset at a time, with a backward pass that
recomputes their signs rather than keeping k^3 tensors (an unfold-based layer holds 27 times its
input). The layer is invariant to I -> a I + b for a > 0 (exactly, but for eps); padding, when
asked, replicates the border, since zero padding would break that. The two terms of the numerator
cancel where the window is nearly flat: their rounding, about machine epsilon x |I| sum|w|, is divided
by sum|Psi| + eps. A flat window (sum|Psi| = 0) is set to exactly 0; frames of 8-bit levels have
sum|Psi| >= 1/255 elsewhere, where that error is below 1e-4 in float32.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["NDConv3d", "window_abs_sum"]


def _offsets(k: int) -> list[tuple[int, ...]]:
    """Every (t, h, w) offset of a k^3 window."""
    return list(itertools.product(range(k), repeat=3))


def _region(x: torch.Tensor, start: Sequence[int], size: Sequence[int]) -> torch.Tensor:
    """The ``size`` block of ``[B, C, T, H, W]`` from ``start`` (a view)."""
    (t, h, w), (nt, nh, nw) = start, size
    return x[:, :, t:t + nt, h:h + nh, w:w + nw]


class _WindowAbsSum(torch.autograd.Function):
    """sum_j |I(centre) - I(centre + offset_j)| over a k^3 window, valid positions only."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, k: int) -> torch.Tensor:
        size = tuple(n - k + 1 for n in x.shape[2:])
        centre = _region(x, (k // 2,) * 3, size)
        total = torch.zeros_like(centre)
        for offset in _offsets(k):
            total += (centre - _region(x, offset, size)).abs()
        ctx.save_for_backward(x)
        ctx.k = k
        return total

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> tuple[torch.Tensor, None]:
        (x,) = ctx.saved_tensors
        k = ctx.k
        size = tuple(n - k + 1 for n in x.shape[2:])
        centre_at = (k // 2,) * 3
        centre = _region(x, centre_at, size)
        out = torch.zeros_like(x)
        into_centre = torch.zeros_like(centre)
        for offset in _offsets(k):
            signed = grad * torch.sign(centre - _region(x, offset, size))
            into_centre += signed
            _region(out, offset, size).sub_(signed)
        _region(out, centre_at, size).add_(into_centre)
        return out, None


def window_abs_sum(x: torch.Tensor, k: int) -> torch.Tensor:
    """``sum_j |I(centre) - I(neighbour j)|`` over every k^3 window of ``[B, C, T, H, W]`` (no padding):
    ``[B, C, T - k + 1, H - k + 1, W - k + 1]``, differentiable, memory linear in the input."""
    return _WindowAbsSum.apply(x, k)


class NDConv3d(nn.Module):
    """Normalized differential convolution over ``[B, C, T, H, W]``.

    Args:
        in_channels: C.
        out_channels: Output channels.
        kernel_size: k of the k x k x k window.
        padding: Replicate padding on every side (0: valid positions only).
        bias: Add a learnable bias per output channel.
        eps: The normaliser's epsilon (it also makes a flat window give 0, not NaN).

    Attributes:
        weight: ``[out, in, k, k, k]``, shaped like ``Conv3d``'s.
    """

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int = 3, padding: int = 0,
                 bias: bool = False, eps: float = 1e-6) -> None:
        super().__init__()
        if kernel_size < 2:
            raise ValueError(f"kernel_size must be at least 2 (a window of differences), not {kernel_size}")
        self.in_channels, self.out_channels = in_channels, out_channels
        self.kernel_size, self.padding, self.eps = kernel_size, padding, eps
        self.weight = nn.Parameter(torch.empty(out_channels, in_channels, *(kernel_size,) * 3))
        self.bias = nn.Parameter(torch.zeros(out_channels)) if bias else None
        nn.init.kaiming_uniform_(self.weight, a=math.sqrt(5))  # as Conv3d

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        k, c, o = self.kernel_size, self.in_channels, self.out_channels
        if self.padding:
            x = F.pad(x, (self.padding,) * 6, mode="replicate")
        size = tuple(n - k + 1 for n in x.shape[2:])
        centre = _region(x, (k // 2,) * 3, size)
        spread = window_abs_sum(x, k)  # sum_j |Psi_j|, [B, C, ...]
        grouped = self.weight.transpose(0, 1).reshape(c * o, 1, k, k, k)
        weighted = F.conv3d(x, grouped, groups=c).unflatten(1, (c, o))  # (w_oc * I_c), [B, C, O, ...]
        sums = self.weight.sum(dim=(2, 3, 4)).T.reshape(1, c, o, 1, 1, 1)  # sum_j w_ocj
        theta_sums = (centre.unsqueeze(2) * sums - weighted) / (spread + self.eps).unsqueeze(2)
        # a flat window (every Psi 0) is exactly 0, not the rounding of the two terms over eps
        out = theta_sums.masked_fill((spread == 0).unsqueeze(2), 0.0).sum(dim=1)
        return out if self.bias is None else out + self.bias.view(1, o, 1, 1, 1)

    def extra_repr(self) -> str:
        return (f"{self.in_channels}, {self.out_channels}, kernel_size={self.kernel_size}, padding={self.padding}, "
                f"bias={self.bias is not None}, eps={self.eps}")
