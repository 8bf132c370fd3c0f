"""Conversion speed and memory, as ratios against baselines measured in the same run.

1. One synthetic 7 s, 1280x720, 30 fps exoskeleton trial (two cameras): the full conversion
   (MCAP + Parquet) against a bare OpenCV loop that decodes the same videos and preprocesses
   every frame (crop, grayscale, resize to 256). Target <= 1.5x. Run for an MJPEG source
   (packets passed through) and an MPEG-4 source (re-encoded as JPEG).
2. A 4-trial session converted with --jobs 1 and --jobs 2. Target >= 1.8x faster, judged against
   the machine's own scaling, printed beside it: two pure-Python CPU loops in two processes
   against the same two loops in one.
3. Peak memory (VmHWM of a fresh process) converting a 7 s and a 60 s trial, MJPEG and MPEG-4:
   it must not grow with video length.

What runs where (section 1). The bare loop: one Python thread calling OpenCV, FFmpeg decoding
with its default threads (one per core). The conversion: one process, OpenCV with one thread
(``cv2.setNumThreads(1)``) and FFmpeg with one. MJPEG: everything in the converting thread (the
packets are decoded at reduced scale for the ML-ready frame). MPEG-4: an encoder thread per
video decodes, JPEG-encodes and preprocesses its frames while the converting thread writes
them, so the conversion uses both cores (two cameras: three threads). Wall time is the ratio
that counts; CPU seconds (every thread of the process) are printed beside it, and their ratio
is about what the conversion would take on one core.

Each measurement and its baseline are repeated in turn (``--repeats``) and the best of each is
kept, so that a slow moment of a busy machine does not fall on one of them only. The first
--jobs 2 run of a process also starts the forkserver (once per process); that is printed apart.

    python benchmarks/convert.py [--quick] [--repeats N]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from tactile_data.convert import convert
from tactile_data.frames import crop_square
from tactile_data.opencv import cv2
from tactile_data.synth.exo import synth_exo_session

Timing = tuple[float, float]  # wall seconds, CPU seconds of this process (all its threads)


def bare_loop(videos: list[Path]) -> Timing:
    """Decodes every frame and preprocesses it, the way a script would with OpenCV."""
    started, cpu = time.perf_counter(), time.process_time()
    for video in videos:
        cap = cv2.VideoCapture(str(video))
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            gray = cv2.cvtColor(crop_square(frame), cv2.COLOR_BGR2GRAY)
            cv2.resize(gray, (256, 256), interpolation=cv2.INTER_AREA)
        cap.release()
    return time.perf_counter() - started, time.process_time() - cpu


def timed_convert(src: Path, out: Path, jobs: int = 1) -> Timing:
    started, cpu = time.perf_counter(), time.process_time()
    summary = convert(src, out, jobs=jobs, overwrite=True)
    elapsed = time.perf_counter() - started, time.process_time() - cpu
    if summary.failed:
        raise SystemExit(f"conversion failed: {summary.failed[0].error}")
    return elapsed


# Waits for a line on stdin, spins, prints a line: the parent times the spinning alone.
SPIN = """
import sys
loops, n = int(sys.argv[1]), int(sys.argv[2])
print("ready", flush=True)
sys.stdin.readline()
x = 0
for _ in range(loops):
    for i in range(n):
        x += i & 7
print(x, flush=True)
"""
SPIN_N = 6_000_000  # about 0.5 s of pure Python: a trial's worth


def spin(loops_per_process: list[int], n: int) -> Timing:
    """Seconds for processes running pure-Python loops (their start not counted); CPU is 0."""
    processes = [subprocess.Popen([sys.executable, "-c", SPIN, str(loops), str(n)], stdin=subprocess.PIPE,
                                  stdout=subprocess.PIPE, text=True) for loops in loops_per_process]
    try:
        for process in processes:
            assert process.stdout is not None and process.stdout.readline().strip() == "ready"
        started = time.perf_counter()
        for process in processes:
            assert process.stdin is not None
            process.stdin.write("go\n")
            process.stdin.flush()
        for process in processes:
            assert process.stdout is not None
            process.stdout.readline()
        return time.perf_counter() - started, 0.0
    finally:
        for process in processes:
            process.communicate()


def interleaved(repeats: int, runs: dict[str, Callable[[], Timing]]) -> dict[str, Timing]:
    """Runs each in turn, ``repeats`` times; the best wall time (and best CPU time) of each."""
    times: dict[str, list[Timing]] = {name: [] for name in runs}
    for _ in range(repeats):
        for name, run in runs.items():
            times[name].append(run())
    return {name: (min(t[0] for t in ts), min(t[1] for t in ts)) for name, ts in times.items()}


# VmHWM, not ru_maxrss: Linux carries ru_maxrss over from the forking parent across exec.
PEAK_SCRIPT = """
import json, sys
from pathlib import Path
from tactile_data.convert import convert
summary = convert(Path(sys.argv[1]), Path(sys.argv[2]), overwrite=True)
assert not summary.failed, summary.failed[0].error
kib = next(int(line.split()[1]) for line in open("/proc/self/status") if line.startswith("VmHWM:"))
print(json.dumps({"max_rss_mib": kib / 1024}))
"""


def peak_rss(src: Path, out: Path) -> float:
    result = subprocess.run([sys.executable, "-c", PEAK_SCRIPT, str(src), str(out)], capture_output=True, text=True,
                            check=True)
    return json.loads(result.stdout.strip().splitlines()[-1])["max_rss_mib"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smaller videos and one repeat (a smoke run)")
    parser.add_argument("--repeats", type=int, help="runs of each measurement, interleaved (default 5; 1 with --quick)")
    args = parser.parse_args()
    width, height = (640, 360) if args.quick else (1280, 720)
    repeats = args.repeats or (1 if args.quick else 5)
    cv2.setNumThreads(1)
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        print(f"1. one 7 s {width}x{height} 30 fps trial, two cameras, one process (best of {repeats}, interleaved)")
        for codec in ("mjpg", "mp4v"):
            raw = tmp / f"raw-{codec}"
            synth_exo_session(raw, episodes=1, seed=1, width=width, height=height, codec=codec)
            trial = raw / "trial_000"
            videos = sorted(p for p in trial.iterdir() if p.name.startswith("tactip_") and p.suffix in (".avi", ".mp4"))
            out = tmp / f"out-{codec}"
            timed_convert(trial, out)  # imports and first-use set-up, as any earlier trial of a session would
            best = interleaved(repeats, {"bare": lambda: bare_loop(videos), "full": lambda: timed_convert(trial, out)})
            (bare, bare_cpu), (full, full_cpu) = best["bare"], best["full"]
            print(f"   {codec:>5}: bare decode+preprocess {bare:5.2f} s (cpu {bare_cpu:5.2f}) | full conversion "
                  f"{full:5.2f} s (cpu {full_cpu:5.2f}) | ratio {full / bare:4.2f}x (cpu {full_cpu / bare_cpu:4.2f}x) "
                  "(target <= 1.5x)")

        print(f"2. a 4-trial session, --jobs 1 vs --jobs 2 (best of {repeats}, interleaved)")
        session = tmp / "session"
        synth_exo_session(session, episodes=4, seed=2, width=width, height=height)
        timed_convert(session, tmp / "out-j1", 1)
        first = timed_convert(session, tmp / "out-j2", 2)[0]
        spin_n = SPIN_N // 4 if args.quick else SPIN_N
        best = interleaved(repeats, {
            "spin 1": lambda: spin([2], spin_n),
            "spin 2": lambda: spin([1, 1], spin_n),
            "jobs 1": lambda: timed_convert(session, tmp / "out-j1", 1),
            "jobs 2": lambda: timed_convert(session, tmp / "out-j2", 2),
        })
        one, two = best["jobs 1"][0], best["jobs 2"][0]
        scaling = best["spin 1"][0] / best["spin 2"][0]
        print(f"   --jobs 1 {one:5.2f} s | --jobs 2 {two:5.2f} s | speed-up {one / two:4.2f}x (target >= 1.8x)")
        print(f"   this machine: two pure-Python loops in 2 processes vs 1: {scaling:4.2f}x "
              f"({best['spin 2'][0]:.2f} s vs {best['spin 1'][0]:.2f} s); --jobs 2 reaches "
              f"{one / two / scaling:.0%} of it")
        print(f"   the first --jobs 2 run of this process, which started the forkserver: {first:5.2f} s")

        print("3. peak memory (VmHWM of a fresh process), 7 s vs 60 s trial")
        for codec in ("mjpg", "mp4v"):
            for seconds in (7.0, 60.0):
                raw = tmp / f"raw-{codec}-{seconds:.0f}s"
                synth_exo_session(raw, episodes=1, seed=3, width=width, height=height, duration_s=seconds, codec=codec)
                rss = peak_rss(raw / "trial_000", tmp / f"out-{codec}-{seconds:.0f}s")
                size = sum(p.stat().st_size for p in (raw / "trial_000").iterdir()) / 2**20
                print(f"   {codec:>5} {seconds:4.0f} s trial ({size:6.1f} MiB of input): peak {rss:6.1f} MiB")


if __name__ == "__main__":
    main()
