"""sim_tasks envs for stock lerobot: an ``EnvConfig`` registered as ``--env.type=bimanual``.

lerobot's CLIs import installed distributions named ``lerobot_env_*``; the tiny ``lerobot_env_bimanual``
distribution (installed by the set-up scripts) imports this module, so ``lerobot-eval`` and
``lerobot-train`` accept ``--env.type=bimanual --env.task=cube_transfer`` with no extra flags.
``--env.discover_packages_path=bimanual.lerobot_env`` does the same without it.

Parsing the config builds no env: shapes, fps and the episode length come from
``sim_tasks.env.describe`` (milliseconds, cached per task, embodiment and options).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import gymnasium as gym
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig

from bimanual.constants import ACTION, OBS_ENV_STATE, OBS_STATE, image_key


def make_sim_env(env_id: str, kwargs: dict) -> gym.Env:
    """Picklable env factory: imports sim_tasks (registering its ids) inside whichever process runs it.

    Works around lerobot 0.6.1 building async vector envs in fresh processes that never import the
    env package (its built-in ``aloha`` env fails there for this reason).
    """
    import sim_tasks  # noqa: F401  (registers the gym ids)

    return gym.make(env_id, disable_env_checker=True, **kwargs)


@EnvConfig.register_subclass("bimanual")
@dataclass
class BimanualEnvConfig(EnvConfig):
    """A sim_tasks task for lerobot-eval / lerobot-train.

    ``cameras`` is comma-separated (e.g. ``top,left_wrist``); ``obs_type`` is ``state`` or
    ``pixels_agent_pos``; ``embodiment`` names the robot (``--env.embodiment=h1_2``; default, and
    after parsing: the task's first supported embodiment).
    """

    task: str | None = "cube_transfer"
    embodiment: str | None = None
    fps: int = 50
    episode_length: int | None = None
    obs_type: str = "state"
    cameras: str = "top"
    image_height: int = 240
    image_width: int = 320
    #: task config overrides as a JSON object, e.g. ``{"fold_type": "triangle"}`` (empty: defaults)
    task_options: str = ""
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        from sim_tasks.env import describe

        desc = describe(
            self.task,
            embodiment=self.embodiment,
            task_options=self.task_options_dict,
            obs_type=self.obs_type,
            cameras=self.cameras,
            image_size=(self.image_height, self.image_width),
        )
        self.embodiment = desc.embodiment
        self.fps = desc.fps
        if self.episode_length is None:
            self.episode_length = desc.episode_steps
        self.features = {
            ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(desc.action_dim,)),
            "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(desc.state_dim,)),
            "environment_state": PolicyFeature(type=FeatureType.ENV, shape=(desc.environment_state_dim,)),
        }
        self.features_map = {ACTION: ACTION, "agent_pos": OBS_STATE, "environment_state": OBS_ENV_STATE}
        for cam in desc.cameras:
            shape = (*desc.image_size, 3)
            self.features[f"pixels/{cam}"] = PolicyFeature(type=FeatureType.VISUAL, shape=shape)
            self.features_map[f"pixels/{cam}"] = image_key(cam)

    @property
    def task_options_dict(self) -> dict:
        """``task_options`` parsed; ValueError unless it is empty or a JSON object."""
        from bimanual.artifacts import TaskSpec

        return TaskSpec.parse_options(self.task_options, "env task_options")

    @property
    def package_name(self) -> str:
        return "sim_tasks"

    @property
    def gym_id(self) -> str:
        from sim_tasks import gym_id

        return gym_id(self.task)

    @property
    def gym_kwargs(self) -> dict:
        return {
            "embodiment": self.embodiment,
            "obs_type": self.obs_type,
            "cameras": self.cameras,
            "image_size": (self.image_height, self.image_width),
            "max_episode_steps": self.episode_length,
            # the task's own length too: the env truncates there, and tasks whose success needs a full
            # episode (walking) judge it by that length
            "task_options": {**self.task_options_dict, "episode_steps": self.episode_length},
        }

    def create_envs(
        self, n_envs: int, use_async_envs: bool = False
    ) -> dict[str, dict[int, gym.vector.VectorEnv]]:
        factory = functools.partial(make_sim_env, self.gym_id, self.gym_kwargs)
        if use_async_envs and n_envs > 1:
            vec = gym.vector.AsyncVectorEnv(
                [factory] * n_envs, context="forkserver", autoreset_mode=gym.vector.AutoresetMode.SAME_STEP
            )
        else:
            vec = gym.vector.SyncVectorEnv(
                [factory] * n_envs, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP
            )
        return {self.type: {0: vec}}
