"""Humanoid locomotion tasks for the ``humanoid`` embodiment family (``h1_2``): walk, walk and reach, carry.

The tasks read the robot through the ``Humanoid`` interface (``sim_tasks.embodiments.base``): base pose,
named joints and sensors, the leg and arm joints a locomotion observation reports, effectors ``left`` /
``right``. The joint names below are the h1_2 ones.

Gymnasium ids ``sim_tasks/Walk-v1``, ``sim_tasks/WalkAndReach-v3``, ``sim_tasks/Carry-v1`` (history
below); flat ground (``assets/locomotion.xml``); control at 50 Hz on a 2 ms physics step.

Observation (``environment_state``), the 61 locomotion values in this order, all in the pelvis (base)
frame unless said otherwise:

| index  | values                                                                   |
|--------|--------------------------------------------------------------------------|
| 0-2    | base angular velocity (pelvis gyro, rad/s)                               |
| 3-5    | projected gravity (unit gravity direction in the pelvis frame)           |
| 6-8    | velocity command (vx, vy in m/s in the heading frame, yaw rate in rad/s) |
| 9-18   | leg joint positions minus the start pose, left then right (hip_yaw, hip_roll, hip_pitch, |
|        | knee, ankle_pitch)                                                       |
| 19-28  | the same joints' velocities (rad/s)                                      |
| 29-38  | previous leg actions (the joint targets in force, minus the start pose)  |
| 39-46  | arm joint positions, left then right: shoulder_pitch, shoulder_roll, shoulder_yaw, elbow |
| 47-54  | the same joints' velocities x 0.05                                       |
| 55-60  | wrist forces x 0.1 (N, left then right, in each wrist sensor's frame)    |

The robot's ankle roll joints are not among the ten leg values (the issue's layout has five per leg); they
are in ``agent_pos`` like every other joint. Task extras follow the 61 values: ``walk`` with
``arm_task="reach"`` adds the left and right hand targets (6, heading frame, relative to the pelvis);
``walk_and_reach`` adds the walk target (2, heading frame, relative to the pelvis), the reach point (3,
same frame) and, per hand (left, right), the reach point minus the hand (3, same axes); ``carry`` adds the
payload position relative to the pelvis (3, heading frame).

Randomization: the command (vx, vy, yaw rate) is drawn uniformly from the config ranges, and, with
``command_change``, once more at a random time in ``command_change_s``; the base starts with a random
horizontal velocity of up to ``push_mps``. ``walk`` with ``arm_task="reach"`` draws a new target for one
hand (alternating) every ``reach_period_s``: 0.25-0.45 m ahead of the pelvis, 0.1-0.35 m to its side,
-0.15..0.25 m above it; the other hand's target is its rest point (where the start pose has it).
walk_and_reach draws the walk target 2-5 m ahead and the reach point's lateral offset (+-0.3 m); the reach
point is 0.3 m beyond the walk target at 0.8 m, above a table whose top is at 0.70 m (10 cm below the point,
so a hand at the point has room for its fingers) and whose front edge is 4 cm before the point. Its forward
command is ``approach_gain`` x the remaining distance, capped at ``approach_speed_mps``, so the walk ends
slowly; it drops to zero once the pelvis is within ``arrive_radius_m`` of the walk target.
carry starts with the arms in the carry pose (palms up, fingers forward) and the box resting on both palms.

Reward (terms returned as a dict and summed): ``lin_vel_tracking`` 1.5 exp(-|v_xy - c_xy|^2 / 0.25),
``yaw_tracking`` 0.8 exp(-(w_z - c_yaw)^2 / 0.25), ``base_height`` -0.8 (h - 0.96)^2, ``upright``
-2.0 |g_xy|^2, ``arm_disturbance`` -0.005 |arm joint accel|^2, ``com_stability`` -0.2 |v_com,z|,
``action_rate`` -0.01 |a_t - a_t-1|^2 (joint targets), ``torque`` -3e-5 |tau|^2, ``termination`` -200 on a
fall. walk_and_reach adds ``walk_progress`` (speed towards the walk target, m/s), ``reach``
exp(-|hand - point| / 0.1) while within 0.5 m of the walk target, and ``arm_phase`` -0.01 |arm qvel|^2
while farther away. The scales and kernel widths are config fields (``reward_<term>``,
``reward_tracking_sigma``, ``reward_reach_scale_m``; defaults as given).

Failure tags (carry only; walk and walk_and_reach report none): ``grasp_slip`` once the payload has
dropped (``payload_dropped``). A fall is not a tag: it ends the episode and is the ``fallen`` metric.

Falls: the pelvis below ``fall_height_m`` or tilted more than ``fall_tilt_rad`` ends the episode
(``episode_failed``) and is reported as ``fallen``.

Metrics (``evaluate``): ``fallen``; ``tracking_error_mps``: running mean, after ``warmup_s``, of
|mean base velocity - mean command| over a sliding ``tracking_window_s`` window (heading frame): one
window spans two steps, so the lateral sway of a walking gait averages out as in a treadmill or
motion-capture measurement; ``inst_tracking_error_mps``: the same without the window;
``yaw_rate_error``; ``hand_target_error_m`` (arm_task="reach": mean hand-to-target distance over the same
ticks, the moves to new targets included; 0 otherwise); carry: ``payload_dropped`` (the box centre once
more than ``drop_distance_m`` from where the palms hold it). Success: walk / carry — the episode ran to
its end without a fall and with ``tracking_error_mps`` <= ``success_tracking_mps`` (carry: and the payload
never dropped); walk_and_reach — a hand within 5 cm of the reach point, not fallen.

Version history: v0 — first release. v1 — walk: reachable rest targets for arm_task="reach" (the start
pose's hand positions) and the ``hand_target_error_m`` metric; walk_and_reach: forward command from the
measured pelvis with ``approach_gain`` (was 1.0 x a low-passed position, which kept the command high up to
the target); carry: the box (0.12 x 0.32 x 0.12 m) is carried on the upturned palms (was squeezed between
inward-facing palms, which did not hold it), drops measured from the held position (``drop_distance_m``
0.12 m, was 0.25 m from the hands' midpoint). v2 — walk_and_reach only: the ``walk_progress`` reward term is
the walk-target distance covered over the step (it read the distance after the step twice and was always 0).
v3 — walk_and_reach only: the state also carries each hand's offset to the reach point
(``left_hand_to_point_x`` ... ``right_hand_to_point_z``): a learned arm saw the point and its joint angles
only and had to learn the arm's forward kinematics to within the 5 cm success radius.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from sim_tasks.checks import at_least, positive, within
from sim_tasks.embodiments.base import Embodiment, Humanoid
from sim_tasks.geometry import rot_z, tilt_of, to_heading, yaw_of
from sim_tasks.registry import EMBODIMENTS, embodiments_in_family
from sim_tasks.tasks.base import Task, TaskConfig, joint_address, place_free_body

NOMINAL_HEIGHT_M = 0.96
ARM_TASKS = ("idle", "reach")
#: left hand's rest target for arm_task="reach" (pelvis-relative, heading frame): where the start pose has it
REST_HAND_OFFSET = np.array([0.11, 0.28, -0.16])


@dataclass(frozen=True)
class WalkConfig(TaskConfig):
    """Velocity-command ranges (m/s, rad/s), perturbations, fall thresholds and metric windows."""

    episode_steps: int = 500
    vx_range: tuple[float, float] = (0.0, 0.4)
    vy_range: tuple[float, float] = (-0.1, 0.1)
    yaw_rate_range: tuple[float, float] = (-0.25, 0.25)
    #: draw a second command at a random time in ``command_change_s``
    command_change: bool = True
    command_change_s: tuple[float, float] = (4.0, 7.0)
    push_mps: float = at_least(0, default=0.05)
    #: "idle" (arms hang) or "reach" (the task asks for a new hand target every ``reach_period_s``)
    arm_task: str = "idle"
    reach_period_s: float = positive(2.0)
    fall_height_m: float = within(0.2, NOMINAL_HEIGHT_M, default=0.6, open_low=True, open_high=True)
    fall_tilt_rad: float = 0.8
    warmup_s: float = at_least(0, default=2.0)
    tracking_window_s: float = positive(1.0)
    success_tracking_mps: float = 0.15
    # --- reward scales (the module docstring gives each term's formula)
    reward_lin_vel_tracking: float = 1.5
    reward_yaw_tracking: float = 0.8
    #: width of the tracking kernels exp(-err^2 / sigma), (m/s)^2 and (rad/s)^2
    reward_tracking_sigma: float = positive(0.25)
    reward_base_height: float = -0.8
    reward_upright: float = -2.0
    reward_arm_disturbance: float = -0.005
    reward_com_stability: float = -0.2
    reward_action_rate: float = -0.01
    reward_torque: float = -3e-5
    reward_termination: float = -200.0

    def __post_init__(self) -> None:
        super().__post_init__()
        self.check_ranges("command_change_s")
        if self.arm_task not in ARM_TASKS:
            raise ValueError(f"arm_task must be one of {', '.join(ARM_TASKS)}, got {self.arm_task!r}")
        if not 0 < self.fall_tilt_rad < np.pi / 2:
            raise ValueError(f"fall_tilt_rad must be in (0, pi/2), got {self.fall_tilt_rad}")


class WalkTask[C: WalkConfig](Task[C]):
    """Track a commanded base velocity (vx, vy, yaw rate) on flat ground without falling."""

    name = "walk"
    version = 1
    description = "Walk on flat ground following the commanded forward, sideways and turning velocity."
    supported_embodiments = embodiments_in_family("humanoid", default="h1_2")
    scene_file = "locomotion.xml"
    config_cls = WalkConfig

    #: scene bodies this task keeps (the others are deleted in build)
    scene_bodies: tuple[str, ...] = ()

    def build(self, spec: mujoco.MjSpec) -> None:
        for body in ("table", "reach_target", "payload"):
            if body not in self.scene_bodies:
                spec.delete(spec.body(body))

    def bind(self, model: mujoco.MjModel, embodiment: Embodiment) -> None:
        if not isinstance(embodiment, Humanoid):
            raise TypeError(f"{self.name} needs a Humanoid embodiment, got {type(embodiment).__name__}")
        self.emb: Humanoid = embodiment
        self.model = model
        self.dt = 1.0 / self.config.control_hz
        home = embodiment.home_action
        names = embodiment.action_names
        leg, arm = self._observed_joints()
        self._leg_q = np.array([embodiment.joint_qadr(n) for n in leg])
        self._leg_v = np.array([embodiment.joint_dofadr(n) for n in leg])
        self._leg_act = np.array([embodiment.joint_actuator(n) for n in leg])
        self._leg_default = np.array([home[names.index(n)] for n in leg], dtype=np.float64)
        self._arm_q = np.array([embodiment.joint_qadr(n) for n in arm])
        self._arm_v = np.array([embodiment.joint_dofadr(n) for n in arm])
        # every arm joint, left arm then right (action order)
        all_arm = [n for sl in embodiment.arm_action_slices().values() for n in names[sl]]
        self._all_arm_v = np.array([embodiment.joint_dofadr(n) for n in all_arm])
        # every actuated joint (all but the hand commands), in action order
        joints = np.setdiff1d(
            np.arange(len(names)), [embodiment.gripper_action_index(e) for e in embodiment.effectors]
        )
        self._joint_act = np.array([embodiment.joint_actuator(names[i]) for i in joints])
        self._window = max(1, round(self.config.tracking_window_s / self.dt))
        self._reset_episode_state(np.zeros(3), np.zeros(3), np.inf, np.zeros(len(self._joint_act)))

    def _observed_joints(self, emb: type[Humanoid] | Humanoid | None = None) -> tuple[list[str], list[str]]:
        """The leg and arm joint names of the locomotion observation, left then right."""
        emb = emb or self.emb
        leg = [emb.joint_name(s, j) for s in emb.sides for j in emb.locomotion_leg_joints]
        arm = [emb.joint_name(s, j) for s in emb.sides for j in emb.locomotion_arm_joints]
        return leg, arm

    # ----- episode -----
    def _reset_episode_state(
        self, cmd0: np.ndarray, cmd1: np.ndarray, t_change: float, ctrl: np.ndarray
    ) -> None:
        self._cmd0, self._cmd1, self._t_change = cmd0.copy(), cmd1.copy(), float(t_change)
        self._steps = 0
        self._fallen = False
        self._prev_ctrl = ctrl.copy()
        self._cur_ctrl = ctrl.copy()
        self._vel_buf = np.zeros((self._window, 3))
        self._cmd_buf = np.zeros((self._window, 3))
        self._err_sum = self._inst_sum = self._yaw_sum = self._hand_sum = 0.0
        self._err_n = 0
        self._hand_targets = np.zeros((0, 2, 3))
        self._extra_episode_state: dict[str, Any] = {}

    def _draw_command(self, rng: np.random.Generator) -> np.ndarray:
        c = self.config
        return np.array([rng.uniform(*c.vx_range), rng.uniform(*c.vy_range), rng.uniform(*c.yaw_rate_range)])

    def initialize_episode(
        self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator
    ) -> None:
        c = self.config
        cmd0 = self._draw_command(rng)
        cmd1 = self._draw_command(rng)
        t_change = rng.uniform(*c.command_change_s) if c.command_change else np.inf
        push = rng.normal(size=2)
        push *= c.push_mps * rng.uniform() / max(np.linalg.norm(push), 1e-9)
        data.qvel[self.emb.base_dofadr : self.emb.base_dofadr + 2] = push
        self._reset_episode_state(cmd0, cmd1, t_change, data.ctrl[self._joint_act])
        if c.arm_task == "reach":
            n = int(np.ceil(c.episode_steps * self.dt / c.reach_period_s)) + 1
            self._hand_targets = self._draw_hand_targets(rng, n)

    @staticmethod
    def _draw_hand_targets(rng: np.random.Generator, n: int) -> np.ndarray:
        """(n, 2, 3) hand targets relative to the pelvis in the heading frame; one hand moves per period."""
        rest = np.array([REST_HAND_OFFSET, REST_HAND_OFFSET * np.array([1.0, -1.0, 1.0])])
        out = np.empty((n, 2, 3))
        for i in range(n):
            out[i] = rest
            if i == 0:
                continue
            side = (i - 1) % 2
            sign = 1.0 if side == 0 else -1.0
            out[i, side] = (rng.uniform(0.25, 0.45), sign * rng.uniform(0.1, 0.35), rng.uniform(-0.15, 0.25))
        return out

    def command(self, data: mujoco.MjData) -> np.ndarray:
        """The velocity command in force now: (vx, vy) m/s in the heading frame and yaw rate rad/s."""
        return (self._cmd1 if data.time >= self._t_change else self._cmd0).copy()

    def hand_targets(self, data: mujoco.MjData) -> np.ndarray | None:
        """(2, 3) left/right hand targets (pelvis-relative, heading frame) for arm_task="reach"."""
        if self.config.arm_task != "reach":
            return None
        i = min(int(data.time / self.config.reach_period_s), len(self._hand_targets) - 1)
        return self._hand_targets[i].copy()

    # ----- measurements -----
    def base_state(self, data: mujoco.MjData) -> dict[str, Any]:
        pos, mat = self.emb.base_pose(data)
        yaw = yaw_of(mat)
        d = self.emb.base_dofadr
        v_world = data.qvel[d : d + 3]
        return {
            "pos": pos,
            "mat": mat,
            "yaw": yaw,
            "vel_heading": to_heading(v_world[:2], yaw),
            "yaw_rate": float(data.qvel[d + 5]),
            "gravity": mat.T @ np.array([0.0, 0.0, -1.0]),
        }

    def hand_target_error(self, data: mujoco.MjData) -> float:
        """Mean distance (m) of the two hands from their targets (arm_task="reach"; 0 otherwise)."""
        targets = self.hand_targets(data)
        if targets is None:
            return 0.0
        pos, mat = self.emb.base_pose(data)
        rot = rot_z(yaw_of(mat))
        errs = [
            np.linalg.norm(self.emb.effector_pose(data, s)[0] - (pos + rot @ t))
            for s, t in zip(self.emb.sides, targets, strict=True)
        ]
        return float(np.mean(errs))

    def is_fallen(self, data: mujoco.MjData) -> bool:
        pos, mat = self.emb.base_pose(data)
        tilt = tilt_of(mat)
        return bool(pos[2] < self.config.fall_height_m or tilt > self.config.fall_tilt_rad)

    def episode_failed(self) -> bool:
        """True once the robot has fallen (the env ends the episode)."""
        return self._fallen

    def count_step(self, data: mujoco.MjData) -> None:
        """The per-step bookkeeping every walking task keeps: step count, joint-target history, falls."""
        self._steps += 1
        self._prev_ctrl = self._cur_ctrl
        self._cur_ctrl = data.ctrl[self._joint_act].copy()
        if self.is_fallen(data):
            self._fallen = True

    def after_step(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        self.count_step(data)
        b = self.base_state(data)
        cmd = self.command(data)
        i = self._steps % self._window
        self._vel_buf[i] = (*b["vel_heading"], b["yaw_rate"])
        self._cmd_buf[i] = cmd
        if data.time >= self.config.warmup_s and self._steps >= self._window:
            mean_err = self._vel_buf.mean(axis=0) - self._cmd_buf.mean(axis=0)
            self._err_sum += float(np.linalg.norm(mean_err[:2]))
            self._yaw_sum += abs(float(mean_err[2]))
            self._inst_sum += float(np.linalg.norm(b["vel_heading"] - cmd[:2]))
            self._hand_sum += self.hand_target_error(data)
            self._err_n += 1

    # ----- observations -----
    def _humanoid(self) -> type[Humanoid] | Humanoid:
        """The bound embodiment, or before ``bind`` the class of the family's default one (names only)."""
        if hasattr(self, "emb"):
            return self.emb
        return EMBODIMENTS.get(type(self).supported_embodiments[0])

    @property
    def environment_state_names(self) -> list[str]:
        emb = self._humanoid()
        leg, arm = self._observed_joints(emb)
        names = [f"base_ang_vel_{a}" for a in "xyz"] + [f"projected_gravity_{a}" for a in "xyz"]
        names += ["command_vx", "command_vy", "command_yaw_rate"]
        names += [f"{n}_pos" for n in leg] + [f"{n}_vel" for n in leg] + [f"prev_action_{n}" for n in leg]
        names += [f"{n}_pos" for n in arm] + [f"{n}_vel_x0.05" for n in arm]
        names += [f"{s}_wrist_force_{a}_x0.1" for s in emb.sides for a in "xyz"]
        return names + self.extra_state_names()

    @property
    def locomotion_state_names(self) -> list[str]:
        """The environment-state names every walking task shares (the block a leg policy reads; the
        task's own extras, such as targets and the payload, come after it)."""
        extra = len(self.extra_state_names())
        names = self.environment_state_names
        return names[: len(names) - extra]

    def extra_state_names(self) -> list[str]:
        if self.config.arm_task == "reach":
            return [f"{s}_hand_target_{a}" for s in self._humanoid().sides for a in "xyz"]
        return []

    def locomotion_observation(self, data: mujoco.MjData) -> np.ndarray:
        """The 61 locomotion values (see the module docstring)."""
        emb = self.emb
        b = self.base_state(data)
        forces = np.concatenate([emb.sensor(data, f"{s}_wrist_force") for s in emb.sides])
        return np.concatenate(
            [
                emb.sensor(data, "imu_gyro"),
                b["gravity"],
                self.command(data),
                data.qpos[self._leg_q] - self._leg_default,
                data.qvel[self._leg_v],
                data.ctrl[self._leg_act] - self._leg_default,
                data.qpos[self._arm_q],
                0.05 * data.qvel[self._arm_v],
                0.1 * forces,
            ]
        )

    def extra_state(self, data: mujoco.MjData) -> np.ndarray:
        t = self.hand_targets(data)
        return np.zeros(0) if t is None else t.reshape(-1)

    def environment_state(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        return np.concatenate([self.locomotion_observation(data), self.extra_state(data)]).astype(np.float32)

    # ----- reward, metrics -----
    def reward_terms(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, float]:
        b = self.base_state(data)
        cmd = self.command(data)
        lin_err = float(np.sum((b["vel_heading"] - cmd[:2]) ** 2))
        yaw_err = (b["yaw_rate"] - cmd[2]) ** 2
        com_vz = float(self.emb.sensor(data, "com_vel")[2])
        arm_acc = data.qacc[self._all_arm_v]
        fallen = self._fallen or self.is_fallen(data)
        c = self.config
        return {
            "lin_vel_tracking": c.reward_lin_vel_tracking * float(np.exp(-lin_err / c.reward_tracking_sigma)),
            "yaw_tracking": c.reward_yaw_tracking * float(np.exp(-yaw_err / c.reward_tracking_sigma)),
            "base_height": c.reward_base_height * float(b["pos"][2] - NOMINAL_HEIGHT_M) ** 2,
            "upright": c.reward_upright * float(np.sum(b["gravity"][:2] ** 2)),
            "arm_disturbance": c.reward_arm_disturbance * float(np.sum(arm_acc**2)),
            "com_stability": c.reward_com_stability * abs(com_vz),
            "action_rate": c.reward_action_rate * float(np.sum((self._cur_ctrl - self._prev_ctrl) ** 2)),
            "torque": c.reward_torque * float(np.sum(data.actuator_force[self._joint_act] ** 2)),
            "termination": c.reward_termination if fallen else 0.0,
        }

    def tracking_metrics(self) -> dict[str, float]:
        n = max(self._err_n, 1)
        return {
            "tracking_error_mps": self._err_sum / n,
            "inst_tracking_error_mps": self._inst_sum / n,
            "yaw_rate_error": self._yaw_sum / n,
            "hand_target_error_m": self._hand_sum / n,
        }

    def completed(self) -> bool:
        """True at the last step of an episode that did not fall."""
        return self._steps >= self.config.episode_steps and not self._fallen

    def evaluate(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, Any]:
        m = self.tracking_metrics()
        fallen = self._fallen
        success = self.completed() and m["tracking_error_mps"] <= self.config.success_tracking_mps
        return {
            "success": bool(success),
            "fallen": bool(fallen),
            **m,
            "base_height_m": float(data.xpos[self.emb.base_body][2]),
        }

    # ----- state save / restore -----
    def get_state(self) -> dict[str, Any]:
        return {
            "cmd0": self._cmd0.tolist(),
            "cmd1": self._cmd1.tolist(),
            "t_change": self._t_change,
            "steps": self._steps,
            "fallen": self._fallen,
            "prev_ctrl": self._prev_ctrl.tolist(),
            "cur_ctrl": self._cur_ctrl.tolist(),
            "vel_buf": self._vel_buf.tolist(),
            "cmd_buf": self._cmd_buf.tolist(),
            "sums": [self._err_sum, self._inst_sum, self._yaw_sum, self._hand_sum, self._err_n],
            "hand_targets": self._hand_targets.tolist(),
            "extra": dict(self._extra_episode_state),
        }

    def set_state(self, state: dict[str, Any]) -> None:
        self._cmd0 = np.array(state["cmd0"])
        self._cmd1 = np.array(state["cmd1"])
        self._t_change = float(state["t_change"])
        self._steps = int(state["steps"])
        self._fallen = bool(state["fallen"])
        self._prev_ctrl = np.array(state["prev_ctrl"])
        self._cur_ctrl = np.array(state["cur_ctrl"])
        self._vel_buf = np.array(state["vel_buf"])
        self._cmd_buf = np.array(state["cmd_buf"])
        self._err_sum, self._inst_sum, self._yaw_sum, self._hand_sum, n = state["sums"]
        self._err_n = int(n)
        self._hand_targets = np.array(state["hand_targets"]).reshape(-1, 2, 3)
        self._extra_episode_state = dict(state["extra"])


@dataclass(frozen=True)
class WalkAndReachConfig(WalkConfig):
    """Walk-target distance, reach-point offsets (m) and success radius."""

    episode_steps: int = 900
    command_change: bool = False
    push_mps: float = 0.03
    target_distance_range_m: tuple[float, float] = (2.0, 5.0)
    lateral_offset_range_m: tuple[float, float] = (-0.3, 0.3)
    #: reach point ahead of the walk target (m) and its height
    stand_off_m: float = 0.3
    reach_height_m: float = 0.8
    approach_speed_mps: float = positive(0.4)
    #: forward command per metre of remaining distance (1/s): the approach slows down exponentially, so
    #: the walk ends from a slow step
    approach_gain: float = positive(0.8)
    #: the walk target counts as reached (the command drops to zero) within this distance
    arrive_radius_m: float = 0.06
    success_radius_m: float = positive(0.05)
    reach_gate_m: float = 0.5
    # --- reward scales of the walk_and_reach terms (added to the walk terms)
    reward_walk_progress: float = 1.0
    reward_reach: float = 1.0
    #: distance scale of the reach kernel exp(-|hand - point| / scale), m
    reward_reach_scale_m: float = positive(0.1)
    reward_arm_phase: float = -0.01


class WalkAndReachTask(WalkTask[WalkAndReachConfig]):
    """Walk to a target 2-5 m ahead, then bring a hand within 5 cm of a point at table height."""

    name = "walk_and_reach"
    version = 3
    description = "Walk to the table ahead and touch the green marker on it with the nearer hand."
    scene_bodies = ("table", "reach_target")

    def bind(self, model: mujoco.MjModel, embodiment: Embodiment) -> None:
        self._table_mocap = int(model.body_mocapid[model.body("table").id])
        self._marker_mocap = int(model.body_mocapid[model.body("reach_target").id])
        self.walk_target = np.zeros(2)
        self.reach_point = np.zeros(3)
        self.arrived = False
        self._prev_dist = self._dist = 0.0
        self._pose_f = np.zeros(3)
        super().bind(model, embodiment)

    def initialize_episode(
        self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator
    ) -> None:
        super().initialize_episode(model, data, rng)
        c = self.config
        dist = rng.uniform(*c.target_distance_range_m)
        lateral = rng.uniform(*c.lateral_offset_range_m)
        self.walk_target = np.array([dist, 0.0])
        self.reach_point = np.array([dist + c.stand_off_m, lateral, c.reach_height_m])
        data.mocap_pos[self._table_mocap] = (self.reach_point[0] - 0.04, 0.0, 0.0)
        data.mocap_pos[self._marker_mocap] = self.reach_point
        self.arrived = False
        self._prev_dist = self._dist = self.walk_distance(data)
        self._pose_f = self._pose(data)

    def command(self, data: mujoco.MjData) -> np.ndarray:
        """Walk towards the target (proportional, capped), facing +x; zero once arrived.

        The lateral and turning parts follow the base pose low-passed over about a step (``_pose_f``), so
        the gait's sideways sway and yaw wobble do not make them flicker from tick to tick; the forward part
        follows the measured pelvis (a low-passed x would lag by speed x 0.5 s and keep the command high
        until the last moment).
        """
        if self.arrived:
            return np.zeros(3)
        x, y, yaw = self._pose_f
        rel = to_heading(self.walk_target - np.array([x, y]), yaw)
        pos, _ = self.emb.base_pose(data)
        rel_x = to_heading(self.walk_target - pos[:2], yaw)[0]
        c = self.config
        return np.array(
            [
                float(np.clip(c.approach_gain * rel_x, 0.0, c.approach_speed_mps)),
                float(np.clip(0.5 * rel[1], *c.vy_range)),
                float(np.clip(-0.5 * yaw, *c.yaw_rate_range)),
            ]
        )

    def _pose(self, data: mujoco.MjData) -> np.ndarray:
        b = self.base_state(data)
        return np.array([b["pos"][0], b["pos"][1], b["yaw"]])

    def walk_distance(self, data: mujoco.MjData) -> float:
        pos, _ = self.emb.base_pose(data)
        return float(np.linalg.norm(self.walk_target - pos[:2]))

    def hand_distance(self, data: mujoco.MjData) -> float:
        return min(
            float(np.linalg.norm(self.emb.effector_pose(data, e)[0] - self.reach_point))
            for e in self.emb.effectors
        )

    def after_step(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        # distance before this step (kept from the last one) and after it, for the walk_progress term
        self._prev_dist, self._dist = self._dist, self.walk_distance(data)
        super().after_step(model, data)
        self._pose_f += (self._pose(data) - self._pose_f) * min(1.0, self.dt / 0.5)
        if self.walk_distance(data) < self.config.arrive_radius_m:
            self.arrived = True

    def extra_state_names(self) -> list[str]:
        names = ["walk_target_x", "walk_target_y"] + [f"reach_point_{a}" for a in "xyz"]
        return names + [f"{e}_hand_to_point_{a}" for e in self._humanoid().effectors for a in "xyz"]

    def extra_state(self, data: mujoco.MjData) -> np.ndarray:
        b = self.base_state(data)
        walk = to_heading(self.walk_target - b["pos"][:2], b["yaw"])
        reach = to_heading(self.reach_point - b["pos"], b["yaw"])
        hand_pos = [self.emb.effector_pose(data, e)[0] for e in self.emb.effectors]
        hands = [to_heading(self.reach_point - pos, b["yaw"]) for pos in hand_pos]
        return np.concatenate([walk, reach, *hands])

    def reward_terms(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, float]:
        terms = super().reward_terms(model, data)
        dist = self.walk_distance(data)
        near = dist < self.config.reach_gate_m
        arm_vel = data.qvel[self._all_arm_v]
        c = self.config
        terms["walk_progress"] = c.reward_walk_progress * (self._prev_dist - self._dist) / self.dt
        scale = c.reward_reach_scale_m
        terms["reach"] = c.reward_reach * float(np.exp(-self.hand_distance(data) / scale)) if near else 0.0
        terms["arm_phase"] = 0.0 if near else c.reward_arm_phase * float(np.sum(arm_vel**2))
        return terms

    def evaluate(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, Any]:
        metrics = super().evaluate(model, data)
        hand = self.hand_distance(data)
        metrics["success"] = bool(hand <= self.config.success_radius_m and not self._fallen)
        metrics["hand_distance_m"] = hand
        metrics["walk_target_distance_m"] = self.walk_distance(data)
        return metrics

    def get_state(self) -> dict[str, Any]:
        state = super().get_state()
        state["walk"] = {
            "walk_target": self.walk_target.tolist(),
            "reach_point": self.reach_point.tolist(),
            "arrived": self.arrived,
            "prev_dist": self._prev_dist,
            "dist": self._dist,
            "pose_f": self._pose_f.tolist(),
        }
        return state

    def set_state(self, state: dict[str, Any]) -> None:
        super().set_state(state)
        w = state["walk"]
        self.walk_target = np.array(w["walk_target"])
        self.reach_point = np.array(w["reach_point"])
        self.arrived = bool(w["arrived"])
        self._prev_dist = float(w["prev_dist"])
        self._dist = float(w["dist"])
        self._pose_f = np.array(w["pose_f"])


#: arm pose (left side; the right mirrors roll and yaw) in which a carry episode starts and the box is held:
#: upper arm hanging, elbow at 90 degrees, wrist rolled so the palm faces up with the fingers forward; the
#: palm centre (hand site) is then 0.32 m ahead of, 0.12 m beside and 0.18 m above the pelvis (arm IK,
#: rounded)
CARRY_ARM_QPOS = (0.031, -0.006, -0.383, 1.597, 1.554, -0.383)
#: payload centre relative to the hands' midpoint in the carry pose (heading frame, m): resting on the palm
#: faces (2 mm below the hand sites), 2.5 cm behind the palm centres so that the curled fingers fit in front
PAYLOAD_HOLD_OFFSET = (-0.025, 0.0, -0.002)


@dataclass(frozen=True)
class CarryConfig(WalkConfig):
    """Payload mass (kg; 0 removes the box) and the drop threshold (m)."""

    payload_mass_kg: float = within(0, 10, default=2.0)
    #: the payload counts as dropped once its centre is this far from where the hands hold it
    drop_distance_m: float = positive(0.12)


class CarryTask(WalkTask[CarryConfig]):
    """Walk following the velocity command while carrying a box (0-10 kg) on the upturned palms.

    The episode starts with the arms in ``CARRY_ARM_QPOS`` (palms up, fingers forward) and the box resting
    on both palms. Nothing attaches the box: it is held by contact and friction only (the box's weight on
    the palms, the curled fingers in front of it and the thumbs at its sides), so a box that is not
    carried steadily slides or tips off and falls.
    """

    name = "carry"
    version = 1
    description = "Walk following the commanded velocity while carrying the box on both upturned palms."
    scene_bodies = ("payload",)

    def build(self, spec: mujoco.MjSpec) -> None:
        if self.config.payload_mass_kg <= 0:
            self.scene_bodies = ()
        super().build(spec)
        if self.config.payload_mass_kg > 0:
            spec.geom("payload").mass = self.config.payload_mass_kg

    def bind(self, model: mujoco.MjModel, embodiment: Embodiment) -> None:
        super().bind(model, embodiment)
        self.has_payload = self.config.payload_mass_kg > 0
        if self.has_payload:
            self.payload_body = model.body("payload").id
            self._payload_qadr, self._payload_dofadr = joint_address(model, "payload_joint")
            self.payload_half_size = model.geom("payload").size.copy()
        self._dropped = False

    def carry_arm_qpos(self, side: str) -> np.ndarray:
        """The carry pose of ``side``'s arm joints (``emb.arm_joints`` order)."""
        emb = self.emb
        return np.array(CARRY_ARM_QPOS) if side == "left" else emb.mirror(emb.arm_joints, CARRY_ARM_QPOS)

    def hold_offset(self) -> np.ndarray:
        """Payload centre relative to the hands' midpoint when held (heading frame, m)."""
        if not self.has_payload:
            return np.zeros(3)
        return np.array(PAYLOAD_HOLD_OFFSET) + np.array([0.0, 0.0, self.payload_half_size[2]])

    def hold_position(self, data: mujoco.MjData) -> np.ndarray:
        """Where the payload centre sits when held, in the world."""
        yaw = yaw_of(self.emb.base_pose(data)[1])
        return self.hands_midpoint(data) + rot_z(yaw) @ self.hold_offset()

    def initialize_episode(
        self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator
    ) -> None:
        super().initialize_episode(model, data, rng)
        emb = self.emb
        for s in emb.sides:
            for j, v in zip(emb.arm_joints, self.carry_arm_qpos(s), strict=True):
                data.qpos[emb.joint_qadr(emb.joint_name(s, j))] = v
        self._dropped = False
        if self.has_payload:
            mujoco.mj_kinematics(model, data)
            # 1 mm above the palms, so the box settles onto them in the first substeps
            pos = self.hold_position(data) + np.array([0.0, 0.0, 0.001])
            place_free_body(data, self._payload_qadr, self._payload_dofadr, pos, (1.0, 0.0, 0.0, 0.0))

    def hands_midpoint(self, data: mujoco.MjData) -> np.ndarray:
        return 0.5 * sum(self.emb.effector_pose(data, e)[0] for e in self.emb.effectors)

    def payload_offset(self, data: mujoco.MjData) -> np.ndarray:
        """Payload centre minus its held position (world frame); zeros without a payload."""
        if not self.has_payload:
            return np.zeros(3)
        return data.xpos[self.payload_body] - self.hold_position(data)

    def after_step(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        super().after_step(model, data)
        if self.has_payload and np.linalg.norm(self.payload_offset(data)) > self.config.drop_distance_m:
            self._dropped = True

    def extra_state_names(self) -> list[str]:
        return [f"payload_rel_{a}" for a in "xyz"]

    def extra_state(self, data: mujoco.MjData) -> np.ndarray:
        if not self.has_payload:
            return np.zeros(3)
        b = self.base_state(data)
        return to_heading(data.xpos[self.payload_body] - b["pos"], b["yaw"])

    def evaluate(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, Any]:
        metrics = super().evaluate(model, data)
        metrics["payload_dropped"] = bool(self._dropped)
        metrics["success"] = bool(metrics["success"] and not self._dropped)
        return metrics

    def failure_tags(self, model: mujoco.MjModel, data: mujoco.MjData) -> list[str]:
        return ["grasp_slip"] if self._dropped else []

    def get_state(self) -> dict[str, Any]:
        return {**super().get_state(), "dropped": self._dropped}

    def set_state(self, state: dict[str, Any]) -> None:
        super().set_state(state)
        self._dropped = bool(state["dropped"])
