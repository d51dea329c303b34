"""Shared fixtures. Tests run offline and headless (HF_HUB_OFFLINE=1, MUJOCO_GL=egl)."""

from __future__ import annotations

import json
import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("HF_DATASETS_DISABLE_PROGRESS_BARS", "1")

import subprocess  # noqa: E402
import sys  # noqa: E402
from collections.abc import Mapping  # noqa: E402
from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

TINY = (64, 64)
#: the console scripts (bimanual-*, lerobot-*) of the environment running the tests
BIN = Path(sys.executable).parent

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


def _demo_config(root: Path, **overrides):
    from bimanual.recorder import RecordConfig

    base = dict(
        task="cube_transfer",
        repo_id=f"local/{root.name}",
        episodes=1,
        root=root,
        workers=1,
        cameras=(),
        keep_failed=True,
        task_options={"episode_steps": 40},
    )
    return RecordConfig(**{**base, **overrides})


def _record_quietly(cfg):
    from bimanual.recorder import record

    return record(cfg, progress=False, log=lambda *_: None)


@pytest.fixture(scope="session")
def demo_config():
    """``demo_config(root, **overrides)``: the ``RecordConfig`` of a short test recording into ``root``.

    Defaults: one state-only cube-transfer episode of 40 steps on one worker, repo id
    ``local/<root's name>``, kept whatever the expert does (a few seconds); any field can be overridden.
    """
    return _demo_config


@pytest.fixture(scope="session")
def recorded(tmp_path_factory) -> dict:
    """Two short low-resolution cube-transfer episodes recorded by the real recorder (2 workers)."""
    root = tmp_path_factory.mktemp("rec") / "local" / "cube_small"
    cfg = _demo_config(
        root, episodes=2, workers=2, cameras=CAMS, image_size=TINY, seed=10, keep_failed=False,
        task_options={"episode_steps": 300},
    )
    summary = _record_quietly(cfg)
    return {"root": root, "repo_id": "local/cube_small", "summary": summary, "cfg": cfg}


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory):
    """``tiny_dataset(task)``: one 20-step expert episode of ``task`` (one camera at 64x64), recorded once.

    The camera is ``top`` where the scene has one, else the scene's first; it is in the result as ``camera``.

    For checks that need a dataset of the right features (presets, the per-task pipeline), not
    a successful demo: failed episodes are kept.
    """
    cache: dict[str, dict] = {}

    def make(task: str, **options) -> dict:
        """``options``: task options beyond the 20-step episode (a preset that needs a variant)."""
        key = json.dumps([task, options], sort_keys=True)
        if key not in cache:
            from sim_tasks.env import BimanualEnv

            probe = BimanualEnv(task, obs_type="state", render_mode=None)
            cams = probe.available_cameras
            camera = "top" if "top" in cams else cams[0]
            root = tmp_path_factory.mktemp(f"tiny_{task}") / "local" / task
            opts = {"episode_steps": 20, **options}
            cfg = _demo_config(root, task=task, cameras=(camera,), image_size=TINY, task_options=opts)
            _record_quietly(cfg)
            cache[key] = {"root": root, "repo_id": f"local/{task}", "camera": camera}
        return cache[key]

    return make


@pytest.fixture(scope="session")
def tiny_policy_args() -> dict[str, list[str]]:
    return TINY_POLICY_ARGS


@pytest.fixture
def repo_root() -> Path:
    return Path(__file__).resolve().parents[1]


class ConsoleScripts:
    """The console scripts as a user runs them: a subprocess each, its output captured as text."""

    #: flags of a two-step training (bimanual-train and lerobot-train alike) that checkpoints at its end
    TWO_STEPS = ("--steps=2", "--log_freq=1", "--save_freq=2")

    @staticmethod
    def run(script: str, *args: str | Path, timeout: float = 600, **kwargs) -> subprocess.CompletedProcess:
        """Run ``script`` (e.g. ``bimanual-eval``) with ``args``; ``kwargs`` go to ``subprocess.run``."""
        cmd = [str(BIN / script), *map(str, args)]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, **kwargs)

    @staticmethod
    def dataset_args(dataset: Mapping) -> list[str]:
        """The ``--dataset.*`` flags of a recorded test dataset (``recorded``, ``tiny_dataset(task)``)."""
        return [f"--dataset.repo_id={dataset['repo_id']}", f"--dataset.root={dataset['root']}"]

    def train_two_steps(
        self, preset: str | Path, dataset: Mapping, output_dir: Path, *args: str, batch_size: int = 2
    ) -> subprocess.CompletedProcess:
        """``bimanual-train`` of a preset for two steps at ``batch_size`` on a recorded test dataset."""
        return self.run(
            "bimanual-train",
            f"--config={preset}",
            *self.dataset_args(dataset),
            f"--output_dir={output_dir}",
            *self.TWO_STEPS,
            f"--batch_size={batch_size}",
            *args,
            timeout=900,
        )


@pytest.fixture(scope="session")
def cli() -> ConsoleScripts:
    """``cli.run(script, *args)`` and ``cli.train_two_steps(preset, dataset, out, *args)``."""
    return ConsoleScripts()
