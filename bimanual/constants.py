"""Feature keys, seed ranges and other names shared across the toolkit (the one place they are spelled)."""

from __future__ import annotations

OBS_STATE = "observation.state"
OBS_ENV_STATE = "observation.environment_state"
OBS_IMAGES = "observation.images"
ACTION = "action"
REWARD = "next.reward"
SUCCESS = "next.success"
EPISODE_SEED = "episode_seed"
#: per-frame DAgger round of an episode: 0 for expert demos, K for those bimanual-dagger added in round K
DAGGER_ROUND = "dagger_round"

#: recording seeds live in [0, EVAL_SEED_START); evaluation seeds start at EVAL_SEED_START
EVAL_SEED_START = 1_000_000
#: validation seeds (choosing between checkpoints), apart from the evaluation seeds and from DAgger's rollout
#: seeds (2,000,000 + round x 10,000, rounds up to 200)
VALIDATION_SEED_START = 5_000_000

#: decoder that works without system FFmpeg libraries (torchcodec needs them)
VIDEO_BACKEND = "pyav"

#: default local dataset root (relative to the working directory)
DEFAULT_DATASETS_DIR = "datasets"

#: our bookkeeping file inside a dataset's meta/ (recording seeds and merged shards)
RECORD_META_FILE = "bimanual_record.json"
#: bimanual-train's run metadata, in the run's output dir
TRAIN_META_FILE = "bimanual_train.json"
#: bimanual-train's loss log, in the run's output dir: one JSON object per logged step ("step", "loss", ...)
TRAIN_LOG_FILE = "train_log.jsonl"
#: bimanual-eval's result, in the eval's output dir
EVAL_INFO_FILE = "eval_info.json"

#: lerobot's checkpoint layout: RUN/checkpoints/<NNNNNN or last>/pretrained_model
CHECKPOINTS_DIR = "checkpoints"
LAST_CHECKPOINT = "last"
PRETRAINED_MODEL_DIR = "pretrained_model"


def image_key(camera: str) -> str:
    """Dataset feature key of a camera, e.g. ``top`` -> ``observation.images.top``."""
    return f"{OBS_IMAGES}.{camera}"


def camera_of(key: str) -> str | None:
    """The camera of an image feature key (``observation.images.top`` -> ``top``); None for other keys."""
    prefix = OBS_IMAGES + "."
    return key[len(prefix) :] if key.startswith(prefix) and len(key) > len(prefix) else None
