"""Where a cloned walking policy's first deviations come from: roll a checkpoint out with the task's expert
in shadow (it labels every state the policy reaches, as in DAgger, but never acts) and report, per joint
group, how far the policy's action is from the expert's label early in the episode and in the two seconds
before the fall, and which group leaves its early range first.

    MUJOCO_GL=egl .venv/bin/python scripts/why_bc_falls.py --policy.path RUN --episodes 10 --out DIR

Writes DIR/why_bc_falls.json and .md. Seeds 3,000,000 + i (neither recording, evaluation nor DAgger seeds).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import bench_common as bc
import numpy as np

from bimanual.artifacts import Checkpoint

PROG = "why_bc_falls.py"
SEED_START = 3_000_000
#: joint groups by name fragment (first match wins), in the table's order
GROUPS = (("hip", "hip"), ("knee", "knee"), ("ankle", "ankle"), ("torso", "torso"), ("arm", ""))
#: a group "leaves its early range" when its error exceeds this multiple of its first-second median
LEAVE_FACTOR = 3.0


def group_of(name: str) -> str:
    return next(g for g, frag in GROUPS if frag in name)


def analyse(policy_path: Path, episodes: int) -> dict:
    from bimanual.dagger import _build_worker, dagger_rollout

    ckpt = Checkpoint.locate(policy_path)
    meta = ckpt.train_meta()
    if meta is None:
        raise bc.BenchError(f"{policy_path} has no bimanual_train.json")
    spec = meta.task
    payload = {
        "task": spec.name,
        "embodiment": spec.embodiment,
        "task_options": dict(spec.options),
        "model_dir": str(ckpt.model_dir),
        "device": "cpu",
        "cameras": [],
        "image_size": [],
    }
    state = _build_worker(payload)
    env = state.env.unwrapped if hasattr(state.env, "unwrapped") else state.env
    names = list(env.embodiment.action_names)
    groups = [group_of(n) for n in names]
    dt = float(env.control_dt)
    rows = []
    for i in range(episodes):
        seed = SEED_START + i
        rollout, _ = dagger_rollout(state, seed, 0.0, 0)
        err = np.abs(np.stack(rollout.actions) - np.stack(rollout.labels))  # (T, A) rad
        steps = err.shape[0]
        fell = bool(rollout.info.get("fallen"))
        per_group = {g: err[:, [j for j, gg in enumerate(groups) if gg == g]].mean(axis=1) for g, _ in GROUPS}
        early = max(1, int(round(1.0 / dt)))
        first_leave = {}
        for g, series in per_group.items():
            ref = float(np.median(series[:early]))
            over = np.nonzero(series[early:] > LEAVE_FACTOR * max(ref, 1e-4))[0]
            first_leave[g] = None if over.size == 0 else float((over[0] + early) * dt)
        leaving = {g: t for g, t in first_leave.items() if t is not None}
        first = min(leaving, key=leaving.get) if leaving else None

        def window(a: float, b: float, steps=steps, per_group=per_group) -> dict[str, float]:
            lo, hi = max(0, int(a / dt)), max(1, min(steps, int(b / dt)))
            return {g: float(s[lo:hi].mean()) for g, s in per_group.items()}

        end = steps * dt
        rows.append({
            "seed": seed,
            "fell": fell,
            "steps": steps,
            "end_s": end,
            "first_group_to_leave": first,
            "leave_s": first_leave,
            "err_first_s": window(0, 1.0),
            "err_2s_before_end": window(end - 2.0, end - 1.0),
            "err_last_s": window(end - 1.0, end),
        })
    return {"policy": str(ckpt.model_dir), "task": spec.name, "episodes": rows}


def to_markdown(res: dict) -> str:
    rows = res["episodes"]
    falls = [r for r in rows if r["fell"]]
    header = ["joint group", "error, first 1 s (rad)", "2-1 s before the end", "last 1 s",
              "leaves its early range first (episodes)", "mean time it leaves (s)"]
    table = []
    for g, _ in GROUPS:
        first = sum(r["first_group_to_leave"] == g for r in rows)
        times = [r["leave_s"][g] for r in rows if r["leave_s"][g] is not None]
        table.append([
            g,
            f"{np.mean([r['err_first_s'][g] for r in rows]):.4f}",
            f"{np.mean([r['err_2s_before_end'][g] for r in rows]):.4f}",
            f"{np.mean([r['err_last_s'][g] for r in rows]):.4f}",
            str(first),
            "-" if not times else f"{np.mean(times):.2f}",
        ])
    ends = [r["end_s"] for r in falls]
    head = (f"policy {res['policy']} on {res['task']}: {len(falls)} of {len(rows)} episodes fell"
            + (f" (after {np.mean(ends):.1f} s on average)" if ends else "") + "\n\n")
    return head + bc.markdown_table(header, table) + "\n"


def main() -> None:
    fmt = argparse.RawDescriptionHelpFormatter
    p = argparse.ArgumentParser(prog=PROG, description=__doc__, formatter_class=fmt)
    p.add_argument("--policy.path", dest="policy_path", type=Path, required=True)
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--out", type=Path, default=Path("outputs/why_bc_falls"))
    args = p.parse_args()
    try:
        bc.positive(args.episodes, "--episodes")
        res = analyse(args.policy_path, args.episodes)
    except (bc.BenchError, ValueError) as exc:
        bc.fail(PROG, str(exc))
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "why_bc_falls.json").write_text(json.dumps(res, indent=1))
    text = to_markdown(res)
    (args.out / "why_bc_falls.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
