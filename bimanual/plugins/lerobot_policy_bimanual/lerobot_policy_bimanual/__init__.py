"""Imported by lerobot's plugin discovery; registers ``--policy.type=act_sync``, ``closed_loop``, ``moe``."""

import bimanual.policies.act_sync  # noqa: F401
import bimanual.policies.closed_loop  # noqa: F401
import bimanual.policies.moe  # noqa: F401
