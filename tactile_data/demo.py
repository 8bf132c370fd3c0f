"""``make demo``: the main job on the embedded default, end to end, on a small session."""

from __future__ import annotations

import os
import shutil
import sys
import time
from pathlib import Path

from tqdm import tqdm

from tactile_data.convert import convert
from tactile_data.info import describe
from tactile_data.locate import locate
from tactile_data.synth import SYNTHESISERS
from tactile_data.validate import validate

__all__ = ["run_demo"]


def _step(message: str) -> None:
    print(f"==> {message}", flush=True)


def run_demo(out: Path, *, quiet: bool = False, episodes: int = 6) -> int:
    """Synthesises a session of every source, converts, validates and summarises it.

    Returns:
        The exit code: 0, or 1 when a trial failed or validation found problems.
    """
    jobs = max(1, min(2, os.cpu_count() or 1))
    status = 0
    for source, synthesise in SYNTHESISERS.items():
        raw, converted = out / "raw" / source, out / "converted" / source
        for folder in (raw, converted):  # the demo owns these: start afresh
            shutil.rmtree(folder, ignore_errors=True)
        started = time.perf_counter()
        _step(f"synthesising {episodes} {source} trials -> {raw}")
        with tqdm(unit="frame", desc=f"synth {source}", disable=True if quiet else None, file=sys.stderr,
                  leave=False) as bar:
            synthesise(raw, episodes=episodes, seed=0, progress=bar.update)
        _step(f"converting {raw} -> {converted} (--jobs {jobs})")
        with tqdm(total=episodes, unit="trial", desc="convert", disable=True if quiet else None, file=sys.stderr,
                  leave=False) as bar:
            summary = convert(raw, converted, jobs=jobs, overwrite=True, on_result=lambda _: bar.update())
        for failed in summary.failed:
            print(f"error: {failed.error}", file=sys.stderr)
        located = locate(converted)
        problems = validate(located)
        _step(f"validated against schemas/: {len(problems) or 'no'} problem(s)")
        for problem in problems:
            print(f"problem: {problem}")
        print("\n".join(describe(located)[0]))
        status = max(status, int(bool(summary.failed or problems)))
        print(f"{source}: done in {time.perf_counter() - started:.1f} s")
    _step("where everything went")
    print(f"  raw sessions (+ ground_truth.json):  {out / 'raw'}")
    print(f"  MCAP episodes (Foxglove, rosbags):   {out / 'converted' / '<source>' / 'episodes'}")
    print(f"  Parquet dataset (pandas, DuckDB):     {out / 'converted' / '<source>' / 'dataset'}")
    return status
