"""bimanual-report: tables and plots comparing eval results (report.md, report.html, PNGs)."""

from __future__ import annotations

import sys
from pathlib import Path

from bimanual.cli import _common as cli

PROG = "bimanual-report"


def main(argv: list[str] | None = None) -> int:
    p = cli.command_parser(
        PROG,
        "Read eval_info.json files (given, or found under the given directories) and write "
        "OUTPUT_DIR/report.md, report.html, success.png and latency.png.",
        wrap=False,
    )
    p.add_argument(
        "runs", nargs="+", type=Path, help="eval output dirs, parents of them, or eval_info.json files"
    )
    p.add_argument("--output_dir", type=Path, required=True)
    p.add_argument("--title", default="bimanual policy report")
    args = p.parse_args(argv)
    cli.setup_runtime()
    from bimanual.report import find_runs, write_report

    notes: list[str] = []
    with cli.stage_errors(PROG):
        runs = find_runs(args.runs, notes=notes)
        files = write_report(runs, args.output_dir, title=args.title)
    for note in notes:
        print(f"{PROG}: note: {note}", file=sys.stderr)
    print(f"{len(runs)} run(s) -> {files['md']} and {files['html']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
