"""Defects of bimanual-train / bimanual-eval found as a new user (issues 12 and 17), each with its fix's test:
resume and train metadata, bad step counts, damaged datasets, a policy on another task, quiet output, the
resumed progress bar, the embodiment through train and eval, torch threads."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from bimanual.evaluate import EvalConfig, EvalError, evaluate, evaluate_expert
from bimanual.train import TrainError, build_config, train

BIN = Path(sys.executable).parent
ROOT = Path(__file__).resolve().parents[2]
PRESET = ROOT / "configs" / "train" / "cube_transfer_act.yaml"


def cli(script: str, args: list[str], timeout: int = 900) -> subprocess.CompletedProcess:
    return subprocess.run([str(BIN / script), *args], capture_output=True, text=True, timeout=timeout)


def dataset_args(ds) -> list[str]:
    return [f"--dataset.repo_id={ds['repo_id']}", f"--dataset.root={ds['root']}"]


def on(root: Path) -> list[str]:
    """Dataset flags for a copy of a dataset at ``root``."""
    return ["--dataset.repo_id=local/copy", f"--dataset.root={root}"]


@pytest.fixture(scope="module")
def run(recorded, tmp_path_factory, tiny_policy_args) -> dict:
    """A two-step state ACT training through the CLI, with its output."""
    out = tmp_path_factory.mktemp("defects") / "act"
    res = cli(
        "bimanual-train",
        [
            f"--config={PRESET}",
            *dataset_args(recorded),
            f"--output_dir={out}",
            "--steps=2",
            "--batch_size=2",
            "--save_freq=2",
            "--log_freq=1",
            *tiny_policy_args["act"],
        ],
    )
    assert res.returncode == 0, res.stderr[-2500:]
    return {"dir": out, "stderr": res.stderr}


def test_training_output_is_quiet(run):
    err = run["stderr"]
    # lerobot's ~135-line config dump only with --verbose; no progress-bar warning the project triggers
    assert "'output_dir':" not in err and "'policy':" not in err
    assert "Cannot enable progress bars" not in err
    assert len(err.splitlines()) < 40, err


def test_resume_after_a_kill_writes_the_train_meta_and_counts_the_runs_steps(run, tmp_path):
    resumed = tmp_path / "resumed"
    shutil.copytree(run["dir"], resumed, symlinks=True)
    # a run killed before its end had no bimanual_train.json in earlier versions
    (resumed / "bimanual_train.json").unlink()
    res = cli("bimanual-train", ["--resume", f"--output_dir={resumed}", "--steps=4", "--verbose"])
    assert res.returncode == 0, res.stderr[-2500:]
    # the copy is continued where it is (not in the directory its saved config names)
    assert (resumed / "checkpoints" / "000004" / "pretrained_model" / "model.safetensors").is_file()
    assert not (run["dir"] / "checkpoints" / "000004").exists()
    meta = json.loads((resumed / "bimanual_train.json").read_text())
    assert meta["task"] == "cube_transfer" and meta["task_options"] == {"episode_steps": 300}
    assert meta["steps"] == 4 and meta["embodiment"] == "aloha" and meta["train_time_s"] > 0
    # the bar shows the run's position: from 2/4 to 4/4, never "0/2"
    assert "2/4 [" in res.stderr and "4/4 [" in res.stderr and "0/2 [" not in res.stderr
    assert "'output_dir':" in res.stderr  # --verbose keeps lerobot's config dump
    # the loss log (the report's loss curve) goes on where the first run left it
    rows = [json.loads(line) for line in (resumed / "train_log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == [1, 2, 3, 4] and all(r["loss"] > 0 for r in rows)
    # eval without --task rebuilds the recorded variant
    info = evaluate(
        EvalConfig(
            policy_path=resumed, output_dir=tmp_path / "eval", n_episodes=1, videos=0, episode_length=5
        ),
        progress=False,
    )
    assert info["task"] == "cube_transfer" and info["task_options"] == {"episode_steps": 300}
    with pytest.raises(TrainError, match="already at step 4"):
        train(["--resume", f"--output_dir={resumed}", "--steps=3"])


def test_a_new_run_writes_its_train_meta_when_it_starts(recorded, tmp_path, tiny_policy_args, monkeypatch):
    from lerobot.scripts import lerobot_train

    def killed(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(lerobot_train, "update_policy", killed)
    out = tmp_path / "killed"
    with pytest.raises(KeyboardInterrupt):
        train(
            [f"--config={PRESET}", *dataset_args(recorded), f"--output_dir={out}", *tiny_policy_args["act"]]
        )
    meta = json.loads((out / "bimanual_train.json").read_text())
    assert meta["task"] == "cube_transfer" and meta["task_options"] == {"episode_steps": 300}
    assert meta["steps"] == yaml.safe_load(PRESET.read_text())["steps"] and meta["train_time_s"] > 0


@pytest.mark.parametrize("steps", ["0", "-5"])
def test_bad_step_counts_are_one_line_errors(recorded, tmp_path, steps):
    args = [f"--config={PRESET}", *dataset_args(recorded), f"--output_dir={tmp_path / 'o'}"]
    args.append(f"--steps={steps}")
    if steps == "0":
        res = cli("bimanual-train", args, timeout=300)
        assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1, res.stderr[-2000:]
        assert "--steps must be a positive integer, got 0" in res.stderr
    with pytest.raises(TrainError, match=f"--steps must be a positive integer, got {steps}"):
        build_config(args)
    assert not (tmp_path / "o").exists()


def test_a_damaged_dataset_is_a_one_line_error_naming_the_file(recorded, tmp_path):
    trunc = tmp_path / "trunc"
    shutil.copytree(recorded["root"], trunc)
    data = next((trunc / "data").rglob("*.parquet"))
    data.write_bytes(data.read_bytes()[:200])
    res = cli(
        "bimanual-train",
        [f"--config={PRESET}", *on(trunc), f"--output_dir={tmp_path / 'o'}"],
        timeout=300,
    )
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1, res.stderr[-2000:]
    assert str(data.relative_to(trunc)) in res.stderr and "damaged dataset" in res.stderr
    novideo = tmp_path / "novideo"
    shutil.copytree(recorded["root"], novideo)
    video = next((novideo / "videos").rglob("*.mp4"))
    video.unlink()
    with pytest.raises(TrainError, match=f"{video.relative_to(novideo)} is missing"):
        build_config([f"--config={PRESET}", *on(novideo), f"--output_dir={tmp_path / 'p'}"])


def test_a_policy_on_another_task_is_a_one_line_error_naming_both(run, tmp_path):
    res = cli(
        "bimanual-eval",
        [f"--policy.path={run['dir']}", "--task=towel_fold", f"--output_dir={tmp_path / 'e'}"],
        timeout=300,
    )
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1, res.stderr[-2000:]
    msg = res.stderr
    assert "'cube_transfer'" in msg and "'towel_fold'" in msg and "observation.environment_state" in msg
    assert "(3,)" in msg and not (tmp_path / "e" / "eval_info.json").exists()


def test_the_embodiment_travels_from_the_dataset_and_is_checked(recorded, run, tmp_path):
    args = [f"--config={PRESET}", *dataset_args(recorded)]
    _, meta = build_config([*args, f"--output_dir={tmp_path / 'a'}"])
    assert meta.task.embodiment == "aloha"
    # the recorder stores the embodiment with the dataset, so asking for another one names both
    with pytest.raises(TrainError, match="recorded with embodiment 'aloha', not 'h1_2'"):
        build_config([*args, "--embodiment=h1_2", f"--output_dir={tmp_path / 'b'}"])
    # a dataset whose record meta names its embodiment (as the recorder writes it): train takes it
    named = tmp_path / "named"
    shutil.copytree(recorded["root"], named)
    rec = named / "meta" / "bimanual_record.json"
    rec.write_text(json.dumps({**json.loads(rec.read_text()), "embodiment": "h1_2"}))
    with pytest.raises(TrainError, match="does not support embodiment 'h1_2'"):
        build_config([f"--config={PRESET}", *on(named), f"--output_dir={tmp_path / 'c'}"])
    with pytest.raises(EvalError, match="does not support embodiment 'h1_2'"):
        evaluate(EvalConfig(policy_path=run["dir"], output_dir=tmp_path / "e", embodiment="h1_2"))
    with pytest.raises(EvalError, match="does not support embodiment 'h1_2'"):
        evaluate_expert(
            EvalConfig(policy_path=None, task="cube_transfer", output_dir=tmp_path / "x", embodiment="h1_2"),
            progress=False,
        )


def test_threads_default_and_option(monkeypatch, tmp_path):
    import torch

    from bimanual import runtime

    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    for cores, want in ((1, 1), (2, 1), (4, 3), (64, 8)):
        monkeypatch.setattr(runtime, "physical_cores", lambda c=cores: c)
        assert runtime.default_threads() == want
    monkeypatch.setenv("OMP_NUM_THREADS", "2")
    assert runtime.default_threads() == 2
    before = torch.get_num_threads()
    try:
        assert runtime.set_torch_threads(1) == 1 and torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)
    with pytest.raises(ValueError, match="at least 1"):
        runtime.set_torch_threads(0)
    with pytest.raises(TrainError, match="--threads must be a positive integer"):
        train(["--threads=0", f"--output_dir={tmp_path}"])
    with pytest.raises(EvalError, match="--threads"):
        EvalConfig(policy_path=tmp_path, output_dir=tmp_path / "e", threads=0).validate()


def test_bad_overrides_are_one_line_errors(recorded, run, tmp_path, capsys):
    from bimanual.train import pipeline_config

    cfg, _ = build_config([f"--config={PRESET}", *dataset_args(recorded), f"--output_dir={tmp_path / 'o'}"])
    cfg["policy"]["dim_modell"] = 3
    with pytest.raises(TrainError, match="`dim_modell` are not valid for ACTConfig") as err:
        pipeline_config(cfg)
    assert "\n" not in str(err.value)
    with pytest.raises(TrainError, match="unrecognized arguments: --nonsense=3"):
        train(["--resume", f"--output_dir={run['dir']}", "--steps=8", "--nonsense=3"])
    assert "usage:" not in capsys.readouterr().err  # draccus's usage page is not printed
