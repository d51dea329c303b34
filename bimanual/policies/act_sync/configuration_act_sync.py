"""Config of ``act_sync``: lerobot's ACT plus a loss that keeps both arms' speeds in step."""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs.policies import PreTrainedConfig
from lerobot.policies.act.configuration_act import ACTConfig


@PreTrainedConfig.register_subclass("act_sync")
@dataclass
class ACTSyncConfig(ACTConfig):
    """ACT with ``sync_loss_weight * mean(log(v_left / v_right)^2)`` over a predicted chunk.

    Speeds are the norms of step-to-step changes of each arm's predicted joint targets (normalized
    action space). The penalty counts only at steps where the demonstration moves both arms faster than
    ``sync_min_speed`` (there the arms are meant to move together); it is zero for equal speeds and grows
    as the ratio leaves 1. Arm joints are given as index lists into the action vector (ALOHA layout by
    default); other embodiments set their own.
    """

    sync_loss_weight: float = 0.1
    sync_min_speed: float = 0.05
    sync_eps: float = 1e-3
    left_arm_indices: list[int] = field(default_factory=lambda: [0, 1, 2, 3, 4, 5])
    right_arm_indices: list[int] = field(default_factory=lambda: [7, 8, 9, 10, 11, 12])

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.sync_loss_weight < 0:
            raise ValueError(f"sync_loss_weight must be >= 0, got {self.sync_loss_weight}")
        if not self.left_arm_indices or not self.right_arm_indices:
            raise ValueError("left_arm_indices and right_arm_indices must not be empty")
        if self.sync_eps <= 0:
            raise ValueError("sync_eps must be positive")
