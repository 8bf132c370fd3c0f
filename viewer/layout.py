"""The default layout sent with each recording, from the streams it has: tactile video large with
the plots beside it (exoskeleton), or the joint plots with the pads and their colour legend below
(hands, tabular sets); the phases as a state time line and the episode's text log at the bottom.
Every series logged has a view; the recording list (the episode browser) is open, the selection
panel closed."""

from __future__ import annotations

import rerun.blueprint as rrb

from tactile_data.episode import Episode
from tactile_data.streams import is_frame_stream
from tactile_data.viewer.record import TAXEL_SCALE, pad_path

__all__ = ["blueprint"]


def _pads(episode: Episode) -> rrb.Container:
    """The pads as the hand holds them: a column per finger (pads named ``<finger>_<part>``, e.g.
    Robotiq's ``f1_distal`` above ``f1_intermediate``), the palm and single pads beside them."""
    fingers: dict[str, list[rrb.View]] = {}
    for pad in episode.stream("taxels")["pad"].drop_duplicates().astype(str):
        fingers.setdefault(pad.split("_")[0], []).append(rrb.Spatial2DView(origin=f"/taxels/{pad_path(pad)}",
                                                                           name=pad))
    legend = rrb.Spatial2DView(origin=f"/{TAXEL_SCALE}", name="pad colours (sensor unit)")
    columns = [rrb.Vertical(*views) if len(views) > 1 else views[0] for views in fingers.values()]
    return rrb.Horizontal(*columns, legend, column_shares=[*([3] * len(columns)), 1])


def _imu() -> list[rrb.View | rrb.Container]:
    """The IMU's plots: acceleration and rate, its other series as tabs, its orientation in 3D."""
    more = rrb.Tabs(rrb.TimeSeriesView(origin="/imu/angle_deg", name="angles (°)"),
                    rrb.TimeSeriesView(origin="/imu/quaternion", name="quaternion"),
                    rrb.TimeSeriesView(origin="/imu/magnetic_counts", name="magnetometer (counts)"),
                    rrb.TimeSeriesView(origin="/imu/temperature_c", name="temperature (°C)"))
    return [rrb.TimeSeriesView(origin="/imu/linear_acceleration_mps2", name="acceleration (m/s²)"),
            rrb.TimeSeriesView(origin="/imu/angular_velocity_radps", name="angular rate (rad/s)"),
            more, rrb.Spatial3DView(origin="/imu/orientation", name="orientation")]


def _panels() -> tuple[rrb.BlueprintPanel, rrb.SelectionPanel, rrb.TimePanel]:
    """The recording list (in the blueprint panel) open, the selection panel closed, the time line
    compact."""
    return (rrb.BlueprintPanel(state="expanded"), rrb.SelectionPanel(state="collapsed"),
            rrb.TimePanel(state="collapsed"))


def blueprint(episode: Episode) -> rrb.Blueprint:
    """The layout for one episode's recording."""
    streams = episode.streams
    cameras = [rrb.Spatial2DView(origin=f"/{name}", name=name) for name in streams if is_frame_stream(name)]
    plots: list[rrb.View | rrb.Container] = _imu() if "imu" in streams else []
    if "displacement" in streams:
        plots.append(rrb.TimeSeriesView(origin="/displacement", name="opening (mm)"))
    if "joints" in streams:
        plots.append(rrb.TimeSeriesView(origin="/joints/position_rad", name="joint positions (rad)"))
        if episode.stream("joints")["effort"].abs().max() > 0:  # Barrett's strain gauges
            plots.append(rrb.TimeSeriesView(origin="/joints/effort", name="joint efforts (strains)"))
    if "taxels" in streams:
        plots.append(rrb.TimeSeriesView(origin="/moments", name="pad moments (m00, m10, m01)"))
    bottom: list[rrb.View] = [rrb.StateTimelineView(origin="/phases", name="phases")] if "phases" in streams else []
    bottom.append(rrb.TextLogView(origin="/episode", name="episode"))
    pads = [_pads(episode)] if "taxels" in streams else []
    if cameras:  # exoskeleton: video large, plots beside it
        main: rrb.Container = rrb.Horizontal(rrb.Vertical(*cameras), rrb.Vertical(*plots), column_shares=[3, 2])
        rows = [main, *pads, rrb.Horizontal(*bottom)]
        return rrb.Blueprint(rrb.Vertical(*rows, row_shares=[5, *([2] if pads else []), 1]), *_panels())
    rows = [*([rrb.Horizontal(*plots)] if plots else []), *pads, rrb.Horizontal(*bottom)]
    return rrb.Blueprint(rrb.Vertical(*rows), *_panels())
