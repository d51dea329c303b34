"""Stock lerobot accepts our envs: plugin discovery, make_env, and lerobot-train / lerobot-eval end to end."""

from __future__ import annotations

import json

import draccus
import numpy as np
import pytest
import torch


def test_plugin_discovered_by_lerobot():
    from lerobot.envs.configs import EnvConfig
    from lerobot.utils.import_utils import register_third_party_plugins

    register_third_party_plugins()
    cls = EnvConfig.get_choice_class("bimanual")
    cfg = cls(
        task="cube_transfer",
        obs_type="pixels_agent_pos",
        cameras="top,right_wrist",
        image_height=32,
        image_width=40,
    )
    assert cfg.gym_id == "sim_tasks/CubeTransfer-v1" and cfg.fps == 50
    assert cfg.features_map["pixels/right_wrist"] == "observation.images.right_wrist"
    assert cfg.features["pixels/top"].shape == (32, 40, 3) and cfg.features["action"].shape == (14,)


def test_make_env_sync_and_async_and_preprocess():
    from lerobot.envs.factory import make_env
    from lerobot.envs.utils import preprocess_observation

    from bimanual.lerobot_env import BimanualEnvConfig

    cfg = BimanualEnvConfig(
        task="cube_transfer", obs_type="pixels_agent_pos", cameras="top", image_height=24, image_width=32
    )
    for use_async in (False, True):  # async workers are fresh processes (lerobot's aloha env fails here)
        envs = make_env(cfg, n_envs=2, use_async_envs=use_async)
        vec = envs["bimanual"][0]
        obs, info = vec.reset(seed=[1, 2])
        batch = preprocess_observation(obs)
        assert batch["observation.images.top"].shape == (2, 3, 24, 32)
        assert batch["observation.state"].shape == (2, 14)
        assert batch["observation.environment_state"].shape == (2, 3)
        assert not torch.equal(
            batch["observation.environment_state"][0], batch["observation.environment_state"][1]
        )
        obs, reward, term, trunc, info = vec.step(np.asarray(obs["agent_pos"]))
        assert reward.shape == (2,) and "is_success" in info
        assert vec.get_attr("episode_steps")[0] == 300
        vec.close()


def test_lerobot_train_then_lerobot_eval(recorded, tmp_path, cli):
    out = tmp_path / "train"
    common_env = [
        "--env.type=bimanual",
        "--env.task=cube_transfer",
        "--env.episode_length=30",
        "--env.obs_type=pixels_agent_pos",
        "--env.cameras=top,left_wrist",
        "--env.image_height=64",
        "--env.image_width=64",
    ]
    train = [
        *cli.dataset_args(recorded),
        "--dataset.video_backend=pyav",
        "--policy.type=act",
        "--policy.device=cpu",
        "--policy.push_to_hub=false",
        "--policy.pretrained_backbone_weights=null",
        "--policy.dim_model=32",
        "--policy.dim_feedforward=64",
        "--policy.n_encoder_layers=1",
        "--policy.n_decoder_layers=1",
        "--policy.n_heads=2",
        "--policy.chunk_size=5",
        "--policy.n_action_steps=5",
        "--policy.use_vae=false",
        *cli.TWO_STEPS,
        "--batch_size=2",
        "--num_workers=0",
        "--env_eval_freq=2",
        "--eval.n_episodes=1",
        "--eval.batch_size=1",
        f"--output_dir={out}",
        "--wandb.enable=false",
        *common_env,
    ]
    res = cli.run("lerobot-train", *train)
    assert res.returncode == 0, res.stderr[-3000:]
    ckpt = out / "checkpoints" / "last" / "pretrained_model"
    assert (ckpt / "config.json").is_file() and (ckpt / "model.safetensors").is_file()
    eval_dir = tmp_path / "eval"
    res = cli.run(
        "lerobot-eval",
        f"--policy.path={ckpt}",
        "--policy.device=cpu",
        *common_env,
        "--eval.n_episodes=2",
        "--eval.batch_size=2",
        f"--output_dir={eval_dir}",
    )
    assert res.returncode == 0, res.stderr[-3000:]
    info = json.loads((eval_dir / "eval_info.json").read_text())
    assert info["overall"]["n_episodes"] == 2


def test_config_parse_builds_no_env_and_takes_an_embodiment(monkeypatch):
    import sim_tasks.env
    from bimanual.lerobot_env import BimanualEnvConfig

    def no_env(*_a, **_k):
        raise AssertionError("the env config built an env to read its features")

    monkeypatch.setattr(sim_tasks.env.BimanualEnv, "__init__", no_env)
    cfg = BimanualEnvConfig(task="pour", task_options='{"episode_steps": 123}')
    assert cfg.embodiment == "aloha" and cfg.episode_length == 123 and cfg.fps == 50
    assert cfg.features["environment_state"].shape == (15,) and cfg.gym_kwargs["embodiment"] == "aloha"
    walk = draccus.parse(BimanualEnvConfig, args=["--task=walk", "--embodiment=h1_2", "--episode_length=40"])
    assert walk.embodiment == "h1_2" and walk.features["action"].shape == (27,)
    assert walk.gym_kwargs["embodiment"] == "h1_2" and walk.gym_kwargs["task_options"]["episode_steps"] == 40
    assert BimanualEnvConfig(task="walk").embodiment == "h1_2"  # the task's first supported embodiment
    with pytest.raises(ValueError, match="does not support embodiment"):
        BimanualEnvConfig(task="cube_transfer", embodiment="h1_2")
