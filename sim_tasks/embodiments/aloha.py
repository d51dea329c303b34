"""ALOHA-style embodiment: two ViperX-300-like 6-DOF arms with parallel grippers facing each other.

Action / state layout (14 values, ALOHA order, left before right, arm before gripper):

| index | name                    | unit            | range                         |
|-------|-------------------------|-----------------|-------------------------------|
| 0-5   | left_{waist..wrist_rotate} | rad (absolute joint target) | joint limits       |
| 6     | left_gripper            | 0 closed .. 1 open | [0, 1]                     |
| 7-12  | right_{waist..wrist_rotate} | rad          | joint limits                  |
| 13    | right_gripper           | 0 closed .. 1 open | [0, 1]                     |

The gripper value maps linearly to each finger's slide (0 .. ``finger_travel_m``). The arms are
built from primitives (``assets/vx300_arm.xml``) and attached with the prefixes ``left_`` / ``right_``;
the wrist cameras are therefore ``left_wrist`` and ``right_wrist``.

Vocabulary (``sim_tasks.embodiments.base``): effectors ``left`` / ``right``, each a ``ParallelGripper``
(fingers ``{side}_finger_a`` / ``_b``, palm ``{side}_palm``, mounted on ``{side}_gripper``; the opening is
the finger slide); family ``aloha``. The finger geometry (``finger_length_m``, ``finger_thickness_m``,
``finger_height_m``) and the base spacing are config fields: a variant registers as another embodiment of
the family and every ``aloha`` task runs with it. The tool point keeps its distance from the fingertips.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from sim_tasks.assets import asset_path
from sim_tasks.checks import ConfigChecks
from sim_tasks.embodiments.base import Embodiment, ParallelGripper, PinchZone, SiteIK

ARM_JOINTS = ("waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate")
#: relative cost of moving each arm joint in the IK (the forearm roll only when nothing else will do)
IK_JOINT_COST = (1.0, 1.0, 1.0, 10.0, 1.0, 1.0)
SIDES = ("left", "right")


@dataclass(frozen=True)
class AlohaConfig(ConfigChecks):
    """Geometry and start pose of the ALOHA-style workcell."""

    base_separation_m: float = 0.94
    finger_travel_m: float = 0.04
    #: finger box (m): length along the approach, thickness across the closing axis, height
    finger_length_m: float = 0.05
    finger_thickness_m: float = 0.01
    finger_height_m: float = 0.016
    #: start pose of each arm (ACT's sim start pose), rad
    home_arm_qpos: tuple[float, ...] = (0.0, -0.96, 1.16, 0.0, -0.3, 0.0)
    home_gripper: float = 1.0

    def __post_init__(self) -> None:
        if self.base_separation_m <= 0.2:
            raise ValueError(f"base_separation_m must exceed 0.2 m, got {self.base_separation_m}")
        if len(self.home_arm_qpos) != len(ARM_JOINTS):
            raise ValueError(f"home_arm_qpos needs {len(ARM_JOINTS)} values")
        self.check_within("home_gripper", 0, 1)
        self.check_within("finger_travel_m", 0.01, 0.06)
        self.check_within("finger_length_m", 0.02, 0.1)
        self.check_within("finger_thickness_m", 0.004, 0.03)
        self.check_within("finger_height_m", 0.006, 0.04)


class AlohaEmbodiment(Embodiment):
    """Two table-mounted ViperX-300-like arms (see the module docstring for the action table)."""

    name = "aloha"
    floating_base = False
    family = "aloha"
    effectors = SIDES
    cameras = tuple(f"{s}_wrist" for s in SIDES)
    default_cameras = ("top", "left_wrist", "right_wrist")
    video_camera = "top"

    def __init__(self, config: AlohaConfig | None = None) -> None:
        self.config = config or AlohaConfig()
        self._bound = False

    # ----- static description -----
    @property
    def action_names(self) -> list[str]:
        return [f"{s}_{j}" for s in SIDES for j in (*ARM_JOINTS, "gripper")]

    def limb_action_slice(self, effector: str) -> slice:
        i = self._side_index(effector) * 7
        return slice(i, i + 6)

    def gripper_action_index(self, effector: str) -> int | None:
        return self._side_index(effector) * 7 + 6

    def _side_index(self, effector: str) -> int:
        if effector not in SIDES:
            raise ValueError(f"unknown effector {effector!r} for aloha (known: {', '.join(SIDES)})")
        return SIDES.index(effector)

    # ----- building -----
    def build(self, spec: mujoco.MjSpec) -> None:
        half = self.config.base_separation_m / 2
        # Left arm at -x facing +x; right arm at +x turned 180 degrees about z to face -x.
        placements = {
            "left": ([-half, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]),
            "right": ([half, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]),
        }
        for side in SIDES:
            pos, quat = placements[side]
            arm = mujoco.MjSpec.from_file(str(asset_path("vx300_arm.xml")))
            self._build_fingers(arm)
            frame = spec.worldbody.add_frame(pos=pos, quat=quat)
            spec.attach(arm, frame=frame, prefix=f"{side}_")

    def _build_fingers(self, arm: mujoco.MjSpec) -> None:
        """Size the finger boxes and their travel from the config (the asset's values by default)."""
        c = self.config
        length, thick, height = c.finger_length_m, c.finger_thickness_m, c.finger_height_m
        # the tool point keeps its distance from the fingertips
        arm.site("tcp").pos[0] += length - 2 * arm.geom("finger_a").size[0]
        for finger, sign in (("finger_a", 1.0), ("finger_b", -1.0)):
            geom = arm.geom(finger)
            geom.size = [length / 2, thick / 2, height / 2]
            # the inner face sits on the slide's zero: the slide is the opening
            geom.pos = [length / 2, sign * thick / 2, 0.0]
            arm.joint(finger).range = [0.0, c.finger_travel_m]
            arm.actuator(finger).ctrlrange = [0.0, c.finger_travel_m]

    def bind(self, model: mujoco.MjModel) -> None:
        self._qadr = {}
        self._dofadr = {}
        self._range = {}
        self._act = {}
        self._finger_qadr = {}
        self._finger_act = {}
        self._tcp = {}
        self._geoms = {}
        for side in SIDES:
            jids = [model.joint(f"{side}_{j}").id for j in ARM_JOINTS]
            self._qadr[side] = np.array([model.jnt_qposadr[j] for j in jids])
            self._dofadr[side] = np.array([model.jnt_dofadr[j] for j in jids])
            self._range[side] = model.jnt_range[jids].copy()
            self._act[side] = np.array([model.actuator(f"{side}_{j}").id for j in ARM_JOINTS])
            fingers = [f"{side}_finger_a", f"{side}_finger_b"]
            self._finger_qadr[side] = np.array([model.jnt_qposadr[model.joint(f).id] for f in fingers])
            self._finger_act[side] = np.array([model.actuator(f).id for f in fingers])
            self._tcp[side] = model.site(f"{side}_tcp").id
            self._geoms[side] = np.array(
                [model.geom(f"{side}_{g}").id for g in ("finger_a", "finger_b", "palm")]
            )
        low, high = [], []
        for side in SIDES:
            low += [*self._range[side][:, 0], 0.0]
            high += [*self._range[side][:, 1], 1.0]
        self.set_action_bounds(np.array(low), np.array(high))
        self._home = np.array(self.config.home_arm_qpos, dtype=np.float64)
        self._waist = {side: model.joint(f"{side}_waist").id for side in SIDES}
        self._grippers = {side: self._bind_gripper(model, side) for side in SIDES}
        scratch = mujoco.MjData(model)
        self._ik = {
            side: SiteIK(
                model,
                self._tcp[side],
                self._qadr[side],
                self._dofadr[side],
                self._range[side],
                joint_cost=np.asarray(IK_JOINT_COST),
                scratch=scratch,
            )
            for side in SIDES
        }
        self._bound = True

    def _bind_gripper(self, model: mujoco.MjModel, side: str) -> ParallelGripper:
        fingers = [model.geom(f"{side}_finger_{f}") for f in "ab"]
        # pinch zone: the finger box's extent along the fingers and its height, in the gripper frame
        body, geom = model.body(f"{side}_finger_a"), fingers[0]
        x0 = float(body.pos[0] + geom.pos[0])
        travel = self.config.finger_travel_m
        return ParallelGripper(
            effector=side,
            body=model.body(f"{side}_gripper").id,
            tool_site=self._tcp[side],
            finger_geoms=tuple(np.array([g.id]) for g in fingers),
            palm_geoms=np.array([model.geom(f"{side}_palm").id]),
            action_index=self.gripper_action_index(side),
            open_command=1.0,
            closed_command=0.0,
            finger_qadr=self._finger_qadr[side].copy(),
            open_qpos=np.full(2, travel),
            closed_qpos=np.zeros(2),
            max_opening_m=travel,
            finger_thickness_m=float(2 * geom.size[1]),
            pinch_zone=PinchZone(x0 - float(geom.size[0]), x0 + float(geom.size[0]), float(geom.size[2])),
        )

    # ----- runtime -----
    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        home = np.array(self.config.home_arm_qpos)
        finger = self.config.home_gripper * self.config.finger_travel_m
        for side in SIDES:
            data.qpos[self._qadr[side]] = home
            data.qpos[self._finger_qadr[side]] = finger
        self.apply_action(model, data, self.action_from_state(self.observe(model, data)))

    def apply_action(self, model: mujoco.MjModel, data: mujoco.MjData, action: np.ndarray) -> None:
        travel = self.config.finger_travel_m
        for i, side in enumerate(SIDES):
            data.ctrl[self._act[side]] = action[7 * i : 7 * i + 6]
            data.ctrl[self._finger_act[side]] = action[7 * i + 6] * travel

    def observe(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        parts = []
        for side in SIDES:
            parts.append(data.qpos[self._qadr[side]])
            parts.append([data.qpos[self._finger_qadr[side]].mean() / self.config.finger_travel_m])
        return np.concatenate(parts).astype(np.float32)

    def effector_geoms(self, effector: str) -> np.ndarray:
        self._side_index(effector)
        return self._geoms[effector]

    def gripper(self, effector: str) -> ParallelGripper:
        self._side_index(effector)
        return self._grippers[effector]

    def arm_base(self, data: mujoco.MjData, effector: str) -> tuple[np.ndarray, float]:
        """The waist axis's anchor and the arm's heading at zero waist (left faces +x, right -x)."""
        self._side_index(effector)
        return data.xanchor[self._waist[effector]].copy(), (0.0 if effector == "left" else np.pi)

    def ik_solver(self, effector: str) -> SiteIK:
        self._side_index(effector)
        return self._ik[effector]

    def ik_options(self, effector: str) -> dict[str, Any]:
        """Damped least squares on the tool site, with a null-space pull towards the home posture.

        The pull matters at the wrist singularity (wrist angle 0: forearm roll and wrist rotate share an
        axis), which a top-down grasp passes through: without it the roll/rotate pair drifts freely
        there and the arm lands on the roll = +pi or -pi branch depending on where the target is, so
        neighbouring demos would hold numerically opposite joint values for the same pose. The forearm
        roll costs ``IK_JOINT_COST`` (10x): it moves only when nothing else will do.
        """
        return {
            "max_iters": 60,
            "damping": 1e-2,
            "rot_weight": 0.5,
            "q_rest": self._home,
            "rest_gain": 0.2,
            "max_step_rad": 0.5,
        }
