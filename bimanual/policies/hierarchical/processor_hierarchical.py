"""Processors of ``hierarchical``: lerobot's default pipelines with every feature ``IDENTITY`` (batching and
device placement; the policy's parts normalize themselves, see the config)."""

from __future__ import annotations

from typing import Any

import torch
from lerobot.processor import PolicyAction, PolicyProcessorPipeline, make_default_pre_post_processors

from bimanual.policies.hierarchical.configuration_hierarchical import HierarchicalConfig


def make_hierarchical_pre_post_processors(
    config: HierarchicalConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """(pre, post) processor pipelines."""
    return make_default_pre_post_processors(config, dataset_stats, normalizer_device=config.device)
