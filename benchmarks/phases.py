"""Phase segmentation error against the synthesiser's ground truth.

Synthesises a session, converts it, and prints the error of the automatic grasp onset (onset
of closing) and lift onset (onset of upward motion) in summary (bias; median, p95 and worst
absolute error, with the worst trial; missed onsets): for the exoskeleton, plus the
same with the IMU removed (lift = closing stopped + settle time) and with the displacement
removed (grasp onset from tactile contact); then for the Barrett and Robotiq hands (joints and
taxels; the Barrett hand's strain gauges too).

    python benchmarks/phases.py [--episodes N] [--seed S]
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

import tactile_data as td
from tactile_data.convert import convert
from tactile_data.synth.barrett import synth_barrett_session
from tactile_data.synth.exo import synth_exo_session
from tactile_data.synth.robotiq import synth_robotiq_session


def errors_ms(raw: Path, out: Path) -> dict[str, pd.Series]:
    """Per phase, each trial's onset error in ms (found - true; NaN where none was found)."""
    summary = convert(raw, out, overwrite=True)
    if summary.failed:
        raise SystemExit(summary.failed[0].error)
    truth = json.loads((raw / "ground_truth.json").read_text())["trials"]
    dataset = td.open_dataset(out)
    found = {episode_id: dataset.episode(episode_id).phases for episode_id in truth}
    return {phase: pd.Series({e: (found[e].get(phase, (np.nan,))[0] - gt["phases"][phase][0]) / 1e6
                              for e, gt in truth.items()}) for phase in ("grasp", "lift")}


def report(name: str, errors: dict[str, pd.Series]) -> None:
    for phase, e in errors.items():
        a = e.abs()
        worst = f"{a.max():6.1f} ms ({a.idxmax()})" if a.notna().any() else "   n/a"
        print(f"{name:<34}{phase + ' onset':<13} bias {e.mean():+7.1f} ms | |error| median {a.median():6.1f}"
              f"  p95 {a.quantile(0.95):6.1f}  max {worst} | missed {int(e.isna().sum())}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=40)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp_name:
        raw = Path(tmp_name) / "raw"
        synth_exo_session(raw, episodes=args.episodes, seed=args.seed, width=256, height=144)
        print(f"{args.episodes} synthetic trials, 7 s, seed {args.seed} (one frame = 33 ms)")
        report("displacement + IMU", errors_ms(raw, Path(tmp_name) / "full"))
        for trial in (p for p in raw.iterdir() if p.is_dir()):
            for name in ("imu.bin", "imu.bin.times.csv"):
                (trial / name).unlink(missing_ok=True)
        report("displacement only (settle time)", errors_ms(raw, Path(tmp_name) / "no-imu"))
        for trial in (p for p in raw.iterdir() if p.is_dir()):
            (trial / "displacement.csv").unlink(missing_ok=True)
        report("tactile frames only", errors_ms(raw, Path(tmp_name) / "frames"))
        for name, synth in (("Barrett hand", synth_barrett_session), ("Robotiq hand", synth_robotiq_session)):
            hand = Path(tmp_name) / name.split()[0].lower()
            synth(hand, episodes=args.episodes, seed=args.seed)
            report(name, errors_ms(hand, Path(tmp_name) / f"{hand.name}-out"))


if __name__ == "__main__":
    main()
