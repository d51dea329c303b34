"""Benchmarks for the pour task, printed side by side with the issue's bars.

    MUJOCO_GL=egl .venv/bin/python scripts/bench_pour.py              # everything (~25 min on 2 cores)
    MUJOCO_GL=egl .venv/bin/python scripts/bench_pour.py --seeds 20   # a quicker expert estimate

Measures, in one run on this machine:
  * env steps/s with the three cameras (top, left_wrist, right_wrist) at 240x320, over a whole
    expert episode (the pour included)
  * physics-only control steps/s at the default particle count: the expert's actions of one episode
    replayed through ``env.step`` (no rendering, no IK)
  * the same physics-only rate against the particle count (the README table)
  * scripted expert success over seeds 0..N-1 with mean accuracy, water in the cup, spill
"""

from __future__ import annotations

import argparse
import collections
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

from sim_tasks.timing import replay_rate  # noqa: E402

CAMERAS = ("top", "left_wrist", "right_wrist")


def make(**kw) -> gym.Env:
    import sim_tasks

    return gym.make(sim_tasks.gym_id("pour"), **kw).unwrapped


def expert_episode(env, seed: int) -> tuple[list[np.ndarray], dict, float]:
    """Run the expert once: its actions, the last info and the wall time of the episode."""
    from sim_tasks import EXPERTS

    obs, info = env.reset(seed=seed)
    expert = EXPERTS.get("pour")(env)
    expert.reset(env.np_random)
    actions = []
    t = time.perf_counter()
    for _ in range(env.episode_steps):
        action = expert.act(obs)
        actions.append(action)
        obs, _, term, trunc, info = env.step(action)
        if term or trunc:
            break
    return actions, info, time.perf_counter() - t


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, default=100)
    p.add_argument("--counts", default="25,50,60,100,150", help="particle counts for the scaling table")
    args = p.parse_args()

    rows: list[tuple[str, str, str, str]] = []
    state_env = make()
    actions, _, _ = expert_episode(state_env, 0)

    cam_env = make(obs_type="pixels_agent_pos", cameras=CAMERAS, image_size=(240, 320))
    three = replay_rate(cam_env, actions, seed=0)
    cam_env.close()
    rows.append(
        ("Pour-v0, 3 cameras 240x320 (steps/s)", f"{three:.1f}", ">= 10", "ok" if three >= 10 else "MISS")
    )

    phys = replay_rate(state_env, actions, seed=0)
    n_default = state_env.task.config.n_particles
    rows.append(
        (
            f"Pour-v0, physics only, {n_default} particles (control steps/s)",
            f"{phys:.0f}",
            ">= 100",
            "ok" if phys >= 100 else "MISS",
        )
    )

    scaling = []
    for n in (int(c) for c in args.counts.split(",")):
        env = make(task_options={"n_particles": n})
        acts, info, _ = expert_episode(env, 0)
        scaling.append(
            (n, env.task.config.radius_m, env.task.config.particle_ml, replay_rate(env, acts, seed=0), info)
        )
        env.close()

    infos, expert_steps, expert_time = [], 0, 0.0
    for seed in range(args.seeds):
        acts, info, secs = expert_episode(state_env, seed)
        infos.append(info)
        expert_steps += len(acts)
        expert_time += secs
    rate = np.mean([i["is_success"] for i in infos])
    acc = np.mean([i["accuracy"] for i in infos])
    label = f"scripted expert success, seeds 0-{args.seeds - 1}"
    rows.append((label, f"{rate:.0%}", ">= 90%", "ok" if rate >= 0.9 else "MISS"))
    rows.append(("  mean pour accuracy", f"{acc:.3f}", ">= 0.95", "ok" if acc >= 0.95 else "MISS"))
    rows.append(("  mean water in cup (ml)", f"{np.mean([i['in_cup_ml'] for i in infos]):.0f}", "-", ""))
    rows.append(("  mean water spilled (ml)", f"{np.mean([i['spilled_ml'] for i in infos]):.1f}", "-", ""))
    rows.append(("  spill events (> 10 ml)", f"{sum(i['spill_event'] for i in infos)}", "-", ""))
    rows.append(("  cup dropped", f"{sum(i['cup_dropped'] for i in infos)}", "-", ""))
    rows.append(("  expert + physics (control steps/s)", f"{expert_steps / expert_time:.0f}", "-", ""))
    tags = collections.Counter(t for i in infos for t in i["failure_tags"])

    width = max(len(r[0]) for r in rows)
    print(f"{'measure':<{width}}  {'measured':>10}  {'bar':>8}")
    for name, value, bar, verdict in rows:
        print(f"{name:<{width}}  {value:>10}  {bar:>8}  {verdict}")
    print("failure tags:", dict(tags) or "none")
    print()
    print("| particles | radius (mm) | ml each | physics-only control steps/s | expert seed 0: in cup (ml) |")
    print("|---|---|---|---|---|")
    for n, r, ml, sps, info in scaling:
        print(f"| {n} | {r * 1000:.1f} | {ml:.1f} | {sps:.0f} | {info['in_cup_ml']:.0f} |")
    state_env.close()


if __name__ == "__main__":
    main()
