"""bimanual-train: ACT, ACT+sync or Diffusion Policy through lerobot's trainer, from a preset + overrides."""

from __future__ import annotations

import sys
from pathlib import Path

from bimanual.cli import _common as cli

PROG = "bimanual-train"
SWITCHES = ("--resume", "--verbose")

USAGE = f"""\
usage: {PROG} --config=PRESET --dataset.repo_id=ORG/NAME --dataset.root=PATH --output_dir=DIR
                      [--KEY=VALUE ...]
       {PROG} --resume --output_dir=DIR [--steps=N] [--KEY=VALUE ...]"""


def _presets_dir() -> Path:
    return Path(__file__).resolve().parents[2] / "configs" / "train"


def help_text() -> str:
    """The --help page: usage, bimanual's own flags, the main lerobot flags with defaults, the presets."""
    from bimanual.runtime import default_threads
    from bimanual.train import DEFAULTS, OBS_MODES, POLICY_TYPES

    presets = sorted(_presets_dir().glob("*.yaml"))
    try:
        cwd_rel = [p.relative_to(Path.cwd()) for p in presets]
    except ValueError:
        cwd_rel = presets
    preset_lines = "\n".join(f"  {p}" for p in cwd_rel) or "  (none found next to this install)"
    return f"""{USAGE}

Train a policy with lerobot's own trainer (checkpoints DIR/checkpoints/<step>/pretrained_model, resume,
logs) from a preset plus lerobot-train overrides; writes DIR/bimanual_train.json (task, embodiment,
task options, observation mode, dataset) when training starts.

bimanual's own flags:
  --config=PRESET          YAML preset: lerobot-train keys plus task: and obs_mode: (list below)
  --task=NAME              task the dataset was recorded for (default: the preset's task:)
  --embodiment=NAME        robot; must be the dataset's (default: the dataset's, else the task's first)
  --obs_mode=MODE          {' | '.join(OBS_MODES)} (default: state; pixels feeds every camera, for GPUs)
  --threads=N              torch threads (default here: {default_threads()}; rule: physical cores - 1,
                           at least 1, at most 8; OMP_NUM_THREADS wins when set)
  --verbose                also print lerobot's full config dump
  --resume                 continue the run in --output_dir from its last checkpoint

lerobot-train flags (override the preset; --key value works as well as --key=value):
  --policy.type=TYPE       {' | '.join(POLICY_TYPES)} (act_sync: ACT plus a left/right arm-speed loss)
  --steps=N                total training steps (default {DEFAULTS['steps']}; on --resume: the new total)
  --batch_size=N           default {DEFAULTS['batch_size']}
  --save_freq=N            checkpoint every N steps (default {DEFAULTS['save_freq']})
  --log_freq=N             log and show the loss every N steps (default {DEFAULTS['log_freq']})
  --policy.KEY=VALUE       any policy setting, e.g. --policy.chunk_size=50 --policy.dim_model=256
  ...                      any other TrainPipelineConfig field (--env_eval_freq, --seed, --num_workers)

presets (configs/train/<task>_<policy>.yaml):
{preset_lines}"""


def _join_space_separated(argv: list[str]) -> list[str]:
    """Accept ``--key value`` as well as lerobot's ``--key=value``."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        arg = argv[i]
        takes_value = arg.startswith("--") and "=" not in arg and arg not in SWITCHES
        if takes_value and i + 1 < len(argv) and not argv[i + 1].startswith("--"):
            out.append(f"{arg}={argv[i + 1]}")
            i += 2
        else:
            out.append(arg)
            i += 1
    return out


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if any(a in ("-h", "--help") for a in argv):
        print(help_text())
        return 0
    if not argv:
        cli.fail(PROG, "nothing to train (see --help)")
    argv = _join_space_separated(argv)
    cli.setup_runtime()
    from bimanual.train import train

    resume = "interrupted; continue with --resume --output_dir=DIR from the last checkpoint"
    with cli.stage_errors(PROG, interrupted=resume):
        out = train(argv)
    print(f"checkpoint: {out}/checkpoints/last/pretrained_model")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
