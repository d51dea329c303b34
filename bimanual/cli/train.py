"""bimanual-train: train ACT or Diffusion Policy with lerobot's trainer from a preset plus overrides.

    bimanual-train --config=configs/train/cube_transfer_act.yaml \
        --dataset.repo_id=local/cube_transfer --dataset.root=datasets/local/cube_transfer \
        --output_dir=outputs/train/cube_transfer_act [--policy.chunk_size=20 --steps=2000 ...]
    bimanual-train --resume --output_dir=outputs/train/cube_transfer_act [--steps=8000]
"""

from __future__ import annotations

import sys

from bimanual.cli._common import fail, setup_runtime

PROG = "bimanual-train"


def _join_space_separated(argv: list[str]) -> list[str]:
    """Accept ``--key value`` as well as lerobot's ``--key=value``."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        arg = argv[i]
        takes_value = arg.startswith("--") and "=" not in arg and arg != "--resume"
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
        print(__doc__.strip().replace("bimanual-train:", "usage: bimanual-train -", 1))
        print("\nAny lerobot-train flag (--policy.*, --steps, --batch_size, ...) overrides the preset;")
        print("--config=PRESET, --task=NAME and --obs_mode=state|pixels are bimanual's own.")
        return 0
    argv = _join_space_separated(argv)
    setup_runtime()
    from bimanual.train import TrainError, train

    try:
        out = train(argv)
    except TrainError as exc:
        fail(PROG, str(exc))
    print(f"checkpoint: {out}/checkpoints/last/pretrained_model")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
