"""bimanual-eval on Ray: the same per-episode rows as a local run with batch size 1 (the scripted expert
and a tiny trained policy), videos written by the workers, per-node throughput, and the bad inputs
(output dir the workers cannot see, Ray not installed, an unreachable cluster).

One local Ray session (2 CPUs) serves the module; episodes are short and state-only.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import ray

from bimanual import executors
from bimanual.constants import EVAL_SEED_START
from bimanual.evaluate import EvalConfig, EvalError, evaluate, evaluate_expert
from bimanual.executors import RAY_INSTALL_HINT
from bimanual.train import train

ROOT = Path(__file__).resolve().parents[2]
EPISODE_KEYS = ("seed", "success", "steps", "failure_tags", "metrics")


@pytest.fixture(scope="module")
def ray_session():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    yield ray
    ray.shutdown()


@pytest.fixture(scope="module")
def tiny_policy(tmp_path_factory, demo_config, tiny_policy_args) -> Path:
    """A two-step state ACT training on one 40-step demo (seconds on a CPU)."""
    from bimanual.recorder import record

    base = tmp_path_factory.mktemp("ray_eval")
    data = base / "local" / "one_demo"
    record(demo_config(data), progress=False, log=lambda *_: None)
    out = base / "act"
    train(
        [
            f"--config={ROOT}/configs/train/cube_transfer_act.yaml",
            "--dataset.repo_id=local/one_demo",
            f"--dataset.root={data}",
            f"--output_dir={out}",
            "--steps=2",
            "--batch_size=2",
            "--save_freq=2",
            "--log_freq=1",
            *tiny_policy_args["act"],
        ]
    )
    return out


def rows(res: dict) -> list[dict]:
    return [{k: e[k] for k in EPISODE_KEYS} for e in res["episodes"]]


def test_expert_on_ray_gives_the_local_rows(ray_session, tmp_path):
    """Same seeds -> the same per-episode rows (success, steps, tags, metrics), summary and video names."""
    kw = dict(policy_path=None, task="cube_transfer", n_episodes=4, videos=1, episode_length=120)
    local = evaluate_expert(EvalConfig(output_dir=tmp_path / "local", batch_size=1, **kw), progress=False)
    on_ray = evaluate_expert(
        EvalConfig(output_dir=tmp_path / "ray", batch_size=2, executor="ray", **kw), progress=False
    )
    assert [e["seed"] for e in on_ray["episodes"]] == list(range(EVAL_SEED_START, EVAL_SEED_START + 4))
    assert rows(on_ray) == rows(local)
    assert len({json.dumps(e["metrics"], sort_keys=True) for e in on_ray["episodes"]}) == 4  # seeds differ
    assert on_ray["overall"] == local["overall"]  # success, Wilson interval, metrics, tags: as locally
    assert on_ray["videos"] == local["videos"] == ["videos/episode_0000_seed_1000000.mp4"]
    video = tmp_path / "ray" / on_ray["videos"][0]
    assert video.is_file() and video.stat().st_size > 1000  # written by the worker, on shared storage
    assert sorted(p.name for p in (tmp_path / "ray").iterdir()) == ["eval_info.json", "videos"]
    step = on_ray["latency_ms"]["per_step"]
    assert step["n"] == sum(e["steps"] for e in on_ray["episodes"]) and step["p50"] > 0
    assert on_ray["latency_ms"]["batch_size"] == 1 and "per_chunk" not in on_ray["latency_ms"]
    ex = on_ray["executor"]
    assert ex["name"] == "ray" and ex["workers"] == 2
    (node,) = ex["nodes"]  # one Ray node here: all four episodes, at a positive rate
    assert node["episodes"] == 4 and node["episodes_per_min"] > 0 and node["host"] == socket.gethostname()
    assert "executor" not in local  # the local result keeps today's keys
    on_disk = json.loads((tmp_path / "ray" / "eval_info.json").read_text())
    assert on_disk == json.loads(json.dumps(on_ray))


def test_policy_on_ray_gives_the_local_rows(ray_session, tiny_policy, tmp_path):
    kw = dict(policy_path=tiny_policy, n_episodes=3, batch_size=1, videos=0, episode_length=25)
    local = evaluate(EvalConfig(output_dir=tmp_path / "local", **kw), progress=False)
    on_ray = evaluate(EvalConfig(output_dir=tmp_path / "ray", executor="ray", **kw), progress=False)
    assert rows(on_ray) == rows(local) and on_ray["overall"] == local["overall"]
    assert all(e["steps"] == 25 for e in on_ray["episodes"])
    lat = on_ray["latency_ms"]
    assert lat["per_step"]["n"] == 75 and lat["per_chunk"]["n"] >= 3 and lat["device"] == "cpu"
    assert on_ray["policy"] == local["policy"]


def test_output_dir_not_visible_to_a_worker_is_refused_before_work(ray_session, tmp_path, monkeypatch):
    real = executors.write_marker

    def unseen(path: Path, token: str) -> None:
        real(path, token)
        path.unlink()  # what a worker on another machine, without the mount, sees: no such file

    monkeypatch.setattr(executors, "write_marker", unseen)
    out = tmp_path / "eval"
    cfg = EvalConfig(policy_path=None, output_dir=out, task="cube_transfer", n_episodes=1, executor="ray")
    with pytest.raises(EvalError) as err:
        evaluate_expert(cfg, progress=False)
    message = str(err.value)
    assert "\n" not in message and "--output_dir" in message and "not visible from Ray node" in message
    assert not out.exists()


def test_checkpoint_not_visible_to_a_worker_is_refused(ray_session, tiny_policy, tmp_path, monkeypatch):
    real = executors.ray_probe_task

    def blind(marker: str, token: str, readable=()) -> dict:
        seen = real(marker, token, readable)
        seen["missing"] = readable[0]  # a node that mounts the output dir but not the checkpoint
        return seen

    monkeypatch.setattr(executors, "ray_probe_task", blind)
    out = tmp_path / "eval"
    cfg = EvalConfig(policy_path=tiny_policy, output_dir=out, n_episodes=1, episode_length=5, executor="ray")
    with pytest.raises(EvalError, match=r"--policy.path .* is not visible from Ray node"):
        evaluate(cfg, progress=False)
    assert not out.exists()


def test_ray_not_installed_and_bad_flags(tmp_path, monkeypatch):
    out = tmp_path / "eval"
    kw = dict(policy_path=None, output_dir=out, task="cube_transfer", n_episodes=1)
    with pytest.raises(EvalError, match="--ray-address is for --executor ray"):
        EvalConfig(ray_address="head:6379", **kw).validate()
    with pytest.raises(EvalError, match="--executor must be one of local, ray"):
        EvalConfig(executor="dask", **kw).validate()
    with pytest.raises(EvalError, match="--async_envs is for --executor local"):
        EvalConfig(executor="ray", async_envs=True, **kw).validate()
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    with pytest.raises(EvalError, match=RAY_INSTALL_HINT.replace("[", r"\[").replace("]", r"\]")):
        evaluate_expert(EvalConfig(executor="ray", **kw), progress=False)
    assert not out.exists()


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_unreachable_ray_address_one_line_exit_2(tmp_path):
    out = tmp_path / "eval"
    address = f"127.0.0.1:{_closed_port()}"
    cmd = [sys.executable, "-m", "bimanual.cli.eval", "--expert", "--task", "cube_transfer"]
    cmd += ["--n_episodes", "1", f"--output_dir={out}", "--executor", "ray", "--ray-address", address]
    t = time.monotonic()
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}  # another checkout's plugin may warn
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and f"cannot reach the Ray cluster at {address}" in lines[0], proc.stderr
    assert time.monotonic() - t < 60 and not out.exists()


def test_help_lists_the_executor_flags():
    from bimanual.cli.eval import build_parser

    text = build_parser().format_help()
    assert "--executor {local,ray}" in text and "--ray-address ADDR" in text
