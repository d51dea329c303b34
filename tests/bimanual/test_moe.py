"""The moe policy plugin: registration, shapes, the balancing term, top-k routing, save/load, sizes,
gate use per terrain, and training through bimanual-train / lerobot-train."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from history_policy_checks import assert_mean_std_processors, batch, features, fit

from bimanual.policies.moe.configuration_moe import MoEConfig

ROOT = Path(__file__).resolve().parents[2]
MOE_PRESET = ROOT / "configs" / "train" / "parkour_moe.yaml"
MLP_PRESET = ROOT / "configs" / "train" / "parkour_mlp_equal.yaml"
#: small sizes so that a training run here takes seconds
TINY = [
    "--policy.backbone_dim=16",
    "--policy.expert_hidden_dim=16",
    "--policy.gate_hidden_dim=8",
    "--policy.n_obs_steps=2",
]


def make(feat: dict | None = None, **kwargs):
    from bimanual.policies.moe.modeling_moe import MoEPolicy

    torch.manual_seed(0)
    sizes = {"backbone_dim": 32, "expert_hidden_dim": 16, "gate_hidden_dim": 8, **kwargs}
    return MoEPolicy(MoEConfig(device="cpu", **(feat or features()), **sizes)).eval()


def test_registered_with_lerobot_and_checks_its_config():
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class

    import bimanual.train

    assert PreTrainedConfig.get_choice_class("moe") is MoEConfig
    assert get_policy_class("moe").__name__ == "MoEPolicy"
    assert "moe" in bimanual.train.POLICY_TYPES
    cfg = MoEConfig(device="cpu", **features())
    assert_mean_std_processors(cfg)
    assert cfg.expert_names == ["walk", "jump", "climb", "land"] and cfg.active_experts == 4
    assert MoEConfig(device="cpu", n_experts=3).expert_names == ["expert0", "expert1", "expert2"]
    assert MoEConfig(device="cpu", top_k=2).active_experts == 2
    for bad, match in (
        ({"n_experts": 1}, "n_experts"),
        ({"top_k": 0}, "top_k"),
        ({"top_k": 5}, "top_k"),
        ({"n_experts": 2, "expert_names": ["a", "b", "c"]}, "expert_names"),
        ({"n_experts": 2, "expert_names": ["a", "a"]}, "distinct"),
        ({"balance_loss": "aux"}, "balance_loss"),
        ({"balance_weight": -1.0}, "balance_weight"),
        ({"backbone": "lstm"}, "backbone"),
        ({"chunk_size": 2, "n_action_steps": 3}, "n_action_steps"),
    ):
        with pytest.raises(ValueError, match=match):
            MoEConfig(device="cpu", **bad)


@pytest.mark.parametrize(("backbone", "top_k"), [("mlp", None), ("mlp", 2), ("gru", 1)])
def test_forward_backward_shapes_and_the_logged_gate(backbone, top_k):
    policy = make(backbone=backbone, top_k=top_k, chunk_size=2, n_action_steps=2, balance_weight=0.1,
                  sharpness_weight=0.05).train()
    b = batch(chunk=2)
    loss, info = policy.forward(b)
    loss.backward()
    names = policy.config.expert_names
    assert set(info) == {"l1_loss", "balance_loss", "gate_entropy", "gate_sample_entropy",
                         *(f"gate_{n}" for n in names)}
    assert sum(info[f"gate_{n}"] for n in names) == pytest.approx(1.0, abs=1e-5)
    assert 0 < info["gate_entropy"] <= math.log(4) + 1e-6
    # the total is the action loss plus the documented weights times the two gate terms
    assert loss.item() == pytest.approx(
        info["l1_loss"] + 0.1 * info["balance_loss"] + 0.05 * info["gate_sample_entropy"], rel=1e-5
    )
    gate_grad = sum(p.grad.abs().sum() for p in policy.model.gate.parameters())
    assert gate_grad > 0
    policy.eval()
    actions, probs, weights = policy.model(policy._history(b))
    assert actions.shape == (8, 2, 4) and probs.shape == (8, 4) and weights.shape == (8, 4)
    assert policy.predict_action_chunk(b).shape == (8, 2, 4)
    policy.reset()
    obs = {k: v[:, 0] for k, v in b.items() if k.startswith("observation")}
    assert policy.select_action(obs).shape == (8, 4)
    assert policy.last_gate.shape == (8, 4)


def test_camera_inputs_reach_the_encoder():
    policy = make(features(image=(3, 32, 32)), n_obs_steps=2, top_k=2).train()
    b = {**batch(n=2, t=2), "observation.images.top": torch.randn(2, 2, 3, 32, 32)}
    policy.forward(b)[0].backward()
    assert policy.model.encoders["observation_images_top"].conv[0].weight.grad.abs().sum() > 0


def test_balance_term_is_least_for_a_balanced_gate_and_grows_with_a_collapse():
    from bimanual.policies.moe.modeling_moe import balance_loss

    k = 4
    balanced = torch.eye(k).repeat(4, 1)  # every expert takes a quarter of the samples, with certainty
    uniform = torch.full((16, k), 1 / k)
    half = torch.eye(k)[torch.tensor([0] * 8 + [1, 2, 3] * 2 + [0, 1])]
    collapsed = torch.eye(k)[torch.zeros(16, dtype=torch.long)]
    for kind, least, worst in (("switch", 1.0, float(k)), ("entropy", 0.0, math.log(k))):
        values = [balance_loss(p, kind).item() for p in (balanced, uniform, half, collapsed)]
        assert values[0] == pytest.approx(least, abs=1e-5) and values[1] == pytest.approx(least, abs=1e-5)
        assert least + 0.1 < values[2] < worst - 0.1
        assert values[3] == pytest.approx(worst, abs=1e-5)
    assert balance_loss(collapsed, "none").item() == 0.0
    # descending the term alone spreads a gate that favours one expert over all of them
    logits = torch.randn(64, k, generator=torch.Generator().manual_seed(3))
    logits[:, 0] += 4.0
    logits.requires_grad_(True)
    opt = torch.optim.SGD([logits], lr=5.0)
    start = torch.softmax(logits, -1).mean(0).detach()
    first = balance_loss(torch.softmax(logits, -1), "switch").item()
    for _ in range(300):
        loss = balance_loss(torch.softmax(logits, -1), "switch")
        opt.zero_grad()
        loss.backward()
        opt.step()
    end = torch.softmax(logits, -1).mean(0).detach()
    assert start[0] > 0.8 and first > 3.0
    assert end.max() < 0.35 and loss.item() < 1.1


def test_top_k_runs_only_k_heads():
    from bimanual.policies.moe.modeling_moe import route

    policy = make(top_k=2)
    b = batch(n=1)
    frames = policy._history(b)
    actions, probs, weights = policy.model(frames)
    chosen = torch.nonzero(weights[0]).flatten().tolist()
    assert len(chosen) == 2 and set(chosen) == set(probs[0].topk(2).indices.tolist())
    # the chosen heads' weights: the softmax over their two logits
    assert weights[0].sum().item() == pytest.approx(1.0, abs=1e-6)
    h = policy.model.features(frames)
    expect = sum(weights[0, i] * policy.model.experts[i](h)[0] for i in chosen)
    assert torch.allclose(actions.flatten(), expect, atol=1e-6)
    # a head that was not chosen neither changes the action nor gets a gradient
    idle = next(i for i in range(4) if i not in chosen)
    with torch.no_grad():
        for p in policy.model.experts[idle].parameters():
            p.add_(10.0)
    assert torch.allclose(policy.model(frames)[0], actions)
    policy.train()
    policy.config.gate_noise_std = 0.0
    policy.forward(b)[0].backward()
    for i, head in enumerate(policy.model.experts):
        grad = sum(0.0 if p.grad is None else p.grad.abs().sum().item() for p in head.parameters())
        assert (grad > 0) == (i in chosen)
    # top-1 keeps the full softmax probability, so the gate still learns from the action loss
    probs = torch.softmax(torch.tensor([[2.0, 1.0, 0.0, -1.0]]), -1)
    w = route(probs, probs.log(), 1)
    assert torch.allclose(w, torch.tensor([[probs[0, 0].item(), 0.0, 0.0, 0.0]]))


def test_loss_decreases_on_a_fixed_batch():
    policy = make(top_k=2, n_obs_steps=3).train()
    losses = [info["l1_loss"] for _, info in fit(policy, batch(n=32, t=3, seed=4), 60)]
    assert losses[-1] < 0.5 * losses[0]


def test_save_pretrained_round_trip_through_lerobot(tmp_path):
    from lerobot.policies.factory import get_policy_class

    policy = make(backbone="gru", top_k=2, n_obs_steps=3, expert_names=["a", "b", "c", "d"])
    policy.save_pretrained(tmp_path / "ckpt")
    assert json.loads((tmp_path / "ckpt" / "config.json").read_text())["type"] == "moe"
    loaded = get_policy_class("moe").from_pretrained(tmp_path / "ckpt").eval()
    assert loaded.config.top_k == 2 and loaded.config.expert_names == ["a", "b", "c", "d"]
    gen = torch.Generator().manual_seed(5)
    for _ in range(4):
        obs = {"observation.state": torch.randn(2, 5, generator=gen),
               "observation.environment_state": torch.randn(2, 3, generator=gen)}
        assert torch.equal(policy.select_action(obs), loaded.select_action(obs))


def test_parameter_counts_and_the_equal_active_mlp_preset():
    from bimanual.policies.moe.baseline import equal_active_mlp, mlp_parameter_count

    policy = make(top_k=2)
    counts = policy.model.parameter_counts()
    assert counts["total"] == sum(p.numel() for p in policy.parameters())
    assert counts["active"] == counts["backbone"] + counts["gate"] + 2 * counts["expert_head"]
    assert counts["total"] - counts["active"] == 2 * counts["expert_head"]
    # the presets on parkour's state features: 27 joint positions, 251 environment values, 27 actions
    moe = dict(yaml.safe_load(MOE_PRESET.read_text())["policy"])
    mlp = yaml.safe_load(MLP_PRESET.read_text())["policy"]
    assert moe.pop("type") == "moe" and mlp["type"] == "closed_loop"
    cfg = MoEConfig(device="cpu", **features(state=27, env=251, action=27), **moe)
    match = equal_active_mlp(cfg, n_layers=mlp["n_layers"])
    assert match["hidden_dim"] == mlp["hidden_dim"]
    active = match["moe"]["active"]
    assert abs(match["mlp_parameters"] - active) / active < 0.005
    assert match["moe"]["total"] > 1.2 * match["mlp_parameters"]
    for h in (match["hidden_dim"] - 1, match["hidden_dim"] + 1):  # the closest width, not just a close one
        off = abs(mlp_parameter_count(cfg, h, mlp["n_layers"]) - active)
        assert off > abs(match["mlp_parameters"] - active)


def test_history_index_pads_each_episode_with_its_first_frame():
    from bimanual.policies.moe.gate_use import history_index

    ep = np.array([0, 0, 0, 1, 1, 2])
    got = history_index(ep, [-2, -1, 0])
    assert got.tolist() == [[0, 0, 0], [0, 0, 1], [0, 1, 2], [3, 3, 3], [3, 3, 4], [5, 5, 5]]


@pytest.fixture(scope="module")
def numeric_dataset(tmp_path_factory) -> dict:
    """A finalized two-episode dataset (13 and 9 frames) of random state / env state / action values, with
    a record meta that names its terrain (written directly: no simulation, about a second)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from bimanual.artifacts import RecordMeta

    root = tmp_path_factory.mktemp("numeric") / "local" / "numeric"
    feats = {k: {"dtype": "float32", "shape": (n,), "names": None}
             for k, n in (("observation.state", 5), ("observation.environment_state", 3), ("action", 4))}
    ds = LeRobotDataset.create("local/numeric", fps=50, features=feats, root=root, use_videos=False)
    gen = np.random.default_rng(0)
    for n in (13, 9):
        for _ in range(n):
            ds.add_frame({k: gen.normal(size=f["shape"]).astype(np.float32) for k, f in feats.items()}
                         | {"task": "cross"})
        ds.save_episode()
    ds.finalize()
    RecordMeta(episode_seeds=[0, 1], task="parkour", task_options={"terrain": "stairs"},
               episode_action_noise=[0.0, 0.0], episode_dagger_round=[0, 0]).write(root)
    return {"root": root, "repo_id": "local/numeric"}


def test_gate_use_per_terrain_matches_lerobots_own_histories(numeric_dataset):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.policies.factory import make_pre_post_processors

    from bimanual.artifacts import RecordMeta
    from bimanual.policies.moe.gate_use import EPISODE_TERRAIN_KEY, gate_table, gate_use_by_terrain

    root = numeric_dataset["root"]
    policy = make(n_obs_steps=3, top_k=2)
    ds = LeRobotDataset(numeric_dataset["repo_id"], root=root, video_backend="pyav",
                        delta_timestamps={k: [-2 / 50, -1 / 50, 0.0] for k in policy.input_keys})
    pre, _ = make_pre_post_processors(policy.config, dataset_stats=ds.meta.stats)
    use = gate_use_by_terrain(policy, pre, root, batch_size=5)
    assert list(use["terrains"]) == ["stairs"] and use["terrains"]["stairs"]["frames"] == 22
    assert use["terrains"]["stairs"]["episodes"] == 2
    # the reference: lerobot's dataset with its own history padding, through the same preprocessor
    per_frame = []
    for i in range(len(ds)):
        item = pre({k: ds[i][k].unsqueeze(0) for k in policy.input_keys})
        per_frame.append(policy.gate_probs({k: item[k] for k in policy.input_keys}))
    ref = torch.cat(per_frame)
    names = policy.config.expert_names
    got = torch.tensor([use["terrains"]["stairs"]["gate"][n] for n in names])
    assert torch.allclose(got, ref.mean(0), atol=1e-5)
    top1 = torch.bincount(ref.argmax(1), minlength=4) / len(ref)
    assert torch.allclose(torch.tensor([use["terrains"]["stairs"]["top1"][n] for n in names]), top1.float())
    first = ref.argmax(1)
    runs = sum(1 + int((first[a:b].diff() != 0).sum()) for a, b in ((0, 13), (13, 22)))
    assert use["terrains"]["stairs"]["top1_run_frames"] == pytest.approx(22 / runs)

    # a merged dataset says each episode's terrain in its record meta
    meta = RecordMeta.read(root)
    meta.extra[EPISODE_TERRAIN_KEY] = ["gaps", "boxes"]
    meta.write(root)
    split = gate_use_by_terrain(policy, pre, root)
    assert list(split["terrains"]) == ["gaps", "boxes"]
    assert (split["terrains"]["gaps"]["frames"], split["terrains"]["boxes"]["frames"]) == (13, 9)
    gaps = torch.tensor([split["terrains"]["gaps"]["gate"][n] for n in names])
    assert torch.allclose(gaps, ref[:13].mean(0), atol=1e-5)
    assert "| gaps | 13 |" in gate_table(split)
    meta.extra[EPISODE_TERRAIN_KEY] = ["gaps"]
    meta.write(root)
    with pytest.raises(ValueError, match="1 entries for 2 episodes"):
        gate_use_by_terrain(policy, pre, root)


@pytest.fixture(scope="module")
def parkour_demos(tmp_path_factory) -> dict:
    """Two 30-step state-only parkour episodes (stairs, one segment) by the real recorder."""
    from bimanual.recorder import RecordConfig, record

    root = tmp_path_factory.mktemp("parkour") / "local" / "parkour_small"
    options = {"terrain": "stairs", "difficulty": 0.0, "segments": 1, "episode_steps": 30}
    cfg = RecordConfig(task="parkour", repo_id="local/parkour_small", episodes=2, root=root, cameras=(),
                       seed=30, keep_failed=True, task_options=options)
    record(cfg, progress=False, log=lambda *_: None)
    return {"root": root, "repo_id": "local/parkour_small"}


@pytest.mark.slow
def test_bimanual_train_on_the_preset_then_gate_use(parkour_demos, tmp_path, cli):
    """bimanual-train on the MoE preset (~2 min at load 7: slow); the gate is logged and usable."""
    from bimanual.evaluate import load_policy
    from bimanual.policies.moe.gate_use import gate_use_by_terrain

    out = tmp_path / "run"
    res = cli.train_two_steps(MOE_PRESET, parkour_demos, out, *TINY, batch_size=8)
    assert res.returncode == 0, res.stderr[-2500:]
    rows = [json.loads(line) for line in (out / "train_log.jsonl").read_text().splitlines()]
    assert {"gate_entropy", "gate_walk", "balance_loss"} <= set(rows[-1])
    policy, pre, _, cfg = load_policy(out / "checkpoints" / "last" / "pretrained_model", "cpu", None)
    assert type(policy).__name__ == "MoEPolicy" and cfg.top_k == 2 and cfg.n_obs_steps == 2
    use = gate_use_by_terrain(policy, pre, parkour_demos["root"])
    assert use["terrains"]["stairs"]["frames"] == 60
    assert sum(use["terrains"]["stairs"]["gate"].values()) == pytest.approx(1.0, abs=1e-5)


@pytest.mark.slow
def test_stock_lerobot_train_then_bimanual_eval(parkour_demos, tmp_path, cli):
    out = tmp_path / "train"
    res = cli.run(
        "lerobot-train", *cli.dataset_args(parkour_demos), "--dataset.video_backend=pyav",
        "--policy.type=moe", "--policy.device=cpu", "--policy.push_to_hub=false", "--policy.top_k=1",
        *TINY, *cli.TWO_STEPS,
        "--batch_size=4", "--num_workers=0", f"--output_dir={out}", "--wandb.enable=false",
    )
    assert res.returncode == 0, res.stderr[-3000:]
    ckpt = out / "checkpoints" / "last" / "pretrained_model"
    assert json.loads((ckpt / "config.json").read_text())["type"] == "moe"
    from bimanual.evaluate import EvalConfig, evaluate

    info = evaluate(
        EvalConfig(policy_path=out, output_dir=tmp_path / "eval", task="parkour", n_episodes=2, batch_size=2,
                   episode_length=10, videos=0, task_options=json.dumps({"terrain": "gaps", "segments": 1})),
        progress=False,
    )
    assert info["policy"]["type"] == "moe" and info["overall"]["n_episodes"] == 2
    assert info["latency_ms"]["per_chunk"]["n"] == 10


def test_bench_script_tables_and_bad_input(monkeypatch, tmp_path):
    import subprocess
    import sys

    monkeypatch.syspath_prepend(str(ROOT / "scripts"))
    import bench_moe

    def cell(ok: int, n: int, progress: float) -> dict:
        return {"overall": {"n_success": ok, "n_episodes": n, "success_rate": ok / n,
                            "metrics": {"progress": progress}}}

    evals = {
        "teacher": {"gaps": cell(4, 4, 1.0), "stairs": cell(4, 4, 1.0)},
        "moe_s1": {"gaps": cell(2, 4, 0.5), "stairs": cell(1, 4, 0.25)},
        "moe_s2": {"gaps": cell(4, 4, 1.0), "stairs": cell(3, 4, 0.75)},
        "mlp_s1": {"gaps": cell(0, 4, 0.0), "stairs": cell(1, 4, 0.5)},
        "mlp_s2": {"gaps": cell(1, 4, 0.5), "stairs": cell(0, 4, 0.0)},
    }
    lines = bench_moe.success_table(evals, ["gaps", "stairs"], [1, 2]).splitlines()
    assert lines[0].split(" | ")[1:3] == ["teacher", "moe s1"] and "moe (all seeds)" in lines[0]
    gaps, stairs, both = lines[2], lines[3], lines[4]
    assert gaps.startswith("| gaps | 100% (4/4), 1.00 | 50% (2/4), 0.50 |")
    assert "75% (6/8), 0.75 | 12% (1/8), 0.25 |" in gaps  # each policy over its two seeds
    assert stairs.endswith("50% (4/8), 0.50 | 12% (1/8), 0.25 |")
    assert both.startswith("| all |") and both.endswith("62% (10/16), 0.62 | 12% (2/16), 0.25 |")

    for args, message in (
        (["--terrains", "flat,mixed"], "unknown terrain types mixed"),
        (["--difficulty", "2"], "--difficulty must be in [0, 1]"),
        (["--train-seeds", "1,1"], "distinct seeds"),
        (["--steps", "0"], "--steps must be at least 1"),
    ):
        res = subprocess.run([sys.executable, str(ROOT / "scripts" / "bench_moe.py"), "--out", str(tmp_path),
                              *args], capture_output=True, text=True, timeout=120, cwd=ROOT)
        assert res.returncode == 2 and message in res.stderr and not any(tmp_path.iterdir())
