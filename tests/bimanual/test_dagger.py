"""bimanual-dagger: a 1-round DAgger on cube_transfer (state only, tiny policy), resume, and bad input."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from bimanual.constants import DAGGER_ROUND, EPISODE_SEED, EVAL_SEED_START, VALIDATION_SEED_START
from bimanual.dagger import (
    LOCK_FILE,
    ROLLOUT_SEED_START,
    ROLLOUT_SEED_STRIDE,
    DaggerConfig,
    DaggerError,
    best_round,
    run_dagger,
)
from bimanual.recorder import RecordConfig, read_record_meta, record

STEPS = 30
REPO = "me/dagger"


@pytest.fixture(scope="module")
def start(tmp_path_factory, tiny_policy_args):
    """Two short expert demos and a tiny ACT trained on them for two steps."""
    from bimanual.train import train

    base = tmp_path_factory.mktemp("dagger")
    root = base / "ds"
    record(
        RecordConfig(
            task="cube_transfer",
            repo_id=REPO,
            episodes=2,
            root=root,
            workers=1,
            cameras=(),
            keep_failed=True,
            task_options={"episode_steps": STEPS},
        ),
        progress=False,
        log=lambda *_: None,
    )
    run = base / "run"
    train(
        [
            "--task=cube_transfer",
            "--policy.type=act",
            f"--dataset.repo_id={REPO}",
            f"--dataset.root={root}",
            f"--output_dir={run}",
            "--steps=2",
            "--batch_size=4",
            *tiny_policy_args["act"],
        ]
    )
    return {"base": base, "root": root, "run": run}


def _fresh_copy(start, name: str) -> Path:
    """A copy of the start dataset (each test grows its own)."""
    root = start["base"] / name
    shutil.copytree(start["root"], root)
    return root


def _cfg(start, root: Path, out: Path, **kw) -> DaggerConfig:
    base = dict(
        policy_path=start["run"],
        repo_id=REPO,
        root=root,
        output_dir=out,
        rounds=1,
        episodes=2,
        steps=2,
        eval_episodes=2,
        workers=1,
    )
    return DaggerConfig(**{**base, **kw})


def _column(root: Path, key: str) -> np.ndarray:
    files = sorted((root / "data").glob("chunk-*/file-*.parquet"))
    return np.concatenate([np.ravel(pq.read_table(f, columns=[key])[key].to_pylist()) for f in files])


def test_one_round_grows_the_dataset_and_writes_the_round(start):
    root = _fresh_copy(start, "ds_one")
    out = start["base"] / "out_one"
    rows = run_dagger(_cfg(start, root, out), progress=False, log=lambda *_: None)
    assert [r["round"] for r in rows] == [0, 1]
    first = ROLLOUT_SEED_START + ROLLOUT_SEED_STRIDE
    meta = read_record_meta(root)
    assert meta["episode_seeds"] == [0, 1, first, first + 1]
    assert meta["episode_dagger_round"] == [0, 0, 1, 1]
    assert meta["next_seed"] == 2  # rollout seeds do not move the recorder's next seed
    rounds, seeds = _column(root, DAGGER_ROUND), _column(root, EPISODE_SEED)
    assert len(rounds) == rows[1]["total_frames"] == 2 * STEPS + rows[1]["frames_added"]
    assert set(rounds[seeds < first]) == {0} and set(rounds[seeds >= first]) == {1}
    assert rows[1]["episodes_added"] == 2 and rows[1]["frames_added"] > 0
    assert rows[1]["beta"] == 0.5 and 0.0 < rows[1]["expert_share"] < 1.0
    for k in (0, 1):
        assert (out / f"round_{k}" / "eval_info.json").is_file()
        info = json.loads((out / f"round_{k}" / "eval_info.json").read_text())
        assert info["overall"]["n_episodes"] == 2 and ".tmp" not in json.dumps(info)
        assert [e["seed"] for e in info["episodes"]] == [EVAL_SEED_START, EVAL_SEED_START + 1]
    ckpt = Path(rows[1]["checkpoint"])
    assert (ckpt / "model.safetensors").is_file() and str(out / "round_1") in str(ckpt)
    assert json.loads((out / "dagger_rounds.json").read_text()) == rows
    table = (out / "dagger_rounds.md").read_text().splitlines()
    assert len(table) == 6 and table[3].startswith("| 1 | 0.5 | 2 |")
    best = json.loads((out / "dagger_best.json").read_text())
    assert best == {**best, **{k: best_round(rows)[k] for k in ("round", "checkpoint", "success", "falls")}}
    assert best["eval_seeds"] == "evaluation" and f"best: round {best['round']}" in table[5]
    assert not list(out.glob("*.tmp"))
    # bimanual-report shows each round's evaluation and the per-round table
    from bimanual.report import find_runs, write_report

    runs = find_runs([out])
    assert sorted(r.name for r in runs) == ["round_0", "round_1"]
    report = write_report(runs, start["base"] / "report_one")["md"].read_text()
    assert "## DAgger rounds" in report and table[3] in report


def test_interrupted_round_is_redone_without_appending_twice(start):
    root = _fresh_copy(start, "ds_resume")
    out = start["base"] / "out_resume"
    run_dagger(_cfg(start, root, out), progress=False, log=lambda *_: None)
    episodes = len(read_record_meta(root)["episode_seeds"])
    # a kill during round 1's training: the dataset holds its episodes, the round is still a temp dir
    (out / "round_1").rename(out / "round_1.tmp")
    (out / "round_1.tmp" / "round.json").unlink()
    said: list[str] = []
    rows = run_dagger(_cfg(start, root, out), progress=False, log=said.append)
    assert [r["round"] for r in rows] == [0, 1] and (out / "round_1" / "round.json").is_file()
    assert len(read_record_meta(root)["episode_seeds"]) == episodes  # no episode appended twice
    assert rows[1]["episodes_added"] == 2
    assert not any("round 0" in line for line in said)  # the complete round 0 was not redone
    # a rerun of a finished run does nothing
    again: list[str] = []
    assert run_dagger(_cfg(start, root, out), progress=False, log=again.append) == rows
    assert not any("rollouts" in line for line in again)


def test_a_second_run_in_the_same_output_dir_is_refused_while_the_first_holds_it(start, tmp_path):
    from bimanual.paths import exclusive_lock

    root = _fresh_copy(start, "ds_lock")
    out = tmp_path / "out"
    with exclusive_lock(out / LOCK_FILE, "held", RuntimeError):  # a run in flight (flock: per open file)
        _refused(_cfg(start, root, out), "another bimanual-dagger is running in")
        assert [p.name for p in out.iterdir()] == [LOCK_FILE]  # the second run wrote nothing
    # the lock goes with its holder: the next run goes ahead in the dir the first left with only its lock
    rows = run_dagger(_cfg(start, root, out), progress=False, log=lambda *_: None)
    assert [r["round"] for r in rows] == [0, 1]


def _refused(cfg: DaggerConfig, match: str) -> None:
    before = (Path(cfg.root) / "meta" / "bimanual_record.json").read_text()
    existed = Path(cfg.output_dir).exists()
    with pytest.raises(DaggerError, match=match) as err:
        run_dagger(cfg, progress=False, log=lambda *_: None)
    assert err.value.exit_code == 2 and "\n" not in str(err.value)
    assert Path(cfg.output_dir).exists() == existed
    assert (Path(cfg.root) / "meta" / "bimanual_record.json").read_text() == before


def test_bad_input_is_refused_and_nothing_is_written(start, monkeypatch, tmp_path):
    root = start["root"]
    _refused(_cfg(start, root, tmp_path / "o1", rounds=0), "--rounds must be an integer >= 1")
    _refused(_cfg(start, root, tmp_path / "o2", beta=1.5), "--beta must be a number in")
    # a dataset of another task than the checkpoint's
    other = tmp_path / "other_task"
    shutil.copytree(root, other)
    meta_path = other / "meta" / "bimanual_record.json"
    meta_path.write_text(json.dumps({**json.loads(meta_path.read_text()), "task": "towel_fold"}))
    _refused(_cfg(start, other, tmp_path / "o3"), "trained on task 'cube_transfer'.*'towel_fold'")
    # a dataset of other features
    feats = tmp_path / "other_features"
    shutil.copytree(root, feats)
    info_path = feats / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    info["features"]["action"]["shape"] = [7]
    info_path.write_text(json.dumps(info))
    _refused(_cfg(start, feats, tmp_path / "o4"), "has other features.*action")
    # an output dir under a file, and one that holds something else
    (tmp_path / "a_file").write_text("x")
    _refused(_cfg(start, root, tmp_path / "a_file" / "out"), "--output_dir")
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "notes.txt").write_text("mine")
    _refused(_cfg(start, root, tmp_path / "busy"), "holds no DAgger run")
    # an expert that cannot label states off its own plan
    from sim_tasks.experts.cube_transfer import CubeTransferExpert

    monkeypatch.setattr(CubeTransferExpert, "labels_any_state", False)
    _refused(_cfg(start, root, tmp_path / "o5"), "cannot label states")


def test_cli_one_line_error_exit_2(start, tmp_path):
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "bimanual.cli.dagger",
            f"--policy.path={start['run']}",
            f"--dataset.repo_id={REPO}",
            f"--dataset.root={start['root']}",
            "--rounds=0",
            f"--output_dir={tmp_path / 'out'}",
        ],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 2
    want = "bimanual-dagger: error: --rounds must be an integer >= 1, got 0"
    assert out.stderr.strip().splitlines() == [want]
    assert not (tmp_path / "out").exists()


def test_rollouts_run_as_ray_tasks(start):
    pytest.importorskip("ray")
    root = _fresh_copy(start, "ds_ray")
    out = start["base"] / "out_ray"
    rows = run_dagger(_cfg(start, root, out, executor="ray", workers=2), progress=False, log=lambda *_: None)
    first = ROLLOUT_SEED_START + ROLLOUT_SEED_STRIDE
    assert read_record_meta(root)["episode_seeds"] == [0, 1, first, first + 1]
    assert rows[1]["episodes_added"] == 2 and set(_column(root, DAGGER_ROUND)) == {0, 1}


def test_best_round_is_the_highest_success_then_fewer_falls_then_the_later_round():
    def row(k, success, falls):
        return {"round": k, "success": success, "falls": falls}

    assert best_round([row(0, 0.2, 0.5), row(1, 0.6, 0.1), row(2, 0.4, 0.0)])["round"] == 1
    assert best_round([row(0, 0.6, 0.3), row(1, 0.6, 0.1), row(2, 0.6, 0.2)])["round"] == 1
    assert best_round([row(0, 0.5, None), row(1, 0.5, None)])["round"] == 1


def test_rounds_evaluated_on_validation_seeds_for_choosing_one(start):
    root = _fresh_copy(start, "ds_val")
    out = start["base"] / "out_val"
    rows = run_dagger(_cfg(start, root, out, eval_seeds="validation"), progress=False, log=lambda *_: None)
    for k in (0, 1):
        info = json.loads((out / f"round_{k}" / "eval_info.json").read_text())
        assert [e["seed"] for e in info["episodes"]] == [VALIDATION_SEED_START, VALIDATION_SEED_START + 1]
    best = json.loads((out / "dagger_best.json").read_text())
    assert best["eval_seeds"] == "validation" and best["round"] == best_round(rows)["round"]
    assert "validation seeds" in (out / "dagger_rounds.md").read_text()
    # the same run with the other seeds is another run: refused, not resumed with mixed rows
    _refused(_cfg(start, root, out, rounds=2), "eval_seeds differ")
    with pytest.raises(DaggerError, match="--eval_seeds must be one of"):
        _cfg(start, root, start["base"] / "out_val2", eval_seeds="test").validate()


def test_round_offset_gives_a_second_run_new_rounds_and_seeds(tmp_path):
    cfg = DaggerConfig(policy_path=tmp_path, repo_id=REPO, root=tmp_path, output_dir=tmp_path, round_offset=1)
    assert cfg.data_round(1) == 2
    assert cfg.seeds_of(1)[0] == ROLLOUT_SEED_START + 2 * ROLLOUT_SEED_STRIDE
    with pytest.raises(DaggerError, match="--round_offset must be an integer >= 0"):
        DaggerConfig(policy_path=tmp_path, repo_id=REPO, root=tmp_path, output_dir=tmp_path,
                     round_offset=-1).validate()


def test_policy_overrides_read_numbers_as_numbers():
    """``--policy.optimizer_lr=1e-4`` is 1e-4 (YAML 1.1 alone reads it as a string), the same setting as
    0.0001 for a resumed run; words stay words."""
    from bimanual.cli.dagger import build_parser, policy_overrides

    got = policy_overrides(build_parser(), ["--policy.optimizer_lr=1e-4", "--policy.train_parts=all",
                                            "--policy.n_obs_steps=4"])
    assert got == {"optimizer_lr": 1e-4, "train_parts": "all", "n_obs_steps": 4}
    assert isinstance(got["optimizer_lr"], float)
