"""The gymnasium env shared by every task: an embodiment plugin in a task scene, stepped at the control rate.

Observation (a ``spaces.Dict``):

| key                 | shape / dtype              | present for obs_type            |
|---------------------|----------------------------|---------------------------------|
| ``agent_pos``         | (len(state_names),) float32 | always                         |
| ``environment_state`` | (len(env state names),) float32 | always                     |
| ``pixels``            | {camera: (H, W, 3) uint8}   | ``pixels_agent_pos``           |

Action: absolute targets as the embodiment defines them (``embodiment.action_names``); values are
clipped to the action space; NaN or inf raises ``ValueError``.

``info`` after every step: ``is_success``, the task's metrics (``task.evaluate``), ``reward_terms``,
``failure_tags``, ``physics_unstable`` and ``task_description``. A physics blow-up (non-finite state,
runaway velocity, or MuJoCo's bad-acceleration warning) restores the last good state, ends the
episode (``terminated=True``) and sets ``info["physics_unstable"] = True`` with a reason. Once the
task's ``episode_failed()`` is True the episode ends too (``terminated=True``; a fallen humanoid).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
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
        task_cls: type[Task] = TASKS.get(task)
        options = dict(task_options or {})
        json.dumps(options)  # options must be serializable (they travel to worker processes and configs)
        for key, val in list(options.items()):
            if isinstance(val, list):
                options[key] = tuple(val)
        self.task: Task = task_cls(**options)
        emb_name = embodiment or task_cls.supported_embodiments[0]
        if emb_name not in task_cls.supported_embodiments:
            raise ValueError(
                f"task {task!r} does not support embodiment {emb_name!r} "
                f"(supported: {', '.join(task_cls.supported_embodiments)})"
            )
        self.embodiment: Embodiment = EMBODIMENTS.get(emb_name)()

        spec = mujoco.MjSpec.from_file(str(asset_path(task_cls.scene_file)))
        self.task.build(spec)
        self.embodiment.build(spec)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self.embodiment.bind(self.model)
        self.task.bind(self.model, self.embodiment)

        control_dt = 1.0 / self.task.config.control_hz
        self.n_substeps = max(1, round(control_dt / self.model.opt.timestep))
        self.control_dt = self.n_substeps * self.model.opt.timestep
        self._max_episode_steps = self.task.config.episode_steps
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.control_dt)}

        self.obs_type = obs_type
        self.image_size = parse_image_size(image_size)
        all_cams = [self.model.camera(i).name for i in range(self.model.ncam)]
        self.available_cameras = tuple(all_cams)
        self.cameras = parse_cameras(cameras) if obs_type == "pixels_agent_pos" else ()
        unknown = [c for c in self.cameras if c not in all_cams]
        if unknown:
            raise ValueError(f"unknown camera(s) {', '.join(unknown)} (available: {', '.join(all_cams)})")
        if obs_type == "pixels_agent_pos" and not self.cameras:
            raise ValueError("obs_type 'pixels_agent_pos' needs at least one camera")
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
