"""Checks on output locations, shared by the recorder, the trainer and the evaluator."""

from __future__ import annotations

import tempfile
from pathlib import Path


def nearest_existing(path: Path) -> Path:
    """``path`` itself if it exists, else its closest existing ancestor."""
    probe = Path(path)
    while not probe.exists():
        probe = probe.parent
    return probe


def write_error(directory: Path) -> str | None:
    """Why a file cannot be created in ``directory`` (None if it can).

    A real write: permission bits say little for root users or read-only mounts.
    """
    try:
        with tempfile.TemporaryFile(dir=directory):
            pass
    except OSError as exc:
        return exc.strerror or str(exc)
    return None


def check_writable(path: Path, flag: str, error: type[Exception]) -> None:
    """Raise ``error`` unless ``path`` (or its nearest existing parent) is a directory we can write in."""
    probe = nearest_existing(path)
    if not probe.is_dir():
        raise error(f"{flag} {path}: {probe} is not a directory")
    reason = write_error(probe)
    if reason:
        raise error(f"{flag} {path} is not writable ({probe}: {reason})")
