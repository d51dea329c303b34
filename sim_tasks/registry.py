"""Name -> class registries for embodiments, tasks and experts.

Built-in and third-party plugins register the same way: through a Python entry-point group
(``sim_tasks.embodiments``, ``sim_tasks.tasks``, ``sim_tasks.experts``) declared in their distribution's
metadata. ``register()`` adds one in-process (tests, notebooks) without installing anything.
"""

from __future__ import annotations

import importlib.metadata
from collections.abc import Callable, Iterator


class UnknownNameError(KeyError):
    """Raised for a name that no plugin registered; its message lists the known names."""

    def __str__(self) -> str:  # KeyError quotes its message; keep it a plain sentence.
        return str(self.args[0])


class Registry[T]:
    """A registry filled lazily from one entry-point group plus explicit ``register`` calls."""

    def __init__(self, kind: str, group: str) -> None:
        self.kind = kind
        self.group = group
        self._entries: dict[str, Callable[[], type[T]]] = {}
        self._loaded: dict[str, type[T]] = {}
        self._scanned = False

    def _scan(self) -> None:
        if self._scanned:
            return
        self._scanned = True
        for ep in importlib.metadata.entry_points(group=self.group):
            self._entries.setdefault(ep.name, ep.load)

    def register(self, name: str, cls: type[T]) -> None:
        """Register ``cls`` under ``name`` (snake_case, unique)."""
        if not name.isidentifier() or name.lower() != name:
            raise ValueError(f"{self.kind} name must be snake_case, got {name!r}")
        self._scan()
        if name in self._loaded and self._loaded[name] is not cls:
            raise ValueError(f"{self.kind} {name!r} is already registered")
        self._entries[name] = lambda: cls
        self._loaded[name] = cls

    def get(self, name: str) -> type[T]:
        """The class registered under ``name``; raises UnknownNameError listing the known names."""
        self._scan()
        if name not in self._entries:
            known = ", ".join(sorted(self._entries)) or "none"
            raise UnknownNameError(f"unknown {self.kind} {name!r} (known: {known})")
        if name not in self._loaded:
            self._loaded[name] = self._entries[name]()
        return self._loaded[name]

    def names(self) -> list[str]:
        """All registered names, sorted."""
        self._scan()
        return sorted(self._entries)

    def __contains__(self, name: object) -> bool:
        self._scan()
        return name in self._entries

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())


EMBODIMENTS: Registry = Registry("embodiment", "sim_tasks.embodiments")
TASKS: Registry = Registry("task", "sim_tasks.tasks")
EXPERTS: Registry = Registry("expert", "sim_tasks.experts")


def expert_for(task: str, embodiment: str | None = None) -> type:
    """The scripted expert of ``task`` performed by ``embodiment`` (default: the task's first embodiment).

    Experts are registered under their task's name; an expert class may narrow the embodiments it
    drives with an ``embodiments`` tuple (default: every embodiment the task supports). Raises
    UnknownNameError when no expert drives that pair.
    """
    task_cls = TASKS.get(task)
    emb = embodiment or task_cls.supported_embodiments[0]
    if task not in EXPERTS:
        raise UnknownNameError(f"no scripted expert for task {task!r} (experts: {', '.join(EXPERTS.names())})")
    cls = EXPERTS.get(task)
    drives = tuple(getattr(cls, "embodiments", ()) or task_cls.supported_embodiments)
    if emb not in drives:
        raise UnknownNameError(
            f"the {task!r} expert does not drive embodiment {emb!r} (it drives: {', '.join(drives)})"
        )
    return cls
