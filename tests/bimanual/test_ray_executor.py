"""Recording and seed mapping on Ray: the same episodes as the local executor, a killed Ray worker,
storage the workers cannot see, an unreachable cluster, Ray not installed.

One local Ray session (2 CPUs) serves the module; episodes are short and state-only.
"""

from __future__ import annotations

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
from bimanual.constants import EPISODE_SEED
from bimanual.dataset_store import read_record_meta, total_episodes, work_dir
from bimanual.executors import RAY_INSTALL_HINT, make_executor, worker_state
from bimanual.recorder import RecordConfig, RecordError, record

COLUMNS = ("action", "observation.state", "observation.environment_state", EPISODE_SEED, "episode_index")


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


def test_scratch_not_visible_to_a_worker_is_refused_before_work(ray_session, tmp_path, monkeypatch):
    """A node that cannot read the driver's marker (the root is not on shared storage): one-line error,
    exit code 2, nothing written."""
    real = executors.write_marker

    def unseen(path: Path, token: str) -> None:
        real(path, token)
        path.unlink()  # what a worker on another machine, without the mount, sees: no such file

    monkeypatch.setattr(executors, "write_marker", unseen)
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


def test_unreachable_ray_address_one_line_exit_2(tmp_path):
    root = tmp_path / "ds"
    address = f"127.0.0.1:{_closed_port()}"
    cmd = [sys.executable, "-m", "bimanual.cli.record", "--task", "cube_transfer", "--episodes", "1"]
    cmd += ["--cameras", "none", "--root", str(root), "--executor", "ray", "--ray-address", address]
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


def test_help_lists_the_executor_flags():
    from bimanual.cli.record import build_parser

    text = build_parser().format_help()
    assert "--executor {local,ray}" in text and "--ray-address ADDR" in text
