"""The embodiment vocabulary: grippers, effector names, limb slices, cameras, families, the shared IK."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from sim_tasks.embodiments.aloha import AlohaConfig, AlohaEmbodiment
from sim_tasks.embodiments.base import Gripper, Humanoid, ParallelGripper
from sim_tasks.embodiments.h1_2 import H12Embodiment
from sim_tasks.embodiments.ik import SiteIK
from sim_tasks.env import BimanualEnv
from sim_tasks.experts.base import WaypointExpert
from sim_tasks.registry import EMBODIMENTS, TASKS, expert_for, family_members


def test_both_robots_name_their_effectors_left_and_right():
    for cls in (AlohaEmbodiment, H12Embodiment):
        emb = cls()
        assert emb.effectors == ("left", "right")
        slices = emb.arm_action_slices()
        assert list(slices) == ["left", "right"]
        for e, sl in slices.items():
            assert sl.stop - sl.start == 6 and emb.gripper_action_index(e) not in range(sl.start, sl.stop)
    assert AlohaEmbodiment().leg_action_slices() == {}
    assert AlohaEmbodiment().arm_action_slices() == {"left": slice(0, 6), "right": slice(7, 13)}


def test_families_and_cameras():
    assert family_members("aloha") == ("aloha",)
    assert family_members("humanoid", default="h1_2") == ("h1_2",)
    assert family_members("no_such_family") == ()
    assert isinstance(H12Embodiment(), Humanoid) and not isinstance(AlohaEmbodiment(), Humanoid)
    for task in TASKS.names():
        env = BimanualEnv(task)
        emb = env.embodiment
        assert set(emb.default_cameras) <= set(env.available_cameras), task
        assert emb.video_camera in env.available_cameras, task
        env.close()


def test_aloha_gripper_state_opening_and_pinch_zone():
    env = BimanualEnv("cube_transfer")
    env.reset(seed=0)
    emb = env.embodiment
    grip = emb.gripper("left")
    assert isinstance(grip, ParallelGripper) and len(grip.finger_geoms) == 2
    assert set(grip.geoms) == set(emb.effector_geoms("left"))
    assert grip.action_index == emb.gripper_action_index("left")
    # the home pose is open
    assert grip.opening_m(env.data) == pytest.approx(AlohaConfig().finger_travel_m)
    assert grip.closure(env.data) == pytest.approx(0.0)
    assert grip.command(0.0) == 1.0 and grip.command(1.0) == 0.0
    zone = grip.pinch_zone
    assert zone.x_max_m - zone.x_min_m == pytest.approx(0.05) and zone.half_height_m == pytest.approx(0.008)
    assert grip.finger_thickness_m == pytest.approx(AlohaConfig().finger_thickness_m)
    # the tool point lies inside the pinch zone, in the gripper body's frame
    pos, mat = grip.frame(env.data)
    tool = mat.T @ (env.data.site_xpos[grip.tool_site] - pos)
    assert zone.x_min_m < tool[0] < zone.x_max_m and abs(tool[2]) < zone.half_height_m
    with pytest.raises(ValueError, match="unknown effector"):
        emb.gripper("tail")


def test_grasp_test_sees_the_cube_between_the_right_fingers():
    env = BimanualEnv("cube_transfer")
    obs, _ = env.reset(seed=0)
    cube = np.array([env.model.geom("cube").id])
    right, left = env.embodiment.gripper("right"), env.embodiment.gripper("left")
    assert not right.holds(env.data, cube)
    expert = expert_for("cube_transfer")(env)
    expert.reset(env.np_random)
    assert isinstance(expert, WaypointExpert)
    # approach 1.2 s, descend 0.7 s, close 0.3 s, then lift: stop early in the lift
    for _ in range(round((1.2 + 0.7 + 0.3 + 0.4) / env.control_dt)):
        obs, *_ = env.step(expert.act(obs))
    assert right.holds(env.data, cube) and not left.holds(env.data, cube)
    assert right.closure(env.data) > 0.3
    # one finger alone is not a grasp
    one_finger = Gripper(
        effector="right",
        body=right.body,
        tool_site=right.tool_site,
        finger_geoms=(right.finger_geoms[0], np.array([env.model.geom("table").id])),
        palm_geoms=right.palm_geoms,
        action_index=right.action_index,
        open_command=1.0,
        closed_command=0.0,
        finger_qadr=right.finger_qadr,
        open_qpos=right.open_qpos,
        closed_qpos=right.closed_qpos,
    )
    assert not one_finger.holds(env.data, cube)


def test_h1_2_hands_are_grippers_with_the_thumb_first():
    env = BimanualEnv("walk")
    env.reset(seed=0)
    emb = env.embodiment
    for side in ("left", "right"):
        hand = emb.gripper(side)
        assert not isinstance(hand, ParallelGripper) and len(hand.finger_geoms) == 5
        assert env.model.geom(int(hand.finger_geoms[0][0])).name == f"{side}_thumb"
        assert hand.open_command == 0.0 and hand.closed_command == 1.0
        assert hand.closure(env.data) == pytest.approx(0.0, abs=1e-6)
        np.testing.assert_allclose(env.data.site_xpos[hand.tool_site], emb.effector_pose(env.data, side)[0])
        base, heading = emb.arm_base(env.data, side)
        assert heading == pytest.approx(0.0) and abs(base[1]) > 0.15


def test_site_ik_reaches_a_pose_and_leaves_the_data_alone():
    env = BimanualEnv("cube_transfer")
    env.reset(seed=0)
    emb = env.embodiment
    grip = emb.gripper("right")
    sl = emb.arm_action_slices()["right"]
    # a reachable pose: forward kinematics of a posture near home
    probe = mujoco.MjData(env.model)
    probe.qpos[:] = env.data.qpos
    arm_qadr = [env.model.jnt_qposadr[env.model.joint(n).id] for n in emb.action_names[sl]]
    probe.qpos[arm_qadr] += [0.2, 0.15, -0.1, 0.0, 0.25, 0.1]
    mujoco.mj_kinematics(env.model, probe)
    goal, mat = probe.site_xpos[grip.tool_site].copy(), probe.site_xmat[grip.tool_site].reshape(3, 3).copy()
    qpos0 = env.data.qpos.copy()
    res = emb.solve_ik(env.model, env.data, "right", goal, mat)
    assert res.converged and res.pos_err_m < 1e-3
    np.testing.assert_array_equal(env.data.qpos, qpos0)
    # the same helper solves position-only, with and without joint costs
    qadr = np.array([env.model.jnt_qposadr[env.model.joint(n).id] for n in emb.action_names[sl]])
    dofadr = np.array([env.model.jnt_dofadr[env.model.joint(n).id] for n in emb.action_names[sl]])
    rng_ = env.model.jnt_range[[env.model.joint(n).id for n in emb.action_names[sl]]]
    ik = SiteIK(env.model, grip.tool_site, qadr, dofadr, rng_)
    res = ik.solve(env.data, goal, None, max_iters=60, damping=1e-2)
    assert res.pos_err_m < 1e-3 and res.rot_err_rad == 0.0
    check = mujoco.MjData(env.model)
    check.qpos[:] = env.data.qpos
    check.qpos[qadr] = res.qpos
    mujoco.mj_kinematics(env.model, check)
    np.testing.assert_allclose(check.site_xpos[grip.tool_site], goal, atol=1e-3)
    with pytest.raises(ValueError, match="joint_cost"):
        SiteIK(env.model, grip.tool_site, qadr, dofadr, rng_, joint_cost=np.zeros(6))
    env.close()


def test_registered_embodiments_all_have_a_family():
    for name in EMBODIMENTS.names():
        assert EMBODIMENTS.get(name).family, name
