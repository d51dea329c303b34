"""Processors of ``moe``: lerobot's default pipelines (mean/std normalization of every input and the action
from the dataset stats, batching, device placement; the inverse on the way out), as ``closed_loop``'s."""

from __future__ import annotations

from typing import Any

import torch
from lerobot.processor import PolicyAction, PolicyProcessorPipeline, make_default_pre_post_processors

from bimanual.policies.moe.configuration_moe import MoEConfig


def make_moe_pre_post_processors(
    config: MoEConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """(pre, post) processor pipelines; the normalization modes come from ``config.normalization_mapping``."""
    return make_default_pre_post_processors(config, dataset_stats, normalizer_device=config.device)
