"""Checks every registered env passes, parametrized over the task registry."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sim_tasks
from sim_tasks import TASKS, gym_id
from sim_tasks.env import BimanualEnv

TASK_NAMES = TASKS.names()


def make(task: str, **kw) -> BimanualEnv:
    return gym.make(gym_id(task), **kw).unwrapped


def hold_action(env: BimanualEnv, obs: dict) -> np.ndarray:
    return env.embodiment.action_from_state(obs["agent_pos"])


@pytest.mark.parametrize("task", TASK_NAMES)
def test_check_env_state(task):
    check_env(make(task), skip_render_check=True)


@pytest.mark.parametrize("task", TASK_NAMES)
def test_check_env_pixels(task):
    probe = make(task)
    cams = probe.available_cameras
    probe.close()
    # every camera of the scene and of the robot renders (the robot's own ones are listed by the embodiment)
    assert set(probe.embodiment.cameras) <= set(cams)
    env = make(task, obs_type="pixels_agent_pos", cameras=cams, image_size=(32, 48))
    check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    for cam in cams:
        img = obs["pixels"][cam]
        assert img.shape == (32, 48, 3) and img.dtype == np.uint8
        assert img.std() > 1.0, cam  # a real image, not a blank buffer
    env.close()


@pytest.mark.parametrize("task", TASK_NAMES)
def test_same_seed_same_actions_same_state(task):
    rng = np.random.default_rng(0)
    runs = []
    for _ in range(2):
        env = make(task)
        obs, _ = env.reset(seed=123)
        low, high = env.action_space.low, env.action_space.high
        base = hold_action(env, obs)
        r = np.random.default_rng(1)
        traj = []
        for _ in range(25):
            a = np.clip(base + r.normal(0, 0.05, base.shape), low, high).astype(np.float32)
            obs, *_ = env.step(a)
            traj.append(np.concatenate([obs["agent_pos"], obs["environment_state"]]))
        runs.append(np.array(traj))
    del rng
    np.testing.assert_array_equal(runs[0], runs[1])


@pytest.mark.parametrize("task", TASK_NAMES)
def test_two_resets_differ(task):
    env = make(task)
    a, _ = env.reset(seed=1)
    b, _ = env.reset(seed=2)
    assert not np.allclose(a["environment_state"], b["environment_state"])
    c, _ = env.reset(seed=1)
    np.testing.assert_array_equal(a["environment_state"], c["environment_state"])


@pytest.mark.parametrize("task", TASK_NAMES)
def test_nan_action_raises(task):
    env = make(task)
    obs, _ = env.reset(seed=0)
    a = hold_action(env, obs)
    a[3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        env.step(a)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3, dtype=np.float32))


@pytest.mark.parametrize("task", TASK_NAMES)
def test_state_save_restore_round_trip(task):
    env = make(task)
    obs, _ = env.reset(seed=5)
    a = hold_action(env, obs)
    for _ in range(5):
        env.step(a)
    saved = env.get_state()
    after = [env.step(a)[0]["environment_state"] for _ in range(5)]
    env.set_state(saved)
    again = [env.step(a)[0]["environment_state"] for _ in range(5)]
    np.testing.assert_array_equal(np.array(after), np.array(again))


@pytest.mark.parametrize("task", TASK_NAMES)
def test_reward_is_sum_of_terms_and_no_success_at_reset(task):
    env = make(task)
    obs, info = env.reset(seed=0)
    assert info["is_success"] is False and info["success"] is False
    _, reward, _, _, info = env.step(hold_action(env, obs))
    assert reward == pytest.approx(sum(info["reward_terms"].values()))
    assert isinstance(info["task_description"], str) and info["task_description"]


@pytest.mark.parametrize("task", TASK_NAMES)
def test_blow_up_is_flagged_and_ends_episode(task):
    env = make(task)
    obs, _ = env.reset(seed=0)
    env.data.qvel[:] = 1e6  # a diverging simulation
    obs, reward, terminated, _, info = env.step(hold_action(env, obs))
    assert terminated and info["physics_unstable"] and not info["is_success"]
    assert "physics_error" in info
    assert np.all(np.isfinite(obs["agent_pos"])) and np.all(np.isfinite(obs["environment_state"]))


@pytest.mark.parametrize("task", TASK_NAMES)
def test_spaces_come_from_the_embodiment_and_task(task):
    env = make(task)
    assert env.action_space.shape == (len(env.embodiment.action_names),)
    assert env.observation_space["agent_pos"].shape == (len(env.embodiment.state_names),)
    assert env.observation_space["environment_state"].shape == (len(env.task.environment_state_names),)
    assert env.embodiment.name in type(env.task).supported_embodiments


def test_bad_env_arguments():
    with pytest.raises(ValueError, match="obs_type"):
        BimanualEnv("cube_transfer", obs_type="rgbd")
    with pytest.raises(ValueError, match="unknown camera"):
        BimanualEnv("cube_transfer", obs_type="pixels_agent_pos", cameras=("nope",))
    with pytest.raises(ValueError, match="image size"):
        BimanualEnv("cube_transfer", obs_type="pixels_agent_pos", image_size="12x")
    with pytest.raises(KeyError, match="unknown task"):
        BimanualEnv("fold_laundry")
    with pytest.raises(ValueError, match="does not support embodiment"):
        BimanualEnv("cube_transfer", embodiment="humanoid_not_here")
    with pytest.raises(ValueError, match="unknown cube_transfer option"):
        BimanualEnv("cube_transfer", task_options={"gravity": 1})


def test_gym_ids_registered_for_every_task():
    for name in TASK_NAMES:
        assert gym_id(name) in gym.registry
        assert sim_tasks.task_for_gym_id(gym_id(name)) == name
    assert gym_id("cube_transfer") == "sim_tasks/CubeTransfer-v1"


def test_only_requested_cameras_are_rendered(monkeypatch):
    env = make("cube_transfer", obs_type="pixels_agent_pos", cameras="left_wrist", image_size=(16, 16))
    rendered = []
    env.reset(seed=0)
    original = env._renderer.render
    monkeypatch.setattr(
        env._renderer, "render", lambda data, cam: rendered.append(cam) or original(data, cam)
    )
    action = hold_action(env, env._observation())
    rendered.clear()
    env.step(action)
    assert rendered == ["left_wrist"]
    state_env = make("cube_transfer")
    state_env.reset(seed=0)
    state_env.step(hold_action(state_env, state_env._observation()))
    assert state_env._renderer is None  # state-only never creates a GL context


def test_task_option_episode_length_is_not_cut_by_the_registration():
    env = gym.make(gym_id("cube_transfer"), task_options={"episode_steps": 320})
    obs, _ = env.reset(seed=0)
    hold = hold_action(env.unwrapped, obs)
    n = 0
    while True:
        obs, _, term, trunc, _ = env.step(hold)
        n += 1
        if term or trunc:
            break
    assert n == 320
    env.close()
