"""LeRobotDataset feature specs derived from a sim_tasks env."""

from __future__ import annotations

from typing import Any

import numpy as np

from bimanual.constants import (
    ACTION,
    DAGGER_ROUND,
    EPISODE_SEED,
    OBS_ENV_STATE,
    OBS_STATE,
    REWARD,
    SUCCESS,
    image_key,
)
from sim_tasks.env import BimanualEnv


def dataset_features(env: BimanualEnv, dagger_round: bool = True) -> dict[str, dict[str, Any]]:
    """Features for ``LeRobotDataset.create``: state, env state, action, videos, reward, success, seed,
    and (``dagger_round``) the episode's DAgger round (0 for expert demos; a dataset recorded before the
    feature existed has none, and appending to it leaves it out)."""
    emb, task = env.embodiment, env.task
    features: dict[str, dict[str, Any]] = {
        OBS_STATE: {"dtype": "float32", "shape": (len(emb.state_names),), "names": list(emb.state_names)},
        OBS_ENV_STATE: {
            "dtype": "float32",
            "shape": (len(task.environment_state_names),),
            "names": list(task.environment_state_names),
        },
        ACTION: {"dtype": "float32", "shape": (len(emb.action_names),), "names": list(emb.action_names)},
    }
    h, w = env.image_size
    for cam in env.cameras:
        features[image_key(cam)] = {
            "dtype": "video",
            "shape": (h, w, 3),
            "names": ["height", "width", "channels"],
        }
    features[REWARD] = {"dtype": "float32", "shape": (1,), "names": None}
    features[SUCCESS] = {"dtype": "bool", "shape": (1,), "names": None}
    features[EPISODE_SEED] = {"dtype": "int64", "shape": (1,), "names": None}
    if dagger_round:
        features[DAGGER_ROUND] = {"dtype": "int64", "shape": (1,), "names": None}
    return features


def dataset_frame(
    env: BimanualEnv,
    obs: dict[str, Any],
    action: np.ndarray,
    reward: float,
    success: bool,
    seed: int,
    dagger_round: int | None,
) -> dict[str, Any]:
    """One ``add_frame`` row of the features above: the observation ``obs`` that the recorded ``action``
    answers, the step's reward and success, the episode seed and (not None) its DAgger round."""
    frame = {
        OBS_STATE: obs["agent_pos"],
        OBS_ENV_STATE: obs["environment_state"],
        ACTION: np.asarray(action, dtype=np.float32),
        REWARD: np.array([reward], dtype=np.float32),
        SUCCESS: np.array([success]),
        EPISODE_SEED: np.array([seed], dtype=np.int64),
        "task": env.task_description,
    }
    if dagger_round is not None:
        frame[DAGGER_ROUND] = np.array([dagger_round], dtype=np.int64)
    for cam in env.cameras:
        frame[image_key(cam)] = obs["pixels"][cam]
    return frame


def comparable(features: dict[str, dict[str, Any]]) -> dict[str, tuple]:
    """The part of a feature dict that must match for two datasets to be merged (dtype, shape, names)."""
    out = {}
    for key, ft in features.items():
        if key in ("timestamp", "frame_index", "episode_index", "index", "task_index"):
            continue
        names = ft.get("names")
        out[key] = (ft["dtype"], tuple(ft["shape"]), tuple(names) if isinstance(names, list) else names)
    return out
