"""Closed-loop MLP / GRU policy over a short observation history (``--policy.type=closed_loop``)."""

from bimanual.policies.closed_loop.configuration_closed_loop import ClosedLoopConfig

__all__ = ["ClosedLoopConfig"]
