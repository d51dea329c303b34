"""Success against the number of demos (default 10, 25, 50, 100) for one task and one policy.

    MUJOCO_GL=egl .venv/bin/python scripts/bench_demos.py --out outputs/bench_demos     # cube_transfer ACT
    MUJOCO_GL=egl .venv/bin/python scripts/bench_demos.py --task pour --policy diffusion --steps 10000
    MUJOCO_GL=egl .venv/bin/python scripts/bench_demos.py --quick                         # smoke

Records the largest count once (seeds 0..) and trains on its first N episodes for each N
(``bimanual-train --dataset.episodes=[0,...,N-1]``, passed through to lerobot's dataset), so the sets
are nested: the 10-demo policy's demos are among the 25-demo policy's. Each N trains the task's preset
``configs/train/<task>_<policy>.yaml`` with the same training seed and is evaluated on the same
``--eval-episodes`` seeds from 1,000,000. Writes OUT/demos.md, OUT/demos.json and one bimanual-report.

Caveats: lerobot 0.6.1 keeps the whole recording's normalization statistics (meta/stats.json) for an
episode selection, so every N is normalized with the full recording's mean and spread (the training
frames are the selected ones only). bimanual-train records the dataset's episode count as ``demos`` in
bimanual_train.json; this script rewrites ``demos`` and ``frames`` there to the selection it trained on,
so the report's demos column is right.

Run time on the 2-core machine, idle (cube transfer ACT, preset 20k steps): recording 100 state-only
demos ~2 min, four trainings of ~20-25 min each (the step count, not the demo count, sets the time),
four evaluations of 100 episodes ~2 min each: about 1.5-2 hours; ``--quick`` took 2.9 min under load 7.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import bench_common as bc

PROG = "bench_demos.py"
POLICIES = ("act", "diffusion", "act_sync")
QUICK_HELP = "1 and 2 demos, 2 steps, 2 episodes of 40 steps"


def build_parser() -> argparse.ArgumentParser:
    p = bc.bench_parser(PROG, __doc__, "default outputs/bench_demos[_quick]")
    p.add_argument("--task", default="cube_transfer", help=f"one of {', '.join(bc.VARIANTS)}")
    p.add_argument("--policy", default="act", help=", ".join(POLICIES))
    p.add_argument("--demos", default=None, help="comma-separated demo counts (default 10,25,50,100)")
    bc.add_run_args(p, per="count", steps_default="the preset's", quick_help=QUICK_HELP)
    return p


def parse_counts(text: str) -> list[int]:
    counts = sorted(set(bc.parse_ints(text, "--demos")))
    if not counts or counts[0] < 1:
        raise bc.BenchError(f"--demos needs positive counts, got {text!r}")
    return counts


def episode_lengths(data: Path, task: str) -> list[int]:
    """Frames per episode of a recording, in episode order (lerobot's episode metadata)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    meta = LeRobotDatasetMetadata(f"bench/{task}", root=data)
    eps = meta.episodes
    order = sorted(range(len(eps)), key=lambda i: int(eps["episode_index"][i]))
    return [int(eps["length"][i]) for i in order]


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    quick = args.quick
    out = args.out or Path("outputs/bench_demos_quick" if quick else "outputs/bench_demos")
    steps = args.steps or (2 if quick else None)
    episodes = args.eval_episodes or (2 if quick else 100)
    try:
        variant = bc.parse_variants(args.task)
        if len(variant) != 1:
            raise bc.BenchError(f"--task names one task variant, got {args.task!r}")
        variant = variant[0]
        policy = bc.parse_list(args.policy, POLICIES, "policy")
        if len(policy) != 1:
            raise bc.BenchError(f"--policy names one policy, got {args.policy!r}")
        policy = policy[0]
        counts = parse_counts(args.demos or ("1,2" if quick else "10,25,50,100"))
        bc.check_positive(args, "steps", "eval_episodes", "threads")
        preset = bc.preset_path(variant.task, policy)
        if not preset.is_file():
            raise bc.BenchError(f"no preset configs/train/{preset.name}")
        # what finished runs depend on (each count has its own directory)
        want = {"task": variant.name, "policy": policy, "steps": steps, "eval_episodes": episodes}
        bc.check_run_sizes(out, {**want, "quick": quick})
    except bc.BenchError as exc:
        bc.fail(PROG, str(exc))
    threads = bc.thread_flags(args.threads)
    most = counts[-1]
    data = out / "data" / f"{variant.task}_{most}"
    rows = []
    try:
        print(f"recording {most} demos into {data}", flush=True)
        bc.record(variant.task, variant.flags(quick), most, data, out / "record.log")
        lengths = episode_lengths(data, variant.task)
        if len(lengths) < most:
            raise bc.BenchError(f"{data} holds {len(lengths)} episodes, fewer than {most}")
        eval_dirs = []
        for n in counts:
            name = f"{policy}_{n}demos"
            run_dir, ev = out / f"train_{name}", out / f"eval_{name}"
            over = [*([f"--steps={steps}"] if steps else []), *threads]
            if n < len(lengths):
                over.append("--dataset.episodes=[" + ",".join(map(str, range(n))) + "]")
            print(f"{name}: train", flush=True)
            meta = bc.train(preset, data, variant.task, run_dir, out / f"train_{name}.log", over)
            if meta.get("demos") != n:
                # bimanual-train counts the dataset's episodes, not the selection: say what it trained on
                meta.update(demos=n, frames=sum(lengths[:n]), dataset_episodes=f"0-{n - 1}")
                (run_dir / bc.TRAIN_META).write_text(json.dumps(meta, indent=1))
            print(f"{name}: eval ({meta['train_time_s'] / 60:.1f} min training)", flush=True)
            info = bc.evaluate(run_dir, ev, out / f"eval_{name}.log", episodes=episodes, extra=threads)
            eval_dirs.append(ev)
            rows.append((n, sum(lengths[:n]), info, meta["train_time_s"]))
        title = f"{variant.name} {policy}: success against demos ({', '.join(map(str, counts))})"
        report_md = bc.report(eval_dirs, out / "report", title, out / "report.log")
    except bc.BenchError as exc:
        bc.fail(PROG, str(exc), code=1)
    header = ["demos", "frames", "success (95% CI)", "train min"]
    table = [[str(n), str(frames), bc.success_cell(info), f"{t / 60:.1f}"] for n, frames, info, t in rows]
    text = "\n".join(
        [
            f"# {variant.name} {policy}: success against the number of demos "
            f"({steps or 'preset'} steps, {episodes} episodes each)",
            "",
            bc.markdown_table(header, table),
            "",
            f"Full report: {report_md}",
        ]
    )
    (out / "demos.md").write_text(text + "\n")
    summary = [{"demos": n, "frames": f, "overall": i["overall"], "train_time_s": t} for n, f, i, t in rows]
    (out / "demos.json").write_text(json.dumps(summary, indent=1))
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
