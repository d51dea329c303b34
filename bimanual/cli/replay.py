"""bimanual-replay: watch a recorded demo (an mp4 or a contact sheet), or open it in lerobot's viewer."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from bimanual.cli import _common as cli

PROG = "bimanual-replay"


def build_parser() -> cli.OneLineErrorParser:
    p = cli.command_parser(
        PROG,
        "Replay one episode of a bimanual-record dataset (with or without videos) in its env:\n"
        "reset with the episode's seed, apply the recorded actions, check every frame's state\n"
        "against the recording, and render a camera to an mp4 and / or a PNG contact sheet.",
        wrap=False,
        epilog=(
            "example:\n  bimanual-replay --root datasets/local/cube_transfer_state --episode 0 "
            "--out demo.mp4 --sheet demo.png"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--root", type=Path, required=True, metavar="DATASET", help="dataset directory (as recorded)"
    )
    p.add_argument("--episode", type=int, default=0, metavar="N", help="episode index (default: 0)")
    p.add_argument("--out", type=Path, default=None, metavar="FILE.mp4", help="write an H.264 mp4 here")
    p.add_argument(
        "--sheet", type=Path, default=None, metavar="FILE.png", help="write a PNG contact sheet here"
    )
    p.add_argument("--frames", type=int, default=8, metavar="K", help="frames on the sheet (default: 8)")
    p.add_argument(
        "--camera", default=None, metavar="NAME", help="camera to render (default: top, the scene camera)"
    )
    p.add_argument(
        "--size",
        default=None,
        metavar="HxW",
        help="image size (default: the dataset's video size of that camera, else 240x320)",
    )
    p.add_argument(
        "--viewer",
        choices=["lerobot"],
        default=None,
        help="open the episode in lerobot's dataset viewer (needs: pip install rerun-sdk)",
    )
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.out is None and args.sheet is None and args.viewer is None:
        cli.fail(PROG, "nothing to do: give --out FILE.mp4, --sheet FILE.png and / or --viewer lerobot")
    size = None
    if args.size is not None:
        from sim_tasks.env import parse_image_size

        try:
            size = parse_image_size(args.size)
        except ValueError as exc:
            cli.fail(PROG, f"--size: {exc}")
    cli.setup_runtime()
    os.environ.setdefault("HF_HUB_OFFLINE", "1")  # a local dataset; never ask the Hub about it
    from bimanual.replay import load_episode, open_lerobot_viewer, render_episode

    with cli.stage_errors(PROG):
        ep = load_episode(args.root, args.episode)
        if args.out is not None or args.sheet is not None:
            res = render_episode(ep, args.out, args.sheet, args.camera, size, args.frames)
            st = res.stats
            print(
                f"replayed episode {ep.index} of {ep.root} ({ep.spec.name}, seed {ep.seed}): "
                f"{st.frames} frames from camera {res.camera} at {res.size[0]}x{res.size[1]}"
            )
            verdict = (
                f"drifts from frame {st.first_drift_frame}: the images show the replay, not the recording"
                if st.drifted
                else "matches the recording at every frame"
            )
            print(
                f"replayed vs recorded state: max deviation {st.max_state_dev:.3g} (observation.state), "
                f"{st.max_env_state_dev:.3g} (observation.environment_state); {verdict}"
            )
            if st.recorded_success is not None:
                print(
                    f"success: recorded {'yes' if st.recorded_success else 'no'}, "
                    f"replayed {'yes' if st.replayed_success else 'no'}"
                )
            for path in (res.video, res.sheet):
                if path is not None:
                    print(f"-> {path}")
            if st.drifted:
                print(f"{PROG}: warning: the replay drifted from the recording", file=sys.stderr)
        if args.viewer == "lerobot":
            open_lerobot_viewer(args.root, args.episode)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
