"""The recorder's side of its worker processes: how many to start, and a pool that hands them episodes.

Each worker has its own pipe (no queue shared between workers, so one killed in the middle of a message
cannot block the others) and holds at most one episode; a worker's death shows as its process sentinel
and an end-of-file on its pipe, so the pool notices it at once and says which episode it held.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import signal
import time
from dataclasses import dataclass
from multiprocessing.connection import wait
from pathlib import Path
from typing import Any

from bimanual.record_worker import worker_main

#: resident memory of one worker: ~0.95 GB measured with three 240x320 cameras, 0.8-0.9 GB state only
#: (most of it is torch and lerobot, imported to write the shards)
WORKER_BYTES = 1 << 30


def _mem_available() -> int | None:
    """MemAvailable from /proc/meminfo in bytes (None where unknown)."""
    with contextlib.suppress(OSError, ValueError, IndexError):
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    return None


def plan_workers(requested: int, episodes: int) -> tuple[int, str | None]:
    """How many workers to start, and a one-line note when fewer than asked for.

    No more than the episodes, the CPU cores this process may run on, and what fits in the available
    memory at about a gigabyte a worker.
    """
    n = min(requested, episodes)
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cores = os.cpu_count() or 1
    per_worker = WORKER_BYTES
    available = _mem_available()
    by_memory = max(1, available // per_worker) if available is not None else n
    cap = max(1, min(cores, by_memory))
    if n <= cap:
        return n, None
    memory = f"{available / 2**30:.1f} GiB" if available is not None else "unknown"
    return cap, (
        f"note: --workers {requested} capped to {cap} ({cores} CPU cores, {memory} memory available, "
        f"about {per_worker / 2**30:.1f} GiB per worker)"
    )


@dataclass
class _Worker:
    proc: Any
    conn: Any
    seed: int | None = None
    progress: tuple[str, int, int] | None = None


class WorkerPool:
    """Worker processes, each with its own pipe and at most one episode at a time.

    :meth:`poll` returns the workers' results as ``(kind, seed, data)`` (see
    :mod:`bimanual.record_worker`), plus ``("died", seed, exitcode)`` for a worker that exited
    without being asked; ``seed`` is the episode it held (None if idle). A dead worker leaves the pool.
    """

    def __init__(self, payload: dict[str, Any], shard_root: Path, run_id: str) -> None:
        self._ctx = mp.get_context("spawn")
        self._args = (payload, str(shard_root), run_id)
        self.workers: list[_Worker] = []

    def spawn(self) -> None:
        parent, child = self._ctx.Pipe()
        proc = self._ctx.Process(target=worker_main, args=(*self._args, child), daemon=True)
        proc.start()
        child.close()  # the worker's end lives in the worker: its death reads as end-of-file here
        self.workers.append(_Worker(proc, parent))

    def idle(self) -> list[_Worker]:
        return [w for w in self.workers if w.seed is None]

    def assign(self, worker: _Worker, seed: int) -> None:
        worker.seed, worker.progress = seed, None
        with contextlib.suppress(OSError):  # a worker that just died: poll() reports it with this seed
            worker.conn.send(seed)

    def poll(self, timeout: float) -> list[tuple[str, int | None, Any]]:
        wait([w.conn for w in self.workers] + [w.proc.sentinel for w in self.workers], timeout)
        events: list[tuple[str, int | None, Any]] = []
        for w in list(self.workers):
            while True:
                try:
                    if not w.conn.poll():
                        break
                    kind, seed, data = w.conn.recv()
                except (EOFError, OSError):
                    break
                if kind == "progress":
                    w.progress = data
                    continue
                if kind in ("kept", "dropped", "error", "disk_full"):
                    w.seed, w.progress = None, None
                if kind != "ready":
                    events.append((kind, seed, data))
            if w.proc.exitcode is not None:
                events.append(("died", w.seed, w.proc.exitcode))
                w.conn.close()
                self.workers.remove(w)
        return events

    def describe(self) -> str:
        """What each worker is doing, for the progress bar."""
        busy = []
        for w in sorted((w for w in self.workers if w.seed is not None), key=lambda w: w.seed):
            if w.progress is None:
                busy.append(f"seed {w.seed} starting")
            else:
                phase, step, steps = w.progress
                busy.append(f"seed {w.seed} {phase} {step}/{steps}")
        n = len(self.workers)
        return f"{n} worker{'s' if n != 1 else ''}" + (": " + ", ".join(busy) if busy else " idle")

    def stop(self, now: bool) -> None:
        """Stop every worker. ``now``: kill them in the middle of their episodes (their half-written
        shards are scratch). Otherwise they are idle: ask them to exit, and terminate them after a
        moment (tearing down torch and the renderer takes seconds, and they hold nothing to save).
        """
        if not now:
            for w in self.workers:
                with contextlib.suppress(OSError):
                    w.conn.send(None)
            deadline = time.monotonic() + 0.5
            for w in self.workers:
                w.proc.join(timeout=max(0.0, deadline - time.monotonic()))
        for w in self.workers:
            if w.proc.is_alive():
                w.proc.terminate()
        deadline = time.monotonic() + 3
        for w in self.workers:
            w.proc.join(timeout=max(0.0, deadline - time.monotonic()))
            if w.proc.is_alive():
                w.proc.kill()
                w.proc.join()
            w.conn.close()
        self.workers = []


def describe_exit(code: int) -> str:
    """A worker's exit code in words (``killed by SIGKILL``, ``exit code 1``)."""
    if code < 0:
        with contextlib.suppress(ValueError):
            return f"killed by {signal.Signals(-code).name}"
        return f"killed by signal {-code}"
    return f"exit code {code}"
