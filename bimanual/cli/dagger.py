"""bimanual-dagger: DAgger rounds from a checkpoint and its dataset (see ``bimanual.dagger``)."""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import Any

from bimanual.cli import _common as cli

PROG = "bimanual-dagger"


def build_parser() -> cli.OneLineErrorParser:
    p = cli.command_parser(
        PROG,
        "DAgger: roll the policy out (mixed with the expert with probability beta, decaying per round), "
        "let the expert label every visited state, append the labelled episodes to the dataset "
        "(dagger_round = K), fine-tune, evaluate; one atomic round at a time in OUT/round_K (a rerun of "
        "the same command resumes after the last complete round). Writes OUT/dagger_rounds.json and "
        "OUT/dagger_rounds.md, and OUT/dagger_best.json (the round that evaluated best).",
    )
    cli.add_policy_path(p, "bimanual-train run (or checkpoint) to start from", required=True)
    p.add_argument("--dataset.repo_id", dest="repo_id", required=True, help="dataset id ORG/NAME")
    p.add_argument(
        "--dataset.root",
        dest="root",
        type=Path,
        required=True,
        help="the dataset the policy was trained on; the rounds append to it",
    )
    p.add_argument("--output_dir", type=Path, required=True, help="where the rounds go (OUT/round_K)")
    p.add_argument("--rounds", type=int, default=3, help="DAgger rounds")
    p.add_argument("--episodes", type=int, default=10, help="rollouts labelled per round")
    p.add_argument("--steps", type=int, default=1000, help="fine-tuning steps per round")
    p.add_argument(
        "--beta",
        type=float,
        default=0.5,
        help="probability that a step executes the expert's action in round 1",
    )
    p.add_argument("--beta_decay", type=float, default=0.5, help="beta of round K: beta * beta_decay^(K-1)")
    p.add_argument(
        "--target_success",
        type=float,
        default=None,
        help="stop once a round's evaluation success rate reaches this (0..1)",
    )
    p.add_argument(
        "--eval_seeds",
        choices=("evaluation", "validation"),
        default="evaluation",
        help="seeds of the per-round evaluations: the evaluation seeds (from 1,000,000), or the validation "
        "seeds (from 5,000,000) when a round is chosen by them (--target_success, dagger_best.json)",
    )
    p.add_argument("--eval_episodes", type=int, default=20, help="evaluation episodes per round")
    p.add_argument("--device", default=None, help="torch device for training and evaluation (default: best)")
    cli.add_threads(p)
    p.add_argument(
        "--workers",
        type=int,
        default=min(2, os.cpu_count() or 1),
        help="rollout workers (local processes or Ray tasks at once)",
    )
    cli.add_executor_args(
        p, local="local worker processes", shared="The dataset root, the output dir and the checkpoint"
    )
    p.add_argument(
        "--expert_actions",
        default=None,
        metavar="GROUP",
        help="the expert always drives this action group (arms, legs) in the rollouts and evaluations",
    )
    p.add_argument(
        "--round_offset",
        type=int,
        default=0,
        help="round K is dagger_round OFFSET+K in the dataset (a second DAgger run on a grown dataset)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    return p


def policy_overrides(parser: cli.OneLineErrorParser, rest: list[str]) -> dict[str, Any]:
    """``--policy.KEY=VALUE`` flags (YAML-typed values) for the fine-tuning; anything else is an error."""
    import yaml

    out: dict[str, Any] = {}
    for arg in rest:
        key, sep, raw = arg.partition("=")
        if not key.startswith("--policy.") or not sep or key == "--policy.path" or "." in key[9:]:
            parser.error(f"unrecognized argument: {arg} (fine-tuning settings are --policy.KEY=VALUE)")
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError:
            value = raw
        if isinstance(value, str):
            # YAML 1.1 reads 1e-4 (no dot) as a string: a number, so that --policy.optimizer_lr=1e-4 and
            # =0.0001 are the same setting (a resumed run compares them)
            with contextlib.suppress(ValueError):
                value = float(value)
        out[key[9:]] = value
    return out


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args, rest = parser.parse_known_args(argv)
    overrides = policy_overrides(parser, rest)
    cli.setup_runtime()
    os.environ["HF_HUB_OFFLINE"] = "1"  # local checkpoint, local dataset
    from bimanual.dagger import DaggerConfig, run_dagger

    cfg = cli.config_from_args(DaggerConfig, args, policy_overrides=overrides)
    with cli.stage_errors(
        PROG, interrupted=f"interrupted; complete rounds are kept in {cfg.output_dir}, rerun to resume"
    ):
        rows = run_dagger(cfg, progress=not args.quiet)
    print((Path(cfg.output_dir) / "dagger_rounds.md").read_text(), end="")
    print(f"rows: {Path(cfg.output_dir) / 'dagger_rounds.json'} ({len(rows)} rounds incl. round 0)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
