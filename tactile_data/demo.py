"""``make demo``: the main job on the embedded default, end to end, on small sessions: synthesise,
convert, validate, summarise, train each source's bundled model briefly and write its report, and
save the episodes as Rerun recordings."""

from __future__ import annotations

import json
import os
import shutil
import sys
import time
import warnings
from pathlib import Path
from typing import Any

from tqdm import tqdm

from tactile_data.convert import convert
from tactile_data.info import describe
from tactile_data.locate import locate
from tactile_data.synth import SYNTHESISERS
from tactile_data.validate import validate

__all__ = ["run_demo"]


def _step(message: str) -> None:
    print(f"==> {message}", flush=True)


# Each source's model, trained briefly (the networks with Adam at lr 1e-3, eps 1e-8: the paper's
# settings need far more steps than a demo has).
MODELS: dict[str, tuple[str, dict[str, Any]]] = {
    "exo": ("ndconv", {"epochs": 8, "size": 64, "lr": 1e-3, "adam_eps": 1e-8}),
    "robotiq": ("klr", {}),
    "barrett": ("sequence", {"epochs": 20, "split_by": "random"}),
}
HAND_EPISODES = 24  # the hands' sessions are cheap to make: enough grasps for a split with both classes


def _train_and_report(source: str, converted: Path, out: Path, quiet: bool) -> None:
    try:
        from tactile_data.models.runs import Settings, evaluate_models, train_model
    except ImportError as error:
        print(f"skipping the models ({error.name} is missing: pip install 'tactile-data[torch]')")
        return
    kind, settings = MODELS[source]
    model, report = out / "models" / kind, out / "reports" / kind
    shutil.rmtree(model, ignore_errors=True)
    _step(f"training {kind} on {converted} -> {model}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the left-out episodes are listed by `tactile-data info`
        train_model(kind, converted, model, Settings(**settings), progress=not quiet and sys.stderr.isatty())
        evaluate_models(kind, converted, [model], report, progress=not quiet and sys.stderr.isatty())
    metrics = json.loads((report / "metrics.json").read_text())
    clean = (metrics["overall"]["per-prototype"] if kind == "klr"
             else next(iter(metrics["models"].values()))["conditions"]["clean"])
    few = " (too few for a score: the demo shows the pipeline; README's Model evaluations has real runs)" if clean[
        "n"] < 20 else ""
    print(f"{kind}: test accuracy {clean['accuracy']:.1%} on {clean['n']} grasps{few}; report {report / 'report.md'}")


def _save_recording(source: str, converted: Path, out: Path) -> None:
    os.environ.setdefault("RERUN_ANALYTICS", "off")
    from tactile_data.viewer import episodes_at, save

    target = out / "recordings" / f"{source}.rrd"
    target.parent.mkdir(parents=True, exist_ok=True)
    count = save(episodes_at(converted), target)
    _step(f"{count} {source} episodes as Rerun recordings -> {target} (open it with: rerun {target})")


def run_demo(out: Path, *, quiet: bool = False, episodes: int = 6) -> int:
    """Synthesises a session of every source, converts, validates and summarises it, trains and
    evaluates its model, and saves its episodes as Rerun recordings.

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
        count = episodes if source == "exo" else max(episodes, HAND_EPISODES)
        _step(f"synthesising {count} {source} trials -> {raw}")
        with tqdm(unit="frame", desc=f"synth {source}", disable=True if quiet else None, file=sys.stderr,
                  leave=False) as bar:
            synthesise(raw, episodes=count, seed=0, progress=bar.update)
        _step(f"converting {raw} -> {converted} (--jobs {jobs})")
        with tqdm(total=count, unit="trial", desc="convert", disable=True if quiet else None, file=sys.stderr,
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
        if source in MODELS:
            _train_and_report(source, converted, out, quiet)
        _save_recording(source, converted, out)
        print(f"{source}: done in {time.perf_counter() - started:.1f} s")
    _step("where everything went")
    print(f"  raw sessions (+ ground_truth.json):  {out / 'raw'}")
    print(f"  MCAP episodes (Foxglove, rosbags):   {out / 'converted' / '<source>' / 'episodes'}")
    print(f"  Parquet dataset (pandas, DuckDB):     {out / 'converted' / '<source>' / 'dataset'}")
    print(f"  trained models / their reports:       {out / 'models'} / {out / 'reports'}")
    print(f"  Rerun recordings (rerun FILE.rrd):    {out / 'recordings'}")
    return status
