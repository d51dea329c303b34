"""Imported by lerobot's plugin discovery; registers ``--policy.type=act_sync``."""

import bimanual.policies.act_sync  # noqa: F401
