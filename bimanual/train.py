"""bimanual-train: presets + command-line overrides -> lerobot's own training pipeline.

One place decides defaults (``DEFAULTS`` and ``policy_defaults`` below); a preset in
``configs/train/<task>_<policy>.yaml`` states only its differences, and ``--a.b=value`` flags (lerobot's
names) override both. The merged config is decoded into lerobot's ``TrainPipelineConfig`` and handed to
lerobot's ``train`` function, so checkpoints, resume, logging and multi-GPU (``accelerate launch``)
behave exactly as upstream.

Observation modes:
* ``state``: ``observation.state`` + ``observation.environment_state`` (images in the dataset are not
  fed to the policy); compact model sizes that train on a CPU.
* ``pixels``: ``observation.state`` + every camera in the dataset; meant for GPUs.

The run's ``bimanual_train.json`` (``bimanual.artifacts.TrainMeta``: task spec with the dataset's
embodiment, observation mode, dataset) is written when training starts, resumed runs included, and
its train time is brought up to date when a run ends.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import io
import json
import logging
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import yaml

from bimanual.artifacts import (
    ArtifactError,
    CameraSetup,
    Checkpoint,
    RecordMeta,
    TaskSpec,
    TrainMeta,
    read_dataset_info,
    verify_dataset,
)
from bimanual.constants import ACTION, OBS_ENV_STATE, OBS_STATE, TRAIN_LOG_FILE, VIDEO_BACKEND
from bimanual.errors import StageError
from bimanual.paths import check_writable
from bimanual.runtime import best_device, set_torch_threads

POLICY_TYPES = ("act", "act_sync", "diffusion", "closed_loop", "hierarchical", "moe")
OBS_MODES = ("state", "pixels")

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


class TrainError(StageError):
    """A bad training request (reported as a one-line error)."""


def imagenet_weights_available() -> bool:
    """True if torchvision's ResNet-18 ImageNet weights are already in the local torch cache."""
    import torch

    ckpt_dir = Path(torch.hub.get_dir()) / "checkpoints"
    return any(ckpt_dir.glob("resnet18-*.pth"))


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
    if policy_type in ("closed_loop", "hierarchical", "moe"):
        return {}  # their defaults live in the plugins' configs (bimanual/policies/)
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


def dataset_info(root: Path, verify: bool = True) -> dict[str, Any]:
    """The dataset's ``meta/info.json``, with ``verify`` after checking every file it points at (TrainError
    naming a missing or damaged one)."""
    try:
        return verify_dataset(Path(root)) if verify else read_dataset_info(Path(root))
    except ArtifactError as exc:
        raise TrainError(f"--dataset.root {exc}" if "is not a finalized" in str(exc) else str(exc)) from None


def recorded_spec(root: Path, task: str, embodiment: str | None = None) -> TaskSpec:
    """The task spec a dataset was recorded with: its task options and embodiment from
    ``meta/bimanual_record.json`` (no file: no options, the task's default embodiment, or ``embodiment``)."""
    try:
        meta = RecordMeta.read(Path(root))
        recorded = meta.task_spec
    except ArtifactError as exc:
        raise TrainError(str(exc)) from None
    if recorded is not None and recorded.name != task:
        raise TrainError(f"dataset {root} holds {recorded.name!r} demos, not {task!r}")
    if recorded is not None and embodiment is not None and meta.embodiment not in (None, embodiment):
        raise TrainError(
            f"dataset {root} was recorded with embodiment {meta.embodiment!r}, not {embodiment!r}"
        )
    try:
        return TaskSpec.resolve(
            task,
            embodiment or (recorded.embodiment if recorded else None),
            recorded.options if recorded else {},
        )
    except ArtifactError as exc:
        raise TrainError(str(exc)) from None


def hierarchical_names(spec: TaskSpec, info: dict[str, Any]) -> dict[str, Any]:
    """The name lists a ``hierarchical`` policy splits its inputs and actions by: the dataset's names, the
    robot's ``legs`` action group and the task's locomotion block (TrainError for a task without legs)."""
    from sim_tasks.env import BimanualEnv

    env = BimanualEnv(**spec.env_kwargs(), obs_type="state", render_mode=None)
    try:
        groups = env.embodiment.action_groups()
        loco = getattr(env.task, "locomotion_state_names", None)
        if "legs" not in groups or loco is None:
            raise TrainError(f"hierarchical needs a walking task and a robot with legs, not {spec.name!r}")
        names = list(env.embodiment.action_names)
    finally:
        env.close()
    feats = info["features"]
    return {
        "state_names": list(feats[OBS_STATE]["names"]),
        "env_state_names": list(feats.get(OBS_ENV_STATE, {}).get("names") or []),
        "action_names": list(feats[ACTION]["names"]),
        "leg_action_names": [names[i] for i in groups["legs"]],
        "leg_env_state_names": list(loco),
    }


def check_dataset_matches_task(info: dict[str, Any], spec: TaskSpec) -> None:
    """TrainError when the dataset's state/action/env-state features are not the task's."""
    from bimanual.features import dataset_features
    from sim_tasks.env import BimanualEnv

    try:
        env = BimanualEnv(**spec.env_kwargs(), obs_type="state", render_mode=None)
    except (KeyError, ValueError) as exc:
        raise TrainError(str(exc).strip("'\"")) from None
    want = dataset_features(env)
    env.close()
    have = info["features"]
    for key in (OBS_STATE, OBS_ENV_STATE, ACTION):
        if key not in have:
            raise TrainError(f"dataset has no {key!r} feature; was it recorded for task {spec.name!r}?")
        if (
            tuple(have[key]["shape"]) != tuple(want[key]["shape"])
            or have[key].get("names") != want[key]["names"]
        ):
            raise TrainError(
                f"dataset feature {key!r} (shape {tuple(have[key]['shape'])}) does not match task "
                f"{spec.name!r} on {spec.embodiment!r} (shape {tuple(want[key]['shape'])})"
            )


def input_features(info: dict[str, Any], obs_mode: str) -> dict[str, dict[str, Any]]:
    """Policy input features for an observation mode, from the dataset's features."""
    feats = info["features"]
    out = {OBS_STATE: {"type": "STATE", "shape": list(feats[OBS_STATE]["shape"])}}
    if obs_mode == "state":
        out[OBS_ENV_STATE] = {"type": "ENV", "shape": list(feats[OBS_ENV_STATE]["shape"])}
        return out
    try:
        cams = CameraSetup.from_dataset_features(feats)
    except ValueError as exc:
        raise TrainError(str(exc)) from None
    if not cams.cameras:
        raise TrainError("obs_mode 'pixels' needs a dataset with cameras (record without --cameras none)")
    for key in cams.feature_keys:
        h, w, c = feats[key]["shape"]
        out[key] = {"type": "VISUAL", "shape": [c, h, w]}
    return out


def _check_run_numbers(cfg: dict[str, Any]) -> None:
    """TrainError for step counts and sizes lerobot would accept and then fail on (or silently skip)."""
    for key in ("steps", "batch_size"):
        value = cfg.get(key)
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise TrainError(f"--{key} must be a positive integer, got {value!r}")
    for key in ("save_freq", "log_freq"):
        value = cfg.get(key)
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise TrainError(f"--{key} must be an integer >= 0, got {value!r}")


# ----- building the run -----

#: bimanual-train's own flags (the rest are lerobot-train's)
OWN_VALUE_FLAGS = ("config", "task", "embodiment", "obs_mode", "threads")


def split_own_flags(argv: list[str]) -> tuple[dict[str, Any], list[str]]:
    """(bimanual's own flags, the remaining lerobot flags). ``--resume`` and ``--verbose`` are switches."""
    own: dict[str, Any] = {"resume": False, "verbose": False}
    rest = []
    for arg in argv:
        key, sep, value = arg[2:].partition("=") if arg.startswith("--") else ("", "", "")
        if key in ("resume", "verbose"):
            if sep and value.lower() not in ("true", "false"):
                raise TrainError(f"--{key} is a switch (or --{key}=true|false), got {arg!r}")
            own[key] = not sep or value.lower() == "true"
        elif key in OWN_VALUE_FLAGS and key != "task":
            # --task stays with the overrides: a preset's ``task:`` key is the same setting
            if not sep or value == "":
                raise TrainError(f"--{key} needs a value (--{key}=VALUE)")
            own[key] = value
        else:
            rest.append(arg)
    if "threads" in own:
        try:
            own["threads"] = int(own["threads"])
        except ValueError:
            raise TrainError(f"--threads must be a positive integer, got {own['threads']!r}") from None
        if own["threads"] < 1:
            raise TrainError(f"--threads must be a positive integer, got {own['threads']}")
    return own, rest


def build_config(argv: list[str]) -> tuple[dict[str, Any], TrainMeta]:
    """(lerobot TrainPipelineConfig as a dict, the run's metadata) from bimanual-train arguments."""
    import bimanual.policies.act_sync  # noqa: F401  (registers --policy.type=act_sync)

    own, rest = split_own_flags(argv)
    if own["resume"]:
        raise TrainError("build_config builds new runs; resume with train(['--resume', '--output_dir=DIR'])")
    over = parse_overrides(rest)
    preset = load_preset(Path(own["config"])) if "config" in own else {}
    merged_user = deep_merge(preset, over)
    task = merged_user.pop("task", None)
    obs_mode = own.get("obs_mode", merged_user.pop("obs_mode", "state"))
    merged_user.pop("obs_mode", None)
    embodiment = own.get("embodiment", merged_user.pop("embodiment", None))
    merged_user.pop("embodiment", None)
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
        {"policy": {**policy_defaults(policy_type, obs_mode), "device": best_device()}},
    )
    cfg = deep_merge(base, merged_user)
    _check_run_numbers(cfg)
    if not cfg.get("use_policy_training_preset", True) and isinstance(cfg.get("optimizer"), dict):
        opt = cfg["optimizer"]
        for key, policy_key in (("lr", "optimizer_lr"), ("weight_decay", "optimizer_weight_decay")):
            if key not in opt and policy_key in cfg["policy"]:
                opt[key] = cfg["policy"][policy_key]
    info = dataset_info(Path(ds["root"]), verify=False)
    spec = recorded_spec(Path(ds["root"]), task, embodiment)
    check_dataset_matches_task(info, spec)
    dataset_info(Path(ds["root"]))  # then its files (a damaged one fails here, before lerobot loads it)
    if policy_type == "act_sync":
        # the arm layout comes from the robot that recorded the demos (ALOHA's indices are wrong elsewhere)
        pol = cfg["policy"]
        if pol.get("left_arm_indices") is None and pol.get("right_arm_indices") is None:
            pol.setdefault("embodiment", spec.embodiment)
    if policy_type == "hierarchical":
        if obs_mode != "state":
            raise TrainError("hierarchical is state-only: train it with --obs_mode=state")
        cfg["policy"] = {**hierarchical_names(spec, info), **cfg["policy"]}
        if cfg["policy"].get("legs_from"):
            cfg["policy"]["legs_from"] = str(Path(cfg["policy"]["legs_from"]).resolve())
    cfg["policy"]["input_features"] = input_features(info, obs_mode)
    cfg["policy"]["output_features"] = {
        ACTION: {"type": "ACTION", "shape": list(info["features"][ACTION]["shape"])}
    }
    cfg["dataset"]["root"] = str(cfg["dataset"]["root"])
    cfg["output_dir"] = str(out_dir)
    if cfg.get("env_eval_freq", 0) > 0 and "env" not in cfg:
        cfg["env"] = env_section(spec, obs_mode, info)
    meta = TrainMeta(
        task=spec,
        obs_mode=obs_mode,
        policy_type=policy_type,
        dataset_repo_id=str(ds["repo_id"]),
        dataset_root=str(ds["root"]),
        demos=int(info["total_episodes"]),
        frames=int(info["total_frames"]),
        steps=int(cfg["steps"]),
        batch_size=int(cfg["batch_size"]),
    )
    return cfg, meta


def env_section(spec: TaskSpec, obs_mode: str, info: dict[str, Any]) -> dict[str, Any]:
    """The lerobot env config (``--env.type=bimanual``) that matches a run's observation mode."""
    from bimanual.lerobot_env import BimanualEnvConfig

    env: dict[str, Any] = {"type": "bimanual", "task": spec.name, "obs_type": "state"}
    if "embodiment" in {f.name for f in dataclasses.fields(BimanualEnvConfig)}:
        env["embodiment"] = spec.embodiment
    elif TaskSpec.resolve(spec.name).embodiment != spec.embodiment:
        raise TrainError(
            f"env evaluation during training cannot build embodiment {spec.embodiment!r} (the lerobot env "
            "config has no embodiment setting); pass --env_eval_freq=0 and evaluate with bimanual-eval"
        )
    if spec.options:
        env["task_options"] = spec.options_json
    if obs_mode == "pixels":
        env.update(CameraSetup.from_dataset_features(info["features"]).lerobot_env_kwargs())
    return env


def pipeline_config(cfg: dict[str, Any]):
    """lerobot's ``TrainPipelineConfig`` decoded from a merged config dict (TrainError for a bad value)."""
    import draccus
    from lerobot.configs.train import TrainPipelineConfig
    from lerobot.utils.import_utils import register_third_party_plugins

    import bimanual.policies.act_sync  # noqa: F401  (registers --policy.type=act_sync)

    register_third_party_plugins()  # what lerobot-train's main() does before parsing: other plugins' types
    try:
        return draccus.decode(TrainPipelineConfig, copy.deepcopy(cfg))
    except Exception as exc:  # noqa: BLE001 - draccus and the configs' __post_init__ raise several types
        raise TrainError(f"invalid training config: {_one_line(exc)}") from None


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip() or type(exc).__name__
    return text.splitlines()[0]


def _one_line(exc: BaseException) -> str:
    """draccus's nested decoding message on one line (``policy``: the fields `x` are not valid for ...)."""
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()] or [type(exc).__name__]
    return " ".join(lines).replace("Could not decode the value into any of the given types: ", "")


# ----- running lerobot's trainer -----


class _TrainLogTap(logging.Filter):
    """Taps lerobot's periodic metrics record (a ``MetricsTracker`` logged every ``log_freq`` steps): puts
    the latest loss on lerobot's own tqdm bar (it shows ETA but not the loss) and appends the step's
    averages to ``RUN/train_log.jsonl`` (the report's loss curve; a resumed run appends to it)."""

    def __init__(self, log_path: Path | None) -> None:
        super().__init__()
        self.log_path = log_path

    def filter(self, record: logging.LogRecord) -> bool:
        tracker = record.msg
        loss = getattr(getattr(tracker, "loss", None), "avg", None)
        if loss is None:
            return True
        from tqdm import tqdm

        for bar in list(getattr(tqdm, "_instances", [])):
            if getattr(bar, "desc", "") == "Training":
                bar.set_postfix(loss=f"{loss:.4f}", refresh=True)
        if self.log_path is not None and hasattr(tracker, "to_dict"):
            values = tracker.to_dict()
            row = {"step": int(values.pop("steps", getattr(tracker, "steps", 0)))}
            row.update({k: float(v) for k, v in values.items() if isinstance(v, (int, float))})
            try:
                with open(self.log_path, "a") as fh:
                    fh.write(json.dumps(row) + "\n")
            except OSError:
                pass  # the log is a convenience; a full disk surfaces at the next checkpoint
        return True


class _QuietConfigDump(logging.Filter):
    """Drops lerobot's pretty-printed dump of the whole training config (~135 lines) from the log."""

    def filter(self, record: logging.LogRecord) -> bool:
        msg = record.msg
        return not (isinstance(msg, str) and msg.startswith("{") and msg.count("\n") > 10)


def _progress_from_run_step(total_steps: int):
    """lerobot's ``tqdm``, except that its training bar counts the run's steps (``200/400`` when resuming
    at step 200), not the steps left (``0/200``)."""
    from tqdm import tqdm

    def make(*args, **kwargs):
        if kwargs.get("desc") == "Training" and kwargs.get("total") is not None:
            kwargs["initial"] = max(0, total_steps - int(kwargs["total"]))
            kwargs["total"] = total_steps
        return tqdm(*args, **kwargs)

    return make


def run_lerobot_train(
    pipeline, *, resume_from: Path | None = None, on_start=None, verbose: bool = False
) -> None:
    """Run lerobot's ``train`` on a ``TrainPipelineConfig``.

    lerobot 0.6.1's ``train`` (under ``parser.wrap()``) takes a config object as is. What it still reads
    from ``sys.argv`` is in ``TrainPipelineConfig.validate()``: ``--policy.path`` / ``--reward_model.path``
    and, on resume, ``--config_path`` (the checkpoint it loads); so ``sys.argv`` holds exactly that for the
    call, and nothing of bimanual-train's own command line. ``on_start`` runs once lerobot's checks have
    passed (when it asks for the datasets).
    """
    from lerobot.scripts import lerobot_train

    from bimanual.frame_cache import wrap_dataset_factory

    root = pipeline.dataset.root
    # Workaround: lerobot 0.6.1 serves frames at 3-7 ms each (and decodes videos a state policy never
    # reads); state-only policies train from an in-memory copy of the numeric columns instead. The same
    # wrapper floors near-zero normalization spreads before lerobot builds its normalizers.
    make_datasets = lerobot_train.make_train_eval_datasets
    wrapped = wrap_dataset_factory(make_datasets)

    def make(cfg):
        if on_start is not None:
            on_start()
        try:
            return wrapped(cfg)
        except (OSError, ValueError, RuntimeError) as exc:
            raise TrainError(f"cannot load the dataset at {root}: {_first_line(exc)}") from None

    argv, tqdm_fn = sys.argv, lerobot_train.tqdm
    lerobot_train.make_train_eval_datasets = make
    lerobot_train.tqdm = _progress_from_run_step(int(pipeline.steps))
    sys.argv = ["lerobot-train"] + ([f"--config_path={resume_from}"] if resume_from else [])
    # Logger-level filters: lerobot's init_logging() replaces the root handlers, not the logger's filters.
    log_path = Path(pipeline.output_dir) / TRAIN_LOG_FILE if pipeline.output_dir else None
    filters: list[logging.Filter] = [_TrainLogTap(log_path)] + ([] if verbose else [_QuietConfigDump()])
    root_logger = logging.getLogger()
    for f in filters:
        root_logger.addFilter(f)
    try:
        with warnings.catch_warnings():
            # lerobot re-enables datasets' progress bars after each parquet load, which warns when they
            # were disabled by HF_DATASETS_DISABLE_PROGRESS_BARS (as the CLIs and tests do)
            warnings.filterwarnings("ignore", message="Cannot enable progress bars")
            lerobot_train.train(pipeline)
    finally:
        sys.argv = argv
        lerobot_train.make_train_eval_datasets = make_datasets
        lerobot_train.tqdm = tqdm_fn
        for f in filters:
            root_logger.removeFilter(f)


def _meta_of_unrecorded_run(run_dir: Path, pipeline) -> TrainMeta:
    """The train meta of a run that has a checkpoint but no ``bimanual_train.json`` (one killed before
    bimanual wrote it at the end, as earlier versions did), rebuilt from its train config and dataset."""
    root = Path(pipeline.dataset.root)
    info = dataset_info(root)
    record = RecordMeta.read(root)
    spec = record.task_spec
    if spec is None:
        raise TrainError(
            f"{run_dir} has no bimanual_train.json and its dataset {root} names no task; "
            "train it again with bimanual-train"
        )
    cams = CameraSetup.from_policy_features(pipeline.policy.input_features)
    return TrainMeta(
        task=spec,
        obs_mode="pixels" if cams.cameras else "state",
        policy_type=pipeline.policy.type,
        dataset_repo_id=str(pipeline.dataset.repo_id),
        dataset_root=str(root),
        demos=int(info["total_episodes"]),
        frames=int(info["total_frames"]),
    )


def _resume(own: dict[str, Any], rest: list[str]) -> Path:
    from lerobot.configs.train import TrainPipelineConfig

    over = parse_overrides(rest)
    out_dir = Path(str(over.pop("output_dir", "") or ""))
    if not str(out_dir) or str(out_dir) == ".":
        raise TrainError("--resume needs --output_dir=DIR of the run to continue")
    ckpt_cfg = Checkpoint.last_train_config(out_dir)
    if not ckpt_cfg.is_file():
        raise TrainError(f"no checkpoint to resume in {out_dir} (missing {ckpt_cfg})")
    for key in ("config", "embodiment", "obs_mode"):
        if key in own:
            raise TrainError(f"--{key} cannot change on --resume (the run keeps its own)")
    if "task" in over:
        raise TrainError("--task cannot change on --resume (the run keeps its own)")
    extra = [a for a in rest if not a.startswith("--output_dir=")]
    import bimanual.policies.act_sync  # noqa: F401  (registers act_sync checkpoints)

    # draccus answers a bad override with its whole usage page on stderr and SystemExit: keep its last line
    usage = io.StringIO()
    try:
        with contextlib.redirect_stderr(usage):
            pipeline = TrainPipelineConfig.from_pretrained(ckpt_cfg, cli_args=["--resume=true", *extra])
    except SystemExit:
        errors = [line for line in usage.getvalue().splitlines() if "error:" in line]
        why = errors[-1].split("error:", 1)[1].strip() if errors else " ".join(extra)
        raise TrainError(f"cannot resume {out_dir}: {why}") from None
    except Exception as exc:  # noqa: BLE001 - draccus raises several types for bad overrides
        raise TrainError(f"cannot resume {out_dir}: {_one_line(exc)}") from None
    # the run is where the user says it is, even if it was moved since its config was saved
    pipeline.output_dir = out_dir
    _check_run_numbers({k: getattr(pipeline, k) for k in ("steps", "batch_size", "save_freq", "log_freq")})
    done = Checkpoint.last_step(out_dir)
    if done is not None and pipeline.steps <= done:
        raise TrainError(
            f"{out_dir} is already at step {done}; pass a larger --steps to train further (e.g. {done * 2})"
        )
    try:
        meta = TrainMeta.find(out_dir)
    except ArtifactError as exc:
        raise TrainError(str(exc)) from None
    if meta is None:
        meta = _meta_of_unrecorded_run(out_dir, pipeline)
    else:
        dataset_info(Path(pipeline.dataset.root))
    meta.steps, meta.batch_size = int(pipeline.steps), int(pipeline.batch_size)
    meta.write(out_dir)
    _run_timed(pipeline, meta, out_dir, resume_from=ckpt_cfg, verbose=own["verbose"])
    return out_dir


def _run_timed(pipeline, meta: TrainMeta, out_dir: Path, *, resume_from: Path | None, verbose: bool) -> None:
    """Run lerobot's trainer and add the wall time to the meta's ``train_time_s`` (also after Ctrl-C)."""
    start = time.monotonic()
    started = [resume_from is not None]  # a resumed run's meta is already on disk

    def write_meta() -> None:
        # a new run's output dir must not exist when lerobot checks its config; write right after
        out_dir.mkdir(parents=True, exist_ok=True)
        meta.write(out_dir)
        started[0] = True

    try:
        run_lerobot_train(pipeline, resume_from=resume_from, on_start=write_meta, verbose=verbose)
    finally:
        if started[0]:
            meta.train_time_s += time.monotonic() - start
            meta.write(out_dir)


def train(argv: list[str]) -> Path:
    """Run one training (or resume one with ``--resume --output_dir=DIR``); returns the output dir.

    ``argv`` holds bimanual-train's flags (``--config``, ``--task``, ``--embodiment``, ``--obs_mode``,
    ``--threads``, ``--verbose``, ``--resume``) and lerobot-train's ``--key=value`` overrides.
    """
    own, rest = split_own_flags(argv)
    set_torch_threads(own.get("threads"))
    if own["resume"]:
        return _resume(own, rest)
    cfg, meta = build_config(argv)
    pipeline = pipeline_config(cfg)
    if getattr(pipeline.policy, "legs_from", None):
        from bimanual.policies.hierarchical.modeling_hierarchical import check_legs_from

        try:
            check_legs_from(Path(pipeline.policy.legs_from), pipeline.policy)
        except ValueError as exc:
            raise TrainError(str(exc)) from None
    out_dir = Path(cfg["output_dir"])
    _run_timed(pipeline, meta, out_dir, resume_from=None, verbose=own["verbose"])
    return out_dir
