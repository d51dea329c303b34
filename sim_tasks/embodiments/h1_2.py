"""H1-2-like humanoid embodiment: a free-floating 37-joint biped with two 6-DOF arms and 6-finger hands.

The robot (``assets/h1_2.xml``) is built from MuJoCo primitives: about 1.79 m tall, 52 kg, pelvis
starting at z = 1.05 m. Joint-level PD runs inside MuJoCo (position actuators with the published H1-2
stiffness, damping and effort limits). It is attached to the scene without a prefix, so joint, camera and
sensor names are the MJCF names: cameras ``head``, ``left_wrist``, ``right_wrist``; sensors ``imu_gyro``,
``imu_acc``, ``imu_quat`` (pelvis IMU), ``{left,right}_wrist_force`` / ``_torque`` (wrist F/T),
``com_pos`` / ``com_vel`` (whole-body centre of mass).

Action / state layout (27 values):

| index | name                                   | unit                         |
|-------|----------------------------------------|------------------------------|
| 0-5   | left_{hip_yaw, hip_roll, hip_pitch, knee, ankle_pitch, ankle_roll} | rad, PD target |
| 6-11  | right_{same}                           | rad, PD target               |
| 12    | torso (yaw)                            | rad, PD target               |
| 13-18 | left_{shoulder_pitch, shoulder_roll, shoulder_yaw, elbow, wrist_roll, wrist_pitch} | rad |
| 19    | left_hand: 0 open .. 1 closed (all six finger joints together) | fraction     |
| 20-25 | right arm, as left                      | rad                          |
| 26    | right_hand                              | fraction                     |

Joint targets (action) may lie outside the joint range, by up to about 1 rad for the legs: the actuators
are position servos, and a controller expresses a feed-forward torque ``tau`` as the target
``q_des + tau / kp`` (the actuator's force range still caps the torque at the effort limit). The state
(``agent_pos``) is the measured joint positions in the same layout, the hands as their mean finger
closure. ``gripper_action_index`` is the hand-close command (19 / 26).

Vocabulary (``sim_tasks.embodiments.base``): a ``Humanoid`` of family ``humanoid``; effectors ``left`` /
``right`` (tool points: the palm-centre sites ``left_hand`` / ``right_hand``), each hand a ``Gripper``
whose first finger is the thumb (open command 0, closed 1); ``leg_action_slices()`` 0-5 / 6-11,
``arm_action_slices()`` 13-18 / 20-25. Cameras: ``head``, ``left_wrist``, ``right_wrist`` and ``follow``, a
third-person camera that tracks the pelvis's subtree centre of mass from behind and to the right
(``mode="trackcom"``: it follows the walker at a fixed world offset) for videos and reports; recordings use
``head`` unless asked (``default_cameras``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from sim_tasks.assets import asset_path
from sim_tasks.checks import ConfigChecks
from sim_tasks.embodiments.base import Gripper, Humanoid, SiteIK
from sim_tasks.geometry import rot_x, rot_y, yaw_of

SIDES = ("left", "right")
LEG_JOINTS = ("hip_yaw", "hip_roll", "hip_pitch", "knee", "ankle_pitch", "ankle_roll")
ARM_JOINTS = ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow", "wrist_roll", "wrist_pitch")
HAND_JOINTS = ("thumb_yaw", "thumb_pitch", "index", "middle", "ring", "pinky")
EFFECTORS = SIDES
#: finger geoms of a hand (``{side}_<finger>``), the opposing thumb first
HAND_FINGERS = ("thumb", "index", "middle", "ring", "pinky")
#: the five leg joints per side in the locomotion observation (H1 order; ankle roll is left out)
OBS_LEG_JOINTS = ("hip_yaw", "hip_roll", "hip_pitch", "knee", "ankle_pitch")
#: the four arm joints per side in the locomotion observation
OBS_ARM_JOINTS = ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow")

#: leg geometry of the MJCF (m): hip point below/beside the pelvis origin, thigh, shank, sole offset
HIP_OFFSET = {"left": np.array([0.0, 0.1, -0.14]), "right": np.array([0.0, -0.1, -0.14])}
THIGH_M = 0.43
SHANK_M = 0.43
#: sole centre in the ankle-roll (foot) frame
SOLE_OFFSET = np.array([0.03, 0.0, -0.07])
#: foot sole half-extents (x, y), about the sole centre
FOOT_HALF = np.array([0.11, 0.05])


def leg_ik(
    side: str, pelvis_pos: np.ndarray, pelvis_mat: np.ndarray, sole_pos: np.ndarray, sole_mat: np.ndarray
) -> np.ndarray:
    """Closed-form leg IK: the six leg joint angles that put the sole centre at (sole_pos, sole_mat).

    The hip's yaw, roll and pitch axes meet at the hip point and the ankle's pitch and roll axes at the
    ankle point, so the knee follows from the hip-ankle distance, the ankle angles from the hip seen in
    the foot frame, and the hip angles from the remaining rotation (Z-X-Y Euler angles). Out-of-reach
    targets are clamped to a knee bend of 0.05 rad.
    """
    hip = pelvis_pos + pelvis_mat @ HIP_OFFSET[side]
    ankle = sole_pos - sole_mat @ SOLE_OFFSET
    r = sole_mat.T @ (hip - ankle)
    a, b = THIGH_M, SHANK_M
    dist = float(np.linalg.norm(r))
    cos_knee = (dist * dist - a * a - b * b) / (2 * a * b)
    knee = float(np.arccos(np.clip(cos_knee, -1.0, np.cos(0.05))))
    beta = np.arctan2(-a * np.sin(knee), a * np.cos(knee) + b)
    w_z = np.hypot(r[1], r[2])
    ankle_pitch = float(beta - np.arctan2(r[0], w_z))
    ankle_roll = float(np.arctan2(r[1], r[2]))
    hip_rot = pelvis_mat.T @ sole_mat @ rot_x(-ankle_roll) @ rot_y(-knee - ankle_pitch)
    hip_yaw = np.arctan2(-hip_rot[0, 1], hip_rot[1, 1])
    hip_roll = np.arctan2(hip_rot[2, 1], np.hypot(hip_rot[0, 1], hip_rot[1, 1]))
    hip_pitch = np.arctan2(-hip_rot[2, 0], hip_rot[2, 2])
    return np.array([hip_yaw, hip_roll, hip_pitch, knee, ankle_pitch, ankle_roll])


@dataclass(frozen=True)
class H12Config(ConfigChecks):
    """Start pose of the humanoid (rad); the pelvis height follows from the legs (feet on the floor)."""

    base_height_m: float = 1.05
    #: left leg start pose (hip_yaw, hip_roll, hip_pitch, knee, ankle_pitch, ankle_roll); right mirrors it
    home_leg_qpos: tuple[float, ...] = (0.0, 0.0, -0.2163, 0.4326, -0.2163, 0.0)
    #: left arm start pose; the right arm mirrors roll and yaw
    home_arm_qpos: tuple[float, ...] = (0.1, 0.12, 0.0, 0.5, 0.0, 0.0)

    def __post_init__(self) -> None:
        if len(self.home_leg_qpos) != len(LEG_JOINTS):
            raise ValueError(f"home_leg_qpos needs {len(LEG_JOINTS)} values")
        if len(self.home_arm_qpos) != len(ARM_JOINTS):
            raise ValueError(f"home_arm_qpos needs {len(ARM_JOINTS)} values")
        self.check_within("base_height_m", 0.8, 1.2)


#: joints whose sign flips between the left and the right side (roll and yaw axes)
_MIRRORED = {"hip_yaw", "hip_roll", "ankle_roll", "shoulder_roll", "shoulder_yaw", "wrist_roll"}


def mirror(joints: tuple[str, ...], values: tuple[float, ...] | np.ndarray) -> np.ndarray:
    """The right-side values of a left-side pose."""
    return np.array([-v if j in _MIRRORED else v for j, v in zip(joints, values, strict=True)])


class H12Embodiment(Humanoid):
    """Unitree H1-2-like humanoid (see the module docstring for the action table)."""

    name = "h1_2"
    floating_base = True
    family = "humanoid"
    effectors = EFFECTORS
    cameras = ("head", "left_wrist", "right_wrist", "follow")
    default_cameras = ("head",)
    video_camera = "follow"
    leg_joints = LEG_JOINTS
    arm_joints = ARM_JOINTS
    locomotion_leg_joints = OBS_LEG_JOINTS
    locomotion_arm_joints = OBS_ARM_JOINTS

    def __init__(self, config: H12Config | None = None) -> None:
        self.config = config or H12Config()

    # ----- static description -----
    @property
    def action_names(self) -> list[str]:
        names = [f"{s}_{j}" for s in SIDES for j in LEG_JOINTS] + ["torso"]
        for s in SIDES:
            names += [f"{s}_{j}" for j in ARM_JOINTS] + [f"{s}_hand"]
        return names

    def _side(self, effector: str) -> str:
        if effector not in EFFECTORS:
            raise ValueError(f"unknown effector {effector!r} for h1_2 (known: {', '.join(EFFECTORS)})")
        return effector

    def limb_action_slice(self, effector: str) -> slice:
        i = 13 + 7 * SIDES.index(self._side(effector))
        return slice(i, i + 6)

    def gripper_action_index(self, effector: str) -> int | None:
        return 19 + 7 * SIDES.index(self._side(effector))

    @staticmethod
    def leg_action_slice(side: str) -> slice:
        i = 6 * SIDES.index(side)
        return slice(i, i + 6)

    def leg_action_slices(self) -> dict[str, slice]:
        return {s: self.leg_action_slice(s) for s in SIDES}

    # ----- building -----
    def build(self, spec: mujoco.MjSpec) -> None:
        robot = mujoco.MjSpec.from_file(str(asset_path("h1_2.xml")))
        frame = spec.worldbody.add_frame()
        spec.attach(robot, frame=frame, prefix="")

    def bind(self, model: mujoco.MjModel) -> None:
        joint_names = [n for n in self.action_names if not n.endswith("_hand")]
        jids = [model.joint(n).id for n in joint_names]
        self._joint_qadr = np.array([model.jnt_qposadr[j] for j in jids])
        self._joint_dofadr = np.array([model.jnt_dofadr[j] for j in jids])
        self._joint_act = np.array([model.actuator(n).id for n in joint_names])
        #: action indices of the joint targets (everything but the two hand commands)
        self._joint_idx = np.array([i for i, n in enumerate(self.action_names) if not n.endswith("_hand")])
        self._hand_idx = {s: self.action_names.index(f"{s}_hand") for s in SIDES}
        self._finger_qadr, self._finger_act, self._finger_closed = {}, {}, {}
        for s in SIDES:
            fids = [model.joint(f"{s}_{j}").id for j in HAND_JOINTS]
            self._finger_qadr[s] = np.array([model.jnt_qposadr[j] for j in fids])
            self._finger_act[s] = np.array([model.actuator(f"{s}_{j}").id for j in HAND_JOINTS])
            self._finger_closed[s] = model.jnt_range[fids, 1].copy()
        self.kp = model.actuator_gainprm[self._joint_act, 0].copy()
        self.kd = -model.actuator_biasprm[self._joint_act, 2].copy()
        self.effort = model.actuator_forcerange[self._joint_act, 1].copy()
        self.joint_range = model.jnt_range[jids].copy()
        low = np.zeros(len(self.action_names))
        high = np.ones(len(self.action_names))
        low[self._joint_idx] = model.actuator_ctrlrange[self._joint_act, 0]
        high[self._joint_idx] = model.actuator_ctrlrange[self._joint_act, 1]
        self.set_action_bounds(low, high)
        self.pelvis_body = model.body("pelvis").id
        self.base_qadr = int(model.jnt_qposadr[model.joint("floating_base").id])
        self._base_dofadr = int(model.jnt_dofadr[model.joint("floating_base").id])
        self.robot_mass = float(model.body_subtreemass[self.pelvis_body])
        self._hand_site = {e: model.site(f"{e}_hand").id for e in EFFECTORS}
        self.sole_site = {s: model.site(f"{s}_sole").id for s in SIDES}
        self.foot_body = {s: model.body(f"{s}_ankle_roll_link").id for s in SIDES}
        self.foot_geom = {s: model.geom(f"{s}_foot").id for s in SIDES}
        hand_geoms = ("palm", "thumb", "index", "middle", "ring", "pinky")
        self._hand_geoms = {
            e: np.array([model.geom(f"{self._side(e)}_{g}").id for g in hand_geoms]) for e in EFFECTORS
        }
        self._arm_qadr = {
            e: np.array([model.jnt_qposadr[model.joint(f"{self._side(e)}_{j}").id] for j in ARM_JOINTS])
            for e in EFFECTORS
        }
        self._arm_dofadr = {
            e: np.array([model.jnt_dofadr[model.joint(f"{self._side(e)}_{j}").id] for j in ARM_JOINTS])
            for e in EFFECTORS
        }
        self._arm_range = {
            e: model.jnt_range[[model.joint(f"{self._side(e)}_{j}").id for j in ARM_JOINTS]].copy()
            for e in EFFECTORS
        }
        self._sensor = {
            n: (int(model.sensor(n).adr[0]), int(model.sensor(n).dim[0]))
            for n in (
                "imu_gyro",
                "imu_acc",
                "imu_quat",
                "left_wrist_force",
                "right_wrist_force",
                "left_wrist_torque",
                "right_wrist_torque",
                "com_pos",
                "com_vel",
            )
        }
        scratch = mujoco.MjData(model)
        self._ik = {
            e: SiteIK(model, self._hand_site[e], self._arm_qadr[e], self._arm_dofadr[e], self._arm_range[e],
                      scratch=scratch)
            for e in EFFECTORS
        }  # fmt: skip
        self._home = self._home_action()
        self._grippers = {e: self._bind_hand(model, e) for e in EFFECTORS}
        self._shoulder = {s: model.joint(f"{s}_shoulder_pitch").id for s in SIDES}

    def _bind_hand(self, model: mujoco.MjModel, side: str) -> Gripper:
        geom = {g: np.array([model.geom(f"{side}_{g}").id]) for g in ("palm", *HAND_FINGERS)}
        return Gripper(
            effector=side,
            body=int(model.site_bodyid[self._hand_site[side]]),
            tool_site=self._hand_site[side],
            finger_geoms=tuple(geom[g] for g in HAND_FINGERS),
            palm_geoms=geom["palm"],
            action_index=self._hand_idx[side],
            open_command=0.0,
            closed_command=1.0,
            finger_qadr=self._finger_qadr[side].copy(),
            open_qpos=np.zeros(len(HAND_JOINTS)),
            closed_qpos=self._finger_closed[side].copy(),
        )

    # ----- the Humanoid interface, read by the locomotion tasks and the walking controller -----
    @property
    def base_body(self) -> int:
        return self.pelvis_body

    @property
    def base_dofadr(self) -> int:
        return self._base_dofadr

    @property
    def home_action(self) -> np.ndarray:
        return self._home

    def joint_actuator(self, name: str) -> int:
        """Actuator id of an actuated joint."""
        return int(self._joint_act[self._joint_names().index(name)])

    def mirror(self, joints: tuple[str, ...], values: tuple[float, ...] | np.ndarray) -> np.ndarray:
        return mirror(joints, values)

    def gripper(self, effector: str) -> Gripper:
        self._side(effector)
        return self._grippers[effector]

    def arm_base(self, data: mujoco.MjData, effector: str) -> tuple[np.ndarray, float]:
        """The shoulder pitch axis's anchor and the pelvis heading."""
        self._side(effector)
        return data.xanchor[self._shoulder[effector]].copy(), yaw_of(self.base_pose(data)[1])

    def joint_qadr(self, name: str) -> int:
        """qpos address of an actuated joint (e.g. ``"left_knee"``)."""
        return int(self._joint_qadr[list(self._joint_names()).index(name)])

    def joint_dofadr(self, name: str) -> int:
        """qvel address of an actuated joint."""
        return int(self._joint_dofadr[list(self._joint_names()).index(name)])

    def _joint_names(self) -> list[str]:
        return [n for n in self.action_names if not n.endswith("_hand")]

    @property
    def joint_action_index(self) -> np.ndarray:
        """Action indices of the joint targets (all but the two hand commands), in actuator order."""
        return self._joint_idx

    @property
    def joint_dof_index(self) -> np.ndarray:
        """qvel addresses of the joints behind ``joint_action_index``."""
        return self._joint_dofadr

    @property
    def joint_qpos_index(self) -> np.ndarray:
        """qpos addresses of the joints behind ``joint_action_index``."""
        return self._joint_qadr

    def sensor(self, data: mujoco.MjData, name: str) -> np.ndarray:
        """A named sensor's reading (copy)."""
        adr, dim = self._sensor[name]
        return data.sensordata[adr : adr + dim].copy()

    def base_pose(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """Pelvis position (3,) and rotation matrix (3, 3) in the world."""
        b = self.pelvis_body
        return data.xpos[b].copy(), data.xmat[b].reshape(3, 3).copy()

    def sole_pose(self, data: mujoco.MjData, side: str) -> tuple[np.ndarray, np.ndarray]:
        """World position and rotation of a foot's sole centre."""
        sid = self.sole_site[side]
        return data.site_xpos[sid].copy(), data.site_xmat[sid].reshape(3, 3).copy()

    def home_qpos(self) -> dict[str, np.ndarray]:
        """Start joint positions per group: ``{side}_leg`` (6), ``{side}_arm`` (6)."""
        c = self.config
        return {
            "left_leg": np.array(c.home_leg_qpos),
            "right_leg": mirror(LEG_JOINTS, c.home_leg_qpos),
            "left_arm": np.array(c.home_arm_qpos),
            "right_arm": mirror(ARM_JOINTS, c.home_arm_qpos),
        }

    def _home_action(self) -> np.ndarray:
        h = self.home_qpos()
        return np.concatenate(
            [h["left_leg"], h["right_leg"], [0.0], h["left_arm"], [0.0], h["right_arm"], [0.0]]
        ).astype(np.float32)

    # ----- runtime -----
    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        q = self.base_qadr
        data.qpos[q : q + 7] = (0.0, 0.0, self.config.base_height_m, 1.0, 0.0, 0.0, 0.0)
        data.qpos[self._joint_qadr] = self.home_action[self._joint_idx]
        for s in SIDES:
            data.qpos[self._finger_qadr[s]] = 0.0
        data.qvel[:] = 0.0
        self.apply_action(model, data, self.home_action)

    def apply_action(self, model: mujoco.MjModel, data: mujoco.MjData, action: np.ndarray) -> None:
        data.ctrl[self._joint_act] = action[self._joint_idx]
        for s in SIDES:
            data.ctrl[self._finger_act[s]] = action[self._hand_idx[s]] * self._finger_closed[s]

    def observe(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        state = np.empty(len(self.action_names))
        state[self._joint_idx] = data.qpos[self._joint_qadr]
        for s in SIDES:
            state[self._hand_idx[s]] = float(
                np.mean(data.qpos[self._finger_qadr[s]] / self._finger_closed[s])
            )
        return state.astype(np.float32)

    def effector_geoms(self, effector: str) -> np.ndarray:
        self._side(effector)
        return self._hand_geoms[effector].copy()

    def ik_solver(self, effector: str) -> SiteIK:
        self._side(effector)
        return self._ik[effector]

    def ik_options(self, effector: str) -> dict[str, Any]:
        """Damped least squares on the hand site over the six arm joints; the body stays as ``data`` has it.

        A position-only solve (``mat=None``) reaches a point. Pass ``q_rest`` (6 arm joints) to pull the
        redundant directions (elbow swivel, wrist) towards that posture in the task's null space, at
        ``rest_gain`` per iteration: without it a position-only solve can drift into awkward arms
        (straight, hyperextended elbow) from which later targets are out of reach.
        """
        return {"max_iters": 40, "damping": 3e-2, "rot_weight": 0.5, "rest_gain": 0.3, "max_step_rad": 0.4}
