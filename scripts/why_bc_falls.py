"""Where a cloned walking policy's first deviations come from: roll a checkpoint out with the task's expert
in shadow (it labels every state the policy reaches, as in DAgger, but never acts) and report, per joint
group, how far the policy's action is from the expert's label: on the expert's own states (the expert
acts, the policy only predicts: the error it was trained to), early in its own rollout and in the two
seconds before the fall, and which group first leaves 3x its error on the expert's states, and when.

    MUJOCO_GL=egl .venv/bin/python scripts/why_bc_falls.py --policy.path RUN --episodes 10 --out DIR

Writes DIR/why_bc_falls.json and .md. Seeds 3,000,000 + i (neither recording, evaluation nor DAgger seeds).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import bench_common as bc
import numpy as np

from bimanual.artifacts import ArtifactError, Checkpoint

PROG = "why_bc_falls.py"
SEED_START = 3_000_000
#: joint groups by name fragment (first match wins), in the table's order
GROUPS = (("hip", "hip"), ("knee", "knee"), ("ankle", "ankle"), ("torso", "torso"), ("arm", ""))
#: a group "leaves its range" when its (0.1 s averaged) error exceeds this multiple of its median error on
#: the expert's own states (where the policy was trained)
LEAVE_FACTOR = 3.0


def group_of(name: str) -> str:
    return next(g for g, frag in GROUPS if frag in name)


def smooth(x: np.ndarray, n: int = 5) -> np.ndarray:
    """Moving average over ``n`` steps (0.1 s at 50 Hz): one-step spikes are not deviations."""
    if x.size < n:
        return x
    return np.convolve(x, np.ones(n) / n, mode="same")


def shadow_rollout(state, seed: int, expert_acts: bool) -> tuple[np.ndarray, np.ndarray, dict]:
    """One episode with both the policy and the expert asked at every state; the expert's action is
    executed when ``expert_acts``, else the policy's. Returns (policy actions, expert actions, last info)."""
    from bimanual.dagger import _policy_action
    from bimanual.record_worker import step_episode

    env = state.env
    obs, info = env.reset(seed=seed)
    expert = state.expert_cls(env)
    expert.reset(env.np_random)
    state.policy.reset()
    learned, labels = [], []
    for _ in range(env.episode_steps):
        label = np.asarray(expert.act(obs), dtype=np.float32)
        action = _policy_action(state, obs, env.task_description)
        learned.append(action)
        labels.append(label)
        obs, info, unstable, ended = step_episode(env, label if expert_acts else action)
        if ended:
            break
    return np.stack(learned), np.stack(labels), info


def analyse(policy_path: Path, episodes: int) -> dict:
    from bimanual.dagger import _build_worker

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
        # the policy's error where it was trained: the expert acts, the policy only predicts (beta 1)
        learned, labels, _ = shadow_rollout(state, seed, expert_acts=True)
        ref_err = np.abs(learned - labels)
        learned, labels, info = shadow_rollout(state, seed, expert_acts=False)
        err = np.abs(learned - labels)  # (T, A) rad
        steps = err.shape[0]
        fell = bool(info.get("fallen"))
        cols = {g: [j for j, gg in enumerate(groups) if gg == g] for g, _ in GROUPS}
        per_group = {g: smooth(err[:, c].mean(axis=1)) for g, c in cols.items()}
        ref = {g: float(np.median(ref_err[:, c].mean(axis=1))) for g, c in cols.items()}
        first_leave = {}
        for g, series in per_group.items():
            over = np.nonzero(series > LEAVE_FACTOR * max(ref[g], 1e-4))[0]
            first_leave[g] = None if over.size == 0 else float(over[0] * dt)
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
            "err_on_expert_states": ref,
            "err_first_s": window(0, 1.0),
            "err_2s_before_end": window(end - 2.0, end - 1.0),
            "err_last_s": window(end - 1.0, end),
        })
    return {"policy": str(ckpt.model_dir), "task": spec.name, "episodes": rows}


def to_markdown(res: dict) -> str:
    rows = res["episodes"]
    falls = [r for r in rows if r["fell"]]
    header = ["joint group", "error on the expert's states (rad)", "own rollout: first 1 s",
              "2-1 s before the end", "last 1 s", "first to leave its range (episodes)",
              "leaves at (s, mean)"]
    table = []
    for g, _ in GROUPS:
        first = sum(r["first_group_to_leave"] == g for r in rows)
        times = [r["leave_s"][g] for r in rows if r["leave_s"][g] is not None]
        table.append([
            g,
            f"{np.mean([r['err_on_expert_states'][g] for r in rows]):.4f}",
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
    except (bc.BenchError, ArtifactError, ValueError) as exc:
        bc.fail(PROG, str(exc))
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "why_bc_falls.json").write_text(json.dumps(res, indent=1))
    text = to_markdown(res)
    (args.out / "why_bc_falls.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
