"""MJCF scenes and robot models (package data)."""

from pathlib import Path

ASSETS_DIR = Path(__file__).resolve().parent


def asset_path(name: str) -> Path:
    """Path of an asset file shipped with sim_tasks; raises FileNotFoundError if it is missing."""
    path = ASSETS_DIR / name
    if not path.is_file():
        raise FileNotFoundError(f"sim_tasks asset not found: {name}")
    return path
