"""The task interface: scene objects, episode initialization, observations, reward terms, success.

A task never steps physics and never touches the robot's actuators; it reads the state through
``(model, data)`` and the embodiment's named accessors.

Per control step the env calls ``after_step`` (episode bookkeeping) and then ``step_result`` once: the
metrics, reward terms and failure tags of that state, computed together so that a quantity they share
(a fold score, a particle count) is measured once. The default ``step_result`` calls ``evaluate``,
``reward_terms`` and ``failure_tags``, so a task (or plugin) that implements only those still works.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field
from typing import Any, ClassVar, cast

import mujoco
import numpy as np

from sim_tasks.checks import ConfigChecks
from sim_tasks.embodiments.base import Embodiment

#: failure-mode tags an evaluation may count (tasks use a subset)
FAILURE_TAGS = ("temporal_desync", "grasp_slip", "contact_collision", "wrong_sequence", "overshoot")


@dataclass(frozen=True)
class TaskConfig(ConfigChecks):
    """Settings common to every task; tasks subclass it with their own fields (SI units) and validate them
    with the ``check_*`` helpers of ``ConfigChecks``."""

    episode_steps: int = 300
    control_hz: int = 50
    terminate_on_success: bool = False

    def __post_init__(self) -> None:
        self.check_positive("episode_steps", "control_hz")


@dataclass(frozen=True)
class StepResult:
    """What a task reports about one state: ``metrics`` (``evaluate``'s dict, always with ``success``),
    ``reward_terms`` (the env's reward is their sum) and ``failure_tags`` (a subset of FAILURE_TAGS)."""

    metrics: dict[str, Any]
    reward_terms: dict[str, float]
    failure_tags: list[str] = field(default_factory=list)

    @property
    def success(self) -> bool:
        return bool(self.metrics["success"])

    @property
    def reward(self) -> float:
        """Sum of the reward terms."""
        return float(sum(self.reward_terms.values()))


class Task[C: TaskConfig](abc.ABC):
    """One manipulation task over its config type ``C``. Subclasses set the class attributes and implement
    the hooks; ``config_cls`` must be ``C`` (e.g. ``class PourTask(Task[PourConfig])``,
    ``config_cls = PourConfig``)."""

    #: registry name (snake_case) and gymnasium id stem (``sim_tasks/<gym_name>-v<version>``)
    name: ClassVar[str] = ""
    gym_name: ClassVar[str] = ""
    version: ClassVar[int] = 0
    #: the language instruction stored with every recorded frame
    description: ClassVar[str] = ""
    #: embodiments this task is written for
    supported_embodiments: ClassVar[tuple[str, ...]] = ()
    #: the scene file in ``sim_tasks/assets``
    scene_file: ClassVar[str] = ""
    config_cls: ClassVar[type[TaskConfig]] = TaskConfig

    def __init__(self, config: C | None = None, **overrides: Any) -> None:
        base: TaskConfig = config or self.config_cls()
        if overrides:
            fields = dict(base.__dict__)
            unknown = set(overrides) - set(fields)
            if unknown:
                raise ValueError(f"unknown {self.name} option(s): {', '.join(sorted(unknown))}")
            fields.update(overrides)
            base = self.config_cls(**fields)
        # config_cls is C by the class contract (a ClassVar cannot name the type parameter)
        self.config: C = cast(C, base)

    # ----- scene -----
    def build(self, spec: mujoco.MjSpec) -> None:  # noqa: B027 - optional hook
        """Edit the loaded scene spec (e.g. resize objects from config). Default: nothing."""

    @abc.abstractmethod
    def bind(self, model: mujoco.MjModel, embodiment: Embodiment) -> None:
        """Resolve object names to indices."""

    # ----- episode -----
    @abc.abstractmethod
    def initialize_episode(
        self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator
    ) -> None:
        """Randomize object poses and reset the task's own episode state."""

    def after_step(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:  # noqa: B027 - optional hook
        """Update episode state (stages, counters) once per control step. Default: nothing."""

    @property
    @abc.abstractmethod
    def environment_state_names(self) -> list[str]:
        """Names of the privileged object-state values, in order."""

    @abc.abstractmethod
    def environment_state(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        """Privileged object state (float32), ordered as ``environment_state_names``."""

    @abc.abstractmethod
    def reward_terms(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, float]:
        """Reward terms; the env's reward is their sum."""

    @abc.abstractmethod
    def evaluate(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, Any]:
        """Task metrics; always contains ``success`` (bool)."""

    def episode_failed(self) -> bool:
        """True once the episode cannot succeed any more and should end (a fallen humanoid).

        Read by the env after ``after_step``; default: never (manipulation tasks run to their length).
        """
        return False

    def failure_tags(self, model: mujoco.MjModel, data: mujoco.MjData) -> list[str]:
        """Failure modes observed so far this episode (subset of FAILURE_TAGS). Default: none."""
        return []

    def step_result(self, model: mujoco.MjModel, data: mujoco.MjData) -> StepResult:
        """Metrics, reward terms and failure tags of the current state, in one call.

        The env calls it once per step (after ``after_step``) and once at reset. Override it to compute
        what ``evaluate`` and ``reward_terms`` share only once; the result must equal what the three
        separate methods return. Default: the three methods (reward terms first, as the env always did).
        """
        terms = self.reward_terms(model, data)
        metrics = self.evaluate(model, data)
        return StepResult(metrics=metrics, reward_terms=terms, failure_tags=self.failure_tags(model, data))

    # ----- state save / restore for the task's own episode variables -----
    def get_state(self) -> dict[str, Any]:
        """The task's episode variables (for env save/restore). Default: none."""
        return {}

    def set_state(self, state: dict[str, Any]) -> None:  # noqa: B027 - optional hook
        """Restore what ``get_state`` returned."""
