"""LeRobotDataset feature specs derived from a sim_tasks env."""

from __future__ import annotations

from typing import Any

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


def comparable(features: dict[str, dict[str, Any]]) -> dict[str, tuple]:
    """The part of a feature dict that must match for two datasets to be merged (dtype, shape, names)."""
    out = {}
    for key, ft in features.items():
        if key in ("timestamp", "frame_index", "episode_index", "index", "task_index"):
            continue
        names = ft.get("names")
        out[key] = (ft["dtype"], tuple(ft["shape"]), tuple(names) if isinstance(names, list) else names)
    return out
