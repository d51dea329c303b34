"""The hierarchical controller: leg and arm parts that read and write their own names, phase-2 legs kept
exactly (``legs_from``, ``train_parts``), the expert driving an action group in evaluation and DAgger."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from bimanual.artifacts import Checkpoint, TaskSpec
from bimanual.recorder import record
from bimanual.train import TrainError, hierarchical_names, train

REPO = "me/reach"
STEPS = 30
TINY = ["--policy.leg_hidden_dim=32", "--policy.arm_hidden_dim=16", "--policy.leg_layers=2"]


@pytest.fixture(scope="module")
def start(tmp_path_factory, demo_config):
    """Two 30-step demos of walking with the arms reaching, and a leg policy trained on them (phase 1)."""
    base = tmp_path_factory.mktemp("hier")
    root = base / "ds"
    options = {"episode_steps": STEPS, "arm_task": "reach"}
    cfg = demo_config(root, task="walk", repo_id=REPO, episodes=2, task_options=options)
    record(cfg, progress=False, log=lambda *_: None)
    run = base / "legs"
    train(_train_args(root, run, "--policy.train_parts=legs", "--steps=5"))
    return {"base": base, "root": root, "legs": run}


def _train_args(root: Path, out: Path, *extra: str) -> list[str]:
    return [
        "--task=walk",
        "--policy.type=hierarchical",
        f"--dataset.repo_id={REPO}",
        f"--dataset.root={root}",
        f"--output_dir={out}",
        "--batch_size=8",
        "--log_freq=1",
        *TINY,
        *extra,
    ]


def _load(run: Path):
    from bimanual.policies.hierarchical.modeling_hierarchical import HierarchicalPolicy

    return HierarchicalPolicy.from_pretrained(str(Checkpoint.locate(run).model_dir)).eval()


def _weights(run: Path) -> dict[str, torch.Tensor]:
    return load_file(str(Checkpoint.locate(run).model_dir / "model.safetensors"))


def test_action_groups_split_the_robot():
    from sim_tasks.registry import EMBODIMENTS

    h1 = EMBODIMENTS.get("h1_2")()
    groups = h1.action_groups()
    names = h1.action_names
    assert sorted([*groups["legs"], *groups["arms"]]) == list(range(len(names)))
    assert {names[i] for i in groups["arms"]} >= {"left_hand", "right_elbow", "left_shoulder_pitch"}
    assert {names[i] for i in groups["legs"]} >= {"torso", "left_knee", "right_ankle_roll"}
    assert set(EMBODIMENTS.get("aloha")().action_groups()) == {"arms"}  # no legs


def test_the_names_come_from_the_task_and_the_robot(start):
    info = json.loads((start["root"] / "meta" / "info.json").read_text())
    names = hierarchical_names(TaskSpec.resolve("walk", None, {"arm_task": "reach"}), info)
    assert names["leg_action_names"][-1] == "torso" and len(names["leg_action_names"]) == 13
    assert "left_hand_target_x" in names["env_state_names"]
    assert "left_hand_target_x" not in names["leg_env_state_names"]  # a task extra: the arms' input
    assert "command_vx" in names["leg_env_state_names"]
    with pytest.raises(TrainError, match="needs a walking task"):
        hierarchical_names(TaskSpec.resolve("cube_transfer", None, {}), info)


def test_each_part_reads_and_writes_its_own_names(start):
    policy = _load(start["legs"])
    c = policy.config
    s, e = len(c.state_names), len(c.env_state_names)
    torch.manual_seed(0)
    batch = {"observation.state": torch.randn(3, s), "observation.environment_state": torch.randn(3, e)}
    act = policy.select_action(batch)
    assert act.shape == (3, len(c.action_names))
    legs = [c.action_names.index(n) for n in c.leg_action_names]
    arms = [i for i in range(len(c.action_names)) if i not in legs]
    # a hand target is the arm policy's input only: the legs' actions do not move
    moved = {k: v.clone() for k, v in batch.items()}
    moved["observation.environment_state"][:, c.env_state_names.index("left_hand_target_x")] += 5.0
    policy.reset()
    act2 = policy.select_action(moved)
    assert torch.equal(act[:, legs], act2[:, legs])
    assert not torch.allclose(act[:, arms], act2[:, arms])
    # the command is the legs' input
    moved["observation.environment_state"][:, c.env_state_names.index("command_vx")] += 5.0
    policy.reset()
    assert not torch.allclose(policy.select_action(moved)[:, legs], act2[:, legs])


def test_phase_two_keeps_the_legs_exactly_and_trains_the_arms(start):
    run = start["base"] / "arms"
    train(_train_args(start["root"], run, "--policy.train_parts=arms", f"--policy.legs_from={start['legs']}",
                      "--steps=3"))
    before, after = _weights(start["legs"]), _weights(run)
    legs = [k for k in before if k.startswith("legs.")]
    assert legs and all(torch.equal(before[k], after[k]) for k in legs)  # weights and normalization
    assert any(not torch.equal(before[k], after[k]) for k in before if k.startswith("arms.net"))
    cfg = json.loads((Checkpoint.locate(run).model_dir / "config.json").read_text())
    assert cfg["legs_from"] is None and cfg["legs_init_from"] == str(start["legs"].resolve())
    policy = _load(run)
    policy.config.train_parts = "arms"
    policy._freeze()
    trainable = {id(p) for p in policy.get_optim_params()}
    assert trainable and not any(id(p) in trainable for p in policy.legs.parameters())


def test_legs_of_another_shape_are_refused(start, tmp_path):
    with pytest.raises(TrainError, match="leg_hidden_dim differs"):
        train(_train_args(start["root"], tmp_path / "o", f"--policy.legs_from={start['legs']}", "--steps=1",
                          "--policy.leg_hidden_dim=8"))
    assert not (tmp_path / "o").exists()


def test_eval_with_the_expert_driving_the_arms(start, tmp_path):
    from bimanual.evaluate import EvalConfig, EvalError, evaluate

    def cfg(out: str, group: str) -> EvalConfig:
        return EvalConfig(policy_path=start["legs"], output_dir=tmp_path / out, n_episodes=1, batch_size=1,
                          videos=0, episode_length=10, expert_actions=group)

    info = evaluate(cfg("ok", "arms"), progress=False)
    assert info["policy"]["expert_actions"] == "arms"
    with pytest.raises(EvalError, match="no action group 'wings' .*arms, legs"):
        evaluate(cfg("bad", "wings"), progress=False)
    assert not (tmp_path / "bad").exists()


def test_dagger_rollout_executes_the_experts_arms(start):
    from bimanual.dagger import _build_worker, dagger_rollout
    from bimanual.evaluate import expert_action_index

    spec = TaskSpec.resolve("walk", None, {"arm_task": "reach", "episode_steps": 12})
    payload = {
        "task": "walk",
        "embodiment": spec.embodiment,
        "task_options": dict(spec.options),
        "model_dir": str(Checkpoint.locate(start["legs"]).model_dir),
        "device": "cpu",
        "cameras": [],
        "image_size": [],
    }
    state = _build_worker(payload)
    arms = [int(i) for i in expert_action_index(spec, "arms")]
    rollout, by_expert = dagger_rollout(state, 2_000_123, 0.0, 1, arms)
    executed, labels = np.stack(rollout.actions), np.stack(rollout.labels)
    legs = [i for i in range(executed.shape[1]) if i not in arms]
    assert by_expert == 0
    assert np.array_equal(executed[:, arms], labels[:, arms])  # the expert's arms
    assert not np.allclose(executed[:, legs], labels[:, legs])  # the (barely trained) learned legs


def test_dagger_fine_tunes_with_policy_overrides(start):
    from bimanual.dagger import DaggerConfig, run_dagger

    root = start["base"] / "ds_dagger"
    shutil.copytree(start["root"], root)
    out = start["base"] / "dagger"
    cfg = DaggerConfig(policy_path=start["legs"], repo_id=REPO, root=root, output_dir=out, rounds=1,
                       episodes=1, steps=2, eval_episodes=1, workers=1, expert_actions="arms",
                       policy_overrides={"train_parts": "all", "optimizer_lr": 1e-4})
    rows = run_dagger(cfg, progress=False, log=lambda *_: None)
    assert [r["round"] for r in rows] == [0, 1]
    tuned = json.loads((Checkpoint.locate(out / "round_1" / "train").model_dir / "config.json").read_text())
    assert tuned["train_parts"] == "all" and tuned["optimizer_lr"] == 1e-4
    assert json.loads((out / "round_1" / "eval_info.json").read_text())["policy"]["expert_actions"] == "arms"
