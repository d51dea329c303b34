"""bimanual-ppo: PPO fine-tuning of a closed_loop checkpoint (or PPO from scratch) through rsl-rl-lib (see
``bimanual.rl``)."""

from __future__ import annotations

import os
from pathlib import Path

from bimanual.cli import _common as cli

PROG = "bimanual-ppo"


def build_parser() -> cli.OneLineErrorParser:
    p = cli.command_parser(
        PROG,
        "PPO (rsl-rl-lib) on a task's reward terms over N vectorised envs. From --policy.path (a "
        "closed_loop run, e.g. a bimanual-dagger round) the actor starts as that policy, with a "
        "behaviour-cloning anchor to it; a preset with actor.type mlp|rnn trains from scratch. Writes "
        "OUT/ppo_log.jsonl (one row per iteration), OUT/ppo.json and OUT/checkpoints/NNNNNN (rsl-rl "
        "state and, from a closed_loop start, a lerobot checkpoint: bimanual-eval --policy.path=OUT "
        "evaluates it). Built in OUT.tmp and renamed when done; rerunning an interrupted command "
        "resumes it.",
    )
    cli.add_policy_path(p, "closed_loop run (or checkpoint) to start from")
    p.add_argument("--task", default=None, help="task (default: the checkpoint's, else the preset's)")
    p.add_argument("--config", type=Path, default=None, help="preset YAML (configs/rl/*.yaml)")
    p.add_argument("--output_dir", type=Path, required=True, help="run directory (must not exist)")
    p.add_argument("--iterations", type=int, required=True, help="PPO iterations (rollout + update each)")
    p.add_argument("--num_envs", type=int, default=4, help="envs stepped together")
    p.add_argument("--device", default="cpu", help="torch device of the actor-critic: cpu, cuda, cuda:N")
    p.add_argument(
        "--async_envs",
        action="store_true",
        help="step the envs in worker processes (for machines with more cores)",
    )
    p.add_argument("--seed", type=int, default=0, help="torch seed; env seeds follow from it")
    p.add_argument("--save_interval", type=int, default=None, help="checkpoint every K iterations (preset's)")
    p.add_argument(
        "--max_minutes",
        type=float,
        default=None,
        help="stop (complete, checkpointed) after the iteration that passes this wall time",
    )
    cli.add_threads(p)
    p.add_argument("--quiet", action="store_true", help="no per-iteration lines")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    cli.setup_runtime()
    os.environ["HF_HUB_OFFLINE"] = "1"  # local checkpoints only
    from bimanual.rl.run import LOG_FILE, PPORunConfig, run_ppo

    cfg = cli.config_from_args(PPORunConfig, args)
    with cli.stage_errors(
        PROG, interrupted=f"interrupted; rerun the same command to resume from {cfg.output_dir}.tmp"
    ):
        result = run_ppo(cfg, log=(lambda *_: None) if args.quiet else print)
    s = result["summary"]
    print(
        f"{s['iterations']} iterations, {s['env_steps']} env steps, {s['episodes']} episodes "
        f"({s['falls']} falls), {s['steps_per_s']:.0f} steps/s; log: {Path(cfg.output_dir) / LOG_FILE}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
