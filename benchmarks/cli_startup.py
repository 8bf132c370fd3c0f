"""Command-line start-up: ``tactile-data --help`` and ``tactile-data convert --help`` against a bare
``python -c "import argparse"``, each a fresh process.

The three are run in turn, ``--rounds`` times (interleaved, so that a slow moment of a noisy
machine falls on all of them alike); the median of each is kept. Target: each help at most 3x
the bare interpreter. Exits 1 when a ratio misses it.

    python benchmarks/cli_startup.py [--rounds N]
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

TARGET = 3.0


def commands() -> dict[str, list[str]]:
    """What is timed, by name; the console script beside this interpreter (else ``-m``)."""
    script = Path(sys.executable).with_name("tactile-data")
    cli = [str(script)] if script.exists() else [sys.executable, "-m", "tactile_data.cli"]
    if shutil.which(cli[0]) is None:
        raise SystemExit(f"{cli[0]}: not found")
    return {"python -c 'import argparse'": [sys.executable, "-c", "import argparse"],
            "tactile-data --help": [*cli, "--help"], "tactile-data convert --help": [*cli, "convert", "--help"]}


def timed(command: list[str]) -> float:
    """Wall seconds of one run of ``command`` (it must succeed)."""
    started = time.perf_counter()
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - started


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=21, help="interleaved rounds (default: 21)")
    args = parser.parse_args()
    runs = commands()
    times: dict[str, list[float]] = {name: [] for name in runs}
    for _ in range(args.rounds):
        for name, command in runs.items():
            times[name].append(timed(command))
    medians = {name: statistics.median(values) for name, values in times.items()}
    base_name, base = next(iter(medians.items()))
    print(f"{args.rounds} interleaved rounds, medians:")
    missed = False
    for name, median in medians.items():
        ratio = median / base
        missed |= name != base_name and ratio >= TARGET
        print(f"  {name:<30} {median * 1000:7.1f} ms  {ratio:5.2f}x" + ("" if name == base_name else
                                                                       f"  (target < {TARGET:g}x)"))
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main())
