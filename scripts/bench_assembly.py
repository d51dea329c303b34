"""Benchmarks for the assembly tasks (screw_cap, peg_in_hole), printed side by side with their bars.

    MUJOCO_GL=egl .venv/bin/python scripts/bench_assembly.py              # both tasks, 100 seeds each
    MUJOCO_GL=egl .venv/bin/python scripts/bench_assembly.py --seeds 20 --tasks peg_in_hole

Measures, in one run on this machine, for each task:
  * env steps/s with the three cameras (top, left_wrist, right_wrist) at 240x320
  * physics-only control steps/s (state observations, no rendering, no expert)
Both replay the actions of the expert's seed-0 episode, so the contact-rich phases (grasps, the
thread, the insertion) are in the timing, not just an arm holding still.
  * scripted expert success over the seeds, mean episode length (steps until the expert's plan ends),
    the task metric means (screw cap: turns, seat gap, turn cycles; peg: depth, lateral offset) and how
    often each failure tag appeared
"""

from __future__ import annotations

import argparse
import os
import time
from collections import Counter

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

from sim_tasks.timing import timed_steps  # noqa: E402

CAMERAS = ("top", "left_wrist", "right_wrist")
TASKS = ("screw_cap", "peg_in_hole")
#: bars from the issue
BAR_CAMERAS_SPS = 20.0
BAR_PHYSICS_SPS = 500.0
BAR_SUCCESS = 0.90


def make(task: str, **kw) -> gym.Env:
    import sim_tasks

    return gym.make(sim_tasks.gym_id(task), **kw).unwrapped


def expert_episode(env, seed: int) -> dict:
    """One expert episode on a state env: its actions, final info and plan length."""
    from sim_tasks import EXPERTS

    obs, info = env.reset(seed=seed)
    expert = EXPERTS.get(env.task.name)(env)
    expert.reset(env.np_random)
    actions, plan_steps = [], None
    for t in range(env.episode_steps):
        action = expert.act(obs)
        actions.append(action)
        obs, _, term, trunc, info = env.step(action)
        if expert.done and plan_steps is None:
            plan_steps = t + 1
        if term or trunc:
            break
    cycles = sum(1 for s in getattr(expert, "_segments", []) if s.name.startswith("turn_"))
    return {"actions": actions, "info": info, "steps": plan_steps or len(actions), "cycles": cycles}


def repeated_replay_rate(task: str, actions: list[np.ndarray], repeats: int, **kw) -> float:
    """Control steps/s replaying ``actions`` from the seed-0 reset, ``repeats`` times."""
    env = make(task, **kw)
    try:
        n, elapsed = 0, 0.0
        for _ in range(repeats):
            env.reset(seed=0)
            steps, seconds = timed_steps(env, actions)
            n, elapsed = n + steps, elapsed + seconds
        return n / elapsed
    finally:
        env.close()


def bench_task(task: str, seeds: int, camera_steps: int) -> list[tuple[str, str, str, str]]:
    env = make(task)
    first = expert_episode(env, 0)
    cams = repeated_replay_rate(
        task,
        first["actions"][:camera_steps],
        1,
        obs_type="pixels_agent_pos",
        cameras=CAMERAS,
        image_size=(240, 320),
    )
    phys = repeated_replay_rate(task, first["actions"], 3, obs_type="state")

    wins, lengths, tags = 0, [], Counter()
    metrics: dict[str, list[float]] = {}
    keys = ("turns", "seat_gap_m") if task == "screw_cap" else ("depth_m", "lateral_offset_m")
    t = time.perf_counter()
    total_steps = 0
    for seed in range(seeds):
        ep = first if seed == 0 else expert_episode(env, seed)
        info = ep["info"]
        wins += bool(info["is_success"])
        lengths.append(ep["steps"])
        total_steps += len(ep["actions"])
        tags.update(info["failure_tags"])
        for k in keys:
            metrics.setdefault(k, []).append(float(info[k]))
        if task == "screw_cap":
            metrics.setdefault("turn cycles", []).append(ep["cycles"])
    expert_sps = total_steps / (time.perf_counter() - t)
    rate = wins / seeds

    def verdict(ok: bool) -> str:
        return "ok" if ok else "MISS"

    rows = [
        (
            f"{task}: 3 cameras 240x320 (steps/s)",
            f"{cams:.1f}",
            f">= {BAR_CAMERAS_SPS:.0f}",
            verdict(cams >= 20),
        ),
        (
            f"{task}: physics only (control steps/s)",
            f"{phys:.0f}",
            f">= {BAR_PHYSICS_SPS:.0f}",
            verdict(phys >= 500),
        ),
        (
            f"{task}: expert success, seeds 0-{seeds - 1}",
            f"{rate:.0%}",
            f">= {BAR_SUCCESS:.0%}",
            verdict(rate >= BAR_SUCCESS),
        ),
        (f"{task}:   mean episode length (steps)", f"{np.mean(lengths):.0f}", "-", ""),
    ]
    for k, vals in metrics.items():
        rows.append((f"{task}:   mean {k}", f"{np.mean(vals):.4g}", "-", ""))
    rows.append(
        (f"{task}:   failure tags", ", ".join(f"{k} {v}" for k, v in sorted(tags.items())) or "none", "-", "")
    )
    rows.append((f"{task}:   expert + physics (control steps/s)", f"{expert_sps:.0f}", "-", ""))
    env.close()
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--tasks", default=",".join(TASKS), help="comma-separated subset of " + ",".join(TASKS))
    p.add_argument("--seeds", type=int, default=100)
    p.add_argument("--camera-steps", type=int, default=300, help="steps timed with the three cameras")
    args = p.parse_args()
    tasks = [t.strip() for t in args.tasks.split(",") if t.strip()]
    unknown = set(tasks) - set(TASKS)
    if unknown:
        p.error(f"unknown task(s): {', '.join(sorted(unknown))}")

    rows: list[tuple[str, str, str, str]] = []
    for task in tasks:
        rows += bench_task(task, args.seeds, args.camera_steps)
    width = max(len(r[0]) for r in rows)
    vwidth = max(12, *(len(r[1]) for r in rows))
    print(f"{'measure':<{width}}  {'measured':>{vwidth}}  {'bar':>8}")
    for name, value, bar, verdict in rows:
        print(f"{name:<{width}}  {value:>{vwidth}}  {bar:>8}  {verdict}")


if __name__ == "__main__":
    main()
