"""Every registered task through the whole loop: record -> stock LeRobotDataset -> train -> eval -> report.

Tiny on purpose (one 20-step episode, two training steps of a compact ACT, one 10-step rollout): it
proves that a task's features, metrics and options travel through the toolkit, not that it learns.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from bimanual.evaluate import EvalConfig, evaluate
from bimanual.report import find_runs
from bimanual.train import train
from sim_tasks import TASKS
from sim_tasks.env import BimanualEnv


@pytest.mark.parametrize("task", TASKS.names())
def test_record_train_eval_report(task, tiny_dataset, tiny_policy_args, tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds_info = tiny_dataset(task)
    ds = LeRobotDataset(ds_info["repo_id"], root=ds_info["root"], video_backend="pyav")
    env = BimanualEnv(task, obs_type="state", render_mode=None)
    item = ds[5]
    assert item["observation.state"].shape == env.observation_space["agent_pos"].shape
    assert item["observation.environment_state"].shape == env.observation_space["environment_state"].shape
    assert item[f"observation.images.{ds_info['camera']}"].shape == (3, 64, 64)
    assert np.isfinite(item["observation.environment_state"].numpy()).all()

    run = train(
        [
            f"--config=configs/train/{task}_act.yaml",
            f"--dataset.repo_id={ds_info['repo_id']}",
            f"--dataset.root={ds_info['root']}",
            f"--output_dir={tmp_path / 'run'}",
            "--steps=2",
            "--batch_size=2",
            "--save_freq=2",
            "--log_freq=1",
            *tiny_policy_args["act"],
        ]
    )
    out = tmp_path / "eval"
    res = evaluate(
        EvalConfig(policy_path=run, output_dir=out, n_episodes=1, batch_size=1, videos=0, episode_length=10),
        progress=False,
    )
    assert res["task"] == task and res["task_options"] == {"episode_steps": 20}
    assert res["overall"]["n_episodes"] == 1 and res["episodes"][0]["steps"] == 10
    # the task's own metrics reach the eval result (success is reported separately)
    env.reset(seed=0)
    scalar = (bool, int, float, np.bool_, np.integer, np.floating)
    final_metrics = {
        k for k, v in env.task.evaluate(env.model, env.data).items() if isinstance(v, scalar)
    } - {"success"}
    assert final_metrics <= set(res["overall"]["metrics"]), final_metrics - set(res["overall"]["metrics"])
    (runs,) = find_runs([out])
    assert runs.task.startswith(task) and json.loads((out / "eval_info.json").read_text())["task"] == task
    env.close()
