"""Benchmark of the h1_2 humanoid tasks against the issue's bars; prints only what this run measured.

    MUJOCO_GL=egl .venv/bin/python scripts/bench_humanoid.py                 # 50 episodes per condition
    MUJOCO_GL=egl .venv/bin/python scripts/bench_humanoid.py --episodes 20   # quicker

Rows, all measured in this run on this machine:
  * env control steps/s, physics only (a held action) and with the head camera at 240x320;
  * the scripted expert's fall rate and gait-averaged velocity tracking error (``tracking_error_mps``, see
    sim_tasks/tasks/locomotion.py) under the four conditions of the issue: arms idle (``walk``), arms
    reaching (``walk`` with ``arm_task="reach"``; also its mean hand-to-target distance), carrying 2 kg and
    5 kg (``carry``; also the payload drop rate);
  * walk_and_reach expert success (a hand within 5 cm of the point) and fall rate.

Evaluation seeds are 1,000,000 + episode index: bimanual-eval's seeds, disjoint from the recorder's.
"""

from __future__ import annotations

import argparse
import os
import time
import warnings

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np  # noqa: E402

from bimanual.constants import EVAL_SEED_START  # noqa: E402
from sim_tasks.env import BimanualEnv  # noqa: E402
from sim_tasks.registry import EXPERTS  # noqa: E402
from sim_tasks.timing import hold_rate  # noqa: E402

warnings.filterwarnings("ignore", category=UserWarning)

#: (label, task, task options, fall-rate bar, tracking-error bar m/s)
CONDITIONS = (
    ("arms idle", "walk", {}, 0.02, 0.08),
    ("arms reaching", "walk", {"arm_task": "reach"}, 0.05, 0.12),
    ("carry 2 kg", "carry", {"payload_mass_kg": 2.0}, 0.08, 0.15),
    ("carry 5 kg", "carry", {"payload_mass_kg": 5.0}, 0.15, 0.22),
)
SEED0 = EVAL_SEED_START


def steps_per_s(task: str, n: int, **kw) -> float:
    """Env control steps per second holding the start pose (the robot stands on its servos; a fall
    restarts the episode inside the timed loop)."""
    env = BimanualEnv(task, **kw)
    try:
        return hold_rate(env, n, restart=True)
    finally:
        env.close()


def run_expert(task: str, options: dict, episodes: int) -> dict[str, float]:
    """Roll the task's scripted expert out for ``episodes`` seeds; means of its metrics."""
    env = BimanualEnv(task, task_options=options)
    expert = EXPERTS.get(task)(env)
    rows = []
    for ep in range(episodes):
        obs, _ = env.reset(seed=SEED0 + ep)
        expert.reset(env.np_random)
        info: dict = {}
        for _ in range(env.task.config.episode_steps):
            obs, _, term, trunc, info = env.step(expert.act(obs))
            if term or trunc:
                break
        rows.append(
            (
                info["fallen"],
                info["tracking_error_mps"],
                info["success"],
                info.get("payload_dropped", False),
                info.get("hand_target_error_m", 0.0),
            )
        )
    env.close()
    r = np.array(rows, dtype=np.float64)
    return {
        "fall_rate": float(r[:, 0].mean()),
        "tracking_error_mps": float(r[:, 1].mean()),
        "success_rate": float(r[:, 2].mean()),
        "drop_rate": float(r[:, 3].mean()),
        "hand_target_error_m": float(r[:, 4].mean()),
    }


def row(label: str, value: str, bar: str) -> None:
    print(f"{label:48s} {value:>10s} {bar:>10s}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=50, help="expert episodes per condition (issue: 50)")
    ap.add_argument("--rate-steps", type=int, default=1000, help="control steps for the physics-only rate")
    ap.add_argument("--skip-rates", action="store_true", help="leave out the steps/s rows")
    args = ap.parse_args()
    t0 = time.perf_counter()
    print(f"{'measure':48s} {'measured':>10s} {'bar':>10s}")
    if not args.skip_rates:
        phys = steps_per_s("walk", args.rate_steps)
        row("env steps/s, physics only", f"{phys:.0f}", ">= 500")
        cam = steps_per_s(
            "walk",
            max(50, args.rate_steps // 10),
            obs_type="pixels_agent_pos",
            cameras="head",
            image_size="240x320",
        )
        row("env steps/s, head camera 240x320", f"{cam:.1f}", ">= 20")
    for label, task, options, fall_bar, err_bar in CONDITIONS:
        r = run_expert(task, options, args.episodes)
        row(f"expert fall rate, {label}", f"{r['fall_rate']:.1%}", f"<= {fall_bar:.0%}")
        row(f"expert tracking error m/s, {label}", f"{r['tracking_error_mps']:.3f}", f"<= {err_bar}")
        if options.get("arm_task") == "reach":
            row(f"expert mean hand-target distance m, {label}", f"{r['hand_target_error_m']:.3f}", "-")
        if task == "carry":
            row(f"expert payload drop rate, {label}", f"{r['drop_rate']:.1%}", "-")
    r = run_expert("walk_and_reach", {}, args.episodes)
    row("walk_and_reach expert success", f"{r['success_rate']:.1%}", ">= 80%")
    row("walk_and_reach expert fall rate", f"{r['fall_rate']:.1%}", "-")
    print(f"episodes per condition: {args.episodes} (seeds {SEED0}..{SEED0 + args.episodes - 1}); ", end="")
    print(f"wall time {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
