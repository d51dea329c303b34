"""Which expert a trained ``moe`` policy uses where: its mean gate weights per terrain type of a dataset.

The terrain of each episode comes from the dataset's ``meta/bimanual_record.json``: a per-episode list
``episode_terrain`` where a dataset merges several terrain types (``scripts/bench_moe.py`` writes one),
else the recorded ``task_options["terrain"]`` for every episode. The policy runs over every frame with the
history it would have seen there (lerobot's padding at an episode's start: the first frame repeated).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

#: per-episode terrain list a merged dataset keeps in its record meta
EPISODE_TERRAIN_KEY = "episode_terrain"


def episode_terrains(root: Path) -> list[str]:
    """The terrain type of each episode of the dataset at ``root`` (ValueError when it does not say)."""
    from bimanual.artifacts import RecordMeta

    meta = RecordMeta.read(Path(root))
    n = len(meta.episode_seeds)
    per_episode = meta.extra.get(EPISODE_TERRAIN_KEY)
    if per_episode is not None:
        if len(per_episode) != n:
            raise ValueError(f"{root}: {EPISODE_TERRAIN_KEY} has {len(per_episode)} entries for {n} episodes")
        return [str(t) for t in per_episode]
    terrain = (meta.task_options or {}).get("terrain")
    if terrain is None:
        raise ValueError(f"{root}: the record meta names no terrain (not a parkour dataset?)")
    return [str(terrain)] * n


def _frames(root: Path, keys: list[str]) -> dict[str, np.ndarray]:
    """The numeric columns ``keys`` plus ``episode_index`` of every frame, in dataset order."""
    import pyarrow.parquet as pq

    files = sorted((Path(root) / "data").glob("*/*.parquet"))
    if not files:
        raise ValueError(f"{root}: no data files (not a finalized dataset?)")
    tables = [pq.read_table(f, columns=[*keys, "episode_index", "index"]) for f in files]
    cols: dict[str, list[np.ndarray]] = {k: [] for k in (*keys, "episode_index", "index")}
    for table in tables:
        for k in cols:
            col = table.column(k).combine_chunks()
            arr = np.stack(col.to_numpy(zero_copy_only=False)) if k in keys else col.to_numpy()
            cols[k].append(np.asarray(arr))
    out = {k: np.concatenate(v) for k, v in cols.items()}
    order = np.argsort(out.pop("index"), kind="stable")
    return {k: v[order] for k, v in out.items()}


def history_index(episode_index: np.ndarray, deltas: list[int]) -> np.ndarray:
    """(N, T) frame indices of each frame's history (``deltas`` <= 0, oldest first), clamped to the start
    of its episode as lerobot pads (frames of one episode must be contiguous)."""
    n = len(episode_index)
    idx = np.arange(n)[:, None] + np.asarray(deltas)[None, :]
    starts = np.zeros(n, dtype=np.int64)
    new = np.flatnonzero(np.diff(episode_index) != 0) + 1
    starts[new] = new
    starts = np.maximum.accumulate(starts)
    return np.maximum(idx, starts[:, None])


def gate_use_by_terrain(policy, preprocessor, root: Path, batch_size: int = 2048) -> dict[str, Any]:
    """Mean gate weight of each expert per terrain type, over every frame of the dataset at ``root``.

    ``policy`` is a ``MoEPolicy`` (in eval mode) and ``preprocessor`` its pre-processor pipeline (the
    normalization it was trained with). Returns ``{"experts": [names], "terrains": {terrain: {"episodes":
    n, "frames": n, "gate": {name: mean weight}, "top1": {name: share of frames it ranks first},
    "top1_run_frames": mean length of a run of frames with the same top-ranked expert}}}``: the gate's
    weights say which heads a terrain uses, the run length how often it switches between them.
    """
    import torch

    cfg = policy.config
    if cfg.image_features:
        raise ValueError("gate_use_by_terrain reads numeric columns only; this policy has cameras")
    keys = list(policy.input_keys)
    terrains = episode_terrains(root)
    cols = _frames(root, keys)
    ep = cols["episode_index"].astype(np.int64)
    if ep.size and int(ep.max()) >= len(terrains):
        raise ValueError(f"{root}: frames of episode {int(ep.max())}, but the meta lists {len(terrains)}")
    hist = history_index(ep, cfg.observation_delta_indices)
    device = next(policy.parameters()).device
    probs = []
    for lo in range(0, len(ep), batch_size):
        rows = hist[lo : lo + batch_size]
        batch = {k: torch.from_numpy(cols[k][rows].astype(np.float32)) for k in keys}
        batch = preprocessor(batch)
        probs.append(policy.gate_probs({k: batch[k].to(device) for k in keys}).cpu().numpy())
    gate = np.concatenate(probs) if probs else np.zeros((0, cfg.n_experts))
    frame_terrain = np.asarray(terrains, dtype=object)[ep]
    out: dict[str, Any] = {"experts": list(cfg.expert_names), "terrains": {}}
    for terrain in dict.fromkeys(terrains):
        sel = frame_terrain == terrain
        if not sel.any():
            continue
        g = gate[sel]
        first = g.argmax(1)
        top = np.bincount(first, minlength=cfg.n_experts) / len(g)
        # a run: consecutive frames of one episode whose top-ranked expert is the same
        runs = 1 + int(np.count_nonzero((np.diff(first) != 0) | (np.diff(ep[sel]) != 0)))
        out["terrains"][terrain] = {
            "episodes": int(len(np.unique(ep[sel]))),
            "frames": int(sel.sum()),
            "gate": {n: float(v) for n, v in zip(cfg.expert_names, g.mean(0), strict=True)},
            "top1": {n: float(v) for n, v in zip(cfg.expert_names, top, strict=True)},
            "top1_run_frames": float(len(g) / runs),
        }
    return out


def gate_table(use: dict[str, Any]) -> str:
    """Markdown: the mean gate weight of each expert (columns) per terrain type (rows), and the mean run
    length of the top-ranked expert."""
    names = use["experts"]
    head = "| terrain | frames | " + " | ".join(names) + " | frames per top-1 run |"
    lines = [head, "|---|---|" + "---|" * len(names) + "---|"]
    for terrain, row in use["terrains"].items():
        vals = " | ".join(f"{row['gate'][n]:.2f}" for n in names)
        run = row.get("top1_run_frames", float("nan"))
        lines.append(f"| {terrain} | {row['frames']} | {vals} | {run:.1f} |")
    return "\n".join(lines)
