"""Parkour benchmark: the teacher's success against difficulty per terrain type, the curriculum, speed.

    MUJOCO_GL=egl .venv/bin/python scripts/bench_parkour.py --out runs/parkour            # the table
    MUJOCO_GL=egl .venv/bin/python scripts/bench_parkour.py --out runs/parkour --quick    # a short check
    MUJOCO_GL=egl .venv/bin/python scripts/bench_parkour.py --out runs/parkour --terrains stairs \\
        --difficulties 0,0.1,0.2 --episodes 20
    MUJOCO_GL=egl .venv/bin/python scripts/bench_parkour.py --out runs/parkour --curriculum --episodes 60
    MUJOCO_GL=egl .venv/bin/python scripts/bench_parkour.py --speed-only
    MUJOCO_GL=egl .venv/bin/python scripts/bench_parkour.py --out runs/parkour --terrains stairs \
        --difficulties 0.2 --episodes 20 --student outputs/dagger/parkour/round_3/train --no-speed

Modes (all in one run unless ``--speed-only`` or ``--curriculum``):

* **table**: for each terrain type and difficulty, ``--episodes`` episodes of the ``parkour`` expert on the
  evaluation seeds (from ``EVAL_SEED_START``), written like ``bimanual-eval``'s ``eval_info.json`` to
  ``OUT/<terrain>/d<difficulty>/teacher/eval_info.json`` (``overall`` success rate with its 95% interval,
  mean metrics, per-episode records), then the table of success rates (markdown) of every cell under
  ``OUT`` (earlier runs' included) on stdout and in ``OUT/report.md`` (``--report-only`` rebuilds it).
  ``--stop-below`` skips the harder difficulties of a terrain once a cell's success rate falls under it.
* **curriculum** (``--curriculum``): ``DifficultyCurriculum`` (up 0.05 at >= 70% success over a window, down
  on failures) drives the difficulty of consecutive teacher episodes on ``--terrains`` (a mix: each episode
  draws its terrain type in turn), as data collection would; the curve goes to ``OUT/curriculum.json``.
* **speed**: physics-only control steps per second on a course of each terrain type at d = 0.3 (the
  teacher's actions of one episode replayed, so only ``env.step`` is timed: physics at 50 Hz x 10 substeps
  of 2 ms, the task's bookkeeping, reward and observation; bar >= 500), the teacher's own time per step,
  and one height scan of the task's default 17 x 11 grid (bar <= 0.1 ms), with the machine's load average,
  as timings on a shared machine are only as good as its load.

* **student** (``--student RUN``, with ``--student-name NAME``, default ``student``): the same cells for a
  trained ``closed_loop`` student (README "Parkour student"), on the same evaluation seeds, with the task
  options it was trained with (its noisy, delayed scan) and the cell's terrain and difficulty, written to
  ``OUT/<terrain>/d<difficulty>/<NAME>/eval_info.json``; where the student has the auxiliary terrain
  estimator, ``overall.metrics`` also holds ``estimator_mse_m2`` (its estimate of the true scan against the
  truth, m^2 per scan point, over every step) beside ``scan_input_mse_m2`` (the noisy, delayed scan it is
  given against the same truth). The report then has a row per terrain and policy.

* **teacher variants** (``--shares-at-soles``, ``--torso-counter-gain G``): the table's teacher with
  ``WalkingParams.shares_at_soles`` (each foot's share of the ground force at its own sole in double
  support) and / or ``WalkingParams.torso_counter_gain`` (the torso turned against the legs), written to
  cells named ``teacher_soles``, ``teacher_torso<G>`` or ``teacher_soles_torso<G>`` beside the teacher's,
  so the report puts them side by side. ``--teacher-params JSON --teacher-name NAME``: any
  ``ParkourPlanParams`` overrides (a ``walking`` object for ``WalkingParams``), in cells named NAME. A
  variant's overrides apply to the global defaults; the plain teacher uses its per-terrain parameters
  (``sim_tasks.experts.parkour.plan_params_for``: stones and gaps have their own; on mixed courses the
  steps by stones and gaps take theirs, ``segment_params_for``)

``--workers N`` runs cells' episodes in N processes (one env each).
"""

from __future__ import annotations

import dataclasses
import json
import math
import multiprocessing as mp
import os
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

TERRAINS = ("gaps", "stones", "boxes", "stairs")
EVAL_FILE = "eval_info.json"


def load() -> str:
    one, five, _ = os.getloadavg()
    return f"load average {one:.2f} (1 min), {five:.2f} (5 min) on {os.cpu_count()} CPUs"


def rollout(env, seed: int, act, start=None) -> dict[str, Any]:
    """One episode on ``env`` from ``reset(seed)``: ``start()`` after the reset, then ``act(obs)`` each
    step until the episode ends; the eval-style episode record plus its wall time."""
    from bimanual.evaluate import episode_record

    obs, info = env.reset(seed=seed)
    if start is not None:
        start()
    success, steps = False, 0
    t = time.perf_counter()
    for _ in range(env.episode_steps):
        obs, _, terminated, truncated, info = env.step(act(obs))
        steps += 1
        success |= bool(info["is_success"])
        if terminated or truncated:
            break
    rec = episode_record(info, seed, success, steps)
    rec["wall_s"] = time.perf_counter() - t
    return rec


def run_episode(env, expert, seed: int) -> dict[str, Any]:
    """One teacher episode on ``env`` (reset with ``seed``): the eval-style episode record plus timing."""
    rec = rollout(env, seed, expert.act, start=lambda: expert.reset(env.np_random))
    if getattr(expert, "plan_error", None):
        rec["plan_error"] = expert.plan_error
        rec["failure_tags"] = sorted({*rec["failure_tags"], "no_plan"})
    return rec


_WORKER: dict[str, Any] = {}
#: the teacher's ``policy`` entry in a cell's eval_info.json
TEACHER_POLICY = {"type": "expert", "path": None, "obs_mode": "privileged", "temporal_ensemble_coeff": None}


def teacher_overrides(
    shares_at_soles: bool = False, torso_counter_gain: float = 0.0, extra: str | None = None
) -> dict[str, Any]:
    """``ParkourPlanParams`` overrides of a teacher variant (a ``walking`` key holds ``WalkingParams``
    ones): ``--teacher-params`` JSON, then ``--shares-at-soles`` (each double support's foot share of the
    ground force at its own sole centre) and ``--torso-counter-gain`` on top."""
    try:
        over = json.loads(extra) if extra else {}
    except json.JSONDecodeError as e:
        raise ValueError(f"--teacher-params is not JSON ({e}): {extra!r}") from None
    if not isinstance(over, dict) or not isinstance(over.get("walking", {}), dict):
        raise ValueError(f"--teacher-params must be a JSON object (a 'walking' object inside), got {extra!r}")
    walking = dict(over.get("walking", {}))
    if shares_at_soles:
        walking["shares_at_soles"] = True
    if torso_counter_gain:
        walking["torso_counter_gain"] = torso_counter_gain
    return {**over, "walking": walking} if walking else over


def teacher_params(overrides: dict[str, Any] | None = None):
    """The teacher's plan parameters with ``overrides`` (``teacher_overrides``); unknown names: ValueError."""
    from sim_tasks.experts.parkour import ParkourPlanParams

    over = dict(overrides or {})
    pp = ParkourPlanParams()
    try:
        walking = dataclasses.replace(pp.walking, **over.pop("walking", {}))
        return dataclasses.replace(pp, walking=walking, **over)
    except TypeError as e:
        raise ValueError(f"bad teacher parameter: {e}") from None


def teacher_name(shares_at_soles: bool = False, torso_counter_gain: float = 0.0) -> str:
    """The cell / row name of a flag variant: teacher, teacher_soles, teacher_soles_torso8, ..."""
    return "teacher" + ("_soles" if shares_at_soles else "") + (
        f"_torso{torso_counter_gain:g}" if torso_counter_gain else ""
    )


def _worker_episode(job: tuple[dict[str, Any], int, dict[str, Any]]) -> dict[str, Any]:
    """Process-pool entry: one episode, with the env and expert of its options built once per process."""
    from sim_tasks.env import BimanualEnv
    from sim_tasks.experts.parkour import ParkourExpert

    options, seed, overrides = job
    key = json.dumps([options, overrides], sort_keys=True)
    if _WORKER.get("key") != key:
        if "env" in _WORKER:
            _WORKER["env"].close()
        env = BimanualEnv("parkour", render_mode=None, task_options=options)
        # no overrides: the teacher's own parameters for the terrain (``plan_params_for``); a variant's
        # overrides apply to the global defaults
        params = teacher_params(overrides) if overrides else None
        _WORKER.update(key=key, env=env, expert=ParkourExpert(env, params=params))
    return run_episode(_WORKER["env"], _WORKER["expert"], seed)


def student_episode(env, student: dict[str, Any], seed: int) -> dict[str, Any]:
    """One episode of a ``closed_loop`` student (``student``: policy, pre, post, aux indices and the
    normalization of ``observation.environment_state``): the eval-style record plus, with an estimator,
    its squared error against the true scan and that of the scan it is given (m^2, summed over steps)."""
    import torch
    from lerobot.envs.utils import preprocess_observation

    policy, pre, post = student["policy"], student["pre"], student["post"]
    aux, scan = student["aux_idx"], student["scan_idx"]
    err = {"est": 0.0, "in": 0.0, "n": 0}

    def act(obs: dict[str, Any]) -> np.ndarray:
        batch = preprocess_observation({k: np.asarray(v)[None] for k, v in obs.items()})
        batch["task"] = [env.task_description]
        with torch.inference_mode():
            action = post(policy.select_action(pre(batch))).to("cpu").numpy()[0]
        if aux is not None and policy.last_aux_estimate is not None:
            est = policy.last_aux_estimate[0].numpy() * student["aux_std"] + student["aux_mean"]
            truth = obs["environment_state"][aux]
            err["est"] += float(np.sum((est - truth) ** 2))
            err["in"] += float(np.sum((obs["environment_state"][scan] - truth) ** 2))
            err["n"] += len(aux)
        return action.astype(np.float32)

    rec = rollout(env, seed, act, start=policy.reset)
    if err["n"]:
        rec["metrics"]["estimator_mse_m2"] = err["est"] / err["n"]
        rec["metrics"]["scan_input_mse_m2"] = err["in"] / err["n"]
    return rec


def load_student(path: str) -> dict[str, Any]:
    """A trained closed_loop run (or checkpoint): policy, processors, task options and, with an auxiliary
    terrain estimator, the indices and normalization that turn its estimate into metres."""
    from bimanual.artifacts import Checkpoint
    from bimanual.evaluate import load_policy

    ckpt = Checkpoint.locate(Path(path))
    meta = ckpt.train_meta()
    policy, pre, post, cfg = load_policy(ckpt.model_dir, "cpu", None)
    out = {"policy": policy, "pre": pre, "post": post, "path": str(ckpt.model_dir), "type": cfg.type,
           "options": dict(meta.task.options) if meta is not None else {}, "aux_idx": None, "scan_idx": None}
    aux = getattr(cfg, "aux_target_indices", None) if getattr(cfg, "aux_target", None) else None
    if aux:
        norm = next(st.stats for st in pre.steps if getattr(st, "stats", None))
        stats = norm["observation.environment_state"]
        aux = np.array(aux)
        mean, std = np.asarray(stats["mean"])[aux], np.asarray(stats["std"])[aux] + 1e-8
        out.update(aux_idx=aux, aux_mean=mean, aux_std=std)
    return out


def run_cell(
    options: dict[str, Any], seeds: list[int], pool, overrides: dict[str, Any] | None = None
) -> list[dict[str, Any]]:
    jobs = [(options, s, overrides or {}) for s in seeds]
    if pool is None:
        return [_worker_episode(j) for j in jobs]
    return list(pool.imap(_worker_episode, jobs))


def run_student_cell(student: dict[str, Any], options: dict[str, Any], seeds: list[int]):
    """The student's episodes of one cell, in this process (the policy runs on one torch thread)."""
    from sim_tasks.env import BimanualEnv

    env = BimanualEnv("parkour", render_mode=None, task_options=options)
    if student["aux_idx"] is not None:
        # the scan the student is given, point for point the same as the true scan it estimates
        names = env.task.environment_state_names
        if not all(names[i].startswith("scan_truth_") for i in student["aux_idx"]):
            raise SystemExit("the student's estimator target is not this task's true scan (scan_truth_*)")
        given = [i for i, n in enumerate(names) if n.startswith("scan_") and "truth" not in n]
        student["scan_idx"] = np.array(given)
    try:
        return [student_episode(env, student, s) for s in seeds]
    finally:
        env.close()


def write_cell(
    out: Path,
    terrain: str,
    d: float,
    options: dict[str, Any],
    episodes: list[dict[str, Any]],
    seeds: list[int],
    name: str = "teacher",
    policy: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """``OUT/<terrain>/d<d>/<name>/eval_info.json``, shaped like ``bimanual-eval``'s."""
    from bimanual.evaluate import summarize

    walls = [e.pop("wall_s") for e in episodes]
    result = {
        "task": "parkour",
        "task_options": options,
        "policy": policy or TEACHER_POLICY,
        "overall": summarize(episodes),
        "latency_ms": {},
        "seeds": [seeds[0], seeds[-1]],
        "train": {},
        "videos": [],
        "episodes": episodes,
        "wall_s_per_episode": float(np.mean(walls)) if walls else 0.0,
    }
    cell = out / terrain / f"d{d:.2f}" / name
    cell.mkdir(parents=True, exist_ok=True)
    (cell / EVAL_FILE).write_text(json.dumps(result, indent=1))
    return result


def table(rows: dict[str, dict[float, dict[str, Any]]], difficulties: list[float]) -> str:
    """Markdown: success rate (successes / episodes) per terrain and difficulty."""
    head = "| terrain | " + " | ".join(f"d = {d:g}" for d in difficulties) + " |"
    lines = [head, "|---|" + "---|" * len(difficulties)]
    for terrain, cells in rows.items():
        vals = []
        for d in difficulties:
            r = cells.get(d)
            if r is None:
                vals.append("-")
                continue
            o = r["overall"]
            vals.append(f"{o['success_rate']:.0%} ({o['n_success']}/{o['n_episodes']})")
        lines.append(f"| {terrain} | " + " | ".join(vals) + " |")
    return "\n".join(lines)


def bench_table(args, pool) -> str:
    from bimanual.constants import EVAL_SEED_START

    out = Path(args.out)
    difficulties = [float(d) for d in args.difficulties.split(",")]
    seeds = list(range(EVAL_SEED_START, EVAL_SEED_START + args.episodes))
    student = load_student(args.student) if args.student else None
    for terrain in args.terrains.split(","):
        for d in difficulties:
            options = {"terrain": terrain, "difficulty": d}
            t = time.perf_counter()
            if student is None:
                episodes = run_cell(options, seeds, pool, args.teacher_overrides)
                name = args.teacher_name or teacher_name(args.shares_at_soles, args.torso_counter_gain)
                teacher = {**TEACHER_POLICY, "teacher_params": args.teacher_overrides}
                result = write_cell(out, terrain, d, options, episodes, seeds, name, teacher)
            else:
                options = {**student["options"], **options}
                episodes = run_student_cell(student, options, seeds)
                info = {"type": student["type"], "path": student["path"], "obs_mode": "state",
                        "temporal_ensemble_coeff": None}
                result = write_cell(out, terrain, d, options, episodes, seeds, args.student_name, info)
            o = result["overall"]
            m = o["metrics"]
            if "estimator_mse_m2" in m:
                print(f"{terrain} d={d:g}: estimator MSE {m['estimator_mse_m2']:.5f} m^2 per point "
                      f"(the scan it is given: {m['scan_input_mse_m2']:.5f})", flush=True)
            print(
                f"{terrain} d={d:g}: success {o['success_rate']:.0%} ({o['n_success']}/{o['n_episodes']}), "
                f"progress {m.get('progress', 0):.2f}, clearance {m.get('clearance_m', 0):.3f} m, impact "
                f"{m.get('landing_impact_bw', 0):.2f} BW, "
                f"time to stable {m.get('time_to_stable_s', 0):.2f} s; "
                f"{time.perf_counter() - t:.0f} s",
                flush=True,
            )
            if o["success_rate"] < args.stop_below:
                print(
                    f"{terrain}: below {args.stop_below:.0%} at d={d:g}, harder difficulties skipped",
                    flush=True,
                )
                break
    text = write_report(out)
    print("\n" + text)
    return text


def collect(out: Path) -> tuple[dict[str, dict[float, dict[str, Any]]], list[float]]:
    """Every cell measured under ``out`` (this run's and earlier ones'), by terrain and difficulty."""
    rows: dict[str, dict[float, dict[str, Any]]] = {}
    found = sorted(out.glob(f"*/d*/*/{EVAL_FILE}"), key=lambda p: (p.parent.name != "teacher", str(p)))
    for path in found:
        result = json.loads(path.read_text())
        opts = result["task_options"]
        name = path.parent.name
        key = opts["terrain"] if name == "teacher" else f"{opts['terrain']} ({name})"
        rows.setdefault(key, {})[float(opts["difficulty"])] = result
    rank = {t: i for i, t in enumerate((*TERRAINS, "mixed", "flat"))}
    order = sorted(rows, key=lambda k: (rank.get(k.split(" ")[0], len(rank)), k != k.split(" ")[0], k))
    difficulties = sorted({d for cells in rows.values() for d in cells})
    return {t: rows[t] for t in order}, difficulties


def write_report(out: Path) -> str:
    """``OUT/report.md``: the success table of every cell under ``out`` (episodes per cell as measured)."""
    rows, difficulties = collect(out)
    text = table(rows, difficulties)
    seeds = sorted({tuple(c["seeds"]) for cells in rows.values() for c in cells.values()})
    report = (f"# Parkour: success against difficulty (teacher; students in brackets)\n\nEvaluation seeds "
              f"from {seeds[0][0]} "
              f"(episodes a cell in brackets; '-' not measured); {load()}\n\n{text}\n")
    (out / "report.md").write_text(report)
    return text


def bench_curriculum(args, pool) -> None:
    from bimanual.constants import EVAL_SEED_START
    from sim_tasks.tasks.parkour import DifficultyCurriculum

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    terrains = args.terrains.split(",")
    window = args.curriculum_window
    cur = DifficultyCurriculum(start=args.curriculum_start, window=window, min_episodes=min(4, window))
    seed = EVAL_SEED_START + 500_000
    episodes = []
    from sim_tasks.env import BimanualEnv
    from sim_tasks.experts.parkour import ParkourExpert

    # one env per terrain type, compiled once: the curriculum moves its difficulty (set_difficulty)
    envs = {}
    for terrain in terrains:
        env = BimanualEnv("parkour", render_mode=None, task_options={"terrain": terrain, "difficulty": 0.0})
        envs[terrain] = (env, ParkourExpert(env))
    for k in range(args.episodes):
        terrain = terrains[k % len(terrains)]
        d = cur.difficulty
        env, expert = envs[terrain]
        env.task.set_difficulty(d)
        rec = run_episode(env, expert, seed + k)
        nxt = cur.update(rec["success"])
        episodes.append(
            {
                "episode": k,
                "terrain": terrain,
                "difficulty": d,
                "success": rec["success"],
                "progress": rec["metrics"].get("progress"),
            }
        )
        print(
            f"curriculum episode {k}: {terrain} d={d:.2f} success={rec['success']} -> next d={nxt:.2f}",
            flush=True,
        )
    doc = {"terrains": terrains, **cur.as_dict(), "episodes": episodes}
    (out / "curriculum.json").write_text(json.dumps(doc, indent=1))
    print(f"final difficulty {cur.difficulty:.2f}; curve in {out / 'curriculum.json'}")


def bench_speed(steps: int, difficulty: float = 0.3) -> dict[str, float]:
    """Physics-only control steps/s per terrain type and one height scan's time.

    The teacher walks the course once (its actions kept, its time per step measured); then the same actions
    are replayed on the same seed and only ``env.step`` is timed: physics, the task's bookkeeping, reward and
    observation (scan included), no controller.
    """
    from sim_tasks.env import BimanualEnv
    from sim_tasks.experts.parkour import ParkourExpert

    print(f"\n## speed, courses at d = {difficulty:g} ({load()})")
    out: dict[str, float] = {}
    print("| course | control steps/s, physics only (replayed) | teacher ms/step | height scan (17 x 11) |")
    print("|---|---|---|---|")
    for terrain in (*TERRAINS, "mixed"):
        env = BimanualEnv(
            "parkour", render_mode=None, task_options={"terrain": terrain, "difficulty": difficulty}
        )
        expert = ParkourExpert(env)
        obs, _ = env.reset(seed=0)
        expert.reset(env.np_random)
        actions, t_act = [], 0.0
        for _ in range(min(steps, env.episode_steps)):
            t = time.perf_counter()
            a = expert.act(obs)
            t_act += time.perf_counter() - t
            actions.append(a)
            obs, _, term, trunc, _ = env.step(a)
            if term or trunc:
                break
        env.reset(seed=0)
        t = time.perf_counter()
        for a in actions:
            env.step(a)
        rate = len(actions) / (time.perf_counter() - t)
        pos = env.data.xpos[env.embodiment.base_body].copy()
        best = math.inf
        for _ in range(5):
            t = time.perf_counter()
            for _ in range(2000):
                env.task.scanner.scan(pos, 0.1)
            best = min(best, (time.perf_counter() - t) / 2000)
        out[terrain] = rate
        out[f"{terrain}_scan_ms"] = best * 1e3
        print(
            f"| {terrain} | {rate:.0f} ({len(actions)} steps) | {t_act / len(actions) * 1e3:.2f} | "
            f"{best * 1e3:.4f} ms |"
        )
        env.close()
    print("bars: >= 500 control steps/s; a scan <= 0.1 ms")
    return out


def main(argv: list[str] | None = None) -> int:
    from bimanual.cli._common import OneLineErrorParser

    p = OneLineErrorParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", default="runs/parkour_bench", help="output folder")
    p.add_argument("--terrains", default=",".join(TERRAINS))
    p.add_argument("--difficulties", default="0,0.1,0.2,0.3")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument(
        "--stop-below", type=float, default=0.0, help="skip harder cells of a terrain below this rate"
    )
    p.add_argument("--quick", action="store_true", help="2 episodes a cell at d = 0 and 0.3")
    p.add_argument("--curriculum", action="store_true", help="run the curriculum instead of the table")
    p.add_argument("--curriculum-start", type=float, default=0.0)
    p.add_argument("--curriculum-window", type=int, default=10)
    p.add_argument("--student", default=None, help="a trained closed_loop student run: its rows instead")
    p.add_argument("--student-name", default="student", help="the student's row name and cell folder")
    p.add_argument(
        "--shares-at-soles",
        action="store_true",
        help="the teacher with WalkingParams.shares_at_soles (cells and rows named teacher_soles)",
    )
    p.add_argument(
        "--torso-counter-gain",
        type=float,
        default=0.0,
        help="the teacher with WalkingParams.torso_counter_gain (cells and rows teacher[_soles]_torso<G>)",
    )
    p.add_argument(
        "--teacher-params",
        default=None,
        help="ParkourPlanParams overrides as JSON, e.g. "
        '\'{"yaw_kp": 150, "walking": {"shares_at_soles": true}}\' (needs --teacher-name)',
    )
    p.add_argument("--teacher-name", default=None, help="the teacher variant's cell and row name")
    p.add_argument("--speed-only", action="store_true")
    p.add_argument("--report-only", action="store_true", help="rebuild OUT/report.md from the cells in OUT")
    p.add_argument("--speed-steps", type=int, default=1000)
    p.add_argument("--no-speed", action="store_true")
    args = p.parse_args(argv)
    if args.teacher_params and not args.teacher_name:
        p.error("--teacher-params needs --teacher-name (the cells' name)")
    try:
        over = teacher_overrides(args.shares_at_soles, args.torso_counter_gain, args.teacher_params)
        args.teacher_overrides = over
        teacher_params(over)
    except ValueError as e:
        p.error(str(e))
    if args.quick:
        args.episodes, args.difficulties, args.speed_steps = 2, "0,0.3", 300
    if args.speed_only:
        bench_speed(args.speed_steps)
        return 0
    if args.report_only:
        print(write_report(Path(args.out)))
        return 0
    pool = mp.get_context("spawn").Pool(args.workers) if args.workers > 1 else None
    try:
        if args.curriculum:
            bench_curriculum(args, None)
        else:
            bench_table(args, pool)
    finally:
        if pool is not None:
            pool.close()
            pool.join()
    if not args.no_speed and not args.curriculum:
        bench_speed(args.speed_steps)
    return 0


if __name__ == "__main__":
    sys.exit(main())
