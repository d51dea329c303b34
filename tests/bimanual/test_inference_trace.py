"""The traced Diffusion UNet that evaluation swaps in: same actions as eager, same weights, any batch."""

from __future__ import annotations

import copy

import pytest
import torch

from bimanual.evaluate import TracedUnet, trace_for_inference


def _policy():
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
    from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy

    cfg = DiffusionConfig(
        n_obs_steps=2,
        horizon=16,
        n_action_steps=8,
        noise_scheduler_type="DDIM",
        num_inference_steps=3,
        down_dims=[32, 64],
        kernel_size=5,
        n_groups=8,
        diffusion_step_embed_dim=32,
        prediction_type="sample",
        input_features={
            "observation.state": PolicyFeature(type=FeatureType.STATE, shape=(6,)),
            "observation.environment_state": PolicyFeature(type=FeatureType.ENV, shape=(3,)),
        },
        output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(6,))},
        device="cpu",
    )
    torch.manual_seed(0)
    return DiffusionPolicy(cfg).eval()


@pytest.mark.parametrize("batch_sizes", [(1, 4, 1)])
def test_traced_unet_matches_eager_and_keeps_the_weights(batch_sizes):
    eager = _policy()
    traced = copy.deepcopy(eager)
    trace_for_inference(traced)
    trace_for_inference(traced)  # idempotent
    assert isinstance(traced.diffusion.unet, TracedUnet)
    assert not isinstance(traced.diffusion.unet.unet, TracedUnet)
    # the registered submodule is still the eager UNet: weights and their names unchanged
    sd_e, sd_t = eager.state_dict(), traced.state_dict()
    assert sd_e.keys() == sd_t.keys()
    assert all(torch.equal(sd_e[k], sd_t[k]) for k in sd_e)
    for b in batch_sizes:
        obs = {"observation.state": torch.randn(b, 2, 6)}
        obs["observation.environment_state"] = torch.randn(b, 2, 3)
        noise = torch.randn(b, 16, 6)
        with torch.inference_mode():
            cond = eager.diffusion._prepare_global_conditioning(obs)
            want = eager.diffusion.conditional_sample(b, global_cond=cond, noise=noise)
            got = traced.diffusion.conditional_sample(b, global_cond=cond, noise=noise)
        assert got.shape == (b, 16, 6)
        assert torch.allclose(got, want, atol=1e-6, rtol=0), (got - want).abs().max()
    assert len(traced.diffusion.unet._traces) == 2  # one trace per input shape, reused


def test_other_policies_are_left_alone():
    class Plain(torch.nn.Module):
        pass

    policy = Plain()
    trace_for_inference(policy)
    assert not hasattr(policy, "diffusion")


def test_trace_follows_changed_weights_and_training():
    policy = _policy()
    trace_for_inference(policy)
    unet = policy.diffusion.unet
    x, t, cond = torch.randn(1, 16, 6), torch.tensor([5]), torch.randn(1, 2 * (6 + 3))
    with torch.inference_mode():
        first = unet(x, t, global_cond=cond)
    # an in-place change of the weights (what an optimizer step or load_state_dict does)
    with torch.no_grad():
        for p in unet.unet.parameters():
            p.mul_(1.5)
    with torch.inference_mode():
        second = unet(x, t, global_cond=cond)
        eager = unet.unet(x, t, global_cond=cond)
    assert not torch.allclose(first, second)
    assert torch.allclose(second, eager, atol=1e-6, rtol=0)
    # with gradients on (training), the eager UNet runs: the loss reaches the weights
    out = unet(x, t, global_cond=cond)
    out.sum().backward()
    assert all(p.grad is not None for p in unet.unet.parameters() if p.requires_grad)
