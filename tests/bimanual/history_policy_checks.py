"""Helpers of the history-policy tests (``test_closed_loop.py``, ``test_moe.py``): tiny features, a random
training batch for them, a few optimizer steps on it, and the check that lerobot's pre/post-processors of
such a config mean/std normalize state, environment state and action. Imported by those test modules
(pytest puts this folder on ``sys.path``)."""

from __future__ import annotations

import torch


def features(state: int = 5, env: int = 3, action: int = 4, image: tuple[int, int, int] | None = None):
    """``input_features`` / ``output_features`` keyword arguments of a config: state, environment state, an
    optional ``top`` camera, and the action."""
    from lerobot.configs.types import FeatureType, PolicyFeature

    inputs = {
        "observation.state": PolicyFeature(FeatureType.STATE, (state,)),
        "observation.environment_state": PolicyFeature(FeatureType.ENV, (env,)),
    }
    if image is not None:
        inputs["observation.images.top"] = PolicyFeature(FeatureType.VISUAL, image)
    outputs = {"action": PolicyFeature(FeatureType.ACTION, (action,))}
    return {"input_features": inputs, "output_features": outputs}


def assert_mean_std_processors(cfg) -> None:
    """lerobot's processors for ``cfg`` (with the default ``features()``) normalize the state *and* the
    environment state by the dataset's mean/std, add a batch axis, and unnormalize the action."""
    from lerobot.policies.factory import make_pre_post_processors

    stats = {
        k: {"mean": torch.full((n,), 2.0), "std": torch.full((n,), 4.0)}
        for k, n in (("observation.state", 5), ("observation.environment_state", 3), ("action", 4))
    }
    pre, post = make_pre_post_processors(cfg, dataset_stats=stats)
    out = pre(
        {"observation.state": torch.full((5,), 6.0), "observation.environment_state": torch.full((3,), 2.0)}
    )
    assert torch.allclose(out["observation.state"], torch.ones(1, 5))
    assert torch.allclose(out["observation.environment_state"], torch.zeros(1, 3))
    assert torch.allclose(post(torch.ones(1, 4)), torch.full((1, 4), 6.0))


def batch(n: int = 8, t: int = 4, chunk: int = 1, seed: int = 1) -> dict[str, torch.Tensor]:
    """A random training batch for the default ``features()``: ``n`` histories of ``t`` frames, ``chunk``
    actions each (none padded)."""
    gen = torch.Generator().manual_seed(seed)
    return {
        "observation.state": torch.randn(n, t, 5, generator=gen),
        "observation.environment_state": torch.randn(n, t, 3, generator=gen),
        "action": torch.randn(n, chunk, 4, generator=gen),
        "action_is_pad": torch.zeros(n, chunk, dtype=torch.bool),
    }


def fit(policy, batch: dict[str, torch.Tensor], steps: int, lr: float = 3e-3) -> list[tuple[float, dict]]:
    """``steps`` Adam steps on ``policy.forward``'s loss for one fixed batch: each step's (loss, logged
    dict)."""
    opt = torch.optim.Adam(policy.parameters(), lr=lr)
    history = []
    for _ in range(steps):
        loss, info = policy.forward(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
        history.append((loss.item(), info))
    return history
