"""What the Barrett and Robotiq hand synthesisers share.

Planar finger kinematics against an object's section, Hertz-like contact patches on taxel pads,
the lift's stick-slip (:func:`tactile_data.synth.motion.stick_slip` under the weight and the hand's
accelerations), CSV rows, and a hand session's arguments and parameters (the session itself:
:func:`tactile_data.synth.sessions.write_session`).
"""

from __future__ import annotations

import io
import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from tactile_data.synth.motion import DENSE_DT_S, stick_slip
from tactile_data.synth.sessions import Clock, P, check_arguments, write_session
from tactile_data.units import STANDARD_GRAVITY as G


class HandObject(Protocol):
    """What :func:`object_section` reads of an object (read-only: frozen dataclasses qualify)."""

    @property
    def shape(self) -> str: ...
    @property
    def width_mm(self) -> float: ...
    @property
    def height_mm(self) -> float: ...
    @property
    def length_mm(self) -> float: ...


@dataclass
class HandPlan:
    """What every hand trial draws and derives; times in seconds from the start of the recording."""

    name: str  # the trial's folder
    index: int
    operator: str
    start_time_ns: int
    duration_s: float
    scale: float  # timeline compression of a short recording (1 at the nominal length)
    standoff_mm: float  # the object's top below the palm
    offset_mm: tuple[float, float]  # grasp position error (object centre relative to the hand centre)
    mu: float  # effective friction (catalogue value times log-normal noise)
    load_factor: float  # demand on the grasp per unit of weight
    closing_onset_s: float
    closing_speed: float  # motor speed (rad/s) after the ramp
    closing_ramp_s: float
    squeeze_s: float
    palm_force_n: float
    palm_centre_mm: tuple[float, float]
    closing_end_s: float  # the fingers stopped and squeezed
    lift_onset_s: float
    lift_duration_s: float
    lift_height_m: float
    empty_closure: float  # joint 1 once the object dropped out
    noise_seed: tuple[int, ...]


# --------------------------------------------------------------------------------------------
# Finger kinematics against a rounded-box section
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Section:
    """An object's section in a finger's plane: a rounded box, ``v`` pointing away from the palm.

    Attributes:
        centre: ``(u, v)`` of the centre (mm), ``u`` outward from the knuckle, ``v`` down.
        half: Half sizes of the inner box (mm); ``(0, 0)`` for a circle.
        radius: Corner radius (mm); a circle's radius.
    """

    centre: tuple[float, float]
    half: tuple[float, float]
    radius: float

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Signed distance (mm) of ``points[..., 2]`` to the section's outline."""
        q = np.abs(points - np.asarray(self.centre)) - np.asarray(self.half)
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
        inside = np.minimum(np.max(q, axis=-1), 0.0)
        return outside + inside - self.radius

    def normal(self, point: np.ndarray) -> np.ndarray:
        """Outward unit normal of the outline nearest ``point``."""
        rel = point - np.asarray(self.centre)
        q = np.abs(rel) - np.asarray(self.half)
        if (q > 0).any():
            n = np.maximum(q, 0.0) * np.sign(rel)
        else:
            n = np.where(np.arange(2) == int(np.argmax(q)), np.sign(rel), 0.0)
        norm = float(np.linalg.norm(n))
        return n / norm if norm > 0 else np.array([0.0, 1.0])


@dataclass(frozen=True)
class Chain:
    """A planar finger: links from a knuckle at ``(0, 0)``.

    Link k points at the angle ``offsets[k] + q[0] + ... + q[k]`` from ``+u`` toward ``+v``.

    Attributes:
        lengths: Link lengths (mm).
        offsets: Fixed angle offsets (rad).
        half_thickness: Each link's half thickness on its contact side (mm).
        limits: Upper joint limits (rad).
    """

    lengths: tuple[float, ...]
    offsets: tuple[float, ...]
    half_thickness: tuple[float, ...]
    limits: tuple[float, ...]

    def segments(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Start points and directions of the links: each ``[..., links, 2]`` for ``q[..., links]``."""
        angles = np.cumsum(q, axis=-1) + np.asarray(self.offsets)
        direction = np.stack([np.cos(angles), np.sin(angles)], axis=-1)
        steps = direction * np.asarray(self.lengths)[:, None]
        ends = np.cumsum(steps, axis=-2)
        starts = ends - steps
        return starts, direction


@dataclass
class Contact:
    """Where a link met the object: link index, distance along the link (mm), the object's normal."""

    link: int
    s_mm: float
    point: tuple[float, float]
    normal: tuple[float, float]


@dataclass
class Closure:
    """A finger's closing path: joint angles at the knots of the motor's travel, and its contacts.

    ``knots`` is the motor travel (rad of the leading joint) at which each of ``q_knots`` is
    reached; between knots the joints move linearly in the motor travel.
    """

    knots: np.ndarray
    q_knots: np.ndarray
    contacts: list[Contact] = field(default_factory=list)
    contact_travel: list[float] = field(default_factory=list)  # motor travel at each contact

    @property
    def final(self) -> np.ndarray:
        return self.q_knots[-1]

    def at(self, travel: np.ndarray) -> np.ndarray:
        """Joint angles ``[n, links]`` at motor travel ``travel[n]``."""
        return np.stack([np.interp(travel, self.knots, self.q_knots[:, k]) for k in range(self.q_knots.shape[1])],
                        axis=-1)


SAMPLES_PER_LINK = 40
COARSE_STEP = 0.02  # rad of motor travel; the first touch is then refined to ``step``


def _touch(chain: Chain, section: Section, qs: np.ndarray, first_link: int) -> tuple[np.ndarray, np.ndarray]:
    """For each pose ``qs[i]``: whether a link from ``first_link`` on touches, and the last such link."""
    s = np.linspace(0.0, 1.0, SAMPLES_PER_LINK)
    starts, direction = chain.segments(qs)
    lengths = np.asarray(chain.lengths)
    points = starts[:, :, None, :] + direction[:, :, None, :] * (lengths[None, :, None, None] * s[None, None, :, None])
    dist = section.distance(points).min(axis=-1) - np.asarray(chain.half_thickness)[None, :]
    hits = dist[:, first_link:] <= 0.0
    last = first_link + (hits.shape[1] - 1 - np.argmax(hits[:, ::-1], axis=1))
    return hits.any(axis=1), last


def close_finger(chain: Chain, q0: Sequence[float], stages: Sequence[Sequence[float]], section: Section | None,
                 *, step: float = 0.001) -> Closure:
    """Sweeps a finger closed against an object section, stage by stage.

    Stage ``k`` moves the joints along ``stages[k]`` (rates per unit of motor travel). A link
    touching the object freezes itself and every joint before it; the finger then goes on with
    the next stage whose moving joints are all after that link. The finger stops when its last
    link touches, when the moving joints reach their limits, or when no stage is left. The first
    touch of a stage is found on a coarse grid and refined to ``step``.

    Returns:
        The closing path and its contacts.
    """
    q = np.asarray(q0, float).copy()
    n_links = len(chain.lengths)
    limits = np.asarray(chain.limits)
    knots, q_knots = [0.0], [q.copy()]
    contacts: list[Contact] = []
    contact_travel: list[float] = []
    travel = 0.0
    frozen = -1  # links 0..frozen are blocked by contacts
    for stage in stages:
        rates = np.asarray(stage, float)
        moving = np.flatnonzero(rates > 0)
        if not moving.size or moving.min() <= frozen:
            continue
        headroom = np.where(rates > 0, (limits - q) / np.where(rates > 0, rates, 1.0), np.inf)
        span = float(max(0.0, headroom.min()))
        if span <= 0.0:
            continue
        grid = np.append(np.arange(0.0, span, COARSE_STEP), span)
        hit_at, hit_link = span, None
        if section is not None:
            first = int(moving.min())
            touching, last = _touch(chain, section, q[None, :] + grid[:, None] * rates[None, :], first)
            if touching.any():
                i = int(np.argmax(touching))
                lo = grid[max(i - 1, 0)]
                fine = np.append(np.arange(lo, grid[i], step), grid[i])
                touching, last = _touch(chain, section, q[None, :] + fine[:, None] * rates[None, :], first)
                j = int(np.argmax(touching))
                hit_at, hit_link = float(fine[j]), int(last[j])
        travel += hit_at
        q = q + hit_at * rates
        knots.append(travel)
        q_knots.append(q.copy())
        if hit_link is not None:
            assert section is not None  # only a section is hit
            s = np.linspace(0.0, 1.0, SAMPLES_PER_LINK)
            starts, direction = chain.segments(q[None, :])
            pts = starts[0, hit_link] + direction[0, hit_link] * (chain.lengths[hit_link] * s[:, None])
            j = int(np.argmin(section.distance(pts)))
            contacts.append(Contact(hit_link, float(s[j] * chain.lengths[hit_link]), tuple(pts[j]),
                                    tuple(section.normal(pts[j]))))
            contact_travel.append(travel)
            frozen = hit_link
            if hit_link == n_links - 1:
                break
        # else: the moving joints reached their limits; a later stage may move other joints
    return Closure(np.array(knots), np.array(q_knots), contacts, contact_travel)


# --------------------------------------------------------------------------------------------
# Contact patches
# --------------------------------------------------------------------------------------------

FLAT_PROFILE_INTEGRAL = math.pi**2 / 4.0  # ∫∫ sqrt(1 - ρ⁴) over the unit disc
HERTZ_PROFILE_INTEGRAL = 2.0 * math.pi / 3.0  # ∫∫ sqrt(1 - ρ²)
SUB = 3  # sub-samples per cell and axis


def cell_subsamples(cells: np.ndarray, pitch: tuple[float, float]) -> np.ndarray:
    """Sub-sample points (mm, ``[cells, SUB², 2]`` as (along, across)) of cells ``[[r, c], ...]``."""
    offsets = (np.arange(SUB) + 0.5) / SUB
    sub = np.stack(np.meshgrid(offsets, offsets, indexing="ij"), axis=-1).reshape(-1, 2)
    return (np.asarray(cells, float)[:, None, :] + sub[None, :, :]) * np.asarray(pitch)


def patch_cells(points: np.ndarray, centre: np.ndarray, axes: np.ndarray, angle: float | np.ndarray,
                force: np.ndarray, *, flat: bool = False) -> np.ndarray:
    """Mean pressure over each cell of a Hertz-like contact patch (force / mm² units).

    Args:
        points: Cell sub-samples ``[cells, k, 2]`` (mm).
        centre: Patch centres ``[n, 2]`` (mm).
        axes: Semi-axes ``[n, 2]`` (mm) along the two pad axes before rotation.
        angle: Rotation of the patch on the pad (rad), scalar or ``[n]``.
        force: Normal forces ``[n]`` (N).
        flat: A flat face's flatter profile ``sqrt(1 - ρ⁴)`` instead of Hertz's ``sqrt(1 - ρ²)``.

    Returns:
        ``[n, cells]`` pressures in N/mm².
    """
    force = np.asarray(force, float)
    rel = points[None, :, :, :] - centre[:, None, None, :]
    ca, sa = np.cos(angle), np.sin(angle)
    ca = np.asarray(ca, float).reshape(-1, 1, 1)
    sa = np.asarray(sa, float).reshape(-1, 1, 1)
    a = rel[..., 0] * ca + rel[..., 1] * sa
    b = -rel[..., 0] * sa + rel[..., 1] * ca
    ax = np.maximum(axes[:, 0], 1e-6)[:, None, None]
    ay = np.maximum(axes[:, 1], 1e-6)[:, None, None]
    rho2 = (a / ax) ** 2 + (b / ay) ** 2
    if flat:
        profile = np.sqrt(np.clip(1.0 - rho2**2, 0.0, None))
        integral = FLAT_PROFILE_INTEGRAL
    else:
        profile = np.sqrt(np.clip(1.0 - rho2, 0.0, None))
        integral = HERTZ_PROFILE_INTEGRAL
    peak = force / (integral * np.maximum(axes[:, 0] * axes[:, 1], 1e-9))
    return peak[:, None] * profile.mean(axis=-1)


# --------------------------------------------------------------------------------------------
# Object sections and contacts
# --------------------------------------------------------------------------------------------

def finger_frames(spread: float) -> tuple[np.ndarray, np.ndarray]:
    """Outward directions and their in-palm normals of the three fingers at a spread angle."""
    e = np.array([[-math.cos(spread), math.sin(spread)], [-math.cos(spread), -math.sin(spread)], [1.0, 0.0]])
    perp = np.stack([-e[:, 1], e[:, 0]], axis=-1)
    return e, perp


def object_section(obj: HandObject, centre_xz: np.ndarray, axis_xz: np.ndarray, base: np.ndarray,
                   e: np.ndarray, perp: np.ndarray, standoff: float, knuckle_mm: float) -> tuple[Section, float]:
    """The object's section in one finger's plane and its centre's distance from that plane.

    The plane is vertical through the finger's spread axis ``base`` with outward direction ``e``;
    coordinates are relative to the knuckle, ``knuckle_mm`` outward from ``base``.
    """
    rel = centre_xz - base
    w = float(rel @ perp)
    if obj.shape == "sphere":
        radius = math.sqrt(max(obj.width_mm**2 / 4.0 - w**2, (0.25 * obj.width_mm) ** 2))
        u = float(rel @ e) - knuckle_mm
        return Section((u, standoff + obj.width_mm / 2.0), (0.0, 0.0), radius), w
    # Lying cylinder or box with its axis along axis_xz: the plane crosses the axis line here
    cross = float(axis_xz @ perp)
    t = -w / cross if abs(cross) > 0.2 else 0.0
    t = float(np.clip(t, -obj.length_mm / 2, obj.length_mm / 2))
    u = float((rel + t * axis_xz) @ e) - knuckle_mm
    stretch = min(1.0 / max(abs(cross), 1e-3), 1.6)  # the plane cuts the object obliquely
    if obj.shape == "cylinder":
        r = obj.width_mm / 2.0
        return Section((u, standoff + r), (r * (stretch - 1.0), 0.0), r), w
    corner = 4.0
    half_u = obj.width_mm / 2.0 * stretch - corner
    half_v = obj.height_mm / 2.0 - corner
    return Section((u, standoff + obj.height_mm / 2.0), (half_u, half_v), corner), w


def contact_angle(contact: Contact, section: Section) -> float:
    """The contact's angle below the object's equator (rad; negative above it), from the centre."""
    rel = np.asarray(contact.point) - np.asarray(section.centre)
    return math.atan2(float(rel[1]), abs(float(rel[0])) + 1e-9)


def settled_contact_mm(contact: Contact, section: Section, jitter_mm: float, *, pad_mm: float = 40.0,
                       base_mm: float = 4.0, gain_mm: float = 20.0) -> float:
    """Where a contact settles on a link's pad, in mm from the pad's distal edge.

    A link's distal end leads the sweep, so it touches first; the finger then rolls the link onto
    the object, the further the deeper the link has wrapped past the object's equator and the
    larger the object: ``base + gain · (1 + sin φ) / 2 · R / 40 mm`` with ``φ`` the
    :func:`contact_angle`, kept 2 mm inside the pad.
    """
    size = section.radius + float(min(section.half))
    along = base_mm + gain_mm * (1.0 + math.sin(contact_angle(contact, section))) / 2.0 * size / 40.0 + jitter_mm
    return float(np.clip(along, 2.0, pad_mm - 2.0))


# --------------------------------------------------------------------------------------------
# Dynamics: lift and slip
# --------------------------------------------------------------------------------------------


@dataclass
class Dynamics:
    """The lift-and-swing window of one trial, simulated at 1 ms."""

    t: np.ndarray  # s, from the lift onset to the end of the window
    demand_n: np.ndarray
    slip_mm: np.ndarray
    load: np.ndarray  # normal load factor of the contacts, 1 -> 0 as the object slides out
    tangential_n: np.ndarray  # total tangential load carried by the fingers
    drop_s: float | None
    slide_length_mm: float
    peak_demand_n: float

    def at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Slip, load factor and tangential load at times ``t`` (held constant outside the window)."""
        i = np.clip(np.round((np.asarray(t) - self.t[0]) / DENSE_DT_S).astype(np.int64), 0, len(self.t) - 1)
        before = np.asarray(t) < self.t[0]
        return (np.where(before, 0.0, self.slip_mm[i]), np.where(before, 1.0, self.load[i]),
                np.where(before, 0.0, self.tangential_n[i]))


def simulate_lift(lift_onset_s: float, end_s: float, *, mass_kg: float, load_factor: float, capacity_n: float,
                  slide_length_mm: float, accelerations: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
                  load_transfer_s: float, kinetic_ratio: float, damping_per_s: float) -> Dynamics:
    """Stick-slip of the object in the hand from the lift onset to ``end_s``.

    The demand ``λ(t)·m·|g + a(t)|·s`` (``λ`` the load moving from the table to the hand over
    ``load_transfer_s``) is held by static friction ``capacity·√(1 - x/L)``; beyond it the object
    slides (kinetic friction, viscous damping) and drops out once it slid ``L``
    (:func:`~tactile_data.synth.motion.stick_slip`).
    """
    t = np.arange(lift_onset_s, max(end_s, lift_onset_s + 2 * DENSE_DT_S), DENSE_DT_S)
    a_up, a_side = accelerations(t)
    transfer = np.clip((t - lift_onset_s) / load_transfer_s, 0.0, 1.0)
    demand = transfer * mass_kg * np.hypot(G + a_up, a_side) * load_factor
    held = stick_slip(demand, capacity_n, mass_kg=mass_kg, slide_length_mm=slide_length_mm,
                      kinetic_ratio=kinetic_ratio, damping_per_s=damping_per_s)
    drop_s = None if held.drop_index is None else float(t[held.drop_index])
    return Dynamics(t, demand, held.slip_mm, held.load, held.tangential_n, drop_s, slide_length_mm,
                    float(demand.max()))


# --------------------------------------------------------------------------------------------
# CSV rows and the session
# --------------------------------------------------------------------------------------------


def write_csv_rows(f: Any, t_ns: np.ndarray, values: np.ndarray) -> None:
    """Appends rows ``t_ns,v0,v1,...`` (values with 4 decimals) to an open text file."""
    body = io.StringIO()
    np.savetxt(body, values, fmt="%.4f", delimiter=",")
    f.write("".join(f"{t},{line}\n" for t, line in zip(t_ns.tolist(), body.getvalue().splitlines())))


class CsvRows:
    """Streams rows of a CSV file with a header line."""

    def __init__(self, path: Path, columns: Sequence[str]) -> None:
        self.f = path.open("w", encoding="utf-8", newline="")
        self.f.write(",".join(columns) + "\n")

    def close(self) -> None:
        self.f.close()


def lift_truth(clock: Clock, dyn: Dynamics, obj: Any, friction: float) -> dict[str, Any]:
    """The lift's ground truth: the drop, the slip, and the object with its effective friction."""
    return {**clock.drop(dyn.drop_s), "slip_mm": float(dyn.slip_mm[-1]), "slide_length_mm": dyn.slide_length_mm,
            "object_params": {**asdict(obj), "friction_effective": friction}}


def margin_truth(load_factor: float, capacity_n: float, dyn: Dynamics) -> dict[str, Any]:
    """How the grasp's friction capacity compares with the lift's peak demand (stable when >= 0)."""
    return {"load_factor": load_factor, "capacity_n": capacity_n, "peak_demand_n": dyn.peak_demand_n,
            "stable_margin": capacity_n / dyn.peak_demand_n - 1.0}


def outcome(truth: dict[str, Any]) -> str:
    """What happened to the object, from a trial's ground truth."""
    if truth["label"] == "stable":
        return "the object stayed in the hand"
    return "the object slipped out" if truth["dropped"] else "the object slipped"


def write_hand_session(out: Path, *, source: str, storages: Sequence[str], episodes: int, seed: int,
                       duration_s: float, rate_hz: float, storage: str, plans: Callable[[int, int, float], list[P]],
                       trial: Callable[[Path, P], tuple[dict[str, Any], dict[str, Any]]],
                       parameters: dict[str, Any]) -> dict:
    """Checks a hand session's arguments and writes it (:func:`~tactile_data.synth.sessions.write_session`).

    Args:
        out: Session folder.
        source: Source name in the ground truth.
        storages: The storages the hand writes.
        episodes, seed, duration_s, rate_hz, storage: The session's arguments.
        plans: ``plan_session(episodes, seed, duration_s)`` of the hand; plans have a ``name``.
        trial: Writes one trial's samples into its folder; returns its ground truth and ``trial.json``.
        parameters: Ground-truth parameters after the session's arguments.

    Returns:
        The ground truth.

    Raises:
        ValueError: On a bad argument.
    """
    check_arguments(episodes=episodes, storage=storage, storages=storages)
    if duration_s < 2.0 or rate_hz <= 0:
        raise ValueError("duration_s must be >= 2 s and rate_hz > 0")
    return write_session(out, source=source, seed=seed, plans=plans(episodes, seed, duration_s), trial=trial,
                         parameters={"episodes": episodes, "seed": seed, "duration_s": duration_s, "rate_hz": rate_hz,
                                     "storage": storage, **parameters})
