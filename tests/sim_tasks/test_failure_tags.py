"""Every failure tag a task documents fires on a constructed case, in real MuJoCo.

``CASES`` is the coverage table: one row per (task, tag, how) built here, each driving the env with a
scripted bad action sequence (or putting an object where the failure leaves it) and asserting the tag in
``info["failure_tags"]``. ``COVERED_ELSEWHERE`` names the (task, tag) pairs whose constructed case already
lives in a task's own test file. The task module docstrings are the spec: every tag a task documents must be
in one of the two, and every tag in FAILURE_TAGS must fire in at least one task. The scripted expert's
episode on each case's seed (one shared check) carries no tag and succeeds, so the tags below come from the
constructed fault, not from the seed.
"""

from __future__ import annotations

import inspect
import re
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pytest

from sim_tasks import EXPERTS, TASKS
from sim_tasks.env import BimanualEnv
from sim_tasks.experts.aloha_poses import LEFT_FORWARD
from sim_tasks.experts.towel_fold import down_facing
from sim_tasks.tasks.base import FAILURE_TAGS, Task
from sim_tasks.tasks.towel_fold import TowelFoldConfig

#: the right tool pointing -x, towards the left arm (the mirror of LEFT_FORWARD)
RIGHT_FORWARD = np.diag([-1.0, -1.0, 1.0])
#: every construction starts from this seed; the expert's episode on it is clean for every task here
SEED = 0


# ----- env helpers -----
_ENVS: dict[tuple[str, str], BimanualEnv] = {}


def make(task: str, **options: Any) -> BimanualEnv:
    """A state-only env of ``task`` (no cameras, no renderer), cached per (task, options)."""
    key = (task, repr(sorted(options.items())))
    if key not in _ENVS:
        _ENVS[key] = BimanualEnv(task, cameras=None, render_mode=None, task_options=options or None)
    return _ENVS[key]


@pytest.fixture(scope="module", autouse=True)
def _close_envs():
    yield
    for env in _ENVS.values():
        env.close()
    _ENVS.clear()


def hold_action(env: BimanualEnv) -> np.ndarray:
    """The action that keeps every joint where it is now."""
    emb = env.embodiment
    return emb.action_from_state(emb.observe(env.model, env.data)).astype(np.float64)


def place_and_hold(
    env: BimanualEnv, qadr: int, pos, quat, steps: int, dofadr: int | None = None, push_n: float = 0.0,
    body: int | None = None,
) -> dict:
    """Put a free body at ``pos`` / ``quat`` (at rest when ``dofadr`` is given), then hold every joint
    for ``steps`` control steps, pressing the body down with ``push_n`` newtons; the last info."""
    d = env.data
    d.qpos[qadr : qadr + 3] = pos
    d.qpos[qadr + 3 : qadr + 7] = quat
    if dofadr is not None:
        d.qvel[dofadr : dofadr + 6] = 0.0
    mujoco.mj_forward(env.model, d)
    info: dict = {}
    a = hold_action(env)
    for _ in range(steps):
        if push_n:
            d.xfrc_applied[body, 2] = -push_n
        _, _, _, _, info = env.step(a)
    if push_n:
        d.xfrc_applied[body] = 0.0
    return info


def move_tools(
    env: BimanualEnv,
    goals: dict[str, tuple[np.ndarray, np.ndarray]],
    grippers: dict[str, float],
    steps: int,
    action: np.ndarray | None = None,
) -> dict:
    """Carry the named tools in a straight line from where they are to (position, rotation) in the first two
    thirds of ``steps`` control steps and hold them there for the rest (the arm's IK every step), with fixed
    gripper commands; other joints keep ``action`` (default: where they are). Returns the last step's info."""
    emb, m, d = env.embodiment, env.model, env.data
    action = hold_action(env) if action is None else action.copy()
    start = {side: emb.effector_pose(d, side)[0] for side in goals}
    for side, g in grippers.items():
        action[emb.gripper_action_index(side)] = g
    info: dict = {}
    for k in range(1, steps + 1):
        for side, (pos, mat) in goals.items():
            point = start[side] + min(1.0, k / max(1.0, 2 * steps / 3)) * (np.asarray(pos) - start[side])
            q_init = action[emb.limb_action_slice(side)]
            action[emb.limb_action_slice(side)] = emb.solve_ik(m, d, side, point, mat, q_init=q_init).qpos
        _, _, _, _, info = env.step(action)
    return info


def expert_until(
    env: BimanualEnv, seed: int, stop: Callable[[BimanualEnv, dict], bool], max_steps: int = 2000
) -> tuple[Any, dict, dict]:
    """Reset with ``seed`` and follow the task's scripted expert until ``stop(env, info)``: (expert, obs,
    info). The expert is clean on these seeds (``test_expert_episode_on_the_case_seed_is_clean``)."""
    obs, info = env.reset(seed=seed)
    expert = EXPERTS.get(env.task.name)(env)
    expert.reset(env.np_random)
    for _ in range(max_steps):
        obs, _, _, _, info = env.step(expert.act(obs))
        if stop(env, info):
            return expert, obs, info
    raise AssertionError(f"the {env.task.name} expert never reached the stop condition")


def grippers_meet(env: BimanualEnv, height_m: float = 0.2) -> dict:
    """Drive both open grippers, fingers facing each other, onto one point above the table centre."""
    centre = np.array([0.0, 0.0, height_m])
    goals = {"left": (centre, LEFT_FORWARD), "right": (centre, RIGHT_FORWARD)}
    return move_tools(env, goals, {"left": 1.0, "right": 1.0}, 60)


# ----- cube transfer -----
def cube_left_touches_first(env: BimanualEnv) -> dict:
    env.reset(seed=SEED)
    cube, _ = env.task.cube_pose(env.data)
    approach = cube + (-0.12, 0.0, 0.01)
    move_tools(env, {"left": (approach, LEFT_FORWARD)}, {"left": 1.0}, 50)
    return move_tools(env, {"left": (cube + (0.0, 0.0, 0.01), LEFT_FORWARD)}, {"left": 0.0}, 40)


def cube_grippers_collide(env: BimanualEnv) -> dict:
    env.reset(seed=SEED)
    return grippers_meet(env)


# ----- towel fold -----
def towel_grippers_collide(env: BimanualEnv) -> dict:
    env.reset(seed=SEED)
    return grippers_meet(env, height_m=0.15)


def both_hands_hold(env: BimanualEnv) -> tuple[Any, dict, dict]:
    """Follow the towel expert until both grippers hold cloth (the end of its ``close`` segment)."""
    return expert_until(env, SEED, lambda e, _: all(e.task.is_holding(s) for s in ("left", "right")))


def towel_right_frozen(env: BimanualEnv) -> dict:
    """Both hands pinch their corners; then the left hand lifts and folds as the expert does while the right
    arm stays where it grasped (its joint targets frozen, gripper closed)."""
    expert, obs, _ = both_hands_hold(env)
    frozen = hold_action(env)[env.embodiment.limb_action_slice("right")]
    info: dict = {}
    for _ in range(40):
        action = expert.act(obs)
        action[env.embodiment.limb_action_slice("right")] = frozen
        obs, _, _, _, info = env.step(action)
    return info


def towel_hands_engage_a_second_apart(env: BimanualEnv) -> dict:
    """The left pinches its corner, and the right pinches its own one second later."""
    env.reset(seed=SEED)
    task = env.task
    info: dict = {}
    for side in ("left", "right"):
        corner = task.vertex_positions(env.data)[task.grasp_points(0)[side]].copy()
        mat = down_facing(env, side, corner)
        move_tools(env, {side: (corner + (0, 0, 0.07), mat)}, {side: 1.0}, 30)
        move_tools(env, {side: (corner + (0, 0, 0.022), mat)}, {side: 1.0}, 20)
        info = move_tools(env, {side: (corner + (0, 0, 0.022), mat)}, {side: 0.0}, 15)
        assert task.is_holding(side)
    return info


def towel_carried_past_the_fold(env: BimanualEnv) -> dict:
    """Both hands carry their corners 10 cm beyond where the fold lays them."""
    both_hands_hold(env)
    task, d = env.task, env.data
    goals = {}
    for side in ("left", "right"):
        v = task.grasp_points(0)[side]
        start, target = task.vertex_positions(d)[v, :2], task.target_of(v)
        past = target + 0.10 * (target - start) / np.linalg.norm(target - start)
        p = np.array([past[0], past[1], 0.06])
        goals[side] = (p, down_facing(env, side, p))
    # up from where each corner lies first, then over and beyond its landing point
    lift = {}
    for side, (_, mat) in goals.items():
        lift[side] = (np.array([*task.vertex_positions(d)[task.grasp_points(0)[side], :2], 0.12]), mat)
    move_tools(env, lift, {"left": 0.0, "right": 0.0}, 25)
    info = move_tools(env, goals, {"left": 0.0, "right": 0.0}, 50)
    assert info["max_strain"] < task.config.max_strain  # the carry went too far, the cloth was not torn
    return info


def towel_hands_pull_the_edge_apart(env: BimanualEnv) -> dict:
    """Both hands hold the far corners and pull them 6 cm further apart each (the edge 40% longer)."""
    both_hands_hold(env)
    d = env.data
    left, right = (env.embodiment.effector_pose(d, s)[0] for s in ("left", "right"))
    out = (right - left) / np.linalg.norm(right - left)
    goals = {"left": left - 0.06 * out + (0, 0, 0.05), "right": right + 0.06 * out + (0, 0, 0.05)}
    poses = {s: (g, down_facing(env, s, g)) for s, g in goals.items()}
    info = move_tools(env, poses, {"left": 0.0, "right": 0.0}, 30)
    assert info["max_strain"] > env.task.config.max_strain
    return info


# ----- pour -----
def pour_more_than_a_cup_left_the_pitcher(env: BimanualEnv) -> dict:
    """Water for 1.2 cup capacities lies outside the pitcher (as after pouring too long)."""
    env.reset(seed=SEED)
    task, d = env.task, env.data
    c = task.config
    n_out = int(np.ceil(1.2 * c.cup_capacity_ml / c.particle_ml))
    r = c.radius_m
    for j in range(n_out):
        d.qpos[task._particle_pos_idx[j]] = (0.3 + 0.02 * (j % 8), -0.3 + 0.02 * (j // 8), r)
    mujoco.mj_forward(env.model, d)
    _, _, _, _, info = env.step(hold_action(env))
    return info


def pour_pitcher_knocked_over(env: BimanualEnv) -> dict:
    env.reset(seed=SEED)
    q = env.task._pitcher_qadr
    pos = env.data.qpos[q : q + 3] + (0.0, 0.0, 0.03)
    return place_and_hold(env, q, pos, (np.cos(0.5), 0.0, np.sin(0.5), 0.0), 10)  # 1 rad about y


def pour_policy_waits(env: BimanualEnv) -> dict:
    """Every joint held where it starts until the episode's last step (a 40-step episode): the pour never
    starts."""
    env = make("pour", episode_steps=40)
    env.reset(seed=SEED)
    info: dict = {}
    a = hold_action(env)
    for _ in range(env.episode_steps):
        _, _, _, trunc, info = env.step(a)
    assert trunc
    return info


# ----- assembly -----
def screw_cap_dropped_on_the_thread(env: BimanualEnv) -> dict:
    """The cap lands on the bottle's thread with neither gripper having held anything."""
    env.reset(seed=SEED)
    task = env.task
    pos = task.thread_start(env.data)
    return place_and_hold(env, task._part_qadr, pos, (1.0, 0.0, 0.0, 0.0), 5, dofadr=task._part_dofadr)


def right_gripper_pushes_the_held_part(env: BimanualEnv) -> dict:
    """The closed right gripper drives into the side of the part the left should hold (bottle / base)."""
    env.reset(seed=SEED)
    side = env.task.held_pos(env.data) + (0.0, 0.0, 0.03)
    move_tools(env, {"right": (side + (0.12, 0.0, 0.0), RIGHT_FORWARD)}, {"right": 0.0}, 40)
    return move_tools(env, {"right": (side, RIGHT_FORWARD)}, {"right": 0.0}, 40)


def peg_left_lets_go_of_the_base(env: BimanualEnv) -> dict:
    """After the left has grasped the base, it opens and backs away."""
    expert_until(env, SEED, lambda e, i: i["stage"] >= 1)
    pos, mat = env.embodiment.effector_pose(env.data, "left")
    return move_tools(env, {"left": (pos - 0.08 * mat[:, 0] + (0, 0, 0.05), mat)}, {"left": 1.0}, 20)


def peg_pressed_onto_the_base_top(env: BimanualEnv) -> dict:
    """The peg, lying across the base's top face, is pressed onto it with 200 N (spread over its contacts:
    ~50 N on the most loaded one, above ``impact_force_n``)."""
    env.reset(seed=SEED)
    task = env.task
    pos = task.hole_top(env.data) + (0.0, 0.0, task.config.peg_radius_m + 0.001)
    quat = (np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0)  # axis horizontal
    return place_and_hold(
        env, task._part_qadr, pos, quat, 5, dofadr=task._part_dofadr, push_n=200.0, body=task._part_bid
    )


# ----- carry -----
def carry_box_pushed_off_the_palms(env: BimanualEnv) -> dict:
    """The humanoid walks with the box as the expert does; an 80 N sideways shove for 0.3 s knocks it off."""
    expert, obs, _ = expert_until(env, SEED, lambda e, i: e._step_count >= 50)
    d, body = env.data, env.task.payload_body
    info: dict = {}
    for k in range(60):
        d.xfrc_applied[body, 1] = 80.0 if k < 15 else 0.0
        obs, _, term, _, info = env.step(expert.act(obs))
        if term:
            break
    d.xfrc_applied[body] = 0.0
    return info


@dataclass(frozen=True)
class Case:
    """One constructed failure: the task, the tag it must raise, how it is built and the function that builds
    it in a default env of the task (returning the last step's info)."""

    task: str
    tag: str
    how: str
    build: Callable[[BimanualEnv], dict]


# the coverage table: task, tag, how the failure is constructed, the function that builds it
CASES = [
    Case("cube_transfer", "wrong_sequence", "left pushes the cube on the table", cube_left_touches_first),
    Case("cube_transfer", "contact_collision", "grippers driven into each other", cube_grippers_collide),
    Case("towel_fold", "temporal_desync", "right frozen while the left folds", towel_right_frozen),
    Case("towel_fold", "temporal_desync", "hands pinch a second apart", towel_hands_engage_a_second_apart),
    Case("towel_fold", "contact_collision", "grippers driven into each other", towel_grippers_collide),
    Case("towel_fold", "overshoot", "corners carried 10 cm past the fold", towel_carried_past_the_fold),
    Case("towel_fold", "overshoot", "far edge pulled 40% longer", towel_hands_pull_the_edge_apart),
    Case("pour", "overshoot", "more than a cup left the pitcher", pour_more_than_a_cup_left_the_pitcher),
    Case("pour", "grasp_slip", "pitcher knocked over", pour_pitcher_knocked_over),
    Case("pour", "stalled", "the arms wait out the episode", pour_policy_waits),
    Case("screw_cap", "wrong_sequence", "cap on the thread, nothing held", screw_cap_dropped_on_the_thread),
    Case("screw_cap", "contact_collision", "right pushes the bottle", right_gripper_pushes_the_held_part),
    Case("peg_in_hole", "grasp_slip", "left lets go of the base", peg_left_lets_go_of_the_base),
    Case("peg_in_hole", "contact_collision", "right pushes the base", right_gripper_pushes_the_held_part),
    Case("peg_in_hole", "contact_collision", "peg pressed onto the base top", peg_pressed_onto_the_base_top),
    Case("carry", "grasp_slip", "box pushed off the palms", carry_box_pushed_off_the_palms),
]

#: (task, tag) -> the test (file::name in tests/sim_tasks) that constructs that case already
COVERED_ELSEWHERE = {
    ("cube_transfer", "grasp_slip"): "test_cube_transfer.py::test_dropped_cube_is_tagged_grasp_slip",
    ("towel_fold", "grasp_slip"): (
        "test_towel_fold.py::test_closing_around_a_corner_ties_it_and_opening_releases_it"
    ),
    ("pour", "temporal_desync"): "test_pour.py::test_tilting_away_from_the_cup_is_desync_and_overshoot",
    ("screw_cap", "grasp_slip"): "test_assembly.py::test_dropped_cap_is_grasp_slip",
    ("peg_in_hole", "wrong_sequence"): (
        "test_assembly.py::test_right_lifting_before_left_holds_is_wrong_sequence"
    ),
}


@pytest.mark.parametrize("case", CASES, ids=lambda c: f"{c.task}-{c.tag}-{c.how.replace(' ', '_')}")
def test_constructed_failure_raises_its_tag(case: Case):
    info = case.build(make(case.task))
    assert case.tag in info["failure_tags"], (case.how, info["failure_tags"])
    assert not info["is_success"]


@pytest.mark.parametrize("task", sorted({c.task for c in CASES}))
def test_expert_episode_on_the_case_seed_is_clean(task: str):
    env = make(task)
    obs, info = env.reset(seed=SEED)
    expert = EXPERTS.get(task)(env)
    expert.reset(env.np_random)
    for _ in range(env.episode_steps):
        obs, _, term, trunc, info = env.step(expert.act(obs))
        assert info["failure_tags"] == [], (env._step_count, info["failure_tags"])
        if term or trunc:
            break
    assert info["is_success"], info


def documented_tags(task: str) -> set[str]:
    """The failure tags the ``Failure tags`` paragraph of ``task``'s module docstring names."""
    doc = sys.modules[TASKS.get(task).__module__].__doc__ or ""
    paragraph = re.search(r"Failure tags.*?(?:\n\s*\n|\Z)", doc, re.S)
    assert paragraph, f"{task}: no 'Failure tags' paragraph in its module docstring"
    return {t for t in re.findall(r"``(\w+)``", paragraph.group(0)) if t in FAILURE_TAGS}


def emitted_tags(task: str) -> set[str]:
    """The failure tags named as string literals in the source of ``task``'s class and of its task bases
    (``tag_failure("...")`` calls, or a ``failure_tags`` override that returns them)."""
    names = "|".join(FAILURE_TAGS)
    found: set[str] = set()
    for cls in TASKS.get(task).__mro__:
        if isinstance(cls, type) and issubclass(cls, Task) and cls is not Task:
            found |= set(re.findall(rf"[\"']({names})[\"']", inspect.getsource(cls)))
    return found


@pytest.mark.parametrize("task", TASKS.names())
def test_every_tag_a_task_emits_is_documented_and_constructed(task: str):
    emitted = emitted_tags(task)
    covered = {c.tag for c in CASES if c.task == task} | {tag for (t, tag) in COVERED_ELSEWHERE if t == task}
    if not emitted:  # walk, walk_and_reach, parkour: no failure tags
        assert not covered, task
        return
    documented = documented_tags(task)
    assert emitted == documented, f"{task}: emits {sorted(emitted)}, documents {sorted(documented)}"
    assert covered == documented, f"{task}: no constructed case for {sorted(documented - covered)}"


def test_tests_named_as_covering_elsewhere_exist():
    here = Path(__file__).parent
    for ref in COVERED_ELSEWHERE.values():
        path, name = ref.split("::")
        assert f"def {name}(" in (here / path).read_text(), ref


def test_every_failure_tag_fires_in_some_task():
    fired = {c.tag for c in CASES} | {tag for _, tag in COVERED_ELSEWHERE}
    assert fired == set(FAILURE_TAGS), sorted(set(FAILURE_TAGS) - fired)


# ----- temporal_desync from the hands' speed ratio, both ways -----
#: only the speed-ratio criterion can raise temporal_desync (engage-time and height criteria switched off)
SPEED_ONLY = {"desync_s": 100.0, "desync_height_m": 10.0}


def test_speed_ratio_options_are_checked():
    with pytest.raises(ValueError, match="desync_speed_ratio"):
        TowelFoldConfig(desync_speed_ratio=1.0)
    with pytest.raises(ValueError, match="desync_window_s"):
        TowelFoldConfig(desync_window_s=0.0)


def test_towel_speed_ratio_desync_both_ways():
    env = make("towel_fold", **SPEED_ONLY)
    # both hands folding together: the speed ratio stays in bounds through the whole episode
    obs, info = env.reset(seed=SEED)
    expert = EXPERTS.get("towel_fold")(env)
    expert.reset(env.np_random)
    moving_together = 0
    for _ in range(env.episode_steps):
        obs, _, _, trunc, info = env.step(expert.act(obs))
        speeds = env.task.hand_speeds()
        if speeds and all(env.task.is_holding(s) for s in ("left", "right")) and min(speeds) > 0.1:
            moving_together += 1
        if trunc:
            break
    assert moving_together > 20  # the check did see both hands carrying the cloth
    assert "temporal_desync" not in info["failure_tags"] and info["is_success"]
    # one arm frozen while the other carries the cloth: the ratio leaves its bounds and the tag fires
    info = towel_right_frozen(env)
    assert "temporal_desync" in info["failure_tags"], info["failure_tags"]
    speeds = env.task.hand_speeds()
    assert speeds is not None and speeds[1] < 0.02  # the right stood still
