"""The act_sync policy plugin: its loss, its registration with lerobot, a short training."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from bimanual.policies.act_sync.configuration_act_sync import ACTSyncConfig
from bimanual.policies.act_sync.modeling_act_sync import sync_loss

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
    return ACTSyncConfig(embodiment="aloha", pretrained_backbone_weights=None)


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


def test_arm_layout_comes_from_the_embodiment():
    aloha = ACTSyncConfig(embodiment="aloha", pretrained_backbone_weights=None)
    assert aloha.left_arm_indices == [0, 1, 2, 3, 4, 5] and aloha.right_arm_indices == [7, 8, 9, 10, 11, 12]
    h1 = ACTSyncConfig(embodiment="h1_2", pretrained_backbone_weights=None)
    assert h1.left_arm_indices == list(range(13, 19)) and h1.right_arm_indices == list(range(20, 26))
    # explicit indices win over the embodiment's
    own = ACTSyncConfig(
        embodiment="h1_2", left_arm_indices=[0], right_arm_indices=[1], pretrained_backbone_weights=None
    )
    assert own.left_arm_indices == [0]


def test_sync_loss_on_a_humanoid_action_pairs_the_humanoid_arms():
    """h1_2 actions (27: legs 0-11, torso 12, arms 13-18 / 20-25, hands 19 / 26): arms moving in step and legs
    striding at unequal speeds. The humanoid's layout sees synchronised arms; ALOHA's indices (0-5 / 7-12,
    the old default) would compare the two legs and penalise a correct demo."""
    t = torch.arange(10, dtype=torch.float32)
    a = torch.zeros(1, 10, 27)
    a[0, :, 13] = 0.2 * t  # left shoulder
    a[0, :, 20] = 0.2 * t  # right shoulder, same speed
    a[0, :, 0] = 0.3 * t  # left hip yaw
    a[0, :, 7] = 0.1 * t  # right hip roll, a third of it
    valid = torch.ones(1, 10, dtype=torch.bool)
    h1 = ACTSyncConfig(embodiment="h1_2", pretrained_backbone_weights=None)
    assert sync_loss(a, a, valid, h1).item() == pytest.approx(0.0, abs=1e-10)
    aloha_layout = ACTSyncConfig(embodiment="aloha", pretrained_backbone_weights=None)
    assert sync_loss(a, a, valid, aloha_layout).item() > 0.5


def test_a_policy_without_an_arm_layout_is_refused():
    from lerobot.configs.types import FeatureType, PolicyFeature

    feats = {
        "observation.state": PolicyFeature(type=FeatureType.STATE, shape=(14,)),
        "observation.environment_state": PolicyFeature(type=FeatureType.ENV, shape=(3,)),
    }
    out = {"action": PolicyFeature(type=FeatureType.ACTION, shape=(14,))}
    cfg = ACTSyncConfig(pretrained_backbone_weights=None, input_features=feats, output_features=out)
    with pytest.raises(ValueError, match="arm layout"):
        cfg.validate_features()
    # a humanoid layout on a 14-dim (ALOHA) action is caught too
    cfg = ACTSyncConfig(
        embodiment="h1_2", pretrained_backbone_weights=None, input_features=feats, output_features=out
    )
    with pytest.raises(ValueError, match="outside the 14-dim action"):
        cfg.validate_features()


def test_registered_with_lerobot():
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class
    from lerobot.utils.import_utils import register_third_party_plugins

    register_third_party_plugins()
    assert PreTrainedConfig.get_choice_class("act_sync") is ACTSyncConfig
    assert get_policy_class("act_sync").__name__ == "ACTSyncPolicy"
    with pytest.raises(ValueError, match="sync_loss_weight"):
        ACTSyncConfig(sync_loss_weight=-1.0, pretrained_backbone_weights=None)


def test_two_step_training_logs_sync_loss(recorded, tmp_path, tiny_policy_args, cli):
    out = tmp_path / "sync"
    preset = ROOT / "configs" / "train" / "cube_transfer_act_sync.yaml"
    res = cli.train_two_steps(preset, recorded, out, *tiny_policy_args["act"])
    assert res.returncode == 0, res.stderr[-2500:]
    assert "loss=" in res.stderr  # the progress bar carries the loss
    assert (out / "checkpoints" / "last" / "pretrained_model" / "model.safetensors").is_file()
    from bimanual.evaluate import load_policy

    policy, *_ = load_policy(out / "checkpoints" / "last" / "pretrained_model", "cpu", None)
    assert type(policy).__name__ == "ACTSyncPolicy" and policy.config.sync_loss_weight == 0.1
    # bimanual-train took the arm layout from the dataset's embodiment, and the checkpoint keeps it
    assert policy.config.embodiment == "aloha" and policy.config.right_arm_indices == [7, 8, 9, 10, 11, 12]
