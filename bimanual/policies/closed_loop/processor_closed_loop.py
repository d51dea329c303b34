"""Processors of ``closed_loop``: lerobot's default pipelines (mean/std normalization of every input and
the action from the dataset stats, batching, device placement; the inverse on the way out)."""

from __future__ import annotations

from typing import Any

import torch
from lerobot.processor import PolicyAction, PolicyProcessorPipeline, make_default_pre_post_processors

from bimanual.policies.closed_loop.configuration_closed_loop import ClosedLoopConfig


def make_closed_loop_pre_post_processors(
    config: ClosedLoopConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """(pre, post) processor pipelines; the normalization modes come from ``config.normalization_mapping``."""
    return make_default_pre_post_processors(config, dataset_stats, normalizer_device=config.device)
