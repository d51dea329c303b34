"""Imported by lerobot's plugin discovery; registers ``--policy.type=act_sync`` and ``closed_loop``."""

import bimanual.policies.act_sync  # noqa: F401
import bimanual.policies.closed_loop  # noqa: F401
import bimanual.policies.hierarchical  # noqa: F401
