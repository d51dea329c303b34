"""Publish finalized datasets: to a local hub directory laid out by repo id, or to the Hugging Face Hub."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

from bimanual.constants import VIDEO_BACKEND
from bimanual.dataset_store import fix_permissions, offline_hub, read_record_meta
from bimanual.errors import StageError
from bimanual.paths import contained_path, repo_id_error


class HubError(StageError):
    """A dataset that cannot be published, or a hub target that cannot take it."""


def _check_dataset(root: Path) -> dict:
    info_path = root / "meta" / "info.json"
    if not info_path.is_file():
        raise HubError(f"{root} is not a finalized LeRobotDataset (no meta/info.json)")
    info = json.loads(info_path.read_text())
    if int(info.get("total_episodes", 0)) < 1:
        raise HubError(f"{root} holds no episodes")
    return info


def dataset_card(root: Path, repo_id: str) -> str:
    """A dataset card (README.md with YAML front matter) made by lerobot's card generator."""
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata
    from lerobot.datasets.utils import create_lerobot_dataset_card

    meta = LeRobotDatasetMetadata(repo_id, root=root)
    extra = ""
    seeds = read_record_meta(root)["episode_seeds"]
    if seeds:
        span = f"{min(seeds)}..{max(seeds)}"
        extra = f"Recorded with bimanual-record; episode seeds {span} ({len(seeds)} episodes)."
    card = create_lerobot_dataset_card(
        tags=["bimanual", "mujoco", "simulation"], dataset_info=meta.info, license="apache-2.0"
    )
    text = str(card)
    return text + ("\n" + extra + "\n" if extra else "")


def push_local(root: Path, repo_id: str, hub_dir: Path) -> Path:
    """Copy the dataset to ``hub_dir/ORG/NAME`` (replacing an older copy atomically) with a dataset card.

    ``LeRobotDataset(repo_id, root=hub_dir / repo_id)`` loads the result offline. The copy never lands
    outside ``hub_dir``: ``repo_id`` must be ORG/NAME and the path must resolve inside it (symlinks too).
    Its files get the modes a plain create would (lerobot leaves videos 0600).
    """
    root, hub_dir = Path(root), Path(hub_dir)
    why = repo_id_error(repo_id)
    if why:
        raise HubError(f"--repo-id {why}")
    _check_dataset(root)
    if hub_dir.exists() and not hub_dir.is_dir():
        raise HubError(f"hub directory {hub_dir} exists and is not a directory")
    dest = contained_path(hub_dir, *repo_id.split("/"))
    if dest is None:
        raise HubError(f"--repo-id {repo_id!r} resolves outside the hub directory {hub_dir}")
    if dest.resolve() == root.resolve():
        raise HubError(f"hub copy {dest} would be the dataset itself")
    try:
        dest.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise HubError(f"cannot create hub directory {dest.parent}: {exc.strerror}") from None
    if not os.access(dest.parent, os.W_OK):
        raise HubError(f"hub directory {dest.parent} is not writable")
    if dest.exists() and not (dest / "meta" / "info.json").is_file():
        raise HubError(f"{dest} exists and is not a dataset; refusing to replace it")
    staging = dest.with_name(f".{dest.name}.incoming")
    old = dest.with_name(f".{dest.name}.old")
    for stale in (staging, old):
        if stale.exists():
            shutil.rmtree(stale)
    try:
        shutil.copytree(root, staging)
        with offline_hub():
            (staging / "README.md").write_text(dataset_card(staging, repo_id))
        fix_permissions(staging)
    except OSError as exc:  # a full disk, say: leave no half copy behind
        shutil.rmtree(staging, ignore_errors=True)
        raise HubError(f"cannot copy {root} to {dest}: {exc.strerror or exc}") from None
    if dest.exists():
        os.rename(dest, old)
    os.rename(staging, dest)
    if old.exists():
        shutil.rmtree(old)
    return dest


def push_hub(root: Path, repo_id: str, private: bool = False) -> str:
    """Upload the dataset to the Hugging Face Hub with lerobot's ``push_to_hub``; returns its URL."""
    from huggingface_hub import get_token

    if os.environ.get("HF_HUB_OFFLINE", "0") not in ("", "0"):
        raise HubError("HF_HUB_OFFLINE is set; unset it to push to the Hugging Face Hub")
    if not get_token():
        raise HubError("no Hugging Face token configured (run `hf auth login` or set HF_TOKEN)")
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    why = repo_id_error(repo_id)
    if why:
        raise HubError(f"--repo-id {why}")
    _check_dataset(Path(root))
    ds = LeRobotDataset(repo_id, root=root, video_backend=VIDEO_BACKEND)
    ds.push_to_hub(private=private, tags=["bimanual", "mujoco", "simulation"])
    return f"https://huggingface.co/datasets/{repo_id}"
