"""bimanual-ppo: the rsl-rl VecEnv adapter, the closed_loop actor at iteration 0, a tiny end-to-end run that
bimanual-eval evaluates, resume, and bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from bimanual.artifacts import TaskSpec

ROOT = Path(__file__).resolve().parents[2]
WALK_PRESET = ROOT / "configs" / "rl" / "walk_ppo.yaml"
N_OBS_STEPS = 3


def make_closed_loop_run(run_dir: Path, task: str = "walk", seed: int = 0) -> Path:
    """A closed_loop run in lerobot's layout (RUN/checkpoints/last/pretrained_model + bimanual_train.json)
    with random weights and normalization stats from a few real env frames: no recording, no training."""
    from lerobot.configs.types import FeatureType, PolicyFeature

    from bimanual.artifacts import TrainMeta
    from bimanual.policies.closed_loop.configuration_closed_loop import ClosedLoopConfig
    from bimanual.policies.closed_loop.modeling_closed_loop import ClosedLoopPolicy
    from bimanual.policies.closed_loop.processor_closed_loop import make_closed_loop_pre_post_processors
    from sim_tasks.env import BimanualEnv

    env = BimanualEnv(task, obs_type="state", render_mode=None)
    env.reset(seed=seed)
    home = np.asarray(env.embodiment.home_action, dtype=np.float32)
    frames = [env.step(home)[0] for _ in range(6)]
    env.close()
    state = np.stack([f["agent_pos"] for f in frames])
    env_state = np.stack([f["environment_state"] for f in frames])
    stats = {
        "observation.state": {"mean": state.mean(0), "std": state.std(0) + 0.1},
        "observation.environment_state": {"mean": env_state.mean(0), "std": env_state.std(0) + 0.1},
        "action": {"mean": home, "std": np.full_like(home, 0.05)},
    }
    torch.manual_seed(seed)
    cfg = ClosedLoopConfig(
        device="cpu",
        hidden_dim=32,
        n_layers=2,
        n_obs_steps=N_OBS_STEPS,
        input_features={
            "observation.state": PolicyFeature(FeatureType.STATE, (state.shape[1],)),
            "observation.environment_state": PolicyFeature(FeatureType.ENV, (env_state.shape[1],)),
        },
        output_features={"action": PolicyFeature(FeatureType.ACTION, (home.shape[0],))},
    )
    policy = ClosedLoopPolicy(cfg)
    pre, post = make_closed_loop_pre_post_processors(cfg, dataset_stats=stats)
    model_dir = run_dir / "checkpoints" / "000001" / "pretrained_model"
    for part in (policy, pre, post):
        part.save_pretrained(model_dir)
    (run_dir / "checkpoints" / "last").symlink_to("000001")
    TrainMeta(
        task=TaskSpec.resolve(task),
        obs_mode="state",
        policy_type="closed_loop",
        dataset_repo_id="local/none",
        dataset_root=str(run_dir / "no_dataset"),
        demos=0,
        frames=0,
    ).write(run_dir)
    return run_dir


@pytest.fixture(scope="module")
def walk_run(tmp_path_factory) -> Path:
    return make_closed_loop_run(tmp_path_factory.mktemp("ppo") / "walk_run")


@pytest.fixture(scope="module")
def tiny_preset(tmp_path_factory) -> Path:
    """walk_ppo.yaml with rollouts of 8 steps and a small critic (the cost shrinks, not the meaning)."""
    import yaml

    data = yaml.safe_load(WALK_PRESET.read_text())
    data["num_steps_per_env"] = 8
    data["critic"]["hidden_dims"] = [32, 32]
    data["algorithm"]["critic_warmup_iterations"] = 0
    data["algorithm"]["num_mini_batches"] = 2
    path = tmp_path_factory.mktemp("preset") / "walk_tiny.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


# ----- the adapter -----


def test_adapter_shapes_reward_and_auto_reset():
    from bimanual.rl.vec_env import POLICY_GROUP, SimVecEnv
    from sim_tasks.env import BimanualEnv

    spec = TaskSpec.resolve("walk")
    steps = 4
    env = SimVecEnv(spec, 2, history=N_OBS_STEPS, seed=7, episode_steps=steps)
    ref = BimanualEnv("walk", obs_type="state", render_mode=None, task_options={"episode_steps": steps})
    try:
        frame = env.frame_dim
        assert frame == 27 + 61 and env.num_actions == 27 and env.max_episode_length == steps
        obs = env.get_observations()
        assert obs[POLICY_GROUP].shape == (2, N_OBS_STEPS * frame)
        ref_obs, _ = ref.reset(seed=7)  # env 0 starts from seed 7
        first = np.concatenate([ref_obs["agent_pos"], ref_obs["environment_state"]])
        hist = obs[POLICY_GROUP][0].view(N_OBS_STEPS, frame).numpy()
        np.testing.assert_allclose(hist, np.tile(first, (N_OBS_STEPS, 1)), rtol=0, atol=0)  # padded history

        rng = np.random.default_rng(0)
        ref_return = 0.0
        for t in range(steps):
            a = torch.as_tensor(rng.uniform(-0.1, 0.1, size=(2, 27)) + ref.embodiment.home_action)
            obs, rew, dones, extras = env.step(a)
            ref_obs, ref_rew, _, ref_trunc, _ = ref.step(a[0].numpy())
            assert rew.shape == (2,) and dones.shape == (2,)
            assert rew[0].item() == pytest.approx(ref_rew, rel=1e-6, abs=1e-6)  # the env's reward, unscaled
            ref_return += ref_rew
            if t < steps - 1:
                assert not dones.any() and "episode" not in extras
                newest = obs[POLICY_GROUP][0].view(N_OBS_STEPS, frame)[-1].numpy()
                want = np.concatenate([ref_obs["agent_pos"], ref_obs["environment_state"]])
                np.testing.assert_allclose(newest, want, atol=1e-6)
        # the time limit ended both episodes: dones, time-outs, stats, and a fresh history
        assert ref_trunc and dones.tolist() == [1, 1] and extras["time_outs"].tolist() == [True, True]
        ep = extras["episode"]
        assert ep["env_ids"].tolist() == [0, 1] and ep["length"].tolist() == [steps, steps]
        assert ep["return"][0].item() == pytest.approx(ref_return, rel=1e-5)
        hist = obs[POLICY_GROUP][0].view(N_OBS_STEPS, frame)
        assert torch.equal(hist, hist[:1].expand(N_OBS_STEPS, -1))
        assert env.episode_length_buf.tolist() == [0, 0]
        finished, reward_sum, n_steps = env.pop_finished()
        assert [e.length for e in finished] == [steps, steps] and n_steps == 2 * steps
        assert env.pop_finished()[0] == []
    finally:
        env.close()
        ref.close()


def test_adapter_a_physics_blow_up_ends_the_episode_without_raising(monkeypatch):
    from bimanual.rl.vec_env import SimVecEnv
    from sim_tasks.env import BimanualEnv

    env = SimVecEnv(TaskSpec.resolve("walk"), 2, seed=3)
    home = torch.as_tensor(np.tile(env.home_action(), (2, 1)))
    try:
        env.step(home)
        monkeypatch.setattr(BimanualEnv, "_instability", lambda self, before: "runaway velocity (test)")
        _, rew, dones, extras = env.step(home)
        assert dones.tolist() == [1, 1] and rew.tolist() == [0.0, 0.0]
        assert extras["time_outs"].tolist() == [False, False]  # a blow-up is no time-out: no bootstrap
        assert extras["episode"]["physics_unstable"].tolist() == [1.0, 1.0]
        finished, _, _ = env.pop_finished()
        assert all(e.physics_unstable and e.length == 2 for e in finished)
        monkeypatch.undo()
        _, _, dones, _ = env.step(home)  # the auto-reset episode runs on
        assert not dones.any()
    finally:
        env.close()


# ----- the actor at iteration 0 -----


def test_actor_mean_equals_the_closed_loop_policy_at_iteration_0(walk_run, tiny_preset):
    """The PPO actor, as rsl-rl's runner builds it from the checkpoint, gives the closed_loop policy's own
    action (lerobot pre-processor -> select_action with its history -> post-processor) on every step."""
    import contextlib
    import io

    from lerobot.envs.utils import preprocess_observation
    from rsl_rl.runners import OnPolicyRunner

    from bimanual.evaluate import load_policy
    from bimanual.rl.run import PPORunConfig, check_start, rsl_rl_config
    from bimanual.rl.vec_env import SimVecEnv

    start = check_start(
        PPORunConfig(
            output_dir=walk_run.parent / "unused", iterations=1, policy_path=walk_run, config=tiny_preset
        )
    )
    assert start.history == N_OBS_STEPS
    env = SimVecEnv(
        start.spec,
        2,
        history=start.history,
        action_offset=start.action_offset,
        action_scale=start.action_scale,
        seed=11,
    )
    with contextlib.redirect_stdout(io.StringIO()):
        runner = OnPolicyRunner(env, rsl_rl_config(start.preset, start.checkpoint.model_dir), None, "cpu")
    actor = runner.alg.get_policy()
    policy, pre, post, _ = load_policy(start.checkpoint.model_dir, "cpu", None)
    policy.reset()
    try:
        for _ in range(6):  # past n_obs_steps: the history is padded, then rolls
            obs = env.get_observations()
            with torch.no_grad():
                mean = actor(obs)  # deterministic output: the distribution's mean
            ours = torch.as_tensor(env.action_offset) + torch.as_tensor(env.action_scale) * mean.double()
            newest = obs["policy"].view(2, N_OBS_STEPS, -1)[:, -1].numpy()
            raw = {"agent_pos": newest[:, :27], "environment_state": newest[:, 27:]}
            with torch.inference_mode():
                theirs = post(policy.select_action(pre(preprocess_observation(raw)))).double()
            np.testing.assert_allclose(ours.numpy(), theirs.numpy(), atol=1e-5, rtol=1e-5)
            env.step(mean)
        # the exploration noise around it is the preset's small fixed std
        with torch.no_grad():
            sample = actor(env.get_observations(), stochastic_output=True)
        assert torch.allclose(actor.output_std, torch.full((27,), 0.03))
        assert 0 < (sample - actor.output_mean).abs().max() < 0.3
        assert not actor.distribution.log_std_param.requires_grad
    finally:
        env.close()


def test_bc_anchor_is_zero_at_the_start_and_pulls_back():
    from types import SimpleNamespace

    from bimanual.rl.models import BCAnchor

    target = torch.tensor([[1.0, 2.0]])
    anchor = BCAnchor(lambda obs: target, bc_coef=3.0)
    mean = torch.tensor([[1.0, 2.0]], requires_grad=True)
    actor = SimpleNamespace(output_mean=mean)
    assert anchor.compute_loss(actor, SimpleNamespace(observations=torch.zeros(1, 1)), 1).item() == 0.0
    moved = torch.tensor([[1.5, 1.0]], requires_grad=True)
    loss = anchor.compute_loss(
        SimpleNamespace(output_mean=moved), SimpleNamespace(observations=torch.zeros(1, 1)), 1
    )
    assert loss.item() == pytest.approx(0.25 + 1.0) and anchor.mirror_loss_coeff == 3.0
    loss.backward()
    assert moved.grad.tolist() == [[1.0, -2.0]]  # towards the reference


# ----- end to end -----


def _run(args: list[str]) -> int:
    from bimanual.cli.ppo import main

    try:
        return main(args)
    except SystemExit as exc:
        return int(exc.code)


def test_tiny_run_writes_an_evaluable_checkpoint_and_resumes(walk_run, tiny_preset, tmp_path):
    from bimanual.evaluate import EvalConfig, evaluate

    out = tmp_path / "ppo"
    args = [
        f"--policy.path={walk_run}",
        "--task",
        "walk",
        "--num_envs",
        "2",
        "--iterations",
        "2",
        "--output_dir",
        str(out),
        "--config",
        str(tiny_preset),
        "--quiet",
    ]
    assert _run(args) == 0
    assert not (tmp_path / "ppo.tmp").exists()
    rows = [json.loads(line) for line in (out / "ppo_log.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in rows] == [0, 1] and rows[-1]["env_steps"] == 2 * 2 * 8
    keys = {"mean_step_reward", "falls", "mean_return", "steps_per_s", "losses", "learning_rate"}
    assert keys <= set(rows[0])
    assert "bc_anchor" in rows[0]["losses"] and rows[0]["losses"]["bc_anchor"] >= 0
    summary = json.loads((out / "ppo.json").read_text())["summary"]
    assert summary["iterations"] == 2 and summary["env_steps"] == 32
    assert (out / "checkpoints" / "last" / "ppo_state.pt").is_file()
    meta = json.loads((out / "bimanual_train.json").read_text())
    assert meta["task"] == "walk" and meta["ppo"]["iterations"] == 2

    # the weights moved, and bimanual-eval takes the run as it takes a bimanual-train run
    from safetensors.torch import load_file

    before = load_file(walk_run / "checkpoints" / "last" / "pretrained_model" / "model.safetensors")
    after = load_file(out / "checkpoints" / "last" / "pretrained_model" / "model.safetensors")
    assert before.keys() == after.keys() and any(not torch.equal(before[k], after[k]) for k in before)
    info = evaluate(
        EvalConfig(
            policy_path=out,
            output_dir=tmp_path / "eval",
            n_episodes=2,
            batch_size=2,
            videos=0,
            episode_length=10,
            device="cpu",
        ),
        progress=False,
    )
    assert info["policy"]["type"] == "closed_loop" and info["overall"]["n_episodes"] == 2

    # an interrupted run (OUT.tmp after iteration 1) resumes with the same command, iterations grown
    out.rename(tmp_path / "ppo.tmp")
    assert _run([*args[:6], "3", *args[7:]]) == 0
    rows = [json.loads(line) for line in (out / "ppo_log.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in rows] == [0, 1, 2] and rows[-1]["env_steps"] == 48
    assert (out / "checkpoints" / "last").resolve().name == "000002"


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--task", "nope"], "unknown task 'nope'"),
        (["--task", "carry"], "trained on task 'walk', not 'carry'"),
        (["--iterations", "0"], "--iterations must be an integer >= 1"),
        (["--num_envs", "0"], "--num_envs must be an integer >= 1"),
        (["--device", "tpu"], "--device must be cpu"),
        pytest.param(
            ["--device", "cuda"],
            "no CUDA device is available",
            marks=pytest.mark.skipif(torch.cuda.is_available(), reason="a CUDA device is there"),
        ),
    ],
)
def test_bad_input_is_one_line_exit_2_and_writes_nothing(
    walk_run, tiny_preset, tmp_path, capsys, extra, message
):
    out = tmp_path / "out"
    args = [
        f"--policy.path={walk_run}",
        "--iterations",
        "1",
        "--output_dir",
        str(out),
        "--config",
        str(tiny_preset),
        "--quiet",
    ]
    assert _run([*args, *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1 and err.startswith("bimanual-ppo: error:")
    assert list(tmp_path.iterdir()) == []


def test_bad_output_dirs_and_starts(walk_run, tmp_path, capsys):
    base = [f"--policy.path={walk_run}", "--iterations", "1", "--quiet"]
    existing = tmp_path / "exists"
    existing.mkdir()
    assert _run([*base, "--output_dir", str(existing)]) == 2
    assert "already exists" in capsys.readouterr().err and list(existing.iterdir()) == []
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    assert _run([*base, "--output_dir", str(blocker / "out")]) == 2
    assert "is not a directory" in capsys.readouterr().err
    # a checkpoint that is not a run of ours, and a from-scratch preset given a policy
    assert (
        _run(["--policy.path", str(tmp_path), "--iterations", "1", "--output_dir", str(tmp_path / "o")]) == 2
    )
    assert "no checkpoint" in capsys.readouterr().err
    parkour = ROOT / "configs" / "rl" / "parkour_ppo.yaml"
    assert _run([*base, "--config", str(parkour), "--output_dir", str(tmp_path / "p")]) == 2
    assert "from scratch; drop --policy.path" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file", "exists"]


def test_presets_hold_the_issue_configuration():
    from bimanual.rl.run import load_preset

    for name in ("walk_ppo.yaml", "parkour_ppo.yaml"):
        alg = load_preset(ROOT / "configs" / "rl" / name)["algorithm"]
        assert (alg["learning_rate"], alg["num_learning_epochs"], alg["num_mini_batches"]) == (1e-4, 5, 4)
        assert (alg["clip_param"], alg["entropy_coef"], alg["value_loss_coef"]) == (0.2, 0.01, 1.0)
        assert (alg["max_grad_norm"], alg["gamma"], alg["lam"]) == (1.0, 0.99, 0.95)
    parkour = load_preset(ROOT / "configs" / "rl" / "parkour_ppo.yaml")
    for part in ("actor", "critic"):
        assert parkour[part]["type"] == "rnn" and parkour[part]["hidden_dims"] == [512, 256, 128]


def test_help_names_the_flags(capsys):
    assert _run(["--help"]) == 0
    text = capsys.readouterr().out
    for flag in ("--policy.path", "--num_envs", "--device", "--iterations", "--output_dir", "--config"):
        assert flag in text
