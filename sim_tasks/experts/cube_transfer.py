"""Scripted expert for cube transfer: right arm grasps top-down, meets the left arm mid-air, hands over.

The right gripper grasps the cube a little off-centre (towards +x) so that the left gripper, coming in
horizontally from -x, can close on the free half of the cube without touching the right fingers.

The right arm first tips its gripper down facing where its waist points (no yaw demand on the wrist
while it passes through the wrist singularity at wrist angle 0), and turns the fingers square to the
cube only on the way down, with the wrist rotate. Asking for the final yaw from the start makes the
IK spin forearm roll against wrist rotate near the singularity, onto a branch that depends on the cube's
side: neighbouring demos then hold joint values about 2*pi apart for nearly the same motion.
"""

from __future__ import annotations

import numpy as np

from sim_tasks.env import BimanualEnv
from sim_tasks.experts.aloha_poses import LEFT_FORWARD, RIGHT_DOWN, heading_change
from sim_tasks.experts.base import Segment, Target, WaypointExpert, hold
from sim_tasks.geometry import rot_z
from sim_tasks.registry import embodiments_in_family


class CubeTransferExpert(WaypointExpert):
    """Pick (right), lift, meet, hand over to the left, release (right), retreat, hold."""

    name = "cube_transfer"
    embodiments = embodiments_in_family("aloha")

    #: tool offset from the cube centre when the right gripper grasps (m)
    right_grasp_offset = np.array([0.012, 0.0, 0.008])
    #: left tool offset from the cube centre at hand-over (m)
    left_grasp_offset = np.array([-0.03, 0.0, 0.0])
    meet_point = np.array([0.0, 0.0, 0.2])

    def plan(self, rng: np.random.Generator) -> list[Segment]:
        cube, _ = self.env.task.cube_pose(self.env.data)
        grasp = cube + self.right_grasp_offset
        above = grasp + (0.0, 0.0, 0.1)
        meet_tool = self.meet_point + self.right_grasp_offset
        left_pre = self.meet_point + self.left_grasp_offset - (0.08, 0.0, 0.0)
        facing_cube = rot_z(heading_change(self.env, "right", above)) @ RIGHT_DOWN

        def left_at_cube(env: BimanualEnv) -> Target:
            pos, _ = env.task.cube_pose(env.data)
            return Target(pos + self.left_grasp_offset, LEFT_FORWARD, 1.0)

        def right_up(env: BimanualEnv) -> Target:
            pos, mat = env.embodiment.effector_pose(env.data, "right")
            return Target(pos + (0.04, 0.0, 0.08), RIGHT_DOWN, 1.0)

        return [
            Segment(1.2, {"right": Target(above, facing_cube, 1.0)}, "approach"),
            Segment(0.7, {"right": Target(grasp, RIGHT_DOWN, 1.0)}, "descend"),
            Segment(0.3, {"right": Target(grasp, RIGHT_DOWN, 0.0)}, "close_right"),
            Segment(
                1.2,
                {"right": Target(meet_tool, RIGHT_DOWN, 0.0), "left": Target(left_pre, LEFT_FORWARD, 1.0)},
                "lift_and_meet",
            ),
            Segment(0.6, {"left": left_at_cube}, "left_approach"),
            Segment(0.3, {"left": hold("left", 0.0)}, "close_left"),
            Segment(0.3, {"right": hold("right", 1.0)}, "open_right"),
            Segment(0.6, {"right": right_up}, "retreat_right"),
            Segment(0.8, {}, "hold"),
        ]
