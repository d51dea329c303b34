"""Hierarchical humanoid controller: leg and arm policies run as one (``--policy.type=hierarchical``)."""

from bimanual.policies.hierarchical.configuration_hierarchical import HierarchicalConfig

__all__ = ["HierarchicalConfig"]
