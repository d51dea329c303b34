"""Benchmarks for towel folding (TowelFold-v0), printed side by side with the issue's bars.

    MUJOCO_GL=egl .venv/bin/python scripts/bench_towel.py              # everything (~15 min on 2 cores)
    MUJOCO_GL=egl .venv/bin/python scripts/bench_towel.py --seeds 20 --fold-types half

Measures, in one run on this machine:
  * env steps/s with the three cameras ``top,left_wrist,right_wrist`` at 240x320 (default resolution)
  * physics-only control steps/s (50 Hz, no cameras) at the default resolution
  * physics-only control steps/s vs cloth resolution, towel at rest and during an expert half fold
    (env.step time only, the expert's IK excluded)
  * scripted expert success over seeds 0..N-1 per fold type, with the mean fold score, covered-area ratio,
    corner error, failure tags, and the count of episodes with NaN / physics blow-ups
"""

from __future__ import annotations

import argparse
import os
import time
from collections import Counter

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np  # noqa: E402

from sim_tasks import EXPERTS  # noqa: E402
from sim_tasks.env import BimanualEnv  # noqa: E402
from sim_tasks.tasks.towel_fold import FOLD_TYPES, TowelFoldConfig  # noqa: E402
from sim_tasks.timing import hold_rate  # noqa: E402

CAMERAS = ("top", "left_wrist", "right_wrist")


def expert_episode(env: BimanualEnv, seed: int) -> tuple[dict, float, int, bool]:
    """One expert episode: final info, seconds spent in env.step, steps, any non-finite state or blow-up."""
    obs, info = env.reset(seed=seed)
    expert = EXPERTS.get("towel_fold")(env)
    expert.reset(env.np_random)
    step_time, steps, bad = 0.0, 0, False
    for _ in range(env.episode_steps):
        action = expert.act(obs)
        t = time.perf_counter()
        obs, _, term, trunc, info = env.step(action)
        step_time += time.perf_counter() - t
        steps += 1
        bad |= bool(info["physics_unstable"]) or not np.all(np.isfinite(obs["environment_state"]))
        if term or trunc:
            break
    return info, step_time, steps, bad


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, default=100)
    p.add_argument("--fold-types", default=",".join(FOLD_TYPES))
    p.add_argument("--resolutions", default="8,9,10,12,16")
    p.add_argument("--skip-expert", action="store_true")
    args = p.parse_args()
    default_res = TowelFoldConfig().resolution

    rows: list[tuple[str, str, str, str]] = []
    env = BimanualEnv("towel_fold", obs_type="pixels_agent_pos", cameras=CAMERAS, image_size=(240, 320))
    three = hold_rate(env, 100, warmup=5)
    env.close()
    name = f"TowelFold-v0 {default_res}x{default_res}"
    rows.append(
        (f"{name}, 3 cameras 240x320 (steps/s)", f"{three:.1f}", ">= 10", "ok" if three >= 10 else "MISS")
    )
    phys = hold_rate(BimanualEnv("towel_fold"), 1000, warmup=5)
    rows.append(
        (f"{name}, physics only (control steps/s)", f"{phys:.0f}", ">= 100", "ok" if phys >= 100 else "MISS")
    )

    scaling = []
    for n in (int(x) for x in args.resolutions.split(",")):
        env = BimanualEnv("towel_fold", task_options={"resolution": n})
        rest = hold_rate(env, 500, warmup=5)
        info, secs, steps, bad = expert_episode(env, 0)
        dt_ms = env.model.opt.timestep * 1000
        ok = bool(info["is_success"])
        scaling.append((n, dt_ms, rest, steps / secs, info["fold_score"], ok, bad, env.model.nv))

    expert_rows = []
    if not args.skip_expert:
        for fold in args.fold_types.split(","):
            env = BimanualEnv("towel_fold", task_options={"fold_type": fold})
            wins, scores, areas, corners, bad_eps, tags = 0, [], [], [], 0, Counter()
            t = time.perf_counter()
            for seed in range(args.seeds):
                info, _, _, bad = expert_episode(env, seed)
                wins += bool(info["is_success"])
                scores.append(info["fold_score"])
                areas.append(info["covered_area_ratio"])
                corners.append(info["corner_error_m"])
                bad_eps += bad
                tags.update(info["failure_tags"])
            rate = wins / args.seeds
            bar = ">= 90%" if fold in ("half", "triangle") else "measured"
            verdict = ("ok" if rate >= 0.9 else "MISS") if fold in ("half", "triangle") else ""
            rows.append((f"expert success, {fold}, seeds 0-{args.seeds - 1}", f"{rate:.0%}", bar, verdict))
            verdict = "ok" if bad_eps == 0 else "MISS"
            rows.append((f"  {fold}: episodes with NaN / blow-up", str(bad_eps), "0", verdict))
            per_episode = (time.perf_counter() - t) / args.seeds
            means = (np.mean(scores), np.min(scores), np.mean(areas), np.mean(corners))
            expert_rows.append((fold, rate, *means, dict(tags), per_episode))

    width = max(len(r[0]) for r in rows)
    print(f"{'measure':<{width}}  {'measured':>10}  {'bar':>8}")
    for name, value, bar, verdict in rows:
        print(f"{name:<{width}}  {value:>10}  {bar:>8}  {verdict}")
    print()
    print("physics-only control steps/s vs cloth resolution (half fold, seed 0 for the expert column)")
    head = ("vertices", "nv", "dt (ms)", "at rest", "expert fold", "fold score", "success", "NaN")
    print("  ".join(f"{h:>11}" for h in head))
    for n, dt_ms, rest, moving, score, ok, bad, nv in scaling:
        cells = (f"{n}x{n}", nv, f"{dt_ms:.2f}", f"{rest:.0f}", f"{moving:.0f}", f"{score:.3f}", ok, bad)
        print("  ".join(f"{c!s:>11}" for c in cells))
    if expert_rows:
        print()
        print("expert per fold type")
        head = ("fold", "success", "score mean", "score min", "area ratio", "corner mm", "s/episode")
        print("  ".join(f"{h:>10}" for h in head) + "  failure tags")
        for fold, rate, score, smin, area, corner, tags, spe in expert_rows:
            cells = (
                fold,
                f"{rate:.0%}",
                f"{score:.3f}",
                f"{smin:.3f}",
                f"{area:.3f}",
                f"{corner * 1000:.1f}",
                f"{spe:.2f}",
            )
            print("  ".join(f"{c:>10}" for c in cells) + f"  {tags or '-'}")


if __name__ == "__main__":
    main()
