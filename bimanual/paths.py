"""Checks on output locations, shared by the recorder, the trainer and the evaluator."""

from __future__ import annotations

import contextlib
import fcntl
import os
import re
import tempfile
from collections.abc import Iterator
from pathlib import Path


def write_text_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` so that a reader sees the old file or the new one, never half of one."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


@contextlib.contextmanager
def exclusive_lock(lock_file: Path, busy: str, error: type[Exception]) -> Iterator[None]:
    """Hold an exclusive advisory lock on ``lock_file`` for the block; ``error(busy)`` at once when another
    process holds it. The kernel drops the lock with its process, so a killed run leaves none behind."""
    Path(lock_file).parent.mkdir(parents=True, exist_ok=True)
    fh = open(lock_file, "w")  # noqa: SIM115 - held for the whole block
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        fh.close()
        raise error(busy) from None
    try:
        yield
    finally:
        fcntl.flock(fh, fcntl.LOCK_UN)
        fh.close()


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


#: a dataset / model id as the Hugging Face Hub spells it: ORG/NAME, no path tricks
REPO_ID_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*/[A-Za-z0-9][A-Za-z0-9._-]*$")


def repo_id_error(repo_id: str) -> str | None:
    """Why ``repo_id`` is not a usable ORG/NAME id (None if it is).

    Each part starts with a letter or digit, so neither ``..`` nor an absolute path gets through.
    """
    if not REPO_ID_RE.match(repo_id or "") or ".." in repo_id:
        return f"must look like ORG/NAME (letters, digits, '.', '_', '-'), got {repo_id!r}"
    return None


def contained_path(base: Path, *parts: str) -> Path | None:
    """``base / parts`` if it resolves inside ``base`` (symlinks followed), else None."""
    base = Path(base)
    path = base.joinpath(*parts)
    resolved_base = base.resolve()
    if not path.resolve().is_relative_to(resolved_base) or path.resolve() == resolved_base:
        return None
    return path
