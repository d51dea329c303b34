"""Policy benchmark: record 50 cube-transfer demos, train ACT / Diffusion / ACT+sync with the presets,
evaluate each on 200 episodes, measure CPU inference latency at batch 1, and write a report.

    MUJOCO_GL=egl .venv/bin/python scripts/bench_policies.py --out outputs/bench_policies
    MUJOCO_GL=egl .venv/bin/python scripts/bench_policies.py --policies act,diffusion --eval-episodes 200

Bars (issue "ACT and Diffusion Policy through one config layer"): state mode, 50 demos, this CPU:
ACT >= 90% and Diffusion >= 80% success over 200 episodes, each trained in <= 45 min; ACT <= 10 ms and
Diffusion (10 DDIM steps) <= 25 ms per chunk. Prints measured numbers next to the bars.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
BARS = {"act": (0.90, 10.0), "diffusion": (0.80, 25.0), "act_sync": (None, None)}


def run(cmd: list[str], log: Path) -> float:
    t = time.monotonic()
    with open(log, "w") as fh:
        res = subprocess.run(cmd, stdout=fh, stderr=subprocess.STDOUT)
    if res.returncode != 0:
        sys.exit(f"failed ({res.returncode}): {' '.join(cmd)}; see {log}")
    return time.monotonic() - t


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=Path("outputs/bench_policies"))
    p.add_argument("--policies", default="act,diffusion,act_sync")
    p.add_argument("--demos", type=int, default=50)
    p.add_argument("--eval-episodes", type=int, default=200)
    p.add_argument("--dataset", type=Path, default=None, help="reuse a state-only cube_transfer dataset")
    args = p.parse_args()
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    data = args.dataset or out / "data" / "cube_transfer_50"
    if args.dataset is None and not (data / "meta" / "info.json").is_file():
        run(
            [
                str(BIN / "bimanual-record"),
                "--task",
                "cube_transfer",
                "--episodes",
                str(args.demos),
                "--workers",
                "2",
                "--cameras",
                "none",
                "--repo-id",
                "bench/cube_transfer",
                "--root",
                str(data),
                "--seed",
                "0",
                "--quiet",
            ],
            out / "record.log",
        )
    rows = []
    for policy in args.policies.split(","):
        run_dir = out / f"train_{policy}"
        if not (run_dir / "bimanual_train.json").is_file():
            run(
                [
                    str(BIN / "bimanual-train"),
                    f"--config={ROOT}/configs/train/cube_transfer_{policy}.yaml",
                    "--dataset.repo_id=bench/cube_transfer",
                    f"--dataset.root={data}",
                    f"--output_dir={run_dir}",
                ],
                out / f"train_{policy}.log",
            )
        meta = json.loads((run_dir / "bimanual_train.json").read_text())
        ev = out / f"eval_{policy}"
        if not (ev / "eval_info.json").is_file():
            run(
                [
                    str(BIN / "bimanual-eval"),
                    f"--policy.path={run_dir}",
                    "--n_episodes",
                    str(args.eval_episodes),
                    "--batch_size",
                    "10",
                    "--output_dir",
                    str(ev),
                    "--videos",
                    "2",
                ],
                out / f"eval_{policy}.log",
            )
        lat_dir = out / f"latency_{policy}"
        if not (lat_dir / "eval_info.json").is_file():
            run(
                [
                    str(BIN / "bimanual-eval"),
                    f"--policy.path={run_dir}",
                    "--n_episodes",
                    "3",
                    "--batch_size",
                    "1",
                    "--output_dir",
                    str(lat_dir),
                    "--videos",
                    "0",
                ],
                out / f"latency_{policy}.log",
            )
        info = json.loads((ev / "eval_info.json").read_text())
        lat = json.loads((lat_dir / "eval_info.json").read_text())["latency_ms"]["per_chunk"]
        rows.append((policy, info["overall"], meta["train_time_s"] / 60, lat))
    subprocess.run(
        [
            str(BIN / "bimanual-report"),
            *[str(out / f"eval_{p}") for p in args.policies.split(",")],
            "--output_dir",
            str(out / "report"),
            "--title",
            "cube transfer, state mode, 50 demos",
        ],
        check=True,
    )
    print(
        f"{'policy':<10} {'success (95% CI)':>24} {'bar':>6} {'train min':>10} {'bar':>6} "
        f"{'chunk ms p50/p95 (batch 1)':>28} {'bar':>6}"
    )
    for policy, o, minutes, lat in rows:
        sbar, lbar = BARS.get(policy, (None, None))
        lo, hi = o["success_ci95"]
        print(
            f"{policy:<10} {o['success_rate']:>7.1%} ({lo:.1%}-{hi:.1%}) {_bar(sbar, '%'):>6} "
            f"{minutes:>10.1f} {'45':>6} {lat['p50']:>14.1f} / {lat['p95']:<11.1f} {_bar(lbar, 'ms'):>6}"
        )
    print(f"report: {out / 'report' / 'report.md'}")


def _bar(value, unit: str) -> str:
    if value is None:
        return "-"
    return f">={value:.0%}" if unit == "%" else f"<={value:.0f}"


if __name__ == "__main__":
    main()
