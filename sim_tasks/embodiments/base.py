"""The embodiment interface: what a robot plugin provides to scenes, envs and experts.

Nothing here assumes a number of arms, an action size or a fixed base: sizes come from
``action_names`` / ``state_names``, effectors are looked up by name, and ``floating_base`` tells
whether the robot's root moves.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass

import mujoco
import numpy as np


@dataclass(frozen=True)
class IKResult:
    """Joint solution of an inverse-kinematics query and its final residuals."""

    qpos: np.ndarray
    pos_err_m: float
    rot_err_rad: float

    @property
    def converged(self) -> bool:
        return self.pos_err_m < 1e-3 and self.rot_err_rad < 1e-2


class Embodiment(abc.ABC):
    """A robot that attaches itself to a task's scene.

    Lifecycle: ``build(spec)`` adds bodies, actuators and cameras to an ``mujoco.MjSpec``; after the
    spec is compiled, ``bind(model)`` resolves names to indices. The remaining methods read from or
    write to an ``mujoco.MjData`` of that model.
    """

    #: registry name (snake_case); set by subclasses
    name: str = ""
    #: True when the robot's root body is free (a humanoid); False for table-mounted arms
    floating_base: bool = False

    @property
    @abc.abstractmethod
    def action_names(self) -> list[str]:
        """One name per action dimension, in action order."""

    @property
    @abc.abstractmethod
    def state_names(self) -> list[str]:
        """One name per proprioceptive state dimension (``agent_pos``), in order."""

    @property
    @abc.abstractmethod
    def effectors(self) -> tuple[str, ...]:
        """Names of the end effectors (e.g. ``("left", "right")``)."""

    @property
    @abc.abstractmethod
    def cameras(self) -> tuple[str, ...]:
        """Camera names the robot carries (MJCF camera names after attachment)."""

    @abc.abstractmethod
    def build(self, spec: mujoco.MjSpec) -> None:
        """Add the robot to a scene spec."""

    @abc.abstractmethod
    def bind(self, model: mujoco.MjModel) -> None:
        """Resolve joint, actuator, site and geom names to indices in a compiled model."""

    @abc.abstractmethod
    def action_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(low, high) arrays of the action space."""

    @abc.abstractmethod
    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        """Put the robot in its start configuration (and set matching controls)."""

    @abc.abstractmethod
    def apply_action(self, model: mujoco.MjModel, data: mujoco.MjData, action: np.ndarray) -> None:
        """Write an action (already validated and clipped) to ``data.ctrl``."""

    @abc.abstractmethod
    def observe(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        """Proprioceptive state (``agent_pos``), float32, ordered as ``state_names``."""

    @abc.abstractmethod
    def action_from_state(self, state: np.ndarray) -> np.ndarray:
        """The action that holds the robot where ``state`` says it is (for hold/no-op actions)."""

    @abc.abstractmethod
    def effector_geoms(self, effector: str) -> np.ndarray:
        """Geom ids that count as touching with ``effector`` (fingers, palm)."""

    @abc.abstractmethod
    def effector_pose(self, data: mujoco.MjData, effector: str) -> tuple[np.ndarray, np.ndarray]:
        """World position (3,) and rotation matrix (3, 3) of an effector's tool point."""

    @abc.abstractmethod
    def solve_ik(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        effector: str,
        pos: np.ndarray,
        mat: np.ndarray,
        q_init: np.ndarray | None = None,
    ) -> IKResult:
        """Joint targets of the limb driving ``effector`` that put its tool point at (pos, mat).

        ``data`` supplies the rest of the configuration; it is not modified.
        """

    @abc.abstractmethod
    def limb_action_slice(self, effector: str) -> slice:
        """Where the joints of the limb driving ``effector`` sit in the action vector."""

    @abc.abstractmethod
    def gripper_action_index(self, effector: str) -> int | None:
        """Index of the effector's gripper command in the action (None if it has none)."""
