"""bimanual-train: presets + command-line overrides -> lerobot's own training pipeline.

One place decides defaults (``DEFAULTS`` and ``policy_defaults`` below); a preset in
``configs/train/<task>_<policy>.yaml`` states only its differences, and ``--a.b=value`` flags (lerobot's
names) override both. The merged config is written as a YAML file and handed to lerobot's
``lerobot-train`` entry point (``--config_path``), so checkpoints, resume, logging and multi-GPU
(``accelerate launch``) behave exactly as upstream.

Observation modes:
* ``state``: ``observation.state`` + ``observation.environment_state`` (images in the dataset are not
  fed to the policy); compact model sizes that train on a CPU.
* ``pixels``: ``observation.state`` + every camera in the dataset; meant for GPUs.
"""

from __future__ import annotations

import copy
import json
import logging
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

from bimanual.constants import ACTION, OBS_ENV_STATE, OBS_IMAGES, OBS_STATE, VIDEO_BACKEND
from bimanual.paths import check_writable

POLICY_TYPES = ("act", "act_sync", "diffusion")
OBS_MODES = ("state", "pixels")
TRAIN_META_FILE = "bimanual_train.json"

#: settings every run gets unless a preset or flag says otherwise (offline-safe, CPU-friendly)
DEFAULTS: dict[str, Any] = {
    "dataset": {"video_backend": VIDEO_BACKEND},
    "policy": {"push_to_hub": False},
    "batch_size": 32,
    "num_workers": 0,
    "steps": 5000,
    "log_freq": 100,
    "save_freq": 1000,
    "env_eval_freq": 0,
    "seed": 1000,
    "wandb": {"enable": False},
}


class TrainError(Exception):
    """A bad training request (reported as a one-line error)."""


def imagenet_weights_available() -> bool:
    """True if torchvision's ResNet-18 ImageNet weights are already in the local torch cache."""
    import torch

    ckpt_dir = Path(torch.hub.get_dir()) / "checkpoints"
    return any(ckpt_dir.glob("resnet18-*.pth"))


def default_device() -> str:
    import torch

    if torch.cuda.is_available():
        return "cuda"
    if getattr(torch.backends, "mps", None) is not None and torch.backends.mps.is_available():
        return "mps"
    return "cpu"


def training_defaults(policy_type: str, obs_mode: str) -> dict[str, Any]:
    """Run-level settings by policy type and observation mode (on top of ``DEFAULTS``)."""
    if policy_type in ("act", "act_sync") and obs_mode == "state":
        # lerobot's ACT preset keeps the learning rate constant; a compact model trained from scratch
        # for a fixed budget ends closer to the demos with a cosine decay (the optimizer's lr and
        # weight decay are filled in from the policy's optimizer_lr / optimizer_weight_decay).
        return {
            "use_policy_training_preset": False,
            "optimizer": {"type": "adamw", "grad_clip_norm": 10.0},
            "scheduler": {"type": "diffuser", "name": "cosine", "num_warmup_steps": 500},
        }
    return {}


def env_normalized(policy_type: str) -> dict[str, str]:
    """lerobot's normalization mapping for a policy type, plus the environment state (as the state).

    lerobot 0.6.1's ACT and Diffusion mappings name VISUAL, STATE and ACTION only, so the environment
    state (object poses, in metres) would reach the network raw, far smaller than everything else.
    """
    import dataclasses

    from lerobot.configs.policies import PreTrainedConfig

    fields = dataclasses.fields(PreTrainedConfig.get_choice_class(policy_type))
    default = next(f for f in fields if f.name == "normalization_mapping").default_factory()
    mapping = {k: v.value for k, v in default.items()}
    mapping.setdefault("ENV", mapping["STATE"])
    return mapping


def policy_defaults(policy_type: str, obs_mode: str) -> dict[str, Any]:
    """Policy settings by type and observation mode (state mode: compact, CPU-trainable sizes)."""
    backbone = "ResNet18_Weights.IMAGENET1K_V1" if imagenet_weights_available() else None
    if policy_type in ("act", "act_sync"):
        out: dict[str, Any] = {
            "pretrained_backbone_weights": backbone,
            "chunk_size": 50,
            "n_action_steps": 50,
        }
        out["normalization_mapping"] = env_normalized(policy_type)
        if obs_mode == "state":
            # lerobot's 1e-5 is tuned for fine-tuning an ImageNet backbone; a small model from scratch
            # wants more. Sizes: ~20 steps/s at batch 32 on two CPU cores (dim 256: ~9).
            out.update(
                dim_model=128,
                dim_feedforward=512,
                n_heads=8,
                n_encoder_layers=2,
                n_decoder_layers=1,
                optimizer_lr=1e-4,
                optimizer_weight_decay=1e-4,
            )
        return out
    if policy_type == "diffusion":
        out = {
            "pretrained_backbone_weights": backbone,
            "noise_scheduler_type": "DDIM",
            "num_inference_steps": 10,
            "normalization_mapping": env_normalized(policy_type),
        }
        if obs_mode == "state":
            # lerobot's UNet is op-overhead bound on a CPU: two levels keep 10 DDIM steps near 20 ms.
            # Predicting the clean action sequence ("sample") instead of the noise ("epsilon"): with this
            # small UNet and 10 DDIM steps, epsilon prediction never learned to reach the cube (0/50
            # after 8000 steps), sample prediction reached 44/50 with the same budget.
            out.update(
                down_dims=[64, 128],
                kernel_size=5,
                diffusion_step_embed_dim=64,
                prediction_type="sample",
                optimizer_lr=5e-4,
            )
        else:
            out.update(crop_shape=None)
        return out
    raise TrainError(f"unknown policy type {policy_type!r} (known: {', '.join(POLICY_TYPES)})")


# ----- merging -----


def deep_merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``over`` on top of ``base`` (nested dicts merge; other values replace)."""
    out = copy.deepcopy(base)
    for key, val in over.items():
        if isinstance(val, dict) and isinstance(out.get(key), dict):
            out[key] = deep_merge(out[key], val)
        else:
            out[key] = copy.deepcopy(val)
    return out


def parse_overrides(args: list[str]) -> dict[str, Any]:
    """``["--policy.chunk_size=20", "--steps=10"]`` -> nested dict with YAML-typed values."""
    out: dict[str, Any] = {}
    for arg in args:
        if not arg.startswith("--") or "=" not in arg:
            raise TrainError(f"expected --key=value, got {arg!r}")
        key, _, raw = arg[2:].partition("=")
        try:
            value = yaml.safe_load(raw) if raw != "" else ""
        except yaml.YAMLError:
            value = raw
        node = out
        parts = key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise TrainError(f"conflicting overrides for {key!r}")
        node[parts[-1]] = value
    return out


def load_preset(path: Path) -> dict[str, Any]:
    try:
        data = yaml.safe_load(Path(path).read_text()) or {}
    except FileNotFoundError:
        raise TrainError(f"preset not found: {path}") from None
    except yaml.YAMLError as exc:
        raise TrainError(f"preset {path} is not valid YAML: {exc}") from None
    if not isinstance(data, dict):
        raise TrainError(f"preset {path} must be a mapping")
    return data


# ----- dataset checks -----


def dataset_info(root: Path) -> dict[str, Any]:
    info_path = Path(root) / "meta" / "info.json"
    if not info_path.is_file():
        raise TrainError(f"--dataset.root {root} is not a finalized LeRobotDataset (no meta/info.json)")
    return json.loads(info_path.read_text())


def recorded_variant(root: Path) -> tuple[str | None, dict[str, Any]]:
    """(task, task options) a dataset was recorded with by bimanual-record; (None, {}) if unknown."""
    from bimanual.recorder import read_record_meta

    meta = read_record_meta(Path(root))
    return meta.get("task"), dict(meta.get("task_options") or {})


def check_dataset_matches_task(
    info: dict[str, Any], task: str, task_options: dict[str, Any] | None = None
) -> None:
    """TrainError when the dataset's state/action/env-state features are not the task's."""
    from bimanual.features import dataset_features
    from sim_tasks.env import BimanualEnv

    try:
        env = BimanualEnv(task, obs_type="state", render_mode=None, task_options=task_options)
    except (KeyError, ValueError) as exc:
        raise TrainError(str(exc).strip("'\"")) from None
    want = dataset_features(env)
    have = info["features"]
    for key in (OBS_STATE, OBS_ENV_STATE, ACTION):
        if key not in have:
            raise TrainError(f"dataset has no {key!r} feature; was it recorded for task {task!r}?")
        if (
            tuple(have[key]["shape"]) != tuple(want[key]["shape"])
            or have[key].get("names") != want[key]["names"]
        ):
            raise TrainError(
                f"dataset feature {key!r} (shape {tuple(have[key]['shape'])}) does not match task {task!r} "
                f"(shape {tuple(want[key]['shape'])})"
            )


def input_features(info: dict[str, Any], obs_mode: str) -> dict[str, dict[str, Any]]:
    """Policy input features for an observation mode, from the dataset's features."""
    feats = info["features"]
    out = {OBS_STATE: {"type": "STATE", "shape": list(feats[OBS_STATE]["shape"])}}
    if obs_mode == "state":
        out[OBS_ENV_STATE] = {"type": "ENV", "shape": list(feats[OBS_ENV_STATE]["shape"])}
        return out
    cams = [
        k for k, f in feats.items() if k.startswith(OBS_IMAGES + ".") and f["dtype"] in ("video", "image")
    ]
    if not cams:
        raise TrainError("obs_mode 'pixels' needs a dataset with cameras (record without --cameras none)")
    for key in cams:
        h, w, c = feats[key]["shape"]
        out[key] = {"type": "VISUAL", "shape": [c, h, w]}
    return out


# ----- building the run -----


def build_config(argv: list[str]) -> tuple[dict[str, Any], dict[str, Any]]:
    """(lerobot TrainPipelineConfig as a dict, our run metadata) from bimanual-train arguments."""
    import bimanual.policies.act_sync  # noqa: F401  (registers --policy.type=act_sync)

    preset_path = None
    rest = []
    for arg in argv:
        if arg.startswith("--config="):
            preset_path = Path(arg.split("=", 1)[1])
        else:
            rest.append(arg)
    over = parse_overrides(rest)
    preset = load_preset(preset_path) if preset_path else {}
    merged_user = deep_merge(preset, over)
    task = merged_user.pop("task", None)
    obs_mode = merged_user.pop("obs_mode", "state")
    if task is None:
        raise TrainError("no task given (set task: in the preset or pass --task=NAME)")
    if obs_mode not in OBS_MODES:
        raise TrainError(f"obs_mode must be one of {', '.join(OBS_MODES)}, got {obs_mode!r}")
    policy_type = (merged_user.get("policy") or {}).get("type")
    if policy_type is None:
        raise TrainError("no policy type given (set policy.type in the preset or pass --policy.type=act)")
    ds = merged_user.get("dataset") or {}
    if not ds.get("repo_id") or not ds.get("root"):
        raise TrainError("give the dataset with --dataset.repo_id=ORG/NAME and --dataset.root=PATH")
    if not merged_user.get("output_dir"):
        raise TrainError("give --output_dir=DIR")
    out_dir = Path(merged_user["output_dir"])
    check_writable(out_dir, "--output_dir", TrainError)
    if out_dir.exists() and any(out_dir.iterdir()):
        raise TrainError(
            f"--output_dir {out_dir} already exists and is not empty (use --resume to continue it)"
        )
    base = deep_merge(
        deep_merge(DEFAULTS, training_defaults(policy_type, obs_mode)),
        {"policy": {**policy_defaults(policy_type, obs_mode), "device": default_device()}},
    )
    cfg = deep_merge(base, merged_user)
    if not cfg.get("use_policy_training_preset", True) and isinstance(cfg.get("optimizer"), dict):
        opt = cfg["optimizer"]
        for key, policy_key in (("lr", "optimizer_lr"), ("weight_decay", "optimizer_weight_decay")):
            if key not in opt and policy_key in cfg["policy"]:
                opt[key] = cfg["policy"][policy_key]
    info = dataset_info(Path(ds["root"]))
    recorded_task, task_options = recorded_variant(Path(ds["root"]))
    if recorded_task is not None and recorded_task != task:
        raise TrainError(f"dataset {ds['root']} holds {recorded_task!r} demos, not {task!r}")
    check_dataset_matches_task(info, task, task_options)
    cfg["policy"]["input_features"] = input_features(info, obs_mode)
    cfg["policy"]["output_features"] = {
        ACTION: {"type": "ACTION", "shape": list(info["features"][ACTION]["shape"])}
    }
    cfg["dataset"]["root"] = str(cfg["dataset"]["root"])
    cfg["output_dir"] = str(out_dir)
    if cfg.get("env_eval_freq", 0) > 0 and "env" not in cfg:
        cfg["env"] = env_section(task, obs_mode, info, task_options)
    meta = {
        "task": task,
        "obs_mode": obs_mode,
        "policy_type": policy_type,
        "dataset_repo_id": ds["repo_id"],
        "dataset_root": str(ds["root"]),
        "task_options": task_options,
        "demos": int(info["total_episodes"]),
        "frames": int(info["total_frames"]),
    }
    return cfg, meta


def env_section(
    task: str, obs_mode: str, info: dict[str, Any], task_options: dict[str, Any] | None = None
) -> dict[str, Any]:
    """The lerobot env config (``--env.type=bimanual``) that matches a run's observation mode."""
    env: dict[str, Any] = {"type": "bimanual", "task": task, "obs_type": "state"}
    if task_options:
        env["task_options"] = json.dumps(task_options, sort_keys=True)
    if obs_mode == "pixels":
        cams = [k.split(".", 2)[2] for k in info["features"] if k.startswith(OBS_IMAGES + ".")]
        h, w, _ = info["features"][f"{OBS_IMAGES}.{cams[0]}"]["shape"]
        env.update(obs_type="pixels_agent_pos", cameras=",".join(cams), image_height=h, image_width=w)
    return env


class _LossOnProgressBar(logging.Filter):
    """Puts the latest training loss on lerobot's own tqdm bar (it shows ETA but not the loss)."""

    def filter(self, record: logging.LogRecord) -> bool:
        loss = getattr(getattr(record.msg, "loss", None), "avg", None)
        if loss is not None:
            from tqdm import tqdm

            for bar in list(getattr(tqdm, "_instances", [])):
                if getattr(bar, "desc", "") == "Training":
                    bar.set_postfix(loss=f"{loss:.4f}", refresh=True)
        return True


def run_lerobot_train(args: list[str]) -> None:
    """Call lerobot's ``lerobot-train`` main with ``args`` as its command line."""
    from lerobot.scripts import lerobot_train

    import bimanual.policies.act_sync  # noqa: F401  (registers --policy.type=act_sync)
    from bimanual.frame_cache import wrap_dataset_factory

    argv = sys.argv
    # Workaround: lerobot 0.6.1 serves frames at 3-7 ms each (and decodes videos a state policy never
    # reads); state-only policies train from an in-memory copy of the numeric columns instead. The same
    # wrapper floors near-zero normalization spreads before lerobot builds its normalizers.
    make_datasets = lerobot_train.make_train_eval_datasets
    lerobot_train.make_train_eval_datasets = wrap_dataset_factory(make_datasets)
    sys.argv = ["lerobot-train", *args]
    # A logger-level filter: lerobot's init_logging() replaces the root handlers, not the logger's filters.
    loss_filter = _LossOnProgressBar()
    root_logger = logging.getLogger()
    root_logger.addFilter(loss_filter)
    try:
        lerobot_train.main()
    finally:
        sys.argv = argv
        lerobot_train.make_train_eval_datasets = make_datasets
        root_logger.removeFilter(loss_filter)


def train(argv: list[str]) -> Path:
    """Run one training (or resume one with ``--resume --output_dir=DIR``); returns the output dir."""
    if "--resume" in argv or "--resume=true" in argv:
        rest = [a for a in argv if a not in ("--resume", "--resume=true")]
        over = parse_overrides(rest)
        out_dir = Path(over.pop("output_dir", "") or "")
        if not str(out_dir):
            raise TrainError("--resume needs --output_dir=DIR of the run to continue")
        ckpt_cfg = out_dir / "checkpoints" / "last" / "pretrained_model" / "train_config.json"
        if not ckpt_cfg.is_file():
            raise TrainError(f"no checkpoint to resume in {out_dir} (missing {ckpt_cfg})")
        extra = [a for a in rest if not a.startswith("--output_dir=")]
        start = time.monotonic()
        run_lerobot_train([f"--config_path={ckpt_cfg}", "--resume=true", *extra])
        _update_train_meta(out_dir, time.monotonic() - start)
        return out_dir
    cfg, meta = build_config(argv)
    out_dir = Path(cfg["output_dir"])
    with tempfile.TemporaryDirectory(prefix="bimanual-train-") as tmp:
        cfg_path = Path(tmp) / "train_config.yaml"
        cfg_path.write_text(yaml.safe_dump(cfg, sort_keys=False))
        start = time.monotonic()
        run_lerobot_train([f"--config_path={cfg_path}"])
        elapsed = time.monotonic() - start
    meta.update(train_time_s=elapsed, steps=int(cfg["steps"]), batch_size=int(cfg["batch_size"]))
    (out_dir / TRAIN_META_FILE).write_text(json.dumps(meta, indent=1))
    return out_dir


def _update_train_meta(out_dir: Path, elapsed: float) -> None:
    path = out_dir / TRAIN_META_FILE
    if path.is_file():
        meta = json.loads(path.read_text())
        meta["train_time_s"] = float(meta.get("train_time_s", 0.0)) + elapsed
        path.write_text(json.dumps(meta, indent=1))


def checkpoint_dir(path: Path) -> Path:
    """The ``pretrained_model`` directory for a run dir, a checkpoint dir, or the model dir itself."""
    path = Path(path)
    for cand in (path, path / "pretrained_model", path / "checkpoints" / "last" / "pretrained_model"):
        if (cand / "config.json").is_file() and (cand / "model.safetensors").is_file():
            return cand
    raise FileNotFoundError(f"no checkpoint (config.json + model.safetensors) at {path}")


def run_meta_for_checkpoint(ckpt: Path) -> dict[str, Any]:
    """Our training metadata for a checkpoint (empty if it was trained elsewhere)."""
    for cand in (ckpt.parent.parent.parent, ckpt.parent.parent, ckpt.parent):
        if (cand / TRAIN_META_FILE).is_file():
            return json.loads((cand / TRAIN_META_FILE).read_text())
    return {}


os.environ.setdefault("HF_DATASETS_DISABLE_PROGRESS_BARS", "1")
