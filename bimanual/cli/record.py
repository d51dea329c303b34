"""bimanual-record: record scripted-expert demos of a task into a LeRobotDataset v3."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from bimanual.cli import _common as cli
from bimanual.constants import DEFAULT_DATASETS_DIR, VIDEO_BACKEND

PROG = "bimanual-record"


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Shows each flag's default, except where there is none to show (None, False, an empty list), and
    keeps the epilog's table as written."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.default is None or action.default is False or action.default == []:
            return action.help
        return super()._get_help_string(action)


def _tasks_epilog() -> str:
    """The registered tasks with the embodiments each supports (the first is the default)."""
    from sim_tasks import TASKS

    lines = []
    for name in TASKS.names():
        try:
            embodiments = ", ".join(TASKS.get(name).supported_embodiments)
        except Exception as exc:  # a broken third-party plugin: list it, say why
            embodiments = f"cannot load: {type(exc).__name__}"
        lines.append(f"  {name:<16} {embodiments}")
    return "tasks and their embodiments (--embodiment defaults to the first):\n" + "\n".join(lines)


def build_parser() -> cli.OneLineErrorParser:
    p = cli.command_parser(
        PROG,
        "Record scripted-expert demonstrations into a LeRobotDataset v3. Episodes are written by worker "
        "processes as finalized shards and merged as they finish, so a killed run keeps every finished "
        "episode; running again on the same root resumes and appends.",
        epilog=_tasks_epilog(),
        formatter_class=_HelpFormatter,
    )
    p.add_argument(
        "--config", type=Path, default=None, help="YAML preset (keys are flag names, e.g. image_size)"
    )
    p.add_argument("--task", default=None, help="task name, e.g. cube_transfer (required; listed below)")
    p.add_argument(
        "--embodiment", default=None, help="robot that performs the task (default: the task's first, below)"
    )
    p.add_argument("--episodes", type=int, default=None, help="number of episodes to keep (required)")
    p.add_argument("--repo-id", default=None, help="dataset id ORG/NAME (default: local/<task>)")
    p.add_argument(
        "--root",
        type=Path,
        default=None,
        help=f"dataset directory (default: {DEFAULT_DATASETS_DIR}/<repo-id>); same meaning as lerobot's root",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=min(2, os.cpu_count() or 1),
        help="parallel workers (local: processes, capped by the CPU cores and the available memory; "
        "ray: tasks at once, capped by the cluster's CPUs)",
    )
    cli.add_executor_args(p, local="local worker processes", shared="The root")
    p.add_argument(
        "--cameras",
        default="top,left_wrist,right_wrist",
        help="comma-separated cameras to record as video, or 'none' for state only (no rendering)",
    )
    p.add_argument("--image-size", default="240x320", help="camera resolution HxW")
    p.add_argument(
        "--seed",
        type=int,
        default=None,
        help="first episode seed (default: continue after the last one); seeds already in the dataset "
        "are passed over",
    )
    p.add_argument("--noise", type=float, default=0.0, help="std (m) of noise added to expert waypoints")
    p.add_argument(
        "--action-noise",
        type=float,
        default=0.0,
        metavar="SIGMA",
        help="DART: the env executes the expert's action plus N(0, SIGMA^2) per joint (rad; gripper "
        "commands 0..1 scaled by 0.3), drawn from the episode seed, while the dataset's action stays the "
        "expert's clean label",
    )
    p.add_argument("--keep-failed", action="store_true", help="also keep episodes the expert failed")
    p.add_argument("--vcodec", default="h264", choices=["h264", "libsvtav1"], help="video codec")
    p.add_argument(
        "--merge-every-s",
        type=float,
        default=30.0,
        help="merge finished episodes this often (s; 0 = after each one)",
    )
    p.add_argument("--push-to", type=Path, default=None, help="also publish to this local hub directory")
    p.add_argument(
        "--push-to-hub", action="store_true", help="also push to the Hugging Face Hub (needs a token)"
    )
    p.add_argument(
        "--task-option",
        action="append",
        default=[],
        metavar="KEY=JSON",
        help=(
            "override a task config field, e.g. cube_x_range_m=[0.05,0.15]; a field also works as its own "
            "flag: --fold-type triangle (towel_fold), --n-particles 100 (pour)"
        ),
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    # presets only: a mapping of task config overrides (`task_options: {fold_type: half}`)
    p.set_defaults(task_options=None)
    return p


def parse_task_flags(task: str, extra: list[str]) -> dict:
    """Task config fields given as flags (``--fold-type half`` or ``--fold_type=half``).

    ValueError for a flag that is neither a recorder flag nor a field of ``task``'s config.
    """
    from bimanual.artifacts import TaskSpec

    return TaskSpec.options_from_flags(task, extra, prog=PROG)


def parse_task_options(items: list[str]) -> dict:
    options = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--task-option must be KEY=JSON, got {item!r}")
        try:
            options[key] = json.loads(value)
        except json.JSONDecodeError:
            raise ValueError(f"--task-option {key}: value is not JSON: {value!r}") from None
    return options


def load_preset(parser: cli.OneLineErrorParser, path: Path) -> None:
    """Apply a YAML preset as parser defaults (so command-line flags still win)."""
    import yaml

    try:
        preset = yaml.safe_load(path.read_text()) or {}
    except (OSError, yaml.YAMLError) as exc:
        parser.error(f"cannot read --config {path}: {exc}")
    if not isinstance(preset, dict):
        parser.error(f"--config {path} must hold a mapping of flag names to values")
    known = {a.dest for a in parser._actions} | {"task_options"}
    unknown = sorted(set(preset) - known)
    if preset.get("task_options") is not None and not isinstance(preset["task_options"], dict):
        parser.error(f"task_options in {path} must be a mapping of task config fields to values")
    if unknown:
        parser.error(f"unknown key(s) in {path}: {', '.join(unknown)}")
    for key in ("root", "push_to"):
        if preset.get(key) is not None:
            preset[key] = Path(preset[key])
    parser.set_defaults(**preset)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    pre, _ = parser.parse_known_args(argv)
    if pre.config is not None:
        load_preset(parser, pre.config)
    args, extra = parser.parse_known_args(argv)
    if args.task is None or args.episodes is None:
        parser.error("--task and --episodes are required (on the command line or in --config)")
    cli.setup_runtime()
    # The recorder only reads and writes local files: never let lerobot ask the Hub about a root.
    # (--push-to-hub goes online on purpose, after the recording, and says so if offline is forced.)
    if not args.push_to_hub:
        os.environ["HF_HUB_OFFLINE"] = "1"
    from bimanual.hub import HubError, push_hub, push_local
    from bimanual.recorder import RecordConfig, RecordError, RecordInterrupted, record
    from sim_tasks.env import parse_cameras, parse_image_size

    try:
        cameras = parse_cameras(args.cameras)
        image_size = parse_image_size(args.image_size)
        options = {**(args.task_options or {}), **parse_task_options(args.task_option)}
        options.update(parse_task_flags(args.task, extra))
    except ValueError as exc:
        cli.fail(PROG, str(exc))
    except KeyError as exc:  # unknown task: the registry's message lists the known ones
        cli.fail(PROG, str(exc))
    repo_id = args.repo_id if args.repo_id is not None else f"local/{args.task}"
    cfg = cli.config_from_args(
        RecordConfig,
        args,
        repo_id=repo_id,
        cameras=cameras,
        image_size=image_size,
        noise_m=args.noise,
        task_options=options,
    )
    try:
        summary = record(cfg, progress=not args.quiet)
    except RecordError as exc:
        cli.fail(PROG, str(exc), code=exc.exit_code)
    except RecordInterrupted as exc:
        s = exc.summary
        cli.fail(
            PROG,
            f"{exc}; kept {s.kept} finished episode(s) of this run, the dataset at {s.root} has "
            f"{s.total_episodes}; run again to add more",
            code=128 + exc.signum,
        )
    except KeyboardInterrupt:
        cli.fail(PROG, f"interrupted; finished episodes were kept in {cfg.dataset_root}", code=130)
    print_summary(summary, cfg.episodes)
    try:
        if args.push_to is not None:
            print(f"published to local hub: {push_local(Path(summary.root), repo_id, args.push_to)}")
        if args.push_to_hub:
            print(f"pushed to {push_hub(Path(summary.root), repo_id)}")
    except HubError as exc:
        cli.fail(PROG, str(exc))
    return 0 if summary.kept >= cfg.episodes else 1


def _seed_list(seeds: list[int]) -> str:
    """``0, 1, 2, 5`` as ``0-2, 5``."""
    runs: list[list[int]] = []
    for s in sorted(seeds):
        if runs and s == runs[-1][1] + 1:
            runs[-1][1] = s
        else:
            runs.append([s, s])
    return ", ".join(str(a) if a == b else f"{a}-{b}" for a, b in runs)


def print_summary(summary, wanted: int) -> None:
    """What the run did, in a few lines, and how to load the dataset."""
    root = Path(summary.root)
    print(
        f"kept {summary.kept} of {summary.attempted} episodes ({summary.frames_recorded} frames) "
        f"in {summary.elapsed_s:.1f} s; dataset now has {summary.total_episodes} episodes at {root}"
    )
    if summary.kept < wanted:
        print(f"wanted {wanted}: the attempts ran out (the expert failed too often); run again to add more")
    if summary.dropped:
        reasons = "; ".join(f"{n} x {why}" for why, n in sorted(summary.dropped.items()))
        print(f"dropped {sum(summary.dropped.values())}: {reasons}")
    if summary.kept_seeds:
        print(f"seeds: {_seed_list(summary.kept_seeds)}")
    if summary.skipped_seeds:
        print(f"passed over seeds {_seed_list(summary.skipped_seeds)}: the dataset already holds them")
    if summary.worker_deaths:
        redone = f"; redone: seeds {_seed_list(summary.redone_seeds)}" if summary.redone_seeds else ""
        print(f"{summary.worker_deaths} worker(s) died and were replaced{redone}")
    from bimanual.executors import throughput_line

    for node in summary.nodes:
        print(throughput_line(node))
    print("load it with:")
    print("  from lerobot.datasets.lerobot_dataset import LeRobotDataset")
    print(f"  ds = LeRobotDataset({summary.repo_id!r}, root={str(root)!r}, video_backend={VIDEO_BACKEND!r})")


if __name__ == "__main__":
    raise SystemExit(main())
