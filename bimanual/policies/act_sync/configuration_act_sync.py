"""Config of ``act_sync``: lerobot's ACT plus a loss that keeps both arms' speeds in step."""

from __future__ import annotations

from dataclasses import dataclass

from lerobot.configs.policies import PreTrainedConfig
from lerobot.policies.act.configuration_act import ACTConfig

from bimanual.constants import ACTION


def arm_indices(embodiment: str) -> tuple[list[int], list[int]]:
    """Action indices of the joints of a two-armed embodiment's first and second effector's limb.

    From the embodiment plugin itself (``limb_action_slice`` of each of its effectors), so a humanoid's
    arms are its arm joints, not ALOHA's positions 0-5 and 7-12 (which on a humanoid are leg joints).
    """
    from sim_tasks.registry import EMBODIMENTS

    emb = EMBODIMENTS.get(embodiment)()
    effectors = tuple(emb.effectors)
    if len(effectors) != 2:
        raise ValueError(
            f"act_sync synchronises two arms; embodiment {embodiment!r} has {len(effectors)} effectors "
            f"({', '.join(effectors)})"
        )
    out = []
    for effector in effectors:
        sl = emb.limb_action_slice(effector)
        out.append(list(range(sl.start or 0, sl.stop, sl.step or 1)))
    return out[0], out[1]


@PreTrainedConfig.register_subclass("act_sync")
@dataclass
class ACTSyncConfig(ACTConfig):
    """ACT with ``sync_loss_weight * mean(log(v_left / v_right)^2)`` over a predicted chunk.

    Speeds are the norms of step-to-step changes of each arm's predicted joint targets (normalized
    action space). The penalty counts only at steps where the demonstration moves both arms faster than
    ``sync_min_speed`` (there the arms are meant to move together); it is zero for equal speeds and grows
    as the ratio leaves 1.

    Arm joints are index lists into the action vector. ``embodiment`` (a ``sim_tasks`` embodiment name;
    bimanual-train sets the dataset's) fills them from the robot's own layout; explicit
    ``left_arm_indices`` / ``right_arm_indices`` win over it. There is no default robot: a policy with
    neither fails when it is built, rather than pairing the wrong joints.
    """

    sync_loss_weight: float = 0.1
    sync_min_speed: float = 0.05
    sync_eps: float = 1e-3
    embodiment: str | None = None
    left_arm_indices: list[int] | None = None
    right_arm_indices: list[int] | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.sync_loss_weight < 0:
            raise ValueError(f"sync_loss_weight must be >= 0, got {self.sync_loss_weight}")
        if self.sync_eps <= 0:
            raise ValueError("sync_eps must be positive")
        if (self.left_arm_indices is None) != (self.right_arm_indices is None):
            raise ValueError("give both left_arm_indices and right_arm_indices, or neither (use embodiment)")
        if self.left_arm_indices is None and self.embodiment is not None:
            # resolved here so that the saved config.json holds the indices the policy trained with
            self.left_arm_indices, self.right_arm_indices = arm_indices(self.embodiment)
        if self.left_arm_indices is not None and (not self.left_arm_indices or not self.right_arm_indices):
            raise ValueError("left_arm_indices and right_arm_indices must not be empty")

    def validate_features(self) -> None:
        super().validate_features()
        if self.left_arm_indices is None:
            raise ValueError(
                "act_sync needs the robot's arm layout: set policy.embodiment (bimanual-train sets the "
                "dataset's) or policy.left_arm_indices and policy.right_arm_indices"
            )
        action = self.output_features.get(ACTION)
        if action is not None:
            n = int(action.shape[0])
            bad = [i for i in (*self.left_arm_indices, *self.right_arm_indices) if not 0 <= i < n]
            if bad:
                raise ValueError(f"act_sync arm indices {bad} are outside the {n}-dim action")
