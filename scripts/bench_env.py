"""Benchmarks for the simulation base and the recorder, printed side by side with their bars.

    MUJOCO_GL=egl .venv/bin/python scripts/bench_env.py            # everything (~6 min on 2 cores)
    MUJOCO_GL=egl .venv/bin/python scripts/bench_env.py --skip-record

Measures, in one run on this machine:
  * env steps/s with one 480x640 `top` camera: ours vs gym_aloha's AlohaTransferCube-v0 (pixels_agent_pos)
  * env steps/s with all three cameras at 240x320, and physics only (no cameras)
  * scripted expert success over 100 seeds
  * wall time to record 50 episodes, three cameras at 240x320, on 2 workers
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import gymnasium as gym  # noqa: E402

from sim_tasks.timing import hold_rate  # noqa: E402


def ours(n: int, **kw) -> float:
    import sim_tasks

    env = gym.make(sim_tasks.gym_id("cube_transfer"), **kw)
    try:
        return hold_rate(env, n, warmup=5)
    finally:
        env.close()


def gym_aloha_rate(n: int) -> float | None:
    try:
        import gym_aloha  # noqa: F401
    except ImportError:
        return None
    env = gym.make("gym_aloha/AlohaTransferCube-v0", obs_type="pixels_agent_pos")
    try:
        return hold_rate(env, n, warmup=2)
    finally:
        env.close()


def expert_success(n_seeds: int) -> tuple[float, float]:
    import sim_tasks
    from sim_tasks import EXPERTS

    env = gym.make(sim_tasks.gym_id("cube_transfer")).unwrapped
    ok, t, steps = 0, time.perf_counter(), 0
    for seed in range(n_seeds):
        obs, info = env.reset(seed=seed)
        expert = EXPERTS.get("cube_transfer")(env)
        expert.reset(env.np_random)
        for _ in range(env.episode_steps):
            obs, _, term, trunc, info = env.step(expert.act(obs))
            steps += 1
            if term or trunc:
                break
        ok += bool(info["is_success"])
    return ok / n_seeds, steps / (time.perf_counter() - t)


def record_time(episodes: int, workers: int) -> tuple[float, int]:
    from bimanual.recorder import RecordConfig, record

    tmp = Path(tempfile.mkdtemp(prefix="bimanual-bench-"))
    try:
        cfg = RecordConfig(
            task="cube_transfer",
            repo_id="bench/cube_transfer",
            episodes=episodes,
            root=tmp / "ds",
            workers=workers,
            image_size=(240, 320),
        )
        t = time.perf_counter()
        summary = record(cfg, progress=False, log=lambda *_: None)
        return time.perf_counter() - t, summary.kept
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--skip-record", action="store_true")
    p.add_argument("--record-episodes", type=int, default=50)
    p.add_argument("--workers", type=int, default=2)
    args = p.parse_args()

    rows: list[tuple[str, str, str, str]] = []
    top480 = ours(300, obs_type="pixels_agent_pos", cameras=("top",), image_size=(480, 640))
    ref = gym_aloha_rate(30)
    rows.append(("CubeTransfer-v1, top 480x640 (steps/s)", f"{top480:.1f}", "-", ""))
    if ref is None:
        rows.append(("gym_aloha AlohaTransferCube-v0, pixels_agent_pos", "not installed", "-", ""))
    else:
        rows.append(("gym_aloha AlohaTransferCube-v0, pixels_agent_pos (steps/s)", f"{ref:.1f}", "-", ""))
        ratio = top480 / ref
        rows.append(("  speed-up ours / gym_aloha", f"{ratio:.1f}x", ">= 5x", "ok" if ratio >= 5 else "MISS"))
    three = ours(
        200, obs_type="pixels_agent_pos", cameras=("top", "left_wrist", "right_wrist"), image_size=(240, 320)
    )
    rows.append(
        (
            "CubeTransfer-v1, 3 cameras 240x320 (steps/s)",
            f"{three:.1f}",
            ">= 25",
            "ok" if three >= 25 else "MISS",
        )
    )
    phys = ours(3000, obs_type="state")
    rows.append(
        (
            "CubeTransfer-v1, physics only (control steps/s)",
            f"{phys:.0f}",
            ">= 1000",
            "ok" if phys >= 1000 else "MISS",
        )
    )
    rate, expert_sps = expert_success(100)
    rows.append(
        ("scripted expert success, seeds 0-99", f"{rate:.0%}", ">= 95%", "ok" if rate >= 0.95 else "MISS")
    )
    rows.append(("  expert + physics (control steps/s)", f"{expert_sps:.0f}", "-", ""))
    if not args.skip_record:
        secs, kept = record_time(args.record_episodes, args.workers)
        label = f"record {args.record_episodes} episodes, 3 cams 240x320, {args.workers} workers (min)"
        ok = secs <= 600 and kept == args.record_episodes
        rows.append((label, f"{secs / 60:.2f}", "<= 10", "ok" if ok else "MISS"))

    width = max(len(r[0]) for r in rows)
    print(f"{'measure':<{width}}  {'measured':>12}  {'bar':>8}  ")
    for name, value, bar, verdict in rows:
        print(f"{name:<{width}}  {value:>12}  {bar:>8}  {verdict}")


if __name__ == "__main__":
    main()
