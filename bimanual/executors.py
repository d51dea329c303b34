"""Where episodes run: worker processes on this machine (``local``) or tasks on a Ray cluster (``ray``).

An :class:`Executor` is made by :func:`make_executor`, started once (:meth:`Executor.start`: how many
workers, and for Ray the connection, before anything is written), and closed at the end. It offers two
ways to run episodes:

* :meth:`Executor.record_pool`: the recorder's pool (:class:`EpisodePool`). Locally it is
  :class:`bimanual.record_pool.WorkerPool`; on Ray each seed the driver hands out becomes one Ray task
  that records that episode into its shard, in the shard format of :mod:`bimanual.dataset_store`, on
  storage every node sees (the dataset's scratch directory next to the root). The driver keeps the
  lock, the merge in seed order and the atomic swap, so both executors write the same dataset.
* :meth:`Executor.map_seeds`: ``fn(payload, seed) -> row`` over seeds, rows back in seed order (for
  evaluation and rollouts: "run these seeds, return per-episode rows"). ``fn`` must be a module-level
  function of an installed package (it is imported by name in the workers); :func:`worker_state` keeps
  what it builds (envs, a policy) for the next seed the same worker process runs.

Evaluation (and DAgger rollouts) call it like this; ``eval_episode`` is a module-level function that
builds its env and policy through :func:`worker_state` and seeds torch from ``seed``, so that a row
does not depend on which worker ran it::

    with make_executor(cfg.executor, cfg.ray_address) as ex:
        ex.start(cfg.batch_size, len(seeds))
        ex.check_shared(out_dir / ".ray-check", flag="--output_dir", readable=[(ckpt, "--policy.path")])
        rows = ex.map_seeds(eval_episode, payload, seeds, on_row=lambda seed, row: bar.update(1))
    overall = summarize([r["episode"] for r in rows])  # success, Wilson interval, metrics, tags

Ray retries: a task whose worker process or node dies runs once more (``RAY_MAX_RETRIES``). Recording
stays exact under retries because a shard is idempotent by seed: a retry that finds its seed's finished
shard returns it, and a half-written one (``<shard>.tmp``) is discarded by :func:`shard_writer`. Each
task writes its process id to a claim file first (``<scratch>/ray/claims/<shard>.pid``), which is how
a retry knows it is one and how a test finds the process to kill.

Ray is an optional dependency (``pip install 'bimanual[ray]'``), imported only when asked for.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import secrets
import shutil
import socket
import sys
import time
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Protocol

from bimanual.dataset_store import shard_frames, shard_name
from bimanual.errors import StageError
from bimanual.record_pool import WorkerPool, plan_workers

EXECUTORS = ("local", "ray")
RAY_INSTALL_HINT = "pip install 'bimanual[ray]'"
#: runs of a Ray task after the first when its worker process or node dies: an episode is redone once
RAY_MAX_RETRIES = 1
#: seconds to wait for a Ray cluster's address to answer before giving up on it
CONNECT_TIMEOUT_S = 5.0
#: seconds every node gets to answer the scratch-visibility probe (a fresh worker process imports first)
PROBE_TIMEOUT_S = 180.0
#: the scratch subdirectory that holds the Ray executor's marker and claim files
RAY_SCRATCH = "ray"

Row = dict[str, Any]


class ExecutorError(StageError):
    """An executor that cannot run: Ray missing, a cluster out of reach, storage the workers cannot see."""


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0].strip() if text else type(exc).__name__


def _row_error(seed: int, exc: BaseException) -> ExecutorError:
    """The error of a map_seeds row whose function raised ``exc``."""
    return ExecutorError(f"seed {seed}: {type(exc).__name__}: {_first_line(exc)}")


# ---------------------------------------------------------------------------------------------
# worker-side helpers
# ---------------------------------------------------------------------------------------------

#: what this worker process built for the payload it serves (one entry; see worker_state)
_WORKER_STATE: dict[str, Any] = {}


def worker_state[T](key: str, build: Callable[[], T]) -> T:
    """What ``build()`` returns, built once per worker process for ``key`` (e.g. the payload as JSON).

    Ray and the local process pool reuse a worker process for many seeds; envs and a policy take
    seconds to build, an episode not much more. A new key drops the previous one's objects.
    """
    if key not in _WORKER_STATE:
        _WORKER_STATE.clear()
        _WORKER_STATE[key] = build()
    return _WORKER_STATE[key]


def _where() -> dict[str, Any]:
    """The node and process a Ray task runs in."""
    import ray

    return {"node": ray.get_runtime_context().get_node_id(), "host": socket.gethostname(), "pid": os.getpid()}


def _recorder_envs(payload: dict[str, Any]):
    from bimanual.record_worker import _quiet_worker, build_envs

    _quiet_worker()
    return build_envs(payload)


def ray_record_task(
    payload: dict[str, Any], shard_root: str, run_id: str, seed: int, claims: str
) -> tuple[str, int, Any, dict[str, Any]]:
    """One Ray task: record episode ``seed`` into its shard under ``shard_root``.

    Returns ``(kind, seed, data, where)``: ``kind`` and ``data`` as a local worker answers
    (:mod:`bimanual.record_worker`), ``where`` the node, host and process, with ``retried`` when an
    earlier run of this task was interrupted (its worker died) and ``elapsed_s``.
    """
    from bimanual.record_worker import record_seed

    start = time.monotonic()
    where = _where()
    if not Path(shard_root).is_dir():  # a node that joined after the probe and mounts nothing there
        why = f"the scratch directory {shard_root} is not visible on Ray node {where['host']}"
        return "fatal", seed, why, where
    claim = Path(claims) / f"{shard_name(run_id, seed)}.pid"
    where["retried"] = claim.exists()
    claim.write_text(f"{os.getpid()}\n")
    shard = Path(shard_root) / shard_name(run_id, seed)
    if shard.is_dir():  # an earlier run finished the shard and died before answering
        where["elapsed_s"] = time.monotonic() - start
        return "kept", seed, {"frames": shard_frames(shard), "success": None, "reused": True}, where
    try:
        envs = worker_state(json.dumps(payload, sort_keys=True), lambda: _recorder_envs(payload))
    except Exception as exc:
        return "fatal", seed, f"{type(exc).__name__}: {exc}", where
    kind, data = record_seed(envs, payload, Path(shard_root), run_id, seed)
    where["elapsed_s"] = time.monotonic() - start
    return kind, seed, data, where


def ray_probe_task(marker: str, token: str, readable: Sequence[str] = ()) -> dict[str, Any]:
    """Whether this node reads ``token`` from the driver's ``marker`` file, and the first of the
    ``readable`` paths it does not see (``missing``, None when it sees them all)."""
    where = _where()
    try:
        where["ok"] = Path(marker).read_text() == token
        where["why"] = None if where["ok"] else "another run's marker"
    except OSError as exc:
        where["ok"], where["why"] = False, f"{type(exc).__name__}: {exc.strerror or exc}"
    where["missing"] = next((p for p in readable if not Path(p).exists()), None)
    return where


def ray_map_task(fn: Callable[[dict[str, Any], int], Row], payload: dict[str, Any], seed: int) -> tuple:
    """One Ray task of :meth:`RayExecutor.map_seeds`: the row and where it was computed."""
    return fn(payload, seed), _where()


def write_marker(path: Path, token: str) -> None:
    """Write the visibility marker the probe tasks read (a plain write: what a worker sees is the test)."""
    path.write_text(token)


# ---------------------------------------------------------------------------------------------
# the interface
# ---------------------------------------------------------------------------------------------


class EpisodePool(Protocol):
    """What the recorder's main loop drives (:class:`bimanual.record_pool.WorkerPool` is one).

    ``workers`` are slots with a ``seed`` attribute (None when idle); :meth:`poll` returns
    ``(kind, seed, data)`` events: those of :mod:`bimanual.record_worker`, ``died`` (a local worker
    process exited; data its exit code), ``redone`` (a Ray task ran again after its worker died; data
    the host) and ``lost`` (a Ray task failed for good; data why).
    """

    workers: list[Any]

    def spawn(self) -> None: ...

    def idle(self) -> list[Any]: ...

    def assign(self, worker: Any, seed: int) -> None: ...

    def poll(self, timeout: float) -> list[tuple[str, int | None, Any]]: ...

    def stop(self, now: bool) -> None: ...

    def describe(self) -> str: ...


@dataclass
class NodeCount:
    """Episodes one node finished and its rate (the per-node throughput of a summary).

    ``node`` is the Ray node id, or ``local`` for this machine's worker processes.
    """

    node: str
    host: str
    episodes: int
    episodes_per_min: float

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def throughput_line(node: dict[str, Any]) -> str:
    """A summary's line for one node (a :meth:`NodeCount.to_dict`)."""
    where = node["host"] if node["node"] == "local" else f"{node['host']} (Ray node {node['node'][:8]})"
    return f"throughput on {where}: {node['episodes']} episodes, {node['episodes_per_min']:.1f} per minute"


class NodeTally:
    """Episodes per node, each node's rate taken from the tally's start to its own last episode."""

    def __init__(self) -> None:
        self.started = time.monotonic()
        #: (node id, host) -> [episodes, when its last one finished]
        self._nodes: dict[tuple[str, str], list[float]] = {}

    def add(self, node: str, host: str) -> None:
        now = time.monotonic()
        entry = self._nodes.setdefault((node, host), [0, now])
        entry[0] += 1
        entry[1] = now

    def counts(self) -> list[NodeCount]:
        """One entry per node, by host then node id."""
        out = []
        for (node, host), (n, last) in sorted(self._nodes.items(), key=lambda kv: (kv[0][1], kv[0][0])):
            out.append(NodeCount(node, host, int(n), 60 * n / max(last - self.started, 1e-9)))
        return out


class Executor(ABC):
    """Runs episodes on workers; see the module docstring. Use as a context manager or call close()."""

    name: str = ""

    def __init__(self) -> None:
        self.workers = 0
        #: rows each node returned through map_seeds (from the first call on)
        self._tally: NodeTally | None = None

    @abstractmethod
    def start(self, requested: int, episodes: int) -> tuple[int, str | None]:
        """Get ready to run; returns how many workers run at once and a one-line note when fewer
        than ``requested`` (ExecutorError when the executor cannot run at all)."""

    @abstractmethod
    def check_shared(
        self, scratch: Path, *, flag: str = "--root", readable: Sequence[tuple[Path, str]] = ()
    ) -> None:
        """ExecutorError unless every worker sees ``scratch`` (a directory the driver writes in, created
        here; the recorder's work directory) and each path of ``readable`` (``(path, flag)`` pairs: what
        the workers only read, such as a checkpoint). The error names ``flag`` (the option that put
        ``scratch`` where it is) or the pair's."""

    @abstractmethod
    def record_pool(self, payload: dict[str, Any], shard_root: Path, run_id: str) -> EpisodePool:
        """The recorder's pool for one run (its slots are added with ``spawn``)."""

    def map_seeds(
        self,
        fn: Callable[[dict[str, Any], int], Row],
        payload: dict[str, Any],
        seeds: Sequence[int],
        on_row: Callable[[int, Row], None] | None = None,
    ) -> list[Row]:
        """``fn(payload, seed)`` for every seed on the workers; the rows in the order of ``seeds``.

        ``on_row(seed, row)`` is called in the driver as each row arrives (a progress bar). A seed
        whose worker died is run again (Ray: once, by Ray; local: ExecutorError, the pool is broken).
        A row's computation that raises is an ExecutorError naming the seed and the exception.
        """
        if self._tally is None:
            self._tally = NodeTally()
        if not seeds:
            return []
        rows: dict[int, Row] = {}
        # closed at once when on_row raises (Ctrl-C in a progress bar): the tasks in flight stop now
        with contextlib.closing(self._rows(fn, payload, list(seeds))) as arriving:
            for seed, row, node, host in arriving:
                rows[seed] = row
                self._tally.add(node, host)
                if on_row is not None:
                    on_row(seed, row)
        return [rows[s] for s in seeds]

    @abstractmethod
    def _rows(
        self, fn: Callable[[dict[str, Any], int], Row], payload: dict[str, Any], seeds: list[int]
    ) -> Iterator[tuple[int, Row, str, str]]:
        """``(seed, row, node id, host)`` for each seed as its row arrives, in any order; what is still
        running is stopped when the iterator is closed early."""

    def nodes(self) -> list[NodeCount]:
        """Rows per node of the map_seeds calls so far, with each node's rows per minute."""
        return self._tally.counts() if self._tally is not None else []

    @abstractmethod
    def close(self) -> None:
        """Release what :meth:`start` took (a Ray session this executor started)."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def check_flags(name: str, address: str | None) -> None:
    """ExecutorError for an unknown executor, or a Ray address without ``--executor ray``."""
    if name not in EXECUTORS:
        raise ExecutorError(f"--executor must be one of {', '.join(EXECUTORS)}, got {name!r}")
    if address is not None and name != "ray":
        raise ExecutorError("--ray-address is for --executor ray")
    if address is not None and not address.strip():
        raise ExecutorError("--ray-address must not be empty")


def make_executor(name: str, address: str | None = None) -> Executor:
    """The executor called ``name`` (``local`` or ``ray``); ``address`` is the Ray cluster's, or None to
    start Ray on this machine. Nothing is started before :meth:`Executor.start`."""
    check_flags(name, address)
    return LocalExecutor() if name == "local" else RayExecutor(address)


# ---------------------------------------------------------------------------------------------
# local
# ---------------------------------------------------------------------------------------------


def _init_local_worker() -> None:
    from bimanual.record_worker import _quiet_worker

    _quiet_worker()


class LocalExecutor(Executor):
    """Worker processes on this machine, capped by its cores and memory."""

    name = "local"

    def start(self, requested: int, episodes: int) -> tuple[int, str | None]:
        self.workers, note = plan_workers(requested, episodes)
        return self.workers, note

    def check_shared(
        self, scratch: Path, *, flag: str = "--root", readable: Sequence[tuple[Path, str]] = ()
    ) -> None:
        """Nothing to check: the workers are this machine's processes."""

    def record_pool(self, payload: dict[str, Any], shard_root: Path, run_id: str) -> WorkerPool:
        return WorkerPool(payload, shard_root, run_id)

    def close(self) -> None:
        """Nothing to release: each pool stops its own processes."""

    def _rows(
        self, fn: Callable[[dict[str, Any], int], Row], payload: dict[str, Any], seeds: list[int]
    ) -> Iterator[tuple[int, Row, str, str]]:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed
        from concurrent.futures.process import BrokenProcessPool

        host = socket.gethostname()
        ctx = mp.get_context("spawn")
        n = max(1, min(self.workers or 1, len(seeds)))
        with ProcessPoolExecutor(n, mp_context=ctx, initializer=_init_local_worker) as pool:
            futures = {pool.submit(fn, payload, seed): seed for seed in seeds}
            try:
                for fut in as_completed(futures):
                    seed = futures[fut]
                    try:
                        row = fut.result()
                    except BrokenProcessPool:
                        raise
                    except Exception as exc:
                        raise _row_error(seed, exc) from None
                    yield seed, row, "local", host
            except BrokenProcessPool:
                raise ExecutorError("a worker process died; its episodes were not run") from None
            finally:
                for fut in futures:
                    fut.cancel()


# ---------------------------------------------------------------------------------------------
# Ray
# ---------------------------------------------------------------------------------------------


def _import_ray():
    try:
        import ray
    except ImportError:
        raise ExecutorError(f"--executor ray needs Ray, which is not installed: {RAY_INSTALL_HINT}") from None
    return ray


def check_reachable(address: str, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
    """ExecutorError unless something listens at a ``HOST:PORT`` (or ``ray://HOST:PORT``) address.

    ``ray.init`` retries an address that does not answer for minutes; a plain connect says it at once.
    ``auto`` (the cluster started on this machine with ``ray start``) is left to Ray, which fails fast.
    """
    if address == "auto":
        return
    hostport = address.removeprefix("ray://")
    host, sep, port = hostport.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise ExecutorError(f"--ray-address must be HOST:PORT, ray://HOST:PORT or auto, got {address!r}")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            pass
    except OSError as exc:
        why = exc.strerror or type(exc).__name__
        raise ExecutorError(
            f"cannot reach the Ray cluster at {address} ({why}); start it with `ray start --head` "
            "or check --ray-address"
        ) from None


@contextlib.contextmanager
def _stderr_captured() -> Iterator[Path]:
    """Send file descriptor 2 (where Ray's C++ client logs) to a temporary file for the duration."""
    import tempfile

    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.NamedTemporaryFile(prefix="bimanual-ray-", suffix=".log") as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield Path(tmp.name)
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)


def _connect_error(address: str, exc: BaseException, log: str) -> str:
    """The one-line error for a cluster that answers but cannot be joined, with the likely cause."""
    if "InvalidAuthToken" in log or "Unauthenticated" in log:
        why = (
            "it asks for a token: set RAY_AUTH_MODE=token and this cluster's token "
            "(RAY_AUTH_TOKEN, or ~/.ray/auth_token from `ray get-auth-token` on the head)"
        )
    else:
        why = _first_line(exc)
    return f"cannot connect to the Ray cluster at {address}: {why}"


class RayExecutor(Executor):
    """Ray tasks, on a cluster at ``address`` or on a Ray started here with one CPU per worker.

    A Ray session already open in this process (``ray.init`` by the caller) is used as it is, and left
    open at the end; a session this executor opened is shut down by :meth:`close`.
    """

    name = "ray"

    def __init__(self, address: str | None = None) -> None:
        super().__init__()
        self.address = address
        self._ray: Any = None
        self._owned = False

    def start(self, requested: int, episodes: int) -> tuple[int, str | None]:
        ray = _import_ray()
        self._ray = ray
        note = None
        if self.address is not None:
            check_reachable(self.address)
        if not ray.is_initialized():
            quiet = {"log_to_driver": False, "logging_level": logging.ERROR}
            if self.address is not None:
                # Workers on other machines start from `ray start`'s environment: render headless
                # (mujoco picks its GL backend when imported) and keep lerobot off the Hub.
                env = {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "HF_HUB_OFFLINE": "1"}
                # Ray's client logs each failed retry on stderr; keep them for the one-line error instead.
                with _stderr_captured() as log:
                    try:
                        ray.init(address=self.address, runtime_env={"env_vars": env}, **quiet)
                    except Exception as exc:  # ConnectionError, RuntimeError: the cluster is no use
                        raise ExecutorError(_connect_error(self.address, exc, log.read_text())) from None
            else:
                # "local": a new Ray here even where RAY_ADDRESS names a cluster
                n, note = plan_workers(requested, episodes)
                try:
                    ray.init(address="local", num_cpus=n, include_dashboard=False, **quiet)
                except Exception as exc:
                    raise ExecutorError(f"cannot start Ray on this machine: {_first_line(exc)}") from None
            self._owned = True
        cpus = int(ray.cluster_resources().get("CPU", 0))
        if cpus < 1:
            raise ExecutorError("the Ray cluster has no CPUs for tasks (add workers: `ray start --address`)")
        n = min(requested, episodes)
        if n > cpus:
            n = cpus
            note = note or f"note: --workers {requested} capped to {cpus} (the Ray cluster's CPUs)"
        self.workers = n
        return n, note

    def _nodes(self) -> list[dict[str, Any]]:
        return [n for n in self._ray.nodes() if n.get("Alive") and n.get("Resources", {}).get("CPU", 0) > 0]

    def check_shared(
        self, scratch: Path, *, flag: str = "--root", readable: Sequence[tuple[Path, str]] = ()
    ) -> None:
        """Every node with CPUs reads the marker the driver writes in ``scratch`` and sees ``readable``,
        or ExecutorError (``scratch`` is left as it was found)."""
        from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

        ray = self._ray
        mine = Path(scratch).resolve() / RAY_SCRATCH
        shutil.rmtree(mine, ignore_errors=True)  # a crashed run's claims: we hold the lock
        mine.mkdir(parents=True)
        marker, token = mine / "visible", secrets.token_hex(8)
        write_marker(marker, token)
        probe = ray.remote(ray_probe_task)
        refs = {
            probe.options(
                num_cpus=0,
                max_retries=RAY_MAX_RETRIES,
                scheduling_strategy=NodeAffinitySchedulingStrategy(n["NodeID"], soft=False),
            ).remote(str(marker), token, [str(Path(p).resolve()) for p, _ in readable]): n
            for n in self._nodes()
        }
        flags = {str(Path(p).resolve()): f for p, f in readable}
        _, pending = ray.wait(list(refs), num_returns=len(refs), timeout=PROBE_TIMEOUT_S)
        try:
            if pending:
                hosts = ", ".join(sorted(refs[r]["NodeManagerHostname"] for r in pending))
                raise ExecutorError(f"Ray node(s) {hosts} did not answer within {PROBE_TIMEOUT_S:.0f} s")
            for ref, node in refs.items():
                host = node.get("NodeManagerHostname", "?")
                try:
                    seen = ray.get(ref)
                except ray.exceptions.RayError as exc:
                    raise ExecutorError(
                        f"Ray node {host} cannot run bimanual's tasks ({_first_line(exc)}); install bimanual "
                        "in the same environment on every node"
                    ) from None
                if not seen["ok"]:
                    what = "the dataset's scratch directory" if flag == "--root" else f"{flag}"
                    raise ExecutorError(
                        f"{what} {Path(scratch).resolve()} is not visible from Ray node {host} "
                        f"({node['NodeID'][:8]}: {seen['why']}); put {flag} on storage that every node "
                        "mounts at the same path"
                    )
                if seen["missing"] is not None:
                    raise ExecutorError(
                        f"{flags[seen['missing']]} {seen['missing']} is not visible from Ray node {host} "
                        f"({node['NodeID'][:8]}); put it on storage that every node mounts at the same path"
                    )
        except ExecutorError:
            shutil.rmtree(mine, ignore_errors=True)
            raise
        marker.unlink()

    def record_pool(self, payload: dict[str, Any], shard_root: Path, run_id: str) -> RayPool:
        claims = Path(shard_root).resolve().parent / RAY_SCRATCH / "claims"
        claims.mkdir(parents=True, exist_ok=True)
        return RayPool(self._ray, payload, Path(shard_root).resolve(), run_id, claims)

    def _rows(
        self, fn: Callable[[dict[str, Any], int], Row], payload: dict[str, Any], seeds: list[int]
    ) -> Iterator[tuple[int, Row, str, str]]:
        ray = self._ray
        task = ray.remote(ray_map_task).options(num_cpus=1, max_retries=RAY_MAX_RETRIES)
        fn_ref, payload_ref = ray.put(fn), ray.put(payload)
        # At most `workers` tasks in flight, so that a long list of seeds does not flood the scheduler.
        todo: deque[int] = deque(seeds)
        busy: dict[Any, int] = {}
        try:
            while todo or busy:
                while todo and len(busy) < max(1, self.workers):
                    seed = todo.popleft()
                    busy[task.remote(fn_ref, payload_ref, seed)] = seed
                ready, _ = ray.wait(list(busy), num_returns=1)
                for ref in ready:
                    seed = busy.pop(ref)
                    try:
                        row, where = ray.get(ref)
                    except ray.exceptions.RayTaskError as exc:  # raised by fn: say what, not Ray's frame
                        cause = exc.cause if isinstance(exc.cause, BaseException) else exc
                        raise _row_error(seed, cause) from None
                    except ray.exceptions.RayError as exc:
                        why = _first_line(exc)
                        raise ExecutorError(f"seed {seed} failed after its retry: {why}") from None
                    yield seed, row, where["node"], where["host"]
        finally:
            for ref in busy:
                with contextlib.suppress(Exception):
                    ray.cancel(ref, force=True)

    def close(self) -> None:
        if self._owned and self._ray is not None:
            self._ray.shutdown()
            self._owned = False


@dataclass
class _TaskSlot:
    """One of the recorder's ``workers`` on Ray: a seed in flight as a task (or none)."""

    seed: int | None = None
    ref: Any = None
    progress: tuple[str, int, int] | None = None


class RayPool:
    """The recorder's pool on Ray: each assigned seed is a task; see :class:`EpisodePool`."""

    def __init__(self, ray, payload: dict[str, Any], shard_root: Path, run_id: str, claims: Path) -> None:
        self._ray, self._payload = ray, payload
        self._args = (str(shard_root), run_id)
        self.claims = claims
        self._task = ray.remote(ray_record_task).options(
            num_cpus=1, max_retries=RAY_MAX_RETRIES, retry_exceptions=False
        )
        self._payload_ref = ray.put(payload)
        self.workers: list[_TaskSlot] = []
        #: each finished task's time on its worker (s), by seed
        self.task_s: dict[int, float] = {}

    def spawn(self) -> None:
        self.workers.append(_TaskSlot())

    def idle(self) -> list[_TaskSlot]:
        return [w for w in self.workers if w.seed is None]

    def assign(self, worker: _TaskSlot, seed: int) -> None:
        shard_root, run_id = self._args
        worker.seed = seed
        worker.ref = self._task.remote(self._payload_ref, shard_root, run_id, seed, str(self.claims))

    def poll(self, timeout: float) -> list[tuple[str, int | None, Any]]:
        ray = self._ray
        busy = {w.ref: w for w in self.workers if w.ref is not None}
        if not busy:
            time.sleep(min(timeout, 0.05))
            return []
        ready, _ = ray.wait(list(busy), num_returns=1, timeout=timeout)
        if ready:  # and whatever else is done by now
            ready, _ = ray.wait(list(busy), num_returns=len(busy), timeout=0)
        events: list[tuple[str, int | None, Any]] = []
        for ref in ready:
            slot = busy[ref]
            seed = slot.seed
            slot.seed, slot.ref = None, None
            try:
                kind, seed, data, where = ray.get(ref)
            except ray.exceptions.RayTaskError as exc:  # raised in the task, outside record_seed's guard
                events.append(("error", seed, str(exc)))
                continue
            except ray.exceptions.RayError as exc:  # its worker or node died twice, or it was cancelled
                events.append(("lost", seed, _first_line(exc)))
                continue
            if where.get("retried"):
                events.append(("redone", seed, where["host"]))
            if "elapsed_s" in where:
                self.task_s[seed] = where["elapsed_s"]
            if kind == "kept":
                data = {**data, "node": where["node"], "host": where["host"]}
            events.append((kind, seed, data))
        return events

    def stop(self, now: bool) -> None:
        """Cancel the tasks in flight and wait until they are gone, so that none renames a shard into place
        during the final merge.

        A cancelled task gets a KeyboardInterrupt, and its shard writer removes the half-written copy.
        (A forced cancel, which kills the worker process, can abort the driver in Ray 2.60's task
        manager when the task is finishing at that moment; it is kept for tasks that do not stop.)
        """
        ray = self._ray
        refs = [w.ref for w in self.workers if w.ref is not None]
        for ref in refs:
            with contextlib.suppress(Exception):
                ray.cancel(ref)
        if refs:
            with contextlib.suppress(Exception):
                _, pending = ray.wait(refs, num_returns=len(refs), timeout=10)
                for ref in pending:
                    ray.cancel(ref, force=True)
        self.workers = []
        shutil.rmtree(self.claims.parent, ignore_errors=True)

    def describe(self) -> str:
        running = sorted(w.seed for w in self.workers if w.seed is not None)
        n = len(self.workers)
        text = f"{n} Ray task slot{'s' if n != 1 else ''}"
        return text + (": seeds " + ", ".join(map(str, running)) + " running" if running else " idle")
