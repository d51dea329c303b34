"""Benchmark of the h1_2 humanoid tasks against the issue's bars; prints only what this run measured.

    MUJOCO_GL=egl python scripts/bench_humanoid.py --episodes 50

Rows: env steps/s physics only (hold action) and with the head camera at 240x320; the scripted expert's
fall rate and gait-averaged velocity tracking error under arms idle (walk), carrying 2 kg and 5 kg (carry),
and walk_and_reach success. The "arms reaching while walking" condition has no expert yet and is listed
as not measured.
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

from sim_tasks.env import BimanualEnv
from sim_tasks.registry import EXPERTS

warnings.filterwarnings("ignore", category=UserWarning)

CONDITIONS = (
    ("arms idle", "walk", {}, 0.02, 0.08),
    ("carry 2 kg", "carry", {"payload_mass_kg": 2.0}, 0.08, 0.15),
    ("carry 5 kg", "carry", {"payload_mass_kg": 5.0}, 0.15, 0.22),
)


def steps_per_s(task: str, n: int, **kw) -> float:
    env = BimanualEnv(task, **kw)
    obs, _ = env.reset(seed=0)
    action = env.embodiment.action_from_state(obs["agent_pos"])
    t = time.perf_counter()
    for i in range(n):
        _, _, term, trunc, _ = env.step(action)
        if term or trunc:
            env.reset(seed=i)
    rate = n / (time.perf_counter() - t)
    env.close()
    return rate


def run_expert(task: str, options: dict, episodes: int) -> dict[str, float]:
    env = BimanualEnv(task, task_options=options)
    expert = EXPERTS.get(task)(env)
    falls, errs, succ, extra = 0, [], 0, []
    for seed in range(episodes):
        obs, _ = env.reset(seed=10_000 + seed)
        expert.reset(env.np_random)
        for _ in range(env.task.config.episode_steps):
            obs, _, term, trunc, info = env.step(expert.act(obs))
            if term or trunc:
                break
        falls += bool(info["fallen"])
        errs.append(info["tracking_error_mps"])
        succ += bool(info["success"])
        extra.append(bool(info.get("payload_dropped", False)))
    return {
        "fall_rate": falls / episodes,
        "tracking_error_mps": float(np.mean(errs)),
        "success_rate": succ / episodes,
        "drop_rate": float(np.mean(extra)),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--rate-steps", type=int, default=1000)
    args = ap.parse_args()
    phys = steps_per_s("walk", args.rate_steps)
    cam = steps_per_s(
        "walk",
        max(50, args.rate_steps // 10),
        obs_type="pixels_agent_pos",
        cameras="head",
        image_size="240x320",
    )
    print(f"{'measure':44s} {'measured':>10s} {'bar':>10s}")
    print(f"{'env steps/s, physics only':44s} {phys:10.0f} {'>= 500':>10s}")
    print(f"{'env steps/s, head camera 240x320':44s} {cam:10.1f} {'>= 20':>10s}")
    for label, task, options, fall_bar, err_bar in CONDITIONS:
        r = run_expert(task, options, args.episodes)
        fall_txt, err_txt = f"<= {fall_bar:.0%}", f"<= {err_bar}"
        print(f"{'expert fall rate, ' + label:44s} {r['fall_rate']:10.1%} {fall_txt:>10s}")
        print(f"{'expert tracking error m/s, ' + label:44s} {r['tracking_error_mps']:10.3f} {err_txt:>10s}")
        if task == "carry":
            print(f"{'expert payload drop rate, ' + label:44s} {r['drop_rate']:10.1%} {'-':>10s}")
    print(f"{'expert fall rate / error, arms reaching':44s} {'not measured (no expert yet)':>21s}")
    r = run_expert("walk_and_reach", {}, args.episodes)
    print(f"{'walk_and_reach expert success':44s} {r['success_rate']:10.1%} {'>= 80%':>10s}")
    print(f"{'walk_and_reach expert fall rate':44s} {r['fall_rate']:10.1%} {'-':>10s}")
    print(f"episodes per condition: {args.episodes} (seeds 10000+)")


if __name__ == "__main__":
    main()
