"""Recording, evaluation and seed mapping on Ray: the same episodes as the local executor, the same
evaluation rows as a local run with batch size 1 (the scripted expert and a tiny trained policy), a
killed Ray worker, storage the workers cannot see, an unreachable cluster, Ray not installed.

One local Ray session (2 CPUs) serves the module; episodes are short and state-only.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import ray

from bimanual import executors
from bimanual.constants import EPISODE_SEED, EVAL_SEED_START
from bimanual.dataset_store import read_record_meta, total_episodes, work_dir
from bimanual.evaluate import EvalConfig, EvalError, evaluate, evaluate_expert
from bimanual.executors import RAY_INSTALL_HINT, make_executor, worker_state
from bimanual.recorder import RecordConfig, RecordError, record

COLUMNS = ("action", "observation.state", "observation.environment_state", EPISODE_SEED, "episode_index")
ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def ray_session():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    # The rows function below lives in this test module, which Ray's workers cannot import by name.
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    yield ray
    ray.cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
    ray.shutdown()


def short_cfg(root: Path, executor: str, episodes: int = 4, steps: int = 60, **kw) -> RecordConfig:
    return RecordConfig(
        task="cube_transfer",
        repo_id="me/ray",
        episodes=episodes,
        root=root,
        workers=2,
        cameras=(),
        seed=0,
        keep_failed=True,
        merge_every_s=0,
        task_options={"episode_steps": steps},
        executor=executor,
        **kw,
    )


def columns(root: Path) -> dict[str, np.ndarray]:
    files = sorted((root / "data").glob("chunk-*/file-*.parquet"))
    tables = [pq.read_table(f, columns=list(COLUMNS)).to_pydict() for f in files]
    return {k: np.concatenate([np.asarray(t[k]) for t in tables]) for k in COLUMNS}


def test_ray_writes_the_same_episodes_as_local(ray_session, tmp_path):
    """Same seeds -> the same actions and states bit for bit, Ray against the local executor."""
    local = record(short_cfg(tmp_path / "local", "local"), progress=False, log=lambda *_: None)
    on_ray = record(short_cfg(tmp_path / "ray", "ray"), progress=False, log=lambda *_: None)
    assert local.kept == on_ray.kept == 4
    a, b = columns(tmp_path / "local"), columns(tmp_path / "ray")
    assert len(a["action"]) == 4 * 60
    for key in COLUMNS:
        assert a[key].dtype == b[key].dtype and np.array_equal(a[key], b[key]), key
    assert read_record_meta(tmp_path / "ray")["episode_seeds"] == [0, 1, 2, 3]
    assert on_ray.executor == "ray" and local.executor == "local"
    (node,) = on_ray.nodes  # one Ray node here: all four episodes, at a positive rate
    assert node["episodes"] == 4 and node["episodes_per_min"] > 0 and node["node"] != "local"
    assert node["host"] == socket.gethostname()
    assert not work_dir(tmp_path / "ray").exists()


def test_killed_ray_worker_redoes_its_episode_once(ray_session, tmp_path):
    """kill -9 of the Ray worker process in the middle of an episode: Ray runs the task again, the
    half-written shard is discarded, and the dataset holds every seed once."""
    root = tmp_path / "ds"
    claims = work_dir(root) / "ray" / "claims"
    shards = work_dir(root) / "shards"
    killed: list[int] = []

    def kill_one() -> None:
        seen: set[str] = set()
        deadline = time.monotonic() + 300
        while not killed and time.monotonic() < deadline:
            for claim in sorted(claims.glob("*.pid")) if claims.is_dir() else []:
                if claim.name in seen:
                    continue
                seen.add(claim.name)
                pid = int(claim.read_text())
                os.kill(pid, signal.SIGSTOP)  # hold it still while we look at its shard
                name = claim.name.removesuffix(".pid")
                if (shards / name).is_dir():  # finished already: not mid-episode, let it go
                    os.kill(pid, signal.SIGCONT)
                    continue
                os.kill(pid, signal.SIGKILL)
                killed.append(int(name.rsplit("-", 1)[1]))
                return
            time.sleep(0.02)

    killer = threading.Thread(target=kill_one, daemon=True)
    killer.start()
    summary = record(short_cfg(root, "ray", episodes=3, steps=100), progress=False, log=lambda *_: None)
    killer.join(timeout=5)
    assert len(killed) == 1, "no Ray worker was caught mid-episode"
    assert summary.redone_seeds == killed and summary.worker_deaths == 1
    assert sorted(summary.kept_seeds) == [0, 1, 2] and summary.kept == summary.attempted == 3
    assert total_episodes(root) == 3
    assert read_record_meta(root)["episode_seeds"] == [0, 1, 2]
    data = columns(root)
    pairs = zip(data["episode_index"], data[EPISODE_SEED], strict=True)
    firsts = {int(ep): int(np.ravel(seed)[0]) for ep, seed in pairs}
    assert firsts == {0: 0, 1: 1, 2: 2} and len(data["action"]) == 3 * 100  # no duplicate, no loss
    assert not work_dir(root).exists()


@pytest.fixture
def marker_unseen(monkeypatch):
    """Ray nodes do not see the driver's marker file, as a worker on another machine without the mount."""
    real = executors.write_marker

    def unseen(path: Path, token: str) -> None:
        real(path, token)
        path.unlink()  # what that worker sees: no such file

    monkeypatch.setattr(executors, "write_marker", unseen)


def test_scratch_not_visible_to_a_worker_is_refused_before_work(ray_session, tmp_path, marker_unseen):
    """A node that cannot read the driver's marker (the root is not on shared storage): one-line error,
    exit code 2, nothing written."""
    root = tmp_path / "ds"
    with pytest.raises(RecordError) as err:
        record(short_cfg(root, "ray", episodes=1), progress=False, log=lambda *_: None)
    message = str(err.value)
    assert err.value.exit_code == 2 and "\n" not in message
    assert "not visible from Ray node" in message and "FileNotFoundError" in message
    assert not root.exists() and not work_dir(root).exists()


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("verb", ["record", "eval"])
def test_unreachable_ray_address_one_line_exit_2(verb, tmp_path):
    root = tmp_path / "ds"
    address = f"127.0.0.1:{_closed_port()}"
    cmd = [sys.executable, "-m", f"bimanual.cli.{verb}", "--task", "cube_transfer"]
    if verb == "record":
        cmd += ["--episodes", "1", "--cameras", "none", "--root", str(root)]
    else:
        cmd += ["--expert", "--n_episodes", "1", f"--output_dir={root}"]
    cmd += ["--executor", "ray", "--ray-address", address]
    t = time.monotonic()
    # Python warnings off: a plugin of another checkout in the same environment may warn; Ray's own
    # client logs (written by its C++ core, not warnings) must not show.
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and f"cannot reach the Ray cluster at {address}" in lines[0], proc.stderr
    assert time.monotonic() - t < 60
    assert not root.exists() and not work_dir(root).exists()


def test_ray_not_installed_names_the_extra(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    root = tmp_path / "ds"
    with pytest.raises(RecordError) as err:
        record(short_cfg(root, "ray", episodes=1), progress=False, log=lambda *_: None)
    assert err.value.exit_code == 2 and RAY_INSTALL_HINT in str(err.value)
    assert not root.exists() and not work_dir(root).exists()


def test_bad_executor_flags(tmp_path):
    with pytest.raises(RecordError, match="--executor must be one of local, ray"):
        short_cfg(tmp_path / "a", "dask").validate()
    with pytest.raises(RecordError, match="--ray-address is for --executor ray"):
        short_cfg(tmp_path / "a", "local", ray_address="head:6379").validate()
    with pytest.raises(executors.ExecutorError, match="must be HOST:PORT"):
        executors.check_reachable("head-without-port")


def expert_row(payload: dict, seed: int) -> dict:
    """An evaluation-style row: the scripted expert on one seed (the env built once per worker)."""
    from sim_tasks import EXPERTS
    from sim_tasks.env import BimanualEnv

    env = worker_state(repr(sorted(payload.items())), lambda: BimanualEnv("cube_transfer", obs_type="state"))
    obs, _ = env.reset(seed=seed)
    expert = EXPERTS.get("cube_transfer")(env)
    expert.reset(env.np_random)
    for _ in range(payload["steps"]):
        obs, _, _, _, info = env.step(expert.act(obs))
    return {"seed": seed, "state": obs["environment_state"].tolist(), "stage": info.get("stage")}


def test_map_seeds_same_rows_in_seed_order(ray_session):
    """The evaluation entry point: rows in the order of the seeds given, identical on both executors."""
    seeds = [7, 3, 5, 4]
    got = {}
    for name in ("local", "ray"):
        with make_executor(name) as ex:
            ex.start(2, len(seeds))
            arrived: list[int] = []
            on_row = arrived.append
            got[name] = ex.map_seeds(expert_row, {"steps": 30}, seeds, on_row=lambda s, _r, f=on_row: f(s))
            assert sorted(arrived) == sorted(seeds)
            assert sum(n.episodes for n in ex.nodes()) == len(seeds)
    assert [r["seed"] for r in got["ray"]] == seeds
    assert got["ray"] == got["local"]
    assert len({tuple(r["state"]) for r in got["ray"]}) == len(seeds)  # seeds differ, rows too


@pytest.mark.parametrize("verb", ["record", "eval"])
def test_help_lists_the_executor_flags(verb):
    import importlib

    text = importlib.import_module(f"bimanual.cli.{verb}").build_parser().format_help()
    assert "--executor {local,ray}" in text and "--ray-address ADDR" in text


# ----- evaluation -----

EPISODE_KEYS = ("seed", "success", "steps", "failure_tags", "metrics")


def episode_rows(res: dict) -> list[dict]:
    return [{k: e[k] for k in EPISODE_KEYS} for e in res["episodes"]]


@pytest.fixture(scope="module")
def tiny_policy(tmp_path_factory, demo_config, tiny_policy_args) -> Path:
    """A two-step state ACT training on one 40-step demo (seconds on a CPU)."""
    from bimanual.train import train

    base = tmp_path_factory.mktemp("ray_eval")
    data = base / "local" / "one_demo"
    record(demo_config(data), progress=False, log=lambda *_: None)
    out = base / "act"
    flags = ["--steps=2", "--batch_size=2", "--save_freq=2", "--log_freq=1", *tiny_policy_args["act"]]
    dataset = ["--dataset.repo_id=local/one_demo", f"--dataset.root={data}"]
    train([f"--config={ROOT}/configs/train/cube_transfer_act.yaml", *dataset, f"--output_dir={out}", *flags])
    return out


def test_expert_eval_on_ray_gives_the_local_rows(ray_session, tmp_path):
    """Same seeds -> the same per-episode rows (success, steps, tags, metrics), summary and video names."""
    kw = dict(policy_path=None, task="cube_transfer", n_episodes=4, videos=1, episode_length=120)
    local = evaluate_expert(EvalConfig(output_dir=tmp_path / "local", batch_size=1, **kw), progress=False)
    on_ray = evaluate_expert(
        EvalConfig(output_dir=tmp_path / "ray", batch_size=2, executor="ray", **kw), progress=False
    )
    assert [e["seed"] for e in on_ray["episodes"]] == list(range(EVAL_SEED_START, EVAL_SEED_START + 4))
    assert episode_rows(on_ray) == episode_rows(local)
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
    assert json.loads((tmp_path / "ray" / "eval_info.json").read_text()) == json.loads(json.dumps(on_ray))


def test_eval_cli_on_ray_prints_the_throughput_per_node(ray_session, tmp_path, capsys):
    from bimanual.cli.eval import main

    args = ["--expert", "--task=cube_transfer", "--n_episodes=2", "--batch_size=2", "--episode_length=20"]
    assert main([*args, "--videos=0", f"--output_dir={tmp_path / 'e'}", "--executor=ray"]) == 0
    out = capsys.readouterr().out
    assert f"throughput on {socket.gethostname()} (Ray node " in out and ": 2 episodes, " in out
    assert "(batch 1, cpu)" in out


def test_policy_eval_on_ray_gives_the_local_rows(ray_session, tiny_policy, tmp_path):
    kw = dict(policy_path=tiny_policy, n_episodes=3, batch_size=1, videos=0, episode_length=25)
    local = evaluate(EvalConfig(output_dir=tmp_path / "local", **kw), progress=False)
    on_ray = evaluate(EvalConfig(output_dir=tmp_path / "ray", executor="ray", **kw), progress=False)
    assert episode_rows(on_ray) == episode_rows(local) and on_ray["overall"] == local["overall"]
    assert all(e["steps"] == 25 for e in on_ray["episodes"]) and on_ray["policy"] == local["policy"]
    lat = on_ray["latency_ms"]
    assert lat["per_step"]["n"] == 75 and lat["per_chunk"]["n"] >= 3 and lat["device"] == "cpu"


def test_eval_output_dir_not_visible_to_a_worker_is_refused(ray_session, tmp_path, marker_unseen):
    out = tmp_path / "eval"
    cfg = EvalConfig(policy_path=None, output_dir=out, task="cube_transfer", n_episodes=1, executor="ray")
    with pytest.raises(EvalError) as err:
        evaluate_expert(cfg, progress=False)
    message = str(err.value)
    assert "\n" not in message and "--output_dir" in message and "not visible from Ray node" in message
    assert not out.exists()


def test_eval_checkpoint_not_visible_to_a_worker_is_refused(ray_session, tiny_policy, tmp_path, monkeypatch):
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


def test_eval_bad_executor_flags_and_ray_not_installed(tmp_path, monkeypatch):
    out = tmp_path / "eval"
    kw = dict(policy_path=None, output_dir=out, task="cube_transfer", n_episodes=1)
    with pytest.raises(EvalError, match="--ray-address is for --executor ray"):
        EvalConfig(ray_address="head:6379", **kw).validate()
    with pytest.raises(EvalError, match="--executor must be one of local, ray"):
        EvalConfig(executor="dask", **kw).validate()
    with pytest.raises(EvalError, match="--async_envs is for --executor local"):
        EvalConfig(executor="ray", async_envs=True, **kw).validate()
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    with pytest.raises(EvalError) as err:
        evaluate_expert(EvalConfig(executor="ray", **kw), progress=False)
    assert RAY_INSTALL_HINT in str(err.value) and not out.exists()
