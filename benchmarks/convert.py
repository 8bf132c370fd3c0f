"""Conversion speed and memory, as ratios against baselines measured in the same run.

1. One synthetic 7 s, 1280x720, 30 fps exoskeleton trial (two cameras): the full conversion
   (MCAP + Parquet, one process, one OpenCV thread) against a bare OpenCV loop that decodes the
   same videos and preprocesses every frame (crop, grayscale, resize to 256). Target <= 2x.
   Run for an MJPEG source (packets passed through) and an MPEG-4 source (re-encoded as JPEG).
2. A 4-trial session converted with --jobs 1 and --jobs 2. Target >= 1.6x faster.
3. Peak memory (max RSS of a fresh process) converting a 7 s and a 60 s trial: it must not grow
   with video length.

    python benchmarks/convert.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from tactile_data.convert import convert
from tactile_data.frames import crop_square
from tactile_data.opencv import cv2
from tactile_data.synth.exo import synth_exo_session


def bare_loop(videos: list[Path]) -> float:
    """Seconds to decode every frame and preprocess it, the way a script would with OpenCV."""
    started = time.perf_counter()
    for video in videos:
        cap = cv2.VideoCapture(str(video))
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            gray = cv2.cvtColor(crop_square(frame), cv2.COLOR_BGR2GRAY)
            cv2.resize(gray, (256, 256), interpolation=cv2.INTER_AREA)
        cap.release()
    return time.perf_counter() - started


def timed_convert(src: Path, out: Path, jobs: int = 1) -> float:
    started = time.perf_counter()
    summary = convert(src, out, jobs=jobs, overwrite=True)
    elapsed = time.perf_counter() - started
    if summary.failed:
        raise SystemExit(f"conversion failed: {summary.failed[0].error}")
    return elapsed


def best_of(repeats: int, fn, *args) -> float:  # noqa: ANN001 - a tiny helper
    return min(fn(*args) for _ in range(repeats))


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
    args = parser.parse_args()
    width, height = (640, 360) if args.quick else (1280, 720)
    repeats = 1 if args.quick else 3
    cv2.setNumThreads(1)
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        print(f"1. one 7 s {width}x{height} 30 fps trial, two cameras, one core")
        for codec in ("mjpg", "mp4v"):
            raw = tmp / f"raw-{codec}"
            synth_exo_session(raw, episodes=1, seed=1, width=width, height=height, codec=codec)
            trial = raw / "trial_000"
            videos = sorted(p for p in trial.iterdir() if p.name.startswith("tactip_") and p.suffix in (".avi", ".mp4"))
            baseline = best_of(repeats, bare_loop, videos)
            full = best_of(repeats, timed_convert, trial, tmp / f"out-{codec}")
            print(f"   {codec:>5}: bare decode+preprocess {baseline:6.2f} s | full conversion {full:6.2f} s | "
                  f"ratio {full / baseline:4.2f}x (target <= 2x)")

        print("2. a 4-trial session, --jobs 1 vs --jobs 2")
        session = tmp / "session"
        synth_exo_session(session, episodes=4, seed=2, width=width, height=height)
        one = best_of(repeats, timed_convert, session, tmp / "out-j1", 1)
        two = best_of(repeats, timed_convert, session, tmp / "out-j2", 2)
        print(f"   --jobs 1 {one:6.2f} s | --jobs 2 {two:6.2f} s | speed-up {one / two:4.2f}x (target >= 1.6x)")

        print("3. peak memory (max RSS of a fresh process), 7 s vs 60 s trial")
        for seconds in (7.0, 60.0):
            raw = tmp / f"raw-{seconds:.0f}s"
            synth_exo_session(raw, episodes=1, seed=3, width=width, height=height, duration_s=seconds)
            rss = peak_rss(raw / "trial_000", tmp / f"out-{seconds:.0f}s")
            size = sum(p.stat().st_size for p in (raw / "trial_000").iterdir()) / 2**20
            print(f"   {seconds:4.0f} s trial ({size:6.1f} MiB of input): peak {rss:6.1f} MiB")


if __name__ == "__main__":
    main()
