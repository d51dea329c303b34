"""The embodiment interface: what a robot plugin provides to scenes, envs, tasks and experts.

Nothing here assumes a number of arms, an action size or a fixed base: sizes come from
``action_names`` / ``state_names``, effectors are looked up by name, and ``floating_base`` tells
whether the robot's root moves.

The vocabulary tasks and experts speak instead of MJCF names:

* effectors ``"left"`` / ``"right"`` on every two-armed robot (``effectors``), each with its tool point
  (``effector_pose``), the geoms that count as touching with it (``effector_geoms``) and, where it has
  one, a ``Gripper`` (``gripper(effector)``: open / closed commands and state, finger and palm geoms, a
  grasp test; a ``ParallelGripper`` adds the finger opening in metres and its pinch zone);
* where each limb sits in the action: ``arm_action_slices()``, ``leg_action_slices()``,
  ``gripper_action_index(effector)`` (available before ``bind``);
* ``default_cameras`` (what a recording renders when none are named) and ``video_camera`` (the view
  that shows the robot best, for videos and reports);
* ``family``: the vocabulary a task is written against; a task that supports a family runs on every
  registered member (``sim_tasks.registry.embodiments_in_family``).

``Humanoid`` is the floating-base interface the locomotion tasks read (base pose, soles, named joints
and sensors, leg slices).
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import Any, ClassVar

import mujoco
import numpy as np

from sim_tasks.embodiments.ik import IKResult, SiteIK

__all__ = ["Embodiment", "Gripper", "Humanoid", "IKResult", "ParallelGripper", "PinchZone", "SiteIK"]


def _touches(data: mujoco.MjData, a: np.ndarray, b: np.ndarray) -> bool:
    """True if an active contact joins a geom of ``a`` with a geom of ``b``."""
    n = data.ncon
    g1, g2 = data.contact.geom1[:n], data.contact.geom2[:n]
    return bool(np.any((np.isin(g1, a) & np.isin(g2, b)) | (np.isin(g1, b) & np.isin(g2, a))))


@dataclass(frozen=True, eq=False)
class Gripper:
    """One effector's gripper, bound to a compiled model (all ids refer to that model).

    ``finger_geoms`` holds one geom-id array per finger; the first finger opposes the others (the two
    jaws of a parallel gripper; the thumb of a hand). ``body`` is the body the fingers are mounted on
    (the tool frame's parent): what a task ties a grasped object to. ``open_command`` and
    ``closed_command`` are the action values (at ``action_index``) that open and close it;
    ``closure(data)`` is its measured state, 0 open .. 1 closed.
    """

    effector: str
    body: int
    tool_site: int
    finger_geoms: tuple[np.ndarray, ...]
    palm_geoms: np.ndarray
    action_index: int
    open_command: float
    closed_command: float
    #: qpos addresses of the finger joints and their values fully open / fully closed
    finger_qadr: np.ndarray
    open_qpos: np.ndarray
    closed_qpos: np.ndarray

    @property
    def geoms(self) -> np.ndarray:
        """Every geom of the gripper (fingers, then palm)."""
        return np.concatenate([*self.finger_geoms, self.palm_geoms])

    def frame(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """World position (3,) and rotation (3, 3) of ``body``."""
        return data.xpos[self.body].copy(), data.xmat[self.body].reshape(3, 3).copy()

    def closure(self, data: mujoco.MjData) -> float:
        """Measured state: the mean finger position, 0 fully open .. 1 fully closed."""
        q = data.qpos[self.finger_qadr]
        return float(np.mean((q - self.open_qpos) / (self.closed_qpos - self.open_qpos)))

    def command(self, closure: float) -> float:
        """The action value for a closure between 0 (open) and 1 (closed)."""
        return float(self.open_command + closure * (self.closed_command - self.open_command))

    def holds(self, data: mujoco.MjData, geoms: np.ndarray | int) -> bool:
        """Grasp test: ``geoms`` (an object's geom ids) touch the first finger and an opposing one."""
        obj = np.atleast_1d(geoms)
        return _touches(data, obj, self.finger_geoms[0]) and any(
            _touches(data, obj, f) for f in self.finger_geoms[1:]
        )


@dataclass(frozen=True)
class PinchZone:
    """Where a thin object lies between a parallel gripper's fingertips, in the gripper body's frame.

    Along the fingers (x) from ``x_min_m`` to ``x_max_m``, across them (y) within the current opening
    (``ParallelGripper.opening_m``) of the midline, and within ``half_height_m`` of it in z. Taken from the
    finger geoms' extent, with no margin (a task adds its own).
    """

    x_min_m: float
    x_max_m: float
    half_height_m: float


@dataclass(frozen=True, eq=False)
class ParallelGripper(Gripper):
    """Two jaws sliding towards a midline: the opening is a distance, the space between them a box."""

    #: opening (distance of each finger's inner face from the midline) when fully open (m)
    max_opening_m: float = 0.0
    #: thickness of a finger across the closing axis (m): how far it stands out of a grasped object
    finger_thickness_m: float = 0.0
    pinch_zone: PinchZone = PinchZone(0.0, 0.0, 0.0)

    def opening_m(self, data: mujoco.MjData) -> float:
        """Distance of the fingers' inner faces from the midline (m; half the gap between them)."""
        return float(data.qpos[self.finger_qadr].mean())


class Embodiment(abc.ABC):
    """A robot that attaches itself to a task's scene.

    Lifecycle: ``build(spec)`` adds bodies, actuators and cameras to an ``mujoco.MjSpec``; after the
    spec is compiled, ``bind(model)`` resolves names to indices. The remaining methods read from or
    write to an ``mujoco.MjData`` of that model.
    """

    #: registry name (snake_case); set by subclasses
    name: str = ""
    #: names of the end effectors (``("left", "right")`` on a two-armed robot)
    effectors: ClassVar[tuple[str, ...]] = ()
    #: camera names the robot carries (MJCF camera names after attachment)
    cameras: ClassVar[tuple[str, ...]] = ()
    #: True when the robot's root body is free (a humanoid); False for table-mounted arms
    floating_base: bool = False
    #: the vocabulary family (see the module docstring); subclasses inherit their parent's
    family: ClassVar[str] = ""
    #: cameras a recording renders when none are named (scene cameras such as ``top`` included)
    default_cameras: ClassVar[tuple[str, ...]] = ()
    #: the camera that shows the robot best in videos and reports (None: the scene's first camera)
    video_camera: ClassVar[str | None] = None
    #: action-noise scale of a gripper command (see ``action_noise_scale``)
    gripper_noise_scale: ClassVar[float] = 0.3

    @property
    @abc.abstractmethod
    def action_names(self) -> list[str]:
        """One name per action dimension, in action order."""

    @property
    def state_names(self) -> list[str]:
        """One name per proprioceptive state dimension (``agent_pos``), in order. Default: the action's."""
        return self.action_names

    @abc.abstractmethod
    def build(self, spec: mujoco.MjSpec) -> None:
        """Add the robot to a scene spec."""

    @abc.abstractmethod
    def bind(self, model: mujoco.MjModel) -> None:
        """Resolve joint, actuator, site and geom names to indices in a compiled model."""

    def set_action_bounds(self, low: np.ndarray, high: np.ndarray) -> None:
        """Record the action box (float32); ``bind`` calls it."""
        self._action_low = np.asarray(low, dtype=np.float32)
        self._action_high = np.asarray(high, dtype=np.float32)

    def action_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(low, high) arrays of the action space (copies of what ``bind`` set)."""
        return self._action_low.copy(), self._action_high.copy()

    @abc.abstractmethod
    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        """Put the robot in its start configuration (and set matching controls)."""

    @abc.abstractmethod
    def apply_action(self, model: mujoco.MjModel, data: mujoco.MjData, action: np.ndarray) -> None:
        """Write an action (already validated and clipped) to ``data.ctrl``."""

    @abc.abstractmethod
    def observe(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        """Proprioceptive state (``agent_pos``), float32, ordered as ``state_names``."""

    def action_from_state(self, state: np.ndarray) -> np.ndarray:
        """The action that holds the robot where ``state`` says it is (for hold/no-op actions).

        Default: the state itself clipped to the action box (state and action share one layout).
        """
        return np.clip(np.asarray(state, dtype=np.float32), self._action_low, self._action_high)

    @abc.abstractmethod
    def effector_geoms(self, effector: str) -> np.ndarray:
        """Geom ids that count as touching with ``effector`` (fingers, palm)."""

    @abc.abstractmethod
    def ik_solver(self, effector: str) -> SiteIK:
        """The bound IK of ``effector``'s tool point over its limb's joints (ValueError if unknown)."""

    def ik_options(self, effector: str) -> dict[str, Any]:
        """Default ``SiteIK.solve`` options of this robot (iterations, damping, rest posture...)."""
        return {}

    def effector_pose(self, data: mujoco.MjData, effector: str) -> tuple[np.ndarray, np.ndarray]:
        """World position (3,) and rotation matrix (3, 3) of an effector's tool point."""
        sid = self.ik_solver(effector).site
        return data.site_xpos[sid].copy(), data.site_xmat[sid].reshape(3, 3).copy()

    def solve_ik(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        effector: str,
        pos: np.ndarray,
        mat: np.ndarray | None,
        q_init: np.ndarray | None = None,
        **options: Any,
    ) -> IKResult:
        """Joint targets of the limb driving ``effector`` that put its tool point at (pos, mat).

        ``mat=None`` solves for the position only. ``data`` supplies the rest of the configuration; it is
        not modified. ``options`` override the robot's ``ik_options`` (``SiteIK.solve``: ``max_iters``,
        ``damping``, ``rot_weight``, ``q_rest``, ``rest_gain``, ``max_step_rad``).
        """
        solver = self.ik_solver(effector)
        return solver.solve(data, pos, mat, q_init, **{**self.ik_options(effector), **options})

    @abc.abstractmethod
    def limb_action_slice(self, effector: str) -> slice:
        """Where the joints of the limb driving ``effector`` sit in the action vector."""

    @abc.abstractmethod
    def gripper_action_index(self, effector: str) -> int | None:
        """Index of the effector's gripper command in the action (None if it has none)."""

    # ----- vocabulary with defaults (see the module docstring) -----
    def gripper(self, effector: str) -> Gripper | None:
        """The bound gripper of ``effector`` (None when it has none). Default: none."""
        self.limb_action_slice(effector)  # unknown effectors raise ValueError
        return None

    def arm_action_slices(self) -> dict[str, slice]:
        """Effector -> where its arm's joints sit in the action (available before ``bind``)."""
        return {e: self.limb_action_slice(e) for e in self.effectors}

    def leg_action_slices(self) -> dict[str, slice]:
        """Side -> where its leg's joints sit in the action (empty for a robot without legs)."""
        return {}

    def action_groups(self) -> dict[str, np.ndarray]:
        """Named groups of action indices for policies that drive parts of the robot separately (the
        hierarchical controller): ``arms`` (every arm's joints and gripper) and, for a robot with legs,
        ``legs`` (everything else: legs and torso). Sorted, disjoint, together all of the action."""
        arms: set[int] = set()
        for effector, limb in self.arm_action_slices().items():
            arms.update(range(len(self.action_names))[limb])
            index = self.gripper_action_index(effector)
            if index is not None:
                arms.add(index)
        groups = {"arms": np.array(sorted(arms), dtype=np.int64)}
        if self.leg_action_slices():
            rest = [i for i in range(len(self.action_names)) if i not in arms]
            groups["legs"] = np.array(rest, dtype=np.int64)
        return groups

    def action_noise_scale(self) -> np.ndarray:
        """Per action dimension, what one unit of action noise (``bimanual-record --action-noise``) is.

        A joint position target is in radians and scales by 1, so sigma is in radians there; a gripper
        command spans 0 (open) .. 1 (closed) and scales by ``gripper_noise_scale`` (0.3: about the share
        of its range that one radian is of a typical joint's ~3 rad), so that sigma disturbs a gripper
        as much as a joint, relative to its range.
        """
        scale = np.ones(len(self.action_names))
        for effector in self.effectors:
            index = self.gripper_action_index(effector)
            if index is not None:
                scale[index] = self.gripper_noise_scale
        return scale

    def arm_base(self, data: mujoco.MjData, effector: str) -> tuple[np.ndarray, float]:
        """World position of the arm's first (yaw) joint axis and the heading the arm faces at zero yaw."""
        raise NotImplementedError(f"embodiment {self.name!r} does not describe its arm bases")


class Humanoid(Embodiment):
    """A floating-base biped with two arms: the interface the locomotion tasks and controllers read.

    Joints are named ``f"{side}_{joint}"`` (MJCF names) for the per-side names below, sides ``"left"`` /
    ``"right"`` (also the effectors). Sensors every humanoid provides (``sensor(data, name)``):
    ``imu_gyro`` (pelvis, rad/s), ``com_pos`` / ``com_vel`` (whole-body centre of mass, world), and
    ``{side}_wrist_force`` (N, in the wrist sensor's frame).
    """

    floating_base = True
    sides: ClassVar[tuple[str, ...]] = ("left", "right")
    #: per-side joint names of a leg and of an arm, in action order
    leg_joints: ClassVar[tuple[str, ...]] = ()
    arm_joints: ClassVar[tuple[str, ...]] = ()
    #: the leg and arm joints a locomotion observation reports (a subset of the above)
    locomotion_leg_joints: ClassVar[tuple[str, ...]] = ()
    locomotion_arm_joints: ClassVar[tuple[str, ...]] = ()

    @property
    @abc.abstractmethod
    def base_body(self) -> int:
        """Body id of the floating base (pelvis)."""

    @property
    @abc.abstractmethod
    def base_dofadr(self) -> int:
        """qvel address of the free joint (linear velocity first, then angular, world frame)."""

    @property
    @abc.abstractmethod
    def home_action(self) -> np.ndarray:
        """The action of the start pose."""

    @abc.abstractmethod
    def base_pose(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """World position (3,) and rotation (3, 3) of the base."""

    @abc.abstractmethod
    def sole_pose(self, data: mujoco.MjData, side: str) -> tuple[np.ndarray, np.ndarray]:
        """World position and rotation of a foot's sole centre."""

    @abc.abstractmethod
    def sensor(self, data: mujoco.MjData, name: str) -> np.ndarray:
        """A named sensor's reading (copy)."""

    @abc.abstractmethod
    def joint_qadr(self, name: str) -> int:
        """qpos address of an actuated joint (e.g. ``"left_knee"``)."""

    @abc.abstractmethod
    def joint_dofadr(self, name: str) -> int:
        """qvel address of an actuated joint."""

    @abc.abstractmethod
    def joint_actuator(self, name: str) -> int:
        """Actuator id driving an actuated joint."""

    @abc.abstractmethod
    def mirror(self, joints: tuple[str, ...], values: tuple[float, ...] | np.ndarray) -> np.ndarray:
        """The right-side values of a left-side pose of ``joints``."""

    @classmethod
    def joint_name(cls, side: str, joint: str) -> str:
        """The name of ``side``'s ``joint`` (e.g. ``("left", "knee")`` -> ``"left_knee"``)."""
        return f"{side}_{joint}"
