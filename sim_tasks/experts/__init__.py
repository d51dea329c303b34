"""Scripted experts, registered in ``sim_tasks.registry.EXPERTS`` under their task's name (or as
``<task>@<embodiment>``); ``sim_tasks.registry.expert_for(task, embodiment)`` is the lookup."""

from sim_tasks.experts.base import Expert, Segment, Target, WaypointExpert

__all__ = ["Expert", "Segment", "Target", "WaypointExpert"]
