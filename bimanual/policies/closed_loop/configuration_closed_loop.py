"""Config of ``closed_loop``: a small MLP or GRU that maps a short observation history to the next action(s).

Meant for balance tasks at the control rate (humanoid walking at 50 Hz): the policy re-plans every step
from the latest ``n_obs_steps`` observations instead of running long action chunks open loop.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from lerobot.configs.policies import PreTrainedConfig
from lerobot.configs.types import NormalizationMode
from lerobot.optim.optimizers import AdamWConfig
from lerobot.optim.schedulers import DiffuserSchedulerConfig
from lerobot.utils.constants import OBS_ENV_STATE

BACKBONES = ("mlp", "gru")
LOSSES = ("l1", "mse")
#: the lerobot feature types a history policy's ``normalization_mapping`` names
FEATURE_TYPES = ("VISUAL", "STATE", "ENV", "ACTION")


def every_feature(mode: NormalizationMode) -> dict[str, NormalizationMode]:
    """A ``normalization_mapping`` that treats every feature type (``FEATURE_TYPES``) with ``mode``."""
    return dict.fromkeys(FEATURE_TYPES, mode)


def check_at_least(config: object, minimum: float, *names: str) -> None:
    """ValueError ``"<name> must be >= <minimum>, got <value>"`` for the first of the fields ``names``
    whose value is below ``minimum``."""
    for name in names:
        value = getattr(config, name)
        if value < minimum:
            raise ValueError(f"{name} must be >= {minimum}, got {value}")


@dataclass
class HistoryPolicyPresets:
    """What the closed-loop configs share (``closed_loop``, ``moe``, ``hierarchical``): AdamW from the
    ``optimizer_*`` fields, a cosine decay with ``scheduler_warmup_steps`` of warm-up, an observation
    history of ``n_obs_steps`` frames ending at the current one, and ``obs_noise_std``: Gaussian noise (in
    normalized units, training only) on the state inputs. A mixin ahead of ``PreTrainedConfig``."""

    n_obs_steps: int = 4
    optimizer_lr: float = 1e-3
    optimizer_weight_decay: float = 1e-4
    optimizer_grad_clip_norm: float = 10.0
    scheduler_warmup_steps: int = 200
    obs_noise_std: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()  # type: ignore[misc]  (PreTrainedConfig's, next in the MRO)
        check_at_least(self, 1, "n_obs_steps")
        check_at_least(self, 0, "obs_noise_std")

    def get_optimizer_preset(self) -> AdamWConfig:
        return AdamWConfig(
            lr=self.optimizer_lr,
            weight_decay=self.optimizer_weight_decay,
            grad_clip_norm=self.optimizer_grad_clip_norm,
        )

    def get_scheduler_preset(self) -> DiffuserSchedulerConfig:
        # cosine decay over the whole run: lerobot passes the run's step count at build time
        return DiffuserSchedulerConfig(name="cosine", num_warmup_steps=self.scheduler_warmup_steps)

    @property
    def observation_delta_indices(self) -> list[int]:
        return list(range(1 - self.n_obs_steps, 1))

    @property
    def reward_delta_indices(self) -> None:
        return None


@dataclass
class HistoryBackboneConfig(HistoryPolicyPresets, PreTrainedConfig):
    """The inputs, backbone and action chunk that ``closed_loop`` and ``moe`` share (each registers a
    subclass; this one is no policy type of its own).

    Inputs per frame: ``observation.state``, ``observation.environment_state`` and, for each camera, a
    small convolutional encoder's keypoints (``image_feature_dim`` values), all mean/std normalized.
    ``backbone="mlp"`` flattens the history into one vector; ``"gru"`` runs a GRU over the frames (oldest
    first) and reads its last output. The network predicts ``chunk_size`` actions (1: one action per
    step), of which ``n_action_steps`` run before the next inference; ``loss`` (L1 or MSE) compares them
    with the demonstration's. ``dropout`` follows each hidden layer in training.
    """

    chunk_size: int = 1
    n_action_steps: int = 1
    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: every_feature(NormalizationMode.MEAN_STD)
    )
    backbone: str = "mlp"
    dropout: float = 0.0
    image_feature_dim: int = 64
    loss: str = "l1"

    def __post_init__(self) -> None:
        super().__post_init__()
        check_at_least(self, 1, "chunk_size")
        if not 1 <= self.n_action_steps <= self.chunk_size:
            raise ValueError(
                f"n_action_steps must be in [1, chunk_size={self.chunk_size}], got {self.n_action_steps}"
            )
        if self.backbone not in BACKBONES:
            raise ValueError(f"backbone must be one of {', '.join(BACKBONES)}, got {self.backbone!r}")
        if self.loss not in LOSSES:
            raise ValueError(f"loss must be one of {', '.join(LOSSES)}, got {self.loss!r}")
        check_at_least(self, 1, "image_feature_dim")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"dropout must be in [0, 1), got {self.dropout}")

    def validate_features(self) -> None:
        if self.robot_state_feature is None and self.env_state_feature is None and not self.image_features:
            raise ValueError(
                f"{self.type} needs observation.state, observation.environment_state or a camera"
            )
        if self.action_feature is None:
            raise ValueError(f"{self.type} needs an 'action' output feature")
        for key, ft in self.image_features.items():
            if len(ft.shape) != 3:
                raise ValueError(f"{key}: expected a (channels, height, width) image, got shape {ft.shape}")

    @property
    def action_delta_indices(self) -> list[int]:
        return list(range(self.chunk_size))


@PreTrainedConfig.register_subclass("closed_loop")
@dataclass
class ClosedLoopConfig(HistoryBackboneConfig):
    """A closed-loop policy over the last ``n_obs_steps`` frames of state, environment state and cameras.

    Inputs, backbone and chunk as ``HistoryBackboneConfig``: the backbone's hidden layers are
    ``n_layers`` of ``hidden_dim`` (the GRU's frame projection and the GRU itself count as one), the
    last of them feeding a linear output. ``n_action_steps`` of the ``chunk_size`` actions run before the
    next inference, or, with ``temporal_ensemble_coeff``, a new chunk every step is averaged with the
    earlier chunks' predictions for the same step (ACT's ensembling; needs ``n_action_steps == 1``).

    ``obs_noise_std`` adds Gaussian noise (in normalized units, training only) to the state inputs: a
    cheap way to show the network states a little off the demonstrations.

    Privileged values and the auxiliary estimator (for a student distilled from a privileged teacher):
    ``env_state_exclude`` names (prefixes of the dataset's ``observation.environment_state`` value names)
    the values the network never sees; ``aux_target`` names (one prefix) the values an auxiliary head
    estimates from the network's last hidden layer, trained by ``aux_loss_weight`` x their MSE (normalized
    units) to the current frame's values; they are never inputs either. Both are resolved from the
    dataset's names to ``env_state_input_indices`` / ``aux_target_indices`` when lerobot makes the policy
    for a dataset (``set_dataset_feature_metadata``), and those indices are saved with the checkpoint, so
    evaluation needs no dataset. The defaults (nothing excluded, no estimator) give the plain network.
    """

    temporal_ensemble_coeff: float | None = None
    hidden_dim: int = 512
    n_layers: int = 3

    #: name prefixes of environment_state values that are never inputs (privileged values in the dataset)
    env_state_exclude: list[str] = field(default_factory=list)
    #: name prefix of the environment_state values the auxiliary head estimates (None: no estimator)
    aux_target: str | None = None
    aux_loss_weight: float = 1.0
    #: resolved from the dataset's value names (None: every environment_state value is an input)
    env_state_input_indices: list[int] | None = None
    aux_target_indices: list[int] | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.temporal_ensemble_coeff is not None and self.n_action_steps != 1:
            raise ValueError("temporal ensembling re-plans every step: set n_action_steps=1")
        check_at_least(self, 1, "hidden_dim", "n_layers")
        if not self.aux_loss_weight >= 0:
            raise ValueError(f"aux_loss_weight must be >= 0, got {self.aux_loss_weight}")
        if self.aux_target is not None and not self.aux_target:
            raise ValueError("aux_target must be a non-empty name prefix (or null for no estimator)")
        if any(not p for p in self.env_state_exclude):
            raise ValueError("env_state_exclude holds an empty name prefix (it would exclude every value)")

    @property
    def uses_env_state_names(self) -> bool:
        """True when some environment_state values are excluded or estimated (names must be resolved)."""
        return bool(self.env_state_exclude) or self.aux_target is not None

    def set_dataset_feature_metadata(self, features: dict[str, Any]) -> None:
        """Resolve ``env_state_exclude`` and ``aux_target`` against the dataset's environment_state names
        (lerobot's ``make_policy`` calls this with the dataset's features). ValueError, one line, for an
        ``aux_target`` that names no value or a dataset without named environment_state values."""
        if not self.uses_env_state_names:
            return
        names = (features.get(OBS_ENV_STATE) or {}).get("names")
        if not isinstance(names, list) or not names:
            raise ValueError(
                f"env_state_exclude / aux_target need the dataset's {OBS_ENV_STATE} value names; it has none"
            )
        self.env_state_input_indices, self.aux_target_indices = resolve_env_state(
            [str(n) for n in names], self.env_state_exclude, self.aux_target
        )

    def validate_features(self) -> None:
        super().validate_features()
        if self.uses_env_state_names:
            if self.env_state_feature is None:
                raise ValueError(f"env_state_exclude / aux_target need {OBS_ENV_STATE} among the inputs")
            if self.env_state_input_indices is None or (
                self.aux_target is not None and self.aux_target_indices is None
            ):
                raise ValueError(
                    "env_state_exclude / aux_target are unresolved: make the policy for a dataset (its "
                    f"{OBS_ENV_STATE} value names), or load a checkpoint that was"
                )
            dim = self.env_state_feature.shape[0]
            used = [*self.env_state_input_indices, *(self.aux_target_indices or [])]
            if any(not 0 <= i < dim for i in used):
                raise ValueError(f"environment_state indices out of range for its {dim} values")


def resolve_env_state(
    names: list[str], exclude: list[str], aux_target: str | None
) -> tuple[list[int], list[int] | None]:
    """(indices of the environment_state values that are inputs, indices of the aux target or None).

    A value is not an input when its name starts with a prefix of ``exclude`` or with ``aux_target`` (a
    privileged target never leaks into the inputs). A prefix of ``exclude`` that matches nothing excludes
    nothing (one preset serves datasets recorded with and without, say, a depth image); ValueError for an
    ``aux_target`` that matches no name or when no input would be left.
    """
    if aux_target is not None and not any(n.startswith(aux_target) for n in names):
        raise ValueError(f"aux_target: no {OBS_ENV_STATE} value name starts with {aux_target!r}")
    hidden = tuple(exclude) + ((aux_target,) if aux_target is not None else ())
    inputs = [i for i, n in enumerate(names) if not n.startswith(hidden)]
    if not inputs:
        raise ValueError(f"env_state_exclude / aux_target leave no {OBS_ENV_STATE} value as an input")
    target = None if aux_target is None else [i for i, n in enumerate(names) if n.startswith(aux_target)]
    return inputs, target
