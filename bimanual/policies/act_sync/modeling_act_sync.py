"""``act_sync`` policy: lerobot's ACT model and loss, plus the arm speed-synchronisation term."""

from __future__ import annotations

import torch
import torch.nn.functional as F  # noqa: N812
from lerobot.policies.act.modeling_act import ACTPolicy
from lerobot.utils.constants import ACTION, OBS_IMAGES
from torch import Tensor

from bimanual.policies.act_sync.configuration_act_sync import ACTSyncConfig


def arm_speeds(actions: Tensor, idx: list[int]) -> Tensor:
    """Per-step speed (norm of the step-to-step change) of the joints ``idx``: (B, T, D) -> (B, T-1)."""
    arm = actions[..., idx]
    return torch.linalg.vector_norm(arm[:, 1:] - arm[:, :-1], dim=-1)


def sync_loss(pred: Tensor, target: Tensor, valid: Tensor, cfg: ACTSyncConfig) -> Tensor:
    """Mean squared log speed ratio of the arms, where the demonstration moves both arms."""
    v_left = arm_speeds(pred, cfg.left_arm_indices)
    v_right = arm_speeds(pred, cfg.right_arm_indices)
    ratio = torch.log((v_left + cfg.sync_eps) / (v_right + cfg.sync_eps))
    t_left = arm_speeds(target, cfg.left_arm_indices)
    t_right = arm_speeds(target, cfg.right_arm_indices)
    mask = (t_left > cfg.sync_min_speed) & (t_right > cfg.sync_min_speed) & valid[:, 1:] & valid[:, :-1]
    n = mask.sum()
    if n == 0:
        return ratio.sum() * 0.0
    return (ratio.pow(2) * mask).sum() / n


class ACTSyncPolicy(ACTPolicy):
    """ACT whose training loss adds ``sync_loss_weight`` x the arm speed-ratio penalty."""

    config_class = ACTSyncConfig
    name = "act_sync"

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
        if self.config.image_features:
            batch = dict(batch)
            batch[OBS_IMAGES] = [batch[key] for key in self.config.image_features]
        actions_hat, (mu_hat, log_sigma_x2_hat) = self.model(batch)
        valid = ~batch["action_is_pad"]
        abs_err = F.l1_loss(batch[ACTION], actions_hat, reduction="none")
        mask = valid.unsqueeze(-1)
        l1 = (abs_err * mask).sum() / (mask.sum() * abs_err.shape[-1]).clamp_min(1)
        sync = sync_loss(actions_hat, batch[ACTION], valid, self.config)
        loss = l1 + self.config.sync_loss_weight * sync
        out = {"l1_loss": l1.item(), "sync_loss": sync.item()}
        if self.config.use_vae and log_sigma_x2_hat is not None:
            kld = (-0.5 * (1 + log_sigma_x2_hat - mu_hat.pow(2) - log_sigma_x2_hat.exp())).sum(-1).mean()
            out["kld_loss"] = kld.item()
            loss = loss + kld * self.config.kl_weight
        return loss, out
