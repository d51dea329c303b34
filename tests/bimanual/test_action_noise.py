"""bimanual-record --action-noise (DART): the env executes noisy expert actions, the dataset keeps the
clean labels."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest

from bimanual.constants import ACTION, DAGGER_ROUND, EPISODE_SEED
from bimanual.record_worker import expert_rollout, write_episode_shard
from bimanual.recorder import RecordConfig, RecordError, read_record_meta, record

SHORT = {"episode_steps": 40}


@pytest.fixture(scope="module")
def env():
    from sim_tasks.env import BimanualEnv

    e = BimanualEnv("cube_transfer", obs_type="state", task_options=SHORT)
    yield e
    e.close()


def _expert():
    from sim_tasks.registry import expert_for

    return expert_for("cube_transfer", "aloha")


def test_noisy_rollout_executes_noise_and_labels_the_clean_expert_action(env):
    r = expert_rollout(env, _expert(), 5, 0.0, action_noise=0.05)
    executed, labels = np.array(r.actions), np.array(r.label_actions)
    assert executed.shape == labels.shape == (40, 14)
    gap = np.abs(executed - labels)
    assert gap.max() > 0.02  # noise was executed
    # a joint moved by sigma = 0.05 rad; a gripper (index 6) by 0.3 * 0.05 (its documented scale)
    assert 0.03 < gap[:, 0].std() < 0.08
    assert gap[:, 6].max() < 0.1 and gap[:, 6].std() < 0.03
    # the labels are what the expert asks for in the states the noisy actions led to
    obs, _ = env.reset(seed=5)
    expert = _expert()(env)
    expert.reset(env.np_random)
    for step in range(40):
        np.testing.assert_array_equal(expert.act(obs), labels[step])
        obs, *_ = env.step(executed[step])
    # no noise: executed = labels
    clean = expert_rollout(env, _expert(), 5, 0.0)
    np.testing.assert_array_equal(np.array(clean.actions), np.array(clean.label_actions))


def test_same_seed_same_noisy_episode(env):
    a = expert_rollout(env, _expert(), 7, 0.0, action_noise=0.05)
    b = expert_rollout(env, _expert(), 7, 0.0, action_noise=0.05)
    c = expert_rollout(env, _expert(), 8, 0.0, action_noise=0.05)
    np.testing.assert_array_equal(np.array(a.actions), np.array(b.actions))
    np.testing.assert_array_equal(np.array(a.label_actions), np.array(b.label_actions))
    noise_a = np.array(a.actions) - np.array(a.label_actions)
    noise_c = np.array(c.actions) - np.array(c.label_actions)
    assert not np.allclose(noise_a, noise_c)


def test_shard_records_labels_and_replays_executed_actions(env, tmp_path):
    r = expert_rollout(env, _expert(), 5, 0.0, action_noise=0.05)
    shard = tmp_path / "run-0000005"
    meta = {"task": "cube_transfer", "embodiment": "aloha", "task_options": SHORT}
    assert write_episode_shard(env, r, "me/shard", shard, "h264", meta) == 40
    table = pq.read_table(next(shard.glob("data/*/*.parquet"))).to_pydict()
    np.testing.assert_array_equal(np.array(table[ACTION], dtype=np.float32), np.array(r.label_actions))
    assert not np.allclose(np.array(table[ACTION]), np.array(r.actions))
    assert set(np.ravel(table[DAGGER_ROUND])) == {0} and set(np.ravel(table[EPISODE_SEED])) == {5}
    rec = read_record_meta(shard)
    assert rec["episode_action_noise"] == [0.05] and rec["episode_dagger_round"] == [0]


def test_record_writes_action_noise_into_the_meta(tmp_path):
    root = tmp_path / "ds"
    kw = dict(task="cube_transfer", repo_id="me/noise", root=root, workers=1, cameras=(), keep_failed=True)
    record(RecordConfig(episodes=1, task_options=SHORT, action_noise=0.04, **kw), progress=False)
    # appending with another sigma is allowed (as for --noise); each episode keeps its own
    record(RecordConfig(episodes=1, task_options=SHORT, **kw), progress=False)
    meta = read_record_meta(root)
    assert meta["episode_seeds"] == [0, 1] and meta["episode_action_noise"] == [0.04, 0.0]
    assert meta["episode_dagger_round"] == [0, 0]
    info = json.loads((root / "meta" / "info.json").read_text())
    assert DAGGER_ROUND in info["features"]


@pytest.mark.parametrize("sigma", [-0.1, float("nan"), float("inf")])
def test_bad_action_noise_is_refused(tmp_path, sigma):
    cfg = RecordConfig(
        task="cube_transfer", repo_id="me/bad", episodes=1, root=tmp_path / "ds", action_noise=sigma
    )
    with pytest.raises(RecordError, match="--action-noise must be a finite number >= 0"):
        record(cfg, progress=False)
    assert not (tmp_path / "ds").exists()


def test_cli_refuses_bad_action_noise_with_one_line(tmp_path):
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "bimanual.cli.record",
            "--task",
            "cube_transfer",
            "--episodes",
            "1",
            "--root",
            str(tmp_path / "ds"),
            "--action-noise",
            "-1",
        ],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 2
    assert out.stderr.strip().splitlines() == [
        "bimanual-record: error: --action-noise must be a finite number >= 0, got -1.0"
    ]
    assert not (tmp_path / "ds").exists()


def test_humanoid_expert_takes_action_noise_but_not_waypoint_noise():
    from bimanual.recorder import probe_features

    base = dict(task="walk", repo_id="me/walk", episodes=1, cameras=(), embodiment="h1_2")
    assert DAGGER_ROUND in probe_features(RecordConfig(action_noise=0.03, **base))
    with pytest.raises(RecordError, match="no waypoint noise"):
        probe_features(RecordConfig(noise_m=0.01, **base))
