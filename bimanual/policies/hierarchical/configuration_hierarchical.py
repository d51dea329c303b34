"""Config of ``hierarchical``: a leg policy and an arm policy, two closed-loop MLPs over a short
observation history that drive disjoint parts of the action and run together as one policy.

The leg policy reads the robot's joint positions and the locomotion block of the environment state (base
angular velocity, projected gravity, the velocity command, leg joints and previous leg targets, the arm
joints and wrist forces: the arms as it must balance them) and writes the leg and torso targets. The arm
policy reads the whole observation of the latest frames (the task's targets and payload included: the
legs' motion is part of what it sees) and writes the arm and hand targets. Which names go where is
filled in by ``bimanual-train`` from the task and the robot (``sim_tasks`` ``locomotion_state_names`` and
``Embodiment.action_groups()``) and saved with the checkpoint.

Each part normalizes its own inputs and actions with buffers set once from the dataset the part was
first trained on (the lerobot pipeline passes raw values: ``IDENTITY``), so a part stays exactly itself
when frozen, fine-tuned on a grown dataset, or moved to another task (``legs_from``).

Training in three phases (``scripts/bench_hierarchical.py``): ``train_parts="legs"`` (phase 1: the legs,
arms moved by the expert), ``"arms"`` with ``legs_from`` a phase-1 run (phase 2: legs frozen), ``"all"`` at
a low learning rate (phase 3).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs.policies import PreTrainedConfig
from lerobot.configs.types import NormalizationMode

from bimanual.policies.closed_loop.configuration_closed_loop import (
    HistoryPolicyPresets,
    check_at_least,
    every_feature,
)

PARTS = ("legs", "arms")
TRAIN_PARTS = ("legs", "arms", "all")


@PreTrainedConfig.register_subclass("hierarchical")
@dataclass
class HierarchicalConfig(HistoryPolicyPresets, PreTrainedConfig):
    """Leg and arm closed-loop MLPs; see the module docstring."""

    #: frames of the history the arm policy reads (the latest ``arm_obs_steps`` of ``n_obs_steps``)
    arm_obs_steps: int = 1

    # the whole lerobot pipeline passes raw values; each part normalizes itself (module docstring)
    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: every_feature(NormalizationMode.IDENTITY)
    )

    # the dataset's names (filled by bimanual-train; lerobot's features carry shapes only)
    state_names: list[str] = field(default_factory=list)
    env_state_names: list[str] = field(default_factory=list)
    action_names: list[str] = field(default_factory=list)
    #: which actions the leg policy writes (the rest are the arm policy's)
    leg_action_names: list[str] = field(default_factory=list)
    #: which environment-state names the leg policy reads (it reads all of ``observation.state``)
    leg_env_state_names: list[str] = field(default_factory=list)

    leg_hidden_dim: int = 512
    leg_layers: int = 3
    arm_hidden_dim: int = 256
    arm_layers: int = 3

    train_parts: str = "all"
    #: a hierarchical run or checkpoint whose leg policy (weights and normalization) this one starts from;
    #: used once when the policy is built for training, then recorded in ``legs_init_from`` and cleared
    legs_from: str | None = None
    legs_init_from: str | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 1 <= self.arm_obs_steps <= self.n_obs_steps:
            raise ValueError(f"arm_obs_steps must be in [1, n_obs_steps={self.n_obs_steps}]")
        if self.train_parts not in TRAIN_PARTS:
            raise ValueError(f"train_parts must be one of {', '.join(TRAIN_PARTS)}, got {self.train_parts!r}")
        check_at_least(self, 1, "leg_hidden_dim", "leg_layers", "arm_hidden_dim", "arm_layers")

    def validate_features(self) -> None:
        if self.robot_state_feature is None:
            raise ValueError("hierarchical needs observation.state")
        if self.action_feature is None:
            raise ValueError("hierarchical needs an 'action' output feature")
        if self.image_features:
            raise ValueError("hierarchical is state-only: train it with obs_mode state")
        checks = (
            ("state_names", self.state_names, self.robot_state_feature),
            ("env_state_names", self.env_state_names, self.env_state_feature),
            ("action_names", self.action_names, self.action_feature),
        )
        for name, names, ft in checks:
            size = 0 if ft is None else ft.shape[0]
            if len(names) != size:
                raise ValueError(f"{name} has {len(names)} names for a feature of {size} values")
        unknown = sorted(set(self.leg_action_names) - set(self.action_names))
        unknown += sorted(set(self.leg_env_state_names) - set(self.env_state_names))
        if unknown:
            raise ValueError(f"leg names not in the dataset: {', '.join(unknown)}")
        if not self.leg_action_names or len(self.leg_action_names) == len(self.action_names):
            raise ValueError("leg_action_names must name some, not all, of the actions")

    @property
    def action_delta_indices(self) -> list[int]:
        return [0]
