"""Processors of ``hierarchical``: lerobot's default pipelines, as ``closed_loop``'s; with every feature
``IDENTITY`` in the config they batch and place on the device only (the policy's parts normalize
themselves). lerobot finds the function by its name in this module."""

from bimanual.policies.closed_loop.processor_closed_loop import (
    make_closed_loop_pre_post_processors as make_hierarchical_pre_post_processors,
)

__all__ = ["make_hierarchical_pre_post_processors"]
