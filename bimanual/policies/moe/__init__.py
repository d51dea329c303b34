"""Mixture-of-experts policy over a short observation history (``--policy.type=moe``)."""

from bimanual.policies.moe.configuration_moe import MoEConfig

__all__ = ["MoEConfig"]
