"""Policy benchmark: record demos of a task, train ACT / Diffusion / ACT+sync with its presets,
evaluate each (and the scripted expert) on the same seeds, measure CPU inference latency at batch 1,
and write a report.

    MUJOCO_GL=egl .venv/bin/python scripts/bench_policies.py --out outputs/bench_policies
    MUJOCO_GL=egl .venv/bin/python scripts/bench_policies.py --policies act,diffusion --eval-episodes 200
    MUJOCO_GL=egl .venv/bin/python scripts/bench_policies.py --task towel_fold --fold-type half \
        --policies act --out outputs/bench_towel_half

Bars (issue "ACT and Diffusion Policy through one config layer", cube transfer): state mode, 50 demos,
this CPU: ACT >= 90% and Diffusion >= 80% success over 200 episodes, each trained in <= 45 min; ACT
<= 10 ms and Diffusion (10 DDIM steps) <= 25 ms per chunk. For the other tasks the reference column is
the product's published "typical" success (ACT / DP: towel folding 65 / 72, pouring 78 / 75, cap
assembly 55 / 68). Prints measured numbers next to them.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from bimanual.artifacts import RecordMeta  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
#: (success bar, chunk-latency bar in ms) per task and policy; success references where no bar is set
BARS = {
    "cube_transfer": {"act": (0.90, 10.0), "diffusion": (0.80, 25.0), "act_sync": (None, None)},
    "towel_fold": {"act": (0.65, 10.0), "diffusion": (0.72, 25.0)},
    "pour": {"act": (0.78, 10.0), "diffusion": (0.75, 25.0)},
    "screw_cap": {"act": (0.55, 10.0), "diffusion": (0.68, 25.0)},
}


def run(cmd: list[str], log: Path) -> float:
    t = time.monotonic()
    with open(log, "w") as fh:
        res = subprocess.run(cmd, stdout=fh, stderr=subprocess.STDOUT)
    if res.returncode != 0:
        sys.exit(f"failed ({res.returncode}): {' '.join(cmd)}; see {log}")
    return time.monotonic() - t


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=Path("outputs/bench_policies"))
    p.add_argument("--policies", default="act,diffusion,act_sync")
    p.add_argument("--demos", type=int, default=50)
    p.add_argument("--eval-episodes", type=int, default=200)
    p.add_argument("--dataset", type=Path, default=None, help="reuse a state-only dataset of the task")
    p.add_argument("--task", default="cube_transfer")
    p.add_argument("--steps", type=int, default=None, help="override the presets' training steps")
    p.add_argument(
        "--threads",
        type=int,
        default=None,
        help="torch threads for training and evaluation (default: bimanual.runtime.default_threads())",
    )
    args, task_flags = p.parse_known_args()  # the rest: task options for bimanual-record (--fold-type half)
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    task = args.task
    data = args.dataset or out / "data" / f"{task}_{args.demos}"
    if args.dataset is None and not (data / "meta" / "info.json").is_file():
        run(
            [
                str(BIN / "bimanual-record"),
                "--task",
                task,
                *task_flags,
                "--episodes",
                str(args.demos),
                "--workers",
                "2",
                "--cameras",
                "none",
                "--repo-id",
                f"bench/{task}",
                "--root",
                str(data),
                "--seed",
                "0",
                "--quiet",
            ],
            out / "record.log",
        )
    threads = [f"--threads={args.threads}"] if args.threads else []
    rows = []
    expert_dir = out / "eval_expert"
    if not (expert_dir / "eval_info.json").is_file():
        options = RecordMeta.read(data).task_options or {}
        run(
            [
                str(BIN / "bimanual-eval"),
                "--expert",
                f"--task={task}",
                f"--task_options={json.dumps(options)}",
                f"--n_episodes={args.eval_episodes}",
                f"--output_dir={expert_dir}",
                "--videos=1",
            ],
            out / "eval_expert.log",
        )
    for policy in args.policies.split(","):
        run_dir = out / f"train_{policy}"
        if not (run_dir / "bimanual_train.json").is_file():
            run(
                [
                    str(BIN / "bimanual-train"),
                    f"--config={ROOT}/configs/train/{task}_{policy}.yaml",
                    f"--dataset.repo_id=bench/{task}",
                    f"--dataset.root={data}",
                    f"--output_dir={run_dir}",
                    *([f"--steps={args.steps}"] if args.steps else []),
                    *threads,
                ],
                out / f"train_{policy}.log",
            )
        meta = json.loads((run_dir / "bimanual_train.json").read_text())
        ev = out / f"eval_{policy}"
        if not (ev / "eval_info.json").is_file():
            run(
                [
                    str(BIN / "bimanual-eval"),
                    f"--policy.path={run_dir}",
                    "--n_episodes",
                    str(args.eval_episodes),
                    "--batch_size",
                    "10",
                    "--output_dir",
                    str(ev),
                    "--videos",
                    "2",
                    *threads,
                ],
                out / f"eval_{policy}.log",
            )
        lat_dir = out / f"latency_{policy}"
        if not (lat_dir / "eval_info.json").is_file():
            run(
                [
                    str(BIN / "bimanual-eval"),
                    f"--policy.path={run_dir}",
                    "--n_episodes",
                    "3",
                    "--batch_size",
                    "1",
                    "--output_dir",
                    str(lat_dir),
                    "--videos",
                    "0",
                    *threads,
                ],
                out / f"latency_{policy}.log",
            )
        info = json.loads((ev / "eval_info.json").read_text())
        lat = json.loads((lat_dir / "eval_info.json").read_text())["latency_ms"]["per_chunk"]
        rows.append((policy, info["overall"], meta["train_time_s"] / 60, lat))
    subprocess.run(
        [
            str(BIN / "bimanual-report"),
            str(expert_dir),
            *[str(out / f"eval_{p}") for p in args.policies.split(",")],
            "--output_dir",
            str(out / "report"),
            "--title",
            f"{task}, state mode, {meta['demos']} demos",
        ],
        check=True,
    )
    bars = BARS.get(task, {})
    kind = "bar" if task == "cube_transfer" else "ref"
    train_bar = "45" if task == "cube_transfer" else "-"
    expert = json.loads((expert_dir / "eval_info.json").read_text())["overall"]
    lo, hi = expert["success_ci95"]
    print(f"{task}: scripted expert {expert['success_rate']:.1%} ({lo:.1%}-{hi:.1%}) on the same seeds")
    print(
        f"{'policy':<10} {'success (95% CI)':>24} {kind:>6} {'train min':>10} {'bar':>6} "
        f"{'chunk ms p50/p95 (batch 1)':>28} {'bar':>6}"
    )
    for policy, o, minutes, lat in rows:
        sbar, lbar = bars.get(policy, (None, None))
        lo, hi = o["success_ci95"]
        print(
            f"{policy:<10} {o['success_rate']:>7.1%} ({lo:.1%}-{hi:.1%}) {_bar(sbar, '%', kind):>6} "
            f"{minutes:>10.1f} {train_bar:>6} {lat['p50']:>14.1f} / {lat['p95']:<11.1f} "
            f"{_bar(lbar, 'ms', kind):>6}"
        )
    print(f"report: {out / 'report' / 'report.md'}")


def _bar(value, unit: str, kind: str = "bar") -> str:
    if value is None:
        return "-"
    if unit == "%":
        return f">={value:.0%}" if kind == "bar" else f"{value:.0%}"
    return f"<={value:.0f}"


if __name__ == "__main__":
    main()
