"""What the policy benchmarks share (bench_matrix, bench_seeds, bench_demos, bench_pixels, bench_policies).

Each step of a benchmark runs one of the console scripts (``bimanual-record``, ``-train``, ``-eval``,
``-report``) as a subprocess with its output in a log file, so that a benchmark measures exactly what a
user runs and a crashed step leaves its log behind. Nothing here is imported by the ``bimanual`` package.

The figures a benchmark prints next to its measurements are kept here once: the product's "typical"
success and failure-mode shares, and the bars of the issue "The ACT-versus-Diffusion table on every
bimanual task".
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from bimanual.constants import EVAL_SEED_START  # noqa: E402, F401  (re-exported for the benchmarks)
from bimanual.evaluate import wilson_interval  # noqa: E402, F401  (re-exported)

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
EVAL_INFO = "eval_info.json"
TRAIN_META = "bimanual_train.json"
#: the scripted expert's evaluation beside the policies' (bench_policies.py writes it, bench_matrix reads it)
EXPERT_DIR = "eval_expert"

#: the product's typical share of each failure mode over all failures
TYPICAL_TAG_SHARES = {
    "temporal_desync": 0.30,
    "grasp_slip": 0.25,
    "contact_collision": 0.20,
    "wrong_sequence": 0.15,
    "overshoot": 0.10,
}
#: chunk-latency bars at batch 1 (percentile, ms); the issue names p95 for Diffusion and no percentile
#: for ACT, whose product figure ("8 ms") is a typical, i.e. median, time
LATENCY_BARS = {"act": ("p50", 8.0), "act_sync": ("p50", 8.0), "diffusion": ("p95", 25.0)}
#: most minutes a matrix cell may train on 2 CPU cores
TRAIN_MINUTES_BAR = 45.0
#: bimanual-record flags of the --quick smoke runs: episodes cut to 40 control steps, where the experts do
#: not finish, so failed demos are kept
QUICK_RECORD_FLAGS = ("--keep-failed", "--episode-steps", "40")


@dataclass(frozen=True)
class Variant:
    """One row group of the matrix: a task with its options and the figures it is compared with."""

    name: str
    task: str
    #: task options for bimanual-record (they travel with the dataset into training and evaluation)
    record_flags: tuple[str, ...] = ()
    #: the product's typical success per policy (None: no published figure)
    typical: dict[str, float | None] = field(default_factory=dict)
    #: the issue's bar on the lower end of the 95% interval per policy (None: measured, no bar)
    bar: dict[str, float | None] = field(default_factory=dict)
    #: episode metrics printed beside success (the full set is in bimanual-report's task-metrics tables)
    metrics: tuple[str, ...] = ()

    @classmethod
    def held_to_product(cls, name: str, task: str, act: float, diffusion: float, **fields: Any) -> Variant:
        """A variant whose bar is the product's typical ACT / Diffusion figure itself."""
        figures = {"act": act, "diffusion": diffusion}
        return cls(name, task, typical=figures, bar=dict(figures), **fields)

    def flags(self, quick: bool) -> list[str]:
        """bimanual-record flags: the task options, and those of the --quick smoke runs if asked."""
        return [*self.record_flags, *(QUICK_RECORD_FLAGS if quick else ())]


VARIANTS: dict[str, Variant] = {
    v.name: v
    for v in (
        Variant.held_to_product("cube_transfer", "cube_transfer", 0.85, 0.82, metrics=("max_stage",)),
        Variant.held_to_product(
            "towel_fold_half",
            "towel_fold",
            0.65,
            0.72,
            record_flags=("--fold-type", "half"),
            metrics=("fold_score",),
        ),
        # the product's towel figure is one number; the bar applies to the half fold, triangle is measured
        Variant(
            "towel_fold_triangle",
            "towel_fold",
            ("--fold-type", "triangle"),
            typical={"act": 0.65, "diffusion": 0.72},
            metrics=("fold_score",),
        ),
        Variant.held_to_product(
            "pour",
            "pour",
            0.78,
            0.75,
            metrics=("accuracy", "in_cup_ml", "spilled_ml", "spill_event", "cup_dropped", "pitcher_dropped"),
        ),
        Variant.held_to_product("screw_cap", "screw_cap", 0.55, 0.68, metrics=("stage",)),
        Variant("peg_in_hole", "peg_in_hole", bar={"act": 0.68, "diffusion": 0.68}, metrics=("stage",)),
    )
}
#: short names that stand for several variants on a command line
VARIANT_GROUPS = {"towel_fold": ("towel_fold_half", "towel_fold_triangle")}


class PolicyRuns(NamedTuple):
    """Where bench_policies.py keeps one policy's runs under its ``--out`` (and bench_matrix reads them)."""

    train: Path
    eval: Path
    latency: Path

    @classmethod
    def under(cls, out: Path, policy: str) -> PolicyRuns:
        """``out/train_<policy>``, ``out/eval_<policy>``, ``out/latency_<policy>``."""
        return cls(*(Path(out) / f"{kind}_{policy}" for kind in cls._fields))


class BenchError(Exception):
    """A bad benchmark request or a failed step (printed as one line)."""


def fail(prog: str, message: str, code: int = 2) -> None:
    """Print a one-line error and exit (2: bad input, as the console scripts do)."""
    print(f"{prog}: error: {message}", file=sys.stderr)
    raise SystemExit(code)


def parse_list(text: str, known: tuple[str, ...] | list[str], what: str) -> list[str]:
    """``"a,b"`` -> ``["a", "b"]``, each a known name (order kept, duplicates dropped)."""
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise BenchError(f"--{what} is empty")
    bad = [t for t in items if t not in known]
    if bad:
        raise BenchError(f"unknown {what} {', '.join(bad)} (known: {', '.join(known)})")
    return list(dict.fromkeys(items))


def parse_variants(text: str) -> list[Variant]:
    """Variant names (``towel_fold`` stands for both fold types) -> variants."""
    names: list[str] = []
    for name in parse_list(text, [*VARIANTS, *VARIANT_GROUPS], "tasks"):
        names += VARIANT_GROUPS.get(name, (name,))
    return [VARIANTS[n] for n in dict.fromkeys(names)]


def positive(value: int | None, flag: str) -> None:
    if value is not None and value < 1:
        raise BenchError(f"{flag} must be at least 1, got {value}")


def check_positive(args: argparse.Namespace, *names: str) -> None:
    """BenchError naming the first of the options ``names`` (``eval_episodes`` is ``--eval-episodes``)
    that was given below 1."""
    for name in names:
        positive(getattr(args, name), "--" + name.replace("_", "-"))


def parse_ints(text: str, flag: str) -> list[int]:
    """``"10,25"`` -> ``[10, 25]`` (empty items skipped); BenchError unless every item is an integer."""
    try:
        return [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise BenchError(f"{flag} must be comma-separated integers, got {text!r}") from None


def bench_parser(prog: str, doc: str, out_help: str) -> argparse.ArgumentParser:
    """A benchmark's command line: its module docstring as the description, and ``--out``."""
    fmt = argparse.RawDescriptionHelpFormatter
    p = argparse.ArgumentParser(prog=prog, description=doc, formatter_class=fmt)
    p.add_argument("--out", type=Path, default=None, help=out_help)
    return p


def add_run_args(
    p: argparse.ArgumentParser,
    *,
    per: str,
    steps_default: str,
    quick_help: str,
    threads_help: str = "bimanual-train/-eval --threads",
) -> None:
    """The sizes a training benchmark takes: ``--steps``, ``--eval-episodes`` (``per`` what), ``--threads``
    and ``--quick``."""
    p.add_argument("--steps", type=int, default=None, help=f"training steps (default: {steps_default})")
    p.add_argument("--eval-episodes", type=int, default=None, help=f"episodes per {per} (default 100)")
    p.add_argument("--threads", type=int, default=None, help=threads_help)
    p.add_argument("--quick", action="store_true", help=quick_help)


def thread_flags(threads: int | None) -> list[str]:
    """bimanual-train / bimanual-eval flags for ``--threads`` (none: their default)."""
    return [f"--threads={threads}"] if threads else []


def preset_path(task: str, policy: str, suffix: str = "") -> Path:
    """A training preset: ``configs/train/<task>_<policy><suffix>.yaml``."""
    return ROOT / "configs" / "train" / f"{task}_{policy}{suffix}.yaml"


def check_run_sizes(out: Path, want: dict[str, Any]) -> None:
    """Remember a run's sizes in ``out/bench_sizes.json``; BenchError when a resumed run asks for others
    (finished steps are skipped by their files, which would then mix two sizes in one table)."""
    path = Path(out) / "bench_sizes.json"
    want = json.loads(json.dumps(want))
    if path.is_file():
        have = json.loads(path.read_text())
        if have != want:
            raise BenchError(f"{out} was run with {have}, not {want}; use another --out for other sizes")
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(want, indent=1))


def run_logged(cmd: list[str], log: Path, env: dict[str, str] | None = None) -> float:
    """Run ``cmd`` with stdout and stderr in ``log``; seconds taken. BenchError when it fails."""
    log.parent.mkdir(parents=True, exist_ok=True)
    t = time.monotonic()
    with open(log, "w") as fh:
        fh.write("$ " + " ".join(cmd) + "\n")
        fh.flush()
        res = subprocess.run(cmd, stdout=fh, stderr=subprocess.STDOUT, env=env)
    if res.returncode != 0:
        raise BenchError(f"{Path(cmd[0]).name} failed (exit {res.returncode}); see {log}")
    return time.monotonic() - t


def record(
    task: str,
    flags: tuple[str, ...] | list[str],
    demos: int,
    root: Path,
    log: Path,
    *,
    cameras: str = "none",
    image_size: str | None = None,
    workers: int = 2,
    extra: tuple[str, ...] | list[str] = (),
) -> float:
    """Record ``demos`` expert episodes (seeds from 0) into ``root`` unless it already holds a dataset."""
    if (root / "meta" / "info.json").is_file():
        return 0.0
    cmd = [str(BIN / "bimanual-record"), "--task", task, *flags, "--episodes", str(demos)]
    cmd += ["--workers", str(workers), "--cameras", cameras, "--repo-id", f"bench/{task}"]
    cmd += ["--root", str(root), "--seed", "0", "--quiet", *extra]
    if image_size:
        cmd += ["--image-size", image_size]
    return run_logged(cmd, log)


def train_finished(out_dir: Path) -> bool:
    """True when the run in ``out_dir`` reached its last step (bimanual-train writes its metadata when
    training starts, so a run killed part way has the metadata and an earlier checkpoint, or none)."""
    meta = out_dir / TRAIN_META
    step = out_dir / "checkpoints" / "last" / "training_state" / "training_step.json"
    if not (meta.is_file() and step.is_file()):
        return False
    try:
        return int(json.loads(step.read_text())["step"]) >= int(json.loads(meta.read_text())["steps"])
    except (ValueError, KeyError, TypeError):
        return False


def train(preset: Path, data: Path, task: str, out_dir: Path, log: Path, overrides: list[str]) -> dict:
    """Train a preset on ``data`` into ``out_dir`` (skipped when the run finished before); its metadata."""
    if not train_finished(out_dir):
        if out_dir.exists() and any(out_dir.iterdir()):
            # a run killed part way: bimanual-train refuses a non-empty directory, start it afresh
            import shutil

            shutil.rmtree(out_dir)
        cmd = [str(BIN / "bimanual-train"), f"--config={preset}", f"--dataset.repo_id=bench/{task}"]
        cmd += [f"--dataset.root={data}", f"--output_dir={out_dir}", *overrides]
        run_logged(cmd, log)
    return json.loads((out_dir / TRAIN_META).read_text())


def evaluate(
    run_dir: Path, out_dir: Path, log: Path, *, episodes: int, batch: int = 10, videos: int = 0, extra=()
) -> dict:
    """bimanual-eval of a training run (skipped when ``out_dir`` holds a result); the eval_info."""
    if not (out_dir / EVAL_INFO).is_file():
        _clear_partial(out_dir)
        cmd = [str(BIN / "bimanual-eval"), f"--policy.path={run_dir}", "--n_episodes", str(episodes)]
        cmd += ["--batch_size", str(batch), "--output_dir", str(out_dir), "--videos", str(videos), *extra]
        run_logged(cmd, log)
    return load_info(out_dir)


def evaluate_expert(
    task: str, options: dict, out_dir: Path, log: Path, *, episodes: int, videos: int = 0
) -> dict:
    """The scripted expert on the evaluation seeds (the baseline row); the eval_info."""
    if not (out_dir / EVAL_INFO).is_file():
        _clear_partial(out_dir)
        cmd = [str(BIN / "bimanual-eval"), "--expert", f"--task={task}"]
        cmd += [f"--task_options={json.dumps(options)}", f"--n_episodes={episodes}"]
        cmd += [f"--output_dir={out_dir}", f"--videos={videos}"]
        run_logged(cmd, log)
    return load_info(out_dir)


def _clear_partial(out_dir: Path) -> None:
    """An eval directory without its eval_info.json is left from a killed run: videos only; drop it."""
    if out_dir.exists():
        import shutil

        shutil.rmtree(out_dir)


def report(dirs: list[Path], out_dir: Path, title: str, log: Path) -> Path:
    """One bimanual-report over the given eval directories; the report.md path."""
    cmd = [str(BIN / "bimanual-report"), *map(str, dirs), "--output_dir", str(out_dir), "--title", title]
    run_logged(cmd, log)
    return out_dir / "report.md"


def load_info(path: Path) -> dict[str, Any]:
    return json.loads((Path(path) / EVAL_INFO).read_text())


def pct(x: float | None, digits: int = 1) -> str:
    return "-" if x is None else f"{100 * x:.{digits}f}%"


def success_cell(info: dict[str, Any]) -> str:
    """``99.5% (97.2-99.9%)``: success with its 95% Wilson interval."""
    o = info["overall"]
    lo, hi = o["success_ci95"]
    return f"{pct(o['success_rate'])} ({100 * lo:.1f}-{100 * hi:.1f}%)"


def failure_shares(info: dict[str, Any]) -> tuple[dict[str, float], int]:
    """(share of each failure mode over all failed episodes, number of failed episodes).

    Each failed episode counts once: split evenly over its tags, or as ``untagged`` when it has none, so
    the shares add up to 1 like the product's typical shares. ``physics_unstable`` counts as a tag.
    """
    counts: Counter[str] = Counter()
    failed = 0
    for ep in info.get("episodes") or []:
        if ep.get("success"):
            continue
        failed += 1
        tags = sorted(set(ep.get("failure_tags") or [])) or ["untagged"]
        for tag in tags:
            counts[tag] += 1.0 / len(tags)
    return ({t: c / failed for t, c in counts.items()} if failed else {}), failed


def latency_cell(info: dict[str, Any] | None) -> tuple[str, float | None, float | None]:
    """(``p50 / p95`` text, p50, p95) of the per-chunk latency of an eval result."""
    if info is None:
        return "-", None, None
    chunk = info.get("latency_ms", {}).get("per_chunk") or {}
    p50, p95 = chunk.get("p50"), chunk.get("p95")
    if p50 is None or p50 != p50:
        return "-", None, None
    return f"{p50:.1f} / {p95:.1f}", p50, p95


def verdict(ok: bool | None) -> str:
    return "-" if ok is None else ("met" if ok else "NOT met")


def markdown_table(header: list[str], rows: list[list[str]]) -> str:
    """A pipe table, columns padded so that it also reads well in a terminal."""
    widths = [max(len(str(c)) for c in col) for col in zip(header, *rows, strict=True)]

    def line(cells: list[str]) -> str:
        return "| " + " | ".join(str(c).ljust(w) for c, w in zip(cells, widths, strict=True)) + " |"

    return "\n".join([line(header), "|" + "|".join("-" * (w + 2) for w in widths) + "|", *map(line, rows)])


def load_now() -> list[float]:
    """The machine's 1, 5 and 15 minute load averages (CPU contention makes training times incomparable)."""
    return [round(x, 2) for x in os.getloadavg()]


def mean_std(values: list[float]) -> tuple[float, float]:
    """Mean and sample standard deviation (0 for a single value)."""
    m = sum(values) / len(values)
    if len(values) < 2:
        return m, 0.0
    return m, math.sqrt(sum((v - m) ** 2 for v in values) / (len(values) - 1))
