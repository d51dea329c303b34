"""Scripted experts, registered under their task's name in ``sim_tasks.registry.EXPERTS``."""

from sim_tasks.experts.base import Expert, Segment, Target, WaypointExpert

__all__ = ["Expert", "Segment", "Target", "WaypointExpert"]
