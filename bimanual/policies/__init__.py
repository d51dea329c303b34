"""lerobot policy plugins shipped with bimanual (registered with lerobot's ``PreTrainedConfig``).

Importing any of them registers all of them, so code that imports one plugin to load its checkpoints
(``bimanual.train``, ``bimanual.evaluate``) knows every ``--policy.type`` shipped here.
"""

import bimanual.policies.act_sync  # noqa: F401
import bimanual.policies.closed_loop  # noqa: F401
import bimanual.policies.hierarchical  # noqa: F401
import bimanual.policies.moe  # noqa: F401
