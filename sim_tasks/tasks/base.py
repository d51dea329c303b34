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
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar, cast, get_args

import mujoco
import numpy as np

from sim_tasks.checks import ConfigChecks, positive
from sim_tasks.embodiments.base import Embodiment

#: failure-mode tags an evaluation may count (tasks use a subset): the product's five, then ``stalled`` (the
#: time ran out before the task's main motion started, with no other fault: a policy that waits)
FAILURE_TAGS = (
    "temporal_desync",
    "grasp_slip",
    "contact_collision",
    "wrong_sequence",
    "overshoot",
    "stalled",
)


@dataclass(frozen=True)
class TaskConfig(ConfigChecks):
    """Settings common to every task; tasks subclass it with their own fields (SI units). A rule on one
    field is declared with it (``positive``, ``at_least``, ``within`` from ``sim_tasks.checks``); rules
    across fields go in the subclass's ``__post_init__`` (after ``super().__post_init__()``), written with
    the ``check_*`` helpers of ``ConfigChecks`` where one fits.

    Two rules hold by field name for every task: a ``*_range*`` field (``cube_x_range_m``, ``vx_range``) is
    a (low, high) pair with low <= high, and a ``reward_*`` scale is a finite number.
    """

    episode_steps: int = positive(300)
    control_hz: int = positive(50)
    terminate_on_success: bool = False

    def __post_init__(self) -> None:
        names = [f.name for f in fields(self)]
        self.check_ranges(*(n for n in names if "_range" in n))
        self.check_finite(*(n for n in names if n.startswith("reward_")))
        self.check_declared()


def sample_planar_pose(
    rng: np.random.Generator,
    x_range: tuple[float, float],
    y_range: tuple[float, float],
    yaw_range: tuple[float, float],
) -> tuple[float, float, float]:
    """An object's (x, y, yaw) drawn uniformly from the ranges, in that order (one draw each)."""
    return float(rng.uniform(*x_range)), float(rng.uniform(*y_range)), float(rng.uniform(*yaw_range))


def joint_address(model: mujoco.MjModel, name: str) -> tuple[int, int]:
    """(qpos address, dof address) of the joint ``name``."""
    joint = model.joint(name)
    return int(joint.qposadr[0]), int(joint.dofadr[0])


def place_free_body(data: mujoco.MjData, qadr: int, dofadr: int, pos: Any, quat: Any) -> None:
    """Put the free-joint body whose qpos starts at ``qadr`` (qvel at ``dofadr``) at ``pos`` with orientation
    ``quat`` (wxyz), at rest."""
    data.qpos[qadr : qadr + 3] = pos
    data.qpos[qadr + 3 : qadr + 7] = quat
    data.qvel[dofadr : dofadr + 6] = 0.0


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
    the hooks.

    Three attributes follow from the others unless a class sets them: ``config_cls`` is the config type
    argument (``class PourTask(Task[PourConfig])`` gives ``PourConfig``), ``gym_name`` is ``name`` in
    CamelCase (``towel_fold`` -> ``TowelFold``) and ``scene_file`` is ``<name>.xml`` where no base class
    names one.
    """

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

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if "config_cls" not in cls.__dict__:
            # the class's own generic bases only: an inherited __orig_bases__ names the parent's argument
            for base in cls.__dict__.get("__orig_bases__", ()):
                args = get_args(base)
                if args and isinstance(args[0], type) and issubclass(args[0], TaskConfig):
                    cls.config_cls = args[0]
                    break
        own_name = cls.__dict__.get("name")
        if own_name and "gym_name" not in cls.__dict__:
            cls.gym_name = "".join(part.capitalize() for part in own_name.split("_"))
        if own_name and not cls.scene_file:
            cls.scene_file = f"{own_name}.xml"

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
        self._tags: set[str] = set()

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
        """Randomize object poses and reset the task's own episode state (the env has already cleared the
        failure tags)."""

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

    def tag_failure(self, tag: str) -> None:
        """Record that failure mode ``tag`` (one of FAILURE_TAGS) happened this episode."""
        if tag not in FAILURE_TAGS:
            raise ValueError(f"unknown failure tag {tag!r} (known: {', '.join(FAILURE_TAGS)})")
        self._tags.add(tag)

    def clear_failure_tags(self) -> None:
        """Forget the failure modes recorded so far (a new episode: the env calls it before every
        ``initialize_episode``, so a task need not)."""
        self._tags = set()

    def failure_tags(self, model: mujoco.MjModel, data: mujoco.MjData) -> list[str]:
        """Failure modes observed so far this episode (subset of FAILURE_TAGS). Default: the ones recorded
        with ``tag_failure`` since the last ``clear_failure_tags``, sorted."""
        return sorted(self._tags)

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
        """The task's episode variables (for env save/restore). Default: the recorded failure tags; a task
        with more adds its own to ``super().get_state()``."""
        return {"tags": sorted(self._tags)}

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore what ``get_state`` returned."""
        self._tags = set(state.get("tags", ()))
