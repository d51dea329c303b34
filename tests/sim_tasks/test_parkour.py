"""Parkour task and teacher: options, the course per seed, the height scan in the observation, reward and
metrics, state save/restore across courses, the curriculum, and the teacher on flat ground and easy stairs.

The registry suite (tests/sim_tasks/test_envs.py) runs check_env, determinism, save/restore and the rest on
``parkour`` like on every task."""

from __future__ import annotations

import numpy as np
import pytest

import sim_tasks
from sim_tasks import EXPERTS, TASKS, gym_id
from sim_tasks.embodiments.h1_2 import FOOT_HALF
from sim_tasks.env import BimanualEnv, describe
from sim_tasks.experts.parkour import (
    ParkourExpert,
    ParkourPlanParams,
    PlanError,
    centre_line,
    plan_footholds,
    plan_params_for,
    segment_params_for,
)
from sim_tasks.tasks.parkour import DifficultyCurriculum, ParkourConfig, ParkourTask
from sim_tasks.terrain import generate_course

# An installed checkout registers the task through its entry points; a source tree that was not reinstalled
# since the task was added gets it in-process, so these tests run either way.
if "parkour" not in TASKS:
    TASKS.register("parkour", ParkourTask)
    EXPERTS.register("parkour", ParkourExpert)
    sim_tasks.register_envs()

#: a stairs course whose first riser is within the scan (0.5 m ahead of the start)
NEAR_STAIRS = {"terrain": "stairs", "difficulty": 0.5, "start_pad_m": 0.2, "platform_m": [0.3, 0.3]}


def env_state_slices(env: BimanualEnv) -> dict[str, slice]:
    names = env.task.environment_state_names
    out = {}
    for key in ("scan_", "scan_truth_", "base_lin_vel_", "depth_"):
        idx = [i for i, n in enumerate(names) if n.startswith(key) and (key != "scan_" or "truth" not in n)]
        if idx:
            out[key.rstrip("_")] = slice(idx[0], idx[-1] + 1)
    return out


# ----- options -----
def test_gym_id_and_defaults():
    assert gym_id("parkour") == "sim_tasks/Parkour-v0"
    d = describe("parkour")
    # 61 locomotion values, base linear velocity, a 17 x 11 scan
    assert d.environment_state_dim == 61 + 3 + 187
    assert (
        describe("parkour", task_options={"privileged_scan": True}).environment_state_dim == 61 + 3 + 2 * 187
    )
    assert describe("parkour", task_options={"scan_pattern": "line"}).environment_state_dim == 61 + 3 + 41


@pytest.mark.parametrize(
    "options, match",
    [
        ({"terrain": "lava"}, "unknown terrain type 'lava'"),
        ({"difficulty": 1.5}, r"difficulty must be in \[0, 1\]"),
        ({"difficulty": -0.1}, r"difficulty must be in \[0, 1\]"),
        ({"terrain": "stones", "width_m": 0.8}, "too narrow for stones"),
        ({"terrain": "gaps", "platform_m": [2.0, 1.0]}, "platform_m"),
        ({"scan_pattern": "cone"}, "unknown scan pattern"),
        ({"arm_task": "reach"}, "arm_task 'idle' only"),
    ],
)
def test_bad_options_are_one_line_value_errors(options, match):
    with pytest.raises(ValueError, match=match) as err:
        ParkourConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in options.items()})
    assert "\n" not in str(err.value)
    with pytest.raises(ValueError, match=match):
        describe("parkour", task_options=options)  # what bimanual-record checks before it records


def test_record_cli_takes_the_terrain_flags_and_exits_2_on_bad_ones(tmp_path, capsys):
    from bimanual.cli.record import main, parse_task_flags

    assert parse_task_flags("parkour", ["--terrain", "stairs", "--difficulty", "0.2"]) == {
        "terrain": "stairs",
        "difficulty": 0.2,
    }
    for bad in (["--terrain", "lava"], ["--difficulty", "2"]):
        with pytest.raises(SystemExit) as exc:
            main(["--task", "parkour", "--episodes", "1", "--root", str(tmp_path / "ds"), *bad])
        assert exc.value.code == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and "error" in err
    assert not (tmp_path / "ds").exists()  # nothing half-written


# ----- the course -----
def test_course_changes_with_the_seed_and_is_kept_in_the_state():
    env = BimanualEnv("parkour", render_mode=None, task_options={"terrain": "mixed", "difficulty": 0.3})
    env.reset(seed=1)
    a = env.task.course
    info_a = env.task.evaluate(env.model, env.data)
    state = env.get_state()
    env.reset(seed=2)
    b = env.task.course
    assert info_a["course_seed"] != env.task.evaluate(env.model, env.data)["course_seed"]
    assert [s.kind for s in a.segments] != [s.kind for s in b.segments] or a.blocks != b.blocks
    # the compiled boxes follow the course: the start pad's box and the first obstacle's
    box = env.model.body("terrain_box_1")
    blk = b.blocks[1]
    assert box.pos[0] == pytest.approx((blk.x0 + blk.x1) / 2)
    env.set_state(state)  # restoring an episode of another course brings its course back
    assert env.task.course.blocks == a.blocks
    assert env.model.body("terrain_box_1").pos[0] == pytest.approx((a.blocks[1].x0 + a.blocks[1].x1) / 2)
    env.reset(seed=1)
    assert env.task.course.blocks == a.blocks  # same seed, same course


def test_no_floor_under_a_gap():
    env = BimanualEnv("parkour", render_mode=None, task_options={"terrain": "gaps", "difficulty": 0.5})
    env.reset(seed=0)
    assert "floor" not in [env.model.geom(i).name for i in range(env.model.ngeom)]
    seg = next(s for s in env.task.course.segments if s.kind == "gap")
    x = 0.5 * sum(seg.obstacle_x)
    import mujoco

    geom = np.zeros(1, dtype=np.int32)
    dist = mujoco.mj_ray(
        env.model,
        env.data,
        np.array([x, 0.0, 3.0]),
        np.array([0.0, 0.0, -1.0]),
        np.array([1, 0, 0, 0, 0, 0], dtype=np.uint8),
        1,
        -1,
        geom,
    )
    # the ray falls to the gap's floor, depth 0.5 + 1.5 d below the ground
    assert 3.0 - dist == pytest.approx(-seg.params["depth_m"], abs=1e-6)


def test_set_difficulty_changes_the_next_course_without_recompiling():
    env = BimanualEnv("parkour", render_mode=None, task_options={"terrain": "boxes", "difficulty": 0.0})
    model = env.model
    env.reset(seed=0)
    h0 = next(s for s in env.task.course.segments if s.kind == "box").params["height_m"]
    env.task.set_difficulty(0.5)
    env.reset(seed=0)
    h1 = next(s for s in env.task.course.segments if s.kind == "box").params["height_m"]
    assert env.model is model and (h0, h1) == pytest.approx((0.2, 0.5))
    assert env.task.evaluate(env.model, env.data)["difficulty"] == 0.5


# ----- observation -----
def test_scan_in_the_observation_matches_the_grid():
    env = BimanualEnv("parkour", render_mode=None, task_options={**NEAR_STAIRS, "privileged_scan": True})
    obs, _ = env.reset(seed=0)
    hold = env.embodiment.home_action
    for _ in range(3):
        obs, *_ = env.step(hold)
    sl = env_state_slices(env)
    task, data = env.task, env.data
    pos = data.xpos[env.embodiment.base_body]
    yaw = float(np.arctan2(data.xmat[env.embodiment.base_body][3], data.xmat[env.embodiment.base_body][0]))
    pts = task.scanner.world_points(pos, yaw)
    expect = task.course.height_at(pts[:, 0], pts[:, 1]) - pos[2]
    scan = obs["environment_state"][sl["scan"]]
    np.testing.assert_allclose(scan, expect, atol=1e-5)  # float32 observation
    np.testing.assert_allclose(obs["environment_state"][sl["scan_truth"]], expect, atol=1e-5)
    assert scan.max() - scan.min() > 0.3  # the stairs are in view
    # base linear velocity in the pelvis frame
    mat = data.xmat[env.embodiment.base_body].reshape(3, 3)
    np.testing.assert_allclose(obs["environment_state"][sl["base_lin_vel"]], mat.T @ data.qvel[:3], atol=1e-5)


def test_student_scan_is_noisy_and_delayed_and_the_truth_is_kept_apart():
    opts = {**NEAR_STAIRS, "privileged_scan": True, "scan_delay_steps": 2, "scan_noise_std_m": 0.02}
    env = BimanualEnv("parkour", render_mode=None, task_options=opts)
    obs, _ = env.reset(seed=0)
    sl = env_state_slices(env)
    hold = env.embodiment.home_action
    truths = []
    for _ in range(6):
        obs, *_ = env.step(hold)
        truths.append(obs["environment_state"][sl["scan_truth"]].copy())
    student = obs["environment_state"][sl["scan"]]
    err = student - truths[-3]  # two steps late
    assert 0.01 < float(np.std(err)) < 0.03
    assert abs(float(np.mean(err))) < 0.01


def test_depth_camera_option_renders_the_head_camera():
    env = BimanualEnv(
        "parkour", render_mode=None, task_options={**NEAR_STAIRS, "depth_camera": True, "depth_size": 16}
    )
    obs, _ = env.reset(seed=0)
    sl = env_state_slices(env)
    depth = obs["environment_state"][sl["depth"]].reshape(16, 16)
    assert depth.shape == (16, 16) and np.all(depth > 0) and np.all(depth <= 3.0)
    assert depth.std() > 0.01  # the ground ahead, not a blank image
    np.testing.assert_allclose(depth, env.task.depth_image(env.data), atol=1e-4)


# ----- reward and metrics -----
def test_reward_terms_sum_to_the_reward_and_no_success_at_reset():
    env = BimanualEnv("parkour", render_mode=None, task_options={"terrain": "gaps", "difficulty": 0.3})
    obs, info = env.reset(seed=0)
    assert info["success"] is False and info["is_success"] is False
    assert {
        "approach",
        "takeoff",
        "flight",
        "clearance",
        "landing_impact",
        "foothold",
        "recovery",
        "termination",
        "success",
    } <= set(info["reward_terms"])
    for key in ("distance_m", "progress", "fallen", "clearance_m", "landing_impact_bw", "time_to_stable_s"):
        assert key in info
    expert = ParkourExpert(env)
    expert.reset(env.np_random)
    for _ in range(120):
        obs, reward, term, _, info = env.step(expert.act(obs))
        assert reward == pytest.approx(sum(info["reward_terms"].values()))
        assert not term
    assert info["reward_terms"]["approach"] > 0  # walking towards the course end


def test_reward_scales_come_from_the_config():
    terms = {}
    for scale in (1.0, 3.0):
        env = BimanualEnv(
            "parkour",
            render_mode=None,
            task_options={"terrain": "flat", "reward_approach": scale, "reward_upright": -2.0 * scale},
        )
        obs, _ = env.reset(seed=0)
        _, _, _, _, info = env.step(env.embodiment.home_action)
        terms[scale] = info["reward_terms"]
    assert terms[3.0]["approach"] == pytest.approx(3 * terms[1.0]["approach"])
    assert terms[3.0]["upright"] == pytest.approx(3 * terms[1.0]["upright"])


def test_a_fall_into_a_gap_ends_the_episode():
    env = BimanualEnv("parkour", render_mode=None, task_options={"terrain": "gaps", "difficulty": 0.5})
    env.reset(seed=0)
    seg = next(s for s in env.task.course.segments if s.kind == "gap")
    b = env.embodiment.base_qadr
    env.data.qpos[b] = 0.5 * sum(seg.obstacle_x)  # the robot over the gap's middle
    hold = env.embodiment.home_action
    for _ in range(150):
        _, reward, term, _, info = env.step(hold)
        if term:
            break
    assert term and info["fallen"] and info["fell_into_hole"] and not info["success"]
    assert info["reward_terms"]["termination"] == pytest.approx(-200.0)


# ----- the teacher -----
def assert_soles_on_their_tops(course, plan, margin_m: tuple[float, float]) -> None:
    """Every corner of each foothold's sole, grown by ``margin_m`` (x, y), lies on the foothold's top: the
    highest block holding the corner is at the foothold's height (stones: at the ground's, over the pit)."""
    hx, hy = FOOT_HALF
    mx, my = margin_m
    for f in plan:
        for dx in (-hx - mx + 1e-6, hx + mx - 1e-6):
            for dy in (-hy - my + 1e-6, hy + my - 1e-6):
                x, y = f.x + dx, f.y + dy
                tops = [b.top_z for b in course.blocks if b.x0 <= x <= b.x1 and b.y0 <= y <= b.y1]
                assert max(tops) == pytest.approx(f.z, abs=1e-9)


def longest_step(plan, lands=lambda f: True) -> float:
    """The longest step of a foot (from its last foothold to its next) among the steps that land where
    ``lands(foothold)`` holds."""
    return max(b.x - a.x for a, b in zip(plan, plan[2:], strict=False) if lands(b))


def test_foothold_plan_avoids_edges_and_holes():
    course = generate_course(ParkourConfig(terrain="stones", difficulty=0.3).terrain_config(), 3)
    feet = {"left": np.array([0.03, 0.1]), "right": np.array([0.03, -0.1])}
    plan = plan_footholds(course, feet)
    assert plan[-1].x > course.end_x
    for f in plan:
        assert not course.is_hole(f.x, f.y)
    # the plan's margins are 2.5 cm along x, 2 cm sideways
    assert_soles_on_their_tops(course, plan, ParkourPlanParams().margin_m)
    sides = [f.side for f in plan]
    assert all(a != b for a, b in zip(sides, sides[1:], strict=False))
    wide = generate_course(ParkourConfig(terrain="gaps", difficulty=1.0).terrain_config(), 0)
    with pytest.raises(PlanError, match="no foothold sequence"):
        plan_footholds(wide, feet)  # a 1 m gap is beyond a step


def test_path_over_stones_shifts_sideways_only_as_far_as_the_stones_force_it():
    """Over a run of stones the feet's centre line keeps its y from stone to stone while both feet fit, and
    otherwise moves to the nearest y where they do: each shift is the least the next stone needs. (Centre to
    centre, the weight swung up to 0.6 m sideways in one step and the teacher fell at d = 0.)"""
    course = generate_course(ParkourConfig(terrain="stones", difficulty=0.0).terrain_config(), 1_000_000)
    xs = np.arange(0.0, course.end_x, 0.01)
    yc = centre_line(course, xs)
    runs = [seg.stones for seg in course.segments if seg.stones]
    assert runs
    for stones in runs:
        prev, moved = 0.0, 0.0
        at_middles = centre_line(course, np.array([0.5 * (s[0] + s[1]) for s in stones]))
        for (x0, x1, y0, y1), y in zip(stones, at_middles, strict=True):
            on = yc[(xs >= x0) & (xs <= x1)]
            room = 0.5 * (y1 - y0) - 0.1 - 0.05 - 0.02  # half the stone less half the stance, sole, margin
            mid = 0.5 * (y0 + y1)
            assert np.all(np.abs(on - mid) <= room + 1e-9)  # both feet on the stone
            need = max(0.0, abs(prev - mid) - room)
            assert abs(y - prev) == pytest.approx(need, abs=1e-6)
            moved += abs(y - prev)
            prev = y
        centres = [0.0] + [0.5 * (c + d) for _, _, c, d in stones]
        assert moved < 0.5 * sum(abs(b - a) for a, b in zip(centres, centres[1:], strict=False))


@pytest.mark.parametrize(
    "options",
    [{"terrain": "flat"}, {"terrain": "stairs", "difficulty": 0.1}, {"terrain": "stones", "difficulty": 0.0}],
)
def test_teacher_crosses_flat_ground_easy_stairs_and_stones(options):
    env = BimanualEnv("parkour", render_mode=None, task_options=options)
    obs, _ = env.reset(seed=0)
    expert = ParkourExpert(env)
    expert.reset(env.np_random)
    assert expert.plan_error is None
    for _ in range(env.episode_steps):
        obs, _, term, trunc, info = env.step(expert.act(obs))
        if term or trunc:
            break
    assert info["success"] and not info["fallen"] and not info["physics_unstable"]
    assert info["progress"] == pytest.approx(1.0)
    if options["terrain"] == "stairs":
        assert info["obstacle_crossings"] > 0 and info["clearance_m"] > 0.0


def test_teacher_drops_from_a_high_box_onto_a_sole_that_touches():
    """A 0.38 m box (d = 0.3) is higher than the legs reach down from its top with the stance ankle in its
    range: the step down is a drop. Its swing ends only once the landing sole touches (the gait holds at the
    swing's last tick, the pelvis going down), the trailing foot then lifts its heel, and the box is crossed;
    0.32 m boxes (d = 0.2) have no drop."""
    assert not _drop_steps({"terrain": "boxes", "difficulty": 0.2})
    options = {"terrain": "boxes", "difficulty": 0.3, "segments": 1}
    env = BimanualEnv("parkour", render_mode=None, task_options=options)
    obs, _ = env.reset(seed=0)
    expert = ParkourExpert(env)
    expert.reset(env.np_random)
    ctl = expert.controller
    drops = sorted(ctl._drops)
    assert drops and all(ctl.footholds[j - 1].z - ctl.footholds[j].z > 0.35 for j in drops)
    held, gaps = 0, []
    for _ in range(env.episode_steps):
        j, i = ctl.step_of(ctl.tick)
        obs, _, term, trunc, info = env.step(expert.act(obs))
        held = max(held, ctl._held)
        j_after, _ = ctl.step_of(ctl.tick)
        if j in drops and j_after == j + 1:  # the drop's swing has just ended: its sole is down
            sole, _ = ctl.emb.sole_pose(env.data, ctl.swing_side(j))
            gaps.append(float(sole[2]) - ctl.footholds[j].z)
        if term or trunc:
            break
    assert held > 0, "no drop waited for its sole"
    assert len(gaps) == len(drops) and max(gaps) <= ctl.pp.touch_m + 0.01
    assert info["success"] and not info["fallen"]


def _drop_steps(options: dict) -> set[int]:
    env = BimanualEnv("parkour", render_mode=None, task_options=options)
    env.reset(seed=0)
    expert = ParkourExpert(env)
    expert.reset(env.np_random)
    return expert.controller._drops


def test_teacher_labels_states_off_its_own_plan():
    """DAgger needs labels in the states a learner reaches: mid-course (on the stairs) the executed actions
    are perturbed for a second (noise on every joint target) and then frozen for 0.2 s while the teacher
    labels in shadow; its labels then differ from its clean run's actions at the same ticks (it answers the
    state it is in, not its clock alone) and, executed again, still cross the course."""
    options = {"terrain": "stairs", "difficulty": 0.2, "segments": 1}

    def crossing(perturb: bool, steps: int | None = None) -> tuple[dict, list[np.ndarray]]:
        env = BimanualEnv("parkour", render_mode=None, task_options=options)
        obs, _ = env.reset(seed=0)
        expert = ParkourExpert(env)
        expert.reset(env.np_random)
        rng = np.random.default_rng(0)
        labels, held = [], None
        for k in range(steps or env.episode_steps):
            label = expert.act(obs)
            labels.append(label)
            action = label
            if perturb and 600 <= k < 650:  # the robot is on the first treads (x ~ 4 m)
                action = label + rng.normal(0.0, 0.05, label.shape).astype(np.float32)
            if perturb and 650 <= k < 660:
                held = action if held is None else held
                action = held
            obs, _, term, trunc, info = env.step(action)
            if term or trunc:
                break
        return info, labels

    clean_info, clean = crossing(False, steps=700)
    info, labels = crossing(True)
    assert clean_info["obstacle_crossings"] > 0 and not clean_info["fallen"]  # on the stairs by tick 700
    assert info["success"] and not info["fallen"], "the teacher did not recover from the perturbation"
    after = np.abs(np.array(labels[660:700]) - np.array(clean[660:700])).max()
    assert after > 0.02  # rad: the labels after the perturbation answer the perturbed state


@pytest.mark.parametrize("difficulty", [0.0, 0.3])
def test_the_default_mixed_course_fits_in_an_episode(difficulty):
    """The teacher's planned crossing of the default course (mixed, 8 segments, 30-34 m) ends, with a tenth
    to spare, before the episode is truncated (at 3000 steps every crossing timed out at ~57%)."""
    env = BimanualEnv("parkour", render_mode=None, task_options={"difficulty": difficulty})
    assert env.task.config.terrain == "mixed"
    for seed in range(3):
        env.reset(seed=seed)
        expert = ParkourExpert(env)
        expert.reset(env.np_random)
        assert expert.plan_error is None
        assert expert.controller._starts[-1] < 0.9 * env.episode_steps


def test_teacher_takes_no_noise():
    env = BimanualEnv("parkour", render_mode=None, task_options={"terrain": "flat"})
    with pytest.raises(ValueError, match="no waypoint noise"):
        ParkourExpert(env, noise_m=0.01)


# ----- curriculum -----
def test_curriculum_rule():
    cur = DifficultyCurriculum(start=0.2, window=5)
    for _ in range(4):
        assert cur.update(True) == 0.2  # the window is not full yet
    assert cur.update(True) == pytest.approx(0.25)  # 5 / 5 >= 70%
    for ok in (True, False, True):
        assert cur.update(ok) == pytest.approx(0.25)  # 2 / 3: still judged, no demotion before 4 episodes
    assert cur.update(False) == pytest.approx(0.25)  # 2 / 4 = 50%: not below demote_below
    assert cur.update(False) == pytest.approx(0.2)  # 2 / 5 below 50% on a failure: down
    assert [e["difficulty"] for e in cur.curve][-1] == pytest.approx(0.25)
    low = DifficultyCurriculum(start=0.0, window=3, min_episodes=1)
    assert low.update(False) == 0.0  # never below low
    with pytest.raises(ValueError):
        DifficultyCurriculum(start=0.5, high=0.4)
    assert len(cur.as_dict()["curve"]) == 10


def test_the_teacher_takes_its_long_step_parameters_on_stones_and_gaps_only():
    long_step = plan_params_for("stones")
    assert long_step.walking.shares_at_soles and long_step.walking.torso_counter_gain > 0
    assert long_step.yaw_kp < ParkourPlanParams().yaw_kp
    # its smaller edge margins shorten the longest step over a gap, every sole still wholly on a stone
    course = generate_course(ParkourConfig(terrain="stones", difficulty=0.3).terrain_config(), 3)
    feet = {"left": np.array([0.03, 0.1]), "right": np.array([0.03, -0.1])}
    longest = {}
    for name, params in (("default", ParkourPlanParams()), ("long_step", long_step)):
        plan = plan_footholds(course, feet, params)
        longest[name] = longest_step(plan)
        assert_soles_on_their_tops(course, plan, params.margin_m)
    assert longest["long_step"] < longest["default"] - 0.02
    assert plan_params_for("gaps") == long_step
    for terrain in ("boxes", "stairs", "mixed", "flat"):
        assert plan_params_for(terrain) == ParkourPlanParams()
    env = BimanualEnv("parkour", task_options={"terrain": "stones", "difficulty": 0.1})
    assert ParkourExpert(env).controller.pp == long_step
    given = ParkourPlanParams(yaw_kp=123.0)
    assert ParkourExpert(env, params=given).controller.pp == given  # explicit parameters win
    env.close()


def test_on_a_mixed_course_the_long_step_segments_take_their_own_parameters():
    """Footholds over stones and gaps keep the long-step margins (shorter steps over the holes), those on
    boxes the defaults; the steps there walk with the long-step settings, switched at a swing start, the
    steps by a box without; a new episode starts from the course's own parameters."""
    long_step, default = plan_params_for("stones"), ParkourPlanParams()
    assert segment_params_for("mixed") == {"gap": long_step, "stones": long_step}
    assert segment_params_for("stones") == {} and segment_params_for("boxes") == {}
    env = BimanualEnv("parkour", render_mode=None, task_options={"difficulty": 0.3})
    for seed in range(50):
        obs, _ = env.reset(seed=seed)
        kinds = [seg.kind for seg in env.task.course.segments]
        if "stones" in kinds and "box" in kinds:
            break
    course = env.task.course
    expert = ParkourExpert(env)
    expert.reset(env.np_random)
    ctl = expert.controller
    assert expert.plan_error is None and ctl.pp == default

    def segment_of(x: float) -> str:
        return course.segment_at(x).kind

    plan, feet = ctl.footholds, {s: ctl.feet0[s][:2] for s in ("left", "right")}
    stones = [s.obstacle_x for s in course.segments if s.kind == "stones"]
    on_stones = [j for j, f in enumerate(plan) if any(a <= f.x <= b for a, b in stones)]
    on_boxes = [j for j, f in enumerate(plan) if segment_of(f.x) == "box" and f.z > 0.1]
    assert on_stones and on_boxes
    assert_soles_on_their_tops(course, [plan[j] for j in on_stones], long_step.margin_m)
    assert_soles_on_their_tops(course, [plan[j] for j in on_boxes], default.margin_m)
    uniform = plan_footholds(course, feet, default)  # the default margins everywhere

    def on_stones_segment(f) -> bool:
        return segment_of(f.x) == "stones"

    assert longest_step(plan, on_stones_segment) < longest_step(uniform, on_stones_segment) - 0.02
    assert all(ctl._step_pp[j] == default for j in on_boxes)
    for j in on_stones:
        assert ctl._step_pp[j].walking == long_step.walking and ctl._step_pp[j].yaw_kp == long_step.yaw_kp
    assert all(p.step_s == default.step_s for p in ctl._step_pp)  # the rest stays the course's
    # walking: the first long step's double support keeps the last step's settings, its swing takes its own
    # with the torso gain ramping up over the swing
    j = next(q for q in range(1, len(plan)) if ctl._step_pp[q] != default and ctl._step_pp[q - 1] == default)
    n, n_ds = ctl._ticks(j)
    while ctl.t0 is None:  # the gait starts after the crouch
        obs, *_ = env.step(expert.act(obs))
    seen = []
    for i in (0, n_ds - 1, n_ds, (n + n_ds) // 2, n - 1):
        ctl.tick = ctl.k0 + ctl._starts[j] + i
        ctl._use_step_params()
        seen.append((ctl.p.shares_at_soles, ctl.p.torso_counter_gain, ctl.pp.yaw_kp))
    gain = long_step.walking.torso_counter_gain
    assert [x[0] for x in seen] == [False, False, True, True, True]
    assert [x[2] for x in seen] == [default.yaw_kp] * 2 + [long_step.yaw_kp] * 3
    assert seen[1][1] == 0.0 and 0.0 < seen[2][1] < seen[3][1] < gain and seen[4][1] == pytest.approx(gain)
    # an episode that ended on the stones leaves the next one planned with the course's own parameters
    env.reset(seed=seed)
    ctl.pp, ctl.p = long_step, long_step.walking
    expert.reset(env.np_random)
    assert ctl.pp == default and ctl.p == default.walking and ctl.footholds == plan
    # explicit parameters hold for the whole course
    assert ParkourExpert(env, params=default).controller.segment_params == {}
    env.close()
