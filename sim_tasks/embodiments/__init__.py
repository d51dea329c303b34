"""Embodiment plugins. Look them up by name with ``sim_tasks.registry.EMBODIMENTS``."""

from sim_tasks.embodiments.base import Embodiment, IKResult

__all__ = ["Embodiment", "IKResult"]
