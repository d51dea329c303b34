"""The "equal active parameters" baseline of a ``moe`` config: the ``closed_loop`` MLP over the same inputs
whose parameter count is closest to what the MoE runs per sample (backbone + gate + ``top_k`` heads)."""

from __future__ import annotations

from typing import Any

from bimanual.policies.moe.configuration_moe import MoEConfig


def moe_parameter_counts(config: MoEConfig) -> dict[str, int]:
    """``MoEModel.parameter_counts()`` of a model built from ``config`` (its features must be set)."""
    from bimanual.policies.moe.modeling_moe import MoEModel

    return MoEModel(config).parameter_counts()


def mlp_parameter_count(config: MoEConfig, hidden_dim: int, n_layers: int) -> int:
    """Parameters of a ``closed_loop`` MLP (``hidden_dim`` x ``n_layers``) on ``config``'s features."""
    from bimanual.policies.closed_loop.configuration_closed_loop import ClosedLoopConfig
    from bimanual.policies.closed_loop.modeling_closed_loop import ClosedLoopModel

    cl = ClosedLoopConfig(
        device="cpu",
        input_features=dict(config.input_features),
        output_features=dict(config.output_features),
        n_obs_steps=config.n_obs_steps,
        chunk_size=config.chunk_size,
        n_action_steps=config.n_action_steps,
        backbone="mlp",
        hidden_dim=hidden_dim,
        n_layers=n_layers,
        image_feature_dim=config.image_feature_dim,
    )
    return sum(p.numel() for p in ClosedLoopModel(cl).parameters())


def equal_active_mlp(config: MoEConfig, n_layers: int = 3) -> dict[str, Any]:
    """The width of the ``n_layers`` MLP whose parameter count is closest to the MoE's active count.

    Returns ``{"hidden_dim", "n_layers", "mlp_parameters", "moe": MoE counts}``; the count grows with the
    width, so a bisection finds it.
    """
    counts = moe_parameter_counts(config)
    target = counts["active"]
    lo, hi = 1, 2
    while mlp_parameter_count(config, hi, n_layers) < target:
        lo, hi = hi, hi * 2
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if mlp_parameter_count(config, mid, n_layers) < target:
            lo = mid
        else:
            hi = mid
    best = min((lo, hi), key=lambda h: abs(mlp_parameter_count(config, h, n_layers) - target))
    return {
        "hidden_dim": best,
        "n_layers": n_layers,
        "mlp_parameters": mlp_parameter_count(config, best, n_layers),
        "moe": counts,
    }
