"""Mixture of experts against an MLP of equal active parameters on parkour: success and gate use per terrain.

    MUJOCO_GL=egl .venv/bin/python scripts/bench_moe.py --out runs/moe            # the table
    MUJOCO_GL=egl .venv/bin/python scripts/bench_moe.py --out runs/moe --quick    # a short check (~3 min)

Steps (each skipped when its output is already under OUT, so a stopped run continues where it was; an
evaluation with another episode count is run again):

1. **record**: ``--episodes`` teacher demos per terrain type (``--terrains``, default flat, gaps, boxes,
   stairs) on the shortest courses the task's options give (one obstacle segment, 0.6 m start pad, 0.8 m end
   pad, 0.8-1.0 m run-up, 1 m of flat, 2 steps up and down around a 0.6 m landing) at ``--difficulty``
   (default 0), with DART action noise (``--action-noise``; the labels stay the teacher's), each type in
   ``OUT/data/<terrain>``; the recording speed is printed.
2. **merge** them into one dataset ``OUT/data/mixed`` whose record meta lists each episode's terrain
   (``episode_terrain``, read by ``bimanual.policies.moe.gate_use``).
3. **sizes**: the MoE's parameter counts (backbone, a head, the gate, all, active = backbone + gate + top-k
   heads) on the dataset's features and the width of the 3-layer ``closed_loop`` MLP with the closest count
   (``configs/train/parkour_mlp_equal.yaml`` holds it for parkour's features; another width is passed on).
4. **train** ``configs/train/parkour_moe.yaml`` and ``parkour_mlp_equal.yaml`` with ``bimanual-train`` on the
   merged dataset, the same ``--steps`` and batch, one torch thread, once per ``--train-seeds`` seed
   (``OUT/train/<moe|mlp>_s<seed>``).
5. **eval** every run with ``bimanual-eval`` on the same evaluation seeds per terrain type
   (``--eval-episodes``, ``--episode-length`` control steps at most),
   ``OUT/eval/<moe|mlp>_s<seed>/<terrain>/eval_info.json``, and the teacher (``--expert``) the same way
   (``OUT/eval/teacher/<terrain>``).
6. **gate use**: each MoE run's mean gate weight per expert on every frame of each terrain type's demos,
   and how many frames in a row the top-ranked expert stays the same (``OUT/gate_use_moe_s<seed>.json``).

The tables (success per terrain type for every run and per policy over its seeds, with the mean course
progress; the gate weights per terrain type; sizes and times) go to stdout and ``OUT/report.md``; the
figures to ``OUT/moe_bench.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

ROOT = Path(__file__).resolve().parents[1]
TERRAINS = ("flat", "gaps", "boxes", "stairs")
#: the shortest course the task's options give: one obstacle segment, short pads and run-up
COURSE = {
    "segments": 1,
    "start_pad_m": 0.6,
    "end_pad_m": 0.8,
    "platform_m": [0.8, 1.0],
    "flat_length_m": 1.0,
    "stairs_steps": 2,
    "stairs_landing_m": 0.6,
}
PRESETS = {
    "moe": ROOT / "configs" / "train" / "parkour_moe.yaml",
    "mlp": ROOT / "configs" / "train" / "parkour_mlp_equal.yaml",
}
MIXED = "mixed"
#: the teacher's row of the tables (bimanual-eval --expert on the same seeds and courses)
TEACHER = "teacher"


class BenchError(Exception):
    """A bad request or a failed step (one line, exit 2)."""


def load() -> str:
    one, five, _ = os.getloadavg()
    return f"load average {one:.1f} (1 min), {five:.1f} (5 min) on {os.cpu_count()} CPUs"


def task_options(terrain: str, difficulty: float) -> dict[str, Any]:
    return {"terrain": terrain, "difficulty": difficulty, **COURSE}


def run(cmd: list[str], log: Path) -> float:
    """Run a console-script module as a subprocess with its output in ``log``; its wall time (s)."""
    log.parent.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    t = time.perf_counter()
    with open(log, "w") as fh:
        res = subprocess.run([sys.executable, *cmd], stdout=fh, stderr=subprocess.STDOUT, env=env, cwd=ROOT)
    if res.returncode != 0:
        tail = log.read_text().strip().splitlines()[-1:] or ["(no output)"]
        raise BenchError(f"{' '.join(cmd[:3])} failed (exit {res.returncode}, log {log}): {tail[0]}")
    return time.perf_counter() - t


# ----- 1-2: data -----


def episodes_in(root: Path) -> int:
    from bimanual.artifacts import RecordMeta

    return len(RecordMeta.read(root).episode_seeds) if (root / "meta" / "info.json").is_file() else 0


def record_terrains(args, out: Path) -> dict[str, Any]:
    """One dataset of ``args.episodes`` teacher demos per terrain type; the recording speed."""
    from bimanual.recorder import RecordConfig, record

    stats: dict[str, Any] = {}
    for terrain in args.terrains:
        root = out / "data" / terrain
        have = episodes_in(root)
        if have >= args.episodes:
            print(f"record {terrain}: {have} episodes already in {root}", flush=True)
            continue
        cfg = RecordConfig(
            task="parkour",
            repo_id=f"local/moe_{terrain}",
            episodes=args.episodes - have,
            root=root,
            workers=args.workers,
            cameras=(),
            action_noise=args.action_noise,
            task_options=task_options(terrain, args.difficulty),
        )
        t = time.perf_counter()
        record(cfg, progress=False, log=lambda *_: None)
        wall = time.perf_counter() - t
        info = json.loads((root / "meta" / "info.json").read_text())
        n = args.episodes - have
        stats[terrain] = {"episodes": n, "wall_s": wall, "frames": info["total_frames"]}
        print(
            f"record {terrain}: {n} episodes in {wall:.0f} s ({60 * n / wall:.1f} per minute, "
            f"{info['total_frames']} frames in the dataset, {args.workers} workers; {load()})",
            flush=True,
        )
    return stats


def merge(args, out: Path) -> Path:
    """``OUT/data/mixed``: the terrain datasets in one, with each episode's terrain in its record meta."""
    from bimanual.dataset_store import merge_shards, read_record_meta, write_record_meta
    from bimanual.policies.moe.gate_use import EPISODE_TERRAIN_KEY

    root = out / "data" / MIXED
    if (root / "meta" / "info.json").is_file():
        return root
    sources = [out / "data" / t for t in args.terrains]
    wdir = out / "data" / f".{MIXED}.work"
    shutil.rmtree(wdir, ignore_errors=True)
    # the recorder's merge consumes its shards: it gets copies, the terrain datasets stay
    copies = [wdir / "src" / src.name for src in sources]
    for src, dst in zip(sources, copies, strict=True):
        shutil.copytree(src, dst)
    merge_shards(root, f"local/moe_{MIXED}", copies, wdir)
    shutil.rmtree(wdir, ignore_errors=True)
    meta = read_record_meta(root)
    meta[EPISODE_TERRAIN_KEY] = [t for t, src in zip(args.terrains, sources, strict=True)
                                 for _ in range(episodes_in(src))]
    # the courses' shared options; "mixed" stands for the several single-type courses it holds
    meta["task_options"] = task_options(MIXED, args.difficulty)
    write_record_meta(root, meta)
    return root


# ----- 3: sizes -----


def sizes(root: Path) -> dict[str, Any]:
    """The MoE preset's parameter counts on the dataset's features and the matched MLP width."""
    import yaml
    from lerobot.configs.types import FeatureType, PolicyFeature

    from bimanual.policies.moe.baseline import equal_active_mlp
    from bimanual.policies.moe.configuration_moe import MoEConfig

    info = json.loads((root / "meta" / "info.json").read_text())["features"]
    inputs = {
        "observation.state": PolicyFeature(FeatureType.STATE, tuple(info["observation.state"]["shape"])),
        "observation.environment_state": PolicyFeature(
            FeatureType.ENV, tuple(info["observation.environment_state"]["shape"])
        ),
    }
    outputs = {"action": PolicyFeature(FeatureType.ACTION, tuple(info["action"]["shape"]))}
    moe = dict(yaml.safe_load(PRESETS["moe"].read_text())["policy"])
    moe.pop("type")
    cfg = MoEConfig(device="cpu", input_features=inputs, output_features=outputs, **moe)
    mlp_preset = yaml.safe_load(PRESETS["mlp"].read_text())["policy"]
    match = equal_active_mlp(cfg, n_layers=int(mlp_preset["n_layers"]))
    match["preset_hidden_dim"] = int(mlp_preset["hidden_dim"])
    c = match["moe"]
    print(
        f"parameters: MoE {c['total']:,} in all, {c['active']:,} active per step (backbone {c['backbone']:,}"
        f" + gate {c['gate']:,} + {cfg.active_experts} of {cfg.n_experts} heads x {c['expert_head']:,}); "
        f"MLP {match['n_layers']} x {match['hidden_dim']}: {match['mlp_parameters']:,}",
        flush=True,
    )
    if match["hidden_dim"] != match["preset_hidden_dim"]:
        print(f"  (the MLP preset's width {match['preset_hidden_dim']} is not the match here: "
              f"training with --policy.hidden_dim={match['hidden_dim']})", flush=True)
    return match


# ----- 4-5: train and evaluate -----


def run_id(name: str, seed: int) -> str:
    """A training run's name: the policy and its training seed, e.g. ``moe_s1000``."""
    return f"{name}_s{seed}"


def train(args, out: Path, root: Path, name: str, seed: int, extra: list[str]) -> float | None:
    rid = run_id(name, seed)
    run_dir = out / "train" / rid
    if (run_dir / "checkpoints" / "last" / "pretrained_model").is_dir():
        print(f"train {rid}: already in {run_dir}", flush=True)
        return None
    cmd = [
        "-m", "bimanual.cli.train", f"--config={PRESETS[name]}", f"--dataset.repo_id=local/moe_{MIXED}",
        f"--dataset.root={root}", f"--output_dir={run_dir}", f"--steps={args.steps}",
        f"--batch_size={args.batch_size}", f"--save_freq={args.steps}", f"--log_freq={args.log_freq}",
        f"--seed={seed}", "--threads=1", *extra,
    ]
    wall = run(cmd, out / "logs" / f"train_{rid}.log")
    print(f"train {rid}: {args.steps} steps in {wall:.0f} s ({load()})", flush=True)
    return wall


def evaluate(args, out: Path, rid: str, terrain: str) -> dict[str, Any]:
    """``bimanual-eval`` of run ``rid`` (or of the teacher, ``rid="teacher"``) on one terrain type."""
    cell = out / "eval" / rid / terrain
    path = cell / "eval_info.json"
    options = task_options(terrain, args.difficulty)
    if path.is_file():
        have = json.loads(path.read_text())
        if have["overall"]["n_episodes"] != args.eval_episodes or have["task_options"] != options:
            shutil.rmtree(cell)  # another size of run: measured again
    if not path.is_file():
        actor = ["--expert", "--task=parkour"] if rid == TEACHER else [f"--policy.path={out / 'train' / rid}"]
        cmd = [
            "-m", "bimanual.cli.eval", *actor, f"--task_options={json.dumps(options)}",
            f"--n_episodes={args.eval_episodes}", f"--batch_size={min(args.eval_episodes, 10)}",
            f"--episode_length={args.episode_length}", "--videos=0", "--threads=1", f"--output_dir={cell}",
        ]
        wall = run(cmd, out / "logs" / f"eval_{rid}_{terrain}.log")
        print(f"eval {rid} on {terrain}: {wall:.0f} s", flush=True)
    return json.loads(path.read_text())


# ----- 6: gate use -----


def gate_use(out: Path, root: Path, rid: str) -> dict[str, Any]:
    path = out / f"gate_use_{rid}.json"
    if path.is_file():
        return json.loads(path.read_text())
    from bimanual.evaluate import load_policy
    from bimanual.policies.moe.gate_use import gate_use_by_terrain

    ckpt = out / "train" / rid / "checkpoints" / "last" / "pretrained_model"
    policy, pre, _, _ = load_policy(ckpt, "cpu", None)
    use = gate_use_by_terrain(policy, pre, root)
    path.write_text(json.dumps(use, indent=1))
    return use


# ----- report -----


def success_table(
    evals: dict[str, dict[str, dict[str, Any]]], terrains: list[str], seeds: list[int]
) -> str:
    """Markdown: per terrain type, each run's successes and mean progress, and each policy's over seeds."""
    cols = [(TEACHER, [TEACHER])] if TEACHER in evals else []
    cols += [(f"{name} s{seed}", [run_id(name, seed)]) for name in PRESETS for seed in seeds]
    if len(seeds) > 1:
        cols += [(f"{name} (all seeds)", [run_id(name, s) for s in seeds]) for name in PRESETS]
    lines = ["| terrain | " + " | ".join(c for c, _ in cols) + " |", "|---|" + "---|" * len(cols)]
    for terrain in [*terrains, "all"]:
        cells = []
        for _, rids in cols:
            which = terrains if terrain == "all" else [terrain]
            rows = [evals[r][t]["overall"] for r in rids for t in which]
            n_ok, n = sum(o["n_success"] for o in rows), sum(o["n_episodes"] for o in rows)
            progress = sum(o["metrics"].get("progress", 0.0) * o["n_episodes"] for o in rows) / n
            cells.append(f"{n_ok / n:.0%} ({n_ok}/{n}), {progress:.2f}")
        lines.append(f"| {terrain} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def report(args, out: Path, doc: dict[str, Any]) -> str:
    from bimanual.policies.moe.gate_use import gate_table

    c = doc["sizes"]["moe"]
    s = doc["sizes"]
    parts = [
        "# MoE against an MLP of equal active parameters (parkour)\n\n"
        f"Demos: {args.episodes} per terrain type ({', '.join(args.terrains)}), difficulty "
        f"{args.difficulty:g}, courses {json.dumps(COURSE)}, DART action noise {args.action_noise:g} rad. "
        f"Training: {args.steps} steps, batch {args.batch_size}, seeds {args.train_seeds}. Evaluation: "
        f"{args.eval_episodes} episodes per terrain type on the same seeds, at most {args.episode_length} "
        f"control steps. {load()} at the end.\n\n"
        f"Parameters: MoE {c['total']:,} ({c['active']:,} active: backbone {c['backbone']:,}, gate "
        f"{c['gate']:,}, heads {c['expert_head']:,} each); MLP {s['n_layers']} x {s['hidden_dim']}: "
        f"{s['mlp_parameters']:,}.\n\n",
        "## Success per terrain type: success (n/N), mean progress (share of the course reached)\n\n"
        f"{success_table(doc['eval'], args.terrains, args.train_seeds)}\n\n",
    ]
    for rid, use in doc["gate_use"].items():
        title = f"## Gate use of {rid} per terrain type (mean over the demos' frames)"
        parts.append(f"{title}\n\n{gate_table(use)}\n\n")
    parts.append(f"Times (s): {json.dumps(doc['times'])}\n")
    text = "".join(parts)
    (out / "report.md").write_text(text)
    return text


def parse(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", required=True, help="output folder (a stopped run continues there)")
    p.add_argument("--terrains", default=",".join(TERRAINS), help="comma-separated terrain types")
    p.add_argument("--difficulty", type=float, default=0.0)
    p.add_argument("--episodes", type=int, default=20, help="demos per terrain type")
    p.add_argument("--action-noise", type=float, default=0.03, help="DART sigma (rad) while recording")
    p.add_argument("--workers", type=int, default=2, help="recording processes")
    p.add_argument("--steps", type=int, default=3000, help="training steps (both policies)")
    p.add_argument("--train-seeds", default="1000", help="comma-separated training seeds (each policy)")
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--log-freq", type=int, default=100)
    p.add_argument("--eval-episodes", type=int, default=10, help="evaluation episodes per terrain type")
    p.add_argument("--episode-length", type=int, default=1000, help="evaluation control steps at most")
    p.add_argument("--quick", action="store_true", help="2 demos a type, 20 steps, 1 short eval episode")
    args = p.parse_args(argv)
    if args.quick:
        args.episodes, args.steps, args.eval_episodes, args.episode_length = 2, 20, 1, 100
        args.log_freq = 10
    from sim_tasks.terrain import TERRAIN_TYPES

    args.terrains = [t for t in args.terrains.split(",") if t]
    try:
        args.train_seeds = [int(s) for s in args.train_seeds.split(",") if s.strip()]
    except ValueError:
        raise BenchError(f"--train-seeds must be integers, got {args.train_seeds!r}") from None
    if not args.train_seeds or len(set(args.train_seeds)) != len(args.train_seeds):
        raise BenchError(f"--train-seeds must name distinct seeds, got {args.train_seeds}")
    unknown = [t for t in args.terrains if t not in TERRAIN_TYPES or t == MIXED]
    if unknown or not args.terrains:
        known = ", ".join(t for t in TERRAIN_TYPES if t != MIXED)
        raise BenchError(f"unknown terrain types {', '.join(unknown) or '(none)'} (known: {known})")
    if not 0 <= args.difficulty <= 1:
        raise BenchError(f"--difficulty must be in [0, 1], got {args.difficulty}")
    for name in ("episodes", "workers", "steps", "batch_size", "log_freq", "eval_episodes", "episode_length"):
        if getattr(args, name) < 1:
            raise BenchError(f"--{name.replace('_', '-')} must be at least 1, got {getattr(args, name)}")
    if args.action_noise < 0:
        raise BenchError(f"--action-noise must be >= 0, got {args.action_noise}")
    return args


def main(argv: list[str] | None = None) -> int:
    try:
        args = parse(argv)
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        times: dict[str, Any] = {}
        t = time.perf_counter()
        times["record"] = record_terrains(args, out)
        root = merge(args, out)
        match = sizes(root)
        extra = {"moe": [], "mlp": []}
        if match["hidden_dim"] != match["preset_hidden_dim"]:
            extra["mlp"] = [f"--policy.hidden_dim={match['hidden_dim']}"]
        rids = [(name, seed, run_id(name, seed)) for seed in args.train_seeds for name in PRESETS]
        times["train"] = {rid: train(args, out, root, name, seed, extra[name]) for name, seed, rid in rids}
        t_eval = time.perf_counter()
        evals = {rid: {terrain: evaluate(args, out, rid, terrain) for terrain in args.terrains}
                 for rid in [TEACHER, *(rid for _, _, rid in rids)]}
        times["eval"] = time.perf_counter() - t_eval
        use = {rid: gate_use(out, root, rid) for name, _, rid in rids if name == "moe"}
        times["total"] = time.perf_counter() - t
        doc = {"sizes": match, "eval": evals, "gate_use": use, "times": times}
        slim = {**doc, "eval": {n: {t: e["overall"] for t, e in per.items()} for n, per in evals.items()}}
        (out / "moe_bench.json").write_text(json.dumps(slim, indent=1))
        print("\n" + report(args, out, doc))
    except BenchError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
