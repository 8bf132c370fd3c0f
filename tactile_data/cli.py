"""The ``tactile-data`` command line.

Exit codes: 0 success; 1 it ran but found problems (validation failures, failed trials);
2 bad usage or an input that cannot be read at all. Errors are one line on stderr; ``--debug``
shows tracebacks.

The parser is built from names only (the source registry of ``tactile_data.converters``), and each
command imports what it needs inside it, so that ``--help`` starts at once: keep heavy imports out
of this module's top (``tests/test_cli_startup.py`` checks it).
"""

from __future__ import annotations

import argparse
import gc
import math
import os
import signal
import sys
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, NoReturn

from tactile_data import __version__

if TYPE_CHECKING:
    from tqdm import tqdm

__all__ = ["main"]

OK, PROBLEMS, USAGE = 0, 1, 2
TOPIC_STREAMS = ("taxels", "joints")  # the streams that robot-hand bags carry


class CliError(Exception):
    """An error to print as one line, with its exit code."""

    def __init__(self, message: str, code: int = USAGE) -> None:
        super().__init__(message)
        self.code = code


def _error(message: str) -> None:
    print(f"error: {message}", file=sys.stderr)


def _warn(message: str) -> None:
    print(f"warning: {message}", file=sys.stderr)


def _bar(args: argparse.Namespace, total: int | None, unit: str, desc: str) -> tqdm:
    from tqdm import tqdm

    # disable=None: no bar when stderr is not a terminal (logs, CI)
    return tqdm(total=total, unit=unit, desc=desc, disable=True if args.quiet else None, file=sys.stderr,
                leave=False, dynamic_ncols=True)


# --- synth -----------------------------------------------------------------------------------

def cmd_synth(args: argparse.Namespace) -> int:
    from tactile_data.converters import synth_sources, synthesiser

    if args.out.exists() and any(args.out.iterdir()):
        raise CliError(f"{args.out}: exists and is not empty (synth writes a whole session; choose a new folder)")
    specs = synth_sources()
    spec = specs[args.source]
    options: dict[str, object] = {}
    if args.width or args.height:
        if "width" not in spec.options:
            sized = ", ".join(name for name, s in specs.items() if "width" in s.options) or "none"
            raise CliError(f"--width and --height set the tactile video size: only for --source {sized}")
        width = args.width or round(args.height * 16 / 9)
        options.update(width=width, height=args.height or round(width * 9 / 16))
    if args.duration:
        if "duration_s" not in spec.options:
            raise CliError(f"--duration: --source {args.source} takes no duration")
        options["duration_s"] = args.duration
    if args.storage:
        if args.storage not in spec.storages:
            raise CliError(f"--storage {args.storage}: --source {args.source} writes "
                           f"{', '.join(spec.storages) or 'no storage variants'}")
        options["storage"] = args.storage
    total = spec.progress_total(args.episodes, options)
    with _bar(args, total, spec.unit, f"synth {args.source}") as bar:
        truth = synthesiser(args.source)(args.out, episodes=args.episodes, seed=args.seed, progress=bar.update,
                                         **options)
    labels = [t["label"] for t in truth["trials"].values()]
    print(f"wrote {len(labels)} {args.source} trials to {args.out} "
          f"({labels.count('stable')} stable, {labels.count('unstable')} unstable); "
          f"ground truth in {args.out / 'ground_truth.json'}")
    return OK


# --- convert ---------------------------------------------------------------------------------

def cmd_convert(args: argparse.Namespace) -> int:
    from tactile_data.assessment import AssessmentParams
    from tactile_data.convert import InputError, convert
    from tactile_data.converters.trial import ConvertOptions
    from tactile_data.errors import shown_name
    from tactile_data.formats.episode_writer import FORMATS
    from tactile_data.lock import OutputError

    formats = FORMATS if args.format == "both" else (args.format,)
    options = ConvertOptions(
        topics=dict(args.topic), assessment={k: float(v) for k, v in args.assess}, label_column=args.label_column,
        unstable_when=args.unstable_when, object_column=args.object_column, pads=dict(args.pad),
    )
    if unknown := sorted(set(options.topics) - set(TOPIC_STREAMS)):
        raise CliError(f"--topic: unknown stream {unknown[0]!r} (streams read from bags: {', '.join(TOPIC_STREAMS)})")
    try:
        AssessmentParams.from_overrides(options.assessment)
    except ValueError as error:
        raise CliError(f"--assess: {error}") from None
    started = time.perf_counter()
    with _bar(args, None, "trial", "convert") as bar:
        def on_start(total: int) -> None:
            bar.reset(total=total)

        try:
            summary = convert(args.src, args.out, source=args.source, formats=formats, jobs=args.jobs,
                              overwrite=args.overwrite, verify=args.verify, size=args.size, prefix=args.prefix,
                              options=options, on_start=on_start, on_result=lambda _: bar.update())
        except (InputError, OutputError) as error:
            raise CliError(str(error)) from None
    for note in summary.notes:
        _warn(note)
    for result in summary.results:
        for line in result.report:
            if line.needs_attention:
                _warn(f"{result.episode_id}/{line}")
    for result in summary.failed:
        _error(result.error or result.episode_id)
        if args.debug and result.traceback:
            print(result.traceback, file=sys.stderr)
        if result.kept_previous:
            _warn(f"{shown_name(result.episode_id)}: its episode from an earlier conversion is kept "
                  "(fix the inputs and convert again, or remove it)")
    elapsed = time.perf_counter() - started
    print(f"converted {summary.count('converted')}, skipped {summary.count('skipped')} (unchanged), "
          f"failed {len(summary.failed)} of {len(summary.results)} trials in {elapsed:.1f} s -> {args.out}")
    if summary.failed:
        print(f"failed trials: {', '.join(shown_name(r.episode_id) for r in summary.failed)}", file=sys.stderr)
    return PROBLEMS if summary.failed else OK


# --- info, validate, annotate ----------------------------------------------------------------

def _locate(path: Path):  # noqa: ANN202 - Located, imported lazily
    from tactile_data.locate import NotAnEpisodePath, locate

    try:
        return locate(path)
    except NotAnEpisodePath as error:
        raise CliError(str(error)) from None


def cmd_info(args: argparse.Namespace) -> int:
    from tactile_data.errors import EpisodeFileError
    from tactile_data.info import describe

    located = _locate(args.path)
    try:
        lines, problems = describe(located)
    except (EpisodeFileError, OSError) as error:  # the dataset's episodes table cannot be read
        raise CliError(str(error)) from None
    if problems and args.path.is_file():
        raise CliError(problems[0])  # the one file named cannot be read
    print("\n".join(lines))
    for problem in problems:
        _error(problem)
    return PROBLEMS if problems else OK


def cmd_validate(args: argparse.Namespace) -> int:
    from tactile_data.validate import validate

    located = _locate(args.path)
    problems = validate(located)
    for problem in problems:
        print(f"problem: {problem}")
    checked = f"{len(located.mcaps)} MCAP file(s)" + (", 1 dataset" if located.dataset else "")
    print(f"{checked}: {len(problems)} problem(s)" if problems else f"{checked}: valid")
    return PROBLEMS if problems else OK


def cmd_annotate(args: argparse.Namespace) -> int:
    from tactile_data.annotate import AnnotationError, annotate, read_annotations
    from tactile_data.lock import OutputError

    located = _locate(args.path)
    try:
        manual = read_annotations(args.from_file) if args.from_file else None
        result = annotate(located, manual)
    except (AnnotationError, OutputError) as error:
        raise CliError(str(error)) from None
    how = f"manual phases from {args.from_file}" if manual is not None else "automatic phases"
    kept = f"; kept the manual phases of {len(result.kept_manual)}" if result.kept_manual else ""
    left = f"; left {len(result.unreadable)} unchanged (errors below)" if result.unreadable else ""
    print(f"annotated {len(result.done)} episode(s) with {how}{kept}{left}")
    for problem in result.problems:
        _error(problem)
    unused = sorted(set(manual) - set(result.done) - set(result.unreadable)) if manual is not None else []
    if unused:
        _warn(f"{args.from_file}: no episode for {', '.join(unused)}")
    return PROBLEMS if unused or result.problems else OK


# --- view ------------------------------------------------------------------------------------

def cmd_view(args: argparse.Namespace) -> int:
    os.environ.setdefault("RERUN_ANALYTICS", "off")
    from tactile_data.errors import EpisodeFileError
    from tactile_data.viewer import NoEpisode, Selection, episodes_at, save, show

    selection = Selection(args.episodes or (), args.label or (), args.object or (), args.source or ())
    _locate(args.path)  # an unreadable PATH: exit 2 before anything starts
    if args.save is not None and args.connect is not None:
        raise CliError("--save and --connect exclude each other")
    if args.save is not None and args.save.suffix.lower() != ".rrd":
        raise CliError(f"{args.save}: not an .rrd name (--save writes a Rerun recording file, FILE.rrd)")
    if args.save is not None and not args.save.parent.is_dir():
        raise CliError(f"{args.save}: its folder {args.save.parent} does not exist")
    skipped: list[str] = []

    def unreadable(error: EpisodeFileError) -> None:
        skipped.append(str(error))
        _warn(f"{error} (skipped)")

    with _bar(args, None, "episode", "view") as bar:
        def logged(episode_id: str) -> None:
            bar.update()

        episodes = episodes_at(args.path, selection, on_error=unreadable)
        try:
            if args.save is not None:
                count = save(episodes, args.save, on_episode=logged)
            else:
                count = show(episodes, connect=args.connect, on_episode=logged)
        except NoEpisode as error:
            raise CliError(f"{args.path}: {f'no readable episode ({len(skipped)} skipped)' if skipped else error}"
                           ) from None
        except ValueError as error:
            raise CliError(f"{args.path}: {error}") from None
    where = f"saved to {args.save} (open it with: rerun {args.save})" if args.save else "sent to the viewer"
    print(f"{count} episode(s) {where}" + (f"; {len(skipped)} unreadable, skipped" if skipped else ""))
    return PROBLEMS if skipped else OK


# --- record ----------------------------------------------------------------------------------

def cmd_record(args: argparse.Namespace) -> int:
    from tactile_data.recorders import RecordError, TrialRecorder, TrialSetup, parse_port, record_trial

    try:
        setup = TrialSetup(
            session=args.session, trial=args.trial, cameras=args.camera or (),
            imu=parse_port(args.imu, 115200) if args.imu else None, imu_rate_hz=args.imu_rate,
            configure_imu=not args.no_imu_config,
            displacement=parse_port(args.displacement, 9600) if args.displacement else None,
            **({"displacement_line": args.displacement_format} if args.displacement_format else {}),
            object=args.object, label=args.label, operator=args.operator, format=args.format,
        )
        setup.check()
        recorder = TrialRecorder(setup)
        failures = record_trial(recorder, args.duration)
    except (RecordError, ValueError) as error:
        raise CliError(str(error)) from None
    print(recorder.status(average=True))
    for source, failure in failures.items():
        _warn(f"{source}: {failure}")
    print(f"recorded {recorder.folder}" + (f"; {len(failures)} source(s) failed" if failures else "")
          + f" (convert it with: tactile-data convert {recorder.folder} OUT)")
    return PROBLEMS if failures else OK


# --- train / eval ----------------------------------------------------------------------------

def cmd_train(args: argparse.Namespace) -> int:
    from tactile_data.lock import OutputError
    from tactile_data.models.runs import Settings, TrainingFailed, train_model
    from tactile_data.torch.cache import CacheError

    settings = Settings(epochs=args.epochs, preset=args.preset, seed=args.seed, size=args.size, length=args.length,
                        split_by=args.split_by, test_fraction=args.test_fraction, lr=args.lr, adam_eps=args.adam_eps)
    _require_dataset(args.dataset)
    try:
        with _warnings_as_lines():
            info = train_model(args.model, args.dataset, args.out, settings, overwrite=args.overwrite,
                               progress=_bars(args))
    except (ValueError, OutputError) as error:  # a model folder or dataset that cannot be used
        raise CliError(str(error)) from None
    except (TrainingFailed, CacheError) as error:  # it ran, and failed
        raise CliError(str(error), PROBLEMS) from None
    result = info["result"]
    if args.model == "klr":
        print(f"trained klr on {result['train_episodes']} grasps: c={result['c']:.4g}, sigma={result['sigma']:.4g}, "
              f"leave-one-object-out accuracy {result['cv_accuracy']:.1%} -> {args.out}")
    else:
        losses = result["losses"]
        print(f"trained {args.model} ({result['parameters']:,} parameters) on {result['train_episodes']} episodes, "
              f"{len(losses)} epochs, final loss {losses[-1]:.4f} -> {args.out}")
    return OK


def cmd_eval(args: argparse.Namespace) -> int:
    from tactile_data.lock import OutputError
    from tactile_data.models.runs import evaluate_models
    from tactile_data.torch.cache import CacheError

    _require_dataset(args.dataset)
    try:
        with _warnings_as_lines():
            written = evaluate_models(args.model_kind, args.dataset, args.model, args.out, progress=_bars(args))
    except (ValueError, OutputError) as error:
        raise CliError(str(error)) from None
    except CacheError as error:
        raise CliError(str(error), PROBLEMS) from None
    print(f"wrote {', '.join(path.name for path in written)} -> {args.out}")
    return OK


def _bars(args: argparse.Namespace) -> bool:
    return not args.quiet and sys.stderr.isatty()


@contextmanager
def _warnings_as_lines() -> Iterator[None]:
    """Python warnings (episodes a dataset left out) as our one-line ``warning:`` on stderr."""
    with warnings.catch_warnings():
        warnings.simplefilter("default")
        warnings.showwarning = lambda message, *_: _warn(str(message))
        yield


def _require_dataset(path: Path) -> None:
    from tactile_data.formats.parquet_dataset import EPISODES_FILE

    if not ((path / EPISODES_FILE).exists() or (path / "dataset" / EPISODES_FILE).exists()):
        raise CliError(f"{path}: not a converted dataset (no episodes.parquet in it or in its dataset/)")


# --- demo ------------------------------------------------------------------------------------

def cmd_demo(args: argparse.Namespace) -> int:
    from tactile_data.demo import run_demo

    return run_demo(args.out, quiet=args.quiet, episodes=args.episodes)


# --- parser ----------------------------------------------------------------------------------

def _pair(value: str) -> tuple[str, str]:
    name, sep, rest = value.partition("=")
    if not sep or not name or not rest:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, not {value!r}")
    return name, rest


def _number_pair(value: str) -> tuple[str, str]:
    name, number = _pair(value)
    try:
        float(number)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{name}: {number!r} is not a number") from None
    return name, number


def _positive(value: str) -> int:
    number = int(value)
    if number < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, not {number}")
    return number


def _positive_number(value: str) -> float:
    number = float(value)
    if not (math.isfinite(number) and number > 0):
        raise argparse.ArgumentTypeError(f"must be a positive finite number, not {value}")
    return number


def _seconds(value: str) -> float:
    number = float(value)
    if not (math.isfinite(number) and number > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number of seconds, not {value}")
    return number


def build_parser() -> argparse.ArgumentParser:
    from tactile_data.converters import FILE_SOURCES, SOURCES, synth_sources

    synthesised = synth_sources()

    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--quiet", action="store_true", help="no progress bars")
    common.add_argument("--debug", action="store_true", help="show tracebacks of errors")
    parser = argparse.ArgumentParser(
        prog="tactile-data",
        description="Raw tactile grasping recordings -> MCAP/Parquet episodes -> PyTorch training data.",
        epilog="Exit codes: 0 ok, 1 problems found (failed trials, invalid files), 2 bad usage or unreadable input.",
    )
    parser.add_argument("--version", action="version", version=f"tactile-data {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def command(name: str, handler: Callable[[argparse.Namespace], int], help_text: str,
                description: str) -> argparse.ArgumentParser:
        p = sub.add_parser(name, parents=[common], help=help_text, description=description)
        p.set_defaults(handler=handler)
        return p

    p = command("synth", cmd_synth, "write a synthetic raw session",
                "Write a physically plausible synthetic raw session in the raw layout, with its ground truth "
                "(labels, phase boundaries, parameters) in OUT/ground_truth.json.")
    p.add_argument("out", type=Path, metavar="OUT")
    p.add_argument("--source", choices=list(synthesised), default="exo",
                   help="which system to synthesise (default: exo)")
    p.add_argument("--episodes", type=_positive, default=8, help="trials to write (default: 8)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    p.add_argument("--width", type=_positive, help="exo: video width in pixels (default: 1280, as the paper)")
    p.add_argument("--height", type=_positive, help="exo: video height (default: width x 9/16)")
    p.add_argument("--duration", type=float, help="seconds per trial (default: the source's, exo 7 as the paper)")
    storages = {name: spec.storages for name, spec in synthesised.items() if spec.storages}
    p.add_argument("--storage", choices=list(dict.fromkeys(s for kinds in storages.values() for s in kinds)),
                   help="how the trials are stored; " + "; ".join(
                       f"{name}: {', '.join(kinds)} (default {kinds[0]})" for name, kinds in storages.items()))

    p = command("convert", cmd_convert, "raw session/trial -> MCAP and Parquet episodes",
                "Convert a raw session, one trial folder, or one tabular file into episodes: "
                "OUT/episodes/<id>.mcap and the Parquet dataset OUT/dataset/. Re-running skips episodes "
                "whose inputs are unchanged (SHA-256 of every input file) and whose outputs are all there "
                "with their recorded sizes. One run at a time per OUT (a second exits 2). Ctrl-C or SIGTERM "
                "stops promptly and keeps what completed.")
    p.add_argument("src", type=Path, metavar="SRC")
    p.add_argument("out", type=Path, metavar="OUT")
    p.add_argument("--source", default="auto", choices=["auto", *SOURCES, *FILE_SOURCES],
                   help="raw source (default: auto, detected from the files)")
    p.add_argument("--format", default="both", choices=["mcap", "parquet", "both"], help="outputs (default: both)")
    p.add_argument("--jobs", type=_positive, default=1, help="trials converted in parallel processes (default: 1)")
    p.add_argument("--overwrite", action="store_true", help="convert again even where the inputs are unchanged")
    p.add_argument("--verify", action="store_true",
                   help="also re-hash the outputs of unchanged episodes against their manifests; convert again "
                        "what differs (default: sizes only)")
    p.add_argument("--size", type=_positive, default=256,
                   help="side of the ML-ready Parquet frames, at most 1024 (default: 256)")
    p.add_argument("--prefix", default="", metavar="NAME",
                   help="put NAME before every episode id (exo- gives exo-trial_000): sessions whose trials share "
                        "names then go into one OUT (an id that another session's episode holds is refused "
                        "without --overwrite)")
    bags = p.add_argument_group("robot hands (bags)")
    bags.add_argument("--topic", type=_pair, action="append", default=[], metavar="NAME=TOPIC",
                      help="read stream NAME (taxels, joints) from TOPIC instead of the default (repeatable)")
    bags.add_argument("--assess", type=_number_pair, action="append", default=[], metavar="KEY=VALUE",
                      help="grasp assessment q parameter: t_star, s_star, k_t, k_s or threshold (repeatable)")
    table = p.add_argument_group("tabular grasp sets (--source taxel-csv; SRC is one .csv file)")
    table.add_argument("--label-column", metavar="COL", help="column holding the label")
    table.add_argument("--unstable-when", metavar="VALUE", help="label cell text (stripped) that means unstable")
    table.add_argument("--object-column", metavar="COL", help="column naming the object")
    table.add_argument("--pad", type=_pair, action="append", default=[], metavar="NAME=PREFIX",
                       help="a pad and its column prefix: columns PREFIX1..PREFIXn (repeatable)")

    p = command("info", cmd_info, "summarise episodes",
                "Summary of episodes: streams with counts and rates, durations, labels, phases. PATH: a convert "
                "output, an episodes/ folder, one .mcap file, or a dataset/ folder.")
    p.add_argument("path", type=Path, metavar="PATH")

    p = command("validate", cmd_validate, "check episodes against schemas/",
                "Check MCAP episodes and the Parquet dataset against schemas/; print each problem. Exit 0 when "
                "valid, 1 when problems were found.")
    p.add_argument("path", type=Path, metavar="PATH")

    p = command("annotate", cmd_annotate, "recompute or apply phase annotations",
                "Recompute the approach/grasp/lift phases automatically, or apply manual ones from a JSON "
                "({episode_id: {phase: [start_ns, end_ns]}}) or CSV (episode_id,phase,start_ns,end_ns) file.")
    p.add_argument("path", type=Path, metavar="PATH")
    p.add_argument("--from", dest="from_file", type=Path, metavar="FILE", help="manual phases to apply")

    p = command("record", cmd_record, "record a trial live from cameras and serial sensors",
                "Record one exoskeleton trial into SESSION/NAME in the raw layout that convert reads: each "
                "camera as Motion JPEG in Matroska with its frame log, the WitMotion IMU's raw bytes with their "
                "arrival log, the displacement sensor's readings (or, with --format mcap, straight into an MCAP "
                "episode); every source in its own thread on one host clock. trial.json says interrupted until "
                "a clean stop; files are fsynced every 0.5 s, so a kill, a pulled cable or a full disk loses at "
                "most the last second. Without --duration, keys "
                "start (Enter), mark phases (a, g, l) and stop (Enter); the label is asked at the end.")
    p.add_argument("session", type=Path, metavar="SESSION")
    p.add_argument("--trial", required=True, metavar="NAME", help="the trial folder to create in SESSION")
    p.add_argument("--camera", action="append", metavar="SRC",
                   help="a camera index, device path or video file (replayed in real time); repeat for tactip_1")
    p.add_argument("--imu", metavar="PORT[@BAUD]", help="the WitMotion IMU's serial port (default baud 115200)")
    p.add_argument("--imu-rate", type=float, default=100.0, metavar="HZ",
                   help="the IMU output rate set with its vendor commands (default: 100)")
    p.add_argument("--no-imu-config", action="store_true",
                   help="send the IMU no configuration commands (record it as it is set up)")
    p.add_argument("--displacement", metavar="PORT[@BAUD]",
                   help="the displacement sensor's serial port (default baud 9600): one reading per line")
    p.add_argument("--displacement-format", metavar="REGEX",
                   help="a regular expression whose first group is the reading in mm (default: a number, "
                   "optionally followed by mm)")
    p.add_argument("--object", help="the object grasped")
    p.add_argument("--label", choices=["stable", "unstable"], help="the outcome (else asked at the end)")
    p.add_argument("--operator", help="who recorded it")
    p.add_argument("--duration", type=_seconds, metavar="S", help="record unattended for S seconds (no keyboard)")
    p.add_argument("--format", choices=["raw", "mcap"], default="raw",
                   help="the raw layout (default), or straight into an MCAP episode (NAME/NAME.mcap, its whole "
                   "chunks fsynced every 0.25 s); convert reads both")

    p = command("view", cmd_view, "browse episodes in Rerun",
                "Open episodes in the Rerun viewer: one recording per episode (recording id = episode id), "
                "tactile video, IMU and opening plots, taxel pads as heat maps, joints, the phases on a state "
                "time line, the label and object as properties. PATH: a convert output, an episodes/ folder, "
                "one .mcap file, or a dataset/ folder (its ML-ready frames).")
    p.add_argument("path", type=Path, metavar="PATH")
    p.add_argument("--save", type=Path, metavar="FILE.rrd", help="write one .rrd (one recording per episode) "
                   "instead of spawning a viewer; needs no display")
    p.add_argument("--connect", nargs="?", const="", metavar="URL",
                   help="stream to a running viewer (default: rerun's local one)")
    p.add_argument("--episodes", nargs="+", metavar="ID", help="only these episodes")
    p.add_argument("--label", nargs="+", choices=["stable", "unstable"], help="only episodes with these labels")
    p.add_argument("--object", nargs="+", metavar="NAME", help="only episodes of these objects")
    p.add_argument("--source", nargs="+", metavar="SOURCE", help="only episodes of these sources")

    def model_and_dataset(p: argparse.ArgumentParser, dest: str) -> None:
        models = ["ndconv", "klr", "sequence"]
        p.add_argument(dest, choices=models, metavar="{" + ",".join(models) + "}")
        p.add_argument("dataset", type=Path, metavar="DATASET", help="a convert output or its dataset/ folder")

    p = command("train", cmd_train, "train a bundled model on a dataset",
                "Train a bundled model on the training split of a converted dataset: ndconv (Zhao et al.'s "
                "NDConv network on frame triplets), klr (Hyttinen et al.'s kernel logistic regression on moment "
                "features, one per shape prototype, (c, sigma) chosen by leave-one-object-out cross-validation) "
                "or sequence (Guo et al.'s taxel-sequence network). OUT gets model.json, split.json and the "
                "weights; training a network again into OUT with the same settings, on unchanged dataset "
                "content, resumes it. A loss that becomes non-finite stops the training (exit 1).")
    model_and_dataset(p, "model")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="the model folder")
    p.add_argument("--epochs", type=_positive, help="training epochs (default: 30, as the paper)")
    p.add_argument("--preset", help="ndconv: small (default), paper, no-ndconv, conv-conv, small-no-ndconv, "
                   "small-conv-conv")
    p.add_argument("--seed", type=int, default=0, help="seeds the split, the weights and the batches (default: 0)")
    p.add_argument("--size", type=_positive, help="ndconv: frame side in pixels (default: 256)")
    p.add_argument("--length", type=_positive, help="sequence: samples per sequence (default: 64)")
    p.add_argument("--split-by", choices=["object", "random"], default="object",
                   help="hold out whole objects (default) or random episodes for testing")
    p.add_argument("--test-fraction", type=float, default=0.2, help="share held out for testing (default: 0.2)")
    p.add_argument("--lr", type=_positive_number,
                   help="Adam's learning rate (default: ndconv 1e-4 as the paper, sequence 1e-3)")
    p.add_argument("--adam-eps", type=_positive_number,
                   help="Adam's epsilon (default: ndconv 1e-3 as the paper, sequence 1e-8)")
    p.add_argument("--overwrite", action="store_true",
                   help="start afresh, replacing what OUT holds (another model, a failed run, other dataset content)")

    p = command("eval", cmd_eval, "evaluate trained models; write metrics.json, report.md, plots",
                "Evaluate trained models on the test split saved with them and write metrics.json, report.md "
                "and PNG plots into OUT. For ndconv every evaluation includes the contrast (alpha 0.8, 0.6, 0.4) "
                "and noise (beta 0.02 ... 0.08) sweep of Zhao et al.; several --model folders (the model and its "
                "ablations) share one table.")
    model_and_dataset(p, "model_kind")
    p.add_argument("--model", type=Path, nargs="+", required=True, metavar="DIR", help="trained model folder(s)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="where the report goes")

    p = command("demo", cmd_demo, "the whole pipeline on small synthetic sessions (what `make demo` runs)",
                "What `make demo` runs, for every source (exoskeleton, Barrett, Robotiq) in turn: synthesise a "
                "small session into OUT/raw, convert it into OUT/converted, validate and summarise it, train the "
                "source's bundled model briefly (ndconv, sequence, klr) into OUT/models and write its report into "
                "OUT/reports, save the episodes as Rerun recordings into OUT/recordings, and print where everything "
                "went. Its folders in OUT are replaced. About a minute on 2 cores.")
    p.add_argument("out", type=Path, metavar="OUT")
    p.add_argument("--episodes", type=_positive, default=6,
                   help="exoskeleton trials (default: 6; the hands get at least 24)")
    return parser


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C so that the same clean-up runs (exit 143)."""


def _on_sigterm(signum: int, frame: object) -> None:
    signal.signal(signal.SIGTERM, signal.SIG_IGN)  # one clean-up, however many signals follow
    raise Terminated


def main(argv: Sequence[str] | None = None, *, exiting: bool = False) -> int:
    """Runs the CLI; returns the exit code. The caller's SIGTERM handling is restored, but with
    ``exiting`` (the process ends next, as :func:`run`'s does): then an interrupted run leaves
    SIGTERM ignored, so that the process exits as the first signal asked (a later SIGTERM does not
    kill it on its way out), and its final collection need not trace the heap (~1 s under load)."""
    previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        return _run(build_parser().parse_args(argv))
    except KeyboardInterrupt as error:
        terminated = isinstance(error, Terminated)
        _error("terminated" if terminated else "interrupted")
        if exiting:
            gc.freeze()
            previous = signal.SIG_IGN
        return 143 if terminated else 130
    finally:
        signal.signal(signal.SIGTERM, previous)


def run() -> NoReturn:
    """The ``tactile-data`` console script (and ``python -m tactile_data.cli``): runs the CLI and exits."""
    sys.exit(main(exiting=True))


def _run(args: argparse.Namespace) -> int:
    try:
        return int(args.handler(args))
    except CliError as error:
        _error(str(error))
        return error.code
    except BrokenPipeError:  # e.g. `tactile-data info OUT | head`
        sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - keep the interpreter's final flush quiet
        return OK
    except Exception as error:  # noqa: BLE001 - one line unless --debug
        if args.debug:
            raise
        _error(_one_line(error))
        return PROBLEMS


def _one_line(error: Exception) -> str:
    """An unexpected error as one line, always."""
    from tactile_data.atomic import DiskFull
    from tactile_data.errors import described, reason

    return reason(error) if isinstance(error, DiskFull) else described(error)


if __name__ == "__main__":
    run()
