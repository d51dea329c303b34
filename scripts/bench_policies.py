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
from pathlib import Path

import bench_common as bc

from bimanual.artifacts import ArtifactError, RecordMeta
from bimanual.cli import _common as cli

PROG = "bench_policies.py"
#: (success bar, chunk-latency bar in ms) per task and policy; success references where no bar is set
BARS = {
    "cube_transfer": {"act": (0.90, 10.0), "diffusion": (0.80, 25.0), "act_sync": (None, None)},
    "towel_fold": {"act": (0.65, 10.0), "diffusion": (0.72, 25.0)},
    "pour": {"act": (0.78, 10.0), "diffusion": (0.75, 25.0)},
    "screw_cap": {"act": (0.55, 10.0), "diffusion": (0.68, 25.0)},
}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=Path("outputs/bench_policies"))
    p.add_argument("--policies", default="act,diffusion,act_sync")
    p.add_argument("--demos", type=int, default=50)
    p.add_argument("--eval-episodes", type=int, default=200)
    p.add_argument("--dataset", type=Path, default=None, help="reuse a state-only dataset of the task")
    p.add_argument("--task", default="cube_transfer")
    p.add_argument("--steps", type=int, default=None, help="override the presets' training steps")
    cli.add_threads(p, help="torch threads for training and evaluation (default: bimanual's rule)")
    args, task_flags = p.parse_known_args()  # the rest: task options for bimanual-record (--fold-type half)
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    task = args.task
    policies = args.policies.split(",")
    data = args.dataset or out / "data" / f"{task}_{args.demos}"
    threads = bc.thread_flags(args.threads)
    rows = []
    expert_dir = out / bc.EXPERT_DIR
    try:
        if args.dataset is None:
            bc.record(task, task_flags, args.demos, data, out / "record.log")
        options = RecordMeta.read(data).task_options or {}
        log = out / "eval_expert.log"
        expert = bc.evaluate_expert(task, options, expert_dir, log, episodes=args.eval_episodes, videos=1)
        for policy in policies:
            runs = bc.PolicyRuns.under(out, policy)
            over = [*([f"--steps={args.steps}"] if args.steps else []), *threads]
            preset = bc.preset_path(task, policy)
            meta = bc.train(preset, data, task, runs.train, out / f"train_{policy}.log", over)
            n_eval, log = args.eval_episodes, out / f"eval_{policy}.log"
            info = bc.evaluate(runs.train, runs.eval, log, episodes=n_eval, videos=2, extra=threads)
            log = out / f"latency_{policy}.log"
            lat = bc.evaluate(runs.train, runs.latency, log, episodes=3, batch=1, extra=threads)
            rows.append((policy, info["overall"], meta["train_time_s"] / 60, lat["latency_ms"]["per_chunk"]))
        dirs = [expert_dir, *(bc.PolicyRuns.under(out, p).eval for p in policies)]
        title = f"{task}, state mode, {meta['demos']} demos"
        report_md = bc.report(dirs, out / "report", title, out / "report.log")
    except (bc.BenchError, ArtifactError) as exc:
        bc.fail(PROG, str(exc), code=1)
    bars = BARS.get(task, {})
    kind = "bar" if task == "cube_transfer" else "ref"
    train_bar = "45" if task == "cube_transfer" else "-"
    expert = expert["overall"]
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
    print(f"report: {report_md}")


def _bar(value, unit: str, kind: str = "bar") -> str:
    if value is None:
        return "-"
    if unit == "%":
        return f">={value:.0%}" if kind == "bar" else f"{value:.0%}"
    return f"<={value:.0f}"


if __name__ == "__main__":
    main()
