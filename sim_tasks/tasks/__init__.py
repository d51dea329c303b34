"""Task plugins. Look them up by name with ``sim_tasks.registry.TASKS``."""

from sim_tasks.tasks.base import FAILURE_TAGS, Task, TaskConfig

__all__ = ["FAILURE_TAGS", "Task", "TaskConfig"]
