"""sim_tasks.timing: the benchmark scripts' step timers step what they say and restart ended episodes."""

from __future__ import annotations

import numpy as np
import pytest

from sim_tasks.env import BimanualEnv
from sim_tasks.timing import hold_action, hold_rate, replay_rate, timed_steps


@pytest.fixture
def env():
    e = BimanualEnv("cube_transfer", render_mode=None, task_options={"episode_steps": 5})
    yield e
    e.close()


def test_timed_steps_counts_and_restarts(env):
    action = hold_action(env, env.reset(seed=0)[0]["agent_pos"])
    n, seconds = timed_steps(env, [action] * 12, restart=True)
    assert n == 12 and seconds > 0
    # 12 steps of 5-step episodes: reset after steps 5 and 10, so the live episode is 2 steps old
    assert env.get_state()["step"] == 2
    env.reset(seed=0)
    timed_steps(env, [action] * 4)
    assert env.get_state()["step"] == 4


def test_replay_rate_steps_from_the_seeded_reset(env):
    actions = [env.action_space.sample() for _ in range(4)]
    assert replay_rate(env, actions, seed=3) > 0
    replayed = env.data.qpos.copy()
    env.reset(seed=3)
    for a in actions:
        env.step(a)
    np.testing.assert_array_equal(env.data.qpos, replayed)


def test_hold_rate_holds_the_start_pose(env):
    obs, _ = env.reset(seed=0)
    start = obs["agent_pos"].copy()
    assert hold_rate(env, 3, warmup=1) > 0
    assert env.get_state()["step"] == 4  # warmup + timed steps, from a fresh reset
    # a hold keeps the arms near where they started (the servos hold their targets)
    obs, *_ = env.step(hold_action(env, start))
    np.testing.assert_allclose(obs["agent_pos"], start, atol=0.05)


def test_hold_action_of_a_foreign_env_is_its_state():
    class Plain:
        unwrapped = object()

    state = np.array([0.5, -1.0], dtype=np.float64)
    action = hold_action(Plain(), state)
    assert action.dtype == np.float32 and np.array_equal(action, state)
    action[0] = 9.0
    assert state[0] == 0.5  # a copy, not a view
