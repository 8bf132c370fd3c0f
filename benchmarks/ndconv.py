"""NDConv3d forward + backward against a Conv3d of the same shape, measured in the same run: the
first layer of NDConvNet, 1 input channel, 3 x 256 x 256 triplets, batch 32 (target <= 3x).

    python benchmarks/ndconv.py [--out-channels N] [--batch N] [--size N] [--repeats N]
"""

from __future__ import annotations

import argparse
import time

import torch

from tactile_data.models import NDConv3d


def step_time(layer: torch.nn.Module, x: torch.Tensor, repeats: int) -> float:
    """The best wall time of forward + backward (after one warm-up step)."""
    best = float("inf")
    for attempt in range(repeats + 1):
        layer.zero_grad()
        started = time.perf_counter()
        layer(x).square().mean().backward()
        if attempt:
            best = min(best, time.perf_counter() - started)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out-channels", type=int, default=16)
    parser.add_argument("--batch", type=int, default=32)
    parser.add_argument("--size", type=int, default=256)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    torch.manual_seed(0)
    x = torch.rand(args.batch, 1, 3, args.size, args.size)
    nd = NDConv3d(1, args.out_channels, 3, padding=1)
    conv = torch.nn.Conv3d(1, args.out_channels, 3, padding=1, padding_mode="replicate", bias=False)
    times = {}
    for _ in range(2):  # interleaved, so that a slow moment of the machine falls on both
        times["ndconv"] = min(times.get("ndconv", float("inf")), step_time(nd, x, args.repeats))
        times["conv"] = min(times.get("conv", float("inf")), step_time(conv, x, args.repeats))
    print(f"input {list(x.shape)}, {args.out_channels} output channels, {torch.get_num_threads()} threads")
    print(f"Conv3d   forward + backward {times['conv']:.3f} s")
    print(f"NDConv3d forward + backward {times['ndconv']:.3f} s: {times['ndconv'] / times['conv']:.2f}x "
          "(target <= 3x)")


if __name__ == "__main__":
    main()
