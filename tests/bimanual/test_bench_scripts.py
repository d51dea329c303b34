"""The policy benchmark scripts (scripts/bench_matrix.py, bench_seeds.py, bench_demos.py, bench_pixels.py,
bench_policies.py, bench_hierarchical.py, why_bc_falls.py): help, one-line errors, the matrix's cells and
tables from constructed results, and (slow) end-to-end smoke runs of the matrix and the pixel benchmark."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPTS = ROOT / "scripts"
BENCHES = (
    "bench_matrix.py",
    "bench_seeds.py",
    "bench_demos.py",
    "bench_pixels.py",
    "bench_policies.py",
    "bench_hierarchical.py",
    "why_bc_falls.py",
)


def run_script(name: str, *args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(SCRIPTS / name), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
    )


@pytest.fixture
def bench(monkeypatch):
    """The scripts as modules (run as scripts, they find bench_common beside them the same way)."""
    monkeypatch.syspath_prepend(str(SCRIPTS))
    import bench_common
    import bench_matrix
    import bench_seeds

    return bench_common, bench_matrix, bench_seeds


@pytest.mark.parametrize("name", BENCHES)
def test_help(name):
    res = run_script(name, "--help")
    assert res.returncode == 0, res.stderr
    assert "usage" in res.stdout.lower() and "--out" in res.stdout


@pytest.mark.parametrize(
    ("name", "args", "message"),
    [
        ("bench_matrix.py", ["--tasks", "cube,pour"], "unknown tasks cube"),
        (
            "bench_matrix.py",
            ["--policies", "act_sync", "--tasks", "pour"],
            "no training preset for pour/act_sync",
        ),
        ("bench_matrix.py", ["--eval-episodes", "0"], "--eval-episodes must be at least 1"),
        ("bench_seeds.py", ["--seeds", "1000"], "at least two different seeds"),
        ("bench_demos.py", ["--demos", "0,10"], "positive counts"),
        ("bench_demos.py", ["--task", "towel_fold"], "one task variant"),
        ("bench_pixels.py", ["--image-size", "16x16"], "at least 32x32"),
        ("bench_pixels.py", ["--task", "pour"], "no pixel preset"),
        ("bench_hierarchical.py", ["--conditions", "idle,dance"], "unknown conditions dance"),
        ("bench_hierarchical.py", ["--phase1-rounds", "0"], "--phase1-rounds must be at least 1"),
        ("bench_hierarchical.py", ["--phase1-task-rounds", "-1"], "--phase1-task-rounds must be >= 0"),
        ("bench_hierarchical.py", ["--phase2-arm-rounds", "-1"], "--phase2-arm-rounds must be >= 0"),
        ("bench_hierarchical.py", ["--phase2-final-steps", "-5"], "--phase2-final-steps must be >= 0"),
        ("bench_hierarchical.py", ["--jobs", "0"], "--jobs must be at least 1"),
        ("bench_hierarchical.py", ["--phase3-episodes", "0"], "--phase3-episodes must be at least 1"),
        ("bench_hierarchical.py", ["--round-eval-episodes", "0"], "--round-eval-episodes must be at least 1"),
        ("bench_hierarchical.py", ["--phase1-task-lr", "0"], "--phase1-task-lr must be > 0"),
        ("bench_hierarchical.py", ["--phase2-episodes", "0"], "--phase2-episodes must be at least 1"),
        ("bench_hierarchical.py", ["--phase2-arm-lr", "0"], "--phase2-arm-lr must be > 0"),
        ("why_bc_falls.py", ["--policy.path", "/nonexistent/run"], "no checkpoint"),
        ("bench_parkour.py", ["--teacher-params", '{"yaw_kp": 1}'], "needs --teacher-name"),
        ("bench_parkour.py", ["--teacher-params", '{"no": 1}', "--teacher-name", "t"], "bad teacher param"),
        ("bench_parkour.py", ["--teacher-params", "{bad", "--teacher-name", "t"], "is not JSON"),
    ],
)
def test_bad_input_is_one_line_exit_2(name, args, message, tmp_path):
    res = run_script(name, "--out", str(tmp_path / "out"), *args)
    assert res.returncode == 2, res.stderr
    assert message in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()  # nothing written for a refused request


def test_matrix_dry_run_lists_every_cell_with_its_task_options(tmp_path):
    res = run_script("bench_matrix.py", "--out", str(tmp_path), "--dry-run")
    assert res.returncode == 0, res.stderr
    lines = res.stdout.strip().splitlines()
    assert len(lines) == 12  # 6 task variants x ACT, Diffusion
    triangle = [ln for ln in lines if ln.startswith("towel_fold_triangle / diffusion")]
    assert len(triangle) == 1 and "--task towel_fold" in triangle[0] and "--fold-type triangle" in triangle[0]
    assert all("--eval-episodes 100" in ln and "--demos 50" in ln for ln in lines)
    quick = run_script(
        "bench_matrix.py", "--out", str(tmp_path / "q"), "--quick", "--tasks", "pour", "--dry-run"
    )
    assert "--steps 2" in quick.stdout and "--keep-failed --episode-steps 40" in quick.stdout


def _episodes(n_success: int, failure_tags: list[list[str]], metrics: dict | None = None) -> list[dict]:
    eps = [{"success": True, "failure_tags": [], "metrics": dict(metrics or {})} for _ in range(n_success)]
    eps += [{"success": False, "failure_tags": t, "metrics": dict(metrics or {})} for t in failure_tags]
    return eps


def _write_eval(path: Path, task: str, ptype: str, episodes: list[dict], p50=2.0, p95=3.0, train_s=600.0):
    from bimanual.evaluate import summarize

    info = {
        "task": task,
        "task_options": {},
        "policy": {"type": ptype, "path": None, "obs_mode": "state", "temporal_ensemble_coeff": None},
        "overall": summarize(episodes),
        "latency_ms": {
            "per_step": {"p50": 0.1, "p95": 0.2, "n": 1},
            "per_chunk": {"p50": p50, "p95": p95, "n": 9},
        },
        "train": {"train_time_s": train_s, "demos": 50, "steps": 20000} if ptype != "expert" else {},
        "episodes": [{"seed": 1_000_000 + i, "steps": 10, **e} for i, e in enumerate(episodes)],
        "videos": [],
    }
    path.mkdir(parents=True)
    (path / "eval_info.json").write_text(json.dumps(info))


def test_matrix_tables_from_constructed_results(bench, tmp_path):
    bc, bm, _ = bench
    out = tmp_path / "m"
    cube, pour = bc.VARIANTS["cube_transfer"], bc.VARIANTS["pour"]
    cells = [bm.Cell(cube, "act", out), bm.Cell(cube, "diffusion", out), bm.Cell(pour, "act", out)]
    # cube ACT: 96/100, lower bound 90.2% >= 85% (met); 4 failures: 2 slips, 1 slip + collision, 1 untagged
    fails = [["grasp_slip"], ["grasp_slip"], ["contact_collision", "grasp_slip"], []]
    _write_eval(
        out / "cube_transfer" / "eval_act", "cube_transfer", "act", _episodes(96, fails), p50=7.5, p95=9.0
    )
    _write_eval(
        out / "cube_transfer" / "latency_act", "cube_transfer", "act", _episodes(3, []), p50=7.5, p95=9.0
    )
    # cube Diffusion: 85/100, lower bound 76.7% < 82% (not met); p95 31 ms > 25 (not met)
    _write_eval(
        out / "cube_transfer" / "eval_diffusion",
        "cube_transfer",
        "diffusion",
        _episodes(85, [["grasp_slip"]] * 15),
    )
    _write_eval(
        out / "cube_transfer" / "latency_diffusion",
        "cube_transfer",
        "diffusion",
        _episodes(3, []),
        p50=24.0,
        p95=31.0,
    )
    _write_eval(out / "cube_transfer" / "eval_expert", "cube_transfer", "expert", _episodes(100, []))
    pour_metrics = {"accuracy": 0.9, "spilled_ml": 4.0, "cup_dropped": 0.0}
    _write_eval(
        out / "pour" / "eval_act", "pour", "act", _episodes(9, [["overshoot"]], pour_metrics), train_s=3600
    )
    cells[0].state_file.write_text(json.dumps({"load_start": [1.5, 1, 1], "load_end": [2.25, 1, 1]}))

    rows = {(r[0], r[1]): r for r in bm.success_rows(cells)}
    assert rows[("cube_transfer", "expert")][2].startswith("100.0%")
    act = dict(zip(bm.SUCCESS_HEADER, rows[("cube_transfer", "act")], strict=True))
    assert act["success (95% CI)"] == "96.0% (90.2-98.4%)" and act["typical"] == "85%"
    assert act["success bar"] == "met" and act["latency"] == "met" and act["load start / end"] == "1.5 / 2.2"
    assert act["train min"] == "10.0" and act["<= 45 min"] == "met" and act["demos / steps"] == "50 / 20000"
    dp = dict(zip(bm.SUCCESS_HEADER, rows[("cube_transfer", "diffusion")], strict=True))
    assert dp["success bar"] == "NOT met" and dp["latency bar"] == "p95 <= 25" and dp["latency"] == "NOT met"
    pour_act = dict(zip(bm.SUCCESS_HEADER, rows[("pour", "act")], strict=True))
    assert pour_act["<= 45 min"] == "NOT met" and pour_act["chunk ms p50 / p95 (batch 1)"] == "-"

    header, frows = bm.failure_rows(cells)
    assert frows[0][:3] == ["product typical", "-", "-"] and frows[0][3] == "30%"
    f_act = dict(zip(header, next(r for r in frows if r[:2] == ["cube_transfer", "act"]), strict=True))
    # each failed episode counts once, split over its tags: slip 2.5/4, collision 0.5/4, untagged 1/4
    assert (
        f_act["failed episodes"] == "4"
        and f_act["grasp_slip"] == "62%"
        and f_act["contact_collision"] == "12%"
    )
    assert f_act["other"] == "25%" and f_act["temporal_desync"] == "0%"
    assert next(r for r in frows if r[:2] == ["cube_transfer", "expert"])[2] == "0"

    metrics = {name: (h, r) for name, h, r in bm.metric_rows(cells)}
    pour_header, pour_rows = metrics["pour"]
    assert pour_header[:3] == ["policy", "accuracy", "in_cup_ml"] and pour_rows == [
        ["act", "0.9", "-", "4", "-", "0", "-"]
    ]
    text = bm.summarize(cells, out, {"demos": 50, "steps": None, "eval_episodes": 100, "quick": False}, None)
    assert "untagged (1.0 episodes)" in text and "## pour: episode means" in text


def test_failure_shares_add_up_to_one(bench):
    bc, _, _ = bench
    info = {"episodes": _episodes(5, [["grasp_slip", "overshoot"], ["physics_unstable"], [], ["overshoot"]])}
    shares, failed = bc.failure_shares(info)
    assert failed == 4 and sum(shares.values()) == pytest.approx(1.0)
    assert shares == pytest.approx(
        {"grasp_slip": 0.125, "overshoot": 0.375, "physics_unstable": 0.25, "untagged": 0.25}
    )
    assert bc.failure_shares({"episodes": _episodes(3, [])}) == ({}, 0)


def test_matrix_refuses_an_output_dir_of_other_sizes(bench, tmp_path):
    _, bm, _ = bench
    cell_dir = tmp_path / "cube_transfer"
    cell_dir.mkdir()
    sizes = {"demos": 10, "steps": None, "eval_episodes": 100, "quick": False}
    (cell_dir / "cell_act.json").write_text(json.dumps({"sizes": sizes}))
    with pytest.raises(SystemExit) as exc:
        bm.main(["--out", str(tmp_path), "--tasks", "cube_transfer", "--policies", "act", "--dry-run"])
    assert exc.value.code == 2
    assert (
        bm.main(
            [
                "--out",
                str(tmp_path),
                "--tasks",
                "cube_transfer",
                "--policies",
                "act",
                "--demos",
                "10",
                "--dry-run",
            ]
        )
        == 0
    )


@pytest.mark.parametrize(
    ("act", "sync", "holds", "why"),
    [
        ([0.90, 0.92, 0.91], [0.95, 0.96, 0.93], True, "every act_sync seed beats every ACT seed"),
        ([0.90, 0.95, 0.91], [0.94, 0.96, 0.93], False, "ranges overlap"),
        ([0.99, 0.98, 0.99], [0.95, 0.90, 0.93], False, "every ACT seed beats every act_sync seed"),
    ],
)
def test_seeds_verdict(bench, act, sync, holds, why):
    _, _, bs = bench
    ok, line = bs.verdict({"act": act, "act_sync": sync})
    assert ok is holds and why in line


def test_seeds_summary_says_whether_to_keep_the_claim(bench):
    _, _, bs = bench

    def runs(rates):
        return {
            s: {"overall": {"success_rate": r}, "train_time_s": 60.0}
            for s, r in zip((1, 2), rates, strict=True)
        }

    results = {
        "cube_transfer": {"act": runs([0.9, 0.91]), "act_sync": runs([0.95, 0.97])},
        "pour": {"act": runs([0.8, 0.9]), "act_sync": runs([0.85, 0.86])},
    }
    text, verdicts = bs.summarize(results, [1, 2], 50, None, 100)
    assert verdicts["cube_transfer"].startswith("holds") and not verdicts["pour"].startswith("holds")
    assert "on cube_transfer only" in text and "| 95.0%" in text


@pytest.mark.slow
def test_matrix_quick_one_cell_end_to_end(tmp_path):
    """cube_transfer ACT: 2 demos of 40 steps, 2 training steps, 2 evaluation episodes, then the report."""
    out = tmp_path / "m"
    one_cell = ("bench_matrix.py", "--quick", "--tasks", "cube_transfer", "--policies", "act")
    one_cell += ("--out", str(out))
    res = run_script(*one_cell, timeout=900)
    assert res.returncode == 0, res.stdout + res.stderr
    info = json.loads((out / "cube_transfer" / "eval_act" / "eval_info.json").read_text())
    assert (
        info["overall"]["n_episodes"] == 2 and info["train"]["steps"] == 2 and info["seeds"][0] == 1_000_000
    )
    assert (out / "cube_transfer" / "latency_act" / "eval_info.json").is_file()
    report = (out / "report" / "report.md").read_text()
    assert "eval_act" in report and "eval_expert" in report
    state = json.loads((out / "cube_transfer" / "cell_act.json").read_text())
    assert state["status"] == "done" and len(state["load_start"]) == 3
    assert "| cube_transfer | act " in (out / "matrix.md").read_text().replace("  ", " ")
    # resumed: the finished cell is skipped
    again = run_script(*one_cell, timeout=300)
    assert again.returncode == 0 and "1 done before" in again.stdout


@pytest.mark.slow
@pytest.mark.parametrize("policy", ["act", "diffusion"])
def test_pixels_smoke_end_to_end(policy, tmp_path):
    out = tmp_path / "p"
    res = run_script("bench_pixels.py", "--smoke", "--policy", policy, "--out", str(out), timeout=900)
    assert res.returncode == 0, res.stdout + res.stderr
    result = json.loads((out / "pixels.json").read_text())
    assert result["image_size"] == [64, 64] and result["device"] == "cpu"
    assert result["cameras"] == ["top", "left_wrist", "right_wrist"]
    info = json.loads((out / "eval" / "eval_info.json").read_text())
    assert info["policy"]["obs_mode"] == "pixels" and info["overall"]["n_episodes"] == 2
    assert (out / "report" / "report.md").is_file()


def test_hierarchical_times_keep_each_phase_and_its_load_across_a_resume(monkeypatch, tmp_path):
    """A phase a rerun skips keeps the minutes and the load of the run that ran it (the table reports the
    load a phase ran under, not the resumed run's)."""
    monkeypatch.syspath_prepend(str(SCRIPTS))
    import time

    import bench_common
    import bench_hierarchical

    monkeypatch.setattr(bench_common, "load_now", lambda: [2.5, 2.0, 1.5])
    first = bench_hierarchical.Times(tmp_path / "bench_times.json")
    first.took("phase1_min", time.monotonic() - 600)  # ran: 10 min at load 2.5
    monkeypatch.setattr(bench_common, "load_now", lambda: [0.1, 0.1, 0.1])
    again = bench_hierarchical.Times(tmp_path / "bench_times.json")
    again.took("phase1_min", time.monotonic())  # skipped on the rerun: took no time
    again.took("idle_phase2_min", time.monotonic() - 120)  # ran now
    reread = bench_hierarchical.Times(tmp_path / "bench_times.json")
    assert reread.minutes["phase1_min"] == pytest.approx(10.0, abs=0.05)
    assert reread.loads == {"phase1_min": [2.5, 2.0, 1.5], "idle_phase2_min": [0.1, 0.1, 0.1]}


def _hier_info(success: float, falls: float, err: float) -> dict:
    return {"overall": {"success_rate": success, "n_episodes": 50, "success_ci95": [0.0, 1.0], "n_success": 0,
                        "metrics": {"fallen": falls, "tracking_error_mps": err}}}


def test_hierarchical_final_controller_is_the_better_checkpoint_on_validation(monkeypatch):
    monkeypatch.syspath_prepend(str(SCRIPTS))
    import bench_hierarchical as bh

    # walk_and_reach: success decides, whatever the falls
    val = {"phase2": _hier_info(0.82, 0.10, 0.05), "phase3": _hier_info(0.78, 0.02, 0.04)}
    assert bh.choose("walk_and_reach", val) == "phase2"
    # idle: the bar (<= 2% falls, <= 0.08 m/s) first, then falls, then the tracking error
    val = {"phase2": _hier_info(0.98, 0.02, 0.07), "phase3": _hier_info(0.90, 0.10, 0.05)}
    assert bh.choose("idle", val) == "phase2"
    val = {"phase2": _hier_info(0.96, 0.04, 0.05), "phase3": _hier_info(0.94, 0.06, 0.04)}
    assert bh.choose("idle", val) == "phase2"  # neither meets it: fewer falls
    val = {"phase2": _hier_info(1.0, 0.0, 0.05), "phase3": _hier_info(1.0, 0.0, 0.05)}
    assert bh.choose("reach", val) == "phase3"  # a tie keeps the later phase
    assert bh.summary("carry5", _hier_info(0.9, 0.10, 0.2))["bar_met"]  # <= 15%, <= 0.22 m/s


def test_a_training_killed_part_way_is_not_taken_as_finished(monkeypatch, tmp_path):
    """bimanual-train writes its metadata when training starts: a resumed benchmark must look at the last
    checkpoint's step, or it would build on a half-trained (or missing) checkpoint."""
    monkeypatch.syspath_prepend(str(SCRIPTS))
    import bench_common

    run = tmp_path / "run"
    run.mkdir()
    (run / "bimanual_train.json").write_text(json.dumps({"steps": 1500}))
    assert not bench_common.train_finished(run)  # killed before its first checkpoint
    state = run / "checkpoints" / "last" / "training_state"
    state.mkdir(parents=True)
    (state / "training_step.json").write_text(json.dumps({"step": 1000}))
    assert not bench_common.train_finished(run)  # killed after the step-1000 checkpoint
    (state / "training_step.json").write_text(json.dumps({"step": 1500}))
    assert bench_common.train_finished(run)
