"""sim_tasks: MuJoCo dual-arm tasks as gymnasium envs, with embodiment, task and expert plugins.

Importing the package registers one gymnasium id per registered task, e.g.
``gym.make("sim_tasks/CubeTransfer-v1", obs_type="state")``.
"""

from __future__ import annotations

import os

# Headless rendering by default (a user's MUJOCO_GL wins). MuJoCo reads the variable when it is first
# imported, which registering the envs below does, so the default must be set before that.
os.environ.setdefault("MUJOCO_GL", "egl")

import json  # noqa: E402
import warnings  # noqa: E402

import gymnasium as gym  # noqa: E402

from sim_tasks.registry import EMBODIMENTS, EXPERTS, TASKS  # noqa: E402

__all__ = ["EMBODIMENTS", "EXPERTS", "TASKS", "gym_id", "register_envs", "task_for_gym_id"]


def gym_id(task: str) -> str:
    """Gymnasium id of a registered task, e.g. ``cube_transfer`` -> ``sim_tasks/CubeTransfer-v1``."""
    cls = TASKS.get(task)
    return f"sim_tasks/{cls.gym_name}-v{cls.version}"


def task_for_gym_id(env_id: str) -> str:
    """Inverse of ``gym_id``; raises ValueError for an id no task owns."""
    for name in TASKS.names():
        if gym_id(name) == env_id:
            return name
    raise ValueError(f"no sim_tasks task has gym id {env_id!r}")


def register_envs() -> None:
    """Register (idempotently) a gymnasium id for every task in the registry.

    A task plugin that fails to import is skipped with a warning, so one broken third-party
    package does not take the others down; ``TASKS.get`` on it still raises the import error.
    """
    for name in TASKS.names():
        try:
            env_id = gym_id(name)
        except Exception as exc:  # noqa: BLE001 - any import-time failure of a plugin
            warnings.warn(f"sim_tasks: task plugin {name!r} failed to load: {exc}", stacklevel=2)
            continue
        if env_id in gym.registry:
            continue
        kwargs = {"task": name}
        json.dumps(kwargs)  # registration kwargs must be serializable
        # No registered step limit: the env truncates at its task config's episode_steps itself, which
        # task options may change (a quarter towel fold runs longer than a half fold); a TimeLimit with
        # the default config's length would cut such variants short. gym.make(max_episode_steps=N) still
        # adds one when asked.
        gym.register(id=env_id, entry_point="sim_tasks.env:BimanualEnv", kwargs=kwargs)


register_envs()
