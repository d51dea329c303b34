"""Scripted expert for towel folding: both arms approach, pinch, lift, fold and release together.

Every fold step (one for ``half`` and ``triangle``, two for ``quarter``; the fold type is read from
``env.task.config.fold_type``) runs the same two-hand pattern, the hands moving in step:

1. ``approach``: tool 7 cm above its grasp vertex (``task.grasp_points``), gripper open, pointing down.
2. ``descend``: tool 2.2 cm above the table over the vertex, so the vertex lies between the fingertips.
3. ``close``: the gripper closes; the task's grasp model ties the vertex to the gripper (pinch).
4. ``lift``: up to ``lift_height_m`` while moving a third of the way towards the landing point.
5. ``fold``: over the landing point (``task.landing_point``: where the cloth under the vertex's ideal
   place is now), descending to 5 cm.
6. ``lay``: down to the laying height, so the vertex rests on the cloth under it.
7. ``release``: the gripper opens (the tie releases), then ``retreat`` 8 cm up.

Grasp and landing points are read from the cloth when their segment starts (callable targets), so a
second fold step grasps the towel where the first left it. The hands point down with the fingers'
closing axis across the arm's heading (the wrist rotate stays near zero, away from the IK's roll /
rotate branch flips, see the cube transfer expert), so the two grippers face each other with their
thin sides: in the triangle fold their grasp points are ~9 cm apart.
"""

from __future__ import annotations

import numpy as np

from sim_tasks.env import BimanualEnv
from sim_tasks.experts.base import Segment, Target, WaypointExpert
from sim_tasks.geometry import rot_z, wrap_angle
from sim_tasks.registry import embodiments_in_family

#: tool pointing down (-z) for an arm whose heading is +x (left) / -x (right); fingers close along y
DOWN = {
    "left": np.column_stack([(0.0, 0.0, -1.0), (0.0, 1.0, 0.0), (1.0, 0.0, 0.0)]),
    "right": np.column_stack([(0.0, 0.0, -1.0), (0.0, -1.0, 0.0), (-1.0, 0.0, 0.0)]),
}
SIDES = ("left", "right")


def down_facing(env: BimanualEnv, side: str, point: np.ndarray) -> np.ndarray:
    """Tool rotation pointing down, turned about z to the heading from ``side``'s waist to ``point``."""
    base, rest = env.embodiment.arm_base(env.data, side)
    heading = np.arctan2(point[1] - base[1], point[0] - base[0]) - rest
    return rot_z(wrap_angle(heading)) @ DOWN[side]


class TowelFoldExpert(WaypointExpert):
    """Two-hand fold(s) of the towel for every fold type (see the module docstring)."""

    name = "towel_fold"
    embodiments = embodiments_in_family("aloha")

    hover_m = 0.07
    #: tool height when pinching a vertex lying on the table (fingertips ~2 mm above the table)
    grasp_height_m = 0.022
    lay_height_m = 0.026
    #: the held vertex swings over the fold line on a half circle (radius: half the carry distance,
    #: times this), through these angles (rad), then is laid down
    arc_scale = 0.9
    arc_angles = (1.2, 2.3)

    def plan(self, rng: np.random.Generator) -> list[Segment]:
        segments: list[Segment] = []
        for step in range(self.env.task.num_fold_steps()):
            segments += self._fold_step(step)
        segments.append(Segment(0.5, {}, "settle"))
        return segments

    def _fold_step(self, step: int) -> list[Segment]:
        task = self.env.task
        grasp = task.grasp_points(step)
        memo: dict[str, np.ndarray] = {}

        def pose(side: str, where: str, gripper: float):
            def resolve(env: BimanualEnv) -> Target:
                if where == "approach":
                    memo[side] = task.vertex_positions(env.data)[grasp[side]].copy()
                    memo[f"{side}_land"] = task.landing_point(env.data, grasp[side], step)
                g, land = memo[side], memo[f"{side}_land"]
                foot = 0.5 * (g[:2] + land[:2])
                radius = 0.5 * float(np.linalg.norm(land[:2] - g[:2]))
                if where == "approach":
                    p = np.array([g[0], g[1], self.hover_m])
                elif where in ("descend", "close"):
                    p = np.array([g[0], g[1], self.grasp_height_m])
                elif where.startswith("arc"):
                    theta = self.arc_angles[int(where[3:])]
                    xy = foot + np.cos(theta) * (g[:2] - foot)
                    p = np.array(
                        [xy[0], xy[1], self.grasp_height_m + self.arc_scale * radius * np.sin(theta)]
                    )
                elif where in ("lay", "release"):
                    p = np.array([land[0], land[1], self.lay_height_m])
                else:  # retreat
                    p = np.array([land[0], land[1], self.lay_height_m + 0.08])
                return Target(p, down_facing(env, side, p), gripper)

            return resolve

        def both(where: str, gripper: float) -> dict:
            return {s: pose(s, where, gripper) for s in SIDES}

        return [
            Segment(1.0, both("approach", 1.0), f"approach_{step}"),
            Segment(0.5, both("descend", 1.0), f"descend_{step}"),
            Segment(0.35, both("close", 0.0), f"close_{step}"),
            Segment(0.6, both("arc0", 0.0), f"lift_{step}"),
            Segment(0.6, both("arc1", 0.0), f"fold_{step}"),
            Segment(0.6, both("lay", 0.0), f"lay_{step}"),
            Segment(0.3, both("release", 1.0), f"release_{step}"),
            Segment(0.5, both("retreat", 1.0), f"retreat_{step}"),
        ]
