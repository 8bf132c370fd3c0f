"""Synthetic raw sessions of a Robotiq 3-finger adaptive gripper with seven tactile pads.

``tactile-data synth OUT --source robotiq`` writes a raw recording session in the Robotiq layout of
CONTRACT §3 plus its ground truth in ``OUT/ground_truth.json``. The set-up follows Hyttinen, Kragic
and Detry (shape-aware grasp stability with kernel logistic regression): a Robotiq 3-finger
gripper with a tactile pad on each distal phalanx (the fingertips), each medial ("intermediate")
phalanx and the palm grasps objects from above by one of their parts, whose shape prototype
(box, cylinder, sphere, handle) is known, and lifts them. Stability is learnt per prototype from
the pads' image moments and four joint values at the moment the hand has closed.

Per trial: ``pads.json`` (the seven pads: grid, existing cells, fingertip flag) and either
``robotiq.csv`` (``t_ns``, one column per cell ``<pad>_<r>_<c>``, one ``pos_<joint>`` per joint) or
a ROS 2 bag folder ``grasp/`` with MCAP storage holding ``/joint_states``
(``sensor_msgs/msg/JointState``) and ``/taxels`` (``tactile_msgs/msg/TaxelArray``, NaN where a pad
has no cell). Taxel values are pressures in kPa.

Physics of one trial (times are for a 5 s recording; shorter recordings compress the timeline by
``scale = duration_s / 5``, displacements by ``scale²``, so that accelerations do not change):

* **Objects.** A catalogue (:data:`CATALOGUE`) of five objects per prototype, with size, mass and
  friction; objects of a prototype differ in size, mass (about ±30 %) and friction, so a model
  trained on some objects of a prototype predicts unseen ones. Each session uses about
  ``episodes / 3`` objects, spread over the prototypes, so that every object occurs in several
  trials.
* **Hand geometry.** The middle finger's knuckle is 50 mm from the palm centre, fingers 1 and 2
  sit opposite at ±35 mm, turned by the scissor joint ``palm_finger_1_joint`` (= −
  ``palm_finger_2_joint``; positive turns their closing planes toward the palm centre): about 0 in
  basic mode (boxes, cylinders), 0.10–0.19 rad in wide mode (spheres), −0.17 to −0.05 rad for
  handles. Phalanges 57, 38 and 30 mm; open, the proximal phalanx splays 30° outward and the
  fingertips hang vertically about 140 mm apart. Each finger closes in its own vertical plane
  against the object's section there (circle, stadium or rounded rectangle) at a grasp depth drawn
  per trial: the object's top from 0 mm (deep, enveloping grasps) to 80–95 mm (shallow fingertip
  grasps) below the palm, with a grasp position error of σ = 5 mm.
* **Closing (underactuation).** From the onset (0.6–1.0 s) the finger turns about joint 1 as a
  rigid body (1.5–2.2 rad/s); a phalanx that meets the object stops itself and the joints before
  it, and the joints after it go on closing 1.5 times faster (proximal blocked → joint 2 closes;
  medial blocked → joint 3 closes) until the distal phalanx touches. Found by sweeping the joints
  against the section's signed distance, so larger or deeper-held objects stop joint 1 earlier.
  Each finger then squeezes to the force setting ``F`` (log-uniform 1–12 N per finger, a gentle
  setting) in 0.15–0.3 s, shared
  among its contacting phalanges (distal only 1.0; medial + distal 0.55/0.45; all three
  0.4/0.35/0.25); a grasp whose object top is within 4 mm of the palm presses on the palm too.
* **Stability.** Each contact holds ``F_c · (μ·√(1 - n_v²) + n_v)`` of the weight, with ``n_v``
  the vertical component of the object's surface normal at the contact (positive below the
  equator: a finger wrapped under the object supports it; above the equator it squeezes it out of
  the hand), tilted out of the finger's plane for spheres. The grasp holds when the sum is at
  least ``m·(g + a_lift)·s``; for equatorial contacts this is the two-jaw rule ``2μF``. ``μ`` is
  the catalogue friction times log-normal noise (σ 0.08); ``s`` ≈ 1 grows with the grasp error
  (torques; a handle's with a narrow scissor). A 1 ms stick-slip simulation of the lift
  (minimum-jerk, 8–15 cm in 0.8–1.2 s after a hold of 0.3–0.6 s, shortened if it would run past
  the end of the recording) lets failing grasps slide out:
  the load falls as ``√(1 - x/L)``, the patches move toward the fingertips and shrink, the object
  drops and the fingers close (joint 1 to 1.0–1.2 rad, joints 2 and 3 to at least a third of it).
* **Taxels.** Hertz-like patches as for the Barrett hand (semi-axes ∝ (F·R)^(1/3), peak pressure
  ∝ F^(1/3), line contacts across the pad for cylinders and handles, rotated by the scissor angle;
  flat and wide for box faces; the contact's lateral place follows the sphere's offset from the
  finger's plane); where a contact settles along a pad follows how far the phalanx has wrapped
  past the object's equator. Cells report the mean pressure over their area plus a per-cell
  offset (0–1 kPa) and noise (0.5 kPa), clipped to 0–400 kPa. Pad rows run along the phalanx from
  its distal edge (row 0), columns across it; the palm's rows run toward the middle finger.
  Joint positions carry 3 mrad of encoder noise; ``effort`` is not published (empty).

Informative for the 17 features of the paper (m00 of every pad, m10/m01 of the fingertips, joint 1
of each finger and the scissor joint): the grip force (m00), which phalanges touch (m00 of the
intermediate pads and the palm), how far the fingertips wrap (their m10 and joint 1), the object's
size (joint 1) and the finger spread (scissor).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tactile_data.synth.bags import BagWriter
from tactile_data.synth.hands import (
    Chain,
    Closure,
    Contact,
    CsvRows,
    Dynamics,
    HandPlan,
    Section,
    cell_subsamples,
    close_finger,
    finger_frames,
    lift_truth,
    margin_truth,
    object_section,
    outcome,
    patch_cells,
    settled_contact_mm,
    simulate_lift,
    write_csv_rows,
    write_hand_session,
)
from tactile_data.synth.motion import (
    log_uniform,
    min_jerk,
    min_jerk_peak_accel,
    min_jerk_pos,
    time_of_travel,
    travel_at,
    uniform,
)
from tactile_data.synth.sessions import Clock, clear_outputs, write_json
from tactile_data.units import STANDARD_GRAVITY as G

__all__ = ["CATALOGUE", "JOINT_NAMES", "PADS", "PROTOTYPES", "STORAGES", "RobotiqObject", "synth_robotiq_session"]

NOMINAL_DURATION_S = 5.0
BLOCK = 2000
STORAGES = ("csv", "mcap")
TOPICS = {"joints": "/joint_states", "taxels": "/taxels"}
PROTOTYPES = ("box", "cylinder", "sphere", "handle")
JOINT_NAMES = (
    "finger_1_joint_1", "finger_1_joint_2", "finger_1_joint_3",
    "finger_2_joint_1", "finger_2_joint_2", "finger_2_joint_3",
    "finger_middle_joint_1", "finger_middle_joint_2", "finger_middle_joint_3",
    "palm_finger_1_joint", "palm_finger_2_joint",
)
FINGER_NAMES = ("f1", "f2", "f3")  # f3 is the middle finger


@dataclass(frozen=True)
class PadSpec:
    """One tactile pad: its grid, the cells that exist, and where it sits.

    Attributes:
        name: Pad name (``pads.json``, CSV columns, ``TaxelPad.name``).
        rows, cols: Grid; rows run along the phalanx (row 0 at its distal edge) or the palm's x axis.
        cells: Existing cells ``(r, c)``.
        fingertip: Whether it is a fingertip pad (order-1 moments).
        finger: Finger index (0, 1, 2) or ``None`` for the palm.
        link: Phalanx index (1 medial, 2 distal) or ``None``.
        pitch_mm: Cell pitch along / across.
    """

    name: str
    rows: int
    cols: int
    cells: tuple[tuple[int, int], ...]
    fingertip: bool
    finger: int | None
    link: int | None
    pitch_mm: tuple[float, float]

    def as_json(self) -> dict[str, Any]:
        return {"name": self.name, "rows": self.rows, "cols": self.cols, "cells": [list(c) for c in self.cells],
                "fingertip": self.fingertip}


def _grid(rows: int, cols: int, missing: set[tuple[int, int]]) -> tuple[tuple[int, int], ...]:
    return tuple((r, c) for r in range(rows) for c in range(cols) if (r, c) not in missing)


DISTAL_CELLS = _grid(3, 4, {(0, 0), (0, 3)})  # rounded fingertip: 10 cells
MEDIAL_CELLS = _grid(3, 4, {(0, 0), (0, 3), (2, 0), (2, 3)})  # oval: 8 cells
PALM_CELLS = _grid(4, 4, {(0, 0), (0, 3), (3, 0), (3, 3)})  # 12 cells
PADS: tuple[PadSpec, ...] = (
    *(PadSpec(f"{f}_distal", 3, 4, DISTAL_CELLS, True, k, 2, (8.0, 8.0)) for k, f in enumerate(FINGER_NAMES)),
    *(PadSpec(f"{f}_intermediate", 3, 4, MEDIAL_CELLS, False, k, 1, (9.0, 8.0)) for k, f in enumerate(FINGER_NAMES)),
    PadSpec("palm", 4, 4, PALM_CELLS, False, None, None, (12.0, 12.0)),
)
PAD_SPAN_MM = {2: (4.0, 28.0), 1: (4.0, 31.0)}  # span of the distal / medial pad along its phalanx


# --------------------------------------------------------------------------------------------
# Objects
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RobotiqObject:
    """An object grasped by one of its parts, of a known shape prototype.

    Attributes:
        name: Object name.
        prototype: Index into :data:`PROTOTYPES`.
        shape: Section shape: ``"box"``, ``"cylinder"`` (lying; handles too) or ``"sphere"``.
        width_mm: Diameter, or the box's width across the grasp.
        height_mm: The box's height (others: the diameter).
        length_mm: Extent along the part's axis.
        mass_kg: Mass.
        friction: Static friction coefficient against the pads.
        com_offset_mm: Distance of the centre of mass from the grasped part (handles: the head).
    """

    name: str
    prototype: int
    shape: str
    width_mm: float
    height_mm: float
    length_mm: float
    mass_kg: float
    friction: float
    com_offset_mm: float = 0.0

    @property
    def radius_mm(self) -> float:
        return 0.5 * self.width_mm if self.shape != "box" else 80.0


CATALOGUE: tuple[RobotiqObject, ...] = (
    RobotiqObject("tea_box", 0, "box", 65.0, 45.0, 140.0, 0.35, 0.60),
    RobotiqObject("cracker_box", 0, "box", 60.0, 160.0, 210.0, 0.45, 0.60),
    RobotiqObject("cereal_box", 0, "box", 60.0, 110.0, 190.0, 0.42, 0.65),
    RobotiqObject("book", 0, "box", 40.0, 150.0, 210.0, 0.50, 0.55),
    RobotiqObject("tissue_box", 0, "box", 95.0, 85.0, 120.0, 0.38, 0.60),
    RobotiqObject("soda_bottle", 1, "cylinder", 70.0, 70.0, 230.0, 0.34, 0.40),
    RobotiqObject("soup_can", 1, "cylinder", 66.0, 66.0, 100.0, 0.30, 0.37),
    RobotiqObject("glass_jar", 1, "cylinder", 85.0, 85.0, 120.0, 0.35, 0.37),
    RobotiqObject("cardboard_tube", 1, "cylinder", 50.0, 50.0, 280.0, 0.27, 0.45),
    RobotiqObject("thermos", 1, "cylinder", 75.0, 75.0, 250.0, 0.32, 0.40),
    RobotiqObject("pool_ball", 2, "sphere", 57.0, 57.0, 57.0, 0.17, 0.33),
    RobotiqObject("apple", 2, "sphere", 75.0, 75.0, 75.0, 0.21, 0.38),
    RobotiqObject("orange", 2, "sphere", 80.0, 80.0, 80.0, 0.23, 0.40),
    RobotiqObject("softball", 2, "sphere", 96.0, 96.0, 96.0, 0.22, 0.45),
    RobotiqObject("grapefruit", 2, "sphere", 100.0, 100.0, 100.0, 0.28, 0.38),
    RobotiqObject("hammer", 3, "cylinder", 28.0, 28.0, 300.0, 0.30, 0.45, 55.0),
    RobotiqObject("screwdriver", 3, "cylinder", 25.0, 25.0, 200.0, 0.22, 0.42, 40.0),
    RobotiqObject("pan_handle", 3, "cylinder", 30.0, 30.0, 180.0, 0.30, 0.45, 55.0),
    RobotiqObject("brush", 3, "cylinder", 22.0, 22.0, 220.0, 0.24, 0.48, 45.0),
    RobotiqObject("flashlight", 3, "cylinder", 32.0, 32.0, 190.0, 0.28, 0.42, 40.0),
)

OPERATORS: tuple[str, ...] = ("operator_A", "operator_B")

# Geometry (mm, rad).
KNUCKLES = np.array([[-50.0, 35.0], [-50.0, -35.0], [50.0, 0.0]])  # finger 1, finger 2, middle (x, z)
LINKS_MM = (57.0, 38.0, 30.0)
# Open hand: the proximal phalanx splays 30° outward, the medial and distal ones bend back by 15° each,
# so the fingertips hang vertically about 140 mm apart.
ROBOTIQ_CHAIN = Chain(lengths=LINKS_MM, offsets=(math.radians(60.0), math.radians(15.0), math.radians(15.0)),
                      half_thickness=(10.0, 9.0, 8.0),
                      limits=(1.2218, 1.5708, 1.2217))
ROBOTIQ_STAGES = ((1.0, 0.0, 0.0), (0.0, 1.5, 0.0), (0.0, 0.0, 1.5))  # wrapping joints close 1.5x faster
OPEN_POSE = (0.0495, 0.0, -0.0523)
FORCE_SHARES = {(2,): (0.0, 0.0, 1.0), (1, 2): (0.0, 0.55, 0.45), (0, 2): (0.6, 0.0, 0.4),
                (0, 1, 2): (0.4, 0.35, 0.25), (0, 1): (0.55, 0.45, 0.0), (0,): (1.0, 0.0, 0.0), (1,): (0.0, 1.0, 0.0)}

PHYSICS: dict[str, Any] = {
    "g": G,
    "force_setting_n": [1.0, 12.0],  # log-uniform, per finger
    "closing_onset_s": [0.6, 1.0],
    "closing_speed_radps": [1.5, 2.2],
    "closing_ramp_s": 0.06,
    "squeeze_s": [0.15, 0.3],
    "pad_compliance_n_per_rad": 200.0,
    "hold_s": [0.3, 0.6],
    "lift_duration_s": [0.8, 1.2],
    "lift_height_m": [0.08, 0.15],
    "standoff_mm": {"box": [0.0, 90.0], "cylinder": [0.0, 90.0], "sphere": [0.0, 80.0], "handle": [15.0, 95.0]},
    "scissor_rad": {"box": [-0.03, 0.03], "cylinder": [-0.03, 0.03], "sphere": [0.10, 0.19],
                    "handle": [-0.17, -0.05]},
    "palm_contact_mm": 4.0,
    "palm_force_ratio": 0.5,
    "grasp_error_mm": 5.0,
    "friction_lognormal_sigma": 0.08,
    "load_factor_sd": 0.04,
    "kinetic_ratio": 0.85,
    "slip_damping_per_s": 40.0,
    "load_transfer_s": 0.08,
    "hertz_mm": 1.0,
    "taxel_noise_kpa": 0.5,
    "taxel_offset_kpa": [0.0, 1.0],
    "taxel_max_kpa": 400.0,
    "joint_noise_rad": 0.003,
    "empty_closure_rad": [1.0, 1.2],
    "prototypes": list(PROTOTYPES),
    "pads": [p.as_json() for p in PADS],
    "catalogue": [asdict(o) for o in CATALOGUE],
}


# --------------------------------------------------------------------------------------------
# Trial plan
# --------------------------------------------------------------------------------------------


@dataclass
class PadContact:
    """A contact on a phalanx: force share, patch on its pad (if it has one), support factor."""

    link: int
    share: float
    centre_mm: tuple[float, float] | None  # on the pad: along from the distal edge, across
    support: float  # μ·√(1 - n_v²) + n_v: the part of the normal force that holds the weight


@dataclass
class FingerPlan:
    closure: Closure
    contacts: list[PadContact]
    stop_time_s: float
    axes_mm: tuple[float, float]
    angle_rad: float


@dataclass
class TrialPlan(HandPlan):
    """Everything drawn and derived for one Robotiq trial (besides what every hand trial has)."""

    obj: RobotiqObject
    scissor_rad: float
    force_n: float
    fingers: list[FingerPlan]

    @property
    def capacity_n(self) -> float:
        return self.force_n * sum(c.share * c.support for f in self.fingers for c in f.contacts)

    @property
    def lift_peak_accel(self) -> float:
        return min_jerk_peak_accel(self.lift_height_m, self.lift_duration_s)


def choose_objects(rng: np.random.Generator, episodes: int) -> np.ndarray:
    """About ``episodes / 3`` objects, round-robin over the prototypes, each in several trials."""
    n_objects = max(1, min(len(CATALOGUE), episodes // 3))
    by_prototype = [rng.permutation([i for i, o in enumerate(CATALOGUE) if o.prototype == k]).tolist()
                    for k in range(len(PROTOTYPES))]
    order = rng.permutation(len(PROTOTYPES)).tolist()
    chosen: list[int] = []
    while len(chosen) < n_objects:
        for k in order:
            if by_prototype[k] and len(chosen) < n_objects:
                chosen.append(by_prototype[k].pop())
    assignment = np.resize(np.array(chosen), episodes)
    rng.shuffle(assignment)
    return assignment


def plan_session(episodes: int, seed: int, duration_s: float) -> list[TrialPlan]:
    """Draws objects, grasps and all per-trial parameters of a session."""
    rng = np.random.default_rng([seed, 0x5A0])
    assignment = choose_objects(rng, episodes)
    # A session on one day (2015-02-10, between 08:00 and 14:00 UTC), trials 30-60 s apart.
    start_ns = 1_423_555_200 * 10**9 + int(rng.integers(0, 6 * 3600 * 10**9))
    plans = []
    for i in range(episodes):
        r = np.random.default_rng([seed, 0x5A1, i])
        plans.append(plan_trial(i, CATALOGUE[int(assignment[i])], r, start_ns, duration_s, seed))
        start_ns += int(round(r.uniform(30.0, 60.0) * 1e9)) + int(round(duration_s * 1e9))
    return plans


def _pad_contact(contact: Contact, section: Section, share: float, lateral: float, cos_tilt: float, mu: float,
                 r: np.random.Generator) -> PadContact:
    """A phalanx's contact: where it settles on the pad (if the phalanx has one) and how much it holds."""
    link = contact.link
    centre = None
    if link in PAD_SPAN_MM:
        lo, hi = PAD_SPAN_MM[link]
        along = settled_contact_mm(contact, section, float(r.normal(0.0, 1.2)), pad_mm=hi - lo, base_mm=2.0,
                                   gain_mm=14.0)
        width = 4 * 8.0
        centre = (along, width / 2.0 + float(np.clip(lateral, -10.0, 10.0)))
    n_v = float(contact.normal[1]) * cos_tilt  # the object's surface normal at the contact, downward part
    support = mu * math.sqrt(max(0.0, 1.0 - n_v**2)) + n_v
    return PadContact(link, share, centre, support)


def plan_trial(index: int, obj: RobotiqObject, r: np.random.Generator, start_ns: int, duration_s: float,
               seed: int) -> TrialPlan:
    """Draws one trial and derives its closure geometry and timeline."""
    p = PHYSICS
    scale = min(1.0, duration_s / NOMINAL_DURATION_S)
    prototype = PROTOTYPES[obj.prototype]
    operator = OPERATORS[int(r.integers(0, len(OPERATORS)))]
    scissor = uniform(r, p["scissor_rad"][prototype])
    standoff = uniform(r, p["standoff_mm"][prototype])
    offset = (float(r.normal(0.0, p["grasp_error_mm"])), float(r.normal(0.0, p["grasp_error_mm"])))
    force = log_uniform(r, p["force_setting_n"])
    mu = obj.friction * float(np.exp(r.normal(0.0, p["friction_lognormal_sigma"])))
    closing_onset = uniform(r, p["closing_onset_s"], scale)
    speed = uniform(r, p["closing_speed_radps"]) / scale
    ramp = p["closing_ramp_s"] * scale
    squeeze = uniform(r, p["squeeze_s"], scale)
    e, perp = finger_frames(scissor)
    axis_xz = np.array([0.0, 1.0])  # the part's axis across the middle finger's closing plane
    hertz = p["hertz_mm"] * obj.radius_mm ** (1.0 / 3.0)
    fingers = []
    for k in range(3):
        section, w = object_section(obj, np.array(offset), axis_xz, KNUCKLES[k], e[k], perp[k], standoff, 0.0)
        closure = close_finger(ROBOTIQ_CHAIN, OPEN_POSE, ROBOTIQ_STAGES, section)
        links = tuple(sorted({c.link for c in closure.contacts}))
        shares = FORCE_SHARES.get(links, (0.0, 0.0, 0.0))
        if obj.shape == "sphere":
            lateral, angle, cos_tilt = -w, 0.0, section.radius / (0.5 * obj.width_mm)
            axes = (hertz, hertz)
        elif obj.shape == "cylinder":
            lateral, angle, cos_tilt = 0.0, (scissor if k < 2 else 0.0) * (1 if k != 1 else -1), 1.0
            axes = (0.6 * hertz, 1.8 * hertz)
        else:
            lateral, angle, cos_tilt = 0.3 * offset[1], 0.0, 1.0
            axes = (1.0 * hertz, 1.2 * hertz)
        contacts = [_pad_contact(c, section, shares[c.link], lateral, cos_tilt, mu, r) for c in closure.contacts]
        stop = time_of_travel(float(closure.knots[-1]), closing_onset, speed, ramp)
        fingers.append(FingerPlan(closure, contacts, stop, axes, angle))
    palm_force = 0.0
    if standoff < p["palm_contact_mm"] and all(f.contacts for f in fingers):
        palm_force = p["palm_force_ratio"] * force * (1.0 - standoff / p["palm_contact_mm"])
    palm_centre = (24.0 + offset[0], 24.0 + offset[1])
    closing_end = max(f.stop_time_s for f in fingers) + squeeze
    lift_onset = closing_end + uniform(r, p["hold_s"], scale)
    size = 0.5 * obj.width_mm
    load = float(r.normal(1.0, p["load_factor_sd"])) + 0.4 * (offset[0] ** 2 + offset[1] ** 2) / size**2
    if obj.com_offset_mm:  # a handle: the head's torque, resisted better by widely set fingers
        load += obj.com_offset_mm / 100.0 * (1.0 - 2.0 * abs(scissor))
    return TrialPlan(
        name=f"trial_{index:03d}",
        index=index,
        obj=obj,
        operator=operator,
        start_time_ns=start_ns,
        duration_s=duration_s,
        scale=scale,
        scissor_rad=scissor,
        standoff_mm=standoff,
        offset_mm=offset,
        force_n=force,
        mu=mu,
        load_factor=load,
        closing_onset_s=closing_onset,
        closing_speed=speed,
        closing_ramp_s=ramp,
        squeeze_s=squeeze,
        fingers=fingers,
        palm_force_n=palm_force,
        palm_centre_mm=palm_centre,
        closing_end_s=closing_end,
        lift_onset_s=lift_onset,
        lift_duration_s=min(uniform(r, p["lift_duration_s"], scale),
                            max(0.5 * scale, duration_s - 0.3 * scale - lift_onset)),
        lift_height_m=uniform(r, p["lift_height_m"], scale**2),
        empty_closure=uniform(r, p["empty_closure_rad"]),
        noise_seed=(seed, 0x5A2, index),
    )


def simulate(plan: TrialPlan) -> Dynamics:
    """The lift of a trial (1 ms stick-slip), up to half a second after it ends."""
    p = PHYSICS
    end = min(plan.duration_s, plan.lift_onset_s + plan.lift_duration_s + 0.5 * plan.scale)
    tips = [c.centre_mm[0] + LINKS_MM[2] - PAD_SPAN_MM[2][1] for f in plan.fingers for c in f.contacts
            if c.link == 2 and c.centre_mm is not None]
    margin = float(np.mean(tips)) if tips else 5.0
    slide_length = float(np.clip(margin + 0.4 * plan.obj.width_mm / 2.0, 5.0, 40.0))

    def accelerations(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        _, _, a = min_jerk(t, plan.lift_onset_s, plan.lift_duration_s)
        return a * plan.lift_height_m, np.zeros_like(t)

    return simulate_lift(plan.lift_onset_s, end, mass_kg=plan.obj.mass_kg, load_factor=plan.load_factor,
                         capacity_n=max(plan.capacity_n, 0.0), slide_length_mm=slide_length,
                         accelerations=accelerations, load_transfer_s=p["load_transfer_s"] * plan.scale,
                         kinetic_ratio=p["kinetic_ratio"], damping_per_s=p["slip_damping_per_s"])


# --------------------------------------------------------------------------------------------
# Samples
# --------------------------------------------------------------------------------------------

PAD_POINTS = [cell_subsamples(np.array(p.cells), p.pitch_mm) for p in PADS]


def _finger_q(plan: TrialPlan, f: FingerPlan, t: np.ndarray, squeeze: np.ndarray, slip: np.ndarray) -> np.ndarray:
    q = f.closure.at(travel_at(t, plan.closing_onset_s, plan.closing_speed, plan.closing_ramp_s))
    if f.contacts:
        last = max(c.link for c in f.contacts)
        moving = min(last, 2)
        q[:, moving] += squeeze * plan.force_n / PHYSICS["pad_compliance_n_per_rad"] + 0.3 * slip / LINKS_MM[2]
    return q


def hand_state(plan: TrialPlan, dyn: Dynamics, t: np.ndarray) -> dict[str, np.ndarray]:
    """Noise-free joint angles ``[n, 3, 3]``, contact forces ``[n, 3, 3]``, palm force and slip."""
    t = np.asarray(t, float)
    slip, load, _ = dyn.at(t)
    q = np.zeros((len(t), 3, 3))
    force = np.zeros((len(t), 3, 3))
    for k, f in enumerate(plan.fingers):
        squeeze = min_jerk_pos(t, f.stop_time_s, plan.squeeze_s)
        for c in f.contacts:
            force[:, k, c.link] = plan.force_n * c.share * squeeze * load
        q[:, k] = _finger_q(plan, f, t, squeeze * load, slip)
        if dyn.drop_s is not None:
            t_d = np.array([dyn.drop_s - 1e-3])
            s_d, l_d, _ = dyn.at(t_d)
            q_d = _finger_q(plan, f, t_d, min_jerk_pos(t_d, f.stop_time_s, plan.squeeze_s) * l_d, s_d)[0]
            # nothing left to stop them: joint 1 closes to 1.0-1.2 rad, joints 2 and 3 to a third of it
            empty = np.array([plan.empty_closure, plan.empty_closure / 3.0, plan.empty_closure / 3.0])
            target = np.minimum(np.maximum(q_d, empty), ROBOTIQ_CHAIN.limits)
            snap = min_jerk_pos(t, dyn.drop_s, 0.3 * plan.scale)[:, None]
            q[:, k] = np.where((t >= dyn.drop_s)[:, None], q_d + (target - q_d) * snap, q[:, k])
    squeeze_all = min_jerk_pos(t, plan.closing_end_s - plan.squeeze_s, plan.squeeze_s)
    palm = plan.palm_force_n * squeeze_all * load * np.clip(1.0 - slip / 2.0, 0.0, 1.0)
    return {"q": q, "force": force, "palm": palm, "slip": slip}


def taxels_at(plan: TrialPlan, state: dict[str, np.ndarray]) -> list[np.ndarray]:
    """Noise-free cell pressures (kPa) per pad: ``[n, cells]`` each, in :data:`PADS` order."""
    n = len(state["slip"])
    flat = plan.obj.shape == "box"
    out = [np.zeros((n, len(p.cells))) for p in PADS]
    for i, pad in enumerate(PADS):
        if pad.finger is None:
            F = state["palm"]
            idx = np.flatnonzero(F > 1e-4)
            if idx.size:
                a = PHYSICS["hertz_mm"] * plan.obj.radius_mm ** (1.0 / 3.0) * F[idx] ** (1.0 / 3.0)
                axes = np.stack([a, a * (1.8 if plan.obj.shape == "cylinder" else 1.0)], axis=-1)
                centre = np.tile(np.asarray(plan.palm_centre_mm), (len(idx), 1))
                out[i][idx] = 1000.0 * patch_cells(PAD_POINTS[i], centre, axes, 0.0, F[idx], flat=flat)
            continue
        f = plan.fingers[pad.finger]
        for c in f.contacts:
            if c.link != pad.link or c.centre_mm is None:
                continue
            F = state["force"][:, pad.finger, pad.link]
            idx = np.flatnonzero(F > 1e-4)
            if not idx.size:
                continue
            axes = np.asarray(f.axes_mm)[None, :] * F[idx, None] ** (1.0 / 3.0)
            centre = np.tile(np.asarray(c.centre_mm), (len(idx), 1))
            centre[:, 0] -= 0.8 * state["slip"][idx]  # the contact runs toward the phalanx's distal edge
            out[i][idx] = 1000.0 * patch_cells(PAD_POINTS[i], centre, axes, f.angle_rad, F[idx], flat=flat)
    return out


@dataclass
class Block:
    t_ns: np.ndarray  # sample stamps
    cells: list[np.ndarray]  # per pad [n, cells] kPa (float32)
    position: np.ndarray  # [n, 11]
    velocity: np.ndarray  # [n, 11]


@dataclass
class SensorNoise:
    rng: np.random.Generator
    offsets: list[np.ndarray]
    stamp_offset_s: float

    @classmethod
    def draw(cls, plan: TrialPlan) -> SensorNoise:
        rng = np.random.default_rng(list(plan.noise_seed))
        lo, hi = PHYSICS["taxel_offset_kpa"]
        return cls(rng, [rng.uniform(lo, hi, len(p.cells)) for p in PADS], float(rng.uniform(0.0, 1e-3)))


def _joint_vector(plan: TrialPlan, q: np.ndarray) -> np.ndarray:
    n = len(q)
    return np.concatenate([q[:, 0], q[:, 1], q[:, 2], np.full((n, 1), plan.scissor_rad),
                           np.full((n, 1), -plan.scissor_rad)], axis=1)


def sample_block(plan: TrialPlan, dyn: Dynamics, noise: SensorNoise, k0: int, k1: int, rate_hz: float) -> Block:
    p = PHYSICS
    rng = noise.rng
    n = k1 - k0
    t = noise.stamp_offset_s + np.arange(k0, k1) / rate_hz + rng.normal(0.0, 2e-4, n).clip(-5e-4, 5e-4)
    state = hand_state(plan, dyn, t)
    cells = []
    for clean, offset in zip(taxels_at(plan, state), noise.offsets):
        values = clean + offset[None] + rng.normal(0.0, p["taxel_noise_kpa"], clean.shape)
        cells.append(np.clip(values, 0.0, p["taxel_max_kpa"]).astype(np.float32))
    h = 5e-4
    position = _joint_vector(plan, state["q"]) + rng.normal(0.0, p["joint_noise_rad"], (n, len(JOINT_NAMES)))
    velocity = (_joint_vector(plan, hand_state(plan, dyn, t + h)["q"])
                - _joint_vector(plan, hand_state(plan, dyn, t - h)["q"])) / (2 * h)
    return Block(plan.start_time_ns + np.round(t * 1e9).astype(np.int64), cells, position, velocity)


# --------------------------------------------------------------------------------------------
# Writers
# --------------------------------------------------------------------------------------------

CSV_COLUMNS = (["t_ns"] + [f"{p.name}_{r}_{c}" for p in PADS for r, c in p.cells]
               + [f"pos_{j}" for j in JOINT_NAMES])


class CsvSink(CsvRows):
    """Streams ``robotiq.csv`` rows."""

    def __init__(self, path: Path) -> None:
        super().__init__(path, CSV_COLUMNS)

    def write(self, block: Block) -> None:
        values = np.concatenate([c.astype(float) for c in block.cells] + [block.position], axis=1)
        write_csv_rows(self.f, block.t_ns, values)


class McapSink:
    """Streams joint states and taxel arrays into a ROS 2 bag with MCAP storage."""

    def __init__(self, path: Path) -> None:
        self.bag = BagWriter(path, "mcap")
        self.joints = self.bag.add(TOPICS["joints"], "sensor_msgs/msg/JointState")
        self.taxels = self.bag.add(TOPICS["taxels"], "tactile_msgs/msg/TaxelArray")
        types = self.bag.types
        self.JointState = types["sensor_msgs/msg/JointState"]
        self.Pad, self.Array = types["tactile_msgs/msg/TaxelPad"], types["tactile_msgs/msg/TaxelArray"]
        self.grids = []
        for pad in PADS:
            flat = np.array([r * pad.cols + c for r, c in pad.cells])
            self.grids.append((pad, flat))

    def write(self, block: Block) -> None:
        names = list(JOINT_NAMES)
        empty = np.zeros(0)
        grids = []
        for (pad, flat), cells in zip(self.grids, block.cells):
            grid = np.full((len(block.t_ns), pad.rows * pad.cols), np.nan, np.float32)
            grid[:, flat] = cells
            grids.append(grid)
        for i, t_ns in enumerate(block.t_ns.tolist()):
            header = self.bag.header(t_ns, "robotiq_palm")
            js = self.JointState(header=header, name=names, position=block.position[i], velocity=block.velocity[i],
                                 effort=empty)
            self.bag.write(self.joints, t_ns, js)
            pads = [self.Pad(name=pad.name, rows=pad.rows, cols=pad.cols, values=grid[i])
                    for (pad, _), grid in zip(self.grids, grids)]
            self.bag.write(self.taxels, t_ns, self.Array(header=header, pads=pads))

    def close(self) -> None:
        self.bag.close()


OUTPUT_NAMES = ("robotiq.csv", "grasp", "pads.json")


def write_trial(trial_dir: Path, plan: TrialPlan, dyn: Dynamics, storage: str, rate_hz: float,
                progress: Callable[[int], None] | None) -> int:
    """Generates and streams the samples of one trial; returns the sample count."""
    clear_outputs(trial_dir, OUTPUT_NAMES)
    write_json(trial_dir / "pads.json", {"pads": [p.as_json() for p in PADS]})
    sink: CsvSink | McapSink = CsvSink(trial_dir / "robotiq.csv") if storage == "csv" else McapSink(trial_dir / "grasp")
    noise = SensorNoise.draw(plan)
    n_samples = int(round(plan.duration_s * rate_hz))
    try:
        for k0 in range(0, n_samples, BLOCK):
            k1 = min(n_samples, k0 + BLOCK)
            sink.write(sample_block(plan, dyn, noise, k0, k1, rate_hz))
            if progress is not None:
                progress(k1 - k0)
    finally:
        sink.close()
    return n_samples


def trial_ground_truth(plan: TrialPlan, dyn: Dynamics) -> dict[str, Any]:
    clock = Clock(plan.start_time_ns, plan.duration_s)
    return {
        "object": plan.obj.name,
        "label": "stable" if plan.capacity_n >= dyn.peak_demand_n else "unstable",
        "prototype": plan.obj.prototype,
        "prototype_name": PROTOTYPES[plan.obj.prototype],
        "operator": plan.operator,
        **clock.recording(plan.closing_onset_s, plan.lift_onset_s),
        "closing_end_ns": clock.ns(plan.closing_end_s),
        "lift_end_ns": clock.ns(plan.lift_onset_s + plan.lift_duration_s),
        **lift_truth(clock, dyn, plan.obj, plan.mu),
        "grip_params": {
            "force_setting_n": plan.force_n,
            "scissor_rad": plan.scissor_rad,
            "standoff_mm": plan.standoff_mm,
            "offset_mm": list(plan.offset_mm),
            "palm_force_n": plan.palm_force_n,
            "closed_joints_rad": [[float(v) for v in f.closure.final] for f in plan.fingers],
            "contact_links": [[c.link for c in f.contacts] for f in plan.fingers],
            "contact_support": [[c.support for c in f.contacts] for f in plan.fingers],
            "pad_contact_mm": [[list(c.centre_mm) if c.centre_mm else None for c in f.contacts] for f in plan.fingers],
            **margin_truth(plan.load_factor, plan.capacity_n, dyn),
            "lift_height_m": plan.lift_height_m,
            "lift_peak_accel_mps2": plan.lift_peak_accel,
        },
    }


def synth_robotiq_session(
    out: Path,
    *,
    episodes: int = 12,
    seed: int = 0,
    duration_s: float = 5.0,
    rate_hz: float = 50.0,
    storage: str = "csv",
    progress: Callable[[int], None] | None = None,
) -> dict:
    """Writes a synthetic raw Robotiq 3-finger session (CONTRACT §3) and its ground truth.

    Args:
        out: Session folder; trial folders ``trial_000``, ``trial_001``, ... are written in it.
        episodes: Number of trials.
        seed: Seed; the same arguments give the same data.
        duration_s: Length of each recording (the timeline is compressed below 5 s).
        rate_hz: Rate of the joint states and the taxel arrays.
        storage: ``"csv"`` (``trial_XXX/robotiq.csv``) or ``"mcap"`` (ROS 2 bag folder
            ``trial_XXX/grasp/`` with MCAP storage); ``pads.json`` in every trial either way.
        progress: Called with the number of samples written since its last call.

    Returns:
        The ground truth, also written to ``out/ground_truth.json``.

    Raises:
        ValueError: On a bad argument.
    """

    def trial(trial_dir: Path, plan: TrialPlan) -> tuple[dict[str, Any], dict[str, Any]]:
        dyn = simulate(plan)
        write_trial(trial_dir, plan, dyn, storage, rate_hz, progress)
        truth = trial_ground_truth(plan, dyn)
        prototype = PROTOTYPES[plan.obj.prototype]
        return truth, {
            "object": plan.obj.name,
            "label": truth["label"],
            "operator": plan.operator,
            "start_time_ns": plan.start_time_ns,
            "prototype": plan.obj.prototype,
            "notes": f"synthetic Robotiq trial ({prototype} part): {outcome(truth)} during the lift",
        }

    return write_hand_session(out, source="robotiq", storages=STORAGES, episodes=episodes, seed=seed,
                              duration_s=duration_s, rate_hz=rate_hz, storage=storage, plans=plan_session,
                              trial=trial, parameters={"topics": TOPICS, "physics": PHYSICS})
