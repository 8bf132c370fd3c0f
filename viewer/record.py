"""One episode -> one Rerun recording (recording id = episode id), every stream logged in bulk
with ``send_columns``.

Entity paths start with the stream names of CONTRACT §4: ``/tactip_<k>/image``, ``/imu/...``,
``/displacement/...``, ``/joints/position_rad/<joint>`` and ``/joints/effort/<joint>``,
``/taxels/<pad>`` (and its moment features, ``/moments/<pad>``), ``/phases``; ``/episode`` is
the text log and ``/taxel_scale`` the pads' colour legend. Three time lines: ``time`` (the
sample time), ``episode_time`` (from the episode's first sample) and ``frame`` (the index of camera
0's latest frame; only with cameras).
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pandas as pd
import rerun as rr

from tactile_data.episode import Episode
from tactile_data.features import is_fingertip, moment_names, pad_moments
from tactile_data.streams import is_frame_stream

__all__ = ["IMU_SERIES", "TAXEL_SCALE", "application_id", "log_episode", "pad_path", "properties"]

MEDIA_TYPES = {"jpeg": "image/jpeg", "png": "image/png"}
# IMU series: entity (unit in the name) -> the columns it plots
IMU_SERIES = {
    "linear_acceleration_mps2": ("linear_acceleration_x", "linear_acceleration_y", "linear_acceleration_z"),
    "angular_velocity_radps": ("angular_velocity_x", "angular_velocity_y", "angular_velocity_z"),
    "angle_deg": ("angle_x_deg", "angle_y_deg", "angle_z_deg"),
    "magnetic_counts": ("magnetic_x", "magnetic_y", "magnetic_z"),
    "temperature_c": ("temperature_c",),
}
QUATERNION = ("orientation_x", "orientation_y", "orientation_z", "orientation_w")
JOINT_FIELDS = {"position": "position_rad", "effort": "effort"}  # effort: Barrett's strain gauges
PHASE_COLOURS = {"approach": 0x5B8FF9FF, "grasp": 0xF6BD16FF, "lift": 0x5AD8A6FF, "after": 0x00000000}
# The lines of a plot, in order: x red, y green, z blue (the axes' usual colours), then a
# qualitative palette (ColorBrewer Set1) for further lines and for entities plotted together.
LINE_COLOURS = ((228, 26, 28), (77, 175, 74), (55, 126, 184), (152, 78, 163), (255, 127, 0), (166, 86, 40),
                (247, 129, 191), (153, 153, 153), (200, 200, 51))
TAXEL_COLORMAP = rr.components.Colormap.Turbo
TAXEL_SCALE = "taxel_scale"  # the pads' colour legend: a bar of the colour map with its values


def application_id(episode: Episode) -> str:
    """One application per source kind: Rerun keeps one blueprint per application, and each kind
    has its own layout."""
    return f"tactile-data-{episode.source}"


class _Clock:
    """The three time lines for sample times of one episode."""

    def __init__(self, start_ns: int, camera_ns: np.ndarray | None) -> None:
        self.start_ns, self.camera_ns = start_ns, camera_ns

    def at(self, t_ns: Any) -> list[rr.TimeColumn]:
        t = np.asarray(t_ns, np.int64)
        columns = [rr.TimeColumn("time", timestamp=t.astype("datetime64[ns]")),
                   rr.TimeColumn("episode_time", duration=(t - self.start_ns).astype("timedelta64[ns]"))]
        if self.camera_ns is not None and len(self.camera_ns):
            frame = np.maximum(np.searchsorted(self.camera_ns, t, side="right") - 1, 0)
            columns.append(rr.TimeColumn("frame", sequence=frame))
        return columns


def _series(rec: rr.RecordingStream, path: str, clock: _Clock, t_ns: Any, values: np.ndarray,
            names: tuple[str, ...], first_colour: int = 0) -> None:
    """A time series of one or more lines (NaN: a gap), each in its own colour of
    :data:`LINE_COLOURS` from ``first_colour`` on (entities shown in one plot start apart);
    nothing for an empty stream."""
    if not len(values):
        return
    colours = [LINE_COLOURS[(first_colour + i) % len(LINE_COLOURS)] for i in range(len(names))]
    rec.log(path, rr.SeriesLines(names=list(names), colors=colours), static=True)
    rec.send_columns(path, indexes=clock.at(t_ns), columns=rr.Scalars.columns(scalars=values.reshape(len(values), -1)))


def _frames(rec: rr.RecordingStream, name: str, frames: pd.DataFrame, clock: _Clock) -> None:
    images = frames["image"].tolist()
    if not images:
        return
    encoding = images[0].encoding
    path = f"{name}/image"
    if encoding in MEDIA_TYPES:
        rec.send_columns(path, indexes=clock.at(frames["t_ns"]),
                         columns=rr.EncodedImage.columns(blob=[image.data for image in images],
                                                         media_type=[MEDIA_TYPES[encoding]] * len(images)))
    else:  # raw grayscale (the ML-ready frames of a dataset)
        height, width = images[0].shape
        rec.log(path, rr.Image.from_fields(format=rr.components.ImageFormat(
            width=width, height=height, color_model="L", channel_datatype="U8")), static=True)
        rec.send_columns(path, indexes=clock.at(frames["t_ns"]),
                         columns=rr.Image.columns(buffer=[np.frombuffer(image.data, np.uint8) for image in images]))


def _imu(rec: rr.RecordingStream, imu: pd.DataFrame, clock: _Clock) -> None:
    for entity, columns in IMU_SERIES.items():
        present = tuple(c for c in columns if c in imu)
        if present:
            _series(rec, f"imu/{entity}", clock, imu["t_ns"], imu[list(present)].to_numpy(np.float64),
                    tuple(c.removesuffix("_deg").rsplit("_", 1)[-1] if len(present) > 1 else c for c in present))
    if all(c in imu for c in QUATERNION):
        quaternions = imu[list(QUATERNION)].to_numpy(np.float64)
        usable = np.isfinite(quaternions).all(axis=1) & (np.abs(quaternions).sum(axis=1) > 0)
        rec.log("imu/orientation/hand", rr.Boxes3D(half_sizes=[[0.09, 0.05, 0.01]], colors=[[200, 160, 60]]),
                static=True)
        rec.send_columns("imu/orientation", indexes=clock.at(imu["t_ns"][usable]),
                         columns=rr.Transform3D.columns(quaternion=quaternions[usable]))
        _series(rec, "imu/quaternion", clock, imu["t_ns"], quaternions, ("x", "y", "z", "w"))


def _joints(rec: rr.RecordingStream, joints: pd.DataFrame, clock: _Clock) -> None:
    for index, (joint, rows) in enumerate(joints.groupby("joint", sort=False)):
        for field in JOINT_FIELDS:
            values = rows[field].to_numpy(np.float64)
            if np.isfinite(values).any() and np.nanmax(np.abs(values)) > 0:
                _series(rec, f"joints/{JOINT_FIELDS[field]}/{joint}", clock, rows["t_ns"], values, (str(joint),),
                        index)


def _taxel_range(values: pd.Series) -> tuple[float, float]:
    """One colour scale for every pad of an episode (one hand), in the sensor's unit: from 0 (or
    the lowest reading, if negative) to the largest reading; NaN cells ignored."""
    cells = np.concatenate([np.asarray(v, np.float64) for v in values]) if len(values) else np.zeros(0)
    cells = cells[np.isfinite(cells)]
    low = float(min(cells.min(initial=0.0), 0.0))
    return low, float(max(cells.max(initial=0.0), low + 1e-9))


def _taxel_scale(rec: rr.RecordingStream, scale: tuple[float, float]) -> None:
    """The pads' colour legend: a bar of the colour map over ``scale``, its ends and middle labelled."""
    low, high = scale
    width = 64
    bar = np.tile(np.linspace(low, high, width, dtype=np.float32), (4, 1))
    rec.log(f"{TAXEL_SCALE}/bar", rr.DepthImage(bar, meter=1.0, colormap=TAXEL_COLORMAP, depth_range=scale),
            static=True)
    ticks = [0.0, (width - 1) / 2, width - 1.0]
    rec.log(f"{TAXEL_SCALE}/values", rr.Points2D([[x, 5.0] for x in ticks], radii=0.5, colors=[(255, 255, 255)],
                                                 labels=[f"{v:.3g}" for v in np.linspace(low, high, 3)],
                                                 show_labels=True), static=True)


def _taxels(rec: rr.RecordingStream, episode: Episode, clock: _Clock) -> None:
    """Each pad as a heat map of its grid and its moment features (Hyttinen et al.) as series;
    the hand's closing, where the features are taken, as a text log line."""
    taxels = episode.stream("taxels")
    scale = _taxel_range(taxels["values"])
    _taxel_scale(rec, scale)
    for index, (pad, rows) in enumerate(taxels.groupby("pad", sort=False)):
        part = pad_path(str(pad))
        shapes = list(zip(rows["rows"].astype(int), rows["cols"].astype(int)))
        grid_formats = {shape: rr.components.ImageFormat(width=shape[1], height=shape[0], color_model="L",
                                                         channel_datatype="F32") for shape in shapes}
        (height, width), *others = grid_formats
        rec.log(f"taxels/{part}", rr.DepthImage.from_fields(format=grid_formats[height, width],
                                                           colormap=TAXEL_COLORMAP, meter=1.0, depth_range=scale),
                static=True)
        buffers = [np.ascontiguousarray(v, np.float32).view(np.uint8) for v in rows["values"]]  # raw F32 bytes
        per_row = [grid_formats[shape] for shape in shapes] if others else None  # a grid that changes
        rec.send_columns(f"taxels/{part}", indexes=clock.at(rows["t_ns"]),
                         columns=rr.DepthImage.columns(buffer=buffers, format=per_row))
        if not others and all(b.size == 4 * height * width for b in buffers):  # one grid, filled: its moments
            grids = np.stack([b.view(np.float32) for b in buffers]).reshape(-1, height, width)
            fingertip = is_fingertip(str(pad), episode.meta)
            names = tuple(f"{pad}.{m}" for m in moment_names(fingertip))
            _series(rec, f"moments/{part}", clock, rows["t_ns"], pad_moments(grids, 1 if fingertip else 0), names,
                    3 * index)
    closed = episode.meta.get("closed_ns")
    if isinstance(closed, int):
        rec.send_columns("episode", indexes=clock.at([closed]), columns=rr.TextLog.columns(
            text=["hand closed: the moment features are taken here"], level=["INFO"]))


def pad_path(pad: str) -> str:
    """A pad's name as one entity path part (a space or ``/`` in it kept, escaped)."""
    return str(rr.escape_entity_path_part(pad))


def _phases(rec: rr.RecordingStream, episode: Episode, clock: _Clock) -> None:
    spans = sorted(episode.phases.items(), key=lambda item: item[1][0])
    times = [start for _, (start, _) in spans] + [spans[-1][1][1]]
    states = [name for name, _ in spans] + ["after"]
    colours = np.array(list(PHASE_COLOURS.values()), np.uint32)
    rec.log("phases", rr.StateConfiguration(values=list(PHASE_COLOURS), colors=colours,
                                            visible=[name != "after" for name in PHASE_COLOURS]), static=True)
    rec.send_columns("phases", indexes=clock.at(times), columns=rr.StateChange.columns(state=states))
    rec.send_columns("episode", indexes=clock.at(times[:-1]),
                     columns=rr.TextLog.columns(text=[f"{name} phase starts ({episode.phases_method})"
                                                      for name in states[:-1]], level=["INFO"] * len(spans)))


def properties(episode: Episode) -> dict[str, Any]:
    """What the recording shows as episode properties: labels, object, q values, prototype, grasp."""
    values: dict[str, Any] = {"episode_id": episode.episode_id, "source": episode.source,
                              "label": episode.label or "", "object": episode.object or ""}
    meta = episode.meta
    values.update({k: float(v) for k, v in meta.items() if k.startswith("q_") and isinstance(v, int | float)})
    if episode.prototype is not None:
        values["prototype"] = episode.prototype
    if isinstance(meta.get("grasp"), dict):
        values["grasp"] = json.dumps(meta["grasp"], sort_keys=True)
    return values


def log_episode(rec: rr.RecordingStream, episode: Episode) -> None:
    """Logs every stream of ``episode`` into ``rec`` (whose recording id should be the episode id)."""
    bounds = episode.time_range
    cameras = [name for name in episode.streams if is_frame_stream(name)]
    camera_ns = episode.stream(cameras[0])["t_ns"].to_numpy(np.int64) if cameras else None
    starts = [*([bounds[0]] if bounds else []), *(s for s, _ in episode.phases.values())]
    start_ns = min(starts, default=0)
    clock = _Clock(start_ns, camera_ns)
    values = properties(episode)
    rec.send_property("episode", rr.AnyValues(**values))
    summary = ", ".join(f"{k} {v}" for k, v in values.items() if k not in ("episode_id", "source") and v != "")
    rec.send_columns("episode", indexes=clock.at([start_ns]),
                     columns=rr.TextLog.columns(text=[f"{episode.episode_id} ({episode.source}): {summary}"],
                                                level=["INFO"]))
    for name in episode.streams:
        if name == "phases":
            _phases(rec, episode, clock)
        elif is_frame_stream(name):
            _frames(rec, name, episode.stream(name), clock)
        elif name == "imu":
            _imu(rec, episode.stream(name), clock)
        elif name == "joints":
            _joints(rec, episode.stream(name), clock)
        elif name == "taxels":
            _taxels(rec, episode, clock)
        else:  # displacement and any other wide stream of numbers
            frame = episode.stream(name)
            for column in frame.columns.drop("t_ns"):
                if pd.api.types.is_numeric_dtype(frame[column]):
                    unit = "_mm" if name == "displacement" else ""
                    _series(rec, f"{name}/{column}{unit}", clock, frame["t_ns"], frame[column].to_numpy(np.float64),
                            (str(column),))
