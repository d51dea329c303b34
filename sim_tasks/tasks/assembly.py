"""Assembly, one hand holds and the other assembles: cap screwing and peg in hole.

Both tasks share ``StagedAssemblyTask``: six subtask stages reached strictly in order (latched), a staged
reward with one term per stage reached, success at the last stage, and the failure tags below.
Embodiments of the ``aloha`` family (any robot whose ``left`` / ``right`` effectors have a gripper with
opposing fingers): the left arm holds the part standing on the table (bottle / base), the right arm
brings the other part (cap / peg) to it.

Stages, common form: (1) the left gripper grasps the held part (both fingers touch it); (2) the right
gripper grasps its part and lifts it (both fingers touch it, it is off the table); (3) the parts are
aligned; (4) the assembly motion is under way; (5) it is verified complete; (6) both grippers are off
both parts while (5) still holds. ``info["stage"]`` is the number of stages reached (0..6), and
``info["reached_<stage>"]`` (bools, in stage order) say which were (an evaluation averages them into
the share of episodes that got that far).

Reward: one term per stage, ``1.0`` once that stage has been reached in order (they sum to the stage
index). Success: stage 6 reached and its condition (assembled, nothing touching) holds now.

Failure tags: ``wrong_sequence`` — the condition of a stage holds while an earlier stage has not been
reached yet (e.g. the right lifts its part before the left holds the other, or the peg goes in without
having been grasped); ``grasp_slip`` — the right's part touched the table after it had been lifted and
before it was aligned, or the left gripper lost the held part for ``slip_steps`` control steps before
stage 5; ``contact_collision`` — the two grippers touched, the right gripper touched the held part, the
left gripper touched the right's part, or the two parts met with a normal force above
``impact_force_n`` (e.g. the peg rammed into the base's top face, the cap into the bottle's top).

Cap screwing — ``sim_tasks/ScrewCap-v0``
    Stages: ``grasp_bottle_left``, ``grasp_cap_right``, ``align_cap_to_bottle`` (thread engaged),
    ``screw_clockwise`` (at least ``screw_start_turns`` turned), ``verify_tight`` (at least
    ``turns_to_tighten - turn_tolerance`` turns and the cap's inner top within ``seat_tolerance_m`` of
    the neck's rim), ``release_both``.

    Scene: a square bottle (5.6 cm, 9 cm tall, on the table, yaw 0) with a round neck (2.8 cm,
    3.5 cm long; it collides as a capsule, whose round top is the thread's lead-in) and a round cap
    (3.8 cm across, 1.8 cm tall, open side down on the table). The left grips the bottle's sides and
    keeps it from turning with the cap; the right grips the cap's rim from above and turns it with
    ``wrist_rotate``. ``turns_to_tighten`` (1.5) turns are more than the wrist's whole range (2 pi),
    so tightening takes at least two grasps; the scripted expert turns 120 degrees per grasp (five
    turn-and-regrasp cycles).

    Thread model: the cap is a free body. The bottle carries a small "thread follower" body with a
    slide and a hinge about the neck axis, tied by a joint equality ``slide = pitch / (2 pi) * hinge``
    (clockwise seen from above is a negative hinge angle and moves the follower down). The hinge has
    armature (1e-3) and the equality a stiff solimp so that the coupling does not sag; the hinge's
    frictionloss (0.01 N m) is the thread friction, so a released cap holds still; its range ends at
    ``turns_to_tighten`` turns, the seated stop (the cap has no inner top face touching the rim: a rim
    contact would fight the equality). Before seating, the cap's hidden inner skirt (a ring
    of boxes, ``cap_clearance_m`` radial clearance) lets it slide down over the neck only when it is
    centred on it. When its centre comes down to the thread's start (``turns_to_tighten * pitch``
    above the seated height) within ``engage_radius_m`` of the axis and within ``engage_tilt_rad`` of
    upright, the task engages the thread: it zeroes the follower's joints and switches on a weld
    between the follower and the cap (``data.eq_active``), with the weld's relative pose set to the
    cap's current yaw on the axis (the skirt's lead-in centres it by at most the clearance). From then
    on turning the cap is the only way to move it along the neck. Unscrewing past the start
    (``disengage_rad``) switches the weld off and the cap is free again. The weld's relative pose
    lives in ``model.eq_data``, which MuJoCo's state does not hold, so it travels through
    ``get_state``/``set_state``.

    ``environment_state`` (8): bottle x, y; cap x, y, z (world, m); cap angle (rad, clockwise turned on
    the thread, 0 while not engaged); cap depth (m, advance along the thread); stage index. With
    ``alignment_state`` (11), then the cap centre's offset from the thread start in the bottle's frame,
    squashed (``tanh(offset / 5 mm)`` across, ``tanh(offset / 2 cm)`` along the axis) so that the 1.2 mm
    the thread allows stays visible after per-feature normalization. Object
    quaternions are left out: both parts stay upright and the bottle's yaw is fixed, the cap is round,
    so those components are near-constant and per-feature normalization would blow small knocks up;
    the bottle's z is 0 throughout.

    Randomization: bottle uniform in ``bottle_x_range_m`` x ``bottle_y_range_m`` (upright), cap uniform
    in ``cap_x_range_m`` x ``cap_y_range_m``, open side down, yaw uniform in [-pi, pi).

    Metrics: ``turns`` (clockwise, since engagement), ``seat_gap_m`` (cap's inner top above the neck's
    rim), ``engaged``, ``tight``.

Peg in hole — ``sim_tasks/PegInHole-v0``
    Stages: ``grasp_base_left``, ``grasp_peg_right``, ``align_peg_to_hole`` (peg upright within
    ``align_tilt_rad``, its axis within ``align_radius_m`` of the hole's, its tip at most
    ``align_height_m`` above the hole), ``insert_peg`` (tip at least ``enter_depth_m`` into the hole),
    ``verify_inserted`` (tip at least ``depth_threshold_m`` deep, peg within ``align_tilt_rad`` of the
    hole's axis), ``release_both``.

    Scene: the base is a 6 cm block with a square hole of side ``2 * peg_radius_m +
    hole_clearance_m`` (2.3 cm by default: 1.5 mm of play a side) and depth ``hole_depth_m`` (3 cm),
    built from a bottom plate and four walls; it stands on the table and the left grips its sides.
    The peg is a round cylinder (2 cm, 8 cm long) standing upright; the right grips it near the top
    from above.

    ``environment_state`` (8): base x, y, yaw (rad); peg x, y, z (world, m); peg depth (m, how far the
    tip is below the hole's top, 0 above it or outside the hole); stage index. With ``alignment_state``
    (11), then the tip's offset from the centre of the hole's mouth in the base's frame, squashed as the
    cap's.

    Randomization: base uniform in ``base_x_range_m`` x ``base_y_range_m`` with yaw in
    ``base_yaw_range_rad``; peg upright, uniform in ``peg_x_range_m`` x ``peg_y_range_m``.

    Metrics: ``depth_m``, ``lateral_offset_m`` (peg axis to hole axis at the tip), ``tilt_rad``,
    ``inserted``.

Version history: ScrewCap-v0, PegInHole-v0 — first release.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import Any, ClassVar

import mujoco
import numpy as np

from sim_tasks.checks import at_least, positive, within
from sim_tasks.embodiments.base import Embodiment
from sim_tasks.geometry import tilt_of, yaw_of, yaw_quat
from sim_tasks.registry import embodiments_in_family
from sim_tasks.tasks.base import Task, TaskConfig, joint_address, place_free_body
from sim_tasks.tasks.contacts import contact_codes, geom_lut, touching

SCREW_CAP_STAGES = (
    "grasp_bottle_left",
    "grasp_cap_right",
    "align_cap_to_bottle",
    "screw_clockwise",
    "verify_tight",
    "release_both",
)
PEG_IN_HOLE_STAGES = (
    "grasp_base_left",
    "grasp_peg_right",
    "align_peg_to_hole",
    "insert_peg",
    "verify_inserted",
    "release_both",
)

# contact group flags
_TABLE, _HELD, _PART = 1, 2, 4
_LA, _LB, _LP, _RA, _RB, _RP = 8, 16, 32, 64, 128, 256
_LEFT, _RIGHT = _LA | _LB | _LP, _RA | _RB | _RP

#: scales of the squashed alignment error in the env state (m): tanh(error / scale) keeps a millimetre
#: at ~0.2 of the feature's range across the play, where the raw world positions spread over ~10 cm
#: (per-feature normalization would leave a millimetre at ~0.03 of a standard deviation)
ALIGN_SCALE_XY_M = 0.005
ALIGN_SCALE_Z_M = 0.02


def squashed_alignment(error: np.ndarray) -> list[float]:
    """Alignment features: the (x, y, z) error of a part to its mating point in the held object's frame,
    squashed by tanh(error / scale). The parts' tilts stay out, as their quaternions do: the expert keeps
    them upright, so they are near-constant and normalization would blow small knocks up."""
    scale = np.array([ALIGN_SCALE_XY_M, ALIGN_SCALE_XY_M, ALIGN_SCALE_Z_M])
    return np.tanh(np.asarray(error) / scale).tolist()


@dataclass(frozen=True)
class AssemblyConfig(TaskConfig):
    """Settings both assembly tasks share (SI units)."""

    #: the right's part counts as lifted when its lowest point is this far above the table (m)
    lift_height_m: float = positive(0.004)
    #: control steps without left-finger contact on the held part that count as a slip
    slip_steps: int = at_least(1, default=5)
    #: part-to-part normal contact force that counts as a collision (N)
    impact_force_n: float = positive(40.0)
    #: end the env state with the part's squashed offset from its mating point (``squashed_alignment``;
    #: 3 more values). Off by default: it did not help peg-in-hole ACT and Diffusion nor cap ACT (README)
    alignment_state: bool = False


class StagedAssemblyTask[C: AssemblyConfig](Task[C]):
    """Held part (left) + moved part (right), six latched stages; subclasses define stages 3-5."""

    supported_embodiments = embodiments_in_family("aloha")
    stages: ClassVar[tuple[str, ...]] = ()
    #: body names of the part the left holds and of the part the right brings
    held_body: ClassVar[str] = ""
    part_body: ClassVar[str] = ""
    #: prefix of the ``alignment_state`` names (``<part>_err_x`` ...)
    alignment_part: ClassVar[str] = ""

    # ----- binding -----
    def bind(self, model: mujoco.MjModel, embodiment: Embodiment) -> None:
        held = self._body_geoms(model, self.held_body)
        part = self._body_geoms(model, self.part_body)
        self._held_geoms, self._part_geoms = held, part
        collides = (model.geom_contype[part] != 0) | (model.geom_conaffinity[part] != 0)
        self._part_collision_geoms = part[collides]
        self._model = model
        # per gripper: its first finger (A), the fingers opposing it (B) and the palm (P); a grasp is
        # A and B both touching the part
        groups: dict[int, np.ndarray | int] = {_TABLE: model.geom("table").id, _HELD: held, _PART: part}
        for side, (fa, fb, fp) in (("left", (_LA, _LB, _LP)), ("right", (_RA, _RB, _RP))):
            grip = embodiment.gripper(side)
            if grip is None or len(grip.finger_geoms) < 2:
                raise ValueError(f"{self.name} needs a gripper with opposing fingers on the {side} effector")
            groups[fa] = grip.finger_geoms[0]
            groups[fb] = np.concatenate(grip.finger_geoms[1:])
            groups[fp] = grip.palm_geoms
        self._lut = geom_lut(model, groups)
        # every geom that counts as the effector touching must be in one of its groups
        for side, flags in (("left", _LEFT), ("right", _RIGHT)):
            if not np.all(self._lut[embodiment.effector_geoms(side)] & flags):
                raise ValueError(f"{self.name}: {side} effector geoms outside its gripper's fingers and palm")
        self._held_qadr, self._held_dofadr = self._free_joint(model, self.held_body)
        self._part_qadr, self._part_dofadr = self._free_joint(model, self.part_body)
        self._part_bid = model.body(self.part_body).id
        self._held_bid = model.body(self.held_body).id
        self._force = np.zeros(6)
        self.bind_parts(model)
        self._reset_episode_state()

    # ----- read-only accessors (experts plan from these) -----
    def held_pos(self, data: mujoco.MjData) -> np.ndarray:
        """Position of the held part's free joint (its state after the last step)."""
        q = self._held_qadr
        return data.qpos[q : q + 3].copy()

    def held_mat(self, data: mujoco.MjData) -> np.ndarray:
        """Rotation matrix of the held part's body (from the last kinematics pass)."""
        return data.xmat[self._held_bid].reshape(3, 3).copy()

    def part_pos(self, data: mujoco.MjData) -> np.ndarray:
        """Position of the moved part's body (from the last kinematics pass)."""
        return data.xpos[self._part_bid].copy()

    @staticmethod
    def _body_geoms(model: mujoco.MjModel, body: str) -> np.ndarray:
        """Geoms of ``body`` and of its descendants."""
        root = model.body(body).id
        bodies = [b for b in range(model.nbody) if root in _ancestors(model, b)]
        return np.flatnonzero(np.isin(model.geom_bodyid, bodies))

    @staticmethod
    def _free_joint(model: mujoco.MjModel, body: str) -> tuple[int, int]:
        return joint_address(model, f"{body}_joint")

    @abc.abstractmethod
    def bind_parts(self, model: mujoco.MjModel) -> None:
        """Resolve the subclass's own names."""

    # ----- episode -----
    def _reset_episode_state(self) -> None:
        self._reached = 0
        self._left_lost_steps = 0
        self.reset_parts()

    def reset_parts(self) -> None:  # noqa: B027 - optional hook
        """Reset the subclass's episode variables."""

    def place(self, data: mujoco.MjData, qadr: int, dofadr: int, pos: np.ndarray, yaw: float) -> None:
        """Put a free body at ``pos`` with ``yaw``, at rest."""
        place_free_body(data, qadr, dofadr, pos, yaw_quat(yaw))

    # ----- contacts and conditions -----
    def contacts(self, data: mujoco.MjData) -> dict[str, bool]:
        codes = contact_codes(data, self._lut)
        return {
            "left_grasp": touching(codes, _HELD, _LA) and touching(codes, _HELD, _LB),
            "right_grasp": touching(codes, _PART, _RA) and touching(codes, _PART, _RB),
            "left_on_held": touching(codes, _HELD, _LEFT),
            "any_on_parts": touching(codes, _HELD | _PART, _LEFT | _RIGHT),
            "part_on_table": touching(codes, _PART, _TABLE),
            "grippers": touching(codes, _LEFT, _RIGHT),
            "right_on_held": touching(codes, _HELD, _RIGHT),
            "left_on_part": touching(codes, _PART, _LEFT),
        }

    def part_force(self, model: mujoco.MjModel, data: mujoco.MjData) -> float:
        """Largest normal force (N) of a contact between the two parts."""
        n = data.ncon
        if n == 0:
            return 0.0
        c1 = self._lut[data.contact.geom1[:n]]
        c2 = self._lut[data.contact.geom2[:n]]
        pair = (((c1 & _HELD) != 0) & ((c2 & _PART) != 0)) | (((c2 & _HELD) != 0) & ((c1 & _PART) != 0))
        best = 0.0
        for i in np.flatnonzero(pair):
            mujoco.mj_contactForce(model, data, int(i), self._force)
            best = max(best, float(self._force[0]))
        return best

    def part_lowest_z(self, model: mujoco.MjModel, data: mujoco.MjData) -> float:
        """World z of the lowest point of the right's part (its geoms' bounding boxes)."""
        lo = np.inf
        for g in self._part_collision_geoms:
            rot = data.geom_xmat[g].reshape(3, 3)
            centre = data.geom_xpos[g, 2] + rot[2] @ model.geom_aabb[g, :3]
            lo = min(lo, float(centre - np.abs(rot[2]) @ model.geom_aabb[g, 3:]))
        return lo

    def conditions(self, model: mujoco.MjModel, data: mujoco.MjData, c: dict[str, bool]) -> list[bool]:
        """Whether each stage's condition holds now."""
        lifted = (
            c["right_grasp"]
            and not c["part_on_table"]
            and self.part_lowest_z(model, data) > self.config.lift_height_m
        )
        aligned, moving, done = self.assembly_conditions(model, data)
        return [c["left_grasp"], lifted, aligned, moving, done, done and not c["any_on_parts"]]

    @abc.abstractmethod
    def assembly_conditions(self, model: mujoco.MjModel, data: mujoco.MjData) -> tuple[bool, bool, bool]:
        """Conditions of stages 3 (aligned), 4 (assembling) and 5 (verified complete)."""

    def update_parts(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:  # noqa: B027 - optional hook
        """Per-control-step physics bookkeeping of the subclass (before stages are checked)."""

    def after_step(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        self.update_parts(model, data)
        c = self.contacts(data)
        cond = self.conditions(model, data, c)
        while self._reached < len(cond) and cond[self._reached]:
            self._reached += 1
        # a later stage's condition holding now means it came before an earlier one
        if any(cond[self._reached + 1 :]):
            self.tag_failure("wrong_sequence")
        if 2 <= self._reached < 3 and c["part_on_table"]:
            self.tag_failure("grasp_slip")
        if 1 <= self._reached < 5:
            self._left_lost_steps = 0 if c["left_on_held"] else self._left_lost_steps + 1
            if self._left_lost_steps >= self.config.slip_steps:
                self.tag_failure("grasp_slip")
        if (
            c["grippers"]
            or c["right_on_held"]
            or c["left_on_part"]
            or self.part_force(model, data) > self.config.impact_force_n
        ):
            self.tag_failure("contact_collision")

    # ----- reward, success -----
    @property
    def stage(self) -> int:
        """Stages reached so far, in order (0..6)."""
        return self._reached

    def reward_terms(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, float]:
        return {name: float(self._reached > i) for i, name in enumerate(self.stages)}

    def evaluate(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, Any]:
        n = len(self.stages)
        success = False
        if self._reached == n:
            c = self.contacts(data)
            success = bool(self.assembly_conditions(model, data)[2] and not c["any_on_parts"])
        return {
            "success": success,
            "stage": self._reached,
            **{f"reached_{name}": self._reached > i for i, name in enumerate(self.stages)},
            **self.metrics(model, data),
        }

    @abc.abstractmethod
    def metrics(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, Any]:
        """Task metrics (floats / bools) added to ``evaluate``."""

    @abc.abstractmethod
    def alignment_error(self, data: mujoco.MjData) -> np.ndarray:
        """The part's (x, y, z) offset from its mating point in the held object's frame (m)."""

    def _alignment_names(self) -> list[str]:
        """Env state names of ``alignment_state`` (none while it is off)."""
        return [f"{self.alignment_part}_err_{a}" for a in "xyz"] if self.config.alignment_state else []

    def _alignment(self, data: mujoco.MjData) -> list[float]:
        """Env state values of ``alignment_state`` (none while it is off)."""
        return squashed_alignment(self.alignment_error(data)) if self.config.alignment_state else []


    # ----- state -----
    def get_state(self) -> dict[str, Any]:
        return {
            **super().get_state(),
            "reached": self._reached,
            "left_lost_steps": self._left_lost_steps,
            "parts": self.get_parts_state(),
        }

    def set_state(self, state: dict[str, Any]) -> None:
        self._reached = int(state["reached"])
        super().set_state(state)
        self._left_lost_steps = int(state["left_lost_steps"])
        self.set_parts_state(state["parts"])

    def get_parts_state(self) -> dict[str, Any]:
        """The subclass's episode variables."""
        return {}

    def set_parts_state(self, state: dict[str, Any]) -> None:  # noqa: B027 - optional hook
        """Restore what ``get_parts_state`` returned."""


def _ancestors(model: mujoco.MjModel, body: int) -> set[int]:
    out = {body}
    while body != 0:
        body = int(model.body_parentid[body])
        out.add(body)
    return out


# =====================================================================================================
# Cap screwing
# =====================================================================================================


@dataclass(frozen=True)
class ScrewCapConfig(AssemblyConfig):
    """Placement ranges, thread and tightness settings (m, rad, turns)."""

    episode_steps: int = 850
    bottle_x_range_m: tuple[float, float] = (-0.05, 0.0)
    bottle_y_range_m: tuple[float, float] = (-0.05, 0.05)
    cap_x_range_m: tuple[float, float] = (0.07, 0.15)
    cap_y_range_m: tuple[float, float] = (-0.08, 0.08)
    #: cap advance per turn (m)
    thread_pitch_m: float = within(0.0005, 0.006, default=0.003)
    #: turns from the thread's start to the seated stop
    turns_to_tighten: float = within(0.5, 2.5, default=1.5)
    #: how far short of ``turns_to_tighten`` still counts as tight (turns)
    turn_tolerance: float = 0.1
    #: cap's inner top within this of the neck's rim counts as seated (m)
    seat_tolerance_m: float = 0.0012
    #: turns after which the screwing stage is reached
    screw_start_turns: float = 0.25
    neck_radius_m: float = within(0.008, 0.015, default=0.014)
    #: radial gap between the neck and the cap's inner skirt (m)
    cap_clearance_m: float = within(0.0003, 0.003, default=0.0012)
    engage_radius_m: float = positive(0.002)
    engage_tilt_rad: float = positive(0.17)
    #: unscrewing this far past the thread's start releases the cap (rad)
    disengage_rad: float = positive(0.3)

    def __post_init__(self) -> None:
        super().__post_init__()
        # the neck's thread length (1 cm below the rim) bounds the travel
        if self.turns_to_tighten * self.thread_pitch_m > 0.01:
            raise ValueError("turns_to_tighten * thread_pitch_m must not exceed the 1 cm thread length")
        if not 0 <= self.turn_tolerance < self.turns_to_tighten:
            raise ValueError("turn_tolerance must be in [0, turns_to_tighten)")
        if not 0 < self.screw_start_turns < self.turns_to_tighten - self.turn_tolerance:
            raise ValueError("screw_start_turns must be in (0, turns_to_tighten - turn_tolerance)")
        if not self.seat_tolerance_m > SEAT_GAP:
            raise ValueError(
                f"seat_tolerance_m must exceed the seated gap ({SEAT_GAP} m), got {self.seat_tolerance_m}"
            )


#: geometry of the bottle (m, bottle frame: origin at the bottom centre) and cap (cap frame: centre)
NECK_TOP_Z = 0.125
CAP_HALF_HEIGHT = 0.009
CAP_OUTER_RADIUS = 0.019
CAP_ROOF_THICKNESS = 0.003
#: the seated cap's inner top sits this far above the neck's rim: the hinge stop, not the rim, takes
#: the tightening torque (the cap has no inner top face that could touch the rim: a rim contact would
#: fight the thread equality, which turns the torque into an axial force 2 pi / pitch times larger)
SEAT_GAP = 0.0005
SKIRT_SIDES = 8
SKIRT_THICKNESS = 0.002


class ScrewCapTask(StagedAssemblyTask[ScrewCapConfig]):
    """Left holds the bottle, right screws the cap on clockwise until tight (see the module docstring)."""

    name = "screw_cap"
    version = 0
    description = (
        "Hold the bottle with the left arm, put the cap on its neck with the right arm and screw it "
        "on clockwise until tight."
    )
    stages = SCREW_CAP_STAGES
    held_body = "bottle"
    part_body = "cap"
    alignment_part = "cap"

    # ----- scene -----
    def build(self, spec: mujoco.MjSpec) -> None:
        c = self.config
        neck = spec.geom("bottle_neck")
        neck.size = [c.neck_radius_m, float(neck.size[1]), 0.0]
        # the collision capsule spans the same height: its round top is the lead-in
        capsule = spec.geom("bottle_neck_collision")
        capsule.size = [c.neck_radius_m, float(neck.size[1]) - c.neck_radius_m, 0.0]
        inner = c.neck_radius_m + c.cap_clearance_m
        if inner + SKIRT_THICKNESS > CAP_OUTER_RADIUS:
            raise ValueError("neck_radius_m + cap_clearance_m leaves no room for the cap's skirt")
        cap = spec.body("cap")
        dflt = spec.find_default("cap_inner")
        skirt_half_h = CAP_HALF_HEIGHT - CAP_ROOF_THICKNESS / 2
        r = inner + SKIRT_THICKNESS / 2
        # the boxes overlap at the corners so the ring has no gaps the neck could catch on
        half_w = inner * np.tan(np.pi / SKIRT_SIDES) + SKIRT_THICKNESS / 2
        for i in range(SKIRT_SIDES):
            a = 2 * np.pi * i / SKIRT_SIDES
            cap.add_geom(
                default=dflt,
                name=f"cap_skirt{i}",
                type=mujoco.mjtGeom.mjGEOM_BOX,
                size=[SKIRT_THICKNESS / 2, half_w, skirt_half_h],
                pos=[r * np.cos(a), r * np.sin(a), -CAP_HALF_HEIGHT + skirt_half_h],
                quat=yaw_quat(a),
            )
        # thread follower frame: the cap's centre at the thread start
        self._seated_z = NECK_TOP_Z + SEAT_GAP - (CAP_HALF_HEIGHT - CAP_ROOF_THICKNESS)
        self._travel = c.turns_to_tighten * c.thread_pitch_m
        spec.body("thread").pos = [0.0, 0.0, self._seated_z + self._travel]
        spec.joint("thread_hinge").range = [-2 * np.pi * c.turns_to_tighten, c.disengage_rad + 0.2]
        for eq in spec.equalities:
            if eq.name == "thread_pitch":
                eq.data[1] = c.thread_pitch_m / (2 * np.pi)

    def bind_parts(self, model: mujoco.MjModel) -> None:
        self._thread_bid = model.body("thread").id
        self._hinge_qadr, self._hinge_dofadr = joint_address(model, "thread_hinge")
        self._slide_qadr, self._slide_dofadr = joint_address(model, "thread_slide")
        self._weld = model.equality("cap_on_thread").id
        self._thread_pos = model.body_pos[self._thread_bid].copy()
        c = self.config
        self._travel = c.turns_to_tighten * c.thread_pitch_m
        self._seated_z = float(self._thread_pos[2]) - self._travel

    def reset_parts(self) -> None:
        self._engaged = False
        self._weld_yaw = 0.0

    def initialize_episode(
        self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator
    ) -> None:
        c = self.config
        bottle = (rng.uniform(*c.bottle_x_range_m), rng.uniform(*c.bottle_y_range_m), 0.0)
        cap = (rng.uniform(*c.cap_x_range_m), rng.uniform(*c.cap_y_range_m), CAP_HALF_HEIGHT)
        self.place(data, self._held_qadr, self._held_dofadr, np.array(bottle), 0.0)
        self.place(data, self._part_qadr, self._part_dofadr, np.array(cap), rng.uniform(-np.pi, np.pi))
        data.qpos[[self._hinge_qadr, self._slide_qadr]] = 0.0
        data.qvel[[self._hinge_dofadr, self._slide_dofadr]] = 0.0
        self._reset_episode_state()
        self._set_weld(model, data, active=False, yaw=0.0)

    # ----- the thread -----
    def _set_weld(self, model: mujoco.MjModel, data: mujoco.MjData | None, active: bool, yaw: float) -> None:
        self._engaged = active
        self._weld_yaw = float(yaw)
        # relative pose of the cap (body2) in the follower's frame (body1): on the axis, at the
        # follower's origin, turned by the cap's yaw at engagement
        model.eq_data[self._weld, 3:6] = 0.0
        model.eq_data[self._weld, 6:10] = yaw_quat(self._weld_yaw)
        if data is not None:
            data.eq_active[self._weld] = int(active)

    def alignment_error(self, data: mujoco.MjData) -> np.ndarray:
        """The cap centre's offset from the thread start, in the bottle's frame (m)."""
        return self.cap_in_bottle(data)[0] - self._thread_pos

    def cap_in_bottle(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """Cap centre (3,) and rotation (3, 3) in the bottle's frame."""
        bm = data.xmat[self._held_bid].reshape(3, 3)
        rel = bm.T @ (data.xpos[self._part_bid] - data.xpos[self._held_bid])
        return rel, bm.T @ data.xmat[self._part_bid].reshape(3, 3)

    def update_parts(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        c = self.config
        if self._engaged:
            if data.qpos[self._hinge_qadr] > c.disengage_rad:
                self._set_weld(model, data, active=False, yaw=0.0)
            return
        rel, rot = self.cap_in_bottle(data)
        start_z = float(self._thread_pos[2])
        if (
            rel[2] <= start_z
            and rel[2] > self._seated_z - 0.002
            and np.hypot(rel[0], rel[1]) <= c.engage_radius_m
            and rot[2, 2] >= np.cos(c.engage_tilt_rad)
        ):
            data.qpos[[self._hinge_qadr, self._slide_qadr]] = 0.0
            data.qvel[[self._hinge_dofadr, self._slide_dofadr]] = 0.0
            self._set_weld(model, data, active=True, yaw=yaw_of(rot))
            mujoco.mj_forward(model, data)

    def turns(self, data: mujoco.MjData) -> float:
        """Clockwise turns on the thread since engagement (0 while not engaged)."""
        if not self._engaged:
            return 0.0
        return float(-data.qpos[self._hinge_qadr] / (2 * np.pi))

    def seat_gap(self, data: mujoco.MjData) -> float:
        """Height of the cap's inner top above the neck's rim (m), from the cap's actual pose."""
        rel, _ = self.cap_in_bottle(data)
        return float(rel[2] + CAP_HALF_HEIGHT - CAP_ROOF_THICKNESS - NECK_TOP_Z)

    def tight(self, data: mujoco.MjData) -> bool:
        c = self.config
        return (
            self._engaged
            and self.turns(data) >= c.turns_to_tighten - c.turn_tolerance
            and self.seat_gap(data) <= c.seat_tolerance_m
        )

    def assembly_conditions(self, model: mujoco.MjModel, data: mujoco.MjData) -> tuple[bool, bool, bool]:
        c = self.config
        return self._engaged, self._engaged and self.turns(data) >= c.screw_start_turns, self.tight(data)

    # ----- observations, metrics -----
    @property
    def environment_state_names(self) -> list[str]:
        return [
            "bottle_x",
            "bottle_y",
            "cap_x",
            "cap_y",
            "cap_z",
            "cap_angle_rad",
            "cap_depth_m",
            "stage",
            *self._alignment_names(),
        ]

    def environment_state(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        b, p = self._held_qadr, self._part_qadr
        angle = 2 * np.pi * self.turns(data)
        depth = -float(data.qpos[self._slide_qadr]) if self._engaged else 0.0
        parts = [*data.qpos[b : b + 2], *data.qpos[p : p + 3], angle, depth, self._reached]
        return np.array([*parts, *self._alignment(data)], dtype=np.float32)

    def metrics(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, Any]:
        return {
            "turns": self.turns(data),
            "seat_gap_m": self.seat_gap(data),
            "engaged": self._engaged,
            "tight": self.tight(data),
        }

    def neck_top(self, data: mujoco.MjData) -> np.ndarray:
        """World position of the centre of the neck's rim."""
        bm = data.xmat[self._held_bid].reshape(3, 3)
        return data.xpos[self._held_bid] + bm @ np.array([0.0, 0.0, NECK_TOP_Z])

    def thread_start(self, data: mujoco.MjData) -> np.ndarray:
        """World position where the cap's centre is when the thread engages."""
        bm = data.xmat[self._held_bid].reshape(3, 3)
        return data.xpos[self._held_bid] + bm @ self._thread_pos

    def get_parts_state(self) -> dict[str, Any]:
        return {"engaged": self._engaged, "weld_yaw": self._weld_yaw}

    def set_parts_state(self, state: dict[str, Any]) -> None:
        # eq_active came back with the physics state; the weld's relative pose is model data
        self._set_weld(self._model, None, active=bool(state["engaged"]), yaw=float(state["weld_yaw"]))


# =====================================================================================================
# Peg in hole
# =====================================================================================================


@dataclass(frozen=True)
class PegInHoleConfig(AssemblyConfig):
    """Placement ranges, hole geometry and insertion thresholds (m, rad)."""

    episode_steps: int = 450
    base_x_range_m: tuple[float, float] = (-0.08, -0.03)
    base_y_range_m: tuple[float, float] = (-0.06, 0.06)
    base_yaw_range_rad: tuple[float, float] = (-0.3, 0.3)
    peg_x_range_m: tuple[float, float] = (0.06, 0.14)
    peg_y_range_m: tuple[float, float] = (-0.08, 0.08)
    peg_radius_m: float = within(0.005, 0.015, default=0.01)
    #: hole side minus peg diameter (m): the peg's play in the hole
    hole_clearance_m: float = within(0.0005, 0.008, default=0.003)
    hole_depth_m: float = within(0.01, 0.04, default=0.03)
    #: inserted when the peg's tip is at least this deep in the hole (m)
    depth_threshold_m: float = 0.025
    #: the insertion stage starts when the tip is this deep (m)
    enter_depth_m: float = 0.005
    align_radius_m: float = positive(0.003)
    align_height_m: float = positive(0.015)
    align_tilt_rad: float = positive(0.1)

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0 < self.enter_depth_m < self.depth_threshold_m <= self.hole_depth_m:
            raise ValueError("need 0 < enter_depth_m < depth_threshold_m <= hole_depth_m")


#: base block half width (m; the left's fingers open to 8 cm) and bottom plate thickness (m)
BASE_HALF_WIDTH = 0.03
BASE_PLATE = 0.01
PEG_HALF_LENGTH = 0.04


class PegInHoleTask(StagedAssemblyTask[PegInHoleConfig]):
    """Left holds the base, right inserts the peg into its hole (see the module docstring)."""

    name = "peg_in_hole"
    version = 0
    description = "Hold the base with the left arm and insert the peg into its hole with the right arm."
    stages = PEG_IN_HOLE_STAGES
    held_body = "base"
    part_body = "peg"
    alignment_part = "peg"

    def build(self, spec: mujoco.MjSpec) -> None:
        c = self.config
        side = 2 * c.peg_radius_m + c.hole_clearance_m
        if side / 2 > BASE_HALF_WIDTH - 0.008:
            raise ValueError("peg_radius_m + hole_clearance_m leave the base's walls under 8 mm thick")
        base = spec.body("base")
        dflt = spec.find_default("base_wall")
        w, hd = BASE_HALF_WIDTH, c.hole_depth_m
        wall = (w - side / 2) / 2
        zc = BASE_PLATE + hd / 2
        boxes = {
            "base_plate": ([w, w, BASE_PLATE / 2], [0.0, 0.0, BASE_PLATE / 2]),
            "base_wall_py": ([w, wall, hd / 2], [0.0, side / 2 + wall, zc]),
            "base_wall_ny": ([w, wall, hd / 2], [0.0, -side / 2 - wall, zc]),
            "base_wall_px": ([wall, side / 2, hd / 2], [side / 2 + wall, 0.0, zc]),
            "base_wall_nx": ([wall, side / 2, hd / 2], [-side / 2 - wall, 0.0, zc]),
        }
        for name, (size, pos) in boxes.items():
            base.add_geom(default=dflt, name=name, size=size, pos=pos)
        spec.site("hole_top").pos = [0.0, 0.0, BASE_PLATE + hd]
        spec.geom("peg").size = [c.peg_radius_m, PEG_HALF_LENGTH, 0.0]
        spec.geom("peg_band").size = [c.peg_radius_m + 0.0002, 0.003, 0.0]

    def bind_parts(self, model: mujoco.MjModel) -> None:
        c = self.config
        self._hole_top = np.array([0.0, 0.0, BASE_PLATE + c.hole_depth_m])
        self._hole_half_side = c.peg_radius_m + c.hole_clearance_m / 2

    def initialize_episode(
        self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator
    ) -> None:
        c = self.config
        base = np.array((rng.uniform(*c.base_x_range_m), rng.uniform(*c.base_y_range_m), 0.0))
        peg = np.array((rng.uniform(*c.peg_x_range_m), rng.uniform(*c.peg_y_range_m), PEG_HALF_LENGTH))
        self.place(data, self._held_qadr, self._held_dofadr, base, rng.uniform(*c.base_yaw_range_rad))
        self.place(data, self._part_qadr, self._part_dofadr, peg, rng.uniform(-np.pi, np.pi))
        self._reset_episode_state()

    # ----- geometry -----
    def alignment_error(self, data: mujoco.MjData) -> np.ndarray:
        """The peg tip's offset from the centre of the hole's mouth, in the base's frame (m)."""
        return self.peg_in_base(data)[0] - self._hole_top

    def peg_in_base(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """The peg's lower tip (3,) and axis (3,, pointing up the peg) in the base's frame."""
        bm = data.xmat[self._held_bid].reshape(3, 3)
        pm = data.xmat[self._part_bid].reshape(3, 3)
        axis = bm.T @ pm[:, 2]
        if axis[2] < 0:
            axis = -axis
        centre = bm.T @ (data.xpos[self._part_bid] - data.xpos[self._held_bid])
        return centre - PEG_HALF_LENGTH * axis, axis

    def insertion(self, data: mujoco.MjData) -> tuple[float, float, float]:
        """(depth of the tip below the hole's top, lateral offset of the tip (m), tilt (rad)).

        The depth is 0 while the tip is above the mouth or outside the hole's footprint.
        """
        tip, axis = self.peg_in_base(data)
        lateral = float(np.hypot(tip[0], tip[1]))
        inside = max(abs(tip[0]), abs(tip[1])) <= self._hole_half_side
        depth = max(0.0, float(self._hole_top[2] - tip[2])) if inside else 0.0
        return depth, lateral, tilt_of(axis)

    def hole_top(self, data: mujoco.MjData) -> np.ndarray:
        """World position of the centre of the hole's mouth."""
        bm = data.xmat[self._held_bid].reshape(3, 3)
        return data.xpos[self._held_bid] + bm @ self._hole_top

    def assembly_conditions(self, model: mujoco.MjModel, data: mujoco.MjData) -> tuple[bool, bool, bool]:
        c = self.config
        tip, _ = self.peg_in_base(data)
        depth, lateral, tilt = self.insertion(data)
        upright = tilt <= c.align_tilt_rad
        in_hole = lateral <= c.align_radius_m
        above = tip[2] - self._hole_top[2] <= c.align_height_m
        return (
            upright and in_hole and above,
            upright and in_hole and depth >= c.enter_depth_m,
            upright and in_hole and depth >= c.depth_threshold_m,
        )

    # ----- observations, metrics -----
    @property
    def environment_state_names(self) -> list[str]:
        return [
            "base_x",
            "base_y",
            "base_yaw_rad",
            "peg_x",
            "peg_y",
            "peg_z",
            "peg_depth_m",
            "stage",
            *self._alignment_names(),
        ]

    def environment_state(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        b, p = self._held_qadr, self._part_qadr
        yaw = yaw_of(data.xmat[self._held_bid].reshape(3, 3))
        depth, _, _ = self.insertion(data)
        parts = [*data.qpos[b : b + 2], yaw, *data.qpos[p : p + 3], depth, self._reached]
        return np.array([*parts, *self._alignment(data)], dtype=np.float32)

    def metrics(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, Any]:
        c = self.config
        depth, lateral, tilt = self.insertion(data)
        return {
            "depth_m": depth,
            "lateral_offset_m": lateral,
            "tilt_rad": tilt,
            "inserted": bool(depth >= c.depth_threshold_m and lateral <= c.align_radius_m),
        }
