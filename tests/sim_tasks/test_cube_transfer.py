"""Cube transfer: stages, success at a scripted end state, the expert on fixed seeds, IK accuracy."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from sim_tasks import EXPERTS, gym_id
from sim_tasks.experts.aloha_poses import LEFT_FORWARD, RIGHT_DOWN


@pytest.fixture
def env():
    e = gym.make(gym_id("cube_transfer")).unwrapped
    yield e
    e.close()


def run_expert(env, seed: int, noise_m: float = 0.0) -> dict:
    obs, info = env.reset(seed=seed)
    expert = EXPERTS.get("cube_transfer")(env, noise_m=noise_m)
    expert.reset(env.np_random)
    stages = []
    for _ in range(env.episode_steps):
        obs, _, term, trunc, info = env.step(expert.act(obs))
        stages.append(info["stage"])
        if term or trunc:
            break
    return {"info": info, "stages": stages}


def set_left_holding_cube_in_air(env) -> None:
    """Scripted end state: the left gripper closed on the cube 20 cm above the table, right arm away."""
    emb, task, m, d = env.embodiment, env.task, env.model, env.data
    target = np.array([-0.03, 0.0, 0.2])
    res = emb.solve_ik(m, d, "left", target, LEFT_FORWARD)
    assert res.converged
    d.qpos[emb._qadr["left"]] = res.qpos
    mujoco.mj_forward(m, d)
    tcp, _ = emb.effector_pose(d, "left")
    q = task._cube_qadr
    d.qpos[q : q + 3] = tcp + (0.03, 0.0, 0.0)
    d.qpos[q + 3 : q + 7] = (1, 0, 0, 0)
    # fingers pressed slightly into the cube faces so that contacts exist
    d.qpos[emb._finger_qadr["left"]] = task.config.cube_half_size_m - 0.0005
    mujoco.mj_forward(m, d)


def test_success_false_at_reset_true_at_scripted_end_state(env):
    _, info = env.reset(seed=0)
    assert not info["is_success"] and info["stage"] == 0
    set_left_holding_cube_in_air(env)
    metrics = env.task.evaluate(env.model, env.data)
    assert metrics["success"] and metrics["stage"] == 4
    assert env.task.reward_terms(env.model, env.data) == {
        "touch": 1.0,
        "lift": 1.0,
        "handover_contact": 1.0,
        "held_left_only": 1.0,
    }


def test_cube_on_table_touched_by_left_is_not_success(env):
    env.reset(seed=0)
    set_left_holding_cube_in_air(env)
    q = env.task._cube_qadr
    env.data.qpos[q + 2] = env.task.config.cube_half_size_m - 0.001  # sunk into the table top
    mujoco.mj_forward(env.model, env.data)
    assert not env.task.evaluate(env.model, env.data)["success"]


@pytest.mark.parametrize("seed", [0, 7, 42])
def test_expert_succeeds_on_fixed_seeds(env, seed):
    out = run_expert(env, seed)
    assert out["info"]["is_success"], out["info"]
    stages = out["stages"]
    # the staged reward climbs in order: touch, lift, hand-over, held by the left only
    firsts = [stages.index(s) for s in (1, 2, 3, 4)]
    assert firsts == sorted(firsts)
    assert out["info"]["failure_tags"] == []


def test_expert_with_noise_still_succeeds_and_differs(env):
    a = run_expert(env, 3, noise_m=0.003)
    b = run_expert(env, 3, noise_m=0.0)
    assert a["info"]["is_success"]
    assert a["info"]["cube_height_m"] != b["info"]["cube_height_m"]


def test_ik_reaches_grasp_poses(env):
    env.reset(seed=0)
    emb = env.embodiment
    for eff, mat, pos in (
        ("right", RIGHT_DOWN, (0.1, 0.05, 0.03)),
        ("left", LEFT_FORWARD, (-0.05, 0.0, 0.2)),
    ):
        res = emb.solve_ik(env.model, env.data, eff, np.array(pos), mat)
        assert res.converged, (eff, res)


def test_dropped_cube_is_tagged_grasp_slip(env):
    obs, _ = env.reset(seed=1)
    expert = EXPERTS.get("cube_transfer")(env)
    expert.reset(env.np_random)
    # follow the expert until the cube is lifted, then open the right gripper and let it fall
    for _ in range(env.episode_steps):
        obs, _, _, _, info = env.step(expert.act(obs))
        if info["stage"] == 2 and info["cube_height_m"] > 0.1:
            break
    action = expert.act(obs)
    action[env.embodiment.gripper_action_index("right")] = 1.0
    for _ in range(60):
        obs, _, _, _, info = env.step(action)
    assert "grasp_slip" in info["failure_tags"] and not info["is_success"]


@pytest.mark.slow
def test_expert_success_over_100_seeds(env):
    wins = sum(bool(run_expert(env, seed)["info"]["is_success"]) for seed in range(100))
    assert wins >= 95
