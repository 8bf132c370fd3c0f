"""Triplet loading speed through a DataLoader (batch 32, 2 workers), as ratios against loaders
measured in the same run over the same frames:

(a) a video-backed loader as LeRobot builds one: the 256x256 frames of each episode's camera 0
    encoded as an H.264 (or AV1) mp4 with LeRobot's settings (a keyframe every 2 frames, crf 30),
    each item decoding its nine frames with PyAV, a seek to the keyframe before each phase's
    first frame (LeRobot's ``decode_video_frames_pyav``, at its best).
    Target: ``TripletDataset`` at least 3x faster.
(b) the physical limit here: the same nine frames sliced from one uncompressed memory-mapped
    array, converted to float32 (target: at least 0.8x), and as uint8 (target: within 0.5x).

Also the warm MomentFeatureDataset over the 1,276 real BioTac SP grasps (``../shared/real/bts3``,
skipped when absent; target: under a second).

    pip install -e '.[bench]'   # PyAV
    python benchmarks/loader.py [--episodes N] [--passes N] [--codec h264|av1]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from fractions import Fraction
from pathlib import Path

import numpy as np
import torch

from tactile_data.convert import convert
from tactile_data.synth.exo import synth_exo_session
from tactile_data.torch import MomentFeatureDataset, TripletDataset

BATCH, WORKERS = 32, 2
CODECS = {"h264": "libx264", "av1": "libaom-av1"}
LEROBOT_OPTIONS = {"g": "2", "crf": "30"}  # LeRobot's encoding: a keyframe every 2 frames makes seeks cheap


class VideoTriplets(torch.utils.data.Dataset):
    """LeRobot-style: frames decoded from an mp4 per item, at the timestamps the item needs."""

    def __init__(self, videos: list[Path], positions: list[np.ndarray], fps: int) -> None:
        self.videos, self.positions, self.fps = videos, positions, fps

    def __len__(self) -> int:
        return len(self.videos)

    def __getitem__(self, index: int) -> torch.Tensor:
        import av

        frames: dict[int, np.ndarray] = {}
        with av.open(str(self.videos[index])) as container:
            stream = container.streams.video[0]
            stream.thread_count = 1
            for triplet in self.positions[index].reshape(3, 3):  # a seek per phase: its three frames only
                container.seek(int(triplet[0] / self.fps / stream.time_base), stream=stream, backward=True,
                               any_frame=False)
                for frame in container.decode(stream):
                    position = round(float(frame.pts * stream.time_base) * self.fps)
                    if position in triplet:
                        frames[position] = frame.to_ndarray(format="gray")
                    if position >= triplet[-1]:
                        break
        array = np.stack([frames[p] for p in self.positions[index].tolist()]).reshape(3, 3, 256, 256)
        return torch.from_numpy(array).float().div_(255)


class MemmapTriplets(torch.utils.data.Dataset):
    """The limit: the same frames sliced from one uncompressed memory-mapped array."""

    def __init__(self, path: Path, positions: list[np.ndarray], as_float: bool) -> None:
        self.path, self.positions, self.as_float = path, positions, as_float
        self.array: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.positions)

    def __getitem__(self, index: int) -> torch.Tensor:
        if self.array is None:
            self.array = np.load(self.path, mmap_mode="r")
        frames = torch.from_numpy(self.array[self.positions[index]].reshape(3, 3, 256, 256))
        return frames.float().div_(255) if self.as_float else frames


def rate(dataset: torch.utils.data.Dataset, passes: int, samples: int) -> float:
    """Items per second through a DataLoader (batch 32, 2 workers, ``samples`` items drawn at random
    with replacement per pass), the best of ``passes`` after one warm-up pass."""
    sampler = torch.utils.data.RandomSampler(dataset, replacement=True, num_samples=samples,  # type: ignore[arg-type]
                                             generator=torch.Generator().manual_seed(0))
    loader = torch.utils.data.DataLoader(dataset, batch_size=BATCH, num_workers=WORKERS, sampler=sampler,
                                         persistent_workers=True)
    best = 0.0
    for attempt in range(passes + 1):
        started, count = time.perf_counter(), 0
        for batch in loader:
            count += len(batch["triplets"] if isinstance(batch, dict) else batch)
        if attempt:  # the first pass starts the workers and fills the page cache
            best = max(best, count / (time.perf_counter() - started))
    return best


def build(folder: Path, episodes: int) -> Path:
    raw, out = folder / "raw", folder / "out"
    synth_exo_session(raw, episodes=episodes, seed=1, width=480, height=270, duration_s=7.0)
    summary = convert(raw, out, jobs=2)
    assert not summary.failed, summary.failed[0].error
    return out


def encode_videos(dataset: TripletDataset, folder: Path,
                  codec: str) -> tuple[list[Path], list[np.ndarray], Path, list[int]]:
    """Per item: its camera-0 frames as an mp4, the positions of its nine frames, and every item's
    frames in one memory-mapped array (positions into it for the limit)."""
    import av

    videos, positions, offsets, arrays = [], [], [], []
    offset = 0
    for episode_id, _, _, (stream,) in dataset.items:
        frames = np.load(stream.frames, mmap_mode="r")
        path = folder / f"{episode_id}.mp4"
        with av.open(str(path), "w") as container:
            video = container.add_stream(CODECS[codec], rate=30, options=LEROBOT_OPTIONS)
            video.width = video.height = 256
            video.pix_fmt = "yuv420p"
            video.time_base = Fraction(1, 30)
            for frame in frames:
                container.mux(video.encode(av.VideoFrame.from_ndarray(np.asarray(frame), format="gray")))
            container.mux(video.encode())
        k = stream.k
        centres = [(lo + hi) // 2 for lo, hi in stream.bounds]
        positions.append(np.array([[t - k, t, t + k] for t in centres]).reshape(-1))
        offsets.append(offset)
        arrays.append(np.asarray(frames))
        offset += len(frames)
        videos.append(path)
    flat = folder / "all.npy"
    np.save(flat, np.concatenate(arrays))
    return videos, positions, flat, offsets


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=16)
    parser.add_argument("--samples", type=int, default=1024, help="items per pass (drawn with replacement)")
    parser.add_argument("--passes", type=int, default=3)
    parser.add_argument("--codec", choices=sorted(CODECS), default="h264")
    args = parser.parse_args()
    try:
        import av  # noqa: F401
    except ImportError:
        sys.exit("benchmarks/loader.py needs PyAV: pip install -e '.[bench]'")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        os.environ["TACTILE_DATA_CACHE"] = str(folder / "cache")
        print(f"building {args.episodes} synthetic exoskeleton episodes (7 s, 30 fps, two cameras) ...", flush=True)
        out = build(folder, args.episodes)
        ours = TripletDataset(out, progress=False)
        videos, positions, flat, offsets = encode_videos(ours, folder, args.codec)
        limit_positions = [p + o for p, o in zip(positions, offsets)]
        results = {
            "TripletDataset float32": rate(ours, args.passes, args.samples),
            "TripletDataset uint8": rate(TripletDataset(out, dtype="uint8", progress=False), args.passes, args.samples),
            f"video-backed ({args.codec}, PyAV)": rate(VideoTriplets(videos, positions, 30), args.passes, args.samples),
            "memmap limit float32": rate(MemmapTriplets(flat, limit_positions, True), args.passes, args.samples),
            "memmap limit uint8": rate(MemmapTriplets(flat, limit_positions, False), args.passes, args.samples),
        }
    for name, value in results.items():
        print(f"{name:32s} {value:8.0f} triplet samples/s")
    video = results[f"video-backed ({args.codec}, PyAV)"]
    print(f"float32 against the video-backed loader: {results['TripletDataset float32'] / video:5.2f}x (target >= 3)")
    print(f"float32 against the float limit:          "
          f"{results['TripletDataset float32'] / results['memmap limit float32']:5.2f}x (target >= 0.8)")
    print(f"uint8 against the uint8 limit:            "
          f"{results['TripletDataset uint8'] / results['memmap limit uint8']:5.2f}x (target >= 0.5)")
    moments()


def moments() -> None:
    """Warm MomentFeatureDataset over the real BioTac SP set (skipped without it)."""
    from tactile_data.converters.trial import ConvertOptions

    csv = Path(os.environ.get("TACTILE_DATA_REAL", Path(__file__).parents[1] / ".." / "shared" / "real"))
    csv = csv / "bts3" / "biotac-palmdown-grasps.csv"
    if not csv.is_file():
        print(f"MomentFeatureDataset: skipped ({csv} is absent)")
        return
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["TACTILE_DATA_CACHE"] = str(Path(tmp) / "cache")
        options = ConvertOptions(label_column="slipped", unstable_when="1", object_column="object",
                                 pads={"ff": "ff_biotac_", "mf": "mf_biotac_", "th": "th_biotac_"})
        convert(csv, Path(tmp) / "out", source="taxel-csv", formats=("parquet",), options=options)
        started = time.perf_counter()
        MomentFeatureDataset(Path(tmp) / "out", progress=False)
        cold = time.perf_counter() - started
        started = time.perf_counter()
        ds = MomentFeatureDataset(Path(tmp) / "out", progress=False)
        warm = time.perf_counter() - started
    print(f"MomentFeatureDataset, {len(ds)} real BioTac SP grasps: cold {cold:.2f} s, warm {warm:.2f} s "
          "(target: warm < 1 s)")


if __name__ == "__main__":
    main()
