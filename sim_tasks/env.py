"""The gymnasium env shared by every task: an embodiment plugin in a task scene, stepped at the control rate.

Observation (a ``spaces.Dict``):

| key                 | shape / dtype              | present for obs_type            |
|---------------------|----------------------------|---------------------------------|
| ``agent_pos``         | (len(state_names),) float32 | always                         |
| ``environment_state`` | (len(env state names),) float32 | always                     |
| ``pixels``            | {camera: (H, W, 3) uint8}   | ``pixels_agent_pos``           |

Action: absolute targets as the embodiment defines them (``embodiment.action_names``); values are
clipped to the action space; NaN or inf raises ``ValueError``.

``info`` after every step: ``is_success``, the task's metrics, ``reward_terms``, ``failure_tags`` (all
three from one ``task.step_result`` per step), ``physics_unstable`` and ``task_description``. A physics
blow-up (non-finite state, runaway velocity, or MuJoCo's bad-acceleration warning) restores the last good
state, ends the episode (``terminated=True``) and sets ``info["physics_unstable"] = True`` with a reason.
Once the task's ``episode_failed()`` is True the episode ends too (``terminated=True``; a fallen humanoid).

``describe(task, ...)`` returns what such an env looks like (names and sizes of the action, state and
environment state, control rate, episode length, cameras) without compiling or binding a model, for
configs that only need shapes (the lerobot env config).
"""

from __future__ import annotations

import functools
import json
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from sim_tasks.assets import asset_path
from sim_tasks.embodiments.base import Embodiment
from sim_tasks.registry import EMBODIMENTS, TASKS
from sim_tasks.rendering import CameraRenderer
from sim_tasks.tasks.base import StepResult, Task

OBS_TYPES = ("state", "pixels_agent_pos")
#: joint speeds above this (rad/s or m/s) count as a blow-up
MAX_QVEL = 200.0


def parse_image_size(value: str | Sequence[int]) -> tuple[int, int]:
    """``"240x320"`` or ``(240, 320)`` -> (height, width); raises ValueError otherwise."""
    if isinstance(value, str):
        parts = value.lower().split("x")
        if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
            raise ValueError(f"image size must look like HxW with two positive integers, got {value!r}")
        value = [int(p) for p in parts]
    size = [int(v) for v in value]
    if len(size) != 2 or min(size) <= 0 or any(int(v) != v for v in value):
        raise ValueError(f"image size must be two positive integers (H, W), got {value!r}")
    return size[0], size[1]


def parse_cameras(value: str | Sequence[str] | None) -> tuple[str, ...]:
    """``"top,left_wrist"`` / ``("top",)`` / ``"none"`` / None -> a tuple of camera names."""
    if value is None:
        return ()
    if isinstance(value, str):
        value = [] if value.strip().lower() in ("", "none") else value.split(",")
    cams = tuple(c.strip() for c in value if c.strip())
    if len(set(cams)) != len(cams):
        raise ValueError(f"camera listed twice: {','.join(cams)}")
    return cams


def _make_task(task: str, task_options: dict[str, Any] | None) -> Task:
    """The registered task ``task`` with its config overridden by ``task_options`` (JSON-serializable)."""
    task_cls: type[Task] = TASKS.get(task)
    options = dict(task_options or {})
    json.dumps(options)  # options must be serializable (they travel to worker processes and configs)
    for key, val in list(options.items()):
        if isinstance(val, list):
            options[key] = tuple(val)
    return task_cls(**options)


def _embodiment_name(task: str, task_cls: type[Task], embodiment: str | None) -> str:
    name = embodiment or task_cls.supported_embodiments[0]
    if name not in task_cls.supported_embodiments:
        raise ValueError(
            f"task {task!r} does not support embodiment {name!r} "
            f"(supported: {', '.join(task_cls.supported_embodiments)})"
        )
    return name


def _scene_spec(task: Task, embodiment: Embodiment) -> mujoco.MjSpec:
    """The task's scene with the task's and the robot's edits, not compiled."""
    spec = mujoco.MjSpec.from_file(str(asset_path(task.scene_file)))
    task.build(spec)
    embodiment.build(spec)
    return spec


def _control_period(control_hz: int, timestep: float) -> tuple[int, float]:
    """(physics substeps per control step, the control period they make, s)."""
    n_substeps = max(1, round(1.0 / control_hz / timestep))
    return n_substeps, n_substeps * timestep


def _select_cameras(
    obs_type: str, cameras: str | Sequence[str] | None, available: Sequence[str]
) -> tuple[str, ...]:
    """The observed cameras (none for ``state``); ValueError for an unknown one or none with pixels."""
    chosen = parse_cameras(cameras) if obs_type == "pixels_agent_pos" else ()
    unknown = [c for c in chosen if c not in available]
    if unknown:
        raise ValueError(f"unknown camera(s) {', '.join(unknown)} (available: {', '.join(available)})")
    if obs_type == "pixels_agent_pos" and not chosen:
        raise ValueError("obs_type 'pixels_agent_pos' needs at least one camera")
    return chosen


@dataclass(frozen=True)
class _Declared:
    """The part of a description fixed by (task, embodiment, options): what ``_declared`` caches."""

    gym_id: str
    #: the language instruction (the env's ``task_description``)
    description: str
    action_names: tuple[str, ...]
    state_names: tuple[str, ...]
    environment_state_names: tuple[str, ...]
    n_substeps: int
    #: seconds per control step (the env's ``control_dt``)
    control_dt: float
    episode_steps: int
    #: every camera of the scene and of the robot
    available_cameras: tuple[str, ...]


@dataclass(frozen=True)
class EnvDescription(_Declared):
    """What a ``BimanualEnv`` of these arguments looks like, from ``describe`` (no env built).

    Sizes equal the env's spaces: ``action_space.shape == (action_dim,)``, ``agent_pos`` has
    ``state_dim`` values, ``environment_state`` ``environment_state_dim``, and every camera in
    ``cameras`` gives an ``image_size + (3,)`` uint8 image.
    """

    task: str
    embodiment: str
    #: the task options as given (overrides of the task config)
    task_options: dict[str, Any]
    obs_type: str
    #: the cameras observed (empty for ``state``)
    cameras: tuple[str, ...]
    image_size: tuple[int, int]

    @property
    def action_dim(self) -> int:
        return len(self.action_names)

    @property
    def state_dim(self) -> int:
        return len(self.state_names)

    @property
    def environment_state_dim(self) -> int:
        return len(self.environment_state_names)

    @property
    def fps(self) -> int:
        """Control steps per second, rounded (the env's ``metadata["render_fps"]``)."""
        return round(1.0 / self.control_dt)


@functools.lru_cache(maxsize=256)
def _declared(task: str, embodiment: str, options_json: str) -> _Declared:
    """Read from the task config and the class declarations plus the uncompiled scene (for its cameras
    and physics step); cached per (task, embodiment, options) in this process, since a config parse may
    ask many times."""
    from sim_tasks import gym_id

    task_obj = _make_task(task, json.loads(options_json))
    emb = EMBODIMENTS.get(embodiment)()
    spec = _scene_spec(task_obj, emb)
    n_substeps, control_dt = _control_period(task_obj.config.control_hz, spec.option.timestep)
    try:
        names = (
            tuple(emb.action_names),
            tuple(emb.state_names),
            tuple(task_obj.environment_state_names),
        )
        cams = tuple(c.name for c in spec.cameras)
    except (AttributeError, KeyError):
        # a plugin whose names are only known once bound to a compiled model: build one env (cached)
        options = json.loads(options_json)
        env = BimanualEnv(task, embodiment=embodiment, render_mode=None, task_options=options)
        names = (
            tuple(env.embodiment.action_names),
            tuple(env.embodiment.state_names),
            tuple(env.task.environment_state_names),
        )
        cams, n_substeps, control_dt = env.available_cameras, env.n_substeps, env.control_dt
        env.close()
    steps = task_obj.config.episode_steps
    return _Declared(gym_id(task), task_obj.description, *names, n_substeps, control_dt, steps, cams)


def describe(
    task: str,
    embodiment: str | None = None,
    task_options: dict[str, Any] | None = None,
    obs_type: str = "state",
    cameras: str | Sequence[str] | None = ("top",),
    image_size: str | Sequence[int] = (240, 320),
) -> EnvDescription:
    """What ``BimanualEnv(task, embodiment, obs_type, cameras, image_size, task_options=...)`` would look
    like, without compiling the scene or binding the task (milliseconds instead of a model build and,
    for pour, settling its water); the same arguments raise the same errors as the env.

    Sizes come from the embodiment's and task's name declarations and the task config; the cameras and
    the physics step from the scene spec after the task's and robot's ``build`` (not compiled). A plugin
    whose names need a bound model gets one env built instead. Results are cached per (task, embodiment,
    options) in this process.
    """
    if obs_type not in OBS_TYPES:
        raise ValueError(f"obs_type must be one of {', '.join(OBS_TYPES)}, got {obs_type!r}")
    task_cls: type[Task] = TASKS.get(task)
    options = dict(task_options or {})
    options_json = json.dumps(options, sort_keys=True)  # serializable, as the env requires
    emb_name = _embodiment_name(task, task_cls, embodiment)
    d = _declared(task, emb_name, options_json)
    size = parse_image_size(image_size)
    chosen = _select_cameras(obs_type, cameras, d.available_cameras)
    return EnvDescription(
        **vars(d),
        task=task,
        embodiment=emb_name,
        task_options=options,
        obs_type=obs_type,
        cameras=chosen,
        image_size=size,
    )


class BimanualEnv(gym.Env):
    """A task (``sim_tasks.tasks``) performed by an embodiment (``sim_tasks.embodiments``).

    Args:
        task: registered task name (e.g. ``"cube_transfer"``).
        embodiment: registered embodiment name; defaults to the task's first supported one.
        obs_type: ``"state"`` (no rendering) or ``"pixels_agent_pos"``.
        cameras: cameras to render for ``pixels_agent_pos`` (names or a comma string).
        image_size: (H, W) of every camera image.
        render_mode: ``"rgb_array"`` (``render()`` returns the first camera, or ``top``) or None.
        task_options: overrides of the task's config fields (JSON-serializable).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        task: str,
        embodiment: str | None = None,
        obs_type: str = "state",
        cameras: str | Sequence[str] | None = ("top",),
        image_size: str | Sequence[int] = (240, 320),
        render_mode: str | None = "rgb_array",
        task_options: dict[str, Any] | None = None,
    ) -> None:
        super().__init__()
        if obs_type not in OBS_TYPES:
            raise ValueError(f"obs_type must be one of {', '.join(OBS_TYPES)}, got {obs_type!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be 'rgb_array' or None, got {render_mode!r}")
        self.task: Task = _make_task(task, task_options)
        emb_name = _embodiment_name(task, type(self.task), embodiment)
        self.embodiment: Embodiment = EMBODIMENTS.get(emb_name)()

        self.model = _scene_spec(self.task, self.embodiment).compile()
        self.data = mujoco.MjData(self.model)
        self.embodiment.bind(self.model)
        self.task.bind(self.model, self.embodiment)

        hz, timestep = self.task.config.control_hz, self.model.opt.timestep
        self.n_substeps, self.control_dt = _control_period(hz, timestep)
        self._max_episode_steps = self.task.config.episode_steps
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.control_dt)}

        self.obs_type = obs_type
        self.image_size = parse_image_size(image_size)
        self.available_cameras = tuple(self.model.camera(i).name for i in range(self.model.ncam))
        self.cameras = _select_cameras(obs_type, cameras, self.available_cameras)
        self.render_mode = render_mode
        self._renderer: CameraRenderer | None = None

        low, high = self.embodiment.action_bounds()
        self.action_space = spaces.Box(low=low, high=high, dtype=np.float32)
        n_state = len(self.embodiment.state_names)
        n_env = len(self.task.environment_state_names)
        obs_spaces: dict[str, spaces.Space] = {
            "agent_pos": spaces.Box(-np.inf, np.inf, shape=(n_state,), dtype=np.float32),
            "environment_state": spaces.Box(-np.inf, np.inf, shape=(n_env,), dtype=np.float32),
        }
        if self.cameras:
            h, w = self.image_size
            obs_spaces["pixels"] = spaces.Dict(
                {c: spaces.Box(0, 255, shape=(h, w, 3), dtype=np.uint8) for c in self.cameras}
            )
        self.observation_space = spaces.Dict(obs_spaces)
        self.task_description = self.task.description
        self._step_count = 0
        self._state_spec = mujoco.mjtState.mjSTATE_INTEGRATION
        self._last_good = np.empty(mujoco.mj_stateSize(self.model, self._state_spec))

    @property
    def episode_steps(self) -> int:
        """Control steps after which an episode is truncated (the task config's ``episode_steps``)."""
        return self._max_episode_steps

    # ----- gymnasium API -----
    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        super().reset(seed=seed)
        rng = self.np_random
        mujoco.mj_resetData(self.model, self.data)
        self.embodiment.reset(self.model, self.data, rng)
        self.task.clear_failure_tags()
        self.task.initialize_episode(self.model, self.data, rng)
        mujoco.mj_forward(self.model, self.data)
        self._step_count = 0
        info = self._info(self.task.step_result(self.model, self.data), physics_unstable=False)
        return self._observation(), info

    def step(self, action: np.ndarray) -> tuple[dict, float, bool, bool, dict]:
        action = np.asarray(action, dtype=np.float64)
        if action.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {action.shape}")
        if not np.all(np.isfinite(action)):
            bad = np.flatnonzero(~np.isfinite(action)).tolist()
            raise ValueError(f"action contains NaN or inf at indices {bad}")
        action = np.clip(action, self.action_space.low, self.action_space.high)
        mujoco.mj_getState(self.model, self.data, self._last_good, self._state_spec)
        warnings_before = int(self.data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number)
        self.embodiment.apply_action(self.model, self.data, action)
        mujoco.mj_step(self.model, self.data, nstep=self.n_substeps)
        self._step_count += 1

        reason = self._instability(warnings_before)
        if reason:
            mujoco.mj_setState(self.model, self.data, self._last_good, self._state_spec)
            mujoco.mj_forward(self.model, self.data)
            info = self._info(self.task.step_result(self.model, self.data), physics_unstable=True)
            info["physics_error"] = reason
            return self._observation(), 0.0, True, False, info

        self.task.after_step(self.model, self.data)
        result = self.task.step_result(self.model, self.data)
        reward = float(sum(result.reward_terms.values()))
        info = self._info(result, physics_unstable=False)
        terminated = bool(info["is_success"] and self.task.config.terminate_on_success)
        # a task that can fail irrecoverably (a humanoid falling) ends the episode
        terminated = terminated or bool(self.task.episode_failed())
        truncated = self._step_count >= self._max_episode_steps
        return self._observation(), reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            return None
        camera = self.cameras[0] if self.cameras else ("top" if "top" in self.available_cameras else None)
        if camera is None:
            camera = self.available_cameras[0]
        return self._get_renderer().render(self.data, camera)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ----- state save / restore -----
    def get_state(self) -> dict[str, Any]:
        """Full simulator state plus the task's episode variables."""
        state = np.empty(mujoco.mj_stateSize(self.model, self._state_spec))
        mujoco.mj_getState(self.model, self.data, state, self._state_spec)
        return {"physics": state, "task": self.task.get_state(), "step": self._step_count}

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore what ``get_state`` returned."""
        mujoco.mj_setState(self.model, self.data, np.asarray(state["physics"]), self._state_spec)
        mujoco.mj_forward(self.model, self.data)
        self.task.set_state(state["task"])
        self._step_count = int(state["step"])

    # ----- helpers -----
    def _get_renderer(self) -> CameraRenderer:
        if self._renderer is None:
            self._renderer = CameraRenderer(self.model, *self.image_size)
        return self._renderer

    def _instability(self, warnings_before: int) -> str | None:
        d = self.data
        if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
            return "non-finite simulator state"
        if int(d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number) > warnings_before:
            return "MuJoCo reported a bad acceleration (simulation diverged)"
        vmax = float(np.max(np.abs(d.qvel))) if d.qvel.size else 0.0
        if vmax > MAX_QVEL:
            return f"runaway velocity {vmax:.1f} > {MAX_QVEL}"
        return None

    def _observation(self) -> dict[str, Any]:
        obs: dict[str, Any] = {
            "agent_pos": self.embodiment.observe(self.model, self.data),
            "environment_state": self.task.environment_state(self.model, self.data),
        }
        if self.cameras:
            r = self._get_renderer()
            obs["pixels"] = {c: r.render(self.data, c) for c in self.cameras}
        return obs

    def _info(self, result: StepResult, physics_unstable: bool) -> dict[str, Any]:
        return {
            **result.metrics,
            "is_success": result.success and not physics_unstable,
            "reward_terms": result.reward_terms,
            "failure_tags": result.failure_tags,
            "physics_unstable": physics_unstable,
            "task_description": self.task_description,
        }
