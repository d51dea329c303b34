"""bimanual-push: publish a finalized dataset to a local hub directory or to the Hugging Face Hub."""

from __future__ import annotations

from pathlib import Path

from bimanual.cli import _common as cli

PROG = "bimanual-push"


def main(argv: list[str] | None = None) -> int:
    p = cli.command_parser(
        PROG,
        "Publish a dataset: --to HUB_DIR copies it to HUB_DIR/ORG/NAME with a dataset card; "
        "--hub uploads it to the Hugging Face Hub (needs a token).",
        wrap=False,
    )
    p.add_argument("--root", type=Path, required=True, help="the dataset directory")
    p.add_argument("--repo-id", required=True, help="ORG/NAME")
    p.add_argument("--to", type=Path, default=None, help="local hub directory")
    p.add_argument("--hub", action="store_true", help="push to the Hugging Face Hub")
    p.add_argument("--private", action="store_true", help="create a private Hub repo")
    args = p.parse_args(argv)
    if args.to is None and not args.hub:
        p.error("give --to HUB_DIR and/or --hub")
    cli.setup_runtime()
    from bimanual.hub import push_hub, push_local

    with cli.stage_errors(PROG):
        if args.to is not None:
            print(push_local(args.root, args.repo_id, args.to))
        if args.hub:
            print(push_hub(args.root, args.repo_id, private=args.private))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
