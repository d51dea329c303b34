"""What bimanual-train changes in lerobot's training data: in-memory frames for state-only policies, and
floored normalization stats.

lerobot 0.6.1's ``LeRobotDataset.__getitem__`` answers one frame with a Hugging Face datasets query
per key and window, and decodes every camera's video frames even when the policy reads none of them:
3-7 ms a frame here, which made data loading as slow as the model update for compact state policies
(ACT at batch 32: 0.11 s data vs 0.12 s update per step). ``InMemoryFrames`` reads the dataset's
numeric columns once into numpy arrays and serves the same items as lerobot (the same keys, dtypes,
delta-timestamp windows clamped to the episode, ``<key>_is_pad`` masks and ``task`` string), without
camera keys. Everything else (``meta``, ``episodes``, the sampler inputs) is the wrapped dataset's.

``wrap_dataset_factory`` is what ``bimanual-train`` installs around lerobot's dataset factory.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch


def _column(table, name: str) -> np.ndarray:
    """A pyarrow column as a numpy array: (n,) for scalars, (n, *shape) for fixed-size lists."""
    col = table.column(name).combine_chunks()
    shape: list[int] = []
    while hasattr(col.type, "list_size"):
        shape.append(col.type.list_size)
        col = col.flatten()
    arr = col.to_numpy(zero_copy_only=False)
    return arr.reshape(len(table), *shape) if shape else arr


class InMemoryFrames(torch.utils.data.Dataset):
    """A LeRobotDataset's numeric (non-camera) frames in memory, served as lerobot serves them."""

    def __init__(self, dataset) -> None:
        self._dataset = dataset
        meta = dataset.meta
        cams = set(meta.camera_keys)
        table = dataset.hf_dataset.data
        names = [n for n in table.column_names if n not in cams]
        self._cols = {n: _column(table, n) for n in names}
        for name, arr in self._cols.items():
            if arr.dtype == np.float64:
                self._cols[name] = arr.astype(np.float32)
        abs_index = self._cols["index"].astype(np.int64)
        rel = np.full(int(abs_index.max()) + 1, -1, dtype=np.int64)
        rel[abs_index] = np.arange(len(abs_index))
        self._rel = rel
        episodes = meta.episodes
        ep_idx = self._cols["episode_index"].astype(np.int64)
        starts = np.asarray(episodes["dataset_from_index"], dtype=np.int64)
        ends = np.asarray(episodes["dataset_to_index"], dtype=np.int64)
        self._ep_start = starts[ep_idx]
        self._ep_end = ends[ep_idx]
        self._abs = abs_index
        deltas = dataset._ensure_reader().delta_indices or {}
        self._deltas = {k: np.asarray(v, dtype=np.int64) for k, v in deltas.items() if k not in cams}
        self._tasks = list(meta.tasks.index)

    def __len__(self) -> int:
        return len(self._abs)

    def __getattr__(self, name: str) -> Any:
        # only called for attributes this class lacks: meta, episodes, num_frames, hf_dataset, ...
        return getattr(self.__dict__["_dataset"], name)

    def __getitem__(self, idx: int) -> dict[str, Any]:
        idx = int(idx)
        item: dict[str, Any] = {}
        for name, arr in self._cols.items():
            deltas = self._deltas.get(name)
            if deltas is None:
                item[name] = torch.from_numpy(np.array(arr[idx]))
                continue
            want = self._abs[idx] + deltas
            start, end = self._ep_start[idx], self._ep_end[idx]
            item[name] = torch.from_numpy(arr[self._rel[np.clip(want, start, end - 1)]])
            item[f"{name}_is_pad"] = torch.from_numpy((want < start) | (want >= end))
        item["task"] = self._tasks[int(self._cols["task_index"][idx])]
        return item


#: smallest spread (std, and half the min-max range) the normalizers see for a numeric feature, in the
#: feature's own units (rad, m, gripper fraction)
STATS_FLOOR = 1e-2


def floor_stats(stats: dict[str, dict[str, Any]], keys: list[str], floor: float = STATS_FLOOR) -> None:
    """Widen near-constant dimensions' std and min/max to ``floor`` (in place).

    Joints a demo set never moves (the idle arm's waist, ~0.002 rad spread) would otherwise be divided by
    their tiny spread: a 0.01 rad wobble at eval time becomes a 5-sigma input (MEAN_STD) or one far outside
    [-1, 1] (MIN_MAX). The floored stats are what the policy's normalizers save with the checkpoint.
    """
    for key in keys:
        st = stats.get(key)
        if not st:
            continue
        if "std" in st:
            st["std"] = np.maximum(np.asarray(st["std"], dtype=np.float64), floor)
        if "min" in st and "max" in st:
            lo, hi = np.asarray(st["min"], dtype=np.float64), np.asarray(st["max"], dtype=np.float64)
            mid, half = (lo + hi) / 2, np.maximum((hi - lo) / 2, floor)
            st["min"], st["max"] = mid - half, mid + half


def policy_reads_cameras(policy_cfg) -> bool:
    return any(
        getattr(f, "type", None) is not None and f.type.name == "VISUAL"
        for f in policy_cfg.input_features.values()
    )


def wrap_dataset_factory(make_datasets):
    """Wrap lerobot's ``make_train_eval_datasets``: floored normalization stats for every policy, and
    state-only policies train from memory."""

    def make(cfg):
        train, held_out = make_datasets(cfg)
        numeric = [
            k
            for k, f in train.meta.features.items()
            if f["dtype"] in ("float32", "float64") and k.startswith(("observation.", "action"))
        ]
        floor_stats(train.meta.stats, numeric)
        if policy_reads_cameras(cfg.policy) or not hasattr(train, "hf_dataset") or cfg.dataset.streaming:
            return train, held_out
        return InMemoryFrames(train), (InMemoryFrames(held_out) if held_out is not None else None)

    return make
