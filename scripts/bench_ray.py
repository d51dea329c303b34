"""Recording on Ray against the local executor: episodes per minute, same seeds, same machine, one run.

    MUJOCO_GL=egl .venv/bin/python scripts/bench_ray.py                 # 20 state-only cube_transfer demos
    MUJOCO_GL=egl .venv/bin/python scripts/bench_ray.py --episodes 40 --workers 2
    MUJOCO_GL=egl .venv/bin/python scripts/bench_ray.py --eval --episodes 20  # evaluation instead

Records ``--episodes`` state-only episodes three times into fresh roots, with ``--workers`` workers each:

  * ``local``: the local executor (worker processes);
  * ``ray (session up)``: Ray tasks on a Ray session opened before the clock starts, as on a cluster
    where ``ray start`` ran beforehand (the Ray start is timed on its own line);
  * ``ray (started by the run)``: ``--executor ray`` as a user types it, Ray started and stopped inside.

Each figure is episodes / wall time of ``record()`` (checks, worker start, episodes, merges) and its
ratio to ``local``, with the CPU seconds the run used (this process and its descendants: the workers and
Ray's daemons), which a shared machine's load moves far less than wall time. ``--rounds R`` repeats the
three runs in rotated order and prints medians. The datasets are compared (actions and states bit for
bit). Last, an expected-scaling line for N nodes like this one, from the measured per-episode cost and
merge cost. Measure on an idle machine: the load average is printed first.

``--eval`` times evaluation instead: the task's scripted expert on ``--episodes`` evaluation seeds, the
local path (one process stepping ``--workers`` envs as a vector env) against ``--executor ray``
(``--workers`` tasks at once, Ray started by the run), and checks that both give the same episode rows.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import statistics
import tempfile
import threading
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import psutil  # noqa: E402
import pyarrow.parquet as pq  # noqa: E402

from bimanual.recorder import RecordConfig, RecordSummary, record  # noqa: E402

COLUMNS = ("action", "observation.state", "observation.environment_state", "episode_seed")


def columns(root: Path) -> dict[str, np.ndarray]:
    files = sorted((root / "data").glob("chunk-*/file-*.parquet"))
    tables = [pq.read_table(f, columns=list(COLUMNS)).to_pydict() for f in files]
    return {k: np.concatenate([np.asarray(t[k]) for t in tables]) for k in COLUMNS}


class CpuMeter:
    """CPU seconds (user + system) used by this process and all its descendants while it runs.

    A shared machine's load stretches wall times by tens of percent from one run to the next; the CPU
    time an executor spends (its workers, and Ray's raylet, GCS and agents) moves much less. Processes
    are sampled every 0.2 s; each one counts from its reading at the start (0 when it starts later) to
    its last reading (children exit before the end).
    """

    def __init__(self) -> None:
        self.first: dict[tuple[int, float], float] = {}
        self.last: dict[tuple[int, float], float] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)

    def _sample(self) -> dict[tuple[int, float], float]:
        me, out = psutil.Process(), {}
        for proc in [me, *me.children(recursive=True)]:
            with contextlib.suppress(psutil.Error):
                t = proc.cpu_times()
                out[(proc.pid, proc.create_time())] = t.user + t.system
        return out

    def _loop(self) -> None:
        while not self._stop.wait(0.2):
            self.last.update(self._sample())

    def __enter__(self) -> CpuMeter:
        self.first = self._sample()
        self.last = dict(self.first)
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()
        self.last.update(self._sample())

    @property
    def seconds(self) -> float:
        return sum(v - self.first.get(k, 0.0) for k, v in self.last.items())


def run(base: Path, name: str, args: argparse.Namespace, executor: str) -> tuple[RecordSummary, float, float]:
    """One recording into a fresh root: its summary, wall seconds and CPU seconds."""
    cfg = RecordConfig(
        task=args.task,
        repo_id=f"bench/{name}",
        episodes=args.episodes,
        root=base / name,
        workers=args.workers,
        cameras=(),
        seed=0,
        keep_failed=True,
        merge_every_s=args.merge_every_s,
        task_options={"episode_steps": args.episode_steps} if args.episode_steps else {},
        executor=executor,
    )
    with CpuMeter() as cpu:
        t = time.perf_counter()
        summary = record(cfg, progress=False, log=lambda *_: None)
        wall = time.perf_counter() - t
    return summary, wall, cpu.seconds


def run_ray_up(
    base: Path, name: str, args: argparse.Namespace
) -> tuple[RecordSummary, float, float, float]:
    """A run on a Ray session opened before the clock starts; also returns the session's start time."""
    import ray

    t = time.perf_counter()
    ray.init(num_cpus=args.workers, include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    ray_start = time.perf_counter() - t
    try:
        summary, wall, cpu = run(base, name, args, "ray")
    finally:
        ray.shutdown()
    return summary, wall, cpu, ray_start


VARIANTS = ("local", "ray (session up)", "ray (started by the run)")


def bench_eval(args: argparse.Namespace) -> None:
    """``--eval``: the expert evaluated locally and on Ray; episodes per minute, CPU seconds, same rows."""
    from bimanual.evaluate import EvalConfig, evaluate_expert
    from bimanual.executors import throughput_line

    n, w = args.episodes, args.workers
    print(f"{n} {args.task} expert evaluation episodes, batch / tasks at once {w}, no videos")
    results = {}
    with tempfile.TemporaryDirectory(prefix="bench-ray-eval-") as tmp:
        for executor in ("local", "ray"):
            cfg = EvalConfig(
                policy_path=None,
                output_dir=Path(tmp) / executor,
                task=args.task,
                n_episodes=n,
                batch_size=w,
                videos=0,
                episode_length=args.episode_steps,
                executor=executor,
            )
            with CpuMeter() as cpu:
                t = time.perf_counter()
                res = evaluate_expert(cfg, progress=False)
                wall = time.perf_counter() - t
            results[executor] = res, wall
            rate = n / wall * 60
            print(f"  {executor:<6} {wall:6.1f} s, {rate:6.1f} episodes/min, {cpu.seconds:6.1f} s CPU")
    (local, local_s), (on_ray, ray_s) = results["local"], results["ray"]
    print(f"Ray episodes/min / local's: {local_s / ray_s:.2f} (Ray's start included)")
    for node in on_ray["executor"]["nodes"]:
        print("  " + throughput_line(node))
    keys = ("seed", "success", "steps", "failure_tags", "metrics")
    same = [{k: e[k] for k in keys} for e in local["episodes"]] == [
        {k: e[k] for k in keys} for e in on_ray["episodes"]
    ]
    print(f"same episode rows, Ray against local: {'yes' if same else 'NO'}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--task", default="cube_transfer")
    p.add_argument("--episode-steps", type=int, default=None, help="default: the task's")
    p.add_argument("--merge-every-s", type=float, default=30.0, help="the recorder's default")
    p.add_argument(
        "--rounds", type=int, default=1, help="repeat the three runs, in rotated order; medians are printed"
    )
    p.add_argument("--eval", action="store_true", help="time evaluation (the expert) instead of recording")
    args = p.parse_args()

    load = os.getloadavg()
    print(f"load average before: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} CPUs")
    if args.eval:
        bench_eval(args)
        return
    n, w = args.episodes, args.workers
    print(f"{n} state-only {args.task} episodes, seeds 0-{n - 1}, {w} workers, fresh roots, same seeds")
    walls: dict[str, list[float]] = {v: [] for v in VARIANTS}
    cpus: dict[str, list[float]] = {v: [] for v in VARIANTS}
    summaries: dict[str, list[RecordSummary]] = {v: [] for v in VARIANTS}
    ray_starts: list[float] = []
    same = True
    with tempfile.TemporaryDirectory(prefix="bench-ray-") as tmp:
        for r in range(args.rounds):
            base = Path(tmp) / f"round{r}"
            order = VARIANTS[r % 3 :] + VARIANTS[: r % 3]  # each variant goes first in turn (load drifts)
            for variant in order:
                if variant == "local":
                    summary, wall, cpu = run(base, "local", args, "local")
                elif variant == "ray (session up)":
                    summary, wall, cpu, ray_start = run_ray_up(base, "ray_up", args)
                    ray_starts.append(ray_start)
                else:
                    summary, wall, cpu = run(base, "ray_start", args, "ray")
                walls[variant].append(wall)
                cpus[variant].append(cpu)
                summaries[variant].append(summary)
                load1 = os.getloadavg()[0]
                print(f"  round {r + 1}: {variant:<25} {wall:6.1f} s, {cpu:6.1f} s CPU, load {load1:.1f}")
            ref = columns(base / "local")
            for name in ("ray_up", "ray_start"):
                got = columns(base / name)
                same &= all(np.array_equal(ref[k], got[k]) for k in COLUMNS)
            shutil.rmtree(base)
    load = os.getloadavg()
    med = {v: statistics.median(walls[v]) for v in VARIANTS}
    local_rate = n / med["local"] * 60
    cpu_med = {v: statistics.median(cpus[v]) for v in VARIANTS}
    head = ("executor", "wall s", "episodes/min", "x local", "CPU s", "x local", "episode s", "merge s")
    print(f"medians over {args.rounds} round(s):")
    print("{:<26} {:>7} {:>13} {:>8} {:>7} {:>8} {:>10} {:>8}".format(*head))
    for v in VARIANTS:
        rate = n / med[v] * 60
        eps = [s.episode_s for s in summaries[v] if s.episode_s is not None]
        ep = f"{statistics.median(eps):.2f}" if eps else "-"
        merge = statistics.median(s.merge_s for s in summaries[v])
        cpu_x = cpu_med[v] / cpu_med["local"]
        print(
            f"{v:<26} {med[v]:7.1f} {rate:13.1f} {rate / local_rate:8.2f} {cpu_med[v]:7.1f} {cpu_x:8.2f} "
            f"{ep:>10} {merge:8.1f}"
        )
    ratios = [
        f"{walls['local'][r] / walls[v][r]:.2f}" for r in range(args.rounds) for v in VARIANTS[1:]
    ]
    print(f"Ray episodes/min / local's, per round (session up, started by the run): {', '.join(ratios)}")
    print(f"ray start (ray.init, {w} CPUs), median: {statistics.median(ray_starts):.1f} s")
    print(f"same actions and states, Ray against local: {'yes' if same else 'NO'}")
    print(f"load average after: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    # Expected scaling: each node runs `workers` episodes at once at the measured per-episode cost; the
    # driver hands out no seed while it merges (one merge every --merge-every-s), so the cluster runs at
    # (1 - merge time / merge period) of that. A merge copies the dataset, so its time grows with it.
    up = summaries["ray (session up)"]
    c = statistics.median(s.episode_s for s in up if s.episode_s is not None)
    per_merge = statistics.median(s.merge_s / max(s.merges, 1) for s in up)
    busy = max(0.0, 1 - per_merge / args.merge_every_s) if args.merge_every_s else 1.0
    fixed = med["ray (session up)"] - n * c / w - statistics.median(s.merge_s for s in up)
    parts = [f"{k} node{'s' if k > 1 else ''} {k * w / c * busy * 60:.0f}/min" for k in (1, 2, 4, 8, 16, 64)]
    print(
        f"expected on N nodes like this one ({w} workers each, {c:.2f} s an episode on a worker, "
        f"{per_merge:.1f} s a merge every {args.merge_every_s:.0f} s on the driver, ~{max(fixed, 0):.0f} s "
        "fixed start): " + ", ".join(parts)
    )
    print(
        "  (a merge copies the dataset: its time grows with the dataset, and once it nears --merge-every-s "
        "the driver is the bottleneck; raise --merge-every-s for long runs)"
    )

if __name__ == "__main__":
    main()
