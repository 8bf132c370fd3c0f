"""Synthetic raw sessions of a Barrett hand (BH8) with its fingertip and palm tactile pads.

``tactile-data synth OUT --source barrett`` writes a raw recording session in the Barrett layout of
CONTRACT §3 plus its ground truth in ``OUT/ground_truth.json``. The set-up is the one of the THU
grasp data used by Guo et al. (hybrid deep architecture): a BH8 hand on an arm grasps everyday
objects top-down at a grasp rectangle chosen in a camera image (position in pixels, rotation in
10° steps), closes, lifts the object and swings it to check the grasp. Per trial, the bag holds
``/bhand_node/tact_array`` (``bhand_controller/msg/TactileArray``: 24 cells per fingertip and
palm, N/cm²) and ``/joint_states`` (``sensor_msgs/msg/JointState``; the driver writes finger i's
strain gauge into the ``effort`` of ``bh_j<i>2_joint``), both at ``rate_hz``.

Physics of one trial (times are for a 6 s recording; shorter recordings compress the timeline by
``scale = duration_s / 6``, with displacements scaled by ``scale²`` so that accelerations, and
with them the outcome of a trial, do not depend on the recording length):

* **Objects.** A catalogue (:data:`CATALOGUE`) of spheres, lying cylinders and boxes, 38–100 mm
  across, with mass and friction against the pads' rubber. Each session uses about
  ``episodes / 2`` of them, so that every object occurs in several trials.
* **Hand geometry.** Each finger closes in its own vertical plane: knuckle 75 mm from the palm
  centre (25 mm spread axis radius + 50 mm), inner link 70 mm, outer link 56 mm with its built-in
  42° bend; the outer link carries the 8×3 pad (5 × 6 mm cells). Fingers 1 and 2 sit opposite
  finger 3 (spread 0) for cylinders and boxes, at 120° (spread 60°) for spheres. The object's
  section in each finger's plane (a circle, a stadium for a misaligned cylinder, a rounded
  rectangle for a box) lies under the palm with its top 0–14 mm below it, shifted by the grasp
  position error (σ = 6 mm per axis).
* **Closing.** From the onset (0.6–1.1 s) the inner joint turns at 1.4–2.0 rad/s with the outer
  joint coupled at 1/3 (the BH8's TorqueSwitch); when the inner link meets the object it stops
  and the outer link closes alone (breakaway) until it touches; when the outer link touches, the
  finger stops. The closure is found by sweeping the joint angles against the object's signed
  distance field, so a larger object stops the fingers earlier. The outer link's tip leads the
  sweep and touches first; the motor then rolls the link onto the object, so the contact settles
  on the pad the further from the fingertip the deeper the finger wrapped past the object's
  equator (:func:`settled_contact_mm`); across the pad it follows a sphere's offset from the
  finger's plane (kept 3 mm inside the pad), a cylinder's line contact spans it. The motor then
  squeezes to the grip force in 0.15–0.3 s (pad compliance: the joint advances by F / 150 N/rad).
  The grip (squeeze) force ``F`` is log-uniform 2–14 N: finger 3 presses with
  ``F``, fingers 1 and 2 share ``F`` (at spread 60°, each finger presses 2F/3), so the fingers'
  normal forces sum to ``2F`` in every grasp. A grasp with the object's top within 3 mm of the
  palm also presses on the palm pad.
* **Lift and swing.** After a hold of 0.3–0.6 s the arm lifts 10–18 cm in 0.8–1.1 s
  (minimum-jerk), waits 0.1–0.3 s and swings the hand sideways (1.5 periods at 1.5–2 Hz, 4–8 cm,
  a sin² envelope; brisker when a slow closing leaves less time), the THU protocol's
  lift-and-swing check; then the hand is still.
* **Stability.** The grasp holds when ``μ·ΣF_i = 2μF ≥ m·|g + a|·s`` at every instant: friction of
  all finger contacts against the weight plus the lift and swing accelerations, with a load factor
  ``s`` ≈ 1 that grows with the grasp position error (torques) and with a cylinder's or box's
  misalignment, and ``μ`` the catalogue friction times log-normal noise (σ 0.15). The same rule
  drives a 1 ms slip simulation: once the demand exceeds static friction the object slides
  (kinetic friction 0.85 μ, viscous damping) toward the fingertips; as it slides the contact runs
  off the pads, so the normal load falls as ``√(1 - x/L)`` and the fingers close after it (the
  motor keeps its torque); after ``L`` (the contact's distance to the fingertip plus 0.4 R) it drops
  out, the load vanishes and the fingers snap shut to 2.2–2.4 rad. So the contact patches shrink
  and vanish, the strain falls to its offset and the joint angles increase.
* **Taxels.** Each contact is a Hertz-like patch: semi-axes ∝ (F·R)^(1/3), a half-ellipsoid
  pressure with peak ``3F / (2π a b)`` (∝ F^(1/3)); elongated across the pad for a cylinder's line
  contact and rotated by its misalignment; flatter and wider for a box face. Cells report the
  mean pressure over their area (3×3 sub-samples), plus a per-cell offset (0–0.06 N/cm²) and white
  noise (0.03 N/cm²), clipped to 0–15 N/cm². Cell ``k`` of a pad is row ``k // 8`` of the 3×8 grid
  (3 rows across the finger) and column ``k % 8`` (8 columns along it, column 0 at the fingertip),
  row-major; the palm uses the same indexing with 7 mm cells. Strain: ``0.12 / N · (F_i + 0.5·T_i)``
  (normal and tangential load of the finger) plus an offset of 0.02–0.05 and noise of 0.004. Joint
  positions carry 0.2 mrad of noise; velocities are the derivative of the motion.
* **Assessment.** ``q = λ_t Σ ln(t_i + 1) + λ_s Σ ln(s_i + 1)``
  (:func:`tactile_data.assessment.grasp_quality` with its defaults, CONTRACT §3) is computed
  from the written values: ``q_closed`` at the end of the closing, ``q_final`` at the last sample.
  Holding grasps keep ``q_final`` well above 0.6, dropped ones fall to about 0.1; a grasp that
  slid a little but stayed can land either side (the experimenter's label says unstable).
  About half of the trials carry their label in ``trial.json`` and ``labels.csv``; the others leave
  it to the converter's assessment.

Samples are generated and written in blocks of :data:`BLOCK` (streaming), so a 100,000-message
bag takes a few seconds and little memory. ROS 1 bags use the ROS 1 (Noetic) definitions, whose
``std_msgs/Header`` carries ``seq``, as the real driver's bags do; ROS 2 bags use Humble's.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tactile_data.assessment import AssessmentParams, grasp_quality
from tactile_data.synth.bags import BagWriter, ros1_typestore
from tactile_data.synth.hands import (
    Chain,
    Closure,
    CsvRows,
    Dynamics,
    HandPlan,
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
from tactile_data.synth.hands import Section as Section  # re-exported: tests import it from here
from tactile_data.synth.motion import (
    DENSE_DT_S,
    log_uniform,
    min_jerk,
    min_jerk_pos,
    time_of_travel,
    travel_at,
    uniform,
)
from tactile_data.synth.sessions import Clock, assign_objects, clear_outputs
from tactile_data.units import STANDARD_GRAVITY as G

__all__ = [
    "ASSESSMENT",
    "CATALOGUE",
    "FINGERS",
    "JOINT_NAMES",
    "STORAGES",
    "TOPICS",
    "BarrettObject",
    "synth_barrett_session",
]

NOMINAL_DURATION_S = 6.0
BLOCK = 2000  # samples generated and written at a time
STORAGES = ("ros1", "ros2", "mcap", "csv")
TOPICS = {"taxels": "/bhand_node/tact_array", "joints": "/joint_states"}
TACTILE_TYPE = "bhand_controller/msg/TactileArray"
JOINT_TYPE = "sensor_msgs/msg/JointState"
JOINT_NAMES = (
    "bh_j11_joint", "bh_j12_joint", "bh_j13_joint",
    "bh_j21_joint", "bh_j22_joint", "bh_j23_joint",
    "bh_j32_joint", "bh_j33_joint",
)
PADS = ("finger1", "finger2", "finger3", "palm")
PAD_ROWS, PAD_COLS = 8, 3  # cells along / across a finger (the message's 3 x 8 grid is across x along)
CELLS = PAD_ROWS * PAD_COLS

FINGERS = 3
# The grasp assessment (Guo et al. eq. 2) with tactile_data.assessment's defaults for 3 fingers.
ASSESSMENT = AssessmentParams()


# --------------------------------------------------------------------------------------------
# Objects
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class BarrettObject:
    """An everyday object as the Barrett hand grasps it from above.

    Attributes:
        name: Object name written to ``trial.json`` and ``labels.csv``.
        shape: ``"sphere"``, ``"cylinder"`` (lying) or ``"box"``.
        width_mm: Diameter, or the box's width across the grasp.
        height_mm: The box's height (spheres and cylinders: the diameter).
        length_mm: Extent along the object's axis (cylinder length, box length).
        mass_kg: Mass.
        friction: Static friction coefficient against the pads.
    """

    name: str
    shape: str
    width_mm: float
    height_mm: float
    length_mm: float
    mass_kg: float
    friction: float

    @property
    def radius_mm(self) -> float:
        """The curvature radius that sets the contact patch (flat faces: a large one)."""
        return 0.5 * self.width_mm if self.shape != "box" else 80.0


CATALOGUE: tuple[BarrettObject, ...] = (
    BarrettObject("tennis_ball", "sphere", 66.0, 66.0, 66.0, 0.058, 0.65),
    BarrettObject("orange", "sphere", 76.0, 76.0, 76.0, 0.19, 0.45),
    BarrettObject("softball", "sphere", 96.0, 96.0, 96.0, 0.19, 0.55),
    BarrettObject("soda_can", "cylinder", 66.0, 66.0, 122.0, 0.37, 0.30),
    BarrettObject("water_bottle", "cylinder", 70.0, 70.0, 210.0, 0.52, 0.35),
    BarrettObject("chips_can", "cylinder", 75.0, 75.0, 250.0, 0.21, 0.45),
    BarrettObject("coffee_tin", "cylinder", 100.0, 100.0, 140.0, 0.45, 0.50),
    BarrettObject("sugar_box", "box", 38.0, 89.0, 175.0, 0.51, 0.55),
    BarrettObject("cracker_box", "box", 60.0, 158.0, 210.0, 0.41, 0.45),
    BarrettObject("wood_block", "box", 70.0, 70.0, 85.0, 0.33, 0.50),
)

OPERATORS: tuple[str, ...] = ("operator_A", "operator_B", "operator_C")

# Geometry (mm, rad).
SPREAD_RADIUS_MM = 25.0
KNUCKLE_MM = 50.0  # spread axis -> inner flexion axis
INNER_MM, OUTER_MM = 70.0, 56.0
OUTER_BEND = math.radians(42.0)
LINK_HALF_MM = (9.0, 7.0)  # link half thickness at the contact side (with the pad)
PAD_S_MM = (12.0, 52.0)  # span of the pad along the outer link
PITCH_MM = (5.0, 6.0)  # cell pitch along / across the finger
PALM_PITCH_MM = 7.0
FINGER_BASES = np.array([[-SPREAD_RADIUS_MM, SPREAD_RADIUS_MM], [-SPREAD_RADIUS_MM, -SPREAD_RADIUS_MM],
                         [SPREAD_RADIUS_MM, 0.0]])
INNER_MAX, OUTER_MAX = 2.44, 0.84

PHYSICS: dict[str, Any] = {
    "g": G,
    "grip_force_n": [2.0, 14.0],  # log-uniform squeeze
    "closing_onset_s": [0.6, 1.1],
    "closing_speed_radps": [1.4, 2.0],
    "closing_ramp_s": 0.08,
    "breakaway_speed_ratio": 0.6,  # outer-link speed after breakaway / inner-link speed before
    "squeeze_s": [0.15, 0.3],
    "pad_compliance_n_per_rad": 150.0,
    "hold_s": [0.3, 0.6],
    "lift_duration_s": [0.8, 1.1],
    "lift_height_m": [0.10, 0.18],
    "swing_delay_s": [0.1, 0.3],
    "swing_frequency_hz": [1.5, 2.0],
    "swing_periods": 1.5,
    "swing_amplitude_m": [0.04, 0.08],
    "standoff_mm": [0.0, 14.0],
    "palm_contact_mm": 3.0,
    "palm_force_ratio": 0.35,
    "grasp_error_mm": 6.0,  # sd of the grasp position error along each axis
    "planner_angle_sd_deg": 12.0,
    "friction_lognormal_sigma": 0.15,
    "load_factor_sd": 0.04,
    "kinetic_ratio": 0.85,
    "slip_damping_per_s": 40.0,
    "load_transfer_s": 0.08,
    "hertz_mm": 1.0,  # patch semi-axis = hertz_mm * (F[N] * R[mm])^(1/3)
    "taxel_noise": 0.03,
    "taxel_offset": [0.0, 0.06],
    "taxel_max": 15.0,
    "strain_per_n": 0.12,
    "strain_tangential_weight": 0.5,
    "strain_offset": [0.02, 0.05],
    "strain_noise": 0.004,
    "joint_noise_rad": 2e-4,
    "empty_closure_rad": [2.2, 2.4],
    "image_px_per_mm": 1.5,
    "image_size_px": [640, 480],
    "catalogue": [asdict(o) for o in CATALOGUE],
}


# --------------------------------------------------------------------------------------------
# Trial plan
# --------------------------------------------------------------------------------------------


BARRETT_CHAIN = Chain(lengths=(INNER_MM, OUTER_MM), offsets=(0.0, OUTER_BEND), half_thickness=LINK_HALF_MM,
                      limits=(INNER_MAX, OUTER_MAX))
BARRETT_STAGES = ((1.0, 1.0 / 3.0), (0.0, 1.0))


@dataclass
class FingerPlan:
    """One finger's grasp, from the closure geometry."""

    closure: Closure
    force_n: float  # normal force of the finger once squeezed
    pad_centre_mm: tuple[float, float]  # contact centre on the pad (along from the tip edge, across)
    axes_mm: tuple[float, float]  # patch semi-axes at 1 N (scaled by F^(1/3))
    angle_rad: float  # patch rotation on the pad
    tip_margin_mm: float  # contact to fingertip along the link
    contact_time_s: float | None  # when the outer link touched
    stop_time_s: float  # when the finger stopped moving (contact, or its limits)

    @property
    def touches(self) -> bool:
        return self.contact_time_s is not None


@dataclass
class TrialPlan(HandPlan):
    """Everything drawn and derived for one Barrett trial (besides what every hand trial has);
    ``offset_mm`` is x toward finger 3, z along the ideal object axis."""

    obj: BarrettObject
    labelled: bool
    spread_rad: float
    misalignment_rad: float
    grasp_px: tuple[float, float]
    angle_deg: float
    grip_force_n: float
    fingers: list[FingerPlan]
    swing_onset_s: float
    swing_frequency_hz: float
    swing_amplitude_m: float

    @property
    def swing_end_s(self) -> float:
        return self.swing_onset_s + PHYSICS["swing_periods"] / self.swing_frequency_hz

    @property
    def capacity_n(self) -> float:
        return self.mu * sum(f.force_n for f in self.fingers if f.touches)


def plan_session(episodes: int, seed: int, duration_s: float) -> list[TrialPlan]:
    """Draws objects, grasps and all per-trial parameters of a session."""
    rng = np.random.default_rng([seed, 0xBA0])
    assignment = assign_objects(rng, len(CATALOGUE), episodes)
    # A session on one day (2017-05-22, between 08:00 and 14:00 UTC), trials 40-80 s apart.
    session_start_ns = 1_495_440_000 * 10**9 + int(rng.integers(0, 6 * 3600 * 10**9))
    start_ns = session_start_ns
    plans = []
    for i in range(episodes):
        r = np.random.default_rng([seed, 0xBA1, i])
        plans.append(plan_trial(i, CATALOGUE[int(assignment[i])], r, start_ns, duration_s, seed))
        start_ns += int(round(r.uniform(40.0, 80.0) * 1e9)) + int(round(duration_s * 1e9))
    return plans


def plan_trial(index: int, obj: BarrettObject, r: np.random.Generator, start_ns: int, duration_s: float,
               seed: int) -> TrialPlan:
    """Draws one trial and derives its closure geometry and timeline."""
    p = PHYSICS
    scale = min(1.0, duration_s / NOMINAL_DURATION_S)
    operator = OPERATORS[int(r.integers(0, len(OPERATORS)))]
    labelled = bool(r.random() < 0.5)
    # Grasp in the image: object pose, planner's angle in 10° steps, position error.
    w_px, h_px = p["image_size_px"]
    obj_px = np.array([r.uniform(0.3, 0.7) * w_px, r.uniform(0.3, 0.7) * h_px])
    axis_deg = float(r.uniform(0.0, 180.0))
    if obj.shape == "sphere":
        angle_deg = 10.0 * int(r.integers(0, 18))
        misalignment = 0.0
    else:
        angle_deg = 10.0 * round((axis_deg + 90.0 + r.normal(0.0, p["planner_angle_sd_deg"])) / 10.0) % 180.0
        misalignment = math.radians((angle_deg - axis_deg) % 180.0 - 90.0)  # 0 when across the axis
    offset = (float(r.normal(0.0, p["grasp_error_mm"])), float(r.normal(0.0, p["grasp_error_mm"])))
    c, s = math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))
    hand_px = obj_px - p["image_px_per_mm"] * np.array([c * offset[0] - s * offset[1], s * offset[0] + c * offset[1]])
    standoff = uniform(r, p["standoff_mm"])
    spread = math.radians(60.0) if obj.shape == "sphere" else abs(float(r.normal(0.0, 0.03)))
    # Forces: the squeeze F; the fingers' normal forces sum to 2F.
    grip = log_uniform(r, p["grip_force_n"])
    if obj.shape == "sphere":
        forces = [2.0 * grip / 3.0] * 3
    else:
        share = float(np.clip(r.normal(0.5, 0.05), 0.35, 0.65))
        forces = [grip * share, grip * (1.0 - share), grip]
    closing_onset = uniform(r, p["closing_onset_s"], scale)
    speed = uniform(r, p["closing_speed_radps"]) / scale
    ramp = p["closing_ramp_s"] * scale
    squeeze = uniform(r, p["squeeze_s"], scale)
    # Closure of each finger against the object's section in its plane.
    e, perp = finger_frames(spread)
    axis_xz = np.array([math.sin(misalignment), math.cos(misalignment)])  # hand frame: ideal axis along z
    centre_xz = np.array(offset)
    stages = [BARRETT_STAGES[0], (0.0, BARRETT_STAGES[1][1] * p["breakaway_speed_ratio"])]
    fingers = []
    for k in range(3):
        section, w = object_section(obj, centre_xz, axis_xz, FINGER_BASES[k], e[k], perp[k], standoff, KNUCKLE_MM)
        closure = close_finger(BARRETT_CHAIN, (0.0, 0.0), stages, section)
        outer = [(ct, ci) for ct, ci in zip(closure.contact_travel, closure.contacts) if ci.link == 1]
        stop_time = time_of_travel(float(closure.knots[-1]), closing_onset, speed, ramp)
        radius = obj.radius_mm
        hertz = p["hertz_mm"] * radius ** (1.0 / 3.0)
        if obj.shape == "sphere":
            axes, lateral, angle = (hertz, hertz), -w, 0.0
        elif obj.shape == "cylinder":
            axes, lateral, angle = (0.6 * hertz, 1.8 * hertz), 0.0, float(misalignment)
        else:
            axes, lateral, angle = (1.0 * hertz, 1.2 * hertz), 0.3 * offset[1], float(misalignment)
        if outer:
            travel, contact = outer[0]
            along = settled_contact_mm(contact, section, float(r.normal(0.0, 1.5)), pad_mm=PAD_S_MM[1] - PAD_S_MM[0])
            centre = (along, PAD_COLS * PITCH_MM[1] / 2.0 + float(np.clip(lateral, -6.0, 6.0)))
            fingers.append(FingerPlan(closure, forces[k], centre, axes, angle, along + OUTER_MM - PAD_S_MM[1],
                                      time_of_travel(travel, closing_onset, speed, ramp), stop_time))
        else:  # the outer link never reached the object: no pad contact, no load
            fingers.append(FingerPlan(closure, 0.0, (0.0, 0.0), axes, angle, 0.0, None, stop_time))
    palm_force = 0.0
    if standoff < p["palm_contact_mm"] and all(f.touches for f in fingers):
        palm_force = p["palm_force_ratio"] * sum(f.force_n for f in fingers) * (1.0 - standoff / p["palm_contact_mm"])
    palm_centre = (PAD_ROWS * PALM_PITCH_MM / 2.0 + offset[0], PAD_COLS * PALM_PITCH_MM / 2.0 + offset[1])
    closing_end = max(f.stop_time_s for f in fingers) + squeeze
    lift_onset = closing_end + uniform(r, p["hold_s"], scale)
    lift_duration = uniform(r, p["lift_duration_s"], scale)
    swing_onset = lift_onset + lift_duration + uniform(r, p["swing_delay_s"], scale)
    swing_frequency = uniform(r, p["swing_frequency_hz"]) / scale
    # a slow closing must not push the check past the end: the swing is then brisker
    time_left = max(duration_s - 0.3 * scale - swing_onset, 0.2 * scale)
    swing_frequency = max(swing_frequency, p["swing_periods"] / time_left)
    radius = 0.5 * obj.width_mm
    load = float(r.normal(1.0, p["load_factor_sd"])) + 0.5 * (offset[0] ** 2 + offset[1] ** 2) / radius**2
    load += 0.4 * math.sin(misalignment) ** 2
    return TrialPlan(
        name=f"trial_{index:03d}",
        index=index,
        obj=obj,
        operator=operator,
        labelled=labelled,
        start_time_ns=start_ns,
        duration_s=duration_s,
        scale=scale,
        spread_rad=spread,
        offset_mm=offset,
        misalignment_rad=misalignment,
        standoff_mm=standoff,
        grasp_px=(float(hand_px[0]), float(hand_px[1])),
        angle_deg=float(angle_deg),
        grip_force_n=grip,
        mu=obj.friction * float(np.exp(r.normal(0.0, p["friction_lognormal_sigma"]))),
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
        lift_duration_s=lift_duration,
        lift_height_m=uniform(r, p["lift_height_m"], scale**2),
        swing_onset_s=swing_onset,
        swing_frequency_hz=swing_frequency,
        swing_amplitude_m=uniform(r, p["swing_amplitude_m"], scale**2),
        empty_closure=uniform(r, p["empty_closure_rad"]),
        noise_seed=(seed, 0xBA2, index),
    )


# --------------------------------------------------------------------------------------------
# Dynamics: lift, swing and slip
# --------------------------------------------------------------------------------------------


def hand_acceleration(plan: TrialPlan, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vertical (up) and lateral acceleration (m/s²) of the hand: lift, then swing."""
    _, _, a_up = min_jerk(t, plan.lift_onset_s, plan.lift_duration_s)
    a_up = a_up * plan.lift_height_m
    duration = plan.swing_end_s - plan.swing_onset_s
    tau = np.clip((t - plan.swing_onset_s) / duration, 0.0, 1.0)
    omega = 2.0 * math.pi * plan.swing_frequency_hz
    x = plan.swing_amplitude_m * np.sin(omega * (t - plan.swing_onset_s)) * np.sin(math.pi * tau) ** 2
    x = np.where((t > plan.swing_onset_s) & (t < plan.swing_end_s), x, 0.0)
    a_side = np.gradient(np.gradient(x, DENSE_DT_S), DENSE_DT_S)
    return a_up, a_side


def simulate(plan: TrialPlan) -> Dynamics:
    """The lift-and-swing window of a trial."""
    end = min(plan.duration_s, plan.swing_end_s + 0.3 * plan.scale)
    touching = [f for f in plan.fingers if f.touches]
    margin = float(np.mean([f.tip_margin_mm for f in touching])) if touching else 0.0
    slide_length = float(np.clip(margin + 0.4 * plan.obj.width_mm / 2.0, 6.0, 45.0))
    p = PHYSICS
    return simulate_lift(plan.lift_onset_s, end, mass_kg=plan.obj.mass_kg, load_factor=plan.load_factor,
                         capacity_n=plan.capacity_n, slide_length_mm=slide_length,
                         accelerations=lambda t: hand_acceleration(plan, t),
                         load_transfer_s=p["load_transfer_s"] * plan.scale, kinetic_ratio=p["kinetic_ratio"],
                         damping_per_s=p["slip_damping_per_s"])


# --------------------------------------------------------------------------------------------
# Samples
# --------------------------------------------------------------------------------------------

# Cell k is row k // 8 of 3 (across the finger), column k % 8 of 8 (along it, 0 at the fingertip):
# the 3 x 8 grid of CONTRACT §3, row-major. Sub-samples are (along, across) in mm.
CELL_ALONG_ACROSS = np.array([(k % PAD_ROWS, k // PAD_ROWS) for k in range(CELLS)])
FINGER_POINTS = cell_subsamples(CELL_ALONG_ACROSS, PITCH_MM)
PALM_POINTS = cell_subsamples(CELL_ALONG_ACROSS, (PALM_PITCH_MM, PALM_PITCH_MM))


@dataclass
class SensorNoise:
    """Per-trial sensor imperfections; the noise stream is drawn block by block."""

    rng: np.random.Generator
    taxel_offset: np.ndarray  # [4, 24]
    strain_offset: np.ndarray  # [3]
    stamp_offset_s: float

    @classmethod
    def draw(cls, plan: TrialPlan) -> SensorNoise:
        rng = np.random.default_rng(list(plan.noise_seed))
        lo, hi = PHYSICS["taxel_offset"]
        slo, shi = PHYSICS["strain_offset"]
        return cls(rng, rng.uniform(lo, hi, (len(PADS), CELLS)), rng.uniform(slo, shi, 3), float(rng.uniform(0, 1e-3)))


def _finger_q(plan: TrialPlan, f: FingerPlan, t: np.ndarray, force: np.ndarray, slip: np.ndarray) -> np.ndarray:
    """Joint angles ``[n, 2]`` of a finger before any drop: closing path, pad compliance, slip."""
    q = f.closure.at(travel_at(t, plan.closing_onset_s, plan.closing_speed, plan.closing_ramp_s))
    if not f.touches:
        return q
    advance = force / PHYSICS["pad_compliance_n_per_rad"] + 0.5 * slip / OUTER_MM
    if len(f.closure.contacts) > 1:  # breakaway: the outer link alone presses on
        q[:, 1] += advance
    else:
        q += advance[:, None] * np.array([1.0, 1.0 / 3.0])
    return q


def finger_state(plan: TrialPlan, dyn: Dynamics, t: np.ndarray) -> dict[str, np.ndarray]:
    """Noise-free joint angles ``[n, 3, 2]``, finger forces and tangential loads ``[n, 3]``, slip."""
    t = np.asarray(t, float)
    slip, load, tangential = dyn.at(t)
    q = np.zeros((len(t), 3, 2))
    force = np.zeros((len(t), 3))
    for k, f in enumerate(plan.fingers):
        if f.touches:
            force[:, k] = f.force_n * min_jerk_pos(t, f.stop_time_s, plan.squeeze_s) * load
        q[:, k] = _finger_q(plan, f, t, force[:, k], slip)
        if dyn.drop_s is not None:
            # the object fell out: the fingers snap shut from where they were
            t_d = np.array([dyn.drop_s - DENSE_DT_S])
            s_d, l_d, _ = dyn.at(t_d)
            f_d = f.force_n * min_jerk_pos(t_d, f.stop_time_s, plan.squeeze_s) * l_d if f.touches else np.zeros(1)
            q_d = _finger_q(plan, f, t_d, f_d, s_d)[0]
            target = np.minimum(np.maximum([plan.empty_closure, plan.empty_closure / 3.0], q_d), [INNER_MAX, OUTER_MAX])
            snap = min_jerk_pos(t, dyn.drop_s, 0.25 * plan.scale)[:, None]
            q[:, k] = np.where((t >= dyn.drop_s)[:, None], q_d + (target - q_d) * snap, q[:, k])
    total = force.sum(axis=1, keepdims=True)
    tangential_k = np.where(total > 0, tangential[:, None] * force / np.maximum(total, 1e-9), 0.0)
    return {"q": q, "force": force, "tangential": tangential_k, "slip": slip, "load": load}


def taxels_at(plan: TrialPlan, state: dict[str, np.ndarray]) -> np.ndarray:
    """Noise-free cell pressures ``[n, 4, 24]`` in N/cm²."""
    n = len(state["slip"])
    out = np.zeros((n, len(PADS), CELLS))
    for k, f in enumerate(plan.fingers):
        F = state["force"][:, k]
        active = F > 1e-4
        if not f.touches or not active.any():
            continue
        idx = np.flatnonzero(active)
        grow = F[idx] ** (1.0 / 3.0)
        axes = np.asarray(f.axes_mm)[None, :] * grow[:, None]
        centre = np.tile(np.asarray(f.pad_centre_mm), (len(idx), 1))
        centre[:, 0] -= 0.8 * state["slip"][idx]  # the contact runs toward the fingertip
        out[idx, k] = 100.0 * patch_cells(FINGER_POINTS, centre, axes, f.angle_rad, F[idx],
                                          flat=plan.obj.shape == "box")
    if plan.palm_force_n > 0:
        F = plan.palm_force_n * np.clip(1.0 - state["slip"] / 2.0, 0.0, 1.0)
        F = F * (state["force"].sum(axis=1) / max(sum(f.force_n for f in plan.fingers), 1e-9))
        idx = np.flatnonzero(F > 1e-4)
        if idx.size:
            hertz = PHYSICS["hertz_mm"] * plan.obj.radius_mm ** (1.0 / 3.0) * F[idx] ** (1.0 / 3.0)
            axes = np.stack([hertz, hertz * (1.8 if plan.obj.shape == "cylinder" else 1.0)], axis=-1)
            centre = np.tile(np.asarray(plan.palm_centre_mm), (len(idx), 1))
            out[idx, 3] = 100.0 * patch_cells(PALM_POINTS, centre, axes, plan.misalignment_rad, F[idx],
                                              flat=plan.obj.shape == "box")
    return out


@dataclass
class Block:
    """One block of samples as the sensors report them."""

    tactile_t_ns: np.ndarray
    joint_t_ns: np.ndarray
    taxels: np.ndarray  # [n, 4, 24] N/cm²
    strain: np.ndarray  # [n, 3]
    position: np.ndarray  # [n, 8] rad (at the joint stamps)
    velocity: np.ndarray  # [n, 8] rad/s
    csv_position: np.ndarray  # [n, 8] rad (at the tactile stamps)


def _joint_vector(plan: TrialPlan, q: np.ndarray) -> np.ndarray:
    """``[n, 3, 2]`` finger angles -> the 8 JointState positions in :data:`JOINT_NAMES` order."""
    spread = np.full(len(q), plan.spread_rad)
    return np.stack([spread, q[:, 0, 0], q[:, 0, 1], spread, q[:, 1, 0], q[:, 1, 1], q[:, 2, 0], q[:, 2, 1]], axis=-1)


def sample_block(plan: TrialPlan, dyn: Dynamics, noise: SensorNoise, k0: int, k1: int, rate_hz: float) -> Block:
    """Samples ``k0 .. k1 - 1`` of a trial."""
    p = PHYSICS
    rng = noise.rng
    n = k1 - k0
    t = noise.stamp_offset_s + np.arange(k0, k1) / rate_hz
    t_tact = t + rng.normal(0.0, 2e-4, n).clip(-5e-4, 5e-4)
    t_joint = t + 0.4 / rate_hz + rng.normal(0.0, 2e-4, n).clip(-5e-4, 5e-4)
    state = finger_state(plan, dyn, t_tact)
    clean = taxels_at(plan, state)
    taxels = clean + noise.taxel_offset[None] + rng.normal(0.0, p["taxel_noise"], clean.shape)
    taxels = np.clip(taxels, 0.0, p["taxel_max"]).astype(np.float32)
    load = state["force"] + p["strain_tangential_weight"] * state["tangential"]
    strain = p["strain_per_n"] * load + noise.strain_offset[None] + rng.normal(0.0, p["strain_noise"], (n, 3))
    h = 5e-4
    pos = _joint_vector(plan, finger_state(plan, dyn, t_joint)["q"])
    vel = (_joint_vector(plan, finger_state(plan, dyn, t_joint + h)["q"])
           - _joint_vector(plan, finger_state(plan, dyn, t_joint - h)["q"])) / (2 * h)
    joint_noise = rng.normal(0.0, p["joint_noise_rad"], (n, len(JOINT_NAMES)))
    csv_pos = _joint_vector(plan, state["q"]) + joint_noise
    pos = pos + joint_noise
    start = plan.start_time_ns
    return Block(
        tactile_t_ns=start + np.round(t_tact * 1e9).astype(np.int64),
        joint_t_ns=start + np.round(t_joint * 1e9).astype(np.int64),
        taxels=taxels,
        strain=strain,
        position=pos,
        velocity=vel,
        csv_position=csv_pos,
    )


# --------------------------------------------------------------------------------------------
# Writers
# --------------------------------------------------------------------------------------------


class BagSink:
    """Streams tactile arrays and joint states into a ROS 1 or ROS 2 bag (sqlite3 or MCAP).

    ROS 1 bags use the ROS 1 (Noetic) definitions, whose Header carries ``seq``, as the real
    driver's bags do.
    """

    def __init__(self, path: Path, storage: str, effort_joints: Sequence[int]) -> None:
        self.seq = 0
        self.effort_joints = list(effort_joints)
        self.bag = BagWriter(path, storage, store=ros1_typestore(TACTILE_TYPE) if storage == "ros1" else None)
        self.tact = self.bag.add(TOPICS["taxels"], TACTILE_TYPE)
        self.joints = self.bag.add(TOPICS["joints"], JOINT_TYPE)
        self.Tactile = self.bag.types[TACTILE_TYPE]
        self.JointState = self.bag.types[JOINT_TYPE]

    def write(self, block: Block, latency_ns: np.ndarray) -> None:
        names = list(JOINT_NAMES)
        effort = np.zeros(len(JOINT_NAMES))
        header = self.bag.header
        for i in range(len(block.tactile_t_ns)):
            t_tact, t_joint = int(block.tactile_t_ns[i]), int(block.joint_t_ns[i])
            cells = block.taxels[i]
            msg = self.Tactile(header=header(t_tact, "bhand_palm_link", self.seq), finger1=cells[0],
                               finger2=cells[1], finger3=cells[2], palm=cells[3])
            self.bag.write(self.tact, t_tact + int(latency_ns[i, 0]), msg)
            effort = effort.copy()
            effort[self.effort_joints] = block.strain[i]
            js = self.JointState(header=header(t_joint, "", self.seq), name=names, position=block.position[i],
                                 velocity=block.velocity[i], effort=effort)
            self.bag.write(self.joints, t_joint + int(latency_ns[i, 1]), js)
            self.seq += 1

    def close(self) -> None:
        self.bag.close()


class CsvSink(CsvRows):
    """Streams ``barrett.csv`` rows."""

    COLUMNS = (["t_ns"] + [f"{pad}_{k}" for pad in PADS for k in range(CELLS)] + [f"strain_{k}" for k in range(3)]
               + [f"pos_{j}" for j in JOINT_NAMES])

    def __init__(self, path: Path) -> None:
        super().__init__(path, self.COLUMNS)

    def write(self, block: Block, latency_ns: np.ndarray) -> None:
        n = len(block.tactile_t_ns)
        values = np.concatenate([block.taxels.reshape(n, -1).astype(float), block.strain, block.csv_position], axis=1)
        write_csv_rows(self.f, block.tactile_t_ns, values)


OUTPUT_NAMES = ("grasp.bag", "grasp", "barrett.csv")


def assess(block: Block, k: int) -> float:
    """q of sample ``k`` of a block, from the values as written (each finger's largest cell, its strain)."""
    return grasp_quality(block.taxels[k, :FINGERS].max(axis=1), block.strain[k], ASSESSMENT)


def q_label(q_closed: float, q_final: float) -> str:
    """The label the converter's assessment gives a trial of these q (Guo et al.: above the
    threshold when closed and still at the end)."""
    return "stable" if ASSESSMENT.stable_grasp(q_closed, q_final) else "unstable"


def write_trial(trial_dir: Path, plan: TrialPlan, dyn: Dynamics, storage: str, rate_hz: float,
                progress: Callable[[int], None] | None) -> dict[str, Any]:
    """Generates and streams the samples of one trial; returns the assessment at the two moments."""
    clear_outputs(trial_dir, OUTPUT_NAMES)
    if storage == "csv":
        sink: BagSink | CsvSink = CsvSink(trial_dir / "barrett.csv")
    else:
        sink = BagSink(trial_dir / ("grasp.bag" if storage == "ros1" else "grasp"), storage, [1, 4, 6])
    noise = SensorNoise.draw(plan)
    latency_rng = np.random.default_rng([*plan.noise_seed, 1])
    n_samples = int(round(plan.duration_s * rate_hz))
    closed_k = min(n_samples - 1, max(0, int(round((plan.closing_end_s - noise.stamp_offset_s) * rate_hz))))
    q_closed = q_final = float("nan")
    try:
        for k0 in range(0, n_samples, BLOCK):
            k1 = min(n_samples, k0 + BLOCK)
            block = sample_block(plan, dyn, noise, k0, k1, rate_hz)
            latency = latency_rng.uniform(0.02, 0.15, (k1 - k0, 2)) / rate_hz * 1e9
            sink.write(block, latency)
            if k0 <= closed_k < k1:
                q_closed = assess(block, closed_k - k0)
            if k1 == n_samples:
                q_final = assess(block, -1)
            if progress is not None:
                progress(k1 - k0)
    finally:
        sink.close()
    return {"q_closed": q_closed, "q_final": q_final, "samples": n_samples}


def trial_ground_truth(plan: TrialPlan, dyn: Dynamics, assessed: dict[str, Any]) -> dict[str, Any]:
    clock = Clock(plan.start_time_ns, plan.duration_s)
    label = "stable" if plan.capacity_n >= dyn.peak_demand_n else "unstable"
    assessed_label = q_label(assessed["q_closed"], assessed["q_final"])
    return {
        "object": plan.obj.name,
        "label": label,
        "label_in_trial_json": plan.labelled,
        "q_closed": assessed["q_closed"],
        "q_final": assessed["q_final"],
        "q_label": assessed_label,
        "q_agrees": assessed_label == label,
        "operator": plan.operator,
        **clock.recording(plan.closing_onset_s, plan.lift_onset_s),
        "contact_ns": [None if f.contact_time_s is None else clock.ns(f.contact_time_s) for f in plan.fingers],
        "closing_end_ns": clock.ns(plan.closing_end_s),
        "lift_end_ns": clock.ns(plan.lift_onset_s + plan.lift_duration_s),
        "swing_ns": [clock.ns(plan.swing_onset_s), clock.ns(plan.swing_end_s)],
        **lift_truth(clock, dyn, plan.obj, plan.mu),
        "grip_params": {
            "grip_force_n": plan.grip_force_n,
            "finger_force_n": [f.force_n for f in plan.fingers],
            "palm_force_n": plan.palm_force_n,
            "spread_rad": plan.spread_rad,
            "standoff_mm": plan.standoff_mm,
            "offset_mm": list(plan.offset_mm),
            "misalignment_deg": math.degrees(plan.misalignment_rad),
            "closed_joints_rad": [[float(v) for v in f.closure.final] for f in plan.fingers],
            "pad_contact_mm": [list(f.pad_centre_mm) if f.touches else None for f in plan.fingers],
            "breakaway": [bool(f.touches and len(f.closure.contacts) > 1) for f in plan.fingers],
            **margin_truth(plan.load_factor, plan.capacity_n, dyn),
            "lift_height_m": plan.lift_height_m,
            "swing_frequency_hz": plan.swing_frequency_hz,
            "swing_amplitude_m": plan.swing_amplitude_m,
        },
    }


def synth_barrett_session(
    out: Path,
    *,
    episodes: int = 8,
    seed: int = 0,
    duration_s: float = 6.0,
    rate_hz: float = 100.0,
    storage: str = "ros1",
    progress: Callable[[int], None] | None = None,
) -> dict:
    """Writes a synthetic raw Barrett hand session (CONTRACT §3) and its ground truth.

    Args:
        out: Session folder; trial folders ``trial_000``, ``trial_001``, ... are written in it.
        episodes: Number of trials.
        seed: Seed; the same arguments give the same data.
        duration_s: Length of each recording (the timeline is compressed below 6 s; above, the
            hand holds still after the swing).
        rate_hz: Rate of both the tactile arrays and the joint states.
        storage: ``"ros1"`` (``trial_XXX/grasp.bag``), ``"ros2"`` (ROS 2 bag folder
            ``trial_XXX/grasp/``, sqlite3), ``"mcap"`` (ROS 2 bag folder with MCAP storage) or
            ``"csv"`` (``trial_XXX/barrett.csv``).
        progress: Called with the number of samples (one tactile array and one joint state, or
            one CSV row) written since its last call.

    Returns:
        The ground truth, also written to ``out/ground_truth.json``.

    Raises:
        ValueError: On a bad argument.
    """

    def trial(trial_dir: Path, plan: TrialPlan) -> tuple[dict[str, Any], dict[str, Any]]:
        dyn = simulate(plan)
        truth = trial_ground_truth(plan, dyn, write_trial(trial_dir, plan, dyn, storage, rate_hz, progress))
        meta: dict[str, Any] = {"object": plan.obj.name}
        if plan.labelled:
            meta["label"] = truth["label"]
        meta.update({
            "operator": plan.operator,
            "start_time_ns": plan.start_time_ns,
            "grasp": {"x": round(plan.grasp_px[0], 1), "y": round(plan.grasp_px[1], 1), "angle_deg": plan.angle_deg},
            "notes": f"synthetic Barrett trial: {outcome(truth)} during the lift-and-swing check",
        })
        return truth, meta

    return write_hand_session(out, source="barrett", storages=STORAGES, episodes=episodes, seed=seed,
                              duration_s=duration_s, rate_hz=rate_hz, storage=storage, plans=plan_session,
                              trial=trial, parameters={"topics": TOPICS, "assessment": ASSESSMENT.used(FINGERS),
                                                       "physics": PHYSICS})
