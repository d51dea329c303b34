"""The closed_loop policy plugin: registration, history, training through lerobot, save/load, eval."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from history_policy_checks import assert_mean_std_processors, batch, features, fit

import bimanual.train
from bimanual.policies.closed_loop.configuration_closed_loop import ClosedLoopConfig

ROOT = Path(__file__).resolve().parents[2]
PRESET = ROOT / "configs" / "train" / "walk_closed_loop.yaml"
#: small sizes so that every check here runs in seconds on a CPU
TINY = ["--policy.hidden_dim=32", "--policy.n_layers=2", "--policy.n_obs_steps=3"]


@pytest.fixture(scope="module")
def walk_demos(tmp_path_factory) -> dict:
    """Two 40-step state-only walking demos recorded by the real recorder (~2 s)."""
    from bimanual.recorder import RecordConfig, record

    root = tmp_path_factory.mktemp("walk") / "local" / "walk_small"
    cfg = RecordConfig(
        task="walk",
        repo_id="local/walk_small",
        episodes=2,
        root=root,
        cameras=(),
        seed=20,
        keep_failed=True,
        task_options={"episode_steps": 40},
    )
    record(cfg, progress=False, log=lambda *_: None)
    return {"root": root, "repo_id": "local/walk_small"}


def make(**kwargs):
    from bimanual.policies.closed_loop.modeling_closed_loop import ClosedLoopPolicy

    torch.manual_seed(0)
    image = kwargs.pop("image", None)
    cfg = ClosedLoopConfig(device="cpu", hidden_dim=32, n_layers=2, **features(image=image), **kwargs)
    return ClosedLoopPolicy(cfg).eval()


def frames(n: int, batch: int = 2) -> list[dict[str, torch.Tensor]]:
    gen = torch.Generator().manual_seed(1)
    return [
        {
            "observation.state": torch.randn(batch, 5, generator=gen),
            "observation.environment_state": torch.randn(batch, 3, generator=gen),
        }
        for _ in range(n)
    ]


def stacked(obs: list[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    return {k: torch.stack([o[k] for o in obs], dim=1) for k in obs[0]}


def test_registered_with_lerobot_and_checks_its_config():
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class
    from lerobot.utils.import_utils import register_third_party_plugins

    register_third_party_plugins()
    assert PreTrainedConfig.get_choice_class("closed_loop") is ClosedLoopConfig
    assert get_policy_class("closed_loop").__name__ == "ClosedLoopPolicy"
    cfg = ClosedLoopConfig(device="cpu", **features())
    assert_mean_std_processors(cfg)
    assert cfg.observation_delta_indices == [-3, -2, -1, 0] and cfg.action_delta_indices == [0]
    for bad, match in (
        ({"n_obs_steps": 0}, "n_obs_steps"),
        ({"chunk_size": 2, "n_action_steps": 3}, "n_action_steps"),
        ({"chunk_size": 4, "n_action_steps": 2, "temporal_ensemble_coeff": 0.01}, "n_action_steps=1"),
        ({"backbone": "lstm"}, "backbone"),
        ({"loss": "huber"}, "loss"),
    ):
        with pytest.raises(ValueError, match=match):
            ClosedLoopConfig(device="cpu", **bad)


def test_select_action_keeps_the_history_across_steps_and_reset():
    policy = make(n_obs_steps=3)
    obs = frames(5)
    expect = [
        policy.predict_action_chunk(stacked([obs[0], obs[0], obs[0]]))[:, 0],  # the first frame fills it
        policy.predict_action_chunk(stacked([obs[0], obs[0], obs[1]]))[:, 0],
        policy.predict_action_chunk(stacked([obs[0], obs[1], obs[2]]))[:, 0],
        policy.predict_action_chunk(stacked([obs[1], obs[2], obs[3]]))[:, 0],  # the oldest drops out
    ]
    got = [policy.select_action(o) for o in obs[:4]]
    for g, e in zip(got, expect, strict=True):
        assert torch.allclose(g, e, atol=1e-6)
    assert not torch.allclose(got[0], got[3])
    policy.reset()
    assert torch.allclose(
        policy.select_action(obs[4]), policy.predict_action_chunk(stacked([obs[4]] * 3))[:, 0], atol=1e-6
    )
    # a different number of envs without a reset is an error, not a silent mix of histories
    with pytest.raises(ValueError, match="reset"):
        policy.select_action(frames(1, batch=3)[0])


def test_chunks_run_the_network_every_n_action_steps_and_ensemble_otherwise():
    policy = make(n_obs_steps=2, chunk_size=4, n_action_steps=2)
    calls = []
    inner = policy.predict_action_chunk
    policy.predict_action_chunk = lambda batch: calls.append(1) or inner(batch)
    obs = frames(4)
    chunk0 = inner(stacked([obs[0], obs[0]]))
    a0, a1, a2 = (policy.select_action(o) for o in obs[:3])
    assert len(calls) == 2  # steps 0 and 2
    assert torch.allclose(a0, chunk0[:, 0]) and torch.allclose(a1, chunk0[:, 1])
    # the history advanced while step 1's action came from the queue: step 2 saw frames 1 and 2
    assert torch.allclose(a2, inner(stacked([obs[1], obs[2]]))[:, 0])

    ens = make(n_obs_steps=2, chunk_size=4, n_action_steps=1, temporal_ensemble_coeff=0.0)
    c0 = ens.predict_action_chunk(stacked([obs[0], obs[0]]))
    c1 = ens.predict_action_chunk(stacked([obs[0], obs[1]]))
    ens.select_action(obs[0])
    # coefficient 0: the plain mean of every chunk's prediction for this step
    assert torch.allclose(ens.select_action(obs[1]), (c0[:, 1] + c1[:, 0]) / 2, atol=1e-6)


@pytest.mark.parametrize("backbone", ["mlp", "gru"])
def test_loss_decreases_on_a_fixed_batch(backbone):
    policy = make(backbone=backbone, n_obs_steps=3, chunk_size=2, n_action_steps=2).train()
    b = batch(n=16, t=3, chunk=2, seed=2)
    history = fit(policy, b, 50)
    losses = [loss for loss, _ in history]
    assert history[-1][1] == {"l1_loss": pytest.approx(losses[-1])}
    assert losses[-1] < 0.5 * losses[0]
    # padded steps do not count: a wrong target there leaves the loss unchanged
    b["action_is_pad"][:, 1] = True
    before = policy.forward(b)[0].item()
    b["action"][:, 1] += 100.0
    assert policy.forward(b)[0].item() == pytest.approx(before)


def test_camera_inputs_train_and_act():
    policy = make(image=(3, 32, 32), n_obs_steps=2, backbone="gru").train()
    batch = {
        "observation.state": torch.randn(2, 2, 5),
        "observation.environment_state": torch.randn(2, 2, 3),
        "observation.images.top": torch.randn(2, 2, 3, 32, 32),
        "action": torch.randn(2, 1, 4),
    }
    loss, _ = policy.forward(batch)
    loss.backward()
    assert policy.model.encoders["observation_images_top"].conv[0].weight.grad.abs().sum() > 0
    policy.eval()
    assert policy.select_action({k: v[:, 0] for k, v in batch.items() if k != "action"}).shape == (2, 4)


def test_save_pretrained_round_trip_gives_identical_actions(tmp_path):
    from bimanual.policies.closed_loop.modeling_closed_loop import ClosedLoopPolicy

    policy = make(backbone="gru", n_obs_steps=3, dropout=0.1)
    policy.save_pretrained(tmp_path / "ckpt")
    loaded = ClosedLoopPolicy.from_pretrained(tmp_path / "ckpt").eval()
    assert loaded.config.backbone == "gru" and loaded.config.n_obs_steps == 3
    for obs in frames(4):
        assert torch.equal(policy.select_action(obs), loaded.select_action(obs))


def test_stock_lerobot_train_then_bimanual_eval(walk_demos, tmp_path, cli):
    out = tmp_path / "train"
    res = cli.run(
        "lerobot-train",
        *cli.dataset_args(walk_demos),
        "--dataset.video_backend=pyav",
        "--policy.type=closed_loop",
        "--policy.device=cpu",
        "--policy.push_to_hub=false",
        *TINY,
        *cli.TWO_STEPS,
        "--batch_size=4",
        "--num_workers=0",
        f"--output_dir={out}",
        "--wandb.enable=false",
    )
    assert res.returncode == 0, res.stderr[-3000:]
    ckpt = out / "checkpoints" / "last" / "pretrained_model"
    cfg = json.loads((ckpt / "config.json").read_text())
    assert cfg["type"] == "closed_loop" and cfg["n_obs_steps"] == 3
    assert "l1_loss" in res.stderr or "loss" in res.stderr
    # the normalizer saved the environment state's stats too (lerobot's ACT mapping leaves ENV raw)
    stats = list(ckpt.glob("policy_preprocessor_step_*_normalizer_processor.safetensors"))
    from safetensors.torch import load_file

    assert any("observation.environment_state.mean" in load_file(p) for p in stats)

    from bimanual.evaluate import EvalConfig, evaluate

    info = evaluate(
        EvalConfig(
            policy_path=out,
            output_dir=tmp_path / "eval",
            task="walk",
            n_episodes=2,
            batch_size=2,
            episode_length=15,
            videos=0,
        ),
        progress=False,
    )
    assert info["policy"]["type"] == "closed_loop" and info["overall"]["n_episodes"] == 2
    assert "fallen" in info["overall"]["metrics"]
    assert info["latency_ms"]["per_chunk"]["n"] == 15  # one network call per step


@pytest.mark.skipif(
    "closed_loop" not in bimanual.train.POLICY_TYPES,
    reason="bimanual/train.py does not list closed_loop in POLICY_TYPES / policy_defaults yet",
)
def test_bimanual_train_with_the_walk_preset(walk_demos, tmp_path, cli):
    out = tmp_path / "run"
    res = cli.train_two_steps(PRESET, walk_demos, out, *TINY, batch_size=4)
    assert res.returncode == 0, res.stderr[-2500:]
    from bimanual.evaluate import load_policy

    policy, *_ = load_policy(out / "checkpoints" / "last" / "pretrained_model", "cpu", None)
    assert type(policy).__name__ == "ClosedLoopPolicy"
    assert policy.config.n_obs_steps == 3 and policy.config.chunk_size == 1
    assert json.loads((out / "bimanual_train.json").read_text())["policy_type"] == "closed_loop"


# ----- privileged values and the auxiliary estimator -----

#: environment_state value names of a tiny dataset: 2 proprio values, a 2-point noisy scan, its truth, depth
ENV_NAMES = ["vel_x", "vel_y", "scan_0", "scan_1", "scan_truth_0", "scan_truth_1", "depth_0_0"]


def make_aux(**kwargs):
    """A policy for the tiny dataset of ENV_NAMES, resolved the way lerobot's make_policy does it."""
    from lerobot.configs.types import FeatureType, PolicyFeature

    from bimanual.policies.closed_loop.modeling_closed_loop import ClosedLoopPolicy

    torch.manual_seed(0)
    feats = features(env=len(ENV_NAMES))
    cfg = ClosedLoopConfig(device="cpu", hidden_dim=32, n_layers=2, n_obs_steps=2, **feats, **kwargs)
    cfg.set_dataset_feature_metadata({"observation.environment_state": {"names": ENV_NAMES}})
    assert isinstance(cfg.env_state_feature, PolicyFeature) and cfg.env_state_feature.type is FeatureType.ENV
    return ClosedLoopPolicy(cfg)


def test_aux_estimator_loss_and_privileged_values_are_not_inputs():
    policy = make_aux(aux_target="scan_truth_", aux_loss_weight=2.0, env_state_exclude=["depth_", "absent_"])
    cfg = policy.config
    assert cfg.env_state_input_indices == [0, 1, 2, 3] and cfg.aux_target_indices == [4, 5]
    assert policy.model.net[0].in_features == 2 * (5 + 4)  # history 2 x (state 5 + 4 env values)
    gen = torch.Generator().manual_seed(3)
    batch = {
        "observation.state": torch.randn(8, 2, 5, generator=gen),
        "observation.environment_state": torch.randn(8, 2, len(ENV_NAMES), generator=gen),
        "action": torch.randn(8, 1, 4, generator=gen),
    }
    policy.train()
    loss, info = policy.forward(batch)
    # the total is the action loss plus the weighted MSE of the estimate to the current frame's truth
    assert set(info) == {"l1_loss", "aux_mse"}
    _, est = policy.model.forward_aux(policy._history(batch))
    want = torch.nn.functional.mse_loss(est, batch["observation.environment_state"][:, -1, 4:6]).item()
    assert info["aux_mse"] == pytest.approx(want, rel=1e-5)
    assert loss.item() == pytest.approx(info["l1_loss"] + 2.0 * want, rel=1e-5)
    loss.backward()
    assert policy.model.aux_head.weight.grad.abs().sum() > 0
    # the privileged truth and the depth value change neither the action nor the estimate
    policy.eval()
    changed = {k: v.clone() for k, v in batch.items()}
    changed["observation.environment_state"][..., 4:] += 10.0
    a0, e0 = policy.model.forward_aux(policy._history(batch))
    a1, e1 = policy.model.forward_aux(policy._history(changed))
    assert torch.equal(a0, a1) and torch.equal(e0, e1)
    changed["observation.environment_state"][..., 2] += 1.0  # the noisy scan is an input
    assert not torch.equal(a0, policy.model.forward_aux(policy._history(changed))[0])
    # select_action keeps the latest estimate for an evaluation of the estimator
    policy.reset()
    policy.select_action({k: v[:, -1] for k, v in batch.items() if k != "action"})
    assert policy.last_aux_estimate is not None and policy.last_aux_estimate.shape == (8, 2)


def test_aux_estimator_is_saved_and_old_configs_load_unchanged(tmp_path):
    from bimanual.policies.closed_loop.modeling_closed_loop import ClosedLoopPolicy

    policy = make_aux(aux_target="scan_truth_").eval()
    policy.save_pretrained(tmp_path / "aux")
    loaded = ClosedLoopPolicy.from_pretrained(tmp_path / "aux").eval()  # no dataset: indices from config
    assert loaded.config.aux_target_indices == [4, 5]
    obs = {
        "observation.state": torch.randn(3, 5),
        "observation.environment_state": torch.randn(3, len(ENV_NAMES)),
    }
    assert torch.equal(policy.select_action(obs), loaded.select_action(obs))
    # a checkpoint written before these options existed (its config.json lacks them) loads as the plain
    # network, with the same parameter names
    plain = make().eval()
    plain.save_pretrained(tmp_path / "old")
    cfg_path = tmp_path / "old" / "config.json"
    old = json.loads(cfg_path.read_text())
    for key in ("env_state_exclude", "aux_target", "aux_loss_weight", "env_state_input_indices",
                "aux_target_indices"):
        old.pop(key)
    cfg_path.write_text(json.dumps(old))
    reloaded = ClosedLoopPolicy.from_pretrained(tmp_path / "old").eval()
    assert reloaded.model.aux_head is None and reloaded.model.env_index is None
    assert set(reloaded.state_dict()) == set(plain.state_dict())
    o = frames(1)[0]
    assert torch.equal(plain.select_action(o), reloaded.select_action(o))


def test_aux_options_fail_clearly():
    with pytest.raises(ValueError, match="no observation.environment_state value name starts with 'nope_'"):
        make_aux(aux_target="nope_")
    with pytest.raises(ValueError, match="leave no observation.environment_state value"):
        make_aux(env_state_exclude=["vel_", "scan_", "depth_"])
    with pytest.raises(ValueError, match="unresolved"):
        make(aux_target="scan_truth_")  # no dataset names were given
    with pytest.raises(ValueError, match="aux_loss_weight"):
        ClosedLoopConfig(aux_loss_weight=-1.0)
