"""``SimVecEnv``: N sim_tasks envs (state observations) as an rsl-rl ``VecEnv``.

Observations: one TensorDict group, ``policy``, of shape ``(N, history * frame_dim)``: the last ``history``
frames, oldest first, each frame the env's ``agent_pos`` then its ``environment_state`` (the order of
``obs_keys``), raw (unnormalized) float32. At an episode's start the first frame fills the whole history,
as lerobot pads a dataset's history and as the ``closed_loop`` policy's ``select_action`` does, so an
actor that reshapes the group to ``(N, history, frame_dim)`` sees what that policy sees.

Actions: the actor's output ``a`` is in its own units; the env receives ``action_offset + action_scale * a``
(then clipped to the action space by the env). A ``closed_loop`` actor works in lerobot's normalized action
units, so offset and scale are its unnormalizer's; a policy trained from scratch uses the robot's home pose
and a fixed scale (legged_gym's ``default_dof_pos + action_scale * a``).

Rewards: the env's reward (the sum of the task's ``reward_terms``). Episodes auto-reset in the same step
(gymnasium's ``AutoresetMode.SAME_STEP``): the observation returned for an env whose episode ended is the
first of its next episode; ``dones`` marks it, ``extras["time_outs"]`` says which ended by the time limit
(rsl-rl bootstraps their value). A physics blow-up ends its episode like a fall (the env restores the last
good state and terminates with ``physics_unstable``); it is counted, never raised.

``extras["episode"]`` holds, for the envs whose episode ended at this step, ``return``, ``length``,
``fallen``, ``success``, ``physics_unstable`` and the env ids; :meth:`SimVecEnv.pop_finished` drains every
episode finished since the last call (the per-iteration log).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from bimanual.artifacts import TaskSpec

#: first env seed of a PPO run: disjoint from recording (< 1e6), evaluation (1e6...) and DAgger (2e6...) seeds
PPO_SEED_START = 3_000_000
OBS_KEYS = ("agent_pos", "environment_state")
#: the observation group the actor and critic read
POLICY_GROUP = "policy"


@dataclass(frozen=True)
class Episode:
    """One finished training episode."""

    env_id: int
    ret: float
    length: int
    fallen: bool
    success: bool
    physics_unstable: bool


def _make(spec: TaskSpec, episode_steps: int | None):
    from bimanual.lerobot_env import make_sim_env
    from sim_tasks import gym_id

    options = dict(spec.options)
    kwargs: dict[str, Any] = {"embodiment": spec.embodiment, "obs_type": "state", "render_mode": None}
    if episode_steps is not None:
        # the task's own length too: tasks that judge success by a full episode read it
        options["episode_steps"] = episode_steps
        kwargs["max_episode_steps"] = episode_steps
    kwargs["task_options"] = options
    return functools.partial(make_sim_env, gym_id(spec.name), kwargs)


class SimVecEnv(VecEnv):
    """``num_envs`` copies of a task's env as an rsl-rl ``VecEnv`` (see the module docstring).

    Args:
        spec: task, embodiment and task options.
        num_envs: envs stepped together (one batch for the actor).
        history: frames per observation (a ``closed_loop`` actor: its ``n_obs_steps``).
        obs_keys: which env observations make a frame, in order.
        action_offset, action_scale: env action = offset + scale * actor output (None: 0 and 1).
        device: torch device of the tensors handed to rsl-rl.
        seed: env ``i`` starts from seed ``seed + i`` (later episodes follow from its generator).
        async_envs: step the envs in worker processes (gymnasium ``AsyncVectorEnv``), for machines with
            more cores than this one; in-process otherwise.
        episode_steps: episode length override (None: the task's).
        reward_scale: the reward handed to rsl-rl is the env's times this (legged_gym scales its reward
            terms by the control period, which keeps returns, and so the critic's targets, near 1); episode
            returns in ``extras`` and :meth:`pop_finished` stay in the env's units.
    """

    def __init__(
        self,
        spec: TaskSpec,
        num_envs: int,
        *,
        history: int = 1,
        obs_keys: Sequence[str] = OBS_KEYS,
        action_offset: np.ndarray | None = None,
        action_scale: np.ndarray | float | None = None,
        device: str = "cpu",
        seed: int = PPO_SEED_START,
        async_envs: bool = False,
        episode_steps: int | None = None,
        reward_scale: float = 1.0,
    ) -> None:
        import gymnasium as gym

        if num_envs < 1 or history < 1:
            raise ValueError(f"num_envs and history must be >= 1, got {num_envs} and {history}")
        unknown = [k for k in obs_keys if k not in OBS_KEYS]
        if unknown or not obs_keys:
            raise ValueError(f"obs_keys must be a non-empty subset of {OBS_KEYS}, got {tuple(obs_keys)}")
        factory = _make(spec, episode_steps)
        mode = gym.vector.AutoresetMode.SAME_STEP
        if async_envs and num_envs > 1:
            self.vec = gym.vector.AsyncVectorEnv(
                [factory] * num_envs, context="forkserver", autoreset_mode=mode
            )
        else:
            self.vec = gym.vector.SyncVectorEnv([factory] * num_envs, autoreset_mode=mode)
        self.spec = spec
        self.reward_scale = float(reward_scale)
        self.num_envs = num_envs
        self.history = history
        self.obs_keys = tuple(obs_keys)
        self.device = device
        act_space = self.vec.single_action_space
        self.num_actions = int(act_space.shape[0])
        self.frame_dim = int(sum(self.vec.single_observation_space[k].shape[0] for k in self.obs_keys))
        self.action_offset = (
            np.zeros(self.num_actions) if action_offset is None else np.asarray(action_offset)
        )
        scale = 1.0 if action_scale is None else action_scale
        self.action_scale = np.broadcast_to(np.asarray(scale, dtype=np.float64), (self.num_actions,)).copy()
        if self.action_offset.shape != (self.num_actions,):
            raise ValueError(
                f"action_offset must have shape ({self.num_actions},), got {self.action_offset.shape}"
            )
        steps = self.vec.get_attr("episode_steps")[0] if episode_steps is None else episode_steps
        self.max_episode_length = int(steps)
        self.episode_length_buf = torch.zeros(num_envs, dtype=torch.long, device=device)
        self.cfg = {
            "task": spec.to_dict(),
            "num_envs": num_envs,
            "history": history,
            "obs_keys": self.obs_keys,
        }
        self._return = np.zeros(num_envs)
        self._finished: list[Episode] = []
        self._reward_sum, self._steps = 0.0, 0
        obs, _ = self.vec.reset(seed=[seed + i for i in range(num_envs)])
        self._hist = np.repeat(self._frames(obs)[:, None, :], history, axis=1)

    # ----- rsl-rl VecEnv -----
    def get_observations(self) -> TensorDict:
        flat = torch.from_numpy(self._hist.reshape(self.num_envs, -1).copy())
        return TensorDict({POLICY_GROUP: flat}, batch_size=[self.num_envs], device=self.device)

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        a = actions.detach().to("cpu", torch.float64).numpy()
        if not np.all(np.isfinite(a)):
            raise FloatingPointError("the actor produced NaN or inf actions (the policy diverged)")
        env_action = self.action_offset + self.action_scale * a
        obs, reward, terminated, truncated, info = self.vec.step(env_action)
        reward = np.asarray(reward, dtype=np.float64)
        terminated, truncated = np.asarray(terminated, bool), np.asarray(truncated, bool)
        ended = terminated | truncated
        self._return += reward
        self._reward_sum += float(reward.sum())
        self._steps += self.num_envs
        self.episode_length_buf += 1
        frames = self._frames(obs)
        self._hist[~ended] = np.concatenate([self._hist[~ended, 1:], frames[~ended, None]], axis=1)
        self._hist[ended] = frames[ended, None, :]  # the next episode's first frame fills its history
        extras: dict[str, Any] = {
            "time_outs": torch.as_tensor(truncated & ~terminated, device=self.device),
        }
        ids = np.flatnonzero(ended)
        if ids.size:
            extras["episode"] = self._record(ids, info)
            self._return[ids] = 0.0
            self.episode_length_buf[torch.as_tensor(ids, device=self.device)] = 0
        return (
            self.get_observations(),
            torch.as_tensor(reward * self.reward_scale, dtype=torch.float32, device=self.device),
            torch.as_tensor(ended, dtype=torch.long, device=self.device),
            extras,
        )

    # ----- ours -----
    def pop_finished(self) -> tuple[list[Episode], float, int]:
        """Since the last call: the episodes finished (in the order they ended), the summed reward of every
        env step and the number of env steps."""
        out = (self._finished, self._reward_sum, self._steps)
        self._finished, self._reward_sum, self._steps = [], 0.0, 0
        return out

    def home_action(self) -> np.ndarray:
        """The robot's home pose as an action (the centre of the action space for a robot without one)."""
        home = getattr(self.vec.get_attr("embodiment")[0], "home_action", None)
        if home is None:
            space = self.vec.single_action_space
            return (np.asarray(space.low, np.float64) + np.asarray(space.high, np.float64)) / 2
        return np.asarray(home, dtype=np.float64)

    def close(self) -> None:
        self.vec.close()

    def _frames(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        return np.concatenate([np.asarray(obs[k], dtype=np.float32) for k in self.obs_keys], axis=-1)

    def _record(self, ids: np.ndarray, info: dict[str, Any]) -> dict[str, torch.Tensor]:
        final = info.get("final_info", {})

        def flag(key: str) -> np.ndarray:
            values = final.get(key)
            if values is None:
                return np.zeros(len(ids), dtype=bool)
            return np.asarray(values)[ids].astype(bool)

        lengths = self.episode_length_buf.cpu().numpy()[ids]
        fallen, success, unstable = flag("fallen"), flag("is_success"), flag("physics_unstable")
        for j, i in enumerate(ids):
            self._finished.append(
                Episode(
                    int(i),
                    float(self._return[i]),
                    int(lengths[j]),
                    bool(fallen[j]),
                    bool(success[j]),
                    bool(unstable[j]),
                )
            )
        as_t = functools.partial(torch.as_tensor, device=self.device)
        return {
            "env_ids": as_t(ids),
            "return": as_t(self._return[ids], dtype=torch.float32),
            "length": as_t(lengths, dtype=torch.float32),
            "fallen": as_t(fallen, dtype=torch.float32),
            "success": as_t(success, dtype=torch.float32),
            "physics_unstable": as_t(unstable, dtype=torch.float32),
        }
