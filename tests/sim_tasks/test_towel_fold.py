"""Towel folding: config, fold score and success at scripted states, grasp model, expert, stability."""

from __future__ import annotations

import numpy as np
import pytest

from sim_tasks import EXPERTS
from sim_tasks.env import BimanualEnv
from sim_tasks.experts.towel_fold import down_facing
from sim_tasks.tasks.towel_fold import (
    DEFAULT_EPISODE_STEPS,
    FOLD_TYPES,
    TowelFoldConfig,
    hull_area,
    ideal_layout,
    rigid_align_2d,
)


def make(fold_type: str = "half", **options) -> BimanualEnv:
    return BimanualEnv("towel_fold", task_options={"fold_type": fold_type, **options})


@pytest.fixture
def env():
    e = make()
    yield e
    e.close()


def run_expert(env: BimanualEnv, seed: int) -> tuple[dict, list[dict]]:
    obs, info = env.reset(seed=seed)
    expert = EXPERTS.get("towel_fold")(env)
    expert.reset(env.np_random)
    infos = []
    for _ in range(env.episode_steps):
        obs, _, term, trunc, info = env.step(expert.act(obs))
        infos.append(info)
        assert np.all(np.isfinite(obs["environment_state"]))
        if term or trunc:
            break
    return info, infos


def hold(env: BimanualEnv, side_targets: dict[str, np.ndarray], gripper: dict[str, float], steps: int):
    """Drive the named tools to fixed positions (pointing down) with fixed gripper values."""
    emb = env.embodiment
    action = emb.action_from_state(emb.observe(env.model, env.data)).astype(np.float64)
    for side, pos in side_targets.items():
        res = emb.solve_ik(env.model, env.data, side, pos, down_facing(env, side, pos))
        action[emb.limb_action_slice(side)] = res.qpos
    for side, g in gripper.items():
        action[emb.gripper_action_index(side)] = g
    info = {}
    for _ in range(steps):
        _, _, _, _, info = env.step(action.astype(np.float32))
    return info


# ----- config -----
def test_config_validation_and_episode_length_per_fold_type():
    with pytest.raises(ValueError, match="fold_type"):
        TowelFoldConfig(fold_type="origami")
    with pytest.raises(ValueError, match="resolution"):
        TowelFoldConfig(resolution=2)
    with pytest.raises(ValueError, match="release_opening_m"):
        TowelFoldConfig(pinch_opening_m=0.02, release_opening_m=0.01)
    for fold in FOLD_TYPES:
        assert make(fold).episode_steps == DEFAULT_EPISODE_STEPS[fold]
    assert make("quarter", episode_steps=123).episode_steps == 123


def test_environment_state_size_does_not_depend_on_resolution():
    sizes = set()
    for n in (6, 9, 12):
        e = make(resolution=n)
        obs, _ = e.reset(seed=0)
        assert e.model.flex_vertnum[0] == n * n
        sizes.add(obs["environment_state"].shape)
    assert sizes == {(32,)}


# ----- geometry helpers -----
def test_hull_area_and_rigid_alignment():
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5]], dtype=float)
    assert hull_area(square) == pytest.approx(1.0)
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(20, 2))
    yaw = 0.7
    rot = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
    r, t = rigid_align_2d(pts, pts @ rot.T + (0.3, -0.2))
    np.testing.assert_allclose(r, rot, atol=1e-9)
    np.testing.assert_allclose(t, (0.3, -0.2), atol=1e-9)


@pytest.mark.parametrize("fold_type", FOLD_TYPES)
def test_ideal_layouts_land_on_vertices_and_keep_edge_lengths(fold_type):
    n, size = 9, 0.3
    grid = np.linspace(-size / 2, size / 2, n)
    local = np.array([(u, v) for u in grid for v in grid])
    folded = ideal_layout(local, fold_type, size, n)
    # every folded vertex lands on a rest vertex (the fold lines are on mesh edges / rows)
    d = np.linalg.norm(folded[:, None] - local[None], axis=2).min(axis=1)
    assert d.max() < 1e-9
    # a fold is an isometry of the cloth: neighbouring vertices stay one spacing apart
    sp = size / (n - 1)
    for i in range(n * n - 1):
        if (i + 1) % n:
            assert np.linalg.norm(folded[i + 1] - folded[i]) == pytest.approx(sp)


# ----- score and success -----
@pytest.mark.parametrize("fold_type", FOLD_TYPES)
def test_success_false_at_reset_true_at_scripted_folded_state(fold_type):
    env = make(fold_type)
    _, info = env.reset(seed=3)
    assert not info["is_success"] and info["fold_score"] == pytest.approx(0.0, abs=1e-6)
    assert info["covered_area_ratio"] == pytest.approx(1.0, abs=1e-3)
    task = env.task
    task.place_cloth(env.data, task.ideal_folded_xy())
    env.set_state(env.get_state())  # mj_forward
    metrics = task.evaluate(env.model, env.data)
    assert metrics["fold_score"] == pytest.approx(1.0, abs=1e-6)
    assert metrics["corner_error_m"] == pytest.approx(0.0, abs=1e-6)
    want_area = {"half": 0.5, "triangle": 0.5, "quarter": 0.25}[fold_type]
    assert metrics["covered_area_ratio"] == pytest.approx(want_area, abs=0.02)
    assert metrics["success"]
    # the same fold with the grippers closed is not released yet: no success
    env.data.qpos[env.embodiment.gripper("left").finger_qadr] = 0.0
    assert not task.evaluate(env.model, env.data)["success"]


def test_fold_score_drops_with_a_partial_fold_and_ignores_where_the_towel_lies(env):
    env.reset(seed=0)
    task = env.task
    flat = task.to_world(task.local_coords)
    ideal = task.ideal_folded_xy()
    scores = []
    for w in (0.0, 0.5, 0.8, 1.0):
        task.place_cloth(env.data, (1 - w) * flat + w * ideal)
        env.set_state(env.get_state())
        scores.append(task.evaluate(env.model, env.data)["fold_score"])
    assert scores == sorted(scores) and scores[0] < 0.01 and scores[-1] > 0.999
    assert 0.2 < scores[1] < 0.8
    # a perfect fold moved and turned on the table scores the same
    yaw = 0.5
    rot = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
    task.place_cloth(env.data, ideal @ rot.T + (0.05, -0.03))
    env.set_state(env.get_state())
    assert task.evaluate(env.model, env.data)["fold_score"] == pytest.approx(1.0, abs=1e-6)
    # lifted off the table (the fold still held in the air) is not a finished fold
    task.place_cloth(env.data, ideal, z=0.1)
    env.set_state(env.get_state())
    assert task.evaluate(env.model, env.data)["fold_score"] < 0.5


# ----- grasp model -----
def corner_xyz(env: BimanualEnv, side: str) -> np.ndarray:
    v = env.task.grasp_points(0)[side]
    return env.task.vertex_positions(env.data)[v].copy()


def pinch_corner(env: BimanualEnv, side: str) -> np.ndarray:
    """Bring ``side``'s open gripper down onto its first grasp corner and close it; the corner's start xyz."""
    c = corner_xyz(env, side)
    hold(env, {side: c + (0, 0, 0.07)}, {side: 1.0}, 40)
    hold(env, {side: c + (0, 0, 0.022)}, {side: 1.0}, 30)
    hold(env, {side: c + (0, 0, 0.022)}, {side: 0.0}, 20)
    return c


def test_closing_around_a_corner_ties_it_and_opening_releases_it(env):
    env.reset(seed=0)
    task = env.task
    c = corner_xyz(env, "left")
    hold(env, {"left": c + (0, 0, 0.07)}, {"left": 1.0}, 40)
    hold(env, {"left": c + (0, 0, 0.022)}, {"left": 1.0}, 30)
    assert not task.is_holding("left")
    info = hold(env, {"left": c + (0, 0, 0.022)}, {"left": 0.0}, 20)
    assert task.is_holding("left") and task.grasp_points(0)["left"] in task._held["left"]
    assert info["grasped_vertices"] >= 1 and info["phase"] == 0  # the right hand has not grasped yet
    info = hold(env, {"left": c + (0.0, -0.05, 0.15)}, {"left": 0.0}, 40)
    lifted = corner_xyz(env, "left")
    tool, _ = env.embodiment.effector_pose(env.data, "left")
    assert lifted[2] > 0.1 and np.linalg.norm(lifted - tool) < 0.03  # the corner follows the hand
    assert env.task._hand_phase["left"] == 2
    hold(env, {"left": c + (0.0, -0.05, 0.15)}, {"left": 1.0}, 15)
    assert not task.is_holding("left")
    hold(env, {"left": c + (0.0, -0.05, 0.15)}, {"left": 1.0}, 40)
    assert corner_xyz(env, "left")[2] < 0.01  # dropped back onto the table
    info = env.task.evaluate(env.model, env.data)
    assert "grasp_slip" in env.task.failure_tags(env.model, env.data)  # let go 15 cm up


def test_no_grasp_unless_the_fingers_close_around_the_cloth(env):
    env.reset(seed=0)
    task = env.task
    c = corner_xyz(env, "left")
    # closing 4 cm beside the corner (outside the towel): nothing between the fingers
    outside = c + (-0.04, 0.04, 0.022)
    hold(env, {"left": outside + (0, 0, 0.05)}, {"left": 1.0}, 40)
    hold(env, {"left": outside}, {"left": 1.0}, 30)
    hold(env, {"left": outside}, {"left": 0.0}, 20)
    assert not task.is_holding("left")
    # closing 6 cm above the corner: the corner is below the fingertips
    hold(env, {"left": c + (0, 0, 0.08)}, {"left": 1.0}, 40)
    hold(env, {"left": c + (0, 0, 0.08)}, {"left": 0.0}, 20)
    assert not task.is_holding("left")
    # an already closed gripper lowered onto the corner does not pick it up
    hold(env, {"left": c + (0, 0, 0.022)}, {"left": 0.0}, 40)
    assert not task.is_holding("left")


def test_save_restore_round_trip_with_an_active_grasp(env):
    env.reset(seed=2)
    c = pinch_corner(env, "right")
    assert env.task.is_holding("right")
    saved = env.get_state()
    emb = env.embodiment
    action = emb.action_from_state(emb.observe(env.model, env.data))
    action[emb.limb_action_slice("right")][1] -= 0.3  # shoulder back: lift
    first = [env.step(action)[0]["environment_state"] for _ in range(10)]
    # let go and tie the slots to other vertices, then go back to the saved state
    hold(env, {"right": c + (0.05, 0.0, 0.022)}, {"right": 1.0}, 20)
    hold(env, {"right": c + (0.05, 0.0, 0.022)}, {"right": 0.0}, 20)
    env.set_state(saved)
    again = [env.step(action)[0]["environment_state"] for _ in range(10)]
    np.testing.assert_array_equal(np.array(first), np.array(again))
    assert first[-1][env.task.environment_state_names.index("right_grasp")] == 1.0


def test_reset_clears_grasps(env):
    env.reset(seed=0)
    pinch_corner(env, "left")
    assert env.task.is_holding("left")
    _, info = env.reset(seed=0)
    assert not env.task.is_holding("left") and not env.data.eq_active.any()
    assert info["grasped_vertices"] == 0 and info["failure_tags"] == []


# ----- expert and stability -----
@pytest.mark.parametrize(("fold_type", "seed"), [("half", 0), ("triangle", 1), ("quarter", 2)])
def test_expert_succeeds_on_fixed_seeds_and_stays_finite(fold_type, seed):
    env = make(fold_type)
    info, infos = run_expert(env, seed)
    assert info["is_success"], info
    assert not any(i["physics_unstable"] for i in infos)
    assert info["failure_tags"] == []
    steps = env.task.num_fold_steps()
    assert info["phase"] == 5 * (steps - 1) + 4 and info["fold_step"] == steps - 1
    # phases climb in order within the (last) step; strain stays moderate
    phases = [i["phase"] for i in infos]
    assert phases == sorted(phases)
    assert info["max_strain"] < 0.3
    assert not env.data.eq_active.any()


@pytest.mark.slow
@pytest.mark.timeout(2400)  # 100 towel episodes (quarter fold: 8.5 min at load 3-4)
@pytest.mark.parametrize("fold_type", FOLD_TYPES)
def test_expert_success_over_100_seeds(fold_type):
    env = make(fold_type)
    wins, unstable = 0, 0
    for seed in range(100):
        info, infos = run_expert(env, seed)
        wins += bool(info["is_success"])
        unstable += any(i["physics_unstable"] for i in infos)
    assert unstable == 0
    assert wins >= (90 if fold_type in ("half", "triangle") else 50), wins


# ----- per-step bookkeeping -----
def _plain_hull_area(points: np.ndarray) -> float:
    """The monotone chain on numpy scalars, as hull_area was first written (the reference)."""
    pts = np.unique(np.round(points, 6), axis=0)
    if len(pts) < 3:
        return 0.0

    def cross(o, a, b):
        return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))

    lower: list = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list = []
    for p in pts[::-1]:
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    hull = np.array(lower[:-1] + upper[:-1])
    x, y = hull[:, 0], hull[:, 1]
    return float(0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def test_hull_area_is_bit_identical_to_the_plain_chain():
    rng = np.random.default_rng(3)
    g = np.linspace(-0.15, 0.15, 9)
    grid = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    cases = [np.zeros((0, 2)), np.zeros((2, 2)), np.ones((5, 2)), grid, np.round(rng.normal(size=(81, 2)), 2)]
    for _ in range(200):
        yaw = rng.uniform(0, 2 * np.pi)
        rot = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
        cases.append(grid @ rot.T + rng.normal(size=2) * 0.05)  # collinear rows: the degenerate case
        folded = grid.copy()
        folded[:, 1] = -np.abs(folded[:, 1])
        cases.append(folded + rng.normal(size=folded.shape) * 1e-7)
        cases.append(rng.normal(size=(int(rng.integers(3, 90)), 2)) * 0.1)
        with_nan = rng.normal(size=(30, 2))
        with_nan[rng.integers(0, 30), rng.integers(0, 2)] = np.nan  # a blown-up vertex
        cases.append(with_nan)
    for pts in cases:
        np.testing.assert_array_equal(hull_area(pts), _plain_hull_area(pts))


def test_step_result_is_the_metrics_and_reward_of_one_fold_quality(env, monkeypatch):
    env.reset(seed=1)
    task = env.task
    task.place_cloth(env.data, task.ideal_folded_xy())
    env.set_state(env.get_state())  # mj_forward
    calls = []
    original = task.fold_quality
    monkeypatch.setattr(task, "fold_quality", lambda data: calls.append(1) or original(data))
    result = task.step_result(env.model, env.data)
    assert len(calls) == 1
    assert result.metrics == task.evaluate(env.model, env.data)
    assert result.reward_terms == task.reward_terms(env.model, env.data)
    assert result.metrics["fold_score"] == result.reward_terms["fold_score"] == pytest.approx(1.0, abs=1e-6)
    assert result.success
