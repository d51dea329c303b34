"""Name -> class registries for embodiments, tasks and experts.

Built-in and third-party plugins register the same way: through a Python entry-point group
(``sim_tasks.embodiments``, ``sim_tasks.tasks``, ``sim_tasks.experts``) declared in their distribution's
metadata. ``register()`` adds one in-process (tests, notebooks) without installing anything.

Experts are registered under their task's name (``cube_transfer``, the task's expert for the embodiments
its ``embodiments`` attribute names) or under ``<task>@<embodiment>`` (an expert for that one embodiment);
``expert_for(task, embodiment)`` is the lookup. A task supports an embodiment *family*
(``embodiments_in_family``): every registered embodiment of that family, so registering a variant of a
robot adds it to the tasks written for the robot, with no task edited.
"""

from __future__ import annotations

import importlib.metadata
import warnings
from collections.abc import Callable, Iterator
from typing import Any


class UnknownNameError(KeyError):
    """Raised for a name that no plugin registered; its message lists the known names."""

    def __str__(self) -> str:  # KeyError quotes its message; keep it a plain sentence.
        return str(self.args[0])


def _is_snake(name: str) -> bool:
    return name.isidentifier() and name.lower() == name


class Registry[T]:
    """A registry filled lazily from one entry-point group plus explicit ``register`` calls.

    ``qualified=True`` also accepts names ``<name>@<qualifier>`` (both parts snake_case).
    """

    def __init__(self, kind: str, group: str, qualified: bool = False) -> None:
        self.kind = kind
        self.group = group
        self.qualified = qualified
        self._entries: dict[str, Callable[[], type[T]]] = {}
        self._loaded: dict[str, type[T]] = {}
        self._scanned = False

    def _scan(self) -> None:
        if self._scanned:
            return
        self._scanned = True
        for ep in importlib.metadata.entry_points(group=self.group):
            self._entries.setdefault(ep.name, ep.load)

    def _check_name(self, name: str) -> None:
        parts = name.split("@") if self.qualified else [name]
        if len(parts) > 2 or not all(_is_snake(p) for p in parts):
            form = "snake_case or snake_case@snake_case" if self.qualified else "snake_case"
            raise ValueError(f"{self.kind} name must be {form}, got {name!r}")

    def register(self, name: str, cls: type[T]) -> None:
        """Register ``cls`` under ``name`` (snake_case, unique)."""
        self._check_name(name)
        self._scan()
        if name in self._loaded and self._loaded[name] is not cls:
            raise ValueError(f"{self.kind} {name!r} is already registered")
        self._entries[name] = lambda: cls
        self._loaded[name] = cls

    def unregister(self, name: str) -> None:
        """Forget ``name`` for the rest of this process (undoes ``register``; tests, notebooks)."""
        self._scan()
        if name not in self._entries:
            raise UnknownNameError(f"unknown {self.kind} {name!r}")
        del self._entries[name]
        self._loaded.pop(name, None)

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
EXPERTS: Registry = Registry("expert", "sim_tasks.experts", qualified=True)


def family_members(family: str, default: str | None = None) -> tuple[str, ...]:
    """Registered embodiments whose ``family`` is ``family``: ``default`` (else the one named like the
    family) first, the others sorted. An embodiment plugin that fails to import is skipped with a warning."""
    members = []
    for name in EMBODIMENTS.names():
        try:
            cls = EMBODIMENTS.get(name)
        except Exception as exc:  # noqa: BLE001 - any import-time failure of a plugin
            warnings.warn(f"sim_tasks: embodiment plugin {name!r} failed to load: {exc}", stacklevel=2)
            continue
        if getattr(cls, "family", "") == family:
            members.append(name)
    first = default if default is not None else family
    return tuple(sorted(members, key=lambda n: (n != first, n)))


class embodiments_in_family:  # noqa: N801 - used like a value: ``supported_embodiments = embodiments_in_family(...)``
    """Class attribute of a task or an expert: the tuple of embodiments of one family, read when asked.

    ``supported_embodiments = embodiments_in_family("aloha")`` makes the task support every registered
    member of the ``aloha`` family (``aloha`` itself first, the task's default), including ones registered
    after the task class was defined.
    """

    def __init__(self, family: str, default: str | None = None) -> None:
        self.family = family
        self.default = default

    def __get__(self, obj: Any, owner: type | None = None) -> tuple[str, ...]:
        return family_members(self.family, self.default)

    def __repr__(self) -> str:
        return f"embodiments_in_family({self.family!r})"


def _drives(name: str, cls: type, task_cls: type) -> tuple[str, ...]:
    """The embodiments the expert registered as ``name`` drives."""
    declared = tuple(getattr(cls, "embodiments", ()) or ())
    if "@" in name:
        return (name.split("@", 1)[1], *declared)
    return declared or tuple(task_cls.supported_embodiments)


def expert_for(task: str, embodiment: str | None = None) -> type:
    """The scripted expert of ``task`` performed by ``embodiment`` (default: the task's first embodiment).

    Looks at ``<task>@<embodiment>`` first, then at the task's own expert ``<task>`` (which drives the
    embodiments its class's ``embodiments`` tuple names, default every embodiment the task supports),
    then at any other ``<task>@...`` expert whose ``embodiments`` include it. Raises UnknownNameError when
    no expert drives that pair.
    """
    task_cls = TASKS.get(task)
    emb = embodiment or task_cls.supported_embodiments[0]
    exact = f"{task}@{emb}"
    others = sorted(n for n in EXPERTS.names() if n.startswith(f"{task}@") and n != exact)
    candidates = [n for n in (exact, task, *others) if n in EXPERTS]
    if not candidates:
        raise UnknownNameError(
            f"no scripted expert for task {task!r} (experts: {', '.join(EXPERTS.names()) or 'none'})"
        )
    drives: list[str] = []
    for name in candidates:
        cls = EXPERTS.get(name)
        names = _drives(name, cls, task_cls)
        if emb in names:
            return cls
        drives += [n for n in names if n not in drives]
    raise UnknownNameError(
        f"no {task!r} expert drives embodiment {emb!r} (they drive: {', '.join(drives) or 'none'})"
    )
