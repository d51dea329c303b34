"""The in-memory frame table serves exactly what lerobot's dataset serves (minus camera keys)."""

from __future__ import annotations

import numpy as np
import torch

from bimanual.constants import VIDEO_BACKEND
from bimanual.frame_cache import STATS_FLOOR


def _dataset(recorded, **kwargs):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset(recorded["repo_id"], root=recorded["root"], video_backend=VIDEO_BACKEND, **kwargs)


def _assert_same(want: dict, got: dict, cams: list[str]) -> None:
    assert set(want) - set(cams) == set(got)
    for key, val in got.items():
        ref = want[key]
        if isinstance(ref, torch.Tensor):
            assert val.dtype == ref.dtype and val.shape == ref.shape, key
            assert torch.equal(val, ref), key
        else:
            assert val == ref, key


def test_windows_padding_and_episode_subset_match_lerobot(recorded):
    from bimanual.frame_cache import InMemoryFrames

    fps = 50
    deltas = {
        "action": [i / fps for i in range(12)],
        "observation.state": [-2 / fps, -1 / fps, 0.0],
        "observation.environment_state": [-1 / fps, 0.0],
    }
    ds = _dataset(recorded, delta_timestamps=deltas, episodes=[1])
    cache = InMemoryFrames(ds)
    assert len(cache) == len(ds) == ds.meta.episodes["length"][1]
    assert cache.meta is ds.meta and cache.episodes == [1]
    cams = list(ds.meta.camera_keys)
    assert cams, "the fixture records cameras; the cache must leave them out"
    # first frames (past padded), middle, last frames (future padded)
    for idx in (0, 1, 2, len(ds) // 2, len(ds) - 5, len(ds) - 1):
        item = cache[idx]
        _assert_same(ds[idx], item, cams)
    assert cache[0]["observation.state_is_pad"].tolist() == [True, True, False]
    assert cache[len(ds) - 1]["action_is_pad"].sum() == 11


def test_no_windows_and_train_wrapper(recorded):
    from types import SimpleNamespace

    from bimanual.frame_cache import InMemoryFrames, wrap_dataset_factory

    ds = _dataset(recorded)
    ds.meta.stats = {k: {s: np.array(v) for s, v in st.items()} for k, st in ds.meta.stats.items()}
    cache = InMemoryFrames(ds)
    cams = list(ds.meta.camera_keys)
    _assert_same(ds[7], cache[7], cams)

    def visual(flag):
        kind = "VISUAL" if flag else "STATE"
        return SimpleNamespace(input_features={"x": SimpleNamespace(type=SimpleNamespace(name=kind))})

    def cfg(cameras):
        return SimpleNamespace(policy=visual(cameras), dataset=SimpleNamespace(streaming=False))

    # the idle arm's waist barely moves in the demos: its spread is floored before normalizers see it
    before = np.asarray(ds.meta.stats["observation.state"]["std"]).copy()
    assert before.min() < STATS_FLOOR

    make = wrap_dataset_factory(lambda _cfg: (ds, None))
    train, held_out = make(cfg(False))
    assert isinstance(train, InMemoryFrames) and held_out is None
    train, _ = make(cfg(True))
    assert train is ds
    after = np.asarray(ds.meta.stats["observation.state"]["std"])
    assert after.min() >= STATS_FLOOR
    assert np.allclose(after[before >= STATS_FLOOR], before[before >= STATS_FLOOR])
    lo, hi = (np.asarray(ds.meta.stats["action"][k]) for k in ("min", "max"))
    assert np.all(hi - lo >= 2 * STATS_FLOOR - 1e-9)


def test_floor_stats_keeps_centre():
    from bimanual.frame_cache import floor_stats

    stats = {
        "a": {"std": np.array([0.001, 0.5]), "min": np.array([0.0, -1.0]), "max": np.array([0.004, 1.0])}
    }
    floor_stats(stats, ["a", "missing"], floor=0.01)
    assert np.allclose(stats["a"]["std"], [0.01, 0.5])
    assert np.allclose(stats["a"]["min"], [-0.008, -1.0]) and np.allclose(stats["a"]["max"], [0.012, 1.0])
