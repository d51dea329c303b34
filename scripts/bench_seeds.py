"""ACT against ACT + arm-sync loss (act_sync) over several training seeds: does act_sync win beyond the
spread between seeds?

    MUJOCO_GL=egl .venv/bin/python scripts/bench_seeds.py --out outputs/bench_seeds
    MUJOCO_GL=egl .venv/bin/python scripts/bench_seeds.py --tasks towel_fold_half --steps 8000
    MUJOCO_GL=egl .venv/bin/python scripts/bench_seeds.py --data-from outputs/bench_matrix   # its demos
    MUJOCO_GL=egl .venv/bin/python scripts/bench_seeds.py --quick                           # smoke

Per task (default cube_transfer, towel_fold_half, pour): record ``--demos`` demos once (seeds 0..; or
take them from a bench_matrix output with ``--data-from``), then train each policy with each training
seed (``bimanual-train --seed=S``; default 1000, 1001, 1002: 1000 is bimanual-train's default, so those
runs repeat the single-seed figures) and evaluate each on the same ``--eval-episodes`` seeds from
1,000,000. Both policies start from the task's ACT preset ``configs/train/<task>_act.yaml``; act_sync
adds only ``--policy.type=act_sync --policy.sync_loss_weight=W`` (what cube_transfer_act_sync.yaml is),
so the two differ in the loss alone.

Prints per task and policy the success of every seed, the mean and the sample standard deviation over
seeds, and the verdict: "act_sync > ACT beyond the spread" holds on a task when every act_sync seed
scores above every ACT seed. With three seeds each, that ordering has probability 1/20 under "no
difference" (exact rank test), so a holding verdict is significant at 5% one-sided. Writes
OUT/seeds.md, OUT/seeds.json and one bimanual-report over every evaluation (OUT/report/).

Run time on the 2-core machine: 18 trainings at the presets' 20k steps (cube ~24 min each, towel ~80,
pour untimed) plus 18 evaluations of 100 episodes: roughly 12-16 hours; ``--steps 8000`` brings it to
~6 hours. ``--quick --tasks cube_transfer`` took 4.5 min under load 5.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import bench_common as bc

PROG = "bench_seeds.py"
POLICIES = ("act", "act_sync")
DEFAULT_TASKS = "cube_transfer,towel_fold_half,pour"
QUICK_HELP = "2 seeds, 2 demos, 2 steps, 2 episodes of 40 steps"


def build_parser() -> argparse.ArgumentParser:
    p = bc.bench_parser(PROG, __doc__, "default outputs/bench_seeds[_quick]")
    p.add_argument("--tasks", default=DEFAULT_TASKS, help=f"comma-separated (default {DEFAULT_TASKS})")
    p.add_argument("--seeds", default="1000,1001,1002", help="training seeds (bimanual-train --seed)")
    p.add_argument("--sync-loss-weight", type=float, default=0.1, help="act_sync's sync_loss_weight")
    p.add_argument("--data-from", type=Path, default=None, help="a bench_matrix --out to take demos from")
    p.add_argument("--demos", type=int, default=None, help="demos per task (default 50)")
    bc.add_run_args(p, per="run", steps_default="the ACT preset's", quick_help=QUICK_HELP)
    return p


def parse_seeds(text: str) -> list[int]:
    seeds = bc.parse_ints(text, "--seeds")
    if len(seeds) < 2 or len(set(seeds)) != len(seeds):
        raise bc.BenchError(f"--seeds needs at least two different seeds, got {text!r}")
    return seeds


def verdict(by_policy: dict[str, list[float]]) -> tuple[bool, str]:
    """(act_sync > ACT beyond the spread, a sentence saying why)."""
    act, sync = by_policy["act"], by_policy["act_sync"]
    (m_act, s_act), (m_sync, s_sync) = bc.mean_std(act), bc.mean_std(sync)
    diff = f"act_sync {bc.pct(m_sync)} +- {bc.pct(s_sync)} vs ACT {bc.pct(m_act)} +- {bc.pct(s_act)}"
    if min(sync) > max(act):
        return True, f"holds: every act_sync seed beats every ACT seed ({diff})"
    if min(act) > max(sync):
        return False, f"does not hold: every ACT seed beats every act_sync seed ({diff})"
    return False, f"does not hold: the seeds' ranges overlap ({diff})"


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    quick = args.quick
    out = args.out or Path("outputs/bench_seeds_quick" if quick else "outputs/bench_seeds")
    demos = args.demos or (2 if quick else 50)
    steps = args.steps or (2 if quick else None)
    episodes = args.eval_episodes or (2 if quick else 100)
    try:
        variants = bc.parse_variants(args.tasks)
        seeds = parse_seeds("1000,1001" if quick and args.seeds == "1000,1001,1002" else args.seeds)
        bc.check_positive(args, "demos", "steps", "eval_episodes", "threads")
        if args.sync_loss_weight < 0:
            raise bc.BenchError(f"--sync-loss-weight must be >= 0, got {args.sync_loss_weight}")
        for v in variants:
            if not bc.preset_path(v.task, "act").is_file():
                raise bc.BenchError(f"no ACT preset for {v.name} (configs/train/{v.task}_act.yaml)")
        if args.data_from is not None and not args.data_from.is_dir():
            raise bc.BenchError(f"--data-from {args.data_from} is not a directory")
    except bc.BenchError as exc:
        bc.fail(PROG, str(exc))
    threads = bc.thread_flags(args.threads)
    weight = args.sync_loss_weight
    # what a finished run's files depend on (tasks and seeds have directories of their own)
    want = {"demos": demos, "steps": steps, "eval_episodes": episodes, "sync_loss_weight": weight}
    want["quick"] = quick
    try:
        bc.check_run_sizes(out, want)
    except bc.BenchError as exc:
        bc.fail(PROG, str(exc))
    results: dict[str, dict[str, dict[int, dict[str, Any]]]] = {}
    eval_dirs: list[Path] = []
    try:
        for v in variants:
            vdir = out / v.name
            data_name = f"{v.task}_{demos}"
            data = (args.data_from or out) / v.name / "data" / data_name
            if args.data_from is not None and not (data / "meta" / "info.json").is_file():
                raise bc.BenchError(f"--data-from has no dataset {data}")
            print(f"{v.name}: demos {data}", flush=True)
            bc.record(v.task, v.flags(quick), demos, data, vdir / "record.log")
            preset = bc.preset_path(v.task, "act")
            results[v.name] = {}
            for policy in POLICIES:
                results[v.name][policy] = {}
                for seed in seeds:
                    name = f"{policy}_seed{seed}"
                    over = [f"--seed={seed}", *([f"--steps={steps}"] if steps else []), *threads]
                    if policy == "act_sync":
                        over += ["--policy.type=act_sync", f"--policy.sync_loss_weight={weight}"]
                    print(f"  {name}: train", flush=True)
                    run_dir, ev = vdir / f"train_{name}", vdir / f"eval_{name}"
                    meta = bc.train(preset, data, v.task, run_dir, vdir / f"train_{name}.log", over)
                    print(f"  {name}: eval ({meta['train_time_s'] / 60:.1f} min training)", flush=True)
                    log = vdir / f"eval_{name}.log"
                    info = bc.evaluate(run_dir, ev, log, episodes=episodes, extra=threads)
                    eval_dirs.append(ev)
                    results[v.name][policy][seed] = {
                        "overall": info["overall"],
                        "train_time_s": meta["train_time_s"],
                    }
        title = f"ACT vs act_sync over training seeds {', '.join(map(str, seeds))}"
        report_md = bc.report(eval_dirs, out / "report", title, out / "report.log")
    except bc.BenchError as exc:
        bc.fail(PROG, str(exc), code=1)
    text, verdicts = summarize(results, seeds, demos, steps, episodes)
    text += f"\nFull report: {report_md}\n"
    (out / "seeds.md").write_text(text)
    (out / "seeds.json").write_text(json.dumps({"results": results, "verdicts": verdicts}, indent=1))
    print(text)
    return 0


def summarize(
    results: dict[str, dict[str, dict[int, dict[str, Any]]]],
    seeds: list[int],
    demos: int,
    steps: int | None,
    episodes: int,
) -> tuple[str, dict[str, str]]:
    """The seeds table and the verdict lines as markdown; the verdict per task."""
    header = ["task", "policy", *[f"seed {s}" for s in seeds], "mean", "std", "train min (mean)"]
    rows, verdicts = [], {}
    for task, by_policy in results.items():
        rates: dict[str, list[float]] = {}
        for policy, by_seed in by_policy.items():
            rates[policy] = [by_seed[s]["overall"]["success_rate"] for s in seeds]
            m, sd = bc.mean_std(rates[policy])
            minutes = sum(by_seed[s]["train_time_s"] for s in seeds) / len(seeds) / 60
            cells = [bc.pct(r) for r in rates[policy]]
            rows.append([task, policy, *cells, bc.pct(m), bc.pct(sd), f"{minutes:.1f}"])
        _, verdicts[task] = verdict(rates)
    holds = [t for t, line in verdicts.items() if line.startswith("holds")]
    if len(holds) == len(verdicts):
        overall = "act_sync > ACT beyond the spread on every task: keep the claim"
    elif holds:
        overall = f"act_sync > ACT beyond the spread on {', '.join(holds)} only: claim it for those only"
    else:
        overall = "act_sync > ACT does not hold beyond the spread on any task: drop the claim"
    lines = [
        f"# ACT vs act_sync: {len(seeds)} training seeds, {demos} demos, "
        f"{steps or 'preset'} steps, {episodes} episodes per run",
        "",
        bc.markdown_table(header, rows),
        "",
        *[f"- {task}: {line}" for task, line in verdicts.items()],
        "",
        f"Verdict: {overall}.",
    ]
    return "\n".join(lines) + "\n", verdicts


if __name__ == "__main__":
    raise SystemExit(main())
