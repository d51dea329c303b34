"""The act_sync policy plugin: its loss, its registration with lerobot, a short training."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import torch

from bimanual.policies.act_sync.configuration_act_sync import ACTSyncConfig
from bimanual.policies.act_sync.modeling_act_sync import sync_loss

BIN = Path(sys.executable).parent
ROOT = Path(__file__).resolve().parents[2]


def chunk(left_speed: float, right_speed: float, steps: int = 10) -> torch.Tensor:
    """A (1, steps, 14) action chunk whose arms move at constant speeds along one joint each."""
    t = torch.arange(steps, dtype=torch.float32)
    a = torch.zeros(1, steps, 14)
    a[0, :, 0] = left_speed * t
    a[0, :, 7] = right_speed * t
    return a


@pytest.fixture
def cfg() -> ACTSyncConfig:
    return ACTSyncConfig(pretrained_backbone_weights=None)


def test_sync_loss_zero_for_equal_speeds_and_grows_with_divergence(cfg):
    valid = torch.ones(1, 10, dtype=torch.bool)
    demo = chunk(0.2, 0.2)
    assert sync_loss(chunk(0.2, 0.2), demo, valid, cfg).item() == pytest.approx(0.0, abs=1e-10)
    losses = [sync_loss(chunk(0.2, r), demo, valid, cfg).item() for r in (0.2, 0.15, 0.1, 0.05)]
    assert losses[0] < losses[1] < losses[2] < losses[3]
    # symmetric in the arms
    assert sync_loss(chunk(0.1, 0.2), demo, valid, cfg).item() == pytest.approx(losses[2], rel=1e-5)


def test_sync_loss_ignores_steps_where_the_demo_moves_one_arm_only(cfg):
    valid = torch.ones(1, 10, dtype=torch.bool)
    one_arm_demo = chunk(0.2, 0.0)
    assert sync_loss(chunk(0.2, 0.0), one_arm_demo, valid, cfg).item() == 0.0
    padded = valid.clone()
    padded[:, :] = False
    assert sync_loss(chunk(0.2, 0.05), chunk(0.2, 0.2), padded, cfg).item() == 0.0


def test_sync_loss_has_gradients(cfg):
    pred = chunk(0.2, 0.1).requires_grad_(True)
    loss = sync_loss(pred, chunk(0.2, 0.2), torch.ones(1, 10, dtype=torch.bool), cfg)
    loss.backward()
    assert pred.grad is not None and pred.grad.abs().sum() > 0


def test_registered_with_lerobot():
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class
    from lerobot.utils.import_utils import register_third_party_plugins

    register_third_party_plugins()
    assert PreTrainedConfig.get_choice_class("act_sync") is ACTSyncConfig
    assert get_policy_class("act_sync").__name__ == "ACTSyncPolicy"
    with pytest.raises(ValueError, match="sync_loss_weight"):
        ACTSyncConfig(sync_loss_weight=-1.0, pretrained_backbone_weights=None)


def test_two_step_training_logs_sync_loss(recorded, tmp_path, tiny_policy_args):
    out = tmp_path / "sync"
    res = subprocess.run(
        [
            str(BIN / "bimanual-train"),
            f"--config={ROOT}/configs/train/cube_transfer_act_sync.yaml",
            f"--dataset.repo_id={recorded['repo_id']}",
            f"--dataset.root={recorded['root']}",
            f"--output_dir={out}",
            "--steps=2",
            "--batch_size=2",
            "--log_freq=1",
            "--save_freq=2",
            *tiny_policy_args["act"],
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert res.returncode == 0, res.stderr[-2500:]
    assert "loss=" in res.stderr  # the progress bar carries the loss
    assert (out / "checkpoints" / "last" / "pretrained_model" / "model.safetensors").is_file()
    from bimanual.evaluate import load_policy

    policy, *_ = load_policy(out / "checkpoints" / "last" / "pretrained_model", "cpu", None)
    assert type(policy).__name__ == "ACTSyncPolicy" and policy.config.sync_loss_weight == 0.1
