"""Policy matrix: ACT and Diffusion (state mode, CPU) on every bimanual task, the scripted expert on the
same seeds as a row, one bimanual-report over all of it and a table against the product's figures.

    MUJOCO_GL=egl .venv/bin/python scripts/bench_matrix.py --out outputs/bench_matrix      # all 12 cells
    MUJOCO_GL=egl .venv/bin/python scripts/bench_matrix.py --tasks pour,screw_cap --policies diffusion
    MUJOCO_GL=egl .venv/bin/python scripts/bench_matrix.py --quick                          # smoke, minutes
    MUJOCO_GL=egl .venv/bin/python scripts/bench_matrix.py --out outputs/bench_matrix --report-only

Cells: tasks cube_transfer, towel_fold_half, towel_fold_triangle (``towel_fold`` names both), pour,
screw_cap, peg_in_hole; policies act, diffusion (act_sync where a task has a preset). Each cell is one
``scripts/bench_policies.py --task T [task options] --policies P`` run into ``OUT/<task>/``: record the
demos once per task (seeds 0..), train the preset ``configs/train/<task>_<policy>.yaml``, evaluate on
``--eval-episodes`` seeds from 1,000,000 (batch 10), time chunks at batch 1 on 3 more episodes; the
expert is evaluated on the same seeds. The run resumes: a cell whose eval_info.json (and latency
eval_info.json) exist is skipped, and a killed cell restarts where bench_policies left it. A cell
remembers the sizes (--demos, --steps, --eval-episodes) it was started with and refuses to resume with
others; cells of different sizes may share a directory (e.g. ``--tasks towel_fold --steps 8000``), and
the table shows each cell's demos / steps.

At the end: OUT/report/ (one bimanual-report over every cell: success, CIs, failures, task metrics such as
pour's accuracy / spill / drops, loss curves, videos) and OUT/matrix.md + matrix.json with the tables
printed here: success with its 95% Wilson interval next to the product's typical ACT / DP figures and
the bar (lower end of the interval >= the figure; peg-in-hole >= 68%), train minutes and the machine
load (1-minute load average at the start and end of each cell), chunk latency at batch 1 against ACT p50
<= 8 ms and Diffusion p95 <= 25 ms, the failure-mode shares (each failed episode counts once, split over
its tags) next to the product's typical shares, and each task's headline metrics.

Run time on the 2-core machine (state mode; training dominates, the presets' 20k-30k steps a cell):
cube transfer trained in 22-24 min a policy (README, 20k/25k steps), the towel's ACT 32 min for 8k steps
(so ~80 min at the preset's 20k: pass ``--steps`` to stay inside 45 min), plus 2-10 min to evaluate 100
episodes (towel and pour are the slow envs). All 12 cells: roughly 8-12 hours. ``--quick``: ~2 min a
cell (measured under load 4-7).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import bench_common as bc

PROG = "bench_matrix.py"
POLICIES = ("act", "diffusion", "act_sync")
DEFAULT_TASKS = ",".join(bc.VARIANTS)
#: --quick: a smoke run of the whole pipeline (episodes of 40 steps, failed demos kept)
QUICK = {"demos": 2, "steps": 2, "eval_episodes": 2}
OTHER_TAGS = "other"


@dataclass(frozen=True)
class Cell:
    """One task variant x policy of the matrix, in ``out/<variant>/`` (bench_policies' layout)."""

    variant: bc.Variant
    policy: str
    out: Path

    @property
    def dir(self) -> Path:
        return self.out / self.variant.name

    @property
    def runs(self) -> bc.PolicyRuns:
        return bc.PolicyRuns.under(self.dir, self.policy)

    @property
    def state_file(self) -> Path:
        return self.dir / f"cell_{self.policy}.json"

    def done(self) -> bool:
        return (self.runs.eval / bc.EVAL_INFO).is_file() and (self.runs.latency / bc.EVAL_INFO).is_file()

    def state(self) -> dict[str, Any]:
        return json.loads(self.state_file.read_text()) if self.state_file.is_file() else {}


def build_parser() -> argparse.ArgumentParser:
    p = bc.bench_parser(PROG, __doc__, "default outputs/bench_matrix[_quick]")
    p.add_argument("--tasks", default=DEFAULT_TASKS, help=f"comma-separated (default {DEFAULT_TASKS})")
    p.add_argument("--policies", default="act,diffusion", help="comma-separated: act, diffusion, act_sync")
    p.add_argument("--demos", type=int, default=None, help="demos recorded per task (default 50)")
    bc.add_run_args(
        p,
        per="cell",
        steps_default="each preset's",
        quick_help="2 demos, 2 steps, 2 episodes of 40 steps",
        threads_help="passed to bench_policies.py --threads",
    )
    p.add_argument("--dry-run", action="store_true", help="print the cells and their commands, run nothing")
    p.add_argument("--report-only", action="store_true", help="tables and report from the finished cells")
    return p


def sizes(args: argparse.Namespace) -> dict[str, Any]:
    """The run's sizes (stored with every cell so that a resumed run cannot mix them)."""
    q = QUICK if args.quick else {}
    out = {
        "demos": args.demos or q.get("demos", 50),
        "steps": args.steps or q.get("steps"),
        "eval_episodes": args.eval_episodes or q.get("eval_episodes", 100),
        "quick": bool(args.quick),
    }
    return out


def plan(args: argparse.Namespace, out: Path) -> list[Cell]:
    variants = bc.parse_variants(args.tasks)
    policies = bc.parse_list(args.policies, POLICIES, "policies")
    bc.check_positive(args, "demos", "steps", "eval_episodes", "threads")
    cells = [Cell(v, p, out) for v in variants for p in policies]
    missing = [c for c in cells if not bc.preset_path(c.variant.task, c.policy).is_file()]
    if missing:
        names = ", ".join(f"{c.variant.name}/{c.policy}" for c in missing)
        raise bc.BenchError(f"no training preset for {names} (configs/train/<task>_<policy>.yaml)")
    return cells


def every_cell(out: Path) -> list[Cell]:
    """Every task variant x policy the matrix knows, in table order."""
    return [Cell(v, p, out) for v in bc.VARIANTS.values() for p in POLICIES]


def check_sizes(cells: list[Cell], want: dict[str, Any]) -> None:
    """BenchError when a cell of this call was started with other sizes (its finished steps would be
    skipped, mixing two sizes in one cell). Other cells may differ: the table shows each cell's sizes."""
    for c in cells:
        have = c.state().get("sizes")
        if have is not None and have != want:
            raise bc.BenchError(
                f"{c.state_file} was run with {have}, not {want}; use another --out for other sizes"
            )


def cell_command(cell: Cell, want: dict[str, Any], threads: int | None) -> list[str]:
    cmd = [sys.executable, str(bc.ROOT / "scripts" / "bench_policies.py"), "--task", cell.variant.task]
    cmd += ["--policies", cell.policy, "--demos", str(want["demos"])]
    cmd += ["--eval-episodes", str(want["eval_episodes"]), "--out", str(cell.dir)]
    if want["steps"]:
        cmd += ["--steps", str(want["steps"])]
    if threads:
        cmd += ["--threads", str(threads)]
    # the rest goes to bimanual-record (task options travel with the dataset to training and evaluation)
    cmd += cell.variant.flags(want["quick"])
    return cmd


def run_cell(cell: Cell, want: dict[str, Any], threads: int | None) -> dict[str, Any]:
    """Run one cell through bench_policies.py; its state (sizes, load, wall time, status)."""
    cmd = cell_command(cell, want, threads)
    cell.dir.mkdir(parents=True, exist_ok=True)
    log = cell.dir / f"bench_{cell.policy}.log"
    state = {
        "variant": cell.variant.name,
        "policy": cell.policy,
        "sizes": want,
        "command": cmd,
        "started": time.strftime("%Y-%m-%d %H:%M:%S"),
        "load_start": bc.load_now(),
    }
    t = time.monotonic()
    with open(log, "w") as fh:
        res = subprocess.run(cmd, stdout=fh, stderr=subprocess.STDOUT)
    state.update(wall_s=time.monotonic() - t, load_end=bc.load_now())
    state["status"] = "done" if res.returncode == 0 and cell.done() else "failed"
    if state["status"] == "failed":
        tail = log.read_text().strip().splitlines()[-1:] or [""]
        state["error"] = f"exit {res.returncode}: {tail[0]} (log {log})"
    cell.state_file.write_text(json.dumps(state, indent=1))
    return state


# ----- tables -----


def variants_of(cells: list[Cell]) -> list[bc.Variant]:
    """The cells' variants in order, once each."""
    seen: dict[str, bc.Variant] = {}
    for c in cells:
        seen.setdefault(c.variant.name, c.variant)
    return list(seen.values())


def _info(path: Path) -> dict[str, Any] | None:
    f = path / bc.EVAL_INFO
    return json.loads(f.read_text()) if f.is_file() else None


def expert_dir(cells: list[Cell], variant: bc.Variant) -> Path:
    """The variant's scripted-expert evaluation (bench_policies writes it once per task directory)."""
    return cells[0].out / variant.name / bc.EXPERT_DIR


def evaluations(cells: list[Cell], variant: bc.Variant) -> list[tuple[str, Path]]:
    """(policy, eval dir) of a variant's rows: the expert first, then the cells' policies."""
    runs = [("expert", expert_dir(cells, variant))]
    return runs + [(c.policy, c.runs.eval) for c in cells if c.variant == variant]


def success_rows(cells: list[Cell]) -> list[list[str]]:
    """The headline table: per variant the expert row, then one row per policy."""
    rows = []
    for variant in variants_of(cells):
        expert = _info(expert_dir(cells, variant))
        if expert is not None:
            rows.append([variant.name, "expert", bc.success_cell(expert), *["-"] * 10])
        for c in (c for c in cells if c.variant == variant):
            info, lat = _info(c.runs.eval), _info(c.runs.latency)
            if info is None:
                status = c.state().get("status", "not run")
                rows.append([variant.name, c.policy, status, *["-"] * 10])
                continue
            typical = variant.typical.get(c.policy)
            bar = variant.bar.get(c.policy)
            lo = info["overall"]["success_ci95"][0]
            train = info.get("train") or {}
            minutes = train["train_time_s"] / 60 if "train_time_s" in train else None
            st = c.state()
            load = f"{st['load_start'][0]:.1f} / {st['load_end'][0]:.1f}" if "load_start" in st else "-"
            lat_text, p50, p95 = bc.latency_cell(lat)
            which, lat_bar = bc.LATENCY_BARS.get(c.policy, ("p50", None))
            lat_value = p50 if which == "p50" else p95
            rows.append(
                [
                    variant.name,
                    c.policy,
                    bc.success_cell(info),
                    bc.pct(typical, 0),
                    f">= {bc.pct(bar, 0)}" if bar is not None else "-",
                    bc.verdict(None if bar is None else lo >= bar - 1e-12),
                    f"{train.get('demos', '-')} / {train.get('steps', '-')}",
                    "-" if minutes is None else f"{minutes:.1f}",
                    bc.verdict(None if minutes is None else minutes <= bc.TRAIN_MINUTES_BAR),
                    load,
                    lat_text,
                    "-" if lat_bar is None else f"{which} <= {lat_bar:g}",
                    bc.verdict(None if lat_bar is None or lat_value is None else lat_value <= lat_bar),
                ]
            )
    return rows


SUCCESS_HEADER = [
    "task",
    "policy",
    "success (95% CI)",
    "typical",
    "bar (CI low)",
    "success bar",
    "demos / steps",
    "train min",
    f"<= {bc.TRAIN_MINUTES_BAR:g} min",
    "load start / end",
    "chunk ms p50 / p95 (batch 1)",
    "latency bar",
    "latency",
]


def failure_rows(cells: list[Cell]) -> tuple[list[str], list[list[str]]]:
    """Failure-mode shares per task and policy (over failed episodes), under the product's typical row."""
    tags = list(bc.TYPICAL_TAG_SHARES)
    header = ["task", "policy", "failed episodes", *tags, OTHER_TAGS]
    rows = [["product typical", "-", "-", *[bc.pct(bc.TYPICAL_TAG_SHARES[t], 0) for t in tags], "0%"]]
    for variant in variants_of(cells):
        for policy, path in evaluations(cells, variant):
            info = _info(path)
            if info is None:
                continue
            shares, failed = bc.failure_shares(info)
            if not failed:
                rows.append([variant.name, policy, "0", *["-"] * (len(tags) + 1)])
                continue
            other = sum(v for k, v in shares.items() if k not in tags)
            cols = [bc.pct(shares.get(t, 0.0), 0) for t in tags]
            rows.append([variant.name, policy, str(failed), *cols, bc.pct(other, 0)])
    return header, rows


def other_tags(cells: list[Cell]) -> dict[str, float]:
    """What the ``other`` column holds, over all cells (untagged, physics_unstable, tags off the list)."""
    total: dict[str, float] = {}
    for c in cells:
        info = _info(c.runs.eval)
        if info is None:
            continue
        shares, failed = bc.failure_shares(info)
        for tag, share in shares.items():
            if tag not in bc.TYPICAL_TAG_SHARES:
                total[tag] = total.get(tag, 0.0) + share * failed
    return total


def metric_rows(cells: list[Cell]) -> list[tuple[str, list[str], list[list[str]]]]:
    """Per variant with headline metrics: (variant, header, rows of episode means)."""
    out = []
    for variant in variants_of(cells):
        if not variant.metrics:
            continue
        rows = []
        for policy, path in evaluations(cells, variant):
            info = _info(path)
            if info is None:
                continue
            means = info["overall"].get("metrics", {})
            rows.append([policy, *[f"{means[m]:.3g}" if m in means else "-" for m in variant.metrics]])
        if rows:
            out.append((variant.name, ["policy", *variant.metrics], rows))
    return out


def summarize(cells: list[Cell], out: Path, want: dict[str, Any], report_md: Path | None) -> str:
    """The tables as markdown (printed and written to OUT/matrix.md)."""
    lines = [
        "# Policy matrix" + (" (--quick)" if want["quick"] else ""),
        "",
        "Success with its 95% Wilson interval (evaluation seeds from 1,000,000; the episodes are in the "
        "report); bar: the interval's lower end >= the figure. Load: 1-minute load average at the cell's "
        "start / end (2 cores).",
        "",
        bc.markdown_table(SUCCESS_HEADER, success_rows(cells)),
        "",
        "## Failure modes (share over failed episodes; an episode with several tags is split evenly)",
        "",
    ]
    header, rows = failure_rows(cells)
    lines.append(bc.markdown_table(header, rows))
    other = other_tags(cells)
    if other:
        held = ", ".join(f"{t} ({n:.1f} episodes)" for t, n in sorted(other.items()))
        lines += ["", f"`{OTHER_TAGS}` holds: {held}"]
    for name, m_header, m_rows in metric_rows(cells):
        lines += ["", f"## {name}: episode means", "", bc.markdown_table(m_header, m_rows)]
    if report_md is not None:
        lines += ["", f"Full report: {report_md}"]
    return "\n".join(lines) + "\n"


def matrix_json(cells: list[Cell]) -> list[dict[str, Any]]:
    rows = []
    for c in cells:
        info, lat = _info(c.runs.eval), _info(c.runs.latency)
        row: dict[str, Any] = {"task": c.variant.name, "policy": c.policy, **c.state()}
        if info is not None:
            shares, failed = bc.failure_shares(info)
            row.update(
                overall=info["overall"],
                train_time_s=(info.get("train") or {}).get("train_time_s"),
                failure_shares=shares,
                failed=failed,
                latency_batch1=(lat or {}).get("latency_ms", {}).get("per_chunk"),
            )
        rows.append(row)
    return rows


def finish(cells: list[Cell], out: Path, want: dict[str, Any]) -> Path | None:
    """One bimanual-report over every finished cell and the expert rows; matrix.md / matrix.json."""
    dirs: list[Path] = []
    for variant in variants_of(cells):
        dirs += [path for _, path in evaluations(cells, variant) if (path / bc.EVAL_INFO).is_file()]
    report_md = None
    if dirs:
        title = "Policy matrix, state mode" + (" (--quick)" if want["quick"] else "")
        report_md = bc.report(dirs, out / "report", title, out / "report.log")
    text = summarize(cells, out, want, report_md)
    (out / "matrix.md").write_text(text)
    (out / "matrix.json").write_text(json.dumps(matrix_json(cells), indent=1))
    print(text)
    return report_md


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    out = args.out or Path("outputs/bench_matrix_quick" if args.quick else "outputs/bench_matrix")
    want = sizes(args)
    try:
        cells = plan(args, out)
        check_sizes(cells, want)
    except bc.BenchError as exc:
        bc.fail(PROG, str(exc))
    if args.dry_run:
        for c in cells:
            state = "done, skipped" if c.done() else "to run"
            print(f"{c.variant.name} / {c.policy} ({state}): {' '.join(cell_command(c, want, args.threads))}")
        return 0
    out.mkdir(parents=True, exist_ok=True)
    failed = []
    if not args.report_only:
        todo = [c for c in cells if not c.done()]
        print(f"{len(cells)} cells, {len(cells) - len(todo)} done before; sizes {want}; output {out}")
        for i, c in enumerate(todo, 1):
            log = c.dir / f"bench_{c.policy}.log"
            print(f"[{i}/{len(todo)}] {c.variant.name} / {c.policy}: log {log}", flush=True)
            state = run_cell(c, want, args.threads)
            print(
                f"    {state['status']} in {state['wall_s'] / 60:.1f} min, load {state['load_start'][0]:.1f}"
                f" -> {state['load_end'][0]:.1f}" + (f": {state['error']}" if "error" in state else ""),
                flush=True,
            )
            if state["status"] != "done":
                failed.append(c)
    # the tables and the report cover every finished cell in the directory, not only this call's
    shown = [c for c in every_cell(out) if c in cells or c.done()]
    try:
        finish(shown, out, want)
    except bc.BenchError as exc:
        bc.fail(PROG, str(exc), code=1)
    if failed:
        names = ", ".join(f"{c.variant.name}/{c.policy}" for c in failed)
        print(f"{PROG}: {len(failed)} cell(s) failed: {names} (rerun to retry them)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
