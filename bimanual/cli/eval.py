"""bimanual-eval: success rate (95% Wilson interval), task metrics, failure tags, latency and videos."""

from __future__ import annotations

from pathlib import Path

from bimanual.cli import _common as cli
from bimanual.constants import EVAL_SEED_START

PROG = "bimanual-eval"


def _task_names() -> str:
    from sim_tasks import TASKS

    return ", ".join(TASKS.names())


def build_parser() -> cli.OneLineErrorParser:
    from bimanual.runtime import default_threads

    p = cli.command_parser(
        PROG,
        "Roll a lerobot checkpoint (or a task's scripted expert) out in its task's env and write "
        "OUTPUT_DIR/eval_info.json (and mp4 videos). Task, embodiment, task options and the observation "
        "setup come from the training run unless given.",
        wrap=False,
    )
    cli.add_policy_path(p, "a pretrained_model dir, a checkpoint dir or a bimanual-train output dir")
    p.add_argument(
        "--expert",
        action="store_true",
        help="evaluate the task's scripted expert instead of a policy (a report's baseline; needs --task)",
    )
    p.add_argument(
        "--task",
        default=None,
        help=f"task name (default: the one the policy was trained on); tasks: {_task_names()}",
    )
    p.add_argument(
        "--embodiment",
        default=None,
        help="robot (default: the one the policy was trained with, else the task's first supported one)",
    )
    p.add_argument("--n_episodes", type=int, default=50, help="episodes to roll out")
    p.add_argument(
        "--batch_size",
        type=int,
        default=10,
        help="envs run at once (--executor ray: episodes at once, one Ray task each, capped by the CPUs)",
    )
    p.add_argument("--output_dir", type=Path, required=True, help="where eval_info.json and videos/ go")
    p.add_argument("--seed_start", type=int, default=EVAL_SEED_START, help="seed of the first episode")
    p.add_argument("--videos", type=int, default=2, help="episodes to save as mp4")
    p.add_argument(
        "--temporal_ensemble_coeff", type=float, default=None, help="ACT temporal ensembling (e.g. 0.01)"
    )
    p.add_argument("--async_envs", action="store_true", help="run the envs in worker processes")
    p.add_argument(
        "--expert_actions",
        default=None,
        metavar="GROUP",
        help="the task's expert drives this action group of the robot (arms, legs), the policy the rest",
    )
    p.add_argument("--device", default=None, help="cpu, cuda, mps (default: best available)")
    p.add_argument(
        "--no_trace",
        dest="trace",
        action="store_false",
        help="run Diffusion Policy's UNet eagerly instead of as a TorchScript trace (same actions, slower)",
    )
    p.add_argument(
        "--episode_length", type=int, default=None, help="override the task's episode length (steps)"
    )
    p.add_argument(
        "--task_options",
        default=None,
        metavar="JSON",
        help="task config changes as a JSON object, applied to the options the training demos were recorded "
        "with (null: a field back to its default)",
    )
    cli.add_threads(p, help=f"torch threads (default: physical cores - 1, 1 to 8; here {default_threads()})")
    cli.add_executor_args(
        p,
        local="vector envs here (--executor ray: one task per episode, the same episodes as --batch_size 1)",
        shared="The output dir and the checkpoint",
    )
    return p


def main(argv: list[str] | None = None) -> int:
    p = build_parser()
    args = p.parse_args(argv)
    if args.expert == (args.policy_path is not None):
        p.error("give either --policy.path=DIR or --expert (with --task=NAME)")
    if args.expert and args.task is None:
        p.error("--expert needs --task=NAME")
    if args.expert and args.expert_actions is not None:
        p.error("--expert_actions mixes a policy with the expert: give --policy.path=DIR, not --expert")
    cli.setup_runtime()
    from bimanual.evaluate import EvalConfig, evaluate, evaluate_expert

    cfg = cli.config_from_args(EvalConfig, args)
    with cli.stage_errors(PROG):
        res = evaluate_expert(cfg) if args.expert else evaluate(cfg)
    o, lat = res["overall"], res["latency_ms"]
    lo, hi = o["success_ci95"]
    print(
        f"{res['task']} ({res['embodiment']}) {res['policy']['type']}: success {o['success_rate']:.1%} "
        f"(95% CI {lo:.1%}-{hi:.1%}, {o['n_success']}/{o['n_episodes']})"
    )
    step, chunk = lat["per_step"], lat.get("per_chunk")
    chunk_text = f", per chunk p50 {chunk['p50']:.2f} ms / p95 {chunk['p95']:.2f} ms" if chunk else ""
    print(
        f"latency: per step p50 {step['p50']:.2f} ms{chunk_text} (batch {lat['batch_size']}, {lat['device']})"
    )
    if o["failure_tags"]:
        print("failures: " + ", ".join(f"{t} {s:.1%}" for t, s in o["failure_tags"].items()))
    if "executor" in res:  # a Ray run: where the episodes ran
        from bimanual.executors import throughput_line

        for node in res["executor"]["nodes"]:
            print(throughput_line(node))
    print(f"wrote {Path(args.output_dir) / 'eval_info.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
