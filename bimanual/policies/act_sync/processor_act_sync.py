"""Processors of ``act_sync``: exactly ACT's (normalization from dataset stats, device placement)."""

from __future__ import annotations

from lerobot.policies.act.processor_act import make_act_pre_post_processors


def make_act_sync_pre_post_processors(config, dataset_stats=None):
    """Same pipelines as ACT."""
    return make_act_pre_post_processors(config, dataset_stats=dataset_stats)
