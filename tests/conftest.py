"""Shared fixtures. Tests run offline and headless (HF_HUB_OFFLINE=1, MUJOCO_GL=egl)."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("HF_DATASETS_DISABLE_PROGRESS_BARS", "1")

from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

TINY = (64, 64)

#: bimanual-train overrides for tiny models, so that a couple of steps run in seconds on a CPU
TINY_POLICY_ARGS = {
    "act": [
        "--policy.dim_model=32",
        "--policy.dim_feedforward=64",
        "--policy.n_heads=2",
        "--policy.n_encoder_layers=1",
        "--policy.chunk_size=5",
        "--policy.n_action_steps=5",
    ],
    "diffusion": [
        "--policy.down_dims=[16,32]",
        "--policy.horizon=8",
        "--policy.n_action_steps=4",
        "--policy.num_inference_steps=2",
        "--policy.diffusion_step_embed_dim=16",
        "--num_workers=0",
    ],
}
CAMS = ("top", "left_wrist")


@pytest.fixture(scope="session")
def recorded(tmp_path_factory) -> dict:
    """Two short low-resolution cube-transfer episodes recorded by the real recorder (2 workers)."""
    from bimanual.recorder import RecordConfig, record

    root = tmp_path_factory.mktemp("rec") / "local" / "cube_small"
    cfg = RecordConfig(
        task="cube_transfer",
        repo_id="local/cube_small",
        episodes=2,
        root=root,
        workers=2,
        cameras=CAMS,
        image_size=TINY,
        seed=10,
        task_options={"episode_steps": 300},
    )
    summary = record(cfg, progress=False, log=lambda *_: None)
    return {"root": root, "repo_id": "local/cube_small", "summary": summary, "cfg": cfg}


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory):
    """``tiny_dataset(task)``: one 20-step expert episode of ``task`` (one camera at 64x64), recorded once.

    The camera is ``top`` where the scene has one, else the scene's first; it is in the result as ``camera``.

    For checks that need a dataset of the right features (presets, the per-task pipeline), not
    a successful demo: failed episodes are kept.
    """
    from bimanual.recorder import RecordConfig, record

    cache: dict[str, dict] = {}

    def make(task: str) -> dict:
        if task not in cache:
            from sim_tasks.env import BimanualEnv

            probe = BimanualEnv(task, obs_type="state", render_mode=None)
            cams = probe.available_cameras
            camera = "top" if "top" in cams else cams[0]
            root = tmp_path_factory.mktemp(f"tiny_{task}") / "local" / task
            cfg = RecordConfig(
                task=task,
                repo_id=f"local/{task}",
                episodes=1,
                root=root,
                workers=1,
                cameras=(camera,),
                image_size=TINY,
                keep_failed=True,
                task_options={"episode_steps": 20},
            )
            record(cfg, progress=False, log=lambda *_: None)
            cache[task] = {"root": root, "repo_id": f"local/{task}", "camera": camera}
        return cache[task]

    return make


@pytest.fixture(scope="session")
def tiny_policy_args() -> dict[str, list[str]]:
    return TINY_POLICY_ARGS


@pytest.fixture
def repo_root() -> Path:
    return Path(__file__).resolve().parents[1]
