"""Imported by lerobot's plugin discovery; registers ``--policy.type=act_sync``, ``closed_loop``,
``hierarchical`` and ``moe``."""

import bimanual.policies.act_sync  # noqa: F401
import bimanual.policies.closed_loop  # noqa: F401
import bimanual.policies.hierarchical  # noqa: F401
import bimanual.policies.moe  # noqa: F401
