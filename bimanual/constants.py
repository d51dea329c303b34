"""Feature keys, seed ranges and other names shared across the toolkit (the one place they are spelled)."""

from __future__ import annotations

OBS_STATE = "observation.state"
OBS_ENV_STATE = "observation.environment_state"
OBS_IMAGES = "observation.images"
ACTION = "action"
REWARD = "next.reward"
SUCCESS = "next.success"
EPISODE_SEED = "episode_seed"

#: recording seeds live in [0, EVAL_SEED_START); evaluation seeds start at EVAL_SEED_START
EVAL_SEED_START = 1_000_000

#: decoder that works without system FFmpeg libraries (torchcodec needs them)
VIDEO_BACKEND = "pyav"

#: default local dataset root (relative to the working directory)
DEFAULT_DATASETS_DIR = "datasets"

#: our bookkeeping file inside a dataset's meta/ (recording seeds and merged shards)
RECORD_META_FILE = "bimanual_record.json"


def image_key(camera: str) -> str:
    """Dataset feature key of a camera, e.g. ``top`` -> ``observation.images.top``."""
    return f"{OBS_IMAGES}.{camera}"
