"""Processors of ``moe``: lerobot's default pipelines, as ``closed_loop``'s (mean/std normalization of every
input and the action from the dataset stats, batching, device placement; the inverse on the way out).
lerobot finds the function by its name in this module."""

from bimanual.policies.closed_loop.processor_closed_loop import (
    make_closed_loop_pre_post_processors as make_moe_pre_post_processors,
)

__all__ = ["make_moe_pre_post_processors"]
