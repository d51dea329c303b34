"""Wall-clock rates of ``env.step`` for the benchmark scripts (``scripts/bench_*.py``).

Only ``env.step`` is timed: resets, expert planning and action construction stay outside the clock, so
the figures are the env's own cost per control step.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Iterable, Sequence

import gymnasium as gym
import numpy as np


def timed_steps(env: gym.Env, actions: Iterable[np.ndarray], *, restart: bool = False) -> tuple[int, float]:
    """Step ``env`` (already reset) through ``actions``: (steps taken, seconds spent stepping).

    With ``restart`` an episode that ends is reset at once (seed: the index of the step that ended it) and
    that reset's time counts too, so a long run of a robot that may fall keeps stepping a live episode.
    """
    n = 0
    t = time.perf_counter()
    for i, action in enumerate(actions):
        _, _, terminated, truncated, _ = env.step(action)
        n += 1
        if restart and (terminated or truncated):
            env.reset(seed=i)
    return n, time.perf_counter() - t


def replay_rate(env: gym.Env, actions: Sequence[np.ndarray], *, seed: int = 0) -> float:
    """Control steps/s replaying ``actions`` from ``env.reset(seed=seed)``."""
    env.reset(seed=seed)
    n, seconds = timed_steps(env, actions)
    return n / seconds


def hold_action(env: gym.Env, state: np.ndarray) -> np.ndarray:
    """The action that holds the robot at ``state`` (an ``agent_pos`` observation).

    A ``BimanualEnv`` asks its embodiment; any other env (gym_aloha) is taken to share one layout between
    state and action, so the state itself is the hold action.
    """
    embodiment = getattr(env.unwrapped, "embodiment", None)
    if embodiment is not None:
        return embodiment.action_from_state(state)
    return np.asarray(state, dtype=np.float32).copy()


def hold_rate(env: gym.Env, n: int, *, warmup: int = 0, seed: int = 0, restart: bool = False) -> float:
    """Control steps/s holding the start pose of ``env.reset(seed=seed)`` for ``n`` timed steps, after
    ``warmup`` untimed ones (see ``timed_steps`` for ``restart``)."""
    obs, _ = env.reset(seed=seed)
    action = hold_action(env, obs["agent_pos"])
    for _ in range(warmup):
        env.step(action)
    steps, seconds = timed_steps(env, itertools.repeat(action, n), restart=restart)
    return steps / seconds
