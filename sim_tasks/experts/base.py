"""Scripted experts: end-effector waypoint plans turned into joint targets by the embodiment's IK.

An expert acts through the env's normal action interface only; it may read privileged state
(object poses) to plan, as a scripted demonstrator does. Randomness (waypoint noise) comes from the
generator handed to ``reset``, normally the env's own ``np_random`` after ``env.reset(seed=...)``.
"""

from __future__ import annotations

import abc
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from sim_tasks.env import BimanualEnv
from sim_tasks.geometry import mat_to_quat, quat_to_mat, slerp


@dataclass(frozen=True)
class Target:
    """Where an effector should be at the end of a segment: tool position, rotation, gripper (0..1)."""

    pos: np.ndarray
    mat: np.ndarray
    gripper: float


#: a target, or a function that computes it from the env when its segment starts
TargetLike = Target | Callable[[BimanualEnv], Target]


@dataclass
class Segment:
    """One timed piece of a plan; effectors not named keep their previous target."""

    duration_s: float
    targets: dict[str, TargetLike] = field(default_factory=dict)
    name: str = ""


def hold(side: str, gripper: float) -> Callable[[BimanualEnv], Target]:
    """A target that keeps ``side``'s effector where it is when its segment starts, with a new gripper
    command (close on a part, let go of it)."""

    def target(env: BimanualEnv) -> Target:
        return Target(*env.embodiment.effector_pose(env.data, side), gripper)

    return target


def back_off(side: str, distance_m: float, rise_m: float = 0.0) -> Callable[[BimanualEnv], Target]:
    """A target ``distance_m`` back along ``side``'s approach axis (tool x) from where the effector is when
    its segment starts, and ``rise_m`` up, gripper open: leaving a released part without dragging it."""

    def target(env: BimanualEnv) -> Target:
        pos, mat = env.embodiment.effector_pose(env.data, side)
        return Target(pos - distance_m * mat[:, 0] + (0.0, 0.0, rise_m), mat, 1.0)

    return target


def min_jerk(s: float) -> float:
    """Minimum-jerk time scaling of s in [0, 1]."""
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


class Expert(abc.ABC):
    """A demonstrator for one task: ``reset(rng)`` after ``env.reset``, then ``act(obs)`` every step."""

    name: str = ""
    #: True when ``act(obs)`` gives a sound label in any state the env reaches, not only along its own
    #: plan: it plans from the measured state (or absolute targets), so that it can label the states a
    #: learner visits (DAgger, ``bimanual-dagger``). False: only its own rollouts are demonstrations.
    labels_any_state: ClassVar[bool] = False

    def __init__(self, env: BimanualEnv, noise_m: float = 0.0) -> None:
        if noise_m < 0:
            raise ValueError(f"noise_m must be >= 0, got {noise_m}")
        self.env = env
        self.noise_m = noise_m

    @abc.abstractmethod
    def reset(self, rng: np.random.Generator) -> None:
        """Plan the episode from the env's current (just reset) state."""

    @abc.abstractmethod
    def act(self, obs: dict) -> np.ndarray:
        """The next action."""

    @property
    @abc.abstractmethod
    def done(self) -> bool:
        """True once the plan has run out (the episode can end)."""


class WaypointExpert(Expert):
    """Follows a list of ``Segment``s with min-jerk Cartesian interpolation and per-step IK.

    It labels any state: its targets are absolute poses (objects' poses read when a segment starts) and
    the IK solves from the measured joints, so off its own path it still points at the plan.
    """

    labels_any_state = True

    @abc.abstractmethod
    def plan(self, rng: np.random.Generator) -> list[Segment]:
        """The segments of this episode."""

    def reset(self, rng: np.random.Generator) -> None:
        self._rng = rng
        self._segments = self.plan(rng)
        env = self.env
        state = env.embodiment.observe(env.model, env.data)
        self._action = env.embodiment.action_from_state(state).astype(np.float64)
        self._start: dict[str, Target] = {}
        self._goal: dict[str, Target] = {}
        for eff in env.embodiment.effectors:
            pos, mat = env.embodiment.effector_pose(env.data, eff)
            gi = env.embodiment.gripper_action_index(eff)
            grip = float(self._action[gi]) if gi is not None else 0.0
            self._goal[eff] = Target(pos, mat, grip)
        self._q = {
            e: self._action[env.embodiment.limb_action_slice(e)].copy() for e in env.embodiment.effectors
        }
        self._seg_index = -1
        self._seg_step = 0
        self._seg_steps = 0
        self._finished = False

    @property
    def done(self) -> bool:
        return self._finished

    def _advance(self) -> None:
        self._seg_index += 1
        if self._seg_index >= len(self._segments):
            self._finished = True
            return
        seg = self._segments[self._seg_index]
        self._start = dict(self._goal)
        for eff, tgt in seg.targets.items():
            resolved = tgt(self.env) if callable(tgt) else tgt
            if self.noise_m > 0:
                resolved = Target(
                    resolved.pos + self._rng.normal(0.0, self.noise_m, 3), resolved.mat, resolved.gripper
                )
            self._goal[eff] = resolved
        self._seg_steps = max(1, round(seg.duration_s / self.env.control_dt))
        self._seg_step = 0

    def act(self, obs: dict) -> np.ndarray:
        if not self._finished and self._seg_step >= self._seg_steps:
            self._advance()
        if self._finished:
            return self._action.astype(np.float32)
        self._seg_step += 1
        s = min_jerk(self._seg_step / self._seg_steps)
        env, emb = self.env, self.env.embodiment
        for eff in emb.effectors:
            a, b = self._start[eff], self._goal[eff]
            pos = a.pos + s * (b.pos - a.pos)
            mat = quat_to_mat(slerp(mat_to_quat(a.mat), mat_to_quat(b.mat), s))
            if a is not b:
                res = emb.solve_ik(env.model, env.data, eff, pos, mat, q_init=self._q[eff])
                self._q[eff] = res.qpos
            self._action[emb.limb_action_slice(eff)] = self._q[eff]
            gi = emb.gripper_action_index(eff)
            if gi is not None:
                self._action[gi] = a.gripper + s * (b.gripper - a.gripper)
        return self._action.astype(np.float32)
