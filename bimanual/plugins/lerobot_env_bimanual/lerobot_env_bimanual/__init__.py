"""Imported by lerobot's plugin discovery; registers ``--env.type=bimanual``."""

import bimanual.lerobot_env  # noqa: F401
