"""Pour: water metrics from set-up states, the success rule, failure tags, the expert, no tunnelling."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from sim_tasks import EXPERTS, gym_id
from sim_tasks.experts.pour import TiltSegment
from sim_tasks.tasks.pour import CUP_GEOMS, PourConfig


@pytest.fixture(scope="module")
def env():
    e = gym.make(gym_id("pour")).unwrapped
    yield e
    e.close()


def run_expert(env, seed: int, each_step=None) -> dict:
    obs, info = env.reset(seed=seed)
    expert = EXPERTS.get("pour")(env)
    expert.reset(env.np_random)
    for _ in range(env.episode_steps):
        obs, _, term, trunc, info = env.step(expert.act(obs))
        if each_step is not None:
            each_step(env)
        if term or trunc:
            break
    assert expert.done, "the expert's plan must fit in the episode"
    return info


def place_particles(env, n_cup: int, n_spilled: int) -> None:
    """Scripted state: ``n_cup`` particles inside the cup, ``n_spilled`` on the table, the rest unchanged."""
    task, d = env.task, env.data
    rng = np.random.default_rng(0)
    cpos, cmat = task.cup_pose(d)
    c, r = task.cup, task.config.radius_m
    idx = task._particle_pos_idx
    for i in range(n_cup):
        low, high = (-c.half_x + r, -c.half_y + r, c.floor_z + r), (c.half_x - r, c.half_y - r, c.rim_z)
        local = rng.uniform(low, high)
        d.qpos[idx[i]] = cpos + cmat @ local
    for j in range(n_cup, n_cup + n_spilled):
        d.qpos[idx[j]] = (0.3 + 0.02 * (j % 10), -0.3 + 0.02 * (j // 10), r)
    mujoco.mj_forward(env.model, d)


def test_accuracy_is_one_all_in_cup_and_zero_all_spilled(env):
    env.reset(seed=0)
    n = env.task.config.n_particles
    m = env.task.evaluate(env.model, env.data)
    assert m["poured_ml"] == 0 and m["accuracy"] == 0.0 and not m["success"]
    place_particles(env, n, 0)
    m = env.task.evaluate(env.model, env.data)
    assert m["accuracy"] == 1.0 and m["in_cup_ml"] == pytest.approx(500.0) and m["spilled_ml"] == 0
    env.reset(seed=0)
    place_particles(env, 0, n)
    m = env.task.evaluate(env.model, env.data)
    assert m["accuracy"] == 0.0 and m["spilled_ml"] == pytest.approx(500.0) and m["spill_event"]
    state = env.task.environment_state(env.model, env.data)
    names = env.task.environment_state_names
    assert state[names.index("water_spilled")] == pytest.approx(1.0)


def test_success_rule(env):
    cfg = env.task.config
    ml = cfg.particle_ml
    need = int(np.ceil(cfg.min_poured_ml / ml))  # 12 particles = 100 ml

    def outcome(n_cup: int, n_spilled: int) -> dict:
        env.reset(seed=3)
        place_particles(env, n_cup, n_spilled)
        return env.task.evaluate(env.model, env.data)

    ok = outcome(20, 2)  # 20 / 22 = 0.909 > 0.9, 167 ml >= 100 ml
    assert ok["success"] and ok["accuracy"] > 0.9
    assert not outcome(18, 2)["success"]  # accuracy exactly 0.9 is not above it
    assert not outcome(need - 1, 0)["success"]  # accurate, but too little poured
    assert outcome(need, 0)["success"]
    # a dropped cup fails an otherwise perfect pour
    env.reset(seed=3)
    place_particles(env, 20, 0)
    env.task._dropped["cup"] = True
    assert not env.task.evaluate(env.model, env.data)["success"]
    # mid-pour (pitcher still tilted) does not count yet
    env.reset(seed=3)
    place_particles(env, 20, 0)
    q = env.task._pitcher_qadr
    env.data.qpos[q + 3 : q + 7] = (np.cos(0.6), np.sin(0.6), 0.0, 0.0)  # 1.2 rad about x
    mujoco.mj_forward(env.model, env.data)
    assert not env.task.evaluate(env.model, env.data)["success"]


def test_tilting_away_from_the_cup_is_desync_and_overshoot(env):
    """Follow the expert until both containers are lifted, then roll the right wrist far past the
    schedule while the pitcher is nowhere near the cup's mouth."""
    obs, _ = env.reset(seed=2)
    expert = EXPERTS.get("pour")(env)
    expert.reset(env.np_random)
    while expert._seg_index < 0 or expert._segments[expert._seg_index].name != "carry":
        obs, _, _, _, info = env.step(expert.act(obs))
    assert info["failure_tags"] == []
    action = expert.act(obs)
    wrist = env.embodiment.limb_action_slice("right").start + 5
    start = float(action[wrist])
    for k in range(60):
        action[wrist] = start - 1.9 * (k + 1) / 60  # the tool turns about its own axis, tilting the pitcher
        obs, _, _, _, info = env.step(action)
    assert {"temporal_desync", "overshoot"} <= set(info["failure_tags"]), info["failure_tags"]
    assert info["max_tilt_rad"] > env.task.config.overshoot_tilt_rad


def test_cup_falling_from_the_air_is_grasp_slip(env):
    env.reset(seed=0)
    task, d = env.task, env.data
    task._lifted["cup"] = True  # as if the left gripper had lifted it
    q = task._cup_qadr
    d.qpos[q + 2] = 0.15
    mujoco.mj_forward(env.model, d)
    for _ in range(5):
        task.after_step(env.model, d)
    m = task.evaluate(env.model, d)
    assert m["cup_dropped"] and "grasp_slip" in task.failure_tags(env.model, d)


def test_waiting_out_the_episode_is_stalled_at_its_last_step_unless_the_pour_started(env):
    task, d = env.task, env.data
    n = task.config.episode_steps
    for started in (False, True):
        env.reset(seed=0)
        if started:
            task._max_tilt = task.config.desync_tilt_rad + 0.1  # as if the pitcher had tilted into a pour
        for _ in range(n - 1):
            task.after_step(env.model, d)
        assert "stalled" not in task.failure_tags(env.model, d)
        task.after_step(env.model, d)
        assert ("stalled" in task.failure_tags(env.model, d)) is not started
    # a drop explains the failure: no stall on top of it
    env.reset(seed=0)
    task._dropped["cup"] = True
    for _ in range(n):
        task.after_step(env.model, d)
    assert "stalled" not in task.failure_tags(env.model, d)


def test_time_state_adds_the_episode_clock_in_seconds_and_is_off_by_default(env):
    assert "time_s" not in env.task.environment_state_names
    assert env.observation_space["environment_state"].shape == (15,)
    e = gym.make(gym_id("pour"), task_options={"time_state": True}).unwrapped
    names = e.task.environment_state_names
    assert names[-1] == "time_s" and len(names) == 16
    obs, _ = e.reset(seed=0)
    assert obs["environment_state"].shape == e.observation_space["environment_state"].shape == (16,)
    assert obs["environment_state"][-1] == 0.0
    # the other 15 values are those of the task without the clock
    ref, _ = env.reset(seed=0)
    np.testing.assert_array_equal(obs["environment_state"][:15], ref["environment_state"])
    hold = obs["agent_pos"].copy()  # the arms' joint targets where they stand
    for _ in range(25):
        obs, *_ = e.step(hold)
    assert obs["environment_state"][-1] == pytest.approx(25 / e.task.config.control_hz)
    obs, _ = e.reset(seed=1)
    assert obs["environment_state"][-1] == 0.0  # the clock restarts with the episode
    e.close()


def test_schedule_comes_from_the_config():
    options = {"tilt_schedule_rad": [0.4, 1.2], "tilt_speed_rad_s": 0.4}
    e = gym.make(gym_id("pour"), task_options=options).unwrapped
    e.reset(seed=0)
    expert = EXPERTS.get("pour")(e)
    expert.reset(e.np_random)
    tilts = [s for s in expert._segments if isinstance(s, TiltSegment) and s.start_rad != s.end_rad]
    assert [round(s.end_rad, 3) for s in tilts] == [0.4, 1.2, 0.0]
    assert tilts[1].duration_s == pytest.approx(0.8 / 0.4)
    e.close()


def test_particle_count_scales_radius_and_starts_settled_in_the_pitcher():
    assert PourConfig(n_particles=150).radius_m < PourConfig().radius_m < PourConfig(n_particles=25).radius_m
    for n in (25, 150):
        e = gym.make(gym_id("pour"), task_options={"n_particles": n}).unwrapped
        obs, info = e.reset(seed=1)
        names = e.task.environment_state_names
        assert obs["environment_state"][names.index("water_in_pitcher")] == 1.0
        assert info["in_cup_ml"] == 0 and info["spilled_ml"] == 0
        e.close()
    with pytest.raises(ValueError, match="tilt_schedule_rad"):
        PourConfig(tilt_schedule_rad=(1.0, 0.5))


def _wall_boxes(env) -> list[tuple[np.ndarray, np.ndarray]]:
    """Centre and half sizes of the cup's floor and walls, in the cup frame."""
    m = env.model
    return [(m.geom_pos[m.geom(g).id].copy(), m.geom_size[m.geom(g).id].copy()) for g in CUP_GEOMS]


def test_expert_pours_without_tunnelling_through_the_cup(env):
    """Every control step: no particle centre inside the cup's floor or walls, and no particle that was
    well inside the cup (below rim - r) is found outside its footprint below the rim a step later."""
    boxes = _wall_boxes(env)
    cup, r = env.task.cup, env.task.config.radius_m
    prev = {"deep": None}
    worst = {"in_wall": 0, "sideways": 0, "max_in_cup": 0}

    def check(e) -> None:
        cpos, cmat = e.task.cup_pose(e.data)
        local = (e.task.particle_positions(e.data) - cpos) @ cmat
        for centre, half in boxes:
            inside = np.all(np.abs(local - centre) < half, axis=1)
            worst["in_wall"] += int(inside.sum())
        footprint = (np.abs(local[:, 0]) < cup.half_x) & (np.abs(local[:, 1]) < cup.half_y)
        deep = footprint & (local[:, 2] < cup.rim_z - r) & (local[:, 2] > cup.floor_z)
        below_rim_outside = ~footprint & (local[:, 2] < cup.rim_z - r)
        if prev["deep"] is not None:
            worst["sideways"] += int((prev["deep"] & below_rim_outside).sum())
        prev["deep"] = deep
        worst["max_in_cup"] = max(worst["max_in_cup"], int(deep.sum()))

    info = run_expert(env, 7, check)
    assert info["is_success"], info
    assert worst["max_in_cup"] >= 12  # the check saw a real pour
    assert worst["in_wall"] == 0 and worst["sideways"] == 0, worst


@pytest.mark.parametrize("seed", [0])
def test_expert_succeeds_on_fixed_seeds(env, seed):
    info = run_expert(env, seed)
    assert info["is_success"], info
    assert info["accuracy"] >= 0.95 and info["in_cup_ml"] >= 100
    assert info["failure_tags"] == [] and not info["cup_dropped"]


@pytest.mark.slow
@pytest.mark.timeout(2400)  # 100 pour episodes ran past the default 10 min at load 3-4
def test_expert_over_100_seeds(env):
    infos = [run_expert(env, seed) for seed in range(100)]
    assert sum(i["is_success"] for i in infos) >= 90
    assert np.mean([i["accuracy"] for i in infos]) >= 0.95


# ----- per-step bookkeeping and reward scales -----
def test_particles_are_classified_once_per_state(env):
    env.reset(seed=0)
    task = env.task
    first = task.classify(env.data)
    assert all(a is b for a, b in zip(first, task.classify(env.data), strict=True))  # same qpos: reused
    with pytest.raises(ValueError):
        first[0][0] = False  # shared masks are read-only
    place_particles(env, 10, 5)  # new qpos: classified again
    in_pitcher, in_cup = task.classify(env.data)
    n = task.config.n_particles
    assert (int(in_pitcher.sum()), int(in_cup.sum())) == (n - 15, 10)
    result = task.step_result(env.model, env.data)
    assert result.metrics == task.evaluate(env.model, env.data)
    assert result.reward_terms == task.reward_terms(env.model, env.data)
    assert result.reward_terms["spill"] == pytest.approx(-2.0 * 5 / n)
    assert result.reward_terms["water_in_cup"] == pytest.approx(10 / n)


def test_reward_scales_come_from_the_config():
    env = gym.make(gym_id("pour"), task_options={"reward_spill": -4.0, "reward_water_in_cup": 0.5}).unwrapped
    env.reset(seed=0)
    place_particles(env, 10, 5)
    n = env.task.config.n_particles
    terms = env.task.reward_terms(env.model, env.data)
    assert terms["spill"] == pytest.approx(-4.0 * 5 / n) and terms["water_in_cup"] == pytest.approx(5 / n)
    with pytest.raises(ValueError, match="reward_spill must be a finite number"):
        PourConfig(reward_spill=float("nan"))
    env.close()
