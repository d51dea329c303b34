"""The hierarchical humanoid controller from nothing: record, train in three phases, evaluate every
condition after every phase, and write the table and a report.

    MUJOCO_GL=egl .venv/bin/python scripts/bench_hierarchical.py --out outputs/bench_hierarchical
    MUJOCO_GL=egl .venv/bin/python scripts/bench_hierarchical.py --out /tmp/bh --quick   # a short check

Phase 1, the legs (`walk` with the arms reaching, so the expert's arms move while the legs learn):
DART demos (`bimanual-record --action-noise`), `configs/train/walk_hierarchical_legs.yaml` (the leg policy
alone), then `bimanual-dagger` rounds in which the expert drives the arms (`--expert_actions arms`) and
labels every state the learned legs reach. Then, for each condition whose task is not `walk` (the payloads of
`carry`, the standing reach of `walk_and_reach`), the same legs go on learning on that task before any arm
is trained: a leg-only run on the condition's demos started from the phase-1 legs (`--policy.legs_from`,
`--policy.train_parts=legs`) and `--phase1-task-rounds` DAgger rounds of the legs under the expert's arms on
a copy of those demos. That condition's controller is built on these legs.
Phase 2, the arms, per condition: clean expert demos of the condition's task, the arm policy trained with
the phase-1 legs frozen (`configs/train/hierarchical_arms.yaml`, `--policy.legs_from`), then one DAgger round
with beta 0 in which the learned legs walk and the expert's arms act and label (demos recorded with the
learned legs in the loop), fine-tuning the arms only; then `--phase2-arm-rounds` DAgger rounds in which the
learned arms act (the expert's with probability 0.5, halving), the expert labels and the arms alone are
fine-tuned, so that the arms learn from their own deviations before phase 3 moves the legs; last, the arms
retrained from scratch on the aggregate (the demos and every phase-2 round, `--phase2-final-steps` steps),
as DAgger proper trains each policy on all the data so far: the rounds' short fine-tunes (1000 steps at a low
learning rate) do not get the hand within the 5 cm radius, the retrain does (walk_and_reach validation
success 80% for the best round, 95% retrained; README).
Phase 3, both, per condition: DAgger rounds of the whole policy (`--policy.train_parts=all`) at a low
learning rate.
Every DAgger run evaluates its rounds on `--round-eval-episodes` validation episodes (`--eval_seeds
validation`), and the next step goes on from the round that did best there (`dagger_best.json`; round 0, the
run's start, when no round improved on it), not from the last round.

Rows per condition: the expert; phase 1 (the phase-2 checkpoint with `--expert_actions arms`: its legs are
the phase-1 legs unchanged, the expert's arms); phase 2; phase 3; and the final controller: the phase-2 or
the phase-3 checkpoint, whichever does better on `--eval-episodes` validation episodes (seeds from
5,000,000, apart from the evaluation seeds; success for walk_and_reach, else the bar, then falls, then the
tracking error), shown with its evaluation-seed row (phase 3 fine-tunes the legs on few states of a
condition, which can cost a condition the legs already walked). Conditions (the issue's table): arms idle
(`walk`), arms reaching (`walk`, arm_task reach), carrying 2 kg and 5 kg (`carry`), `walk_and_reach`.
Writes DIR/eval/<condition>/<row>/eval_info.json (fall rate `overall.metrics.fallen`, tracking error
`overall.metrics.tracking_error_mps`), DIR/hierarchical.md and .json (the table with the bars, the phase
times and the machine's load), and DIR/report. Steps whose output exists are skipped: a rerun of the same
command resumes. After phase 1 the conditions are independent: `--jobs 2` trains two at once (each step is
its own process; on 2 cores give each `--threads 1 --workers 1`); the phase times are then each condition's
own wall time, so they overlap.
"""

from __future__ import annotations

import json
import shutil
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import bench_common as bc

from bimanual.constants import VALIDATION_SEED_START

PROG = "bench_hierarchical.py"
#: condition -> (task, task options, product's typical tracking error m/s, typical fall rate); the bar for
#: the learned controller is to match the typical figures (issue: closed-loop imitation)
CONDITIONS: dict[str, tuple[str, dict[str, Any], float | None, float | None]] = {
    "idle": ("walk", {}, 0.08, 0.02),
    "reach": ("walk", {"arm_task": "reach"}, 0.12, 0.05),
    "carry2": ("carry", {"payload_mass_kg": 2.0}, 0.15, 0.08),
    "carry5": ("carry", {"payload_mass_kg": 5.0}, 0.22, 0.15),
    "walk_and_reach": ("walk_and_reach", {}, None, None),
}
#: the walk_and_reach success bar
REACH_SUCCESS_BAR = 0.80
PHASE1 = "reach"
#: the legs' learning rate in their DAgger rounds on a condition's own task (--phase1-task-lr: one for all):
#: on walk_and_reach the rounds at 1e-3 swung (validation 40, 65, 25, 60, 55%) and climbed at 1e-4 (40, 45,
#: 70, 95, 85%); on carry, legs that fall in every episode with the payload, 1e-4 was too slow (2 kg: 0, 0,
#: 0, 25, 60%; 5 kg: 0, 0, 0, 30, 70%) where 1e-3 got there (0, 10, 10, 90, 95%; 0, 0, 20, 60, 85%; README)
PHASE1_TASK_LR = {"carry": 1e-3, "walk_and_reach": 1e-4}
ROWS = ("expert", "phase1", "phase2", "phase3", "final")
#: the checkpoints the final controller is chosen from, by their validation episodes
CANDIDATES = ("phase2", "phase3")


def sizes(args) -> dict[str, int]:
    if args.quick:
        return dict(
            demos1=3, demos2=2, steps1=30, steps2=20, rounds1=1, episodes1=1, dsteps1=20, steps1t=20,
            rounds1t=1, episodes2=1, dsteps2=20, rounds2a=1, steps2agg=20, rounds3=1, episodes3=1, dsteps3=20,
            eval=2, round_eval=1,
        )
    return dict(
        demos1=args.demos,
        demos2=args.demos2,
        steps1=2000,
        steps2=1500,
        rounds1=args.phase1_rounds,
        episodes1=15,
        dsteps1=1500,
        steps1t=1000,
        rounds1t=args.phase1_task_rounds,
        episodes2=args.phase2_episodes,
        dsteps2=1000,
        rounds2a=args.phase2_arm_rounds,
        steps2agg=args.phase2_final_steps,
        rounds3=args.phase3_rounds,
        episodes3=args.phase3_episodes,
        dsteps3=1000,
        eval=args.eval_episodes,
        round_eval=args.round_eval_episodes,
    )


def option_flags(options: dict[str, Any]) -> list[str]:
    out = []
    for key, value in options.items():
        out += ["--task-option", f"{key}={json.dumps(value)}"]
    return out


def dagger(policy: Path, data: Path, task: str, out: Path, log: Path, flags: list[str]) -> Path:
    """A bimanual-dagger run (it resumes itself) whose rounds are evaluated on validation seeds; the training
    run of the round that did best there (round 0: ``policy`` itself), so a round that made the policy worse
    is not what the next phase builds on. The evaluation seeds stay for the rows of the table."""
    cmd = [str(bc.BIN / "bimanual-dagger"), f"--policy.path={policy}", f"--dataset.repo_id=bench/{task}"]
    cmd += [f"--dataset.root={data}", f"--output_dir={out}", "--quiet", "--eval_seeds=validation", *flags]
    bc.run_logged(cmd, log)
    best = json.loads((out / "dagger_best.json").read_text())["round"]
    return policy if best == 0 else out / f"round_{best}" / "train"


def copy_dataset(src: Path, dst: Path) -> None:
    """A copy of a dataset (phase 1's DAgger grows its dataset in place; phase 2 starts from its own)."""
    if not (dst / "meta" / "info.json").is_file():
        if dst.exists():
            shutil.rmtree(dst)
        shutil.copytree(src, dst)


class Times:
    """Minutes per phase and the machine's load at its end, kept in ``path`` (and ``*_loads.json`` beside it)
    across resumed runs: a phase a rerun skipped keeps the time it took and the load it ran under when it ran
    (a phase counts as run when it took over 1 min: skipping a finished phase starts bimanual-dagger and
    bimanual-train once per step to find it done, 10-20 s in all, which a 0.2 min rule took for a run)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.load_path = path.with_name(path.stem + "_loads.json")
        self.minutes: dict[str, float] = json.loads(path.read_text()) if path.is_file() else {}
        self.loads: dict[str, list[float]] = (
            json.loads(self.load_path.read_text()) if self.load_path.is_file() else {}
        )

    def took(self, name: str, since: float) -> None:
        minutes = (time.monotonic() - since) / 60
        if minutes > 1.0 or name not in self.minutes:
            self.minutes[name] = minutes
            self.path.write_text(json.dumps(self.minutes, indent=1))
            # the 5- and 15-minute averages at a phase's end are the load it ran under
            self.loads[name] = bc.load_now()
            self.load_path.write_text(json.dumps(self.loads, indent=1))


def metric(info: dict[str, Any], name: str) -> float | None:
    value = info["overall"].get("metrics", {}).get(name)
    return None if value is None else float(value)


def main() -> None:
    p = bc.bench_parser(PROG, __doc__, "where datasets, runs, evaluations and the table go")
    p.add_argument("--conditions", default=",".join(CONDITIONS), help="which of: " + ", ".join(CONDITIONS))
    p.add_argument("--demos", type=int, default=50, help="phase-1 demos (DART)")
    p.add_argument("--demos2", type=int, default=30, help="phase-2 demos per condition")
    p.add_argument("--action-noise", type=float, default=0.03, help="phase-1 DART sigma (rad)")
    p.add_argument("--phase1-rounds", type=int, default=4, help="phase-1 DAgger rounds")
    p.add_argument("--phase1-task-rounds", type=int, default=4,
                   help="phase-1 DAgger rounds of the legs on each condition not on walk (0: none)")
    p.add_argument("--phase1-task-lr", type=float, default=None,
                   help="learning rate of the legs' DAgger rounds on each condition not on walk (default per "
                        "task: " + ", ".join(f"{t} {lr:g}" for t, lr in PHASE1_TASK_LR.items()) + ")")
    p.add_argument("--phase2-arm-rounds", type=int, default=4,
                   help="phase-2 DAgger rounds with the learned arms acting (legs frozen; 0: none)")
    p.add_argument("--phase2-episodes", type=int, default=20,
                   help="phase-2 DAgger rollouts per round (the learned legs in the loop)")
    p.add_argument("--phase2-arm-lr", type=float, default=1e-4,
                   help="learning rate of those rounds (the arm preset's is 1e-3)")
    p.add_argument("--phase2-final-steps", type=int, default=8000,
                   help="steps of the arms' retrain from scratch on the aggregated phase-2 dataset (0: none; "
                        "phase 2 ends with the best round)")
    p.add_argument("--phase3-rounds", type=int, default=2, help="phase-3 DAgger rounds per condition")
    p.add_argument("--phase3-episodes", type=int, default=10, help="phase-3 DAgger rollouts per round")
    p.add_argument("--phase3-lr", type=float, default=1e-4, help="phase-3 learning rate")
    p.add_argument("--phase3-beta", type=float, default=0.25, help="phase-3 DAgger beta of its first round")
    p.add_argument("--eval-episodes", type=int, default=50, help="evaluation episodes per row")
    p.add_argument("--round-eval-episodes", type=int, default=20,
                   help="validation episodes per DAgger round (each run goes on from its best round)")
    p.add_argument("--workers", type=int, default=2, help="recording and rollout workers")
    p.add_argument("--jobs", type=int, default=1,
                   help="conditions trained at once after phase 1 (each its own processes; 2 on 2 cores)")
    p.add_argument("--threads", type=int, default=None, help="bimanual-train/-eval/-dagger --threads")
    p.add_argument("--quick", action="store_true", help="tiny sizes: a check that every step runs")
    args = p.parse_args()
    out = args.out or Path("outputs/bench_hierarchical")
    try:
        conditions = bc.parse_list(args.conditions, tuple(CONDITIONS), "conditions")
        bc.check_positive(args, "demos", "demos2", "phase1_rounds", "phase2_episodes", "phase3_rounds",
                          "phase3_episodes",
                          "eval_episodes", "round_eval_episodes",
                          "workers", "jobs", "threads")
        for name in ("phase1_task_rounds", "phase2_arm_rounds", "phase2_final_steps"):
            if getattr(args, name) < 0:
                raise bc.BenchError(f"--{name.replace('_', '-')} must be >= 0")
        if not (args.action_noise >= 0 and args.phase3_lr > 0 and 0 <= args.phase3_beta <= 1):
            raise bc.BenchError("--action-noise must be >= 0, --phase3-lr > 0, --phase3-beta in [0, 1]")
        for name in ("phase1_task_lr", "phase2_arm_lr"):  # phase1_task_lr None: per task
            if getattr(args, name) is not None and not getattr(args, name) > 0:
                raise bc.BenchError(f"--{name.replace('_', '-')} must be > 0")
        n = sizes(args)
        want = {**n, "action_noise": args.action_noise, "phase3_lr": args.phase3_lr}
        if args.phase3_beta != 0.25:  # recorded when not the default (runs made before the option resume)
            want["phase3_beta"] = args.phase3_beta
        if not n["rounds1t"]:  # sizes of runs made before phase 1 went on per task
            del want["steps1t"], want["rounds1t"]
        else:
            want["phase1_task_lr"] = args.phase1_task_lr if args.phase1_task_lr else dict(PHASE1_TASK_LR)
        if not n["rounds2a"]:  # sizes of runs made before phase 2 had rounds of its own arms
            del want["rounds2a"]
        if not n["steps2agg"]:  # sizes of runs made before phase 2 ended in a retrain on the aggregate
            del want["steps2agg"]
        want["phase2_arm_lr"] = args.phase2_arm_lr
        bc.check_run_sizes(out, want)
    except bc.BenchError as exc:
        bc.fail(PROG, str(exc))
    try:
        table = run(args, conditions, n, out)
    except bc.BenchError as exc:
        bc.fail(PROG, str(exc), code=1)
    print(table)


def run(args, conditions: list[str], n: dict[str, int], out: Path) -> str:
    logs, data, runs, evals = out / "logs", out / "data", out / "runs", out / "eval"
    threads = bc.thread_flags(args.threads)
    workers = [f"--workers={args.workers}"]
    times = Times(out / "bench_times.json")
    loads: dict[str, list[float]] = {"start": bc.load_now()}

    # ----- phase 1: the legs -----
    t0 = time.monotonic()
    task1, opts1 = CONDITIONS[PHASE1][:2]
    d1 = data / "phase1"
    bc.record(task1, option_flags(opts1), n["demos1"], d1, logs / "record_phase1.log",
              workers=args.workers, extra=["--action-noise", str(args.action_noise)])
    d1_clean = data / "phase1_demos"  # the demos as recorded, before DAgger grows d1
    copy_dataset(d1, d1_clean)
    preset1 = bc.ROOT / "configs" / "train" / "walk_hierarchical_legs.yaml"
    bc.train(preset1, d1, task1, runs / "phase1_bc", logs / "train_phase1.log",
             [f"--steps={n['steps1']}", f"--save_freq={n['steps1']}", *threads])
    legs = dagger(
        runs / "phase1_bc", d1, task1, runs / "phase1_dagger", logs / "dagger_phase1.log",
        [f"--rounds={n['rounds1']}", f"--episodes={n['episodes1']}", f"--steps={n['dsteps1']}",
         f"--eval_episodes={n['round_eval']}", "--expert_actions=arms", *workers, *threads],
    )
    times.took("phase1_min", t0)
    loads["after_phase1"] = bc.load_now()

    # ----- phases 2 and 3, per condition (--jobs of them at once: each step is a subprocess) -----
    results: dict[str, dict[str, dict[str, Any]]] = {}
    lock = threading.Lock()

    def one(cond: str) -> None:
        by_row = run_condition(args, cond, n, out, legs, d1_clean, times, lock)
        with lock:
            results[cond] = by_row
            # each finished condition is in the table at once, in the order asked for
            write_table(out, {c: results[c] for c in conditions if c in results}, times, loads, n)

    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        # the longest condition first (walk_and_reach: phase 1 on its task is the longest step), so that with
        # --jobs 2 the shorter ones fill the other core meanwhile; the table keeps the order asked for
        futures = [pool.submit(one, cond) for cond in sorted(conditions, key=lambda c: c != "walk_and_reach")]
        # every condition runs to its end (a finished one is kept for a resume); then the first error
        errors = [f.exception() for f in futures]
    for exc in errors:
        if exc is not None:
            raise exc
    loads["end"] = bc.load_now()
    times.took("this_run_min", t0)
    bc.report([evals], out / "report", "Hierarchical humanoid controller", logs / "report.log")
    return write_table(out, {c: results[c] for c in conditions}, times, loads, n)


def run_condition(args, cond: str, n: dict[str, int], out: Path, legs: Path, d1_clean: Path, times: Times,
                  lock: threading.Lock) -> dict[str, dict[str, Any]]:
    """Phases 2 and 3 of one condition on the phase-1 ``legs`` and its evaluation rows (``lock`` guards
    ``times``, which conditions running at once share)."""
    logs, data, runs, evals = out / "logs", out / "data", out / "runs", out / "eval"
    threads = bc.thread_flags(args.threads)
    workers = [f"--workers={args.workers}"]
    preset2 = bc.ROOT / "configs" / "train" / "hierarchical_arms.yaml"
    task1 = CONDITIONS[PHASE1][0]

    def took(name: str, since: float) -> None:
        with lock:
            times.took(name, since)

    task, opts = CONDITIONS[cond][:2]
    t2 = time.monotonic()
    d2 = data / cond
    if cond == PHASE1:
        copy_dataset(d1_clean, d2)
    else:
        bc.record(task, option_flags(opts), n["demos2"], d2, logs / f"record_{cond}.log",
                  workers=args.workers)
        # its own entry: a resumed run that re-records must not stand in for the legs' rounds' time
        took(f"{cond}_record_min", t2)
        t2 = time.monotonic()
    cond_legs = legs
    if task != task1 and n["rounds1t"]:
        legs_lr = args.phase1_task_lr or PHASE1_TASK_LR[task]
        cond_legs = task_legs(cond, task, legs, d2, preset2, n, data, runs, logs, threads,
                              [*workers, f"--policy.optimizer_lr={legs_lr}"])
        took(f"{cond}_phase1_task_min", t2)
        t2 = time.monotonic()
    train_arms(preset2, d2, task, cond_legs, runs / f"{cond}_phase2_bc",
               logs / f"train_{cond}_phase2.log", n["steps2"], threads)
    arms_bc = dagger(
        runs / f"{cond}_phase2_bc", d2, task, runs / f"{cond}_phase2_dagger",
        logs / f"dagger_{cond}_phase2.log",
        ["--rounds=1", "--beta=0", f"--episodes={n['episodes2']}", f"--steps={n['dsteps2']}",
         f"--eval_episodes={n['round_eval']}", "--expert_actions=arms", *workers, *threads],
    )
    arms, offset = arms_bc, 1
    if n["rounds2a"]:
        # the learned arms act (with the expert's, beta 0.5 halving) on the frozen legs: the arms meet
        # their own deviations before phase 3; rounds 2.. of this dataset
        arms = dagger(
            arms_bc, d2, task, runs / f"{cond}_phase2_arms_dagger",
            logs / f"dagger_{cond}_phase2_arms.log",
            [f"--rounds={n['rounds2a']}", f"--round_offset={offset}", "--beta=0.5",
             f"--episodes={n['episodes2']}", f"--steps={n['dsteps2']}",
             f"--eval_episodes={n['round_eval']}", f"--policy.optimizer_lr={args.phase2_arm_lr}", *workers,
             *threads],
        )
        offset += n["rounds2a"]
    if n["steps2agg"]:
        arms = train_arms(preset2, d2, task, cond_legs, runs / f"{cond}_phase2_aggregate",
                          logs / f"train_{cond}_phase2_aggregate.log", n["steps2agg"], threads)
    took(f"{cond}_phase2_min", t2)
    t3 = time.monotonic()
    both = dagger(
        arms, d2, task, runs / f"{cond}_phase3_dagger", logs / f"dagger_{cond}_phase3.log",
        # phase 2's rounds come first in this dataset: phase 3's rounds continue after them (new seeds)
        [f"--rounds={n['rounds3']}", f"--round_offset={offset}", f"--beta={args.phase3_beta}",
         f"--episodes={n['episodes3']}", f"--steps={n['dsteps3']}", f"--eval_episodes={n['round_eval']}",
         "--policy.train_parts=all", f"--policy.optimizer_lr={args.phase3_lr}", *workers, *threads],
    )
    took(f"{cond}_phase3_min", t3)
    ev = evals / cond
    ep = n["eval"]
    by_row = {
        "expert": bc.evaluate_expert(task, opts, ev / "expert", logs / f"eval_{cond}_expert.log",
                                     episodes=ep),
        "phase1": bc.evaluate(arms_bc, ev / "phase1", logs / f"eval_{cond}_phase1.log", episodes=ep,
                              extra=["--expert_actions=arms", *threads]),
        "phase2": bc.evaluate(arms, ev / "phase2", logs / f"eval_{cond}_phase2.log", episodes=ep,
                              extra=threads),
        "phase3": bc.evaluate(both, ev / "phase3", logs / f"eval_{cond}_phase3.log", episodes=ep,
                              extra=threads),
    }
    val = {
        row: bc.evaluate(ckpt, out / "validation" / cond / row, logs / f"validation_{cond}_{row}.log",
                         episodes=ep, extra=[f"--seed_start={VALIDATION_SEED_START}", *threads])
        for row, ckpt in zip(CANDIDATES, (arms, both), strict=True)
    }
    chosen = choose(cond, val)
    by_row["final"] = {**by_row[chosen], "chosen": chosen,
                       "validation": {r: summary(cond, v) for r, v in val.items()}}
    return by_row


def train_arms(preset: Path, data: Path, task: str, legs: Path, run: Path, log: Path, steps: int,
               threads: list[str]) -> Path:
    """The arm policy trained from scratch on ``data`` as it is now, the legs of run ``legs`` frozen."""
    flags = [f"--task={task}", f"--policy.legs_from={legs}", f"--steps={steps}", f"--save_freq={steps}"]
    bc.train(preset, data, task, run, log, [*flags, *threads])
    return run


def task_legs(cond: str, task: str, legs: Path, demos: Path, preset: Path, n: dict[str, int], data: Path,
              runs: Path, logs: Path, threads: list[str], flags: list[str]) -> Path:
    """Phase 1 continued on ``task``: the phase-1 legs fine-tuned on the condition's demos, then DAgger rounds
    of the legs alone (the expert drives the arms and labels every state) on a copy of the demos, so the
    arms' phase-2 dataset stays the clean demos; ``flags`` go to those rounds (workers, the learning rate).
    The best round's run: its legs are the condition's. The rounds fine-tune at ``PHASE1_TASK_LR`` of the
    task (or --phase1-task-lr)."""
    d = data / f"{cond}_legs"
    copy_dataset(demos, d)
    bc.train(preset, d, task, runs / f"{cond}_phase1_bc", logs / f"train_{cond}_phase1.log",
             [f"--task={task}", f"--policy.legs_from={legs}", "--policy.train_parts=legs",
              f"--steps={n['steps1t']}", f"--save_freq={n['steps1t']}", *threads])
    return dagger(
        runs / f"{cond}_phase1_bc", d, task, runs / f"{cond}_phase1_dagger",
        logs / f"dagger_{cond}_phase1.log",
        [f"--rounds={n['rounds1t']}", f"--episodes={n['episodes1']}", f"--steps={n['dsteps1']}",
         f"--eval_episodes={n['round_eval']}", "--expert_actions=arms", *flags, *threads],
    )


def summary(cond: str, info: dict[str, Any]) -> dict[str, Any]:
    """Success, falls, tracking error and whether the condition's bar is met, from an eval_info."""
    falls, err = metric(info, "fallen"), metric(info, "tracking_error_mps")
    succ = float(info["overall"]["success_rate"])
    if cond == "walk_and_reach":
        ok = succ >= REACH_SUCCESS_BAR
    else:
        typ_err, typ_fall = CONDITIONS[cond][2:]
        ok = err is not None and falls is not None and err <= typ_err and falls <= typ_fall
    return {"success": succ, "falls": falls, "tracking_error_mps": err, "bar_met": ok}


def choose(cond: str, val: dict[str, dict[str, Any]]) -> str:
    """The candidate that does best on its validation episodes: success first on walk_and_reach, else the
    bar; then fewer falls, then less tracking error; a tie keeps the later phase."""

    def key(row: str) -> tuple:
        s = summary(cond, val[row])
        first = s["success"] if cond == "walk_and_reach" else float(s["bar_met"])
        return (first, -(s["falls"] or 0.0), -(s["tracking_error_mps"] or 0.0), CANDIDATES.index(row))

    return max(CANDIDATES, key=key)


def write_table(out: Path, results, times, loads, n) -> str:
    labels = {
        "expert": "scripted expert",
        "phase1": "phase 1: learned legs, expert arms",
        "phase2": "phase 2: learned legs (frozen) + learned arms",
        "phase3": "phase 3: both fine-tuned (DAgger)",
        "final": "final: {chosen} (chosen on validation seeds)",
    }
    rows, data = [], []
    for cond, by_row in results.items():
        task, opts, typ_err, typ_fall = CONDITIONS[cond]
        if cond == "walk_and_reach":
            bar = f"success >= {REACH_SUCCESS_BAR:.0%}"
        else:
            bar = f"<= {typ_err:.2f} m/s, <= {typ_fall:.0%} falls"
        for row in ROWS:
            info = by_row[row]
            s = summary(cond, info)
            ok = s["bar_met"] if row != "expert" else None
            err = s["tracking_error_mps"]
            label = labels[row].format(chosen=info.get("chosen", "").replace("phase", "phase "))
            rows.append([cond, label, bc.pct(s["falls"]), "-" if err is None else f"{err:.3f}",
                         bc.success_cell(info), bar, bc.verdict(ok)])
            extra = {k: info[k] for k in ("chosen", "validation") if k in info}
            data.append({"condition": cond, "task": task, "options": opts, "row": row, "falls": s["falls"],
                         "tracking_error_mps": err, "success": s["success"], "bar_met": ok,
                         "n_episodes": info["overall"]["n_episodes"], **extra})
    header = ["condition", "policy", "falls", "tracking error (m/s)", "success (95% CI)", "bar", "verdict"]
    table = bc.markdown_table(header, rows)
    timing = ", ".join(f"{k} {v:.1f}" for k, v in times.minutes.items())
    text = f"{table}\n\ntimes (min): {timing}\n"
    text += f"load at each phase's end (1/5/15 min, from the run that ran it): {json.dumps(times.loads)}\n"
    text += f"load of this run (1/5/15 min): {json.dumps(loads)}\n"
    text += f"sizes: {json.dumps(n)}\n"
    (out / "hierarchical.md").write_text(text)
    doc = {"rows": data, "times_min": times.minutes, "phase_load": times.loads, "load": loads, "sizes": n}
    (out / "hierarchical.json").write_text(json.dumps(doc, indent=1))
    return text


if __name__ == "__main__":
    main()
