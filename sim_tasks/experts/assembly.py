"""Scripted experts for the assembly tasks: the left grasps the held part, the right brings its part to it.

Both experts first send the left gripper in horizontally (from -x, fingers square to the held part's
sides) and close it on the held part; the right gripper, pointing down, waits open around its part
until the left has closed, then grasps and lifts it. The right plans where the part goes from the
part's measured pose, not from its own tool point: when a carrying segment starts, the offset between
the tool point and the part is read off and kept, so a part that sits off-centre between the fingers
still lands on the axis. Goals are computed from the held part's pose when each segment starts (the
left's grasp may shift it). The last approach above the neck / hole is closed-loop: short segments
that each correct the commanded tool point by the part's remaining error, which also takes out the
arm's steady tracking error (about the size of the clearances).

Screw cap: the cap is carried over the neck and lowered onto the thread's start (the thread engages).
Then ``turn`` / regrasp cycles: the wrist turns the closed gripper clockwise (seen from above) by at
most ``turn_per_cycle_rad`` (120 degrees: a wrist turn is limited, so 1.5 turns take five cycles),
descending by the thread's advance; the gripper opens, turns back to its start orientation, centres on
the cap and closes again. Each turn is planned when it starts from the turns still missing (read from
the task's thread angle) plus ``overdrive_rad``, so the last one ends against the seated stop; another
cycle is added after a turn while the cap is not tight (a grip slips ~10 degrees per turn). Then the
right opens and rises, the left opens and backs off.

Peg in hole: the peg is lifted, carried over the hole with its tip ``hover_m`` above the mouth, lowered
until the tip is ``insert_margin_m`` above the hole's bottom, released; the right rises, the left opens
and backs off.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from sim_tasks.env import BimanualEnv
from sim_tasks.experts.aloha_poses import LEFT_FORWARD, RIGHT_DOWN, heading_change
from sim_tasks.experts.base import Segment, Target, WaypointExpert, back_off, hold
from sim_tasks.geometry import rot_z, yaw_of
from sim_tasks.registry import embodiments_in_family

#: where the part's centre should go, computed from the env when a segment starts (the held part may
#: have shifted when the left closed on it)
GoalFn = Callable[[BimanualEnv], np.ndarray]


def tool(env: BimanualEnv, side: str) -> tuple[np.ndarray, np.ndarray]:
    return env.embodiment.effector_pose(env.data, side)


def facing(env: BimanualEnv, side: str, point: np.ndarray, base: np.ndarray) -> np.ndarray:
    """``base`` orientation turned about z so that ``side``'s tool faces ``point`` from its arm's base."""
    return rot_z(heading_change(env, side, point)) @ base


class AssemblyExpert(WaypointExpert):
    """The shared opening: left grasps the held part, right grasps its part after the left has closed."""

    embodiments = embodiments_in_family("aloha")

    #: height of the left tool point when it grasps the held part (m)
    left_grasp_z = 0.05
    #: the left comes in from this far back along its heading (m)
    left_standoff_m = 0.07
    #: right tool point above the part's centre when it grasps (m)
    right_grasp_dz = 0.013
    right_hover_m = 0.09

    def held_pos(self) -> np.ndarray:
        return self.env.task.held_pos(self.env.data)

    def held_yaw(self) -> float:
        return yaw_of(self.env.task.held_mat(self.env.data))

    def part_pos(self) -> np.ndarray:
        return self.env.task.part_pos(self.env.data)

    def opening(self) -> list[Segment]:
        env = self.env
        held = self.held_pos()
        part = self.part_pos()
        left_at = np.array([held[0], held[1], self.left_grasp_z])
        # fingers parallel to the held part's side faces
        left_mat = rot_z(self.held_yaw()) @ LEFT_FORWARD
        left_pre = left_at - self.left_standoff_m * left_mat[:, 0]
        right_above = part + (0.0, 0.0, self.right_grasp_dz + self.right_hover_m)
        right_mat = facing(env, "right", right_above, RIGHT_DOWN)
        right_grasp = part + (0.0, 0.0, self.right_grasp_dz)
        return [
            Segment(
                1.0,
                {"left": Target(left_pre, left_mat, 1.0), "right": Target(right_above, right_mat, 1.0)},
                "approach",
            ),
            Segment(
                0.7,
                {"left": Target(left_at, left_mat, 1.0), "right": Target(right_grasp, right_mat, 1.0)},
                "left_in_right_down",
            ),
            Segment(0.3, {"left": Target(left_at, left_mat, 0.0)}, "close_left"),
            Segment(0.3, {"right": Target(right_grasp, right_mat, 0.0)}, "close_right"),
        ]

    def closing(self) -> list[Segment]:
        def right_up(env: BimanualEnv) -> Target:
            pos, mat = tool(env, "right")
            return Target(pos + (0.0, 0.0, 0.08), mat, 1.0)

        return [
            Segment(0.25, {"right": hold("right", 1.0)}, "open_right"),
            Segment(0.5, {"right": right_up}, "right_up"),
            Segment(0.3, {"left": hold("left", 1.0)}, "open_left"),
            Segment(0.5, {"left": back_off("left", 0.07)}, "left_back"),
            Segment(0.4, {}, "hold"),
        ]

    def carry(self, goal_part: GoalFn, mat: np.ndarray):
        """A target putting the part's centre at ``goal_part(env)`` (tool offset measured when it starts)."""

        def target(env: BimanualEnv) -> Target:
            pos, now = tool(env, "right")
            # the part turns with the tool: carry its offset in the tool's frame
            offset_tool = now.T @ (pos - self.part_pos())
            return Target(goal_part(env) + mat @ offset_tool, mat, 0.0)

        return target

    def nudge(self, goal_part: GoalFn):
        """A target that corrects the last commanded tool point by the part's remaining error.

        Correcting the command (not the measured tool point) also removes the arm's steady tracking
        error, which is of the order of the skirt / hole clearance.
        """

        def target(env: BimanualEnv) -> Target:
            last = self._goal["right"]
            return Target(last.pos + (goal_part(env) - self.part_pos()), last.mat, 0.0)

        return target


class ScrewCapExpert(AssemblyExpert):
    """Grasp bottle (left) and cap (right), put the cap on the neck, screw it in regrasp cycles, release."""

    name = "screw_cap"

    turn_per_cycle_rad = np.deg2rad(120.0)
    overdrive_rad = np.deg2rad(12.0)
    #: the cap is turned counterclockwise by this before the first turn, so the wrist's clockwise
    #: turns span about +-60 degrees around its neutral (rad)
    pre_turn_rad = np.deg2rad(60.0)
    #: gripper opening while it turns back (0..1; 0.6 leaves ~5 mm beside the cap)
    regrasp_open = 0.6
    #: at most this many turn cycles (five are needed for 1.5 turns at ~108 degrees each); six is what
    #: fits in the 850-step episode with the release and retreat after it (eight would run past its end)
    max_cycles = 6

    def plan(self, rng: np.random.Generator) -> list[Segment]:
        env, task = self.env, self.env.task
        segments = self.opening()
        start = task.thread_start(env.data)
        # the orientation the right screws from: facing the neck, turned counterclockwise
        above_neck = start + (0.0, 0.0, 0.04)
        screw_mat = rot_z(self.pre_turn_rad) @ facing(env, "right", above_neck, RIGHT_DOWN)
        lift_mat = segments[-1].targets["right"].mat

        def lift(env: BimanualEnv) -> Target:
            # straight up to the carrying height first, so the fingers pass above the neck
            pos, mat = tool(env, "right")
            return Target(pos + (0.0, 0.0, above_neck[2] - self.part_pos()[2]), lift_mat, 0.0)

        def at_start(dz: float) -> GoalFn:
            return lambda env: env.task.thread_start(env.data) + (0.0, 0.0, dz)

        segments += [
            Segment(0.6, {"right": lift}, "lift"),
            Segment(0.9, {"right": self.carry(at_start(0.04), screw_mat)}, "over_neck"),
            Segment(0.5, {"right": self.carry(at_start(0.012), screw_mat)}, "to_entry"),
            Segment(0.3, {"right": self.nudge(at_start(0.012))}, "centre_on_neck"),
            Segment(0.6, {"right": self.nudge(at_start(-0.0015))}, "lower_on_neck"),
        ]
        self._screw_mat = screw_mat
        self._cycles = 1
        return [*segments, self.turn_segment(0), *self.closing()]

    def turn_segment(self, k: int) -> Segment:
        """Turn the closed gripper clockwise by what is still missing (at most one wrist turn)."""
        task = self.env.task
        full = task.config.turns_to_tighten * 2 * np.pi
        pitch = task.config.thread_pitch_m

        def turn(env: BimanualEnv) -> Target:
            remaining = full - 2 * np.pi * task.turns(env.data)
            angle = float(np.clip(remaining + self.overdrive_rad, 0.0, self.turn_per_cycle_rad))
            pos, mat = tool(env, "right")
            axis = self.part_pos()
            spin = rot_z(-angle)  # clockwise seen from above
            goal = axis + spin @ (pos - axis)
            goal[2] = pos[2] - pitch * min(angle, max(remaining, 0.0)) / (2 * np.pi)
            return Target(goal, spin @ mat, 0.0)

        return Segment(0.7, {"right": turn}, f"turn_{k}")

    def regrasp_segments(self, k: int) -> list[Segment]:
        """Open, turn back to the screwing orientation centred on the cap, close."""

        def back(env: BimanualEnv) -> Target:
            cap = self.part_pos()
            return Target(cap + (0.0, 0.0, self.right_grasp_dz), self._screw_mat, self.regrasp_open)

        return [
            Segment(0.2, {"right": hold("right", self.regrasp_open)}, f"open_{k}"),
            Segment(0.5, {"right": back}, f"back_{k}"),
            Segment(0.25, {"right": hold("right", 0.0)}, f"close_{k}"),
        ]

    def _advance(self) -> None:
        # cycles are added one at a time after each turn while the cap is not tight yet, so a grip
        # that slipped during a turn costs one more cycle instead of a loose cap
        i = self._seg_index
        if (
            0 <= i < len(self._segments)
            and self._segments[i].name.startswith("turn_")
            and self._cycles < self.max_cycles
            and not self.env.task.tight(self.env.data)
        ):
            k = self._cycles
            self._segments[i + 1 : i + 1] = [*self.regrasp_segments(k), self.turn_segment(k)]
            self._cycles += 1
        super()._advance()


class PegInHoleExpert(AssemblyExpert):
    """Grasp base (left) and peg (right), carry the peg over the hole, insert, release."""

    name = "peg_in_hole"

    left_grasp_z = 0.024
    right_grasp_dz = 0.028
    hover_m = 0.008
    insert_margin_m = 0.002

    def plan(self, rng: np.random.Generator) -> list[Segment]:
        from sim_tasks.tasks.assembly import PEG_HALF_LENGTH

        env, task = self.env, self.env.task
        segments = self.opening()
        over = task.hole_top(env.data) + (0.0, 0.0, PEG_HALF_LENGTH + 0.03)
        mat = facing(env, "right", over, RIGHT_DOWN)
        lift_mat = segments[-1].targets["right"].mat
        depth = task.config.hole_depth_m

        def lift(env: BimanualEnv) -> Target:
            pos, _ = tool(env, "right")
            return Target(pos + (0.0, 0.0, 0.07), lift_mat, 0.0)

        def at_mouth(dz: float) -> GoalFn:
            return lambda env: env.task.hole_top(env.data) + (0.0, 0.0, PEG_HALF_LENGTH + dz)

        hover = at_mouth(self.hover_m)
        segments += [
            Segment(0.5, {"right": lift}, "lift"),
            Segment(1.0, {"right": self.carry(at_mouth(0.03), mat)}, "over_hole"),
            Segment(0.5, {"right": self.carry(hover, mat)}, "hover"),
            Segment(0.3, {"right": self.nudge(hover)}, "centre_on_hole"),
            Segment(0.3, {"right": self.nudge(hover)}, "centre_again"),
            Segment(0.8, {"right": self.nudge(at_mouth(self.insert_margin_m - depth))}, "insert"),
        ]
        return segments + self.closing()
