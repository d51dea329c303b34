#!/usr/bin/env python3
"""Run every command block of the README, top to bottom, in a fresh clone: does the front door work?

The README is the first thing a user runs, so it is checked the way a user reads it: each fenced
block marked ``bash`` or ``python`` is run in order, in one fresh clone of the repository, in a shell
without this checkout's ``PYTHONPATH`` or ``MUJOCO_GL`` (a new user has neither). Blocks without a
language (printed output, the layout) are text, not commands.

A block may carry one annotation, an HTML comment on the line right above its fence (invisible on the
rendered page; the README says in words what each cut does):

    <!-- walk: skip: needs a Ray cluster (HEAD_IP) -->
    <!-- walk: --steps=6000 => --steps=20 ; --episodes 50 => --episodes 4 -->

``skip: REASON`` leaves the block out (a cluster, several GPUs, a code outline that is not a program);
``OLD => NEW`` pairs are plain-text replacements applied before the block runs, for the long trainings,
recordings and benchmarks that a walk shortens. Every cut is printed with the block, and a replacement
that matches nothing is an error (the README changed under its annotation).

    python scripts/readme_walk.py --out /tmp/walk            # clone HEAD into /tmp/walk/repo, run all
    python scripts/readme_walk.py --list                     # the blocks and their cuts, nothing run
    python scripts/readme_walk.py --out /tmp/walk --skip 1 --bootstrap   # without block 1 (quickstart, tests)

Writes ``OUT/walk.json`` (one row per block: line, status, seconds, cuts) and ``OUT/block_<k>.log``;
exits 0 when every block that ran exited 0.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RUNNABLE = {"bash": "bash", "sh": "bash", "python": "python"}
ANNOTATION = re.compile(r"^<!--\s*walk:\s*(.*?)\s*-->\s*$")


@dataclass
class Block:
    """One fenced block of the README: where it starts, its language, its text and its walk annotation."""

    index: int
    line: int
    lang: str
    text: str
    skip: str | None = None
    cuts: list[tuple[str, str]] = field(default_factory=list)

    @property
    def runnable(self) -> bool:
        return self.lang in RUNNABLE

    def command(self) -> str:
        """The text to run, with the annotation's replacements applied (each must match)."""
        text = self.text
        for old, new in self.cuts:
            if old not in text:
                raise ValueError(f"block {self.index} (line {self.line}): cut {old!r} matches nothing")
            text = text.replace(old, new)
        return text


def parse_annotation(body: str) -> tuple[str | None, list[tuple[str, str]]]:
    """``skip: reason`` or ``OLD => NEW ; OLD2 => NEW2`` -> (skip reason, cuts)."""
    if body.startswith("skip:"):
        reason = body[len("skip:") :].strip()
        if not reason:
            raise ValueError("a walk skip needs a reason")
        return reason, []
    cuts = []
    for part in body.split(" ; "):
        if "=>" not in part:
            raise ValueError(f"walk annotation {part!r} is neither 'skip: REASON' nor 'OLD => NEW'")
        old, new = (s.strip() for s in part.split("=>", 1))
        if not old:
            raise ValueError(f"walk annotation {part!r} replaces nothing")
        cuts.append((old, new))
    return None, cuts


def parse_blocks(markdown: str) -> list[Block]:
    """Every fenced block in order; an unterminated fence is an error."""
    lines = markdown.splitlines()
    blocks: list[Block] = []
    i = 0
    while i < len(lines):
        line = lines[i]
        if line.startswith("```"):
            lang = line[3:].strip().lower()
            start = i
            i += 1
            body: list[str] = []
            while i < len(lines) and not lines[i].startswith("```"):
                body.append(lines[i])
                i += 1
            if i == len(lines):
                raise ValueError(f"the fence opened at line {start + 1} is never closed")
            skip, cuts = None, []
            if start > 0 and (m := ANNOTATION.match(lines[start - 1])):
                skip, cuts = parse_annotation(m.group(1))
            blocks.append(Block(len(blocks) + 1, start + 1, lang, "\n".join(body) + "\n", skip, cuts))
        elif ANNOTATION.match(line) and not (i + 1 < len(lines) and lines[i + 1].startswith("```")):
            raise ValueError(f"line {i + 1}: a walk annotation must stand right above a fence")
        i += 1
    return blocks


def user_env() -> dict[str, str]:
    """This process's environment as a new user's shell would have it: no project paths, no GL choice."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "MUJOCO_GL", "VIRTUAL_ENV")}
    env["PYTHONUNBUFFERED"] = "1"
    return env


def run_block(block: Block, repo: Path, log: Path, timeout_s: float) -> tuple[str, float]:
    """Run one block in ``repo``; returns (status, seconds). Output goes to ``log``."""
    cmd = block.command()
    if RUNNABLE[block.lang] == "bash":
        argv = ["bash", "-euo", "pipefail", "-c", cmd]
        stdin = None
    else:
        argv = [str(repo / ".venv" / "bin" / "python"), "-"]
        stdin = cmd
    t0 = time.monotonic()
    with log.open("w") as out:
        out.write(f"$ block {block.index} (README line {block.line}, {block.lang})\n{cmd}\n----\n")
        out.flush()
        try:
            proc = subprocess.run(
                argv, cwd=repo, env=user_env(), input=stdin, text=True, stdout=out, stderr=subprocess.STDOUT,
                timeout=timeout_s,
            )
            status = "ok" if proc.returncode == 0 else f"exit {proc.returncode}"
        except subprocess.TimeoutExpired:
            status = f"timeout after {timeout_s:.0f} s"
    return status, time.monotonic() - t0


def tail(path: Path, n: int = 15) -> str:
    return "\n".join(path.read_text(errors="replace").splitlines()[-n:])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, help="new directory: the clone (OUT/repo), logs and walk.json")
    p.add_argument("--source", type=Path, default=ROOT, help="repository to clone (its HEAD)")
    p.add_argument("--list", action="store_true", help="print the blocks and their cuts; run nothing")
    p.add_argument("--skip", default="", help="block numbers to leave out, e.g. 1,7")
    p.add_argument("--only", default="", help="run just these block numbers (the others count as skipped)")
    p.add_argument(
        "--again",
        action="store_true",
        help="walk again in an earlier walk's OUT: fast-forward its clone to the source's HEAD and keep its "
        "datasets and outputs (with --only: re-run the blocks that changed, on the state the walk left)",
    )
    p.add_argument("--bootstrap", action="store_true",
                   help="run scripts/bootstrap.sh first (the set-up block 1 does, for a walk that skips it)")
    p.add_argument("--timeout-s", type=float, default=7200.0, help="limit per block")
    args = p.parse_args(argv)

    try:
        blocks = parse_blocks((args.source / "README.md").read_text())
        for b in blocks:
            if b.runnable and b.skip is None:
                b.command()
        skipped_by_flag = {int(s) for s in args.skip.split(",") if s.strip()}
        only = {int(s) for s in args.only.split(",") if s.strip()}
    except (ValueError, OSError) as exc:
        print(f"readme_walk: {exc}", file=sys.stderr)
        return 2
    runnable = [b for b in blocks if b.runnable]
    if args.list:
        for b in runnable:
            cuts = "; ".join(f"{o} => {n}" for o, n in b.cuts) or "as written"
            what = f"skip ({b.skip})" if b.skip else cuts
            print(f"block {b.index:2d}  line {b.line:4d}  {b.lang:6s}  {what}")
        return 0
    if args.out is None:
        p.error("--out is required unless --list")
    repo = args.out / "repo"
    if args.again:
        if not (repo / ".git").is_dir():
            print(f"readme_walk: {args.out} holds no earlier walk (no {repo}/.git)", file=sys.stderr)
            return 2
        pull = ["git", "-C", str(repo), "pull", "-q", "--ff-only", str(args.source), "HEAD"]
        subprocess.run(pull, check=True)
    elif args.out.exists():
        print(f"readme_walk: {args.out} exists; give a new directory (or --again)", file=sys.stderr)
        return 2
    else:
        args.out.mkdir(parents=True)
        subprocess.run(["git", "clone", "-q", str(args.source), str(repo)], check=True)
    head = subprocess.run(["git", "-C", str(repo), "rev-parse", "--short", "HEAD"], capture_output=True,
                          text=True, check=True).stdout.strip()
    print(f"walking README.md of {args.source} at {head} in {repo}: {len(runnable)} command blocks")

    rows = []
    failed = 0
    if args.bootstrap:
        t0 = time.monotonic()
        with (args.out / "bootstrap.log").open("w") as out:
            rc = subprocess.run(["bash", "scripts/bootstrap.sh"], cwd=repo, env=user_env(), stdout=out,
                                stderr=subprocess.STDOUT).returncode
        print(f"[ 0] scripts/bootstrap.sh: exit {rc} in {time.monotonic() - t0:.0f} s", flush=True)
        if rc != 0:
            print(tail(args.out / "bootstrap.log"))
            return 1
    for b in runnable:
        row = {"block": b.index, "line": b.line, "lang": b.lang, "cuts": [f"{o} => {n}" for o, n in b.cuts]}
        if b.skip or b.index in skipped_by_flag or (only and b.index not in only):
            row.update(status="skipped", why=b.skip or ("--skip" if b.index in skipped_by_flag else "--only"))
            print(f"[{b.index:2d}] line {b.line:4d}: skipped ({row['why']})")
        else:
            log = args.out / f"block_{b.index:02d}.log"
            status, secs = run_block(b, repo, log, args.timeout_s)
            row.update(status=status, seconds=round(secs, 1), log=str(log))
            cut = f" [cut: {'; '.join(row['cuts'])}]" if b.cuts else ""
            print(f"[{b.index:2d}] line {b.line:4d}: {status} in {secs:.0f} s{cut}", flush=True)
            if status != "ok":
                failed += 1
                print(tail(log), flush=True)
        rows.append(row)
    summary = {"commit": head, "blocks": rows, "failed": failed, "load_avg": os.getloadavg()}
    name = "walk.json"
    k = 1
    while args.again and (args.out / name).exists():
        k += 1
        name = f"walk_{k}.json"
    (args.out / name).write_text(json.dumps(summary, indent=2) + "\n")
    ran = sum(r["status"] != "skipped" for r in rows)
    print(f"{ran - failed} of {ran} blocks exited 0; {len(rows) - ran} skipped -> {args.out / name}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
