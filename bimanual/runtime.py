"""Process-wide runtime settings shared by the console scripts, trainers, evaluators and benchmarks."""

from __future__ import annotations

import contextlib
import os

#: most intra-op threads the default gives a process: the compact policies trained and evaluated here
#: (ACT dim 128-512, small UNets) stop gaining well before that
MAX_DEFAULT_THREADS = 8


def physical_cores() -> int:
    """Physical CPU cores this process may run on (logical CPUs when the split is unknown)."""
    logical = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    try:
        import psutil

        physical = psutil.cpu_count(logical=False) or logical
    except ImportError:
        physical = logical
    # an affinity mask (taskset, a container's cpuset) can give fewer CPUs than the machine has cores
    return max(1, min(physical, logical))


def default_threads() -> int:
    """torch threads for a trainer or evaluator: ``max(1, min(physical cores - 1, 8))``.

    One core is left to everything else (the env stepping beside the policy, a data loader, another
    job): torch's intra-op threads spin-wait for each other, so a team of two on a 2-core machine shared
    with one busy process ran a state-ACT training step 10x slower than a single thread, while one
    thread lost little when the machine was idle (figures in the README, ``scripts/bench_threads.py``).
    ``OMP_NUM_THREADS``, when set, takes precedence.
    """
    env = os.environ.get("OMP_NUM_THREADS", "").strip()
    if env.isdigit() and int(env) >= 1:
        return int(env)
    return max(1, min(physical_cores() - 1, MAX_DEFAULT_THREADS))


def set_torch_threads(threads: int | None = None) -> int:
    """Set torch's intra-op and inter-op thread counts (``None``: ``default_threads()``); returns it.

    Inter-op threads can be set once per process and only before torch starts parallel work; a later
    call keeps the first value (the intra-op count, the one that matters here, always changes).
    """
    import torch

    n = default_threads() if threads is None else int(threads)
    if n < 1:
        raise ValueError(f"threads must be at least 1, got {n}")
    torch.set_num_threads(n)
    # already set (or parallel work already started) in this process: keep the first value
    with contextlib.suppress(RuntimeError):
        torch.set_num_interop_threads(n)
    return n


def best_device() -> str:
    """The fastest torch device here: ``cuda``, then ``mps``, then ``cpu``."""
    import torch

    if torch.cuda.is_available():
        return "cuda"
    if getattr(torch.backends, "mps", None) is not None and torch.backends.mps.is_available():
        return "mps"
    return "cpu"


def quiet_ffmpeg() -> None:
    """Keep FFmpeg's encoder banners (libx264 prints several lines per video) off the terminal.

    lerobot 0.6.1 calls ``av.logging.restore_default_callback()`` after every encode, which hands
    logging back to FFmpeg's own stderr printer at its default (info) level; PyAV's ``set_level``
    does not survive that. Setting the level inside PyAV's bundled libavutil does.
    """
    import ctypes
    import glob

    try:
        import av
    except ImportError:
        return
    libs = os.path.join(os.path.dirname(os.path.dirname(av.__file__)), "av.libs", "libavutil*.so*")
    for path in glob.glob(libs):
        try:
            ctypes.CDLL(path).av_log_set_level(16)  # AV_LOG_ERROR
        except (OSError, AttributeError):
            continue
