"""Shared CLI plumbing: one-line errors, quiet third-party logs, headless defaults."""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import logging
import os
import sys
import textwrap
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from bimanual.errors import StageError
from bimanual.runtime import quiet_ffmpeg


class OneLineErrorParser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are a single line on stderr and exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        print(f"{self.prog}: error: {message} (see --help)", file=sys.stderr)
        raise SystemExit(2)


class DefaultsHelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows each option's default in --help, except where there is none (None, a switch) or the help
    text already says what it is."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if action.default in (None, False, argparse.SUPPRESS) or "default" in text:
            return text
        return super()._get_help_string(action)


def command_parser(prog: str, description: str, *, wrap: bool = True, **kwargs: Any) -> OneLineErrorParser:
    """The parser every console script starts from: one-line usage errors, defaults shown in --help, the
    description filled to 100 columns (``wrap=False`` keeps its own line breaks)."""
    kwargs.setdefault("formatter_class", DefaultsHelpFormatter)
    text = textwrap.fill(description, width=100) if wrap else description
    return OneLineErrorParser(prog=prog, description=text, **kwargs)


def add_policy_path(p: argparse.ArgumentParser, help: str, required: bool = False) -> None:
    """``--policy.path`` (lerobot's spelling) as ``args.policy_path``."""
    p.add_argument("--policy.path", dest="policy_path", type=Path, default=None, required=required, help=help)


def add_threads(p: argparse.ArgumentParser, help: str = "torch threads (default: bimanual's rule)") -> None:
    """``--threads N``; None leaves the choice to ``bimanual.runtime.default_threads``."""
    p.add_argument("--threads", type=int, default=None, help=help)


def config_from_args[C](cls: type[C], args: argparse.Namespace, **given: Any) -> C:
    """A stage's config dataclass filled from the parsed flags of the same names; ``given`` adds or
    replaces values (what the command computed from several flags)."""
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    values = {k: v for k, v in vars(args).items() if k in names}
    unknown = set(given) - names
    if unknown:
        raise TypeError(f"{cls.__name__} has no field {sorted(unknown)}")
    return cls(**{**values, **given})


def add_executor_args(p: argparse.ArgumentParser, local: str, shared: str) -> None:
    """``--executor local|ray`` and ``--ray-address`` (also spelled ``--ray_address``), as every command
    that runs episodes takes them. ``local`` says what the local executor runs episodes on; ``shared``
    names what must sit on storage every node sees."""
    p.add_argument(
        "--executor",
        default="local",
        choices=["local", "ray"],
        help=f"where episodes run: {local}, or Ray tasks (needs pip install 'bimanual[ray]')",
    )
    p.add_argument(
        "--ray-address",
        "--ray_address",
        dest="ray_address",
        default=None,
        metavar="ADDR",
        help="Ray cluster to run on (HOST:PORT of `ray start --head`, or auto); without it --executor ray "
        f"starts Ray on this machine. {shared} must be on storage every node sees",
    )


def fail(prog: str, message: str, code: int = 2) -> None:
    """Print a one-line error and exit non-zero."""
    print(f"{prog}: error: {message}", file=sys.stderr)
    raise SystemExit(code)


@contextlib.contextmanager
def stage_errors(prog: str, interrupted: str | None = None) -> Iterator[None]:
    """Run a stage: its ``StageError`` becomes the one-line error and the error's exit code; Ctrl-C (with
    ``interrupted``, what was kept and how to go on) exits 130 with that line."""
    try:
        yield
    except StageError as exc:
        fail(prog, str(exc), code=exc.exit_code)
    except KeyboardInterrupt:
        if interrupted is None:
            raise
        fail(prog, interrupted, code=130)


def setup_runtime() -> None:
    """Headless rendering by default and quiet encoder/decoder logs."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("HF_DATASETS_DISABLE_PROGRESS_BARS", "1")
    # ... which makes lerobot's re-enabling of them after each parquet load warn ("Cannot enable
    # progress bars"), once per process, in train and push: the variable is ours, the warning noise
    warnings.filterwarnings("ignore", message="Cannot enable progress bars")
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    # lerobot probes torchcodec, which cannot load without system FFmpeg libraries, and logs a page of
    # tracebacks before falling back; we always pass video_backend="pyav", so the probe's result is moot.
    logging.getLogger("lerobot.utils.import_utils").setLevel(logging.ERROR)
    quiet_ffmpeg()
