"""Assembly tasks (screw_cap, peg_in_hole): thread coupling, stage order, tags, success, experts."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from sim_tasks import EXPERTS, gym_id
from sim_tasks.geometry import yaw_of, yaw_quat
from sim_tasks.tasks.assembly import (
    ALIGN_SCALE_XY_M,
    PEG_HALF_LENGTH,
    PEG_IN_HOLE_STAGES,
    SCREW_CAP_STAGES,
)


def make(task: str):
    return gym.make(gym_id(task)).unwrapped


@pytest.fixture
def screw():
    e = make("screw_cap")
    yield e
    e.close()


@pytest.fixture
def peg():
    e = make("peg_in_hole")
    yield e
    e.close()


def hold(env) -> np.ndarray:
    return env.embodiment.action_from_state(env.embodiment.observe(env.model, env.data))


def run_expert(env, seed: int, max_steps: int | None = None, left_frozen: bool = False) -> dict:
    obs, info = env.reset(seed=seed)
    expert = EXPERTS.get(env.task.name)(env)
    expert.reset(env.np_random)
    home = hold(env)
    stages = [info["stage"]]
    for _ in range(max_steps or env.episode_steps):
        action = expert.act(obs)
        if left_frozen:
            action[:7] = home[:7]
        obs, _, term, trunc, info = env.step(action)
        stages.append(info["stage"])
        if term or trunc:
            break
    return {"info": info, "stages": stages, "expert": expert}


def seat_cap_on_thread(env, yaw: float = 0.4) -> None:
    """Put the cap, upright, at the thread's start on the neck and let the task engage the thread."""
    task, m, d = env.task, env.model, env.data
    q, v = task._part_qadr, task._part_dofadr
    d.qpos[q : q + 3] = task.thread_start(d)
    d.qpos[q + 3 : q + 7] = yaw_quat(yaw)
    d.qvel[v : v + 6] = 0.0
    mujoco.mj_forward(m, d)
    task.update_parts(m, d)


# ----- thread coupling -----


def test_one_turn_advances_one_pitch_and_the_released_cap_holds_still(screw):
    env = screw
    env.reset(seed=0)
    task, m, d = env.task, env.model, env.data
    seat_cap_on_thread(env)
    assert task._engaged
    cap = task._part_bid
    action = hold(env)
    for _ in range(5):  # let the coupling settle under the cap's weight
        env.step(action)
    z0, yaw0 = d.xpos[cap, 2], task.turns(d)
    # turn clockwise (negative torque about +z) under a PD on the thread angle: one turn in 1 s
    for i in range(75):
        goal = -2 * np.pi * min(1.0, (i + 1) / 50)
        hinge, rate = d.qpos[task._hinge_qadr], d.qvel[task._hinge_dofadr]
        d.xfrc_applied[cap, 5] = np.clip(0.6 * (goal - hinge) - 0.03 * rate, -0.2, 0.2)
        env.step(action)
    d.xfrc_applied[cap] = 0.0
    for _ in range(10):
        env.step(action)
    turns = task.turns(d) - yaw0
    dz = d.xpos[cap, 2] - z0
    pitch = task.config.thread_pitch_m
    assert turns == pytest.approx(1.0, abs=0.02)
    # advance per turn within 3 % of the pitch (the coupling is a soft constraint)
    assert -dz / turns == pytest.approx(pitch, rel=0.03)
    # the cap's own yaw followed the thread (clockwise seen from above)
    assert env.task.environment_state(m, d)[5] == pytest.approx(2 * np.pi * task.turns(d), abs=1e-4)
    # released: the thread friction holds it
    angle, z = task.turns(d), d.xpos[cap, 2]
    for _ in range(100):
        env.step(action)
    assert abs(task.turns(d) - angle) < 1e-4
    assert abs(d.xpos[cap, 2] - z) < 2e-5


def test_thread_engages_only_on_the_axis(screw):
    env = screw
    env.reset(seed=0)
    task, m, d = env.task, env.model, env.data
    q = task._part_qadr
    d.qpos[q : q + 3] = task.thread_start(d) + (0.005, 0.0, 0.0)  # 5 mm off the neck's axis
    mujoco.mj_forward(m, d)
    task.update_parts(m, d)
    assert not task._engaged and d.eq_active[task._weld] == 0
    seat_cap_on_thread(env)
    assert task._engaged and d.eq_active[task._weld] == 1


def test_seated_stop_and_tightness(screw):
    env = screw
    env.reset(seed=0)
    task, d = env.task, env.data
    seat_cap_on_thread(env)
    # drive hard past the stop: the hinge range ends the thread at turns_to_tighten
    for _ in range(150):
        d.xfrc_applied[task._part_bid, 5] = -0.05
        env.step(hold(env))
    d.xfrc_applied[:] = 0.0
    for _ in range(20):
        env.step(hold(env))
    assert task.turns(d) == pytest.approx(task.config.turns_to_tighten, abs=0.01)
    assert 0.0 <= task.seat_gap(d) <= task.config.seat_tolerance_m
    assert task.tight(d)


def test_engaged_state_survives_save_restore_across_a_reset(screw):
    env = screw
    env.reset(seed=3)
    seat_cap_on_thread(env, yaw=1.1)
    action = hold(env)
    env.task.after_step(env.model, env.data)
    env.data.xfrc_applied[env.task._part_bid, 5] = -0.05  # part of the saved state
    saved = env.get_state()
    after = [env.step(action)[0]["environment_state"] for _ in range(20)]
    env.reset(seed=4)  # the weld goes off and its relative pose is rewritten
    env.set_state(saved)
    again = [env.step(action)[0]["environment_state"] for _ in range(20)]
    np.testing.assert_array_equal(np.array(after), np.array(again))
    assert env.task._engaged


# ----- stages, tags, success -----


def test_screw_cap_success_false_at_reset_true_at_scripted_end_state(screw):
    env = screw
    _, info = env.reset(seed=0)
    assert not info["is_success"] and info["stage"] == 0
    assert [k for k in info if k.startswith("reached_")] == [f"reached_{s}" for s in SCREW_CAP_STAGES]
    assert not any(info[f"reached_{s}"] for s in SCREW_CAP_STAGES)
    task, m, d = env.task, env.model, env.data
    seat_cap_on_thread(env)
    # a loosely screwed cap is not tight
    d.qpos[task._hinge_qadr] = -np.pi
    d.qpos[task._slide_qadr] = -task.config.thread_pitch_m / 2
    mujoco.mj_forward(m, d)
    assert not task.tight(d)
    # the scripted end state: stages 1-5 were reached in order, the cap is screwed home, hands off
    task.set_state({**task.get_state(), "reached": 5})
    for _ in range(120):
        d.xfrc_applied[task._part_bid, 5] = -0.1
        env.step(hold(env))
    d.xfrc_applied[:] = 0.0
    _, reward, _, _, info = env.step(hold(env))
    assert info["stage"] == 6 and info["reached_release_both"]
    assert info["is_success"] and info["tight"] and reward == 6.0


def set_peg_inserted(env) -> None:
    task, m, d = env.task, env.model, env.data
    mouth = task.hole_top(d)
    q, v = task._part_qadr, task._part_dofadr
    bottom = mouth - (0.0, 0.0, task.config.hole_depth_m)
    d.qpos[q : q + 3] = bottom + (0.0, 0.0, PEG_HALF_LENGTH + 0.0005)
    d.qpos[q + 3 : q + 7] = (1.0, 0.0, 0.0, 0.0)
    d.qvel[v : v + 6] = 0.0
    mujoco.mj_forward(m, d)


def test_peg_success_false_at_reset_true_at_scripted_end_state(peg):
    env = peg
    _, info = env.reset(seed=0)
    assert not info["is_success"] and info["stage"] == 0
    assert [k for k in info if k.startswith("reached_")] == [f"reached_{s}" for s in PEG_IN_HOLE_STAGES]
    set_peg_inserted(env)
    env.task.set_state({**env.task.get_state(), "reached": 5})
    _, reward, _, _, info = env.step(hold(env))
    assert info["inserted"] and info["depth_m"] >= env.task.config.depth_threshold_m
    assert info["is_success"] and info["stage"] == 6 and reward == 6.0
    assert info["failure_tags"] == []


def alignment(env, obs: dict) -> np.ndarray:
    names, part = env.task.environment_state_names, {"peg_in_hole": "peg", "screw_cap": "cap"}[env.task.name]
    return obs["environment_state"][[names.index(f"{part}_err_{a}") for a in "xyz"]]


def test_alignment_features_resolve_a_millimetre_at_the_mouth_and_saturate_away():
    assert len(make("peg_in_hole").task.environment_state_names) == 8  # off by default
    peg = gym.make(gym_id("peg_in_hole"), task_options={"alignment_state": True}).unwrapped
    screw = gym.make(gym_id("screw_cap"), task_options={"alignment_state": True}).unwrapped
    # peg: tip 1 mm off the hole's axis (along the base's x), 5 mm above the mouth
    obs, _ = peg.reset(seed=0)
    assert np.all(np.abs(alignment(peg, obs)[:2]) > 0.99)  # the peg starts on the table, cm away
    task, d = peg.task, peg.data
    bm = d.xmat[task._held_bid].reshape(3, 3)
    q, v = task._part_qadr, task._part_dofadr
    d.qpos[q : q + 3] = task.hole_top(d) + bm @ (0.001, 0.0, 0.005 + PEG_HALF_LENGTH)
    d.qpos[q + 3 : q + 7] = yaw_quat(yaw_of(bm))
    d.qvel[v : v + 6] = 0.0
    mujoco.mj_forward(peg.model, d)
    err = alignment(peg, peg._observation())
    assert err[0] == pytest.approx(np.tanh(0.001 / ALIGN_SCALE_XY_M), abs=0.02)
    assert abs(err[1]) < 0.02 and 0.1 < err[2] < 0.4
    # cap: on the thread start, the error is zero in all three
    obs, _ = screw.reset(seed=0)
    assert alignment(screw, obs)[2] < -0.99  # the cap lies on the table below the neck
    seat_cap_on_thread(screw)
    assert np.all(np.abs(alignment(screw, screw._observation())) < 0.05)


def test_peg_put_in_without_the_earlier_stages_is_wrong_sequence(peg):
    env = peg
    env.reset(seed=0)
    set_peg_inserted(env)
    _, reward, _, _, info = env.step(hold(env))
    assert info["inserted"]  # physically in, but no stage was reached in order
    assert info["stage"] == 0 and not info["is_success"] and reward == 0.0
    assert "wrong_sequence" in info["failure_tags"]


def test_right_lifting_before_left_holds_is_wrong_sequence(peg):
    # a constructed episode: the expert's right arm runs, the left arm stays home
    out = run_expert(peg, seed=1, max_steps=200, left_frozen=True)
    info = out["info"]
    assert "wrong_sequence" in info["failure_tags"]
    assert max(out["stages"]) == 0


def test_dropped_cap_is_grasp_slip(screw):
    env = screw
    obs, _ = env.reset(seed=2)
    expert = EXPERTS.get("screw_cap")(env)
    expert.reset(env.np_random)
    for _ in range(env.episode_steps):
        obs, _, _, _, info = env.step(expert.act(obs))
        if info["stage"] == 2 and env.data.xpos[env.task._part_bid, 2] > 0.1:
            break
    action = expert.act(obs)
    action[env.embodiment.gripper_action_index("right")] = 1.0
    for _ in range(60):
        obs, _, _, _, info = env.step(action)
    assert "grasp_slip" in info["failure_tags"] and info["stage"] == 2


def test_a_cap_knocked_off_the_table_lands_on_the_floor(screw):
    """The workcell's floor collides: a part off the table edge comes to rest 0.75 m down, and the metrics
    stay finite (before, it fell without end: a seat gap of tens of metres in the failed episodes)."""
    env = screw
    env.reset(seed=0)
    task, m, d = env.task, env.model, env.data
    q, v = task._part_qadr, task._part_dofadr
    d.qpos[q : q + 3] = (0.75, 0.0, 0.05)  # beyond the table's edge (x = 0.6)
    d.qvel[v : v + 6] = 0.0
    hold_action = hold(env)
    for _ in range(40):  # 2 s at 20 Hz: the fall takes 0.4 s
        _, _, _, _, info = env.step(hold_action)
    z = d.xpos[task._part_bid, 2]
    assert -0.76 < z < -0.72, z
    assert -1.0 < env.task.evaluate(m, d)["seat_gap_m"] < 0


def test_grippers_touching_is_contact_collision(peg):
    env = peg
    env.reset(seed=0)
    m, d, emb = env.model, env.data, env.embodiment
    # both tool points meet above the table centre, fingers facing each other
    left = emb.solve_ik(m, d, "left", np.array([-0.01, 0.0, 0.2]), np.eye(3))
    right = emb.solve_ik(m, d, "right", np.array([0.01, 0.0, 0.2]), np.diag([-1.0, -1.0, 1.0]))
    d.qpos[emb._qadr["left"]] = left.qpos
    d.qpos[emb._qadr["right"]] = right.qpos
    mujoco.mj_forward(m, d)
    env.task.after_step(m, d)
    assert "contact_collision" in env.task.failure_tags(m, d)


# ----- experts -----


@pytest.mark.parametrize(
    ("task", "seed"), [("screw_cap", 0), ("screw_cap", 11), ("peg_in_hole", 0), ("peg_in_hole", 5)]
)
def test_expert_succeeds_on_fixed_seeds(task, seed):
    env = make(task)
    out = run_expert(env, seed)
    info = out["info"]
    assert info["is_success"], info
    assert info["failure_tags"] == []
    stages = out["stages"]
    # stages are reached one after the other, each at its own step
    assert stages == sorted(stages) and set(stages) == set(range(7))
    firsts = [stages.index(s) for s in range(1, 7)]
    assert firsts == sorted(firsts) and len(set(firsts)) == 6
    if task == "screw_cap":
        assert info["turns"] >= env.task.config.turns_to_tighten - env.task.config.turn_tolerance
        # a wrist turn is limited (120 degrees): 1.5 turns took at least five turn cycles
        turns = [seg.name for seg in out["expert"]._segments if seg.name.startswith("turn_")]
        assert len(turns) >= 5


@pytest.mark.slow
@pytest.mark.parametrize("task", ["screw_cap", "peg_in_hole"])
def test_expert_success_over_100_seeds(task):
    env = make(task)
    wins = sum(bool(run_expert(env, seed)["info"]["is_success"]) for seed in range(100))
    assert wins >= 90
