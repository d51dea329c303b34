"""The h1_2 humanoid embodiment and the locomotion tasks: model, IK, observation layout, falls, standing."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from sim_tasks.embodiments.h1_2 import (
    ARM_JOINTS,
    HAND_JOINTS,
    LEG_JOINTS,
    SIDES,
    H12Embodiment,
    leg_ik,
)
from sim_tasks.env import BimanualEnv
from sim_tasks.experts.locomotion import PreviewController, WalkExpert, split_ground_wrench, torso_counter_yaw
from sim_tasks.geometry import rot_x, rot_y, rot_z
from sim_tasks.registry import EXPERTS
from sim_tasks.tasks.locomotion import REST_HAND_OFFSET

STAND = {"vx_range": [0, 0], "vy_range": [0, 0], "yaw_rate_range": [0, 0], "push_mps": 0.0}

#: (stiffness, damping, effort) as published for H1-2 (the issue's table)
GAINS = {
    "hip_yaw": (170, 7, 138),
    "hip_roll": (210, 7, 138),
    "hip_pitch": (230, 7, 138),
    "knee": (290, 12, 230),
    "ankle_pitch": (46, 3, 46),
    "ankle_roll": (46, 3, 46),
    **{j: (120, 6, 80) for j in ARM_JOINTS},
    **{j: (5, 0.5, 5) for j in HAND_JOINTS},
}


@pytest.fixture(scope="module")
def env() -> BimanualEnv:
    return BimanualEnv("walk")


def test_model_has_the_joint_set_gains_sensors_and_cameras(env):
    m = env.model
    emb = env.embodiment
    assert emb.floating_base and len(emb.action_names) == 27
    for side in SIDES:
        for j, (kp, kd, effort) in GAINS.items():
            act = m.actuator(f"{side}_{j}")
            assert act.gainprm[0] == pytest.approx(kp) and -act.biasprm[2] == pytest.approx(kd)
            assert act.forcerange[1] == pytest.approx(effort)
    assert m.nu == 2 * (len(LEG_JOINTS) + len(ARM_JOINTS) + len(HAND_JOINTS)) + 1
    for name in ("imu_gyro", "imu_acc", "imu_quat", "left_wrist_force", "right_wrist_torque"):
        assert m.sensor(name).dim[0] in (3, 4)
    assert set(emb.cameras) <= set(env.available_cameras)
    env.reset(seed=0)
    assert emb.robot_mass == pytest.approx(52.0, abs=1.0)
    assert env.data.xpos[emb.pelvis_body][2] == pytest.approx(1.05)
    head_top = env.data.geom_xpos[m.geom("head").id][2] + m.geom("head").size[0]
    assert head_top == pytest.approx(1.8, abs=0.03)
    for side in SIDES:  # the feet start on the floor
        assert abs(emb.sole_pose(env.data, side)[0][2]) < 2e-3


def test_leg_ik_reaches_random_foot_poses(env):
    m, emb = env.model, env.embodiment
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    for _ in range(10):
        ppos = np.array([0.0, 0.0, 0.95])
        pmat = rot_z(rng.uniform(-0.3, 0.3)) @ rot_x(rng.uniform(-0.1, 0.1))
        b = emb.base_qadr
        d.qpos[b : b + 3] = ppos
        mujoco.mju_mat2Quat(d.qpos[b + 3 : b + 7], pmat.reshape(9))
        for side in SIDES:
            y = 0.1 if side == "left" else -0.1
            spos = np.array([rng.uniform(-0.2, 0.2), y + rng.uniform(-0.05, 0.05), rng.uniform(0.0, 0.1)])
            smat = rot_z(rng.uniform(-0.3, 0.3)) @ rot_y(rng.uniform(-0.2, 0.2))
            q = leg_ik(side, ppos, pmat, spos, smat)
            for j, name in enumerate(LEG_JOINTS):
                d.qpos[emb.joint_qadr(f"{side}_{name}")] = q[j]
            mujoco.mj_kinematics(m, d)
            pos, mat = emb.sole_pose(d, side)
            np.testing.assert_allclose(pos, spos, atol=1e-9)
            np.testing.assert_allclose(mat, smat, atol=1e-9)


def test_observation_layout_matches_constructed_state(env):
    env.reset(seed=3)
    emb, d = env.embodiment, env.data
    rng = np.random.default_rng(1)
    legs = [f"{s}_{j}" for s in SIDES for j in ("hip_yaw", "hip_roll", "hip_pitch", "knee", "ankle_pitch")]
    arms = [f"{s}_{j}" for s in SIDES for j in ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow")]
    home = dict(zip(emb.action_names, emb.home_action, strict=True))
    q_leg, v_leg, a_leg = rng.normal(0, 0.1, 10), rng.normal(0, 1, 10), rng.normal(0, 0.1, 10)
    q_arm, v_arm = rng.normal(0, 0.3, 8), rng.normal(0, 2, 8)
    for i, n in enumerate(legs):
        d.qpos[emb.joint_qadr(n)] = home[n] + q_leg[i]
        d.qvel[emb.joint_dofadr(n)] = v_leg[i]
        d.ctrl[env.model.actuator(n).id] = home[n] + a_leg[i]
    for i, n in enumerate(arms):
        d.qpos[emb.joint_qadr(n)] = q_arm[i]
        d.qvel[emb.joint_dofadr(n)] = v_arm[i]
    b = emb.base_qadr
    yaw, tilt = 0.4, 0.2  # turned and rolled base
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, (rot_z(yaw) @ rot_x(tilt)).reshape(9))
    d.qpos[b + 3 : b + 7] = quat
    d.qvel[emb.base_dofadr + 3 : emb.base_dofadr + 6] = (0.1, -0.2, 0.3)
    mujoco.mj_forward(env.model, d)
    obs = env.task.environment_state(env.model, d)
    assert obs.shape == (61,) and len(env.task.environment_state_names) == 61
    np.testing.assert_allclose(obs[0:3], emb.sensor(d, "imu_gyro"), atol=1e-6)
    np.testing.assert_allclose(obs[3:6], rot_x(tilt).T @ [0, 0, -1], atol=1e-6)  # yaw does not show
    np.testing.assert_allclose(obs[6:9], env.task.command(d), atol=1e-6)
    np.testing.assert_allclose(obs[9:19], q_leg, atol=1e-6)
    np.testing.assert_allclose(obs[19:29], v_leg, atol=1e-5)
    np.testing.assert_allclose(obs[29:39], a_leg, atol=1e-6)
    np.testing.assert_allclose(obs[39:47], q_arm, atol=1e-6)
    np.testing.assert_allclose(obs[47:55], 0.05 * v_arm, atol=1e-6)
    forces = np.concatenate([emb.sensor(d, f"{s}_wrist_force") for s in SIDES])
    np.testing.assert_allclose(obs[55:61], 0.1 * forces, atol=1e-5)
    assert env.task.environment_state_names[9] == "left_hip_yaw_pos"
    assert env.task.environment_state_names[55] == "left_wrist_force_x_x0.1"


def test_dropped_base_is_a_fall_that_ends_the_episode(env):
    obs, info = env.reset(seed=0)
    assert not info["fallen"]
    b = env.embodiment.base_qadr
    env.data.qpos[b + 2] = 0.45
    obs, reward, terminated, _, info = env.step(env.embodiment.action_from_state(obs["agent_pos"]))
    assert terminated and info["fallen"] and not info["is_success"]
    assert info["reward_terms"]["termination"] == -200.0
    assert reward == pytest.approx(sum(info["reward_terms"].values()))


def test_preview_controller_tracks_a_zmp_step():
    pc = PreviewController(0.02, 0.85, 80)
    ref = np.where(np.arange(400) < 100, 0.0, 0.1)
    x, e = np.zeros(3), 0.0
    zmp = []
    for k in range(300):
        x, e = pc.step(x, e, ref[k], ref[k + 1 : k + 81])
        zmp.append(float(pc.c @ x))
    assert abs(zmp[80]) < 0.01 and abs(zmp[200] - 0.1) < 0.005 and abs(x[0] - 0.1) < 0.01


def _walk_without_falling(env: BimanualEnv, seed: int) -> tuple[dict, bool]:
    """Run the walk expert for the whole episode, asserting it never ends early: (last info, truncated)."""
    expert = WalkExpert(env)
    obs, _ = env.reset(seed=seed)
    expert.reset(env.np_random)
    for _ in range(env.episode_steps):
        obs, _, terminated, truncated, info = env.step(expert.act(obs))
        assert not terminated
    return info, truncated


@pytest.mark.parametrize("at_soles", [False, True])
def test_ground_wrench_split_gives_the_total_back_and_at_soles_puts_each_share_on_its_sole(at_soles):
    # a long step's double support: feet 0.65 m apart, the ZMP a third of the way from the rear foot
    centres = {"left": np.array([0.65, 0.1, 0.0]), "right": np.array([0.0, -0.1, 0.0])}
    share = {"left": 1 / 3, "right": 2 / 3}
    point = share["left"] * centres["left"] + share["right"] * centres["right"]
    f_tot, m_tot = np.array([30.0, -5.0, 600.0]), np.array([1.0, -2.0, 4.0])
    split = split_ground_wrench(f_tot, m_tot, point, centres, share, at_soles=at_soles)
    f_sum = sum(f for f, _ in split.values())
    m_sum = sum(m + np.cross(centres[s] - point, f) for s, (f, m) in split.items())
    np.testing.assert_allclose(f_sum, f_tot, atol=1e-9)
    np.testing.assert_allclose(m_sum, m_tot, atol=1e-9)
    # the moment each sole must carry about its centre beyond its share of the total's own moment
    extra = {s: np.linalg.norm(m - share[s] * m_tot) for s, (_, m) in split.items()}
    if at_soles:
        assert max(extra.values()) < 1e-9
    else:  # share x lever x force: ~90 N m on each sole, twice what a 46 N m ankle holds
        assert min(extra.values()) > 80.0


def test_torso_counter_yaw_turns_against_the_leading_leg_in_the_heading_frame():
    left_ahead = [(0.35, 0.1), (-0.35, -0.1)]  # (left, right) soles about the pelvis at the origin
    turn = torso_counter_yaw(left_ahead, np.zeros(2), 0.0, gain=8.0)
    assert turn == pytest.approx(8.0 * 0.07)  # left foot ahead: the torso turns left (+z)
    assert torso_counter_yaw([(-0.35, 0.1), (0.35, -0.1)], np.zeros(2), 0.0, 8.0) == pytest.approx(-turn)
    assert torso_counter_yaw([(0.0, 0.1), (0.0, -0.1)], np.zeros(2), 0.0, 8.0) == 0.0  # feet side by side
    # the same stance walked at a heading of 90 degrees from (2, 3): the same turn
    yawed = [np.array((2.0, 3.0)) + rot_z(np.pi / 2)[:2, :2] @ f for f in np.array(left_ahead)]
    assert torso_counter_yaw(yawed, np.array((2.0, 3.0)), np.pi / 2, 8.0) == pytest.approx(turn)
    assert torso_counter_yaw(left_ahead, np.zeros(2), 0.0, 0.0) == 0.0
    assert torso_counter_yaw(left_ahead, np.zeros(2), 0.0, 100.0) == 1.0  # clipped


def test_expert_stands_for_five_seconds():
    env = BimanualEnv("walk", task_options={**STAND, "episode_steps": 250})
    info, truncated = _walk_without_falling(env, seed=0)
    assert not info["fallen"] and truncated
    assert env.data.xpos[env.embodiment.pelvis_body][2] == pytest.approx(0.96, abs=0.02)
    assert info["success"]


def test_expert_walks_forward():
    env = BimanualEnv(
        "walk",
        task_options={
            "vx_range": [0.3, 0.3],
            "vy_range": [0, 0],
            "yaw_rate_range": [0, 0],
            "episode_steps": 300,
        },
    )
    info, _ = _walk_without_falling(env, seed=1)
    assert env.data.xpos[env.embodiment.pelvis_body][0] > 1.0  # 6 s at 0.3 m/s, after the start
    assert info["tracking_error_mps"] < 0.08


@pytest.mark.slow
def test_walk_expert_fall_rate_over_seeds():
    env = BimanualEnv("walk")
    expert = WalkExpert(env)
    falls = 0
    for seed in range(20):
        obs, _ = env.reset(seed=seed)
        expert.reset(env.np_random)
        for _ in range(env.task.config.episode_steps):
            obs, _, terminated, _, info = env.step(expert.act(obs))
            if terminated:
                break
        falls += info["fallen"]
    assert falls <= 1


def test_embodiment_rejects_unknown_effector():
    # effectors are "left" / "right" on every two-armed robot (they were "left_hand" / "right_hand" here)
    emb = H12Embodiment()
    assert emb.effectors == ("left", "right")
    assert emb.limb_action_slice("right") == slice(20, 26) and emb.gripper_action_index("left") == 19
    assert emb.arm_action_slices() == {"left": slice(13, 19), "right": slice(20, 26)}
    assert emb.leg_action_slices() == {"left": slice(0, 6), "right": slice(6, 12)}
    for bad in ("left_hand", "tail"):
        with pytest.raises(ValueError, match="unknown effector"):
            emb.limb_action_slice(bad)


def _run(env: BimanualEnv, expert, seed: int, steps: int | None = None) -> dict:
    obs, _ = env.reset(seed=seed)
    expert.reset(env.np_random)
    info: dict = {}
    for _ in range(steps or env.task.config.episode_steps):
        obs, _, terminated, truncated, info = env.step(expert.act(obs))
        if terminated or truncated:
            break
    return info


def test_carry_expert_holds_the_box_on_its_palms_while_walking():
    env = BimanualEnv(
        "carry",
        task_options={
            "payload_mass_kg": 2.0,
            "vx_range": [0.3, 0.3],
            "vy_range": [0, 0],
            "yaw_rate_range": [0, 0],
            "episode_steps": 250,
        },
    )
    expert = EXPERTS.get("carry")(env)
    info = _run(env, expert, seed=2)
    assert expert.controller.payload_mass == pytest.approx(2.0)  # the controller balances the known mass
    assert not info["fallen"] and not info["payload_dropped"] and info["success"]
    assert env.data.xpos[env.embodiment.pelvis_body][0] > 0.8  # it walked, box in hand
    assert np.linalg.norm(env.task.payload_offset(env.data)) < 0.03  # still where the palms hold it
    # the box's weight rests on the palms: each wrist sensor carries about half of it
    forces = [np.linalg.norm(env.embodiment.sensor(env.data, f"{s}_wrist_force")) for s in SIDES]
    assert sum(forces) > 0.8 * 2.0 * 9.81


def test_carry_box_is_held_by_contact_only():
    """Lowering the arms (the start pose's hanging arms) lets the box fall: nothing attaches it."""
    env = BimanualEnv("carry", task_options={**STAND, "payload_mass_kg": 2.0, "episode_steps": 100})
    obs, _ = env.reset(seed=0)
    hang = env.embodiment.home_action
    for _ in range(50):
        obs, _, terminated, _, info = env.step(hang)
        if terminated:
            break
    assert info["payload_dropped"] and not info["success"]


def test_walk_expert_brings_the_hands_to_the_reach_targets():
    env = BimanualEnv("walk", task_options={**STAND, "arm_task": "reach", "episode_steps": 150})
    expert = WalkExpert(env)
    info = _run(env, expert, seed=4)
    assert not info["fallen"]
    targets = env.task.hand_targets(env.data)
    assert not np.allclose(targets[0], REST_HAND_OFFSET)  # the left hand has a new target since t = 2 s
    assert env.task.hand_target_error(env.data) < 0.03  # 1 s after the new target: both hands on theirs


def test_walk_and_reach_expert_touches_the_point():
    env = BimanualEnv(
        "walk_and_reach", task_options={"target_distance_range_m": [2.0, 2.0], "episode_steps": 600}
    )
    info = _run(env, EXPERTS.get("walk_and_reach")(env), seed=1)
    assert not info["fallen"] and info["success"] and info["hand_distance_m"] < 0.03


def test_walk_and_reach_state_carries_each_hands_offset_to_the_point_in_the_heading_frame():
    env = BimanualEnv("walk_and_reach", task_options={"target_distance_range_m": [2.0, 2.0]})
    obs, _ = env.reset(seed=3)
    expert = EXPERTS.get("walk_and_reach")(env)
    expert.reset(env.np_random)
    for _ in range(40):  # walking: the pelvis has turned a little and the offsets are not the start's
        obs, *_ = env.step(expert.act(obs))
    names = env.task.environment_state_names
    state = dict(zip(names, obs["environment_state"], strict=True))
    point = np.array([state[f"reach_point_{a}"] for a in "xyz"])
    for side in ("left", "right"):
        offset = np.array([state[f"{side}_hand_to_point_{a}"] for a in "xyz"])
        hand_world = env.embodiment.effector_pose(env.data, side)[0]
        # the same vector, in the same frame as reach_point: the point minus the hand, both pelvis-relative
        true = env.task.reach_point - hand_world
        assert np.linalg.norm(offset) == pytest.approx(np.linalg.norm(true), abs=1e-5)
        assert offset[2] == pytest.approx(true[2], abs=1e-5)
        assert np.linalg.norm(point - offset) < 0.8  # the hand is near the pelvis, the point 2.3 m ahead
    assert names[-6:] == [f"{s}_hand_to_point_{a}" for s in ("left", "right") for a in "xyz"]


def test_walk_and_reach_expert_takes_the_arm_on_the_points_side_of_the_pelvis_not_of_the_world():
    # a point 3 cm left of the centre line; once the robot has stopped, it is moved 8 cm to the left (the
    # whole robot, before the reach starts): the point is then on the pelvis's right, which is what a policy
    # sees, so the right arm reaches (the world y would say left)
    env = BimanualEnv(
        "walk_and_reach",
        task_options={"target_distance_range_m": [2.0, 2.0], "lateral_offset_range_m": [0.03, 0.03]},
    )
    expert = EXPERTS.get("walk_and_reach")(env)
    obs, _ = env.reset(seed=3)
    expert.reset(env.np_random)
    info: dict = {}
    moved = False
    for _ in range(env.task.config.episode_steps):
        obs, _, terminated, truncated, info = env.step(expert.act(obs))
        if expert._stood is not None and not moved:
            env.data.qpos[1] += 0.08  # the free joint's y
            mujoco.mj_forward(env.model, env.data)
            moved = True  # the experts read the state from env.data, not from obs
        if terminated or truncated:
            break
    assert moved and expert._reach_start is not None
    assert env.task.reach_point[1] > 0 and expert.side == "right"
    assert not info["fallen"] and info["success"]
    hand = {side: env.embodiment.effector_pose(env.data, side)[0] for side in ("left", "right")}
    assert np.linalg.norm(hand["right"] - env.task.reach_point) < 0.03
    assert np.linalg.norm(hand["left"] - env.task.reach_point) > 0.15


@pytest.mark.slow
@pytest.mark.parametrize(
    ("task", "options", "max_falls"),
    [
        ("walk", {"arm_task": "reach"}, 1),
        ("carry", {"payload_mass_kg": 2.0}, 1),
        ("carry", {"payload_mass_kg": 5.0}, 2),
        ("walk_and_reach", {}, 2),
    ],
)
def test_expert_conditions_over_seeds(task, options, max_falls):
    env = BimanualEnv(task, task_options=options)
    expert = EXPERTS.get(task)(env)
    results = [_run(env, expert, seed) for seed in range(10)]
    assert sum(r["fallen"] for r in results) <= max_falls
    assert sum(r["success"] for r in results) >= 10 - max_falls


def _robot_pixel_share(renderer: mujoco.Renderer, env: BimanualEnv, camera: str) -> tuple[float, np.ndarray]:
    """Share of a segmentation render covered by the robot's geoms, and their pixel centroid (row, col)."""
    m = env.model
    root = m.body_rootid[env.embodiment.base_body]
    robot_geoms = np.flatnonzero(np.isin(m.geom_bodyid, np.flatnonzero(m.body_rootid == root)))
    renderer.update_scene(env.data, camera=camera)
    seg = renderer.render()
    mask = (seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)) & np.isin(seg[..., 0], robot_geoms)
    rows, cols = np.nonzero(mask)
    centroid = np.array([rows.mean(), cols.mean()]) if len(rows) else np.full(2, np.nan)
    return float(mask.mean()), centroid


def test_follow_camera_keeps_the_walker_in_view():
    walk = {**STAND, "vx_range": [0.4, 0.4], "yaw_rate_range": [0.2, 0.2], "command_change": False}
    env = BimanualEnv("walk", task_options=walk)
    # available for videos and reports, not an observation unless asked for
    assert "follow" in env.available_cameras and env.embodiment.video_camera == "follow"
    assert "follow" not in env.embodiment.default_cameras and "pixels" not in env.observation_space.spaces
    renderer = mujoco.Renderer(env.model, 64, 64)
    renderer.enable_segmentation_rendering()
    try:
        obs, _ = env.reset(seed=0)
        expert = EXPERTS.get("walk")(env)
        expert.reset(env.np_random)
        for _ in range(150):  # 3 s: a few steps, about a metre forward
            obs, _, terminated, _, _ = env.step(expert.act(obs))
            assert not terminated
        assert np.linalg.norm(env.embodiment.base_pose(env.data)[0][:2]) > 0.5
        share, centroid = _robot_pixel_share(renderer, env, "follow")
        # the walker fills a good part of the 64x64 frame, near its centre
        assert share > 0.03, share
        assert np.all(np.abs(centroid - 31.5) < 12), centroid
        # what the issue saw: the head camera shows no robot, the fixed scene camera a few pixels
        assert _robot_pixel_share(renderer, env, "head")[0] < 0.005
        assert _robot_pixel_share(renderer, env, "top")[0] < share / 5
    finally:
        renderer.close()
        env.close()
    pixels = BimanualEnv("walk", obs_type="pixels_agent_pos", cameras="follow", image_size=(64, 64))
    try:
        obs, _ = pixels.reset(seed=0)
        assert obs["pixels"]["follow"].shape == (64, 64, 3) and obs["pixels"]["follow"].std() > 5
    finally:
        pixels.close()


def _terms_after_steps(task: str, options: dict, steps: int = 8) -> dict:
    env = BimanualEnv(task, task_options=options)
    obs, _ = env.reset(seed=3)
    hold = env.embodiment.action_from_state(obs["agent_pos"])
    for _ in range(steps):
        obs, _, _, _, info = env.step(hold)
    return info["reward_terms"]


def test_locomotion_reward_scales_come_from_the_config():
    base = _terms_after_steps("walk", {})
    doubled = {"reward_lin_vel_tracking": 3.0, "reward_upright": -4.0, "reward_torque": -6e-5}
    assert all(base[k.removeprefix("reward_")] != 0.0 for k in doubled)
    scaled = _terms_after_steps("walk", doubled)
    for term in base:
        factor = 2.0 if f"reward_{term}" in doubled else 1.0
        assert scaled[term] == pytest.approx(factor * base[term], rel=1e-12), term
    env = BimanualEnv("walk", task_options={"reward_termination": -400.0})
    obs, _ = env.reset(seed=0)
    env.data.qpos[env.embodiment.base_qadr + 2] = 0.45  # a fall
    _, _, _, _, info = env.step(env.embodiment.action_from_state(obs["agent_pos"]))
    assert info["reward_terms"]["termination"] == -400.0
    # a wider tracking kernel is less strict: the same velocity error gives a higher term
    assert _terms_after_steps("walk", {"reward_tracking_sigma": 1.0})["yaw_tracking"] >= base["yaw_tracking"]
    far = _terms_after_steps("walk_and_reach", {"reward_arm_phase": -0.02}, steps=4)
    ref = _terms_after_steps("walk_and_reach", {}, steps=4)
    assert ref["reach"] == far["reach"] == 0.0  # 2-5 m from the walk target: the reach term is off
    assert far["arm_phase"] == pytest.approx(2.0 * ref["arm_phase"], rel=1e-12) and ref["arm_phase"] < 0
    with pytest.raises(ValueError, match="reward_upright must be a finite number"):
        BimanualEnv("walk", task_options={"reward_upright": float("inf")})
