"""Cube transfer: the right arm picks up a cube and hands it to the left arm (ACT's sim transfer task).

Gymnasium id ``sim_tasks/CubeTransfer-v1``; embodiments of the ``aloha`` family (default ``aloha``).

Observation (``environment_state``, 3 values): cube position (x, y, z in m, world frame).

Randomization: the cube is placed uniformly in ``cube_x_range_m`` x ``cube_y_range_m`` on the table
(in reach of the right arm), upright, with yaw drawn from ``cube_yaw_range_rad``.

Reward: staged, one term per stage reached at this step (they sum to the stage index 0..4):
``touch`` (right gripper touches the cube), ``lift`` (touched by the right, off the table),
``handover_contact`` (the left gripper touches the cube), ``held_left_only`` (touched by the left
only, off the table). Success is the top stage.

Failure tags: ``grasp_slip`` (the cube fell back onto the table after it had been lifted),
``contact_collision`` (the two grippers touched each other), ``wrong_sequence`` (the left gripper
touched the cube before the right one had lifted it). No temporal desync tag: the hand-over is sequential
(the right arm holds the cube still while the left closes on it, then lets go), so no phase needs both arms
moving together: one arm moving while the other holds still is how the hand-over is done.

Version history: v0 — first release (environment_state also carried the cube quaternion).
v1 — environment_state is the cube position only: the quaternion's x/y/z parts stay within ~0.002 of zero
in the demos, so per-feature normalization turned a small knock of the cube at eval time into inputs
tens of standard deviations out of distribution.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from sim_tasks.checks import within
from sim_tasks.embodiments.base import Embodiment
from sim_tasks.geometry import yaw_quat
from sim_tasks.registry import embodiments_in_family
from sim_tasks.tasks.base import Task, TaskConfig, joint_address, place_free_body, sample_planar_pose
from sim_tasks.tasks.contacts import contact_codes, geom_lut, touching

STAGES = ("touch", "lift", "handover_contact", "held_left_only")


@dataclass(frozen=True)
class CubeTransferConfig(TaskConfig):
    """Cube placement ranges (m, rad) and episode length."""

    episode_steps: int = 300
    cube_x_range_m: tuple[float, float] = (0.02, 0.18)
    cube_y_range_m: tuple[float, float] = (-0.12, 0.12)
    cube_yaw_range_rad: tuple[float, float] = (0.0, 0.0)
    cube_half_size_m: float = within(0.005, 0.035, default=0.02)


_CUBE, _TABLE, _LEFT, _RIGHT = 1, 2, 4, 8


class CubeTransferTask(Task[CubeTransferConfig]):
    """Right arm picks the cube, hands it over; success when only the left gripper holds it in the air."""

    name = "cube_transfer"
    version = 1
    description = "Pick up the red cube with the right arm and hand it over to the left arm."
    supported_embodiments = embodiments_in_family("aloha")

    def build(self, spec: mujoco.MjSpec) -> None:
        h = self.config.cube_half_size_m
        spec.geom("cube").size = [h, h, h]
        spec.body("cube").pos = [0.1, 0.0, h]

    def bind(self, model: mujoco.MjModel, embodiment: Embodiment) -> None:
        self._cube_geom = model.geom("cube").id
        self._table_geom = model.geom("table").id
        self._cube_qadr, self._cube_dofadr = joint_address(model, "cube_joint")
        self._lut = geom_lut(
            model,
            {
                _CUBE: self._cube_geom,
                _TABLE: self._table_geom,
                _LEFT: embodiment.effector_geoms("left"),
                _RIGHT: embodiment.effector_geoms("right"),
            },
        )
        self._reset_episode_state()

    def _reset_episode_state(self) -> None:
        self._max_stage = 0
        self._was_lifted = False

    def initialize_episode(
        self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator
    ) -> None:
        c = self.config
        x, y, yaw = sample_planar_pose(rng, c.cube_x_range_m, c.cube_y_range_m, c.cube_yaw_range_rad)
        place_free_body(data, self._cube_qadr, self._cube_dofadr, (x, y, c.cube_half_size_m), yaw_quat(yaw))
        self._reset_episode_state()

    # ----- observations -----
    @property
    def environment_state_names(self) -> list[str]:
        return ["cube_x", "cube_y", "cube_z"]

    def environment_state(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        q = self._cube_qadr
        return data.qpos[q : q + 3].astype(np.float32)

    def cube_pose(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """Cube position (3,) and quaternion wxyz (4,)."""
        q = self._cube_qadr
        return data.qpos[q : q + 3].copy(), data.qpos[q + 3 : q + 7].copy()

    # ----- stages, reward, success -----
    def _contacts(self, data: mujoco.MjData) -> dict[str, bool]:
        codes = contact_codes(data, self._lut)
        return {
            "right": touching(codes, _CUBE, _RIGHT),
            "left": touching(codes, _CUBE, _LEFT),
            "table": touching(codes, _CUBE, _TABLE),
            "grippers": touching(codes, _LEFT, _RIGHT),
        }

    def stage(self, data: mujoco.MjData) -> int:
        """Instantaneous stage 0..4 (ALOHA's staged contact reward, with success at 4)."""
        return self._stage(self._contacts(data))

    @staticmethod
    def _stage(c: dict[str, bool]) -> int:
        s = 0
        if c["right"]:
            s = 1
        if c["right"] and not c["table"]:
            s = 2
        if c["left"]:
            s = 3
        if c["left"] and not c["table"] and not c["right"]:
            s = 4
        return s

    def after_step(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        c = self._contacts(data)
        s = self._stage(c)
        if c["left"] and not self._was_lifted:
            self.tag_failure("wrong_sequence")
        if s >= 2:
            self._was_lifted = True
        elif self._was_lifted and c["table"] and not c["left"] and self._max_stage < 4:
            self.tag_failure("grasp_slip")
        if c["grippers"]:
            self.tag_failure("contact_collision")
        self._max_stage = max(self._max_stage, s)

    def reward_terms(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, float]:
        s = self.stage(data)
        return {name: float(s > i) for i, name in enumerate(STAGES)}

    def evaluate(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, Any]:
        s = self.stage(data)
        pos, _ = self.cube_pose(data)
        return {
            "success": s == len(STAGES),
            "stage": s,
            "max_stage": max(self._max_stage, s),
            "cube_height_m": float(pos[2]),
        }


    def get_state(self) -> dict[str, Any]:
        return {**super().get_state(), "max_stage": self._max_stage, "was_lifted": self._was_lifted}

    def set_state(self, state: dict[str, Any]) -> None:
        self._max_stage = int(state["max_stage"])
        self._was_lifted = bool(state["was_lifted"])
        super().set_state(state)
