"""Embodiment plugins. Look them up by name with ``sim_tasks.registry.EMBODIMENTS``."""

from sim_tasks.embodiments.base import (
    Embodiment,
    Gripper,
    Humanoid,
    IKResult,
    ParallelGripper,
    PinchZone,
    SiteIK,
)

__all__ = ["Embodiment", "Gripper", "Humanoid", "IKResult", "ParallelGripper", "PinchZone", "SiteIK"]
