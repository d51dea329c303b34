"""Checks every registered env passes, parametrized over the task registry."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import mujoco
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


def held(task: str, seed: int, steps: int) -> tuple[BimanualEnv, np.ndarray, tuple]:
    """A new env of ``task`` reset with ``seed`` and held at its start pose for ``steps`` steps:
    (env, the hold action, the last ``env.step`` result)."""
    env = make(task)
    obs, _ = env.reset(seed=seed)
    a = hold_action(env, obs)
    for _ in range(steps):
        last = env.step(a)
    return env, a, last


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
    env, a, _ = held(task, seed=5, steps=5)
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


PIXELS = {"obs_type": "pixels_agent_pos"}
#: (exception, message, task, keyword arguments) that the env and ``describe`` must both refuse
BAD_ARGUMENTS = [
    (ValueError, "obs_type", "cube_transfer", {"obs_type": "rgbd"}),
    (ValueError, "unknown camera", "cube_transfer", {**PIXELS, "cameras": ("nope",)}),
    (ValueError, "needs at least one camera", "cube_transfer", {**PIXELS, "cameras": "none"}),
    (ValueError, "image size", "cube_transfer", {**PIXELS, "image_size": "12x"}),
    (ValueError, "image size", "cube_transfer", {"image_size": "12x"}),
    (KeyError, "unknown task", "fold_laundry", {}),
    (ValueError, "does not support embodiment", "cube_transfer", {"embodiment": "humanoid_not_here"}),
    (ValueError, "does not support embodiment", "cube_transfer", {"embodiment": "h1_2"}),
    (ValueError, "unknown cube_transfer option", "cube_transfer", {"task_options": {"gravity": 1}}),
]


@pytest.mark.parametrize("build", ["env", "describe"])
@pytest.mark.parametrize(("error", "message", "task", "kwargs"), BAD_ARGUMENTS)
def test_bad_arguments_refused_by_the_env_and_describe(build, error, message, task, kwargs):
    from sim_tasks.env import describe

    with pytest.raises(error, match=message):
        (BimanualEnv if build == "env" else describe)(task, **kwargs)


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


# ----- one task result per step -----
@pytest.mark.parametrize("task", TASK_NAMES)
def test_step_result_equals_the_separate_methods_and_the_info(task):
    env, _, (_, reward, _, _, info) = held(task, seed=4, steps=3)
    t, m, d = env.task, env.model, env.data
    result = t.step_result(m, d)
    assert result.metrics == t.evaluate(m, d) and "success" in result.metrics
    assert result.reward_terms == t.reward_terms(m, d) == info["reward_terms"]
    assert result.failure_tags == t.failure_tags(m, d) == info["failure_tags"]
    assert result.reward == reward
    assert {k: info[k] for k in result.metrics} == result.metrics


def test_env_asks_the_task_once_per_step(monkeypatch):
    env = make("cube_transfer")
    obs, _ = env.reset(seed=0)
    calls: list[str] = []
    for name in ("step_result", "evaluate", "reward_terms", "failure_tags"):
        original = getattr(env.task, name)
        monkeypatch.setattr(
            env.task, name, lambda *a, _n=name, _f=original: calls.append(_n) or _f(*a)
        )
    env.step(hold_action(env, obs))
    # the default step_result asks each method once; the env asks nothing else
    assert sorted(calls) == ["evaluate", "failure_tags", "reward_terms", "step_result"]
    calls.clear()
    env.reset(seed=1)
    assert calls.count("step_result") == 1 and calls.count("evaluate") == 1


def test_a_task_that_only_implements_the_three_methods_still_works():
    """Plugins written before step_result: the base class's default combines the three methods."""
    from sim_tasks.tasks.base import StepResult, Task
    from sim_tasks.tasks.cube_transfer import CubeTransferTask

    assert CubeTransferTask.step_result is Task.step_result
    env = make("cube_transfer")
    env.reset(seed=0)
    r = env.task.step_result(env.model, env.data)
    assert isinstance(r, StepResult) and r.success is False and r.reward == sum(r.reward_terms.values())


# ----- declared without building -----
@pytest.mark.parametrize("task", TASK_NAMES)
def test_describe_matches_a_built_env(task):
    from sim_tasks.env import describe

    state = describe(task)
    cams = state.available_cameras
    d = describe(task, obs_type="pixels_agent_pos", cameras=cams, image_size="24x40")
    env = BimanualEnv(task, obs_type="pixels_agent_pos", cameras=cams, image_size=(24, 40), render_mode=None)
    assert d.embodiment == env.embodiment.name == type(env.task).supported_embodiments[0]
    assert d.gym_id == gym_id(task) and d.description == env.task_description
    assert env.action_space.shape == (d.action_dim,) and d.action_names == tuple(env.embodiment.action_names)
    assert env.observation_space["agent_pos"].shape == (d.state_dim,)
    assert env.observation_space["environment_state"].shape == (d.environment_state_dim,)
    assert d.environment_state_names == tuple(env.task.environment_state_names)
    assert (d.n_substeps, d.control_dt, d.fps) == (env.n_substeps, env.control_dt, env.metadata["render_fps"])
    assert d.episode_steps == env.episode_steps
    assert d.available_cameras == env.available_cameras and d.cameras == env.cameras == cams
    for cam in cams:
        assert env.observation_space["pixels"][cam].shape == (*d.image_size, 3)
    assert state.cameras == () and state.obs_type == "state"


def test_describe_follows_task_options_and_compiles_nothing(monkeypatch):
    from sim_tasks.env import describe

    def no_compile(*_a, **_k):
        raise AssertionError("describe compiled a model")

    monkeypatch.setattr(mujoco.MjSpec, "compile", no_compile)
    d = describe("towel_fold", task_options={"fold_type": "quarter", "resolution": 16})
    assert d.episode_steps == 560 and d.environment_state_dim == 32
    # a finer cloth runs a shorter physics step (auto_timestep) at the same 50 Hz control rate
    assert d.n_substeps > 10 and d.fps == 50
    assert describe("pour", task_options={"episode_steps": 77}).episode_steps == 77


# ----- rendering teardown -----
def test_env_dropped_without_close_exits_without_a_traceback(tmp_path):
    """A script that renders and forgets close() ends cleanly (EGL used to be torn down first)."""
    script = tmp_path / "forget_close.py"
    script.write_text(
        "from sim_tasks.env import BimanualEnv\n"
        "env = BimanualEnv(\n"
        "    'cube_transfer', obs_type='pixels_agent_pos', cameras='top', image_size=(16, 16)\n"
        ")\n"
        "obs, _ = env.reset(seed=0)\n"
        "assert obs['pixels']['top'].std() > 1.0\n"
        "kept = env.render()\n"
        "print('rendered', kept.shape)\n"
    )
    repo = str(Path(__file__).resolve().parents[2])
    child_env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    child_env["PYTHONPATH"] = os.pathsep.join(p for p in (repo, os.environ.get("PYTHONPATH")) if p)
    if child_env.get("MUJOCO_GL") == "egl":
        # the package's own headless default must pick EGL when nothing is set
        del child_env["MUJOCO_GL"]
    res = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, timeout=300, env=child_env
    )
    assert res.returncode == 0, res.stderr[-3000:]
    assert "rendered (16, 16, 3)" in res.stdout
    assert "Traceback" not in res.stderr and "Exception ignored" not in res.stderr, res.stderr[-3000:]
