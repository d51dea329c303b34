"""Scripted expert for pouring: grasp both containers, pour in steps about the lip, put both down.

Both grippers approach horizontally along the containers' x axes with the fingers closing on the
containers' +-y walls: the right arm from the pitcher's +x side, the left arm from the cup's -x side.
The pitcher then tilts about the right tool's own axis (the wrist's roll), pouring over its -y wall,
which keeps the water's shifting weight on the grip's strong axis (a friction couple across the two
fingers) instead of the fingers' weak torsional friction.

Every pitcher target is planned as a pitcher pose and turned into a tool pose through the
pitcher-in-tool transform measured after the lift, so a grasp that settled a few millimetres off does
not move the lip. For each angle of the schedule the lip is placed above the cup's actual mouth, high
enough that the tilted lip wall clears the cup's near rim (the lower the tilt, the higher the lip).
The schedule, the tilt speed and the pauses come from ``env.task.config`` (``PourConfig``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim_tasks.env import BimanualEnv
from sim_tasks.experts.base import Segment, Target, WaypointExpert, back_off, hold, min_jerk
from sim_tasks.geometry import orthonormal, rot_x, rot_z, yaw_of
from sim_tasks.registry import embodiments_in_family

#: right tool pointing -x, fingers closing along y (the right arm's natural, home-like orientation)
RIGHT_FORWARD = np.diag([-1.0, -1.0, 1.0])
#: left tool pointing +x, fingers closing along y
LEFT_FORWARD = np.eye(3)


def relative_pose(
    env: BimanualEnv, side: str, obj_pos: np.ndarray, obj_mat: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The tool's pose in the object's frame: (position, rotation)."""
    tool_pos, tool_mat = env.embodiment.effector_pose(env.data, side)
    return obj_mat.T @ (tool_pos - obj_pos), obj_mat.T @ tool_mat


@dataclass
class TiltSegment(Segment):
    """A segment that turns the pitcher about its lip from one tilt angle to another (rad).

    The base class interpolates tool positions linearly; about the lip, the pitcher's lower edge would
    then cut through the cup's near rim on the way. Here every step's pitcher pose is computed exactly.
    """

    start_rad: float = 0.0
    end_rad: float = 0.0


class PourExpert(WaypointExpert):
    """Grasp (both), lift, carry, align, tilt through the schedule, hold, upright, retreat, place, release."""

    name = "pour"
    embodiments = embodiments_in_family("aloha")

    #: tool point in the cup frame along x: the cup is 5 mm deeper than the fingers reach past the tool
    cup_grasp_x_m = -0.005
    #: stand-off along the approach axis before closing in (m)
    standoff_m = 0.1
    lift_m = 0.1
    #: cup origin (centre of its outer bottom face) while the pitcher pours (m, world)
    cup_pour_pos = np.array([-0.03, -0.04, 0.1])
    #: lip above the cup mouth, in the cup frame: y offset from the cup centre (towards the pitcher)
    lip_offset_y_m = 0.012
    #: clearance between the tilted lip wall and the cup's near rim (m)
    rim_clearance_m = 0.02
    #: the upright pitcher waits this far (+y) from its pouring place before moving over the cup (m)
    side_offset_m = 0.08
    #: per-step smoothing of the re-measured pitcher-in-tool pose while pouring (1: no smoothing)
    grasp_filter = 0.3

    def plan(self, rng: np.random.Generator) -> list[Segment]:
        env, task = self.env, self.env.task
        cfg = task.config
        # grasp at mid-wall height
        pitcher_grasp = np.array([0.0, 0.0, (task.pitcher.floor_z + task.pitcher.rim_z) / 2])
        cup_grasp = np.array([self.cup_grasp_x_m, 0.0, (task.cup.floor_z + task.cup.rim_z) / 2])
        ppos, pmat = task.pitcher_pose(env.data)
        cpos, cmat = task.cup_pose(env.data)
        pitcher_yaw = yaw_of(pmat)
        cup_yaw = yaw_of(cmat)
        right_rot = rot_z(pitcher_yaw) @ RIGHT_FORWARD
        left_rot = rot_z(cup_yaw) @ LEFT_FORWARD
        p_grasp = ppos + pmat @ pitcher_grasp
        c_grasp = cpos + cmat @ cup_grasp
        p_pre = ppos + pmat @ (pitcher_grasp + (self.standoff_m, 0.0, 0.0))
        c_pre = cpos + cmat @ (cup_grasp - (self.standoff_m, 0.0, 0.0))
        up = np.array([0.0, 0.0, self.lift_m])
        start_pitcher = (ppos.copy(), pmat.copy())
        rel: dict[str, tuple[np.ndarray, np.ndarray]] = {}

        def measure(env: BimanualEnv) -> None:
            # both objects sit in their grippers now: remember where, in the objects' frames
            rel["right"] = relative_pose(env, "right", *env.task.pitcher_pose(env.data))
            rel["left"] = relative_pose(env, "left", *env.task.cup_pose(env.data))

        def holding(side: str, obj_pos: np.ndarray, obj_mat: np.ndarray, gripper: float = 0.0) -> Target:
            pos, mat = rel[side]
            return Target(obj_pos + obj_mat @ pos, obj_mat @ mat, gripper)

        def cup_to_pour(env: BimanualEnv) -> Target:
            measure(env)
            return holding("left", self.cup_pour_pos, np.eye(3))

        wall_height = task.lip_point()[2]
        # the cup's near side, from the lip's place: its wall and the left finger pressed on it
        # (the left finger on the cup's near wall sticks out by its thickness)
        finger = env.embodiment.gripper("left").finger_thickness_m
        near_side = task.cup.half_y + task.cup_wall_m + finger - self.lip_offset_y_m

        def lip_height(angle: float) -> float:
            """Lip height above the cup rim at ``angle`` that keeps the lip wall above the cup's near side.

            The lip wall's outer face runs from the lip down and away from the cup at ``angle`` from the
            vertical; the part of it still over the cup must stay ``rim_clearance_m`` above the rim.
            """
            over_cup = wall_height if angle < 1e-3 else min(wall_height, near_side / np.sin(angle))
            return over_cup * np.cos(angle) + self.rim_clearance_m

        def lip_target(env: BimanualEnv, angle: float) -> np.ndarray:
            """Where the lip goes at ``angle``, in the world: above the cup's actual mouth."""
            cpos, cmat = env.task.cup_pose(env.data)
            return cpos + cmat @ np.array([0.0, self.lip_offset_y_m, task.cup.rim_z + lip_height(angle)])

        def pitcher_at(angle: float, offset_y: float = 0.0):
            def target(env: BimanualEnv) -> Target:
                mat = rot_x(angle)
                lip = lip_target(env, angle) + (0.0, offset_y, 0.0)
                return holding("right", lip - mat @ task.lip_point(), mat)

            return target

        def pitcher_now(angle: float) -> Target:
            # Closed loop on the grasp: each finger is its own force-limited actuator, so once the tilt
            # turns the closing axis towards vertical the pitcher's weight pushes it and both fingers
            # along that axis, until a finger meets its travel limit (up to ~7 mm here). Re-reading
            # the pitcher-in-tool pose every step keeps the lip where it is meant to be anyway.
            pos, mat = relative_pose(self.env, "right", *task.pitcher_pose(self.env.data))
            old_pos, old_mat = rel["right"]
            rel["right"] = (
                old_pos + self.grasp_filter * (pos - old_pos),
                orthonormal(old_mat + self.grasp_filter * (mat - old_mat)),
            )
            return pitcher_at(angle)(self.env)

        self._pitcher_at = pitcher_now

        def right_pre_stage(env: BimanualEnv) -> Target:
            # the cup is still on its way: aim beside its pouring place
            measure(env)
            lip = self.cup_pour_pos + (0.0, self.lip_offset_y_m + self.side_offset_m, task.cup.rim_z)
            lip = lip + (0.0, 0.0, lip_height(0.0))
            return holding("right", lip - task.lip_point(), np.eye(3))

        def pitcher_home_above(env: BimanualEnv) -> Target:
            pos, mat = start_pitcher
            return holding("right", pos + up + (0.0, 0.0, 0.003), mat)

        def pitcher_home(env: BimanualEnv) -> Target:
            pos, mat = start_pitcher
            return holding("right", pos + (0.0, 0.0, 0.003), mat)

        def cup_down(env: BimanualEnv) -> Target:
            return holding("left", self.cup_pour_pos * (1.0, 1.0, 0.0) + (0.0, 0.0, 0.003), np.eye(3))

        segments = [
            Segment(
                1.4,
                {"right": Target(p_pre, right_rot, 1.0), "left": Target(c_pre, left_rot, 1.0)},
                "approach",
            ),
            Segment(
                0.7,
                {"right": Target(p_grasp, right_rot, 1.0), "left": Target(c_grasp, left_rot, 1.0)},
                "reach",
            ),
            Segment(
                0.4,
                {"right": Target(p_grasp, right_rot, 0.0), "left": Target(c_grasp, left_rot, 0.0)},
                "close",
            ),
            Segment(
                0.8,
                {"right": Target(p_grasp + up, right_rot, 0.0), "left": Target(c_grasp + up, left_rot, 0.0)},
                "lift",
            ),
            Segment(1.5, {"left": cup_to_pour, "right": right_pre_stage}, "carry"),
            Segment(0.8, {"right": pitcher_at(0.0)}, "align"),
        ]
        previous = 0.0
        for i, angle in enumerate(cfg.tilt_schedule_rad):
            duration = max(0.1, (angle - previous) / cfg.tilt_speed_rad_s)
            segments.append(TiltSegment(duration, {}, f"tilt_{i}", previous, angle))
            last = i == len(cfg.tilt_schedule_rad) - 1
            hold_s = cfg.pour_hold_s if last else cfg.tilt_pause_s
            if hold_s > 0:
                segments.append(TiltSegment(hold_s, {}, "pour_hold" if last else f"pause_{i}", angle, angle))
            previous = angle
        segments += [
            TiltSegment(max(0.6, previous / 1.2), {}, "upright", previous, 0.0),
            Segment(0.8, {"right": pitcher_at(0.0, self.side_offset_m)}, "retreat"),
            Segment(1.2, {"right": pitcher_home_above, "left": cup_down}, "carry_back"),
            Segment(0.8, {"right": pitcher_home}, "place"),
            Segment(0.4, {"right": hold("right", 1.0), "left": hold("left", 1.0)}, "open"),
            # straight back out along the fingers, and up
            Segment(0.6, {side: back_off(side, 0.08, 0.06) for side in ("right", "left")}, "back_off"),
        ]
        return segments

    def _advance(self) -> None:
        super()._advance()
        seg = self._current_tilt()
        if seg is not None:
            # the base class holds the right arm (start is goal); act() drives it about the lip
            end = self._pitcher_at(seg.end_rad)
            self._start["right"] = self._goal["right"] = end

    def _current_tilt(self) -> TiltSegment | None:
        if self._finished or not 0 <= self._seg_index < len(self._segments):
            return None
        seg = self._segments[self._seg_index]
        return seg if isinstance(seg, TiltSegment) else None

    def act(self, obs: dict) -> np.ndarray:
        action = super().act(obs)
        seg = self._current_tilt()
        if seg is None:
            return action
        s = min_jerk(self._seg_step / self._seg_steps)
        tgt = self._pitcher_at(seg.start_rad + s * (seg.end_rad - seg.start_rad))
        emb = self.env.embodiment
        res = emb.solve_ik(self.env.model, self.env.data, "right", tgt.pos, tgt.mat, q_init=self._q["right"])
        self._q["right"] = res.qpos
        action[emb.limb_action_slice("right")] = res.qpos
        return action
